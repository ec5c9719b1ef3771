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
"""

from __future__ import annotations

import math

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
