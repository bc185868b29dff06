"""Barrett hand collision bits: a bar derived by hand, and a slow direct reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from salnet.envs.grasp import HandGeometry, closing_direction, collision_bits, finger_trajectories
from salnet.envs.grasp.hand import collision_bits_reference, roll_angles

# Rigid straight fingers rotating a quarter turn about their bases: a point at arclength
# s traces a quarter circle of radius s around its finger base.
BAR_HAND = HandGeometry(
    palm_offset=0.033,
    finger_spread=0.02,
    link_lengths=(0.05, 0.05),
    proximal_deg=(0.0, 90.0),
    distal_deg=(0.0, 0.0),
    standoff=0.0,
    n_steps=46,
    threshold=0.004,
)
BAR_RADIUS = 0.006
BAR_DEPTH = 0.044


def _bar_cloud() -> np.ndarray:
    """Surface points of a long bar along world y, axis at z = -BAR_DEPTH, x = 0."""
    theta = np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False)
    y = np.arange(-0.15, 0.15, 0.001)
    t, yy = np.meshgrid(theta, y)
    return np.column_stack(
        [BAR_RADIUS * np.cos(t).ravel(), yy.ravel(), -BAR_DEPTH + BAR_RADIUS * np.sin(t).ravel()]
    )


def _bar_bits() -> np.ndarray:
    # palm at the origin, normal +z: approach -z, roll 0 closes along world x,
    # roll 1 (90 deg) along world -y, i.e. along the bar; rolls 2, 3 swap the thumb side
    return collision_bits(
        np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), _bar_cloud(), n_orient=4, geometry=BAR_HAND
    )[0]


def test_bar_orthogonal_roll_touches_only_at_base_distance() -> None:
    # Closing across the bar, every finger plane cuts the bar the same way. A point at
    # arclength s passes the bar axis at |s - D|, D = |(0.033, 0.044)| = 0.055 (the bar
    # direction from each base, 36.9 deg, lies inside the swept 0..90 deg). It collides
    # iff |s - D| < radius + threshold = 0.010: only s = 0.05 and s = 0.06 (k = 4, 5);
    # s = 0.04 and 0.07 miss by 5 mm.
    expected = np.zeros(10, dtype=bool)
    expected[[4, 5]] = True
    for roll in (0, 2):
        bits = _bar_bits()[roll].reshape(3, 10)
        for finger in range(3):
            np.testing.assert_array_equal(bits[finger], expected)


def test_bar_parallel_roll_thumb_cuts_through_pair_misses() -> None:
    # Closing along the bar, the thumb's plane contains the bar axis: a point at arclength
    # s sweeps a quarter circle of radius s from depth s up to the palm, so it crosses
    # the bar's top surface (depth 0.038 +- threshold) iff s > 0.034: k >= 3. The two
    # paired fingers move in planes 0.02 m from the axis > radius + threshold: no hit.
    for roll in (1, 3):
        bits = _bar_bits()[roll].reshape(3, 10)
        np.testing.assert_array_equal(bits[0], np.zeros(10, dtype=bool))
        np.testing.assert_array_equal(bits[1], np.zeros(10, dtype=bool))
        np.testing.assert_array_equal(bits[2], np.arange(10) >= 3)


def test_far_cloud_gives_no_collision() -> None:
    bits = collision_bits(
        np.zeros((3, 3)), np.tile([0.0, 0.0, 1.0], (3, 1)), np.array([[1.0, 1.0, 1.0]])
    )
    assert bits.shape == (3, 8, 30) and not bits.any()


def test_matches_slow_reference(mug_scene) -> None:
    handle = np.flatnonzero(mug_scene.on_handle)
    idx = np.array([0, handle[0], handle[len(handle) // 2]])
    ref = collision_bits_reference(mug_scene.points[idx], mug_scene.normals[idx], mug_scene.cloud)
    np.testing.assert_array_equal(mug_scene.collision[idx], ref)
    assert ref.any() and not ref.all()


def test_matches_reference_on_random_cloud(rng) -> None:
    cloud = rng.uniform(-0.06, 0.06, size=(600, 3))
    pts = cloud[:2]
    normals = rng.normal(size=(2, 3))
    geom = HandGeometry(n_steps=5, n_finger_points=4, threshold=0.006)
    ref = collision_bits_reference(
        pts,
        normals / np.linalg.norm(normals, axis=1, keepdims=True),
        cloud,
        n_orient=3,
        geometry=geom,
    )
    fast = collision_bits(pts, normals, cloud, n_orient=3, geometry=geom)
    np.testing.assert_array_equal(fast, ref)


def test_finger_trajectories_layout() -> None:
    g = HandGeometry()
    traj = finger_trajectories(g)
    assert traj.shape == (3, 10, 12, 3)
    np.testing.assert_allclose(traj[:, :, :, 1].mean(axis=(1, 2)), [0.025, -0.025, 0.0])
    # thumb and pair start on opposite sides and close towards each other
    assert np.all(np.diff(traj[0, -1, :, 0]) < 0) and np.all(np.diff(traj[2, -1, :, 0]) > 0)
    # arclength spacing along the open finger is (L1 + L2) / 10
    gaps = np.linalg.norm(np.diff(traj[0, :, 0], axis=0), axis=1)
    np.testing.assert_allclose(gaps[:4], 0.009, rtol=1e-9)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 1e-3
    ),
    st.floats(0.0, 2.0 * np.pi),
)
def test_closing_direction_is_unit_and_orthogonal(normal: list[float], roll: float) -> None:
    n = np.asarray(normal) / np.linalg.norm(normal)
    c = closing_direction(n, roll)
    assert np.linalg.norm(c) == pytest.approx(1.0, abs=1e-9)
    assert abs(float(c @ n)) < 1e-9


def test_closing_direction_turns_with_roll() -> None:
    n = np.array([[1.0, 0.0, 0.0]])
    c = closing_direction(n[:, None, :], roll_angles(4))[0]
    np.testing.assert_allclose(c[0], [0.0, 0.0, 1.0], atol=1e-12)  # roll 0: world z projected
    np.testing.assert_allclose(c[2], -c[0], atol=1e-12)
    assert abs(c[0] @ c[1]) < 1e-12


def test_rejects_nan_points() -> None:
    with pytest.raises(ValueError, match="points must be finite"):
        collision_bits(np.full((1, 3), np.nan), np.array([[0.0, 0.0, 1.0]]), np.zeros((4, 3)))


def test_rejects_mismatched_normals() -> None:
    with pytest.raises(ValueError, match=r"normals must match points"):
        collision_bits(np.zeros((2, 3)), np.array([[0.0, 0.0, 1.0]]), np.zeros((4, 3)))


def test_rejects_empty_cloud() -> None:
    with pytest.raises(ValueError, match="cloud must be non-empty"):
        collision_bits(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.zeros((0, 3)))


def test_rejects_zero_normal() -> None:
    with pytest.raises(ValueError, match="normals must be non-zero"):
        collision_bits(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((4, 3)))


def test_rejects_bad_geometry() -> None:
    with pytest.raises(ValueError, match="threshold"):
        HandGeometry(threshold=0.0)


def test_closing_direction_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match="normal"):
        closing_direction(np.zeros((3, 2)), 0.0)
