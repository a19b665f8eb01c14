"""Rotations, once for the whole package: torch functions (differentiable, any batch shape, any dtype/device) and
numpy wrappers (float64) for the readers that work in numpy.

Convention: an axis-angle vector ``r`` (radians) is the rotation ``R = exp([r]_x)`` applied to column vectors
(``R @ v``), the convention of MANO/smplx (the 3 + 45 axis-angle entries of the 61 MANO parameters) and of
GrabNet's ``*_rhand_rotmat`` arrays.

```
axis_angle_to_matrix(aa (..., 3)) -> (..., 3, 3)     torch, Rodrigues' formula
matrix_to_axis_angle(R (..., 3, 3)) -> (..., 3)      torch, via the quaternion of the largest component (Markley),
                                                      so it is robust near 0 and pi and tolerates float32 matrices
rotation_z(angle (...,)) -> (..., 3, 3)              torch, about +z (the vertical axis of the object frame)
axis_angle_to_rotmat / rotmat_to_axis_angle          the same two conversions on numpy arrays (float64)
mirror_axis_angle(r (..., 3k))                       the left hand's pose from the right one's (x -> -x)
```
"""
from __future__ import annotations

import numpy as np
import torch

from ..errors import InputError

#: Mirror of the canonical MANO frame used for the left hand: x -> -x.
MIRROR = np.diag([-1.0, 1.0, 1.0])


# -------------------------------------------------------------------------------------------------- torch
def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: axis-angle ``(..., 3)`` (radians) -> rotation matrices ``(..., 3, 3)``.

    ``R = I + sin(t) K + (1 - cos(t)) K^2`` with ``t = |aa|`` and ``K`` the cross-product matrix of ``aa / t``
    (``t`` clamped at 1e-12, so ``aa = 0`` gives the identity and stays differentiable elsewhere)."""
    theta = aa.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    k = aa / theta
    kx, ky, kz = k.unbind(-1)
    zero = torch.zeros_like(kx)
    K = torch.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], dim=-1).reshape(*aa.shape[:-1], 3, 3)
    th = theta[..., None]
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(K)
    return eye + torch.sin(th) * K + (1 - torch.cos(th)) * (K @ K)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle ``(..., 3)`` (radians, norm in [0, pi]).

    Through the unit quaternion: of the four candidate quaternions each computed from one of its largest
    components (Markley's method), the best-conditioned one is taken and normalised, so slightly non-orthonormal
    input (float32 data) is mapped to a nearby rotation, and angles near 0 and pi are handled."""
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    q = torch.stack([
        1 + tr, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
        1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
    ], dim=-1)
    best = q.argmax(dim=-1)
    # candidate quaternions (w, x, y, z), each from its largest component
    w = torch.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    x = torch.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                     m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1)
    y = torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1],
                     1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 2, 1] + m[..., 1, 2]], -1)
    z = torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2],
                     1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1)
    cand = torch.stack([w, x, y, z], dim=-2)  # (..., 4 candidates, 4)
    quat = torch.gather(cand, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    quat = quat / quat.norm(dim=-1, keepdim=True)
    quat = torch.where(quat[..., :1] < 0, -quat, quat)
    vec = quat[..., 1:]
    sin_half = vec.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(sin_half, quat[..., :1])
    return torch.where(sin_half > 1e-8, vec / sin_half.clamp_min(1e-12) * angle, 2 * vec)


def kabsch(P: torch.Tensor, Q: torch.Tensor, w: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The rotations R (B, 3, 3), no reflection, and translations s (B, 3) that best map the points P onto Q
    (B, n, 3) each, in the weighted least-squares sense ``min sum_i w_i |R P_i + s - Q_i|^2`` (Kabsch's SVD solution;
    ``w`` (B, n), default all 1)."""
    w = torch.ones(P.shape[:2], dtype=P.dtype, device=P.device) if w is None else w
    ws = w.sum(1, keepdim=True).clamp_min(1e-12)
    cP, cQ = (w[..., None] * P).sum(1) / ws, (w[..., None] * Q).sum(1) / ws              # (B, 3)
    U, _, Vh = torch.linalg.svd(((P - cP[:, None]) * w[..., None]).transpose(1, 2) @ (Q - cQ[:, None]))
    d = torch.det(Vh.transpose(1, 2) @ U.transpose(1, 2)).sign()
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    R = Vh.transpose(1, 2) @ D @ U.transpose(1, 2)                                        # V diag(1, 1, det) U^T
    return R, cQ - (R @ cP[..., None])[..., 0]


def rotation_z(angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices about +z: ``(...,)`` radians -> ``(..., 3, 3)``."""
    c, s = torch.cos(angle), torch.sin(angle)
    z, o = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(*angle.shape, 3, 3)


# -------------------------------------------------------------------------------------------------- numpy
def rotmat_to_axis_angle(rotmat) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle ``(..., 3)`` float64 (:func:`matrix_to_axis_angle`)."""
    R = np.asarray(rotmat, dtype=np.float64)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise InputError(f"rotmat must have shape (..., 3, 3), got {R.shape}.")
    if R.size == 0:
        return np.zeros(R.shape[:-2] + (3,))
    return matrix_to_axis_angle(torch.from_numpy(np.ascontiguousarray(R))).numpy()


def axis_angle_to_rotmat(axis_angle) -> np.ndarray:
    """Axis-angle ``(..., 3)`` (radians) -> rotation matrices ``(..., 3, 3)`` float64 (:func:`axis_angle_to_matrix`)."""
    r = np.asarray(axis_angle, dtype=np.float64)
    if r.ndim < 1 or r.shape[-1] != 3:
        raise InputError(f"axis_angle must have shape (..., 3), got {r.shape}.")
    if r.size == 0:
        return np.zeros(r.shape[:-1] + (3, 3))
    return axis_angle_to_matrix(torch.from_numpy(np.ascontiguousarray(r))).numpy()


def mirror_axis_angle(axis_angle) -> np.ndarray:
    """Mirror axis-angle vectors through the x = 0 plane: ``M R(r) M = R((r_x, -r_y, -r_z))`` with
    ``M = diag(-1, 1, 1)``. Works on any array whose last axis is a multiple of 3 (e.g. (..., 45) poses)."""
    r = np.asarray(axis_angle, dtype=np.float64)
    if r.ndim < 1 or r.shape[-1] % 3 != 0:
        raise InputError(f"axis_angle must have a last axis that is a multiple of 3, got {r.shape}.")
    sign = np.tile([1.0, -1.0, -1.0], r.shape[-1] // 3)
    return r * sign
