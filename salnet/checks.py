"""Setting checks shared by every layer of salnet (model, planning, evaluation, learning,
experiments): each rule exists once, here, and this is the only checks module.

Each check raises a ``ValueError`` (``TypeError`` for a wrong kind of object) naming the
setting, the value found and what was expected; bools are never numbers here (``max_iter=True``
is refused). This module imports nothing of salnet (it is the lowest layer), so every layer uses
it without importing the learners.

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
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "check_choice",
    "check_discount",
    "check_finite",
    "check_fixed_reward",
    "check_flag",
    "check_l2",
    "check_positive_int",
    "is_real",
]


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


def check_choice(name: str, value: Any, choices: Sequence[str] | Mapping[str, Any]) -> str:
    """``value`` if it is one of ``choices`` (the message lists them)."""
    options = list(choices)
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: expected one of {sorted(options)}, got {value!r}")
    return value


def check_fixed_reward(
    fixed: Mapping[Any, Any] | None, num_features: int | None = None, name: str = "fixed_reward"
) -> dict[int, float] | None:
    """``{index: value}`` pinned reward coordinates: integer indices (in ``[0, K)`` when
    ``num_features`` is given) and finite values."""
    if fixed is None:
        return None
    if not isinstance(fixed, Mapping):
        raise TypeError(f"{name}: expected a mapping {{index: value}}, got {type(fixed).__name__}")
    out = {}
    for k, v in fixed.items():
        idx = check_positive_int(f"{name} index", k, minimum=0)
        if num_features is not None and idx >= num_features:
            raise ValueError(f"{name}: index {idx} outside [0, {num_features})")
        out[idx] = check_finite(f"{name}[{idx}]", v)
    return out


def check_flag(name: str, value: Any, *, allow_none: bool = False) -> bool | None:
    """``value`` as a bool: ``True`` / ``False`` (numpy bools too; ``None`` with
    ``allow_none``). Numbers and strings are refused (``"false"`` is not false)."""
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    expected = "True, False or None" if allow_none else "True or False"
    raise ValueError(f"{name}: expected {expected}, got {value!r}")
