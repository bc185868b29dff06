"""The statistics every experiment and study reports: one implementation of each.

Experiments compare methods on *the same* draws (noise maps, test clouds, seeds), so the
paired forms are the honest ones: a paired difference's standard error removes the spread
between draws that dominates two unpaired error bars, and McNemar's exact test compares two
success/failure methods on the same trials.

Example:
    >>> from salnet.experiments.stats import paired_difference, wilson_interval
    >>> paired_difference([3.0, 5.0, 4.0], [1.0, 4.0, 2.0])
    (1.6666666666666667, 0.333...)
    >>> [round(v, 4) for v in wilson_interval(5, 10)]
    [0.2366, 0.7634]
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "mcnemar_exact",
    "paired_difference",
    "significantly_below",
    "standard_error",
    "wilson_interval",
]

#: the two-sided 95 % normal quantile.
Z95 = 1.959964


def standard_error(values: Sequence[float] | np.ndarray) -> float:
    """Standard error of the mean, ``std(x, ddof=1) / sqrt(n)``; ``nan`` for fewer than 2."""
    x = np.asarray(values, dtype=float).ravel()
    return float(np.std(x, ddof=1) / math.sqrt(len(x))) if len(x) > 1 else float("nan")


def paired_difference(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
) -> tuple[float, float]:
    """``(mean(a - b), standard_error(a - b))`` over paired draws (``a[i]`` and ``b[i]`` share
    draw ``i``).

    Raises:
        ValueError: when ``a`` and ``b`` have different lengths or are empty.
    """
    x, y = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if len(x) != len(y) or not len(x):
        raise ValueError(
            f"paired_difference: expected two equal, non-empty sequences, got {len(x)} and "
            f"{len(y)} values"
        )
    d = x - y
    return float(d.mean()), standard_error(d)


def significantly_below(diff: float, se: float, *, sigmas: float = 2.0, atol: float = 1e-9) -> bool:
    """Whether a paired difference ``diff`` lies below 0 by more than ``sigmas`` standard errors
    (and by more than ``atol``).

    A ``nan`` standard error (a single draw, e.g. the clean task at noise 0, which is
    deterministic) counts as 0: the difference is then below exactly when ``diff < -atol``. The
    comparison never passes silently on a ``nan`` (``x < -nan`` is always false).

    Raises:
        ValueError: for a ``nan`` difference, or a negative ``sigmas`` / ``atol``.
    """
    if math.isnan(diff):
        raise ValueError("significantly_below: diff is nan, expected a number")
    if sigmas < 0 or atol < 0:
        raise ValueError(
            f"significantly_below: expected sigmas >= 0 and atol >= 0, got {sigmas}, {atol}"
        )
    spread = 0.0 if math.isnan(se) else sigmas * se
    return diff < -max(spread, atol)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % for the default z).

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = successes / n``.

    Raises:
        ValueError: unless ``0 <= successes <= n`` and ``n >= 1``.
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(
            f"wilson_interval: expected 0 <= successes <= n, n >= 1; got {successes}/{n}"
        )
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: the binomial test of ``only_a`` successes in
    ``only_a + only_b`` discordant pairs at 1/2 (1.0 when there is no discordant pair).

    Raises:
        ValueError: for a negative count.
    """
    if only_a < 0 or only_b < 0:
        raise ValueError(f"mcnemar_exact: expected counts >= 0, got {only_a} and {only_b}")
    if only_a + only_b == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(only_a, only_a + only_b, 0.5).pvalue)
