"""Scalar setting checks shared by every layer of salnet (model, planning, evaluation, learning,
experiments): each rule exists once, here.

Each check raises a ``ValueError`` naming the setting, the value found and what was expected;
bools are never numbers here (``max_iter=True`` is refused). This module imports nothing of
salnet, so the core layers use it without importing the learners;
:mod:`salnet.learning.options` re-exports the checks for the learners and experiments.

Example:
    >>> from salnet.checks import check_discount, check_positive_int
    >>> check_positive_int("horizon", 3.0)
    3
    >>> check_discount("discount", 1.0, allow_one=True)
    1.0
    >>> check_positive_int("max_cycles", 0)
    Traceback (most recent call last):
    ...
    ValueError: max_cycles: expected an integer >= 1, got 0
"""

from __future__ import annotations

import math
import numbers
from typing import Any

__all__ = ["check_discount", "check_finite", "check_l2", "check_positive_int", "is_real"]


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number (Python or numpy), bools excluded."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_finite(name: str, value: Any) -> float:
    """``value`` as a float; raises unless it is a finite real number (bools refused)."""
    if not is_real(value) or not math.isfinite(float(value)):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def check_positive_int(name: str, value: Any, *, minimum: int = 1) -> int:
    """``value`` as an int; raises unless it is an integer ``>= minimum`` (integral floats
    accepted, bools refused)."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not ok and is_real(value) and math.isfinite(float(value)) and float(value).is_integer():
        ok = True
    if not ok or int(value) < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def check_l2(value: Any, name: str = "l2") -> float:
    """The prior strength: a finite real number ``>= 0`` (``True`` is not one)."""
    if not is_real(value) or not math.isfinite(float(value)) or float(value) < 0:
        raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    return float(value)


def check_discount(name: str, value: Any, *, allow_one: bool = False) -> float:
    """A discount in ``[0, 1)`` (``[0, 1]`` with ``allow_one``, e.g. finite horizons)."""
    hi = "1]" if allow_one else "1)"
    if (
        not is_real(value)
        or not (0.0 <= float(value) <= 1.0)
        or (float(value) == 1.0 and not allow_one)
    ):
        raise ValueError(f"{name}: expected a number in [0, {hi}, got {value!r}")
    return float(value)
