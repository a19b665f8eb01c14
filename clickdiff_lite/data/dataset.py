"""Training samples shared by every data source, and the batch source the training loop draws from.

One sample = one grasp of one object (paper section 5.1: N object points, the 61 MANO parameters, and what the
two modules condition on or are supervised with):

==================  ============  ==========================================================================
field               shape         meaning
==================  ============  ==========================================================================
obj_points          (S, N, 3)     object surface points, metres, object frame (centred on the object centroid)
obj_normals         (S, N, 3)     their unit outward normals
mano                (S, 61)       global_orient | hand_pose (45, axis-angle) | transl | betas
hand_vertices       (S, 778, 3)   the posed hand, metres, object frame
hand_joints         (S, 21, 3)    16 MANO joints + 5 tips
contact_distance    (S, N)        metres from each object point to the nearest hand vertex
contact_heatmap     (S, N)        1 - clip(d / TAU_HEATMAP, 0, 1)  (the contact map C the semantic module generates)
binary              (S, N)        {0,1}, 1 where d < TAU_BINARY  (BM; the paper's 1 - B)
gaussian            (S, N)        BM smoothed over the point cloud (GM)
scm                 (S, N, 5)     {0,1} Semantic Contact Map, 1 = touched by finger f (thumb..pinky)
object_names        S strings     which object each sample grasps
==================  ============  ==========================================================================

Augmentation (:class:`GraspBatchSource`): a random rotation ``Q`` about the vertical (+z) axis of the object frame,
applied to object points, normals, hand vertices and joints, and to the MANO parameters so that the hand layer
reproduces the rotated hand: ``global_orient' = Q R``, ``transl' = Q (J0 + transl) - J0`` (MANO rotates about its
wrist joint ``J0``, which depends on the betas only). Distances, maps and the SCM are invariant.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch

from ..constants import BETAS, GLOBAL_ORIENT, N_FINGERS, N_MANO, TRANSL
from ..errors import InputError
from ..hand.rotations import axis_angle_to_matrix, matrix_to_axis_angle, rotation_z

#: Tensor fields of a sample, with their trailing shapes (``None`` = N).
TENSOR_FIELDS: dict[str, tuple] = {
    "obj_points": (None, 3),
    "obj_normals": (None, 3),
    "mano": (N_MANO,),
    "hand_vertices": (778, 3),
    "hand_joints": (21, 3),
    "contact_distance": (None,),
    "contact_heatmap": (None,),
    "binary": (None,),
    "gaussian": (None,),
    "scm": (None, N_FINGERS),
}


class _SampleSet:
    """What :class:`GraspSamples` and :class:`~clickdiff_lite.data.bimanual.BimanualSamples` share: a set of ``S``
    samples whose tensor fields ``_FIELDS`` (name -> trailing shape, ``None`` = N) all lead with S, plus
    ``object_names`` and ``meta``. ``_NO_OBJECT_VERB`` words :meth:`of_object`'s error ("no sample grasps ...")."""

    _FIELDS: ClassVar[dict[str, tuple]]
    _NO_OBJECT_VERB: ClassVar[str]

    def __post_init__(self):
        s = len(self.object_names)
        n = self.obj_points.shape[1] if self.obj_points.ndim == 3 else None
        for name, trailing in self._FIELDS.items():
            x = getattr(self, name)
            want = (s,) + tuple(n if d is None else d for d in trailing)
            if tuple(x.shape) != want:
                raise InputError(f"{type(self).__name__}.{name} must have shape {want} (S={s} samples, N={n} points), "
                                 f"got {tuple(x.shape)}.")

    def __len__(self) -> int:
        return len(self.object_names)

    @property
    def n_points(self) -> int:
        return int(self.obj_points.shape[1])

    @property
    def objects(self) -> list[str]:
        """Distinct object names, in order of first appearance."""
        return list(dict.fromkeys(self.object_names))

    def subset(self, index):
        """The samples at ``index`` (a slice, a list/tensor of ints, or a boolean mask)."""
        if isinstance(index, slice):
            idx = torch.arange(len(self))[index]
        else:
            idx = torch.as_tensor(index)
            if idx.dtype == torch.bool:
                idx = idx.nonzero().flatten()
        names = [self.object_names[i] for i in idx.tolist()]
        tensors = {k: getattr(self, k)[idx] for k in self._FIELDS}
        return dataclasses.replace(self, **tensors, object_names=names, meta=dict(self.meta))

    def of_object(self, name: str):
        """The samples of object ``name``."""
        mask = torch.tensor([n == name for n in self.object_names])
        if not mask.any():
            raise InputError(f"no sample {self._NO_OBJECT_VERB} {name!r}; objects here: {self.objects}.")
        return self.subset(mask)

    def tensors(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k) for k in self._FIELDS}

    @classmethod
    def concat(cls, parts: list):
        """One set of the samples of ``parts``, in order (split, source and meta of the first)."""
        if not parts:
            raise InputError(f"concat needs at least one {cls.__name__}.")
        tensors = {k: torch.cat([getattr(p, k) for p in parts]) for k in cls._FIELDS}
        names = [n for p in parts for n in p.object_names]
        return dataclasses.replace(parts[0], **tensors, object_names=names, meta=dict(parts[0].meta))


@dataclass
class GraspSamples(_SampleSet):
    """A set of ``S`` grasp samples (all tensors on the CPU, float32; ``scm``/``binary`` hold 0/1 floats)."""

    _FIELDS = TENSOR_FIELDS
    _NO_OBJECT_VERB = "grasps"

    obj_points: torch.Tensor
    obj_normals: torch.Tensor
    mano: torch.Tensor
    hand_vertices: torch.Tensor
    hand_joints: torch.Tensor
    contact_distance: torch.Tensor
    contact_heatmap: torch.Tensor
    binary: torch.Tensor
    gaussian: torch.Tensor
    scm: torch.Tensor
    object_names: list[str]
    split: str = "train"
    source: str = "synthetic"
    meta: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------- augmentation
def rotate_grasp_z(batch: dict[str, torch.Tensor], angle: torch.Tensor, wrist_rest: torch.Tensor) -> dict[str, torch.Tensor]:
    """Rotate a batch of grasps about the object frame's +z axis by ``angle (B,)`` radians.

    ``wrist_rest (B, 3)`` is MANO's shaped rest wrist joint ``J0(betas)`` of each sample (the centre MANO rotates
    about). Returns a new dict; fields that are rotation-invariant are passed through.
    """
    Q = rotation_z(angle.to(batch["mano"].dtype)).to(batch["mano"].device)
    out = dict(batch)
    for k in ("obj_points", "obj_normals", "hand_vertices", "hand_joints"):
        if k in batch:
            out[k] = batch[k] @ Q.transpose(-1, -2)
    mano = batch["mano"].clone()
    R = axis_angle_to_matrix(mano[:, GLOBAL_ORIENT])
    mano[:, GLOBAL_ORIENT] = matrix_to_axis_angle(Q @ R)
    j0 = wrist_rest.to(mano)
    mano[:, TRANSL] = ((j0 + mano[:, TRANSL])[:, None, :] @ Q.transpose(-1, -2))[:, 0] - j0
    out["mano"] = mano
    return out


class _BatchSource:
    """What :class:`GraspBatchSource` and :class:`~clickdiff_lite.data.bimanual.BimanualBatchSource` share: the
    checked field list, ``len``, and :meth:`batch` (the fields at ``indices``, plus ``mano`` when augmenting, turned
    by one random z angle per sample through the subclass's ``_rotate``, moved to ``device``)."""

    def _init_fields(self, samples, augment: bool, fields: list[str] | None, known: dict, what: str) -> None:
        self.samples, self.augment = samples, augment
        self.fields = list(fields or known)
        unknown = sorted(set(self.fields) - set(known))
        if unknown:
            raise InputError(f"unknown {what} field(s) {unknown}; known: {sorted(known)}.")
        self._wrist = None

    def __len__(self) -> int:
        return len(self.samples)

    def _rotate(self, b: dict[str, torch.Tensor], angle: torch.Tensor, indices: torch.Tensor) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def batch(self, indices: torch.Tensor, generator: torch.Generator, device) -> dict[str, torch.Tensor]:
        need = set(self.fields) | ({"mano"} if self.augment else set())
        b = {k: getattr(self.samples, k)[indices] for k in need}
        if self.augment:
            angle = torch.rand(len(indices), generator=generator) * (2 * torch.pi)
            b = self._rotate(b, angle, indices)
        return {k: b[k].to(device, non_blocking=True) for k in self.fields}


class GraspBatchSource(_BatchSource):
    """Batches of :class:`GraspSamples` for :func:`clickdiff_lite.train.train`, with optional z-rotation augmentation.

    ``hand`` (a :class:`~clickdiff_lite.hand.HandModel`) is needed for augmentation: it gives the shaped rest wrist
    joint per sample. ``fields`` limits which tensors go into a batch (default: all).
    """

    def __init__(self, samples: GraspSamples, *, augment: bool = True, hand=None, fields: list[str] | None = None):
        if augment and hand is None:
            raise InputError("augment=True needs the hand model (hand=load_hand()) to rotate MANO parameters.")
        self.hand = hand
        self._init_fields(samples, augment, fields, TENSOR_FIELDS, "sample")
        if hand is not None:
            with torch.no_grad():
                self._wrist = wrist_rest_joint(hand, samples.mano[:, BETAS])

    def _rotate(self, b, angle, indices):
        return rotate_grasp_z(b, angle, self._wrist[indices])


def wrist_rest_joint(hand, betas: torch.Tensor) -> torch.Tensor:
    """MANO's shaped rest wrist joint ``J0(betas)``: ``betas (S, 10)`` -> ``(S, 3)`` metres."""
    params = torch.zeros(betas.shape[0], N_MANO, dtype=torch.float32)
    params[:, BETAS] = betas.float()
    out = hand(params.to(hand.device))
    return out.joints[:, 0].detach().cpu()


class GraspDataset(torch.utils.data.Dataset):
    """A ``torch.utils.data.Dataset`` over :class:`GraspSamples` (one dict of tensors per sample), with the same
    z-rotation augmentation as :class:`GraspBatchSource`: object and hand rotate together about the object frame's
    vertical axis, so distances, maps and the SCM stay valid.

    The rotation of item ``i`` is seeded by ``(seed, epoch, i)``: reproducible, different every epoch
    (:meth:`set_epoch`), independent of worker processes. ``fields`` limits the returned tensors (default: all).
    Works with ``torch.utils.data.DataLoader`` (default collation stacks the dicts).
    """

    def __init__(self, samples: GraspSamples, *, augment: bool = True, hand=None, fields: list[str] | None = None,
                 seed: int = 0):
        self.source = GraspBatchSource(samples, augment=augment, hand=hand, fields=fields)
        self.seed, self.epoch = int(seed), 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not -len(self) <= int(i) < len(self):
            raise IndexError(f"sample index {i} out of range for {len(self)} samples")
        i = int(i) % len(self)
        g = torch.Generator().manual_seed(hash((self.seed, self.epoch, i)) & 0x7FFFFFFFFFFFFFFF)
        b = self.source.batch(torch.tensor([i]), g, "cpu")
        return {k: v[0] for k, v in b.items()}
