"""Test-time refinement and best-of-K (clickdiff_lite.refine, ClickDiff.generate(refine=..., best_of=...)); issue 12."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.refine import GraspEnergy, PointPlaneSDF, RefineConfig, refine_grasps, select_best_of


def _sphere(n=2000, r=0.04, seed=0):
    g = np.random.default_rng(seed)
    d = g.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return (d * r).astype(np.float32), d.astype(np.float32)


def _sphere_sdf(r=0.04):
    return lambda x: x.norm(dim=-1) - r


# ------------------------------------------------------------------------------------------------ config
@pytest.mark.parametrize("bad", [dict(steps=-1), dict(steps=2.5), dict(steps=True), dict(w_pen=-1.0),
                                 dict(w_touch=float("nan")), dict(steps=10, settle_steps=11)])
def test_config_refuses_bad_values(bad):
    with pytest.raises(InputError):
        RefineConfig(**bad)


def test_config_coerce():
    assert RefineConfig.coerce(False) is None and RefineConfig.coerce(None) is None
    assert RefineConfig.coerce(True) == RefineConfig()
    assert RefineConfig.coerce({"steps": 5}).steps == 5
    assert RefineConfig.coerce(RefineConfig(steps=0)) is None  # 0 steps: no refinement
    with pytest.raises(InputError, match="unknown RefineConfig field"):
        RefineConfig.coerce({"stepz": 5})
    with pytest.raises(InputError, match="refine must be"):
        RefineConfig.coerce("yes")


# ------------------------------------------------------------------------------------------------ the SDF
def test_point_plane_sdf_matches_a_sphere_near_its_surface():
    pts, nrm = _sphere(4000)
    sdf = PointPlaneSDF(pts, nrm)
    g = np.random.default_rng(1)
    d = g.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    depth = g.uniform(-0.004, 0.004, size=(500, 1))
    x = torch.as_tensor(d * (0.04 + depth), dtype=torch.float32)
    err = (sdf(x) - torch.as_tensor(depth[:, 0], dtype=torch.float32)).abs()
    assert float(err.max()) < 0.0015  # within a point spacing (~2.3 mm here) of the true distance, signs right
    assert bool(((sdf(x) < 0) == torch.as_tensor(depth[:, 0] < -0.0015)).numpy()[np.abs(depth[:, 0]) > 0.0015].all())


def test_point_plane_sdf_is_differentiable():
    pts, nrm = _sphere()
    x = torch.tensor([[0.05, 0.0, 0.0]], requires_grad=True)
    PointPlaneSDF(pts, nrm)(x).sum().backward()
    assert x.grad[0, 0] > 0.9  # the outward normal


# ------------------------------------------------------------------------------------------------ refinement
def _targets(hand, fingers=(0, 1)):
    """A reachable SCM: object points = the fingertip regions of the rest hand (posed slightly) + far points."""
    from clickdiff_lite.contact import semantic_contact_map

    p_star = torch.zeros(1, 61)
    p_star[0, 3:48] = 0.15
    v = hand(p_star).vertices[0].detach()
    tips = np.asarray(hand.scm_labels)
    pts = [v[tips == f] for f in fingers]
    far = torch.randn(200, 3, generator=torch.Generator().manual_seed(0)) * 0.02 + torch.tensor([0.0, 0.2, 0.0])
    obj = torch.cat(pts + [far]).float()
    scm = semantic_contact_map(obj[None], v[None], hand.scm_labels)[0]
    scm[:, [f for f in range(5) if f not in fingers]] = 0
    return p_star, obj, scm


def test_refinement_brings_the_fingers_to_their_scm_points(hand):
    from clickdiff_lite import metrics

    p_star, obj, scm = _targets(hand)
    start = p_star.repeat(3, 1)
    start[:, 48:51] += torch.tensor([[0.04, 0.0, 0.0], [0.0, -0.035, 0.02], [0.0, 0.0, 0.04]])
    energy = GraspEnergy(hand, obj, scm, sdf=None, config=RefineConfig(steps=80))
    with torch.enable_grad():
        res = refine_grasps(start, energy)
    clicks = [(obj[scm[:, f] > 0].mean(0).numpy(), f) for f in (0, 1)]
    before = metrics.click_deviation(hand(start).vertices.detach(), clicks, hand.scm_labels).mean()
    after = metrics.click_deviation(hand(res.params).vertices.detach(), clicks, hand.scm_labels).mean()
    assert before > 25.0 and after < 8.0, (before, after)  # 27.7 -> 5.9 mm when written
    assert bool((res.energy_after < res.energy_before).all())
    assert torch.equal(res.params[:, 51:], start[:, 51:])  # betas fixed


def test_penetration_term_pushes_the_hand_out(hand):
    p = torch.zeros(2, 61)
    v0 = hand(p).vertices.detach()
    centre = v0[0].mean(0)
    sdf = lambda x: (x - centre).norm(dim=-1) - 0.03  # noqa: E731 - a 3 cm ball inside the hand's palm region
    cfg = RefineConfig(steps=60, w_tgc=0.0, w_touch=0.0, w_pen=5.0, pen_start=1.0, w_stay=0.0)
    energy = GraspEnergy(hand, torch.zeros(8, 3), torch.zeros(8, 5), sdf=sdf, config=cfg)
    inside0 = int((sdf(v0) < 0).sum())
    with torch.enable_grad():
        res = refine_grasps(p, energy)
    inside1 = int((sdf(hand(res.params).vertices.detach()) < 0).sum())
    assert inside0 > 50 and inside1 < inside0 * 0.1, (inside0, inside1)


def test_zero_steps_returns_the_input(hand):
    p_star, obj, scm = _targets(hand)
    res = refine_grasps(p_star, GraspEnergy(hand, obj, scm, config=RefineConfig(steps=0)))
    assert torch.equal(res.params, p_star)


# ------------------------------------------------------------------------------------------------ best-of-K
def test_select_best_of_prefers_low_energy_and_skips_near_duplicates():
    joints = torch.zeros(5, 21, 3)
    joints[1] += 0.001   # 1 mm from 0: a near-duplicate
    joints[2] += 0.05
    joints[3] += 0.10
    joints[4] += 0.15
    energy = torch.tensor([1.0, 1.1, 3.0, 2.0, 5.0])
    assert select_best_of(energy, joints, 3, 0.01).tolist() == [0, 3, 2]   # 1 skipped (duplicate of 0)
    assert select_best_of(energy, joints, 5, 0.01).tolist() == [0, 1, 3, 2, 4]  # filled when nothing else is left
    with pytest.raises(InputError):
        select_best_of(energy, joints, 6)


# ------------------------------------------------------------------------------------------------ generate
def _case(toy):
    s = toy(4, 64, 3)
    return s.obj_points[0], s.obj_normals[0], s.scm[0]


def test_generate_refined_keeps_the_raw_samples(tiny_clickdiff, toy):
    pts, nrm, scm = _case(toy)
    raw = tiny_clickdiff.generate(pts, scm, 3, seed=2, refine=False, progress=False)
    ref = tiny_clickdiff.generate(pts, scm, 3, seed=2, normals=nrm, refine={"steps": 5}, progress=False)
    assert not raw.refined and raw.raw_vertices is None and raw.unrefined() is raw
    assert ref.refined and ref.info["refined"] and ref.info["refine"]["steps"] == 5
    assert torch.allclose(ref.unrefined().vertices, raw.vertices) and torch.allclose(ref.raw_mano, raw.mano)
    assert not torch.allclose(ref.vertices, raw.vertices)
    assert ref.energy.shape == (3,) and "refine_note" not in ref.info
    sel = ref.select([2, 0])
    assert torch.equal(sel.raw_vertices, ref.raw_vertices[[2, 0]]) and torch.equal(sel.energy, ref.energy[[2, 0]])
    no_surface = tiny_clickdiff.generate(pts, scm, 2, seed=2, refine={"steps": 2}, progress=False)
    assert "penetration term" in no_surface.info["refine_note"]


@pytest.mark.parametrize("rank", ["raw", "refined"])
def test_generate_best_of_k_keeps_the_lowest_energy(tiny_clickdiff, toy, rank):
    pts, nrm, scm = _case(toy)
    g = tiny_clickdiff.generate(pts, scm, 2, seed=1, normals=nrm, best_of=3, rank=rank, refine={"steps": 3},
                                progress=False)
    assert len(g) == 2 and g.info["best_of"] == 3 and len(g.info["best_of_kept"]) == 2
    assert g.info["energy_mean"] <= g.info["energy_candidates_mean"] + 1e-6 or rank == "raw"
    assert g.energy[0] <= g.energy[1] + 1e-6 or rank == "raw"


@pytest.mark.parametrize("bad", [dict(best_of=0), dict(best_of=2.0), dict(best_of=True), dict(rank="best"),
                                 dict(refine="on"), dict(sdf=3.0), dict(normals=np.zeros((5, 3)))])
def test_generate_refuses_bad_refinement_arguments(tiny_clickdiff, toy, bad):
    pts, _, scm = _case(toy)
    with pytest.raises(InputError):
        tiny_clickdiff.generate(pts, scm, 2, progress=False, **bad)


def test_generate_best_of_respects_the_cap(tiny_clickdiff, toy):
    pts, _, scm = _case(toy)
    with pytest.raises(InputError, match="best_of"):
        tiny_clickdiff.generate(pts, scm, 600, best_of=2, progress=False)


class _PlainLayer:
    """A hand layer without MANO's buffers: params -> the wrapped hand's output; its other attributes as the hand's."""

    def __init__(self, hand):
        self._hand = hand

    def __call__(self, params):
        return self._hand(params)

    def __getattr__(self, name):
        if name == "mano":
            raise AttributeError(name)
        return getattr(self._hand, name)


def test_any_hand_layer_refines_like_the_hand_model(hand):
    """The refinement poses a HandModel through the fixed-shape layer (hand.fixed_shape) and any other hand layer
    (params -> .vertices, no MANO buffers) whole: both give the same refined grasps."""
    p_star, obj, scm = _targets(hand)
    start = p_star.repeat(2, 1)
    start[:, 48:51] += torch.tensor([[0.03, 0.0, 0.0], [0.0, 0.0, 0.03]])
    layer = _PlainLayer(hand)
    assert not hasattr(layer, "mano")
    cfg = RefineConfig(steps=30)
    with torch.enable_grad():
        a = refine_grasps(start, GraspEnergy(hand, obj, scm, config=cfg)).params
        b = refine_grasps(start, GraspEnergy(layer, obj, scm, config=cfg)).params
    torch.testing.assert_close(a, b, atol=1e-4, rtol=0)
