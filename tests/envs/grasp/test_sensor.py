"""Ray-cast sensor: Embree in use, points on the surface, noise model, labels."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import trimesh

from salnet.envs.grasp import render_point_cloud, subsample
from salnet.envs.grasp.features import estimate_normals
from salnet.envs.grasp.objects import HANDLE
from salnet.envs.grasp.sensor import EmbreeUnavailableError, make_intersector
from salnet.envs.grasp.truth import nearest_handle


def test_embree_engine_in_use(mug) -> None:
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    assert trimesh.ray.has_embree
    assert isinstance(make_intersector(mug.mesh), RayMeshIntersector)


def test_missing_embree_raises(mug, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "embreex", None)
    with pytest.raises(EmbreeUnavailableError, match="embreex"):
        make_intersector(mug.mesh)


def test_missing_embree_can_fall_back_with_warning(mug, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "embreex", None)
    with pytest.warns(RuntimeWarning, match="slower"):
        intersector = make_intersector(mug.mesh, allow_slow=True)
    assert type(intersector).__module__ == "trimesh.ray.ray_triangle"


def test_cloud_size_and_labels(mug, rng) -> None:
    cloud = render_point_cloud(mug, rng)
    assert 2000 <= len(cloud) <= 4500
    assert cloud.points.shape == (len(cloud), 3) and cloud.normals_true.shape == (len(cloud), 3)
    np.testing.assert_array_equal(cloud.part, mug.face_part[cloud.face_index])


def test_noise_free_points_lie_on_the_surface_and_face_camera(mug, rng) -> None:
    cloud = render_point_cloud(mug, rng, noise_base=0.0, noise_quadratic=0.0)
    sel = cloud.points[:: max(1, len(cloud) // 300)]
    _, dist, _ = trimesh.proximity.closest_point(mug.mesh, sel)
    assert np.max(dist) < 1e-5
    to_cam = cloud.camera_position - cloud.points
    to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", cloud.normals_true, to_cam)
    assert np.all(cos >= np.cos(np.deg2rad(80.0)) - 1e-3)  # grazing hits dropped


def test_depth_noise_has_the_stated_std(mug) -> None:
    clean = render_point_cloud(mug, np.random.default_rng(5), noise_base=0.0, noise_quadratic=0.0)
    noisy = render_point_cloud(
        mug, np.random.default_rng(5), noise_base=0.001, noise_quadratic=0.004
    )
    np.testing.assert_array_equal(clean.camera_position, noisy.camera_position)
    residual = np.linalg.norm(noisy.points - clean.points, axis=1)
    sigma = 0.001 + 0.004 * clean.depth**2
    # |N(0, sigma)| / sigma has mean sqrt(2 / pi)
    assert np.mean(residual / sigma) == pytest.approx(np.sqrt(2.0 / np.pi), rel=0.08)


def test_noise_free_handle_normals_orthogonal_to_handle_axis(mug, rng) -> None:
    cloud = render_point_cloud(
        mug, rng, noise_base=0.0, noise_quadratic=0.0, camera_position=np.array([0.5, -0.15, 0.2])
    )
    handle = cloud.part == HANDLE
    assert handle.sum() > 100
    pts = cloud.points[handle]
    _, tangent, _ = nearest_handle(pts, mug.handle_centrelines)
    cos_true = np.abs(np.einsum("ij,ij->i", cloud.normals_true[handle], tangent))
    # facets are flat, and the nearest-segment tangent is piecewise constant
    assert np.quantile(cos_true, 0.99) < 0.1 and np.max(cos_true) < 0.2
    est = estimate_normals(pts, cloud.camera_position, radius=0.006, support=cloud.points)
    cos_est = np.abs(np.einsum("ij,ij->i", est, tangent))
    assert np.median(cos_est) < 0.1


def test_render_rejects_bad_camera(mug, rng) -> None:
    with pytest.raises(ValueError, match="camera_position"):
        render_point_cloud(mug, rng, camera_position=np.array([np.nan, 0.0, 0.0]))


def test_render_rejects_bad_resolution(mug, rng) -> None:
    with pytest.raises(ValueError, match="resolution"):
        render_point_cloud(mug, rng, resolution=(0, 10))


def test_subsample_fps_is_unique_and_spread(mug, rng) -> None:
    cloud = render_point_cloud(mug, rng)
    sub = subsample(cloud, 500, rng)
    assert len(sub) == 500
    assert len(np.unique(sub.face_index * 0 + np.arange(500))) == 500
    assert len({tuple(p) for p in sub.points}) == 500
    rand = subsample(cloud, 500, rng, method="random")
    # farthest-point sampling covers the cloud better than random sampling
    from scipy.spatial import cKDTree

    cover_fps = cKDTree(sub.points).query(cloud.points)[0].max()
    cover_rand = cKDTree(rand.points).query(cloud.points)[0].max()
    assert cover_fps < cover_rand


def test_subsample_keeps_all_when_too_few(mug, rng) -> None:
    cloud = render_point_cloud(mug, rng, resolution=(20, 20))
    assert len(subsample(cloud, 10_000, rng)) == len(cloud)


def test_subsample_rejects_empty_cloud(mug, rng) -> None:
    cloud = render_point_cloud(mug, rng).select(np.array([], dtype=np.int64))
    with pytest.raises(ValueError, match="cloud.points"):
        subsample(cloud, 10, rng)


def test_subsample_rejects_unknown_method(mug, rng) -> None:
    cloud = render_point_cloud(mug, rng)
    with pytest.raises(ValueError, match="method"):
        subsample(cloud, 10, rng, method="voxel")
