"""Does the hand model sit on real GRAB grasps? Contact and penetration of a hand posed with GRAB's own parameters.

For every frame of a GrabNet split the right hand is posed with the frame's MANO parameters (betas 0) and the object
with its own rotation and translation (``verts @ R + t``). Per frame:

- ``contact_mm``: the smallest distance from a finger vertex (``finger_labels >= 0``) to the object surface, 0 when a
  finger vertex is inside the object;
- ``penetration_mm``: the deepest hand vertex inside the object (0 when none is).

Signed distances come from ``meshtools.SurfaceDistance`` (exact point-triangle distances, pseudo-normal signs).
Real MANO puts the fingers on the object (contact ~0) with a few millimetres of penetration; a stand-in with the
wrong finger radii, palm thickness or joint placement does not.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..hand.meshtools import SurfaceDistance


@dataclass(frozen=True)
class GrabContactStats:
    """Per-frame results (mm) of :func:`grab_contact_check`."""

    contact_mm: np.ndarray
    penetration_mm: np.ndarray
    obj_names: tuple

    @property
    def median_contact_mm(self) -> float:
        return float(np.median(self.contact_mm))

    @property
    def median_penetration_mm(self) -> float:
        return float(np.median(self.penetration_mm))

    def summary(self) -> str:
        return (f"{len(self.contact_mm)} GRAB frames: median finger-to-surface distance "
                f"{self.median_contact_mm:.2f} mm, median deepest penetration {self.median_penetration_mm:.2f} mm")


def grab_contact_check(hand, root=None, split: str = "train", frames=None, margin: float = 0.02,
                       vertex_offsets=None) -> GrabContactStats:
    """Pose ``hand`` (a right ``HandModel``) with the frames of a GrabNet split; see the module docstring.

    Args:
        root: GrabNet folder (default: ``$CLICKDIFF_GRAB_DIR`` or the shared subset).
        frames: optional indices of the frames to use (default: all).
        margin: hand vertices farther than this from the object's bounding box are skipped (metres).
        vertex_offsets: optional (778, 3) displacement added to the posed vertices (for tuning experiments).
    """
    from .grab import load_grab_split, load_object_mesh

    g = load_grab_split(root, split)
    idx = np.arange(len(g)) if frames is None else np.asarray(frames)
    with torch.no_grad():
        params = torch.as_tensor(g.params[idx], dtype=torch.float32, device=hand.device)
        verts = hand(params).vertices.double().cpu().numpy()
    if vertex_offsets is not None:
        verts = verts + np.asarray(vertex_offsets)
    finger = np.asarray(hand.finger_labels) >= 0
    contact = np.full(len(idx), np.inf)
    pen = np.zeros(len(idx))
    names = [g.obj_names[i] for i in idx]
    for name in sorted(set(names)):
        mesh = load_object_mesh(g.root, name)
        sd_fn = SurfaceDistance(mesh.vertices, mesh.faces)
        lo, hi = mesh.bounds
        rows = [n for n, nm in enumerate(names) if nm == name]
        pts, owner, is_finger = [], [], []
        for n in rows:
            i = idx[n]
            # into the object's template frame: posed = v @ R + t  ->  v = (posed - t) @ R^T
            P = (verts[n] - g.obj_transl[i]) @ g.obj_rotmat[i].astype(np.float64).T
            near = np.all((P > lo - margin) & (P < hi + margin), axis=1)
            if not (near & finger).any():
                near = near | finger
            pts.append(P[near])
            owner.append(np.full(int(near.sum()), n))
            is_finger.append(finger[near])
        sd, _ = sd_fn(np.concatenate(pts))
        owner, is_finger = np.concatenate(owner), np.concatenate(is_finger)
        np.minimum.at(contact, owner[is_finger], np.maximum(sd[is_finger], 0.0))
        np.maximum.at(pen, owner, np.maximum(-sd, 0.0))
    return GrabContactStats(contact * 1000.0, pen * 1000.0, tuple(names))
