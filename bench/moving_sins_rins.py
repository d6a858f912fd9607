"""SINS against RINS on a moving vehicle, with self-alignment: the README's table.

Increments from the emulator's physics through the seam's direct path (no bus:
``host_tools.emulation.seam.simulated_chunks``, quantised to the classic CAN LSBs), the
vehicle of ``--vehicle`` (default ``config/ship.toml``: moored for 10 minutes, then a
patrol at 10 m/s with turns, rolling, pitching, yawing and heaving throughout), the
sensor errors of ``--errors``. The truth is the emulator's (``VehicleMotion.truth``, as
``rins-fw --truth-out`` writes it). Then ``rins-host nav`` on both decoded files, as a
user would run it: ``--align S`` (self-alignment over the moored start) and
``--align none`` (perfect alignment), each printing the table ``compare`` prints.

    .venv/bin/python bench/moving_sins_rins.py --hours 8 --out /tmp/moving --plot docs/img/moving_sins_rins_8h.png
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_sim.config import load_config  # noqa: E402
from firmware_sim.vehicle import VehicleMotion, load_vehicle_config  # noqa: E402
from host_tools.cli import main as rins_host  # noqa: E402
from host_tools.emulation.seam import simulated_chunks  # noqa: E402
from tests.helpers.imu_source import OPT16, decoded_arrays  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=8.0, help="navigation time after the alignment, h")
    p.add_argument("--errors", default=str(ROOT / "config/navgrade.toml"))
    p.add_argument("--vehicle", default=str(ROOT / "config/ship.toml"))
    p.add_argument("--align", type=float, default=600.0, help="alignment window, s (the moored start)")
    p.add_argument("--method", default="kalman", choices=("analytic", "kalman"))
    p.add_argument("--rate", type=int, default=100, help="IMU rate, Hz")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("/tmp/moving_sins_rins"))
    p.add_argument("--plot", default=None, help="PNG of the aligned run's errors")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    config = load_config(args.errors)
    config = dataclasses.replace(config, imu=dataclasses.replace(config.imu, rate_hz=args.rate),
                                 vehicle=load_vehicle_config(args.vehicle))
    seconds = args.hours * 3600.0 + args.align
    truth = VehicleMotion(config.vehicle, config.site).truth(np.arange(0.0, seconds + 1.0, 1.0))
    np.savez(args.out / "truth.npz", **truth)
    paths = []
    for slug, sequence in (("sins", None), ("rins", OPT16)):
        t0 = time.monotonic()
        arrays = decoded_arrays(simulated_chunks(config, sequence, seconds, seed=args.seed), args.rate)
        np.savez(args.out / f"{slug}.npz", **arrays)
        paths.append(str(args.out / f"{slug}.npz"))
        print(f"{slug}: {len(arrays['imu_sample_counter'])} samples generated in {time.monotonic() - t0:.0f} s",
              flush=True)
    common = [*paths, "--labels", "SINS (fixed at A),RINS OPT16", "--truth", str(args.out / "truth.npz"),
              "--errors", args.errors, "--interval", "10"]
    status = rins_host(["nav", *common, "--align", f"{args.align:g}", "--align-method", args.method,
                        "-o", str(args.out / "nav_aligned.npz")] + (["--plot", args.plot] if args.plot else []))
    print("\n--- the same increments, perfect alignment ---\n", flush=True)
    status |= rins_host(["nav", *common, "--align", "none", "-o", str(args.out / "nav_perfect.npz")])
    return status


if __name__ == "__main__":
    sys.exit(main())
