"""Hand parts derived from a model's own skinning weights, so they are right for real MANO and for the stand-in.

A vertex belongs to the joint with the largest skinning weight. MANO joint ``j`` rotates the segment distal to it,
so for each finger chain (joints 1, 2, 3 = MCP, PIP, DIP; thumb: CMC, MCP, IP) the argmax joint gives the
segment: 0 proximal, 1 middle, 2 distal. The fingertip regions the SCM uses are the distal segments.
"""
from __future__ import annotations

import numpy as np

from ..constants import FINGER_JOINTS, N_FINGERS
from ..errors import InputError

#: finger id (0 thumb .. 4 pinky, -1 wrist/palm) and segment (0/1/2, -1) of each of the 16 MANO joints
JOINT_FINGER = np.full(16, -1, dtype=np.int64)
JOINT_SEGMENT = np.full(16, -1, dtype=np.int64)
for _f, _chain in enumerate(FINGER_JOINTS):
    for _k, _j in enumerate(_chain):
        JOINT_FINGER[_j] = _f
        JOINT_SEGMENT[_j] = _k


def labels_from_weights(weights):
    """``(finger_labels, segment_labels, scm_labels)``, each ``(V,)`` int64, from LBS weights ``(V, 16)``.

    finger: 0..4 thumb..pinky or -1 (palm); segment: 0/1/2 proximal/middle/distal or -1; scm: the finger id on
    distal-segment vertices, -1 elsewhere.
    """
    W = np.asarray(weights)
    if W.ndim != 2 or W.shape[1] != 16:
        raise InputError(f"weights must have shape (V, 16), got {W.shape}.")
    j = W.argmax(1)
    finger = JOINT_FINGER[j]
    segment = JOINT_SEGMENT[j]
    scm = np.where(segment == 2, finger, -1)
    return finger, segment, scm


def palm_normal(rest_joints) -> np.ndarray:
    """Unit vector (3,): the normal of the plane through the wrist and the index and pinky MCPs of the rest
    skeleton (21, 3), signed toward the thumb (which sits on the palm side: -y in MANO's canonical frame, for both
    hands): the direction the palm faces."""
    J = np.asarray(rest_joints, dtype=np.float64)
    if J.ndim != 2 or J.shape[0] < 21 or J.shape[1] != 3:
        raise InputError(f"rest_joints must have shape (21, 3), got {J.shape}.")
    wrist = J[0]
    n = np.cross(J[1] - wrist, J[7] - wrist)
    n /= np.linalg.norm(n)
    return -n if n @ (J[[13, 14, 15, 16]].mean(0) - wrist) < 0 else n


def pad_directions(rest_joints) -> np.ndarray:
    """Unit vectors (5, 3): the direction each finger's pad faces at rest, thumb..pinky (from the skeleton only).

    The palm normal is the normal of the plane through the wrist and the index and pinky MCPs, signed toward the
    thumb (which sits on the palm side: -y in MANO's canonical frame, for both hands). A finger's pad faces that
    normal made orthogonal to its distal bone; the thumb's pad faces the index finger's PIP.
    """
    J = np.asarray(rest_joints, dtype=np.float64)
    n = palm_normal(J)
    out = np.zeros((N_FINGERS, 3))
    for f, chain in enumerate(FINGER_JOINTS):
        d = J[16 + f] - J[chain[2]]
        d /= np.linalg.norm(d)
        target = n if f else (J[2] - J[chain[2]])
        p = target - (target @ d) * d
        out[f] = p / np.linalg.norm(p)
    return out


def pad_weights(rest_vertices, rest_joints, scm_labels, normals, sigma: float = 0.006):
    """TGC pad sets: for each finger, the distal-segment vertices on the pad side and a weight per vertex.

    A vertex of finger f's distal segment is on the pad if its rest normal points within 60 degrees of the finger's
    pad direction; its weight is ``exp(-d^2 / (2 sigma^2))`` with ``d`` its distance to the pad centre (the mean of
    those vertices, shifted halfway toward the tip). Returns ``list`` of 5 ``(ids (n,), weights (n,))`` with weights
    summing to 1.
    """
    V = np.asarray(rest_vertices, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    scm = np.asarray(scm_labels)
    pads = pad_directions(rest_joints)
    J = np.asarray(rest_joints, dtype=np.float64)
    out = []
    for f in range(N_FINGERS):
        ids = np.flatnonzero((scm == f) & (N @ pads[f] > 0.5))
        if len(ids) == 0:
            ids = np.flatnonzero(scm == f)
        centre = V[ids].mean(0)
        centre = 0.5 * (centre + 0.5 * (centre + J[16 + f]))
        d2 = ((V[ids] - centre) ** 2).sum(1)
        w = np.exp(-d2 / (2 * sigma**2))
        out.append((ids, w / w.sum()))
    return out


def finger_patches(faces, finger_labels) -> list:
    """Per finger (thumb..pinky): ``(faces (n, 3), boundary vertex ids)`` of the surface patch whose three vertices
    all carry that finger's label."""
    from .meshtools import edge_counts

    F = np.asarray(faces, dtype=np.int64)
    lab = np.asarray(finger_labels)
    out = []
    for f in range(N_FINGERS):
        Ff = F[(lab[F] == f).all(1)]
        bnd = sorted({v for e, c in edge_counts(Ff).items() if c == 1 for v in e}) if len(Ff) else []
        out.append((Ff, bnd))
    return out


def finger_volumes(vertices, faces, finger_labels) -> np.ndarray:
    """Volume (m^3) of each finger, (..., 5): its patch closed by a fan to the centroid of the patch boundary.

    Computed with the divergence theorem, so overlapping parts of a strongly bent finger still add up (the integral of
    the winding number). Works on batches ``(..., V, 3)`` of vertices.
    """
    from .meshtools import patch_volume

    V = np.asarray(vertices, dtype=np.float64)
    return np.stack([patch_volume(V, Ff, bnd) for Ff, bnd in finger_patches(faces, finger_labels)], axis=-1)
