"""Figures of evaluation records of any env (the noise curves of paper Fig. 2(e, f)), shared by
the env plug-ins and :mod:`salnet.experiments.compare` (which must not import a plug-in).

Pyplot-free: every figure is a standalone :class:`matplotlib.figure.Figure` (no GUI backend,
no global state).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["error_bar", "noise_curve_figure"]


def error_bar(rec: Mapping[str, Any]) -> float:
    """The error bar plotted for a record: ``stderr_draws`` when defined, else ``stderr``."""
    se = rec.get("stderr_draws")
    return float(rec["stderr"]) if se is None or not math.isfinite(se) else float(se)


def _errors(rows: Sequence[Mapping[str, Any]], value: str) -> list[float]:
    err = [error_bar(r) if value == "mean" else (r.get("exact_stderr_draws") or 0.0) for r in rows]
    return [0.0 if not math.isfinite(e) else e for e in err]


def noise_curve_figure(
    records: Sequence[Mapping[str, Any]], *, title: str | None = None, value: str = "mean"
) -> Figure:
    """Fig. 2(e, f): average true reward versus the percentage of noisy states.

    One axes per map, one line per method, error bars from :func:`error_bar` (between-draw
    standard error when there are several draws, else the pooled Monte Carlo one).

    Args:
        records: evaluation records (any number of methods and maps).
        value: ``"mean"`` (Monte Carlo) or ``"exact"``.
    """
    from matplotlib.figure import Figure

    maps = list(dict.fromkeys(r["map"] for r in records))
    methods = list(dict.fromkeys(r["method"] for r in records))
    fig = Figure(figsize=(5.0 * len(maps), 3.8), layout="constrained")
    axes = fig.subplots(1, len(maps), squeeze=False)[0]
    for ax, m in zip(axes, maps, strict=False):
        for meth in methods:
            rows = sorted(
                (r for r in records if r["map"] == m and r["method"] == meth),
                key=lambda r: r["noise"],
            )
            if not rows:
                continue
            x = [100 * r["noise"] for r in rows]
            y = [r[value] for r in rows]
            ax.errorbar(x, y, yerr=_errors(rows, value), marker="o", capsize=3, label=meth)
        ax.set_xlabel("noisy states (%)")
        ax.set_ylabel("average true reward (50 steps, $\\gamma=1$)")
        ax.set_title(m if title is None else f"{title}: {m}")
        ax.grid(alpha=0.3)
        ax.legend()
    return fig
