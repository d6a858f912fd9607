"""The damaged-log corpus through ``decode``, ``inspect`` and ``nav``.

Each entry must give exit status 0, 1 or 2, never a traceback, and leave an earlier
output byte-identical unless the run says it wrote a result (``decode`` of a damaged
log writes what it could read and says so). The default corpus is small (a few entries
of each kind); the large one is marked slow.
"""

from __future__ import annotations

import shutil

import pytest

from tests.hostile.corpus import damaged
from tests.hostile.harness import assert_promise, assert_unchanged, leftovers, run_host, snapshot


@pytest.fixture(scope="module")
def earlier(decoded_base, tmp_path_factory):
    """An earlier result of decode and of nav (good ones, from the clean recording)."""
    nav = tmp_path_factory.mktemp("earlier") / "nav.npz"
    assert run_host(["nav", decoded_base, "-o", nav]).status == 0
    return {"decode": decoded_base.read_bytes(), "nav": nav.read_bytes()}


def _check_all(entries, command, earlier_bytes, work, extra=()):
    """Run ``command`` on every entry; return the failures (all of them, not just the first)."""
    failures = []
    for entry in entries:
        out = work / f"out-{command}.npz"
        if earlier_bytes is not None:
            out.write_bytes(earlier_bytes)
        before = snapshot(out)
        argv = [command, entry.path] + (["-o", out] if earlier_bytes is not None else []) + list(extra)
        result = run_host(argv)
        try:
            assert_promise(result)
            if earlier_bytes is not None and not (result.status in (0, 1) and "wrote" in result.out):
                assert_unchanged(before, result)
            assert not leftovers(work), leftovers(work)
        except AssertionError as exc:
            failures.append(f"{entry.name}: {exc}")
            for name in leftovers(work):
                (work / name).unlink()
    return failures


def _report(failures, total):
    assert not failures, f"{len(failures)} of {total} entries broke the promise:\n" + "\n\n".join(failures[:8])


@pytest.fixture(scope="module")
def corpus(bases, tmp_path_factory):
    return damaged(bases, tmp_path_factory.mktemp("corpus"))


def test_decode_keeps_the_promise_on_every_damaged_log(corpus, earlier, tmp_path):
    _report(_check_all(corpus, "decode", earlier["decode"], tmp_path), len(corpus))


def test_inspect_keeps_the_promise_on_every_damaged_log(corpus, tmp_path):
    _report(_check_all(corpus, "inspect", None, tmp_path), len(corpus))


def test_nav_keeps_the_promise_on_every_damaged_log(corpus, earlier, tmp_path):
    _report(_check_all(corpus, "nav", earlier["nav"], tmp_path), len(corpus))


@pytest.mark.slow
@pytest.mark.parametrize("command", ["decode", "inspect", "nav"])
def test_the_large_corpus(bases, earlier, tmp_path, command):
    entries = damaged(bases, tmp_path / "corpus", large=True, seed=1616)
    work = tmp_path / "work"
    work.mkdir()
    _report(_check_all(entries, command, None if command == "inspect" else earlier[command], work), len(entries))
    shutil.rmtree(tmp_path / "corpus")


def test_inspect_reads_the_blocks_as_it_read_the_frames_one_by_one(corpus):
    """inspect folds a log's arrays (``TrafficStats.add_block``); fed the same frames as
    ``can.Message`` one by one, the report of every damaged log is the same, line for line."""
    from host_tools.canbus.blocks import open_log
    from host_tools.canbus.frames import LogReadError
    from host_tools.contract.dbc import load_database
    from host_tools.exceptions import CommandError, UsageError
    from host_tools.traffic.inspect import TrafficStats, format_report

    db = load_database()
    compared = 0
    for entry in corpus:
        blocks = []
        try:
            for block in open_log(entry.path):
                blocks.append(block)
        except LogReadError:
            pass
        except (CommandError, UsageError):   # a log the readers refuse (inspect says so in one line)
            continue
        by_block, by_message = TrafficStats(db), TrafficStats(db)
        for block in blocks:
            by_block.add_block(block)
            for msg in block.messages():
                by_message(msg)
        assert format_report(by_block.report(), "log") == format_report(by_message.report(), "log"), entry.name
        compared += by_block.report().frames > 0
    assert compared > len(corpus) // 2
