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
"""
from __future__ import annotations

import io
import json
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ..constants import BETAS, GLOBAL_ORIENT, HAND_POSE, N_MANO, TRANSL
from ..errors import DataError, InputError
from ..hand.rotations import axis_angle_to_rotmat

__all__ = ["ArcticSequence", "read_sequence", "object_template", "object_vertices", "arctic_to_params",
           "ARCTIC_OBJECTS", "ARTICULATION_AXIS"]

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
