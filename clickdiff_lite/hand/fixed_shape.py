"""The hand layer with its shape held fixed: posed vertices from (orient, pose, transl) only, fast.

The test-time refinement (:mod:`clickdiff_lite.refine`) moves a batch of hands for tens of Adam steps with the shape
``betas`` fixed, so everything that depends only on the shape is computed once here instead of in every step:
the shaped template ``v_shaped = T + S(betas)`` and the rest joints ``J = J_regressor v_shaped`` (MANO's blend
shapes and joint regressor; Romero et al. 2017, Eqs. 1-3, as in :mod:`clickdiff_lite.hand.mano`). Each call then does
only the pose-dependent part of linear blend skinning:

    v_posed = v_shaped + P(pose)                     pose blend shapes (posedirs, the 15 finger rotations - I)
    G_j     = G_parent(j) [R_j | J_j - J_parent(j)]  the kinematic chain, one batched product per tree level
    v       = sum_j w_vj (G_j v_posed - G_j J_j) + transl

The chain is walked level by level (MANO's tree is 1 root + 5 fingers x 3 joints: 3 levels below the root), which
is 3 small batched products instead of smplx's 15 one-joint products, and the skinning blends each vertex's
rotation and shift in one matrix product and applies them elementwise (no 4 x 4 matrices, no batched 3 x 3
products). It gives the same vertices as :class:`~clickdiff_lite.hand.mano.HandModel` (``tests/test_fixed_shape.py``:
to 1e-6 m, and the same gradients), about twice as fast forward + backward.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..errors import check_shape
from .rotations import axis_angle_to_matrix

__all__ = ["FixedShapeHand"]


def _levels(parents: np.ndarray) -> list[np.ndarray]:
    """Joint ids grouped by their depth in the tree (root excluded), shallowest first."""
    depth = np.zeros(len(parents), dtype=np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [np.nonzero(depth == d)[0] for d in range(1, int(depth.max()) + 1)]


class FixedShapeHand:
    """Posed hand vertices for a batch of fixed shapes.

    hand: a :class:`~clickdiff_lite.hand.mano.HandModel` (real MANO or the stand-in; its smplx layer's buffers are
    read). betas (B, 10): the shapes, fixed. ``__call__(orient (B, 3), pose (B, 45), transl (B, 3))`` ->
    vertices (B, 778, 3) metres, differentiable in the three inputs.
    """

    def __init__(self, hand, betas: Tensor):
        m = hand.mano
        dtype, device = m.v_template.dtype, m.v_template.device
        betas = betas.detach().to(device=device, dtype=dtype)
        check_shape("betas", betas, (None, m.shapedirs.shape[-1]), "Pass the shapes (B, 10) of the hands to pose.")
        self.v_shaped = m.v_template[None] + torch.einsum("bl,vkl->bvk", betas, m.shapedirs)   # (B, V, 3)
        self.joints = torch.einsum("jv,bvk->bjk", m.J_regressor, self.v_shaped)                  # (B, J, 3)
        self.posedirs = m.posedirs                                                               # (9 (J-1), 3 V)
        self.weights = m.lbs_weights                                                             # (V, J)
        # the same in the coordinate-major layout the skinning uses: (B, 3, V), (9 (J-1), 3 V) as (k, coord, v)
        V = self.v_shaped.shape[1]
        self.v_shaped_t = self.v_shaped.transpose(1, 2).contiguous()                            # (B, 3, V)
        self.posedirs_t = self.posedirs.reshape(-1, V, 3).transpose(1, 2).reshape(-1, 3 * V).contiguous()
        self.weights_t = self.weights.T.contiguous()                                             # (J, V)
        self.pose_mean = getattr(m, "pose_mean", torch.zeros(3 * len(m.parents), dtype=dtype, device=device))
        parents = m.parents.cpu().numpy().astype(np.int64)
        self.levels = [(torch.as_tensor(ids, device=device), torch.as_tensor(parents[ids], device=device))
                       for ids in _levels(parents)]
        self.n_joints = len(parents)
        # offsets of each joint from its parent at rest (B, J, 3); the root's is its position
        self.offsets = self.joints.clone()
        self.offsets[:, 1:] = self.joints[:, 1:] - self.joints[:, torch.as_tensor(parents[1:], device=device)]

    def __call__(self, orient: Tensor, pose: Tensor, transl: Tensor) -> Tensor:
        B, J = orient.shape[0], self.n_joints
        full = torch.cat([orient, pose], dim=1) + self.pose_mean                          # (B, 3 J)
        R_loc = axis_angle_to_matrix(full.reshape(B, J, 3))                               # (B, J, 3, 3)
        eye = torch.eye(3, dtype=R_loc.dtype, device=R_loc.device)
        feat = (R_loc[:, 1:] - eye).reshape(B, -1)                                        # (B, 9 (J-1))
        v_posed = self.v_shaped_t + (feat @ self.posedirs_t).reshape(B, 3, -1)            # (B, 3, V)
        # the chain, level by level: world rotation R and position t of every joint
        R_all = torch.cat([R_loc[:, :1], R_loc.new_zeros(B, J - 1, 3, 3)], 1)              # the root's, then
        t_all = torch.cat([self.offsets[:, :1], R_loc.new_zeros(B, J - 1, 3)], 1)          # filled level by level
        for ids, par in self.levels:
            Rp, tp = R_all[:, par], t_all[:, par]                                         # (B, n, 3, 3), (B, n, 3)
            R_all = R_all.index_copy(1, ids, Rp @ R_loc[:, ids])
            t_all = t_all.index_copy(1, ids, tp + (Rp @ self.offsets[:, ids, :, None])[..., 0])
        # skinning: the transform of joint j maps a rest point x to R_j (x - J_j) + t_j. Each vertex's blend of the
        # joints' rotations and shifts is one (B 12, J) @ (J, V) product; it is applied elementwise in a
        # coordinate-major layout (B, 3, V) (no batched 3 x 3 products over the vertices)
        shift = t_all - (R_all * self.joints[:, :, None, :]).sum(-1)                      # (B, J, 3)
        A = torch.cat([R_all.reshape(B, J, 9), shift], dim=-1)                             # (B, J, 12)
        Av = (A.transpose(1, 2).reshape(B * 12, J) @ self.weights_t).reshape(B, 12, -1)   # (B, 12, V)
        v = (Av[:, :9].reshape(B, 3, 3, -1) * v_posed[:, None]).sum(2) + Av[:, 9:]        # (B, 3, V)
        return v.transpose(1, 2) + transl[:, None]
