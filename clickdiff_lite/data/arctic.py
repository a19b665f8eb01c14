"""ARCTIC raw sequences (paper Sec. 5, the bimanual experiments), read into this package's conventions.

ARCTIC's layout (its ``docs/data/data_doc.md`` and ``common/object_tensors.py``, read from its code; the licensed data
is not here, so point ``CLICKDIFF_ARCTIC_DIR`` at your ``arctic_data/data`` folder)::

    <root>/raw_seqs/<subject>/<seq>.mano.npy     dict: right / left -> {rot (T,3), pose (T,45), trans (T,3) m,
                                                  shape (10,) or (T,10), fitting_err (T,)}
    <root>/raw_seqs/<subject>/<seq>.object.npy   (T, 7): articulation (rad) | rotation axis-angle (3) |
                                                  translation (3) in MILLIMETRES
    <root>/meta/object_vtemplates/<obj>/mesh.obj  the template, vertices in MILLIMETRES
    <root>/meta/object_vtemplates/<obj>/parts.json  one 0/1 label per mesh.obj vertex

Conventions converted here:

* **Hands**: ARCTIC poses MANO with ``flat_hand_mean=False`` (its 45 finger values are relative to the model file's
  ``hands_mean``); ours is ``flat_hand_mean=True`` (absolute). So our pose = ARCTIC's pose + ``hands_mean`` (of the
  hand model the parameters will be used with: ``HandModel.hands_mean``); global rotation, translation (metres in
  both) and betas carry over. Our layout: ``[global_orient 3 | hand_pose 45 | transl 3 | betas 10]`` (61).
* **Object**: the translation and the template are divided by 1000 (metres). A template vertex v of the articulated
  part (``parts.json + 1 == 1``, ARCTIC's ``parts_ids``) is first rotated about the canonical axis (0, 0, -1) by the
  articulation angle; then every vertex by the global rotation ``R(obj_rot)`` (active, column vectors:
  ``R @ v``), then translated: ``x = R (A v) + t``. The object "root" of ARCTIC's metrics is the centroid of the
  other part (``parts_ids == 2``).

The ``.npy`` files of dicts are pickles: they are read with a restricted unpickler that builds numpy arrays and
plain containers only (a crafted file cannot run code; :class:`~clickdiff_lite.errors.DataError` names it).

**Two-handed samples** (``load_samples("arctic", split, n_points=600, root=...)``, :func:`arctic_records` feeding
:mod:`clickdiff_lite.data.bimanual`):

* *Split by subject* (:data:`SUBJECT_SPLIT`): test = s10, train = s01, s02, s04-s09 (the split generation papers use,
  e.g. Text2HOI; ClickDiff's own ARCTIC split is not published). s03 is absent from the public release (ARCTIC keeps
  it for its leaderboard). There is no validation subject: ``subjects=`` picks any subjects for any split.
* *Frames* (:class:`ArcticSelection`): every ``frame_step``-th frame of a sequence in which one or both hands touch
  the object (``hands="any"``; "both", "right", "left" are stricter): a hand touches when one of its vertices lies
  within ``contact_tol`` (5 mm) of a dense seeded surface sample of the posed object (``dense_points``); at most
  ``max_per_sequence`` frames per sequence, evenly spaced among the kept ones.
* *Object frame*: each kept frame is re-expressed in the object's canonical frame (the template's axes, articulated
  part at the frame's angle), centred on the area-weighted surface centroid ``c(a)`` of the mesh at that angle:
  ``x_obj = R^T (x_world - t) - c(a)``; both hands' parameters move with it
  (:func:`clickdiff_lite.data.bimanual.transform_params`, through each side's own hand model).
"""
from __future__ import annotations

import io
import json
import pickle
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ..constants import BETAS, GLOBAL_ORIENT, HAND_POSE, N_MANO, TRANSL
from ..errors import DataError, InputError
from ..hand.rotations import axis_angle_to_rotmat

__all__ = ["ArcticSequence", "read_sequence", "object_template", "object_vertices", "arctic_to_params",
           "ARCTIC_OBJECTS", "ARTICULATION_AXIS", "SUBJECT_SPLIT", "ArcticSelection", "arctic_shape",
           "list_sequences", "arctic_records"]

#: The 11 ARCTIC objects (``common/object_tensors.py``).
ARCTIC_OBJECTS = ("capsulemachine", "box", "ketchup", "laptop", "microwave", "mixer", "notebook", "espressomachine",
                  "waffleiron", "scissors", "phone")
#: The canonical axis the articulated part turns about (ARCTIC ``object_tensors.py``).
ARTICULATION_AXIS = (0.0, 0.0, -1.0)
_MM = 1e-3


@dataclass
class ArcticSequence:
    """One ARCTIC sequence in our conventions. ``right`` / ``left`` (T, 61) MANO parameters in our layout
    (absolute finger pose, metres); ``articulation`` (T,) radians; ``obj_rot`` (T, 3) axis-angle; ``obj_trans``
    (T, 3) metres; ``object_name``; ``seq_path`` ("s01/box_grab_01"); ``fitting_err`` per hand (T,)."""

    right: np.ndarray
    left: np.ndarray
    articulation: np.ndarray
    obj_rot: np.ndarray
    obj_trans: np.ndarray
    object_name: str
    seq_path: str
    fitting_err: dict

    @property
    def n_frames(self) -> int:
        return int(self.articulation.shape[0])


# ------------------------------------------------------------------------------------------- safe reading
class _NumpyOnlyUnpickler(pickle.Unpickler):
    """Builds numpy arrays, dtypes and plain containers; anything else (os.system, ...) is refused."""

    _ALLOWED = {("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
                ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "scalar"),
                ("numpy._core.multiarray", "scalar"), ("builtins", "dict"), ("builtins", "list"),
                ("builtins", "tuple"), ("collections", "OrderedDict")}

    def find_class(self, module, name):
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def _load_npy(path: Path):
    """A ``.npy`` file: a plain array as it is, an object array (ARCTIC's dicts) through the restricted unpickler."""
    if not path.is_file():
        raise DataError(f"missing ARCTIC file {path}; expected ARCTIC's raw layout <root>/raw_seqs/<subject>/<seq>."
                        "{mano,object}.npy (set CLICKDIFF_ARCTIC_DIR to the arctic_data/data folder).")
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                           np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = read_header(fh)
            if not dtype.hasobject:
                fh.seek(0)
                return np.load(fh, allow_pickle=False)
            obj = _NumpyOnlyUnpickler(io.BytesIO(fh.read())).load()
    except DataError:
        raise
    except Exception as e:  # noqa: BLE001 - any failure is a bad file
        raise DataError(f"{path} is not a readable ARCTIC .npy file ({e}).") from e
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
        obj = obj.item()
    return obj


def _field(d: dict, key: str, path: Path, where: str):
    if not isinstance(d, dict) or key not in d:
        have = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise DataError(f"{path}: {where} has no '{key}' (has {have}); expected ARCTIC's .mano.npy layout "
                        "(right / left -> rot, pose, trans, shape).")
    return np.asarray(d[key], dtype=np.float64)


# ------------------------------------------------------------------------------------------- conversions
def arctic_to_params(rot, pose, trans, shape, hands_mean) -> np.ndarray:
    """ARCTIC hand parameters -> ours (T, 61): ``[rot | pose + hands_mean | trans | betas]``.

    rot (T, 3) axis-angle, pose (T, 45) relative to ``hands_mean`` (ARCTIC's ``flat_hand_mean=False``), trans (T, 3)
    metres, shape (10,) or (T, 10) betas; hands_mean (45,) of the hand model the result is used with
    (``HandModel.hands_mean``). Our hand layer (``flat_hand_mean=True``) then gives the same hand.
    """
    rot, pose, trans = (np.asarray(x, dtype=np.float64) for x in (rot, pose, trans))
    T = rot.shape[0]
    hm = np.asarray(hands_mean, dtype=np.float64).reshape(-1)
    if rot.shape != (T, 3) or pose.shape != (T, 45) or trans.shape != (T, 3) or hm.shape != (45,):
        raise InputError(f"expected rot (T,3), pose (T,45), trans (T,3), hands_mean (45,); got {rot.shape}, "
                         f"{pose.shape}, {trans.shape}, {hm.shape}.")
    betas = np.asarray(shape, dtype=np.float64)
    if betas.shape not in ((10,), (T, 10)):
        raise InputError(f"shape (betas) must be (10,) or (T, 10) = ({T}, 10), got {betas.shape}.")
    out = np.zeros((T, N_MANO))
    out[:, GLOBAL_ORIENT], out[:, HAND_POSE], out[:, TRANSL], out[:, BETAS] = rot, pose + hm, trans, betas  # (10,) broadcasts
    return out


def object_template(root, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The template of ARCTIC object ``name``: vertices (V, 3) **metres**, faces (F, 3), parts_ids (V,) in {1, 2}
    (ARCTIC's ``parts.json + 1``: 1 = the articulated part). Raises DataError naming a missing or bad file."""
    folder = Path(root) / "meta" / "object_vtemplates" / str(name)
    mesh_path, parts_path = folder / "mesh.obj", folder / "parts.json"
    for p in (mesh_path, parts_path):
        if not p.is_file():
            raise DataError(f"missing {p}; ARCTIC's object templates live in <root>/meta/object_vtemplates/<object>/"
                            f"(mesh.obj, parts.json); objects: {', '.join(ARCTIC_OBJECTS)}.")
    verts, faces = [], []
    for line in mesh_path.read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            faces.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    v = np.asarray(verts, dtype=np.float64) * _MM
    parts = np.asarray(json.loads(parts_path.read_text()), dtype=np.int64).reshape(-1)
    if len(v) == 0 or parts.shape[0] != len(v) or not np.isin(parts, (0, 1)).all():
        raise DataError(f"{parts_path}: expected one 0/1 label per vertex of {mesh_path} ({len(v)}), got "
                        f"{parts.shape[0]} labels with values {sorted(set(parts.tolist()))[:5]}.")
    return v, np.asarray(faces, dtype=np.int64).reshape(-1, 3), parts + 1


def object_vertices(root, name: str, articulation, obj_rot, obj_trans, *, template=None) -> np.ndarray:
    """Posed object vertices (T, V, 3) metres: the articulated part (parts_ids == 1) turned about (0, 0, -1) by
    ``articulation`` (T,) rad, then all rotated by ``obj_rot`` (T, 3) axis-angle and moved by ``obj_trans`` (T, 3)
    metres (module docstring). ``template``: an :func:`object_template` result (read from ``root`` when None)."""
    v, _, parts = template if template is not None else object_template(root, name)
    a = np.asarray(articulation, dtype=np.float64).reshape(-1)
    rot = np.asarray(obj_rot, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(obj_trans, dtype=np.float64).reshape(-1, 3)
    if not (len(a) == len(rot) == len(t)):
        raise InputError(f"articulation, obj_rot and obj_trans need the same number of frames, got {len(a)}, "
                         f"{len(rot)}, {len(t)}.")
    A = axis_angle_to_rotmat(a[:, None] * np.asarray(ARTICULATION_AXIS)[None])      # (T, 3, 3)
    R = axis_angle_to_rotmat(rot)
    moving = parts == 1
    local = np.broadcast_to(v, (len(a),) + v.shape).copy()
    local[:, moving] = np.einsum("tij,vj->tvi", A, v[moving])
    return np.einsum("tij,tvj->tvi", R, local) + t[:, None]


def read_sequence(root, seq_path: str, *, hands_mean: Optional[dict] = None) -> ArcticSequence:
    """Read ``<root>/raw_seqs/<seq_path>.{mano,object}.npy`` (``seq_path`` like "s01/box_grab_01") into
    :class:`ArcticSequence`. ``hands_mean``: {"right": (45,), "left": (45,)} of the hand models the parameters will
    be used with (default: ``load_hand(side).hands_mean``, i.e. ``$CLICKDIFF_MANO_DIR`` or the stand-in)."""
    root = Path(root)
    base = root / "raw_seqs" / seq_path
    mano_path, obj_path = base.with_name(base.name + ".mano.npy"), base.with_name(base.name + ".object.npy")
    mano = _load_npy(mano_path)
    obj = np.asarray(_load_npy(obj_path), dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 7:
        raise DataError(f"{obj_path}: expected a (T, 7) array (articulation | rotation | translation mm), got "
                        f"{obj.shape}.")
    if hands_mean is None:
        from ..hand import load_hand

        hands_mean = {s: load_hand(s).hands_mean for s in ("right", "left")}
    params, err = {}, {}
    for side in ("right", "left"):
        d = mano.get(side) if isinstance(mano, dict) else None
        if d is None:
            raise DataError(f"{mano_path}: no '{side}' hand (keys {sorted(mano) if isinstance(mano, dict) else '?'})")
        rot, pose, trans = (_field(d, k, mano_path, side) for k in ("rot", "pose", "trans"))
        if not (len(rot) == len(pose) == len(trans) == len(obj)):
            raise DataError(f"{mano_path}: the {side} hand has {len(rot)} / {len(pose)} / {len(trans)} frames and "
                            f"{obj_path} {len(obj)}; they must match.")
        params[side] = arctic_to_params(rot, pose, trans, _field(d, "shape", mano_path, side), hands_mean[side])
        err[side] = np.asarray(d.get("fitting_err", np.zeros(len(obj))), dtype=np.float64)
    name = Path(seq_path).name.split("_")[0]
    return ArcticSequence(right=params["right"], left=params["left"], articulation=obj[:, 0],
                          obj_rot=obj[:, 1:4], obj_trans=obj[:, 4:7] * _MM, object_name=name,
                          seq_path=str(seq_path), fitting_err=err)


# ------------------------------------------------------------------------------------------- two-handed samples
#: Subjects of each split (module docstring). s03 is withheld by ARCTIC; there is no validation subject.
SUBJECT_SPLIT = {"train": ("s01", "s02", "s04", "s05", "s06", "s07", "s08", "s09"), "val": (), "test": ("s10",)}


@dataclass(frozen=True)
class ArcticSelection:
    """Which ARCTIC frames become two-handed samples (module docstring).

    Attributes:
        frame_step: every this many frames of a sequence are considered.
        hands: "any" (one or both hands touch), "both", "right" or "left" (that hand touches; the other may too).
        contact_tol: a hand touches when one of its vertices is within this (m) of the object's dense sample.
        dense_points: surface points of that sample (seeded, area-weighted, moved with the articulation).
        max_per_sequence: cap of kept frames per sequence (evenly spaced among them), None = no cap.
    """

    frame_step: int = 10
    hands: str = "any"
    contact_tol: float = 0.005
    dense_points: int = 4096
    max_per_sequence: Optional[int] = None

    def __post_init__(self):
        if self.hands not in ("any", "both", "right", "left"):
            raise InputError(f"ArcticSelection.hands must be 'any', 'both', 'right' or 'left', got {self.hands!r}.")
        if int(self.frame_step) < 1 or not self.contact_tol > 0 or int(self.dense_points) < 1:
            raise InputError(f"ArcticSelection needs frame_step >= 1, contact_tol > 0 (m), dense_points >= 1; got "
                             f"{self.frame_step}, {self.contact_tol}, {self.dense_points}.")


def arctic_shape(root, name: str, *, template=None):
    """ARCTIC object ``name`` as an :class:`~clickdiff_lite.objects.articulated.ArticulatedMesh` (metres): the
    articulated part (parts_ids 1) turns about the axis (0, 0, -1) through the template origin, as in
    :func:`object_vertices`; any angle is accepted (ARCTIC's angles are whatever the capture measured)."""
    from ..objects.articulated import ArticulatedMesh

    v, f, parts = template if template is not None else object_template(root, name)
    return ArticulatedMesh(str(name), v, f, parts, (0.0, 0.0, 0.0), ARTICULATION_AXIS, (-4 * np.pi, 4 * np.pi),
                           f"ARCTIC {name}", "arctic")


def _arctic_root(root) -> Path:
    if root is None:
        from ..paths import arctic_dir

        root = arctic_dir()
        if root is None:
            raise DataError("no ARCTIC folder: set CLICKDIFF_ARCTIC_DIR to your arctic_data/data folder (it holds "
                            "raw_seqs/ and meta/) or pass root=...; ARCTIC is licensed and never downloaded here.")
    root = Path(root).expanduser()
    if not (root / "raw_seqs").is_dir():
        raise DataError(f"{root} has no raw_seqs/ folder; expected ARCTIC's layout <root>/raw_seqs/<subject>/<seq>."
                        "{mano,object}.npy and <root>/meta/object_vtemplates/<object>/ (the arctic_data/data folder).")
    return root


def list_sequences(root, subjects) -> list[str]:
    """``"<subject>/<seq>"`` of every ``.mano.npy`` under ``<root>/raw_seqs/<subject>/`` (sorted)."""
    root = Path(root)
    out = []
    for s in subjects:
        folder = root / "raw_seqs" / s
        if folder.is_dir():
            out += [f"{s}/{p.name[:-len('.mano.npy')]}" for p in sorted(folder.glob("*.mano.npy"))]
    return out


def arctic_records(split: str, root=None, *, selection: ArcticSelection = ArcticSelection(), subjects=None,
                   hands=None, progress: Optional[bool] = None):
    """The ARCTIC frames of ``split`` as :class:`~clickdiff_lite.data.bimanual.BimanualRecords` (module docstring):
    both hands' parameters (S, 2, 61) in the object frame of each kept frame, its articulation, the object name,
    frame names ``"<subject>/<seq>/<frame>"``. ``subjects`` overrides :data:`SUBJECT_SPLIT`; ``hands`` = (right,
    left) hand models (default ``load_hand``)."""
    import hashlib

    import torch
    from tqdm.auto import tqdm

    from ..contact import contact_distance
    from .bimanual import BimanualRecords, posed_points, surface_barycentric, transform_params, wrist_rest

    if split not in SUBJECT_SPLIT:
        raise InputError(f"split must be one of {tuple(SUBJECT_SPLIT)}, got {split!r}.")
    subs = tuple(subjects) if subjects is not None else SUBJECT_SPLIT[split]
    if not subs:
        raise InputError(f"the ARCTIC subject split has no '{split}' subjects (train = {SUBJECT_SPLIT['train']}, "
                         f"test = {SUBJECT_SPLIT['test']}; s03 is not public): use 'train' or 'test', or pass "
                         "subjects=(...) to choose them.")
    root = _arctic_root(root)
    seqs = list_sequences(root, subs)
    if not seqs:
        raise DataError(f"no ARCTIC sequences of subjects {subs} under {root / 'raw_seqs'} (expected "
                        f"<subject>/<seq>.mano.npy and .object.npy; s03 is not in the public release).")
    if hands is None:
        from ..hand import load_hand

        hands = (load_hand("right"), load_hand("left"))
    hm = {"right": hands[0].hands_mean, "left": hands[1].hands_mean}
    shapes, dense, h = {}, {}, hashlib.sha1()
    names, obj_names, angles, params, touching = [], [], [], [], []
    for seq_path in tqdm(seqs, desc=f"ARCTIC {split}", unit="sequence", disable=None if progress is None else not progress):
        seq = read_sequence(root, seq_path, hands_mean=hm)
        base = root / "raw_seqs" / seq_path
        for suffix in (".mano.npy", ".object.npy"):
            h.update(hashlib.sha1(base.with_name(base.name + suffix).read_bytes()).hexdigest().encode())
        name = seq.object_name
        if name not in shapes:
            shapes[name] = arctic_shape(root, name)
            tpl = root / "meta" / "object_vtemplates" / name
            for f in ("mesh.obj", "parts.json"):
                h.update(hashlib.sha1((tpl / f).read_bytes()).hexdigest().encode())
            dense[name] = surface_barycentric(shapes[name].faces, shapes[name].base_vertices,
                                              int(selection.dense_points), 0)
        shape = shapes[name]
        idx = np.arange(0, seq.n_frames, int(selection.frame_step))
        R = axis_angle_to_rotmat(seq.obj_rot[idx])                                      # (k, 3, 3)
        c = np.stack([shape.centroid(float(a)) for a in seq.articulation[idx]])          # (k, 3)
        Q = torch.as_tensor(np.transpose(R, (0, 2, 1)), dtype=torch.float32)
        shift = torch.as_tensor(-np.einsum("kji,kj->ki", R, seq.obj_trans[idx]) - c, dtype=torch.float32)
        local, touch = [], []
        pts = torch.as_tensor(np.stack([posed_points(shape.vertices(float(a)), shape.faces, *dense[name])[0]
                                        for a in seq.articulation[idx]]), dtype=torch.float32)
        with torch.no_grad():
            for side, hand in zip(("right", "left"), hands):
                world = torch.as_tensor(getattr(seq, side)[idx], dtype=torch.float32)
                p = transform_params(world, Q, shift, wrist_rest(hand, world[:, BETAS]))
                local.append(p.numpy())
                touch.append((contact_distance(pts, hand(p).vertices.float()).amin(1) < selection.contact_tol).numpy())
        right, left = touch
        keep = {"any": right | left, "both": right & left, "right": right, "left": left}[selection.hands]
        k_idx = np.nonzero(keep)[0]
        if selection.max_per_sequence is not None and len(k_idx) > selection.max_per_sequence:
            k_idx = k_idx[np.linspace(0, len(k_idx) - 1, int(selection.max_per_sequence)).round().astype(int)]
        if len(k_idx) == 0:
            continue
        params.append(np.stack([local[0][k_idx], local[1][k_idx]], 1))
        angles.append(seq.articulation[idx][k_idx])
        touching += np.stack([right[k_idx], left[k_idx]], 1).tolist()
        obj_names += [name] * len(k_idx)
        names += [f"{seq_path}/{int(t)}" for t in idx[k_idx]]
    if not names:
        raise DataError(f"no frame of the ARCTIC '{split}' sequences ({len(seqs)} under {root / 'raw_seqs'}, subjects "
                        f"{subs}) passes the frame selection {selection} (no hand within {selection.contact_tol} m of "
                        "the object): check the units (object translation in mm, hands in m) or loosen the selection.")
    h.update(json.dumps({"selection": asdict(selection), "subjects": subs}, sort_keys=True).encode())
    return BimanualRecords(
        source="arctic", split=split, object_names=obj_names, articulation=np.concatenate(angles),
        params=np.concatenate(params).astype(np.float32), shape=lambda n: shapes[n], data_key=h.hexdigest(),
        meta={"root": str(root), "frame_names": names, "subjects": list(subs), "selection": asdict(selection),
              "sequences": seqs, "hands_touching": touching})
