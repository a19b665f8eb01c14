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
``diversity``            mean pairwise joint distance (mm); HALO's k-means entropy (nats) and cluster size (cm)
``evaluate_grasps``      all of the above in one dict whose keys name the SR mode
=======================  ============================================================================

The code each metric follows (re-derived from reading it, never copied): MPJPE / MRRPE / CDev - ARCTIC,
zc-alexfan/arctic ``src/utils/eval_modules.py`` (``eval_mpjpe_ra``, ``eval_cdev``) and ``common/metrics.py``
(``compute_mrrpe``, ``contact_deviation``); penetration depth and contact ratio - GraspTTA, hwjiang1510/GraspTTA
``metric/penetration.py`` / ``metric/contactutils.py``; intersection volume - HALO, korrawe/halo
``halo/utils/intersection.py`` (``intersection_eval``); diversity entropy / cluster size - korrawe/halo
``halo/evaluate_cluster.py`` (``diversity``); simulation displacement - hwjiang1510/GraspTTA ``metric/simulate.py``
(:mod:`clickdiff_lite.simulation`). The Success Rate is the paper's own (no public code): our reading is stated.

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
    "voxel_inside_mesh",
    "contact_ratio",
    "diversity",
    "canonical_joints",
    "evaluate_grasps",
    "format_metrics",
    "SR_MODES",
    "CONTACT_RATIO_TOL",
    "CONTACT_RATIO_MODES",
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
    """Mean Per-Joint Position Error (mm): mean over the 21 joints of ``||(p_j - p_0) - (g_j - g_0)||``
    (root-aligned, as zc-alexfan/arctic ``src/utils/eval_modules.py`` ``eval_mpjpe_ra``).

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
    """Mean Relative-Root Position Error (paper Eq. 13) in mm (zc-alexfan/arctic ``common/metrics.py``
    ``compute_mrrpe``).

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
    """Contact Deviation (paper Sec. 5.1, Eq. 14; ARCTIC ``cdev/ho``: zc-alexfan/arctic ``common/metrics.py``
    ``contact_deviation``) in mm.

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


#: Contact-ratio conventions: "graspTTA" (a vertex inside or within 5 mm) | "penetration" (HALO / ContactGen:
#: a vertex inside the object).
CONTACT_RATIO_MODES = ("grasptta", "penetration")


def contact_ratio(hand_vertices, obj, *, tol: float = CONTACT_RATIO_TOL, mode: str = "grasptta") -> float:
    """% of grasps in contact with the object, two conventions that differ a lot on the same hands (25 % vs 64 %
    in one check), so a table must say which:

    - ``mode="grasptta"`` (default; hwjiang1510/GraspTTA ``metric/contactutils.py``): at least one hand vertex
      inside the object or within ``tol`` (5 mm) of it;
    - ``mode="penetration"`` (HALO / ContactGen's evaluation): at least one hand vertex inside the object.
    """
    if mode not in CONTACT_RATIO_MODES:
        raise InputError(f"mode must be one of {CONTACT_RATIO_MODES}, got {mode!r}.")
    return float(contact_vertices(hand_vertices, obj, tol if mode == "grasptta" else 0.0).any(1).double().mean()
                 * 100.0)


# ----------------------------------------------------------------------------------------- penetration
def penetration_depth(hand_vertices, sdf, *, reduction: str = "mean"):
    """Maximum penetration depth (mm): ``max(0, -min_v sdf(v))`` over the hand vertices (0 if none inside), as
    hwjiang1510/GraspTTA ``metric/penetration.py`` (the deepest hand vertex inside the object).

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


def voxel_inside_mesh(vertices, faces, lo, shape, pitch: float) -> np.ndarray:
    """Which voxel centres of a regular grid lie inside a closed triangle mesh: (nx, ny, nz) bool.

    The centres are ``lo + (i + 1/2) * pitch`` (``lo`` (3,) metres, ``shape`` (nx, ny, nz), ``pitch`` metres).
    Exact for a closed mesh (no sampling of the surface): each z-column of centres is cut by the triangles it
    passes through, and a centre is inside when an odd number of crossings lie below it (ray parity). The columns
    are shifted by 1e-7 voxel-widths in x and y so that none passes exactly through an edge or a vertex.
    Cost ~ (triangles x columns they cover) + voxels: a hand at 1 mm in ~10 ms.

    Args: vertices (V, 3) metres; faces (F, 3) int (closed, e.g. ``HandModel.faces_closed``; orientation does not
    matter). A mesh that is not closed gives columns with an odd number of crossings: its inside is undefined.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"vertices must be (V, 3) and faces (F, 3), got {v.shape} and {f.shape}.")
    if not pitch > 0:
        raise InputError(f"pitch must be a positive voxel size in metres, got {pitch}.")
    nx, ny, nz = (int(n) for n in shape)
    out = np.zeros((max(nx, 0), max(ny, 0), max(nz, 0)), dtype=bool)
    if out.size == 0 or len(f) == 0:
        return out
    p = (v - (np.asarray(lo, dtype=np.float64) + 0.5 * pitch)) / pitch  # in voxel units, centre 0 at 0
    px, py, pz = p[:, 0] - 1.3e-7, p[:, 1] - 0.7e-7, p[:, 2]
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    tx, ty = np.stack([px[a], px[b], px[c]], 1), np.stack([py[a], py[b], py[c]], 1)  # (F, 3)
    i0 = np.clip(np.ceil(tx.min(1)), 0, nx).astype(np.int64)
    i1 = np.clip(np.floor(tx.max(1)), -1, nx - 1).astype(np.int64)
    j0 = np.clip(np.ceil(ty.min(1)), 0, ny).astype(np.int64)
    j1 = np.clip(np.floor(ty.max(1)), -1, ny - 1).astype(np.int64)
    wi, wj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    cnt = wi * wj
    tri = np.repeat(np.arange(len(f)), cnt)  # one row per (triangle, column in its xy box)
    if tri.size == 0:
        return out
    local = np.arange(tri.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ci, cj = i0[tri] + local // wj[tri], j0[tri] + local % wj[tri]
    ax, ay, bx, by, cx, cy = tx[tri, 0], ty[tri, 0], tx[tri, 1], ty[tri, 1], tx[tri, 2], ty[tri, 2]
    det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
    ok = np.abs(det) > 1e-12  # a triangle seen edge-on from +z is crossed by no column
    det = np.where(ok, det, 1.0)
    l1 = ((by - cy) * (ci - cx) + (cx - bx) * (cj - cy)) / det
    l2 = ((cy - ay) * (ci - cx) + (ax - cx) * (cj - cy)) / det
    l3 = 1.0 - l1 - l2
    hit = ok & (l1 >= 0) & (l2 >= 0) & (l3 >= 0)
    z = l1 * pz[a[tri]] + l2 * pz[b[tri]] + l3 * pz[c[tri]]
    ci, cj, z = ci[hit], cj[hit], z[hit]
    k = np.clip(np.ceil(z), 0, nz).astype(np.int64)  # the first centre above each crossing
    acc = np.zeros((nx, ny, nz + 1), dtype=np.int32)
    np.add.at(acc, (ci, cj, k), 1)
    return (np.cumsum(acc[..., :nz], axis=-1) % 2) == 1


def _mesh_arrays(obj):
    """(vertices, faces) of a trimesh-like object (``.vertices`` / ``.faces``) or a (vertices, faces) pair; None
    for anything else (an SDF)."""
    if hasattr(obj, "vertices") and hasattr(obj, "faces") and not hasattr(obj, "query"):
        return np.asarray(obj.vertices, dtype=np.float64), np.asarray(obj.faces, dtype=np.int64)
    if isinstance(obj, tuple) and len(obj) == 2:
        return np.asarray(obj[0], dtype=np.float64), np.asarray(obj[1], dtype=np.int64)
    return None


def intersection_volume(hand_vertices, faces_closed, obj, *, pitch: float = 0.001, reduction: str = "mean"):
    """Hand-object intersection volume (cm^3): HALO's definition (korrawe/halo ``halo/utils/intersection.py``,
    ``intersection_eval``; ContactGen and GraspTTA-era tables use the same), re-derived.

    Voxels of ``pitch`` (1 mm, as in those tables) over the overlap of the hand's and the object's bounding boxes;
    a voxel counts when its centre is inside the object and inside the hand, whose wrist is sealed
    (``HandModel.faces_closed``); volume = count x pitch^3. Inside the hand: exact ray parity on the closed mesh
    (:func:`voxel_inside_mesh`). Inside the object: the same on its mesh when ``obj`` is a mesh (exact), else
    ``obj``'s signed distance < 0 (an SDF grid is as exact as its grid). Differences from the reference, on
    purpose: voxel *centres* (HALO samples grid *nodes* from one voxel below the box's corner, so a box pushed
    into a box counts a layer of nodes on each face: +0.5 voxel per face) and no early exit (HALO returns 0 when
    no hand vertex is inside the object, though voxels may be). Known answers: tests/test_metrics.py (a box
    pushed into a box: exact; a sphere into a slab: the spherical cap within 1 %).

    Args: hand_vertices (B, V, 3) or (V, 3) metres; faces_closed (F, 3) int; obj: a mesh (``.vertices``,
    ``.faces``, or a (vertices, faces) pair: exact) or an SDF (``.query``) / callable (negative inside; its
    bounding box is the hand's). Returns float cm^3 (mean) or (B,) tensor. ~10-30 ms per hand at 1 mm.
    """
    h = _t("hand_vertices", hand_vertices).double()
    if h.dim() == 2:
        h = h[None]
    check_shape("hand_vertices", h, (None, None, 3))
    if not pitch > 0:
        raise InputError(f"pitch must be a positive voxel size in metres, got {pitch}.")
    fc = np.asarray(faces_closed, dtype=np.int64)
    if fc.ndim != 2 or fc.shape[1] != 3 or (fc.size and (fc.min() < 0 or fc.max() >= h.shape[1])):
        raise InputError(f"faces_closed must be (F, 3) indices into the {h.shape[1]} hand vertices "
                         f"(HandModel.faces_closed), got shape {fc.shape}.")
    mesh = _mesh_arrays(obj)
    vols = []
    for hb in h.numpy():
        lo, hi = hb.min(0), hb.max(0)
        if mesh is not None:
            lo, hi = np.maximum(lo, mesh[0].min(0)), np.minimum(hi, mesh[0].max(0))
        if np.any(hi <= lo):
            vols.append(0.0)
            continue
        shape = np.ceil((hi - lo) / pitch).astype(np.int64)
        in_hand = voxel_inside_mesh(hb, fc, lo, shape, pitch)
        if mesh is not None:
            both = in_hand & voxel_inside_mesh(mesh[0], mesh[1], lo, shape, pitch)
            count = int(both.sum())
        else:
            idx = np.argwhere(in_hand)
            if len(idx) == 0:
                vols.append(0.0)
                continue
            centres = torch.as_tensor(lo + (idx + 0.5) * pitch, dtype=torch.float32)
            count = int((_signed_distance(centres[None], obj)[0] < 0).sum())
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
#: MANO joint ids (:data:`~clickdiff_lite.constants.JOINT_NAMES`) that fix the canonical hand frame.
_WRIST, _INDEX1, _MIDDLE1, _PINKY1 = 0, 1, 4, 7


def canonical_joints(joints) -> torch.Tensor:
    """Joints (B, 21, 3) in each hand's own frame (the "canonical hand frame" in which HALO / ContactGen cluster
    grasps): origin at the wrist (joint 0), x towards the middle finger's base (joint 4), z the palm normal
    ``x x (index base - pinky base)`` (joints 1, 7), y = z x x. Same units as the input; a rigid motion of the hand
    does not change them. (HALO's ``transform_to_canonical`` builds its frame from the same palm joints in its own
    joint convention; the axes' labels differ, distances do not.)"""
    j = _t("joints", joints).double()
    check_shape("joints", j, (None, N_JOINTS, 3), "Pass (B, 21, 3) joints.")
    rel = j - j[:, _WRIST:_WRIST + 1]
    x = torch.nn.functional.normalize(rel[:, _MIDDLE1], dim=-1)
    z = torch.nn.functional.normalize(torch.cross(x, rel[:, _INDEX1] - rel[:, _PINKY1], dim=-1), dim=-1)
    y = torch.cross(z, x, dim=-1)
    R = torch.stack([x, y, z], dim=-1)  # (B, 3, 3): columns are the axes
    return rel @ R


def diversity(joints, *, mode: str = "pairwise", k: int = 20, seed: int = 0) -> float:
    """Spread of a set of generated grasps; three measures, each named for what it is.

    - ``mode="pairwise"`` (default; no published counterpart, our "Diversity (mm)"): the mean over all pairs of
      grasps (i < j) of the mean per-joint distance between their 21 joints in the object frame, in mm (where
      the hand is matters).
    - ``mode="entropy"`` (HALO / ContactGen, korrawe/halo ``halo/evaluate_cluster.py`` ``diversity``): the 21
      joints of every grasp in its canonical hand frame (:func:`canonical_joints`), in cm, flattened to 63 values;
      k-means with ``k`` = 20 clusters (scipy ``kmeans``, seeded); the entropy of the cluster sizes in **nats**
      (0: all grasps in one cluster; ln 20 = 3.00 at most). The grasps of all objects of a test set are pooled.
    - ``mode="cluster_size"`` (the same papers' second number): the mean distance (cm, in those 63 values) of each
      grasp to the centre of its cluster.

    Both clustering modes need more grasps than clusters to mean anything; with B <= k every grasp is its own
    cluster (entropy ln B, cluster size 0), so ``k`` is capped at B - 1 here. Args: joints (B, 21, 3) metres, B >= 2.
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
    if mode not in ("entropy", "cluster_size"):
        raise InputError(f"mode must be 'pairwise', 'entropy' or 'cluster_size', got {mode!r}.")
    from scipy.cluster.vq import kmeans, vq

    x = (canonical_joints(j) * 100.0).reshape(B, -1).numpy()  # cm
    k = int(max(1, min(k, B - 1)))
    codes, _ = kmeans(x, k, seed=np.random.default_rng(seed))
    assign, dist = vq(x, codes)
    if mode == "cluster_size":
        return float(np.mean(dist))
    counts = np.bincount(assign, minlength=len(codes)).astype(np.float64)
    p = counts[counts > 0] / B
    return float(-(p * np.log(p)).sum())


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
