"""Finger labels of any posed hand mesh from its skeleton, and torch vertex normals.

For meshes without skinning weights (``parts.labels_from_weights`` is the labelling from a model's own weights):
each vertex takes the finger of its nearest bone segment. ``region="distal"`` gives the fingertip regions of the
SCM (paper section 4.1, like ``HandModel.scm_labels``), ``region="finger"`` whole fingers (like
``HandModel.finger_labels``). ``vertex_normals`` is also what the TGC pads are computed from (``tgc.compute_pads``).
"""
from __future__ import annotations

import numpy as np
import torch

from ..constants import FINGER_JOINTS, N_FINGERS
from ..errors import InputError, check_shape

__all__ = ["vertex_normals", "finger_labels_from_joints"]


def vertex_normals(vertices: torch.Tensor, faces) -> torch.Tensor:
    """(..., V, 3) unit vertex normals: area-weighted sum of the adjacent face normals (faces wound outward).

    Torch, batched over leading dimensions and differentiable; ``meshtools.vertex_normals`` is the float64 numpy
    version the stand-in build uses (kept apart: its source is part of the stand-in's cache key).
    """
    f = torch.as_tensor(np.asarray(faces), dtype=torch.long, device=vertices.device)
    a, b, c = vertices[..., f[:, 0], :], vertices[..., f[:, 1], :], vertices[..., f[:, 2], :]
    fn = torch.cross(b - a, c - a, dim=-1)  # length = 2 x area
    n = torch.zeros_like(vertices)
    for k in range(3):
        n = n.index_add(-2, f[:, k], fn)
    return torch.nn.functional.normalize(n, dim=-1)


def _majority_smooth(lab: np.ndarray, faces: np.ndarray, iters: int) -> np.ndarray:
    """``iters`` rounds of a 1-ring majority vote over mesh edges (a vertex's own label counts once)."""
    from scipy.sparse import coo_matrix

    V = lab.shape[0]
    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(V, V)).tocsr()
    adj.data[:] = 1.0
    for _ in range(iters):
        onehot = np.zeros((V, N_FINGERS + 1))
        onehot[np.arange(V), lab + 1] = 1.0
        lab = np.asarray((adj @ onehot) + onehot).argmax(1) - 1
    return lab


def finger_labels_from_joints(vertices, joints, region: str = "distal", faces=None, *, smooth: int = 2) -> torch.Tensor:
    """Label a posed hand mesh by its nearest bone segment, for meshes without skinning weights.

    Bones (21-joint order, ``constants.JOINT_NAMES``): per finger three segments, proximal
    (J1->J2), middle (J2->J3), distal (J3->tip), where J1..J3 are ``constants.FINGER_JOINTS`` and the
    tip is joint 16..20; plus one palm bone wrist->J1 per finger. Each vertex takes the label of its
    nearest segment (point-to-segment distance).

    With ``faces`` (recommended) two refinements handle fingers that touch each other: a bone only counts
    for a vertex that lies on the bone's side of the surface (the direction from the bone to the vertex within
    ~107 degrees of the vertex normal, i.e. cosine > -0.3), and the labels get ``smooth`` rounds of a 1-ring
    majority vote over the mesh.

    Args:
        vertices: (V, 3) hand mesh vertices, metres (any pose).
        joints: (21, 3) joints in the same frame (16 MANO joints + 5 tips).
        region: ``"distal"`` labels only vertices nearest a distal segment (the SCM's fingertip regions,
            like ``HandModel.scm_labels``); ``"finger"`` labels every vertex nearest any finger segment
            (like ``HandModel.finger_labels``).
        faces: optional (F, 3) triangles of the mesh (outward winding).
        smooth: majority-vote rounds when ``faces`` is given.

    Returns:
        (V,) int64 in -1..4 (-1 palm / elsewhere).
    """
    v = vertices if isinstance(vertices, torch.Tensor) else torch.as_tensor(np.asarray(vertices))
    j = joints if isinstance(joints, torch.Tensor) else torch.as_tensor(np.asarray(joints))
    check_shape("vertices", v, (None, 3), "Pass one hand: vertices[0] of a (B, V, 3) batch.")
    check_shape("joints", j, (21, 3), "Pass 21 joints (16 MANO joints + 5 tips, constants.JOINT_NAMES order).")
    if region not in ("distal", "finger"):
        raise InputError(f"region must be 'distal' or 'finger', got {region!r}.")
    v = v.detach().double()
    j = j.detach().double().to(v.device)
    starts, ends, finger_of, seg_of = [], [], [], []
    for f, (j1, j2, j3) in enumerate(FINGER_JOINTS):
        chain = [0, j1, j2, j3, 16 + f]
        for s in range(4):  # 0 palm bone, 1 proximal, 2 middle, 3 distal
            starts.append(chain[s])
            ends.append(chain[s + 1])
            finger_of.append(f if s > 0 else -1)
            seg_of.append(s)
    a, b = j[starts], j[ends]
    ab = b - a
    ap = v[:, None, :] - a[None]
    t = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)).clamp(0.0, 1.0)
    r = ap - t[..., None] * ab  # (V, S, 3) from the bone's closest point to the vertex
    d = r.norm(dim=-1)
    if faces is not None:
        n = vertex_normals(v, faces)
        cos = (r * n[:, None, :]).sum(-1) / d.clamp_min(1e-12)
        d = torch.where(cos > -0.3, d, d + 1.0)  # bones behind the surface lose (unless none is in front)
    nearest = d.argmin(1)
    finger_of = torch.tensor(finger_of, device=v.device)
    seg_of = torch.tensor(seg_of, device=v.device)
    lab = finger_of[nearest]
    if region == "distal":
        lab = torch.where(seg_of[nearest] == 3, lab, torch.full_like(lab, -1))
    lab = lab.long()
    if faces is not None and smooth > 0:
        lab = torch.as_tensor(_majority_smooth(lab.cpu().numpy(), faces, int(smooth)), device=v.device)
    return lab
