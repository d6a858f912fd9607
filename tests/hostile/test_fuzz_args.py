"""Property-based fuzzing (hypothesis) of every subcommand's numeric and path arguments.

1. Every numeric option of every ``rins-host`` subcommand (found from the parser, so a
   new option is fuzzed without editing this file), parsed with hostile text: argparse
   refuses it in one line (exit 2), or the value it returns is finite.
2. The commands that run in well under a second are run whole with hostile numbers
   and hostile paths: exit 0, 1 or 2, never a traceback, and an earlier output is
   byte-identical after any run that did not say it wrote.
"""

from __future__ import annotations

import math
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_tools.cli import build_parser
from tests.hostile.harness import assert_promise, assert_unchanged, run_host, snapshot

HOSTILE_TEXT = ["nan", "NaN", "inf", "-inf", "1e300", "-1e300", "1e-300", "0", "-0", "-1", "", " ", "x",
                "0x10", "1_000", "1e309", "99999999999999999999999999", "-99999999999999999999999", "1,5",
                "\x00", "٣"]

numbers = st.one_of(
    st.sampled_from(HOSTILE_TEXT),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10 ** 30), 10 ** 30).map(str),
    st.text(max_size=6),
)

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
                derandomize=True)


def _numeric_options():
    """(subcommand, option string) of every option whose type is a number."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and isinstance(a.choices, dict))
    found = []
    for name, subparser in sorted(sub.choices.items()):
        for action in subparser._actions:
            kind = getattr(action.type, "__name__", None)
            if action.option_strings and (action.type in (int, float) or kind in ("int", "float")):
                found.append((name, action.option_strings[-1], action.dest))
    return found


NUMERIC = _numeric_options()


def test_the_fuzzer_sees_the_numeric_options():
    names = {(c, o) for c, o, _ in NUMERIC}
    assert {("validate", "--rate"), ("design", "--dwell"), ("nav", "--interval"), ("inspect", "--bitrate"),
            ("compare", "--seed"), ("demo", "--seed"), ("busload", "--bitrate")} <= names, names


@pytest.mark.parametrize(("command", "option", "dest"), NUMERIC, ids=[f"{c} {o}" for c, o, _ in NUMERIC])
@FUZZ
@given(text=numbers)
def test_every_numeric_option_is_refused_in_one_line_or_finite(command, option, dest, text, capsys):
    parser = build_parser()
    required = {"compare": ["--errors", "x", "--duration", "1"], "design": ["--length", "4"],
                "decode": ["x.log", "-o", "x.npz"], "nav": ["x.npz", "-o", "y.npz"], "validate": ["Az+ Dz-"],
                "run": ["--sequence", "OPT8", "-o", "x.log"], "record": ["-o", "x.log"]}.get(command, [])
    try:
        args = parser.parse_args([command, *required, f"{option}={text}"])
    except SystemExit as exc:
        err = capsys.readouterr().err
        assert exc.code == 2
        assert len(err.strip().splitlines()) == 1 and "error" in err, err
        return
    value = getattr(args, dest)
    assert value is None or isinstance(value, str) or math.isfinite(value), (command, option, text, value)


@pytest.fixture(scope="module")
def files(bases, decoded_base, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    decoded = folder / "decoded.npz"
    shutil.copyfile(decoded_base, decoded)
    junk = folder / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    (folder / "adir").mkdir()
    return {"log": bases["classic.log"], "npz": decoded, "junk": junk, "folder": folder}


RUN_WHOLE = [
    ("validate", ["Az+ Dz- Ax+ Bz-"], ["--rate", "--dwell", "--heading", "--latitude"]),
    ("design", ["--length", "4"], ["--rate", "--dwell", "--top"]),
    ("motions", [], ["--rate"]),
    ("busload", [], ["--bitrate", "--data-bitrate", "--imu-rate"]),
    ("nav", ["{npz}", "-o", "{folder}/earlier.npz"], ["--lat", "--interval", "--max-gap"]),
    ("inspect", ["{log}"], ["--bitrate", "--data-bitrate"]),
]


@pytest.mark.parametrize(("command", "base", "options"), RUN_WHOLE, ids=[c for c, _, _ in RUN_WHOLE])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          derandomize=True)
@given(data=st.data())
def test_cheap_commands_run_whole_with_hostile_numbers(command, base, options, data, files):
    earlier = files["folder"] / "earlier.npz"
    earlier.write_bytes(b"an earlier result")
    before = snapshot(earlier)
    argv = [command, *(a.format(**files) for a in base)]
    for option in data.draw(st.lists(st.sampled_from(options), min_size=1, max_size=len(options), unique=True)):
        argv.append(f"{option}={data.draw(numbers)}")
    result = run_host(argv)
    assert_promise(result)
    if "wrote" not in result.out:
        assert_unchanged(before, result)


def _paths(files):
    folder = files["folder"]
    return st.sampled_from([
        str(folder / "missing.npz"), str(folder / "adir"), str(folder / "adir/"), "/proc/self/x.npz",
        str(files["junk"]), str(files["npz"]), str(files["log"]), "", ".", "/", str(folder / "no/such/dir/x.npz"),
        str(folder / "x.NPZ"), str(folder / "x.png"), str(folder / "x.txt"), str(folder / "x.csv"),
        str(folder / "weird name ü.npz"), str(folder / "-o"),
    ])


PATH_COMMANDS = [
    ("decode", "{p1}", ["-o", "{p2}"]),
    ("nav", "{p1}", ["-o", "{p2}"]),
    ("nav", "{npz}", ["-o", "{p2}", "--plot", "{p1}"]),
    ("nav", "{npz}", ["-o", "{p2}", "--errors", "{p1}"]),
    ("nav", "{npz}", ["-o", "{p2}", "--truth", "{p1}"]),
    ("inspect", "{p1}", ["--dbc", "{p2}"]),
    ("validate", "Az+ Dz-", ["--errors", "{p1}", "--plot", "{p2}"]),
    ("busload", "{p1}", []),
]


@pytest.mark.parametrize(("command", "first", "rest"), PATH_COMMANDS,
                         ids=[f"{c} {' '.join(r)}" for c, _, r in PATH_COMMANDS])
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          derandomize=True)
@given(data=st.data())
def test_hostile_paths(command, first, rest, data, files):
    p1, p2 = data.draw(_paths(files)), data.draw(_paths(files))
    fill = dict(files, p1=p1, p2=p2)
    argv = [command, first.format(**fill), *(a.format(**fill) for a in rest)]
    inputs = {argv[1]} | {value for flag, value in zip(argv, argv[1:]) if flag in ("--errors", "--truth", "--dbc")}
    protected = [files["npz"], files["log"], files["junk"]]
    before = snapshot(*protected)
    result = run_host(argv)
    assert_promise(result)
    for path in protected:
        if str(path) in inputs or "wrote" not in result.out:
            assert_unchanged({path: before[path]}, result)
