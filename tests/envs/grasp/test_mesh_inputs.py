"""Meshes as users have them: trimesh objects, units, up axes, transforms, face labels only."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from salnet.envs.grasp import make_scene
from salnet.envs.grasp.objects import BODY, HANDLE, GraspObject, load_object, mesh_placement
from salnet.envs.grasp.truth import grasp_success, handle_axes, on_handle

R_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z-up -> y-up file


def test_trimesh_primitive_loads_and_is_copied() -> None:
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.1)
    before = np.array(cyl.vertices)
    obj = load_object(cyl, transform=trimesh.transformations.translation_matrix([0, 0, 0.05]))
    np.testing.assert_allclose(obj.mesh.bounds, [[-0.04, -0.04, 0.0], [0.04, 0.04, 0.1]], atol=1e-3)
    np.testing.assert_array_equal(cyl.vertices, before)  # the user's mesh is untouched
    assert not obj.has_labels and obj.family == "loaded"


@pytest.mark.parametrize(
    "factor, unit, fix",
    [(1000.0, "millimetres", "scale=0.001"), (100.0, "centimetres", "scale=0.01")],
)
def test_implausible_units_name_the_unit_and_the_fix(mug, factor, unit, fix) -> None:
    big = trimesh.Trimesh(mug.mesh.vertices * factor, mug.mesh.faces, process=False)
    with pytest.raises(ValueError, match=rf"over 1 m; it seems to be in {unit}: pass {fix}"):
        load_object(big)
    fixed = load_object(
        big,
        scale=1 / factor,
        face_part=mug.face_part,
        handle_centrelines=[c * factor for c in mug.handle_centrelines],
    )
    np.testing.assert_allclose(fixed.mesh.vertices, mug.mesh.vertices, atol=1e-9)
    np.testing.assert_allclose(fixed.handle_centrelines[0], mug.handle_centrelines[0], atol=1e-9)
    assert fixed.handle_radii[0] == pytest.approx(mug.handle_radii[0], rel=0.05)


def test_too_small_and_bypass(mug) -> None:
    tiny = trimesh.Trimesh(mug.mesh.vertices * 0.01, mug.mesh.faces, process=False)
    with pytest.raises(
        ValueError, match=r"under 0.01 m; it seems to be scaled down.*pass scale=100 "
    ):
        load_object(tiny)
    assert load_object(tiny, check_units=False).mesh.extents.max() < 0.01
    assert load_object(tiny, scale=100).mesh.extents.max() == pytest.approx(mug.mesh.extents.max())


def test_up_axis_rotates_to_z_and_bad_placements_are_refused(mug) -> None:
    y_up = trimesh.Trimesh(mug.mesh.vertices @ R_Y_UP.T, mug.mesh.faces, process=False)
    assert np.argmax(y_up.extents) != 2 or y_up.extents[1] > y_up.extents[2]
    back = load_object(y_up, up_axis="y")
    np.testing.assert_allclose(back.mesh.vertices, mug.mesh.vertices, atol=1e-12)
    for axis in ["x", "-x", "y", "-y", "z", "-z"]:  # each named axis goes to +z
        m = mesh_placement(up_axis=axis)[:3, :3]
        v = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}[axis[-1]]
        np.testing.assert_allclose(m @ (np.array(v) * (-1 if axis[0] == "-" else 1)), [0, 0, 1])
        assert np.linalg.det(m) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="up_axis: expected one of"):
        load_object(mug.mesh, up_axis="up")
    with pytest.raises(ValueError, match="scale: expected a positive number"):
        load_object(mug.mesh, scale=-1)
    with pytest.raises(ValueError, match=r"transform: expected a finite \(4, 4\)"):
        load_object(mug.mesh, transform=np.eye(3))
    with pytest.raises(ValueError, match="positive determinant"):
        load_object(mug.mesh, transform=np.diag([-1.0, 1, 1, 1]))
    with pytest.raises(TypeError, match="path: expected a mesh file path or a trimesh.Trimesh"):
        load_object(42)


def _labelled_tube(mesh: trimesh.Trimesh) -> GraspObject:
    body = trimesh.creation.box((0.04, 0.04, 0.04))
    both = trimesh.util.concatenate([body, mesh])
    part = np.r_[np.full(len(body.faces), BODY), np.full(len(mesh.faces), HANDLE)]
    return GraspObject(both, part, [], [], "loaded")


def test_handle_axes_from_face_labels_straight_and_curved() -> None:
    bar = trimesh.creation.cylinder(radius=0.006, height=0.12, sections=24)
    bar.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # along y
    bar.apply_translation([0.0, 0.0, 0.1])
    obj = _labelled_tube(bar)
    ys = np.linspace(-0.04, 0.04, 9)
    side = np.stack([np.full(9, 0.006), ys, np.full(9, 0.1)], 1)
    np.testing.assert_allclose(np.abs(handle_axes(obj, side) @ [0, 1, 0]), 1.0, atol=1e-6)
    ring = trimesh.creation.torus(0.05, 0.006, major_sections=64, minor_sections=16)
    ring.apply_translation([0.0, 0.0, 0.1])
    obj = _labelled_tube(ring)
    phi = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    pts = np.stack([0.056 * np.cos(phi), 0.056 * np.sin(phi), np.full(12, 0.1)], 1)
    tangent = np.stack([-np.sin(phi), np.cos(phi), np.zeros(12)], 1)
    cos = np.abs(np.einsum("ij,ij->i", handle_axes(obj, pts), tangent))
    assert cos.min() > 0.99
    with pytest.raises(ValueError, match="no face of the object is labelled handle"):
        handle_axes(GraspObject(bar, np.zeros(len(bar.faces), np.int64), [], [], "x"), side)


def test_face_labels_alone_give_the_same_ground_truth_as_centrelines(mug_scene) -> None:
    mug = mug_scene.obj
    labels_only = load_object(mug.mesh, face_part=mug.face_part)
    assert labels_only.has_labels and not labels_only.handle_centrelines
    pts, nrm, part = mug_scene.points, mug_scene.normals, mug_scene.part
    with_lines = grasp_success(mug, pts, nrm, part=part)
    from_faces = grasp_success(labels_only, pts, nrm, part=part)
    handle = part == HANDLE
    agree = (with_lines[handle] == from_faces[handle]).mean()
    assert agree > 0.9, agree  # the local axis from faces vs the exact centreline tangent
    assert not from_faces[~handle].any()
    geometric = on_handle(labels_only, mug.mesh.triangles_center[mug.face_part == HANDLE][:50])
    assert geometric.all()


def test_scene_from_a_labelled_user_mesh_has_ground_truth(mug, rng) -> None:
    obj = load_object(
        trimesh.Trimesh(mug.mesh.vertices * 1000, mug.mesh.faces, process=False),
        face_part=mug.face_part,
        scale=0.001,
    )
    scene = make_scene(obj, rng, n_points=300)
    assert scene.success is not None and scene.success.shape == (len(scene.points), 8)
    assert not scene.success[~scene.on_handle].any()
