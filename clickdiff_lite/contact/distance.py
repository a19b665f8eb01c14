"""Contact distances: object point -> nearest hand vertex, and -> nearest vertex of each finger region.

The distances behind every map of paper section 4.1 (the contact map C, BM, the SCM of Eq. 1). Batched torch
(CPU or CUDA, float32 or float64), chunked so that the full ``(B, N, V)`` distance tensor is never held in memory,
and exact: distances are recomputed from coordinate differences, never read off a ``|x|^2 + |y|^2 - 2 x.y``
expansion, so they match the slow references to float rounding (``tests/test_contact.py`` checks 1e-6 m).

Beside each fast kernel stands its slow, plain reference (scipy ``cKDTree`` queries in float64 numpy, one sample
and one finger at a time), the definition read directly; the tests and ``benchmarks/bench_contacts.py`` check
the fast kernels against them:

==========================  ==========================  ===============================================================
fast                        reference                   what
==========================  ==========================  ===============================================================
``contact_distance``        ``contact_distance_naive``  (B, N) metres to the nearest hand vertex (ARCTIC's ``dist.or``)
``finger_distance``         ``finger_distance_naive``   (B, N, 5) metres to the nearest vertex labelled with each finger
``near_pairs``              ``finger_distance_naive``   the pruned kernel of ``finger_distance(cutoff=)`` and the SCM:
                            with ``cutoff``             only (point, finger) pairs that can lie within the cutoff
==========================  ==========================  ===============================================================
"""
from __future__ import annotations

import numpy as np
import torch

from ..constants import N_FINGERS
from ..errors import InputError
from ._inputs import DEFAULT_CHUNK_ELEMENTS, chunk, labels_tensor, pair

__all__ = ["contact_distance", "contact_distance_naive", "finger_distance", "finger_distance_naive", "near_pairs",
           "DEFAULT_CHUNK_ELEMENTS", "CLUSTER_SIZE"]

#: Largest vertex cluster of a finger region in the pruned finger distances / SCM (a speed knob, not a result knob).
CLUSTER_SIZE = 16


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


def _numpy_pair(obj_points, hand_vertices) -> tuple[np.ndarray, np.ndarray]:
    """The fast kernels' input checks and broadcasting (``_inputs.pair``), then float64 numpy arrays."""
    x, y = pair(obj_points, hand_vertices)
    if y.shape[1] == 0 or x.shape[1] == 0:
        raise InputError(f"need at least one object point and one hand vertex, got N={x.shape[1]}, V={y.shape[1]}.")
    return x.detach().cpu().double().numpy(), y.detach().cpu().double().numpy()


# --------------------------------------------------- kernels, each followed by its slow reference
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
    x, y = pair(obj_points, hand_vertices)
    B, N, _ = x.shape
    V = y.shape[1]
    if V == 0 or N == 0:
        raise InputError(f"contact_distance needs at least one object point and one hand vertex, got N={N}, V={V}.")
    # centre both sets on the hand so the score's rounding is relative to hand-sized coordinates
    c = y.detach().mean(1, keepdim=True)
    xc, yc = x - c, y - c
    y2 = (yc.detach() ** 2).sum(-1)  # (B, V)
    k = min(2, V)
    bs = chunk(B, N * V, chunk_elements)
    ns = chunk(N, bs * V, chunk_elements)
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



def contact_distance_naive(obj_points, hand_vertices, *, return_index: bool = False):
    """Slow reference of :func:`contact_distance`: per sample a ``scipy.spatial.cKDTree`` over the hand vertices
    and a nearest-vertex query of every object point, in float64.

    Same inputs and broadcasting as the fast kernel. Returns (B, N) float64 numpy distances (m); with
    ``return_index`` also the (B, N) int64 index of the nearest vertex.
    """
    from scipy.spatial import cKDTree

    x, y = _numpy_pair(obj_points, hand_vertices)
    dist = np.empty(x.shape[:2])
    index = np.empty(x.shape[:2], dtype=np.int64)
    for b in range(x.shape[0]):
        dist[b], index[b] = cKDTree(y[b]).query(x[b])
    return (dist, index) if return_index else dist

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
    x, y = pair(obj_points, hand_vertices)
    B, N, _ = x.shape
    lab = labels_tensor(labels, y.shape[1], y.device)
    if cutoff is None:
        table, present = _finger_table(lab)
        K = table.shape[1]
        fv = y[:, table]  # (B, 5, K, 3) vertices of each finger region (padded with duplicates)
        inf = torch.tensor(float("inf"), dtype=x.dtype, device=x.device)
        out = []
        bs = chunk(B, N * N_FINGERS * K * 3, chunk_elements)
        ns = chunk(N, bs * N_FINGERS * K * 3, chunk_elements)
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
    pt, fi, val = near_pairs(x, y, lab, cutoff, chunk_elements)
    out = torch.full((B * N * N_FINGERS,), float("inf"), dtype=x.dtype, device=x.device)
    out = out.scatter_reduce_(0, pt * N_FINGERS + fi, val, reduce="amin", include_self=True)
    return out.reshape(B, N, N_FINGERS)



def finger_distance_naive(obj_points, hand_vertices, labels, *, cutoff: float | None = None) -> np.ndarray:
    """Slow reference of :func:`finger_distance` (and of :func:`near_pairs`, with ``cutoff``): per sample and
    finger a ``scipy.spatial.cKDTree`` over that finger's labelled vertices and a nearest-vertex query of every
    object point, in float64.

    Same inputs as the fast kernel. Returns (B, N, 5) float64 numpy distances (m), +inf for a finger without
    labelled vertices; with ``cutoff`` (``distance_upper_bound`` of the query) distances ``>= cutoff`` are +inf.
    """
    from scipy.spatial import cKDTree

    x, y = _numpy_pair(obj_points, hand_vertices)
    lab = labels_tensor(labels, y.shape[1], "cpu").numpy()
    bound = np.inf
    if cutoff is not None:
        bound = float(cutoff)
        if not bound > 0:
            raise InputError(f"cutoff must be a positive distance in metres, got {cutoff}.")
    out = np.full(x.shape[:2] + (N_FINGERS,), np.inf)
    for b in range(x.shape[0]):
        for f in range(N_FINGERS):
            if (lab == f).any():
                out[b, :, f] = cKDTree(y[b, lab == f]).query(x[b], distance_upper_bound=bound)[0]
    return out

def near_pairs(x: torch.Tensor, y: torch.Tensor, lab: torch.Tensor, cutoff: float,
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
    bs = chunk(B, N * N_FINGERS * 2, chunk_elements)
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
    ps = chunk(pt.numel(), F * 8, chunk_elements)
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
    ps = chunk(pt.numel(), M * 8, chunk_elements)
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
