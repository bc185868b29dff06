"""Grasp ground truth from face labels alone vs from the exact handle centrelines.

For each object family and seeds 0-4, one scene (1000 candidate points, 8 rolls); the object is
re-loaded with ``load_object(mesh, face_part=...)`` (no centrelines), so grasp_success derives
the handle axis locally from the labelled faces (truth.handle_axes). Reports the fraction of
(handle point, roll) cells of the success table on which both routes agree, and the success
rate of each route, the angle between the derived and the exact handle axis at the handle
points, and the exact closing-axis/tangent angle of the disagreeing cells. Writes
``mesh_face_labels.{json,md}``
into ``--out`` (default ``bench/results/``).

    .venv/bin/python -m salnet.experiments.studies.mesh_face_labels
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from salnet.envs.grasp import make_scene
from salnet.envs.grasp.hand import closing_direction, roll_angles
from salnet.envs.grasp.objects import FAMILIES, HANDLE, load_object
from salnet.envs.grasp.truth import grasp_success, handle_axes, nearest_handle
from salnet.experiments.runs import write_text
from salnet.experiments.studies.common import check_nonnegative_int, default_results_dir

logger = logging.getLogger(__name__)

__all__ = ["MeshFaceLabelsOptions", "family_row", "main", "markdown", "run", "write"]


def _degrees(cos: np.ndarray) -> np.ndarray:
    deg: np.ndarray = np.degrees(np.arccos(np.clip(np.abs(cos), 0.0, 1.0)))
    return deg


@dataclass
class MeshFaceLabelsOptions:
    """Settings of the face-label study.

    Attributes:
        seeds: scenes per family (seeds 0..seeds-1; the README's: 5).
        n_points: candidate points per scene (the README's: 1000).
        out: results folder.
    """

    seeds: int = 5
    n_points: int = 1000
    out: Path = field(default_factory=default_results_dir)

    def __post_init__(self) -> None:
        check_nonnegative_int("seeds", self.seeds, minimum=1)
        check_nonnegative_int("n_points", self.n_points, minimum=1)
        self.out = Path(self.out)


def family_row(family: str, *, seeds: int = 5, n_points: int = 1000) -> dict[str, Any]:
    """Agreement of the two ground-truth routes on one family's handle cells."""
    cells = agree = succ_lines = succ_faces = 0
    axis_err, dis_angle = [], []
    for seed in range(seeds):
        scene = make_scene(family, np.random.default_rng(seed), n_points=n_points)
        faces_only = load_object(scene.obj.mesh, face_part=scene.obj.face_part)
        exact: Any = grasp_success(scene.obj, scene.points, scene.normals, part=scene.part)
        derived: Any = grasp_success(faces_only, scene.points, scene.normals, part=scene.part)
        h: Any = scene.part == HANDLE
        cells += exact[h].size
        agree += int((exact[h] == derived[h]).sum())
        succ_lines += int(exact.sum())
        succ_faces += int(derived.sum())
        if not h.any():
            continue
        _, tangent, _ = nearest_handle(scene.points, scene.obj.handle_centrelines)
        axes = handle_axes(faces_only, scene.points[h])
        axis_err += list(_degrees(np.einsum("ij,ij->i", axes, tangent[h])))
        closing = closing_direction(scene.normals[:, None, :], roll_angles(8))
        angle = _degrees(np.einsum("nok,nk->no", closing, tangent))
        dis_angle += list(angle[(exact != derived) & h[:, None]])
    return {
        "family": family,
        "handle_cells": cells,
        "agreement": agree / cells,
        "successes_centrelines": succ_lines,
        "successes_face_labels": succ_faces,
        "axis_error_deg_p50_p90": np.percentile(axis_err, [50, 90]).tolist(),
        "disagreeing_angle_deg_p10_p50_p90": np.percentile(dis_angle, [10, 50, 90]).tolist()
        if dis_angle
        else [],
    }


def run(options: MeshFaceLabelsOptions) -> list[dict[str, Any]]:
    """One row per object family."""
    rows = []
    for family in FAMILIES:
        r = family_row(family, seeds=options.seeds, n_points=options.n_points)
        rows.append(r)
        logger.info(
            "%-8s agreement %.3f on %d handle cells; successes %d (centrelines) vs %d (face "
            "labels); axis error p50/p90 %s deg; disagreeing cells at %s deg (p10/50/90)",
            family,
            r["agreement"],
            r["handle_cells"],
            r["successes_centrelines"],
            r["successes_face_labels"],
            np.round(r["axis_error_deg_p50_p90"], 1),
            np.round(r["disagreeing_angle_deg_p10_p50_p90"], 1),
        )
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of :func:`run`'s rows."""
    header = (
        "| family | handle (point, roll) cells | agreement | successes: centrelines | "
        "successes: face labels | axis error p50 / p90 | disagreeing cells' angle "
        "p10 / p50 / p90 |"
    )
    lines = [header, "|---|---:|---:|---:|---:|---:|---:|"]
    lines += [
        f"| {r['family']} | {r['handle_cells']} | {r['agreement']:.3f} | "
        f"{r['successes_centrelines']} | {r['successes_face_labels']} | "
        + " / ".join(f"{x:.1f}" for x in r["axis_error_deg_p50_p90"])
        + " | "
        + " / ".join(f"{x:.1f}" for x in r["disagreeing_angle_deg_p10_p50_p90"])
        + " |"
        for r in rows
    ]
    return "\n".join(lines) + "\n"


def write(rows: list[dict[str, Any]], options: MeshFaceLabelsOptions) -> tuple[Path, Path]:
    """``mesh_face_labels.{json,md}`` in ``options.out``."""
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "mesh_face_labels.json", json.dumps(rows, indent=1))
    write_text(out / "mesh_face_labels.md", markdown(rows))
    return out / "mesh_face_labels.json", out / "mesh_face_labels.md"


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m salnet.experiments.studies.mesh_face_labels [flags]``."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--n-points", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=None, help="results folder (bench/results/)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logger.setLevel(logging.INFO)
    options = MeshFaceLabelsOptions(
        seeds=a.seeds,
        n_points=a.n_points,
        out=a.out if a.out is not None else default_results_dir(),
    )
    write(run(options), options)


if __name__ == "__main__":
    main()
