"""Tactile-Guided Constraint, L_TGC (paper Sec. 4.3, Eq. 5).

For each finger a predefined set of **pad vertices** on the inner (palmar) surface of its distal and middle
segments, each with a weight that falls with distance to the pad centre (the centre of the fingertip pad);
the finger's **touch centroid** ``H_f`` is the weighted mean of its pad vertices. Then::

    L_TGC = sum over touched pairs (i, f) of the SCM of || O_i - H_f ||_2        (paper Eq. 5)

normalised here by the number of touched pairs of each sample (the paper sums; a mean keeps the loss scale independent of how many points are touched),
then averaged over the batch (``reduction="mean"``); ``reduction="sum"`` keeps the paper's raw per-sample sum.

Pads are computed from the hand model itself (``compute_pads``), so they work for the stand-in and for real
MANO: in a curled reference pose (the mean grasp pose of the hand's pose prior when the hand package ships one,
else a flexion about each finger's own axis) the palmar side of a segment is the side the finger curls toward
and that faces the grasp centre (for the thumb: the side facing the fingers it opposes). A vertex belongs to the
pad when its vertex normal in that pose points that way (cosine >= ``min_cos``). No global state: functions take ``pads=`` (or ``hand=``) and default to
the default hand through a cache keyed by the arguments (``default_pads``).
"""
from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass

import numpy as np
import torch

from .constants import FINGER_JOINTS, FINGERS, HAND_POSE, N_FINGERS, N_MANO
from .errors import InputError, check_shape
from .hand.labels import vertex_normals

log = logging.getLogger(__name__)

__all__ = ["FingerPads", "compute_pads", "default_pads", "finger_centroids", "tgc_loss", "vertex_normals"]

#: Segment ids in ``HandModel.segment_labels``: 0 proximal, 1 middle, 2 distal.
MIDDLE, DISTAL = 1, 2


@dataclass(frozen=True)
class FingerPads:
    """Pad vertex sets and weights of the five fingers (thumb..pinky).

    Attributes:
        ids: (5, K) int64 vertex ids, padded (padding entries have weight 0).
        weights: (5, K) float32, each row sums to 1.
        centres: (5, 3) pad centres in the reference pose used to build them (for plots), metres.
        sets: tuple of five int arrays, the pad vertex ids of each finger without padding.
        info: how the pads were built (reference pose, thresholds).
    """

    ids: torch.Tensor
    weights: torch.Tensor
    centres: torch.Tensor
    sets: tuple
    info: dict

    def to(self, device=None, dtype=None) -> "FingerPads":
        return FingerPads(self.ids.to(device), self.weights.to(device=device, dtype=dtype), self.centres.to(device),
                          self.sets, self.info)

    @classmethod
    def from_sets(cls, sets, weights, centres=None, info=None) -> "FingerPads":
        """Build from five id arrays and five matching weight arrays (normalised here)."""
        if len(sets) != N_FINGERS or len(weights) != N_FINGERS:
            raise InputError(f"need one vertex set and one weight array per finger (5), got {len(sets)} and {len(weights)}.")
        k = max(len(s) for s in sets)
        if min(len(s) for s in sets) == 0:
            raise InputError("every finger needs at least one pad vertex; got an empty set for "
                             + ", ".join(FINGERS[f] for f in range(5) if len(sets[f]) == 0) + ".")
        ids = torch.zeros(N_FINGERS, k, dtype=torch.long)
        w = torch.zeros(N_FINGERS, k)
        for f in range(N_FINGERS):
            s = torch.as_tensor(np.asarray(sets[f]), dtype=torch.long)
            wf = torch.as_tensor(np.asarray(weights[f]), dtype=torch.float32)
            if wf.shape != s.shape or (wf < 0).any() or not wf.sum() > 0:
                raise InputError(f"pad weights of {FINGERS[f]} must be non-negative, not all zero, one per vertex.")
            ids[f, : len(s)] = s
            ids[f, len(s):] = s[0]
            w[f, : len(s)] = wf / wf.sum()
        c = torch.zeros(N_FINGERS, 3) if centres is None else torch.as_tensor(np.asarray(centres), dtype=torch.float32)
        return cls(ids, w, c, tuple(np.asarray(s, dtype=np.int64) for s in sets), dict(info or {}))


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _perp(v: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Component of v perpendicular to the unit vector axis."""
    return v - (v * axis).sum(-1, keepdim=True) * axis


def _prior_mean_pose(hand) -> tuple[torch.Tensor | None, str]:
    """The mean grasp finger pose (45,) of the hand package's pose prior for the hand's side, else None."""
    try:
        from .hand.prior import load_grasp_prior
    except Exception as e:  # pragma: no cover - depends on the hand package
        return None, f"no grasp prior ({type(e).__name__})"
    side = getattr(hand, "side", "right")
    try:
        prior = load_grasp_prior(side=side)
    except Exception as e:  # pragma: no cover
        return None, f"grasp prior unavailable: {e}"
    mean = torch.as_tensor(np.asarray(prior.mean), dtype=torch.float32).reshape(-1)
    if mean.numel() != 45:  # pragma: no cover
        return None, "grasp prior mean is not 45-d"
    return mean, f"mean grasp pose of hand.prior ({side})"


def _flexion_pose(hand, angle: float) -> torch.Tensor:
    """(45,) finger pose that flexes every finger joint by ``angle`` rad about its own flexion axis.

    The flexion axis of a finger is perpendicular to the finger (MCP->tip) and to the palm normal; the palm
    normal is signed so that the thumb lies on its side (the thumb sits in front of the palm in MANO's rest
    pose, reference/mano_rest_skeleton.json). Rotating the chain about that axis, the sign is chosen so that
    the fingertip moves toward the palmar side. Joints are in the parent frame, which at rest is the world frame.
    """
    j = torch.as_tensor(np.asarray(hand.rest_joints), dtype=torch.float32)
    wrist = j[0]
    mcps = torch.stack([j[FINGER_JOINTS[f][0]] for f in range(1, 5)])
    pts = torch.cat([wrist[None], mcps])
    c = pts.mean(0)
    _, _, vh = torch.linalg.svd(pts - c)
    n = vh[-1]
    if ((j[16] - c) * n).sum() < 0:  # thumb tip on the palmar side
        n = -n
    pose = torch.zeros(15, 3)
    for f, chain in enumerate(FINGER_JOINTS):
        d = _unit(j[16 + f] - j[chain[0]])
        axis = _unit(torch.cross(n, d, dim=0)) if f else _unit(torch.cross(_unit(c - j[chain[0]]), d, dim=0))
        # pick the rotation sign that moves the tip toward the palmar side (toward n, or toward the palm for the thumb)
        target = n if f else _unit(_perp(c - j[chain[0]], d))
        rotated = torch.cross(axis, d, dim=0)  # direction the tip moves for a positive rotation
        sign = 1.0 if (rotated * target).sum() > 0 else -1.0
        for jid in chain:
            pose[jid - 1] = sign * angle * axis
    return pose.reshape(45)


def compute_pads(hand, *, flex_pose=None, min_cos: float = 0.2, sigma: float = 0.008,
                 tip_shift: float = 0.0) -> FingerPads:
    """Pad vertex sets and weights of each finger, computed from a hand model (stand-in or MANO).

    Steps, per finger f (``FINGER_JOINTS`` chain J1, J2, J3 and tip), all in a curled reference pose
    (``flex_pose`` (45,), default: the pose prior's mean grasp pose, else ``_flexion_pose``, every joint
    flexed 0.6 rad), i.e. the hand holding an imaginary object:

      1. the **grasp centre** g = mean of the 5 tips and the palm centre (wrist and 4 MCPs): where a held object is;
      2. the palmar direction p_s of each segment s (middle, distal), perpendicular to the segment:
         - index..pinky: the sum of the **curl** direction (middle: ``d_distal - d_proximal``, distal:
           ``d_distal - d_middle``, made perpendicular: the side the finger bends toward) and the direction
           from the segment toward g;
         - thumb: the direction toward g only (the thumb pad faces the fingers it opposes; its own flexion
           axis is not where its pad faces);
      3. pad = vertices of f's middle and distal segments (``segment_labels`` 1, 2) whose vertex normal has
         cosine >= ``min_cos`` with p_s;
      4. pad centre = mean of the distal pad vertices (the fingertip pad, where SCM contacts are), moved by
         ``tip_shift`` of the way toward the tip vertex; weights ``exp(-|v - centre|^2 / (2 sigma^2))``.

    Checked on real grasps (stand-in hand, GRAB train frames, ``tests/test_tgc.py``): each pad's mean normal
    agrees with the mean normal of the vertices that actually touch the object (cosine 0.79 thumb, 0.85 index,
    0.97 middle/ring/pinky); ``sigma`` 8 mm and ``min_cos`` 0.2 gave the lowest ground-truth-hand L_TGC
    among the settings tried (~13 mm: a contact patch has a ~1 cm spread around its centroid, so a real grasp
    never reaches 0).

    Returns :class:`FingerPads`.
    """
    fl = np.asarray(hand.finger_labels)
    sl = np.asarray(hand.segment_labels)
    info: dict = {"min_cos": min_cos}
    if flex_pose is None:
        pose, src = _prior_mean_pose(hand)
        if pose is None:
            pose, src = _flexion_pose(hand, 0.6), f"generic flexion 0.6 rad ({src})"
    else:
        pose, src = torch.as_tensor(np.asarray(flex_pose), dtype=torch.float32).reshape(-1), "given flex_pose"
        if pose.numel() != 45:
            raise InputError(f"flex_pose must be the 45 finger axis-angle values, got {pose.numel()} values.")
    info["reference_pose"] = src
    params = torch.zeros(1, N_MANO)
    params[0, HAND_POSE] = pose
    dev = next((p.device for p in hand.parameters()), torch.device("cpu")) if isinstance(hand, torch.nn.Module) else "cpu"
    with torch.no_grad():
        out = hand(params.to(dev))
    v = out.vertices[0].float().cpu()
    j = out.joints[0].float().cpu()
    nrm = vertex_normals(v, hand.faces)
    palm = j[[0] + [FINGER_JOINTS[f][0] for f in range(1, 5)]].mean(0)
    grasp_centre = torch.cat([j[16:21], palm[None]]).mean(0)
    sets, weights, centres, bend = [], [], [], []
    for f, (j1, j2, j3) in enumerate(FINGER_JOINTS):
        dp, dm, dd = _unit(j[j2] - j[j1]), _unit(j[j3] - j[j2]), _unit(j[16 + f] - j[j3])
        bend.append(float(math.degrees(math.acos(float((dm * dd).sum().clamp(-1, 1))))))
        ids = []
        for seg, axis, curl in ((MIDDLE, dm, dd - dp), (DISTAL, dd, dd - dm)):
            cand = np.nonzero((fl == f) & (sl == seg))[0]
            if len(cand) == 0:
                continue
            towards = _unit(_perp(grasp_centre - v[cand].mean(0), axis))
            p = towards if f == 0 else _unit(_unit(_perp(curl, axis)) + towards)
            cos = (nrm[cand] * p).sum(-1).numpy()
            ids.append((seg, cand[cos >= min_cos]))
        distal = next((i for s, i in ids if s == DISTAL), np.zeros(0, dtype=np.int64))
        allids = np.concatenate([i for _, i in ids]) if ids else np.zeros(0, dtype=np.int64)
        if len(distal) == 0 or len(allids) == 0:
            raise InputError(f"no palmar pad vertices found for the {FINGERS[f]} (min_cos={min_cos}); "
                             "check HandModel.segment_labels / finger_labels or lower min_cos.")
        centre = v[distal].mean(0)
        centre = centre + tip_shift * (v[int(hand.tip_ids[f])] - centre)
        w = torch.exp(-((v[allids] - centre) ** 2).sum(-1) / (2.0 * sigma * sigma))
        sets.append(allids)
        weights.append(w.numpy())
        centres.append(centre.numpy())
    info["distal_bend_deg"] = bend
    info["sigma"] = sigma
    info["tip_shift"] = tip_shift
    return FingerPads.from_sets(sets, weights, np.stack(centres), info)


@functools.lru_cache(maxsize=8)
def _cached_pads(side: str, model_dir: str | None, min_cos: float) -> FingerPads:
    from .hand import load_hand

    hand = load_hand(side=side, model_dir=model_dir)
    return compute_pads(hand, min_cos=min_cos)


def default_pads(side: str = "right", model_dir: str | None = None, min_cos: float = 0.2) -> FingerPads:
    """Pads of ``hand.load_hand(side, model_dir)`` (cached per argument tuple; ``model_dir`` None = the default
    hand: ``$CLICKDIFF_MANO_DIR`` or the stand-in)."""
    if model_dir is None:
        from .paths import mano_dir

        md = mano_dir()
        model_dir = str(md) if md is not None else None
    return _cached_pads(side, model_dir, float(min_cos))


def _resolve_pads(pads, hand) -> FingerPads:
    if pads is not None:
        if not isinstance(pads, FingerPads):
            raise InputError(f"pads must be a tgc.FingerPads (from compute_pads(hand)), got {type(pads).__name__}.")
        return pads
    if hand is not None:
        return compute_pads(hand)
    return default_pads()


def finger_centroids(vertices, pads: FingerPads | None = None, *, hand=None) -> torch.Tensor:
    """Touch centroids H_f of the five fingers: the pad-weighted mean of each finger's pad vertices.

    Args:
        vertices: (B, V, 3) hand vertices (778 for MANO), metres.
        pads: :class:`FingerPads`; default ``compute_pads(hand)`` if ``hand`` is given, else ``default_pads()``.
    Returns:
        (B, 5, 3) centroids, differentiable w.r.t. ``vertices``.
    """
    if not isinstance(vertices, torch.Tensor):
        vertices = torch.as_tensor(np.asarray(vertices), dtype=torch.float32)
    check_shape("vertices", vertices, (None, None, 3), "Pass a batch of hand vertices (B, 778, 3): vertices[None].")
    p = _resolve_pads(pads, hand)
    if int(p.ids.max()) >= vertices.shape[1]:
        raise InputError(f"pads index vertex {int(p.ids.max())} but the hand has {vertices.shape[1]} vertices: "
                         "build the pads from the same hand model (compute_pads(hand)).")
    ids = p.ids.to(vertices.device)
    w = p.weights.to(device=vertices.device, dtype=vertices.dtype)
    picked = vertices.index_select(1, ids.reshape(-1)).reshape(vertices.shape[0], *ids.shape, 3)  # (B, 5, K, 3)
    return (picked * w[None, :, :, None]).sum(2)


def _safe_norm(x: torch.Tensor) -> torch.Tensor:
    """||x|| over the last axis with a zero (not NaN) gradient at x = 0."""
    sq = (x * x).sum(-1)
    pos = sq > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def tgc_loss(hand_vertices, obj_points, scm, pads: FingerPads | None = None, *, hand=None,
             reduction: str = "mean") -> torch.Tensor:
    """Tactile-Guided Constraint (paper Eq. 5): ``sum_{(i,f) touched} || O_i - H_f ||_2`` / #pairs.

    Args:
        hand_vertices: (B, V, 3) hand vertices, metres.
        obj_points: (B, N, 3) object points O, metres (B = 1 broadcasts).
        scm: (B, N, 5) Semantic Contact Map, 1 = point i touched by finger f (soft values in [0,1] act as
            pair weights: ``sum w d / sum w``).
        pads: finger pads (see ``finger_centroids``).
        reduction: ``"mean"`` (default): per sample the mean over its touched pairs, then the batch mean;
            ``"sum"``: per sample the paper's raw sum over pairs, then the batch mean; ``"none"``: (B,) per-sample means.
    Returns:
        scalar (or (B,)) in metres. A sample without touched pairs contributes 0 (with a zero gradient, no NaN).
    """
    if reduction not in ("mean", "sum", "none"):
        raise InputError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}.")
    h = hand_vertices if isinstance(hand_vertices, torch.Tensor) else torch.as_tensor(np.asarray(hand_vertices))
    o = obj_points if isinstance(obj_points, torch.Tensor) else torch.as_tensor(np.asarray(obj_points))
    s = scm if isinstance(scm, torch.Tensor) else torch.as_tensor(np.asarray(scm))
    check_shape("hand_vertices", h, (None, None, 3), "Add a batch dimension: hand_vertices[None].")
    check_shape("obj_points", o, (None, None, 3), "Add a batch dimension: obj_points[None].")
    check_shape("scm", s, (None, o.shape[1], N_FINGERS), "The SCM is (B, N, 5) with the object points' N.")
    B = h.shape[0]
    if o.shape[0] not in (1, B) or s.shape[0] not in (1, B):
        raise InputError(f"batch sizes differ: hand_vertices {B}, obj_points {o.shape[0]}, scm {s.shape[0]} (1 broadcasts).")
    dt = h.dtype if torch.is_floating_point(h) else torch.float32
    o = o.to(device=h.device, dtype=dt)
    s = s.to(device=h.device, dtype=dt)
    H = finger_centroids(h.to(dt), pads, hand=hand)  # (B, 5, 3)
    d = _safe_norm(o[:, :, None, :] - H[:, None, :, :])  # (B, N, 5)
    total = (s * d).sum((1, 2))
    if reduction == "sum":
        return total.mean()
    count = s.sum((1, 2))
    per = torch.where(count > 0, total / count.clamp_min(1e-12), total * 0.0)
    return per if reduction == "none" else per.mean()
