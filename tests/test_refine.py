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
                                 dict(w_touch=float("nan")), dict(steps=10, settle_steps=11),
                                 dict(align_iters=-1), dict(align_iters=1.5), dict(pen_margin=-3.0), dict(pen_margin=1.5),
                                 dict(pen_margin=float("inf")), dict(w_cover=True)])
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


def test_point_plane_sdf_bounded_searches_match_full_ones_where_it_matters():
    """Between fresh searches each search looks only within `near` of the queries: along a path of small moves the
    values equal those of a full search every time for every query within `near` of the sphere (exact nearest
    points there); farther ones keep a stale tangent plane, whose sign stays right."""
    pts, nrm = _sphere(4000)
    g = torch.Generator().manual_seed(2)
    d = torch.randn(600, 3, generator=g)
    x = d / d.norm(dim=-1, keepdim=True) * (0.03 + torch.rand(600, 1, generator=g) * 0.07)  # 1 cm in .. 6 cm out
    near, full = PointPlaneSDF(pts, nrm, refresh=1, near=0.015), PointPlaneSDF(pts, nrm, refresh=1, near=0.0)
    step = torch.randn(600, 3, generator=g) * 0.0005  # 0.5 mm a call
    for _ in range(12):
        x = x + step
        a, b = near(x), full(x)
        close = b.abs() < 0.013  # within near, less a point spacing (the nearest sample lies off the plane)
        assert close.sum() > 100 and (~close).sum() > 100
        assert torch.allclose(a[close], b[close], atol=1e-6)
        assert bool(((a > 0) == (b > 0))[~close].all())
    assert near._searches == 11 and full._searches == 11
    with pytest.raises(InputError, match="refresh"):
        PointPlaneSDF(pts, nrm, refresh=0)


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
    # the Adam steps alone (no rigid alignment first): the target pose is far from the grasp prior (its term is
    # 656 at the start), so the alignment's 4.4 mm start is pulled off by the prior term (8.5 mm after 35 steps):
    # a property of this artificial target, not of a grasp (see test_rigid_align_*)
    # a click's distance (a fingertip to its patch's centre) is what the touch term pulls; the cover term (every
    # patch point to its fingertip) spreads the tip over the patch (test_cover_term_*), so it is off here
    energy = GraspEnergy(hand, obj, scm, sdf=None, config=RefineConfig(steps=80, align=False, w_cover=0.0))
    with torch.enable_grad():
        res = refine_grasps(start, energy)
    clicks = [(obj[scm[:, f] > 0].mean(0).numpy(), f) for f in (0, 1)]
    before = metrics.click_deviation(hand(start).vertices.detach(), clicks, hand.scm_labels).mean()
    after = metrics.click_deviation(hand(res.params).vertices.detach(), clicks, hand.scm_labels).mean()
    assert before > 25.0 and after < 8.0, (before, after)  # 27.7 -> 6.3 mm when written
    assert bool((res.energy_after < res.energy_before).all())
    assert torch.equal(res.params[:, 51:], start[:, 51:])  # betas fixed


def test_energy_before_is_the_energy_where_the_adam_steps_start(hand):
    """refine_grasps reads energy_before off its first step (the penetration terms rescaled from their ramped
    weight); it must equal the energy of the aligned start evaluated directly, as it is when the first step is a
    settle step (not reused)."""
    from clickdiff_lite.objects import sdf_grid
    from clickdiff_lite.refine import starting_params

    import trimesh

    p_star, obj, scm = _targets(hand)
    start = p_star.repeat(2, 1)
    start[:, 48:51] += torch.tensor([[0.01, 0.0, -0.005], [0.0, 0.008, 0.004]])
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.012)
    ball.apply_translation(obj[scm[:, 0] > 0].mean(0).numpy())  # around the thumb's patch: the thumb is inside
    grid = sdf_grid(ball, resolution=48)
    for cfg in (RefineConfig(steps=4), RefineConfig(steps=4, settle_steps=4)):
        energy = GraspEnergy(hand, obj, scm, sdf=grid, config=cfg)
        with torch.enable_grad():
            res = refine_grasps(start, energy)
        with torch.no_grad():
            direct = energy.total(starting_params(start, energy))
        assert float(energy.terms(starting_params(start, energy), start[:, 3:48])[0]["pen"].min()) > 0  # inside
        torch.testing.assert_close(res.energy_before, direct, rtol=1e-5, atol=1e-5)


def _rotate_hands(hand, params, axis_angle, shift):
    """params (S, 61) with the whole hand turned by axis_angle (3,) about the origin and moved by shift (3,)."""
    from clickdiff_lite.hand.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    R = axis_angle_to_matrix(torch.as_tensor(axis_angle, dtype=torch.float32))
    root = hand(params).joints[:, 0].detach()
    out = params.clone()
    out[:, :3] = matrix_to_axis_angle(R @ axis_angle_to_matrix(params[:, :3]))
    out[:, 48:51] = root @ R.T + torch.as_tensor(shift, dtype=torch.float32) - (root - params[:, 48:51])
    return out


def test_rigid_align_moves_the_hand_rigidly_onto_the_scm(hand):
    from clickdiff_lite.refine import rigid_align

    p_star, obj, scm = _targets(hand, fingers=(0, 1, 2))
    start = _rotate_hands(hand, p_star.repeat(2, 1), [0.0, 0.5, 0.3], [0.03, -0.02, 0.01])
    start[1] = _rotate_hands(hand, p_star, [-0.6, 0.0, 0.2], [0.0, 0.04, 0.0])[0]
    energy = GraspEnergy(hand, obj, scm, sdf=None, config=RefineConfig())
    aligned = rigid_align(start, energy)
    assert torch.equal(aligned[:, 3:48], start[:, 3:48]) and torch.equal(aligned[:, 51:], start[:, 51:])
    v0, v1, v_star = (hand(p).vertices.detach() for p in (start, aligned, p_star.repeat(2, 1)))
    # a rigid motion of each hand: its vertices are R v + s to a micrometre (orient and transl about the root joint)
    for a, b in zip(v0, v1):
        ca, cb = a.mean(0), b.mean(0)
        U, _, Vh = torch.linalg.svd((a - ca).T.double() @ (b - cb).double())
        R = (Vh.T @ U.T).float()
        assert float(((a - ca) @ R.T + cb - b).norm(dim=-1).max()) < 1e-5
    # the hand the SCM was made from is a fixed point (its fingertips already cover their SCM points: the SCM's
    # own definition); hands turned by 34 degrees and moved by 4 cm come back towards it, onto it given rounds
    v_fixed = hand(rigid_align(p_star, energy)).vertices.detach()[0]
    assert float((v_fixed - v_star[0]).norm(dim=-1).max()) < 1e-5
    before = (v0 - v_star).norm(dim=-1).mean(1)
    after = (v1 - v_star).norm(dim=-1).mean(1)
    assert bool((before > 0.04).all()) and bool((after < 0.25 * before).all()), (before, after)  # 3 rounds
    many = GraspEnergy(hand, obj, scm, sdf=None, config=RefineConfig(align_iters=10))
    v10 = hand(rigid_align(start, many)).vertices.detach()
    assert float((v10 - v_star).norm(dim=-1).mean()) < 1e-4
    off = GraspEnergy(hand, obj, scm, sdf=None, config=RefineConfig(align_iters=0))
    assert torch.equal(rigid_align(start, off), start)


def test_rigid_align_with_fewer_than_three_fingers_only_translates(hand):
    from clickdiff_lite.refine import rigid_align

    p_star, obj, scm = _targets(hand, fingers=(0, 1))
    start = p_star.clone()
    start[:, 48:51] += torch.tensor([0.02, 0.0, -0.03])
    energy = GraspEnergy(hand, obj, scm, config=RefineConfig(align_iters=10))
    aligned = rigid_align(start, energy)
    assert torch.allclose(aligned[:, :3], start[:, :3], atol=1e-6)
    # moved back by the 3.6 cm it was shifted, onto p_star (a fixed point), which stays where it is
    assert torch.allclose(aligned[:, 48:51], p_star[:, 48:51], atol=1e-5)
    assert torch.allclose(rigid_align(p_star, energy), p_star, atol=1e-7)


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


def test_cover_term_reads_every_scm_point_against_its_fingers_tip(hand):
    """The cover term: each SCM point of a touching finger to the nearest fingertip vertex of that finger, less
    cover_tol, mean over the SCM's points (cm). SCM points on the fingertips' skin cost nothing; one of them moved
    3 mm off the skin, along the skin's outward side, costs (3 mm - tol) / n_points."""
    p_star, obj, scm = _targets(hand, fingers=(0, 1))
    cfg = RefineConfig(w_tgc=0.0, w_touch=0.0, w_cover=1.0, cover_tol=0.001, w_limit=0.0, w_prior=0.0, w_stay=0.0)
    on = GraspEnergy(hand, obj, scm, config=cfg)
    assert float(on.total(p_star)) < 1e-6
    touched = torch.nonzero(scm[:, 0] > 0.5)[:, 0]
    n = int((scm[:, :2] > 0.5).sum())  # the SCM points of the two touching fingers
    tips = np.asarray(hand.scm_labels)
    v = hand(p_star).vertices[0].detach()
    thumb = v[torch.as_tensor(tips == 0)]
    i = int(touched[0])
    # move the point away from every thumb-tip vertex: along the direction from the thumb tip's centre out
    out = (obj[i] - thumb.mean(0)) / (obj[i] - thumb.mean(0)).norm()
    moved = obj.clone()
    moved[i] = obj[i] + 0.003 * out
    far = (thumb - moved[i]).norm(dim=-1).min()
    e = GraspEnergy(hand, moved, scm, config=cfg).total(p_star)
    assert float(e) == pytest.approx(float(far - 0.001) / 0.01 / n, rel=1e-4)


def test_depth_term_reads_the_deepest_vertex(hand):
    """The depth term: w_depth times the deepest hand vertex's depth inside the object (cm)."""
    p = torch.zeros(1, 61)
    v = hand(p).vertices.detach()[0]
    top = v[:, 1].max()
    sdf = lambda x: top - 0.004 - x[..., 1]  # noqa: E731 - a half-space: the hand's top 4 mm inside it
    cfg = RefineConfig(w_tgc=0.0, w_touch=0.0, w_pen=0.0, w_depth=2.0, w_limit=0.0, w_prior=0.0, w_stay=0.0,
                       pen_margin=0.0)
    energy = GraspEnergy(hand, torch.zeros(8, 3), torch.zeros(8, 5), sdf=sdf, config=cfg)
    assert float(energy.total(p)) == pytest.approx(2.0 * 0.4, rel=1e-4)


def test_negative_pen_margin_lets_the_skin_press_in_that_far(hand):
    """pen_margin < 0: a vertex counts as inside only deeper than |pen_margin|. The hand's top 4 mm inside a
    half-space: the depth term reads 4 - 3 = 1 mm with a -3 mm margin, nothing with -5 mm, 4 mm with 0."""
    p = torch.zeros(1, 61)
    v = hand(p).vertices.detach()[0]
    top = v[:, 1].max()
    sdf = lambda x: top - 0.004 - x[..., 1]  # noqa: E731
    for margin, depth_cm in ((0.0, 0.4), (-0.003, 0.1), (-0.005, 0.0)):
        cfg = RefineConfig(w_tgc=0.0, w_touch=0.0, w_pen=0.0, w_depth=1.0, w_limit=0.0, w_prior=0.0, w_stay=0.0,
                           pen_margin=margin)
        energy = GraspEnergy(hand, torch.zeros(8, 3), torch.zeros(8, 5), sdf=sdf, config=cfg)
        assert float(energy.total(p)) == pytest.approx(depth_cm, abs=1e-5), margin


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


def test_starting_params_align_only_when_configured_and_forget_the_sdf_cache(hand):
    """What refine_grasps starts from, and best-of-K ranks by: aligned (a rigid fit) when config.align, the
    point-plane SDF's cached nearest points forgotten (the hands moved); as given otherwise."""
    from clickdiff_lite.refine import rigid_align, starting_params

    p_star, obj, scm = _targets(hand, fingers=(0, 1, 2))
    start = _rotate_hands(hand, p_star, [0.0, 0.4, 0.0], [0.02, 0.0, 0.0])
    pts, nrm = _sphere()
    sdf = PointPlaneSDF(pts, nrm)
    on = GraspEnergy(hand, obj, scm, sdf=sdf, config=RefineConfig())
    sdf(hand(start).vertices)  # a search: nearest points cached
    assert sdf._idx is not None
    assert torch.equal(starting_params(start, on), rigid_align(start, on)) and sdf._idx is None
    off = GraspEnergy(hand, obj, scm, sdf=sdf, config=RefineConfig(align=False))
    assert starting_params(start, off) is start


def test_generate_from_clicks_on_a_mesh_refines_against_its_sdf_grid(tiny_clickdiff, monkeypatch):
    """Given a mesh, the penetration term reads the mesh's SDF grid (not the point-plane SDF of its samples); given
    points and normals, the point-plane SDF; the raw samples build no grid."""
    import trimesh

    import clickdiff_lite.objects as objects

    built = []
    real = objects.sdf_grid
    monkeypatch.setattr(objects, "sdf_grid", lambda mesh, *a, **k: built.append(mesh) or real(mesh, *a, **k))
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    clicks = [(mesh.vertices[0], 1), (-mesh.vertices[0], 0)]
    g = tiny_clickdiff.generate_from_clicks(mesh, clicks, 2, n_points=256, refine={"steps": 2}, progress=False)
    assert g.info["refine_sdf"] == "given sdf" and built == [mesh]
    raw = tiny_clickdiff.generate_from_clicks(mesh, clicks, 2, n_points=256, refine=False, progress=False)
    assert raw.info["refine_sdf"] is None and len(built) == 1
    pts, nrm = objects.sample_points(mesh, 256, seed=0)
    pp = tiny_clickdiff.generate_from_clicks(pts, clicks, 2, normals=nrm, refine={"steps": 2}, progress=False)
    assert pp.info["refine_sdf"] == "point-plane (normals)" and len(built) == 1


def test_object_sdfs_for_row_is_the_posed_grid_and_differentiable():
    """ObjectSDFs.for_row(r): the row's posed object (p @ R + t), the same values as for_rows' query, with
    gradients; a point at the posed centre of a 4 cm sphere is 4 cm deep."""
    import trimesh

    from clickdiff_lite.evaluate import ObjectSDFs
    from clickdiff_lite.hand.rotations import axis_angle_to_matrix

    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    R = axis_angle_to_matrix(torch.tensor([[0.3, -0.5, 0.8], [0.0, 0.0, 0.0]])).numpy()
    t = np.array([[0.1, -0.2, 0.05], [0.0, 0.0, 0.0]])
    sdfs = ObjectSDFs.from_meshes(["ball", "ball"], lambda n: mesh, R, t)
    f = sdfs.for_row(0)
    x = (torch.randn(3, 50, 3) * 0.015 + torch.as_tensor(t[0], dtype=torch.float32)).requires_grad_(True)
    d = f(x)
    assert d.shape == (3, 50)
    ref = sdfs.for_rows(torch.tensor([0, 0, 0])).query(x.detach())
    assert torch.allclose(d.detach(), ref, atol=1e-6)
    assert torch.allclose(d.detach(), x.detach().sub(torch.as_tensor(t[0]).float()).norm(dim=-1) - 0.04, atol=1.5e-3)
    d.sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert float(f(torch.as_tensor(t[0], dtype=torch.float32))) == pytest.approx(-0.04, abs=1.5e-3)


def test_refine_frontier_variants_parse_and_refuse_bad_pairs():
    """tools/refine_frontier.py's --variant: RefineConfig overrides, ints for the int fields, clear refusals; its
    default frontier rows are valid configs (docs/headroom.md part 3)."""
    import importlib.util
    from dataclasses import replace
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "refine_frontier.py"
    spec = importlib.util.spec_from_file_location("refine_frontier", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    v = tool.parse_variant("pen_margin=-0.002, steps=20,align=false")
    assert v == {"pen_margin": -0.002, "steps": 20, "align": False} and isinstance(v["steps"], int)
    for text in tool.DEFAULT_VARIANTS:
        replace(RefineConfig(), **tool.parse_variant(text))
    for bad, says in (("stepz=3", "RefineConfig field"), ("steps=2.5", "an integer"), ("w_pen", "name=value")):
        with pytest.raises(InputError, match=says):
            tool.parse_variant(bad)
    assert tool.main(["--variant", "pen_margin=-3"]) == 2  # refused (mm given for metres) before any work
