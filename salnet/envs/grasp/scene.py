"""One grasping scene: object -> cloud -> candidates -> features -> collision bits -> truth.

This is the data behind the three-step grasping MDP of section 4.2 (Fig. 3): candidate
points are the actions at t = 0 (R1 features: ``eigenvalues``), rolls the actions at
t = 1 (R2 features: ``collision``), and ``success`` scores any policy.

Shape contract (N candidates, O rolls, B = 30 bits):
    points (N, 3), normals (N, 3), eigenvalues (N, 3), collision (N, O, B) bool,
    success (N, O) bool or None, on_handle (N,) bool or None, part (N,) or None,
    rolls (O,), cloud (S, 3), camera_position (3,).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from salnet.envs.grasp.features import eigen_features, estimate_normals
from salnet.envs.grasp.hand import HandGeometry, collision_bits, roll_angles
from salnet.envs.grasp.objects import GraspObject, make_object
from salnet.envs.grasp.sensor import render_point_cloud, subsample
from salnet.envs.grasp.truth import grasp_success, on_handle

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class GraspScene:
    """Arrays for one observed object; see the module docstring for shapes."""

    points: np.ndarray
    normals: np.ndarray
    eigenvalues: np.ndarray
    collision: np.ndarray
    success: np.ndarray | None
    on_handle: np.ndarray | None
    part: np.ndarray | None
    rolls: np.ndarray
    cloud: np.ndarray
    camera_position: np.ndarray
    obj: GraspObject = field(repr=False)

    @property
    def n_points(self) -> int:
        """Number of candidate points N."""
        return int(self.points.shape[0])

    @property
    def n_orient(self) -> int:
        """Number of rolls O."""
        return int(self.rolls.shape[0])


def make_scene(
    family: str | GraspObject,
    rng: np.random.Generator,
    *,
    n_points: int = 2000,
    n_orient: int = 8,
    normal_radius: float = 0.01,
    feature_radius: float = 0.015,
    normalise: str = "radius",
    subsample_method: str = "fps",
    geometry: HandGeometry | None = None,
    sensor_options: dict | None = None,
    handle_tolerance: float = 0.003,
    min_angle_deg: float = 60.0,
) -> GraspScene:
    """Generate (or take) an object, observe it once and compute all grasp features.

    Everything random (object shape, camera pose, depth noise, candidate selection) is
    drawn from ``rng`` in that order, so one seed gives identical arrays.

    Args:
        family: Family name for :func:`make_object`, or a ready :class:`GraspObject`.
        rng: The only source of randomness.
        n_points: Candidate points kept (fewer if the cloud is smaller).
        n_orient: Hand rolls over [0, 2 pi).
        normal_radius: PCA ball radius for normals (m).
        feature_radius: Scatter-matrix ball radius for the eigenvalue features (m).
        normalise: Eigenvalue normalisation, see :func:`eigen_features`.
        subsample_method: ``"fps"`` or ``"random"``.
        geometry: Hand model (default :class:`HandGeometry`).
        sensor_options: Extra keyword arguments for :func:`render_point_cloud`.
        handle_tolerance: See :func:`grasp_success`.
        min_angle_deg: See :func:`grasp_success`.

    Returns:
        The scene. Neighbourhoods and collisions use the full cloud, not only candidates.

    Raises:
        ValueError: On bad options (propagated from the stages).
    """
    obj = family if isinstance(family, GraspObject) else make_object(family, rng)
    cloud = render_point_cloud(obj, rng, **(sensor_options or {}))
    cand = subsample(cloud, n_points, rng, method=subsample_method)
    tree = cKDTree(cloud.points)
    normals = estimate_normals(
        cand.points, cloud.camera_position, radius=normal_radius, support=cloud.points, tree=tree
    )
    eig = eigen_features(
        cand.points, radius=feature_radius, normalise=normalise, support=cloud.points, tree=tree
    )
    bits = collision_bits(cand.points, normals, cloud.points, n_orient=n_orient, geometry=geometry)
    success = grasp_success(
        obj,
        cand.points,
        normals,
        n_orient=n_orient,
        part=cand.part,
        tolerance=handle_tolerance,
        min_angle_deg=min_angle_deg,
    )
    handle = None
    if obj.handle_centrelines or cand.part is not None:
        handle = on_handle(obj, cand.points, part=cand.part, tolerance=handle_tolerance)
    logger.info(
        "scene %s: %d cloud points, %d candidates, %s handle",
        obj.family,
        len(cloud),
        len(cand),
        "?" if handle is None else int(handle.sum()),
    )
    return GraspScene(
        points=cand.points,
        normals=normals,
        eigenvalues=eig,
        collision=bits,
        success=success,
        on_handle=handle,
        part=cand.part,
        rolls=roll_angles(n_orient),
        cloud=cloud.points,
        camera_position=cloud.camera_position,
        obj=obj,
    )
