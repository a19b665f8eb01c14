"""Contact maps on the object's points (paper section 4.1): the contact map C, BM, GM and the SCM (Eq. 1).

==================================================  ================================================================
``contact_heatmap``                                 the contact map C in [0, 1]: ``1 - clip(d / tau, 0, 1)``
``binary_map``                                      BM, 1 where ``d < tau`` (the paper's B_o, Eq. 8, is the inverse)
``gaussian_map``                                    GM, BM smoothed with a Gaussian kernel over the point cloud
``semantic_contact_map`` (``_naive``: reference)    SCM = FingertouchAnalysis(O, H), (B, N, 5) in {0, 1}, 1 = touched
``scm_from_official`` / ``scm_to_official``         convert to / from the official release (0 = touched)
``proximity_field``                                 per channel, how near each point is to the marked points
``scm_heatmap``                                     a contact map from the SCM alone (the trivial baseline map)
==================================================  ================================================================

SCM convention: ``scm[b, i, f] = 1`` when object point ``i`` lies within ``tau`` (default ``TAU_SCM`` = 5 mm) of a
hand vertex labelled ``f`` (0 thumb .. 4 pinky); a point may carry several fingers (section 4.1: the relation
between fingers and object points is many-to-many). With ``HandModel.scm_labels`` (fingertip = distal-segment
regions, the default everywhere) this is the paper's SCM; with ``HandModel.finger_labels`` it is the whole-finger
variant. The paper stores touched pairs as 0; we store 1 (``scm_from_official`` converts).
"""
from __future__ import annotations

import numpy as np
import torch

from ..constants import N_FINGERS, TAU_BINARY, TAU_HEATMAP, TAU_SCM
from ..errors import InputError, check_shape
from ._inputs import DEFAULT_CHUNK_ELEMENTS, as_points, chunk, labels_tensor, pair
from .distance import finger_distance_naive, near_pairs

__all__ = ["contact_heatmap", "binary_map", "gaussian_map", "semantic_contact_map", "semantic_contact_map_naive",
           "scm_from_official", "scm_to_official", "proximity_field", "PROXIMITY_SCALE",
           "scm_heatmap"]

#: Distance in metres at which :func:`proximity_field` reaches 0 (3 cm: past the 2 cm heatmap ramp of a contact).
PROXIMITY_SCALE = 0.03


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

    The paper's B_o (Eq. 8) is the inverse (0 = contact): ``B_paper = 1 - binary_map(d, tau)``; the loss
    L_C (Eq. 9) weights the predicted map with ``1 - B_paper``, i.e. with this map.
    """
    d = torch.as_tensor(dist)
    if not tau > 0:
        raise InputError(f"tau must be a positive distance in metres, got {tau}.")
    dt = d.dtype if torch.is_floating_point(d) else torch.float32
    return (d < tau).to(dt)


def gaussian_map(points, binary, sigma: float = 0.005, *, chunk_elements: int = DEFAULT_CHUNK_ELEMENTS) -> torch.Tensor:
    """Gaussian map GM: the binary map smoothed with a Gaussian kernel over the point cloud (the "gaussian map"
    contact condition of the paper's ablation, section 5.3 and Table 3).

    ``gm_i = sum_j K_ij b_j / sum_j K_ij`` with ``K_ij = exp(-|p_i - p_j|^2 / (2 sigma^2))``: a normalised
    kernel average, so GM lies in [0, 1], is 1 deep inside a contact patch and fades over ~2 sigma at
    its border. The one GM of the library: training features (``data/features.py``, one kernel per object for
    all its grasps) and inference (``SemanticModule.condition_from_scm``) both call it.

    Args:
        points: (B, N, 3) points, metres. B = 1 shares one kernel across every map of ``binary`` (GM is invariant
            to a rigid motion of the points, so all grasps of one object can use its template points).
        binary: (B, N) or, with one point cloud, (S, N) maps in {0, 1} (or any [0, 1] values).
        sigma: kernel width, metres.
        chunk_elements: bound on the elements of one intermediate (b, rows, N) kernel block.

    Returns:
        (B, N) (or (S, N)) in the points' dtype, differentiable w.r.t. both inputs.

    Numerics: squared distances from coordinate differences of the centred points (exact to float rounding; a
    ``|p|^2 - 2 p.q + |q|^2`` expansion loses ~1e-6 of GM in float32), and the exponent clamped at -40
    (``K < 5e-18``, far below float32 resolution next to ``K_ii = 1``): ``exp`` of very negative numbers is
    several times slower on CPUs (subnormal results) and changes nothing here.
    """
    p = as_points("points", points)
    b = torch.as_tensor(binary).to(device=p.device, dtype=p.dtype)
    B, N, _ = p.shape
    check_shape("binary", b, (None if B == 1 else B, N), "Pass binary_map(dist) with the points' (B, N) shape.")
    if not sigma > 0:
        raise InputError(f"sigma must be a positive length in metres, got {sigma}.")
    shared = B == 1  # one kernel for every map
    p = p - p.mean(1, keepdim=True)
    scale = -0.5 / (sigma * sigma)
    bs = chunk(B, N * N * 4, chunk_elements)
    rs = chunk(N, bs * N * 4, chunk_elements)
    out = []
    for b0 in range(0, B, bs):
        pb = p[b0:b0 + bs]
        row = []
        for r0 in range(0, N, rs):
            q = pb[:, r0:r0 + rs]
            d2 = None
            for k in range(3):  # (b, r, N) per component: reductions over a last axis of 3 are slow on CPU
                dk = q[:, :, None, k] - pb[:, None, :, k]
                d2 = dk * dk if d2 is None else torch.addcmul(d2, dk, dk)
            K = torch.exp((d2 * scale).clamp(min=-40.0))  # (b, r, N)
            if shared:
                num = b @ K[0].T  # (S, r)
            else:
                num = torch.bmm(K, b[b0:b0 + bs, :, None])[..., 0]  # (b, r)
            row.append(num / K.sum(-1))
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
    x, y = pair(obj_points, hand_vertices)
    B, N, _ = x.shape
    lab = labels_tensor(labels, y.shape[1], y.device)
    with torch.no_grad():  # a {0,1} map has no useful gradient
        pt, fi, val = near_pairs(x, y, lab, float(tau), chunk_elements)
        hit = val < tau
        out = torch.zeros(B * N * N_FINGERS, dtype=x.dtype, device=x.device)
        out[pt[hit] * N_FINGERS + fi[hit]] = 1.0
    return out.reshape(B, N, N_FINGERS)


def semantic_contact_map_naive(obj_points, hand_vertices, labels, tau: float = TAU_SCM) -> np.ndarray:
    """Slow reference of :func:`semantic_contact_map`: the definition read directly, per sample and finger a
    ``scipy.spatial.cKDTree`` query (:func:`~.distance.finger_distance_naive` with ``cutoff=tau``), float64.

    Returns a (B, N, 5) float32 numpy array in {0, 1} (1 = within ``tau``, strictly). ``benchmarks/bench_contacts.py``
    times the fast SCM against it (its reference (a)).
    """
    if not tau > 0:
        raise InputError(f"tau must be a positive distance in metres, got {tau}.")
    return (finger_distance_naive(obj_points, hand_vertices, labels, cutoff=tau) < tau).astype(np.float32)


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


def proximity_field(points, marks, scale: float = PROXIMITY_SCALE, *,
                    chunk_elements: int = DEFAULT_CHUNK_ELEMENTS) -> torch.Tensor:
    """How near each object point is to the marked points of each channel: ``1 - clip(d_ik / scale, 0, 1)``.

    points (B, N, 3) or (N, 3) metres; marks (B, N, K) or (N, K), a point is marked in channel k when
    ``marks[..., k] > 0.5`` (an SCM: touched by finger k; a binary map with K = 1). ``d_ik`` is the Euclidean
    distance from point i to the nearest marked point of channel k (0 on a marked point, so the field is 1 there);
    a channel with no marked point is 0 everywhere. Returns (B, N, K) (or (N, K)) float in [0, 1].

    It is the SCM re-encoded as a smooth field, a pure function of the SCM and the points: what the "map derived
    from the SCM alone" of the evaluation is made of, and the extra condition channels of the Semantic Conditional
    Module (``SemanticModuleConfig.cond_features = "proximity"``), whose few-neighbour PointNet cannot measure a
    distance to a clicked patch more than one kNN hop away on its own.
    """
    pts = torch.as_tensor(points)
    m = torch.as_tensor(marks)
    single = pts.dim() == 2
    if single:
        pts, m = pts[None], m[None]
    check_shape("points", pts, (None, None, 3), "Pass object points (B, N, 3) in metres.")
    check_shape("marks", m, (pts.shape[0], pts.shape[1], None), "Pass the marks (B, N, K) on the same points.")
    if not scale > 0:
        raise InputError(f"scale must be a positive distance in metres, got {scale}.")
    pts = pts.float()
    B, N, K = m.shape
    out = pts.new_zeros(B, N, K)
    marked = m > 0.5
    step = chunk(B, N * N, chunk_elements)
    for b0 in range(0, B, step):
        sl = slice(b0, b0 + step)
        d = torch.cdist(pts[sl], pts[sl])  # (b, N, N)
        for k in range(K):
            dk = torch.where(marked[sl, None, :, k], d, d.new_full((), float("inf"))).amin(-1)  # (b, N)
            out[sl, :, k] = 1.0 - (dk / scale).clamp(0.0, 1.0)  # inf -> 0
    return out[0] if single else out


def scm_heatmap(points, scm, tau: float = TAU_SCM) -> torch.Tensor:
    """A contact map computed from the SCM alone: ``1 - clip(d / tau, 0, 1)`` with d the distance from each point to
    the nearest point any finger touches (``scm > 0.5``); default ``tau = TAU_SCM`` (5 mm, the SCM's own scale).

    points (B, N, 3) or (N, 3) metres; scm (B, N, 5) or (N, 5) -> (B, N) or (N,) in [0, 1]. The yardstick a Semantic
    Conditional Module has to beat: it knows where the fingertips touch and nothing about the rest of the hand
    (on the GRAB subset's test grasps its IoU with the ground-truth map at heat > 0.75 is about 0.72; issue 12).
    """
    s = torch.as_tensor(scm)
    return proximity_field(points, s.amax(-1, keepdim=True), scale=tau)[..., 0]
