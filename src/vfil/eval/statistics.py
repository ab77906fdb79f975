"""Intervals for success rates: Wilson's score interval for k successes in n trials, and a
seeded bootstrap over training seeds × trials for results pooled over several trained models."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z_95 = 1.959963984540054
"""Two-sided 95 % standard-normal quantile."""


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval (lower, upper) of a success probability, in [0, 1].

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0/n or n/n, which
    is what 5-trial cells need (5/5 gives [0.57, 1])."""
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes}/{trials}")
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


BOOTSTRAP_RESAMPLES = 2000
"""Default number of bootstrap resamples."""


def bootstrap_interval(
    groups: Sequence[Sequence[float]],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile interval (lower, upper) of the pooled success rate, resampling seeds × trials.

    ``groups`` holds one sequence of trial outcomes (1 success, 0 failure) per training seed.
    Each resample draws as many groups as there are, with replacement (the between-seed
    spread), then within each drawn group as many of its trials, with replacement, and takes
    the pooled rate. Seeded and deterministic. Unlike Wilson over pooled trials, it widens when
    the seeds disagree: [[1]*10, [0]*10] gives about [0, 1], [[1, 0]*5]*2 about [0.3, 0.7]."""
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("bootstrap_interval needs at least one group, each with a trial")
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ValueError(f"resamples must be an integer ≥ 1, got {resamples!r}")
    if not 0 < level < 1:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    sizes = np.array([len(g) for g in groups])
    values = np.zeros((len(groups), int(sizes.max())))
    for i, g in enumerate(groups):
        values[i, : len(g)] = np.asarray(g, dtype=float)
    if not np.all((values >= 0) & (values <= 1)):
        raise ValueError("bootstrap_interval: outcomes must lie in [0, 1]")
    rng = np.random.default_rng(seed)
    k, n_max = values.shape
    picked = rng.integers(0, k, size=(resamples, k))  # (B, k) which seeds
    n = sizes[picked]  # (B, k) their trial counts
    draws = (rng.random((resamples, k, n_max)) * n[..., None]).astype(int)  # (B, k, n_max)
    keep = np.arange(n_max)[None, None, :] < n[..., None]
    chosen = values[picked[..., None], draws] * keep
    rates = chosen.sum(axis=(1, 2)) / n.sum(axis=1)
    tail = (1 - level) / 2
    lo, hi = np.quantile(rates, [tail, 1 - tail])
    return (float(lo), float(hi))
