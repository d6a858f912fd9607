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

Rotation (``record --rotate SIZE|TIME``): python-can's rotating logger
(:class:`RotatingLogger`, a ``can.io.logger.SizedRotatingLogger`` rolled over by size or
by the frames' timestamps), which renames the file written so far to
``STEM_<date>T<time>_#NNN.SUFFIX`` and goes on in ``STEM.SUFFIX``. ``read_log`` of
``STEM.SUFFIX`` reads the whole set as one stream (``host_tools.canbus.rotated``).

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
import errno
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
from host_tools.canbus.rotated import SetStream, check_log, part_name
from host_tools.durations import parse_duration_s
from host_tools.exceptions import UsageError, no_such_file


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


class RotatingLogger(SizedRotatingLogger):
    """python-can's rotating logger, rolled over after ``max_bytes`` of file or every
    ``interval_s`` of the frames' timestamps, never before a file holds a frame (so no part is
    empty: python-can would roll a 1-byte limit over on the header alone).

    ``name``: the set's final base name, after which parts are named (``rotated.part_name``:
    python-can's names, the whole stem kept) while the first file is still written under a
    temporary ``base_filename`` (``LogRecorder`` moves the logger onto ``name`` at the first frame).
    """

    def __init__(self, base_filename, name, max_bytes: int = 0, interval_s: float | None = None):
        super().__init__(base_filename, max_bytes=max_bytes)
        self.interval_s = interval_s
        self.namer = lambda default: part_name(name, default)
        self._opened_s: float | None = None     # the first frame's time in the current file
        self._frames_in_file = 0

    def should_rollover(self, msg: can.Message) -> bool:
        if not self._frames_in_file:
            return False
        if self.interval_s is None:
            return super().should_rollover(msg)
        return msg.timestamp - self._opened_s >= self.interval_s

    def on_message_received(self, msg: can.Message) -> None:
        super().on_message_received(msg)
        if not self._frames_in_file:
            self._opened_s = msg.timestamp
        self._frames_in_file += 1

    def do_rollover(self) -> None:
        super().do_rollover()
        self._frames_in_file = 0


class LogRecorder(can.Listener):
    """A python-can listener that writes every frame to a log, crash-safe (see the module doc).

    Frames are written as they arrive; a background thread flushes the writer at
    least every ``flush_interval_s`` seconds. Safe to use from a ``can.Notifier``:
    ``on_error`` keeps the notifier alive and remembers the error in ``errors``.
    A failed write (a full disk, a file-size limit) ends the recording: ``write_error``
    holds it, later frames are dropped, the log keeps what was written before.

    ``name``: the log's final path when ``path`` is a temporary; ``on_first_frame`` is then
    called after the first frame is written and must move ``path`` to ``name`` (a rotating
    recorder goes on, and rotates, under ``name``). ``rotate``: ("size", bytes) or ("time", s),
    python-can's rotating logger (:class:`RotatingLogger`).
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
            else:
                size, interval = (int(rotate[1]), None) if rotate[0] == "size" else (0, rotate[1])
                self._writer = RotatingLogger(self.path, self.name, max_bytes=size, interval_s=interval)
        except OSError as exc:
            raise UsageError(f"{self.path}: cannot write the log: {exc.strerror or exc}") from None
        except (ImportError, NotImplementedError) as exc:  # python-can's mf4 writer without a working asammdf
            raise UsageError(f"{self.path}: python-can cannot write {self.suffix} here: {exc}") from None
        self.frames_written = 0
        self.errors: list[BaseException] = []
        self.write_error: OSError | None = None
        self._lock = threading.Lock()
        self._stopped = False
        self._stamped = None       # the BLF writer whose header has its start time
        self._stop_flushing = threading.Event()
        self._flush_interval_s = flush_interval_s
        self._guarded(self._flush_writer)  # the file header is in the file before the first frame
        self._flusher = threading.Thread(target=self._flush_loop, name=f"flush {self.path.name}", daemon=True)
        self._flusher.start()

    @property
    def current(self):
        """The python-can writer of the file being written."""
        return self._writer.writer if isinstance(self._writer, BaseRotatingLogger) else self._writer

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if self._stopped or self.write_error is not None:
                return
            if not self._guarded(self._write, msg):
                return
            self.frames_written += 1
            if self._on_first_frame is not None:
                first, self._on_first_frame = self._on_first_frame, None
                first()
                if isinstance(self._writer, RotatingLogger):
                    self._writer.base_filename = os.path.abspath(self.name)   # rotate under the final name

    def _write(self, msg: can.Message) -> None:
        self._writer.on_message_received(msg)
        writer = self.current
        if isinstance(writer, BLFWriter) and writer is not self._stamped:
            # python-can writes the BLF header's start time only at stop(); a reader of the file
            # in progress (decode --follow, a killed recorder's log) needs it to give the frames
            # the times they will have once the file is closed
            self._stamped = writer
            end = writer.file.tell()
            writer.file.seek(0)
            writer._write_header(end)  # noqa: SLF001 - python-can's own header writer
            writer.file.seek(end)

    def _guarded(self, action, *args) -> bool:
        """Run a write; a failed one (OSError: disk full, file-size limit) ends the recording."""
        try:
            action(*args)
            return True
        except OSError as exc:
            if self.write_error is None:
                self.write_error = exc
            return False

    def on_error(self, exc: Exception) -> None:
        """Called by the Notifier when a bus or listener raised: keep recording, remember it."""
        self.errors.append(exc)

    def flush(self) -> None:
        """Push everything received so far to the operating system, then to the disk.

        The fsync runs outside the lock, so a slow disk never holds up ``on_message_received``
        (a process killed after the OS has the data loses nothing; fsync guards power loss).
        """
        with self._lock:
            if self._stopped or self.write_error is not None:
                return
            fds: list[int | None] = []
            if not self._guarded(lambda: fds.append(self._flush_writer())):
                return
        if fds[0] is not None:
            try:
                os.fsync(fds[0])
            except OSError as exc:
                if exc.errno != errno.EBADF and self.write_error is None:   # EBADF: closed by a
                    self.write_error = exc       # concurrent stop(), which has flushed everything itself

    @property
    def rotations(self) -> int:
        """How many times the log was rotated (0 without --rotate)."""
        return getattr(self._writer, "rollover_count", 0)

    def _flush_writer(self) -> int | None:
        """Write the writer's buffers to the OS; the file descriptor to fsync, if any."""
        writer = self.current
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
            if not self._guarded(self._writer.stop):
                _close_quietly(self.current)

    def __enter__(self) -> LogRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()


def _close_quietly(writer) -> None:
    """Close a writer whose last write failed (its buffer cannot be written either)."""
    file = getattr(writer, "file", None)
    if file is None:
        return
    try:
        file.close()
    except OSError:
        try:
            os.close(file.fileno())
        except (OSError, ValueError):
            pass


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
        raise no_such_file(path, "log file")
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
