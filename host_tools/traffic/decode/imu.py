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
        self.pending: dict[str, dict[str, np.ndarray]] = {n: {} for n in self.names}
        self.newest = -1
        self.partial: list[np.ndarray] = []   # counters of samples with some but not all frames
        self.crc: list[np.ndarray] = []       # counters that a CRC-failed frame probably belonged to
        self.angle_last: tuple[float, float, float, float] | None = None  # wrapped, unwrapped (outer, inner)

    def add(self, name: str, full: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        if full.size == 0:
            return
        table = dict(columns, full=full)
        old = self.pending[name]
        self.pending[name] = table if not old else {k: np.concatenate([old[k], table[k]]) for k in table}
        self.newest = max(self.newest, int(full[-1]))

    def take(self, final: bool) -> dict[str, np.ndarray] | None:
        """Complete samples that can no longer gain a frame (all when ``final``), as IMU columns."""
        lasts = [int(t["full"][-1]) for t in self.pending.values() if t]
        if not lasts:
            return None
        bound = self.newest if final else max(min(lasts) if len(lasts) == len(self.names) else -1,
                                              self.newest - HOLD_SAMPLES)
        ready = {}
        for name, table in self.pending.items():
            if not table:
                ready[name] = {"full": np.empty(0, np.int64)}
                continue
            n = int(np.searchsorted(table["full"], bound, side="right"))
            ready[name] = {k: v[:n] for k, v in table.items()}
            self.pending[name] = {k: v[n:] for k, v in table.items()} if n < len(table["full"]) else {}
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
