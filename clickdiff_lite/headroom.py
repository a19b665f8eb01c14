"""Headroom: what bounds a number, measured with oracles that no method may use (issue 12's unmet lines).

An evaluation table says how far a model is from the ground truth; these functions say how far *any* change of a
given kind could take it, by letting an oracle (the ground truth) do that change:

======================================  ==============================================================================
:func:`oracle_best_of`                  best-of-K chosen by the metric itself: the floor of every ranking of K samples
:func:`rotation_error_deg`              the whole hand's orientation error, whatever its parametrisation (Kabsch)
:func:`rigid_oracle`                    each predicted hand moved rigidly onto the ground truth: what is left is the
                                        finger articulation's share of an error
:func:`map_headroom`                    for a contact map that must beat the SCM-derived one: which ground-truth
                                        contacts the SCM misses, and how precise the added points must be to help
:func:`scm_rules`                       points a geometric rule on the SCM alone would add (a dilation, filled
                                        holes), to score against that bar
======================================  ==============================================================================

The contact maps are those of paper Sec. 4.1 (:mod:`clickdiff_lite.contact.maps`: heat 0.75 = within 5 mm of the
hand); CDev is paper Eq. 14 (:func:`clickdiff_lite.metrics.cdev`). ``tools/headroom.py`` prints all of them for a
checkpoint and ``docs/headroom.md`` holds the bundled checkpoints' figures.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from .errors import InputError, check_shape

__all__ = ["oracle_best_of", "kabsch_rotation", "rotation_error_deg", "rigid_oracle", "map_headroom", "scm_rules"]


def oracle_best_of(per_sample: Tensor, ks: Sequence[int]) -> dict[int, float]:
    """Mean over conditions of the smallest error among the first k samples, for each k in ``ks``.

    per_sample (R, K): an error (e.g. CDev, mm) of K samples for each of R conditions, NaN where undefined (a
    condition without ground-truth contact: left out). The value for k is a floor: a best-of-k chosen by any
    ranking that does not see the ground truth can at best equal it. Returns {k: mean error}."""
    e = torch.as_tensor(per_sample, dtype=torch.float64)
    check_shape("per_sample", e, (None, None))
    out: dict[int, float] = {}
    for k in ks:
        if not 1 <= int(k) <= e.shape[1]:
            raise InputError(f"each k must be between 1 and the {e.shape[1]} samples per condition, got {k!r}.")
        best = torch.where(torch.isnan(e[:, :k]), torch.inf, e[:, :k]).min(1).values
        out[int(k)] = float(best[torch.isfinite(best)].mean()) if torch.isfinite(best).any() else float("nan")
    return out


def kabsch_rotation(pred: Tensor, gt: Tensor) -> Tensor:
    """The rotations R (B, 3, 3), no reflection, that best map the centred ``pred`` (B, V, 3) onto the centred
    ``gt`` (B, V, 3) in the least-squares sense: ``min_R sum_v |R (p_v - p_mean) - (g_v - g_mean)|^2``."""
    p, g = torch.as_tensor(pred), torch.as_tensor(gt)
    check_shape("pred", p, (None, None, 3))
    check_shape("gt", g, tuple(p.shape))
    from .hand.rotations import kabsch

    return kabsch(p.double(), g.double())[0]


def rotation_error_deg(pred_vertices: Tensor, gt_vertices: Tensor) -> Tensor:
    """(B,) degrees: the angle of the rotation that best aligns each predicted hand (B, V, 3) with its ground truth
    (:func:`kabsch_rotation`): the global orientation error, 0 for a hand that is only moved, 180 for one turned
    over."""
    R = kabsch_rotation(pred_vertices, gt_vertices)
    cos = (R.diagonal(dim1=1, dim2=2).sum(-1) - 1.0) / 2.0
    sin = 0.5 * torch.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1).norm(dim=-1)
    return torch.rad2deg(torch.atan2(sin, cos))  # atan2, not arccos: exact near 0 and 180 degrees


def rigid_oracle(pred_vertices: Tensor, gt_vertices: Tensor) -> Tensor:
    """Each predicted hand (B, V, 3) moved rigidly (rotation + translation, :func:`kabsch_rotation`) onto its
    ground truth (B, V, 3), metres: an error that stays after this is the finger articulation's (and the shape's)."""
    p = torch.as_tensor(pred_vertices)
    g = torch.as_tensor(gt_vertices)
    R = kabsch_rotation(p, g)
    pm = p.double().mean(1, keepdim=True)
    return ((p.double() - pm) @ R.transpose(1, 2) + g.double().mean(1, keepdim=True)).to(p.dtype)


def map_headroom(pred: Tensor, gt: Tensor, scm_set: Tensor, threshold: float = 0.75,
                 pred_thresholds: Sequence[float] = (0.6, 0.7, 0.75)) -> dict[str, float]:
    """How much a predicted contact map could add to the SCM-derived one, against the ground-truth map.

    pred (R, n), gt (R, n) heat in [0, 1] on the same points; scm_set (R, n) bool: the points the SCM marks
    (touched by a fingertip). A point counts as a contact when its heat is above ``threshold`` (0.75 = within
    5 mm of the hand, as in :func:`clickdiff_lite.evaluate.map_quality`).

    For one map with the SCM set S inside the ground-truth set G, IoU(S, G) = |S| / |G|; adding m points of which
    a share p are in G gives (|S| + p m) / (|G| + (1 - p) m), which is larger only when p > |S| / (|S| + |G|) =
    IoU / (1 + IoU): the break-even precision. Returns:

    - ``scm_in_gt_pct``: share of the SCM set's points that are ground-truth contacts (100 % by construction up to
      the strict / loose 5 mm edge);
    - ``gt_outside_scm_pct``: share of the ground-truth contacts the SCM does not mark (touched by the palm or
      the proximal phalanges);
    - ``break_even_precision``: mean over maps of IoU / (1 + IoU) of the SCM set;
    - ``precision_at_<t>`` and ``points_at_<t>``: for each t of ``pred_thresholds``, the share of ground-truth
      contacts among the predicted points above t that the SCM does not mark, and how many such points there are
      (precision NaN when none).
    """
    p, q = torch.as_tensor(pred), torch.as_tensor(gt)
    s = torch.as_tensor(scm_set).bool()
    check_shape("pred", p, (None, None))
    check_shape("gt", q, tuple(p.shape))
    check_shape("scm_set", s, tuple(p.shape))
    G = q > threshold
    inter = (s & G).sum(-1).double()
    size_g = G.sum(-1).double()
    union = (s | G).sum(-1).double()
    iou = torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(inter))
    out = {"scm_in_gt_pct": float((s & G).sum() / s.sum().clamp_min(1) * 100.0),
           "gt_outside_scm_pct": float((G & ~s).sum() / G.sum().clamp_min(1) * 100.0),
           "break_even_precision": float((iou / (1.0 + iou))[size_g > 0].mean()) if (size_g > 0).any() else
           float("nan")}
    for t in pred_thresholds:
        extra = (p > float(t)) & ~s
        n = int(extra.sum())
        out[f"precision_at_{t:g}"] = float(G[extra].double().mean()) if n else float("nan")
        out[f"points_at_{t:g}"] = float(n)
    return out


def scm_rules(points: Tensor, scm_set: Tensor, radii: Sequence[float] = (0.002, 0.003, 0.004),
              k: int = 10, fill: float = 0.7) -> dict[str, Tensor]:
    """Points outside the SCM that a geometric rule on the SCM alone would mark as contacts too.

    points (R, n, 3) metres, scm_set (R, n) bool (the points a fingertip touches). Returns name -> (R, n) bool, each
    disjoint from ``scm_set``:

    - ``"dilate <r> mm"`` for each r of ``radii``: within r of an SCM point;
    - ``"filled holes (k, fill)"``: at least ``fill`` of the point's ``k`` nearest other points are SCM points.

    Scored with :func:`map_headroom`'s break-even precision: a rule helps only where its points are contacts more
    often than that.
    """
    P, s = torch.as_tensor(points), torch.as_tensor(scm_set).bool()
    check_shape("points", P, (None, None, 3))
    check_shape("scm_set", s, tuple(P.shape[:2]))
    if not 1 <= k < P.shape[1]:
        raise InputError(f"k must be in 1..{P.shape[1] - 1} (the points per map minus one), got {k}.")
    to_scm = torch.empty(s.shape, dtype=torch.float32)
    share = torch.empty(s.shape, dtype=torch.float32)
    for i in range(P.shape[0]):  # one map at a time: (n, n) distances, not (R, n, n)
        D = torch.cdist(P[i].float(), P[i].float())                                      # (n, n) metres
        to_scm[i] = D[:, s[i]].amin(-1) if bool(s[i].any()) else float("inf")
        nn = D.topk(k + 1, largest=False).indices[:, 1:]                                 # (n, k) without itself
        share[i] = s[i][nn].float().mean(-1)
    out = {f"dilate {r * 1e3:g} mm": (to_scm < r) & ~s for r in radii}
    out[f"filled holes ({k}, {fill:g})"] = (share >= fill) & ~s
    return out
