r"""Confidence intervals for the rates the benchmark publishes.

**Wilson score interval.** For :math:`k` successes in :math:`n` independent
episodes, :math:`\hat p = k / n` and the normal quantile :math:`z` (1.96 for
95 %), the interval is

.. math::

    \frac{\hat p + \frac{z^2}{2n} \pm z \sqrt{\frac{\hat p (1 - \hat p)}{n} + \frac{z^2}{4 n^2}}}{1 + \frac{z^2}{n}}.

Unlike the textbook :math:`\hat p \pm z \sqrt{\hat p (1 - \hat p) / n}`, it
stays inside [0, 1] and does not collapse to a point at 0 % or 100 %, where an
expert's success rate and an agent's collision rate often lie (Brown, Cai and
DasGupta, *Interval Estimation for a Binomial Proportion*, Statistical Science,
2001, recommend it for any :math:`n`).

**Hierarchical bootstrap.** A learned method's figure stands on training seeds
and, within each, test episodes: two sources of spread. :func:`bootstrap_interval`
resamples the seeds with replacement, then the episodes within each drawn seed,
and takes the mean over the drawn seeds of a per-seed statistic each time (the
mean by default; a percentile for the 5th-percentile clearance); the 2.5th and 97.5th
percentiles of those resampled means are the 95 % interval (the percentile
bootstrap, Efron and Tibshirani, *An Introduction to the Bootstrap*, 1993). With
one seed it is the ordinary bootstrap over episodes. With few seeds the seed
level is resampled from few values, so the interval says how the figure varies
over these seeds' episodes more than over all possible seeds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._validation import check_positive_int

#: The normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (module docstring) of ``successes`` out of ``trials``.

    Args:
        successes: :math:`k`, in ``[0, trials]``.
        trials: :math:`n`, >= 1.
        z: The normal quantile, > 0 (:data:`Z95` for 95 %).

    Returns:
        ``(low, high)``, with ``0 <= low <= k / n <= high <= 1``.
    """
    n = check_positive_int("trials", trials)
    k = check_positive_int("successes", successes, minimum=0)
    if k > n:
        raise ValueError(f"successes must lie in [0, trials = {n}], got {k}")
    if not z > 0.0:
        raise ValueError(f"z must be > 0, got {z}")
    p = k / n
    centre = p + z * z / (2.0 * n)
    spread = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    scale = 1.0 + z * z / n
    # Exactly 0 and 1 at the ends, where rounding could put them a hair outside [0, 1].
    low = 0.0 if k == 0 else (centre - spread) / scale
    high = 1.0 if k == n else (centre + spread) / scale
    return low, high


def half_width(interval: tuple[float, float], estimate: float) -> float:
    """The larger distance from ``estimate`` to either end of ``interval``: the "±" of an asymmetric interval."""
    return max(estimate - interval[0], interval[1] - estimate)


def _mean_of_rows(values: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(values.mean(axis=-1))


def bootstrap_interval(
    groups: Sequence[ArrayLike],
    resamples: int = 2000,
    seed: int = 0,
    level: float = 0.95,
    statistic: Callable[[NDArray[np.float64]], NDArray[np.float64]] = _mean_of_rows,
) -> tuple[float, tuple[float, float]]:
    """The mean over seeds of a per-seed statistic, and its hierarchical percentile-bootstrap interval (module docstring).

    Args:
        groups: One array of per-episode values per training seed (e.g. 0/1 successes, clearances [m]),
            each non-empty and finite.
        resamples: Bootstrap resamples, >= 100.
        seed: Seeds the resampling, so that the same data give the same interval.
        level: The interval's coverage, in (0, 1).
        statistic: Reduces the last axis of an ``(..., episodes)`` array, e.g. ``lambda v: np.percentile(v, 5,
            axis=-1)``; the mean by default.

    Returns:
        ``(estimate, (low, high))``.
    """
    if len(groups) == 0:
        raise ValueError("groups must hold at least one seed's values, got none")
    values = [np.asarray(group, dtype=np.float64).ravel() for group in groups]
    for index, group in enumerate(values):
        if group.size == 0 or not np.all(np.isfinite(group)):
            raise ValueError(f"groups[{index}] must be a non-empty array of finite values, got {group.size} values")
    check_positive_int("resamples", resamples, minimum=100)
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    estimate = float(np.mean([statistic(group) for group in values]))
    chosen = rng.integers(len(values), size=(resamples, len(values)))
    inner = np.empty(chosen.shape)
    for index, group in enumerate(values):
        slots = chosen == index
        # Each draw of a seed gets its own resample of that seed's episodes.
        inner[slots] = statistic(rng.choice(group, size=(int(slots.sum()), group.size)))
    means = inner.mean(axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return estimate, (float(low), float(high))
