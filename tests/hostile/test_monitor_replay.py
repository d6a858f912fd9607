"""``rins-host monitor --replay`` on the damaged-log corpus and with hostile flags.

The replay reads a log's FrameBlocks (``open_log``, the readers of decode and inspect) and
folds them whole (``LiveMonitor.add_block``). Proven here: on every corpus log it gives
what the frames fed one by one as ``can.Message`` gave (the report, and the summary line
of a snapshot half way and at the end), and, where python-can's reader reads the same
frames, exactly what the replay through python-can's reader (the code before) gave; as a
command it keeps the promise (0, 1 or 2, never a traceback) and its report is inspect's.
"""

from __future__ import annotations

import pytest

from host_tools.canbus.blocks import open_log
from host_tools.canbus.logs import read_log
from tests.hostile.corpus import damaged
from tests.hostile.harness import assert_promise, run_host


@pytest.fixture(scope="module")
def corpus(bases, tmp_path_factory):
    return damaged(bases, tmp_path_factory.mktemp("corpus"))


def _read_up_to_the_stop(read, path):
    """What ``read(path)`` yields up to where the log stops, or None when the readers refuse it
    (``read``: open_log, the replay now; read_log, python-can's reader, the replay before)."""
    from host_tools.canbus.frames import LogReadError
    from host_tools.exceptions import CommandError, UsageError

    items = []
    try:
        for item in read(path):
            items.append(item)
    except LogReadError:
        pass
    except (CommandError, UsageError):
        return None
    return items


def _fed_one_by_one(messages, half):
    """What the monitor showed, fed ``messages`` one by one: (summary line of a snapshot after
    ``half`` frames, at the end, the report)."""
    from host_tools.commands.monitor import summary_line
    from host_tools.contract.dbc import load_database
    from host_tools.traffic.inspect import format_report
    from host_tools.traffic.monitor import LiveMonitor

    monitor = LiveMonitor(load_database(), bitrate=1e6, data_bitrate=2e6)
    for msg in messages[:half]:
        monitor(msg)
    middle = summary_line(monitor.snapshot(), 0.0)
    for msg in messages[half:]:
        monitor(msg)
    return middle, summary_line(monitor.snapshot(), 0.0), format_report(monitor.report(), "log")


def _fed_by_block(blocks, half):
    """The same, fed the blocks whole (the one holding frame ``half`` cut there)."""
    from host_tools.commands.monitor import summary_line
    from host_tools.contract.dbc import load_database
    from host_tools.traffic.inspect import format_report
    from host_tools.traffic.monitor import LiveMonitor

    monitor = LiveMonitor(load_database(), bitrate=1e6, data_bitrate=2e6)
    seen, middle = 0, None
    for block in blocks:
        if middle is None and seen + len(block) >= half:
            monitor.add_block(block.take(slice(0, half - seen)))
            middle = summary_line(monitor.snapshot(), 0.0)
            block = block.take(slice(half - seen, None))
        monitor.add_block(block)
        seen += len(block)
    if middle is None:
        middle = summary_line(monitor.snapshot(), 0.0)
    return middle, summary_line(monitor.snapshot(), 0.0), format_report(monitor.report(), "log")


def test_the_replay_of_blocks_shows_what_the_frames_one_by_one_showed(bases, corpus):
    """Every corpus log and every clean recording (classic and FD, every format): the blocks
    against the same frames as can.Message one by one; and against the replay before this
    change (python-can's reader, one by one) wherever that reader reads the same frames."""
    from host_tools.canbus.frames import FrameBlock, concatenate
    from tests.helpers.random_frames import assert_same

    logs = [*bases.values(), *(entry.path for entry in corpus)]
    compared = same_as_before = 0
    for path in logs:
        if path.suffix == ".npz":
            continue
        blocks = _read_up_to_the_stop(open_log, path)
        if blocks is None:
            continue
        frames = concatenate(blocks)
        half = len(frames) // 2
        by_block = _fed_by_block(blocks, half)
        assert by_block == _fed_one_by_one(frames.messages(), half), path.name
        compared += len(frames) > 0
        before = _read_up_to_the_stop(read_log, path)
        if before is not None and len(before) == len(frames):
            try:
                assert_same(FrameBlock.from_messages(before), frames)
            except AssertionError:
                continue
            assert by_block == _fed_one_by_one(before, half), path.name
            same_as_before += 1
    assert compared > len(logs) // 2 and same_as_before > len(logs) // 4, (compared, same_as_before, len(logs))


def test_monitor_replay_keeps_the_promise_and_reports_what_inspect_reports(corpus):
    """0, 1 or 2, never a traceback, on every corpus log; the report is inspect's, line for
    line (one snapshot at the end only: --interval 1h), and a damaged log is exit 1 both ways."""
    failures = []
    for entry in corpus:
        replay = run_host(["monitor", "--replay", entry.path, "--speed", "max", "--plain", "--interval", "1h"])
        inspect = run_host(["inspect", entry.path])
        try:
            assert_promise(replay)
            assert replay.status == inspect.status, (replay.describe(), inspect.describe())
            if replay.status != 2:
                report = replay.out[replay.out.index(f"{entry.path}: "):]
                assert report == inspect.out, (report, inspect.out)
                assert replay.err.replace("monitor", "inspect") == inspect.err, (replay.err, inspect.err)
        except AssertionError as exc:
            failures.append(f"{entry.name}: {exc}")
    assert not failures, f"{len(failures)} of {len(corpus)}:\n" + "\n\n".join(failures[:5])


@pytest.mark.parametrize("argv, status, says", [
    (["{log_as}.txt"], 2, "unsupported log format"),          # was a traceback in the replay thread, exit 0
    (["{log_as}.blf"], 2, "format mismatch"),                 # a candump log named .blf: the same
    (["{missing}"], 2, "no such log file"),
    (["{folder}"], 2, "a folder, not a log file"),
    (["{log}", "--speed", "1e-300", "--duration", "0.3s"], 0, None),   # was OverflowError in the thread
    (["{log}", "--speed", "1e-320", "--duration", "0.3s"], 0, None),
    (["{log}", "--speed", "1e308"], 0, None),
    (["{log}", "--speed", "0"], 2, "--speed"),
    (["{log}", "--speed", "nan"], 2, "--speed"),
    (["{log}", "--speed", "maximum"], 2, "--speed"),
    (["{log}", "-i", "virtual"], 2, "error"),
])
def test_hostile_replay_arguments(bases, tmp_path, argv, status, says):
    log = bases["classic.log"]
    names = {"log": log, "missing": tmp_path / "missing.blf", "folder": tmp_path / "folder.blf"}
    names["folder"].mkdir()
    for suffix in (".txt", ".blf"):
        copy = tmp_path / f"copy{suffix}"
        copy.write_bytes(log.read_bytes())
    names["log_as"] = tmp_path / "copy"
    result = run_host(["monitor", "--replay", *[a.format(**names) for a in argv], "--plain"])
    assert_promise(result)
    assert result.status == status, result.describe()
    if says:
        assert says in result.err, result.describe()
    if status == 0:
        assert f"{log}: " in result.out and "faults seen:" in result.out, result.describe()


def test_a_rotated_set_without_its_base_file_replays_as_inspect_reads_it(bases, tmp_path):
    """A recorder killed as it rotated leaves the parts and no base file: the replay reads up to
    the last part and says so, exit 1, as inspect does (it used to refuse the set: no such file)."""
    import can

    base = tmp_path / "day.log"
    with can.SizedRotatingLogger(str(base), max_bytes=30_000) as logger:
        for msg in can.LogReader(bases["classic.log"]):
            logger.on_message_received(msg)
    base.unlink()
    assert list(tmp_path.glob("day_*.log"))
    replay = run_host(["monitor", "--replay", base, "--speed", "max", "--plain", "--interval", "1h"])
    inspect = run_host(["inspect", base])
    assert_promise(replay)
    assert replay.status == inspect.status == 1, replay.describe()
    assert replay.out[replay.out.index(f"{base}: "):] == inspect.out
    assert "is missing" in replay.err and replay.err.replace("monitor", "inspect") == inspect.err
