"""The datasheet's numbers come from the file: histogram, penetration quantiles, counts, command, bars, gallery."""
from __future__ import annotations

import json

import numpy as np
import pytest

from clickdiff_lite.data.bundle import BUNDLE_FORMAT
from clickdiff_lite.data.datasheet import datasheet_stats
from clickdiff_lite.viz.datasheet import write_datasheet


def _bundle(path, S_per=(5, 4, 3)):
    rng = np.random.default_rng(0)
    objs, splits = [], []
    for name, k, split in zip(("sphere_small", "box_small", "cylinder_can"), S_per, ("train", "train", "test")):
        objs += [name] * k
        splits += [split] * k
    splits[0] = "val"
    S = len(objs)
    params = np.zeros((S, 61), np.float32)
    params[:, 3:48] = rng.normal(0, 0.2, (S, 45))
    params[:, 48:51] = rng.normal(0, 0.1, (S, 3))
    touching = np.zeros((S, 5), bool)
    for i in range(S):
        touching[i, : 2 + i % 4] = True  # 2, 3, 4, 5, 2, ... fingers
    scm = touching.copy()
    scm[:, 2] = True
    pen = np.linspace(0.0, 4.4, S).astype(np.float32)
    reports = [{"object": n, "attempted": 64, "kept": int(sum(o == n for o in objs)), "surplus": 2,
                "acceptance_rate": 0.2, "rejected": {"contact": 40, "penetration": 10}, "seconds": 30.0,
                "grasps_per_s": 0.1, "batches": 1} for n in ("sphere_small", "box_small", "cylinder_can")]
    meta = {"format": BUNDLE_FORMAT, "seed": 3, "synthesis_version": 1, "key": "abc", "seconds": 95.0,
            "spec": {"per_train_object": 5, "per_test_object": 3, "objects_train": ["sphere_small", "box_small"],
                     "objects_test": ["cylinder_can"], "synthesis": {"steps": 160, "min_touching": 2}},
            "reports": reports, "counts": {}}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, params=params, object=np.asarray(objs), split=np.asarray(splits), chosen=touching,
                        touching=touching, scm_touching=scm, finger_distance_mm=np.zeros((S, 5), np.float32),
                        penetration_mm=pen, self_overlap_mm=np.zeros(S, np.float32), attempt=np.arange(S),
                        meta=np.asarray(json.dumps(meta)))
    return path, touching, scm, pen


def test_stats_come_from_the_file(tmp_path, hand):
    path, touching, scm, pen = _bundle(tmp_path / "data_samples" / "synthetic" / "grasps.npz")
    st = datasheet_stats(path, hand=hand)
    assert st["n"] == 12 and st["split_counts"] == {"train": 8, "val": 1, "test": 3}
    assert st["counts"]["sphere_small"] == {"train": 4, "val": 1, "test": 0}
    assert st["train_objects"] == ["sphere_small", "box_small"] and st["test_objects"] == ["cylinder_can"]
    assert st["pad_fingers_hist"] == [int((touching.sum(1) == k).sum()) for k in range(6)]
    assert st["scm_fingers_hist"] == [int((scm.sum(1) == k).sum()) for k in range(6)]
    assert st["scm_frac_3plus"] == pytest.approx((scm.sum(1) >= 3).mean())
    assert st["penetration_mm"]["median"] == pytest.approx(float(np.median(pen)), abs=1e-5)
    assert st["total_report"]["attempted"] == 192 and st["total_report"]["passed"] == 12 + 6
    assert st["command"] == ("clickdiff-lite make-data --per-train-object 5 --per-test-object 3 --seed 3 "
                             "--objects-train sphere_small box_small --objects-test cylinder_can --workers 2 "
                             f"--out {path.parent}")  # not the bundled folder: the command names where it goes
    assert not st["bundled"]
    bars = {name: ok for name, ok, _ in st["bars"]}
    assert bars["median deepest penetration <= 3.0 mm"] and not bars[">= 3000 grasps"]
    assert st["pose"]["finger_pose_mean_std_rad"] > 0 and set(st["pose"]["diversity_mm_per_object"]) == {
        "sphere_small", "box_small", "cylinder_can"}


def test_write_datasheet_and_gallery(tmp_path, hand):
    path, *_ = _bundle(tmp_path / "data_samples" / "synthetic" / "grasps.npz")
    readme = write_datasheet(path, hand=hand)
    assert readme == tmp_path / "data_samples" / "README.md"
    text = readme.read_text()
    assert "clickdiff-lite make-data --per-train-object 5" in text and "--datasheet-only" in text
    assert "| sphere_small | train | 4 | 1 | 0 | 64 | 20.0% | 0.100 |" in text
    assert "![a few grasps on several objects](synthetic/gallery.png)" in text
    assert "**FAIL**" in text  # 12 grasps are not 3,000: the sheet says so
    png = tmp_path / "data_samples" / "synthetic" / "gallery.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size < 1_500_000
