"""Loading object meshes: a library name, or a mesh file (GRAB / ARCTIC / your own, in metres)."""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import trimesh

from ..errors import DataError, InputError
from .library import _unknown, build_object, is_library_name

log = logging.getLogger(__name__)

#: File types accepted by :func:`load_object` (what trimesh reads as triangle meshes).
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")


def load_object(name_or_path: str | os.PathLike, center: bool = False, process: bool = False) -> trimesh.Trimesh:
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
    Returns:
        ``trimesh.Trimesh``; ``mesh.metadata`` has ``name``, ``source`` and, for library objects,
        ``family`` and ``split``.
    Raises:
        InputError: unknown name (the message lists the valid ones).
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
    if mesh.extents.max() > 5.0:
        log.warning("mesh %s is %.1f units across: it is probably not in metres (load_object does not rescale)",
                    path, mesh.extents.max())
    mesh.metadata.update({"name": path.stem, "source": str(path)})
    if center:
        c = mesh.centroid.copy()
        mesh.apply_translation(-c)
        mesh.metadata["centroid_offset"] = c.tolist()
    return mesh
