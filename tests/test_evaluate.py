"""The evaluation protocol (clickdiff_lite.evaluate): metrics of known grasps, posed-object SDFs, condition
selection, batched generation with a model, the table and its JSON, the training-curve helpers."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from _toy_grasps import toy_samples
from clickdiff_lite.evaluate import (EvalConfig, EvalReport, ObjectSDFs, PAPER_GRAB, checkpoint_summary,
                                     evaluate_model, format_table, ground_truth_row, plot_training_curves, score,
                                     select_conditions)
from clickdiff_lite.errors import InputError
from clickdiff_lite.models.contact_module import ContactModule
from clickdiff_lite.models.dual import ClickDiff
from clickdiff_lite.models.semantic_module import SemanticModule

torch.set_num_threads(1)
N = 256


@pytest.fixture(scope="module")
def samples(hand):
    return toy_samples(hand, s=4, n=N, seed=2, n_objects=4)  # one sphere per sample


class SphereSDF:
    def __init__(self, r):
        self.r = r

    def query(self, p):
        return p.norm(dim=-1) - self.r


@pytest.fixture(scope="module")
def sdfs(samples):
    radius = dict(zip(samples.object_names, samples.meta["radius"]))
    return ObjectSDFs(samples.object_names, lambda n: SphereSDF(radius[n]))


def test_ground_truth_scores_perfectly_and_a_moved_hand_does_not(samples, sdfs):
    rows = torch.arange(len(samples))
    v, j = samples.hand_vertices[:, None], samples.hand_joints[:, None]
    m = score(v, j, samples, rows, sdfs)
    assert m["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert m["sr_precision_pct"] == pytest.approx(100.0) and m["sr_iou_pct"] == pytest.approx(100.0)
    assert m["cdev_mm"] < 3.0  # GT contact vertices are within 3 mm of the sampled surface
    assert m["contact_ratio_pct"] == pytest.approx(100.0)
    assert np.isnan(m["diversity_mm"]) and m["n_grasps"] == 4 and set(m["per_object"]) == set(samples.object_names)
    shift = torch.tensor([0.05, 0.0, 0.0])  # 5 cm away: no longer where the real hand touched
    moved = score(v + shift, j + shift, samples, rows, sdfs)
    assert moved["mpjpe_mm"] == pytest.approx(0.0, abs=1e-3)  # root-relative: a rigid shift keeps MPJPE
    assert moved["cdev_mm"] > 30.0 and moved["sr_precision_pct"] < 90.0 and moved["sr_iou_pct"] < 50.0
    two = score(torch.cat([v, v + shift], 1), torch.cat([j, j + shift], 1), samples, rows, sdfs)
    assert two["diversity_mm"] == pytest.approx(50.0, rel=1e-4)  # mean pairwise joint distance of the pair
    gt = ground_truth_row(samples, rows, sdfs)
    assert gt["contact_ratio_pct"] == pytest.approx(100.0) and gt["n_conditions"] == 4


def test_posed_object_sdf_maps_points_back():
    box = trimesh.creation.box(extents=(0.1, 0.04, 0.02))
    from clickdiff_lite.objects import sdf_grid

    grid = sdf_grid(box, resolution=24, cache=False)
    ang = 0.7
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]], np.float32)
    t = np.array([0.01, -0.02, 0.03], np.float32)
    sd = ObjectSDFs(["box", "box"], lambda n: grid, rotmat=np.stack([np.eye(3), R]), transl=np.stack([0 * t, t]))
    p = torch.tensor([[0.0, 0.0, 0.0], [0.045, 0.0, 0.0], [0.0, 0.03, 0.0]])
    posed = torch.stack([p, p @ torch.as_tensor(R) + torch.as_tensor(t)])  # the object frame is p @ R + t
    d = sd.for_rows(torch.tensor([0, 1])).query(posed)
    assert torch.allclose(d[0], d[1], atol=1e-4)
    assert d[0, 0] < -0.005 and d[0, 1] < 0 and d[0, 2] > 0.005  # centre and near-end inside, above outside
    with pytest.raises(InputError, match="one object"):
        ObjectSDFs(["a", "b"], lambda n: grid).for_rows(torch.tensor([0, 1]))


def test_select_conditions_spreads_over_each_object():
    names = ["a"] * 10 + ["b"] * 3 + ["a"] * 2
    idx = select_conditions(names, 4)
    assert [names[i] for i in idx].count("a") == 4 and [names[i] for i in idx].count("b") == 3
    assert idx[0] == 0 and 14 in idx.tolist()  # first and last of "a"
    assert len(select_conditions(names, None)) == len(names)


def test_evaluate_model_and_the_table(samples, sdfs, hand):
    torch.manual_seed(0)
    sem = SemanticModule(n_points=N, timesteps=20).eval()
    con = ContactModule(n_points=N, timesteps=20, hand=hand).fit_normalizer(samples.mano).eval()
    base = ContactModule(n_points=N, timesteps=20, hand=hand, use_contact=False).fit_normalizer(samples.mano).eval()
    cfg = EvalConfig(n_per_condition=3, steps=3, batch=6)
    methods = {}
    for name, model in (("ClickDiff (SCM, dual)", ClickDiff(sem, con)), ("No contact condition", ClickDiff(None, base))):
        m = evaluate_model(model, samples, samples, sdfs, cfg)
        assert m["n_conditions"] == 4 and m["n_grasps"] == 12 and m["seconds"] > 0
        assert np.isfinite(m["mpjpe_mm"]) and m["diversity_mm"] > 0
        methods[name] = m
    again = evaluate_model(ClickDiff(sem, con), samples, samples, sdfs, cfg)
    assert again["cdev_mm"] == pytest.approx(methods["ClickDiff (SCM, dual)"]["cdev_mm"])  # seeded
    with pytest.raises(InputError, match="n_points"):
        evaluate_model(ClickDiff(SemanticModule(n_points=N + 1, timesteps=20), con), samples, samples, sdfs, cfg)
    report = EvalReport("grab", "test", methods, config={}, notes=["note"], reference=dict(PAPER_GRAB))
    table = format_table(report)
    assert "CDev (mm)" in table and "|A∩B|/|A|" in table and "52.05" in table and "not comparable" in table
    assert all(name in table for name in methods)
    back = json.loads(report.to_json())
    assert set(back["methods"]) == set(methods) and back["reference"]["cdev_mm"] == 52.05


def test_training_curve_and_summary(tmp_path, samples, hand):
    from clickdiff_lite.pipeline import export_checkpoint, train_module
    from clickdiff_lite.train import TrainConfig

    cfg = TrainConfig.preset("quick", module="semantic", n_points=N, batch_size=2, steps=4, warmup_steps=1,
                             log_every=1, timesteps=20, out_dir=str(tmp_path / "run"), augment=False)
    res = train_module(cfg, samples, progress=False)
    ck = export_checkpoint(res.checkpoint, tmp_path / "ck" / "semantic_scm.pt", extra_meta={"command": "x", "seconds": 1})
    png = plot_training_curves({"semantic_scm": ck}, tmp_path / "curve.png")
    assert png.stat().st_size > 1000
    text = checkpoint_summary(tmp_path / "ck")
    assert "semantic_scm.pt" in text and "`x`" in text


def test_calibration_rows_order_the_shifts(samples, sdfs):
    from clickdiff_lite.evaluate import calibration_rows

    rows = torch.arange(len(samples))
    cal = calibration_rows(samples, rows, sdfs, seed=0)
    shifts = [cal[f"Ground truth moved {d} mm (calibration)"] for d in (2, 5, 10)]
    cdev = [c["cdev_mm"] for c in shifts]
    assert cdev[0] < cdev[1] < cdev[2] and 1.0 < cdev[0] < 5.0 and cdev[2] > 7.0  # a rigid shift of d mm
    assert shifts[0]["sr_iou_pct"] > shifts[2]["sr_iou_pct"]
    assert all(c["mpjpe_mm"] == pytest.approx(0.0, abs=1e-3) for c in shifts)  # root-relative MPJPE ignores it
    assert "Another real grasp of the same object (calibration)" in cal


def test_calibration_other_grasp_is_another_grasp_even_with_one_row_per_object(hand):
    """'Another real grasp' comes from the whole split: with one scored grasp per object it is still a different
    grasp of that object (not the grasp itself, which would score MPJPE 0 and SR 100)."""
    from clickdiff_lite.evaluate import calibration_rows

    two = toy_samples(hand, s=4, n=N, seed=3, n_objects=2)  # 2 objects x 2 grasps
    radius = dict(zip(two.object_names, two.meta["radius"]))
    sd = ObjectSDFs(two.object_names, lambda n: SphereSDF(radius[n]))
    rows = select_conditions(two.object_names, 1)
    assert len(rows) == 2
    other = calibration_rows(two, rows, sd)["Another real grasp of the same object (calibration)"]
    assert other["mpjpe_mm"] > 1.0 and other["sr_iou_pct"] < 100.0


def test_map_quality_scores_the_truth_perfectly():
    from clickdiff_lite.evaluate import map_quality

    gt = torch.zeros(3, 100)
    gt[:, :10] = 1.0
    gt[:, 10:20] = 0.5
    q = map_quality(gt[:, None], gt[:, None])
    assert q["iou"] == pytest.approx(1.0) and q["correlation"] == pytest.approx(1.0)
    assert q["contact_share_pct"] == pytest.approx(10.0)
    shifted = torch.roll(gt, 5, dims=1)
    assert map_quality(shifted[:, None], gt[:, None])["iou"] == pytest.approx(5 / 15)


def test_contact_module_on_a_given_map_and_the_refined_rows(samples, sdfs, hand):
    from clickdiff_lite.evaluate import generate_for_conditions, refine_for_conditions
    from clickdiff_lite.refine import RefineConfig

    torch.manual_seed(0)
    sem = SemanticModule(n_points=N, timesteps=20).eval()
    con = ContactModule(n_points=N, timesteps=20, hand=hand).fit_normalizer(samples.mano).eval()
    model = ClickDiff(sem, con)
    cfg = EvalConfig(n_per_condition=2, steps=3, batch=4)
    rows = torch.arange(len(samples))
    mano, v, j, _, heats = generate_for_conditions(model, samples, rows, cfg, return_maps=True)
    assert heats.shape == (4, 2, N) and mano.shape == (4, 2, 61)
    _, v2, _, _, given = generate_for_conditions(model, samples, rows, cfg, contact_maps=samples.contact_heatmap,
                                                 return_maps=True)
    assert torch.allclose(given[:, 0], samples.contact_heatmap)  # the contact module saw the given maps
    assert not torch.allclose(v2, v)
    rm, rv, rj, secs = refine_for_conditions(model, mano, samples, rows, RefineConfig(steps=4))
    assert rv.shape == v.shape and secs > 0 and not torch.allclose(rv, v)
    before, after = score(v, j, samples, rows, sdfs), score(rv, rj, samples, rows, sdfs)
    assert np.isfinite(after["inside_pct"]) and 0.0 <= before["inside_pct"] <= 100.0


def test_score_with_meshes_reports_literature_units(samples):
    """With meshes, score() reports the intersection volume of each hand against the object's mesh in its template
    frame (the posed hand mapped back), penetration depth in cm, both contact ratios and CDev on the mesh vertices
    beside the sample-based one (issue 13)."""
    from clickdiff_lite import metrics
    from clickdiff_lite.evaluate import _hand_topology

    radius = dict(zip(samples.object_names, samples.meta["radius"]))
    spheres = {n: trimesh.creation.icosphere(subdivisions=4, radius=r) for n, r in radius.items()}
    ang = 0.4
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]], np.float32)
    S = len(samples)
    sd = ObjectSDFs.from_meshes(samples.object_names, spheres.__getitem__, rotmat=np.broadcast_to(R, (S, 3, 3)),
                                transl=np.zeros((S, 3), np.float32))
    rows = torch.arange(S)
    centre_ward = -samples.hand_vertices.mean(1, keepdim=True)
    push = 0.012 * centre_ward / centre_ward.norm(dim=-1, keepdim=True)  # 12 mm towards the sphere's centre
    v, j = (samples.hand_vertices + push)[:, None], (samples.hand_joints + push)[:, None]
    m = score(v, j, samples, rows, sd)
    fc = _hand_topology()[1]
    want = np.mean([metrics.intersection_volume(sd.to_local(rows[i:i + 1], v[i]), fc, spheres[samples.object_names[i]])
                    for i in range(S)])
    assert m["volume_cm3"] == pytest.approx(want, rel=1e-9) and m["volume_cm3"] > 0.5
    # spheres are rotation-invariant about their centre, so the posed and the template volumes agree
    direct = np.mean([metrics.intersection_volume(v[i], fc, spheres[samples.object_names[i]]) for i in range(S)])
    assert m["volume_cm3"] == pytest.approx(direct, rel=0.02)
    depth_mm = np.mean([metrics.penetration_depth(v[i], sd.for_rows(rows[i:i + 1])) for i in range(S)])
    assert m["penetration_cm"] == pytest.approx(depth_mm / 10.0) and m["penetration_cm"] > 1.0  # cm, >= the push
    assert m["contact_ratio_pen_pct"] == pytest.approx(100.0) and m["contact_ratio_pct"] == pytest.approx(100.0)
    assert np.isfinite(m["cdev_mm"]) and np.isfinite(m["cdev_samples_mm"])
    off = score(v + 0.5, j + 0.5, samples, rows, sd)  # half a metre away: nothing inside
    assert off["volume_cm3"] == 0.0 and off["contact_ratio_pen_pct"] == 0.0
    no_vol = score(v, j, samples, rows, sd, volume=False)
    assert np.isnan(no_vol["volume_cm3"])


def test_score_reports_the_simulation_displacement(samples, tmp_path, monkeypatch):
    """simulate=True adds GraspTTA's simulation displacement (cm) per grasp: the ground truth holds its sphere
    better than the same hands moved 5 cm away, where the sphere falls freely (~10.7 cm in 35 steps)."""
    pytest.importorskip("mujoco")
    pytest.importorskip("coacd")
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path))
    radius = dict(zip(samples.object_names, samples.meta["radius"]))
    spheres = {n: trimesh.creation.icosphere(subdivisions=2, radius=r) for n, r in radius.items()}
    sd = ObjectSDFs.from_meshes(samples.object_names, spheres.__getitem__)
    rows = torch.arange(2)
    v, j = samples.hand_vertices[:2, None], samples.hand_joints[:2, None]
    held = score(v, j, samples, rows, sd, volume=False, simulate=True)
    away = score(v + torch.tensor([0.0, 0.0, 0.3]), j, samples, rows, sd, volume=False, simulate=True)
    assert away["sim_displacement_cm"] == pytest.approx(10.72, abs=0.3)
    assert held["sim_displacement_cm"] < away["sim_displacement_cm"]
    assert np.isnan(score(v, j, samples, rows, sd, volume=False)["sim_displacement_cm"])  # off by default


def test_default_methods_add_the_cvae_baseline_when_its_checkpoint_is_there(tmp_path, samples, sdfs, hand):
    """A ``cvae.pt`` beside the bundled modules adds the GrabNet-style baseline (issue 15): it is scored by the
    same code as ClickDiff (its ``sample_batch`` ignores the condition) and its grasps are the CVAE's own."""
    import shutil

    from clickdiff_lite.evaluate import CVAE_LABEL, default_methods
    from clickdiff_lite.models.checkpoint import bundled_checkpoint_dir
    from clickdiff_lite.models.cvae import GraspCVAE

    src = bundled_checkpoint_dir("synthetic")
    for f in ("semantic_scm.pt", "contact.pt", "contact_none.pt"):
        shutil.copy(src / f, tmp_path / f)
    assert CVAE_LABEL not in default_methods("synthetic", tmp_path)
    from clickdiff_lite.pipeline import export_checkpoint, train_module
    from clickdiff_lite.train import TrainConfig

    cfg = TrainConfig.preset("quick", module="cvae", data="synthetic", n_points=N, batch_size=4, steps=2,
                             out_dir=str(tmp_path / "run"))
    export_checkpoint(train_module(cfg, samples, hand=hand, progress=False).checkpoint, tmp_path / "cvae.pt")
    methods = default_methods("synthetic", tmp_path)
    assert isinstance(methods[CVAE_LABEL], GraspCVAE)
    m = evaluate_model(methods[CVAE_LABEL], samples, samples, sdfs, EvalConfig(n_per_condition=2, steps=3, batch=4))
    assert m["n_grasps"] == 8 and np.isfinite(m["mpjpe_mm"]) and m["diversity_mm"] > 0
