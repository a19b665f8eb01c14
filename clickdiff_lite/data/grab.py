"""Read GRAB frames in GrabNet's preprocessed format (the format the official ClickDiff release ships).

Layout (``root`` is e.g. ``../shared/data/grab_subset`` or ``$CLICKDIFF_GRAB_DIR``)::

    <root>/<split>/grabnet_<split>.npz     global_orient_rhand_rotmat (S,1,3,3), fpose_rhand_rotmat (S,15,3,3),
                                           trans_rhand (S,3), root_orient_obj_rotmat (S,1,3,3), trans_obj (S,3)
    <root>/<split>/frame_names.npz         frame_names (S,) e.g. 'train/data/s4/cup_pass_1/177.npz'
    <root>/obj_meshes/<object>.ply         GRAB contact meshes, metres, template (unposed) frame

Conventions (as GrabNet's loader and the official ClickDiff release read these files; ``docs/`` of this
workbook and :func:`pose_object`'s tests check them on the bundled frames):

- hand rotations are standard ``R = exp(axis-angle)`` matrices (``R @ v``); they become the 61 MANO parameters
  ``global_orient (3) | hand_pose (45) | transl (3) | betas (10)`` with betas 0 (GrabNet decodes with the
  default template, ``flat_hand_mean=True``);
- the object is posed in the row-vector convention ``verts @ R + trans_obj`` (:func:`pose_object`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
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
_RAW_LAYOUT = (
    "expected raw GRAB's layout: <root>/grab/s1..s10/<object>_<intent>_<k>.npz (one file per sequence, "
    "keys obj_name, sbj_id, n_frames, rhand, lhand, object, contact) and "
    "<root>/tools/object_meshes/contact_meshes/<object>.ply"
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
        layout: "grabnet" (preprocessed frames) or "raw" (GRAB sequences, :func:`load_grab_raw`).
        mesh_dir: folder of the object meshes ``<name>.ply`` (default ``<root>/obj_meshes``).
        source_files: the files the frames were read from (the features cache hashes them).
        selection: how frames were selected (raw layout: stride and contact rules), for cache keys and reports.
    """

    split: str
    root: Path
    frame_names: tuple
    obj_names: tuple
    params: np.ndarray
    obj_rotmat: np.ndarray
    obj_transl: np.ndarray
    layout: str = "grabnet"
    mesh_dir: Path | None = None
    source_files: tuple = ()
    selection: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame_names)

    def mesh_path(self, name: str) -> Path:
        """Path of object ``name``'s mesh (raises :class:`DataError` naming the expected layout if missing)."""
        if self.mesh_dir is None:
            return object_mesh_path(self.root, name)
        p = Path(self.mesh_dir) / f"{name}.ply"
        if not p.is_file():
            raise DataError(f"GRAB object mesh {p} does not exist; {_RAW_LAYOUT if self.layout == 'raw' else _LAYOUT}.")
        return p

    def load_mesh(self, name: str):
        """Object ``name`` as a ``trimesh.Trimesh`` (metres, template frame, the file's vertices unchanged)."""
        import trimesh

        return trimesh.load(self.mesh_path(name), process=False, force="mesh")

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


def _split_and_root(split: str, root, layouts: str):
    """Check ``split``; ``root`` or the default GRAB folder (``paths.grab_dir()``) as a Path, else a DataError."""
    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}.")
    if root is None:
        from ..paths import grab_dir

        root = grab_dir()
        if root is None:
            raise DataError(f"no GRAB folder: set CLICKDIFF_GRAB_DIR or pass root=...; {layouts}.")
    return Path(os.fspath(root))


def load_grab_split(root=None, split: str = "train") -> GrabFrames:
    """Read one GrabNet split into :class:`GrabFrames`.

    Args:
        root: dataset folder; default ``$CLICKDIFF_GRAB_DIR`` or the shared GRAB subset (``paths.grab_dir()``).
        split: 'train', 'val' or 'test'.
    Raises:
        DataError: the folder or a file is missing, or an array is missing or has the wrong shape.
    """
    root = _split_and_root(split, root, _LAYOUT)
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
        layout="grabnet",
        mesh_dir=root / "obj_meshes",
        source_files=(data_path, names_path),
    )


# ------------------------------------------------------------------------------------------ raw GRAB
#: GRAB's out-of-distribution object split (GRAB preprocessing / GrabNet): the rest of the 51 objects is train.
RAW_SPLIT_OBJECTS = {
    "test": ("mug", "wineglass", "camera", "binoculars", "fryingpan", "toothpaste"),
    "val": ("apple", "toothbrush", "elephant", "hand"),
}

#: GRAB contact ids (SMPL-X parts) of the right hand's fingers, thumb..pinky (tools/utils.py ``contact_ids``):
#: 41-43 index, 44-46 middle, 47-49 pinky, 50-52 ring, 53-55 thumb; 22 = right palm.
RIGHT_FINGER_CONTACT_IDS = ((53, 54, 55), (41, 42, 43), (44, 45, 46), (50, 51, 52), (47, 48, 49))
RIGHT_HAND_CONTACT_IDS = (22,) + tuple(i for ids in RIGHT_FINGER_CONTACT_IDS for i in ids)
LEFT_HAND_CONTACT_IDS = (21,) + tuple(range(26, 41))


@dataclass(frozen=True)
class RawSelection:
    """Which frames of raw GRAB sequences become samples (GrabNet's rules, GRAB#19, with a stride).

    A frame is kept when (every ``frame_step``-th frame): the right hand touches the object, the left hand does not
    (``right_only``), the object is lifted at least ``min_lift`` metres above its first-frame height along
    ``up_axis``, and the thumb plus at least one other finger each touch at least ``min_finger_vertices`` object
    vertices. ``max_per_sequence`` caps the frames per sequence (evenly spaced among the kept ones).
    """

    frame_step: int = 10
    min_lift: float = 0.005
    up_axis: int = 2
    right_only: bool = True
    min_finger_vertices: int = 50
    max_per_sequence: int | None = None


def _item(x):
    """GRAB stores every entry as a 0-d object array: unwrap it (``.item()``); other arrays pass through."""
    if isinstance(x, np.ndarray) and x.dtype == object and x.ndim == 0:
        return x.item()
    return x


def _read_sequence(path: Path) -> dict:
    """One raw GRAB sequence file as a dict of plain Python / numpy values (GRAB's ``parse_npz``)."""
    try:
        with np.load(path, allow_pickle=True) as z:  # GRAB's own format pickles dicts: only load files you trust
            d = {k: _item(z[k]) for k in z.files}
    except Exception as e:
        raise DataError(f"cannot read raw GRAB sequence {path} ({e}); {_RAW_LAYOUT}.") from e
    need = {"rhand": ("params",), "object": ("params",), "contact": ("object",)}
    for key, sub in need.items():
        if key not in d or not isinstance(d[key], dict) or any(s not in d[key] for s in sub):
            raise DataError(f"raw GRAB sequence {path} lacks '{key}' with {list(sub)}; {_RAW_LAYOUT}.")
    for key, sub in (("rhand", ("global_orient", "transl", "fullpose")), ("object", ("global_orient", "transl"))):
        missing = [s for s in sub if s not in d[key]["params"]]
        if missing:
            raise DataError(f"raw GRAB sequence {path}: '{key}' params lack {missing} (need {list(sub)}); "
                            f"{_RAW_LAYOUT}.")
    return d


def _raw_dirs(root: Path) -> tuple[Path, Path]:
    """(sequence folder holding sN/, object mesh folder) of a raw GRAB root."""
    seq_root = root / "grab"
    if not seq_root.is_dir():
        raise DataError(f"raw GRAB folder {seq_root} does not exist; {_RAW_LAYOUT}.")
    for cand in (root / "tools" / "object_meshes" / "contact_meshes", root / "tools" / "object_meshes"):
        if cand.is_dir() and any(cand.glob("*.ply")):
            return seq_root, cand
    raise DataError(f"raw GRAB object mesh folder {root / 'tools' / 'object_meshes' / 'contact_meshes'} does not "
                    f"exist or holds no .ply; {_RAW_LAYOUT}.")


def raw_split_of(obj_name: str) -> str:
    """GRAB's split of an object: 'test' (6 unseen objects), 'val' (4) or 'train'."""
    for split, names in RAW_SPLIT_OBJECTS.items():
        if obj_name in names:
            return split
    return "train"


def select_frames(seq: dict, sel: RawSelection) -> np.ndarray:
    """Indices of the frames of one parsed sequence that pass :class:`RawSelection`'s rules."""
    contact = np.asarray(seq["contact"]["object"])
    T = contact.shape[0]
    idx = np.arange(0, T, max(int(sel.frame_step), 1))
    c = contact[idx]
    right = np.isin(c, RIGHT_HAND_CONTACT_IDS).any(1)
    ok = right.copy()
    if sel.right_only:
        ok &= ~np.isin(c, LEFT_HAND_CONTACT_IDS).any(1)
    z = np.asarray(seq["object"]["params"]["transl"], dtype=np.float64)[:, sel.up_axis]
    ok &= (z[idx] - z[0]) >= sel.min_lift
    counts = np.stack([np.isin(c, ids).sum(1) for ids in RIGHT_FINGER_CONTACT_IDS], 1)  # (t, 5) thumb..pinky
    fingers = counts >= sel.min_finger_vertices
    ok &= fingers[:, 0] & fingers[:, 1:].any(1)
    keep = idx[ok]
    if sel.max_per_sequence is not None and len(keep) > sel.max_per_sequence:
        keep = keep[np.linspace(0, len(keep) - 1, int(sel.max_per_sequence)).round().astype(int)]
    return keep


def load_grab_raw(root, split: str = "train", selection: RawSelection = RawSelection(), *,
                  progress: bool | None = None) -> GrabFrames:
    """Read raw GRAB sequences (``<root>/grab/sN/*.npz``) into :class:`GrabFrames`, the GrabNet reader's format.

    Frames are chosen with ``selection`` (GrabNet's contact and lift rules on GRAB's per-vertex contact labels),
    the split follows GRAB's object split (:data:`RAW_SPLIT_OBJECTS`). Per frame the right hand's 61 parameters
    are ``global_orient | fullpose (45, axis-angle, flat_hand_mean=True) | transl - t_obj | betas 0`` and the
    object pose is ``R = exp(object global_orient)`` applied as ``verts @ R`` with translation 0: the sample is
    expressed in the object-centred frame, like GrabNet's frames (``trans_obj`` = 0). GRAB's personalised hand
    templates (``vtemp``) are not used (betas 0, as GrabNet decodes).

    Raises:
        DataError: missing folders or files, or a sequence without the expected keys (the message names the path).
    """
    from tqdm.auto import tqdm

    from ..hand.rotations import axis_angle_to_rotmat

    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}.")
    root = Path(os.fspath(root))
    _check_dir(root, "dataset")
    seq_root, mesh_dir = _raw_dirs(root)
    files = sorted(p for d in sorted(seq_root.glob("s*")) if d.is_dir() for p in d.glob("*.npz"))
    if not files:
        raise DataError(f"no sequence files under {seq_root}/s*/; {_RAW_LAYOUT}.")
    names, objs, params, rots, used = [], [], [], [], []
    for path in tqdm(files, desc=f"raw GRAB {split}", unit="sequence", disable=None if progress is None else not progress):
        obj = path.stem.split("_")[0]
        if raw_split_of(obj) != split:
            continue
        seq = _read_sequence(path)
        obj = str(seq.get("obj_name", obj))
        if raw_split_of(obj) != split:
            continue
        keep = select_frames(seq, selection)
        used.append(path)
        if len(keep) == 0:
            continue
        hp, op = seq["rhand"]["params"], seq["object"]["params"]
        p = np.zeros((len(keep), N_MANO), np.float32)
        p[:, 0:3] = np.asarray(hp["global_orient"], np.float32)[keep]
        p[:, 3:48] = np.asarray(hp["fullpose"], np.float32)[keep].reshape(len(keep), 45)
        p[:, 48:51] = np.asarray(hp["transl"], np.float32)[keep] - np.asarray(op["transl"], np.float32)[keep]
        params.append(p)
        rots.append(axis_angle_to_rotmat(np.asarray(op["global_orient"], np.float64)[keep]).astype(np.float32))
        sbj = str(seq.get("sbj_id", path.parent.name))
        names += [f"{split}/data/{sbj}/{path.stem}/{int(t)}.npz" for t in keep]
        objs += [obj] * len(keep)
    if not names:
        raise DataError(f"no raw GRAB frame of split '{split}' under {seq_root} passes the frame selection "
                        f"{selection} (objects of this split: {RAW_SPLIT_OBJECTS.get(split, 'all but val/test')}).")
    S = len(names)
    return GrabFrames(
        split=split, root=root, frame_names=tuple(names), obj_names=tuple(objs), params=np.concatenate(params),
        obj_rotmat=np.concatenate(rots), obj_transl=np.zeros((S, 3), np.float32), layout="raw", mesh_dir=mesh_dir,
        source_files=tuple(used), selection={"layout": "raw", **selection.__dict__},
    )


def grab_layout(root) -> str:
    """'grabnet' or 'raw': which GRAB layout the folder ``root`` holds (DataError naming both when neither)."""
    root = Path(os.fspath(root))
    _check_dir(root, "dataset")
    if any((root / s / f"grabnet_{s}.npz").is_file() for s in SPLITS):
        return "grabnet"
    if (root / "grab").is_dir():
        return "raw"
    raise DataError(f"{root} holds neither GRAB layout: {_LAYOUT}; or {_RAW_LAYOUT}.")


def load_grab(root=None, split: str = "train", *, selection: RawSelection = RawSelection(),
              progress: bool | None = None) -> GrabFrames:
    """GRAB frames of ``split`` from either layout (:func:`load_grab_split` or :func:`load_grab_raw`).

    ``root`` defaults to ``$CLICKDIFF_GRAB_DIR`` or the shared GrabNet-format subset (``paths.grab_dir()``).
    """
    root = _split_and_root(split, root, f"{_LAYOUT}; or {_RAW_LAYOUT}")
    if grab_layout(root) == "raw":
        return load_grab_raw(root, split, selection, progress=progress)
    return load_grab_split(root, split)
