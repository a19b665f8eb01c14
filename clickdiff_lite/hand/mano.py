"""The hand layer: real MANO when the user has it, else the built-in stand-in, both through ``smplx.MANO``.

``load_hand(side, model_dir, device) -> HandModel``; ``HandModel(params (B, 61)) -> HandOutput(vertices (B, 778, 3),
joints (B, 21, 3))``, metres. Parameter layout (the official ClickDiff layout, :mod:`clickdiff_lite.constants`): global_orient axis-angle (3) | hand_pose
axis-angle (45, full, ``flat_hand_mean=True``: zero = flat hand) | transl (3) | betas (10). smplx rotates about the
shaped wrist joint and adds ``transl`` afterwards. Joints: smplx's 16 followed by the tip vertices
``constants.TIP_VERTEX_IDS`` (thumb, index, middle, ring, pinky).
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import pickle
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from ..constants import BETAS, GLOBAL_ORIENT, HAND_POSE, MANO_PARENTS, N_FACES, N_MANO, N_VERTS, TIP_VERTEX_IDS, TRANSL
from ..errors import InputError, ModelFileError
from .meshtools import boundary_loops, fan_close
from .parts import labels_from_weights

log = logging.getLogger(__name__)

_FILES = {"right": "MANO_RIGHT.pkl", "left": "MANO_LEFT.pkl"}
#: keys smplx.MANO reads from the pickle and the shapes we require
_EXPECTED = {
    "v_template": (N_VERTS, 3),
    "f": (N_FACES, 3),
    "J_regressor": (16, N_VERTS),
    "weights": (N_VERTS, 16),
    "kintree_table": (2, 16),
    "shapedirs": (N_VERTS, 3, None),
    "posedirs": (N_VERTS, 3, 135),
    "hands_components": (45, 45),
    "hands_mean": (45,),
}
_LAYOUT = ("a MANO folder holding MANO_RIGHT.pkl and MANO_LEFT.pkl (the official files from "
           "https://mano.is.tue.mpg.de, models/ folder) with keys " + ", ".join(_EXPECTED))


class HandOutput(NamedTuple):
    """vertices (B, 778, 3) and joints (B, 21, 3), metres."""

    vertices: torch.Tensor
    joints: torch.Tensor


def _check_side(side: str) -> str:
    if side not in _FILES:
        raise InputError(f"side must be 'right' or 'left', got {side!r}.")
    return side


def _read_model_file(folder: Path, side: str) -> dict:
    """Unpickle and validate ``folder/MANO_<SIDE>.pkl`` (raises :class:`ModelFileError`)."""
    if not folder.is_dir():
        raise ModelFileError(f"MANO folder {folder} does not exist; expected {_LAYOUT}. "
                             "Fix CLICKDIFF_MANO_DIR / model_dir, or unset it to use the built-in stand-in hand.")
    path = folder / _FILES[side]
    if not path.is_file():
        present = sorted(p.name for p in folder.iterdir())[:10]
        raise ModelFileError(f"MANO folder {folder} has no {_FILES[side]} (found {present}); expected {_LAYOUT}.")
    try:
        with open(path, "rb") as fh:
            data = pickle.load(fh, encoding="latin1")
    except ModuleNotFoundError as e:  # the official file holds chumpy objects
        raise ModelFileError(
            f"{path} needs the '{e.name}' module to unpickle (the official MANO files store chumpy arrays): "
            "`pip install chumpy`, or convert the file once to plain numpy arrays (smplx's tools/clean_ch.py)."
        ) from e
    except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad model file
        raise ModelFileError(f"{path} in MANO folder {folder} is not a readable MANO pickle ({e}); "
                             f"expected {_LAYOUT}.") from e
    if not isinstance(data, dict):
        raise ModelFileError(f"{path} in MANO folder {folder} holds a {type(data).__name__}, expected a dict; "
                             f"expected {_LAYOUT}.")
    missing = [k for k in _EXPECTED if k not in data]
    if missing:
        raise ModelFileError(f"{path} in MANO folder {folder} lacks keys {missing}; expected {_LAYOUT}.")
    for k, shape in _EXPECTED.items():
        got = tuple(getattr(data[k], "shape", np.shape(data[k])))
        ok = len(got) == len(shape) and all(e is None or e == g for e, g in zip(shape, got))
        if k == "shapedirs" and ok and got[2] < 10:
            ok = False
        if not ok:
            want = "(" + ", ".join(">=10" if e is None else str(e) for e in shape) + ")"
            raise ModelFileError(f"{path} in MANO folder {folder}: '{k}' has shape {got}, expected {want}.")
    return data


def _dense(x) -> np.ndarray:
    if "scipy.sparse" in str(type(x)):
        x = x.toarray()
    return np.asarray(getattr(x, "r", x), dtype=np.float64)


class HandModel(nn.Module):
    """A MANO-layout hand (real or stand-in) as a differentiable torch layer.

    Attributes (numpy, on the host): ``faces`` (1538, 3) int64; ``faces_closed`` (1552, 3) with the wrist ring
    fanned shut (outward winding, for inside/volume tests); ``finger_labels``, ``segment_labels``, ``scm_labels``
    (778,) int64 from the skinning weights (``parts.labels_from_weights``); ``tip_ids`` (5,); ``parents`` (16,);
    ``wrist_ring`` (16,) boundary vertex ids in winding order; ``weights`` (778, 16); ``rest_vertices`` (778, 3) and
    ``rest_joints`` (21, 3) at zero params; ``hands_mean`` (45,) the file's mean finger pose; ``side``; ``is_standin``;
    ``model_path`` (the .pkl file).
    """

    def __init__(self, mano: nn.Module, data: dict, side: str, model_path: Path, is_standin: bool):
        super().__init__()
        self.mano = mano
        self.side = side
        self.model_path = Path(model_path)
        self.is_standin = bool(is_standin)
        self.faces = np.asarray(data["f"], dtype=np.int64)
        self.weights = _dense(data["weights"])
        #: (45,) the model file's mean finger pose (axis-angle): what a ``flat_hand_mean=False`` pose (ARCTIC's
        #: convention, :mod:`clickdiff_lite.data.arctic`) is relative to; ours is absolute (``flat_hand_mean=True``).
        self.hands_mean = _dense(data["hands_mean"]).reshape(-1)
        self.finger_labels, self.segment_labels, self.scm_labels = labels_from_weights(self.weights)
        self.tip_ids = np.asarray(TIP_VERTEX_IDS, dtype=np.int64)
        self.parents = np.asarray(MANO_PARENTS, dtype=np.int64)
        try:
            loops = boundary_loops(self.faces)
        except InputError:  # a mesh whose boundary is not a set of simple loops (not MANO's topology)
            loops = []
        ring = max(loops, key=len) if loops else []
        if len(loops) != 1 or len(ring) != 16:
            log.warning("%s: expected one 16-vertex wrist boundary, found loops of %s; faces_closed is not closed",
                        model_path, [len(x) for x in loops])
        self.wrist_ring = np.asarray(ring, dtype=np.int64)
        self.faces_closed = fan_close(self.faces, ring) if len(ring) >= 3 else self.faces.copy()
        self.register_buffer("_tips", torch.as_tensor(self.tip_ids), persistent=False)
        with torch.no_grad():
            out = self.forward(torch.zeros(1, N_MANO))
        self.rest_vertices = out.vertices[0].numpy().astype(np.float64)
        self.rest_joints = out.joints[0].numpy().astype(np.float64)

    @property
    def device(self) -> torch.device:
        return self._tips.device

    def forward(self, params: torch.Tensor) -> HandOutput:
        """params (B, 61) -> HandOutput(vertices (B, 778, 3), joints (B, 21, 3)), metres; differentiable."""
        if not isinstance(params, torch.Tensor):
            raise InputError(f"params must be a torch.Tensor of shape (B, 61), got {type(params).__name__}.")
        if params.dim() != 2 or params.shape[1] != N_MANO:
            hint = " Add a batch dimension: params[None]." if params.dim() == 1 and params.shape[0] == N_MANO else ""
            raise InputError(
                f"params must have shape (B, 61) = global_orient 3 | hand_pose 45 | transl 3 | betas 10, "
                f"got {tuple(params.shape)}.{hint}"
            )
        if not torch.is_floating_point(params):
            raise InputError(f"params must be a floating-point tensor, got dtype {params.dtype}.")
        dtype = self.mano.v_template.dtype
        p = params.to(device=self.device, dtype=dtype)
        out = self.mano(
            betas=p[:, BETAS], global_orient=p[:, GLOBAL_ORIENT], hand_pose=p[:, HAND_POSE], transl=p[:, TRANSL]
        )
        verts = out.vertices
        joints = torch.cat([out.joints, verts[:, self._tips]], dim=1)
        return HandOutput(verts, joints)

    def extra_repr(self) -> str:
        kind = "stand-in (NOT MANO)" if self.is_standin else "MANO"
        return f"side={self.side}, {kind}, model_path={self.model_path}"


def _make_smplx(folder: Path, side: str) -> nn.Module:
    import smplx

    with contextlib.redirect_stdout(io.StringIO()):  # smplx prints a harmless note about 10 shape coefficients
        return smplx.MANO(
            model_path=str(folder), is_rhand=(side == "right"), use_pca=False, flat_hand_mean=True,
            create_global_orient=False, create_hand_pose=False, create_betas=False, create_transl=False,
            create_body_pose=False,
        )


def load_hand(side: str = "right", model_dir=None, device="cpu") -> HandModel:
    """The hand model for ``side``.

    With ``model_dir`` (or ``$CLICKDIFF_MANO_DIR``) it loads real MANO from that folder through
    ``smplx.MANO(use_pca=False, flat_hand_mean=True)``; otherwise the built-in stand-in (generated once into
    ``cache_dir()/standin_hand/``) through the same code path. Logs which one is used.

    Raises:
        ModelFileError: the folder is missing, lacks ``MANO_<SIDE>.pkl``, or the file has the wrong layout.
    """
    _check_side(side)
    if model_dir is None:
        env = os.environ.get("CLICKDIFF_MANO_DIR")
        model_dir = env if env else None
    if model_dir is not None:
        folder = Path(os.fspath(model_dir)).expanduser()
        data = _read_model_file(folder, side)
        is_standin = "standin" in data
    else:
        from .standin import ensure_standin

        folder = ensure_standin()
        data = _read_model_file(folder, side)
        is_standin = True
    mano = _make_smplx(folder, side)
    hand = HandModel(mano, data, side, folder / _FILES[side], is_standin)
    if is_standin:
        log.info("hand model: built-in stand-in hand (NOT MANO), %s hand, from %s", side, hand.model_path)
    else:
        log.info("hand model: real MANO, %s hand, from %s", side, hand.model_path)
    return hand.to(device)
