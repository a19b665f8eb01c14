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
is 3 small batched products instead of smplx's 15 one-joint products. The skinning blends each vertex's rotation
(one (B 9, J) @ (J, V) product) and shift (one (B 3, J) @ (J, V) product) in a coordinate-major layout (B, 3, V), so
applying them is element-wise (no batched 3 x 3 products, no sums over a length-3 axis, which are slow in torch).
The backward pass is written out (:meth:`FixedShapeHand._backward`: the same steps in reverse, the chain rule by
hand; Rodrigues' formula through SO(3)'s right Jacobian, :func:`_rodrigues_grad`), where autograd's graph had a
node for every small operation of the forward pass. It gives the same vertices as :class:`~clickdiff_lite.hand.mano.HandModel`
(``tests/test_fixed_shape.py``: to 1e-6 m, and the same gradients).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..errors import check_shape

__all__ = ["FixedShapeHand"]


def _levels(parents: np.ndarray) -> list[np.ndarray]:
    """Joint ids grouped by their depth in the tree (root excluded), shallowest first."""
    depth = np.zeros(len(parents), dtype=np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [np.nonzero(depth == d)[0] for d in range(1, int(depth.max()) + 1)]


#: K = [k]x as (k @ _CROSS).reshape(3, 3): K_ij = -eps_ijk k_k (the cross-product matrix of k)
_CROSS = torch.tensor([[0, 0, 0, 0, 0, -1, 0, 1, 0],
                       [0, 0, 1, 0, 0, 0, -1, 0, 0],
                       [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=torch.float32)


def _rodrigues(aa: Tensor) -> Tensor:
    """Axis-angle (..., 3) (radians) -> rotations (..., 3, 3): ``R = cos(t) I + sin(t) [k]x + (1 - cos(t)) k k^T``
    with ``t = |aa|`` (clamped at 1e-12) and ``k = aa / t``. Rodrigues' formula, as
    :func:`~clickdiff_lite.hand.rotations.axis_angle_to_matrix` (the same rotations to float rounding), in fewer
    operations; no autograd graph is needed (:func:`_rodrigues_grad` is its gradient)."""
    theta = (aa * aa).sum(-1, keepdim=True).sqrt().clamp_min(1e-12)             # (..., 1)
    k = aa / theta
    c, s = theta.cos(), theta.sin()
    K = k @ _CROSS.to(aa)                                                        # (..., 9)
    kk = (k[..., :, None] * k[..., None, :]).flatten(-2)                         # (..., 9)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).reshape(9)
    return (c * eye + s * K + (1.0 - c) * kk).reshape(*aa.shape[:-1], 3, 3)


def _rodrigues_grad(aa: Tensor, R: Tensor, G: Tensor) -> Tensor:
    """The gradient (..., 3) with respect to aa (..., 3) of a loss whose gradient with respect to R = exp([aa]x)
    (..., 3, 3) is G. A change d of aa turns R into R exp([J_r d]x), J_r the right Jacobian of SO(3), so
    dL = <G, R [J_r d]x> = (J_r d) . m with m = vee(R^T G - G^T R); the gradient is J_r^T m =
    m + a (aa x m) + b (aa x (aa x m)), a = (1 - cos t) / t^2, b = (t - sin t) / t^3 (Taylor series below 1e-2 rad)."""
    M = R.transpose(-1, -2) @ G
    m = torch.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1)
    t2 = (aa * aa).sum(-1, keepdim=True)
    t = t2.sqrt()
    small = t < 1e-2
    ts = torch.where(small, torch.ones_like(t), t)
    a = torch.where(small, 0.5 - t2 / 24.0, (1.0 - ts.cos()) / (ts * ts))
    b = torch.where(small, 1.0 / 6.0 - t2 / 120.0, (ts - ts.sin()) / (ts * ts * ts))
    am = torch.linalg.cross(aa, m, dim=-1)
    return m + a * am + b * torch.linalg.cross(aa, am, dim=-1)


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
        """Posed vertices (B, V, 3), metres, of orient (B, 3), pose (B, 45) (axis-angle, radians) and transl (B, 3)
        (metres). Differentiable in the three: the backward pass is written out (:class:`_PosedVertices`), one
        pass over the chain instead of autograd's graph of every small operation."""
        if torch.is_grad_enabled() and (orient.requires_grad or pose.requires_grad or transl.requires_grad):
            return _PosedVertices.apply(orient, pose, transl, self)
        return self._forward(orient, pose, transl)[0].transpose(1, 2)

    def _forward(self, orient: Tensor, pose: Tensor, transl: Tensor):
        """The forward pass: vertices (B, 3, V) coordinate-major, and what the backward pass reads."""
        B, J = orient.shape[0], self.n_joints
        full = torch.cat([orient, pose], dim=1) + self.pose_mean                          # (B, 3 J)
        R_loc = _rodrigues(full.reshape(B, J, 3))                                         # (B, J, 3, 3)
        eye = torch.eye(3, dtype=R_loc.dtype, device=R_loc.device)
        feat = (R_loc[:, 1:] - eye).reshape(B, -1)                                        # (B, 9 (J-1))
        v_posed = self.v_shaped_t + (feat @ self.posedirs_t).reshape(B, 3, -1)            # (B, 3, V)
        # the chain, level by level: world rotation R and position t of every joint
        R_all = torch.cat([R_loc[:, :1], R_loc.new_zeros(B, J - 1, 3, 3)], 1)              # the root's, then
        t_all = torch.cat([self.offsets[:, :1], R_loc.new_zeros(B, J - 1, 3)], 1)          # filled level by level
        for ids, par in self.levels:
            Rp, tp = R_all.index_select(1, par), t_all.index_select(1, par)               # (B, n, 3, 3), (B, n, 3)
            R_all = R_all.index_copy(1, ids, Rp @ R_loc[:, ids])
            t_all = t_all.index_copy(1, ids, tp + (Rp @ self.offsets[:, ids, :, None])[..., 0])
        # skinning: the transform of joint j maps a rest point x to R_j (x - J_j) + t_j. Each vertex's blend of the
        # joints' rotations and of their shifts is a (B 9, J) @ (J, V) and a (B 3, J) @ (J, V) product; the rotations
        # are laid out column-major ([k][i]: Rv[:, k] is column k of every vertex's blended rotation, (B, 3, V)
        # contiguous), so applying them is three element-wise products on (B, 3, V) (no 3 x 3 products over the
        # vertices, no reductions over a length-3 axis, which are slow in torch)
        shift = t_all - (R_all * self.joints[:, :, None, :]).sum(-1)                      # (B, J, 3)
        Rc = R_all.transpose(2, 3).reshape(B, J, 9).transpose(1, 2).reshape(B * 9, J)     # (B 9, J) [k][i]
        Rv = (Rc @ self.weights_t).reshape(B, 3, 3, -1)                                    # (B, k, i, V)
        sv = (shift.transpose(1, 2).reshape(B * 3, J) @ self.weights_t).reshape(B, 3, -1)  # (B, 3, V)
        r0, r1, r2 = Rv.unbind(1)
        p0, p1, p2 = v_posed.unsqueeze(2).unbind(1)                                        # (B, 1, V) each
        v = r0 * p0 + r1 * p1 + r2 * p2 + (sv + transl[:, :, None])                         # (B, 3, V)
        return v, (full, R_loc, R_all, Rv, v_posed)

    def _backward(self, gv: Tensor, saved) -> tuple[Tensor, Tensor, Tensor]:
        """The gradients (orient (B, 3), pose (B, 45), transl (B, 3)) of a loss whose gradient with respect to the
        vertices is gv (B, 3, V): the forward pass's steps in reverse (the chain rule written out)."""
        full, R_loc, R_all, Rv, v_posed = saved
        B, J = full.shape[0], self.n_joints
        g_transl = gv.sum(-1)                                                              # (B, 3)
        # skinning: v_i = sum_k Rv[k, i] vp_k + sv_i
        g_shift = (gv.reshape(B * 3, -1) @ self.weights).reshape(B, 3, J).transpose(1, 2)  # (B, J, 3)
        g_Rv = v_posed[:, :, None, :] * gv[:, None, :, :]                                  # (B, k, i, V)
        g_R = (g_Rv.reshape(B * 9, -1) @ self.weights).reshape(B, 3, 3, J).permute(0, 3, 2, 1)  # (B, J, i, k)
        g_vp = (Rv * gv[:, None]).sum(2)                                                   # (B, 3, V)
        g_feat = (g_vp.reshape(B, -1) @ self.posedirs_t.T).reshape(B, J - 1, 3, 3)
        # shift_j = t_j - R_j J_j
        g_t = g_shift.clone()
        g_R = g_R - g_shift[..., :, None] * self.joints[:, :, None, :]
        g_loc = torch.cat([g_R.new_zeros(B, 1, 3, 3), g_feat], 1)                          # (B, J, 3, 3)
        # the chain, deepest level first: R_j = R_p R_loc_j, t_j = t_p + R_p offset_j
        for ids, par in reversed(self.levels):
            gR_j, gt_j = g_R[:, ids], g_t[:, ids]
            Rp, Rl = R_all.index_select(1, par), R_loc[:, ids]
            g_loc = g_loc.index_add(1, ids, Rp.transpose(-1, -2) @ gR_j)
            g_Rp = gR_j @ Rl.transpose(-1, -2) + gt_j[..., :, None] * self.offsets[:, ids, None, :]
            g_R = g_R.index_add(1, par, g_Rp)
            g_t = g_t.index_add(1, par, gt_j)
        g_loc = g_loc.index_add(1, g_loc.new_zeros(1, dtype=torch.long), g_R[:, :1])      # the root: R_0 = R_loc_0
        g_full = _rodrigues_grad(full.reshape(B, J, 3), R_loc, g_loc).reshape(B, -1)      # Rodrigues' formula
        return g_full[:, :3], g_full[:, 3:], g_transl


class _PosedVertices(torch.autograd.Function):
    """:meth:`FixedShapeHand.__call__` with its backward pass written out (:meth:`FixedShapeHand._backward`)."""

    @staticmethod
    def forward(ctx, orient, pose, transl, layer):
        v, saved = layer._forward(orient, pose, transl)
        ctx.layer, ctx.saved = layer, saved
        return v.transpose(1, 2)

    @staticmethod
    def backward(ctx, grad):
        g_orient, g_pose, g_transl = ctx.layer._backward(grad.transpose(1, 2).contiguous(), ctx.saved)
        ctx.saved = None
        return g_orient, g_pose, g_transl, None
