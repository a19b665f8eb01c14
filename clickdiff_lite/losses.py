"""The training losses of ClickDiff's two modules (paper Sec. 4.3, Eqs. 5-12).

=========================  =====================================================================================
:func:`reconstruction_loss`  L_R = ||x~ - x||^2 (Eqs. 6, 7): the x0-prediction error of either module
:func:`contact_map_loss`     L_C = sum |(1 - B) ⊙ C~| (Eqs. 8, 9), written for our heatmap convention (below)
:func:`vertex_loss`          L_V = ||V~ - V||^2 (Eq. 10), hand vertices through the differentiable hand layer
:func:`tgc_term`             L_TGC (Eq. 5) of :func:`clickdiff_lite.tgc.tgc_loss`, in the loss length unit
:func:`semantic_loss`        L_semantic = lambda_alpha L_R + lambda_beta L_C (Eq. 11)
:func:`contact_loss`         L_contact = lambda_alpha L_R + lambda_beta L_V + lambda_theta L_TGC (Eq. 12)
=========================  =====================================================================================

Reductions. The paper writes sums; we use means so that a loss does not grow with N or the batch: L_R is the mean
squared error over all elements, L_C the mean over a sample's contact points, L_V the mean over the 778 vertices of
the squared vertex distance, L_TGC the mean over the SCM's touched pairs (as ``tgc.tgc_loss``); each is then
averaged over the batch. A weight of 0 switches a term off (the paper's Table 5 ablations) and it is not computed.

Contact-map convention (L_C). The paper's contact map C is distance-like: small at contact, and its binary map is
``B_o = 0 if C_o < tau else 1``, so ``1 - B`` selects the contact points and ``L_C = sum |(1 - B) ⊙ C~|`` pulls the
predicted *distance* toward 0 there. Our contact map is the heatmap ``C = 1 - clip(d / TAU_HEATMAP, 0, 1)``
(1 at contact; ``data.dataset``), and our binary map ``b = binary_map(d) = 1 - B`` is already 1 at contact. Where
``d < TAU_HEATMAP`` the heatmap inverts to ``d = TAU_HEATMAP (1 - C)``, so the paper's term is, in our convention::

    L_C = sum_o b_o |d~_o| = TAU_HEATMAP * sum_o b_o |1 - C~_o|

We drop the constant ``TAU_HEATMAP`` (it only rescales lambda_beta) and normalise by the number of contact points:
``L_C = sum_o b_o |1 - C~_o| / sum_o b_o`` (``target="one"``). Like the paper's term it is not zero at the ground
truth (a contact point 3 mm from the hand has C = 0.85) and it is zero when the predicted map is 1 on every contact
point; it never sees a non-contact point.

That literal reading biases the map upward: it pulls every contact point to C = 1 (up to 0.25 above the ground
truth, TAU_BINARY / TAU_HEATMAP) with a constant L1 force. Any contact-only form is biased too, even one that
pulls to the ground truth: for a point the model is unsure about, the term acts only when the point is a contact,
so it adds an upward pull weighted by the chance that it is one. In the sampler the bias compounds over the steps
(each x0 estimate a little too high, the next noisy map a little higher). Measured on the GRAB subset (issue 12;
1500 steps, the proximity-field condition, DDIM-40 samples of the test objects, IoU with the ground-truth map at
heat > 0.75): literal L_C 0.22 (it marked 15 % of the points, the ground truth 4 %), "gt" 0.29, "union" 0.38,
no L_C (lambda_beta = 0) 0.60. Forms (``lc_target``): ``"one"`` the literal reading; ``"gt"`` ``sum_o b_o |C~_o -
C_o| / sum_o b_o``; ``"union"`` (the default form) the same over the points that are contact in the ground
truth *or* in the prediction, so a false contact costs as much as a missed one. The bundled checkpoints are
trained with lambda_beta = 0 (``tools/train_bundled.sh``); the paper's 0.5 stays the config default, for the
ablation (paper Table 5) to be run as the paper states it.

Length unit (L_V, L_TGC). Hand vertices are in metres, so ``||V~ - V||^2`` would be ~1e-4 next to an L_R of order 1
on standardised MANO params and the paper's weights would switch it off in effect. Both geometric terms are
therefore measured in ``unit`` metres (default 0.01: centimetres, cm^2 for L_V and cm for L_TGC), which puts the
three terms of Eq. 12 on comparable scales with the paper's weights (2, 0.5, 1).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
from torch import Tensor

from .errors import InputError, check_shape

__all__ = [
    "LossWeights", "reconstruction_loss", "contact_map_loss", "vertex_loss", "tgc_term", "semantic_loss",
    "contact_loss", "DEFAULT_UNIT", "LC_TARGETS",
]

#: L_C's form: "union" |C~ - C| on the ground-truth or predicted contact points (default) | "gt" the same on the
#: ground-truth contact points only | "one" |1 - C~| on the ground-truth contact points (the literal reading).
LC_TARGETS = ("union", "gt", "one")

#: Length unit of L_V and L_TGC in metres (centimetres).
DEFAULT_UNIT = 0.01


@dataclass(frozen=True)
class LossWeights:
    """lambda_alpha (L_R), lambda_beta (L_C in the semantic module, L_V in the contact module), lambda_theta
    (L_TGC). Paper Sec. 5.1: 2, 0.5, 1. A weight of 0 switches its term off."""

    alpha: float = 2.0
    beta: float = 0.5
    theta: float = 1.0

    def __post_init__(self):
        for name in ("alpha", "beta", "theta"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise InputError(f"loss weight lambda_{name} must be a number >= 0 (0 switches the term off), got {v!r}.")


def _batch_mean(per: Tensor, reduction: str) -> Tensor:
    if reduction == "none":
        return per
    if reduction == "mean":
        return per.mean()
    raise InputError(f"reduction must be 'mean' or 'none', got {reduction!r}.")


def reconstruction_loss(pred: Tensor, target: Tensor, *, reduction: str = "mean") -> Tensor:
    """L_R = ||x~ - x||^2 (paper Eqs. 6-7) as the mean squared error over the non-batch dims.

    pred, target (B, ...) in the same space (heatmap values for the semantic module, standardised MANO params for
    the contact module) -> scalar, or (B,) with ``reduction="none"``.
    """
    if pred.shape != target.shape:
        raise InputError(f"pred and target must have the same shape, got {tuple(pred.shape)} and {tuple(target.shape)}.")
    per = ((pred - target.to(pred.dtype)) ** 2).reshape(pred.shape[0], -1).mean(1)
    return _batch_mean(per, reduction)


def contact_map_loss(pred_heatmap: Tensor, binary: Tensor, target: Optional[Tensor] = None, *,
                     reduction: str = "mean", union: bool = False) -> Tensor:
    """L_C (paper Eqs. 8-9) in the heatmap convention, per sample: ``sum_o b_o |C_o - C~_o| / sum_o b_o`` with the
    ground-truth heatmap ``target`` (our unbiased default), or ``sum_o b_o |1 - C~_o| / sum_o b_o`` when ``target``
    is None (the literal reading: every contact point pulled to 1; module docstring).

    pred_heatmap (B, N): the predicted contact heatmap C~ (1 = contact); binary (B, N) in {0, 1}: the ground-truth
    binary map, 1 = contact (``contact.binary_map(d, TAU_BINARY)``, the paper's ``1 - B``); target (B, N) | None:
    the ground-truth heatmap C. Only contact points contribute; a sample without contact points contributes 0
    (with a zero gradient). ``union`` (needs ``target``): the points that are contact in the ground truth *or* in
    the prediction (``C~ > 1 - TAU_BINARY / TAU_HEATMAP``, the binary map's threshold on the heatmap) contribute,
    so a false contact is penalised as much as a missed one. Returns a scalar, or (B,) with ``reduction="none"``.
    """
    check_shape("pred_heatmap", pred_heatmap, (None, None), "Pass the (B, N) predicted contact map.")
    check_shape("binary", binary, tuple(pred_heatmap.shape), "The binary map has the contact map's (B, N) shape.")
    if target is not None:
        check_shape("target", target, tuple(pred_heatmap.shape), "The target heatmap has the (B, N) shape.")
    goal = 1.0 if target is None else target.to(pred_heatmap.dtype)
    b = binary.to(pred_heatmap.dtype)
    if union:
        if target is None:
            raise InputError("contact_map_loss(union=True) needs the ground-truth heatmap target.")
        from .constants import TAU_BINARY, TAU_HEATMAP

        b = torch.maximum(b, (pred_heatmap.detach() > 1.0 - TAU_BINARY / TAU_HEATMAP).to(b.dtype))
    total = (b * (goal - pred_heatmap).abs()).sum(1)
    count = b.sum(1)
    per = torch.where(count > 0, total / count.clamp_min(1.0), total * 0.0)
    return _batch_mean(per, reduction)


def vertex_loss(pred_vertices: Tensor, gt_vertices: Tensor, *, unit: float = DEFAULT_UNIT,
                reduction: str = "mean") -> Tensor:
    """L_V = ||V~ - V||^2 (paper Eq. 10): mean over vertices of the squared distance, in ``unit``^2 (cm^2).

    pred_vertices, gt_vertices (B, V, 3) metres (the predicted ones from the hand layer, so the gradient reaches
    the MANO params). Returns a scalar, or (B,) with ``reduction="none"``.
    """
    check_shape("pred_vertices", pred_vertices, (None, None, 3), "Pass hand vertices (B, 778, 3).")
    check_shape("gt_vertices", gt_vertices, tuple(pred_vertices.shape))
    if not unit > 0:
        raise InputError(f"unit must be a positive length in metres (0.01 = cm), got {unit}.")
    d2 = ((pred_vertices - gt_vertices.to(pred_vertices.dtype)) / unit).pow(2).sum(-1)  # (B, V)
    return _batch_mean(d2.mean(1), reduction)


def tgc_term(pred_vertices: Tensor, obj_points: Tensor, scm: Tensor, pads=None, *, unit: float = DEFAULT_UNIT,
             reduction: str = "mean") -> Tensor:
    """L_TGC (paper Eq. 5) of the predicted hand in ``unit`` (cm): ``tgc.tgc_loss(...) / unit``.

    pred_vertices (B, 778, 3) m; obj_points (B, N, 3) m; scm (B, N, 5), 1 = touched; pads: ``tgc.FingerPads``
    (default: the default hand's). Mean over each sample's touched pairs, then over the batch.
    """
    from .tgc import tgc_loss

    if not unit > 0:
        raise InputError(f"unit must be a positive length in metres (0.01 = cm), got {unit}.")
    per = tgc_loss(pred_vertices, obj_points, scm, pads, reduction="none") / unit
    return _batch_mean(per, reduction)


def _weighted_sum(like: Tensor, terms) -> tuple[Tensor, dict[str, Tensor]]:
    """``sum(weight * term())`` over ``terms = [(name, weight, term), ...]``, evaluating only the terms whose
    weight is > 0 (a weight of 0 turns a term off, as in the paper's ablation, Table 5); logs each evaluated term
    (detached) under its name."""
    total = like.new_zeros(())
    logs: dict[str, Tensor] = {}
    for name, weight, term in terms:
        if weight > 0:
            value = term()
            total = total + weight * value
            logs[name] = value.detach()
    return total, logs


def semantic_loss(pred_heatmap: Tensor, gt_heatmap: Tensor, binary: Tensor,
                  weights: LossWeights = LossWeights(), *, lc_target: str = "union") -> tuple[Tensor, dict[str, Tensor]]:
    """L_semantic = lambda_alpha L_R + lambda_beta L_C (paper Eq. 11).

    pred_heatmap, gt_heatmap, binary (B, N). lc_target: "union" (default: L_C is the L1 error on the points that
    are contact in the ground truth or in the prediction) | "gt" (on the ground-truth contact points) | "one"
    (pulls those to 1, the literal reading); :func:`contact_map_loss`. Returns (loss, logs) with
    logs ``L_R``, ``L_C`` (detached) for the terms that are on.
    """
    check_shape("pred_heatmap", pred_heatmap, (None, None))
    if lc_target not in LC_TARGETS:
        raise InputError(f"lc_target must be one of {LC_TARGETS} ('gt': unbiased, 'one': the literal L_C), got "
                         f"{lc_target!r}.")
    target = None if lc_target == "one" else gt_heatmap
    union = lc_target == "union"
    return _weighted_sum(pred_heatmap, [
        ("L_R", weights.alpha, lambda: reconstruction_loss(pred_heatmap, gt_heatmap)),                # Eq. 6
        ("L_C", weights.beta, lambda: contact_map_loss(pred_heatmap, binary, target, union=union)),  # Eq. 9
    ])


def contact_loss(pred_params_std: Tensor, gt_params_std: Tensor, weights: LossWeights = LossWeights(), *,
                 pred_vertices: Optional[Tensor] = None, gt_vertices: Optional[Tensor] = None,
                 obj_points: Optional[Tensor] = None, scm: Optional[Tensor] = None, pads=None,
                 unit: float = DEFAULT_UNIT) -> tuple[Tensor, dict[str, Tensor]]:
    """L_contact = lambda_alpha L_R + lambda_beta L_V + lambda_theta L_TGC (paper Eq. 12).

    pred_params_std, gt_params_std (B, 61): standardised MANO params (L_R). pred_vertices (B, 778, 3): the hand
    layer's output on the *denormalised* predicted params (needed when lambda_beta or lambda_theta > 0);
    gt_vertices (B, 778, 3) for L_V; obj_points (B, N, 3) and scm (B, N, 5) for L_TGC. Returns (loss, logs).
    """
    if weights.beta > 0 and (pred_vertices is None or gt_vertices is None):
        raise InputError("L_V (lambda_beta > 0) needs pred_vertices and gt_vertices (B, 778, 3).")
    if weights.theta > 0 and (pred_vertices is None or obj_points is None or scm is None):
        raise InputError("L_TGC (lambda_theta > 0) needs pred_vertices, obj_points (B, N, 3) and scm (B, N, 5).")
    return _weighted_sum(pred_params_std, [
        ("L_R", weights.alpha, lambda: reconstruction_loss(pred_params_std, gt_params_std)),    # Eq. 7
        ("L_V", weights.beta, lambda: vertex_loss(pred_vertices, gt_vertices, unit=unit)),      # Eq. 10
        ("L_TGC", weights.theta, lambda: tgc_term(pred_vertices, obj_points, scm, pads, unit=unit)),  # Eq. 5
    ])
