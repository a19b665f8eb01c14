"""What every grasp generator returns: :class:`Grasps`, and the generator's type, :class:`GenerateFn`.

:meth:`clickdiff_lite.models.dual.ClickDiff.generate` (the Dual Generation Framework, paper Sec. 4.2, Eq. 4), the
click widget's adapter :func:`clickdiff_lite.pipeline.widget_generate_fn` and the widget's placeholder
(:func:`clickdiff_lite.viz.widget.placeholder_generate_fn`, not a model output) all return one :class:`Grasps`, so the
widget, the demo and the tests read one type: S grasps of one object, the hand mesh they are drawn with (``faces``,
``finger_labels``, ``scm_labels``) and a ``label`` naming who made them.

Layers: this module imports only ``errors`` (it sits beside ``hand``), so every generator can
return it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from .errors import InputError

__all__ = ["Grasps", "GenerateFn"]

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
        """The diffusion samples these grasps were refined from (the paper's output), same object and contact
        maps; ``self`` when they were not refined."""
        if not self.refined:
            return self
        info = {**self.info, "refined": False}
        return replace(self, mano=self.raw_mano, vertices=self.raw_vertices, joints=self.raw_joints, raw_mano=None,
                       raw_vertices=None, raw_joints=None, energy=None, info=info)

    def finite(self) -> np.ndarray:
        """(S,) bool: grasps whose vertices are all finite (no NaN or inf)."""
        return torch.isfinite(self.vertices).reshape(len(self), -1).all(1).numpy()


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
