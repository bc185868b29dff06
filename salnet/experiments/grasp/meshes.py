"""Test objects of the Fig. 4 protocol beyond the four families: your own mesh files, their
face-label files (the ground truth) and mesh manifests (a folder of assorted meshes as one
entry). Section 4.2 of Boularias, Kroemer & Peters (2012) tests on novel objects; these are the
user's.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from salnet.envs.grasp.objects import FAMILIES, GraspObject, load_object
from salnet.experiments.grasp.config import mesh_defaults

logger = logging.getLogger(__name__)

__all__ = ["MANIFEST_SUFFIXES", "mesh_labels_path", "read_mesh_manifest", "resolve_test_objects"]

#: file suffixes of a mesh manifest (:func:`read_mesh_manifest`).
MANIFEST_SUFFIXES = (".json", ".yaml", ".yml")


def read_mesh_manifest(path: str | Path, name: str = "test_objects") -> list[dict[str, Any]]:
    """The entries of a mesh manifest: a folder of assorted meshes as one list.

    A JSON or YAML file ``{"meshes": [{"path": "cup.obj", "scale": 0.001, "up_axis": "y",
    "labels": "cup.labels.npy"}, ...]}`` (or the list itself); ``path`` is required, every
    other key is optional: ``labels`` (a face-label file, default the sibling
    ``<stem>.labels.npy``; ``null``: unlabelled), ``label`` (the name in the results, default
    the file stem) and any keyword option of :func:`~salnet.envs.grasp.load_object` (``scale``,
    ``up_axis``, ``check_units``), which override ``mesh_options`` for that mesh. Relative paths
    are read from the manifest's folder.

    Returns:
        One dict per mesh: ``path`` and ``labels`` as absolute :class:`Path` s (``labels`` may be
        ``None``), ``label`` and ``options``.

    Raises:
        ValueError: naming the manifest, the entry index and the key, for an unreadable file,
            a missing ``path``, a missing file, an unknown key or a bad option value type.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{name}: mesh manifest {str(path)!r} is not readable ({exc})") from None
    entries = data.get("meshes") if isinstance(data, dict) else data
    if not isinstance(entries, list) or not entries:
        raise ValueError(
            f"{name}: mesh manifest {str(path)!r}: expected a non-empty list under 'meshes' "
            '(e.g. {"meshes": [{"path": "cup.obj", "scale": 0.001}]}), got '
            f"{type(entries).__name__}"
        )
    options = mesh_defaults()
    known = {"path", "labels", "label", *options}
    out = []
    for i, raw in enumerate(entries):
        where = f"{name}: mesh manifest {str(path)!r}, meshes[{i}]"
        entry = {"path": raw} if isinstance(raw, str) else raw
        if not isinstance(entry, dict) or "path" not in entry:
            raise ValueError(f"{where}: expected a mapping with a 'path' (the mesh file)")
        unknown = sorted(set(entry) - known)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; expected some of {sorted(known)}")
        mesh = (path.parent / str(entry["path"])).resolve()
        if not mesh.is_file():
            raise ValueError(f"{where}.path: {str(mesh)!r} is not a file")
        if "labels" in entry:
            labels = None if entry["labels"] is None else (path.parent / str(entry["labels"]))
            if labels is not None and not labels.is_file():
                raise ValueError(f"{where}.labels: {str(labels)!r} is not a file")
        else:
            labels = mesh_labels_path(mesh)
            labels = labels if labels.is_file() else None
        opts = {}
        for k, v in entry.items():
            if k in options:
                default = options[k]
                ok = isinstance(v, type(default)) or (
                    isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool)
                )
                if not ok:
                    raise ValueError(
                        f"{where}.{k}: expected a {type(default).__name__} like {default!r}, "
                        f"got {v!r}"
                    )
                opts[k] = v
        out.append(
            {
                "path": mesh,
                "labels": labels,
                "label": str(entry.get("label") or mesh.stem),
                "options": opts,
            }
        )
    return out


def _warn_if_lying(obj: GraspObject, text: str, options: Mapping[str, Any], name: str) -> None:
    """Warns when a placed mesh looks as if it lies on its side, naming the fixing option.

    Objects stand on a flat base: after placement the faces pointing down (-z, within 10
    degrees) should hold a good part of the flat area. If another axis direction holds more
    than twice the downward flat area (a y-up export read as z-up puts a mug's base
    sideways), the up axis is probably wrong and the warning names the one that would stand it
    on that base.
    """
    try:
        normals = np.asarray(obj.mesh.face_normals)
        area = np.asarray(obj.mesh.area_faces)
    except AttributeError:
        return
    dirs = {"-z": [0, 0, -1], "x": [-1, 0, 0], "-x": [1, 0, 0], "y": [0, -1, 0], "-y": [0, 1, 0]}
    # flat area whose normal points along -d: the base if "up" were the key's axis
    flat = {
        k: float(area[normals @ np.asarray(d) > np.cos(np.radians(10))].sum())
        for k, d in dirs.items()
    }
    best = max((k for k in dirs if k != "-z"), key=lambda k: flat[k])
    if flat[best] > 2.0 * flat["-z"] and flat[best] > 0.05 * float(area.sum()):
        logger.warning(
            "%s: mesh %r may lie on its side with up_axis=%r: %.0f %% of its flat area faces "
            "sideways, %.0f %% down; if the file is %s-up (most OBJ / glTF exports are y-up), "
            "pass up_axis: %s in its manifest entry or env.eval.mesh_options.up_axis=%s",
            name,
            text,
            str(options.get("up_axis", "z")),
            100 * flat[best] / float(area.sum()),
            100 * flat["-z"] / float(area.sum()),
            best,
            best,
            best,
        )


def _load_test_mesh(
    mesh: Path, labels: Path | None, options: Mapping[str, Any], name: str, via: str
) -> GraspObject:
    text = str(mesh)
    face_part = _read_face_labels(labels, name) if labels is not None else None
    try:
        obj = load_object(mesh, face_part, **dict(options))
    except Exception as exc:  # trimesh raises anything (IndexError, ...) on garbage
        if isinstance(exc, MemoryError):
            raise
        source = f" with labels {str(labels)!r}" if face_part is not None else ""
        hint = ""
        if "scale=" in str(exc) or "up_axis" in str(exc):
            hint = f"; set it with {via}"
        raise ValueError(f"{name}: mesh {text!r}{source} could not be used ({exc}){hint}") from None
    if not obj.has_labels:
        logger.warning(
            "%s: mesh %r has no handle labels (no %s), so it is planned on but not scored",
            name,
            text,
            mesh_labels_path(mesh).name if labels is None else str(labels),
        )
    _warn_if_lying(obj, text, options, name)
    return obj


def resolve_test_objects(
    test_objects: Sequence[str | Path],
    mesh_options: Mapping[str, Any] | None = None,
    name: str = "test_objects",
) -> dict[str, str | GraspObject]:
    """Label -> family name or loaded mesh, for every test object entry (checked up front).

    An entry that is one of :data:`~salnet.envs.grasp.FAMILIES` stays a family (a new random
    instance per test object); a ``.json`` / ``.yaml`` file is a mesh manifest
    (:func:`read_mesh_manifest`: a folder of assorted meshes, each with its own scale, up axis
    and labels, as one entry); anything else must be an existing mesh file, loaded once with
    :func:`~salnet.envs.grasp.load_object` and ``mesh_options`` (its label: the file stem).

    Ground truth for a mesh file comes from a sibling **face-label file**
    ``<mesh stem>.labels.npy`` (see :func:`mesh_labels_path`; e.g. ``cup.labels.npy`` beside
    ``cup.obj``): an integer array with one entry per face of the file, 0 body and 1 handle,
    passed to ``load_object(face_part=...)``, which derives the handle axes locally from the
    labelled faces (no centrelines needed). Without it the mesh is planned on but not scored
    (a warning says so). A mesh that looks as if it lies on its side (much wider than tall with
    ``up_axis=z``) is warned about with the fixing option.

    Raises:
        ValueError: for an empty list, an unknown family / missing file (naming it and the
            known families), a bad manifest, a mesh that does not load (naming the option that
            fixes a unit or axis error), an unreadable or wrong-length label file (naming it),
            or two entries with the same label.
    """
    if not test_objects:
        raise ValueError(f"{name}: expected at least one family name or mesh path")
    out: dict[str, str | GraspObject] = {}
    base = dict(mesh_options or {})

    def add(label: str, obj: str | GraspObject) -> None:
        if label in out:
            raise ValueError(f"{name}: two entries named {label!r}")
        out[label] = obj

    for entry in test_objects:
        text = str(entry)
        if text in FAMILIES:
            add(text, text)
            continue
        path = Path(text)
        if not path.is_file():
            raise ValueError(
                f"{name}: {text!r} is neither a known family {sorted(FAMILIES)} "
                "nor an existing mesh file or mesh manifest (.json / .yaml)"
            )
        if path.suffix.lower() in MANIFEST_SUFFIXES:
            for i, m in enumerate(read_mesh_manifest(path, name)):
                obj = _load_test_mesh(
                    m["path"],
                    m["labels"],
                    {**base, **m["options"]},
                    name,
                    f"'scale' / 'up_axis' in meshes[{i}] of {str(path)!r}",
                )
                add(m["label"], obj)
            continue
        labels = mesh_labels_path(path)
        obj = _load_test_mesh(
            path,
            labels if labels.is_file() else None,
            base,
            name,
            "env.eval.mesh_options.scale / env.eval.mesh_options.up_axis (or a mesh manifest)",
        )
        add(path.stem, obj)
    return out


def mesh_labels_path(mesh_path: str | Path) -> Path:
    """The face-label file of a mesh file: ``<dir>/<stem>.labels.npy`` (``cup.obj`` ->
    ``cup.labels.npy``), read by :func:`resolve_test_objects`."""
    path = Path(mesh_path)
    return path.with_name(f"{path.stem}.labels.npy")


def _read_face_labels(path: Path, name: str) -> np.ndarray:
    """A face-label file as a 1-D integer array (values are checked by ``load_object``)."""
    try:
        labels: np.ndarray = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(
            f"{name}: face-label file {str(path)!r} is not a readable .npy array ({exc})"
        ) from None
    if labels.ndim != 1 or not (
        np.issubdtype(labels.dtype, np.integer) or np.issubdtype(labels.dtype, np.bool_)
    ):
        raise ValueError(
            f"{name}: face-label file {str(path)!r}: expected a 1-D integer array "
            f"(0 body, 1 handle per face), got dtype {labels.dtype} shape "
            f"{labels.shape}"
        )
    return labels.astype(np.int64)
