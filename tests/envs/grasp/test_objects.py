"""Procedural objects: labels agree with geometry, loading user meshes."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs.grasp import FAMILIES, load_object, make_object
from salnet.envs.grasp.objects import BODY, HANDLE, revolve_profile, sweep_tube
from salnet.envs.grasp.truth import nearest_handle


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_family_builds_labelled_closed_mesh(family: str, rng: np.random.Generator) -> None:
    obj = make_object(family, rng)
    n_faces = len(obj.mesh.faces)
    assert obj.family == family
    assert obj.face_part.shape == (n_faces,)
    assert set(np.unique(obj.face_part)) == {BODY, HANDLE}
    assert len(obj.handle_centrelines) == len(obj.handle_radii) >= 1
    assert obj.mesh.is_watertight
    assert obj.mesh.volume > 0.0  # outward orientation
    assert obj.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)
    if family == "pot":
        assert len(obj.handle_centrelines) == 2


def test_handle_vertices_lie_on_tube(mug) -> None:
    faces = np.asarray(mug.mesh.faces)[mug.face_part == HANDLE]
    verts = np.asarray(mug.mesh.vertices)[np.unique(faces)]
    d, _, _ = nearest_handle(verts, mug.handle_centrelines)
    r = mug.handle_radii[0]
    assert np.all(d <= r + 1e-9)
    ring = d > 1e-9  # all but the two cap centres
    assert ring.sum() == len(verts) - 2
    assert np.all(d[ring] >= 0.95 * r)


def test_body_vertices_are_off_the_handle(mug) -> None:
    faces = np.asarray(mug.mesh.faces)[mug.face_part == BODY]
    verts = np.asarray(mug.mesh.vertices)[np.unique(faces)]
    d, _, _ = nearest_handle(verts, mug.handle_centrelines)
    # only the wall right at the two attachments comes close to the centreline ends
    assert np.mean(d > mug.handle_radii[0]) > 0.95


def test_handle_side_face_normals_orthogonal_to_axis(mug) -> None:
    mask = mug.face_part == HANDLE
    centres = np.asarray(mug.mesh.triangles_center)[mask]
    normals = np.asarray(mug.mesh.face_normals)[mask]
    d, tangent, _ = nearest_handle(centres, mug.handle_centrelines)
    side = d > 0.85 * mug.handle_radii[0]  # cap triangle centres sit at 2/3 radius
    cos = np.abs(np.einsum("ij,ij->i", normals[side], tangent[side]))
    assert np.max(cos) < 0.15


def test_same_seed_same_object() -> None:
    a = make_object("pitcher", np.random.default_rng(3))
    b = make_object("pitcher", np.random.default_rng(3))
    c = make_object("pitcher", np.random.default_rng(4))
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert not np.allclose(a.mesh.vertices, c.mesh.vertices)


def test_unknown_family_raises(rng) -> None:
    with pytest.raises(ValueError, match="family"):
        make_object("teapot", rng)


def test_revolve_profile_rejects_off_axis_profile() -> None:
    with pytest.raises(ValueError, match="axis"):
        revolve_profile(np.array([[0.1, 0.0], [0.2, 0.1], [0.0, 0.2]]))


def test_sweep_tube_rejects_bad_centreline() -> None:
    with pytest.raises(ValueError, match="centreline"):
        sweep_tube(np.zeros((5, 2)), 0.01)


def test_load_object_roundtrip_with_labels(mug, tmp_path) -> None:
    path = tmp_path / "mug.ply"
    mug.mesh.export(path)
    loaded = load_object(path, face_part=mug.face_part, handle_centrelines=mug.handle_centrelines)
    assert len(loaded.mesh.faces) == len(mug.mesh.faces)
    np.testing.assert_allclose(loaded.mesh.triangles, mug.mesh.triangles, atol=1e-6)
    assert loaded.has_labels
    assert loaded.handle_radii[0] == pytest.approx(mug.handle_radii[0], rel=0.05)


def test_load_object_unlabelled(mug, tmp_path) -> None:
    path = tmp_path / "mug.stl"
    mug.mesh.export(path)
    loaded = load_object(path)
    assert loaded.face_part is None and not loaded.has_labels


def test_load_object_rejects_wrong_face_part_length(mug, tmp_path) -> None:
    path = tmp_path / "mug.ply"
    mug.mesh.export(path)
    with pytest.raises(ValueError, match="face_part"):
        load_object(path, face_part=mug.face_part[:-1])


def test_load_object_rejects_bad_centreline(mug, tmp_path) -> None:
    path = tmp_path / "mug.ply"
    mug.mesh.export(path)
    with pytest.raises(ValueError, match=r"handle_centrelines\[0\]"):
        load_object(path, face_part=mug.face_part, handle_centrelines=[np.zeros((4, 2))])


def test_load_object_needs_radii_without_labels(mug, tmp_path) -> None:
    path = tmp_path / "mug.ply"
    mug.mesh.export(path)
    with pytest.raises(ValueError, match="handle_radii"):
        load_object(path, handle_centrelines=mug.handle_centrelines)


def test_load_object_rejects_radii_count(mug, tmp_path) -> None:
    path = tmp_path / "mug.ply"
    mug.mesh.export(path)
    with pytest.raises(ValueError, match="handle_radii"):
        load_object(path, handle_centrelines=mug.handle_centrelines, handle_radii=[0.01, 0.02])
