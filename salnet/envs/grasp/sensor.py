"""Single-view depth sensor: a self-occluded, noisy point cloud by ray casting.

A pinhole camera sits on a sphere around the object's bounding-box centre, looking at
it, at a random azimuth and an elevation drawn from a range. One ray per pixel of an
(H, W) grid is cast with Embree (``trimesh.ray.ray_pyembree``); only the first hit per
ray is kept, so the back of the object is missing (self-occlusion). Hits whose incidence
angle (between the ray and the face normal) exceeds ``max_incidence_deg`` are dropped
(grazing returns), and each hit is displaced along its ray by Gaussian noise whose
standard deviation grows with depth, ``sigma(d) = noise_base + noise_quadratic * d**2``
(structured-light style).

Shape contract:
    ``PointCloud.points`` (N, 3), ``normals_true`` (N, 3) face normals oriented towards
    the camera, ``face_index`` (N,) int64, ``part`` (N,) int64 or None, ``depth`` (N,),
    ``camera_position`` (3,).
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from salnet.envs.grasp.objects import GraspObject

logger = logging.getLogger(__name__)


class EmbreeUnavailableError(RuntimeError):
    """Raised when the Embree ray engine (package ``embreex``) cannot be used."""


class RayIntersector(Protocol):
    """What :func:`make_intersector` returns: trimesh's Embree or pure-numpy intersector."""

    def intersects_location(
        self, ray_origins: ArrayLike, ray_directions: ArrayLike, *, multiple_hits: bool = ...
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, 3) hit locations, (K,) ray index and (K,) triangle index of each hit."""
        ...


@dataclass(frozen=True)
class PointCloud:
    """A single-view point cloud.

    Attributes:
        points: (N, 3) noisy surface points.
        normals_true: (N, 3) unit normals of the faces hit, oriented towards the camera.
        face_index: (N,) int64 index of the face each ray hit.
        part: (N,) int64 part label of the face hit, or None if the object is unlabelled.
        depth: (N,) noise-free distance from the camera to the hit.
        camera_position: (3,) camera centre.
    """

    points: np.ndarray
    normals_true: np.ndarray
    face_index: np.ndarray
    part: np.ndarray | None
    depth: np.ndarray
    camera_position: np.ndarray

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def select(self, index: np.ndarray) -> PointCloud:
        """Subset of the cloud at integer ``index`` (K,)."""
        return PointCloud(
            self.points[index],
            self.normals_true[index],
            self.face_index[index],
            None if self.part is None else self.part[index],
            self.depth[index],
            self.camera_position,
        )


def make_intersector(mesh: trimesh.Trimesh, *, allow_slow: bool = False) -> RayIntersector:
    """Embree ray intersector for ``mesh``.

    trimesh silently falls back to its pure-numpy intersector (thousands of times
    slower) when ``embreex`` is missing; here that is an error unless ``allow_slow``.

    Args:
        mesh: Mesh to intersect.
        allow_slow: If True, fall back to ``trimesh.ray.ray_triangle`` with a warning.

    Returns:
        An intersector with ``intersects_location``.

    Raises:
        EmbreeUnavailableError: If embreex is not importable and ``allow_slow`` is False.
    """
    try:
        import embreex  # noqa: F401
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError as err:
        message = (
            "Embree ray engine unavailable (pip install embreex); trimesh's fallback "
            "intersector is ~1000x slower"
        )
        if not allow_slow:
            raise EmbreeUnavailableError(message) from err
        warnings.warn(message, RuntimeWarning, stacklevel=2)
        from trimesh.ray.ray_triangle import RayMeshIntersector as SlowIntersector

        return SlowIntersector(mesh)
    return RayMeshIntersector(mesh)


def sample_camera(
    rng: np.random.Generator,
    centre: np.ndarray,
    *,
    distance: float = 0.5,
    elevation_range_deg: tuple[float, float] = (10.0, 60.0),
) -> np.ndarray:
    """Camera position (3,) on a sphere of ``distance`` around ``centre``.

    Azimuth is uniform in [0, 2 pi); elevation uniform in ``elevation_range_deg``.
    """
    lo, hi = elevation_range_deg
    if not -90.0 <= lo <= hi <= 90.0:
        raise ValueError(f"elevation_range_deg must satisfy -90 <= lo <= hi <= 90, got {(lo, hi)}")
    az = rng.uniform(0.0, 2.0 * np.pi)
    el = np.deg2rad(rng.uniform(lo, hi))
    offset = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return np.asarray(centre, dtype=np.float64) + distance * offset


def camera_rays(
    camera_position: np.ndarray,
    target: np.ndarray,
    half_angle: float,
    resolution: tuple[int, int],
) -> np.ndarray:
    """Unit ray directions (H * W, 3) of a square-pixel pinhole camera looking at target."""
    forward = _unit(np.asarray(target, dtype=np.float64) - camera_position)
    helper = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    right = _unit(np.cross(forward, helper))
    up = np.cross(right, forward)
    h, w = resolution
    extent = np.tan(half_angle)
    v, u = np.meshgrid(
        np.linspace(extent, -extent, h), np.linspace(-extent, extent, w), indexing="ij"
    )
    d = forward[None] + u.reshape(-1, 1) * right[None] + v.reshape(-1, 1) * up[None]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def render_point_cloud(
    obj: GraspObject,
    rng: np.random.Generator,
    *,
    resolution: tuple[int, int] = (100, 100),
    distance: float = 0.5,
    elevation_range_deg: tuple[float, float] = (10.0, 60.0),
    fov_margin: float = 1.05,
    noise_base: float = 0.0005,
    noise_quadratic: float = 0.004,
    max_incidence_deg: float = 80.0,
    camera_position: np.ndarray | None = None,
    allow_slow: bool = False,
) -> PointCloud:
    """Cast one ray per pixel and return the noisy first hits.

    The field of view is fitted to the object's bounding sphere (times ``fov_margin``),
    so roughly a third of the rays hit; 100 x 100 rays give about 2500-4000 points.

    Args:
        obj: Object to observe.
        rng: Draws the camera pose (unless ``camera_position`` is given) and the noise.
        resolution: (H, W) ray grid.
        distance: Camera distance to the bounding-box centre (m).
        elevation_range_deg: Range of camera elevation above the horizontal.
        fov_margin: Field-of-view enlargement over the bounding sphere.
        noise_base: Depth-noise standard deviation at zero depth (m).
        noise_quadratic: Coefficient of depth**2 in the noise standard deviation (1/m).
        max_incidence_deg: Hits with a larger ray/normal angle are dropped.
        camera_position: Optional fixed (3,) camera position.
        allow_slow: Passed to :func:`make_intersector`.

    Returns:
        The point cloud, in ray order.

    Raises:
        ValueError: On bad parameters, or if no ray hits the object.
    """
    h, w = resolution
    if h < 1 or w < 1:
        raise ValueError(f"resolution must be two positive ints, got {resolution}")
    if not 0.0 < max_incidence_deg <= 90.0:
        raise ValueError(f"max_incidence_deg must be in (0, 90], got {max_incidence_deg}")
    if noise_base < 0.0 or noise_quadratic < 0.0:
        raise ValueError(
            f"noise_base and noise_quadratic must be >= 0, got {noise_base}, {noise_quadratic}"
        )
    mesh = obj.mesh
    centre = obj.centre
    radius = float(np.linalg.norm(np.asarray(mesh.vertices) - centre, axis=1).max())
    if camera_position is None:
        if distance <= radius:
            raise ValueError(
                f"distance must exceed the bounding radius {radius:.3f}, got {distance}"
            )
        cam = sample_camera(rng, centre, distance=distance, elevation_range_deg=elevation_range_deg)
    else:
        cam = np.asarray(camera_position, dtype=np.float64)
        if cam.shape != (3,) or not np.all(np.isfinite(cam)):
            raise ValueError(f"camera_position must be a finite (3,) array, got {cam.shape}")
    dist = float(np.linalg.norm(cam - centre))
    half_angle = float(np.arcsin(min(1.0, radius * fov_margin / dist)))
    dirs = camera_rays(cam, centre, half_angle, (h, w))
    origins = np.broadcast_to(cam, dirs.shape)
    intersector = make_intersector(mesh, allow_slow=allow_slow)
    loc, ray_idx, tri_idx = intersector.intersects_location(origins, dirs, multiple_hits=False)
    if len(ray_idx) == 0:
        raise ValueError("no ray hit the object: check camera_position / fov_margin")
    ray_dirs = dirs[ray_idx]
    normals = np.asarray(mesh.face_normals)[tri_idx]
    cos_inc = np.einsum("ij,ij->i", ray_dirs, normals)
    keep = np.abs(cos_inc) >= np.cos(np.deg2rad(max_incidence_deg))
    ray_dirs, normals, cos_inc = ray_dirs[keep], normals[keep], cos_inc[keep]
    tri_idx = np.asarray(tri_idx[keep], dtype=np.int64)
    depth = np.einsum("ij,ij->i", np.asarray(loc[keep], dtype=np.float64) - cam, ray_dirs)
    sigma = noise_base + noise_quadratic * depth**2
    noisy_depth = depth + sigma * rng.standard_normal(len(depth))
    points = cam[None] + noisy_depth[:, None] * ray_dirs
    normals = normals * -np.sign(cos_inc)[:, None]
    part = None if obj.face_part is None else obj.face_part[tri_idx]
    logger.debug(
        "rendered %d points (%d rays, %d grazing dropped)", len(points), h * w, int((~keep).sum())
    )
    return PointCloud(points, normals, tri_idx, part, depth, cam)


def subsample(
    cloud: PointCloud,
    n_points: int,
    rng: np.random.Generator,
    *,
    method: str = "fps",
) -> PointCloud:
    """Select ``min(n_points, N)`` candidate points.

    Args:
        cloud: Input cloud (N points).
        n_points: Target number of candidates (> 0).
        rng: Draws the first farthest-point seed or the random subset.
        method: ``"fps"`` (farthest-point sampling, even coverage) or ``"random"``.

    Returns:
        The selected sub-cloud, in selection order.

    Raises:
        ValueError: On an empty cloud, ``n_points < 1`` or an unknown method.
    """
    n = len(cloud)
    if n == 0:
        raise ValueError("cloud.points must be non-empty, got 0 points")
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    k = min(n_points, n)
    if method == "random":
        index = np.sort(rng.choice(n, size=k, replace=False))
    elif method == "fps":
        index = farthest_point_indices(cloud.points, k, int(rng.integers(n)))
    else:
        raise ValueError(f"method must be 'fps' or 'random', got {method!r}")
    return cloud.select(index)


def farthest_point_indices(points: np.ndarray, k: int, start: int) -> np.ndarray:
    """Greedy farthest-point sampling: (k,) indices into (N, 3) ``points``.

    Squared distances use ``|p|^2 - 2 p.q + |q|^2`` on planar coordinate arrays
    (no BLAS call per step); points are centred first, which keeps the cancellation error
    negligible.
    """
    pts = np.asarray(points, dtype=np.float64)
    x, y, z = (np.ascontiguousarray(c) for c in (pts - pts.mean(axis=0)).T)
    sq = x * x + y * y + z * z
    index = np.empty(k, dtype=np.int64)
    index[0] = start
    d2 = sq - 2.0 * (x * x[start] + y * y[start] + z * z[start]) + sq[start]
    for i in range(1, k):
        nxt = int(np.argmax(d2))
        index[i] = nxt
        cand = sq - 2.0 * (x * x[nxt] + y * y[nxt] + z * z[nxt]) + sq[nxt]
        np.minimum(d2, cand, out=d2)
    return index


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
