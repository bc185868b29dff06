"""Figures and result files of the gridworld experiment (paper Fig. 2).

Pyplot-free: every figure is a standalone :class:`matplotlib.figure.Figure` (no GUI backend, no
``matplotlib.use``): the policy arrows of Fig. 2(b-d) (:func:`snapshot_figure`, training-map
figures) and the noise curves of Fig. 2(e, f)
(:func:`~salnet.experiments.curves.noise_curve_figure`,
shared with :mod:`salnet.experiments.compare`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from salnet.envs import gridworld as gw
from salnet.experiments.curves import error_bar, noise_curve_figure
from salnet.experiments.gridworld.protocol import PolicySnapshot
from salnet.experiments.runs import safe_name, save_figure, write_json, write_records_csv

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "error_bar",
    "noise_curve_figure",
    "snapshot_figure",
    "write_evaluation",
    "write_snapshots",
    "write_training_figures",
]


def snapshot_figure(snap: PolicySnapshot, *, method: str) -> Figure:
    """Policy arrows over the noisy ``phi2`` of one snapshot (Fig. 2(b-d) style)."""
    return gw.policy_arrows_figure(
        snap.phi2,
        snap.policy,
        goal=snap.goal,
        title=f"{method} on {snap.map}, {100 * snap.noise:.0f}% noisy states",
    )


def write_training_figures(
    writer: Any,
    layout: gw.GridLayout,
    policy: np.ndarray,
    expert: np.ndarray,
    *,
    title: str,
) -> None:
    """``train/policy`` (the learned model's planned policy on the training map) and
    ``train/expert`` into a SummaryWriter."""
    writer.add_figure("train/policy", gw.policy_arrows_figure(layout, policy, title=title))
    writer.add_figure("train/expert", gw.policy_arrows_figure(layout, expert, title="expert"))


def write_snapshots(
    out: Path,
    snapshots: Sequence[PolicySnapshot],
    *,
    label: str,
    several: bool,
    writer: Any = None,
) -> None:
    """One ``policy_[<label>_]<map>_<percent>.png`` per snapshot (the label when ``several``
    models are evaluated), and ``eval/<map>/policy`` into the writer."""
    for snap in snapshots:
        fig = snapshot_figure(snap, method=label)
        # labels and map names may come from a checkpoint: data, never a path
        where = f"{safe_name(snap.map)}_{round(100 * snap.noise)}"
        name = f"policy_{safe_name(label)}_{where}" if several else f"policy_{where}"
        save_figure(fig, out / f"{name}.png", dpi=100)
        if writer is not None:
            writer.add_figure(f"eval/{snap.map}/policy", fig, round(100 * snap.noise))


def write_evaluation(
    out: Path,
    payload: Mapping[str, Any],
    *,
    title: str | None,
    writer: Any = None,
) -> None:
    """``results.json`` (``payload``), ``results.csv`` (its records) and ``noise_curve.png``
    (Fig. 2(e, f)), the curve also as ``eval/noise_curve`` into the writer."""
    records = payload["records"]
    write_json(out / "results.json", payload)
    write_records_csv(out / "results.csv", records)
    curve = noise_curve_figure(records, title=title)
    save_figure(curve, out / "noise_curve.png", dpi=120)
    if writer is not None:
        writer.add_figure("eval/noise_curve", curve)
