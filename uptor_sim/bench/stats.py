"""Bootstrap intervals for benchmark figures: seeded, vectorised, resampling whole clusters of episodes.

Episodes of one (scenario, seed) share their encounter whatever the drop rate, so pooling drop rates
does not give independent samples: :func:`cluster_bootstrap` resamples clusters (e.g. (scenario, seed))
with replacement and recomputes the statistic on every replicate, so the interval reflects the number
of clusters, not of episodes. With one episode per cluster it is the ordinary bootstrap.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

__all__ = [
    "LEVEL",
    "N_BOOT",
    "Estimate",
    "cluster_bootstrap",
    "cluster_ids",
    "seeds_to_resolve",
]

N_BOOT = 2000
LEVEL = 0.95


@dataclass(frozen=True)
class Estimate:
    """A figure and its bootstrap interval; ``n`` values in ``clusters`` clusters went into it."""

    mean: float
    low: float
    high: float
    n: int
    clusters: int

    @property
    def covers_zero(self) -> bool:
        """The interval holds 0 (or is undefined): no significant difference from 0."""
        return not (self.low > 0.0 or self.high < 0.0)

    def to_json(self) -> dict[str, object]:
        """``{"mean", "ci95", "n", "clusters"}`` with None for undefined numbers (strict JSON)."""

        def finite(value: float) -> float | None:
            return float(value) if math.isfinite(value) else None

        return {
            "mean": finite(self.mean),
            "ci95": [finite(self.low), finite(self.high)],
            "n": self.n,
            "clusters": self.clusters,
        }


def cluster_ids(keys: Sequence[Hashable]) -> np.ndarray:
    """Integer cluster ids ``0..C-1`` for per-value cluster keys (e.g. ``(scenario, seed)``)."""
    index: dict[Hashable, int] = {}
    return np.array([index.setdefault(key, len(index)) for key in keys], dtype=np.int64)


def cluster_bootstrap(
    values: np.ndarray,
    clusters: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    n_boot: int = N_BOOT,
    seed: int = 0,
    level: float = LEVEL,
) -> Estimate:
    """A statistic of the per-row means of ``values`` ``[K, n]`` (or ``[n]``) with a cluster-bootstrap interval.

    Non-finite values are left out of their row's mean. ``statistic`` maps row means ``[K, B]`` to ``[B]``
    (default: the first row's mean); each replicate draws the clusters with replacement, so rows stay
    paired. The interval is the percentile interval at ``level``; replicates where the statistic is
    undefined (e.g. a ratio over 0) are left out, and an interval with fewer than half of them defined is NaN.
    """
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    clusters = np.asarray(clusters, dtype=np.int64)
    statistic = statistic or (lambda means: means[0])
    n = int(np.isfinite(values).any(axis=0).sum())
    if values.shape[1] == 0:
        return Estimate(math.nan, math.nan, math.nan, 0, 0)
    count = int(clusters.max()) + 1
    finite = np.isfinite(values)
    sums = np.stack([np.bincount(clusters, np.where(f, v, 0.0), count) for v, f in zip(values, finite, strict=True)])
    counts = np.stack([np.bincount(clusters, f.astype(np.float64), count) for f in finite])
    with np.errstate(invalid="ignore", divide="ignore"):
        point = float(statistic((sums.sum(axis=1) / counts.sum(axis=1))[:, None])[0])
        draws = np.random.default_rng(seed).integers(0, count, size=(n_boot, count))
        replicates = statistic(sums[:, draws].sum(axis=2) / counts[:, draws].sum(axis=2))
    defined = replicates[np.isfinite(replicates)]
    if defined.size < n_boot / 2:
        return Estimate(point, math.nan, math.nan, n, count)
    low, high = np.quantile(defined, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return Estimate(point, float(low), float(high), n, count)


def seeds_to_resolve(
    cluster_differences: np.ndarray,
    scenarios: int,
    difference: float = 0.10,
    *,
    level: float = LEVEL,
    power: float = 0.8,
) -> float:
    """Seeds per scenario needed to detect a paired difference of ``difference`` with ``power``.

    ``cluster_differences`` are the per-(scenario, seed) mean paired differences of a pilot; with their
    standard deviation ``sd`` the interval's standard error over ``scenarios x seeds`` clusters is
    ``sd / sqrt(scenarios x seeds)``, and a two-sided test at ``level`` detects ``difference`` with ``power``
    when ``(z_level + z_power) x se <= difference``.
    """
    sd = float(np.std(np.asarray(cluster_differences, dtype=np.float64), ddof=1))
    z = NormalDist().inv_cdf((1.0 + level) / 2.0) + NormalDist().inv_cdf(power)
    return (z * sd / difference) ** 2 / scenarios
