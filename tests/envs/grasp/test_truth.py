"""Ground-truth success: on a handle and closing across it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from salnet.envs.grasp import grasp_success, nearest_handle
from salnet.envs.grasp.objects import GraspObject


@pytest.fixture
def bar() -> GraspObject:
    """A single straight handle along world y (axis at z = -0.044), radius 6 mm."""
    mesh = trimesh.creation.box((0.01, 0.01, 0.01))
    line = np.array([[0.0, -0.1, -0.044], [0.0, 0.1, -0.044]])
    return GraspObject(mesh, np.zeros(len(mesh.faces), dtype=np.int64), [line], [0.006], "bar")


def test_bar_orthogonal_vs_parallel(bar) -> None:
    point = np.array([[0.0, 0.02, -0.038]])  # top of the bar
    normal = np.array([[0.0, 0.0, 1.0]])
    table = grasp_success(bar, point, normal)
    # rolls k * 45 deg; roll 0 closes along x (90 deg to the bar), roll 2 along y (0 deg),
    # rolls 1, 3 at 45 deg < 60 deg
    np.testing.assert_array_equal(table[0], [1, 0, 0, 0, 1, 0, 0, 0])


def test_min_angle_tolerance(bar) -> None:
    point, normal = np.array([[0.0, 0.0, -0.038]]), np.array([[0.0, 0.0, 1.0]])
    table = grasp_success(bar, point, normal, min_angle_deg=40.0)
    np.testing.assert_array_equal(table[0], [1, 1, 0, 1, 1, 1, 0, 1])


def test_off_handle_never_succeeds(bar) -> None:
    point, normal = np.array([[0.0, 0.0, 0.02]]), np.array([[0.0, 0.0, 1.0]])
    assert not grasp_success(bar, point, normal).any()


def test_roll_index_selects_from_table(bar) -> None:
    points = np.array([[0.0, 0.0, -0.038], [0.0, 0.0, -0.038]])
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_array_equal(
        grasp_success(bar, points, normals, np.array([0, 2])), [True, False]
    )


def test_mug_handle_midpoint(mug) -> None:
    line = mug.handle_centrelines[0]
    mid = line[len(line) // 2]
    radial = np.array([mid[0], mid[1], 0.0]) / np.hypot(mid[0], mid[1])
    point = mid + mug.handle_radii[0] * radial
    _, tangent, _ = nearest_handle(point[None], mug.handle_centrelines)
    assert abs(tangent[0, 2]) > 0.99  # the handle runs vertically at its outermost point
    # approach is horizontal, so roll 0 closes along world z (along the handle): fail;
    # rolls 90 and 270 deg close horizontally, across the handle: success
    table = grasp_success(mug, point[None], radial[None])
    np.testing.assert_array_equal(table[0], [0, 0, 1, 0, 0, 0, 1, 0])


def test_scene_success_only_on_handles(mug_scene) -> None:
    success = mug_scene.success
    assert success.shape == (mug_scene.n_points, mug_scene.n_orient)
    assert not success[~mug_scene.on_handle].any()
    # a handle point whose normal is orthogonal to the handle always has a good roll
    _, tangent, _ = nearest_handle(mug_scene.points, mug_scene.obj.handle_centrelines)
    ortho = mug_scene.on_handle & (np.abs(np.einsum("ij,ij->i", tangent, mug_scene.normals)) < 0.1)
    assert ortho.sum() > 10 and success[ortho].any(axis=1).all()


def test_unlabelled_object_has_no_truth(bar) -> None:
    blank = GraspObject(bar.mesh, None, [], [], "loaded")
    assert grasp_success(blank, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])) is None


def test_rejects_bad_roll_index(bar) -> None:
    with pytest.raises(ValueError, match="roll_index"):
        grasp_success(bar, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([8]))


def test_rejects_mismatched_normals(bar) -> None:
    with pytest.raises(ValueError, match="normals must match"):
        grasp_success(bar, np.zeros((2, 3)), np.array([[0.0, 0.0, 1.0]]))


def test_rejects_nan_points(bar) -> None:
    with pytest.raises(ValueError, match="points must be finite"):
        grasp_success(bar, np.full((1, 3), np.nan), np.array([[0.0, 0.0, 1.0]]))


def test_rejects_wrong_part_shape(bar) -> None:
    with pytest.raises(ValueError, match="part"):
        grasp_success(bar, np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1)), part=np.zeros(3))
