"""Benchmark: `rins-host design --length 16` with velocity and position metrics for every sequence.

Prints the wall time and peak RSS of the exhaustive meet-in-the-middle search (with the
velocity/position norms and winding of every sequence found, then both rankings), next
to the search space 4^16, and, as a peer measured in the same run, a vectorised brute
force over all 4^10 paths from A, extrapolated to 4^16 (the extrapolation is linear in
the number of paths, so it is a lower bound for brute force: memory would also grow).

    .venv/bin/python bench/bench_design.py [--length N]
"""

from __future__ import annotations

import argparse
import math
import resource
import time

import numpy as np

from host_tools.sequences.design import _END, _motion_keys, design, rank


def brute_force_paths_per_s(length: int = 10) -> float:
    """Enumerate all 4^length paths from A with numpy, sum their keys, keep the closed optimal ones."""
    keys_table = _motion_keys().astype(np.int16)
    t0 = time.perf_counter()
    at = np.zeros(1, dtype=np.int8)
    keys = np.zeros((1, keys_table.shape[1]), dtype=np.int16)
    for _ in range(length):
        code = (4 * at[:, None].astype(np.int16) + np.arange(4)).reshape(-1)
        keys = np.repeat(keys, 4, axis=0) + keys_table[code]
        at = _END[code]
    found = int(np.sum((at == 0) & ~keys.any(axis=1)))
    elapsed = time.perf_counter() - t0
    assert found == design(length, metrics=False).attitude_cancelled   # the peer is a real search
    return 4 ** length / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--length", type=int, default=16)
    args = parser.parse_args()
    t0 = time.perf_counter()
    result = design(args.length, "A", math.radians(10.0), 10.0)
    t_search = time.perf_counter() - t0
    by_velocity, by_position = rank(result, "velocity"), rank(result, "position")
    t_total = time.perf_counter() - t0
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9
    space = 4 ** args.length
    rate = brute_force_paths_per_s()
    print(f"design --length {args.length} (W 10 deg/s, dwell 10 s): search space 4^{args.length} = {space:,} paths")
    print(f"  optimal sequences found: {result.count:,} (of {result.attitude_cancelled:,} that cancel the attitude error)")
    print(f"  search + velocity/position/winding metrics of all: {t_search:.2f} s; with both rankings: {t_total:.2f} s")
    print(f"  peak RSS: {peak_gb:.2f} GB (target < 4 GB); target time < 60 s")
    print(f"  best velocity {result.dv_norm_mps[by_velocity[0]] * 1e3:.4g} mm/s: {result.sequence_text(by_velocity[0])}")
    print(f"  best position {result.dp_norm_m[by_position[0]]:.4g} m: {result.sequence_text(by_position[0])}")
    print(f"peer, numpy brute force over 4^10 paths: {rate:,.0f} paths/s -> 4^{args.length} in "
          f"{space / rate:,.0f} s at best; meet in the middle is {space / rate / t_total:,.0f}x faster")


if __name__ == "__main__":
    main()
