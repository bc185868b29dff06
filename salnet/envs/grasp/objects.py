"""Procedural household objects with handles (section 4.2, "Grasping unknown objects").

Each object is a thin-walled body of revolution (a profile in the (r, z) half plane
revolved about the z axis: open top, closed bottom, walls with thickness) plus handle
tubes (a circle of the tube radius swept along a polyline centreline).

Shape contract:
    ``GraspObject.mesh``: trimesh with V vertices and F faces, built with
    ``process=False`` so face order is stable.
    ``GraspObject.face_part``: (F,) int64, 0 = body, 1 = handle (or None if unknown).
    ``GraspObject.handle_centrelines``: list of (M_h, 3) float64 polylines, one per handle.
    ``GraspObject.handle_radii``: list of floats, tube radius of each handle.

The object stands on z = 0 with its axis of revolution along z; units are metres.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

logger = logging.getLogger(__name__)

BODY = 0
HANDLE = 1


@dataclass(frozen=True)
class GraspObject:
    """A mesh with optional per-face part labels and handle centrelines.

    Attributes:
        mesh: Triangle mesh, F faces.
        face_part: (F,) int64 part id per face (0 body, 1 handle), or None if unknown.
        handle_centrelines: One (M, 3) polyline per handle; empty if unknown.
        handle_radii: Tube radius of each handle, same length as ``handle_centrelines``.
        family: Family name (``"mug"``, ...) or ``"loaded"``.
    """

    mesh: trimesh.Trimesh
    face_part: np.ndarray | None
    handle_centrelines: list[np.ndarray]
    handle_radii: list[float]
    family: str

    @property
    def has_labels(self) -> bool:
        """Whether grasp ground truth is available: handle centrelines, or faces labelled handle."""
        return len(self.handle_centrelines) > 0 or self.has_face_labels

    @property
    def has_face_labels(self) -> bool:
        """Whether some face is labelled handle (the centreline-free ground-truth route)."""
        return self.face_part is not None and bool(np.any(self.face_part == HANDLE))

    @property
    def centre(self) -> np.ndarray:
        """(3,) centre of the axis-aligned bounding box."""
        return np.asarray(self.mesh.bounds, dtype=np.float64).mean(axis=0)


def revolve_profile(profile: np.ndarray, n_segments: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Revolve a closed (r, z) profile about the z axis into a closed triangle surface.

    Args:
        profile: (K, 2) points (r, z), K >= 3, with ``r[0] == r[-1] == 0`` (both ends on
            the axis) and ``r > 0`` in between.
        n_segments: Number of angular segments.

    Returns:
        vertices (2 + (K - 2) * n_segments, 3) and faces (F, 3) int64, outward oriented.

    Raises:
        ValueError: If the profile has the wrong shape or does not start/end on the axis.
    """
    profile = np.asarray(profile, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or profile.shape[0] < 3:
        raise ValueError(f"profile must have shape (K>=3, 2), got {profile.shape}")
    if profile[0, 0] != 0.0 or profile[-1, 0] != 0.0 or np.any(profile[1:-1, 0] <= 0.0):
        raise ValueError("profile must start and end on the axis (r = 0) with r > 0 between")
    phi = np.linspace(0.0, 2.0 * np.pi, n_segments, endpoint=False)
    ring = profile[1:-1]
    rings = np.stack(
        [
            ring[:, :1] * np.cos(phi)[None, :],
            ring[:, :1] * np.sin(phi)[None, :],
            np.broadcast_to(ring[:, 1:2], (len(ring), n_segments)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    n_rings = len(ring)
    pole0 = 0
    pole1 = 1 + n_rings * n_segments
    vertices = np.vstack([[0.0, 0.0, profile[0, 1]], rings, [0.0, 0.0, profile[-1, 1]]])
    j = np.arange(n_segments)
    jn = (j + 1) % n_segments
    faces = [np.stack([np.full(n_segments, pole0), 1 + jn, 1 + j], axis=1)]
    for k in range(n_rings - 1):
        a, b = 1 + k * n_segments, 1 + (k + 1) * n_segments
        faces.append(np.stack([a + j, a + jn, b + jn], axis=1))
        faces.append(np.stack([a + j, b + jn, b + j], axis=1))
    last = 1 + (n_rings - 1) * n_segments
    faces.append(np.stack([last + j, last + jn, np.full(n_segments, pole1)], axis=1))
    faces_arr = np.vstack(faces).astype(np.int64)
    if _signed_volume(vertices, faces_arr) < 0.0:
        faces_arr = faces_arr[:, ::-1].copy()
    return vertices, faces_arr


def sweep_tube(
    centreline: np.ndarray, radius: float, n_sides: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Sweep a circle of ``radius`` along a polyline, with capped ends.

    Frames are propagated by parallel transport, so the tube does not twist.

    Args:
        centreline: (M, 3) polyline, M >= 2, no repeated consecutive points.
        radius: Tube radius (> 0).
        n_sides: Vertices per cross-section ring.

    Returns:
        vertices (M * n_sides + 2, 3) and faces (F, 3) int64, outward oriented.

    Raises:
        ValueError: On a bad centreline shape or non-positive radius.
    """
    c = np.asarray(centreline, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2:
        raise ValueError(f"centreline must have shape (M>=2, 3), got {c.shape}")
    if not radius > 0.0:
        raise ValueError(f"radius must be > 0, got {radius}")
    t = polyline_tangents(c)
    seed = np.array([0.0, 0.0, 1.0]) if abs(t[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n = np.empty_like(c)
    n[0] = _unit(seed - (seed @ t[0]) * t[0])
    for i in range(1, len(c)):
        v = n[i - 1] - (n[i - 1] @ t[i]) * t[i]
        n[i] = _unit(v)
    b = np.cross(t, n)
    theta = np.linspace(0.0, 2.0 * np.pi, n_sides, endpoint=False)
    rings = c[:, None, :] + radius * (
        np.cos(theta)[None, :, None] * n[:, None, :] + np.sin(theta)[None, :, None] * b[:, None, :]
    )
    vertices = np.vstack([rings.reshape(-1, 3), c[0], c[-1]])
    j = np.arange(n_sides)
    jn = (j + 1) % n_sides
    faces = []
    for i in range(len(c) - 1):
        a, bb = i * n_sides, (i + 1) * n_sides
        faces.append(np.stack([a + j, a + jn, bb + jn], axis=1))
        faces.append(np.stack([a + j, bb + jn, bb + j], axis=1))
    c0, c1 = len(c) * n_sides, len(c) * n_sides + 1
    last = (len(c) - 1) * n_sides
    faces.append(np.stack([np.full(n_sides, c0), jn, j], axis=1))
    faces.append(np.stack([np.full(n_sides, c1), last + j, last + jn], axis=1))
    return vertices, np.vstack(faces).astype(np.int64)


def polyline_tangents(centreline: np.ndarray) -> np.ndarray:
    """Unit tangents (M, 3) of an (M, 3) polyline by central differences."""
    t = np.gradient(np.asarray(centreline, dtype=np.float64), axis=0)
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def make_object(family: str, rng: np.random.Generator) -> GraspObject:
    """Build a random object of a family.

    Args:
        family: One of :data:`FAMILIES` (``mug``, ``pitcher``, ``pot``, ``bucket``).
        rng: Source of all shape variation.

    Returns:
        A labelled :class:`GraspObject` standing on z = 0.

    Raises:
        ValueError: If ``family`` is unknown.
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {sorted(FAMILIES)}, got {family!r}")
    return FAMILIES[family](rng)


# Plausible size of a graspable household object: largest bounding-box side in metres.
MIN_EXTENT_M, MAX_EXTENT_M = 0.01, 1.0
_UNITS = {"millimetres": 0.001, "centimetres": 0.01, "inches": 0.0254}
_UP_AXES = {
    "z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
}
"""Rotation taking each named up axis of a mesh file to +z (the simulator's up)."""


def mesh_placement(
    scale: float = 1.0, up_axis: str = "z", transform: np.ndarray | None = None
) -> np.ndarray:
    """The 4 x 4 map from file coordinates to the simulator's metres, z up.

    ``v -> transform @ R_up @ (scale * v)``: first ``scale`` (file units to metres, e.g.
    0.001 for millimetres), then the rotation taking ``up_axis`` to +z, then ``transform``.

    Raises:
        ValueError: for a non-positive or non-finite scale, an unknown up axis, or a transform
            that is not a finite (4, 4) affine map with positive determinant (a mirror would
            turn the mesh inside out).
    """
    if (
        isinstance(scale, bool)
        or not isinstance(scale, (int, float, np.number))
        or not np.isfinite(scale)
        or scale <= 0
    ):
        raise ValueError(f"scale: expected a positive number (file units to metres), got {scale!r}")
    if up_axis not in _UP_AXES:
        raise ValueError(f"up_axis: expected one of {sorted(_UP_AXES)}, got {up_axis!r}")
    m = np.eye(4)
    m[:3, :3] = _UP_AXES[up_axis] * float(scale)
    if transform is not None:
        t = np.asarray(transform, dtype=np.float64)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)) or not np.allclose(t[3], [0, 0, 0, 1]):
            raise ValueError(
                f"transform: expected a finite (4, 4) affine matrix with last row [0, 0, 0, 1], "
                f"got shape {t.shape}"
            )
        if np.linalg.det(t[:3, :3]) <= 0:
            raise ValueError(
                "transform: its 3 x 3 part must have a positive determinant "
                "(no mirroring, no collapse)"
            )
        m = t @ m
    return m


def check_mesh_units(mesh: trimesh.Trimesh, scale: float = 1.0) -> None:
    """Refuses a mesh whose size is implausible for a graspable object.

    Raises:
        ValueError: if the largest bounding-box side lies outside [1 cm, 1 m], saying which
            unit the mesh seems to be in and which ``scale`` fixes it.
    """
    extent = float(np.max(mesh.extents))
    if MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        return
    if extent > MAX_EXTENT_M:
        fits = {u: f for u, f in _UNITS.items() if MIN_EXTENT_M <= extent * f <= MAX_EXTENT_M}
        if fits:  # the unit that brings the object closest to a typical 15 cm
            unit = min(fits, key=lambda u: abs(np.log(extent * fits[u] / 0.15)))
            hint = (
                f"it seems to be in {unit}: pass scale={scale * fits[unit]:g} "
                f"(= {scale:g} x {fits[unit]:g})"
            )
        else:
            hint = f"pass scale={scale * 0.15 / extent:.3g} to make it 15 cm"
        raise ValueError(
            f"mesh: largest bounding-box side is {extent:.4g} m after scale={scale:g}, over "
            f"{MAX_EXTENT_M:g} m; {hint} (or check_units=False for a truly large object)"
        )
    # the power of ten that brings it closest to a typical 15 cm
    factor = (
        10 ** max(np.round(np.log10(0.15 / extent)), np.ceil(np.log10(MIN_EXTENT_M / extent)))
        if extent > 0
        else float("inf")
    )
    raise ValueError(
        f"mesh: largest bounding-box side is {extent:.4g} m after scale={scale:g}, under "
        f"{MIN_EXTENT_M:g} m; it seems to be scaled down already (metres given a unit scale, "
        f"or a scale applied twice): pass scale={scale * factor:g} "
        f"(or check_units=False for a truly tiny object)"
    )


def load_object(
    path: str | Path | trimesh.Trimesh,
    face_part: np.ndarray | None = None,
    handle_centrelines: Sequence[np.ndarray] | None = None,
    handle_radii: Sequence[float] | None = None,
    *,
    scale: float = 1.0,
    up_axis: str = "z",
    transform: np.ndarray | None = None,
    check_units: bool = True,
) -> GraspObject:
    """Load a user mesh (a file trimesh reads, or a ``trimesh.Trimesh``) as a :class:`GraspObject`.

    Ground truth, optional, comes two ways: ``face_part`` alone (handle faces labelled 1; the
    handle axis is then derived locally from the labelled faces, see
    :func:`salnet.envs.grasp.truth.handle_axes`), or ``face_part`` / radii with handle
    centrelines. Without either, the scene's success table is None but sensing, features and
    collision bits all work.

    Args:
        path: mesh file (OBJ/PLY/STL/GLB, ...) or a ``trimesh.Trimesh`` (copied, never changed).
        face_part: Optional (F,) int part ids (0 body, 1 handle), one per face.
        handle_centrelines: Optional list of (M, 3) handle centrelines, in the file's
            coordinates (they are placed with the mesh).
        handle_radii: Tube radius per centreline, in the file's units; if omitted it is
            estimated as the median distance of handle-labelled vertices to their nearest
            centreline.
        scale: file units to metres (0.001 for a millimetre mesh, 0.01 for centimetres).
        up_axis: the file's up axis (``"z"``, ``"y"`` for most OBJ/glTF exports, ``"-y"``, ...).
        transform: an extra (4, 4) affine map applied last (e.g. to seat the object).
        check_units: refuse a largest bounding-box side outside [1 cm, 1 m] after placement
            (:func:`check_mesh_units`).

    Returns:
        The loaded object (family ``"loaded"``), in metres with z up.

    Raises:
        ValueError: If the source holds no triangles, a label has the wrong length/shape, the
            placement options are invalid, or the size is implausible (naming the unit the
            mesh seems to be in and the ``scale`` that fixes it).
        TypeError: If ``path`` is neither a path nor a ``trimesh.Trimesh``.
    """
    loaded: trimesh.Geometry  # trimesh.load may give a Scene or a point cloud; checked below
    if isinstance(path, trimesh.Trimesh):
        loaded = trimesh.Trimesh(np.array(path.vertices), np.array(path.faces), process=False)
        name = "the given trimesh.Trimesh"
    elif isinstance(path, (str, Path)):
        loaded = trimesh.load(str(path), process=False, force="mesh")
        name = f"path {str(path)!r}"
    else:
        raise TypeError(
            f"path: expected a mesh file path or a trimesh.Trimesh, got {type(path).__name__}"
        )
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"{name} holds no triangle mesh")
    placement = mesh_placement(scale, up_axis, transform)
    loaded.apply_transform(placement)
    if check_units:
        check_mesh_units(loaded, scale)
    length_scale = float(np.cbrt(np.linalg.det(placement[:3, :3])))
    n_faces = len(loaded.faces)
    part = None
    if face_part is not None:
        part = np.asarray(face_part)
        if part.shape != (n_faces,):
            raise ValueError(
                f"face_part must have one entry per face: expected shape ({n_faces},), "
                f"got {part.shape}"
            )
        if not np.all(np.isin(part, (BODY, HANDLE))):
            raise ValueError(f"face_part values must be 0 or 1, got {np.unique(part)}")
        part = part.astype(np.int64)
    lines = [np.asarray(c, dtype=np.float64) for c in (handle_centrelines or [])]
    for i, c in enumerate(lines):
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2 or not np.all(np.isfinite(c)):
            raise ValueError(
                f"handle_centrelines[{i}] must be a finite (M>=2, 3) array, got {c.shape}"
            )
    lines = [c @ placement[:3, :3].T + placement[:3, 3] for c in lines]
    if handle_radii is not None:
        radii = [float(r) * length_scale for r in handle_radii]
        if len(radii) != len(lines):
            raise ValueError(
                f"handle_radii must have one entry per centreline: expected {len(lines)}, "
                f"got {len(radii)}"
            )
        if any(not r > 0.0 for r in radii):
            raise ValueError(f"handle_radii must be > 0, got {radii}")
    elif lines:
        if part is None:
            raise ValueError("handle_radii is required when face_part is not given")
        radii = _estimate_radii(loaded, part, lines)
    else:
        radii = []
    return GraspObject(loaded, part, lines, radii, "loaded")


def _estimate_radii(
    mesh: trimesh.Trimesh, part: np.ndarray, lines: list[np.ndarray]
) -> list[float]:
    verts = np.asarray(mesh.vertices)[np.unique(np.asarray(mesh.faces)[part == HANDLE])]
    if len(verts) == 0:
        raise ValueError("handle_radii cannot be estimated: face_part labels no handle face")
    d = np.stack([_polyline_distance(verts, c) for c in lines], axis=1)
    owner = np.argmin(d, axis=1)
    dmin = d[np.arange(len(verts)), owner]
    return [
        float(np.median(dmin[owner == i])) if np.any(owner == i) else float(np.median(dmin))
        for i in range(len(lines))
    ]


def _polyline_distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("nmk,mk->nm", points[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab)
    t = np.clip(t, 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - proj, axis=2).min(axis=1)


# ----------------------------------------------------------------------------- families


def _body_profile(
    radius_fn: Callable[[np.ndarray], np.ndarray], height: float, thickness: float, n_z: int = 14
) -> np.ndarray:
    """Closed (r, z) profile of an open-top, closed-bottom wall of given thickness."""
    z_out = np.linspace(0.0, height, n_z)
    z_in = np.linspace(height, thickness, n_z)
    outer = np.stack([radius_fn(z_out), z_out], axis=1)
    inner = np.stack([radius_fn(z_in) - thickness, z_in], axis=1)
    return np.vstack([[0.0, 0.0], outer, inner, [0.0, thickness]])


def _side_loop(
    radius_fn: Callable[[np.ndarray], np.ndarray],
    thickness: float,
    z_low: float,
    z_high: float,
    bulge: float,
    squareness: float,
    azimuth: float,
    n: int = 49,
) -> np.ndarray:
    """Vertical loop handle from z_high down to z_low, bulging radially outward.

    Endpoints sit at mid-wall and leave the wall horizontally (radially).
    """
    s = np.linspace(0.0, np.pi, n)
    z = 0.5 * (z_low + z_high) + 0.5 * (z_high - z_low) * np.cos(s)
    rho = radius_fn(z) - 0.5 * thickness + bulge * np.sin(s) ** squareness
    return np.stack([rho * np.cos(azimuth), rho * np.sin(azimuth), z], axis=1)


def _flat_loop(
    wall_radius: float,
    thickness: float,
    z: float,
    half_width: float,
    bulge: float,
    squareness: float,
    azimuth: float,
    n: int = 49,
) -> np.ndarray:
    """Horizontal loop handle at height z (pot side handle), endpoints at mid-wall."""
    s = np.linspace(0.0, np.pi, n)
    base = wall_radius - 0.5 * thickness
    rho = base + bulge * np.sin(s) ** squareness
    phi = azimuth + (half_width / base) * np.cos(s)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), np.full(n, z)], axis=1)


def _assemble(
    body: tuple[np.ndarray, np.ndarray],
    lines: list[np.ndarray],
    radii: list[float],
    family: str,
) -> GraspObject:
    verts, faces, part = [body[0]], [body[1]], [np.full(len(body[1]), BODY)]
    offset = len(body[0])
    for line, r in zip(lines, radii, strict=False):
        v, f = sweep_tube(line, r)
        verts.append(v)
        faces.append(f + offset)
        part.append(np.full(len(f), HANDLE))
        offset += len(v)
    mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)
    logger.debug("built %s: %d faces, %d handles", family, len(mesh.faces), len(lines))
    return GraspObject(mesh, np.concatenate(part).astype(np.int64), lines, radii, family)


def _mug(rng: np.random.Generator) -> GraspObject:
    radius = rng.uniform(0.035, 0.045)
    height = rng.uniform(0.08, 0.11)
    taper = rng.uniform(-0.1, 0.15)
    thickness = rng.uniform(0.003, 0.005)

    def rfn(z: np.ndarray) -> np.ndarray:
        return radius * (1.0 + taper * (np.asarray(z) / height - 0.5))

    tube = rng.uniform(0.005, 0.007)
    line = _side_loop(
        rfn,
        thickness,
        height * rng.uniform(0.2, 0.3),
        height * rng.uniform(0.75, 0.85),
        rng.uniform(0.025, 0.035),
        rng.uniform(0.6, 1.0),
        0.0,
    )
    return _assemble(revolve_profile(_body_profile(rfn, height, thickness)), [line], [tube], "mug")


def _pitcher(rng: np.random.Generator) -> GraspObject:
    radius = rng.uniform(0.045, 0.06)
    height = rng.uniform(0.15, 0.22)
    bulge = rng.uniform(0.05, 0.2)
    neck = rng.uniform(0.0, 0.15)
    thickness = rng.uniform(0.003, 0.005)

    def rfn(z: np.ndarray) -> np.ndarray:
        u = np.asarray(z) / height
        return radius * (1.0 + bulge * np.sin(np.pi * u) - neck * u**2)

    tube = rng.uniform(0.006, 0.009)
    line = _side_loop(
        rfn,
        thickness,
        height * rng.uniform(0.25, 0.35),
        height * rng.uniform(0.8, 0.9),
        rng.uniform(0.03, 0.045),
        rng.uniform(0.5, 0.9),
        0.0,
    )
    return _assemble(
        revolve_profile(_body_profile(rfn, height, thickness)), [line], [tube], "pitcher"
    )


def _pot(rng: np.random.Generator) -> GraspObject:
    radius = rng.uniform(0.08, 0.11)
    height = rng.uniform(0.07, 0.11)
    taper = rng.uniform(0.0, 0.08)
    thickness = rng.uniform(0.003, 0.005)

    def rfn(z: np.ndarray) -> np.ndarray:
        return radius * (1.0 + taper * (np.asarray(z) / height - 0.5))

    z_handle = height * rng.uniform(0.75, 0.9)
    wall = float(rfn(np.array(z_handle)))
    half_width = rng.uniform(0.025, 0.04)
    bulge = rng.uniform(0.02, 0.03)
    square = rng.uniform(0.5, 0.9)
    tube = rng.uniform(0.005, 0.008)
    lines = [
        _flat_loop(wall, thickness, z_handle, half_width, bulge, square, az) for az in (0.0, np.pi)
    ]
    return _assemble(
        revolve_profile(_body_profile(rfn, height, thickness)), lines, [tube, tube], "pot"
    )


def _bucket(rng: np.random.Generator) -> GraspObject:
    r_bottom = rng.uniform(0.07, 0.09)
    r_top = r_bottom * rng.uniform(1.1, 1.25)
    height = rng.uniform(0.12, 0.18)
    thickness = rng.uniform(0.002, 0.004)

    def rfn(z: np.ndarray) -> np.ndarray:
        return r_bottom + (r_top - r_bottom) * np.asarray(z) / height

    tube = rng.uniform(0.004, 0.006)
    reach = r_top + tube + 0.003
    z_end = height - rng.uniform(0.01, 0.02)
    arc_height = r_top * rng.uniform(0.6, 1.0)
    s = np.linspace(0.0, np.pi, 49)
    line = np.stack([reach * np.cos(s), np.zeros_like(s), z_end + arc_height * np.sin(s)], axis=1)
    return _assemble(
        revolve_profile(_body_profile(rfn, height, thickness)), [line], [tube], "bucket"
    )


FAMILIES: dict[str, Callable[[np.random.Generator], GraspObject]] = {
    "mug": _mug,
    "pitcher": _pitcher,
    "pot": _pot,
    "bucket": _bucket,
}
"""Object families by name; each maps an ``np.random.Generator`` to a GraspObject."""


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
