"""Paired comparison of two pose estimators on the same instances: the difference of their
ADD(-S) AUCs (or any distance's AUC) with a bootstrap interval over instances, optionally
averaged over several runs of both (masks eroded or dilated, sampling seeds) so that what a
difference leans on shows. Pure math, no file I/O, numpy float64.

Conventions: distances in metres, ``inf`` / ``NaN`` = missed (as in
:mod:`ycb_eval.pose_metrics`); AUCs and their differences in percentage points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ycb_eval.pose_metrics import AUC_MAX_THRESHOLD


@dataclass(frozen=True)
class AucGap:
    """AUC(a) - AUC(b) of paired distances.

    Attributes:
        mean: percentage points, the difference averaged over the runs.
        low, high: the bootstrap interval of ``mean`` (instances resampled with replacement,
            the same resample for every run and both estimators).
        runs: the difference of each run.
        instances: how many instances a run holds.
    """

    mean: float
    low: float
    high: float
    runs: tuple[float, ...]
    instances: int

    @property
    def spread(self) -> tuple[float, float]:
        """(smallest, largest) difference of one run."""
        return min(self.runs), max(self.runs)


def _aucs(d: np.ndarray, max_threshold: float) -> np.ndarray:
    """AUC in percent along the last axis of ``d`` (..., n) metres: the closed form of
    :func:`ycb_eval.pose_metrics.auc`, ``100 * mean(max(0, 1 - d / T)) + 100 * max(d <= T) /
    (n T)``, vectorised over the leading axes."""
    n = d.shape[-1]
    d = np.where(np.isnan(d), np.inf, d)
    within = d <= max_threshold
    area = np.clip(1.0 - d / max_threshold, 0.0, None).mean(axis=-1)
    last = np.where(within, d, 0.0).max(axis=-1)
    return 100.0 * (area + last / (n * max_threshold))


def paired_auc_gap(
    a,
    b,
    resamples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
    max_threshold: float = AUC_MAX_THRESHOLD,
) -> AucGap:
    """AUC(a) - AUC(b), averaged over runs, with a percentile bootstrap interval.

    Args:
        a, b: (n,) or (runs, n) distances in metres of the same n instances (same order) by
            estimators a and b; each row one run (e.g. masks eroded by 2 px, seed 1).
        resamples: bootstrap resamples (>= 1).
        level: the interval's coverage, in (0, 1).
        seed: of the resampling.
        max_threshold: metres, the AUC's range.

    Raises:
        ValueError: shapes that differ or hold no instance, negative distances, bad
            resamples / level / max_threshold.
    """
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"a and b must be (runs, n) of one shape, got {a.shape} and {b.shape}")
    if a.shape[1] == 0 or a.shape[0] == 0:
        raise ValueError("a and b hold no instance")
    if np.any(a < 0) or np.any(b < 0):
        raise ValueError("a and b must be distances >= 0 (inf / NaN: missed)")
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if not max_threshold > 0:
        raise ValueError(f"max_threshold must be > 0, got {max_threshold}")
    n = a.shape[1]
    runs = _aucs(a, max_threshold) - _aucs(b, max_threshold)
    pick = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    boot = (_aucs(a[:, pick], max_threshold) - _aucs(b[:, pick], max_threshold)).mean(axis=0)
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.percentile(boot, [tail, 100.0 - tail])
    return AucGap(float(runs.mean()), float(low), float(high), tuple(map(float, runs)), n)
