"""L-BFGS maximisation of the SAL log-likelihood plus an L2 prior (paper section 3.5).

The paper maximises the concave log-likelihood of Eq. 5 with BFGS. We use
``torch.optim.LBFGS`` with a strong-Wolfe line search, one iteration per ``step`` so that every
iteration can be logged, and stop on a gradient tolerance (max-norm) or an objective tolerance
(relative change).

Why the prior is not optional: when the expert is exactly optimal for the features, every
deviation can be made less likely than the expert at once (the neighbourhood is *separable*), the
likelihood increases without bound along a ray of parameters, and the maximum-likelihood
estimate does not exist. :func:`separating_direction` detects this exactly with a linear
programme, since every deviation score is linear in the parameters.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import torch
from scipy.optimize import linprog, minimize
from tqdm.auto import tqdm

from salnet.checks import check_positive_int
from salnet.learning.metrics import Metrics

logger = logging.getLogger(__name__)

__all__ = ["FitResult", "fit", "fit_arrays", "separating_direction"]


@dataclass
class FitResult:
    """What an L-BFGS run did.

    Attributes:
        iterations: L-BFGS iterations taken.
        objective: final objective (negative log-likelihood plus prior), to be minimised.
        grad_norm: final gradient max-norm.
        seconds: wall time of the optimisation.
        converged: whether a tolerance (not ``max_iter``) stopped it.
        stop_reason: ``"grad_tol"``, ``"objective_tol"``, ``"precision_limit"`` (no step
            improves f any more and ``max|grad| <= 1e-6 max(1, |f|)``: converged to float64
            precision), ``"line_search_stalled"`` (no step improves f although the gradient is
            not small: not converged) or ``"max_iter"``.
        history: per-iteration ``{"iteration", "objective", "grad_norm", "seconds"}``.
    """

    iterations: int
    objective: float
    grad_norm: float
    seconds: float
    converged: bool
    stop_reason: str
    history: list[dict[str, float]] = field(default_factory=list)


def _flat_grad(params: Sequence[torch.Tensor]) -> torch.Tensor:
    return torch.cat(
        [(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params]
    )


def fit(
    objective: Callable[[], torch.Tensor],
    params: Sequence[torch.nn.Parameter],
    *,
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    history_size: int = 20,
    metrics: Metrics | None = None,
    tag: str = "train",
    progress: bool = False,
    log_every: int = 1,
    on_iteration: Callable[[int], None] | None = None,
) -> FitResult:
    """Minimises ``objective()`` over ``params`` with L-BFGS (strong-Wolfe line search).

    Args:
        objective: closure returning the scalar loss (negative log posterior).
        params: the leaf parameters to optimise.
        max_iter: iteration limit.
        tol_grad: stop when ``max |grad| <= tol_grad``.
        tol_change: stop when ``|f_k - f_{k-1}| <= tol_change * max(1, |f_k|)``.
        metrics: optional sink (:mod:`salnet.learning.metrics`); records ``{tag}/objective``,
            ``{tag}/grad_norm`` and ``{tag}/seconds`` per iteration.
        progress: show a tqdm progress bar.
        on_iteration: called with the iteration number after each iteration (for extra logging).
    """
    params = list(params)
    max_iter = check_positive_int("max_iter", max_iter)
    opt = torch.optim.LBFGS(
        params,
        lr=1.0,
        max_iter=1,
        max_eval=25,
        history_size=history_size,
        line_search_fn="strong_wolfe",
        tolerance_grad=0.0,
        tolerance_change=0.0,
    )

    cache: dict[str, torch.Tensor] = {}

    def closure() -> torch.Tensor:
        # Memoised on the parameter values: L-BFGS re-evaluates the point it accepted at the
        # start of the next step, and we read the loss and gradient there too.
        x = torch.cat([p.detach().reshape(-1) for p in params])
        if "x" in cache and torch.equal(x, cache["x"]):
            return cache["loss"]
        opt.zero_grad()
        loss = objective()
        if not torch.isfinite(loss):
            raise FloatingPointError(f"objective became {float(loss)}; check features and weights")
        loss.backward()  # type: ignore[no-untyped-call]  # torch stubs: backward is untyped
        cache["x"], cache["loss"] = x, loss.detach()
        return loss

    start = time.perf_counter()
    f_prev = float(closure().detach())
    g = float(_flat_grad(params).abs().max()) if params else 0.0
    history = [{"iteration": 0, "objective": f_prev, "grad_norm": g, "seconds": 0.0}]
    reason, it = ("grad_tol" if g <= tol_grad else "max_iter"), 0
    bar = tqdm(total=max_iter, desc="L-BFGS", disable=not progress, leave=True, mininterval=0.05)
    while reason == "max_iter" and it < max_iter:
        before = torch.cat([p.detach().reshape(-1) for p in params])
        opt.step(closure)  # type: ignore[no-untyped-call]  # torch stubs: LBFGS.step is untyped
        it += 1
        moved = not torch.equal(before, torch.cat([p.detach().reshape(-1) for p in params]))
        f = float(closure().detach())  # loss and gradient at the accepted point (usually cached)
        g = float(_flat_grad(params).abs().max())
        seconds = time.perf_counter() - start
        history.append({"iteration": it, "objective": f, "grad_norm": g, "seconds": seconds})
        if metrics is not None and it % log_every == 0:
            _record(metrics, tag, it, f, g, seconds)
        if on_iteration is not None:
            on_iteration(it)
        bar.update(1)
        bar.set_postfix(objective=f"{f:.6g}", grad=f"{g:.2e}")
        if g <= tol_grad:
            reason = "grad_tol"
        elif not moved:
            # No step improved f: at the float64 precision limit if the gradient is tiny relative
            # to the objective's scale, otherwise a genuine stall.
            small = g <= 1e-6 * max(1.0, abs(f))
            reason = "precision_limit" if small else "line_search_stalled"
        elif abs(f - f_prev) <= tol_change * max(1.0, abs(f)):
            reason = "objective_tol"
        f_prev = f
    _close_bar(bar, reason)
    seconds = time.perf_counter() - start
    converged = reason in ("grad_tol", "objective_tol", "precision_limit")
    if reason == "line_search_stalled":
        logger.warning("L-BFGS line search made no progress at iteration %d (grad %.2e)", it, g)
    result = FitResult(it, f_prev, g, seconds, converged, reason, history)
    logger.info(
        "L-BFGS: %d iterations, objective %.6g, grad %.2e, %.3fs (%s)",
        it,
        f_prev,
        g,
        seconds,
        reason,
    )
    return result


def _record(metrics: Metrics, tag: str, it: int, f: float, g: float, seconds: float) -> None:
    """The per-iteration scalars of one fit: ``{tag}/objective``, ``/grad_norm``, ``/seconds``."""
    metrics.record(f"{tag}/objective", f, it)
    metrics.record(f"{tag}/grad_norm", g, it)
    metrics.record(f"{tag}/seconds", seconds, it)


def _close_bar(bar: tqdm, reason: str) -> None:
    """Leaves the bar at its final count with the stop reason (a fit of a few milliseconds
    otherwise never draws past 0 before the bar is erased)."""
    bar.set_postfix_str(reason, refresh=False)
    bar.refresh()
    bar.close()


def fit_arrays(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    *,
    max_iter: int = 200,
    tol_grad: float = 1e-7,
    tol_change: float = 1e-12,
    history_size: int = 20,
    metrics: Metrics | None = None,
    tag: str = "train",
    progress: bool = False,
    on_iteration: Callable[[int, np.ndarray], None] | None = None,
) -> tuple[np.ndarray, FitResult]:
    """Minimises a numpy objective with a closed-form gradient by L-BFGS (scipy's L-BFGS-B).

    The array twin of :func:`fit` for objectives that need no autograd graph (the learner's
    fixed-design fast path): the same stopping rules (``max |grad| <= tol_grad``, relative
    objective change ``<= tol_change``, ``max_iter``), the same :class:`FitResult` and TensorBoard
    tags.

    Args:
        fun: ``x -> (f, grad)``, float and (D,) array.
        x0: (D,) starting point.
        on_iteration: called with ``(iteration, x)`` after each iteration.

    Returns:
        ``(x, result)``: the minimiser found and the :class:`FitResult`.
    """
    max_iter = check_positive_int("max_iter", max_iter)
    cache: dict[str, Any] = {}

    def wrapped(x: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = fun(x)
        f = float(f)
        if not math.isfinite(f):
            raise FloatingPointError(f"objective became {f}; check features and weights")
        cache["x"], cache["f"], cache["g"] = x.copy(), f, g
        return f, g

    start = time.perf_counter()
    f0, g0 = wrapped(np.asarray(x0, dtype=np.float64))
    history = [
        {
            "iteration": 0,
            "objective": f0,
            "grad_norm": float(np.abs(g0).max(initial=0.0)),
            "seconds": 0.0,
        }
    ]
    bar = tqdm(total=max_iter, desc="L-BFGS", disable=not progress, leave=True, mininterval=0.05)

    def callback(intermediate_result: Any) -> None:  # scipy passes an OptimizeResult by this name
        x = intermediate_result.x
        if not (x == cache["x"]).all():  # same shape always: np.array_equal without its checks
            wrapped(x)
        it = len(history)
        f, g = cache["f"], float(np.abs(cache["g"]).max(initial=0.0))
        seconds = time.perf_counter() - start
        history.append({"iteration": it, "objective": f, "grad_norm": g, "seconds": seconds})
        if metrics is not None:
            _record(metrics, tag, it, f, g, seconds)
        if on_iteration is not None:
            on_iteration(it, x)
        if progress:
            bar.update(1)

    if history[0]["grad_norm"] <= tol_grad:
        x, reason = np.array(x0, dtype=np.float64), "grad_tol"
    else:
        res = minimize(
            wrapped,
            np.asarray(x0, dtype=np.float64),
            jac=True,
            method="L-BFGS-B",
            callback=callback,
            options={
                "maxiter": max_iter,
                "gtol": tol_grad,
                "ftol": tol_change,
                "maxcor": history_size,
                "maxls": 25,
            },
        )
        x = res.x
        msg = str(res.message).upper()
        if not np.array_equal(x, cache["x"]):
            wrapped(x)
        g = float(np.abs(cache["g"]).max(initial=0.0))
        if g <= tol_grad or "PROJECTED GRADIENT" in msg:
            reason = "grad_tol"
        elif "REDUCTION OF F" in msg:
            reason = "objective_tol"
        elif res.status == 1:
            reason = "max_iter"
        else:  # abnormal line search termination: no step improves f
            reason = (
                "precision_limit"
                if g <= 1e-6 * max(1.0, abs(float(res.fun)))
                else "line_search_stalled"
            )
    _close_bar(bar, reason)
    if not np.array_equal(x, cache["x"]):
        wrapped(x)
    f, g = cache["f"], cache["g"]
    seconds = time.perf_counter() - start
    result = FitResult(
        len(history) - 1,
        f,
        float(np.abs(g).max(initial=0.0)),
        seconds,
        reason in ("grad_tol", "objective_tol", "precision_limit"),
        reason,
        history,
    )
    if reason == "line_search_stalled":
        logger.warning(
            "L-BFGS line search made no progress at iteration %d (grad %.2e)",
            result.iterations,
            result.grad_norm,
        )
    logger.info(
        "L-BFGS (fixed design): %d iterations, objective %.6g, grad %.2e, %.3fs (%s)",
        result.iterations,
        result.objective,
        result.grad_norm,
        seconds,
        reason,
    )
    return x, result


def separating_direction(
    scores: Callable[[torch.Tensor], torch.Tensor], num_params: int, *, tol: float = 1e-7
) -> np.ndarray | None:
    """A parameter direction along which the likelihood increases without bound, if one exists.

    Every deviation score ``score(pi') - score(pi)`` is affine in the parameters ``x``:
    ``G x + c``. The log-likelihood ``-log(1 + sum_n exp(G_n x + c_n))`` has no maximiser iff some
    ``x`` has ``G x <= 0`` with ``G x != 0`` (moving along ``x`` never hurts and strictly helps).
    We solve ``min 1^T G x`` s.t. ``G x <= 0``, ``-1 <= x <= 1`` (HiGHS); a negative optimum gives
    such a direction.

    Args:
        scores: maps a flat parameter vector (num_params,) to the deviation scores (N,).
        num_params: D.

    Returns:
        The direction (D,) or ``None`` when the maximum-likelihood estimate exists.

    Raises:
        RuntimeError: the LP solver failed (so the answer is unknown).
    """
    with torch.no_grad():
        zero = torch.zeros(num_params, dtype=torch.float64)
        c = scores(zero)
        G = (
            torch.stack(
                [
                    scores(torch.nn.functional.one_hot(torch.tensor(j), num_params).double()) - c
                    for j in range(num_params)
                ],
                1,
            )
            .cpu()
            .numpy()
        )
    if G.size == 0:
        return None
    scale = max(1.0, float(np.abs(G).max()))
    res = linprog(
        G.sum(0) / scale,
        A_ub=G / scale,
        b_ub=np.zeros(len(G)),
        bounds=[(-1, 1)] * num_params,
        method="highs",
    )
    if res.status != 0:
        raise RuntimeError(f"HiGHS could not solve the separability LP: {res.message}")
    if res.fun > -tol * math.sqrt(len(G)):
        return None
    return cast(np.ndarray, res.x)
