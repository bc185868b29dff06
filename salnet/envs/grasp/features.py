"""Local point-cloud features: PCA normals and scatter-matrix eigenvalues (R1 features).

Section 4.2: "The reward R1 ... is a function of the first three eigenvalues of the
scatter matrix defined by the 3D coordinates of the points inside a small ball centered
on the selected point." For each query point p the neighbourhood is
``B(p) = {q in support : |q - p| <= radius}`` and the scatter matrix here is the
(biased) covariance ``C(p) = 1/|B| sum_q (q - m)(q - m)^T``, m the neighbourhood mean,
so the features do not depend on sampling density. Eigenvalues are sorted descending
(lambda1 >= lambda2 >= lambda3); on a plane lambda3 ~ 0, on a thin handle
lambda1 >> lambda2.

Shape contract: query ``points`` (N, 3), ``support`` (S, 3) (default: the points);
eigenvalues (N, 3), eigenvectors (N, 3, 3) with column k belonging to eigenvalue k,
counts (N,), normals (N, 3).
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)

NORMALISATIONS = ("none", "radius", "trace")


def local_pca(
    points: np.ndarray,
    radius: float,
    *,
    support: np.ndarray | None = None,
    tree: cKDTree | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched covariance eigen-decomposition of the ball neighbourhood of each point.

    All neighbourhoods are processed at once: neighbour lists are padded to the largest
    ball (N, K), the first and second moments of the offsets ``q - p`` are summed with
    a mask by ``np.einsum``, and ``np.linalg.eigh`` runs on the stacked (N, 3, 3)
    covariances.

    Args:
        points: (N, 3) query points.
        radius: Ball radius (> 0).
        support: (S, 3) points the neighbourhoods are drawn from; default ``points``.
        tree: Optional prebuilt ``cKDTree`` over ``support``.

    Returns:
        ``(eigenvalues (N, 3) descending, eigenvectors (N, 3, 3), counts (N,))``.
        Points with fewer than 3 neighbours get zero eigenvalues and identity vectors.

    Raises:
        ValueError: On bad shapes, non-finite values or a non-positive radius.
    """
    points = check_points(points, "points")
    support = points if support is None else check_points(support, "support")
    if not radius > 0.0:
        raise ValueError(f"radius must be > 0, got {radius}")
    if tree is None:
        tree = cKDTree(support)
    counts = np.asarray(tree.query_ball_point(points, r=radius, return_length=True), np.int64)
    k = max(int(counts.max()), 1)
    # padded neighbour lists (N, K): missing entries have infinite distance
    dist, index = tree.query(points, k=k, distance_upper_bound=radius * (1.0 + 1e-9))
    dist, index = dist.reshape(len(points), k), index.reshape(len(points), k)
    weight = (dist <= radius).astype(np.float64)
    counts = weight.sum(axis=1).astype(np.int64)
    diff = support[np.minimum(index, len(support) - 1)] - points[:, None, :]
    diff *= weight[..., None]
    n = np.maximum(counts, 1).astype(np.float64)
    mean = diff.sum(axis=1) / n[:, None]
    second = np.einsum("nki,nkj->nij", diff, diff) / n[:, None, None]
    cov = second - mean[:, :, None] * mean[:, None, :]
    few = counts < 3
    cov[few] = 0.0
    evals, evecs = np.linalg.eigh(cov)
    evals = np.clip(evals[:, ::-1], 0.0, None)
    evecs = evecs[:, :, ::-1]
    evecs[few] = np.eye(3)
    if np.any(few):
        logger.debug("%d of %d points have < 3 neighbours within %.4f", few.sum(), len(few), radius)
    return evals, evecs, counts


def estimate_normals(
    points: np.ndarray,
    camera_position: np.ndarray,
    *,
    radius: float = 0.01,
    support: np.ndarray | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Unit normals (N, 3): smallest-eigenvalue eigenvector of the local covariance.

    Each normal is flipped to face the camera (``n . (camera - p) >= 0``), i.e. outward
    for a single-view scan. Points with fewer than 3 neighbours get the unit vector
    towards the camera.

    Args:
        points: (N, 3) query points.
        camera_position: (3,) sensor position.
        radius: Ball radius for the PCA (m).
        support: (S, 3) neighbourhood points; default ``points``.
        tree: Optional prebuilt ``cKDTree`` over ``support``.

    Returns:
        (N, 3) unit normals.

    Raises:
        ValueError: On bad shapes or non-finite inputs.
    """
    cam = np.asarray(camera_position, dtype=np.float64)
    if cam.shape != (3,) or not np.all(np.isfinite(cam)):
        raise ValueError(f"camera_position must be a finite (3,) array, got shape {cam.shape}")
    _, evecs, counts = local_pca(points, radius, support=support, tree=tree)
    normals = evecs[:, :, 2].copy()
    to_cam = cam[None] - np.asarray(points, dtype=np.float64)
    to_cam /= np.maximum(np.linalg.norm(to_cam, axis=1, keepdims=True), 1e-12)
    few = counts < 3
    normals[few] = to_cam[few]
    flip = np.einsum("ij,ij->i", normals, to_cam) < 0.0
    normals[flip] *= -1.0
    return normals


def eigen_features(
    points: np.ndarray,
    *,
    radius: float = 0.015,
    normalise: str = "radius",
    support: np.ndarray | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """The three covariance eigenvalues (N, 3), descending (paper's R1 features).

    Args:
        points: (N, 3) query points.
        radius: Ball radius (m).
        normalise: ``"none"`` (m^2), ``"radius"`` (divided by radius^2, dimensionless,
            each in [0, 1]) or ``"trace"`` (divided by their sum; shape only).
        support: (S, 3) neighbourhood points; default ``points``.
        tree: Optional prebuilt ``cKDTree`` over ``support``.

    Returns:
        (N, 3) float64 features.

    Raises:
        ValueError: On bad shapes, values or an unknown ``normalise``.
    """
    if normalise not in NORMALISATIONS:
        raise ValueError(f"normalise must be one of {NORMALISATIONS}, got {normalise!r}")
    evals, _, _ = local_pca(points, radius, support=support, tree=tree)
    if normalise == "radius":
        return evals / radius**2
    if normalise == "trace":
        return evals / np.maximum(evals.sum(axis=1, keepdims=True), 1e-300)
    return evals


def local_pca_reference(
    points: np.ndarray, radius: float, support: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Slow per-point reference for :func:`local_pca` (brute-force neighbours, loops).

    Returns:
        ``(eigenvalues (N, 3) descending, smallest-eigenvalue eigenvectors (N, 3))``.
    """
    points = np.asarray(points, dtype=np.float64)
    support = points if support is None else np.asarray(support, dtype=np.float64)
    evals = np.zeros((len(points), 3))
    normals = np.zeros((len(points), 3))
    for i, p in enumerate(points):
        nbrs = [q for q in support if np.sqrt(np.sum((q - p) ** 2)) <= radius]
        if len(nbrs) < 3:
            normals[i] = (0.0, 0.0, 1.0)
            continue
        arr = np.array(nbrs)
        centred = arr - arr.mean(axis=0)
        cov = np.zeros((3, 3))
        for q in centred:
            cov += np.outer(q, q)
        cov /= len(arr)
        w, v = np.linalg.eigh(cov)
        evals[i] = np.clip(w[::-1], 0.0, None)
        normals[i] = v[:, 0]
    return evals, normals


def check_points(points: np.ndarray, name: str) -> np.ndarray:
    """``points`` as a finite, non-empty float64 (N, 3) array, or a ValueError naming ``name``."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must be non-empty, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(
            f"{name} must be finite, got {int((~np.isfinite(arr)).any(axis=1).sum())} "
            "rows with NaN/inf"
        )
    return arr
