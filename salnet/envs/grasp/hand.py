"""Simplified Barrett hand and its collision bits (section 4.2, the R2 features).

"We simulate the trajectories of 10 equidistant points on each finger of a Barrett robot
hand ... The collision features are binary variables indicating whether or not there
will be a collision with the object, during the grasping, for each one of the specified
finger points."

Hand frame at a candidate point p with outward unit normal n:
    * approach ``a = -n`` (local +z points into the object);
    * closing direction ``x = cos(psi) e0 + sin(psi) e1`` for roll psi, where ``e0`` is
      world z projected onto the plane orthogonal to ``a`` (world x when ``|a_z| > 0.9``)
      and ``e1 = a x e0``; ``y = a x x``, so (x, y, a) is right-handed;
    * the palm centre sits at ``p + standoff * n``.
Fingers (Barrett layout): F1 at (+d, +w, 0), F2 at (+d, -w, 0) and the opposing thumb
F3 at (-d, 0, 0). Each is a planar two-link chain moving in a plane parallel to (x, a);
F1/F2 close towards -x, F3 towards +x, so ``x`` is the closing axis. The proximal angle
(from the approach axis, inward positive) and the distal angle (relative to the proximal
link) are interpolated linearly from open to closed over ``n_steps`` time samples. Ten
points per finger sit at arclengths ``L * k / 10``, k = 1..10 (the last is the tip).

Collision bit ``(finger, k)`` is True iff that point passes within ``threshold`` of a
cloud point at any of the sampled times (kinematic sweep: no contact stops the finger).

Roll discretisation: ``n_orient`` rolls evenly over [0, 2 pi). With two fingers against
one the hand is *not* symmetric under a roll of pi (the thumb swaps sides, so collision
bits differ), although the closing axis - hence grasp success - is; the full circle
keeps both hand placements and makes the angular neighbour graph (k = 2) a cycle.

Shape contract: points (N, 3), normals (N, 3), cloud (S, 3), rolls (O,);
``finger_trajectories`` (3, P, T, 3); ``collision_bits`` (N, O, 3 * P) bool with bit
index ``finger * P + k``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from salnet.envs.grasp.features import check_points

logger = logging.getLogger(__name__)

N_FINGERS = 3


@dataclass(frozen=True)
class HandGeometry:
    """Dimensions and motion of the simplified Barrett hand (metres, degrees).

    Attributes:
        palm_offset: Distance d of each finger base from the approach axis along x.
        finger_spread: Half distance w between the two same-side fingers along y.
        link_lengths: (proximal, distal) link lengths.
        proximal_deg: (open, closed) proximal angle from the approach axis, inward > 0.
        distal_deg: (open, closed) distal angle relative to the proximal link.
        standoff: Palm distance above the surface point, along the normal.
        n_finger_points: Points per finger (10 in the paper).
        n_steps: Time samples of the closing sweep, open and closed included.
        threshold: Collision distance to the point cloud.
    """

    palm_offset: float = 0.025
    finger_spread: float = 0.025
    link_lengths: tuple[float, float] = (0.05, 0.04)
    proximal_deg: tuple[float, float] = (-5.0, 60.0)
    distal_deg: tuple[float, float] = (10.0, 55.0)
    standoff: float = 0.005
    n_finger_points: int = 10
    n_steps: int = 12
    threshold: float = 0.004

    def __post_init__(self) -> None:
        if len(self.link_lengths) != 2 or min(self.link_lengths) <= 0.0:
            raise ValueError(f"link_lengths must be two positive floats, got {self.link_lengths}")
        if self.n_finger_points < 1 or self.n_steps < 2:
            raise ValueError(
                f"n_finger_points must be >= 1 and n_steps >= 2, got "
                f"{self.n_finger_points}, {self.n_steps}"
            )
        if not self.threshold > 0.0:
            raise ValueError(f"threshold must be > 0, got {self.threshold}")

    @property
    def n_bits(self) -> int:
        """Collision bits per hand pose, ``3 * n_finger_points``."""
        return N_FINGERS * self.n_finger_points


def roll_angles(n_orient: int) -> np.ndarray:
    """(O,) rolls ``2 pi k / O``, k = 0..O-1."""
    if n_orient < 1:
        raise ValueError(f"n_orient must be >= 1, got {n_orient}")
    return 2.0 * np.pi * np.arange(n_orient) / n_orient


def reference_axis(approach: np.ndarray) -> np.ndarray:
    """Roll-zero closing axis e0 (..., 3): world z (or x) projected orthogonal to approach."""
    a = np.asarray(approach, dtype=np.float64)
    helper = np.where(np.abs(a[..., 2:3]) > 0.9, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    e0 = helper - np.sum(helper * a, axis=-1, keepdims=True) * a
    return e0 / np.linalg.norm(e0, axis=-1, keepdims=True)


def closing_direction(normal: np.ndarray, roll: np.ndarray | float) -> np.ndarray:
    """Unit closing axis for outward normals and rolls (broadcast).

    Args:
        normal: (..., 3) outward unit normals (approach is ``-normal``).
        roll: Roll angles broadcastable against ``normal[..., 0]``, e.g. normals (N, 1, 3)
            with rolls (O,) give (N, O, 3).

    Returns:
        (..., 3) unit vectors orthogonal to the normals by construction: the direction
        in which the thumb closes (the pair closes along minus it).

    Raises:
        ValueError: If ``normal`` does not end in 3 or is not finite / non-zero.
    """
    n = np.asarray(normal, dtype=np.float64)
    if n.shape[-1:] != (3,):
        raise ValueError(f"normal must have shape (..., 3), got {n.shape}")
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(norm < 1e-12):
        raise ValueError("normal must be finite and non-zero")
    a = -n / norm
    e0 = reference_axis(a)
    e1 = np.cross(a, e0)
    psi = np.asarray(roll, dtype=np.float64)[..., None]
    return np.cos(psi) * e0 + np.sin(psi) * e1


def finger_trajectories(geometry: HandGeometry | None = None) -> np.ndarray:
    """Swept finger points in the hand frame: (3, P, T, 3) as (x, y, z=approach).

    Fingers ordered F1 (+d, +w), F2 (+d, -w), F3 thumb (-d, 0); ``None`` means the
    default :class:`HandGeometry`.
    """
    g = HandGeometry() if geometry is None else geometry
    l1, l2 = g.link_lengths
    tau = np.linspace(0.0, 1.0, g.n_steps)
    th1 = np.deg2rad(g.proximal_deg[0] + tau * (g.proximal_deg[1] - g.proximal_deg[0]))
    th2 = th1 + np.deg2rad(g.distal_deg[0] + tau * (g.distal_deg[1] - g.distal_deg[0]))
    s = (l1 + l2) * np.arange(1, g.n_finger_points + 1) / g.n_finger_points
    on1 = np.minimum(s, l1)[:, None]
    on2 = np.maximum(s - l1, 0.0)[:, None]
    # planar (u outward, z approach) coordinates, shape (P, T)
    u = g.palm_offset - on1 * np.sin(th1)[None] - on2 * np.sin(th2)[None]
    z = on1 * np.cos(th1)[None] + on2 * np.cos(th2)[None]
    out = np.empty((N_FINGERS, g.n_finger_points, g.n_steps, 3))
    for f, (sigma, y) in enumerate(((1.0, g.finger_spread), (1.0, -g.finger_spread), (-1.0, 0.0))):
        out[f, ..., 0] = sigma * u
        out[f, ..., 1] = y
        out[f, ..., 2] = z
    return out


class _DistanceField:
    """Exact "distance to cloud < threshold" tests for many query points.

    Exact distances d(g) to the cloud are stored on the nodes g of a grid (spacing h)
    that lie near the cloud. The distance function is 1-Lipschitz, so a query x with
    nearest node g has ``|d(x) - d(g)| <= |x - g| <= h sqrt(3) / 2``. Each node carries
    a code: 1 = every x in its cell is within threshold, 0 = none is, 2 = undecided.
    Undecided queries are retried with the exact offset ``|x - g|`` and only those still
    undecided go to the KD-tree, so the answer equals a brute-force test.
    """

    FREE, HIT, UNSURE = 0, 1, 2

    def __init__(self, cloud: np.ndarray, threshold: float, max_nodes: int = 8_000_000):
        self.tree = cKDTree(cloud)
        self.threshold = threshold
        h = threshold / 2.0
        margin = threshold + 2.0 * h
        lo = cloud.min(axis=0) - margin
        extent = cloud.max(axis=0) + margin - lo
        if np.prod(extent / h + 1.0) > max_nodes:
            h = float((np.prod(extent) / max_nodes) ** (1.0 / 3.0)) * 1.01
        self.h, self.lo = h, lo
        self.shape = np.ceil(extent / h).astype(np.int64) + 1
        self.strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)
        if np.prod(self.shape) >= 2**31:
            raise ValueError(f"cloud extent too large for the collision grid: {self.shape}")
        r_cell = h * np.sqrt(3.0) / 2.0
        # every node with d(node) < threshold + r_cell is within this many cells of the
        # nearest node of some cloud point
        reach = threshold + 2.0 * r_cell
        k = int(np.ceil(reach / h))
        grid = np.arange(-k, k + 1)
        off = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
        off = off[np.linalg.norm(off, axis=1) * h < reach]
        base = np.unique(np.rint((cloud - lo) / h).astype(np.int64), axis=0)
        mask = np.zeros(int(np.prod(self.shape)), dtype=bool)
        for o in off:
            cell = base + o
            mask[cell[:, 0] * self.strides[0] + cell[:, 1] * self.strides[1] + cell[:, 2]] = True
        nodes = np.flatnonzero(mask)
        ijk = np.stack(np.unravel_index(nodes, tuple(self.shape)), axis=1)
        d, _ = self.tree.query(lo + ijk * h, distance_upper_bound=threshold + r_cell)
        self.dist = np.full(mask.size, np.inf, dtype=np.float32)
        self.dist[nodes] = d
        self.code = np.full(mask.size, self.FREE, dtype=np.uint8)
        self.code[nodes[d < threshold + r_cell]] = self.UNSURE
        self.code[nodes[d < threshold - r_cell]] = self.HIT

    def to_grid(self, x: np.ndarray) -> np.ndarray:
        """Grid coordinates (M, 3) of world points (M, 3)."""
        return (x - self.lo) / self.h

    def within(self, x: np.ndarray) -> np.ndarray:
        """(M,) bool: distance from each of (M, 3) world ``x`` to the cloud < threshold."""
        x = np.asarray(x, dtype=np.float64)
        g = self.to_grid(x).astype(np.float32)
        hit, open_ = self.classify(g[:, 0].copy(), g[:, 1].copy(), g[:, 2].copy())
        hit[open_] = self.exact(x[open_])
        return hit

    def exact(self, x: np.ndarray) -> np.ndarray:
        """(M,) bool by KD-tree for float64 world points (M, 3)."""
        if len(x) == 0:
            return np.zeros(0, dtype=bool)
        d, _ = self.tree.query(x, distance_upper_bound=self.threshold)
        return d < self.threshold

    def classify(
        self, gx: np.ndarray, gy: np.ndarray, gz: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Decide queries from the grid alone where possible.

        Args:
            gx, gy, gz: Planar (M,) float32 grid coordinates (contiguous passes, no BLAS).

        Returns:
            ``(hit (M,) bool, open (K,) int)``: ``hit`` is final except at ``open``,
            which must be decided by :meth:`exact` on float64 positions.
        """
        # conservative slack for float32 rounding of the grid coordinates (in metres)
        eps = 1e-4 * self.h
        flat = np.zeros(gx.shape, dtype=np.int32)
        nodes = []
        for g, n, stride in zip((gx, gy, gz), self.shape, self.strides, strict=False):
            node = (g + np.float32(0.5)).astype(np.int32)  # = rint inside the grid
            np.clip(node, 0, int(n) - 1, out=node)
            flat += node * np.int32(stride)
            nodes.append(node)
        code = self.code[flat]
        hit = code == self.HIT
        unsure = np.flatnonzero(code == self.UNSURE)
        if len(unsure) == 0:
            return hit, unsure
        dn = self.dist[flat[unsure]].astype(np.float64)
        off = np.stack(
            [g[unsure] - node[unsure] for g, node in zip((gx, gy, gz), nodes, strict=False)], axis=1
        )
        r = np.sqrt(np.einsum("ij,ij->i", off, off, dtype=np.float64)) * self.h
        sure_hit = dn + r + eps < self.threshold
        hit[unsure[sure_hit]] = True
        return hit, unsure[~sure_hit & (dn - r - eps < self.threshold)]


def collision_bits(
    points: np.ndarray,
    normals: np.ndarray,
    cloud: np.ndarray,
    *,
    n_orient: int = 8,
    geometry: HandGeometry | None = None,
    chunk: int = 64,
) -> np.ndarray:
    """Collision bits for every candidate point x roll, all at once.

    Args:
        points: (N, 3) candidate surface points (palm targets).
        normals: (N, 3) outward unit normals at the candidates.
        cloud: (S, 3) observed point cloud the fingers may collide with.
        n_orient: Number of rolls, see :func:`roll_angles`.
        geometry: Hand model (default :class:`HandGeometry`).
        chunk: Candidates processed per batch (memory ~ chunk * O * 3 * P * T * 16 B).

    Returns:
        (N, O, 3 * P) bool; bit ``f * P + k`` is point k of finger f (F1, F2, thumb).

    Raises:
        ValueError: On bad shapes, non-finite values, empty inputs or zero normals.
    """
    points, normals, cloud = _check_inputs(points, normals, cloud)
    geometry = HandGeometry() if geometry is None else geometry
    traj = finger_trajectories(geometry)
    local = traj.reshape(-1, 3)
    psi = roll_angles(n_orient)
    c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
    # hand-frame point -> coefficients on the per-candidate axes (e0, e1, a):
    # x = cos(psi) e0 + sin(psi) e1 and y = a x x = -sin(psi) e0 + cos(psi) e1
    coeff = np.stack(
        [
            c * local[None, :, 0] - s * local[None, :, 1],
            s * local[None, :, 0] + c * local[None, :, 1],
            np.broadcast_to(local[None, :, 2], (n_orient, len(local))),
        ],
        axis=0,
    ).reshape(3, -1)  # (3, O * 3 * P * T)
    a = -normals
    e0 = reference_axis(a)
    frames = np.stack([e0, np.cross(a, e0), a], axis=1)  # (N, 3 axes, 3 coords)
    field = _DistanceField(cloud, geometry.threshold)
    coeff_g = (coeff / field.h).astype(np.float32)
    palms = points + geometry.standoff * normals
    palms_g = field.to_grid(palms).astype(np.float32)
    frames_g = frames.astype(np.float32)
    out = np.empty((len(points), n_orient, geometry.n_bits), dtype=bool)
    n_samples = coeff.shape[1]
    for start in range(0, len(points), chunk):
        stop = min(start + chunk, len(points))
        fr, pg = frames_g[start:stop], palms_g[start:stop]
        g = [
            pg[:, None, d]
            + fr[:, None, 0, d] * coeff_g[0]
            + fr[:, None, 1, d] * coeff_g[1]
            + fr[:, None, 2, d] * coeff_g[2]
            for d in range(3)
        ]  # 3 x (n, O * 3 * P * T)
        hit, open_ = field.classify(*(gd.ravel() for gd in g))
        if len(open_):
            cand, sample = np.divmod(open_, n_samples)
            cand += start
            world = palms[cand] + np.einsum("mk,mkd->md", coeff[:, sample].T, frames[cand])
            hit[open_] = field.exact(world)
        out[start:stop] = hit.reshape(stop - start, n_orient, -1, geometry.n_steps).any(axis=-1)
    logger.debug(
        "collision bits: %d candidates x %d rolls, %.1f%% set",
        len(points),
        n_orient,
        100.0 * out.mean(),
    )
    return out


def collision_bits_reference(
    points: np.ndarray,
    normals: np.ndarray,
    cloud: np.ndarray,
    *,
    n_orient: int = 8,
    geometry: HandGeometry | None = None,
) -> np.ndarray:
    """Slow reference for :func:`collision_bits`: explicit loops and brute-force distances.

    Finger kinematics are recomputed by chaining 2D link rotations and the hand frame by
    a Rodrigues rotation of e0 about the approach axis.
    """
    g = HandGeometry() if geometry is None else geometry
    cloud = np.asarray(cloud, dtype=np.float64)
    out = np.zeros((len(points), n_orient, g.n_bits), dtype=bool)
    total = sum(g.link_lengths)
    for i, (p, n) in enumerate(
        zip(np.asarray(points, float), np.asarray(normals, float), strict=False)
    ):
        a = -n / np.linalg.norm(n)
        e0 = reference_axis(a)
        palm = p + g.standoff * n
        for o in range(n_orient):
            psi = 2.0 * np.pi * o / n_orient
            k = a
            x = (
                e0 * np.cos(psi)
                + np.cross(k, e0) * np.sin(psi)
                + k * np.dot(k, e0) * (1.0 - np.cos(psi))
            )
            y = np.cross(a, x)
            bases = [
                (g.palm_offset, g.finger_spread, 1.0),
                (g.palm_offset, -g.finger_spread, 1.0),
                (-g.palm_offset, 0.0, -1.0),
            ]
            for f, (bx, by, sigma) in enumerate(bases):
                for kk in range(g.n_finger_points):
                    s = total * (kk + 1) / g.n_finger_points
                    for t in range(g.n_steps):
                        tau = t / (g.n_steps - 1)
                        th1 = np.deg2rad(
                            g.proximal_deg[0] + tau * (g.proximal_deg[1] - g.proximal_deg[0])
                        )
                        th2 = np.deg2rad(
                            g.distal_deg[0] + tau * (g.distal_deg[1] - g.distal_deg[0])
                        )
                        r1 = np.array([[np.cos(th1), -np.sin(th1)], [np.sin(th1), np.cos(th1)]])
                        r2 = np.array([[np.cos(th2), -np.sin(th2)], [np.sin(th2), np.cos(th2)]])
                        # planar vector (z, -u) rotated: start along +z (approach), turn inward
                        link1 = r1 @ np.array([1.0, 0.0])
                        link2 = r1 @ r2 @ np.array([1.0, 0.0])
                        v = (
                            min(s, g.link_lengths[0]) * link1
                            + max(s - g.link_lengths[0], 0.0) * link2
                        )
                        z_loc, inward = v[0], v[1]
                        x_loc = bx - sigma * inward
                        w = palm + x_loc * x + by * y + z_loc * a
                        dmin = np.sqrt(np.min(np.sum((cloud - w) ** 2, axis=1)))
                        if dmin < g.threshold:
                            out[i, o, f * g.n_finger_points + kk] = True
    return out


def _check_inputs(
    points: np.ndarray, normals: np.ndarray, cloud: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pts, nrm, cl = (
        check_points(a, n) for a, n in ((points, "points"), (normals, "normals"), (cloud, "cloud"))
    )
    if nrm.shape != pts.shape:
        raise ValueError(f"normals must match points: expected {pts.shape}, got {nrm.shape}")
    norm = np.linalg.norm(nrm, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("normals must be non-zero")
    return pts, nrm / norm, cl
