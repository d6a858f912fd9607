"""Cross-check of the strapdown model against pyins on the same increments.

Half an hour (DURATION_S) of OPT16 with the navigation-grade errors (ImuSimulator, quantised), at 200 Hz:
both integrators start from the true state; their position, velocity and attitude
errors must agree to a small fraction of the errors themselves (docs/navigation.md
states the figures).
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.nav.navigate import run_strapdown
from host_tools.nav.strapdown import Truth
from tests.helpers.imu_source import OPT16, host_errors, simulated_chunks
from tests.helpers.pyins_reference import pyins_errors, pyins_inputs, pyins_navigate

DURATION_S = 1800.0


@pytest.mark.slow
def test_strapdown_agrees_with_pyins(dbc_path):
    cfg = load_config(dbc_path.parent.parent / "config" / "navgrade.toml")
    errors = host_errors(cfg)
    chunks = list(simulated_chunks(cfg, OPT16, DURATION_S, seed=3))
    ours = run_strapdown(iter(chunks), cfg.imu.rate_hz, Truth.static(errors.site), output_interval_s=10.0)

    counter = np.concatenate([c.sample_counter for c in chunks])
    time_s = (counter + 1.0) / cfg.imu.rate_hz
    imu = pyins_inputs(time_s, np.concatenate([c.dtheta_rad for c in chunks]),
                       np.concatenate([c.dvel_mps for c in chunks]))
    trajectory = pyins_navigate(imu, errors.site, chunks[0].outer_deg[0], chunks[0].inner_deg[0])
    outer = np.concatenate([c.outer_deg for c in chunks])
    inner = np.concatenate([c.inner_deg for c in chunks])
    at = np.searchsorted(time_s, ours.time_s)
    dpos, dvel, phi = pyins_errors(trajectory, errors.site, time_s[at], outer[at], inner[at])

    d_pos = np.hypot(*(dpos - ours.dpos_m).T).max()
    d_vel = np.abs(dvel[:, :2] - ours.dvel_mps[:, :2]).max()
    d_phi = np.abs(phi - ours.phi_rad).max()
    print(f"pyins vs strapdown over {DURATION_S / 3600:g} h: position {d_pos:.3e} m, "
          f"velocity {d_vel:.3e} m/s, attitude {np.degrees(d_phi) * 3600:.3e} arcsec; "
          f"errors up to {ours.horizontal_m.max():.1f} m")
    assert d_pos <= 1e-3 * ours.horizontal_m.max()
    assert d_vel <= 1e-3 * np.abs(ours.dvel_mps).max()
    assert d_phi <= 1e-3 * np.abs(ours.phi_rad).max()
