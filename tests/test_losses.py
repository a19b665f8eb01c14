"""The training losses (paper Eqs. 5-12): hand-computed values, weights, reductions and gradients through the hand."""
from __future__ import annotations

import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.losses import (DEFAULT_UNIT, LossWeights, contact_loss, contact_map_loss, reconstruction_loss,
                                   semantic_loss, tgc_term, vertex_loss)
from clickdiff_lite.tgc import compute_pads, tgc_loss

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def pads(hand):
    return compute_pads(hand)


def test_reconstruction_loss_is_the_mean_squared_error():
    pred = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    tgt = torch.tensor([[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    per = reconstruction_loss(pred, tgt, reduction="none")
    assert torch.allclose(per, torch.tensor([13.0 / 3, 1.0]))
    assert reconstruction_loss(pred, tgt).item() == pytest.approx((13.0 / 3 + 1.0) / 2)
    assert reconstruction_loss(tgt, tgt).item() == 0.0
    with pytest.raises(InputError, match="same shape"):
        reconstruction_loss(pred, tgt[:, :2])
    with pytest.raises(InputError, match="reduction"):
        reconstruction_loss(pred, tgt, reduction="sum")


def test_contact_map_loss_sees_only_contact_points():
    pred = torch.tensor([[1.0, 0.5, 0.2, 0.9], [0.3, 0.3, 0.3, 0.3]], requires_grad=True)
    binary = torch.tensor([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    per = contact_map_loss(pred, binary, reduction="none")
    assert torch.allclose(per, torch.tensor([0.25, 0.0]))  # (|1-1| + |1-0.5|) / 2; no contact -> 0
    per.sum().backward()
    assert torch.isfinite(pred.grad).all()
    assert pred.grad[0, 2:].abs().sum() == 0 and pred.grad[1].abs().sum() == 0  # non-contact points: no gradient
    assert pred.grad[0, 1] < 0  # raising the predicted map at a contact point lowers the loss
    # 1 at every contact point = 0, whatever the rest of the map says
    assert contact_map_loss(torch.tensor([[1.0, 1.0, 0.0, 0.7]]), binary[:1]).item() == 0.0
    with pytest.raises(InputError):
        contact_map_loss(pred, binary[:, :3])


def test_vertex_loss_in_centimetres(hand):
    out = hand(torch.zeros(2, 61))
    v = out.vertices
    shifted = v + torch.tensor([0.01, 0.0, 0.0])  # 1 cm everywhere
    assert vertex_loss(shifted, v).item() == pytest.approx(1.0, rel=1e-5)            # cm^2
    assert vertex_loss(shifted, v, unit=0.001).item() == pytest.approx(100.0, rel=1e-5)  # mm^2
    assert vertex_loss(v, v).item() == 0.0
    with pytest.raises(InputError, match="unit"):
        vertex_loss(v, v, unit=0.0)
    with pytest.raises(InputError):
        vertex_loss(v[:, :10], v)


def test_tgc_term_is_tgc_loss_in_the_loss_unit(hand, pads):
    g = torch.Generator().manual_seed(0)
    v = hand(0.2 * torch.randn(3, 61, generator=g)).vertices
    pts = 0.05 * torch.randn(3, 50, 3, generator=g)
    scm = (torch.rand(3, 50, 5, generator=g) < 0.1).float()
    scm[2] = 0  # no touched pair: contributes 0
    per = tgc_term(v, pts, scm, pads, reduction="none")
    assert torch.allclose(per, tgc_loss(v, pts, scm, pads, reduction="none") / DEFAULT_UNIT)
    assert per[2] == 0 and per[0] > 0


def test_semantic_loss_weights():
    g = torch.Generator().manual_seed(1)
    pred, gt = torch.rand(4, 30, generator=g), torch.rand(4, 30, generator=g)
    b = (gt > 0.7).float()
    total, logs = semantic_loss(pred, gt, b)
    assert set(logs) == {"L_R", "L_C"}
    assert total.item() == pytest.approx(2.0 * logs["L_R"].item() + 0.5 * logs["L_C"].item(), rel=1e-6)  # paper
    total, logs = semantic_loss(pred, gt, b, LossWeights(alpha=1.0, beta=0.0))
    assert set(logs) == {"L_R"} and total.item() == pytest.approx(reconstruction_loss(pred, gt).item())
    with pytest.raises(InputError, match="lambda_beta"):
        LossWeights(beta=-1.0)


def test_contact_loss_terms_weights_and_gradient_through_the_hand(hand, pads):
    g = torch.Generator().manual_seed(2)
    gt_params = torch.zeros(2, 61)
    gt_params[:, 3:48] = 0.2 * torch.randn(2, 45, generator=g)
    gt = hand(gt_params)
    pts = gt.vertices[:, ::20].detach() + 0.002   # object points near the hand
    scm = torch.zeros(2, pts.shape[1], 5)
    scm[:, :5, 1] = 1.0
    pred_params = (gt_params + 0.05 * torch.randn(2, 61, generator=g)).requires_grad_(True)
    verts = hand(pred_params).vertices
    total, logs = contact_loss(pred_params, gt_params, pred_vertices=verts, gt_vertices=gt.vertices,
                               obj_points=pts, scm=scm, pads=pads)
    assert set(logs) == {"L_R", "L_V", "L_TGC"}
    expect = 2.0 * logs["L_R"] + 0.5 * logs["L_V"] + 1.0 * logs["L_TGC"]
    assert total.item() == pytest.approx(expect.item(), rel=1e-6)
    # L_V and L_TGC reach the params through the hand layer: with L_R off the pose still gets a gradient
    only_geo, _ = contact_loss(pred_params, gt_params, LossWeights(alpha=0.0, beta=0.5, theta=1.0),
                               pred_vertices=verts, gt_vertices=gt.vertices, obj_points=pts, scm=scm, pads=pads)
    only_geo.backward()
    assert pred_params.grad[:, 3:51].abs().sum() > 0
    # at the ground truth L_R and L_V vanish
    _, logs0 = contact_loss(gt_params, gt_params, LossWeights(theta=0.0), pred_vertices=gt.vertices,
                            gt_vertices=gt.vertices)
    assert logs0["L_R"].item() == 0.0 and logs0["L_V"].item() == pytest.approx(0.0, abs=1e-10)
    # a switched-off term is neither needed nor computed
    _, logs_r = contact_loss(pred_params, gt_params, LossWeights(beta=0.0, theta=0.0))
    assert set(logs_r) == {"L_R"}
    with pytest.raises(InputError, match="L_V"):
        contact_loss(pred_params, gt_params, LossWeights(theta=0.0))
    with pytest.raises(InputError, match="L_TGC"):
        contact_loss(pred_params, gt_params, LossWeights(beta=0.0), pred_vertices=verts)


def test_contact_map_loss_forms():
    """L_C (Eq. 9): the literal reading pulls contact points to 1; "gt" is zero at the ground truth; "union" also
    penalises a false contact (issue 12: the contact-only forms biased the semantic module upward)."""
    from clickdiff_lite.losses import contact_map_loss, semantic_loss

    gt = torch.tensor([[0.9, 0.8, 0.2, 0.0]])
    b = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    assert float(contact_map_loss(gt, b)) == pytest.approx((0.1 + 0.2) / 2)          # literal: |1 - C~|
    assert float(contact_map_loss(gt, b, gt)) == pytest.approx(0.0)                   # gt: zero at the truth
    false_contact = torch.tensor([[0.9, 0.8, 0.9, 0.0]])                            # point 2 predicted as contact
    assert float(contact_map_loss(false_contact, b, gt)) == pytest.approx(0.0)        # "gt" never sees it
    assert float(contact_map_loss(false_contact, b, gt, union=True)) == pytest.approx(0.7 / 3)
    with pytest.raises(InputError, match="target"):
        contact_map_loss(gt, b, union=True)
    with pytest.raises(InputError, match="lc_target"):
        semantic_loss(gt, gt, b, lc_target="both")
    _, logs = semantic_loss(false_contact, gt, b, lc_target="union")
    assert float(logs["L_C"]) == pytest.approx(0.7 / 3)
