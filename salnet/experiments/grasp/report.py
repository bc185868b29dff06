"""Figures of the grasping experiment: the Table 2 pictures (points coloured by the t = 0
Q-value, the approach arrow of the executed grasp) and Fig. 4 (success rates with Wilson 95 %
intervals), section 4.2 of Boularias, Kroemer & Peters (2012).

Figures are :class:`matplotlib.figure.Figure` objects, never pyplot: library code leaves the
process's matplotlib backend alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from salnet.envs.grasp.scene import GraspScene
from salnet.experiments.runs import save_figure

__all__ = ["fig4_figure", "log_image", "plot_fig4", "plot_q0", "q0_figure"]


def q0_figure(
    scene: GraspScene, q0: np.ndarray, grasp: tuple[int, int] | None, title: str = ""
) -> Any:
    """Table 2 picture: candidate points coloured by Q^0 (blue low, red high), approach arrow.

    Args:
        scene: the scene whose ``N`` candidate points are drawn.
        q0: ``(N,)`` t = 0 Q-values over the points.
        grasp: the executed (point, roll), or ``None`` (no arrow).
        title: the figure title.

    Returns:
        A :class:`matplotlib.figure.Figure`.
    """
    from matplotlib.figure import Figure

    pts = np.asarray(scene.points)
    fig = Figure(figsize=(4.5, 4.5))
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=q0, cmap="jet", s=4)
    if grasp is not None:
        p, n = pts[grasp[0]], np.asarray(scene.normals[grasp[0]])
        length = 0.05
        ax.quiver(*(p + length * n), *(-length * n), color="k", linewidth=2)  # approach = -normal
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()
    fig.colorbar(sc, ax=ax, shrink=0.6, label="Q at t = 0")
    return fig


def plot_q0(
    scene: GraspScene, q0: np.ndarray, grasp: tuple[int, int] | None, path: Path, title: str = ""
) -> None:
    """:func:`q0_figure` written to ``path`` as PNG."""
    save_figure(q0_figure(scene, q0, grasp, title), path, dpi=110, bbox_inches="tight")


def fig4_figure(summary: Sequence[dict[str, Any]], methods: Sequence[str]) -> Any:
    """Fig. 4: success percentage per method and family with Wilson 95 % error bars.

    Args:
        summary: rows of :func:`~salnet.experiments.grasp.summarise` (``method``, ``family``,
            ``rate``, ``ci_low``, ``ci_high``), families in drawing order.
        methods: the methods, in bar order.

    Returns:
        A :class:`matplotlib.figure.Figure`.
    """
    from matplotlib.figure import Figure

    fams = list(dict.fromkeys(r["family"] for r in summary))
    fig = Figure(figsize=(1.6 + 1.3 * len(fams), 3.4))
    ax = fig.subplots()
    width = 0.8 / max(1, len(methods))
    for k, m in enumerate(methods):
        rows = {r["family"]: r for r in summary if r["method"] == m}
        x = np.array([i for i, f in enumerate(fams) if f in rows], dtype=float)
        r = [rows[f] for f in fams if f in rows]
        rate = np.array([v["rate"] for v in r]) * 100
        err = np.array([[v["rate"] - v["ci_low"], v["ci_high"] - v["rate"]] for v in r]).T * 100
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, rate, width, yerr=err, capsize=2, label=m)
    ax.set_xticks(range(len(fams)), fams)
    ax.set_ylabel("successful grasps (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    return fig


def plot_fig4(summary: Sequence[dict[str, Any]], path: Path, methods: Sequence[str]) -> None:
    """:func:`fig4_figure` written to ``path`` as PNG."""
    save_figure(fig4_figure(summary, methods), path, dpi=110, bbox_inches="tight")


def log_image(writer: Any, tag: str, path: Path, step: int = 0) -> None:
    """Adds the PNG at ``path`` to ``writer`` (``None``: nothing)."""
    if writer is None:
        return
    import matplotlib.image

    img = matplotlib.image.imread(str(path))
    writer.add_image(tag, img[..., :3], step, dataformats="HWC")
