"""Whole-scene bundle: shapes, reproducibility, user meshes."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs.grasp import FAMILIES, load_object, make_scene


def _assert_same(a, b) -> None:
    for name in (
        "points",
        "normals",
        "eigenvalues",
        "collision",
        "success",
        "on_handle",
        "part",
        "cloud",
        "camera_position",
        "rolls",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_shapes_and_dtypes(mug_scene) -> None:
    s = mug_scene
    n, o = s.n_points, s.n_orient
    assert (n, o) == (2000, 8)
    assert s.points.shape == s.normals.shape == s.eigenvalues.shape == (n, 3)
    assert s.collision.shape == (n, o, 30) and s.collision.dtype == bool
    assert s.success.shape == (n, o) and s.success.dtype == bool
    assert s.on_handle.shape == (n,) and s.camera_position.shape == (3,)
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    assert 0.0 < s.collision.mean() < 1.0


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_same_seed_identical_arrays(family: str) -> None:
    a = make_scene(family, np.random.default_rng(11), n_points=300)
    b = make_scene(family, np.random.default_rng(11), n_points=300)
    _assert_same(a, b)
    c = make_scene(family, np.random.default_rng(12), n_points=300)
    assert not np.array_equal(a.points, c.points)


def test_loaded_unlabelled_mesh_works_without_truth(mug_scene, tmp_path, rng) -> None:
    path = tmp_path / "m.obj"
    mug_scene.obj.mesh.export(path)
    scene = make_scene(load_object(path), rng, n_points=200, n_orient=4)
    assert scene.success is None and scene.on_handle is None and scene.part is None
    assert scene.collision.shape == (200, 4, 30)


def test_rejects_unknown_family(rng) -> None:
    with pytest.raises(ValueError, match="family"):
        make_scene("vase", rng)


def test_rejects_bad_n_points(rng) -> None:
    with pytest.raises(ValueError, match="n_points"):
        make_scene("mug", rng, n_points=0)


def test_rejects_bad_n_orient(rng) -> None:
    with pytest.raises(ValueError, match="n_orient"):
        make_scene("mug", rng, n_orient=0)
