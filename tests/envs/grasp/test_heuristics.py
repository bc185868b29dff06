"""The classification baselines' roll rule (section 4.2: AMN / logreg learn only R1, the roll
comes from a heuristic): hand-built collision bits and a straight bar with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs.grasp import make_scene, roll_heuristic


def test_roll_heuristics():
    scene = make_scene("mug", np.random.default_rng(0), n_points=150)
    for rule in ("fewest_collisions", "pca"):
        o = roll_heuristic(scene, 3, rule)
        assert 0 <= o < scene.n_orient
    # hand-built bits: roll 5 has the fewest set bits (2), rolls 1 and 6 tie at 3
    from types import SimpleNamespace

    bits = np.zeros((1, 8, 30), bool)
    for roll, count in enumerate([9, 3, 8, 7, 10, 2, 3, 12]):
        bits[0, roll, :count] = True
    fake = SimpleNamespace(points=np.zeros((1, 3)), collision=bits)
    assert roll_heuristic(fake, 0) == 5


def test_pca_roll_heuristic_closes_across_a_straight_bar():
    """A bar along x seen from +z: the PCA rule must pick a roll whose closing axis is (nearly)
    along y, i.e. across the bar (hand-checked: with 8 rolls the best axis is within 22.5° of y)."""
    from types import SimpleNamespace

    from salnet.envs.grasp.hand import closing_direction, roll_angles

    xs = np.linspace(-0.05, 0.05, 101)
    cloud = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], 1)
    cloud = np.concatenate([cloud, cloud + [0, 0.002, 0], cloud - [0, 0.002, 0]])  # 4 mm wide
    rolls = roll_angles(8)
    scene = SimpleNamespace(
        points=np.array([[0.0, 0.0, 0.0]]),
        normals=np.array([[0.0, 0.0, 1.0]]),
        cloud=cloud,
        rolls=rolls,
        collision=np.zeros((1, 8, 30), bool),
    )
    roll = roll_heuristic(scene, 0, "pca")
    axis = closing_direction(np.array([0.0, 0.0, 1.0]), rolls[roll])
    assert (
        abs(axis[0]) <= np.sin(np.deg2rad(22.5)) + 1e-9
        and abs(axis[1]) >= np.cos(np.deg2rad(22.5)) - 1e-9
    )
    with pytest.raises(ValueError, match="unknown rule"):
        roll_heuristic(scene, 0, "bogus")
    with pytest.raises(ValueError, match="outside"):
        roll_heuristic(scene, 5, "pca")
