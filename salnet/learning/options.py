"""Shared, validated options of the learners (SAL / Table 1 rows and MCE IRL, paper sec. 3.5).

Every learner (:func:`salnet.learning.learn`, :func:`salnet.learning.learn_mce_irl`) and every
experiment checks its settings through the functions and option classes below (the scalar checks
``check_finite`` / ``check_positive_int`` / ``check_l2`` / ``check_discount`` live in
:mod:`salnet.checks`, shared with the model, planning and evaluation layers), so one setting
obeys one rule everywhere (e.g. ``l2=True`` is refused by every learner: a bool is not a prior
strength). Each check raises a ``ValueError`` (``TypeError`` for a wrong kind of object) that
names the field, the value found and what was expected.

Example:
    >>> from salnet.learning.options import OptimizerOptions, check_l2
    >>> OptimizerOptions(max_iter=50).max_iter
    50
    >>> check_l2(True)
    Traceback (most recent call last):
    ...
    ValueError: l2: expected a finite number >= 0, got True
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from salnet.checks import check_discount, check_finite, check_l2, check_positive_int

__all__ = [
    "LEARNERS",
    "OptimizerOptions",
    "PriorOptions",
    "check_choice",
    "check_demonstrations",
    "check_discount",
    "check_finite",
    "check_fixed_reward",
    "check_l2",
    "check_positive_int",
]

#: every method :func:`salnet.learning.learn` accepts: the four rows of Table 1 and MCE IRL.
LEARNERS: tuple[str, ...] = ("sal", "maxent", "amn", "logreg", "mce_irl")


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


def check_demonstrations(demonstrations: Any) -> list:
    """One :class:`~salnet.learning.Demonstration` or a non-empty sequence of them, as a list;
    each must demonstrate at least one state."""
    from salnet.learning.demonstrations import Demonstration

    demos = [demonstrations] if isinstance(demonstrations, Demonstration) else list(demonstrations)
    if not demos:
        raise ValueError("demonstrations: expected at least one Demonstration, got none")
    for i, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise TypeError(
                f"demonstrations[{i}]: expected a Demonstration (salnet.Demonstration.full or "
                f".from_trajectories), got {type(d).__name__}"
            )
        if len(d.states) == 0:
            raise ValueError(f"demonstrations[{i}]: no demonstrated states")
    return demos


@dataclass(frozen=True)
class OptimizerOptions:
    """L-BFGS stopping rules shared by every learner (:func:`salnet.learning.fit`).

    Attributes:
        max_iter: iteration limit, an integer >= 1.
        tol_grad: stop when ``max |grad| <= tol_grad`` (finite, >= 0).
        tol_change: stop on a relative objective change below this (finite, >= 0).
    """

    max_iter: int = 200
    tol_grad: float = 1e-7
    tol_change: float = 1e-12

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_iter", check_positive_int("max_iter", self.max_iter))
        for name in ("tol_grad", "tol_change"):
            value = check_finite(name, getattr(self, name))
            if value < 0:
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class PriorOptions:
    """The Gaussian prior and the normalisation shared by every learner.

    Attributes:
        l2: prior strength (:func:`check_l2`).
        fixed_reward: ``{index: value}`` reward coordinates held fixed (:func:`check_fixed_reward`).
    """

    l2: float = 1e-2
    fixed_reward: Mapping[int, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "l2", check_l2(self.l2))
        object.__setattr__(self, "fixed_reward", check_fixed_reward(self.fixed_reward))
