"""The oracle bounds of clickdiff_lite.headroom against hand-worked examples (expected numbers in the comments)."""
from __future__ import annotations

import math

import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.hand.rotations import axis_angle_to_matrix
from clickdiff_lite.headroom import kabsch_rotation, map_headroom, oracle_best_of, rigid_oracle, rotation_error_deg, scm_rules


def test_oracle_best_of_takes_the_smallest_of_the_first_k_and_skips_nan():
    e = torch.tensor([[30.0, 10.0, 20.0, 5.0],
                      [8.0, 40.0, 2.0, 50.0],
                      [float("nan")] * 4])                 # a condition without ground-truth contact: left out
    got = oracle_best_of(e, (1, 2, 4))
    assert got[1] == pytest.approx((30 + 8) / 2)           # the first sample
    assert got[2] == pytest.approx((10 + 8) / 2)           # min(30, 10), min(8, 40)
    assert got[4] == pytest.approx((5 + 2) / 2)
    with pytest.raises(InputError, match="between 1 and the 4"):
        oracle_best_of(e, (5,))


def _hand_like(B=3, V=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    return 0.05 * torch.randn(B, V, 3, generator=g, dtype=torch.float64)


@pytest.mark.parametrize("deg", [0.0, 30.0, 90.0, 170.0])
def test_rotation_error_is_the_angle_of_a_known_rotation_whatever_the_translation(deg):
    gt = _hand_like()
    axis = torch.nn.functional.normalize(torch.tensor([[1.0, 2.0, -0.5]], dtype=torch.float64), dim=-1)
    R = axis_angle_to_matrix(axis * math.radians(deg))[0]
    pred = gt @ R.T + torch.tensor([0.1, -0.2, 0.03], dtype=torch.float64)
    assert rotation_error_deg(pred, gt) == pytest.approx(torch.full((3,), deg, dtype=torch.float64), abs=1e-6)
    # the rotation found maps pred back onto gt (the inverse of R)
    assert torch.allclose(kabsch_rotation(pred, gt), R.T.expand(3, 3, 3), atol=1e-9)


def test_rigid_oracle_removes_a_rigid_motion_and_keeps_a_finger_bend():
    gt = _hand_like(B=2)
    R = axis_angle_to_matrix(torch.tensor([[0.3, -1.0, 0.7]], dtype=torch.float64))[0]
    moved = gt @ R.T + 0.05
    assert torch.allclose(rigid_oracle(moved, gt), gt, atol=1e-12)
    bent = moved.clone()
    bent[:, :5] += 0.01                                    # a non-rigid change: stays after the oracle
    assert (rigid_oracle(bent, gt) - gt).norm(dim=-1).max() > 1e-3
    with pytest.raises(InputError, match="gt must have shape"):
        rigid_oracle(moved, gt[:, :10])


def test_map_headroom_break_even_precision_and_the_added_points():
    # one map of 10 points: ground truth contacts 0..3 (heat 0.9); the SCM marks 0 and 1 -> IoU 2/4 = 0.5, break-even
    # precision 0.5 / 1.5 = 1/3; the prediction adds points 2 (a contact) and 5, 6 (not): precision 1/3 at 0.7
    gt = torch.zeros(1, 10)
    gt[0, :4] = 0.9
    scm = torch.zeros(1, 10, dtype=torch.bool)
    scm[0, :2] = True
    pred = torch.zeros(1, 10)
    pred[0, :2] = 0.95
    pred[0, [2, 5, 6]] = 0.72
    pred[0, 5] = 0.8
    h = map_headroom(pred, gt, scm, pred_thresholds=(0.7, 0.75))
    assert h["scm_in_gt_pct"] == pytest.approx(100.0)
    assert h["gt_outside_scm_pct"] == pytest.approx(50.0)  # 2 of the 4 contacts
    assert h["break_even_precision"] == pytest.approx(1 / 3)
    assert h["precision_at_0.7"] == pytest.approx(1 / 3) and h["points_at_0.7"] == 3
    assert h["precision_at_0.75"] == pytest.approx(0.0) and h["points_at_0.75"] == 1   # only point 5 is above 0.75
    # at exactly the break-even precision the IoU does not change: (2 + 1) / (4 + 2) = 0.5
    with pytest.raises(InputError, match="scm_set must have shape"):
        map_headroom(pred, gt, scm[:, :5])


def test_scm_rules_dilate_and_fill_holes_outside_the_scm():
    # a row of points 1.5 mm apart on x; the SCM marks 0, 1, 3, 4: point 2 is a hole, 5 is 1.5 mm beyond the end
    pts = torch.zeros(1, 10, 3)
    pts[0, :, 0] = torch.arange(10) * 0.0015
    scm = torch.zeros(1, 10, dtype=torch.bool)
    scm[0, [0, 1, 3, 4]] = True
    r = scm_rules(pts, scm, radii=(0.002, 0.0035), k=2, fill=1.0)
    assert r["dilate 2 mm"][0].nonzero().flatten().tolist() == [2, 5]      # 1.5 mm from an SCM point
    assert r["dilate 3.5 mm"][0].nonzero().flatten().tolist() == [2, 5, 6]  # 6 is 3 mm beyond the end
    assert r["filled holes (2, 1)"][0].nonzero().flatten().tolist() == [2]  # both neighbours touched
    assert not any(bool((m & scm).any()) for m in r.values())
    with pytest.raises(InputError, match="k must be in"):
        scm_rules(pts, scm, k=10)
