"""Every rins-host subcommand and rins-fw answer --help (with examples), never a traceback."""

import subprocess
import sys

import pytest

from host_tools.cli import _command_modules, build_parser, main

SUBCOMMANDS = sorted(m.NAME for m in _command_modules())


def test_top_level_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help_has_examples(name, capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([name, "--help"])
    assert exit_info.value.code == 0
    assert "example" in capsys.readouterr().out.lower()


def test_rins_fw_help():
    result = subprocess.run([sys.executable, "-m", "firmware_sim.cli", "--help"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "examples" in result.stdout and result.stderr == ""


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_an_unknown_option_is_named_by_its_subcommand(name, capsys):
    """An option no parser takes is refused in one line by the subcommand it was given to,
    pointing at that subcommand's --help (argparse itself names the top-level parser)."""
    assert main([name, "--no-such-option"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rins-host {name}: error: ") and \
        err.endswith(f"(see rins-host {name} --help)\n"), err


def test_an_unknown_argument_after_a_complete_command_line(capsys):
    assert main(["inspect", "run.blf", "--no-such-option", "extra"]) == 2
    assert capsys.readouterr().err == ("rins-host inspect: error: unrecognized arguments: --no-such-option extra "
                                       "(see rins-host inspect --help)\n")
