"""Self-alignment (nav.align, rins-host align, nav --align) on emulator-generated increments.

The increments come from the emulator's physics (``firmware_sim.imu.ImuSimulator``,
quantised to the classic CAN LSBs: ``tests.helpers.imu_source``), a static base at
37 deg N with heading 30 deg, gyro and accelerometer biases and nothing else, so the
theoretical floor of a fixed IMU (alignment-notes.md) is the expected answer.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from firmware_sim.config import config_from_dict
from firmware_sim.vehicle import VehicleMotion
from host_tools.cli import main
from host_tools.contract.dbc import dbc_version_text, load_database
from host_tools.exceptions import UsageError
from host_tools.nav.align import align, attitude_errors, floor_errors
from host_tools.nav.inputs import stream_from_arrays
from host_tools.nav.strapdown import Truth
from tests.helpers.imu_source import OPT16, decoded_arrays, host_errors, simulated_chunks

HOST_DBC = dbc_version_text(load_database())

WINDOW_S = 600.0
RATE_HZ = 100
TABLES = {"imu": {"rate_hz": RATE_HZ}, "site": {"heading_deg": 30.0},
          "errors": {"gyro": {"bias_dph": [0.01, -0.02, 0.015]}, "accel": {"bias_ug": [50.0, -80.0, 30.0]}}}


def _stream_arrays(sequence, seconds=WINDOW_S + 20.0, tables=TABLES):
    cfg = config_from_dict(tables)
    return cfg, decoded_arrays(simulated_chunks(cfg, sequence, seconds, seed=1), RATE_HZ)


@pytest.fixture(scope="module")
def fixed():
    cfg, arrays = _stream_arrays(None)
    return host_errors(cfg), arrays


@pytest.fixture(scope="module")
def rotating():
    cfg, arrays = _stream_arrays(OPT16)
    return host_errors(cfg), arrays


def _errors_and_floor(errors, arrays, method):
    stream = stream_from_arrays(arrays, host_dbc_version=HOST_DBC)
    truth = Truth.static(errors.site)
    result = align(stream, WINDOW_S, method, errors.site.latitude_rad, errors=errors)
    floor = floor_errors(errors, truth, result.time_s, stream.outer_deg[0], stream.inner_deg[0],
                         errors.site.latitude_rad)
    return attitude_errors(result, truth), floor, result


@pytest.mark.parametrize("method", ["analytic", "kalman"])
def test_fixed_imu_alignment_lands_on_the_theoretical_floor(fixed, method):
    errors, arrays = fixed
    err, floor, result = _errors_and_floor(errors, arrays, method)
    print(f"\n{method}: error {err} floor {floor} (arcsec)")
    assert result.attitudes == 1
    for axis in ("roll", "pitch", "heading"):
        assert abs(floor[axis]) > 5.0                       # the biases matter at all
        assert err[axis] == pytest.approx(floor[axis], rel=0.10)


@pytest.mark.parametrize("method", ["analytic", "kalman"])
def test_rotation_during_alignment_beats_the_fixed_imu_heading(fixed, rotating, method):
    err_fixed, floor, _ = _errors_and_floor(*fixed, method)
    err_rot, _, result = _errors_and_floor(*rotating, method)
    print(f"\n{method}: heading error fixed {err_fixed['heading']:.3f}, rotating {err_rot['heading']:.3f} arcsec "
          f"({result.attitudes} attitudes); floor {floor['heading']:.3f}")
    assert result.attitudes == 4
    assert abs(err_rot["heading"]) < 0.1 * abs(err_fixed["heading"])
    assert abs(err_rot["roll"]) < 0.1 * abs(err_fixed["roll"]) and abs(err_rot["pitch"]) < 0.1 * abs(err_fixed["pitch"])
    # the biases come out of the rotating alignment
    np.testing.assert_allclose(result.gyro_bias_p, errors_si(rotating)[0], rtol=0.05)
    np.testing.assert_allclose(result.accel_bias_p, errors_si(rotating)[1], rtol=0.05)


def errors_si(case):
    errors, _ = case
    return errors.gyro.bias, errors.accel.bias


def test_align_command_json_keys(tmp_path, capsys, fixed, dbc_path):
    _, arrays = fixed
    path = tmp_path / "run.npz"
    np.savez(path, **arrays)
    errors_file = tmp_path / "errors.toml"
    errors_file.write_text('[site]\nheading_deg = 30.0\n[errors.gyro]\nbias_dph = [0.01, -0.02, 0.015]\n'
                           '[errors.accel]\nbias_ug = [50.0, -80.0, 30.0]\n')
    assert main(["align", str(path), "--static", "600", "--method", "analytic", "--errors", str(errors_file),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["heading_deg"] == pytest.approx(30.0, abs=0.01)
    assert abs(report["roll_deg"]) < 0.01 and abs(report["pitch_deg"]) < 0.01
    assert set(report["error_arcsec"]) == set(report["floor_arcsec"]) == {"roll", "pitch", "heading"}
    assert report["error_arcsec"]["heading"] == pytest.approx(report["floor_arcsec"]["heading"], rel=0.1)


def test_nav_starts_from_the_alignment(tmp_path, capsys, fixed):
    _, arrays = fixed
    path = tmp_path / "run.npz"
    np.savez(path, **arrays)
    errors_file = tmp_path / "errors.toml"
    errors_file.write_text('[site]\nheading_deg = 30.0\n')
    assert main(["nav", str(path), "--errors", str(errors_file), "--align", "600", "-o", str(tmp_path / "n.npz")]) == 0
    text = capsys.readouterr().out
    assert "initialised at the kalman self-alignment over the first 600 s" in text
    assert "error (estimate - truth)" in text
    with np.load(tmp_path / "n.npz") as out:
        assert out["strapdown.time_s"][0] >= 600.0
        # the heading error the navigation starts with is the alignment's
        assert abs(out["strapdown.heading_error_deg"][0] * 3600) > 5.0
    assert main(["nav", str(path), "--errors", str(errors_file), "--align", "none", "-o", str(tmp_path / "p.npz")]) == 0
    assert "initialised at the true attitude (perfect alignment)" in capsys.readouterr().out


def test_a_window_longer_than_the_log_and_a_moving_start_are_refused(fixed):
    errors, arrays = fixed
    stream = stream_from_arrays(arrays, host_dbc_version=HOST_DBC)
    with pytest.raises(UsageError, match=r"alignment window 700 s is longer than the log \(620.000 s"):
        align(stream, 700.0, "kalman", errors.site.latitude_rad)
    tables = dict(TABLES, vehicle={"motion": "profile", "speed_mps": 8.0,
                                   "legs": [{"duration_s": 100.0, "turn_rate_dps": 2.0}]})
    _, moving = _stream_arrays(None, 70.0, tables)
    with pytest.raises(UsageError, match=r"no static data at the start: the velocity changes by \d+\.\d m/s in the first 60 s"):
        align(stream_from_arrays(moving, host_dbc_version=HOST_DBC), 60.0, "analytic", errors.site.latitude_rad)


@pytest.mark.parametrize("argv, message", [
    (["align", "{run}", "--static", "900"], "alignment window 900 s is longer than the log"),
    (["align", "{run}", "--static", "-5"], "--static -5.0: must be a number of seconds > 0"),
    (["nav", "{run}", "--align", "soon", "-o", "{tmp}/o.npz"], "--align 'soon': must be a number of seconds > 0"),
    (["nav", "{run}", "--align", "900", "-o", "{tmp}/o.npz"], "alignment window 900 s is longer than the log"),
    (["nav", "{run}", "{run}", "--labels", "A", "-o", "{tmp}/o.npz"], "--labels 'A': give 2 distinct non-empty names"),
])
def test_bad_alignment_input_is_one_line_exit_2(tmp_path, capsys, fixed, argv, message):
    _, arrays = fixed
    run = tmp_path / "run.npz"
    np.savez(run, **arrays)
    status = main([a.format(run=run, tmp=tmp_path) for a in argv])
    err = capsys.readouterr().err
    assert status == 2
    assert message in err and err.count("\n") == 1


def test_on_a_swaying_moored_base_rotation_still_beats_the_fixed_heading(dbc_path):
    """config/ship.toml's moored start (roll 5, pitch 2, yaw 1 deg, heave 0.5 m): the analytic
    alignment works in the inertial frame, the Kalman filter on top; biases only."""
    ship = (dbc_path.parent.parent / "config" / "ship.toml").read_text()
    tables = dict(TABLES, site={}, vehicle=tomllib.loads(ship)["vehicle"])
    cfg = config_from_dict(tables)
    errors = host_errors(cfg)
    rows = VehicleMotion(cfg.vehicle, cfg.site).truth(np.arange(0.0, 620.0))
    truth = Truth(rows["time_s"], np.radians(rows["latitude_deg"]), np.radians(rows["longitude_deg"]),
                  rows["height_m"], rows["velocity_enu_mps"],
                  np.stack([rows["heading_deg"], rows["pitch_deg"], rows["roll_deg"]], -1))
    heading = {}
    for name, sequence in (("fixed", None), ("OPT16", OPT16)):
        stream = stream_from_arrays(decoded_arrays(simulated_chunks(cfg, sequence, 610.0, seed=1), RATE_HZ),
                                    host_dbc_version=HOST_DBC)
        result = align(stream, WINDOW_S, "kalman", errors.site.latitude_rad, errors=errors)
        assert "swaying base" in result.notes[0]
        err = attitude_errors(result, truth)
        heading[name] = err["heading"]
        assert abs(err["roll"]) < 1.0 and abs(err["pitch"]) < 1.0        # the sway itself is tracked
    print(f"\nmoored, swaying: Kalman heading error fixed {heading['fixed']:.2f}, OPT16 {heading['OPT16']:.2f} arcsec")
    assert abs(heading["fixed"]) > 100.0
    assert abs(heading["OPT16"]) < 0.1 * abs(heading["fixed"])
