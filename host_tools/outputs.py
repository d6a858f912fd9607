"""The one way a command writes its files, so a failed run never loses an earlier result.

:class:`OutputSet` holds every file a command will write:

- each path is checked when it is added, before any work starts (``add``): its folder
  exists and is writable (proved by creating the temporary file there), it is not a
  folder, and it is none of the command's inputs;
- the command writes to ``temporary(path)`` (same folder, same suffix, so writers that
  pick a format by suffix still work), or better through ``open(path)`` (the temporary
  opened without truncating it, optionally with its size reserved: see ``open``), or into
  ``staging_dir()`` for files written by other processes;
- on a clean exit of the ``with`` block every temporary replaces its final path
  (``os.replace``, atomic on one file system); on an exception every temporary is
  removed and the final paths are untouched;
- an empty result never replaces an existing file: a zero-byte temporary is never
  committed, and over an existing file (or with ``mark_empty``) the commit refuses
  with one line and exit status 1;
- an output may supersede other files (``add(..., replaces=...)``: the earlier parts of a
  rotated log set under the same base name): they are removed when the output replaces
  its path, just before (so a crash in between never leaves a mix of the two), and kept
  whenever the output is not committed or is empty.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path

from host_tools.exceptions import CommandError, UsageError


def _file_mode(final: Path) -> int:
    """The permissions the output gets: those of the file it replaces, else what a plain
    ``open(path, "w")`` would give under the process's umask (``mkstemp`` makes 0600)."""
    try:
        return final.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


class OutputSet:
    """The outputs of one command run (see the module docstring).

    Parameters
    ----------
    inputs : iterable of path-like
        The command's input files; an output that is one of them is refused.
    """

    def __init__(self, inputs=()):
        self.inputs = [Path(p) for p in inputs if p is not None]
        self._temporary: dict[Path, Path] = {}   # final path -> temporary path
        self._empty: set[Path] = set()
        self._replaces: dict[Path, list[Path]] = {}   # final path -> the files it supersedes
        self._staging: list[tuple[Path, Path]] = []  # (staging folder, final folder)

    # -- before the work ------------------------------------------------------------
    def add(self, path: str | os.PathLike, flag: str = "-o", suffixes: tuple[str, ...] = (),
            replaces=()) -> Path:
        """Check one output path now and reserve its temporary; returns the final path.

        ``replaces``: files the output supersedes (removed when it replaces its path).
        Raises UsageError (one line naming ``flag``) when the path cannot be written.
        """
        final = Path(path)
        if suffixes and final.suffix.lower() not in suffixes:
            raise UsageError(f"{flag} {final}: must end in {' or '.join(suffixes)}")
        if final.is_dir():
            raise UsageError(f"{flag} {final}: is a folder, not a file")
        folder = final.parent
        if not folder.is_dir():
            raise UsageError(f"{flag} {final}: no such folder {folder}")
        for source in self.inputs:
            if _same_file(final, source):
                raise UsageError(f"{flag} {final}: is also an input; write the output elsewhere")
        if final in self._temporary:
            raise UsageError(f"{flag} {final}: named twice as an output")
        try:
            fd, name = tempfile.mkstemp(dir=folder, prefix=f".{final.name}.", suffix=f".partial{final.suffix}")
        except OSError as exc:
            raise UsageError(f"{flag} {final}: cannot write in {folder}: {exc.strerror or exc}") from None
        os.close(fd)
        os.chmod(name, _file_mode(final))
        self._temporary[final] = Path(name)
        self._replaces[final] = [Path(p) for p in replaces]
        return final

    def add_folder(self, folder: str | os.PathLike, flag: str = "--out") -> Path:
        """Create ``folder`` if needed and check that files can be written in it."""
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise UsageError(f"{flag} {folder}: is a file, not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe.")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise UsageError(f"{flag} {folder}: cannot write there: {exc.strerror or exc}") from None
        return folder

    def staging_dir(self, folder: str | os.PathLike) -> Path:
        """A new hidden folder inside ``folder`` (checked with ``add_folder``) whose files
        replace those of ``folder`` with the same names on commit."""
        folder = self.add_folder(folder)
        staging = Path(tempfile.mkdtemp(dir=folder, prefix=".staging."))
        self._staging.append((staging, folder))
        return staging

    # -- during the work ------------------------------------------------------------
    def temporary(self, path: str | os.PathLike) -> Path:
        """Where to write the output ``path`` (added before)."""
        return self._temporary[Path(path)]

    def open(self, path: str | os.PathLike, mode: str = "wb", size: int | None = None, **kwargs):
        """The temporary of ``path`` (added before) opened for writing, as ``open(temporary,
        mode, **kwargs)`` would (``mode`` "wb" or "w"; made again if it was removed) but
        without truncating it (the empty file ``add`` made; one written before is emptied),
        ``size`` bytes reserved first when given (the whole file's size,
        ``os.posix_fallocate``; a full disk fails here).

        Why: on ext4 (``auto_da_alloc``) truncating a file, even an empty one, makes its
        ``close()`` allocate all its delayed blocks at once (1-16 ms for 36 MB, measured), and
        replacing an existing file by one with delayed blocks does the same in ``os.replace``
        (18-30 ms); a file whose blocks were reserved has none to allocate.
        """
        if mode not in ("wb", "w"):
            raise ValueError(f"OutputSet.open: mode {mode!r}, not 'wb' or 'w'")
        fd = os.open(self._temporary[Path(path)], os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            if os.fstat(fd).st_size:
                os.ftruncate(fd, 0)
            if size:
                _reserve(fd, size)
            return os.fdopen(fd, mode, **kwargs)
        except BaseException:
            os.close(fd)
            raise

    def commit_now(self, path: str | os.PathLike) -> None:
        """Replace ``path`` by its temporary at once (a log being written: the writer goes on
        writing the same file under its final name, so a killed recorder leaves it there)."""
        final = Path(path)
        tmp = self._temporary.pop(final, None)
        if tmp is not None:
            self._replace(tmp, final)

    def _replace(self, tmp: Path, final: Path) -> None:
        for superseded in self._replaces.pop(final, ()):
            try:
                superseded.unlink()
            except FileNotFoundError:
                pass
        os.replace(tmp, final)

    def mark_empty(self, path: str | os.PathLike) -> None:
        """The result for ``path`` holds nothing: it must not replace an existing file."""
        self._empty.add(Path(path))

    # -- after the work -------------------------------------------------------------
    def commit(self) -> None:
        """Replace every final path by its temporary (refusing an empty result over a file)."""
        pending = [(final, tmp) for final, tmp in self._temporary.items()]
        pending += [(folder / p.name, p) for staging, folder in self._staging for p in sorted(staging.iterdir())
                    if p.is_file()]
        for final, tmp in pending:
            written = tmp.exists() and tmp.stat().st_size > 0
            earlier = [p for p in [final, *self._replaces.get(final, ())] if p.exists()]
            if (not written or final in self._empty) and earlier:
                self.discard()
                kept = "file is" if earlier == [final] else f"files ({len(earlier)}) are"
                raise CommandError(f"{final}: the result is empty; the earlier {kept} kept")
        for final, tmp in pending:
            if tmp.exists() and tmp.stat().st_size > 0:
                self._replace(tmp, final)
        self._temporary.clear()
        self.discard()

    def discard(self) -> None:
        """Remove every temporary and staging folder; the final paths are untouched."""
        for tmp in self._temporary.values():
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        self._temporary.clear()
        for staging, _ in self._staging:
            shutil.rmtree(staging, ignore_errors=True)
        self._staging.clear()

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def _reserve(fd: int, size: int) -> None:
    """Allocate ``size`` bytes to the file (``posix_fallocate``); a file system that cannot
    (EOPNOTSUPP, EINVAL) is left to allocate as it writes."""
    try:
        os.posix_fallocate(fd, 0, size)
    except OSError as exc:
        if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
            raise


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False
