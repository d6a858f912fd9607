"""IMU reassembly: the frames of one IMU format joined into complete samples on their
full sample counter, and the gap table of the samples missing (reason lost, crc or counter).

Classic: ImuClassicX/Y/Z and ImuClassicGimbal of one sample share its counter; a sample
is kept only when all four frames are present and intact. FD: ImuFd carries the whole
sample. A missing sample is never filled. Gimbal angles are unwrapped across chunks.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from host_tools.contract.layouts import MessageLayout
from host_tools.traffic.decode.counters import SYNC_WINDOW_SAMPLES

HOLD_SAMPLES = 4096           # a sample this far behind the newest one is final even if a stream stalls

IMU_FORMATS = {
    "classic": ("ImuClassicX", "ImuClassicY", "ImuClassicZ", "ImuClassicGimbal"),
    "fd": ("ImuFd",),
}
IMU_MESSAGES = IMU_FORMATS["classic"] + IMU_FORMATS["fd"]


class ImuAssembler:
    """Joins the frames of one IMU format into complete samples; records why others are missing."""

    def __init__(self, fmt: str, layouts: dict[str, MessageLayout]):
        self.fmt = fmt
        self.names = IMU_FORMATS[fmt]
        self.counter_modulus = 1 << layouts[self.names[0]].signal("Counter").length
        self.pending: dict[str, list[dict[str, np.ndarray]]] = {n: [] for n in self.names}   # tables in counter order
        self.newest = -1
        self.taken_through = -1               # every sample up to this one is final (taken or missing)
        self.partial: list[np.ndarray] = []   # counters of samples with some but not all frames
        self.crc: list[np.ndarray] = []       # counters that a CRC-failed frame probably belonged to
        self.angle_last: tuple[float, float, float, float] | None = None  # wrapped, unwrapped (outer, inner)

    def add(self, name: str, full: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        """Frames of one message, full counters increasing and newer than those added before."""
        if full.size == 0:
            return
        self.pending[name].append(dict(columns, full=full))
        self.newest = max(self.newest, int(full[-1]))

    def add_late(self, name: str, full: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        """Frames of one message delivered late (``decoder.late_frames``): each takes its place
        among the pending ones, unless its sample is final or already pending."""
        fresh = full > self.taken_through
        if not fresh.any():
            return
        table = _joined(self.pending[name] + [{k: v[fresh] for k, v in dict(columns, full=full).items()}])
        _, first = np.unique(table["full"], return_index=True)   # in counter order; the pending frame of a sample
        self.pending[name] = [{k: v[first] for k, v in table.items()}]

    def take(self, final: bool) -> list[dict[str, np.ndarray]]:
        """Complete samples that can no longer gain a frame (all when ``final``), as batches of
        IMU columns in counter order."""
        lasts = [int(segments[-1]["full"][-1]) for segments in self.pending.values() if segments]
        if not lasts:
            return []
        # a late frame (up to SYNC_WINDOW_SAMPLES behind its message's newest) still finds its sample here
        bound = self.newest if final else max(min(lasts) - SYNC_WINDOW_SAMPLES if len(lasts) == len(self.names) else -1,
                                              self.newest - HOLD_SAMPLES)
        self.taken_through = max(self.taken_through, bound)
        # first the samples up to the end of the frames held back before (a short join), then the
        # rest of the newest frames (views, no copy)
        held = [int(segments[-2]["full"][-1]) for segments in self.pending.values() if len(segments) > 1]
        cuts = [max(held), bound] if held and max(held) < bound else [bound]
        batches = [self._samples({name: self._pop_through(name, cut, cut == bound) for name in self.names})
                   for cut in cuts]
        return [columns for columns in batches if columns is not None]

    def _pop_through(self, name: str, last: int, copy_rest: bool) -> dict[str, np.ndarray]:
        """The pending frames of one message with a full counter up to ``last``, taken off;
        with ``copy_rest``, the rest of a table cut there is copied (not a view holding the chunk)."""
        taken, segments = [], self.pending[name]
        while segments:
            table = segments[0]
            n = int(np.searchsorted(table["full"], last, side="right"))
            if n == 0:
                break
            if n == table["full"].size:
                taken.append(segments.pop(0))
                continue
            taken.append({k: v[:n] for k, v in table.items()})
            segments[0] = {k: v[n:].copy() if copy_rest else v[n:] for k, v in table.items()}
            break
        return _joined(taken) if taken else {"full": np.empty(0, np.int64)}

    def _samples(self, ready: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray] | None:
        """IMU columns of the complete samples among the frames of ``ready``; the others are partial."""
        counters = [ready[n]["full"] for n in self.names]   # each strictly increasing
        complete = counters[0]
        if all(_same_counters(c, complete) for c in counters[1:]):   # every frame of every sample here
            rows = ready   # (nothing kept of them here: even an empty view would hold the chunk's counters)
        else:
            for c in counters[1:]:
                complete = np.intersect1d(complete, c, assume_unique=True)
            seen = np.unique(np.concatenate(counters))
            self.partial.append(np.setdiff1d(seen, complete, assume_unique=True))
            if complete.size == 0:
                return None
            rows = {}
            for n in self.names:
                at = np.searchsorted(ready[n]["full"], complete)
                rows[n] = {k: v[at] for k, v in ready[n].items()}
        if complete.size == 0:
            return None
        return self._columns(complete, rows)

    def _columns(self, counter: np.ndarray, rows: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        rx_time = rows[self.names[0]]["time_s"].copy()   # the latest frame's time, in the order np.max takes them
        for name in self.names[1:]:
            np.maximum(rx_time, rows[name]["time_s"], out=rx_time)
        if self.fmt == "classic":
            gimbal = rows[self.names[3]]
            per_axis = [(rows[n], "") for n in self.names[:3]]    # (table, signal name suffix) of axes X, Y, Z
        else:
            gimbal = rows["ImuFd"]
            per_axis = [(gimbal, a) for a in "XYZ"]
        first, suffix = per_axis[0]
        dtheta = np.empty((counter.size, 3), first[f"dTheta{suffix}"].dtype)
        dvel = np.empty((counter.size, 3), first[f"dVel{suffix}"].dtype)
        gyro_sat, accel_sat = np.empty((counter.size, 3), bool), np.empty((counter.size, 3), bool)
        for axis, (table, suffix) in enumerate(per_axis):
            dtheta[:, axis], dvel[:, axis] = table[f"dTheta{suffix}"], table[f"dVel{suffix}"]
            gyro_sat[:, axis], accel_sat[:, axis] = table[f"GyroSat{suffix}"], table[f"AccelSat{suffix}"]  # != 0
        outer, inner = self._unwrap_angles(gimbal["OuterAngle"], gimbal["InnerAngle"])
        return {"imu_sample_counter": counter, "imu_rx_time_s": rx_time, "imu_dtheta_rad": dtheta,
                "imu_dvel_mps": dvel, "imu_gyro_sat": gyro_sat, "imu_accel_sat": accel_sat,
                "gimbal_outer_deg": outer, "gimbal_inner_deg": inner}

    def _unwrap_angles(self, outer: np.ndarray, inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Encoder angles wrapped to [0, 360) made continuous (steps taken as the shorter way
        round), carried across chunks; the first angle stays in [0, 360)."""
        out = []
        for i, angle in enumerate((outer, inner)):
            if self.angle_last is None:
                prev_wrapped, prev_unwrapped = angle[0], angle[0]
            else:
                prev_wrapped, prev_unwrapped = self.angle_last[i], self.angle_last[2 + i]
            steps = np.empty(angle.shape)   # the steps, worked in place into the unwrapped angles
            steps[0] = angle[0] - prev_wrapped
            np.subtract(angle[1:], angle[:-1], out=steps[1:])
            steps += 180.0
            if not (steps.min() >= 0.0 and steps.max() < 360.0):   # (in [0, 360) np.mod changes nothing)
                np.mod(steps, 360.0, out=steps)
            steps -= 180.0
            np.cumsum(steps, out=steps)
            steps += prev_unwrapped
            out.append(steps)
        self.angle_last = (outer[-1], inner[-1], out[0][-1], out[1][-1])
        return out[0], out[1]


def _joined(tables: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One table of the rows of ``tables``, in order (the table itself when there is one)."""
    if len(tables) == 1:
        return tables[0]
    return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}


def _same_counters(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two strictly increasing arrays of integers are equal: at once when both run
    without a hole from the same first to the same last value (then both are that range)."""
    if a.size == b.size and a.size and a[0] == b[0] and a[-1] == b[-1] and a[-1] - a[0] == a.size - 1:
        return True
    return np.array_equal(a, b)


def _gap_rows(counters: Iterable[np.ndarray], crc: np.ndarray, partial: np.ndarray):
    """(start, length, reason) of every run of missing samples between the first and
    the last sample heard of (kept, partial or CRC-failed), one reason per run."""
    special = np.union1d(crc, partial)
    previous = None

    def missing(first: int, last: int):
        if last < first:
            return
        inside = special[(special >= first) & (special <= last)]
        cursor = first
        for k in inside.tolist():
            if k > cursor:
                yield cursor, k - cursor, "lost"
            yield k, 1, "crc" if k in crc_set else "counter"
            cursor = k + 1
        if cursor <= last:
            yield cursor, last - cursor + 1, "lost"

    crc_set = set(crc.tolist())
    for block in counters:
        if block.size == 0:
            continue
        if previous is None and special.size and special[0] < block[0]:
            previous = int(special[0]) - 1
        edges = np.concatenate([[block[0] if previous is None else previous], block])
        jumps = np.nonzero(np.diff(edges) > 1)[0]
        for j in jumps.tolist():
            yield from missing(int(edges[j]) + 1, int(edges[j + 1]) - 1)
        previous = int(block[-1])
    if previous is not None and special.size and special[-1] > previous:
        yield from missing(previous + 1, int(special[-1]))


def _merge_runs(rows):
    """Merge adjacent runs of the same reason."""
    run = None
    for start, length, reason in rows:
        if run and run[2] == reason and run[0] + run[1] == start:
            run = (run[0], run[1] + length, reason)
            continue
        if run:
            yield run
        run = (start, length, reason)
    if run:
        yield run


def gap_table(counter_blocks: Iterable[np.ndarray], imu: ImuAssembler | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if imu is None:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0, "<U7")
    crc = np.unique(np.concatenate(imu.crc)) if imu.crc else np.empty(0, np.int64)
    partial = np.unique(np.concatenate(imu.partial)) if imu.partial else np.empty(0, np.int64)
    rows = list(_merge_runs(_gap_rows(counter_blocks, crc, partial)))
    return (np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64),
            np.array([r[2] for r in rows], "<U7"))
