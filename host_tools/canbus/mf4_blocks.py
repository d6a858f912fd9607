"""ASAM MDF 4 (.mf4) logs as FrameBlocks, read column by column with asammdf.

python-can's ``MF4Reader`` asks asammdf for 1,000 records at a time and builds one
``can.Message`` per record (about 50 k frames/s here); asammdf itself returns a
channel group's records as one numpy structured array. :class:`Mf4Blocks` takes
those arrays (``MDF.get(name, group, record_offset, record_count)``,
``RECORDS_PER_READ`` at a time) and turns each into a
:class:`~host_tools.canbus.frames.FrameBlock` with numpy only, applying the very rules
of python-can 4.6's ``MF4Reader`` (``can/io/mf4.py``), so the frames are the same,
field for field:

- ``CAN_DataFrame`` groups: timestamp = the record's time + the header's start time;
  ``arbitration_id = ID & 0x1FFFFFFF``; data = the first ``DataLength`` of
  ``DataBytes``, ``dlc`` = that length; ``IDE``/``EDL``/``BRS``/``ESI`` when the
  group has them (else python-can's defaults: extended ID, classic, no BRS/ESI);
  ``Dir`` 0 or ``b"Rx"`` is received (no ``Dir``: received);
- ``CAN_ErrorFrame``: an error frame, the same fields when present (ID 0 and no data
  when absent), ``RTR`` the remote flag;
- ``CAN_RemoteFrame``: a remote frame, ``dlc`` = ``DLC``, no data.

Groups are merged by timestamp as python-can merges them (``heapq.merge``: ties go to
the earlier group). One non-empty group (what python-can's ``MF4Writer`` writes: its
error and remote groups stay empty) is read in steps of ``RECORDS_PER_READ`` records,
so memory stays flat; several are read whole and merged with a stable sort, which is
the same order when each group is in time order.

Anything the fast path does not vouch for goes to python-can's reader (the reference,
``message_blocks.MessageBlocks``): a group whose records are not in time order (when several
must be merged), a data field of another shape than fixed bytes, any exception of
asammdf or any error it logs (a damaged block). The switch can happen mid-file: the
frames already yielded are skipped in python-can's stream, which has them in the same
order, so damage is reported exactly as python-can's path reports it.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from host_tools.canbus.frames import BRS, ERROR, ESI, EXTENDED, FD, MAX_DATA_BYTES, REMOTE, RX, FrameBlock, concatenate
from host_tools.canbus.message_blocks import MessageBlocks

RECORDS_PER_READ = 200_000
ID_MASK = 0x1FFFFFFF
GROUP_KINDS = ("CAN_DataFrame", "CAN_ErrorFrame", "CAN_RemoteFrame")


class NotVouchedFor(Exception):
    """The fast path cannot promise python-can's frames here: read with python-can."""


class Mf4Blocks:
    """The FrameBlocks of one .mf4 log (see the module docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.damaged: list = []
        self.python_can_reason: str | None = None   # why python-can's reader took over, if it did

    def __iter__(self) -> Iterator[FrameBlock]:
        from host_tools.canbus.logs import describe_error, library_errors_kept, quiet_reader_finalizers

        yielded = 0
        with quiet_reader_finalizers():
            try:
                with library_errors_kept() as library_errors:
                    for block in self._columnar(library_errors):
                        yielded += len(block)
                        yield block
                return
            except Exception as exc:   # NotVouchedFor, or asammdf failed: python-can's reader says how
                self.python_can_reason = describe_error(exc)
                gc.collect()           # asammdf's half-built reader's finalizer runs here, silenced
        skip = yielded
        for block in MessageBlocks(self.path):
            if skip >= len(block):
                skip -= len(block)
                continue
            yield block.take(slice(skip, None)) if skip else block
            skip = 0

    def _columnar(self, library_errors) -> Iterator[FrameBlock]:
        from asammdf import MDF, Source
        from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT

        mdf = MDF(self.path)
        try:
            if mdf.version < "4.00":
                raise NotVouchedFor("MDF 3")
            start_s = mdf.header.start_time.timestamp()
            groups = []
            for index, group in enumerate(mdf.groups):
                channel_group = group.channel_group
                source = channel_group.acq_source
                if (not channel_group.flags & FLAG_CG_BUS_EVENT or channel_group.cycles_nr == 0 or source is None
                        or not source.source_type & Source.SOURCE_BUS or source.bus_type != Source.BUS_TYPE_CAN):
                    continue
                names = [channel.name for channel in group.channels]
                kind = next((k for k in GROUP_KINDS if k in names), None)
                if kind is not None:
                    groups.append((index, kind, channel_group.cycles_nr))
            self._check(library_errors)
            if len(groups) == 1:
                index, kind, records = groups[0]
                for offset in range(0, records, RECORDS_PER_READ):
                    signal = mdf.get(kind, index, record_offset=offset, record_count=RECORDS_PER_READ, raw=False)
                    self._check(library_errors)
                    yield _frames(kind, signal.timestamps + start_s, signal.samples)
            elif groups:
                blocks = []
                for index, kind, _ in groups:
                    signal = mdf.get(kind, index, raw=False)
                    self._check(library_errors)
                    block = _frames(kind, signal.timestamps + start_s, signal.samples)
                    if np.any(np.diff(block.timestamp_s) < 0):
                        raise NotVouchedFor("a group out of time order")
                    blocks.append(block)
                merged = concatenate(blocks)
                order = np.argsort(merged.timestamp_s, kind="stable")
                for first in range(0, len(order), RECORDS_PER_READ):
                    yield merged.take(order[first: first + RECORDS_PER_READ])
        finally:
            mdf.close()

    @staticmethod
    def _check(library_errors) -> None:
        if library_errors.first:
            raise NotVouchedFor(library_errors.first)


def _frames(kind: str, timestamp_s: np.ndarray, samples: np.ndarray) -> FrameBlock:
    """One group's records as a FrameBlock, by python-can's MF4Reader rules (module docstring)."""
    fields = samples.dtype.names or ()
    n = len(timestamp_s)

    def column(name: str):
        key = f"{kind}.{name}"
        return samples[key] if key in fields else None

    def flag(name: str, bit: np.uint8, default: bool) -> np.ndarray:
        values = column(name)
        if values is None:
            return np.full(n, bit if default else 0, np.uint8)
        return (values.astype(bool) if values.dtype.kind != "S" else values != b"").astype(np.uint8) * bit

    ids = column("ID")
    arbitration_id = (ids.astype(np.uint64) & ID_MASK).astype(np.uint32) if ids is not None else np.zeros(n, np.uint32)
    flags = flag("IDE", EXTENDED, True)
    direction = column("Dir")
    if direction is None:
        flags |= RX
    elif direction.dtype.kind == "S":
        flags |= (direction == b"Rx").astype(np.uint8) * RX
    else:
        flags |= (direction.astype(np.int64) == 0).astype(np.uint8) * RX
    if kind == "CAN_RemoteFrame":
        flags |= REMOTE
        dlc = column("DLC").astype(np.int64)
        return FrameBlock(timestamp_s, arbitration_id, flags, dlc, np.zeros(n, np.int64), np.zeros((n, 0), np.uint8))
    flags |= flag("EDL", FD, False) | flag("BRS", BRS, False) | flag("ESI", ESI, False)
    if kind == "CAN_ErrorFrame":
        flags |= ERROR | flag("RTR", REMOTE, False)
    length, data = column("DataLength"), column("DataBytes")
    if length is None or data is None:
        if kind == "CAN_DataFrame":
            raise NotVouchedFor("a data group without DataLength or DataBytes")
        return FrameBlock(timestamp_s, arbitration_id, flags, np.zeros(n, np.int64), np.zeros(n, np.int64),
                          np.zeros((n, 0), np.uint8))
    if data.dtype != np.uint8 or data.ndim != 2:
        raise NotVouchedFor(f"DataBytes of dtype {data.dtype}")
    # python-can slices data[:DataLength]: a length past the field keeps the field's bytes
    length = np.minimum(length.astype(np.int64), data.shape[1])
    width = min(int(length.max()) if n else 0, MAX_DATA_BYTES)
    payload = np.where(np.arange(width) < length[:, None], data[:, :width], 0).astype(np.uint8)
    return FrameBlock(timestamp_s, arbitration_id, flags, length.copy(), length, payload)
