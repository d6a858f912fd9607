"""A log rotated by ``record --rotate``: its files, their order, and reading them as one stream.

python-can's rotating logger (``can.io.logger.SizedRotatingLogger``) writes ``STEM.SUFFIX``;
at each rotation it closes that file, renames it ``STEM_<YYYY-mm-dd>T<HHMMSS>_#NNN.SUFFIX``
(the local wall time of the rotation; NNN the rotation count from 000) and starts a new
``STEM.SUFFIX``. So a set is its parts by NNN, then the base file, the newest (``log_set``).
The recorder names parts as python-can does, except that it keeps the whole stem of a
dotted base name (python-can cuts ``run.1.blf`` to ``run_..._#000.blf``, which ``run.2.blf``
would share; ``part_name``).

Read as one stream (``SetStream``; given the base name, by decode, inspect, nav and
monitor --replay), through the reader each file's format has (the vectorised ones for
.blf and .log). The damage rules are a single file's, across the set: a stretch a reader
skips inside a file is counted (its reason names the part) and reading goes on; the stream
stops, with :class:`~host_tools.canbus.frames.LogReadError` after every frame before it,
at the first of:

- a file that cannot be read to its end (a cut last file is the recorder killed; a cut
  middle file is damage after the recording, since python-can closes a part before it
  renames it);
- a part missing from the numbers (they run #000, #001, ... without a hole): named;
- two parts with one number, or a part stamped more than an hour earlier than the part
  before it (the stamps are local time: a clock set back for daylight saving is not a
  fault): the parts of two recordings, or renamed ones;
- a part whose first frame is earlier than the first frame of the part before it (the
  files' contents swapped). Only frames carrying a date are compared (after 1990): a .blf of
  frames without one restarts its clock in every file.

- the base file missing while parts are there (a recorder killed between python-can's
  rename and its next file): the parts are read.

A part missing after the last one present cannot be told from the names (the base file
follows the last part whatever its number). ``FollowedSet`` reads a set still being
recorded (``decode --follow``).
"""

from __future__ import annotations

import datetime
import re
import stat
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from host_tools.canbus.formats import check_content, read_suffix
from host_tools.canbus.frames import Damage, LogReadError
from host_tools.exceptions import no_such_file

_ROTATED = re.compile(r"_(\d{4}-\d{2}-\d{2}T\d{6})_#(\d+)$")
DATED_S = 631152000.0    # 1990-01-01 in Unix time: python-can's BLF writer's test for a date
STAMP_SLACK_S = 3600.0   # a part's local-time stamp may go back this much (daylight saving ends)


def _stamp_s(stamp: str) -> float | None:
    """A part's stamp (``YYYY-mm-ddTHHMMSS``, naive local time) as seconds, for comparing stamps;
    None when it is no date (then the file is no part python-can named)."""
    try:
        when = datetime.datetime.strptime(stamp, "%Y-%m-%dT%H%M%S")
    except ValueError:
        return None
    return when.replace(tzinfo=datetime.timezone.utc).timestamp()


def _split(path: Path) -> tuple[str, str]:
    """(stem, suffix) of a log path: the last suffix is the format's."""
    suffix = path.suffix
    return path.name[: len(path.name) - len(suffix)], suffix


def part_name(base: str | Path, python_can_name: str | Path) -> str:
    """The name of a rotated part of ``base``: python-can's default name (``python_can_name``,
    ``STEM_<date>T<time>_#NNN.SUFFIX``) with the whole stem of ``base`` kept."""
    base, default = Path(base), Path(python_can_name)
    match = re.search(r"_(\d{4}-\d{2}-\d{2}T\d{6})_#(\d+)", default.name)
    stem, suffix = _split(base)
    return str(base.with_name(f"{stem}_{match.group(1)}_#{match.group(2)}{suffix}"))


def _parts(path: Path) -> list[tuple[int, str, Path]]:
    """(number, stamp, path) of every rotated part of the base ``path`` on disk, by number then stamp."""
    stem, suffix = _split(path)
    found = []
    for candidate in path.parent.glob(f"{glob_escape(stem)}_*{glob_escape(suffix)}"):
        cstem, _ = _split(candidate)
        match = _ROTATED.search(cstem)
        if match and cstem[: match.start()] == stem and _stamp_s(match.group(1)) is not None \
                and candidate.is_file():
            found.append((int(match.group(2)), match.group(1), candidate))
    return sorted(found, key=lambda p: (p[0], p[1]))


def glob_escape(text: str) -> str:
    """``text`` as a literal in a glob pattern."""
    return re.sub(r"([*?\[])", r"[\1]", text)


def log_set(path: str | Path) -> list[Path]:
    """The files of the log ``path`` in order: its rotated parts by number, then ``path``
    itself; just ``[path]`` when it was never rotated."""
    path = Path(path)
    return [p for _, _, p in _parts(path)] + [path]


def earlier_parts(path: str | Path) -> list[Path]:
    """The rotated parts on disk that belong to the base ``path`` (what a new log there replaces)."""
    return [p for _, _, p in _parts(Path(path))]


def set_files(path: str | Path) -> tuple[list[Path], str | None]:
    """The files of the set ``path`` to read in order, and why the stream stops after them
    (None when the set is whole): a missing number, a number twice, stamps out of order."""
    path = Path(path)
    stem, suffix = _split(path)
    parts = _parts(path)
    files: list[Path] = []
    for k, (number, stamp, part) in enumerate(parts):
        if number != k:
            if k < number:
                after = f" after {parts[k - 1][2].name}" if k else ""
                missing = f"#{k:03}" if number == k + 1 else f"#{k:03}..#{number - 1:03}"
                other = sorted(p.name for p in path.parent.glob(f"{glob_escape(stem)}_*_#{k:03}.*")
                               if p.suffix.lower() != suffix.lower())
                also = f"; {other[0]} is there, another format" if other else ""
                return files, f"part {missing} of the set is missing{after} (before {part.name}){also}"
            return files, (f"two parts numbered #{number:03} ({parts[k - 1][2].name}, {part.name}): "
                           "parts of two recordings")
        if k and _stamp_s(stamp) < _stamp_s(parts[k - 1][1]) - STAMP_SLACK_S:
            return files, (f"{part.name} is stamped before {parts[k - 1][2].name}: "
                           "renamed parts, or parts of two recordings")
        files.append(part)
    return files + [path], None


def check_log(path: str | Path) -> tuple[list[Path], str | None]:
    """``set_files`` of a log about to be read, after the checks every reader makes first:
    the suffix is a format python-can reads, the file exists, and no file of the set holds
    another format than the suffix says. UsageError (one line) otherwise.

    A set whose base file is missing while its parts are there (a recorder killed between
    renaming the base and starting the next one, or a base removed) is read up to its last
    part, and the missing base is the problem that ends the stream.
    """
    path = Path(path)
    suffix = read_suffix(path)
    try:                 # one look at the base: a recorder may rotate it (rename, then a new file) meanwhile
        mode = path.stat().st_mode
    except OSError:      # not there (or a name that cannot be looked at)
        mode = None
    if mode is None or not stat.S_ISREG(mode):
        if mode is not None or not (path.parent.is_dir() and earlier_parts(path)):
            raise no_such_file(path, "log file")
        files, problem = set_files(path)
        files = [f for f in files if f != path]
        problem = problem or _missing_base(path, files)
    else:
        files, problem = set_files(path)
    for file in files:
        try:
            check_content(file, suffix)   # another format under this suffix: one line, not a parse
        except FileNotFoundError:         # the base, renamed this moment by a recorder rotating it
            pass
    return files, problem


def _missing_base(base: Path, parts: list[Path]) -> str:
    return (f"{base.name}, the set's last file, is missing (a recorder killed as it rotated, or the "
            f"file removed): read up to {parts[-1].name}")


def shift(damage: Damage, frames_before: int, part: Path, base: Path) -> Damage:
    """A damaged stretch of one file as a stretch of the set's stream."""
    where = "" if part == base else f"{part.name}: "
    return Damage(damage.byte_offset, damage.frame_index + frames_before, damage.what, where + damage.reason)


class SetStream:
    """The items (FrameBlocks or python-can messages) of the files of a set as one stream,
    with the damage and stop rules of the module docstring.

    ``files``/``problem``: as :func:`set_files` gives them; ``open_file(path)``: an iterable of
    the items of one file, with a ``damaged`` list when it skips damage; ``measure(item)``:
    (frames, first timestamp, last timestamp) of an item.
    """

    def __init__(self, base: Path, files: list[Path], problem: str | None,
                 open_file: Callable[[Path], Iterable], measure: Callable):
        self.base, self.files, self.problem = Path(base), files, problem
        self.open_file, self.measure = open_file, measure
        self.damaged: list[Damage] = []
        self.frames = 0
        self.last_time_s: float | None = None
        self._first_s: float | None = None   # the first frame's time of the file before

    def __iter__(self) -> Iterator:
        for part in self.files:
            yield from self.read_file(part)
        if self.problem:
            raise LogReadError(self.frames, self.last_time_s, self.problem)

    def read_file(self, part: Path, reader: Iterable | None = None) -> Iterator:
        """The items of one file of the set (``reader``: already opened on it)."""
        reader = self.open_file(part) if reader is None else reader
        items = iter(reader)
        before, first, problem = self.frames, True, None
        try:
            for item in items:
                n, t_first, t_last = self.measure(item)
                if not n:
                    continue
                if first:
                    first, problem = False, self._order_problem(part, t_first)
                    if problem:
                        break
                self.frames += n
                self.last_time_s = t_last
                yield item
        except LogReadError as exc:
            where = "" if part == self.base else f"{part.name}: "
            raise LogReadError(self.frames, self.last_time_s, where + exc.reason) from None
        finally:
            getattr(items, "close", lambda: None)()
            self.damaged += [shift(d, before, part, self.base) for d in getattr(reader, "damaged", ())]
        if problem:
            raise LogReadError(self.frames, self.last_time_s, problem)

    def _order_problem(self, part: Path, t_first: float) -> str | None:
        """Why ``part``, whose first frame is at ``t_first``, cannot follow the file before it."""
        earlier, self._first_s = self._first_s, t_first
        if earlier is not None and DATED_S <= t_first < earlier:
            name = part.name if part != self.base else f"{part.name} (the base file)"
            return (f"{name} starts (t={t_first:.6f} s) before the part before it does (t={earlier:.6f} s): "
                    "the files of the set are out of order")
        return None


class FollowedSet:
    """A set still being recorded, read block by block as it grows and rotates (``decode --follow``).

    The parts on disk are read first, by number; then the base file is followed (``Follow``)
    until it stops growing for the idle time, or until the recorder rotates it: python-can
    closes the file before it renames it, so once the base name holds another file, the one
    being read is whole; it is read to its end, and reading goes on with the next part (a
    recorder that rotated more than once meanwhile left them on disk) and then the new base.
    The file being followed is told by its inode: the reader opens the base by name, and a
    rotation between the look and the open is caught (the base's inode at the first block or
    wait is not the one looked at) and the file read again from the name it now has.

    A ``.blf`` base is opened once it holds more than its header: python-can writes the start
    time into the header only at ``stop()``; the recorder writes it at the first frame of every
    file (``LogRecorder``), so the frames of a followed file get the times they keep. Damage
    and stop rules: ``SetStream``'s.
    """

    def __init__(self, base: Path, reader: Callable, follow, measure: Callable, header_bytes: int = 0):
        self.base, self.reader, self.follow = Path(base), reader, follow
        self.header_bytes = header_bytes     # a file no longer than this holds no frame yet
        self.stream = SetStream(self.base, [], None, reader, measure)

    @property
    def damaged(self) -> list[Damage]:
        return self.stream.damaged

    def __iter__(self) -> Iterator:
        number = 0            # the next part to read
        while True:
            inode = self._base_inode()          # first: a rotation after it shows in the listing
            files, problem = set_files(self.base)
            parts = [f for f in files if f != self.base]
            if number < len(parts):
                yield from self.stream.read_file(parts[number])
                self.follow.grew()              # the recording went on (reading parts is no idle time)
                number += 1
                continue
            if problem:
                raise LogReadError(self.stream.frames, self.stream.last_time_s, problem)
            if inode is None:                   # no base with frames yet
                if self.follow.wait():
                    continue
                if parts and not self.base.exists():
                    raise LogReadError(self.stream.frames, self.stream.last_time_s, _missing_base(self.base, parts))
                return
            watch = _BaseWatch(self.follow, self.base, inode)
            reader = _Checked(self.reader(self.base, follow=watch), watch)
            try:
                yield from self.stream.read_file(self.base, reader)
            except _Moved:
                continue      # rotated before the reader opened it: the file has its part name now
            if not watch.rotated:
                return        # the recording ended (idle) or Ctrl-C / SIGTERM
            number = self._number_of(inode, number)

    def _base_inode(self) -> int | None:
        """The inode of the base when it holds frames (None: not there, between python-can's
        rename and its next file, or only a header so far)."""
        try:
            stat = self.base.stat()
        except FileNotFoundError:
            return None
        return stat.st_ino if stat.st_size > self.header_bytes else None

    def _number_of(self, inode: int, expected: int) -> int:
        """The number after the part the followed file became."""
        for number, _, part in _parts(self.base):
            try:
                if part.stat().st_ino == inode:
                    return number + 1
            except FileNotFoundError:
                pass
        raise LogReadError(self.stream.frames, self.stream.last_time_s,
                           f"{self.base.name} now holds another file, and the one followed is no part "
                           f"#{expected:03} of the set (replaced by a new recording, or moved away)")


class _Moved(Exception):
    """The base was rotated between the look at its inode and the reader's open."""


class _BaseWatch:
    """The ``Follow`` a reader of the base file gets: the session's (idle time, Ctrl-C), and the end
    of the file once the recorder has rotated it (see FollowedSet)."""

    def __init__(self, follow, base: Path, inode: int):
        self.follow, self.base, self.inode = follow, base, inode
        self.stop = follow.stop
        self.confirmed = False     # the reader has the file of ``inode``
        self.moved = False         # it may have another: read nothing of it
        self.rotated = False

    def _current(self) -> int | None:
        try:
            return self.base.stat().st_ino
        except FileNotFoundError:
            return None

    def confirm(self) -> bool:
        """After the reader opened the base (its first block or wait): is it the file looked at?"""
        if not self.confirmed and not self.moved:
            self.confirmed = self._current() == self.inode
            self.moved = not self.confirmed
        return self.confirmed

    def grew(self) -> None:
        self.follow.grew()

    def wait(self) -> bool:
        if not self.confirm():
            return False
        if self.rotated:
            return False       # looked once more after the rotation: that was the end of the file
        if self._current() != self.inode:
            self.rotated = True
            self.follow.grew()
            return True
        return self.follow.wait()


class _Checked:
    """A reader of the base whose items pass only once ``watch`` confirms it reads the file looked at."""

    def __init__(self, reader, watch: _BaseWatch):
        self.reader, self.watch = reader, watch

    @property
    def damaged(self):
        return [] if self.watch.moved else getattr(self.reader, "damaged", [])

    def __iter__(self):
        items = iter(self.reader)
        try:
            for item in items:
                if not self.watch.confirm():
                    raise _Moved
                yield item
        except LogReadError:
            if self.watch.moved:
                raise _Moved from None
            raise
        except FileNotFoundError:      # opened between python-can's rename and its next file
            if self.watch.confirmed:
                raise
            self.watch.moved = True
            raise _Moved from None
        finally:
            getattr(items, "close", lambda: None)()
        if self.watch.moved:
            raise _Moved
