"""Tiny grasp-like :class:`GraspSamples` for the model tests (seconds to build, no dataset needed).

Each sample: a hand in a perturbed mean grasp pose (the committed grasp prior) with a random global rotation; the
object is a sphere (N surface points) centred on the fingertips' centroid with a radius such that the tips touch
it; everything is then expressed in the object frame (object centroid at the origin, ``transl`` adjusted). The
SCM uses a wider threshold (1 cm) than the real one so that every toy sample has touched points.
"""
from __future__ import annotations

import torch

from clickdiff_lite.constants import TIP_VERTEX_IDS
from clickdiff_lite.contact import (binary_map, contact_distance, contact_heatmap, gaussian_map,
                                    semantic_contact_map)
from clickdiff_lite.data.dataset import GraspSamples
from clickdiff_lite.hand.prior import load_grasp_prior


def toy_samples(hand, s: int = 8, n: int = 128, seed: int = 0, n_objects: int = 2) -> GraspSamples:
    g = torch.Generator().manual_seed(seed)
    prior = load_grasp_prior()
    mano = torch.zeros(s, 61)
    mano[:, 0:3] = 2.0 * (torch.rand(s, 3, generator=g) - 0.5)
    mano[:, 3:48] = torch.as_tensor(prior.mean, dtype=torch.float32) + 0.1 * torch.randn(s, 45, generator=g)
    with torch.no_grad():
        out = hand(mano)
    tips = out.vertices[:, list(TIP_VERTEX_IDS)]                         # (s, 5, 3)
    centre = tips.mean(1)                                                # (s, 3)
    radius = (tips - centre[:, None]).norm(dim=-1).median(1).values * 0.95  # (s,)
    dirs = torch.nn.functional.normalize(torch.randn(s, n, 3, generator=g), dim=-1)
    pts = dirs * radius[:, None, None]                                   # object frame: centred sphere
    mano[:, 48:51] -= centre                                             # the hand moves into that frame
    with torch.no_grad():
        out = hand(mano)
    d = contact_distance(pts, out.vertices)
    b = binary_map(d)
    return GraspSamples(
        obj_points=pts, obj_normals=dirs, mano=mano, hand_vertices=out.vertices, hand_joints=out.joints,
        contact_distance=d, contact_heatmap=contact_heatmap(d), binary=b, gaussian=gaussian_map(pts, b).float(),
        scm=semantic_contact_map(pts, out.vertices, hand.scm_labels, tau=0.01).float(),
        object_names=[f"sphere{i % n_objects}" for i in range(s)], split="train", source="toy",
        meta={"radius": radius.tolist()})
