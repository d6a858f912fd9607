"""The strapdown model: full nonlinear mechanization of the measured increments.

Mechanization (``_numba_kernels.strapdown_chunk``; Savage 1998 parts 1-2, Groves 2nd
ed. section 5.5, ENU axes): two-sample coning correction of the attitude update,
rotation compensation and two-sample sculling of the velocity update, earth-rate and
transport-rate compensation of the navigation frame, Coriolis correction, latitude and
longitude on the WGS-84 ellipsoid. The IMU's own attitude C_p^n is integrated; the
body attitude is C_b^n = C_p^n (C_p^b)^T with C_p^b = Rz(alpha) Rx(beta) from the encoder
angles of each sample (rins-model.md section 3).

Initialisation: perfect alignment (the true attitude C_b^n C_p^b at the first sample's
encoder angles), or the attitude of a self-alignment (``align.Alignment``, whose last
sample is then the first one here), the true position and velocity (zero on a static
base), at the first sample's time; that sample's increments only seed the coning and
sculling terms.
Vertical channel held (no aiding on a static base): v_U = 0 and the height stays
constant. Errors are computed minus true at the output samples, against the site
(static base) or a ``--truth`` file (:func:`load_truth`). Gaps: the rule of
``inputs.py`` (hold the last rate up to ``max_gap_samples``, refuse beyond).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from host_tools.earth import dcm_body_to_nav_deg, dcm_platform_to_body, radii_of_curvature
from host_tools.exceptions import UsageError
from host_tools.nav._numba_kernels import strapdown_chunk
from host_tools.nav.inputs import ImuChunk, output_mask, sample_time_s

#: Keys of a ``--truth`` npz (all (M,), except velocity (M, 3)); one row = a static truth.
TRUTH_KEYS = ("time_s", "latitude_deg", "longitude_deg", "height_m", "velocity_enu_mps",
              "heading_deg", "pitch_deg", "roll_deg")


@dataclass
class Truth:
    """True position (rad, m), ENU velocity (m/s) and body attitude (deg) over time.

    One row is a static truth held for all time; more rows are interpolated linearly
    in time (heading unwrapped), clamped at the ends.
    """

    time_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    height_m: np.ndarray
    vel_enu_mps: np.ndarray
    hpr_deg: np.ndarray  # (M, 3) heading, pitch, roll

    @classmethod
    def static(cls, site) -> "Truth":
        """The site of ``error_config.Site`` (the emulator's configured position and attitude)."""
        return cls(np.zeros(1), np.array([site.latitude_rad]), np.array([site.longitude_rad]),
                   np.array([site.height_m]), np.zeros((1, 3)),
                   np.array([[site.heading_deg, site.pitch_deg, site.roll_deg]]))

    def at(self, time_s: np.ndarray):
        """(lat_rad, lon_rad, height_m, vel_enu_mps, C_b_n) at ``time_s`` (vectorised)."""
        t = np.asarray(time_s, dtype=float)
        if len(self.time_s) == 1:
            take = lambda a: np.broadcast_to(a[0], t.shape + a.shape[1:])  # noqa: E731
            C_b_n = dcm_body_to_nav_deg(*self.hpr_deg[0])
            return (*(take(a) for a in (self.lat_rad, self.lon_rad, self.height_m, self.vel_enu_mps)),
                    np.broadcast_to(C_b_n, t.shape + (3, 3)))
        interp = lambda a: np.interp(t, self.time_s, a)  # noqa: E731
        lat, lon, h = interp(self.lat_rad), interp(self.lon_rad), interp(self.height_m)
        vel = np.stack([interp(self.vel_enu_mps[:, i]) for i in range(3)], -1)
        heading = interp(np.unwrap(self.hpr_deg[:, 0], period=360.0))
        return lat, lon, h, vel, dcm_body_to_nav_deg(heading, interp(self.hpr_deg[:, 1]), interp(self.hpr_deg[:, 2]))


def from_first_truth_row(chunks, rate_hz: float, truth: Truth):
    """``chunks`` from the first sample whose time is a row of ``truth`` (within 1 ns) on.

    A perfect alignment takes the true attitude at the first sample; between rows the
    truth is interpolated linearly, which a rolling vehicle does not follow, so the
    navigation starts exactly on a row. A static truth (one row) starts at once.
    """
    rows = truth.time_s
    chunks = iter(chunks)
    if len(rows) == 1:
        yield from chunks
        return
    for chunk in chunks:
        t = sample_time_s(chunk.sample_counter, rate_hz)
        i = np.clip(np.searchsorted(rows, t), 1, len(rows) - 1)
        on_row = np.minimum(np.abs(rows[i] - t), np.abs(rows[i - 1] - t)) < 1e-9
        if on_row.any():
            k = int(np.argmax(on_row))
            yield ImuChunk(chunk.sample_counter[k:], chunk.dtheta_rad[k:], chunk.dvel_mps[k:],
                           chunk.outer_deg[k:], chunk.inner_deg[k:],
                           None if chunk.real is None else chunk.real[k:])
            yield from chunks
            return
    raise UsageError("no IMU sample falls on a time of the truth file's rows: cannot start a perfect alignment")


#: The truth's angles and height that exist on the earth, deg and m (as ``[site]`` in docs/config.md).
TRUTH_RANGES = {"latitude_deg": (-90.0, 90.0), "longitude_deg": (-180.0, 360.0), "height_m": (-1.0e4, 1.0e5),
                "pitch_deg": (-90.0, 90.0)}


def load_truth(path: str | os.PathLike) -> Truth:
    """Read a ``--truth`` npz with the keys :data:`TRUTH_KEYS` (degrees, m, m/s, s)."""
    where = os.fspath(path)
    try:
        with np.load(where, allow_pickle=False) as npz:
            missing = [k for k in TRUTH_KEYS if k not in npz.files]
            if missing:
                raise UsageError(f"{where}: truth file lacks {', '.join(missing)}")
            data = {k: np.asarray(npz[k], dtype=float) for k in TRUTH_KEYS}
    except (OSError, ValueError) as exc:
        raise UsageError(f"{where}: not a readable npz: {exc}") from None
    m = len(data["time_s"])
    for key, values in data.items():
        want = (m, 3) if key == "velocity_enu_mps" else (m,)
        if m == 0 or values.shape != want:
            raise UsageError(f"{where}: {key} has shape {values.shape}, expected {want} (M >= 1)")
        if not np.isfinite(values).all():
            raise UsageError(f"{where}: non-finite value in {key} at row "
                             f"{int(np.argwhere(~np.isfinite(values))[0][0])}")
    if (np.diff(data["time_s"]) <= 0).any():
        raise UsageError(f"{where}: time_s must increase")
    for key, (low, high) in TRUTH_RANGES.items():
        outside = (data[key] < low) | (data[key] > high)
        if outside.any():
            row = int(np.argmax(outside))
            raise UsageError(f"{where}: {key} = {data[key][row]:g} at row {row}: must be >= {low:g} and <= {high:g}")
    return Truth(data["time_s"], np.radians(data["latitude_deg"]), np.radians(data["longitude_deg"]),
                 data["height_m"], data["velocity_enu_mps"],
                 np.stack([data["heading_deg"], data["pitch_deg"], data["roll_deg"]], -1))


class Strapdown:
    """Chunk-by-chunk strapdown navigation with constant memory.

    ``first``: the first sample (initial attitude from its encoder angles); then
    :meth:`step` on gap-free chunks (``inputs.contiguous_chunks``) returns the errors at
    the output samples of that chunk: received samples at multiples of ``output_every`` sample intervals.
    """

    model = "strapdown"
    notes = ("initialised at the true attitude (perfect alignment), true position and velocity",
             "vertical channel held (no aiding): v_U = 0, height constant")

    def __init__(self, first: ImuChunk, rate_hz: float, output_every: int, truth: Truth,
                 alignment=None):
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.truth = truth
        self.output_every = output_every
        t0 = sample_time_s(first.sample_counter[0], rate_hz)
        lat, lon, h, vel, C_b_n = truth.at(np.array([t0]))
        if alignment is None:
            C_p_b = dcm_platform_to_body(np.radians(first.outer_deg[0]), np.radians(first.inner_deg[0]))
            self.C_p_n = np.ascontiguousarray(C_b_n[0] @ C_p_b)
        else:
            if int(first.sample_counter[0]) != alignment.last_counter:
                raise ValueError(f"strapdown: the navigation starts at sample {int(first.sample_counter[0])}, "
                                 f"the alignment ends at {alignment.last_counter}")
            self.C_p_n = np.ascontiguousarray(alignment.C_p_n)
            self.notes = (f"initialised at the {alignment.describe()}, true position, zero velocity",
                          self.notes[1])
        self.vel = np.array([vel[0, 0], vel[0, 1], 0.0])
        self.pos = np.array([lat[0], lon[0], h[0]])
        self.prev = np.concatenate([first.dtheta_rad[0], first.dvel_mps[0]]).astype(float)

    def step(self, chunk: ImuChunk):
        """Integrate a gap-free chunk; return (time_s, phi_rad, dvel_mps, dpos_m) at its output samples."""
        emit = output_mask(chunk, self.output_every)
        m = int(emit.sum())
        out_C, out_v, out_pos = np.empty((m, 3, 3)), np.empty((m, 3)), np.empty((m, 3))
        strapdown_chunk(np.ascontiguousarray(chunk.dtheta_rad), np.ascontiguousarray(chunk.dvel_mps),
                        emit, self.dt, self.C_p_n, self.vel, self.pos, self.prev, out_C, out_v, out_pos)
        time_s = sample_time_s(chunk.sample_counter[emit], self.rate_hz)
        lat, lon, h, vel, C_b_n = self.truth.at(time_s)
        C_p_b = dcm_platform_to_body(np.radians(chunk.outer_deg[emit]), np.radians(chunk.inner_deg[emit]))
        C_hat_b_n = out_C @ np.swapaxes(C_p_b, -1, -2)
        # C_hat = R(-phi) C  =>  C C_hat^T = R(phi)
        phi = Rotation.from_matrix(C_b_n @ np.swapaxes(C_hat_b_n, -1, -2)).as_rotvec().reshape(m, 3)
        r_n, r_e = radii_of_curvature(lat, h)
        dpos = np.stack([(out_pos[:, 1] - lon) * r_e * np.cos(lat), (out_pos[:, 0] - lat) * r_n], -1)
        return time_s, phi, out_v - vel, dpos
