"""ClickDiff, the Dual Generation Framework (paper Eq. 4): the interleaved loop, generate / generate_from_clicks,
point subsets, the unconditioned baseline, checkpoints (export_checkpoint, from_pretrained) and input errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from _toy_grasps import toy_samples
from clickdiff_lite.errors import CheckpointError, InputError
from clickdiff_lite.models.contact_module import ContactModule
from clickdiff_lite.models.dual import ClickDiff, interpolate_from_subset, pool_to_subset, subsample_indices
from clickdiff_lite.pipeline import export_checkpoint, train_module, widget_generate_fn
from clickdiff_lite.models.semantic_module import SemanticModule
from clickdiff_lite.train import TrainConfig, load_checkpoint

torch.set_num_threads(1)
N, T = 64, 50


@pytest.fixture(scope="module")
def samples(toy):
    return toy(s=6, n=N, seed=1)


@pytest.fixture(scope="module")
def model(tiny_clickdiff):
    return tiny_clickdiff


def test_generate_shapes_seeds_and_hand_consistency(model, samples, hand):
    pts, scm = samples.obj_points[0], samples.scm[0]
    g = model.generate(pts, scm, n_samples=3, steps=5, seed=7)
    assert len(g) == 3 and g.mano.shape == (3, 61) and g.vertices.shape == (3, 778, 3) and g.joints.shape == (3, 21, 3)
    assert g.contact_maps.shape == (3, N) and 0 <= float(g.contact_maps.min()) <= float(g.contact_maps.max()) <= 1
    assert g.info["sampler"] == "ddim" and g.info["steps"] == 5 and g.info["hand"].startswith("stand-in")
    out = hand(g.mano)
    assert torch.allclose(out.vertices, g.vertices, atol=1e-6) and torch.allclose(out.joints, g.joints, atol=1e-6)
    again = model.generate(pts, scm, n_samples=3, steps=5, seed=7)
    assert torch.equal(again.mano, g.mano) and torch.equal(again.contact_maps, g.contact_maps)
    other = model.generate(pts, scm, n_samples=3, steps=5, seed=8)
    assert not torch.allclose(other.mano, g.mano)
    assert not torch.allclose(g.mano[0], g.mano[1])  # the samples of one call differ
    ddpm = model.generate(pts, scm, n_samples=2, sampler="ddpm", seed=0)
    assert ddpm.info["steps"] == T and torch.isfinite(ddpm.mano).all()


def test_outputs_follow_the_given_frame(model, samples):
    pts, scm = samples.obj_points[0], samples.scm[0]
    shift = torch.tensor([0.3, -0.2, 0.1])
    a = model.generate(pts, scm, n_samples=2, steps=4, seed=0, refine=False)
    b = model.generate(pts + shift, scm, n_samples=2, steps=4, seed=0, refine=False)
    assert torch.allclose(b.vertices, a.vertices + shift, atol=1e-5)
    assert torch.allclose(b.contact_maps, a.contact_maps, atol=1e-5)
    # refined (the default): the optimisation runs in the centred frame; float rounding of the shift (1e-8 m) is
    # all that differs, which 80 Adam steps leave well under a millimetre
    ra = model.generate(pts, scm, n_samples=2, steps=4, seed=0)
    rb = model.generate(pts + shift, scm, n_samples=2, steps=4, seed=0)
    assert float((rb.vertices - (ra.vertices + shift)).norm(dim=-1).max()) < 5e-4


def test_interleaved_loop_feeds_each_steps_contact_estimate(model, samples):
    pts, scm = samples.obj_points[:2], samples.scm[:2]
    trace: list = []
    heat, params = model.sample_batch(pts, scm, steps=4, generator=torch.Generator().manual_seed(0), trace=trace,
                                      mode="interleaved")
    assert [r[0] for r in trace] == ["semantic", "contact"] * 4
    for (_, t_s, c0), (_, t_c, heat0) in zip(trace[0::2], trace[1::2]):
        assert t_s == t_c and torch.allclose(heat0, (c0 + 1) / 2)  # C~0 of this step conditions M~
    assert torch.allclose(heat, trace[-2][2].add(1).div(2).clamp(0, 1))  # the last step returns C~0
    seq: list = []
    heat_s, _ = model.sample_batch(pts, scm, steps=4, generator=torch.Generator().manual_seed(0), mode="sequential",
                                   trace=seq)
    assert [r[0] for r in seq] == ["semantic"] * 4 + ["contact"] * 4
    assert all(torch.equal(r[2], seq[4][2]) for r in seq[4:])  # one final map conditions the whole chain
    assert torch.allclose(heat_s, heat)  # the semantic chain does not depend on the contact chain
    # the default, "mean-map": one semantic step from pure noise (its x0 estimate at t = T-1), then the contact chain
    mean: list = []
    heat_m, _ = model.sample_batch(pts, scm, steps=4, generator=torch.Generator().manual_seed(0), trace=mean)
    assert [r[0] for r in mean] == ["semantic"] + ["contact"] * 4 and mean[0][1] == model.T - 1
    assert torch.allclose(heat_m, mean[1][2]) and all(torch.equal(r[2], mean[1][2]) for r in mean[1:])
    with pytest.raises(InputError, match="mode"):
        model.sample_batch(pts, scm, mode="parallel")
    with pytest.raises(InputError, match="sampler"):
        model.sample_batch(pts, scm, sampler="euler")


def test_point_subsets_pool_and_interpolate():
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(200, 3, generator=g) * 0.05
    sub = subsample_indices(200, 50, seed=3)
    assert sub.shape == (50,) and torch.equal(sub, sub.sort().values) and len(set(sub.tolist())) == 50
    assert torch.equal(subsample_indices(40, 50), torch.arange(40))
    scm = torch.zeros(200, 5)
    outside = [i for i in range(200) if i not in set(sub.tolist())][:3]
    scm[outside, 2] = 1.0  # touched points that are not in the subset
    pooled = pool_to_subset(scm, pts, sub)
    assert pooled.shape == (50, 5) and pooled[:, 2].sum() >= 1 and pooled[:, [0, 1, 3, 4]].sum() == 0
    vals = torch.rand(2, 50, generator=g)
    full = interpolate_from_subset(vals, pts, sub)
    assert full.shape == (2, 200) and torch.allclose(full[:, sub], vals, atol=1e-6)
    assert float(full.min()) >= float(vals.min()) - 1e-6 and float(full.max()) <= float(vals.max()) + 1e-6


def test_generate_on_more_points_than_the_model(model, samples, hand):
    big = toy_samples(hand, s=1, n=3 * N, seed=5)
    g = model.generate(big.obj_points[0], big.scm[0], n_samples=2, steps=3, seed=0)
    assert g.contact_maps.shape == (2, 3 * N) and g.subset.shape == (N,) and g.info["n_points_model"] == N


def test_generate_from_clicks(model, samples):
    import trimesh

    pts = samples.obj_points[0]
    g = model.generate_from_clicks(pts, [(0, "thumb"), (10, 1, 0.015)], n_samples=2, steps=3)
    assert [c["finger"] for c in g.info["clicks"]] == ["thumb", "index"]
    assert g.scm[0, 0] == 1 and g.scm[10, 1] == 1 and g.scm.shape == (N, 5)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    g2 = model.generate_from_clicks(mesh, [((0.0, 0.0, 0.03), "index")], n_samples=2, n_points=4 * N, steps=3)
    assert g2.obj_points.shape == (4 * N, 3) and g2.scm[:, 1].sum() >= 1
    with pytest.raises(InputError, match="empty"):
        model.generate_from_clicks(pts, [])
    with pytest.raises(InputError, match="click 0"):
        model.generate_from_clicks(pts, [5])


def test_generate_from_clicks_takes_click_objects(model, samples):
    """The widget's Click objects (and their JSON form) go to generate_from_clicks as they are; info holds to_dict()."""
    from clickdiff_lite.contact import Click, ClickSCM

    pts = samples.obj_points[0]
    cs = ClickSCM(pts.numpy())
    clicks = [cs.click(0, "thumb"), cs.click(pts[10].numpy(), 1, radius=0.015)]
    g = model.generate_from_clicks(pts, clicks, n_samples=2, steps=3, seed=4)
    ref = model.generate_from_clicks(pts, [(0, "thumb"), (10, 1, 0.015)], n_samples=2, steps=3, seed=4)
    assert [Click.from_dict(d) for d in g.info["clicks"]] == clicks
    assert torch.equal(g.scm, ref.scm) and torch.allclose(g.vertices, ref.vertices)
    g2 = model.generate_from_clicks(pts, [c.to_dict() for c in clicks], n_samples=2, steps=3, seed=4)
    assert torch.allclose(g2.vertices, ref.vertices)
    assert g.faces.shape == (1538, 3) and g.scm_labels.shape == (778,) and len(g) == 2


def test_widget_generate_fn(model, samples, hand):
    fn = widget_generate_fn(model, steps=3)
    out = fn(samples.obj_points[0].numpy(), samples.scm[0].numpy(), 2, 1)
    assert out.vertices.shape == (2, 778, 3) and out.faces.shape == (1538, 3) and "ClickDiff" in out.label
    # the hand of the kept params (posed in a batch of 8 candidates: float32 rounding differs from a batch of 2)
    assert out.contact_maps.shape == (2, N)
    assert np.allclose(out.vertices, hand(torch.as_tensor(out.mano)).vertices, atol=1e-6)


def test_generate_input_errors(model, samples):
    pts, scm = samples.obj_points[0], samples.scm[0]
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        model.generate(pts[:, :2], scm)
    with pytest.raises(InputError, match="scm must have shape"):
        model.generate(pts, scm[:10])
    with pytest.raises(InputError, match="touches no point"):
        model.generate(pts, torch.zeros_like(scm))
    with pytest.raises(InputError, match="pass scm"):
        model.generate(pts)
    with pytest.raises(InputError, match="n_samples"):
        model.generate(pts, scm, n_samples=0)


def test_unconditioned_baseline_runs_without_semantic_module(samples, hand):
    torch.manual_seed(0)
    con = ContactModule(n_points=N, timesteps=T, use_contact=False, hand=hand).fit_normalizer(samples.mano).eval()
    base = ClickDiff(None, con)
    assert base.condition == "none" and base.n_points == N
    g = base.generate(samples.obj_points[0], None, n_samples=2, steps=3)
    assert g.contact_maps is None and g.mano.shape == (2, 61)
    with pytest.raises(InputError, match="semantic module"):
        ClickDiff(None, ContactModule(n_points=N, timesteps=T, hand=hand))
    with pytest.raises(InputError, match="share the number of diffusion steps"):
        ClickDiff(SemanticModule(n_points=N, timesteps=T + 1), con)


def test_export_and_from_pretrained(samples, hand, tmp_path):
    folder = tmp_path / "ckpt"
    runs = {}
    for name, module, cond in (("semantic_scm", "semantic", "scm"), ("contact", "contact", "map"),
                               ("contact_none", "contact", "none")):
        cfg = TrainConfig.preset("quick", module=module, condition=cond, n_points=N, batch_size=4, steps=4,
                                 warmup_steps=1, log_every=2, timesteps=T, out_dir=str(tmp_path / name))
        runs[name] = train_module(cfg, samples, hand=hand, progress=False)
        out = export_checkpoint(runs[name].checkpoint, folder / f"{name}.pt", extra_meta={"command": "test"})
        small, full = load_checkpoint(out), load_checkpoint(runs[name].checkpoint)
        assert small["optimizer"] is None and small["ema"] is None and small["extra"]["meta"]["command"] == "test"
        assert out.stat().st_size < runs[name].checkpoint.stat().st_size
        for k, v in full["ema"].items():  # the EMA weights are the exported ones
            assert torch.equal(small["model"][k], v)
    cd = ClickDiff.from_pretrained(folder, hand=hand)
    assert cd.condition == "scm" and set(cd.sources) == {"semantic", "contact"}
    ref = ClickDiff(runs["semantic_scm"].model, runs["contact"].model)
    pts, scm = samples.obj_points[0], samples.scm[0]
    a, b = cd.generate(pts, scm, n_samples=2, steps=3), ref.generate(pts, scm, n_samples=2, steps=3)
    assert torch.allclose(a.mano, b.mano, atol=1e-5)
    base = ClickDiff.from_pretrained(folder, condition="none", contact="contact_none.pt", hand=hand)
    assert base.semantic is None and not base.contact.use_contact
    with pytest.raises(CheckpointError, match="semantic_gm.pt"):
        ClickDiff.from_pretrained(folder, condition="gm")
    with pytest.raises(CheckpointError, match="does not exist"):
        ClickDiff.from_pretrained(tmp_path / "nowhere")
    with pytest.raises(CheckpointError, match="is a file"):
        ClickDiff.from_pretrained(folder / "contact.pt")
    with pytest.raises(CheckpointError):
        export_checkpoint(tmp_path / "missing.pt", folder / "x.pt")
