"""Real SocketCAN end to end (issue 6): vcan0, python-can's socketcan interface,
can-utils, and rins-fw and rins-host run as two processes; classic CAN and CAN FD.

The job (scripts/vcan/loopback.sh) runs once per session, on the host when its kernel
has vcan, else inside a QEMU VM (tests/vcan/conftest.py); these tests judge its results
here on the host: exit statuses, the frames seen, and the candump log read back by
python-can, ``cantools decode`` and ``rins-host decode``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from host_tools.contract.dbc import load_database
from host_tools.sequences.motions import parse_sequence
from tests.helpers.e2e_witness import assert_device_lost_nothing, e2e_figures, frames_of

pytestmark = pytest.mark.vcan

REPO_ROOT = Path(__file__).resolve().parents[2]
DBC = REPO_ROOT / "dbc" / "rins_gimbal.dbc"
BIN = Path(sys.executable).parent
# The built-in OPT8 as the fixed conventions state it (the host knows only its name).
OPT8 = parse_sequence("Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+")
IMU_RATE_HZ = 100    # scripts/vcan/loopback.toml
MODES = ("classic", "fd")


def frame_key(msg: can.Message) -> tuple:
    return (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.bitrate_switch, bytes(msg.data))


def record_key(rec: dict) -> tuple:
    return (rec["arbitration_id"], rec["is_extended_id"], rec["is_fd"], rec["bitrate_switch"],
            bytes.fromhex(rec["data"]))


def test_vcan_interface_is_up_with_fd_mtu(loopback_run):
    assert loopback_run.exit_status == 0, loopback_run.diagnostics()
    assert loopback_run.read("vcan-up.rc") == "0", loopback_run.read("vcan-up.log")
    assert "mtu 72" in loopback_run.read("vcan-up.log")


def socket_check_result(run) -> dict:
    """What socket_check.py sent and saw (it writes that only when it ran to the end)."""
    assert run.read("socket.rc") == "0", run.read("socket.log") + "\n" + run.diagnostics()
    return json.loads(run.read("socket/socket_check.json"))


def test_python_can_socketcan_carries_classic_and_fd(loopback_run):
    result = socket_check_result(loopback_run)
    sent = [record_key(r) for r in result["sent"]]
    received = [record_key(r) if r else None for r in result["received"]]
    assert received == sent
    assert any(key[2] for key in sent) and any(not key[2] for key in sent)  # FD and classic


def test_candump_logged_every_frame(loopback_run):
    """candump -L saw the python-can and cansend frames; python-can's reader reads its log."""
    result = socket_check_result(loopback_run)
    assert result["candump_rc"] == 0
    logged = [frame_key(m) for m in can.CanutilsLogReader(loopback_run.out_dir / "socket" / "candump.log")]
    assert logged == [record_key(r) for r in result["sent"]]


def decode_with_rins_host(log: Path, out: Path) -> dict:
    done = subprocess.run([BIN / "rins-host", "decode", log, "-o", out],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"rins-host decode {log.name}: {done.stderr.strip()}"
    with np.load(out, allow_pickle=False) as npz:
        return {key: npz[key] for key in npz.files}


def motions_executed(decoded: dict, db) -> list[str]:
    """The motions DeviceStatus reported while rotating, consecutive repeats merged."""
    status = db.get_message_by_name("DeviceStatus")
    motion_names = status.get_signal_by_name("Motion").choices
    rotating = int(next(k for k, v in status.get_signal_by_name("Phase").choices.items() if str(v) == "ROTATING"))
    motions = decoded["msg.DeviceStatus.Motion"].astype(int)
    phases = decoded["msg.DeviceStatus.Phase"].astype(int)
    names: list[str] = []
    for code in motions[phases == rotating]:
        name = str(motion_names[int(code)])
        if not names or names[-1] != name:
            names.append(name)
    return names


@pytest.mark.parametrize("mode", MODES)
def test_two_process_run_over_socketcan(loopback_run, mode, tmp_path):
    d = loopback_run.out_dir / mode
    assert d.is_dir(), loopback_run.diagnostics()
    context = (f"\n--- rins-fw\n{loopback_run.read(f'{mode}/fw.log')}\n--- rins-host run\n"
               f"{loopback_run.read(f'{mode}/host.out')}\n{loopback_run.read(f'{mode}/timing.env')}")
    assert loopback_run.read(f"{mode}/host.rc") == "0", context
    assert loopback_run.read(f"{mode}/fw.rc") == "0", context

    # The IMU went out as asked: one ImuFd frame (FD, bit-rate switch) per sample, or
    # classic frames only.
    db = load_database()
    candump_log = d / "candump.log"
    frames = list(can.CanutilsLogReader(candump_log))
    assert frames, "candump logged nothing"
    imu_fd_id = db.get_message_by_name("ImuFd").frame_id
    fd_frames = [m for m in frames if m.is_fd]
    if mode == "fd":
        assert fd_frames and all(m.arbitration_id == imu_fd_id and m.bitrate_switch for m in fd_frames)
    else:
        assert not fd_frames

    # cantools reads candump's log, FD lines included, and knows every frame on the bus.
    with open(candump_log, "rb") as log:
        decoded_text = subprocess.run([BIN / "cantools", "decode", "--single-line", DBC], stdin=log,
                                      capture_output=True, text=True, timeout=300)
    assert decoded_text.returncode == 0, decoded_text.stderr
    lines = decoded_text.stdout.splitlines()
    assert len(lines) == len(frames)
    assert not [line for line in lines if "Unknown frame id" in line]

    # Nothing lost or damaged on the bus; rins-host decode's counter errors are the E2E rule on
    # candump's order, which is none unless the kernel delivered frames out of order
    # (docs/vcan.md: a CI run of 2026-12-16); no CRC or length error.
    assert_device_lost_nothing(db, frames)
    decoded = decode_with_rins_host(candump_log, tmp_path / "candump.npz")
    integrity = {k: int(v) for k, v in decoded.items() if k.startswith("integrity.") and
                 k.endswith((".crc_errors", ".length_errors"))}
    assert integrity and not any(integrity.values()), integrity
    counter_errors = {m.name: int(decoded[f"integrity.{m.name}.counter_errors"]) for m in db.messages}
    assert counter_errors == {m.name: e2e_figures(m, frames_of(m, frames))["cnt_err"] for m in db.messages}
    assert decoded["unknown_ids"].size == 0

    # The device said who it is, with the DBC version the host holds ("1.0").
    assert decoded["msg.Identity.DbcVersionMajor"].size > 0
    assert (decoded["msg.Identity.DbcVersionMajor"] == 1).all()
    assert (decoded["msg.Identity.DbcVersionMinor"] == 0).all()

    # Every HostCommand was answered by one CommandAck naming its id and counter.
    command_counters = decoded["msg.HostCommand.Counter"].astype(int).tolist()
    assert command_counters, "the host sent no command"
    acks = list(zip(decoded["msg.CommandAck.AckedId"].astype(int).tolist(),
                    decoded["msg.CommandAck.AckedCounter"].astype(int).tolist()))
    host_command_id = db.get_message_by_name("HostCommand").frame_id
    assert sorted(c for i, c in acks if i == host_command_id) == sorted(command_counters)

    # The IMU stream: the format asked for, the configured rate, no gaps.
    assert str(decoded["imu_format"]) == mode
    assert float(decoded["imu_rate_hz"]) == IMU_RATE_HZ
    counters = decoded["imu_sample_counter"]
    gaps = list(zip(decoded["gap_start_counter"].tolist(), decoded["gap_length"].tolist(),
                    decoded["gap_reason"].tolist()))
    assert counters.size > IMU_RATE_HZ, f"only {counters.size} IMU samples"
    assert not gaps, f"IMU gaps (start, length, reason): {gaps[:10]} ({len(gaps)} in all)" + context
    assert (np.diff(counters) == 1).all()

    # The motions OPT8 begins with were executed, in order.
    executed = motions_executed(decoded, db)
    expected = [m.name for m in OPT8]
    assert len(executed) >= 2, f"motions executed: {executed}" + context
    assert executed == expected[:len(executed)], executed
    # STOP lets the motion in progress finish: the encoders end where those motions lead.
    turned_deg = [sum(m.angle_change_deg[axis] for m in OPT8[:len(executed)]) for axis in (0, 1)]
    observed_deg = [float(a[-1] - a[0]) for a in (decoded["gimbal_outer_deg"], decoded["gimbal_inner_deg"])]
    np.testing.assert_allclose(observed_deg, turned_deg, atol=0.5, err_msg=f"motions {executed}")

    # The host's own recording of the same run decodes as cleanly.
    # (its socket got the frames in candump's order: the same counter rule on its own frames)
    own = decode_with_rins_host(d / "host.log", tmp_path / "host.npz")
    own_frames = list(can.CanutilsLogReader(d / "host.log"))
    assert not any(int(v) for k, v in own.items() if k.startswith("integrity.") and k.endswith("_errors")
                   and not k.endswith(".counter_errors"))
    assert {m.name: int(own[f"integrity.{m.name}.counter_errors"]) for m in db.messages} == {
        m.name: e2e_figures(m, frames_of(m, own_frames))["cnt_err"] for m in db.messages}
