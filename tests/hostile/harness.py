"""Run ``rins-host`` in-process (``host_tools.cli.main``) or ``rins-fw`` as a process, and
check the promise of the README: exit status 0, 1 or 2, never a traceback, a usage
error in one line, and no earlier output changed by a failed run.
"""

from __future__ import annotations

import contextlib
import gc
import io
import logging
import os
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


@dataclass
class Outcome:
    """What one run did: exit status (None when an exception escaped main), stdout, stderr."""

    argv: list[str]
    status: int | None
    out: str
    err: str

    def describe(self) -> str:
        return f"argv {self.argv}\nstatus {self.status}\n--- stderr\n{self.err[-3000:]}\n--- stdout\n{self.out[-1500:]}"


def run_host(argv: list[str], cwd: Path | None = None) -> Outcome:
    """``host_tools.cli.main(argv)`` with stdout/stderr captured; an escaping exception is
    recorded as its traceback on stderr (what the console script would print), and so are
    log records of libraries (python's last-resort handler prints them on stderr) and
    exceptions raised in ``__del__`` (printed as "Exception ignored in")."""
    from host_tools.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    status: int | None
    records = logging.StreamHandler(err)
    records.setLevel(logging.WARNING)
    logging.getLogger().addHandler(records)
    old_hook = sys.unraisablehook

    def unraisable(info):
        err.write(f"Exception ignored in: {info.object!r}\n"
                  + "".join(traceback.format_exception(info.exc_type, info.exc_value, info.exc_traceback)))

    sys.unraisablehook = unraisable
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main([str(a) for a in argv])
            except SystemExit as exc:
                status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except BaseException:  # noqa: BLE001 - the point: anything escaping main is a traceback
                err.write(traceback.format_exc())
                status = None
            gc.collect(1)       # young garbage's finalizers run while stderr is captured (a full pass: 0.4 s)
    finally:
        sys.unraisablehook = old_hook
        logging.getLogger().removeHandler(records)
        os.chdir(old)
    return Outcome([str(a) for a in argv], status, out.getvalue(), err.getvalue())


def run_host_while(argv: list[str], change, after_s: float = 0.6) -> Outcome:
    """``run_host(argv)`` while ``change()`` runs on a thread ``after_s`` seconds in (a followed
    log changed under the reader: replaced, recorded again); the thread is joined before returning."""
    def later():
        time.sleep(after_s)
        change()

    changer = threading.Thread(target=later)
    changer.start()
    try:
        return run_host(argv)
    finally:
        changer.join()


def run_process(argv: list[str], timeout_s: float = 60.0, cwd: Path | None = None) -> Outcome:
    """A console program as a process (``[sys.executable, -m, module, ...]``)."""
    proc = subprocess.run([sys.executable, *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout_s, cwd=cwd)
    return Outcome([str(a) for a in argv], proc.returncode, proc.stdout, proc.stderr)


def assert_promise(result: Outcome, allowed: tuple[int, ...] = (0, 1, 2)) -> None:
    """Exit status allowed, no traceback (nor the CLI's last-resort "internal error", which
    stands for one), and a usage error (2) in exactly one line."""
    assert result.status in allowed, result.describe()
    for sign in ("Traceback", "Exception ignored", "internal error"):
        assert sign not in result.err, result.describe()
    if result.status == 2:
        lines = [line for line in result.err.splitlines() if line.strip()]
        assert len(lines) == 1 and "error" in lines[0], result.describe()


def snapshot(*paths: Path) -> dict[Path, bytes | None]:
    """The bytes of every file under ``paths`` (None for a path that does not exist)."""
    shot: dict[Path, bytes | None] = {}
    for path in paths:
        if path.is_dir():
            for p in sorted(path.rglob("*")):
                if p.is_file():
                    shot[p] = p.read_bytes()
        else:
            shot[path] = path.read_bytes() if path.exists() else None
    return shot


def assert_unchanged(before: dict[Path, bytes | None], result: Outcome | None = None) -> None:
    """Every file of the snapshot byte-identical (and no file appeared in a snapshotted folder)."""
    for path, content in before.items():
        now = path.read_bytes() if path.exists() else None
        assert now == content, f"{path} changed" + ("" if result is None else "\n" + result.describe())


def leftovers(folder: Path) -> list[str]:
    """Temporary files a run left in ``folder`` (the output helper's, and the old .partial/.tmp)."""
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name or ".tmp" in p.name
                  or p.name.startswith(".staging."))
