"""Issue 16, item by item: each test is the reproducer of a failure seen before its fix.

Fast ones run ``rins-host`` in-process (``host_tools.cli.main``); the few that need the
emulator's worker processes or ``rins-fw`` as a process are marked slow where they take
seconds.
"""

from __future__ import annotations

import json
import pickle
import re

import can
import numpy as np
import pytest

from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database
from host_tools.contract.e2e import seal
from tests.hostile.corpus import write_frames
from tests.hostile.harness import (
    REPO,
    assert_promise,
    assert_unchanged,
    leftovers,
    run_host,
    run_process,
    snapshot,
)

NOT_UTF8 = b"\xff\xfe[imu]\n"
ERRORFREE = REPO / "config" / "errorfree.toml"


def _one_line_error(result, status=2):
    assert_promise(result, (status,))
    lines = [line for line in result.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "error" in lines[0], result.describe()
    return lines[0]


def _frames(path):
    return list(can.LogReader(path))


def _sealed(name: str, signals: dict, counter: int, timestamp: float) -> can.Message:
    message = load_database().get_message_by_name(name)
    values = {s.name: 0 for s in message.signals} | signals | {"Counter": counter, "Crc": 0}
    data = seal(message.frame_id, bytearray(message.encode(values, strict=False, scaling=False)))
    return can.Message(timestamp=timestamp, arbitration_id=message.frame_id, data=data, is_extended_id=False,
                       is_fd=message.is_fd, bitrate_switch=message.is_fd)


@pytest.fixture(scope="module")
def decoded(bases, tmp_path_factory):
    path = tmp_path_factory.mktemp("decoded") / "classic.npz"
    assert run_host(["decode", bases["classic.blf"], "-o", path]).status == 0
    return path


# --- tracebacks -------------------------------------------------------------------------

def test_a_foreign_8_byte_frame_on_the_fd_id_is_a_length_error(bases, tmp_path):
    frames = _frames(bases["classic.blf"])
    foreign = can.Message(timestamp=frames[-1].timestamp + 1e-3, arbitration_id=0x18, data=bytes(8),
                          is_extended_id=False)
    log = write_frames(tmp_path / "foreign.log", frames + [foreign])
    for command in ("decode", "nav"):
        result = run_host([command, log, "-o", tmp_path / f"{command}.npz"])
        assert_promise(result, (0,))
    assert "ImuFd" in run_host(["decode", log, "-o", tmp_path / "d.npz"]).out


def test_a_lone_fd_frame_with_a_bad_crc(bases, tmp_path):
    frames = _frames(bases["fd.blf"])
    imu = next(m for m in frames if m.arbitration_id == 0x18)
    data = bytearray(imu.data)
    data[7] ^= 0x01
    bad = can.Message(timestamp=imu.timestamp, arbitration_id=0x18, data=bytes(data), is_fd=True,
                      bitrate_switch=True, is_extended_id=False)
    log = write_frames(tmp_path / "lone.log", [m for m in frames if m.arbitration_id != 0x18][:50] + [bad])
    assert_promise(run_host(["decode", log, "-o", tmp_path / "d.npz"]), (0, 1))


@pytest.mark.parametrize("argv", [
    ["validate", "Az+ Dz-", "--errors", "{cfg}"],
    ["nav", "{npz}", "-o", "{tmp}/n.npz", "--errors", "{cfg}"],
    ["compare", "--errors", "{cfg}", "--duration", "60", "--out", "{tmp}/c"],
    ["demo", "--errors", "{cfg}", "--duration", "60", "--out", "{tmp}/d"],
])
def test_a_config_that_is_not_utf8(argv, decoded, tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(NOT_UTF8)
    argv = [a.format(cfg=cfg, npz=decoded, tmp=tmp_path) for a in argv]
    assert "UTF-8" in _one_line_error(run_host(argv))


def test_rins_fw_config_that_is_not_utf8(tmp_path):
    from firmware_sim.cli import main

    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(NOT_UTF8)
    result = run_process(["-m", "firmware_sim.cli", "--config", cfg], timeout_s=60)
    assert result.status == 2 and "Traceback" not in result.err and "UTF-8" in result.err, result.describe()
    assert main is not None


@pytest.fixture(scope="module")
def foreign_dbcs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dbc")
    text = DEFAULT_DBC_PATH.read_text()
    (folder / "noversion.dbc").write_text(re.sub(r'VERSION "[^"]*"', 'VERSION ""', text))
    (folder / "other.dbc").write_text('VERSION "1.0"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\n'
                                      'BO_ 1 Foo: 8 A\n SG_ Bar : 0|8@1+ (1,0) [0|255] "" A\n')
    return folder


@pytest.mark.parametrize("name", ["other.dbc", "noversion.dbc"])
@pytest.mark.parametrize("argv", [
    ["decode", "{log}", "-o", "{tmp}/d.npz", "--dbc", "{dbc}"],
    ["inspect", "{log}", "--dbc", "{dbc}"],
    ["busload", "{dbc}"],
    ["run", "--interface", "virtual", "--channel", "nodev16", "--sequence", "OPT8", "-o", "{tmp}/r.log",
     "--timeout", "0.2", "--dbc", "{dbc}"],
])
def test_a_dbc_that_is_not_the_contract(argv, name, foreign_dbcs, bases, tmp_path):
    argv = [a.format(log=bases["classic.log"], tmp=tmp_path, dbc=foreign_dbcs / name) for a in argv]
    line = _one_line_error(run_host(argv))
    assert "contract" in line or "VERSION" in line, line
    assert not (tmp_path / "r.log").exists() and not (tmp_path / "d.npz").exists()


@pytest.mark.parametrize("name", ["other.dbc", "noversion.dbc"])
def test_rins_fw_with_a_dbc_that_is_not_the_contract(name, foreign_dbcs):
    result = run_process(["-m", "firmware_sim.cli", "--dbc", foreign_dbcs / name], timeout_s=60)
    assert result.status == 2 and "Traceback" not in result.err, result.describe()
    assert len(result.err.strip().splitlines()) == 1, result.describe()


def test_a_device_rejection_crosses_the_process_boundary():
    from host_tools.device.link import Ack, CommandRejected

    ack = Ack(acked_id=0x80, acked_counter=3, accepted=False, reason="TRAVEL_LIMIT", step=3,
              command_code="START_SEQUENCE", wall_s=1.5, status_frames_before=7)
    original = CommandRejected("START_SEQUENCE", ack)
    copy = pickle.loads(pickle.dumps(original))
    assert type(copy) is CommandRejected and str(copy) == str(original) and copy.ack == original.ack


@pytest.mark.slow
@pytest.mark.parametrize("command", ["compare", "demo"])
def test_a_device_rejection_in_the_workers_is_one_line(command, tmp_path):
    cfg = tmp_path / "limit.toml"
    cfg.write_text("[gimbal]\ninner_travel_limit_deg = 400\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "sins.blf").write_bytes(b"an earlier result")
    before = snapshot(out)
    # 4 min: past one OPT8 period (224 s), which compare and demo now require before emulating
    result = run_host([command, "--errors", cfg, "--duration", "4m", "--sequence", "OPT8", "--out", out])
    assert_promise(result, (1,))           # stderr also holds the progress bar; the error is its last line
    assert "error:" in result.err.splitlines()[-1] and "TRAVEL_LIMIT" in result.err.splitlines()[-1], result.err
    assert_unchanged(before, result)
    assert not leftovers(out)


def test_a_sequence_longer_than_the_device_takes_is_refused_before_the_bus_opens(tmp_path):
    steps = " ".join(["Az+", "Dz-"] * 5000)
    log = tmp_path / "r.log"
    line = _one_line_error(run_host(["run", "--interface", "virtual", "--channel", "nodev16", "--sequence", steps,
                                     "-o", log, "--timeout", "0.2"]))
    assert "64" in line and not log.exists()


@pytest.mark.parametrize("argv", [
    ["compare", "--errors", str(ERRORFREE), "--duration", "60", "--seed", "-1"],
    ["demo", "--duration", "60", "--seed", "-1"],
    ["compare", "--errors", str(ERRORFREE), "--duration", "3s"],
    ["validate", "Az+ Dz-", "--dwell", "1e300"],
    ["validate", "Az+ Dz-", "--rate", "1e-300"],
    ["design", "--length", "4", "--dwell", "1e300"],
    ["validate", "Az+ Dz-", "--plot", "x.txt"],
    ["validate", "Az+ Dz-", "--plot", "/tmp"],
    ["validate", "Az+ Dz-", "--heading", "nan"],
    ["validate", "Az+ Dz-", "--heading", "inf", "--json"],
    ["inspect", "{log}", "--bitrate", "0"],
    ["inspect", "{log}", "--bitrate", "-5"],
    ["inspect", "{log}", "--duration", "nan"],
    ["record", "--interface", "virtual", "--channel", "x16", "-o", "{tmp}/r.log", "--duration", "nan"],
])
def test_nonsense_values_are_one_line_before_any_work(argv, bases, tmp_path):
    argv = [a.format(log=bases["classic.log"], tmp=tmp_path) for a in argv]
    _one_line_error(run_host(argv, cwd=tmp_path))
    assert not list(tmp_path.iterdir()), list(tmp_path.iterdir())


@pytest.mark.parametrize("flag", ["-o", "--plot"])
def test_compare_outputs_are_checked_before_the_emulation(flag, tmp_path):
    existing = tmp_path / "a_file"
    existing.write_text("x")
    argv = ["compare", "--errors", ERRORFREE, "--duration", "60"]
    bad = ["--out", existing / "sub"] if flag == "-o" else ["--out", tmp_path / "o", "--plot", "/proc/self/p.png"]
    result = run_host(argv + bad)
    _one_line_error(result)
    assert existing.read_text() == "x" and not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["decode", "nav"])
def test_output_that_is_a_folder(command, bases, tmp_path):
    folder = tmp_path / "out.npz"
    folder.mkdir()
    _one_line_error(run_host([command, bases["classic.log"], "-o", folder]))
    assert not leftovers(tmp_path) and folder.is_dir()


@pytest.mark.parametrize("command", ["decode", "nav"])
def test_output_in_a_folder_that_cannot_be_written(command, bases):
    _one_line_error(run_host([command, bases["classic.log"], "-o", "/proc/self/out.npz"]))


def test_a_decoded_file_with_a_huge_increment(decoded, tmp_path):
    with np.load(decoded) as npz:
        data = {k: npz[k] for k in npz.files}
    data["imu_dtheta_rad"] = data["imu_dtheta_rad"].copy()
    data["imu_dtheta_rad"][50, 0] = 1e300
    bad = tmp_path / "huge.npz"
    np.savez(bad, **data)
    line = _one_line_error(run_host(["nav", bad, "-o", tmp_path / "n.npz"]))
    assert "imu_dtheta_rad" in line


def test_a_truncated_mf4_prints_one_clean_line(bases, tmp_path):
    data = bases["classic.mf4"].read_bytes()
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(data[: len(data) // 3])
    result = run_host(["decode", cut, "-o", tmp_path / "d.npz"])
    assert_promise(result, (1,))


# --- earlier results lost ---------------------------------------------------------------

def test_decode_of_no_frames_keeps_the_earlier_output(bases, decoded, tmp_path):
    out = tmp_path / "good.npz"
    out.write_bytes(decoded.read_bytes())
    renamed = tmp_path / "renamed.log"
    renamed.write_bytes(bases["classic.blf"].read_bytes())
    before = snapshot(out)
    result = run_host(["decode", renamed, "-o", out])
    assert_promise(result, (1, 2))
    assert_unchanged(before, result)
    assert "blf" in result.err.lower() and "cut short" not in result.err, result.describe()


def test_nav_refuses_to_overwrite_its_input(decoded, tmp_path):
    own = tmp_path / "x.npz"
    own.write_bytes(decoded.read_bytes())
    before = snapshot(own)
    _one_line_error(run_host(["nav", own, "-o", own]))
    assert_unchanged(before)


def test_nav_checks_the_plot_path_before_writing(decoded, tmp_path):
    out = tmp_path / "n.npz"
    out.write_bytes(b"an earlier result")
    before = snapshot(out)
    _one_line_error(run_host(["nav", decoded, "-o", out, "--plot", tmp_path / "nonexistent" / "p.png"]))
    assert_unchanged(before)


def test_run_without_a_device_keeps_the_earlier_log(tmp_path):
    log = tmp_path / "existing.log"
    log.write_bytes(b"(0.0) can0 123#00\n")
    before = snapshot(log)
    result = run_host(["run", "--interface", "virtual", "--channel", "nobody16", "--sequence", "OPT8", "-o", log,
                       "--timeout", "0.3"])
    assert_promise(result, (1,))
    assert_unchanged(before, result)
    assert not leftovers(tmp_path)


# --- wrong answers ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def rebooted(bases, tmp_path_factory):
    """The recording, a 3 s outage, then the device again from power-on (counters from 0)."""
    frames = _frames(bases["classic.blf"])
    shift = frames[-1].timestamp - frames[0].timestamp + 3.0
    again = [can.Message(timestamp=m.timestamp + shift, arbitration_id=m.arbitration_id, data=m.data,
                         is_extended_id=m.is_extended_id, is_fd=m.is_fd, bitrate_switch=m.bitrate_switch)
             for m in frames]
    return write_frames(tmp_path_factory.mktemp("reboot") / "rebooted.log", frames + again)


def test_decode_splits_the_stream_at_a_reboot(rebooted, tmp_path):
    out = tmp_path / "d.npz"
    result = run_host(["decode", rebooted, "-o", out])
    assert_promise(result, (0,))
    assert "reboot" in result.out + result.err, result.describe()
    with np.load(out) as npz:
        assert npz["imu_run_start"].tolist()[0] == 0 and len(npz["imu_run_start"]) == 2
        assert npz["gap_length"].sum() == 0, npz["gap_length"]


def _speed(out: str) -> float:
    """The device's speed against wall time from inspect's note ("(8.65x)"), 1.0 without a note."""
    found = re.search(r"wall time \(([\d.]+)x\)", out)
    return float(found.group(1)) if found else 1.0


def test_inspect_reports_a_reboot_and_no_false_speed(bases, rebooted):
    result = run_host(["inspect", rebooted])
    assert_promise(result, (0,))
    assert "reboot" in result.out, result.out
    # the recording ran faster than real time; the outage must not change the figure
    assert _speed(result.out) == pytest.approx(_speed(run_host(["inspect", bases["classic.blf"]]).out), rel=0.05)


def test_nav_navigates_a_log_with_a_reboot(rebooted, tmp_path):
    result = run_host(["nav", rebooted, "-o", tmp_path / "n.npz"])
    assert_promise(result, (0,))
    assert "reboot" in result.out, result.out


@pytest.mark.parametrize("order", ["reversed", "shuffled"])
def test_a_reversed_or_shuffled_log_is_warned(order, bases, tmp_path):
    frames = _frames(bases["classic.blf"])
    frames = frames[::-1] if order == "reversed" else [frames[i] for i in np.random.default_rng(1).permutation(len(frames))]
    log = write_frames(tmp_path / f"{order}.log", frames)
    for argv in (["decode", log, "-o", tmp_path / "d.npz"], ["inspect", log]):
        result = run_host(argv)
        assert_promise(result)
        assert "order" in (result.out + result.err), result.describe()


def test_inspect_warns_when_the_wall_clock_steps_back(bases, tmp_path):
    frames = _frames(bases["classic.blf"])
    half = len(frames) // 2
    stepped = frames[:half] + [can.Message(timestamp=m.timestamp - 2.0, arbitration_id=m.arbitration_id, data=m.data,
                                           is_extended_id=False, is_fd=m.is_fd, bitrate_switch=m.bitrate_switch)
                               for m in frames[half:]]
    result = run_host(["inspect", write_frames(tmp_path / "stepped.log", stepped)])
    assert_promise(result, (0,))
    assert "clock" in result.out and "back" in result.out, result.out


def test_out_of_table_values_are_corrupt(bases, tmp_path):
    frames = _frames(bases["classic.blf"])
    t = frames[len(frames) // 2].timestamp
    odd = [_sealed("DeviceStatus", {"State": 13, "Phase": 3}, 0, t)]
    log = write_frames(tmp_path / "odd.log", sorted(frames + odd, key=lambda m: m.timestamp))
    inspect = run_host(["inspect", log])
    assert_promise(inspect, (0,))
    assert " 13 " not in inspect.out and "out of the DBC" in inspect.out, inspect.out
    out = tmp_path / "d.npz"
    assert_promise(run_host(["decode", log, "-o", out]), (0,))
    with np.load(out) as npz:
        assert 13 not in npz["msg.DeviceStatus.State"].tolist()
        assert npz["integrity.DeviceStatus.range_errors"] == 1


def test_validate_json_is_json(tmp_path):
    result = run_host(["validate", "Az+ Dz-", "--json"])
    assert_promise(result, (0, 1))
    json.loads(result.out, parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))


def test_a_truth_file_beyond_the_pole(decoded, tmp_path):
    truth = tmp_path / "truth.npz"
    np.savez(truth, time_s=[0.0], latitude_deg=[95.0], longitude_deg=[0.0], height_m=[0.0],
             velocity_enu_mps=[[0.0, 0.0, 0.0]], heading_deg=[0.0], pitch_deg=[0.0], roll_deg=[0.0])
    assert "latitude" in _one_line_error(run_host(["nav", decoded, "-o", tmp_path / "n.npz", "--truth", truth]))


# --- messages ---------------------------------------------------------------------------

def test_argparse_errors_are_one_line():
    for argv in (["decode"], ["nav"], ["no-such-command"], ["validate", "Az+", "--rate", "x"], []):
        _one_line_error(run_host(argv))


def test_an_unknown_sequence_name_lists_the_built_ins(tmp_path):
    line = _one_line_error(run_host(["run", "--interface", "virtual", "--channel", "n16", "--sequence", "OPT9",
                                     "-o", tmp_path / "r.log"]))
    assert all(name in line for name in ("OPT8", "OPT16", "FLIP_Z")), line


def test_a_candump_log_named_asc_is_a_format_mismatch(bases, tmp_path):
    named = tmp_path / "candump.asc"
    named.write_bytes(bases["classic.log"].read_bytes())
    result = run_host(["decode", named, "-o", tmp_path / "d.npz"])
    assert_promise(result, (1, 2))
    assert "format" in result.err and "asc" in result.err, result.describe()


def test_nav_of_a_cut_log_suggests_decoding_it(bases, tmp_path):
    data = bases["classic.log"].read_bytes()
    cut = tmp_path / "cut.log"
    cut.write_bytes(data[: len(data) // 2 + 7])      # inside a line (the lines have one length)
    result = run_host(["nav", cut, "-o", tmp_path / "n.npz"])
    assert_promise(result, (1, 2))
    assert "rins-host decode" in result.err, result.describe()


def test_nav_of_a_partial_decode_says_so(bases, tmp_path):
    data = bases["classic.log"].read_bytes()
    cut = tmp_path / "cut.log"
    cut.write_bytes(data[: len(data) // 2 + 7])      # inside a line (the lines have one length)
    partial = tmp_path / "partial.npz"
    assert run_host(["decode", cut, "-o", partial]).status == 1
    result = run_host(["nav", partial, "-o", tmp_path / "n.npz"])
    assert_promise(result, (0,))
    assert "stopped early" in result.out, result.out


@pytest.mark.slow
def test_rins_fw_whose_remote_server_goes_away_says_one_line(tmp_path):
    """rins-fw on a python-can-remote bus whose server is killed: one line, exit 1 (it printed
    four chained tracebacks)."""
    import socket
    import subprocess
    import sys
    import time

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0",
                               "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    firmware = None
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.2)
        err = tmp_path / "fw.err"
        with open(err, "w") as sink:
            firmware = subprocess.Popen([sys.executable, "-m", "firmware_sim.cli", "--interface", "remote",
                                         "--channel", f"ws://127.0.0.1:{port}/"], stdout=subprocess.DEVNULL,
                                        stderr=sink)
            deadline = time.monotonic() + 30
            while "SIGINT/SIGTERM stops" not in err.read_text() and time.monotonic() < deadline:
                time.sleep(0.2)
            server.kill()
            server.wait(10)
            status = firmware.wait(30)
        text = err.read_text()
        assert status == 1 and "Traceback" not in text and "Exception ignored" not in text, text
        assert text.strip().splitlines()[-1].startswith("rins-fw: error: the bus failed"), text
    finally:
        for proc in (firmware, server):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)


def test_inspect_of_an_fd_log_in_csv(bases):
    """python-can's CSV keeps no FD flag: a 48-byte frame read back is 'classic' (found by the
    large corpus: inspect raised in the bus-load sum)."""
    assert_promise(run_host(["inspect", bases["fd.csv"]]), (0,))
