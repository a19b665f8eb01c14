"""The synthetic grasp generator: kept grasps pass the quality bar (checked here with an independent signed
distance), rejections are counted, and the same seed gives the same grasps (generator and bundle writer).

Small and fast: one object, one batch of 8 attempts with 100 Adam steps (the default settings otherwise).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from clickdiff_lite.data.synthetic import REJECTION_REASONS, SynthesisConfig, synthesize_grasps
from clickdiff_lite.hand.meshtools import SurfaceDistance
from clickdiff_lite.hand.prior import load_grasp_prior
from clickdiff_lite.objects import load_object
from clickdiff_lite.tgc import compute_pads

OBJECT = "bowl"
FAST = dict(batch_size=8, steps=100)


@pytest.fixture(scope="module")
def result(hand):
    torch.set_num_threads(1)
    return synthesize_grasps(OBJECT, 4, seed=0, hand=hand, max_attempts=8, progress=False, **FAST)


def test_kept_grasps_pass_the_quality_bar(result, hand):
    r, rep = result, result.report
    print(f"\n{rep}")
    assert rep.attempted == 8 and rep.batches == 1
    assert rep.attempted == rep.kept + rep.surplus + sum(rep.rejected[k] for k in REJECTION_REASONS)
    assert len(r) == rep.kept == min(4, rep.passed) and rep.kept >= 2, "too few kept grasps to check the bar"
    K = len(r)
    assert r.params.shape == (K, 61) and r.params.dtype == np.float32
    assert r.touching.shape == r.chosen.shape == r.finger_distance_mm.shape == (K, 5) and r.attempt.shape == (K,)
    assert np.isfinite(r.params).all()
    # an independent exact signed distance (KD-tree + pseudo-normals, positive outside)
    mesh = load_object(OBJECT)
    sdist = SurfaceDistance(mesh.vertices, mesh.faces)
    with torch.no_grad():
        verts = hand(torch.as_tensor(r.params)).vertices.double().numpy()
    sd = np.stack([sdist(v)[0] for v in verts])  # (K, 778) m
    pads = compute_pads(hand)
    ids, w = pads.ids.numpy(), pads.weights.numpy()
    pad_d = np.where(w[None] > 0, sd[:, ids], np.inf).min(-1)  # (K, 5)
    touching = pad_d <= 0.002 + 1e-5
    assert (touching.sum(1) >= 2).all(), f"fewer than 2 fingers with a pad vertex within 2 mm: {pad_d * 1000}"
    assert (touching.sum(1) >= SynthesisConfig().min_touching).all()
    unsure = np.abs(pad_d - 0.002) < 1e-4
    assert ((touching == r.touching) | unsure).all(), "the reported touching fingers are the measured ones"
    pen = np.maximum(-sd.min(1), 0.0)
    assert (pen <= 0.005 + 1e-5).all(), f"penetration beyond 5 mm: {pen * 1000} mm"
    assert np.allclose(pen * 1000, r.penetration_mm, atol=0.1)
    prior = load_grasp_prior()
    pose = r.params[:, 3:48]
    assert (pose >= prior.lower - 1e-6).all() and (pose <= prior.upper + 1e-6).all(), "a joint beyond its limit"


def test_same_seed_same_grasps(hand):
    kw = dict(hand=hand, max_attempts=4, progress=False, trace_every=10, batch_size=4, steps=20)
    a = synthesize_grasps(OBJECT, 2, seed=5, **kw)
    b = synthesize_grasps(OBJECT, 2, seed=5, **kw)
    c = synthesize_grasps(OBJECT, 2, seed=6, **kw)
    final = lambda res: res.trace["steps"][-1][1]  # every attempt's final parameters, kept or not  # noqa: E731
    assert torch.equal(final(a), final(b)) and not torch.allclose(final(a), final(c))
    assert np.array_equal(a.params, b.params) and np.array_equal(a.attempt, b.attempt)
    assert a.report.rejected == b.report.rejected


def test_bundle_is_reproducible(tmp_path):
    """make_bundle twice with the same spec writes the same grasps (the resumable part files of the first run are
    deleted before the second, so nothing is reused)."""
    import shutil

    from clickdiff_lite._io import cache_dir
    from clickdiff_lite.data.bundle import BundleSpec, make_bundle, read_bundle

    spec = BundleSpec(per_train_object=2, per_test_object=1, objects_train=(OBJECT,), objects_test=("box_small",),
                      synthesis=SynthesisConfig(**{**FAST, "batch_size": 4}))
    cap = {f.name: 4 for f in dataclasses.fields(BundleSpec) if f.name in ("max_attempts_per_object",)}
    if not cap and "attempts_per_grasp" in {f.name for f in dataclasses.fields(BundleSpec)}:
        cap = {"attempts_per_grasp": 2}
    spec = dataclasses.replace(spec, **cap)
    out = []
    parts = cache_dir() / "synthetic_parts" / spec.key()
    for run in ("a", "b"):
        shutil.rmtree(parts, ignore_errors=True)
        out.append(read_bundle(make_bundle(spec, tmp_path / run, workers=1, progress=False)))
        assert parts.is_dir()
    shutil.rmtree(parts, ignore_errors=True)
    a, b = out
    assert len(a["params"]) >= 1
    for k in a:
        if k != "meta":
            assert np.array_equal(a[k], b[k]), k
    assert a["meta"]["key"] == b["meta"]["key"] and a["meta"]["counts"] == b["meta"]["counts"]
    assert set(a["split"]) <= {"train", "val", "test"} and (a["split"][a["object"] == "box_small"] == "test").all()


def test_power_grasps_touch_with_the_palm_and_all_fingers(hand):
    """power_prob=1 (issue 12's power grasps): every kept grasp has all five fingers chosen and a palmar palm
    vertex within palm_tol of the surface, measured with the independent exact distance; the fingertip-only
    stream (power_prob=0) is the default's, draw for draw."""
    from clickdiff_lite.data.synthetic import _hand_kit

    torch.set_num_threads(1)
    obj = "sphere_medium"
    r = synthesize_grasps(obj, 3, seed=0, hand=hand, max_attempts=16, progress=False, batch_size=16, steps=120,
                          power_prob=1.0)
    assert len(r) >= 2, f"too few power grasps kept to check: {r.report}"
    assert r.chosen.all(), "a power grasp chooses all five fingers"
    mesh = load_object(obj)
    sdist = SurfaceDistance(mesh.vertices, mesh.faces)
    with torch.no_grad():
        verts = hand(torch.as_tensor(r.params)).vertices.double().numpy()
    palmar = _hand_kit(hand, SynthesisConfig().n_components).palmar_ids.numpy()
    palm_d = np.stack([sdist(v[palmar])[0] for v in verts]).min(1)
    assert (palm_d <= SynthesisConfig().palm_tol + 1e-5).all(), f"palm off the surface: {palm_d * 1000} mm"
    kw = dict(hand=hand, max_attempts=4, progress=False, batch_size=4, steps=10)
    a, b = synthesize_grasps(OBJECT, 2, seed=3, **kw), synthesize_grasps(OBJECT, 2, seed=3, power_prob=0.0, **kw)
    assert np.array_equal(a.params, b.params)
    with pytest.raises(Exception, match="power_prob"):
        SynthesisConfig(power_prob=1.5)


def test_power_fields_leave_the_fingertip_bundle_key_alone():
    """The dataset key of a spec without power grasps is the one it had before SynthesisConfig had the power
    fields (bundle.POWER_FIELDS); with power grasps the key changes (another dataset)."""
    import hashlib
    import json

    from clickdiff_lite.data.bundle import POWER_FIELDS, BundleSpec
    from clickdiff_lite.data.synthetic import SYNTHESIS_VERSION
    from clickdiff_lite.hand.standin import _cache_key

    spec = BundleSpec(objects_train=("bowl",), objects_test=("mug",))
    d = dataclasses.asdict(spec)
    for k in POWER_FIELDS:
        d["synthesis"].pop(k)
    old = hashlib.sha1(json.dumps({"spec": d, "v": SYNTHESIS_VERSION, "hand": _cache_key()}, sort_keys=True,
                                  default=str).encode()).hexdigest()[:12]
    assert spec.key() == old
    power = dataclasses.replace(spec, synthesis=dataclasses.replace(spec.synthesis, power_prob=0.3))
    assert power.key() != old
