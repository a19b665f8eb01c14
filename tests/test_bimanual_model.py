"""The bimanual ClickDiff (clickdiff_lite.models.bimanual, paper Sec. 5 / Table 2): the same two modules with
``hands=2`` generate both hands jointly: SCM (N, 10) -> right | left maps (2, N) -> MANO params (2, 61); the left hand
goes through the left hand model, the SCM's columns 5-9 steer the left hand, a tiny model overfits one batch, and
the one-hand modules and their checkpoints are unchanged."""
from __future__ import annotations

import pytest
import torch

from clickdiff_lite.errors import CheckpointError, InputError
from clickdiff_lite.models.bimanual import (BimanualClickDiff, BimanualContactModule, BimanualGrasps,
                                            BimanualSemanticModule)
from clickdiff_lite.models.checkpoint import bundled_checkpoint_dir
from clickdiff_lite.models.contact_module import ContactModule
from clickdiff_lite.models.semantic_module import SemanticModule

N, T = 64, 50


@pytest.fixture(scope="module")
def hands():
    from clickdiff_lite.hand import load_hand

    return load_hand("right"), load_hand("left")


@pytest.fixture(scope="module")
def samples():
    from clickdiff_lite.data import load_samples

    return load_samples("synthetic-bimanual", "train", n_points=N)


@pytest.fixture(scope="module")
def k(samples):
    """A sample whose SCM marks points of both hands at N = 64 (a sparse sampling can miss a small patch)."""
    both = (samples.scm[:, :, :5].amax((1, 2)) > 0) & (samples.scm[:, :, 5:].amax((1, 2)) > 0)
    return int(both.nonzero()[0, 0])


@pytest.fixture(scope="module")
def tiny(hands, samples):
    """An untrained bimanual ClickDiff (N = 64, T = 50), seeded, its normaliser fitted on the training params."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        sem = BimanualSemanticModule(n_points=N, timesteps=T).eval()
        con = BimanualContactModule(n_points=N, timesteps=T, hands=hands).fit_normalizer(samples.mano).eval()
    return BimanualClickDiff(sem, con)


def test_hands_2_configures_the_same_networks_for_both_hands(tiny):
    sem, con = tiny.semantic, tiny.contact
    assert sem.config.hands == 2 and sem.net_config.map_channels == 2
    assert sem.net_config.cond_channels == 20  # 10 SCM columns + their proximity fields
    assert con.config.hands == 2 and con.net_config.n_params == 122 and con.net_config.contact_channels == 2
    assert con.normalizer.dim == 122
    with pytest.raises(InputError, match="BimanualSemanticModule"):
        SemanticModule(hands=2)
    with pytest.raises(InputError, match="BimanualContactModule"):
        ContactModule(hands=2)
    with pytest.raises(InputError, match="condition='scm'"):
        BimanualSemanticModule(condition="bm")


def test_one_hand_checkpoints_load_as_before_and_kinds_do_not_mix():
    folder = bundled_checkpoint_dir("synthetic")
    sem = SemanticModule.from_checkpoint(folder / "semantic_scm.pt")
    assert sem.config.hands == 1 and sem.net_config.map_channels == 1 and sem.net.out.out_features == 1
    con = ContactModule.from_checkpoint(folder / "contact.pt")
    assert con.normalizer.dim == 61
    with pytest.raises(CheckpointError, match="semantic-bimanual"):
        BimanualSemanticModule.from_checkpoint(folder / "semantic_scm.pt")
    with pytest.raises(CheckpointError, match="contact-bimanual"):
        BimanualContactModule.from_checkpoint(folder / "contact.pt")


@pytest.mark.parametrize("mode", ["mean-map", "interleaved"])
def test_shapes_of_sample_batch_and_generate(tiny, samples, k, mode):
    g = torch.Generator().manual_seed(0)
    heat, params = tiny.sample_batch(samples.obj_points[:3], samples.scm[:3], steps=4, generator=g, mode=mode)
    assert heat.shape == (3, 2, N) and params.shape == (3, 2, 61)
    assert float(heat.min()) >= 0.0 and float(heat.max()) <= 1.0
    pts = samples.obj_points[k] + torch.tensor([0.1, -0.2, 0.05])  # any frame: the grasps follow the points
    out = tiny.generate(pts, samples.scm[k], 5, steps=4, seed=1, mode=mode)
    assert isinstance(out, BimanualGrasps) and len(out) == 5
    assert out.mano.shape == (5, 2, 61) and out.vertices.shape == (5, 2, 778, 3) and out.joints.shape == (5, 2, 21, 3)
    assert out.contact_maps.shape == (5, 2, N)
    left = out.hand("left")
    assert left.vertices.shape == (5, 778, 3) and left.scm.shape == (N, 5)
    assert torch.equal(left.scm, samples.scm[k][:, 5:])
    near = tiny.generate(samples.obj_points[k], samples.scm[k], 5, steps=4, seed=1, mode=mode)
    assert torch.allclose(out.mano[..., 48:51], near.mano[..., 48:51] + torch.tensor([0.1, -0.2, 0.05]), atol=1e-5)


def test_generate_is_seeded(tiny, samples, k):
    a = tiny.generate(samples.obj_points[k], samples.scm[k], 2, steps=3, seed=7)
    b = tiny.generate(samples.obj_points[k], samples.scm[k], 2, steps=3, seed=7)
    assert torch.equal(a.mano, b.mano)


def test_left_hand_goes_through_the_left_hand_model(tiny, hands, samples):
    params = samples.mano[:4]
    verts, joints = tiny.contact.hand_output(params)
    right, left = hands
    with torch.no_grad():
        assert torch.allclose(verts[:, 1], left(params[:, 1]).vertices, atol=1e-6)
        assert torch.allclose(verts[:, 0], right(params[:, 0]).vertices, atol=1e-6)
        assert not torch.allclose(verts[:, 1], right(params[:, 1]).vertices, atol=1e-3)
    assert tiny.contact.hand(side="left").side == "left"
    # the stored hand vertices of the data are the left model's too: the module reproduces them
    assert torch.allclose(verts, samples.hand_vertices[:4], atol=1e-5)


def test_tgc_per_hand_reads_its_own_scm_columns(tiny, samples):
    """L_TGC of the left hand reads columns 5-9 only; the right hand's 0-4 only (paper Eq. 5 per hand)."""
    con = tiny.contact
    batch = {k: getattr(samples, k)[:4] for k in con.batch_fields}

    def logs(scm):
        return con.training_loss({**batch, "scm": scm}, torch.Generator().manual_seed(3))[1]

    base = logs(batch["scm"])
    assert {"L_R", "L_V_right", "L_V_left", "L_TGC_right", "L_TGC_left"} <= set(base)
    moved = batch["scm"].clone()
    moved[..., 5:] = moved[..., 5:].roll(7, dims=1)  # the left hand's touched points elsewhere
    other = logs(moved)
    assert float(other["L_TGC_right"]) == pytest.approx(float(base["L_TGC_right"]))
    assert float(other["L_TGC_left"]) != pytest.approx(float(base["L_TGC_left"]))


def test_batch_source_rotates_object_and_both_hands_together(hands, samples):
    from clickdiff_lite.contact import contact_distance
    from clickdiff_lite.data.bimanual import BimanualBatchSource

    src = BimanualBatchSource(samples, augment=True, hands=hands)
    b = src.batch(torch.arange(3), torch.Generator().manual_seed(0), "cpu")
    assert not torch.allclose(b["obj_points"], samples.obj_points[:3])
    with torch.no_grad():
        for h, hand in enumerate(hands):  # the rotated params pose the rotated vertices, through each side's model
            assert torch.allclose(hand(b["mano"][:, h]).vertices, b["hand_vertices"][:, h], atol=1e-5)
            d = contact_distance(b["obj_points"], b["hand_vertices"][:, h])
            assert torch.allclose(d, samples.contact_distance[:3, h], atol=1e-5)


def test_tiny_model_overfits_one_batch(tmp_path, hands, samples):
    """Both modules, trained through the CLI's code path on four grasps, drive their own loss on them well down."""
    from clickdiff_lite.pipeline_bimanual import train_bimanual_module
    from clickdiff_lite.train import TrainConfig

    few = samples.subset(slice(0, 4))
    net = {"semantic": dict(point_widths=(16, 32), global_dim=32, time_dim=16, head_widths=(32,)),
           "contact": dict(point_widths=(16, 32), global_dim=32, time_dim=16, hidden=64)}
    for module in ("semantic", "contact"):
        cfg = TrainConfig.preset("quick", module=module, data="synthetic-bimanual", n_points=N, timesteps=T,
                                 steps=250, batch_size=4, lr=3e-3, warmup_steps=10, ema_decay=0.0, augment=False,
                                 lambda_beta=0.0 if module == "semantic" else 0.5, net=net[module],
                                 out_dir=str(tmp_path / module), log_every=10)
        res = train_bimanual_module(cfg, few, hands=hands, progress=False)
        first, last = res.history[0]["L_R"], min(r["L_R"] for r in res.history[-5:])
        assert last < 0.5 * first, (module, first, last)
        assert (tmp_path / module / "last.pt").is_file()
    loaded = BimanualContactModule.from_checkpoint(tmp_path / "contact" / "last.pt")
    assert loaded.normalizer.dim == 122 and bool(loaded.normalizer.fitted)


def test_generate_from_clicks_that_name_their_hand(tiny, samples):
    pts = samples.obj_points[0]
    clicks = [(0, "thumb"), {"point": pts[10].tolist(), "finger": "index", "hand": "left"}]
    out = tiny.generate_from_clicks(pts, clicks, 2, steps=3, check_size=False)
    assert [c["hand"] for c in out.info["clicks"]] == ["right", "left"]
    assert bool(out.scm[:, 0].any()) and bool(out.scm[:, 5 + 1].any())
    assert not bool(out.scm[:, 1].any()) and not bool(out.scm[:, 5].any())
    with pytest.raises(InputError, match="hand"):
        tiny.generate_from_clicks(pts, [{"point": pts[1].tolist(), "finger": 0, "hand": "middle"}], 1, steps=2)


def test_missing_bimanual_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="synthetic-bimanual"):
        BimanualClickDiff.from_pretrained(tmp_path)


@pytest.mark.skipif(not (bundled_checkpoint_dir("synthetic_bimanual") / "contact.pt").is_file(),
                    reason="the bundled bimanual checkpoint is not trained yet")
def test_bundled_model_left_scm_columns_steer_the_left_hand():
    """The bundled checkpoint: move the left SCM columns to another grasp's left patch (same object and angle)
    and the generated left hand follows it while the right hand stays; the fingertips of each hand end nearer their
    own patch than the other one."""
    from clickdiff_lite.data import load_samples

    model = BimanualClickDiff.from_pretrained()
    s = load_samples("synthetic-bimanual", "train", n_points=model.n_points)
    key = [f"{n}{a:.4f}" for n, a in zip(s.object_names, s.articulation.tolist())]
    touched = s.scm.reshape(len(s), -1, 2, 5).amax(-1) > 0  # (S, N, 2)
    centre = torch.stack([torch.stack([s.obj_points[i][touched[i, :, h]].mean(0) for h in range(2)])
                          for i in range(len(s))])  # (S, 2, 3): each hand's touched patch
    i, j = max(((i, j) for i in range(len(s)) for j in range(len(s)) if i != j and key[i] == key[j]),
               key=lambda ij: float((centre[ij[0], 1] - centre[ij[1], 1]).norm()))
    assert float((centre[i, 1] - centre[j, 1]).norm()) > 0.05
    scm = s.scm[i].clone()
    scm[:, 5:] = s.scm[j][:, 5:]  # the left hand's columns of grasp j, the right hand's of grasp i
    own = model.generate(s.obj_points[i], s.scm[i], 8, seed=0)
    moved = model.generate(s.obj_points[i], scm, 8, seed=0)

    def tips(g, h):  # (S, 3): the centroid of the five fingertips of hand h
        return g.joints[:, h, 16:].mean(1)

    def dist(a, b):
        return float((a - b).norm(dim=-1).mean())

    assert dist(tips(moved, 1), centre[j, 1]) < dist(tips(moved, 1), centre[i, 1])
    assert dist(tips(own, 1), centre[i, 1]) < dist(tips(own, 1), centre[j, 1])
    # the left columns move the left hand much more than the right one
    assert dist(tips(moved, 0), tips(own, 0)) < 0.5 * dist(tips(moved, 1), tips(own, 1))
