"""Ground-truth grasp success (section 4.2, Fig. 4).

"A grasp is labeled successful if it is located on a handle and the hand orientation is
orthogonal to the handle and the approach direction."

Here a grasp (candidate point p, roll psi) succeeds iff
    1. p is on a handle: its part label is 1 when labels are given, otherwise its
       distance to the nearest handle centreline is <= tube radius + ``tolerance``; and
    2. the closing axis c(n, psi) (orthogonal to the approach by construction, see
       :func:`salnet.envs.grasp.hand.closing_direction`) makes an angle of at least
       ``min_angle_deg`` (default 60 deg, i.e. ``|c . t| <= 0.5``) with the handle
       tangent t at the nearest centreline point.
With 8 rolls over [0, 2 pi) the closing axes are 45 deg apart, so whenever the handle
tangent lies in the plane orthogonal to the approach at least one roll has an angle of
>= 67.5 deg: the 60 deg tolerance always leaves a successful orientation on a handle.

Shape contract: points (N, 3), normals (N, 3), part (N,) optional; success (N, O) bool,
or (N,) bool when ``roll_index`` (N,) is given.
"""

from __future__ import annotations

import numpy as np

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
    d, _, h = nearest_handle(pts, obj.handle_centrelines)
    radii = np.asarray(obj.handle_radii, dtype=np.float64)[h]
    return d <= radii + tolerance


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
) -> np.ndarray | None:
    """Ground-truth success of grasps at candidate points and rolls.

    Args:
        obj: Object with handle centrelines (and radii).
        points: (N, 3) candidate points.
        normals: (N, 3) outward normals the hand approaches along (estimated ones).
        roll_index: Optional (N,) int roll per point; if None the full table is returned.
        n_orient: Number of rolls over [0, 2 pi).
        part: Optional (N,) part labels of the points (from the sensor's face hits).
        tolerance: Extra distance beyond the tube radius for the geometric handle test.
        min_angle_deg: Minimum angle between closing axis and handle tangent.

    Returns:
        (N, O) bool table, (N,) bool if ``roll_index`` is given, or None when the object
        has no handle ground truth.

    Raises:
        ValueError: On bad shapes, non-finite values or an out-of-range ``roll_index``.
    """
    if not obj.handle_centrelines:
        return None
    pts = check_points(points, "points")
    nrm = check_points(normals, "normals")
    if nrm.shape != pts.shape:
        raise ValueError(f"normals must match points: expected {pts.shape}, got {nrm.shape}")
    if not 0.0 <= min_angle_deg <= 90.0:
        raise ValueError(f"min_angle_deg must be in [0, 90], got {min_angle_deg}")
    handle = on_handle(obj, pts, part=part, tolerance=tolerance)
    _, tangent, _ = nearest_handle(pts, obj.handle_centrelines)
    closing = closing_direction(nrm[:, None, :], roll_angles(n_orient))  # (N, O, 3)
    cos = np.abs(np.einsum("nok,nk->no", closing, tangent))
    table = handle[:, None] & (cos <= np.cos(np.deg2rad(min_angle_deg)) + 1e-12)
    if roll_index is None:
        return table
    idx = np.asarray(roll_index)
    if idx.shape != (len(pts),) or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"roll_index must be an int array of shape ({len(pts)},), got "
                         f"{idx.dtype} {idx.shape}")
    if np.any((idx < 0) | (idx >= n_orient)):
        raise ValueError(f"roll_index must be in [0, {n_orient}), got range "
                         f"[{idx.min()}, {idx.max()}]")
    return table[np.arange(len(pts)), idx]
