"""Benchmark of the firmware emulator node (prints figures; not a test).

1. Real-time factor of ``speed=None`` (``rins-fw --speed max``) at 200 Hz, classic and
   FD, on a python-can ``virtual`` bus with a receiver thread draining it (every frame
   is received). Targets: FD >= 50x, classic >= 20x.
2. IMU frame encoding: the block encoder against cantools ``encode(strict=False)`` with
   crccheck per frame, on the same payloads (a ratio in the same run).
3. Where a simulated second goes (same loop, one thread, no receiver thread, CPU time
   of the thread so that other load on the machine does not count): planning (state
   machine, IMU model, quantisers, frame encoding) against sending.
4. Schedule of ``speed=1`` over ``--rt-seconds`` (default 60 s): lateness of each tick's
   wake-up after its absolute deadline (median, p99, max) and the drift (least-squares
   slope of the lateness over the run, and the last tick's lateness). Target: p99 < 2 ms,
   no drift. The peer, measured at the same time in another process: a bare Python loop
   waiting for the same deadlines, which shows what the machine itself allows.

    .venv/bin/python bench/bench_firmware.py                 # full run, about 2.5 min
    .venv/bin/python bench/bench_firmware.py --quick         # 3 s per figure
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import os
import threading
import time

import can
import numpy as np

from firmware_sim.clock import samples_per_tick
from firmware_sim.config import FirmwareConfig, ImuConfig
from firmware_sim.node import FirmwareNode
from firmware_sim.protocol import ClassicImuEncoder, FdImuEncoder, ImuRaw, crc8_frame, crc16_fd_frame, load_database


class Drain:
    """A receiver thread that reads every frame off its own bus on ``channel``."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.bus.recv(timeout=0.05) is not None:
                self.frames += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.bus.shutdown()


def config(fmt: str) -> FirmwareConfig:
    return FirmwareConfig(imu=ImuConfig(rate_hz=200, format=fmt))


def real_time_factor(fmt: str, seconds: float) -> tuple[float, float, int, int]:
    """(sim s per wall s, sim s per CPU s of this process, frames sent, frames received).

    The CPU-time figure counts the node and the receiver thread together; on a shared,
    loaded machine it shows what one free core would give (the GIL serialises the two).
    """
    channel = f"bench-max-{fmt}"
    drain = Drain(channel)
    bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(bus, config(fmt), speed=None)
    t0, c0 = time.perf_counter(), time.process_time()
    node.start()
    time.sleep(seconds)
    node.stop()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    stats = node.stats
    time.sleep(0.2)
    drain.close()
    bus.shutdown()
    return stats.sim_time_s / wall, stats.sim_time_s / cpu, sum(stats.sent.values()), drain.frames


def breakdown(fmt: str, ticks: int) -> tuple[float, float]:
    """ms of CPU time (this thread) per simulated second spent planning and sending."""
    channel = f"bench-breakdown-{fmt}"
    rx = can.Bus(interface="virtual", channel=channel)
    bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(bus, config(fmt), speed=None)
    plan = send = 0.0
    t_end = 0.0
    for _ in range(ticks):
        a = time.thread_time()
        frames, t_end = node._plan_tick(node.samples_per_tick)
        b = time.thread_time()
        for msg in frames:
            node._send(msg)
        send += time.thread_time() - b
        plan += b - a
        while rx.recv(0) is not None:
            pass
    bus.shutdown()
    rx.shutdown()
    return plan / t_end * 1e3, send / t_end * 1e3


def lateness_figures(lateness: np.ndarray, tick_s: float) -> dict[str, float]:
    t = np.arange(len(lateness)) * tick_s
    slope = np.polyfit(t, lateness, 1)[0] if len(lateness) > 2 else float("nan")
    return {"ticks": len(lateness), "tick_ms": tick_s * 1e3, "median_ms": np.median(lateness) * 1e3,
            "p99_ms": np.percentile(lateness, 99) * 1e3, "max_ms": lateness.max() * 1e3,
            "slope_us_per_min": slope * 60e6, "last_ms": lateness[-1] * 1e3,
            "late_2ms": int(np.sum(lateness > 0.002))}


def bare_loop_jitter(seconds: float, tick_s: float) -> dict[str, float]:
    """The peer: an empty Python loop waiting for the same absolute deadlines, run in
    another process at the same time as the node (what the machine and the interpreter
    allow at that moment, with no node in it)."""
    stop = threading.Event()
    t0 = time.perf_counter()
    lateness = []
    for k in range(1, int(seconds / tick_s) + 1):
        deadline = t0 + k * tick_s
        remaining = deadline - time.perf_counter()
        if remaining > 0:
            stop.wait(remaining)
        lateness.append(max(0.0, time.perf_counter() - deadline))
    return lateness_figures(np.array(lateness), tick_s)


def encoder_throughput(fmt: str, n: int = 2000) -> tuple[float, float]:
    """IMU frames/s: the block encoder against the peer, cantools ``encode(strict=False)``
    plus crccheck per frame (the same payloads)."""
    db = load_database()
    rng = np.random.default_rng(0)
    bits = 32 if fmt == "fd" else 21
    block = ImuRaw(np.arange(n, dtype=np.int64), rng.integers(-2 ** (bits - 2), 2 ** (bits - 2), (n, 3)),
                   rng.integers(-2 ** (bits - 2), 2 ** (bits - 2), (n, 3)), np.zeros((n, 3), bool),
                   np.zeros((n, 3), bool), rng.uniform(0, 360, n), rng.uniform(0, 360, n))
    encoder = FdImuEncoder(db) if fmt == "fd" else ClassicImuEncoder(db)
    per_sample = 1 if fmt == "fd" else 4
    dtheta_lsb, dvel_lsb = encoder.dtheta_lsb_rad, encoder.dvel_lsb_mps
    t0 = time.perf_counter()
    for start in range(0, n, 20):                       # 20 samples per call: a 0.1 s tick at 200 Hz
        encoder.encode(ImuRaw(*(getattr(block, f)[start:start + 20] for f in ImuRaw.__dataclass_fields__)))
    block_rate = n * per_sample / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    if fmt == "fd":
        msg = db.get_message_by_name("ImuFd")
        for i in range(n):
            sig = {"Crc": 0, "Counter": i, "OuterAngle": block.outer_deg[i], "InnerAngle": block.inner_deg[i]}
            for j, axis in enumerate("XYZ"):
                sig.update({f"dTheta{axis}": int(block.dtheta[i, j]) * dtheta_lsb, f"dVel{axis}": int(block.dvel[i, j]) * dvel_lsb,
                            f"GyroSat{axis}": 0, f"AccelSat{axis}": 0})
            data = bytearray(msg.encode(sig, strict=False))
            data[0:2] = crc16_fd_frame(msg.frame_id, data).to_bytes(2, "little")
    else:
        msgs = [db.get_message_by_name(m) for m in ("ImuClassicX", "ImuClassicY", "ImuClassicZ")]
        gimbal = db.get_message_by_name("ImuClassicGimbal")
        for i in range(n):
            for j, msg in enumerate(msgs):
                data = bytearray(msg.encode({"Crc": 0, "Counter": i & 0xFFF, "GyroSat": 0, "AccelSat": 0,
                                             "dTheta": int(block.dtheta[i, j]) * dtheta_lsb,
                                             "dVel": int(block.dvel[i, j]) * dvel_lsb}, strict=False))
                data[0] = crc8_frame(msg.frame_id, data)
            data = bytearray(gimbal.encode({"Crc": 0, "Counter": i & 0xFFF, "OuterAngle": block.outer_deg[i],
                                            "InnerAngle": block.inner_deg[i]}, strict=False))
            data[0] = crc8_frame(gimbal.frame_id, data)
    peer_rate = n * per_sample / (time.perf_counter() - t0)
    return block_rate, peer_rate


def jitter(seconds: float) -> dict[str, float]:
    channel = "bench-rt"
    drain = Drain(channel)
    bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(bus, config("classic"), speed=1.0)
    node.start()
    time.sleep(seconds)
    node.stop()
    lateness = np.array(node.clock.lateness_s)
    drain.close()
    bus.shutdown()
    return lateness_figures(lateness, node.samples_per_tick / node.rate_hz)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--max-seconds", type=float, default=10.0, help="wall time of each speed=max run")
    p.add_argument("--rt-seconds", type=float, default=60.0, help="wall time of the speed=1 run")
    p.add_argument("--quick", action="store_true", help="3 s per figure")
    args = p.parse_args()
    if args.quick:
        args.max_seconds = args.rt_seconds = 3.0
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("speed=max, 200 Hz, virtual bus, receiver thread draining:")
    for fmt, target in (("classic", 20), ("fd", 50)):
        factor, cpu_factor, sent, received = real_time_factor(fmt, args.max_seconds)
        print(f"  {fmt:7s}: {factor:6.1f}x real time (target >= {target}x), {cpu_factor:6.1f}x per CPU second; "
              f"{sent} frames sent, {received} received, over {args.max_seconds:g} s")
    print("CPU ms per simulated second, one thread, no receiver thread (the node's own cost):")
    for fmt in ("classic", "fd"):
        plan_ms, send_ms = breakdown(fmt, 200)
        print(f"  {fmt:7s}: plan {plan_ms:5.1f} ms (state machine, IMU model, quantise, encode), "
              f"send {send_ms:5.1f} ms  -> {1e3 / (plan_ms + send_ms):5.1f}x")
    print("IMU frame encoding, frames/s (block encoder vs cantools encode(strict=False) + crccheck per frame):")
    for fmt in ("classic", "fd"):
        block_rate, peer_rate = encoder_throughput(fmt)
        print(f"  {fmt:7s}: block {block_rate:10.0f}/s, cantools+crccheck {peer_rate:8.0f}/s, "
              f"ratio {block_rate / peer_rate:5.1f}")
    tick_s = samples_per_tick(200, 1.0) / 200
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        pool.submit(time.sleep, 0).result()             # the peer's process is up (imports done)
        peer_future = pool.submit(bare_loop_jitter, args.rt_seconds, tick_s)
        j = jitter(args.rt_seconds)
        peer = peer_future.result()
    print(f"speed=1 over {args.rt_seconds:g} s ({j['ticks']} ticks of {j['tick_ms']:g} ms), lateness of the wake-up "
          f"after the absolute deadline (target p99 < 2 ms):")
    for label, f in (("node     ", j), ("bare loop", peer)):
        print(f"  {label}: median {f['median_ms']:.3f} ms, p99 {f['p99_ms']:.3f} ms, max {f['max_ms']:.3f} ms, "
              f"ticks later than 2 ms: {f['late_2ms']}; drift: trend {f['slope_us_per_min']:+.1f} us/min, "
              f"last tick {f['last_ms']:.3f} ms late")
    print(f"  p99 ratio node / bare loop: {j['p99_ms'] / max(peer['p99_ms'], 1e-9):.2f}")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
