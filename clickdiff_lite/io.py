"""Files in and out: the official ClickDiff packed frame and click files.

=====================================  =============================================================================
``read_official`` / ``from_official``  the official release's packed frames -> :class:`~clickdiff_lite.data.GraspSamples`
``write_official`` / ``to_official``   GraspSamples -> packed frames (``.npy``, float32 (S, 22589))
``save_clicks`` / ``load_clicks``      clicks as JSON (object name or mesh path + SHA-256), the SCM npz beside them
=====================================  =============================================================================

**The official packed frame** (the release's ``grab_data/grab_demo.npy`` holds a dict whose ``data_dict`` is a
(7, 22589) tensor of such rows; the layout as the release's data loader and evaluation read it). One GRAB frame,
N = 2048 object points, point i first everywhere (point-major):

===============  ========  ==========================================================  ==============================
slice            size      the release stores                                          GraspSamples field
===============  ========  ==========================================================  ==============================
0:61             61        right MANO: rot 3 | pose 45 | trans 3 | betas 10            ``mano`` (the same layout)
61:6205          2048 x 3  object points, x y z interleaved: point i at 61+3i..63+3i   ``obj_points``
6205:8253        2048      raw distance (m) from each point to the nearest hand vertex ``contact_distance``
8253:18493       2048 x 5  SCM, row i = point i, columns thumb..pinky, **0 = touched**  ``scm = 1 - block``
18493:20541      2048      binary map, **0 = within 5 mm** of the hand                 ``binary = 1 - block``
20541:22589      2048      a second map in [0, 1], < 1 up to ~25 mm from contact       ``gaussian``, **as stored**
===============  ========  ==========================================================  ==============================

The SCM and the binary map are inverted at the boundary (ours: 1 = touched, design section 3); inverting a 0/1
value is exact. The last map is kept as stored: the release does not document it (it reads like one minus a smoothed
contact map, the opposite orientation of our GM, which is 1 at contact) and its evaluation does not use it; our GM
written into that slot is written as it is too. So ``to_official(from_official(v)) == v`` bit for bit (float32), and
``from_official(to_official(s))`` gives back every packed field of ``s`` exactly.

What the frame does not hold is rebuilt on read: ``hand_vertices`` / ``hand_joints`` through the hand layer (the
stand-in unless real MANO is configured: then they are not the release's MANO vertices), ``contact_heatmap`` from
the distance (:func:`clickdiff_lite.contact.contact_heatmap`), ``obj_normals`` estimated from the points
(:func:`clickdiff_lite.contact.clicks.point_normals`). ``meta["official"]`` says so.

**Click files** (:func:`save_clicks`): JSON ``{"format": "clickdiff_lite.clicks", "version": 1, "object": {"name",
"path", "sha256"}, "units", "clicks": [Click.to_dict(), ...], "scm_file"}``; the clicks' points are metres in the
object's frame (the centred mesh, as ``load_object(..., center=True)`` gives it). With an SCM, ``<stem>.scm.npz``
beside it holds ``scm`` (N, 5) uint8 (1 = touched, thumb..pinky), ``obj_points`` (N, 3) float32 and ``layout``.
"""
from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np
import torch

from ._io import atomic_save_npz, atomic_write, atomic_write_text
from .constants import FINGERS, N_FINGERS, N_MANO
from .contact.clicks import Click
from .errors import DataError, InputError

if TYPE_CHECKING:  # pragma: no cover
    from .data import GraspSamples

log = logging.getLogger(__name__)

__all__ = ["OFFICIAL_N", "OFFICIAL_LENGTH", "OFFICIAL_LAYOUT", "to_official", "from_official", "read_official",
           "write_official", "ClickFile", "save_clicks", "load_clicks", "CLICKS_FORMAT"]

#: Object points of one official GRAB frame, and the length of its packed vector.
OFFICIAL_N = 2048
OFFICIAL_LENGTH = N_MANO + OFFICIAL_N * (3 + 1 + N_FINGERS + 2)  # 22589
#: (start, stop) of each block of the packed vector (module docstring).
OFFICIAL_LAYOUT = {
    "mano": (0, N_MANO),
    "obj_points": (N_MANO, N_MANO + 3 * OFFICIAL_N),
    "contact_distance": (N_MANO + 3 * OFFICIAL_N, N_MANO + 4 * OFFICIAL_N),
    "scm_inverted": (N_MANO + 4 * OFFICIAL_N, N_MANO + 9 * OFFICIAL_N),
    "binary_inverted": (N_MANO + 9 * OFFICIAL_N, N_MANO + 10 * OFFICIAL_N),
    "gaussian": (N_MANO + 10 * OFFICIAL_N, OFFICIAL_LENGTH),
}
CLICKS_FORMAT = "clickdiff_lite.clicks"
CLICKS_VERSION = 1


# ------------------------------------------------------------------------------------------- official frames
def _block(v: np.ndarray, name: str) -> np.ndarray:
    a, b = OFFICIAL_LAYOUT[name]
    return v[:, a:b]


def to_official(samples) -> np.ndarray:
    """(S, 22589) float32: ``samples`` (a :class:`~clickdiff_lite.data.GraspSamples` with N = 2048) packed in the
    official layout (module docstring; SCM and binary map inverted, 0 = touched)."""
    n = samples.n_points
    if n != OFFICIAL_N:
        raise InputError(f"the official packed layout holds {OFFICIAL_N} object points per frame, these samples have "
                         f"N = {n}: load or resample them with n_points={OFFICIAL_N} "
                         f"(e.g. load_samples(..., n_points={OFFICIAL_N})).")
    s = len(samples)
    parts = [samples.mano, samples.obj_points.reshape(s, 3 * n), samples.contact_distance,
             1.0 - samples.scm.reshape(s, N_FINGERS * n), 1.0 - samples.binary, samples.gaussian]
    out = torch.cat([torch.as_tensor(p).float().reshape(s, -1) for p in parts], dim=1).numpy()
    assert out.shape == (s, OFFICIAL_LENGTH)
    return out


def _as_rows(array, what: str) -> np.ndarray:
    v = np.asarray(array.detach().cpu() if isinstance(array, torch.Tensor) else array)
    if v.ndim == 1:
        v = v[None]
    if v.ndim != 2 or v.shape[1] != OFFICIAL_LENGTH:
        got = v.shape[-1] if v.ndim >= 1 else 0
        raise InputError(f"{what} must hold official ClickDiff frames, vectors of length {OFFICIAL_LENGTH} (61 MANO | "
                         f"2048 x 3 points | 2048 distances | 2048 x 5 SCM | 2 x 2048 maps), as (22589,) or "
                         f"(S, 22589); got shape {v.shape} (length {got}). An ARCTIC or resampled frame has another "
                         "length: only the GRAB layout of the release is read.")
    if not np.issubdtype(v.dtype, np.number):
        raise InputError(f"{what} must be numeric, got dtype {v.dtype}.")
    return v.astype(np.float32, copy=False)


def from_official(array, *, hand=None, names: Optional[Sequence[str]] = None, split: str = "official",
                  source: str = "official") -> "GraspSamples":
    """:class:`~clickdiff_lite.data.GraspSamples` from packed official frames: ``array`` (22589,) or (S, 22589)
    (numpy or torch; converted to float32). ``hand``: the hand layer for ``hand_vertices`` / ``hand_joints``
    (default :func:`clickdiff_lite.hand.load_hand`, right); ``names``: the S object names (default
    ``"official_<i>"``). A vector of another length is an :class:`InputError` naming it."""
    from .contact import contact_heatmap
    from .contact.clicks import point_normals
    from .data import GraspSamples

    v = _as_rows(array, "the official array")
    s = len(v)
    names = [f"official_{i}" for i in range(s)] if names is None else [str(x) for x in names]
    if len(names) != s:
        raise InputError(f"names must give one object name per frame ({s}), got {len(names)}.")
    if not np.isfinite(v).all():
        rows = np.flatnonzero(~np.isfinite(v).all(1))
        raise InputError(f"the official array has non-finite values in frame(s) {rows[:5].tolist()}: a packed frame "
                         "holds finite numbers only.")
    for block in ("scm_inverted", "binary_inverted"):
        b = _block(v, block)
        if not ((b == 0) | (b == 1)).all():
            rows = np.flatnonzero(~((b == 0) | (b == 1)).all(1))
            raise InputError(f"the official array's {block} block [{OFFICIAL_LAYOUT[block][0]}:"
                             f"{OFFICIAL_LAYOUT[block][1]}] must hold 0 / 1 only (0 = touched), frame(s) "
                             f"{rows[:5].tolist()} do not: is it a packed GRAB frame of the release?")
    t = torch.from_numpy(np.ascontiguousarray(v))
    mano = _block(t, "mano").clone()
    pts = _block(t, "obj_points").reshape(s, OFFICIAL_N, 3).clone()
    dist = _block(t, "contact_distance").clone()
    if hand is None:
        from .hand import load_hand

        hand = load_hand()
    with torch.no_grad():
        out = hand(mano)
    normals = torch.from_numpy(np.stack([point_normals(p) for p in pts.numpy()]))
    meta = {"official": {"layout": {k: list(ab) for k, ab in OFFICIAL_LAYOUT.items()},
                         "rebuilt": "hand_vertices / hand_joints (this hand layer: "
                                    + ("stand-in, not MANO" if getattr(hand, "is_standin", False) else "MANO")
                                    + "), contact_heatmap (from the distance), obj_normals (estimated from the points)",
                         "gaussian": "the release's last map, as stored (not inverted)"}}
    return GraspSamples(
        obj_points=pts, obj_normals=normals, mano=mano, hand_vertices=out.vertices.float(),
        hand_joints=out.joints.float(), contact_distance=dist, contact_heatmap=contact_heatmap(dist).float(),
        binary=1.0 - _block(t, "binary_inverted"), gaussian=_block(t, "gaussian").clone(),
        scm=1.0 - _block(t, "scm_inverted").reshape(s, OFFICIAL_N, N_FINGERS), object_names=names, split=split,
        source=source, meta=meta)


def read_official(path_or_array, *, hand=None, names: Optional[Sequence[str]] = None,
                  allow_pickle: bool = False) -> "GraspSamples":
    """The official release's packed frames as :class:`~clickdiff_lite.data.GraspSamples` (:func:`from_official`).

    ``path_or_array``: an array (22589,) / (S, 22589), or a ``.npy`` file holding one (what :func:`write_official`
    writes), or the release's own ``grab_demo.npy`` (a pickled dict: its ``data_dict`` rows, object names from its
    ``frame_names``); reading a pickle runs code from the file, so it needs ``allow_pickle=True`` (only for a file you
    trust). Errors: :class:`DataError` for a missing or unreadable file, :class:`InputError` for a wrong length.
    """
    if not isinstance(path_or_array, (str, os.PathLike)):
        return from_official(path_or_array, hand=hand, names=names)
    path = Path(path_or_array).expanduser()
    if not path.is_file():
        raise DataError(f"official frames file {path} does not exist: give a .npy file of (S, {OFFICIAL_LENGTH}) "
                        "rows (e.g. the release's grab_data/grab_demo.npy) or an array.")
    try:
        obj = np.load(path, allow_pickle=allow_pickle)
    except ValueError as e:
        if not allow_pickle and "pickle" in str(e).lower():
            raise InputError(f"{path} holds pickled objects (the release's grab_demo.npy is a pickled dict): pass "
                             "allow_pickle=True to read it, only for a file you trust (unpickling runs code).") from None
        raise DataError(f"{path} could not be read as a .npy file ({e}).") from None
    except OSError as e:
        raise DataError(f"{path} could not be read as a .npy file ({e}).") from None
    if obj.dtype == object and obj.shape == ():
        obj = obj.item()
    if isinstance(obj, dict):
        if "data_dict" not in obj:
            raise InputError(f"{path} holds a dict without 'data_dict' (keys {sorted(obj)}): the release's "
                             "grab_demo.npy keeps its packed rows there.")
        if names is None and "frame_names" in obj:
            names = [_frame_object(str(f)) for f in obj["frame_names"]]
        obj = obj["data_dict"]
    return from_official(obj, hand=hand, names=names, split="official", source=str(path))


def _frame_object(frame: str) -> str:
    """'test/data/s4/mug_drink_2/228.npz' -> 'mug' (GRAB sequence names start with the object name)."""
    parts = frame.replace("\\", "/").split("/")
    seq = parts[-2] if len(parts) >= 2 else parts[-1]
    return seq.split("_")[0]


def write_official(samples, path) -> Path:
    """Write ``samples`` (N = 2048) as an official packed array: a ``.npy`` file of float32 (S, 22589)
    (:func:`to_official`), atomically; :func:`read_official` reads it back. Returns the path."""
    rows = to_official(samples)
    return atomic_write(Path(path), lambda f: np.save(f, rows, allow_pickle=False))


# ------------------------------------------------------------------------------------------- click files
@dataclass
class ClickFile:
    """A clicks file read back (:func:`load_clicks`): the clicks and the object they were made on.

    ``clicks``: :class:`~clickdiff_lite.contact.Click` list (points in metres, object frame); ``object``: the
    library name or the mesh file path recorded; ``name``: the object's name; ``sha256``: of the mesh file (None for
    a library object); ``scm`` (N, 5) float32 (1 = touched) and ``obj_points`` (N, 3) float32 from the npz beside it
    (None without one); ``path``: the JSON file; ``meta``: the file's other fields.
    """

    clicks: list
    object: str
    name: str
    sha256: Optional[str] = None
    scm: Optional[np.ndarray] = None
    obj_points: Optional[np.ndarray] = None
    path: Optional[Path] = None
    meta: dict = field(default_factory=dict)

    def object_matches(self, mesh_or_path) -> Optional[bool]:
        """Whether a mesh file (or a mesh loaded from one) is the file the clicks were made on (same SHA-256);
        None when that cannot be told (a library object, or no hash recorded)."""
        from .objects.io import file_sha256

        src = mesh_or_path.metadata.get("source") if hasattr(mesh_or_path, "metadata") else mesh_or_path
        if self.sha256 is None or src is None or not Path(os.fspath(src)).is_file():
            return None
        return file_sha256(src) == self.sha256


def _object_ref(obj) -> dict:
    """{"name", "path", "sha256"} of a library name, a mesh file path, or a mesh loaded by ``load_object``."""
    from .objects.io import file_sha256

    if hasattr(obj, "metadata"):  # a mesh: its file, else its name ("unnamed" for a mesh made in memory)
        name = str(obj.metadata.get("name") or "unnamed")
        src = obj.metadata.get("source")
        obj = src if src and Path(str(src)).is_file() else name
    if not isinstance(obj, (str, os.PathLike)) or not os.fspath(obj).strip():
        raise InputError(f"the clicks' object must be a library name (e.g. 'mug'), a mesh file path or a mesh from "
                         f"clickdiff_lite.objects.load_object, got {obj!r}.")
    p = Path(os.fspath(obj)).expanduser()
    if p.is_file():
        return {"name": p.stem, "path": str(p.resolve()), "sha256": file_sha256(p)}
    return {"name": os.fspath(obj), "path": None, "sha256": None}


def _scm_path(path: Path) -> Path:
    return path.with_name(path.stem + ".scm.npz")


def save_clicks(path, clicks, obj, *, scm=None, obj_points=None) -> Path:
    """Write ``clicks`` (anything :meth:`Click.coerce` takes; tuples with a point index need ``obj_points``) made on
    ``obj`` (a library name, a mesh file, or a mesh from ``load_object``) as JSON at ``path`` (module docstring),
    atomically. With ``scm`` (N, 5) (1 = touched), also ``<stem>.scm.npz`` beside it (with ``obj_points`` when
    given). Returns the JSON path; :func:`load_clicks` reads it back (the same :class:`Click` objects)."""
    path = Path(path)
    cs = [Click.coerce(c, obj_points, k=k) for k, c in enumerate(clicks)]
    doc = {"format": CLICKS_FORMAT, "version": CLICKS_VERSION, "object": _object_ref(obj),
           "units": "metres, the object's frame (its mesh centred on its centroid: load_object(..., center=True))",
           "fingers": list(FINGERS), "clicks": [c.to_dict() for c in cs], "scm_file": None}
    if scm is not None:
        s = np.asarray(scm.detach().cpu() if isinstance(scm, torch.Tensor) else scm)
        if s.ndim != 2 or s.shape[1] != N_FINGERS or not np.isin(s, (0, 1)).all():
            raise InputError(f"scm must be (N, 5) with values 0 / 1 (1 = touched), got shape {s.shape}.")
        arrays = {"scm": s.astype(np.uint8), "layout": np.array("scm (N, 5) uint8, 1 = touched, columns "
                                                                  + " ".join(FINGERS) + "; obj_points (N, 3) m")}
        if obj_points is not None:
            p = np.asarray(obj_points.detach().cpu() if isinstance(obj_points, torch.Tensor) else obj_points)
            if p.shape != (len(s), 3):
                raise InputError(f"obj_points must be (N, 3) with the SCM's N = {len(s)}, got shape {p.shape}.")
            arrays["obj_points"] = p.astype(np.float32)
        atomic_save_npz(_scm_path(path), **arrays)
        doc["scm_file"] = _scm_path(path).name
    return atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


def load_clicks(path) -> ClickFile:
    """Read a clicks file written by :func:`save_clicks` (and its SCM npz, when it names one). Errors name the
    file and what is wrong: :class:`DataError` (missing, not JSON), :class:`InputError` (another format, a bad
    click)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise DataError(f"clicks file {path} does not exist: write one with clickdiff_lite.io.save_clicks(path, "
                        "clicks, object) or the click widget's Save button.")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"clicks file {path} is not readable JSON ({e}).") from None
    if not isinstance(doc, dict) or doc.get("format") != CLICKS_FORMAT:
        raise InputError(f"{path} is not a clickdiff_lite clicks file (expected \"format\": \"{CLICKS_FORMAT}\", got "
                         f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}).")
    if int(doc.get("version", 0)) > CLICKS_VERSION:
        raise InputError(f"{path} is a version {doc['version']} clicks file; this clickdiff_lite reads version "
                         f"{CLICKS_VERSION}: update clickdiff_lite.")
    if not isinstance(doc.get("clicks"), list):
        raise InputError(f"{path}: 'clicks' must be a list of clicks, got {type(doc.get('clicks')).__name__}.")
    try:
        clicks = [Click.from_dict(d, k=k) for k, d in enumerate(doc["clicks"])]
    except InputError as e:
        raise InputError(f"{path}: {e}") from None
    ref = doc.get("object") or {}
    obj = ref.get("path") or ref.get("name")
    if not obj:
        raise InputError(f"{path} names no object ('object': {{'name' or 'path'}}): re-save it with save_clicks.")
    scm = pts = None
    if doc.get("scm_file"):
        npz = path.with_name(doc["scm_file"])
        if not npz.is_file():
            raise DataError(f"{path} names its SCM file {npz}, which does not exist: keep the two files together.")
        with np.load(npz, allow_pickle=False) as z:
            scm = z["scm"].astype(np.float32)
            pts = z["obj_points"] if "obj_points" in z.files else None
    meta = {k: v for k, v in doc.items() if k not in ("clicks", "object")}
    return ClickFile(clicks=clicks, object=str(obj), name=str(ref.get("name") or Path(str(obj)).stem),
                     sha256=ref.get("sha256"), scm=scm, obj_points=pts, path=path, meta=meta)
