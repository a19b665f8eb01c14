"""Input checks and chunk sizes shared by :mod:`.distance` and :mod:`.maps` (not part of the public API).

Every public function of :mod:`clickdiff_lite.contact` takes batched point sets ``(B, M, 3)`` (numpy or torch,
metres) and per-vertex finger labels ``(V,)`` in -1..4; these helpers turn them into tensors or raise an
:class:`~clickdiff_lite.errors.InputError` that names the input and the fix.
"""
from __future__ import annotations

import numpy as np
import torch

from ..constants import N_FINGERS
from ..errors import InputError, check_shape

#: Largest intermediate tensor a chunk may hold, in elements (2**24 float32 = 64 MiB).
DEFAULT_CHUNK_ELEMENTS = 1 << 24


def as_points(name: str, x, hint: str = "") -> torch.Tensor:
    """``x`` as a floating torch tensor of shape (B, M, 3); numpy arrays are converted."""
    if not isinstance(x, torch.Tensor):
        x = torch.as_tensor(np.asarray(x))
    if not torch.is_floating_point(x):
        x = x.float()
    check_shape(name, x, (None, None, 3), hint or f"Add a batch dimension if needed: {name}[None].")
    return x


def pair(obj_points, hand_vertices) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate and broadcast ``(B,N,3)`` object points and ``(B,V,3)`` hand vertices to a common B."""
    x = as_points("obj_points", obj_points)
    y = as_points("hand_vertices", hand_vertices)
    if x.shape[0] != y.shape[0]:
        if x.shape[0] == 1:
            x = x.expand(y.shape[0], -1, -1)
        elif y.shape[0] == 1:
            y = y.expand(x.shape[0], -1, -1)
        else:
            raise InputError(
                f"obj_points and hand_vertices must have the same batch size B (or one of them B=1), got "
                f"{tuple(x.shape)} and {tuple(y.shape)}. Repeat the object points per hand: obj_points.expand(B, -1, -1)."
            )
    if x.device != y.device:
        raise InputError(f"obj_points is on {x.device} but hand_vertices on {y.device}: move both to one device.")
    dtype = torch.promote_types(x.dtype, y.dtype)
    return x.to(dtype), y.to(dtype)


def chunk(total: int, per_item: int, budget: int) -> int:
    """How many items of ``per_item`` elements fit in ``budget`` (at least 1)."""
    return max(1, min(total, budget // max(1, per_item)))


def labels_tensor(labels, n_verts: int, device) -> torch.Tensor:
    """(V,) int64 finger labels on ``device``, checked: one per hand vertex, integers in -1..4."""
    lab = labels if isinstance(labels, torch.Tensor) else torch.as_tensor(np.asarray(labels))
    if lab.dim() != 1 or lab.shape[0] != n_verts:
        raise InputError(
            f"labels must have shape ({n_verts},) (one finger id per hand vertex), got {tuple(lab.shape)}. "
            "Pass HandModel.scm_labels (fingertip regions) or HandModel.finger_labels."
        )
    if torch.is_floating_point(lab):
        raise InputError(f"labels must be integers (0..4 finger, -1 none), got dtype {lab.dtype}.")
    lab = lab.long().to(device)
    if lab.numel() and (int(lab.min()) < -1 or int(lab.max()) >= N_FINGERS):
        raise InputError(
            f"labels must lie in -1..4 (-1 = not part of any finger region), got range {int(lab.min())}..{int(lab.max())}."
        )
    return lab
