"""The Semantic and Contact Conditional Modules: training losses, overfitting a small batch, conditions,
sampling and checkpoints (through the training loop and back)."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from _toy_grasps import toy_samples
from clickdiff_lite.errors import CheckpointError, InputError
from clickdiff_lite.models.contact_module import ContactModule, ContactModuleConfig
from clickdiff_lite.pipeline import KnnBatchSource, build_module, train_module
from clickdiff_lite.models.semantic_module import SemanticModule, SemanticModuleConfig, condition_channels
from clickdiff_lite.train import TensorBatchSource, TrainConfig

torch.set_num_threads(1)
N = 96


@pytest.fixture(scope="module")
def samples(hand):
    return toy_samples(hand, s=8, n=N, seed=0)


def fixed_loss(module, batch, seeds=range(6)):
    """The module's loss averaged over fixed draws of (t, noise): a deterministic measure of fit."""
    with torch.no_grad():
        return sum(float(module.training_loss(batch, torch.Generator().manual_seed(s))[0]) for s in seeds) / len(seeds)


def overfit(module, batch, steps, lr=3e-3):
    opt = torch.optim.Adam(module.parameters(), lr=lr)
    for k in range(steps):
        loss, _ = module.training_loss(batch, torch.Generator().manual_seed(100 + k % 8))
        opt.zero_grad()
        loss.backward()
        opt.step()
    return module


def test_semantic_module_overfits_a_small_batch(samples):
    torch.manual_seed(0)
    sem = SemanticModule(n_points=N)
    batch = samples.tensors()
    loss, logs = sem.training_loss(batch, torch.Generator().manual_seed(0))
    assert set(logs) == {"L_R", "L_C"} and loss.requires_grad
    before = fixed_loss(sem, batch)
    after = fixed_loss(overfit(sem, batch, 120), batch)
    assert after < 0.5 * before, (before, after)


def test_contact_module_overfits_a_small_batch(samples, hand):
    torch.manual_seed(0)
    con = ContactModule(n_points=N, hand=hand).fit_normalizer(samples.mano)
    batch = samples.tensors()
    loss, logs = con.training_loss(batch, torch.Generator().manual_seed(0))
    assert set(logs) == {"L_R", "L_V", "L_TGC"}
    before = fixed_loss(con, batch)
    after = fixed_loss(overfit(con, batch, 120), batch)
    assert after < 0.5 * before, (before, after)


def test_contact_module_needs_a_fitted_normaliser(samples, hand):
    con = ContactModule(n_points=N, hand=hand)
    with pytest.raises(InputError, match="fit_normalizer"):
        con.training_loss(samples.tensors(), torch.Generator().manual_seed(0))


def test_loss_weights_switch_terms_off(samples, hand):
    con = ContactModule(n_points=N, hand=hand, lambda_beta=0.0, lambda_theta=0.0).fit_normalizer(samples.mano)
    _, logs = con.training_loss(samples.tensors(), torch.Generator().manual_seed(0))
    assert set(logs) == {"L_R"}
    sem = SemanticModule(n_points=N, lambda_beta=0.0)
    _, logs = sem.training_loss(samples.tensors(), torch.Generator().manual_seed(0))
    assert set(logs) == {"L_R"}


@pytest.mark.parametrize("kind", ["scm", "bm", "gm", "none"])
def test_semantic_conditions(samples, kind):
    torch.manual_seed(0)
    sem = SemanticModule(n_points=N, condition=kind)
    batch = samples.tensors()
    cond = sem.condition_from_batch(batch)
    assert (cond is None) == (kind == "none")
    if cond is not None:
        assert cond.shape == (len(samples), N, condition_channels(kind))
    from_scm = sem.condition_from_scm(samples.scm, samples.obj_points)
    if kind == "bm":
        assert torch.equal(from_scm[..., 0], samples.scm.amax(-1))
    heat = sem.sample(samples.obj_points[:2], None if cond is None else cond[:2], steps=4, seed=0)
    assert heat.shape == (2, N) and float(heat.min()) >= 0 and float(heat.max()) <= 1
    assert torch.equal(heat, sem.sample(samples.obj_points[:2], None if cond is None else cond[:2], steps=4, seed=0))
    if kind != "none":
        with pytest.raises(InputError):
            sem.condition_from_batch({"obj_points": samples.obj_points})
    with pytest.raises(InputError, match="condition"):
        SemanticModuleConfig(condition="clicks")


def test_the_condition_changes_the_prediction(samples):
    torch.manual_seed(0)
    sem = SemanticModule(n_points=N)
    batch = samples.tensors()
    overfit(sem, batch, 30)
    fn = sem.model_fn(samples.obj_points[:2], samples.scm[:2])
    fn0 = sem.model_fn(samples.obj_points[:2], torch.zeros_like(samples.scm[:2]))
    y, t = torch.zeros(2, N), torch.full((2,), 500)
    assert (fn(y, t) - fn0(y, t)).abs().max() > 1e-3
    con = ContactModule(n_points=N, use_contact=False).fit_normalizer(samples.mano)
    f = con.model_fn(samples.obj_points[:2])
    m = torch.zeros(2, 61)
    assert torch.equal(f(m, t, samples.contact_heatmap[:2]), f(m, t, torch.zeros(2, N)))  # baseline ignores it


def test_knn_batch_source_matches_on_the_fly_neighbours(samples):
    torch.manual_seed(0)
    sem = SemanticModule(n_points=N)
    base = TensorBatchSource(samples.tensors())
    src = KnnBatchSource(base, samples.obj_points, sem.net_config.local_k, chunk=3)
    idx = torch.tensor([5, 1, 2])
    b = src.batch(idx, torch.Generator().manual_seed(0), "cpu")
    assert b["knn"].shape == (3, N, sem.net_config.local_k) and b["knn"].dtype == torch.long
    with_knn = sem.training_loss(b, torch.Generator().manual_seed(3))[0]
    b.pop("knn")
    assert torch.allclose(with_knn, sem.training_loss(b, torch.Generator().manual_seed(3))[0], atol=1e-6)


def test_train_module_and_checkpoint_round_trip(samples, hand, tmp_path):
    for module, cond in (("semantic", "scm"), ("contact", "map"), ("contact", "none")):
        cfg = TrainConfig.preset("quick", module=module, condition=cond, n_points=N, batch_size=4, steps=6,
                                 warmup_steps=2, log_every=2, ckpt_every=3, out_dir=str(tmp_path / f"{module}_{cond}"))
        res = train_module(cfg, samples, hand=hand, progress=False)
        assert len(res.history) == 3 and all(torch.isfinite(torch.tensor(r["loss"])) for r in res.history)
        cls = SemanticModule if module == "semantic" else ContactModule
        back = cls.from_checkpoint(res.checkpoint)
        for k, v in res.model.state_dict().items():
            assert torch.equal(v, back.state_dict()[k]), k
        if module == "contact":
            assert back.use_contact == (cond != "none") and bool(back.normalizer.fitted)
            assert torch.allclose(back.normalizer.mean, samples.mano.mean(0))
        other = ContactModule if module == "semantic" else SemanticModule
        with pytest.raises(CheckpointError, match="not a"):
            other.from_checkpoint(res.checkpoint)
    with pytest.raises(InputError, match="contact module's condition"):
        build_module(dataclasses.replace(cfg, condition="bm"))
    with pytest.raises(InputError, match="N="):
        train_module(dataclasses.replace(cfg, n_points=64), samples, hand=hand, progress=False)


def test_training_is_a_function_of_the_config(samples, hand, tmp_path):
    torch.manual_seed(123)
    before = torch.rand(1)
    runs = []
    for name in ("a", "b"):
        cfg = TrainConfig.preset("quick", module="contact", n_points=N, batch_size=4, steps=3, warmup_steps=1,
                                 log_every=1, out_dir=str(tmp_path / name))
        runs.append(train_module(cfg, samples, hand=hand, progress=False).model.state_dict())
    assert all(torch.equal(runs[0][k], runs[1][k]) for k in runs[0])
    torch.manual_seed(123)
    assert torch.equal(torch.rand(1), before)  # the global RNG was not consumed by the seeded initialisation


def test_module_configs_round_trip():
    c = ContactModuleConfig(lambda_theta=0.0, net={"hidden": 32})
    assert ContactModuleConfig.from_dict(c.to_dict()) == c
    s = SemanticModuleConfig(condition="gm", denoiser="flat", n_points=64)
    assert SemanticModuleConfig.from_dict(s.to_dict()) == s
    with pytest.raises(InputError, match="unknown"):
        SemanticModuleConfig.from_dict({"conditon": "scm"})
    flat = SemanticModule(s)
    assert flat.model_fn(torch.zeros(1, 64, 3), torch.zeros(1, 64, 1))(torch.zeros(1, 64), torch.tensor([3])).shape == (1, 64)


def test_semantic_condition_features_and_old_configs(toy):
    """cond_features="proximity" (default) feeds the SCM plus its proximity field (2K channels); a config stored
    before the option loads as "raw" with the literal L_C, the way it was trained (issue 12)."""
    from clickdiff_lite.contact import proximity_field
    from clickdiff_lite.train import TrainConfig, upgrade_config_dict

    s = toy(2, 64, 0)
    new = SemanticModule(n_points=64, timesteps=10)
    assert new.config.cond_features == "proximity" and new.net_config.cond_channels == 10
    feats = new.condition_features(s.obj_points, s.scm)
    assert feats.shape == (2, 64, 10) and torch.equal(feats[..., :5], s.scm)
    assert torch.allclose(feats[..., 5:], proximity_field(s.obj_points, s.scm))
    old = SemanticModuleConfig.from_dict({k: v for k, v in new.config.to_dict().items()
                                          if k not in ("cond_features", "lc_target")})
    assert old.cond_features == "raw" and old.lc_target == "one"
    raw = SemanticModule(old)
    assert raw.net_config.cond_channels == 5 and raw.condition_features(s.obj_points, s.scm) is s.scm
    assert SemanticModule(n_points=64, timesteps=10, condition="gm").net_config.cond_channels == 1  # smooth already
    d = upgrade_config_dict({"module": "semantic", "condition": "scm"})
    assert d["cond_features"] == "raw" and d["lc_target"] == "one"
    assert TrainConfig.preset("quick", module="semantic").cond_features == "proximity"
    with pytest.raises(InputError, match="cond_features"):
        SemanticModule(n_points=64, cond_features="dist")


def test_semantic_prior_map_starts_at_the_scm_derived_map(toy):
    """prior_map="scm": the network predicts a correction to the SCM-derived map (contact.scm_heatmap); its output
    layer starts at zero, so an untrained module's x0 estimate is exactly that map, at any t and any noisy input;
    the prior read off the proximity channels equals scm_heatmap; stored configs without the field are "none"."""
    from clickdiff_lite.contact import scm_heatmap

    s = toy(2, 64, 0)
    m = SemanticModule(n_points=64, timesteps=10, prior_map="scm")
    want = scm_heatmap(s.obj_points, s.scm)
    feats = m.condition_features(s.obj_points, s.scm)
    assert torch.allclose(m.prior_from_features(feats), want, atol=1e-5)
    fn = m.model_fn(s.obj_points, s.scm)
    y = torch.randn(2, 64, generator=torch.Generator().manual_seed(0))
    for t in (0, 9):
        x0 = fn(y, torch.full((2,), t))
        assert torch.allclose(m.to_heatmap(x0), want, atol=1e-5)
    # a training step moves it off the prior (the correction is learned, not frozen)
    batch = {"obj_points": s.obj_points, "contact_heatmap": s.contact_heatmap, "scm": s.scm, "binary": s.binary}
    loss, _ = m.training_loss(batch, torch.Generator().manual_seed(0))
    loss.backward()
    assert float(m.net.out.weight.grad.abs().sum()) > 0
    assert SemanticModule(n_points=64).config.prior_map == "none"  # the paper's by default
    assert SemanticModuleConfig.from_dict({k: v for k, v in m.config.to_dict().items()
                                           if k != "prior_map"}).prior_map == "none"
    with pytest.raises(InputError, match="prior_map"):
        SemanticModule(n_points=64, condition="gm", prior_map="scm")
    with pytest.raises(InputError, match="prior_map"):
        SemanticModule(n_points=64, prior_map="heat")


def test_contact_module_with_the_scm_condition(samples, hand, tmp_path):
    """scm_condition (beyond the paper): the SCM is read beside the map, changes the prediction, is required, and
    the option survives training, a checkpoint and the dual loop."""
    torch.manual_seed(0)
    con = ContactModule(n_points=N, hand=hand, scm_condition=True, net={"contact_pool": "moments"})
    con.fit_normalizer(samples.mano)
    assert con.net_config.contact_channels == 6 and "scm" in con.batch_fields
    batch = samples.tensors()
    pts, m, t = batch["obj_points"][:2], torch.randn(2, 61), torch.tensor([10, 500])
    heat = batch["contact_heatmap"][:2]
    a = con.model_fn(pts, batch["scm"][:2])(m, t, heat)
    b = con.model_fn(pts, batch["scm"][:2].flip(-1))(m, t, heat)            # the same touches, other fingers
    assert (a - b).abs().max() > 1e-4
    with pytest.raises(InputError, match="scm_condition=True"):
        con.model_fn(pts)
    with pytest.raises(InputError, match="one hand"):
        ContactModuleConfig(scm_condition=True, use_contact_map=False)
    before = fixed_loss(con, batch)
    assert fixed_loss(overfit(con, batch, 60), batch) < 0.7 * before
    # TrainConfig -> module -> checkpoint -> back, and the dual loop hands the SCM to it
    cfg = TrainConfig.preset("quick", module="contact", n_points=N, batch_size=4, steps=2, warmup_steps=1, log_every=1,
                             scm_condition=True, out_dir=str(tmp_path / "scm"))
    res = train_module(cfg, samples, hand=hand, progress=False)
    back = ContactModule.from_checkpoint(res.checkpoint)
    assert back.scm_condition and back.net_config.contact_channels == 6
    from clickdiff_lite.models.dual import ClickDiff

    model = ClickDiff(SemanticModule(n_points=N), back)
    heats, params = model.sample_batch(pts, batch["scm"][:2], steps=2)
    assert params.shape == (2, 61) and torch.isfinite(params).all()
    _, given = model.sample_batch(pts, batch["scm"][:2], steps=2, contact_map=heat)
    assert torch.isfinite(given).all()
    with pytest.raises(InputError, match="semantic module conditioned on the SCM"):
        model.sample_batch(pts, None, steps=2, contact_map=heat)
    with pytest.raises(InputError, match="contact_map_only.pt"):
        ClickDiff(SemanticModule(n_points=N, condition="bm"), back)


def test_model_fn_encodes_a_fixed_contact_map_once_when_sampling(samples, hand):
    """The encoder sees neither m_t nor t: while sampling with one map tensor it runs once, and the predictions are
    those of the uncached network exactly; another tensor (or training, with gradients) encodes again."""
    torch.manual_seed(0)
    con = ContactModule(n_points=N, hand=hand, scm_condition=True).fit_normalizer(samples.mano)
    batch = samples.tensors()
    pts, scm, heat = batch["obj_points"][:2], batch["scm"][:2], batch["contact_heatmap"][:2]
    calls = []
    encode = con.net.encode
    con.net.encode = lambda *a, **k: calls.append(1) or encode(*a, **k)
    m1, m2, t = torch.randn(2, 61), torch.randn(2, 61), torch.tensor([10, 500])
    fn = con.model_fn(pts, scm)
    with torch.no_grad():
        a, b = fn(m1, t, heat), fn(m2, t, heat)
        assert len(calls) == 1
        full = torch.cat([heat[..., None], scm], -1)
        assert torch.equal(a, con.net(m1, t, pts, full)) and torch.equal(b, con.net(m2, t, pts, full))
        assert len(calls) == 3          # the two uncached net calls encode each time
        fn(m1, t, heat.clone())
        assert len(calls) == 4          # another map tensor: encoded again
    fn(m1, t, heat).sum().backward()    # with gradients: no cache, the encoder is part of the graph
    assert len(calls) == 5 and con.net.encoder.layers[0].parameters().__next__().grad is not None
