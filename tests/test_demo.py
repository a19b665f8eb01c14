"""``clickdiff-lite demo`` (clickdiff_lite/demo.py): default clicks, the missing-checkpoint error, the files and
numbers it writes (with a tiny checkpoint trained here in seconds), and, when the bundled checkpoint exists, the
quality of its grasps."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch

from clickdiff_lite.cli import main as cli_main
from clickdiff_lite.demo import FINGER_SPACING, default_clicks, run_demo
from clickdiff_lite.errors import CheckpointError
from clickdiff_lite.hand import load_hand
from clickdiff_lite.metrics import click_deviation
from clickdiff_lite.objects import load_object, sample_points

torch.set_num_threads(1)
N, T = 64, 50


@pytest.fixture(scope="module")
def tiny_checkpoint(hand, tmp_path_factory):
    """semantic_scm.pt + contact.pt trained for 4 steps on toy grasps (a pipeline check, not a usable model)."""
    from _toy_grasps import toy_samples

    from clickdiff_lite.pipeline import export_checkpoint, train_module
    from clickdiff_lite.train import TrainConfig

    root = tmp_path_factory.mktemp("tiny_ckpt")
    samples = toy_samples(hand, s=6, n=N, seed=1)
    for name, module, cond in (("semantic_scm", "semantic", "scm"), ("contact", "contact", "map")):
        cfg = TrainConfig.preset("quick", module=module, condition=cond, n_points=N, batch_size=4, steps=4,
                                 warmup_steps=1, log_every=2, timesteps=T, out_dir=str(root / "runs" / name))
        run = train_module(cfg, samples, hand=hand, progress=False)
        export_checkpoint(run.checkpoint, root / "ckpt" / f"{name}.pt", extra_meta={"command": "tests/test_demo.py"})
    return root / "ckpt"


def test_default_clicks_grip_the_mug_across_its_body():
    mesh = load_object("mug")
    pts, _ = sample_points(mesh, 2048, seed=0)
    clicks = default_clicks(pts)
    assert [c[1] for c in clicks] == ["thumb", "index", "middle"] and all(c[2] == 0.01 for c in clicks)
    p = np.stack([c[0] for c in clicks])
    # each click is an object point
    assert all(np.min(np.linalg.norm(pts - q, axis=1)) < 1e-9 for q in p)
    # the mug's handle sticks out along x: the grip goes across y, thumb opposite the two fingers
    assert np.ptp(pts[:, 0]) > np.ptp(pts[:, 1])
    assert p[0, 1] < 0 < p[1, 1] and p[2, 1] > 0
    width = p[1, 1] - p[0, 1]
    print(f"\ngrip width {width * 1000:.0f} mm, index/middle heights {p[1, 2] * 1000:.0f}/{p[2, 2] * 1000:.0f} mm")
    assert 0.06 < width < 0.10  # across the body (about 8 cm), well within a hand's span
    # index above the thumb's height, middle below it, each within the height band default_clicks searches
    # (its exact point depends on which sampled points fall in the band: trimesh versions sample differently)
    zc = 0.5 * (pts[:, 2].min() + pts[:, 2].max())
    spacing, band = FINGER_SPACING, 0.006
    assert abs(p[0, 2] - zc) < band
    assert abs(p[1, 2] - (zc + spacing)) < band and abs(p[2, 2] - (zc - spacing)) < band
    assert 2 * (spacing - band) < p[1, 2] - p[2, 2] < 2 * (spacing + band)  # index and middle at different heights
    with pytest.raises(Exception, match="N >= 16"):
        default_clicks(pts[:3])


def test_missing_checkpoint_names_the_file_and_the_training_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CLICKDIFF_DATA_SAMPLES", str(tmp_path / "empty"))
    with pytest.raises(CheckpointError) as e:
        run_demo(tmp_path / "out")
    msg = str(e.value)
    assert "semantic_scm.pt" in msg and "contact.pt" in msg and "bash tools/train_bundled.sh synthetic" in msg
    assert str(tmp_path / "empty") in msg
    assert cli_main(["demo", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "train_bundled.sh" in err
    assert not (tmp_path / "out").exists()  # nothing written, no fallback


def test_demo_writes_the_view_the_pictures_and_the_numbers(tiny_checkpoint, hand, tmp_path, capsys):
    out = tmp_path / "demo"
    rc = cli_main(["demo", "--checkpoint", str(tiny_checkpoint), "--out", str(out), "--samples", "2",
                   "--steps", "3", "--seed", "1"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    for name in ("demo.html", "demo.png", "demo_grasps.png", "grasps.npz", "metrics.json"):
        assert (out / name).is_file() and str(out / name) in printed, name
    assert "click deviation" in printed and "penetration" in printed and "contact ratio" in printed
    html = (out / "demo.html").read_text()
    assert not re.search(r"<script[^>]*\bsrc\s*=", html) and "stand-in hand" in html
    assert (out / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / "demo.png").stat().st_size > 20_000
    z = np.load(out / "grasps.npz")
    assert z["mano"].shape == (2, 61) and z["vertices"].shape == (2, 778, 3) and z["scm"].shape == (2048, 5)
    assert list(z["click_fingers"]) == [0, 1, 2]
    rep = json.loads((out / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    # the intersection volume is computed by default (1 mm voxels against the mesh); NaN (None) only for a hand
    # that is mostly inside the object
    pg = rep["per_grasp"]
    assert len(pg["intersection_volume_cm3"]) == 2 and rep["volume_pitch_mm"] == 1.0
    assert all((v is None) == (ins > 20.0) for v, ins in zip(pg["intersection_volume_cm3"], pg["inside_vertices_pct"]))
    assert rep["n_grasps"] == 2 and rep["object"] == "mug" and rep["steps"] == 3
    # the printed click deviation is the distance from each click to its finger's fingertip region
    clicks = [dict(point=p, finger=int(f)) for p, f in zip(z["click_points"], z["click_fingers"])]
    dev = click_deviation(z["vertices"], clicks, hand.scm_labels)
    assert np.allclose(dev.round(2), rep["per_grasp"]["click_deviation_mm"], atol=0.011)
    assert rep["click_deviation_mm"] == pytest.approx(dev.mean(), abs=1e-6)
    # the SCM holds the three clicked fingers only
    assert (z["scm"][:, :3].sum(0) > 0).all() and z["scm"][:, 3:].sum() == 0
    # same seed, same grasps
    again = run_demo(tmp_path / "again", samples=2, seed=1, steps=3, checkpoint=tiny_checkpoint)
    assert np.allclose(again.grasps.mano.numpy(), z["mano"], atol=1e-5)


def test_click_deviation_by_hand(hand):
    with torch.no_grad():
        v = hand(torch.zeros(1, 61)).vertices.numpy()
    tip = v[0, hand.tip_ids[1]]  # the index tip is in the index fingertip region
    d = click_deviation(v, [dict(point=tip + [0, 0, 0.01], finger="index"), (tip, 1)], hand.scm_labels)
    assert d.shape == (1, 2) and d[0, 1] == pytest.approx(0.0, abs=1e-6) and 0 < d[0, 0] <= 10.0 + 1e-4


def _bundled_or_skip():
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    folder = bundled_checkpoint_dir("synthetic")
    if not ((folder / "semantic_scm.pt").is_file() and (folder / "contact.pt").is_file()):
        pytest.skip(f"no bundled checkpoint at {folder} yet (make it with `bash tools/train_bundled.sh synthetic`)")
    return folder


@pytest.fixture(scope="module")
def bundled_demo(tmp_path_factory):
    """The README's main job with the bundled checkpoint, plus the same run from the mirrored clicks (the control:
    each click moved to the other side of the mug, y -> -y)."""
    _bundled_or_skip()
    out = tmp_path_factory.mktemp("bundled_demo")
    r = run_demo(out / "demo", samples=4, seed=0)
    pts = r.grasps.obj_points.numpy()
    mirrored = [(pts[np.argmin(np.linalg.norm(pts - np.asarray(c.point) * [1, -1, 1], axis=1))], c.finger, c.radius)
                for c in r.clicks]
    m = run_demo(out / "mirrored", samples=4, seed=0, clicks=mirrored)
    own = r.report["click_deviation_mm"]
    ctrl = float(click_deviation(m.grasps.vertices.numpy(), r.clicks, load_hand().scm_labels).mean())
    print(f"\nbundled checkpoint on the mug: click deviation {own:.1f} mm (worst click "
          f"{r.report['click_deviation_max_mm']:.1f}); grasps from the mirrored clicks: {ctrl:.1f} mm from these "
          f"clicks; penetration {r.report['penetration_depth_mm']:.1f} mm, contact ratio "
          f"{r.report['contact_ratio_pct']:.0f} %, {r.seconds:.1f} s")
    return r, own, ctrl


#: Bounds on the bundled model's mean click deviation with the demo's default clicks, seed 0 (mm). Measured with
#: the bundled synthetic checkpoint of 2026-12-15 over seeds 0..7 (4 grasps each): 32.6..63.1 mm, and 33.7..67.9 mm
#: for the mirrored clicks' grasps; the GRAB checkpoint gives 14.9..28.7 mm and 81.5..84.0 mm. NEAR_BOUND (the worst
#: synthetic seed + 10 %) only says the grasps are at the clicked object; FOLLOW_BOUND and FOLLOW_RATIO are what a
#: model that follows the clicks meets (the GRAB checkpoint: <= 28.7 mm, own / mirrored <= 0.34).
NEAR_BOUND_MM = 70.0
FOLLOW_BOUND_MM = 30.0
FOLLOW_RATIO = 0.6


def test_bundled_checkpoint_grasps_the_clicked_object(bundled_demo):
    r, own, _ = bundled_demo
    assert r.report["contact_ratio_pct"] >= 75.0
    assert r.report["penetration_depth_mm"] <= 15.0
    assert own <= NEAR_BOUND_MM


def test_bundled_checkpoint_beats_the_mirrored_clicks(bundled_demo):
    _, own, ctrl = bundled_demo
    assert own <= FOLLOW_BOUND_MM and own < FOLLOW_RATIO * ctrl


@pytest.fixture(scope="module")
def click_following():
    """Issue 12's acceptance run: the bundled synthetic checkpoint on the mug, the demo's 3 default clicks, 8 grasps
    for each of seeds 0, 1, 2 with the demo's defaults (best of 4 refined candidates with the strict refinement,
    ``demo.demo_generate_kwargs``, against the mug's SDF grid). Returns per seed (dev (8, 3) mm, inside %)."""
    from clickdiff_lite.demo import default_clicks, demo_generate_kwargs, load_demo_model
    from clickdiff_lite.objects import load_object, sample_points, sdf_grid

    _bundled_or_skip()
    model = load_demo_model()
    mesh = load_object("mug", center=True)
    grid = sdf_grid(mesh)
    runs = []
    for seed in (0, 1, 2):
        pts, nrm = sample_points(mesh, 2048, seed=seed)
        clicks = default_clicks(pts)
        g = model.generate_from_clicks(pts, clicks, 8, normals=nrm, sdf=grid, seed=seed, progress=False,
                                       **demo_generate_kwargs())  # as the demo: the mug's own SDF grid
        with torch.no_grad():
            inside = float((grid.query(g.vertices.float()) < 0).float().mean() * 100.0)
        runs.append((click_deviation(g.vertices, clicks, load_hand().scm_labels), inside))
    return runs


#: Issue 12's bars: mean clicked-finger-to-click distance, each click's mean over grasps, share of hand vertices
#: inside the mug.
FOLLOW_MEAN_MM, FOLLOW_CLICK_MM, INSIDE_PCT = 6.0, 15.0, 2.0


def test_bundled_checkpoint_follows_the_clicks(click_following):
    mean = float(np.mean([d.mean() for d, _ in click_following]))
    worst_click = float(max(d.mean(0).max() for d, _ in click_following))
    print(f"\nmug, 3 clicks, 8 grasps x 3 seeds (demo: best of 4 refined, strict refinement): {mean:.1f} mm mean, "
          f"worst click {worst_click:.1f} mm (2026-12-17, after the refinement's speed-up: 2.5 and 3.6; before it, "
          "the ICP alignment and the mug's SDF grid: 2.8 and 4.6; "
          "the pad-centroid alignment: 2.5 and 3.6; with the point-plane SDF of the points too: 2.0 and 3.4; "
          "2026-12-16, 30 steps: 3.6 and 12.4)")
    assert mean <= FOLLOW_MEAN_MM and worst_click <= FOLLOW_CLICK_MM


def test_bundled_checkpoint_grasps_stay_out_of_the_mug(click_following):
    """Met with the demo's best-of-4 refined candidates and the strict refinement against the mug's SDF grid
    (0.33 %); generate's K = 1 default gives about 4 % (``benchmarks/bench_click_to_grasp.py``): the fingertips on
    the clicks and other finger segments through the 3 mm wall."""
    inside = float(np.mean([i for _, i in click_following]))
    print(f"\n{inside:.2f} % of hand vertices inside the mug (2026-12-17, after the refinement's speed-up: 0.33; "
          "before it, the ICP alignment and the mug's SDF grid: 0.21; the pad-centroid alignment: 0.35; "
          "the point-plane SDF too: 1.60; 2026-12-16, 30-step refinement, strict w_pen 4: 0.81)")
    assert inside <= INSIDE_PCT
