"""A moving vehicle end to end: emulator -> CAN log -> decode -> nav --truth, error-free, 30 minutes.

config/turning.toml: 8 m/s, a 60-degree turn every 150 s (alternating), roll 6 deg and
pitch 3 deg, heave 0.5 m; the gimbal runs OPT16. The emulator (in-process, on a virtual
bus, driven by the host's DeviceLink, recorded to BLF: ``emulation.cases.run_case``)
writes its true trajectory, and the strapdown navigation of the decoded log, compared
with it, must stay within 1 m after 30 minutes with no sensor errors (quantisation only).
"""

from __future__ import annotations

import numpy as np
import pytest

from host_tools.cli import main
from host_tools.emulation.cases import Case, run_case

DURATION_S = 1800.0


@pytest.mark.slow
def test_error_free_moving_profile_stays_within_a_metre_after_30_minutes(tmp_path, capsys, dbc_path):
    root = dbc_path.parent.parent
    result = run_case(Case("RINS OPT16", "OPT16", "rins"), tmp_path, str(root / "config/errorfree.toml"),
                      DURATION_S, fd=False, seed=1, imu_rate_hz=100, vehicle_path=str(root / "config/turning.toml"))
    nav = result.nav
    with np.load(result.truth_path) as truth:
        speed = np.hypot(truth["velocity_enu_mps"][:, 0], truth["velocity_enu_mps"][:, 1])
        heading = np.unwrap(truth["heading_deg"], period=360.0)
        roll = truth["roll_deg"]
    assert speed.min() > 7.9 and np.ptp(heading) > 55.0 and np.ptp(roll) > 11.0    # it did move
    assert result.imu_gaps == 0
    print(f"\nmoving, error-free, 30 min through CAN: horizontal error max {nav.horizontal_m.max():.3f} m, "
          f"final {nav.horizontal_m[-1]:.3f} m; attitude max {np.abs(nav.phi_rad).max():.2e} rad")
    assert nav.elapsed_s[-1] >= DURATION_S - 10.0
    assert nav.horizontal_m.max() < 1.0
    # the same through the command line, on the decoded file and the truth the emulator wrote
    out = tmp_path / "nav.npz"
    assert main(["nav", str(result.decoded_path), "--truth", str(result.truth_path), "--interval", "10",
                 "-o", str(out)]) == 0
    capsys.readouterr()
    with np.load(out) as data:
        np.testing.assert_allclose(data["strapdown.horizontal_m"], nav.horizontal_m, atol=1e-9)
