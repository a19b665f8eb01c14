"""The fixed-shape hand layer (clickdiff_lite.hand.fixed_shape) poses the same vertices as the hand layer, with
the same gradients, for both hands: the refinement uses it in place of the full layer."""
from __future__ import annotations

import pytest
import torch

from clickdiff_lite.constants import BETAS, GLOBAL_ORIENT, HAND_POSE, TRANSL
from clickdiff_lite.errors import InputError
from clickdiff_lite.hand import load_hand
from clickdiff_lite.hand.fixed_shape import FixedShapeHand


@pytest.mark.parametrize("side", ["right", "left"])
def test_same_vertices_and_gradients_as_the_hand_layer(side):
    hand = load_hand(side)
    g = torch.Generator().manual_seed(3)
    params = torch.randn(6, 61, generator=g) * 0.5
    params[:, TRANSL] *= 0.1
    params[:, BETAS] *= 2.0
    ref_in = params.clone().requires_grad_(True)
    ref = hand(ref_in).vertices
    parts = [params[:, s].clone().requires_grad_(True) for s in (GLOBAL_ORIENT, HAND_POSE, TRANSL)]
    got = FixedShapeHand(hand, params[:, BETAS])(*parts)
    assert got.shape == (6, 778, 3)
    torch.testing.assert_close(got, ref, atol=1e-6, rtol=0)
    w = torch.randn(ref.shape, generator=g)
    (ref * w).sum().backward()
    (got * w).sum().backward()
    for part, s in zip(parts, (GLOBAL_ORIENT, HAND_POSE, TRANSL)):
        torch.testing.assert_close(part.grad, ref_in.grad[:, s], atol=2e-5, rtol=1e-4)


def test_the_shape_is_fixed_per_hand_and_checked():
    hand = load_hand()
    betas = torch.zeros(2, 10)
    betas[1, 0] = 3.0  # a larger second hand
    zeros = torch.zeros(2, 3)
    v = FixedShapeHand(hand, betas)(zeros, torch.zeros(2, 45), zeros)
    size = (v.amax(1) - v.amin(1)).norm(dim=-1)
    assert not torch.allclose(size[0], size[1])
    with pytest.raises(InputError, match="betas"):
        FixedShapeHand(hand, torch.zeros(2, 7))


def test_rodrigues_and_its_closed_form_gradient_match_autograd_at_all_angles():
    """FixedShapeHand's own Rodrigues' formula and its gradient (through SO(3)'s right Jacobian) against
    rotations.axis_angle_to_matrix and autograd: large angles, angles below the Taylor branch's 1e-2 rad, and 0."""
    from clickdiff_lite.hand.fixed_shape import _rodrigues, _rodrigues_grad
    from clickdiff_lite.hand.rotations import axis_angle_to_matrix

    g = torch.Generator().manual_seed(0)
    axes = torch.nn.functional.normalize(torch.randn(5, 3, generator=g, dtype=torch.float64), dim=-1)
    angles = torch.tensor([3.0, 1.2, 0.3, 5e-3, 1e-5], dtype=torch.float64)[:, None]
    aa = torch.cat([axes * angles, torch.zeros(1, 3, dtype=torch.float64)])
    torch.testing.assert_close(_rodrigues(aa), axis_angle_to_matrix(aa), atol=1e-12, rtol=0)
    G = torch.randn(6, 3, 3, generator=g, dtype=torch.float64)
    x = aa.clone().requires_grad_(True)
    (ref,) = torch.autograd.grad((axis_angle_to_matrix(x) * G).sum(), x)
    torch.testing.assert_close(_rodrigues_grad(aa, _rodrigues(aa), G), ref, atol=1e-9, rtol=1e-7)
