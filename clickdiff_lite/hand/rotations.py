"""Rotation helpers shared by the hand model, the pose prior and the GRAB reader (numpy, float64).

Convention: an axis-angle vector ``r`` (radians) is the rotation ``R = exp([r]_x)`` applied to column vectors
(``R @ v``), the convention of MANO/smplx and of GrabNet's ``*_rhand_rotmat`` arrays.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError

#: Mirror of the canonical MANO frame used for the left hand: x -> -x.
MIRROR = np.diag([-1.0, 1.0, 1.0])


def rotmat_to_axis_angle(rotmat) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle ``(..., 3)`` (radians, norm in [0, pi]).

    Slightly non-orthonormal input (float32 data) is projected to the nearest rotation first.
    """
    R = np.asarray(rotmat, dtype=np.float64)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise InputError(f"rotmat must have shape (..., 3, 3), got {R.shape}.")
    lead = R.shape[:-2]
    if R.size == 0:
        return np.zeros(lead + (3,))
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(lead + (3,))


def axis_angle_to_rotmat(axis_angle) -> np.ndarray:
    """Axis-angle ``(..., 3)`` (radians) -> rotation matrices ``(..., 3, 3)``."""
    r = np.asarray(axis_angle, dtype=np.float64)
    if r.ndim < 1 or r.shape[-1] != 3:
        raise InputError(f"axis_angle must have shape (..., 3), got {r.shape}.")
    lead = r.shape[:-1]
    if r.size == 0:
        return np.zeros(lead + (3, 3))
    return Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix().reshape(lead + (3, 3))


def mirror_axis_angle(axis_angle) -> np.ndarray:
    """Mirror axis-angle vectors through the x = 0 plane: ``M R(r) M = R((r_x, -r_y, -r_z))`` with
    ``M = diag(-1, 1, 1)``. Works on any array whose last axis is a multiple of 3 (e.g. (..., 45) poses)."""
    r = np.asarray(axis_angle, dtype=np.float64)
    if r.ndim < 1 or r.shape[-1] % 3 != 0:
        raise InputError(f"axis_angle must have a last axis that is a multiple of 3, got {r.shape}.")
    sign = np.tile([1.0, -1.0, -1.0], r.shape[-1] // 3)
    return r * sign
