"""Model selection shared by every learner: ``l2`` candidates, seeded restarts, the chosen fit.

A model not affine in its parameters (an MLP reward) has a non-concave likelihood (Eq. 5), so
the learners refit it from seeded re-initialisations; several prior strengths ``l2`` are
compared on held-out demonstrations by their log-likelihood (Eq. 3 over the same policy set, no
prior). :func:`fit_and_select` runs every fit and keeps the chosen one, reporting which and why
in ``LearnedModel.selection``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from salnet.checks import check_l2
from salnet.learning.lbfgs import FitResult
from salnet.learning.model import LearnedModel
from salnet.learning.modules import reinitialize
from salnet.model.kernels import is_affine

logger = logging.getLogger(__name__)

__all__ = ["choose_fit", "fit_and_select", "l2_candidates", "restart_seeds", "selection_report"]


def l2_candidates(l2: float | Sequence[float], validation: object) -> list[float]:
    """``l2`` as a list of candidate prior strengths (several need a ``validation`` pair)."""
    values = [l2] if not isinstance(l2, (Sequence, np.ndarray)) or isinstance(l2, str) else l2
    values = [check_l2(v) for v in values]
    if not values:
        raise ValueError("l2: expected a number or a non-empty list of candidates, got []")
    if len(values) > 1 and validation is None:
        raise ValueError(
            f"l2: {len(values)} candidates {values} need validation=(mdp, demonstrations) to "
            "choose between them by held-out likelihood"
        )
    return values


def restart_seeds(seed: int, restarts: int) -> list[int]:
    """Seeds of restarts ``1..k-1`` (restart 0 is the model as given), drawn from a generator
    seeded by ``seed``."""
    gen = torch.Generator().manual_seed(int(seed))
    return [int(s) for s in torch.randint(0, 2**62, (max(restarts - 1, 0),), generator=gen)]


def choose_fit(fits: list[dict[str, Any]], criterion: str) -> int:
    """Index of the chosen fit: the highest held-out log-likelihood (ties: the lower training
    objective) or, without a held-out pair, the lowest training objective."""
    if criterion == "held-out log-likelihood":
        return max(
            range(len(fits)), key=lambda i: (fits[i]["heldout_loglik"], -fits[i]["objective"])
        )
    return min(range(len(fits)), key=lambda i: fits[i]["objective"])


def selection_report(
    fits: list[dict[str, Any]], chosen: int, criterion: str, restarts: int, note: str
) -> dict[str, Any]:
    """The JSON-friendly ``LearnedModel.selection``: candidates, the chosen one and why."""
    c = fits[chosen]
    if criterion == "held-out log-likelihood":
        why = (
            f"highest held-out log-likelihood {c['heldout_loglik']:.6g} of {len(fits)} fits "
            f"(l2 = {c['l2']:g}, restart {c['restart']})"
        )
    else:
        why = (
            f"lowest training objective {c['objective']:.6g} of {len(fits)} fits "
            f"(restart {c['restart']})"
        )
    spread = [f["objective"] for f in fits]
    return {
        "criterion": criterion,
        "restarts": restarts,
        "candidates": fits,
        "chosen": {"l2": c["l2"], "restart": c["restart"]},
        "why": why + (f"; {note}" if note else ""),
        "objective_range": [min(spread), max(spread)],
    }


def fit_and_select(
    model: LearnedModel,
    free: Sequence[torch.Tensor],
    modules: Sequence[tuple[str, nn.Module | None]],
    l2s: Sequence[float],
    restarts: int,
    seed: int,
    optimise: Callable[[float, str], FitResult],
    heldout: Callable[[], float] | None = None,
) -> None:
    """Fits every ``l2`` candidate from every restart and keeps the chosen fit in ``model``.

    Restart 0 starts from the parameters as they are; restart ``r > 0`` from a seeded
    :func:`~salnet.learning.modules.reinitialize` of each module not affine in its parameters
    (an all-affine model has a concave likelihood: one fit per ``l2``). ``optimise(l2, tag)``
    runs one L-BFGS fit from the current parameters and returns its :class:`FitResult`;
    ``heldout()`` (optional) the held-out log-likelihood at the current parameters. Sets
    ``model.result`` and, with several fits or a held-out pair, ``model.selection``
    (:func:`selection_report`).
    """
    affine = all(m is None or is_affine(m) for _, m in modules)
    fits_wanted, note = restarts, ""
    if restarts > 1 and affine:
        fits_wanted = 1
        note = "affine models have a concave log-likelihood: one fit per l2, restarts unused"
        logger.info("restarts=%d: %s", restarts, note)
    elif restarts > 1:
        note = f"the likelihood is not concave in the parameters: {restarts} seeded restarts"
    start = [p.detach().clone() for p in free]
    inits = [start]
    for s in restart_seeds(seed, fits_wanted):
        _put(free, start)
        for name, m in modules:
            if m is not None and not is_affine(m):
                reinitialize(name, m, s)
        inits.append([p.detach().clone() for p in free])
    fits: list[dict[str, Any]] = []
    states: list[list[torch.Tensor]] = []
    results: list[FitResult] = []
    criterion = "held-out log-likelihood" if heldout is not None else "training objective"
    for l2_value in l2s:
        for r, init in enumerate(inits):
            _put(free, init)
            i = len(fits)
            result = optimise(l2_value, "train" if i == 0 else f"train_fit{i}")
            record = {
                "l2": l2_value,
                "restart": r,
                "objective": result.objective,
                "iterations": result.iterations,
                "converged": result.converged,
                "stop_reason": result.stop_reason,
            }
            if heldout is not None:
                record["heldout_loglik"] = heldout()
            fits.append(record)
            states.append([p.detach().clone() for p in free])
            results.append(result)
    chosen = choose_fit(fits, criterion) if len(fits) > 1 else 0
    _put(free, states[chosen])
    model.result = results[chosen]
    if len(fits) > 1 or heldout is not None or restarts > 1:
        model.selection = selection_report(fits, chosen, criterion, restarts, note)
        logger.info("model selection: %s", model.selection["why"])


def _put(params: Sequence[torch.Tensor], values: Sequence[torch.Tensor]) -> None:
    with torch.no_grad():
        for p, v in zip(params, values, strict=False):
            p.copy_(v)
