"""Contact maps and the Semantic Contact Map (paper section 4.1).

Everything here is batched torch (CPU or CUDA, float32 or float64), chunked so that the full
``(B, N, V)`` distance tensor is never held in memory, and exact: distances are recomputed from
coordinate differences, never read off a ``|x|^2 + |y|^2 - 2 x.y`` expansion, so they match a
brute-force / cKDTree reference to float rounding (tests check 1e-6 m).

=============================  =====================================================================
``contact_distance``           (B,N) metres from each object point to its nearest hand vertex
``finger_distance``            (B,N,5) metres to the nearest vertex of each finger's labelled region
``contact_heatmap``            the paper's contact map C in [0,1]: ``1 - clip(d / tau, 0, 1)``
``binary_map``                 BM, 1 where ``d < tau`` (the paper's B_o is the inverse, 0 = contact)
``gaussian_map``               GM, BM smoothed with a Gaussian kernel over the point cloud
``semantic_contact_map``       SCM = FingertouchAnalysis(O, H), (B,N,5) in {0,1}, 1 = touched
``scm_from_official`` / ``scm_to_official``   convert to/from the official release (0 = touched)
``finger_labels_from_joints``  label any posed hand mesh by its nearest bone segment
``ClickSCM``                   click-to-SCM: geodesic areas around clicked points (see ``ClickSCM``)
=============================  =====================================================================

SCM convention (design.md section 3): ``scm[b, i, f] = 1`` when object point ``i`` lies within
``tau`` (default ``TAU_SCM`` = 5 mm) of a hand vertex labelled ``f`` (0 thumb .. 4 pinky); a point
may carry several fingers. With ``HandModel.scm_labels`` (fingertip = distal-segment regions, the
default everywhere) this is the paper's SCM; with ``HandModel.finger_labels`` it is the
whole-finger variant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np
import torch

from .constants import FINGERS, FINGER_JOINTS, N_FINGERS, TAU_BINARY, TAU_HEATMAP, TAU_SCM
from .errors import InputError, check_shape

__all__ = [
    "contact_distance",
    "finger_distance",
    "contact_heatmap",
    "binary_map",
    "gaussian_map",
    "semantic_contact_map",
    "scm_from_official",
    "scm_to_official",
    "finger_labels_from_joints",
    "vertex_normals",
    "finger_index",
    "Click",
    "ClickSCM",
    "clicks_from_scm",
    "per_finger_iou",
    "click_radius_from_area",
    "grab_click_rebuild_iou",
    "DEFAULT_CHUNK_ELEMENTS",
]

#: Largest intermediate tensor a chunk may hold, in elements (2**24 float32 = 64 MiB).
DEFAULT_CHUNK_ELEMENTS = 1 << 24
#: Largest vertex cluster of a finger region in the pruned finger distances / SCM (a speed knob, not a result knob).
CLUSTER_SIZE = 16


# --------------------------------------------------------------------------------------------- helpers
def _as_points(name: str, x, hint: str = "") -> torch.Tensor:
    """``x`` as a floating torch tensor of shape (B, M, 3); numpy arrays are converted."""
    if not isinstance(x, torch.Tensor):
        x = torch.as_tensor(np.asarray(x))
    if not torch.is_floating_point(x):
        x = x.float()
    check_shape(name, x, (None, None, 3), hint or f"Add a batch dimension if needed: {name}[None].")
    return x


def _pair(obj_points, hand_vertices) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate and broadcast ``(B,N,3)`` object points and ``(B,V,3)`` hand vertices to a common B."""
    x = _as_points("obj_points", obj_points)
    y = _as_points("hand_vertices", hand_vertices)
    if x.shape[0] != y.shape[0]:
        if x.shape[0] == 1:
            x = x.expand(y.shape[0], -1, -1)
        elif y.shape[0] == 1:
            y = y.expand(x.shape[0], -1, -1)
        else:
            raise InputError(
                f"obj_points and hand_vertices must have the same batch size B (or one of them B=1), got "
                f"{tuple(x.shape)} and {tuple(y.shape)}. Repeat the object points per hand: obj_points.expand(B, -1, -1)."
            )
    if x.device != y.device:
        raise InputError(f"obj_points is on {x.device} but hand_vertices on {y.device}: move both to one device.")
    dtype = torch.promote_types(x.dtype, y.dtype)
    return x.to(dtype), y.to(dtype)


def _chunk(total: int, per_item: int, budget: int) -> int:
    """How many items of ``per_item`` elements fit in ``budget`` (at least 1)."""
    return max(1, min(total, budget // max(1, per_item)))


def _labels_tensor(labels, n_verts: int, device) -> torch.Tensor:
    lab = labels if isinstance(labels, torch.Tensor) else torch.as_tensor(np.asarray(labels))
    if lab.dim() != 1 or lab.shape[0] != n_verts:
        raise InputError(
            f"labels must have shape ({n_verts},) (one finger id per hand vertex), got {tuple(lab.shape)}. "
            "Pass HandModel.scm_labels (fingertip regions) or HandModel.finger_labels."
        )
    if torch.is_floating_point(lab):
        raise InputError(f"labels must be integers (0..4 finger, -1 none), got dtype {lab.dtype}.")
    lab = lab.long().to(device)
    if lab.numel() and (int(lab.min()) < -1 or int(lab.max()) >= N_FINGERS):
        raise InputError(
            f"labels must lie in -1..4 (-1 = not part of any finger region), got range {int(lab.min())}..{int(lab.max())}."
        )
    return lab


def _finger_table(lab: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(5, K) vertex ids of each finger, padded by repeating the finger's first id, and a (5,) has-vertex mask.

    Padding with a duplicate keeps any per-finger minimum exact. Fingers without vertices get id 0 and
    ``present[f] = False`` (their distances are returned as +inf).
    """
    counts = [int((lab == f).sum()) for f in range(N_FINGERS)]
    k = max(1, max(counts))
    table = torch.zeros(N_FINGERS, k, dtype=torch.long, device=lab.device)
    for f in range(N_FINGERS):
        ids = torch.nonzero(lab == f).flatten()
        if ids.numel():
            table[f, : ids.numel()] = ids
            table[f, ids.numel():] = ids[0]
    present = torch.tensor([c > 0 for c in counts], device=lab.device)
    return table, present


def finger_index(finger) -> int:
    """Finger id 0..4 from an int or a name in ``constants.FINGERS`` (case-insensitive, e.g. "Index")."""
    if isinstance(finger, str):
        name = finger.strip().lower()
        if name in FINGERS:
            return FINGERS.index(name)
        raise InputError(f"finger must be one of {FINGERS} or 0..4, got {finger!r}.")
    if isinstance(finger, (bool, np.bool_)) or not isinstance(finger, (int, np.integer)):
        raise InputError(f"finger must be an int 0..4 or a name in {FINGERS}, got {finger!r} ({type(finger).__name__}).")
    if not 0 <= int(finger) < N_FINGERS:
        raise InputError(f"finger must be in 0..4 ({', '.join(f'{i} {n}' for i, n in enumerate(FINGERS))}), got {finger}.")
    return int(finger)


# ---------------------------------------------------------------------------------- contact distance
def contact_distance(obj_points, hand_vertices, *, return_index: bool = False,
                     chunk_elements: int = DEFAULT_CHUNK_ELEMENTS):
    """Distance (m) from every object point to its nearest hand vertex (ARCTIC's ``dist.or``).

    Args:
        obj_points: (B, N, 3) object points, metres (B may be 1 and is then broadcast).
        hand_vertices: (B, V, 3) hand vertices, metres.
        return_index: also return the (B, N) index of the nearest vertex.
        chunk_elements: bound on the elements of one intermediate (b, n, V) block.

    Returns:
        (B, N) distances (same dtype as the inputs), differentiable w.r.t. both inputs; with
        ``return_index`` a tuple ``(dist, index)``.

    The nearest vertex is found on a matrix-product score ``|y|^2 - 2 x.y`` (two candidates kept per
    point) and its distance is then recomputed from the coordinate difference, so the result is exact
    to float rounding unless three vertices tie within ~1e-9 m^2 of squared distance.
    """
    x, y = _pair(obj_points, hand_vertices)
    B, N, _ = x.shape
    V = y.shape[1]
    if V == 0 or N == 0:
        raise InputError(f"contact_distance needs at least one object point and one hand vertex, got N={N}, V={V}.")
    # centre both sets on the hand so the score's rounding is relative to hand-sized coordinates
    c = y.detach().mean(1, keepdim=True)
    xc, yc = x - c, y - c
    y2 = (yc.detach() ** 2).sum(-1)  # (B, V)
    k = min(2, V)
    bs = _chunk(B, N * V, chunk_elements)
    ns = _chunk(N, bs * V, chunk_elements)
    dists, idxs = [], []
    for b0 in range(0, B, bs):
        row_d, row_i = [], []
        for n0 in range(0, N, ns):
            xb = xc[b0:b0 + bs, n0:n0 + ns]
            yb = yc[b0:b0 + bs]
            score = torch.baddbmm(y2[b0:b0 + bs, None, :], xb.detach(), yb.detach().transpose(1, 2), alpha=-2.0)
            cand = score.topk(k, dim=-1, largest=False).indices  # (b, n, k)
            del score
            bi = torch.arange(yb.shape[0], device=y.device)[:, None, None]
            near = yb[bi, cand]  # (b, n, k, 3)
            d = (xb[:, :, None, :] - near).norm(dim=-1)  # (b, n, k)
            dmin, j = d.min(-1)
            row_d.append(dmin)
            row_i.append(torch.gather(cand, -1, j[..., None])[..., 0])
        dists.append(torch.cat(row_d, 1))
        idxs.append(torch.cat(row_i, 1))
    dist = torch.cat(dists, 0)
    return (dist, torch.cat(idxs, 0)) if return_index else dist


def finger_distance(obj_points, hand_vertices, labels, *, cutoff: float | None = None,
                    chunk_elements: int = DEFAULT_CHUNK_ELEMENTS) -> torch.Tensor:
    """Distance (m) from every object point to the nearest hand vertex labelled with each finger.

    Args:
        obj_points: (B, N, 3) metres.  hand_vertices: (B, V, 3) metres.
        labels: (V,) int finger id per vertex (0 thumb .. 4 pinky, -1 = none), e.g. ``HandModel.scm_labels``.
        cutoff: if given, only pairs that can be closer than ``cutoff`` are evaluated and every distance
            ``>= cutoff`` may come back as +inf. Bounding spheres prune the pairs that cannot be that close: one
            batched test per finger region, then one per compact cluster of at most ``CLUSTER_SIZE`` of its vertices
            (``_finger_clusters``); exact distances are computed for the surviving clusters only. This is what
            makes the SCM fast: most object points are far from every fingertip.
        chunk_elements: bound on the elements of one intermediate block.

    Returns:
        (B, N, 5) distances, exact (coordinate differences), +inf for a finger without labelled vertices.
        Differentiable w.r.t. both point sets where finite.
    """
    x, y = _pair(obj_points, hand_vertices)
    B, N, _ = x.shape
    lab = _labels_tensor(labels, y.shape[1], y.device)
    if cutoff is None:
        table, present = _finger_table(lab)
        K = table.shape[1]
        fv = y[:, table]  # (B, 5, K, 3) vertices of each finger region (padded with duplicates)
        inf = torch.tensor(float("inf"), dtype=x.dtype, device=x.device)
        out = []
        bs = _chunk(B, N * N_FINGERS * K * 3, chunk_elements)
        ns = _chunk(N, bs * N_FINGERS * K * 3, chunk_elements)
        for b0 in range(0, B, bs):
            row = []
            for n0 in range(0, N, ns):
                diff = x[b0:b0 + bs, n0:n0 + ns, None, None, :] - fv[b0:b0 + bs, None]  # (b, n, 5, K, 3)
                row.append(diff.norm(dim=-1).amin(-1))
            out.append(torch.cat(row, 1))
        d = torch.cat(out, 0)
        return torch.where(present, d, inf)
    cutoff = float(cutoff)
    if not cutoff > 0:
        raise InputError(f"cutoff must be a positive distance in metres, got {cutoff}.")
    pt, fi, val = _near_pairs(x, y, lab, cutoff, chunk_elements)
    out = torch.full((B * N * N_FINGERS,), float("inf"), dtype=x.dtype, device=x.device)
    out = out.scatter_reduce_(0, pt * N_FINGERS + fi, val, reduce="amin", include_self=True)
    return out.reshape(B, N, N_FINGERS)


def _near_pairs(x: torch.Tensor, y: torch.Tensor, lab: torch.Tensor, cutoff: float,
                chunk_elements: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every (object point, finger cluster) pair that can lie within ``cutoff``, with its exact distance.

    Args: x (B, N, 3) object points, y (B, V, 3) hand vertices (same dtype/device), lab (V,) labels in -1..4.
    Returns ``(pt, finger, dist)``: flat point index ``b * N + i``, finger id and the exact distance (m, coordinate
    differences, differentiable) from point i to the nearest vertex of one cluster of that finger's region. A
    (point, finger) pair can appear once per cluster; every pair closer than ``cutoff`` appears at least once.

    Three levels, each conservative: (1) a bounding sphere per finger region, tested for all points with one
    batched matrix product, ``|x|^2 - 2 x.c + |c|^2 - r^2 <= 0``; (2) a bounding sphere per compact cluster
    (<= ``CLUSTER_SIZE`` vertices, ``_finger_clusters``) of the region, by direct differences; (3) exact
    distances to the surviving clusters' vertices. The clusters partition each region, so exactness does not
    depend on how good they are (only speed does). The matrix-product test's float32 rounding (<~1e-8 m^2 with
    coordinates within 0.2 m of the origin; otherwise both sets are first centred on the hand) is covered by a
    0.1 mm margin on every radius (>= 1e-8 + 2e-4 * cutoff m^2 of slack). Gathers are row-wise ``index_select``
    on flat tables (much faster than element-wise advanced indexing on CPU); products are written per component
    (torch's reductions over a last axis of 3 are slow on CPU).
    """
    B, N, _ = x.shape
    empty = (x.new_zeros(0, dtype=torch.long), x.new_zeros(0, dtype=torch.long), x.new_zeros(0))
    if not bool((lab >= 0).any()):
        return empty
    ctable, cfinger = _finger_clusters(lab, y[0].detach(), CLUSTER_SIZE)
    C, M = ctable.shape
    per_f = torch.bincount(cfinger, minlength=N_FINGERS)
    F = int(per_f.max())
    fcl = torch.full((N_FINGERS, F), -1, dtype=torch.long, device=y.device)  # cluster ids of each finger (-1 pad)
    for f in range(N_FINGERS):
        ids = torch.nonzero(cfinger == f).flatten()
        fcl[f, : ids.numel()] = ids
    fmask = fcl >= 0  # (5, F)
    margin = 1e-4
    yd = y.detach()
    # centre on the hand only when coordinates are large (|x|^2 rounding); library frames are object-centred
    hc = yd.mean(1, keepdim=True) if float(yd.abs().amax()) > 0.1 or float(x.detach().abs().amax()) > 0.2 else None
    xd = x.detach() if hc is None else x.detach() - hc
    yc = y.index_select(1, ctable.flatten()).view(B, C, M, 3)  # (B, C, M, 3) cluster vertices
    cv = yc.detach() if hc is None else yc.detach() - hc[:, :, None]
    ccent = 0.5 * (cv.amin(2) + cv.amax(2))  # (B, C, 3)
    creach = (cv - ccent[:, :, None]).norm(dim=-1).amax(2) + cutoff + margin  # (B, C)
    fcl0 = fcl.clamp_min(0).flatten()
    fcv = cv.index_select(1, fcl0).view(B, N_FINGERS, F, M, 3)
    big = torch.finfo(cv.dtype).max
    keep = fmask[None, :, :, None, None]
    lo = torch.where(keep, fcv, torch.full_like(fcv, big)).amin((2, 3))
    hi = torch.where(keep, fcv, torch.full_like(fcv, -big)).amax((2, 3))
    fcent = 0.5 * (lo + hi)  # (B, 5, 3)
    fdist = (fcv - fcent[:, :, None, None]).norm(dim=-1).amax(3)  # (B, 5, F)
    freach = torch.where(fmask[None], fdist, torch.zeros_like(fdist)).amax(2) + cutoff + margin  # (B, 5)
    # level 1: |x|^2 - 2 x.c + (|c|^2 - r^2) <= 0  <=>  |x - c| <= r, points as columns (B, 5, N); a finger
    # without vertices gets a constant that never passes
    const = torch.where(per_f[None] > 0, (fcent * fcent).sum(-1) - freach * freach, torch.full_like(freach, big))
    cand = []
    bs = _chunk(B, N * N_FINGERS * 2, chunk_elements)
    for b0 in range(0, B, bs):
        xb = xd[b0:b0 + bs]
        x2 = torch.addcmul(torch.addcmul(xb[..., 0] * xb[..., 0], xb[..., 1], xb[..., 1]), xb[..., 2], xb[..., 2])
        test = torch.bmm(-2.0 * fcent[b0:b0 + bs], xb.transpose(1, 2)).add_(const[b0:b0 + bs, :, None])  # (b, 5, N)
        cand.append(torch.nonzero((test <= x2.neg_()[:, None, :]).flatten()).flatten() + b0 * N_FINGERS * N)
    flat = torch.cat(cand)  # (b * 5 + f) * N + i
    bf, ii = flat // N, flat % N
    bi, fi = bf // N_FINGERS, bf % N_FINGERS
    pt = bi * N + ii  # flat point index b * N + i
    # level 2: the clusters of finger f whose sphere holds point i (direct differences on (p, F) blocks, chunked).
    # Table rows per (b, f), structure-of-arrays: [cx (F), cy (F), cz (F), r^2 (F)]; padding has r^2 = -1 (never).
    xs = xd.reshape(B * N, 3)
    cc = ccent.index_select(1, fcl0).view(B, N_FINGERS, F, 3)
    r2 = (creach * creach).index_select(1, fcl0).view(B, N_FINGERS, F)
    r2 = torch.where(fmask[None], r2, torch.full_like(r2, -1.0))
    ftab = torch.cat([cc.permute(0, 1, 3, 2), r2[:, :, None, :]], 2).reshape(B * N_FINGERS, 4 * F)
    ps = _chunk(pt.numel(), F * 8, chunk_elements)
    keep_pt, keep_c = [], []
    for p0 in range(0, pt.numel(), ps):
        sl = slice(p0, p0 + ps)
        row = ftab.index_select(0, bf[sl])  # (p, 4F)
        q = xs.index_select(0, pt[sl])  # (p, 3)
        dx, dy, dz = (row[:, k * F:(k + 1) * F] - q[:, k:k + 1] for k in range(3))
        dd = torch.addcmul(torch.addcmul(dx * dx, dy, dy), dz, dz)  # (p, F)
        pi, si = torch.nonzero(dd <= row[:, 3 * F:], as_tuple=True)
        keep_pt.append(pt[sl][pi])
        keep_c.append(fcl[fi[sl][pi], si])
    if not keep_pt:
        return empty
    pt, ci = torch.cat(keep_pt), torch.cat(keep_c)
    bi = pt // N
    # level 3: exact distances (coordinate differences, full precision, differentiable) to the clusters' vertices;
    # cluster rows structure-of-arrays [vx (M), vy (M), vz (M)]
    xrows = x.reshape(B * N, 3)
    vrows = yc.permute(0, 1, 3, 2).reshape(B * C, 3 * M)
    ps = _chunk(pt.numel(), M * 8, chunk_elements)
    vals = []
    for p0 in range(0, pt.numel(), ps):
        sl = slice(p0, p0 + ps)
        row = vrows.index_select(0, bi[sl] * C + ci[sl])  # (p, 3M)
        q = xrows.index_select(0, pt[sl])  # (p, 3)
        dx, dy, dz = (row[:, k * M:(k + 1) * M] - q[:, k:k + 1] for k in range(3))
        d2 = torch.addcmul(torch.addcmul(dx * dx, dy, dy), dz, dz)  # (p, M)
        vals.append(d2.amin(-1).clamp_min(1e-30).sqrt())
    return pt, cfinger[ci], (torch.cat(vals) if vals else x.new_zeros(0))


def _finger_clusters(lab: torch.Tensor, ref: torch.Tensor, size: int = 10) -> tuple[torch.Tensor, torch.Tensor]:
    """Partition each finger's labelled vertices into compact clusters of at most ``size`` vertices.

    Recursive median splits along the longest extent of ``ref`` (V, 3) (one posed hand, e.g. the batch's first: a
    finger region deforms little across poses), so clusters hold between ``size / 2`` and ``size`` vertices.
    Returns ``(table (C, M), finger (C,))``: the vertex ids of each cluster padded by repeating its first id
    (keeps minima exact), and the finger each cluster belongs to. Fingers without vertices have no cluster.
    """
    p_all = ref.detach().double().cpu()
    lab_c = lab.cpu()
    rows, fingers = [], []

    def split(ids: torch.Tensor, f: int) -> None:
        if ids.numel() <= size:
            rows.append(ids)
            fingers.append(f)
            return
        p = p_all[ids]
        axis = int((p.amax(0) - p.amin(0)).argmax())
        order = ids[torch.argsort(p[:, axis], stable=True)]
        half = order.numel() // 2
        split(order[:half], f)
        split(order[half:], f)

    for f in range(N_FINGERS):
        ids = torch.nonzero(lab_c == f).flatten()
        if ids.numel():
            split(ids, f)
    m = max(r.numel() for r in rows)
    table = torch.stack([torch.cat([r, r[:1].expand(m - r.numel())]) for r in rows]).to(lab.device)
    return table, torch.tensor(fingers, dtype=torch.long, device=lab.device)


# ------------------------------------------------------------------------------------------------ maps
def contact_heatmap(dist, tau: float = TAU_HEATMAP) -> torch.Tensor:
    """The paper's contact map C (section 4.1) from contact distances: ``1 - clip(d / tau, 0, 1)``.

    1 at contact, falling linearly to 0 at ``tau`` metres (default ``TAU_HEATMAP`` = 2 cm). Note the
    official release feeds the raw distance instead; keep ``contact_distance`` for that.
    """
    d = torch.as_tensor(dist)
    if not tau > 0:
        raise InputError(f"tau must be a positive distance in metres, got {tau}.")
    return 1.0 - (d / tau).clamp(0.0, 1.0)


def binary_map(dist, tau: float = TAU_BINARY) -> torch.Tensor:
    """Binary map BM: 1.0 where ``dist < tau`` (contact), else 0.0; same shape and float dtype as ``dist``.

    The paper's B_o (before Eq. L_C) is the inverse (0 = contact): ``B_paper = 1 - binary_map(d, tau)``.
    """
    d = torch.as_tensor(dist)
    if not tau > 0:
        raise InputError(f"tau must be a positive distance in metres, got {tau}.")
    dt = d.dtype if torch.is_floating_point(d) else torch.float32
    return (d < tau).to(dt)


def gaussian_map(points, binary, sigma: float = 0.005, *, chunk_elements: int = DEFAULT_CHUNK_ELEMENTS) -> torch.Tensor:
    """Gaussian map GM: the binary map smoothed with a Gaussian kernel over the point cloud.

    ``gm_i = sum_j K_ij b_j / sum_j K_ij`` with ``K_ij = exp(-|p_i - p_j|^2 / (2 sigma^2))``: a normalised
    kernel average, so GM lies in [0, 1], is 1 deep inside a contact patch and fades over ~2 sigma at
    its border. Args: points (B, N, 3) m; binary (B, N) in {0,1} (or any [0,1] values); sigma in m.
    Returns (B, N).
    """
    p = _as_points("points", points)
    b = torch.as_tensor(binary).to(device=p.device, dtype=p.dtype)
    check_shape("binary", b, (p.shape[0], p.shape[1]), "Pass binary_map(dist) with the points' (B, N) shape.")
    if not sigma > 0:
        raise InputError(f"sigma must be a positive length in metres, got {sigma}.")
    B, N, _ = p.shape
    bs = _chunk(B, N * N * 3, chunk_elements)
    ns = _chunk(N, bs * N * 3, chunk_elements)
    out = []
    for b0 in range(0, B, bs):
        row = []
        pb, bb = p[b0:b0 + bs], b[b0:b0 + bs]
        for n0 in range(0, N, ns):
            d2 = ((pb[:, n0:n0 + ns, None, :] - pb[:, None, :, :]) ** 2).sum(-1)  # (b, n, N)
            k = torch.exp(-d2 / (2.0 * sigma * sigma))
            row.append((k * bb[:, None, :]).sum(-1) / k.sum(-1))
        out.append(torch.cat(row, 1))
    return torch.cat(out, 0)


def semantic_contact_map(obj_points, hand_vertices, labels, tau: float = TAU_SCM, *,
                         chunk_elements: int = DEFAULT_CHUNK_ELEMENTS) -> torch.Tensor:
    """Semantic Contact Map, SCM = FingertouchAnalysis(O, H) (paper section 4.1, Eq. 1).

    Args:
        obj_points: (B, N, 3) object points O, metres (B = 1 broadcasts over the hands).
        hand_vertices: (B, V, 3) hand vertices H (778 for MANO), metres.
        labels: (V,) finger id per vertex, 0 thumb .. 4 pinky, -1 = not counted. ``HandModel.scm_labels``
            (fingertip regions) gives the paper's SCM, ``HandModel.finger_labels`` the whole-finger variant.
        tau: contact threshold in metres (``TAU_SCM`` = 5 mm).

    Returns:
        (B, N, 5) float tensor in {0, 1}: 1 where point i lies within ``tau`` (strictly closer) of a vertex
        labelled f. Several fingers per point are allowed. The official release stores ``1 - scm``
        (see ``scm_from_official``).
    """
    if not tau > 0:
        raise InputError(f"tau must be a positive distance in metres, got {tau}.")
    x, y = _pair(obj_points, hand_vertices)
    B, N, _ = x.shape
    lab = _labels_tensor(labels, y.shape[1], y.device)
    with torch.no_grad():  # a {0,1} map has no useful gradient
        pt, fi, val = _near_pairs(x, y, lab, float(tau), chunk_elements)
        hit = val < tau
        out = torch.zeros(B * N * N_FINGERS, dtype=x.dtype, device=x.device)
        out[pt[hit] * N_FINGERS + fi[hit]] = 1.0
    return out.reshape(B, N, N_FINGERS)


def scm_from_official(scm_official) -> torch.Tensor:
    """Convert an SCM in the official release's encoding (0 = touched, 1 = not) to ours (1 = touched).

    Accepts (..., N, 5) point-major arrays; for the release's flat 10240-block reshape first:
    ``block.reshape(2048, 5)``. Returns a float tensor.
    """
    s = torch.as_tensor(np.asarray(scm_official) if not isinstance(scm_official, torch.Tensor) else scm_official)
    if s.shape[-1] != N_FINGERS:
        raise InputError(f"an SCM must end in 5 finger columns (..., N, 5), got {tuple(s.shape)}. "
                         "The official flat block is point-major: reshape(N, 5).")
    s = s.float() if not torch.is_floating_point(s) else s
    return 1.0 - s


def scm_to_official(scm) -> torch.Tensor:
    """Convert our SCM (1 = touched) to the official release's encoding (0 = touched). Inverse of the above."""
    return scm_from_official(scm)


# ----------------------------------------------------------------------------- labels from a skeleton
def vertex_normals(vertices: torch.Tensor, faces) -> torch.Tensor:
    """(..., V, 3) unit vertex normals: area-weighted sum of the adjacent face normals (faces wound outward)."""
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


# ------------------------------------------------------------------------------------------- ClickSCM
def _pca_normals(pts: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """(N, 3) unoriented normals: the least-variance direction of each point's kNN neighbourhood."""
    nb = pts[nbr]  # (N, k, 3)
    nb = nb - nb.mean(1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vec = np.linalg.eigh(cov)
    return vec[:, :, 0]


@dataclass(frozen=True)
class Click:
    """One click: the object point it snapped to, the finger, the radius (m) and how far it snapped (m)."""

    index: int
    finger: int
    radius: float
    point: tuple[float, float, float]
    snap_distance: float = 0.0

    @property
    def finger_name(self) -> str:
        return FINGERS[self.finger]


class ClickSCM:
    """Build a Semantic Contact Map from clicks (paper section 4.1, last paragraph; design.md section 3).

    The object point cloud gets a symmetric k-nearest-neighbour graph (edge length = Euclidean distance).
    Edges that do not follow the surface are cut, so the two faces of a thin wall are not connected:
    an edge more than 53 degrees off the tangent plane at both ends (normals from ``normals`` or, without
    them, from a PCA of each neighbourhood), and with ``normals`` also an edge whose end normals differ
    by more than ``max_normal_angle``. Pass the sampled normals for real objects: without them a wall thinner
    than the point spacing (a mug's wall at 2048 points) cannot be told apart from a surface. Geodesic distances on that graph
    (``scipy.sparse.csgraph.dijkstra``) are precomputed up to ``max_radius`` for every point.

    A click ``(point_or_index, finger, radius)`` marks the points whose geodesic distance g to the clicked
    point is below ``radius`` with a weight that falls with g (``w = (1 - (g/r)^2)^2``: 1 at the click,
    0 at the radius, smooth); several clicks of one finger combine by maximum. ``scm`` is ``weights > 0``.

    Args:
        obj_points: (N, 3) object points, metres (e.g. ``objects.sample_points``).
        normals: optional (N, 3) outward normals (recommended for thin objects).
        k: neighbours per point in the graph.
        max_radius: largest click radius, metres (geodesic distances are precomputed up to it).
        max_normal_angle: degrees; graph edges with a larger normal angle are cut (only with normals).
        snap_tolerance: a 3D click farther than this (m) from every object point is an error (1 cm).
        precompute_max: all-pairs geodesics are precomputed up to this N (N^2 float32); above it, per click.
    """

    def __init__(self, obj_points, normals=None, *, k: int = 10, max_radius: float = 0.03,
                 max_normal_angle: float = 100.0, snap_tolerance: float = 0.01, precompute_max: int = 4096):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra
        from scipy.spatial import cKDTree

        pts = np.asarray(obj_points.detach().cpu() if isinstance(obj_points, torch.Tensor) else obj_points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[-1] != 3:
            raise InputError(f"obj_points must have shape (N, 3), got {pts.shape}. Pass one object's points, e.g. points[0].")
        if pts.shape[0] == 0:
            raise InputError("obj_points is empty (N = 0): sample the object's surface first, e.g. objects.sample_points(mesh, 2048, seed=0).")
        if not np.isfinite(pts).all():
            raise InputError("obj_points contains NaN or inf values.")
        if not max_radius > 0 or not snap_tolerance > 0 or k < 1:
            raise InputError(f"need k >= 1, max_radius > 0 and snap_tolerance > 0, got k={k}, max_radius={max_radius}, "
                             f"snap_tolerance={snap_tolerance}.")
        n = pts.shape[0]
        self.points = pts
        self.max_radius = float(max_radius)
        self.snap_tolerance = float(snap_tolerance)
        self._tree = cKDTree(pts)
        # candidates: 3k nearest; after cutting the edges that do not follow the surface, keep the k nearest left
        kk = min(3 * k + 1, n)
        dist, nbr = self._tree.query(pts, k=kk)
        dist, nbr = np.asarray(dist).reshape(n, kk), np.asarray(nbr).reshape(n, kk)
        rows = np.repeat(np.arange(n), kk)
        cols, w = nbr.ravel(), dist.ravel()
        keep = cols != rows
        if normals is not None:
            nrm = np.asarray(normals.detach().cpu() if isinstance(normals, torch.Tensor) else normals, dtype=np.float64)
            if nrm.shape != pts.shape:
                raise InputError(f"normals must have the points' shape {pts.shape}, got {nrm.shape}.")
            nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True).clip(1e-12)
            keep &= (nrm[rows] * nrm[cols]).sum(1) >= math.cos(math.radians(max_normal_angle))
        else:  # the 3k-neighbourhood (wider than the graph's) keeps PCA normals stable where two faces are close
            nrm = _pca_normals(pts, nbr if kk >= 30 else np.asarray(self._tree.query(pts, k=min(n, 30))[1]).reshape(n, -1))
        # an edge that leaves the surface along the normal at both ends (|cos| > 0.8, i.e. more than 53 degrees
        # off the tangent plane) crosses a thin wall or a small gap rather than following the surface: cut it
        e = pts[cols] - pts[rows]
        e /= np.linalg.norm(e, axis=1, keepdims=True).clip(1e-12)
        keep &= ~((np.abs((e * nrm[rows]).sum(1)) > 0.8) & (np.abs((e * nrm[cols]).sum(1)) > 0.8))
        keep = keep.reshape(n, kk)
        keep &= np.cumsum(keep, axis=1) <= k  # the k nearest surviving neighbours of each point
        keep = keep.ravel()
        rows, cols, w = rows[keep], cols[keep], np.maximum(w[keep], 1e-12)  # zero-length edges stay edges
        g = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
        g = g.maximum(g.T)  # symmetric kNN graph
        self.graph = g
        self._rows: dict[int, np.ndarray] = {}
        #: (N, N) float32 geodesic distances, +inf beyond ``max_radius`` (precomputed when N <= precompute_max,
        #: else None and each clicked point's row is computed on its first click and cached)
        self.geodesic = (dijkstra(g, directed=False, limit=self.max_radius).astype(np.float32)
                         if n <= precompute_max else None)
        self._clicks: list[Click] = []

    @classmethod
    def from_mesh(cls, mesh, n: int = 2048, seed: int = 0, **kwargs) -> "ClickSCM":
        """Sample ``n`` surface points with their normals (``objects.sample_points``, seeded) and build on them."""
        from .objects import sample_points

        pts, nrm = sample_points(mesh, n, seed=seed)
        return cls(pts, nrm, **kwargs)

    def geodesic_from(self, index: int) -> np.ndarray:
        """(N,) float32 geodesic distances (m) from object point ``index``, +inf beyond ``max_radius``."""
        if self.geodesic is not None:
            return self.geodesic[index]
        if index not in self._rows:
            from scipy.sparse.csgraph import dijkstra

            self._rows[index] = dijkstra(self.graph, directed=False, indices=index, limit=self.max_radius).astype(np.float32)
        return self._rows[index]

    def radius_covering(self, index: int, n: int) -> float:
        """Geodesic radius (m) around point ``index`` whose click covers its ``n`` geodesically nearest points
        (midway between the n-th and (n+1)-th distance; capped at ``max_radius``)."""
        g = np.sort(self.geodesic_from(int(index)).astype(np.float64))
        g = g[np.isfinite(g)]
        n = int(max(1, n))
        if n >= len(g):
            return self.max_radius
        return float(min(self.max_radius, 0.5 * (g[n - 1] + g[n]) if g[n] > g[n - 1] else g[n - 1] * (1 + 1e-6) + 1e-9))

    # -- clicks
    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def clicks(self) -> list[Click]:
        """The clicks so far, oldest first (a copy)."""
        return list(self._clicks)

    def snap(self, point) -> tuple[int, float]:
        """Index of the object point nearest a 3D location, and its distance (m); error beyond ``snap_tolerance``."""
        p = np.asarray(point.detach().cpu() if isinstance(point, torch.Tensor) else point, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InputError(f"a 3D click must be 3 finite coordinates in metres, got {point!r}.")
        d, i = self._tree.query(p)
        if d > self.snap_tolerance:
            raise InputError(
                f"click at {np.round(p, 4).tolist()} is {d * 1000:.1f} mm from the nearest object point, more than "
                f"{self.snap_tolerance * 1000:.0f} mm: click on the object's surface (coordinates in metres, object frame)."
            )
        return int(i), float(d)

    def click(self, point_or_index, finger, radius: float = 0.01) -> Click:
        """Mark the area around a clicked point as touched by ``finger``.

        Args:
            point_or_index: an object point index (int) or a 3D location (3 floats, m), snapped to the nearest point.
            finger: 0..4 or a name in ``constants.FINGERS``.
            radius: geodesic radius of the touched area in metres (0 < radius <= ``max_radius``; ~1 cm = a finger pad).
        Returns:
            the recorded :class:`Click`.
        """
        f = finger_index(finger)
        r = float(radius)
        if not 0 < r <= self.max_radius:
            raise InputError(f"radius must be in (0, {self.max_radius}] m (max_radius of this ClickSCM), got {radius}. "
                             "Build ClickSCM(..., max_radius=...) for larger areas.")
        if isinstance(point_or_index, (int, np.integer)) and not isinstance(point_or_index, (bool, np.bool_)):
            i = int(point_or_index)
            if not 0 <= i < self.n_points:
                raise InputError(f"point index {i} is out of range 0..{self.n_points - 1}.")
            snap = 0.0
        else:
            i, snap = self.snap(point_or_index)
        c = Click(index=i, finger=f, radius=r, point=tuple(float(v) for v in self.points[i]), snap_distance=snap)
        self._clicks.append(c)
        return c

    def undo(self) -> Click | None:
        """Remove and return the last click (None if there is none)."""
        return self._clicks.pop() if self._clicks else None

    def clear(self) -> None:
        """Remove every click."""
        self._clicks.clear()

    # -- maps
    def click_weights(self, c: Click) -> np.ndarray:
        """(N,) weights of one click: ``(1 - (g/r)^2)^2`` for geodesic distance g < r, else 0."""
        g = self.geodesic_from(c.index).astype(np.float64)
        w = np.clip(1.0 - (g / c.radius) ** 2, 0.0, None) ** 2
        w[~np.isfinite(g)] = 0.0
        return w

    @property
    def weights(self) -> torch.Tensor:
        """(N, 5) float32 in [0, 1]: per finger, the maximum click weight at each point."""
        w = np.zeros((self.n_points, N_FINGERS))
        for c in self._clicks:
            w[:, c.finger] = np.maximum(w[:, c.finger], self.click_weights(c))
        return torch.from_numpy(w.astype(np.float32))

    @property
    def scm(self) -> torch.Tensor:
        """(N, 5) float32 in {0, 1}: 1 where a click of that finger covers the point (1 = touched)."""
        return (self.weights > 0).float()

    def __repr__(self) -> str:
        per = {FINGERS[f]: int(s) for f, s in enumerate(self.scm.sum(0).tolist()) if s}
        return f"ClickSCM(N={self.n_points}, clicks={len(self._clicks)}, touched points per finger={per})"


# ------------------------------------------------------------------------- SCM <-> clicks, real-grasp check
def clicks_from_scm(scm, obj_points) -> list[tuple[np.ndarray, int]]:
    """One click per touching finger: ``(location (3,), finger)`` at the centroid of the finger's touched points.

    The centroid can lie off the surface (curved patches); ``ClickSCM.click`` snaps it to the nearest point.
    Args: scm (N, 5) in {0,1}; obj_points (N, 3). Fingers without touched points give no click.
    """
    s = np.asarray(scm.detach().cpu() if isinstance(scm, torch.Tensor) else scm)
    p = np.asarray(obj_points.detach().cpu() if isinstance(obj_points, torch.Tensor) else obj_points, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != N_FINGERS or p.shape != (s.shape[0], 3):
        raise InputError(f"need scm (N, 5) and obj_points (N, 3) for one object, got {s.shape} and {p.shape}.")
    return [(p[s[:, f] > 0].mean(0), f) for f in range(N_FINGERS) if (s[:, f] > 0).any()]


def per_finger_iou(scm_a, scm_b) -> np.ndarray:
    """(5,) IoU of the touched sets of each finger column; NaN where both columns are empty."""
    a = np.asarray(scm_a.detach().cpu() if isinstance(scm_a, torch.Tensor) else scm_a) > 0
    b = np.asarray(scm_b.detach().cpu() if isinstance(scm_b, torch.Tensor) else scm_b) > 0
    if a.shape != b.shape or a.shape[-1] != N_FINGERS:
        raise InputError(f"both SCMs must be (N, 5) with the same N, got {a.shape} and {b.shape}.")
    inter, union = (a & b).sum(0), (a | b).sum(0)
    return np.where(union > 0, inter / np.maximum(union, 1), np.nan)


def click_radius_from_area(n_touched: int, area_per_point: float, scale: float = 1.0) -> float:
    """Radius (m) of a disc holding ``n_touched`` points at ``area_per_point`` m^2 each: ``sqrt(n a / pi)``."""
    return scale * math.sqrt(max(n_touched, 1) * area_per_point / math.pi)


def grab_click_rebuild_iou(root=None, split: str = "train", *, n_points: int = 2048, seed: int = 0,
                           radius="count", k: int = 16, max_frames: int | None = None, progress: bool | None = None,
                           hand=None) -> dict:
    """Real-grasp check of click-to-SCM: rebuild each GRAB frame's SCM from one click per touching finger.

    For every frame: pose the default hand with the frame's MANO parameters; sample the frame's GRAB object
    mesh (``n_points``, seeded, template frame, with normals) and pose the points like the object
    (``v @ R + t``); the target is ``semantic_contact_map(points, hand vertices, hand.scm_labels)``. Then for each
    touching finger one click at the centroid of its touched points (snapped to the nearest object point) on a
    ``ClickSCM`` of the object (kNN graph with ``k`` neighbours, built once per object on the template-frame
    points: geodesics do not change with the pose), and the per-finger IoU of the click SCM against the target.

    ``radius``, the click size rule:
      * ``"count"`` (default): the click covers as many points as the finger touched, i.e. the geodesic radius
        holding the n_f nearest points (``ClickSCM.radius_covering``): a user sizes the brush to the fingertip's
        contact patch, the location still comes from one click;
      * ``"area"``: the radius of a flat disc with the finger's contact area, ``sqrt(n_f * A / (N pi))``;
      * a float: one fixed radius (m) for every click; 5 floats: a fixed radius per finger.

    One disc per finger cannot fit an elongated fingertip footprint: a perfectly centred disc of the same area
    reaches IoU 0.68 on an ellipse with the fingers' measured axis ratio (1.85) and 0.57 at the thumb's (2.4), before
    the quantisation of ~15-30 sampled points per patch.

    Returns a dict: ``median_iou``, ``mean_iou``, ``frac_at_least_half``, ``per_finger_median`` (5,), ``ious``
    (pairs,), ``fingers`` (pairs,), ``n_frames``, ``n_pairs``, ``radius_rule``.
    """
    from tqdm.auto import tqdm

    from .data import grab
    from .objects import sample_points

    if hand is None:
        from .hand import load_hand

        hand = load_hand()
    frames = grab.load_grab_split(root, split)
    S = len(frames) if max_frames is None else min(len(frames), int(max_frames))
    labels = torch.as_tensor(np.asarray(hand.scm_labels))
    if isinstance(radius, str):
        if radius not in ("count", "area"):
            raise InputError(f"radius must be 'count', 'area', a float or 5 floats, got {radius!r}.")
        rule = ("count: the click covers the finger's number of touched points (geodesic radius of the n_f nearest)"
                if radius == "count" else "area: r = sqrt(n_f * mesh_area / (N pi)) (flat disc of the contact area)")
    elif np.ndim(radius) == 0:
        rule = f"fixed {float(radius) * 1000:.1f} mm"
    else:
        if len(radius) != N_FINGERS:
            raise InputError(f"per-finger radius needs 5 values, got {len(radius)}.")
        rule = "per finger " + ", ".join(f"{FINGERS[f]} {r * 1000:.1f} mm" for f, r in enumerate(radius))
    rule += f"; kNN graph k={k}, N={n_points}, seed={seed}"
    params = torch.as_tensor(frames.params[:S])
    with torch.no_grad():
        verts = torch.cat([hand(params[i:i + 256]).vertices for i in range(0, S, 256)])
    objects: dict[str, tuple] = {}
    ious, fingers = [], []
    for i in tqdm(range(S), desc=f"GRAB {split} click rebuild", disable=None if progress is None else not progress):
        name = frames.obj_names[i]
        if name not in objects:
            mesh = grab.load_object_mesh(frames.root, name)
            pts, nrm = sample_points(mesh, n_points, seed=seed)
            objects[name] = (pts, ClickSCM(pts, nrm, k=k, max_radius=0.05, precompute_max=0), float(mesh.area) / n_points)
        pts, clicker, apt = objects[name]
        posed = np.asarray(grab.pose_object(pts, frames.obj_rotmat[i], frames.obj_transl[i]), dtype=np.float32)
        target = semantic_contact_map(torch.from_numpy(posed)[None], verts[i:i + 1], labels)[0]
        clicker.clear()
        for loc, f in clicks_from_scm(target, posed):
            # snap in the posed frame; the index is the same point in the template frame
            j = int(np.argmin(np.linalg.norm(posed - loc, axis=1)))
            n_f = int(target[:, f].sum())
            if radius == "count":
                r = clicker.radius_covering(j, n_f)
            elif radius == "area":
                r = click_radius_from_area(n_f, apt)
            elif np.ndim(radius) == 0:
                r = float(radius)
            else:
                r = float(radius[f])
            clicker.click(j, f, radius=min(max(r, 1e-6), clicker.max_radius))
        iou = per_finger_iou(clicker.scm, target)
        for f in range(N_FINGERS):
            if target[:, f].sum() > 0:
                ious.append(iou[f])
                fingers.append(f)
    ious_a, fingers_a = np.asarray(ious), np.asarray(fingers)
    per = np.array([np.median(ious_a[fingers_a == f]) if (fingers_a == f).any() else np.nan for f in range(N_FINGERS)])
    return {
        "median_iou": float(np.median(ious_a)) if len(ious_a) else float("nan"),
        "mean_iou": float(np.mean(ious_a)) if len(ious_a) else float("nan"),
        "frac_at_least_half": float((ious_a >= 0.5).mean()) if len(ious_a) else float("nan"),
        "per_finger_median": per,
        "ious": ious_a,
        "fingers": fingers_a,
        "n_frames": S,
        "n_pairs": int(len(ious_a)),
        "radius_rule": rule,
    }
