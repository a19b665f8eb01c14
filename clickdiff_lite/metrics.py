"""Evaluation metrics (paper Sec. 5.1, "Evaluation Metrics"; the readings where the paper is silent are stated here).

All inputs are metres (torch tensors or numpy arrays, batch first); outputs are in the units the paper
reports: **mm** for MPJPE / MRRPE / CDev / penetration depth, **cm^3** for intersection volume, **%** for
Success Rate and contact ratio. ``reduction="mean"`` (default) returns a Python float, ``"none"`` a (B,)
tensor per grasp. Grasps for which a metric is undefined (e.g. CDev without ground-truth contact) are
NaN per grasp and skipped by the mean (``nanmean``, as ARCTIC does).

=======================  ============================================================================
``mpjpe``                21 joints, each hand's root (joint 0, wrist) subtracted, mean L2 error (mm)
``mrrpe``                ||(J^a - J^b) - (Ĵ^a - Ĵ^b)|| between two roots (hand-hand, hand-object) (mm)
``cdev``                 Contact Deviation over ground-truth in-contact pairs (< 3 mm) (mm)
``click_deviation``      (grasps, clicks) distance of each click to its finger's fingertip region (mm)
``success_rate``         contact-set agreement, ``mode="precision"`` (default) or ``"iou"`` (%)
``penetration``          max penetration depth (mm) and intersection volume (cm^3)
``contact_ratio``        % of grasps with a vertex inside or within 5 mm of the object
``diversity``            mean pairwise joint distance (mm), or k-means cluster entropy (bits)
``evaluate_grasps``      all of the above in one dict whose keys name the SR mode
=======================  ============================================================================

Object arguments (``obj``) may be: an SDF with ``.query(points) -> signed distance`` (negative inside,
``objects.SDFGrid``), any callable with that signature, a ``trimesh.Trimesh`` (exact signed distance), or
object points ``(N,3)`` / ``(B,N,3)`` (unsigned distance to the nearest point: no inside test, so deep
penetration is missed; prefer an SDF).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from .constants import N_JOINTS, TAU_CONTACT
from .contact import contact_distance
from .errors import InputError, check_shape

__all__ = [
    "mpjpe",
    "mrrpe",
    "hand_root",
    "object_root",
    "cdev",
    "click_deviation",
    "contact_vertices",
    "success_rate",
    "penetration",
    "penetration_depth",
    "intersection_volume",
    "winding_number",
    "contact_ratio",
    "diversity",
    "evaluate_grasps",
    "format_metrics",
    "SR_MODES",
    "CONTACT_RATIO_TOL",
]

#: Success-Rate modes: "precision" = |A∩B| / |A| (our reading of the paper's sentence), "iou" = |A∩B| / |A∪B|.
SR_MODES = ("precision", "iou")
#: Contact-ratio tolerance (GraspTTA: inside or within 5 mm counts as contact), metres.
CONTACT_RATIO_TOL = 0.005


def _t(name: str, x, dtype=None) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        t = x
    else:
        try:
            t = torch.as_tensor(np.asarray(x))
        except Exception as e:  # pragma: no cover
            raise InputError(f"{name} must be a tensor or array, got {type(x).__name__}.") from e
    if dtype is not None:
        t = t.to(dtype)
    elif not torch.is_floating_point(t):
        t = t.float()
    return t.detach()


def _reduce(per: torch.Tensor, reduction: str):
    if reduction == "none":
        return per
    if reduction == "mean":
        return float(torch.nanmean(per.double())) if per.numel() else float("nan")
    raise InputError(f"reduction must be 'mean' or 'none', got {reduction!r}.")


# ---------------------------------------------------------------------------------------- pose errors
def mpjpe(pred_joints, gt_joints, *, reduction: str = "mean"):
    """Mean Per-Joint Position Error (mm): mean over the 21 joints of ``||(p_j - p_0) - (g_j - g_0)||``.

    Args: pred_joints, gt_joints (B, 21, 3) metres (16 MANO joints + 5 tips; joint 0 = wrist = root).
    Returns: float mm (``reduction="mean"``) or (B,) tensor.
    """
    p = _t("pred_joints", pred_joints)
    g = _t("gt_joints", gt_joints).to(p.dtype)
    check_shape("pred_joints", p, (None, N_JOINTS, 3), "Pass the 21 joints (HandModel.forward(...).joints).")
    check_shape("gt_joints", g, tuple(p.shape))
    err = ((p - p[:, :1]) - (g - g[:, :1])).norm(dim=-1).mean(-1) * 1000.0
    return _reduce(err, reduction)


def hand_root(joints) -> torch.Tensor:
    """(B, 3) the hand's root = joint 0 (wrist) of (B, 21, 3) joints."""
    j = _t("joints", joints)
    check_shape("joints", j, (None, None, 3))
    return j[:, 0]


def object_root(obj_points) -> torch.Tensor:
    """(B, 3) the object's root = centroid of its points (B, N, 3) (ARCTIC: of the non-articulated part)."""
    o = _t("obj_points", obj_points)
    check_shape("obj_points", o, (None, None, 3))
    return o.mean(1)


def mrrpe(pred_a, pred_b, gt_a, gt_b, *, reduction: str = "mean"):
    """Mean Relative-Root Position Error (paper Eq. MRRPE_{a->b}) in mm.

    ``|| (J^a - J^b) - (Ĵ^a - Ĵ^b) ||`` with roots J (B, 3) in metres: a hand root is joint 0
    (``hand_root(joints)``), the object root its centroid (``object_root(points)``). Use it hand-hand
    (right wrist vs left wrist) or hand-object. Returns float mm or (B,) tensor.
    """
    pa, pb, ga, gb = (_t(n, v) for n, v in (("pred_a", pred_a), ("pred_b", pred_b), ("gt_a", gt_a), ("gt_b", gt_b)))
    for n, v in (("pred_a", pa), ("pred_b", pb), ("gt_a", ga), ("gt_b", gb)):
        check_shape(n, v, (None, 3), "Pass root positions (B, 3): hand_root(joints) or object_root(points).")
    err = ((ga - gb) - (pa - pb).to(ga.dtype)).norm(dim=-1) * 1000.0
    return _reduce(err, reduction)


# ------------------------------------------------------------------------------------- contact metrics
def cdev(pred_hand_vertices, gt_hand_vertices, obj_points, *, pred_obj_points=None, tau: float = TAU_CONTACT,
         reduction: str = "mean"):
    """Contact Deviation (paper section 5.1, CDev; ARCTIC ``cdev/ho``) in mm.

    Ground-truth pairs: every GT hand vertex h_i closer than ``tau`` (3 mm) to the object, paired with its
    nearest object point o_i. CDev = mean over those pairs of ``||ĥ_i - ô_i||``: the predicted vertex with
    the same index against the same object point (the object is fixed for generated grasps, so
    ``ô = o`` unless ``pred_obj_points`` is given). Strictly ``< tau`` as in the paper (ARCTIC uses <=).

    Args:
        pred_hand_vertices, gt_hand_vertices: (B, V, 3) metres, same topology.
        obj_points: (B, N, 3) or (N, 3) object points (sampled surface or mesh vertices), metres.
        pred_obj_points: optional predicted object points, same shape (moving objects).
    Returns: float mm (mean over grasps with GT contact) or (B,) tensor (NaN where no GT pair).
    """
    ph, gh = _t("pred_hand_vertices", pred_hand_vertices), _t("gt_hand_vertices", gt_hand_vertices)
    check_shape("gt_hand_vertices", gh, (None, None, 3))
    check_shape("pred_hand_vertices", ph, tuple(gh.shape))
    o = _t("obj_points", obj_points).to(gh.dtype)
    if o.dim() == 2:
        o = o[None]
    o = o.expand(gh.shape[0], -1, -1) if o.shape[0] == 1 else o
    check_shape("obj_points", o, (gh.shape[0], None, 3))
    po = o if pred_obj_points is None else _t("pred_obj_points", pred_obj_points).to(gh.dtype).reshape(o.shape)
    d, idx = contact_distance(gh, o, return_index=True)  # (B, V): GT vertex -> nearest object point
    pair = d < tau
    b = torch.arange(gh.shape[0])[:, None].expand_as(idx)
    dev = (ph.to(gh.dtype) - po[b, idx]).norm(dim=-1)  # (B, V)
    cnt = pair.sum(1)
    per = torch.where(cnt > 0, (dev * pair).sum(1) / cnt.clamp_min(1), torch.full_like(dev[:, 0], float("nan")))
    return _reduce(per * 1000.0, reduction)


def click_deviation(vertices, clicks, scm_labels) -> np.ndarray:
    """Click deviation (S, K) in mm: for grasp s and click k, the distance from the clicked point to the nearest
    vertex of the clicked finger's fingertip region (``scm_labels == finger``; all vertices where the labels give
    the finger none) of grasp s. The click-time analogue of CDev (:func:`cdev` needs a ground-truth hand; here the
    "contacts" are the clicks). Per grasp: ``.mean(1)``.

    Args:
        vertices: (S, V, 3) hand vertices, metres (a tensor or an array).
        clicks: K clicks, each a :class:`~clickdiff_lite.contact.Click`, its ``to_dict()`` form or a tuple
            ``(point (3,), finger[, radius])`` (:meth:`Click.coerce <clickdiff_lite.contact.Click.coerce>`).
        scm_labels: (V,) fingertip region per vertex (0..4, -1 elsewhere; ``HandModel.scm_labels``).
    """
    from .contact import Click

    v = _t("vertices", vertices, torch.float64).numpy()
    if v.ndim != 3 or v.shape[-1] != 3:
        raise InputError(f"vertices must have shape (S, V, 3), got {tuple(v.shape)}.")
    lab = np.asarray(scm_labels.detach().cpu() if isinstance(scm_labels, torch.Tensor) else scm_labels).reshape(-1)
    if lab.shape[0] != v.shape[1]:
        raise InputError(f"scm_labels must have one label per vertex ({v.shape[1]}), got {lab.shape[0]}.")
    out = np.zeros((v.shape[0], len(clicks)))
    for k, c in enumerate(clicks):
        c = Click.coerce(c, k=k)
        sel = lab == c.finger
        region = v[:, sel] if sel.any() else v  # (S, R, 3)
        out[:, k] = np.linalg.norm(region - np.asarray(c.point, dtype=np.float64), axis=-1).min(1) * 1000.0
    return out


def _signed_distance(points: torch.Tensor, obj) -> torch.Tensor:
    """(B, V) signed distance (m, negative inside) from (B, V, 3) points to ``obj`` (see module docstring)."""
    if hasattr(obj, "query") and callable(obj.query):
        return torch.as_tensor(obj.query(points)).detach().to(points.dtype)
    try:
        import trimesh

        if isinstance(obj, trimesh.Trimesh):
            # trimesh's signed distance is positive inside: flip to our convention
            out = [-np.asarray(trimesh.proximity.signed_distance(obj, p.double().cpu().numpy())) for p in points]
            return torch.as_tensor(np.stack(out), dtype=points.dtype, device=points.device)
    except ImportError:  # pragma: no cover
        pass
    if callable(obj):
        return torch.as_tensor(obj(points)).detach().to(points.dtype)
    o = _t("obj", obj).to(points.dtype)
    if o.dim() == 2:
        o = o[None]
    return contact_distance(points, o.to(points.device))


def contact_vertices(hand_vertices, obj, tau: float = TAU_CONTACT) -> torch.Tensor:
    """(B, V) bool: hand vertices inside the object or within ``tau`` of its surface (signed distance < tau)."""
    h = _t("hand_vertices", hand_vertices)
    check_shape("hand_vertices", h, (None, None, 3))
    return _signed_distance(h, obj) < tau


def success_rate(pred_hand_vertices, gt_hand_vertices, obj, *, mode: str = "precision", tau: float = TAU_CONTACT,
                 reduction: str = "mean"):
    """Success Rate (%), paper Sec. 5.1 (its definition is garbled; this is our reading, stated below).

    A = generated-hand vertices in contact (inside the object or within ``tau`` = 3 mm), B = the same set
    for the ground-truth hand (vertex indices, same topology).

    - ``mode="precision"`` (default): ``|A ∩ B| / |A| x 100``, how much of the generated contact lies where
      the real hand touched; a grasp with ``A = ∅`` scores 0 (it generated no contact).
    - ``mode="iou"``: ``|A ∩ B| / |A ∪ B| x 100``; NaN when both are empty (skipped by the mean).

    Always say which mode a table shows (``evaluate_grasps`` names it in its keys).
    Returns float % or (B,) tensor.
    """
    if mode not in SR_MODES:
        raise InputError(f"mode must be one of {SR_MODES}, got {mode!r}.")
    a = contact_vertices(pred_hand_vertices, obj, tau)
    b = contact_vertices(gt_hand_vertices, obj, tau)
    if a.shape != b.shape:
        raise InputError(f"pred and gt hands must have the same shape, got {tuple(a.shape)} and {tuple(b.shape)}.")
    inter = (a & b).sum(1).double()
    if mode == "precision":
        na = a.sum(1).double()
        per = torch.where(na > 0, inter / na.clamp_min(1), torch.zeros_like(na))
    else:
        nu = (a | b).sum(1).double()
        per = torch.where(nu > 0, inter / nu.clamp_min(1), torch.full_like(nu, float("nan")))
    return _reduce(per * 100.0, reduction)


def contact_ratio(hand_vertices, obj, *, tol: float = CONTACT_RATIO_TOL) -> float:
    """% of grasps with at least one hand vertex inside the object or within ``tol`` (5 mm, GraspTTA) of it."""
    return float(contact_vertices(hand_vertices, obj, tol).any(1).double().mean() * 100.0)


# ----------------------------------------------------------------------------------------- penetration
def penetration_depth(hand_vertices, sdf, *, reduction: str = "mean"):
    """Maximum penetration depth (mm): ``max(0, -min_v sdf(v))`` over the hand vertices (0 if none inside).

    ``sdf``: an object SDF (``.query``), callable or mesh, negative inside (see the module docstring).
    """
    h = _t("hand_vertices", hand_vertices)
    check_shape("hand_vertices", h, (None, None, 3))
    s = _signed_distance(h, sdf)
    return _reduce((-s).amax(1).clamp_min(0.0) * 1000.0, reduction)


def winding_number(points, vertices, faces, *, chunk_elements: int = 1 << 22) -> torch.Tensor:
    """Generalised winding number of a closed triangle mesh at query points (Jacobson et al. 2013).

    ``w(p) = sum_faces Omega_f(p) / (4 pi)`` with the solid angle of Van Oosterom & Strackee; ~±1 inside a
    closed mesh (sign = face orientation), ~0 outside. Args: points (P, 3), vertices (V, 3), faces (F, 3)
    int. Returns (P,) float64.
    """
    p = _t("points", points).double()
    v = _t("vertices", vertices).double().to(p.device)
    f = torch.as_tensor(np.asarray(faces), dtype=torch.long, device=p.device)
    tri = v[f]  # (F, 3, 3)
    out = []
    ps = max(1, chunk_elements // max(1, f.shape[0]))
    for p0 in range(0, p.shape[0], ps):
        r = tri[None] - p[p0:p0 + ps, None, None, :]  # (p, F, 3, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = a.norm(dim=-1), b.norm(dim=-1), c.norm(dim=-1)
        num = (a * torch.cross(b, c, dim=-1)).sum(-1)
        den = la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb
        out.append((2.0 * torch.atan2(num, den)).sum(-1) / (4.0 * math.pi))
    return torch.cat(out) if out else p.new_zeros(0)


def intersection_volume(hand_vertices, faces_closed, sdf, *, pitch: float = 0.001, reduction: str = "mean"):
    """Hand-object intersection volume (cm^3) by voxelisation (HALO / ContactGen ``intersection_eval`` style).

    A regular grid of voxel centres at ``pitch`` (default 1 mm, as contactgen#9) over the hand's bounding box;
    a centre counts when it is inside the object (``sdf < 0``) and inside the closed hand mesh
    (``|winding number| > 0.5`` with ``HandModel.faces_closed``). Volume = count x pitch^3.

    Args: hand_vertices (B, V, 3) m; faces_closed (F, 3) int; sdf: object SDF / callable / mesh (negative inside).
    Returns float cm^3 or (B,) tensor.
    """
    h = _t("hand_vertices", hand_vertices)
    check_shape("hand_vertices", h, (None, None, 3))
    if not pitch > 0:
        raise InputError(f"pitch must be a positive voxel size in metres, got {pitch}.")
    vols = []
    for hb in h:
        lo, hi = hb.amin(0), hb.amax(0)
        axes = [torch.arange(float(lo[i]) + pitch / 2, float(hi[i]), pitch, dtype=torch.float64) for i in range(3)]
        grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        count = 0
        for g0 in range(0, grid.shape[0], 1 << 18):
            g = grid[g0:g0 + (1 << 18)].to(h.device)
            inside_obj = _signed_distance(g[None].to(h.dtype), sdf)[0] < 0
            g = g[inside_obj]
            if g.shape[0]:
                count += int((winding_number(g, hb, faces_closed).abs() > 0.5).sum())
        vols.append(count * pitch ** 3 * 1e6)
    return _reduce(torch.tensor(vols, dtype=torch.float64), reduction)


def penetration(hand_vertices, sdf, faces_closed=None, *, pitch: float = 0.001, reduction: str = "mean") -> dict:
    """Penetration of generated hands into the object.

    Returns ``{"depth_mm": ..., "volume_cm3": ...}``: the maximum depth of a hand vertex inside the object
    (``penetration_depth``, via the SDF) and the intersection volume by voxelisation of the closed hand mesh
    (``intersection_volume``; only when ``faces_closed`` is given, else NaN).
    """
    out = {"depth_mm": penetration_depth(hand_vertices, sdf, reduction=reduction)}
    if faces_closed is not None:
        out["volume_cm3"] = intersection_volume(hand_vertices, faces_closed, sdf, pitch=pitch, reduction=reduction)
    else:
        out["volume_cm3"] = float("nan") if reduction == "mean" else torch.full((len(hand_vertices),), float("nan"))
    return out


# ------------------------------------------------------------------------------------------- diversity
def diversity(joints, *, mode: str = "pairwise", k: int = 8, seed: int = 0) -> float:
    """Spread of a set of grasps of one object.

    - ``mode="pairwise"`` (default): mean over all pairs of grasps (i < j) of the mean per-joint distance
      between their 21 joints in the object frame, in mm (no root alignment: where the hand is matters).
    - ``mode="entropy"``: k-means (``k`` clusters, seeded, 50 Lloyd iterations) on the flattened joints;
      the entropy of the cluster sizes in bits (0 = all grasps alike, log2(k) = evenly spread), as in
      GraspTTA / GanHand-style diversity.

    Args: joints (B, 21, 3) metres (B >= 2).
    """
    j = _t("joints", joints).double()
    check_shape("joints", j, (None, None, 3), "Pass (B, 21, 3) joints of B grasps.")
    B = j.shape[0]
    if B < 2:
        raise InputError(f"diversity needs at least 2 grasps, got {B}.")
    if mode == "pairwise":
        d = (j[:, None] - j[None]).norm(dim=-1).mean(-1)  # (B, B)
        iu = torch.triu_indices(B, B, 1)
        return float(d[iu[0], iu[1]].mean() * 1000.0)
    if mode != "entropy":
        raise InputError(f"mode must be 'pairwise' or 'entropy', got {mode!r}.")
    x = j.reshape(B, -1)
    k = int(min(k, B))
    g = torch.Generator().manual_seed(seed)
    cent = x[torch.randperm(B, generator=g)[:k]].clone()
    for _ in range(50):
        assign = torch.cdist(x, cent).argmin(1)
        for c in range(k):
            m = assign == c
            if m.any():
                cent[c] = x[m].mean(0)
    counts = torch.bincount(torch.cdist(x, cent).argmin(1), minlength=k).double()
    p = counts[counts > 0] / B
    return float(-(p * torch.log2(p)).sum())


# ----------------------------------------------------------------------------------------------- tables
def evaluate_grasps(pred_joints, gt_joints, pred_vertices, gt_vertices, obj_points, *, sdf=None, faces_closed=None,
                    sr_mode: str = "precision", pitch: float = 0.001) -> dict:
    """All single-hand metrics for B generated grasps against B ground-truth grasps of one object.

    Keys (units in the name): ``mpjpe_mm``, ``mrrpe_ho_mm`` (wrist vs object centroid), ``cdev_mm``,
    ``sr_<mode>_pct`` (the SR mode is in the key), ``contact_ratio_pct``, ``diversity_mm``, and with an
    ``sdf``: ``penetration_depth_mm``, ``intersection_volume_cm3`` (the latter also needs ``faces_closed``).
    Contact sets use the SDF when given, else the object points.
    """
    obj = sdf if sdf is not None else obj_points
    op = _t("obj_points", obj_points)
    op = op[None] if op.dim() == 2 else op
    B = _t("pred_joints", pred_joints).shape[0]
    op = op.expand(B, -1, -1) if op.shape[0] == 1 else op
    out = {
        "mpjpe_mm": mpjpe(pred_joints, gt_joints),
        "mrrpe_ho_mm": mrrpe(hand_root(pred_joints), object_root(op), hand_root(gt_joints), object_root(op)),
        "cdev_mm": cdev(pred_vertices, gt_vertices, op),
        f"sr_{sr_mode}_pct": success_rate(pred_vertices, gt_vertices, obj, mode=sr_mode),
        "contact_ratio_pct": contact_ratio(pred_vertices, obj),
    }
    if B >= 2:
        out["diversity_mm"] = diversity(pred_joints)
    if sdf is not None:
        out["penetration_depth_mm"] = penetration_depth(pred_vertices, sdf)
        if faces_closed is not None:
            out["intersection_volume_cm3"] = intersection_volume(pred_vertices, faces_closed, sdf, pitch=pitch)
    return out


_LABELS = {
    "mpjpe_mm": "MPJPE (mm)",
    "mrrpe_ho_mm": "MRRPE hand-object (mm)",
    "mrrpe_rl_mm": "MRRPE right-left (mm)",
    "cdev_mm": "CDev (mm)",
    "sr_precision_pct": "Success Rate, |A∩B|/|A| (%)",
    "sr_iou_pct": "Success Rate, IoU |A∩B|/|A∪B| (%)",
    "contact_ratio_pct": "Contact ratio (%)",
    "diversity_mm": "Diversity, mean pairwise joint dist. (mm)",
    "penetration_depth_mm": "Penetration depth (mm)",
    "intersection_volume_cm3": "Intersection volume (cm^3)",
}


def format_metrics(metrics: dict, title: str = "") -> str:
    """A plain-text two-column table of ``evaluate_grasps`` output, with units and the SR mode spelled out."""
    rows = [(_LABELS.get(k, k), v) for k, v in metrics.items()]
    w = max(len(r[0]) for r in rows) if rows else 10
    lines = [title] if title else []
    lines += [f"{name:<{w}}  {val:10.3f}" if isinstance(val, (int, float)) else f"{name:<{w}}  {val}" for name, val in rows]
    return "\n".join(lines)
