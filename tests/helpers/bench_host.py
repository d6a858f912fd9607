"""A minimal host written from the DBC alone, for the firmware's own tests: ``BenchHost``
on a python-can ``virtual`` bus, and ``fast_config`` (a short motion and dwell, so a
second of wall time is tens of seconds of simulation)."""

from __future__ import annotations

import collections
import threading
import time

import can

from firmware_sim.config import FirmwareConfig, GimbalConfig, ImuConfig, WatchdogConfig
from firmware_sim.protocol import encode_host_frame, load_database

DB = load_database()
ID = {m.name: m.frame_id for m in DB.messages}
NAME = {v: k for k, v in ID.items()}
def fast_config(*, rate_hz=100, fd=False, timeout_s=1e6, dwell_s=0.5, **gimbal) -> FirmwareConfig:
    return FirmwareConfig(imu=ImuConfig(rate_hz=rate_hz, format="fd" if fd else "classic"),
                          gimbal=GimbalConfig(rate_dps=90.0, dwell_s=dwell_s, **gimbal),
                          watchdog=WatchdogConfig(heartbeat_timeout_s=timeout_s))


class BenchHost:
    """A host on its own virtual bus: sends valid frames, keeps what the device sends.

    A reader thread drains the bus all the time (so the device is never blocked);
    it keeps every non-IMU frame decoded, and the IMU frames raw when ``keep_imu``.
    """

    def __init__(self, channel: str, keep_imu: bool = False, rx_queue_size: int = 0) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=rx_queue_size)
        self.keep_imu = keep_imu
        self.counters = collections.Counter()
        self.frames: list[tuple[str, dict]] = []       # decoded non-IMU frames, in order
        self.imu: list[can.Message] = []
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None:
                continue
            name = NAME.get(msg.arbitration_id, "?")
            if name.startswith("ImuClassic") or name == "ImuFd":
                if self.keep_imu:
                    self.imu.append(msg)
                continue
            decoded = DB.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            with self._cond:
                self.frames.append((name, decoded))
                self._cond.notify_all()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.bus.shutdown()

    def send(self, name: str, counter: int | None = None, **signals) -> int:
        """Send a valid ``name`` frame (next counter unless given); returns its counter."""
        if counter is None:
            counter = self.counters[name] % 16
            self.counters[name] += 1
        self.bus.send(can.Message(arbitration_id=ID[name], data=encode_host_frame(DB, name, counter, signals),
                                  is_extended_id=False))
        return counter

    def wait_imu(self, n: int, timeout_s: float = 10.0) -> list[can.Message]:
        """The first ``n`` IMU frames (``keep_imu``), waiting for them."""
        deadline = time.monotonic() + timeout_s
        while len(self.imu) < n:
            if time.monotonic() > deadline:
                raise TimeoutError(f"only {len(self.imu)} IMU frames")
            time.sleep(0.01)
        return self.imu[:n]

    def wait_for(self, predicate, timeout_s: float = 10.0, start: int = 0):
        """First (index, name, signals) from index ``start`` on that satisfies ``predicate``."""
        deadline = time.monotonic() + timeout_s
        i = start
        with self._cond:
            while True:
                while i < len(self.frames):
                    name, signals = self.frames[i]
                    if predicate(name, signals):
                        return i, name, signals
                    i += 1
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError("no matching frame")
                self._cond.wait(remaining)

    def request(self, name: str, **signals) -> dict:
        """Send a command frame and wait for its CommandAck."""
        start = len(self.frames)
        counter = self.send(name, **signals)
        _, _, ack = self.wait_for(lambda n, s: n == "CommandAck" and s["AckedId"] == ID[name]
                                  and s["AckedCounter"] == counter, start=start)
        return ack

    def command(self, code: int, sequence_id: int = 0, argument: int = 0) -> dict:
        return self.request("HostCommand", CommandCode=int(code), SequenceId=sequence_id, Argument=argument)

    def status(self, predicate=lambda s: True, timeout_s: float = 10.0) -> dict:
        """The next DeviceStatus (after now) that satisfies ``predicate``."""
        return self.wait_for(lambda n, s: n == "DeviceStatus" and predicate(s), timeout_s,
                             start=len(self.frames))[2]
