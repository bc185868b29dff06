"""PCA normals and scatter-matrix eigenvalues against slow loops and analytic shapes."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs.grasp import eigen_features, estimate_normals, local_pca
from salnet.envs.grasp.features import local_pca_reference


def test_vectorised_matches_reference(mug_scene) -> None:
    idx = np.arange(0, mug_scene.n_points, 97)
    pts = mug_scene.points[idx]
    evals, evecs, counts = local_pca(pts, 0.015, support=mug_scene.cloud)
    ref_evals, ref_normals = local_pca_reference(pts, 0.015, support=mug_scene.cloud)
    np.testing.assert_allclose(evals, ref_evals, rtol=1e-7, atol=1e-14)
    ok = counts >= 3
    cos = np.abs(np.einsum("ij,ij->i", evecs[ok, :, 2], ref_normals[ok]))
    np.testing.assert_allclose(cos, 1.0, atol=1e-6)


def test_scene_features_match_reference(mug_scene) -> None:
    idx = np.arange(5, mug_scene.n_points, 211)
    ref_evals, _ = local_pca_reference(mug_scene.points[idx], 0.015, support=mug_scene.cloud)
    np.testing.assert_allclose(mug_scene.eigenvalues[idx], ref_evals / 0.015**2, atol=1e-12)


def _plane(rng: np.random.Generator) -> np.ndarray:
    xy = rng.uniform(-0.05, 0.05, size=(2000, 2))
    return np.column_stack([xy, np.zeros(len(xy))])


def test_plane_normals_point_to_camera(rng) -> None:
    pts = _plane(rng)
    normals = estimate_normals(pts[:50], np.array([0.0, 0.0, -1.0]), support=pts)
    np.testing.assert_allclose(normals, np.tile([0.0, 0.0, -1.0], (50, 1)), atol=1e-9)


def test_plane_eigenvalues(rng) -> None:
    pts = _plane(rng)
    centre = np.array([[0.0, 0.0, 0.0]])
    lam = eigen_features(centre, radius=0.01, normalise="radius", support=pts)[0]
    # uniform disk of radius r: variance r^2 / 4 in each in-plane direction
    assert lam[0] == pytest.approx(0.25, rel=0.25) and lam[1] == pytest.approx(0.25, rel=0.25)
    assert lam[2] == pytest.approx(0.0, abs=1e-12)


def test_line_eigenvalues() -> None:
    pts = np.column_stack([np.linspace(-0.05, 0.05, 1001), np.zeros(1001), np.zeros(1001)])
    lam = eigen_features(np.zeros((1, 3)), radius=0.01, normalise="radius", support=pts)[0]
    # uniform segment [-r, r]: variance r^2 / 3
    assert lam[0] == pytest.approx(1.0 / 3.0, rel=0.01)
    assert lam[1] == pytest.approx(0.0, abs=1e-12) and lam[2] == pytest.approx(0.0, abs=1e-12)


def test_trace_normalisation_sums_to_one(mug_scene) -> None:
    lam = eigen_features(mug_scene.points[:100], normalise="trace", support=mug_scene.cloud)
    np.testing.assert_allclose(lam.sum(axis=1), 1.0)
    assert np.all(np.diff(lam, axis=1) <= 1e-15)  # descending


def test_handle_points_look_thinner_than_body(mug_scene) -> None:
    lam = mug_scene.eigenvalues
    ratio = lam[:, 1] / lam[:, 0]
    assert np.median(ratio[mug_scene.on_handle]) < 0.5 * np.median(ratio[~mug_scene.on_handle])


def test_isolated_point_gets_camera_normal() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    normals = estimate_normals(pts, np.array([0.0, 2.0, 0.0]), radius=0.1)
    np.testing.assert_allclose(normals[0], [0.0, 1.0, 0.0])


def test_rejects_nan_points() -> None:
    with pytest.raises(ValueError, match="points must be finite"):
        local_pca(np.array([[0.0, np.nan, 0.0]]), 0.01)


def test_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\), got \(4, 2\)"):
        local_pca(np.zeros((4, 2)), 0.01)


def test_rejects_empty() -> None:
    with pytest.raises(ValueError, match="points must be non-empty"):
        eigen_features(np.zeros((0, 3)))


def test_rejects_bad_radius() -> None:
    with pytest.raises(ValueError, match="radius"):
        local_pca(np.zeros((4, 3)), 0.0)


def test_rejects_bad_normalise() -> None:
    with pytest.raises(ValueError, match="normalise"):
        eigen_features(np.zeros((4, 3)), normalise="l2")


def test_rejects_bad_camera() -> None:
    with pytest.raises(ValueError, match="camera_position"):
        estimate_normals(np.zeros((4, 3)), np.zeros(2))
