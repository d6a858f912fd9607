"""Socket-level SocketCAN check: python-can and can-utils on one vcan interface.

Run where the interface is up (scripts/vcan/vcan-up.sh), inside the VM or on a host
with vcan. It sends classic and CAN FD frames from one python-can ``socketcan`` bus to
another, sends two more with can-utils' ``cansend``, and logs all of them with
``candump -L``. It judges nothing: it writes what it sent and what it saw into
OUT_DIR (``socket_check.json``, ``candump.log``) for the test on the host to compare.

Usage: python socket_check.py CHANNEL OUT_DIR
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can

RECEIVE_TIMEOUT_S = 60.0   # a guest starved by a busy host (load 16) missed 10 s


def frame_record(msg: can.Message) -> dict:
    """The fields a loopback must keep: identifier, frame kind, payload."""
    return {
        "arbitration_id": msg.arbitration_id,
        "is_extended_id": msg.is_extended_id,
        "is_fd": msg.is_fd,
        "bitrate_switch": msg.bitrate_switch,
        "data": bytes(msg.data).hex(),
    }


def python_frames() -> list[can.Message]:
    """Classic (standard and extended id) and FD (64 and 12 bytes, with and without BRS)."""
    return [
        can.Message(arbitration_id=0x123, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE0, data=b"\x01\x02\x03", is_extended_id=True),
        can.Message(arbitration_id=0x124, data=bytes(range(64)), is_extended_id=False,
                    is_fd=True, bitrate_switch=True),
        can.Message(arbitration_id=0x125, data=bytes(range(100, 112)), is_extended_id=False,
                    is_fd=True, bitrate_switch=False),
    ]


# cansend's syntax: ID#DATA for classic, ID##<flags nibble>DATA for FD (1 = bit-rate switch).
CANSEND_FRAMES = {
    "321#DEADBEEF": can.Message(arbitration_id=0x321, data=bytes.fromhex("DEADBEEF"),
                                is_extended_id=False),
    "322##1" + bytes(range(64, 128)).hex(): can.Message(
        arbitration_id=0x322, data=bytes(range(64, 128)), is_extended_id=False,
        is_fd=True, bitrate_switch=True),
}


def main(channel: str, out_dir: Path) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    expected = python_frames() + list(CANSEND_FRAMES.values())
    received: list[dict] = []
    with open(out_dir / "candump.log", "wb") as dump_file:
        dump = subprocess.Popen(["candump", "-L", "-n", str(len(expected)), channel],
                                stdout=dump_file, stderr=subprocess.STDOUT)
        try:
            with can.Bus(interface="socketcan", channel=channel, fd=True) as sender, \
                    can.Bus(interface="socketcan", channel=channel, fd=True) as receiver:
                time.sleep(1.0)  # let candump bind its socket (no readiness signal)
                for msg in python_frames():
                    sender.send(msg, timeout=RECEIVE_TIMEOUT_S)
                    got = receiver.recv(timeout=RECEIVE_TIMEOUT_S)
                    received.append(frame_record(got) if got else None)
                for spec in CANSEND_FRAMES:
                    subprocess.run(["cansend", channel, spec], check=True,
                                   timeout=RECEIVE_TIMEOUT_S)
                    got = receiver.recv(timeout=RECEIVE_TIMEOUT_S)
                    received.append(frame_record(got) if got else None)
            dump_rc = dump.wait(timeout=RECEIVE_TIMEOUT_S)
        finally:
            if dump.poll() is None:
                dump.kill()
                dump.wait()
                dump_rc = "killed"
    result = {
        "channel": channel,
        "python_can_version": can.__version__,
        "sent": [frame_record(m) for m in expected],
        "received": received,
        "candump_rc": dump_rc,
    }
    (out_dir / "socket_check.json").write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: socket_check.py CHANNEL OUT_DIR")
    sys.exit(main(sys.argv[1], Path(sys.argv[2])))
