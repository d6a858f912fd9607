"""Recording and reading CAN logs, through python-can's own writers and readers only.

Formats (python-can 4.6.1, measured round trip of classic and FD frames):

- ``.asc`` (Vector ASCII), ``.blf`` (Vector binary), ``.log`` (candump -L): every
  field kept (ID, data, FD and bit-rate-switch flags, timestamps; .asc and .blf give
  timestamps relative to the start of the measurement);
- ``.csv``: ID, data and timestamps kept, the FD flags lost (a 48-byte frame reads
  back as a 48-byte frame, so decoding is unaffected);
- ``.mf4`` (ASAM MDF 4), when asammdf is importable (``pip install -e '.[mf4]'``).

Read only (``read_log``: ``decode``, ``inspect``, ``nav`` and ``monitor --replay`` take
every format python-can reads, ``READ_SUFFIXES``; ``record`` and ``run`` do not write
these, since python-can's writers lose data there, see ``FORMAT_LOSSES``):

- ``.trc`` (PEAK): python-can's TRCWriter drops CAN FD frames (``can.logconvert`` to
  .trc leaves no ImuFd) and remote frames; the reader keeps what the file has;
- ``.db`` (SQLite): the FD and bit-rate-switch flags are lost (lengths are kept);
- ``.asc.gz .csv.gz .log.gz .trc.gz``: the text formats gzip-compressed (a cut last
  line cannot be told from the end there).

Rotation (``record --rotate SIZE|TIME``): python-can's rotating loggers
(``can.io.logger.SizedRotatingLogger``; ``TimedRotatingLogger`` below is the same class
rolled over by time), which rename the file written so far to
``STEM_<date>T<time>_#NNN.SUFFIX`` and go on in ``STEM.SUFFIX``. ``read_log`` of
``STEM.SUFFIX`` reads the whole set as one stream: the rotated files by their number
``#NNN``, then the base file (``log_set``).

Crash safety of :class:`LogRecorder` (the log is written as frames arrive and
flushed to the operating system at least every ``flush_interval_s``):

- text formats (.asc, .log, .csv): every frame is one line; a flush pushes the
  file buffer out. A killed recorder leaves every line up to the last flush, and
  at most one cut line, which :func:`read_log` reports instead of yielding;
- .blf: python-can's BLFWriter keeps frames in a compression buffer until 128 KiB
  have gathered and rewrites the file header only at ``stop()``. The recorder calls
  the writer's ``_flush()`` (it writes the buffer out as one complete log container)
  on every flush; BLFReader reads containers until end of file and ignores the
  stale header, so a killed recorder's BLF reads back up to the last flush. A
  container cut short by the kill is reported by :func:`read_log`;
- .mf4: NOT crash-safe. asammdf holds the measurement and writes the file only at
  ``stop()``; a killed recorder leaves an empty file (see ``CRASH_SAFE_SUFFIXES``).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import re
import struct
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import can
from can.io.blf import FILE_HEADER_STRUCT, OBJ_HEADER_BASE_STRUCT, BLFWriter
from can.io.logger import BaseRotatingLogger, SizedRotatingLogger

from host_tools.canbus.formats import (
    CRASH_SAFE_SUFFIXES,
    ROTATING_SUFFIXES,
    TEXT_SUFFIXES,
    check_content,
    log_suffix,
    read_suffix,
)
from host_tools.canbus.frames import LogReadError
from host_tools.canbus.rotated import SetStream, check_log
from host_tools.durations import parse_duration_s
from host_tools.exceptions import UsageError


def parse_rotation(text: str) -> tuple[str, float]:
    """``--rotate``: ("size", bytes) from ``10MB``, ``500kB``, ``2MiB``, ``1GB``; ("time", s) from a
    duration (``30s``, ``10m``, ``1h``); UsageError otherwise (a bare number is ambiguous)."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kKMG]i?B|B)\s*", str(text))
    if match:
        scale = {"B": 1, "kB": 1e3, "KB": 1e3, "MB": 1e6, "GB": 1e9, "KiB": 1024, "kiB": 1024,
                 "MiB": 1024**2, "GiB": 1024**3}[match.group(2)]
        size = float(match.group(1)) * scale
        if size < 1:
            raise UsageError(f"--rotate {text!r}: must be at least 1 byte")
        return "size", size
    if re.fullmatch(r"\s*[0-9]*\.?[0-9]+\s*", str(text)):
        raise UsageError(f"--rotate {text!r}: give a unit, a size (10MB, 500kB) or a time (30s, 10m, 1h)")
    try:
        return "time", parse_duration_s(text, "--rotate")
    except UsageError:
        raise UsageError(f"--rotate {text!r}: a size (10MB, 500kB, 2MiB) or a time (30s, 10m, 1h)") from None


class TimedRotatingLogger(SizedRotatingLogger):
    """python-can's rotating logger, rolled over every ``interval_s`` of the frames' timestamps
    (the size limit off); names and formats as ``SizedRotatingLogger``'s."""

    def __init__(self, base_filename, interval_s: float, **kwargs):
        super().__init__(base_filename, max_bytes=0, **kwargs)
        self.interval_s = interval_s
        self._opened_s: float | None = None

    def should_rollover(self, msg: can.Message) -> bool:
        if self._opened_s is None:
            self._opened_s = msg.timestamp
        return msg.timestamp - self._opened_s >= self.interval_s

    def do_rollover(self) -> None:
        super().do_rollover()
        self._opened_s = None



class LogRecorder(can.Listener):
    """A python-can listener that writes every frame to a log, crash-safe (see the module doc).

    Frames are written as they arrive; a background thread flushes the writer at
    least every ``flush_interval_s`` seconds. Safe to use from a ``can.Notifier``:
    ``on_error`` keeps the notifier alive and remembers the error in ``errors``.
    """

    def __init__(self, path: str | Path, flush_interval_s: float = 1.0, on_first_frame=None,
                 name: str | Path | None = None, rotate: tuple[str, float] | None = None):
        self.path = Path(path)
        self.suffix = log_suffix(self.path)
        self.name = Path(name) if name is not None else self.path   # what to call it (a temporary's final path)
        self._on_first_frame = on_first_frame   # called once, after the first frame is written
        self.crash_safe = self.suffix in CRASH_SAFE_SUFFIXES
        if rotate is not None and self.suffix not in ROTATING_SUFFIXES:
            raise UsageError(f"{self.path}: python-can rotates {', '.join(ROTATING_SUFFIXES)} logs, not {self.suffix}")
        try:
            if rotate is None:
                self._writer = can.Logger(self.path)
            elif rotate[0] == "size":
                self._writer = SizedRotatingLogger(self.path, max_bytes=int(rotate[1]))
            else:
                self._writer = TimedRotatingLogger(self.path, interval_s=rotate[1])
        except OSError as exc:
            raise UsageError(f"{self.path}: cannot write the log: {exc.strerror or exc}") from None
        except (ImportError, NotImplementedError) as exc:  # python-can's mf4 writer without a working asammdf
            raise UsageError(f"{self.path}: python-can cannot write {self.suffix} here: {exc}") from None
        self.frames_written = 0
        self.errors: list[BaseException] = []
        self._lock = threading.Lock()
        self._stopped = False
        self._stop_flushing = threading.Event()
        self._flush_interval_s = flush_interval_s
        self._flush_writer()  # the file header is in the file before the first frame
        self._flusher = threading.Thread(target=self._flush_loop, name=f"flush {self.path.name}", daemon=True)
        self._flusher.start()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if self._stopped:
                return
            self._writer.on_message_received(msg)
            self.frames_written += 1
            if self._on_first_frame is not None:
                first, self._on_first_frame = self._on_first_frame, None
                first()

    def on_error(self, exc: Exception) -> None:
        """Called by the Notifier when a bus or listener raised: keep recording, remember it."""
        self.errors.append(exc)

    def flush(self) -> None:
        """Push everything received so far to the operating system, then to the disk.

        The fsync runs outside the lock, so a slow disk never holds up ``on_message_received``
        (a process killed after the OS has the data loses nothing; fsync guards power loss).
        """
        with self._lock:
            if self._stopped:
                return
            fd = self._flush_writer()
        if fd is not None:
            try:
                os.fsync(fd)
            except OSError:  # closed by a concurrent stop(), which has flushed everything itself
                pass

    @property
    def rotations(self) -> int:
        """How many times the log was rotated (0 without --rotate)."""
        return getattr(self._writer, "rollover_count", 0)

    def _flush_writer(self) -> int | None:
        """Write the writer's buffers to the OS; the file descriptor to fsync, if any."""
        writer = self._writer.writer if isinstance(self._writer, BaseRotatingLogger) else self._writer
        if isinstance(writer, BLFWriter):
            writer._flush()  # writes the pending frames as one complete container
        file = getattr(writer, "file", None)
        if not self.crash_safe or file is None or file.closed:
            return None
        file.flush()
        return file.fileno()

    def _flush_loop(self) -> None:
        while not self._stop_flushing.wait(self._flush_interval_s):
            self.flush()

    def stop(self) -> None:
        """Stop the flusher, write everything and close the log (idempotent)."""
        self._stop_flushing.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
            self._writer.stop()

    def __enter__(self) -> LogRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()


def _blf_tail_problem(path: Path) -> str | None:
    """Walk the BLF object headers (no decompression); say where the chain breaks, if it does."""
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(FILE_HEADER_STRUCT.size)
        if len(head) < FILE_HEADER_STRUCT.size:
            return None  # BLFReader itself fails on this; its message is clearer
        pos = FILE_HEADER_STRUCT.unpack(head)[1]
        while pos < size:
            f.seek(pos)
            base = f.read(OBJ_HEADER_BASE_STRUCT.size)
            if len(base) < OBJ_HEADER_BASE_STRUCT.size:
                return f"BLF object header at byte {pos} cut short (recorder killed or file truncated)"
            signature, _, _, obj_size, _ = OBJ_HEADER_BASE_STRUCT.unpack(base)
            if signature != b"LOBJ" or obj_size < OBJ_HEADER_BASE_STRUCT.size:
                return f"no BLF object at byte {pos} (corrupt file)"
            end = pos + obj_size + obj_size % 4
            if end > size:
                return f"BLF container at byte {pos} cut short (recorder killed or file truncated)"
            pos = end
    return None


def read_log(path: str | Path, whole_set: bool = True) -> Iterator[can.Message]:
    """Yield the frames of a log through python-can's LogReader, in file order; a rotated
    log is read as one stream, its files in order (``rotated.SetStream``; ``whole_set=False``:
    the file ``path`` alone).

    On a truncated or corrupt log it yields every frame it can read, then raises
    :class:`LogReadError` (frame index in the whole stream, time of the last good frame,
    reason). A missing file or an unsupported suffix raises UsageError.
    """
    path = Path(path)
    if whole_set:
        files, problem = check_log(path)
    elif not path.is_file():
        raise UsageError(f"{path}: no such log file")
    else:
        files, problem = [path], None
    yield from SetStream(path, files, problem, _read_one, lambda msg: (1, msg.timestamp, msg.timestamp))


def _read_one(path: Path) -> Iterator[can.Message]:
    """One file of a log (see read_log)."""
    suffix = read_suffix(path)
    tail_problem = None
    if suffix in TEXT_SUFFIXES and path.stat().st_size:
        with path.open("rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                tail_problem = "last line cut short (recorder killed or file truncated)"
    elif suffix == ".blf":
        tail_problem = _blf_tail_problem(path)

    check_content(path, suffix)
    count = 0
    last_time_s = None
    failure = None
    library_errors = LibraryErrors()
    with quiet_reader_finalizers():
        try:
            reader = can.LogReader(path)
        except OSError as exc:
            library_errors.close()
            raise UsageError(f"{path}: cannot read the log: {exc.strerror or exc}") from None
        except Exception as exc:  # any failure of a third-party parser means a corrupt log
            failure = describe_error(exc)
        if failure is not None and suffix == ".mf4":
            gc.collect()            # asammdf's half-built reader's finalizer runs here, silenced
    if failure is not None:
        library_errors.close()
        raise LogReadError(0, None, failure)
    frames = iter(reader)
    pending = None  # held back one frame: a cut last line must not be yielded
    try:
        while True:
            try:
                msg = next(frames)
            except StopIteration:
                break
            except Exception as exc:
                if pending is not None:
                    yield pending
                    count, last_time_s = count + 1, pending.timestamp
                also = f"; the file's {tail_problem}" if tail_problem else ""
                raise LogReadError(count, last_time_s, describe_error(exc) + also) from None
            if pending is not None:
                yield pending
                count, last_time_s = count + 1, pending.timestamp
            pending = msg
    finally:
        library_errors.close()
        with quiet_reader_finalizers():
            reader.stop()
    if pending is not None and library_errors.first:
        yield pending
        count, last_time_s, pending = count + 1, pending.timestamp, None
    if library_errors.first:
        raise LogReadError(count, last_time_s, f"the reader skipped a damaged part: {library_errors.first}")
    if pending is not None:
        if suffix in TEXT_SUFFIXES and tail_problem:
            raise LogReadError(count, last_time_s, tail_problem)
        yield pending
        count, last_time_s = count + 1, pending.timestamp
    if tail_problem:
        raise LogReadError(count, last_time_s, tail_problem)


class LibraryErrors(logging.Handler):
    """Errors a reader library logs instead of raising (asammdf on a damaged block), kept
    here instead of printed with a traceback by logging's last resort."""

    LOGGERS = ("asammdf",)

    def __init__(self):
        super().__init__(logging.ERROR)
        self.first: str | None = None
        self._saved = []
        for name in self.LOGGERS:
            logger = logging.getLogger(name)
            self._saved.append((logger, logger.propagate))
            logger.addHandler(self)
            logger.propagate = False

    def emit(self, record: logging.LogRecord) -> None:
        if self.first is None:
            self.first = record.getMessage().splitlines()[0]

    def close(self) -> None:
        for logger, propagate in self._saved:
            logger.removeHandler(self)
            logger.propagate = propagate
        self._saved = []
        super().close()


@contextlib.contextmanager
def library_errors_kept():
    """A :class:`LibraryErrors` for the duration of the block (its ``first`` says what was logged)."""
    errors = LibraryErrors()
    try:
        yield errors
    finally:
        errors.close()


@contextlib.contextmanager
def quiet_reader_finalizers():
    """Silence the "Exception ignored in ...__del__" of a reader library's half-built objects
    (asammdf's MDF4 on a truncated file) while the block runs; other objects keep the hook."""
    previous = sys.unraisablehook

    def hook(info):
        module = getattr(info.object, "__module__", None) or type(info.object).__module__
        if not str(module).startswith("asammdf"):
            previous(info)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


def describe_error(exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    if isinstance(exc, struct.error | UnicodeDecodeError):
        return f"unreadable record ({type(exc).__name__}: {text})"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
