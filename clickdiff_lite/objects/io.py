"""Loading object meshes: a library name, or a mesh file (GRAB / ARCTIC / your own, in metres)."""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import trimesh

from ..constants import MESH_SUFFIXES  # noqa: F401 - the file types load_object accepts (re-exported here)
from ..errors import DataError, InputError
from .library import _unknown, build_object, is_library_name

log = logging.getLogger(__name__)

#: Plausible size of a hand-held object, metres: the diagonal of its bounding box (a 1 cm bead .. a 1.5 m pole).
SIZE_RANGE = (0.01, 1.5)


def check_object_size(points, what: str = "the object", check: bool = True) -> float:
    """The bounding-box diagonal (m) of an object's points or mesh vertices ``(N, 3)``; raises
    :class:`~clickdiff_lite.errors.InputError` when it lies outside :data:`SIZE_RANGE` (the workbook works in
    metres: a mug is about 0.15 m across its diagonal), naming the size and the unit it probably is in.

    ``check=False`` returns the size without checking (for a deliberately tiny or huge object).
    """
    p = np.asarray(getattr(points, "vertices", points), dtype=np.float64).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise InputError(f"{what}: its points are empty or not finite; pass finite (N, 3) coordinates in metres.")
    diag = float(np.linalg.norm(p.max(0) - p.min(0)))
    lo, hi = SIZE_RANGE
    if not check or lo <= diag <= hi:
        return diag
    guesses = [f"in {unit} (divide by {k}: {diag / k:.3g} m)" for unit, k in (("millimetres", 1000), ("centimetres", 100))
               if lo <= diag / k <= hi] if diag > hi else [f"in kilometres or scaled down (multiply by {k}: "
                                                           f"{diag * k:.3g} m)" for k in (1000,) if lo <= diag * k <= hi]
    hint = (" It looks like it is " + " or ".join(guesses) + ".") if guesses else ""
    raise InputError(f"{what} is {diag:.4g} units across (bounding-box diagonal), outside the {lo} - {hi} m of a "
                     f"hand-held object: coordinates must be in metres.{hint} If the size is right, turn the check "
                     "off (check_size=False in Python, --any-size on the command line).")


def load_object(name_or_path: str | os.PathLike, center: bool = False, process: bool = False,
                check_size: bool = True) -> trimesh.Trimesh:
    """A triangle mesh in metres: a procedural library object by name, or a mesh file.

    Args:
        name_or_path: a name from :func:`list_objects` (e.g. ``"mug"``) or a path to a
            .ply/.obj/.stl/.off/.glb/.gltf file (e.g. ``<grab_subset>/obj_meshes/mug.ply``).
        center: for files, translate the mesh so its area-weighted surface centroid is at the origin
            (library objects are always centred). Off by default so that poses stored with a dataset
            (GRAB's ``verts @ R + t``) still apply; the shift is recorded in
            ``mesh.metadata["centroid_offset"]`` (the centroid before centring, metres).
        process: for files, let trimesh merge duplicate vertices and drop unused ones. Off by default:
            the file's vertices are kept as they are and in their order, because datasets index them
            (ClickDiff's GRAB object points are contact-mesh vertices).
        check_size: for files, refuse a mesh whose size is implausible in metres (:func:`check_object_size`:
            a mesh in millimetres is an error that says to divide by 1000); ``False`` skips the check.
    Returns:
        ``trimesh.Trimesh``; ``mesh.metadata`` has ``name``, ``source`` and, for library objects,
        ``family`` and ``split``.
    Raises:
        InputError: unknown name (the message lists the valid ones); a mesh not in metres (see ``check_size``).
        DataError: a path that does not exist or cannot be read as a triangle mesh.
    """
    if isinstance(name_or_path, str) and is_library_name(name_or_path):
        return build_object(name_or_path)
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise InputError(f"load_object expects a library name or a mesh path, got {type(name_or_path).__name__}.")
    text = os.fspath(name_or_path)
    looks_like_path = (isinstance(name_or_path, os.PathLike) or os.sep in text or "/" in text
                       or Path(text).suffix.lower() in MESH_SUFFIXES or Path(text).exists())
    if not looks_like_path:
        raise _unknown(text)
    path = Path(text).expanduser()
    if not path.is_file():
        raise DataError(f"mesh file {path} does not exist (or is not a file). Pass an existing "
                        f"{'/'.join(MESH_SUFFIXES)} file, or a library name such as 'mug'.")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise DataError(f"mesh file {path} has suffix {path.suffix!r}; expected one of {', '.join(MESH_SUFFIXES)}.")
    try:
        mesh = trimesh.load(path, force="mesh", process=process)
    except Exception as e:  # noqa: BLE001 - any parser failure is a data error naming the file
        raise DataError(f"mesh file {path} could not be read as a triangle mesh ({type(e).__name__}: {e}).") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise DataError(f"mesh file {path} holds no triangles; expected a triangle mesh in metres.")
    if not np.isfinite(mesh.vertices).all():
        raise DataError(f"mesh file {path} has non-finite vertex coordinates.")
    check_object_size(mesh.vertices, f"mesh file {path}", check=check_size)
    mesh.metadata.update({"name": path.stem, "source": str(path)})
    if center:
        c = mesh.centroid.copy()
        mesh.apply_translation(-c)
        mesh.metadata["centroid_offset"] = c.tolist()
    return mesh


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a file's bytes (what a clicks file records of the mesh its clicks were made on)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def mesh_summary(mesh: trimesh.Trimesh) -> dict:
    """What a user's mesh is, for the demo's report and the widget's status line: ``name``, ``source`` (a file
    path, or "clickdiff_lite library"), ``sha256`` (of the file; None for a library object), ``vertices``,
    ``faces``, ``watertight`` (closed and consistently wound: inside / penetration tests are exact only then; an
    open mesh's SDF signs are propagated from its surface, :mod:`clickdiff_lite.objects.sdf`), ``diagonal_m`` (the
    bounding-box diagonal, metres, :func:`check_object_size`) and ``centroid_offset`` (the shift applied by
    ``load_object(center=True)``, None when not centred)."""
    source = str(mesh.metadata.get("source", ""))
    is_file = bool(source) and Path(source).is_file()
    return {"name": str(mesh.metadata.get("name", "")), "source": source or None,
            "sha256": file_sha256(source) if is_file else None, "vertices": int(len(mesh.vertices)),
            "faces": int(len(mesh.faces)), "watertight": bool(mesh.is_watertight),
            "diagonal_m": round(check_object_size(mesh.vertices, check=False), 5),
            "centroid_offset": mesh.metadata.get("centroid_offset")}
