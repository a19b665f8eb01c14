"""Read GRAB frames in GrabNet's preprocessed format (the format the official ClickDiff release ships).

Layout (``root`` is e.g. ``../shared/data/grab_subset`` or ``$CLICKDIFF_GRAB_DIR``)::

    <root>/<split>/grabnet_<split>.npz     global_orient_rhand_rotmat (S,1,3,3), fpose_rhand_rotmat (S,15,3,3),
                                           trans_rhand (S,3), root_orient_obj_rotmat (S,1,3,3), trans_obj (S,3)
    <root>/<split>/frame_names.npz         frame_names (S,) e.g. 'train/data/s4/cup_pass_1/177.npz'
    <root>/obj_meshes/<object>.ply         GRAB contact meshes, metres, template (unposed) frame

Conventions (``../shared/reference/datasets-and-metrics.md`` sections 1.3 and 1.6):

- hand rotations are standard ``R = exp(axis-angle)`` matrices (``R @ v``); they become the 61 MANO parameters
  ``global_orient (3) | hand_pose (45) | transl (3) | betas (10)`` with betas 0 (GrabNet decodes with the
  default template, ``flat_hand_mean=True``);
- the object is posed in the row-vector convention ``verts @ R + trans_obj`` (:func:`pose_object`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..constants import N_MANO
from ..errors import DataError, InputError
from ..hand.rotations import rotmat_to_axis_angle

SPLITS = ("train", "val", "test")

#: Arrays every ``grabnet_<split>.npz`` must hold, with their per-frame shapes.
_REQUIRED = {
    "global_orient_rhand_rotmat": (1, 3, 3),
    "fpose_rhand_rotmat": (15, 3, 3),
    "trans_rhand": (3,),
    "root_orient_obj_rotmat": (1, 3, 3),
    "trans_obj": (3,),
}

_LAYOUT = (
    "expected GrabNet's layout: <root>/<split>/grabnet_<split>.npz and <root>/<split>/frame_names.npz "
    "(split in train/val/test) and <root>/obj_meshes/<object>.ply"
)


@dataclass(frozen=True)
class GrabFrames:
    """The frames of one GrabNet split, right hand only.

    Attributes:
        split: 'train' | 'val' | 'test'.
        root: the dataset folder.
        frame_names: (S,) GrabNet frame names, e.g. 'train/data/s4/cup_pass_1/177.npz'.
        obj_names: (S,) object name of each frame (the stem of ``<root>/obj_meshes/<name>.ply``).
        params: (S, 61) float32 right-hand MANO parameters (axis-angle, metres; betas 0).
        obj_rotmat: (S, 3, 3) float32 object rotation, applied as ``verts @ R`` (row vectors).
        obj_transl: (S, 3) float32 object translation, metres.
    """

    split: str
    root: Path
    frame_names: tuple
    obj_names: tuple
    params: np.ndarray
    obj_rotmat: np.ndarray
    obj_transl: np.ndarray

    def __len__(self) -> int:
        return len(self.frame_names)

    def object_vertices(self, i: int, template_vertices) -> np.ndarray:
        """Template vertices ``(N, 3)`` of frame ``i``'s object posed like the frame: ``(N, 3)`` metres."""
        return pose_object(template_vertices, self.obj_rotmat[i], self.obj_transl[i])


def _check_dir(path: Path, what: str) -> None:
    if not path.is_dir():
        raise DataError(f"GRAB {what} folder {path} does not exist; {_LAYOUT}.")


def object_name_from_frame(frame_name: str, known=None) -> str:
    """Object name of a GrabNet frame name: 'train/data/s4/cup_pass_1/177.npz' -> 'cup'.

    The sequence folder is ``<object>_<intent>_<k>``; with ``known`` (object names) the longest known name that
    prefixes the sequence is returned, otherwise the text before the first underscore.
    """
    parts = str(frame_name).replace("\\", "/").split("/")
    if len(parts) < 2:
        raise InputError(f"frame name {frame_name!r} is not of the form '<split>/data/<subject>/<sequence>/<frame>.npz'.")
    seq = parts[-2]
    if known:
        hits = [k for k in known if seq == k or seq.startswith(k + "_")]
        if hits:
            return max(hits, key=len)
    return seq.split("_")[0]


def object_mesh_path(root, name: str) -> Path:
    """Path of the GRAB object mesh ``<root>/obj_meshes/<name>.ply`` (raises :class:`DataError` if missing)."""
    root = Path(root)
    p = root / "obj_meshes" / f"{name}.ply"
    if not p.is_file():
        _check_dir(root / "obj_meshes", "object mesh")
        raise DataError(f"GRAB object mesh {p} does not exist; {_LAYOUT}.")
    return p


def load_object_mesh(root, name: str):
    """The GRAB object mesh ``name`` as a ``trimesh.Trimesh`` (metres, template frame, vertices unchanged)."""
    import trimesh

    return trimesh.load(object_mesh_path(root, name), process=False, force="mesh")


def pose_object(verts, rotmat, transl) -> np.ndarray:
    """Pose object template vertices like GRAB: ``verts @ R + t`` (row-vector convention).

    Args:
        verts: (N, 3) or (B, N, 3) template vertices, metres.
        rotmat: (3, 3) or (B, 3, 3) object rotation (``root_orient_obj_rotmat``).
        transl: (3,) or (B, 3) object translation (``trans_obj``), metres.
    Returns:
        posed vertices, (N, 3) or (B, N, 3).
    """
    v = np.asarray(verts)
    R = np.asarray(rotmat)
    t = np.asarray(transl)
    if v.shape[-1] != 3 or R.shape[-2:] != (3, 3) or t.shape[-1] != 3:
        raise InputError(
            f"pose_object needs verts (...,N,3), rotmat (...,3,3), transl (...,3); got {v.shape}, {R.shape}, {t.shape}."
        )
    return v @ R + t[..., None, :]


def load_grab_split(root=None, split: str = "train") -> GrabFrames:
    """Read one GrabNet split into :class:`GrabFrames`.

    Args:
        root: dataset folder; default ``$CLICKDIFF_GRAB_DIR`` or the shared GRAB subset (``paths.grab_dir()``).
        split: 'train', 'val' or 'test'.
    Raises:
        DataError: the folder or a file is missing, or an array is missing or has the wrong shape.
    """
    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}.")
    if root is None:
        from ..paths import grab_dir

        root = grab_dir()
        if root is None:
            raise DataError(f"no GRAB folder: set CLICKDIFF_GRAB_DIR or pass root=...; {_LAYOUT}.")
    root = Path(os.fspath(root))
    _check_dir(root, "dataset")
    sdir = root / split
    _check_dir(sdir, f"'{split}' split")
    data_path, names_path = sdir / f"grabnet_{split}.npz", sdir / "frame_names.npz"
    for p in (data_path, names_path):
        if not p.is_file():
            raise DataError(f"GRAB file {p} does not exist; {_LAYOUT}.")
    with np.load(data_path) as d:
        missing = [k for k in _REQUIRED if k not in d.files]
        if missing:
            raise DataError(f"{data_path} lacks arrays {missing}; expected {sorted(_REQUIRED)} ({_LAYOUT}).")
        arrays = {k: np.asarray(d[k], dtype=np.float32) for k in _REQUIRED}
    with np.load(names_path) as d:
        if "frame_names" not in d.files:
            raise DataError(f"{names_path} lacks the array 'frame_names' ({_LAYOUT}).")
        frame_names = tuple(str(x) for x in d["frame_names"])
    S = len(frame_names)
    for k, shape in _REQUIRED.items():
        if arrays[k].shape != (S,) + shape:
            raise DataError(
                f"{data_path}: '{k}' has shape {arrays[k].shape}, expected {(S,) + shape} "
                f"({S} frames in {names_path.name})."
            )
    mesh_dir = root / "obj_meshes"
    known = [p.stem for p in mesh_dir.glob("*.ply")] if mesh_dir.is_dir() else None
    obj_names = tuple(object_name_from_frame(n, known) for n in frame_names)

    params = np.zeros((S, N_MANO), dtype=np.float32)
    params[:, 0:3] = rotmat_to_axis_angle(arrays["global_orient_rhand_rotmat"][:, 0])
    params[:, 3:48] = rotmat_to_axis_angle(arrays["fpose_rhand_rotmat"]).reshape(S, 45)
    params[:, 48:51] = arrays["trans_rhand"]
    return GrabFrames(
        split=split,
        root=root,
        frame_names=frame_names,
        obj_names=obj_names,
        params=params,
        obj_rotmat=arrays["root_orient_obj_rotmat"][:, 0].copy(),
        obj_transl=arrays["trans_obj"].copy(),
    )
