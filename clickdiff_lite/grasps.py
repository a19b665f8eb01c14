"""What every grasp generator returns: :class:`Grasps`, and the generator's type, :class:`GenerateFn`.

:meth:`clickdiff_lite.models.dual.ClickDiff.generate` (the Dual Generation Framework, paper Sec. 4.2, Eq. 4), the
click widget's adapter :func:`clickdiff_lite.pipeline.widget_generate_fn` and the widget's placeholder
(:func:`clickdiff_lite.viz.widget.placeholder_generate_fn`, not a model output) all return one :class:`Grasps`, so the
widget, the demo and the tests read one type: S grasps of one object, the hand mesh they are drawn with (``faces``,
``finger_labels``, ``scm_labels``) and a ``label`` naming who made them.

Files: :meth:`Grasps.save` writes a folder (``grasps.npz`` with the MANO layout in it, one ``.obj`` and ``.ply``
hand mesh per grasp, the object mesh, ``grasps.json`` with the metrics), :meth:`Grasps.load` reads its npz back
exactly.

Layers: this module imports only the base layer (``errors``, ``constants``, ``_io``; it sits beside ``hand``), so
every generator can return it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from .constants import FINGERS
from .errors import DataError, InputError

__all__ = ["Grasps", "GenerateFn", "json_safe", "MANO_LAYOUT"]

#: The 61 MANO parameters of ``mano`` as written into ``grasps.npz`` (the official ClickDiff layout, design section 3).
MANO_LAYOUT = ("global_orient [0:3] axis-angle (rad) | hand_pose [3:48] 15 joints x axis-angle (rad), smplx MANO "
               "order, full (not PCA), flat_hand_mean=True | transl [48:51] (m) | betas [51:61]")
#: What the files of :meth:`Grasps.save` are in.
UNITS = "metres, radians; the object's frame (the object's points and mesh as given, centred on its centroid)"
#: Format tag of ``grasps.npz`` / ``grasps.json``.
GRASPS_FORMAT = "clickdiff_lite.grasps"

#: fields with one row per grasp
_PER_GRASP = ("contact_maps", "mano", "vertices", "joints", "raw_mano", "raw_vertices", "raw_joints", "energy")
_TENSORS = (*_PER_GRASP, "obj_points", "scm", "subset")
_TOPOLOGY = ("faces", "finger_labels", "scm_labels")  # the hand mesh shared by every grasp (numpy, as the hand has it)


def _tensor(x) -> Optional[Tensor]:
    if x is None or isinstance(x, Tensor):
        return x
    return torch.as_tensor(np.asarray(x))


@dataclass(kw_only=True)
class Grasps:
    """S grasps of one object (S = ``len(grasps)``), metres, the frame of the given object points.

    Per grasp (torch tensors; numpy arrays given are converted): ``vertices`` (S, V, 3) (V = 778 for MANO and its
    stand-in), ``joints`` (S, 21, 3), ``mano`` (S, 61), ``contact_maps`` (S, N) in [0, 1] on the object points (None
    where the generator makes none: the unconditioned baseline, the placeholder).

    The object: ``obj_points`` (N, 3); ``scm`` (N, 5) or None; ``subset`` (n,) the indices of the points the modules
    ran on (ClickDiff).

    The hand mesh every grasp is drawn with (numpy, as :class:`~clickdiff_lite.hand.HandModel` has them): ``faces``
    (F, 3) the hand's triangles, ``finger_labels`` (V,) 0..4 per vertex, ``scm_labels`` (V,) the fingertip regions
    (0..4, -1 elsewhere; what :func:`clickdiff_lite.metrics.click_deviation` measures against).

    Refined grasps (``ClickDiff.generate(refine=...)``, :mod:`clickdiff_lite.refine`) keep the diffusion samples they
    started from: ``raw_mano`` (S, 61), ``raw_vertices`` (S, V, 3), ``raw_joints`` (S, 21, 3) (None when not
    refined); :meth:`unrefined` returns them as a Grasps. ``energy`` (S,): the refinement energy of each grasp (the
    best-of-K ranking key), None when not computed.

    ``label``: who made the grasps (e.g. "ClickDiff (synthetic checkpoint)" or the placeholder's label);
    ``info``: how (ClickDiff: sampler, steps, seed, mode, seconds, hand kind; ``generate_from_clicks`` adds
    ``clicks``, each a :meth:`Click.to_dict() <clickdiff_lite.contact.Click.to_dict>`, and ``click_weights``).
    """

    vertices: Tensor
    contact_maps: Optional[Tensor] = None
    mano: Optional[Tensor] = None
    joints: Optional[Tensor] = None
    obj_points: Optional[Tensor] = None
    scm: Optional[Tensor] = None
    subset: Optional[Tensor] = None
    info: dict = field(default_factory=dict)
    faces: Optional[np.ndarray] = None
    finger_labels: Optional[np.ndarray] = None
    scm_labels: Optional[np.ndarray] = None
    label: str = ""
    raw_mano: Optional[Tensor] = None
    raw_vertices: Optional[Tensor] = None
    raw_joints: Optional[Tensor] = None
    energy: Optional[Tensor] = None

    def __post_init__(self):
        for name in _TENSORS:
            try:
                setattr(self, name, _tensor(getattr(self, name)))
            except (TypeError, ValueError, RuntimeError) as e:
                raise InputError(f"Grasps.{name} must be a numeric array or tensor, got "
                                 f"{type(getattr(self, name)).__name__} ({e}).") from None
        for name in _TOPOLOGY:
            v = getattr(self, name)
            if v is not None:
                setattr(self, name, np.asarray(v.detach().cpu() if isinstance(v, Tensor) else v))
        if self.vertices.dim() != 3 or self.vertices.shape[-1] != 3:
            raise InputError(f"Grasps.vertices must have shape (S, V, 3), got {tuple(self.vertices.shape)}.")
        S = self.vertices.shape[0]
        for name in ("contact_maps", "mano", "joints", "raw_mano", "raw_vertices", "raw_joints", "energy"):
            v = getattr(self, name)
            if v is not None and (v.dim() == 0 or v.shape[0] != S):
                raise InputError(f"Grasps.{name} must have one row per grasp ({S}), got shape {tuple(v.shape)}.")
        self.label = "" if self.label is None else str(self.label)

    def __len__(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def seconds(self) -> float:
        """Wall time of the generator (``info["seconds"]``), NaN when it did not say."""
        return float(self.info.get("seconds", math.nan))

    def select(self, indices) -> "Grasps":
        """The grasps at ``indices`` (ints or a boolean mask over the S grasps): the per-grasp rows kept, the object,
        the hand mesh and the label shared, ``info`` copied."""
        idx = torch.as_tensor(np.asarray(indices))
        if idx.dtype == torch.bool:
            idx = torch.nonzero(idx).reshape(-1)
        rows = {k: (None if getattr(self, k) is None else getattr(self, k)[idx.long()]) for k in _PER_GRASP}
        return replace(self, **rows, info=dict(self.info))

    @property
    def refined(self) -> bool:
        """True when these grasps were refined (they keep the raw samples: :meth:`unrefined`)."""
        return self.raw_vertices is not None

    def unrefined(self) -> "Grasps":
        """The diffusion samples these grasps were refined from (the raw diffusion output), same object and contact
        maps; ``self`` when they were not refined."""
        if not self.refined:
            return self
        info = {**self.info, "refined": False}
        return replace(self, mano=self.raw_mano, vertices=self.raw_vertices, joints=self.raw_joints, raw_mano=None,
                       raw_vertices=None, raw_joints=None, energy=None, info=info)

    def finite(self) -> np.ndarray:
        """(S,) bool: grasps whose vertices are all finite (no NaN or inf)."""
        return torch.isfinite(self.vertices).reshape(len(self), -1).all(1).numpy()

    # ------------------------------------------------------------------------------------------------ files
    def save(self, folder, *, mesh=None, metrics: Optional[dict] = None, clicks=None, extra: Optional[dict] = None,
             meshes: bool = True) -> dict:
        """Write these grasps into ``folder`` (created), every file atomically; returns ``{what: Path}``.

        - ``grasps.npz``: every array field present (``mano`` (S, 61), ``vertices`` (S, V, 3), ``joints``,
          ``contact_maps``, ``obj_points``, ``scm``, the refinement's ``raw_*`` and ``energy``, the hand's ``faces``,
          ``finger_labels``, ``scm_labels``), the ``label``, ``info`` as JSON, ``mano_layout`` (:data:`MANO_LAYOUT`)
          and ``units``; plus the arrays of ``extra`` ({name: array}, e.g. the demo's click points). :meth:`load`
          reads it back exactly.
        - ``hand_<k>.obj`` and ``hand_<k>.ply`` (k = 0..S-1, needs ``faces``): each grasp's hand mesh, object frame,
          metres (``meshes=False`` leaves them out).
        - ``object.ply``: ``mesh`` (a trimesh mesh, the object as the grasps see it), else the object points as a
          point cloud (when the grasps have them).
        - ``grasps.json``: format, label, the number of grasps, units, the MANO layout, the file names, ``metrics``
          (a dict, e.g. :func:`clickdiff_lite.demo.grasp_report`; None when not given), ``clicks``
          (:meth:`Click.to_dict() <clickdiff_lite.contact.Click.to_dict>` forms) and ``info`` (JSON-safe: NaN ->
          null).
        """
        import json
        from pathlib import Path

        from ._io import atomic_save_npz, atomic_write_bytes, atomic_write_text

        out = Path(folder)
        if out.exists() and not out.is_dir():
            raise InputError(f"Grasps.save needs a folder, {out} is a file: give a folder path (created if missing).")
        arrays = {k: getattr(self, k).detach().cpu().numpy() for k in _TENSORS if getattr(self, k) is not None}
        arrays.update({k: np.asarray(getattr(self, k)) for k in _TOPOLOGY if getattr(self, k) is not None})
        for k, v in (extra or {}).items():
            if k in arrays or k in _META_KEYS:
                raise InputError(f"Grasps.save(extra=...): {k!r} is a field of the grasps file; give it another name.")
            arrays[k] = np.asarray(v)
        info_json = json.dumps(json_safe(self.info))
        files = {"npz": atomic_save_npz(out / "grasps.npz", **arrays, label=np.array(self.label),
                                        info_json=np.array(info_json), mano_layout=np.array(MANO_LAYOUT),
                                        units=np.array(UNITS), format=np.array(GRASPS_FORMAT))}
        if meshes and self.faces is not None:
            import trimesh

            for k, v in enumerate(self.vertices.detach().cpu().numpy()):
                hand = trimesh.Trimesh(v.astype(np.float64), self.faces, process=False)
                files[f"hand_{k}_obj"] = atomic_write_text(out / f"hand_{k}.obj", hand.export(file_type="obj"))
                files[f"hand_{k}_ply"] = atomic_write_bytes(out / f"hand_{k}.ply", hand.export(file_type="ply"))
        if mesh is not None or self.obj_points is not None:
            import trimesh

            obj = mesh if mesh is not None else trimesh.PointCloud(self.obj_points.detach().cpu().numpy())
            files["object"] = atomic_write_bytes(out / "object.ply", obj.export(file_type="ply"))
        cl = None if clicks is None else [c.to_dict() if hasattr(c, "to_dict") else c for c in clicks]
        doc = {"format": GRASPS_FORMAT, "label": self.label, "n_grasps": len(self), "units": UNITS,
               "mano_layout": MANO_LAYOUT, "fingers": list(FINGERS), "refined": self.refined,
               "files": sorted(p.name for p in files.values()) + ["grasps.json"], "metrics": metrics, "clicks": cl,
               "info": self.info}
        files["json"] = atomic_write_text(out / "grasps.json", json.dumps(json_safe(doc), indent=2) + "\n")
        return files

    @classmethod
    def load(cls, path) -> "Grasps":
        """Grasps from a :meth:`save` folder or its ``grasps.npz``: every array, the label and ``info`` as written
        (exact; ``info`` as its JSON form, NaN read back as None). The ``extra`` arrays are in ``info["extra"]``."""
        import json
        from pathlib import Path

        p = Path(path)
        p = p / "grasps.npz" if p.is_dir() else p
        if not p.is_file():
            raise DataError(f"no grasps file at {p}: give a folder written by Grasps.save (it holds grasps.npz) or "
                            "the npz itself.")
        with np.load(p, allow_pickle=False) as z:
            if "format" not in z.files or str(z["format"]) != GRASPS_FORMAT or "vertices" not in z.files:
                raise InputError(f"{p} is not a Grasps.save file (no '{GRASPS_FORMAT}' format tag or no vertices): "
                                 f"its arrays are {sorted(z.files)}.")
            fields = {k: z[k] for k in (*_TENSORS, *_TOPOLOGY) if k in z.files}
            info = json.loads(str(z["info_json"]))
            extra = {k: z[k] for k in z.files if k not in fields and k not in _META_KEYS}
            label = str(z["label"])
        if extra:
            info["extra"] = extra
        return cls(**fields, label=label, info=info)


_META_KEYS = ("label", "info_json", "mano_layout", "units", "format")


def json_safe(x):
    """``x`` as strict JSON values, recursively: dicts, lists, tuples, numpy / torch scalars and arrays (as lists),
    paths (as strings); NaN / inf -> None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, Tensor):
        x = x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return str(x)


@runtime_checkable
class GenerateFn(Protocol):
    """A grasp generator the click widget runs: ``generate_fn(obj_points, scm, n_samples, seed) -> Grasps``.

    ``obj_points`` (N, 3) float32 metres; ``scm`` (N, 5) in {0, 1} (None for an unconditioned model);
    ``n_samples`` the number of grasps S; ``seed`` fixes the result. ``label`` names the generator (shown in the
    widget's status line). Made by :func:`clickdiff_lite.pipeline.widget_generate_fn` (a trained ClickDiff) and
    :func:`clickdiff_lite.viz.widget.placeholder_generate_fn` (clearly labelled placeholder hands).
    """

    label: str

    def __call__(self, obj_points: np.ndarray, scm: Optional[np.ndarray], n_samples: int, seed: int) -> Grasps:
        ...
