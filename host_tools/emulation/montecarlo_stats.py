"""Statistics of a Monte Carlo study: percentiles, CEP, and a ranking with bootstrap confidence.

Percentiles are numpy's (linear interpolation between order statistics). CEP is the
circular error probable about the true position: the radius of the circle centred on
the truth that holds half of the runs' horizontal positions, estimated empirically
from the east and north errors, so it is the median of the radial (horizontal) error
and equals p50 by definition of that estimator.

Ranking: by the 95th percentile of the maximum horizontal error over the run (the
mission's worst, robust against where the Schuler and 24-hour oscillations happen to
stand at the last mark). Confidence from a paired bootstrap: the runs are resampled with
replacement (:data:`BOOTSTRAP_RESAMPLES` times, from a stream seeded by the master seed)
and the same resampled runs are used for every row, which the common random numbers of
the study (run i is the same IMU in every row) make valid; the best row is significantly
better than the second when the 95% interval of their p95 difference excludes zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PERCENTILES = (50.0, 95.0, 99.0)
BOOTSTRAP_RESAMPLES = 2000
CONFIDENCE = 0.95
_BOOTSTRAP_STREAM = 0x626F6F74   # "boot"


def mark_statistics(marks_en_m: np.ndarray) -> dict[str, list[float]]:
    """p50/p95/p99 of the horizontal error and CEP per mark, from east/north errors (runs, K, 2)."""
    horizontal = np.hypot(marks_en_m[..., 0], marks_en_m[..., 1])
    out = {f"p{p:g}_m": np.percentile(horizontal, p, axis=0).tolist() for p in PERCENTILES}
    out["cep50_m"] = np.median(horizontal, axis=0).tolist()
    return out


@dataclass(frozen=True)
class Ranking:
    """Rows ordered by the p95 of the maximum horizontal error, best first, with intervals."""

    order: list[int]
    p95_m: np.ndarray            # (rows,)
    ci_m: np.ndarray             # (rows, 2) bootstrap interval of each row's p95
    difference_m: float          # p95(second) - p95(best); nan with one row
    difference_ci_m: tuple[float, float]

    @property
    def significant(self) -> bool:
        """The best row beats the second at the CONFIDENCE level."""
        return bool(self.difference_ci_m[0] > 0.0)


def rank_rows(max_m: np.ndarray, master_seed: int) -> Ranking:
    """Ranking of the rows of ``max_m`` (rows, runs) by their p95, paired bootstrap (module docstring)."""
    rows, runs = max_m.shape
    rng = np.random.default_rng([int(master_seed), _BOOTSTRAP_STREAM])
    resampled = rng.integers(0, runs, size=(BOOTSTRAP_RESAMPLES, runs))
    boot = np.stack([np.percentile(max_m[r][resampled], 95.0, axis=1) for r in range(rows)])
    point = np.percentile(max_m, 95.0, axis=1)
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    ci = np.percentile(boot, [tail, 100.0 - tail], axis=1).T
    order = [int(i) for i in np.argsort(point, kind="stable")]
    if rows < 2:
        return Ranking(order, point, ci, float("nan"), (float("nan"), float("nan")))
    diff = boot[order[1]] - boot[order[0]]
    low, high = np.percentile(diff, [tail, 100.0 - tail])
    return Ranking(order, point, ci, float(point[order[1]] - point[order[0]]), (float(low), float(high)))


def band_percentiles(band_m: np.ndarray, percentiles=(5.0, 50.0, 95.0, 99.0)) -> np.ndarray:
    """(len(percentiles), B) percentiles over the runs of the horizontal error (runs, B)."""
    return np.percentile(band_m, percentiles, axis=0)
