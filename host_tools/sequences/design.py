"""Exhaustive search of optimal rotation sequences by meet-in-the-middle.

A sequence of N motions from a start attitude S is a path of N steps, 4 choices each
(axis z/x, sign +/-): 4^N paths (over four billion at N = 16). It is *optimal*
(sequences/verdict.py) when it is closed, the sum of its motions' attitude errors
vanishes for every error term (condition 1), an exact test on the integer keys of
host_tools.sequences.motion_errors ((2 n2 + pi npi) per term and axis, 12 x 3 x 2
integers per motion), and its dwell is equal at A, B, C and D (condition 2, from the
count of motions ending at each attitude).

Meet in the middle: split the path into halves of N/2 steps. Enumerate every half from
S (4^(N/2) of them, with their end attitude and key sum), and every half from each
attitude X back to S; a whole sequence is optimal and closed exactly when the first half
ends at X, the second starts at X and ends at S, and the keys sum to zero. Packing each
key into one int64 (its 12 non-zero entries, 5 bits each) makes the join exact integer
matching (no float tolerance) by sorting: O(4^(N/2) log) plus one row per sequence found.

Only even N: an odd chain cannot close (host_tools.sequences.motions: attitude parity).
Supported N: 2 to 18. The halves hold 4^(N/2) paths per middle attitude with their
keys and metrics (about 1 kB each): ``design --length 18 --count`` peaked at 1.17 GB RSS
(22 s at load 20); N = 20 (4^10 halves) would need about 4 times that, beyond the bench
machine's 4 GB.

Velocity and position metrics are linear in the error terms, so each half carries its
own (phi, int phi, double int phi) per unit gyro term from phi = 0, and (dv, dp) per unit
accelerometer term, and a whole sequence's values follow by composition
(conditions.py: PeriodState.advance):
``I1 = I1_a + I1_b + phi_a P_b``, ``I2 = I2_a + I2_b + I1_a P_b + phi_a P_b^2 / 2``,
``dv = dv_a + dv_b``, ``dp = dp_a + dp_b + dv_a P_b``,
computed with numpy over all joined pairs at once. The norm is the RSS of the
horizontal (E, N) components over the 24 terms at their sizes (conditions.py), which
does not depend on the heading (a rotation about up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host_tools.earth import normal_gravity
from host_tools.exceptions import UsageError
from host_tools.sequences.conditions import (
    PeriodState,
    dwell_segment,
    motion_segment,
    nominal_term_sizes,
    require_positive,
)
from host_tools.sequences.motion_errors import TERMS, C_p_b_attitude, exact_motion_errors
from host_tools.sequences.motions import ATTITUDES, MOTIONS, check_start, format_sequence
from host_tools.sequences.verdict import measure, residual_scaled

MIN_LENGTH, MAX_LENGTH = 2, 18
#: Longest sequence for the dwell-aware search (plain enumeration of all 4^N paths).
MAX_DWELL_AWARE_LENGTH = 10
_END = np.array([ATTITUDES.index(m.end) for m in MOTIONS], dtype=np.int8)
_ROWS = 100_000  # pairs per numpy chunk when computing metrics (about 0.3 GB of temporaries)


def check_length(length: int, maximum: int = MAX_LENGTH) -> int:
    """Return ``length`` if even and in [MIN_LENGTH, maximum], else raise UsageError."""
    if length % 2:
        raise UsageError(f"--length {length} is odd: an odd number of motions can never return to "
                         "its start attitude (each motion flips the parity of the attitude)")
    if not MIN_LENGTH <= length <= maximum:
        raise UsageError(f"--length {length} is out of range: supported are even lengths "
                         f"{MIN_LENGTH} to {maximum} (the half paths of a longer search do not fit in memory)")
    return length


def _motion_keys() -> np.ndarray:
    """(16, K) int8: each motion's exact attitude-error key, only the K columns any motion uses.

    Of the 12 x 3 x 2 integers only 12 are ever non-zero (each term moves one nav axis
    per motion axis); the others are zero in every motion, so in every sum.
    """
    keys = np.array([exact_motion_errors(code).reshape(-1) for code in range(16)], dtype=np.int8)
    return keys[:, keys.any(axis=0)]


_KEY_BITS = 5   # each key entry of a half of at most MAX_LENGTH/2 = 9 steps lies in [-9, 9]


def _pack(keys: np.ndarray) -> np.ndarray:
    """One int64 per row of small integer keys (12 entries x 5 bits, offset 16): exact, not a hash."""
    packed = np.zeros(len(keys), dtype=np.int64)
    for column in range(keys.shape[1]):
        packed = (packed << _KEY_BITS) | (keys[:, column].astype(np.int64) + 16)
    return packed


@dataclass
class Halves:
    """Every path of ``length`` steps from ``start``: codes, end attitude, key sum, metrics."""

    start: str
    codes: np.ndarray      # (n, length) int8 motion codes
    end: np.ndarray        # (n,) int8 attitude index
    keys: np.ndarray       # (n, 12) int8 sum of the exact keys (non-zero columns)
    phi: np.ndarray        # (n, 12, 2) horizontal phi at the end, per unit term (body = ENU at heading 0)
    int_phi: np.ndarray    # (n, 12, 2)
    double_int_phi: np.ndarray
    accel_dv: np.ndarray   # (n, 12, 2) horizontal velocity error per unit accelerometer term
    accel_dp: np.ndarray   # (n, 12, 2)
    angle_range: np.ndarray  # (n, 2 gimbals, 3) net, max, min of the unwrapped angle, deg
    end_counts: np.ndarray   # (n, 4) motions ending at A, B, C, D
    duration_s: float


def _step_effects(rate_rad_s: float, dwell_s: float, g_mps2: float):
    """Per code, one step (motion + dwell) from rest, horizontal (16, 12, 2) each: gyro (phi, I1, I2),
    accelerometer (dv, dp); and the step's duration."""
    effects, duration = [], math.pi / rate_rad_s + dwell_s
    for motion in MOTIONS:
        state = PeriodState()
        state.advance(motion_segment(motion, rate_rad_s, g_mps2))
        state.advance(dwell_segment(motion.end, dwell_s, g_mps2))
        effects.append((state.phi, state.int_phi, state.double_int_phi, state.accel_dv, state.accel_dp))
    return [np.array([e[k][:, :2] for e in effects]) for k in range(5)], duration


def enumerate_halves(start: str, length: int, rate_rad_s: float, dwell_s: float, g_mps2: float) -> Halves:
    """All 4^length paths from ``start`` with their keys and per-unit-term metrics."""
    keys_table = _motion_keys()
    (g0, g1, g2, a0, a1), T = _step_effects(rate_rad_s, dwell_s, g_mps2)
    codes = np.zeros((1, 0), dtype=np.int8)
    at = np.array([ATTITUDES.index(start)], dtype=np.int8)
    keys = np.zeros((1, keys_table.shape[1]), dtype=np.int8)
    phi = np.zeros((1, len(TERMS), 2))
    i1, i2, av, ap = phi.copy(), phi.copy(), phi.copy(), phi.copy()
    angles = np.zeros((1, 2, 3))   # net, max, min per gimbal
    counts = np.zeros((1, 4), dtype=np.int16)
    for _ in range(length):
        step = (4 * at[:, None].astype(np.int16) + np.arange(4)).astype(np.int8)   # (n, 4) codes
        n = step.size
        code = step.reshape(-1)
        parent = np.repeat(np.arange(len(at)), 4)
        codes = np.concatenate([codes[parent], code[:, None]], axis=1)
        keys = keys[parent] + keys_table[code]
        p = phi[parent]
        i2 = i2[parent] + i1[parent] * T + p * T * T / 2.0 + g2[code]
        i1 = i1[parent] + p * T + g1[code]
        phi = p + g0[code]
        ap = ap[parent] + av[parent] * T + a1[code]
        av = av[parent] + a0[code]
        delta = np.zeros((n, 2))
        gimbal = (code // 2) % 2                     # 0 outer (z), 1 inner (x)
        delta[np.arange(n), gimbal] = np.where(code % 2, -180.0, 180.0)
        angles = angles[parent].copy()
        angles[:, :, 0] += delta
        angles[:, :, 1] = np.maximum(angles[:, :, 1], angles[:, :, 0])
        angles[:, :, 2] = np.minimum(angles[:, :, 2], angles[:, :, 0])
        at = _END[code]
        counts = counts[parent].copy()
        counts[np.arange(n), at] += 1
    return Halves(start, codes, at, keys, phi, i1, i2, av, ap, angles, counts, length * T)


def _join(ids_a: np.ndarray, ids_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with ids_a[i] == ids_b[j], vectorised."""
    order_a, order_b = np.argsort(ids_a, kind="stable"), np.argsort(ids_b, kind="stable")
    sa, sb = ids_a[order_a], ids_b[order_b]
    common = np.intersect1d(sa, sb)
    a_lo, a_hi = np.searchsorted(sa, common, "left"), np.searchsorted(sa, common, "right")
    b_lo, b_hi = np.searchsorted(sb, common, "left"), np.searchsorted(sb, common, "right")
    na, nb = a_hi - a_lo, b_hi - b_lo
    per_group = na * nb
    total = int(per_group.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    group = np.repeat(np.arange(len(common)), per_group)
    offset = np.arange(total) - np.repeat(np.cumsum(per_group) - per_group, per_group)
    ia = a_lo[group] + offset // nb[group]
    ib = b_lo[group] + offset % nb[group]
    return order_a[ia], order_b[ib]


@dataclass
class DesignResult:
    """The optimal sequences of one length from one start (conditions 1 and 2), and their metrics."""

    length: int
    start: str
    rate_rad_s: float
    dwell_s: float
    period_s: float
    attitude_cancelled: int   # closed sequences meeting condition 1; the M rows also meet 2 (optimal)
    first: np.ndarray         # (M,) index into halves_a
    second: np.ndarray        # (M,) index into halves_b (concatenated over the middle attitudes)
    halves_a: Halves
    codes_b: np.ndarray       # (n_b, length/2)
    values: np.ndarray        # (24,) the term sizes of ALL_TERMS the metrics use (SI)
    requirements: tuple       # verdict.Requirement, each bounding the metrics
    dv_norm_mps: np.ndarray   # (M,)
    dp_norm_m: np.ndarray     # (M,)
    largest_dv_term: np.ndarray  # (M,) index into ALL_TERMS of the largest velocity residual
    largest_dp_term: np.ndarray  # (M,) the same for position
    meets: np.ndarray         # (M,) bool: every requirement met (all True without requirements)
    winding_deg: np.ndarray   # (M, 2 gimbals, 3) net, max, min

    @property
    def count(self) -> int:
        return len(self.first)

    def codes(self, rows: np.ndarray) -> np.ndarray:
        return np.concatenate([self.halves_a.codes[self.first[rows]], self.codes_b[self.second[rows]]], axis=1)

    def sequence_text(self, row: int) -> str:
        return format_sequence(MOTIONS[c] for c in self.codes(np.array([row]))[0])

    @property
    def peak_travel_deg(self) -> np.ndarray:
        """(M,) the larger of the two gimbals' peak |travel| from the start angle."""
        peak = np.maximum(self.winding_deg[:, :, 1], -self.winding_deg[:, :, 2])
        return peak.max(axis=1)


def design(length: int, start: str = "A", rate_rad_s: float = math.radians(10.0), dwell_s: float = 10.0,
           latitude_deg: float = 37.0, metrics: bool = True, values: np.ndarray | None = None,
           requirements=()) -> DesignResult:
    """Every optimal sequence of ``length`` motions from ``start``: feasible, closed, meeting
    condition 1 (exact keys) and 2 (equal dwell at A, B, C, D; every one found at 8, 12, 16 does).

    With ``metrics`` the velocity/position norms (conditions.NORM_DEFINITION, per period,
    the terms at ``values`` (24,), nominal by default), the largest terms, the
    ``requirements`` (verdict.Requirement), the gimbal winding and the dwell balance are
    computed for every one of them.
    """
    check_length(length)
    check_start(start)
    require_positive(rate_rad_s, "--rate")
    require_positive(dwell_s, "--dwell")
    g_mps2 = float(normal_gravity(math.radians(latitude_deg)))
    values = nominal_term_sizes() if values is None else np.asarray(values, dtype=float)
    h = length // 2
    halves_a = enumerate_halves(start, h, rate_rad_s, dwell_s, g_mps2)
    target = ATTITUDES.index(start)
    firsts, seconds, parts_b, offset = [], [], [], 0
    for middle in ATTITUDES:
        in_a = np.flatnonzero(halves_a.end == ATTITUDES.index(middle))
        if not len(in_a):
            continue
        halves_b = enumerate_halves(middle, h, rate_rad_s, dwell_s, g_mps2)
        back = np.flatnonzero(halves_b.end == target)
        part = _subset(halves_b, back)
        ia, ib = _join(_pack(halves_a.keys[in_a]), _pack(-part.keys))
        firsts.append(in_a[ia])
        seconds.append(ib + offset)
        parts_b.append(part)
        offset += len(back)
    first, second = np.concatenate(firsts), np.concatenate(seconds)
    halves_b = _concat_halves(parts_b)
    counts = halves_a.end_counts[first] + halves_b.end_counts[second]
    balanced = np.all(counts == counts[:, :1], axis=1)          # condition 2: equal dwell at A-D
    attitude_cancelled = len(first)
    first, second = first[balanced], second[balanced]
    order = np.lexsort(np.concatenate([halves_b.codes[second].T[::-1], halves_a.codes[first].T[::-1]]))
    first, second = first[order], second[order]
    empty = np.zeros(0)
    result = DesignResult(length, start, rate_rad_s, dwell_s, halves_a.duration_s * 2, attitude_cancelled,
                          first, second, halves_a, halves_b.codes, values, tuple(requirements), empty, empty,
                          empty.astype(int), empty.astype(int), empty.astype(bool), empty)
    if metrics:
        _fill_metrics(result, halves_b, g_mps2)
    return result


def _subset(halves: Halves, rows: np.ndarray) -> Halves:
    return Halves(halves.start, *(getattr(halves, n)[rows] for n in _PER_PATH), halves.duration_s)


#: The per-path fields of Halves, in its order.
_PER_PATH = ("codes", "end", "keys", "phi", "int_phi", "double_int_phi", "accel_dv", "accel_dp",
             "angle_range", "end_counts")


def _concat_halves(parts: list[Halves]) -> Halves:
    """The second halves of every middle attitude as one table (they all end at the start)."""
    return Halves(parts[0].start, *(np.concatenate([getattr(p, n) for p in parts]) for n in _PER_PATH),
                  parts[0].duration_s)


def _fill_metrics(result: DesignResult, halves_b: Halves, g_mps2: float) -> None:
    a, P, M = result.halves_a, halves_b.duration_s, result.count
    dv_norm, dp_norm, meets = np.empty(M), np.empty(M), np.ones(M, dtype=bool)
    largest_dv, largest_dp = np.empty(M, dtype=np.int64), np.empty(M, dtype=np.int64)
    winding = np.empty((M, 2, 3))
    for lo in range(0, M, _ROWS):
        rows = slice(lo, lo + _ROWS)
        ia, ib = result.first[rows], result.second[rows]
        phi_a, i1_a, av_a = a.phi[ia], a.int_phi[ia], a.accel_dv[ia]
        i1 = i1_a + halves_b.int_phi[ib] + phi_a * P
        i2 = a.double_int_phi[ia] + halves_b.double_int_phi[ib] + i1_a * P + phi_a * P * P / 2.0
        av = av_a + halves_b.accel_dv[ib]
        ap = a.accel_dp[ia] + halves_b.accel_dp[ib] + av_a * P
        dv_per_unit = np.concatenate([g_mps2 * np.stack([-i1[..., 1], i1[..., 0]], -1), av], axis=1)
        dp_per_unit = np.concatenate([g_mps2 * np.stack([-i2[..., 1], i2[..., 0]], -1), ap], axis=1)
        dv = residual_scaled("velocity", dv_per_unit, dp_per_unit, result.values)    # (n, 24, 2) mm/s
        dp = residual_scaled("position", dv_per_unit, dp_per_unit, result.values)    # m
        dv_norm[rows] = np.sqrt(np.einsum("ijk,ijk->i", dv, dv)) * 1e-3
        dp_norm[rows] = np.sqrt(np.einsum("ijk,ijk->i", dp, dp))
        largest_dv[rows] = np.argmax(np.einsum("ijk,ijk->ij", dv, dv), axis=1)
        largest_dp[rows] = np.argmax(np.einsum("ijk,ijk->ij", dp, dp), axis=1)
        for requirement in result.requirements:
            scaled = dv if requirement.quantity == "velocity" else dp
            meets[rows] &= measure(requirement, scaled) <= requirement.limit
        wa, wb = a.angle_range[ia], halves_b.angle_range[ib]
        net_a = wa[:, :, 0]
        winding[rows, :, 0] = net_a + wb[:, :, 0]
        winding[rows, :, 1] = np.maximum(wa[:, :, 1], net_a + wb[:, :, 1])
        winding[rows, :, 2] = np.minimum(wa[:, :, 2], net_a + wb[:, :, 2])
    result.dv_norm_mps, result.dp_norm_m, result.meets = dv_norm, dp_norm, meets
    result.largest_dv_term, result.largest_dp_term = largest_dv, largest_dp
    result.winding_deg = winding


def rank(result: DesignResult, by: str) -> np.ndarray:
    """Row order, best first: by the velocity or position norm, or by winding
    (peak travel of the more-travelled gimbal, then the total |net| travel)."""
    if by == "velocity":
        return np.argsort(result.dv_norm_mps, kind="stable")
    if by == "position":
        return np.argsort(result.dp_norm_m, kind="stable")
    if by == "winding":
        net = np.abs(result.winding_deg[:, :, 0]).sum(axis=1)
        return np.lexsort((net, result.peak_travel_deg))
    raise UsageError(f"--rank {by}: choose velocity, position or winding")


@dataclass(frozen=True)
class DwellAware:
    """A closed sequence whose attitude error, dwells included, can vanish."""

    text: str
    rate_dwell_product: float | None   # W T_d (rad) that cancels the biases; None: any


def dwell_aware_search(length: int, start: str = "A") -> tuple[int, int, list[DwellAware]]:
    """Closed sequences of ``length`` whose total attitude error, with a dwell T_d after
    every motion, vanishes at some rate W and dwell T_d (plain enumeration of all paths).

    Scale factors and misalignments act only during motions, so their keys must cancel
    exactly. Each bias component then needs ``(2 n2 + pi npi) / W + d T_d = 0`` with the
    integer dwell count d (-C_p^b(attitude) summed over the dwells): one product
    r = W T_d must satisfy every component (r > 0). Returns (closed sequences,
    of them non-bias terms cancelled, the sequences that can vanish entirely).
    """
    check_length(length, MAX_DWELL_AWARE_LENGTH)
    check_start(start)
    halves = enumerate_halves(start, length, math.radians(10.0), 1.0, float(normal_gravity(0.0)))
    closed = np.flatnonzero(halves.end == ATTITUDES.index(start))
    codes = halves.codes[closed]
    keys = np.array([exact_motion_errors(c) for c in range(16)])[codes].sum(axis=1)   # (n, 12, 3, 2)
    non_bias_ok = ~keys[:, 3:].any(axis=(1, 2, 3))
    # dwell count per bias term (diagonal: b_j acts on axis j only): -sum of diag C_p^b(end)
    dwell_diag = np.array([-np.diag(C_p_b_attitude(m.end)) for m in MOTIONS])[codes].sum(axis=1)
    found = []
    for row in np.flatnonzero(non_bias_ok):
        r = _common_ratio(keys[row, :3], dwell_diag[row])
        if r is not False:
            found.append(DwellAware(format_sequence(MOTIONS[c] for c in codes[row]), r))
    return len(closed), int(non_bias_ok.sum()), found


def _common_ratio(bias_keys: np.ndarray, d: np.ndarray):
    """The r > 0 with 2 n2 + pi npi + r d_j [j == axis] = 0 for all biases j and axes; None if any r
    works, False if none."""
    ratios = set()
    for j in range(3):
        for axis in range(3):
            n2, npi = bias_keys[j, axis]
            dwell = d[j] if axis == j else 0.0
            value = 2.0 * n2 + math.pi * npi
            if dwell == 0.0:
                if n2 or npi:
                    return False
                continue
            ratios.add(round(-value / dwell, 12))
    if not ratios:
        return None
    if len(ratios) == 1 and next(iter(ratios)) > 0:
        return next(iter(ratios))
    return False
