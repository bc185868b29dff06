"""Grasp ground truth from face labels alone vs from the exact handle centrelines.

For each object family and seeds 0-4, one scene (1000 candidate points, 8 rolls); the object is
re-loaded with ``load_object(mesh, face_part=...)`` (no centrelines), so grasp_success derives
the handle axis locally from the labelled faces (truth.handle_axes). Reports the fraction of
(handle point, roll) cells of the success table on which both routes agree, and the success
rate of each route, the angle between the derived and the exact handle axis at the handle
points, and the exact closing-axis/tangent angle of the disagreeing cells. Writes bench/results/mesh_face_labels.{json,md}.

    .venv/bin/python bench/mesh_face_labels.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from salnet.envs.grasp import make_scene
from salnet.envs.grasp.hand import closing_direction, roll_angles
from salnet.envs.grasp.objects import FAMILIES, HANDLE, load_object
from salnet.envs.grasp.truth import grasp_success, handle_axes, nearest_handle


def _degrees(cos: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.abs(cos), 0.0, 1.0)))


def main() -> None:
    rows = []
    for family in FAMILIES:
        cells = agree = succ_lines = succ_faces = 0
        axis_err, dis_angle = [], []
        for seed in range(5):
            scene = make_scene(family, np.random.default_rng(seed), n_points=1000)
            faces_only = load_object(scene.obj.mesh, face_part=scene.obj.face_part)
            exact = grasp_success(scene.obj, scene.points, scene.normals, part=scene.part)
            derived = grasp_success(faces_only, scene.points, scene.normals, part=scene.part)
            h = scene.part == HANDLE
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
        rows.append(
            {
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
        )
        r = rows[-1]
        print(
            f"{family:8s} agreement {agree / cells:.3f} on {cells} handle cells; successes "
            f"{succ_lines} (centrelines) vs {succ_faces} (face labels); axis error p50/p90 "
            f"{np.round(r['axis_error_deg_p50_p90'], 1)} deg; disagreeing cells at "
            f"{np.round(r['disagreeing_angle_deg_p10_p50_p90'], 1)} deg (p10/50/90)"
        )
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "mesh_face_labels.json").write_text(json.dumps(rows, indent=1))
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
    (out / "mesh_face_labels.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
