"""Bad inputs and the gap rule of host_tools.nav.inputs (and their effect on strapdown)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.contract.dbc import dbc_version_text, load_database
from host_tools.exceptions import UsageError
from host_tools.nav.inputs import FileColumn, GapTooLong, load_stream, stream_from_arrays
from host_tools.nav.navigate import run_strapdown
from host_tools.nav.strapdown import Truth
from tests.helpers.imu_source import DTHETA_LSB_RAD, decoded_arrays, drop_samples, host_errors, simulated_chunks

RATE = 200
HOST_DBC = dbc_version_text(load_database())


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


@pytest.fixture(scope="module")
def arrays(cfg):
    """60 s of Az+ (10 s dwell, the 18 s motion from 10 s to 28 s, dwell), error-free."""
    return decoded_arrays(simulated_chunks(cfg, "Az+ Dz-", 60.0), RATE)


def _nav(cfg, arrays, **kw):
    stream = stream_from_arrays(arrays, host_dbc_version=HOST_DBC)
    return run_strapdown(stream.slices(), stream.rate_hz, Truth.static(host_errors(cfg).site),
                         gap_reasons=stream.gap_reasons, **kw)


def test_no_imu_data(arrays):
    empty = dict(arrays, imu_sample_counter=np.zeros(0, np.int64))
    with pytest.raises(UsageError, match="no IMU data"):
        stream_from_arrays(empty, host_dbc_version=HOST_DBC)
    missing = {k: v for k, v in arrays.items() if k != "imu_dtheta_rad"}
    with pytest.raises(UsageError, match="no IMU data .missing imu_dtheta_rad"):
        stream_from_arrays(missing, host_dbc_version=HOST_DBC)


def test_no_encoder_angles(arrays):
    with pytest.raises(UsageError, match="no encoder angles"):
        stream_from_arrays({k: v for k, v in arrays.items() if k != "gimbal_inner_deg"}, host_dbc_version=HOST_DBC)


def test_other_dbc_version(arrays):
    with pytest.raises(UsageError, match="DBC version '2.0'"):
        stream_from_arrays(dict(arrays, dbc_version=np.array("2.0")), host_dbc_version=HOST_DBC)


@pytest.mark.parametrize("key, index, where", [("imu_dvel_mps", (123, 2), "row 123, column 2"),
                                                ("gimbal_outer_deg", (7,), "row 7")])
def test_non_finite_value_is_located(arrays, key, index, where):
    bad = {k: np.array(v, copy=True) for k, v in arrays.items()}
    bad[key][index] = np.nan
    with pytest.raises(UsageError, match=f"non-finite value in .*{key} at {where}"):
        stream_from_arrays(bad, host_dbc_version=HOST_DBC)


def test_counter_must_increase(arrays):
    bad = dict(arrays, imu_sample_counter=arrays["imu_sample_counter"].copy())
    bad["imu_sample_counter"][50] = bad["imu_sample_counter"][49]
    with pytest.raises(UsageError, match="does not increase at row 50"):
        stream_from_arrays(bad, host_dbc_version=HOST_DBC)


def test_load_stream_reads_npz_and_refuses_garbage(tmp_path, arrays):
    good = tmp_path / "run.npz"
    np.savez(good, **arrays)
    assert len(load_stream(good, host_dbc_version=HOST_DBC)) == len(arrays["imu_sample_counter"])
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(UsageError, match="not a readable npz"):
        load_stream(junk, host_dbc_version=HOST_DBC)
    with pytest.raises(UsageError, match="no such file"):
        load_stream(tmp_path / "absent.npz", host_dbc_version=HOST_DBC)


def test_gap_in_a_dwell_is_bridged_with_no_effect(cfg, arrays):
    reference = _nav(cfg, arrays)
    gapped = _nav(cfg, drop_samples(arrays, 1000, 8, "crc"))
    (gap,) = gapped.gaps
    assert (gap.start_counter, gap.length, gap.reason) == (1000, 8, "crc")
    assert gap.duration_s == pytest.approx(8 / RATE)
    # at rest the held rate is the earth rate: what the hold assumes is right to ~1e-9 rad
    assert gap.attitude_effect_rad < 1e-8
    # what remains is quantisation: the held sample's rounding, repeated, and the carry the
    # missing samples took away: at most one LSB per missing sample
    assert np.abs(gapped.phi_rad - reference.phi_rad).max() <= 8 * DTHETA_LSB_RAD
    assert np.abs(gapped.horizontal_m - reference.horizontal_m).max() < 1e-2   # that tilt, 50 s: ~1 mm


def test_gap_at_motion_start_reports_its_effect(cfg, arrays):
    # the motion starts at t = 10 s: sample 1999 ends at 10 s; samples 2000.. rotate at 10 deg/s
    gapped = _nav(cfg, drop_samples(arrays, 2000, 6))
    (gap,) = gapped.gaps
    w_dt = math.radians(10.0) / RATE
    # the hold assumed rest (earth rate) while the gimbal turned 6 samples' worth
    assert gap.encoder_rotation_rad == pytest.approx(6 * w_dt, rel=1e-3)
    assert gap.attitude_effect_rad == pytest.approx(gap.encoder_rotation_rad, rel=1e-3)
    # and that is the heading error the strapdown model shows after the gap (sign: phi_U = -missed)
    after = gapped.time_s > 11.0
    missed = 6 * w_dt
    assert np.abs(gapped.phi_rad[after, 2]).max() == pytest.approx(missed, rel=0.01)


def test_gap_longer_than_the_rule_is_refused(cfg, arrays):
    with pytest.raises(GapTooLong, match="gap of 11 samples .* at sample counter 3000 .lost.*--max-gap"):
        _nav(cfg, drop_samples(arrays, 3000, 11))
    assert len(_nav(cfg, drop_samples(arrays, 3000, 11), max_gap_samples=11).gaps) == 1


def test_stored_npz_is_read_by_chunk_and_equals_a_compressed_one(tmp_path, arrays):
    stored, compressed = tmp_path / "stored.npz", tmp_path / "compressed.npz"
    np.savez(stored, **arrays)
    np.savez_compressed(compressed, **arrays)
    a, b = load_stream(stored, host_dbc_version=HOST_DBC), load_stream(compressed, host_dbc_version=HOST_DBC)
    # the stored file stays on disk (read chunk by chunk), the compressed one is read whole
    assert isinstance(a.dtheta_rad, FileColumn) and isinstance(b.dtheta_rad, np.ndarray)
    for x, y in zip(a.slices(5000), b.slices(5000)):
        assert np.array_equal(x.dtheta_rad, y.dtheta_rad) and np.array_equal(x.sample_counter, y.sample_counter)
        assert np.array_equal(x.inner_deg, y.inner_deg) and x.dvel_mps.dtype == np.float64


def test_checks_find_the_row_beyond_the_first_block(arrays, monkeypatch):
    from host_tools.nav import inputs
    monkeypatch.setattr(inputs, "_CHECK_ROWS", 1000)
    bad = dict(arrays, imu_dvel_mps=arrays["imu_dvel_mps"].copy(),
               imu_sample_counter=arrays["imu_sample_counter"].copy())
    bad["imu_dvel_mps"][5432, 0] = -np.inf
    with pytest.raises(UsageError, match="imu_dvel_mps at row 5432, column 0"):
        stream_from_arrays(bad, host_dbc_version=HOST_DBC)
    bad["imu_dvel_mps"][5432, 0] = 0.0
    bad["imu_sample_counter"][3000] = 0
    with pytest.raises(UsageError, match="does not increase at row 3000"):
        stream_from_arrays(bad, host_dbc_version=HOST_DBC)
