"""Ground-truth grasp success (section 4.2, Fig. 4).

"A grasp is labeled successful if it is located on a handle and the hand orientation is
orthogonal to the handle and the approach direction."

Here a grasp (candidate point p, roll psi) succeeds iff
    1. p is on a handle: its part label is 1 when labels are given, otherwise its
       distance to the nearest handle centreline is <= tube radius + ``tolerance`` (without
       centrelines: the nearest mesh face is labelled handle and lies within ``tolerance``); and
    2. the closing axis c(n, psi) (orthogonal to the approach by construction, see
       :func:`salnet.envs.grasp.hand.closing_direction`) makes an angle of at least
       ``min_angle_deg`` (default 60 deg, i.e. ``|c . t| <= 0.5``) with the handle
       tangent t at the nearest centreline point.

**Without centrelines** (real meshes carry face labels at best) the handle tangent is derived
locally from the labelled faces (:func:`handle_axes`): a handle is a tube, and every normal of
a tube is orthogonal to its axis, so the local axis at p is the direction ``t`` minimising
``sum_f a_f (n_f . t)^2`` over the handle faces f whose centroids lie within ``axis_radius`` of
p (area ``a_f``, unit normal ``n_f``): the eigenvector of the smallest eigenvalue of the
area-weighted normal scatter ``sum_f a_f n_f n_f^T``. The ball must reach around the tube's
cross-section (default 1.5 cm for tubes of 4-9 mm radius); a ball holding fewer than 3 faces
falls back to the 8 nearest handle faces.
With 8 rolls over [0, 2 pi) the closing axes are 45 deg apart, so whenever the handle
tangent lies in the plane orthogonal to the approach at least one roll has an angle of
>= 67.5 deg: the 60 deg tolerance always leaves a successful orientation on a handle.

Shape contract: points (N, 3), normals (N, 3), part (N,) optional; success (N, O) bool,
or (N,) bool when ``roll_index`` (N,) is given.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from salnet.envs.grasp.features import check_points
from salnet.envs.grasp.hand import closing_direction, roll_angles
from salnet.envs.grasp.objects import HANDLE, GraspObject


def nearest_handle(
    points: np.ndarray, centrelines: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest point on any handle centreline polyline.

    Args:
        points: (N, 3) query points.
        centrelines: Non-empty list of (M_h, 3) polylines.

    Returns:
        ``(distance (N,), unit tangent (N, 3) of the nearest segment, handle id (N,))``.

    Raises:
        ValueError: If ``centrelines`` is empty or ``points`` has the wrong shape.
    """
    pts = check_points(points, "points")
    if len(centrelines) == 0:
        raise ValueError("centrelines must be non-empty, got 0 handles")
    best_d = np.full(len(pts), np.inf)
    best_t = np.zeros((len(pts), 3))
    best_h = np.zeros(len(pts), dtype=np.int64)
    for h, line in enumerate(centrelines):
        a, b = line[:-1], line[1:]
        ab = b - a
        length2 = np.einsum("mk,mk->m", ab, ab)
        u = np.einsum("nmk,mk->nm", pts[:, None, :] - a[None], ab) / length2
        u = np.clip(u, 0.0, 1.0)
        d = np.linalg.norm(pts[:, None, :] - (a[None] + u[..., None] * ab[None]), axis=2)
        seg = np.argmin(d, axis=1)
        dmin = d[np.arange(len(pts)), seg]
        better = dmin < best_d
        best_d[better] = dmin[better]
        best_t[better] = (ab / np.sqrt(length2)[:, None])[seg[better]]
        best_h[better] = h
    return best_d, best_t, best_h


def on_handle(
    obj: GraspObject,
    points: np.ndarray,
    *,
    part: np.ndarray | None = None,
    tolerance: float = 0.003,
) -> np.ndarray:
    """(N,) bool handle membership: ``part == 1`` if given, else the distance test."""
    pts = check_points(points, "points")
    if part is not None:
        part = np.asarray(part)
        if part.shape != (len(pts),):
            raise ValueError(f"part must have shape ({len(pts)},), got {part.shape}")
        return part == HANDLE
    if not obj.handle_centrelines:
        if not obj.has_face_labels:
            raise ValueError(
                "on_handle: the object has neither handle centrelines nor faces "
                "labelled handle (face_part)"
            )
        assert obj.face_part is not None  # has_face_labels implies it
        _, dist, tri = obj.mesh.nearest.on_surface(pts)
        return (obj.face_part[np.asarray(tri, dtype=np.int64)] == HANDLE) & (dist <= tolerance)
    d, _, h = nearest_handle(pts, obj.handle_centrelines)
    radii = np.asarray(obj.handle_radii, dtype=np.float64)[h]
    return d <= radii + tolerance


def handle_axes(obj: GraspObject, points: np.ndarray, *, axis_radius: float = 0.015) -> np.ndarray:
    """Local handle axis (N, 3) at each point from the faces labelled handle (module docstring).

    Args:
        obj: an object whose ``face_part`` labels some faces as handle.
        points: (N, 3) query points (on or near the handle).
        axis_radius: radius (m) of the ball of handle faces that defines the local axis.

    Returns:
        (N, 3) unit vectors (sign arbitrary).

    Raises:
        ValueError: if no face is labelled handle, or on bad points / radius.
    """
    pts = check_points(points, "points")
    if not obj.has_face_labels:
        raise ValueError("handle_axes: no face of the object is labelled handle (face_part == 1)")
    if not (isinstance(axis_radius, (int, float)) and np.isfinite(axis_radius) and axis_radius > 0):
        raise ValueError(f"axis_radius: expected a positive number of metres, got {axis_radius!r}")
    assert obj.face_part is not None  # has_face_labels implies it
    faces = np.nonzero(obj.face_part == HANDLE)[0]
    centroids = np.asarray(obj.mesh.triangles_center)[faces]
    normals = np.asarray(obj.mesh.face_normals)[faces]
    area = np.asarray(obj.mesh.area_faces)[faces]
    outer = area[:, None, None] * normals[:, :, None] * normals[:, None, :]  # (F_h, 3, 3)
    tree = cKDTree(centroids)
    pairs = cKDTree(pts).sparse_distance_matrix(tree, axis_radius, output_type="ndarray")
    scatter = np.zeros((len(pts), 3, 3))
    np.add.at(scatter, pairs["i"], outer[pairs["j"]])
    few = np.bincount(pairs["i"], minlength=len(pts)) < 3
    if few.any():
        _, idx = tree.query(pts[few], k=min(8, len(faces)))
        scatter[few] = outer[np.asarray(idx).reshape(int(few.sum()), -1)].sum(axis=1)
    _, vecs = np.linalg.eigh(scatter)
    return vecs[:, :, 0]


def grasp_success(
    obj: GraspObject,
    points: np.ndarray,
    normals: np.ndarray,
    roll_index: np.ndarray | None = None,
    *,
    n_orient: int = 8,
    part: np.ndarray | None = None,
    tolerance: float = 0.003,
    min_angle_deg: float = 60.0,
    axis_radius: float = 0.015,
) -> np.ndarray | None:
    """Ground-truth success of grasps at candidate points and rolls.

    Args:
        obj: Object with handle centrelines (and radii), or with faces labelled handle.
        points: (N, 3) candidate points.
        normals: (N, 3) outward normals the hand approaches along (estimated ones).
        roll_index: Optional (N,) int roll per point; if None the full table is returned.
        n_orient: Number of rolls over [0, 2 pi).
        part: Optional (N,) part labels of the points (from the sensor's face hits).
        tolerance: Extra distance beyond the tube radius for the geometric handle test.
        min_angle_deg: Minimum angle between closing axis and handle tangent.
        axis_radius: Ball radius of :func:`handle_axes` (objects without centrelines).

    Returns:
        (N, O) bool table, (N,) bool if ``roll_index`` is given, or None when the object
        has no handle ground truth (neither centrelines nor faces labelled handle).

    Raises:
        ValueError: On bad shapes, non-finite values or an out-of-range ``roll_index``.
    """
    if not obj.has_labels:
        return None
    pts = check_points(points, "points")
    nrm = check_points(normals, "normals")
    if nrm.shape != pts.shape:
        raise ValueError(f"normals must match points: expected {pts.shape}, got {nrm.shape}")
    if not 0.0 <= min_angle_deg <= 90.0:
        raise ValueError(f"min_angle_deg must be in [0, 90], got {min_angle_deg}")
    handle = on_handle(obj, pts, part=part, tolerance=tolerance)
    if obj.handle_centrelines:
        _, tangent, _ = nearest_handle(pts, obj.handle_centrelines)
    else:
        tangent = handle_axes(obj, pts, axis_radius=axis_radius)
    closing = closing_direction(nrm[:, None, :], roll_angles(n_orient))  # (N, O, 3)
    cos = np.abs(np.einsum("nok,nk->no", closing, tangent))
    table = handle[:, None] & (cos <= np.cos(np.deg2rad(min_angle_deg)) + 1e-12)
    if roll_index is None:
        return table
    idx = np.asarray(roll_index)
    if idx.shape != (len(pts),) or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(
            f"roll_index must be an int array of shape ({len(pts)},), got {idx.dtype} {idx.shape}"
        )
    if np.any((idx < 0) | (idx >= n_orient)):
        raise ValueError(
            f"roll_index must be in [0, {n_orient}), got range [{idx.min()}, {idx.max()}]"
        )
    return table[np.arange(len(pts)), idx]
