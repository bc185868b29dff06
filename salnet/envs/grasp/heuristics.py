"""The roll rule of the classification baselines (section 4.2 of Boularias, Kroemer & Peters
2012: AMN and logistic regression learn only R1, the grasp point, so the hand roll at that point
comes from a fixed heuristic).

Geometry only (the scene's collision bits and the local point cloud): nothing here learns or
plans.
"""

from __future__ import annotations

import numpy as np

from salnet.envs.grasp.features import local_pca
from salnet.envs.grasp.hand import closing_direction
from salnet.envs.grasp.scene import GraspScene

#: the rules :func:`roll_heuristic` knows.
ROLL_RULES = ("fewest_collisions", "pca")


def roll_heuristic(
    scene: GraspScene, point: int, rule: str = "fewest_collisions", *, radius: float = 0.015
) -> int:
    """Roll chosen by the classification baselines at ``point``.

    ``"fewest_collisions"``: the roll with the fewest collision bits (ties: lowest roll).
    ``"pca"``: the roll whose closing axis is most orthogonal to the largest-variance direction
    of the cloud within ``radius`` of the point.

    Args:
        scene: the test scene (its collision bits ``(N, O, B)``, points, normals and cloud).
        point: index of the grasp point in ``[0, N)``.
        rule: one of :data:`ROLL_RULES`.
        radius: neighbourhood radius of ``"pca"`` in metres.

    Returns:
        The roll index in ``[0, O)``.

    Raises:
        ValueError: an unknown rule or a point outside the scene.
    """
    if rule not in ROLL_RULES:
        raise ValueError(
            f"roll_heuristic: unknown rule {rule!r}; expected 'fewest_collisions' or 'pca'"
        )
    n = len(scene.points)
    if isinstance(point, bool) or not 0 <= int(point) < n:
        raise ValueError(f"roll_heuristic: point {point!r} outside the scene's [0, {n})")
    if rule == "fewest_collisions":
        return int(np.argmin(np.asarray(scene.collision[point]).sum(1)))
    _, vecs, _ = local_pca(
        np.asarray(scene.points[point : point + 1]), radius, support=np.asarray(scene.cloud)
    )
    axis = vecs[0][:, 0]  # eigenvectors as columns, descending eigenvalues
    c = closing_direction(np.asarray(scene.normals[point])[None], np.asarray(scene.rolls))
    return int(np.argmin(np.abs(c @ axis)))
