# ---
# jupyter:
#   jupytext:
#     notebook_metadata_filter: clickdiff
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   clickdiff:
#     images: 4
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 09 · Click to induce a Semantic Contact Map
#
# The paper's promise is in its title: **click** points on an object, say which finger touches each one, and the
# Semantic Contact Map (SCM, `(N, 5)`, 1 = touched, one column per finger in `clickdiff_lite.constants.FINGERS`
# order) follows; ClickDiff then generates MANO grasps that touch the object there.
#
# The widget below is meshcat's own viewer (inlined from the installed `meshcat` package: no CDN, works offline)
# inside an ipywidget. **Click** on the object to add a contact (a press and release within 4 px; dragging orbits
# the view), choose the finger with the coloured buttons, set the contact radius, **Undo** / **Clear**, then
# **Generate** and browse the grasps with ◀ ▶. Every click goes through `widget.click(point, finger)`, so this
# notebook drives the widget from Python, which is what the cells after the widget do (and what CI checks).
# A wrong click is answered by a message in the status line, never an exception (`tests/test_demo_errors.py`
# shows each message).
#
# Frames and units: metres in the object's frame (centred on its centroid), **+Z up** in the viewer and in the
# PNG figures alike.
#
# **Generate** runs ClickDiff's Dual Generation Framework (paper Eq. 4: the Semantic Conditional Module samples a
# contact map from the SCM while the Contact Conditional Module samples MANO grasps from it) with the **bundled
# checkpoint** (`data_samples/checkpoints/synthetic`, trained on the bundled synthetic grasps; the mug is an unseen
# test object: no mug is in its training data).
#
# *Honest labels:* the hand is the built-in **stand-in** (not MANO) unless `CLICKDIFF_MANO_DIR` points at real MANO
# files. Without the bundled checkpoint (`bash tools/train_bundled.sh synthetic` trains it), Generate falls back,
# visibly, to a **placeholder** (the rest-pose hand rigidly moved so its clicked fingertips sit near the clicks: not
# a model output). The status line and every picture say which one produced the grasps.

# %%
import json
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from clickdiff_lite.constants import FINGERS, N_FINGERS
from clickdiff_lite.contact import ClickSCM
from clickdiff_lite.demo import default_clicks, demo_generate_kwargs
from clickdiff_lite.errors import CheckpointError
from clickdiff_lite.hand import load_hand
from clickdiff_lite.metrics import click_deviation
from clickdiff_lite.objects import load_object, sample_points, sdf_grid
from clickdiff_lite.pipeline import widget_generate_fn
from clickdiff_lite.viz import gallery_figure, grasp_figure
from clickdiff_lite.viz.widget import PLACEHOLDER_LABEL, ClickWidget, placeholder_generate_fn

torch.set_num_threads(1)  # small work; CI machines are shared (raise it on your own machine)
hand = load_hand()
HAND = "stand-in hand, not MANO" if hand.is_standin else "MANO"
print("hand:", "built-in stand-in (not MANO)" if hand.is_standin else f"MANO from {hand.model_path}")

# %% [markdown]
# ## The object
# The mug, its surface sampled at 2,048 points with their normals (the points the SCM lives on).

# %%
mesh = load_object("mug")
points, normals = sample_points(mesh, 2048, seed=0)
print("object: mug,", points.shape, "points, extent (m):", np.ptp(points, axis=0).round(3))
assert points.shape == (2048, 3) and np.abs(points.mean(0)).max() < 0.01  # centred on the centroid

# %% [markdown]
# ## The widget
# `generate_fn(obj_points (N,3), scm (N,5), n_samples, seed) -> Grasps` (`clickdiff_lite.grasps`: `vertices` (S,778,3),
# the hand's faces and labels, a `label`) is pluggable: `clickdiff_lite.pipeline.widget_generate_fn()` loads the
# bundled ClickDiff checkpoint and chooses its grasps as `clickdiff-lite demo` does (4 refined candidates per grasp,
# the lowest-energy ones kept: see "Choosing a better posture" below; `widget_generate_fn(best_of=1)` for
# `ClickDiff.generate`'s faster one sample per grasp); without one, the placeholder (labelled).

# %%
# NBVAL_IGNORE_OUTPUT
try:
    generate_fn = widget_generate_fn()
    TRAINED = True
    print(f"Generate: {generate_fn.label}, {generate_fn.model.sources['semantic']} + "
          f"{generate_fn.model.sources['contact']}")
except CheckpointError as e:
    generate_fn = placeholder_generate_fn(hand)
    TRAINED = False
    print(f"NO TRAINED CHECKPOINT: Generate uses the PLACEHOLDER (not a model output).\n  {e}")
w = ClickWidget(mesh, obj_points=points, normals=normals, generate_fn=generate_fn, n_samples=4)
w

# %% [markdown]
# ## Clicks
# Three clicks, like a tripod grasp of the mug's body: the thumb on one side at mid-height, the index finger on
# the other side about 1.2 cm above that height and the middle finger about 1.2 cm below it
# (`clickdiff_lite.demo.default_clicks`, the clicks `clickdiff-lite demo` uses), each touching the points within
# 1 cm of it. Run this cell and watch the widget above: the SCM is painted in the finger colours.

# %%
clicks = [(p, finger) for p, finger, _ in default_clicks(points)]
for p, finger in clicks:
    assert w.click(p, finger, radius=0.01), w.status
print(w.status)

# %% [markdown]
# The SCM the clicks made: one column per finger, the clicked fingers' columns hold the points around their
# clicks, the other fingers' columns are empty.

# %%
scm = w.scm
touched = scm.sum(0).astype(int)
clicked = [FINGERS.index(finger) for _, finger in clicks]
print("touched points per finger:", dict(zip(FINGERS, touched.tolist())))
assert scm.shape == (2048, N_FINGERS) and set(np.unique(scm)) <= {0.0, 1.0}
assert all(touched[f] > 3 for f in clicked) and touched[[f for f in range(N_FINGERS) if f not in clicked]].sum() == 0
for (p, _), f in zip(clicks, clicked):
    assert np.linalg.norm(points[scm[:, f] > 0] - p, axis=1).max() <= 0.01 + 1e-6  # within 1 cm of its click

# %% [markdown]
# The widget builds its SCM with `clickdiff_lite.contact.ClickSCM`, the library's click-to-SCM traversal: the same
# clicks give the same map without any widget.

# %%
ref = ClickSCM(points, normals=normals)
for p, finger in clicks:
    ref.click(p, finger, radius=0.01)
assert np.array_equal(np.asarray(ref.scm), scm)
print("ClickSCM(points).click(...) x 3 == widget.scm:", True)

# %% [markdown]
# ## Generate
# The same as pressing **Generate**: 4 grasps for the SCM, drawn in the widget above (seed 0).

# %%
t0 = time.perf_counter()
out = w.generate(n_samples=4, seed=0)
print(w.status, f"({time.perf_counter() - t0:.1f} s)")
assert out is not None and out.vertices.shape == (4, 778, 3) and w.n_grasps == 4
if TRAINED:
    assert out.label.startswith("ClickDiff") and out.label != PLACEHOLDER_LABEL and out.refined
else:
    assert out.label == PLACEHOLDER_LABEL and w.status_level == "warn"

# %% [markdown]
# ## Do the grasps touch the clicks?
# The *click deviation* of a grasp: for each click, the distance (mm) from the clicked point to the nearest vertex of
# the clicked finger's fingertip region (its distal segment, `hand.scm_labels`): the click-time analogue of the
# paper's CDev (which averages, over a ground-truth hand's contact vertices, the distance to their object points;
# clicks have no ground-truth hand, so the clicks are the contacts). `clickdiff-lite demo` prints the same number.
#
# The demo's bars (issue 12): on average over the grasps, the clicked fingers are at most **6 mm** from their clicks,
# and no click is farther than **15 mm** from its finger.

# %%
FOLLOW_MEAN_MM, FOLLOW_CLICK_MM = 6.0, 15.0  # issue 12's demo bars (refined default output)
dev = click_deviation(out.vertices, w.clicks, hand.scm_labels)  # (grasps, clicks) mm
per_click = dev.mean(0)
print("click deviation (mm), grasp x click", tuple(FINGERS[f] for f in clicked), ":\n", dev.round(1))
print(f"mean {dev.mean():.1f} mm (bar {FOLLOW_MEAN_MM:.0f}); per click, mean over the grasps: "
      + ", ".join(f"{FINGERS[f]} {d:.1f}" for f, d in zip(clicked, per_click)) + f" mm (bar {FOLLOW_CLICK_MM:.0f})")
assert np.isfinite(dev).all()
assert np.allclose(dev[0] / 1000, w.click_distances(0), atol=1e-6)  # what the status line reports
if TRAINED:
    assert dev.mean() <= FOLLOW_MEAN_MM and per_click.max() <= FOLLOW_CLICK_MM

# %% [markdown]
# A control: grasps generated from the *mirrored* clicks (each click moved to the other side of the mug, y -> -y),
# measured from these clicks. Grasps that follow their clicks are far from clicks they were not given.

# %%
if TRAINED:
    mirrored = ClickSCM(points, normals=normals)
    for p, finger in clicks:
        mirrored.click(points[np.argmin(np.linalg.norm(points - p * [1, -1, 1], axis=1))], finger, radius=0.01)
    ctrl = generate_fn(points, np.asarray(mirrored.scm), 4, 0, normals=normals)
    dev_ctrl = click_deviation(ctrl.vertices, w.clicks, hand.scm_labels)
    print(f"mean click deviation: grasps of these clicks {dev.mean():.1f} mm; grasps of the mirrored clicks "
          f"{dev_ctrl.mean():.1f} mm")
    assert dev.mean() < dev_ctrl.mean()
else:
    print("placeholder generator: no control (it places the fingertips on the clicks by construction)")

# %% [markdown]
# ## Refinement: beyond the paper
# `ClickDiff.generate` refines each diffusion sample by default: it first turns and moves the whole hand so that
# the clicked fingers' tips best cover their clicks (a rigid fit, `refine.rigid_align`), then takes 14
# Adam steps on its MANO parameters that pull each clicked finger onto its click (the paper's L_TGC, Eq. 5, plus a
# *touch* term on the fingertip's skin and a *cover* term that lays the fingertip over its whole SCM patch), push
# the hand out of the object (through the mesh's signed distance grid, and its deepest vertex on its own) and keep
# the pose plausible and near the sample (`clickdiff_lite.refine`). **The raw diffusion sample** is `grasps.unrefined()`,
# `generate(..., refine=False)`, and the widget's **raw sample** box (the paper's exact sampler, the interleaved
# loop of Eq. 4, is `generate(..., mode="interleaved")`; the default feeds the contact chain the semantic module's
# one-step mean map, `clickdiff_lite.models.dual`). The two, per click and in a picture.
#
# What refinement alone does not fix: it moves the fingertips onto the clicks, not the hand into a better posture;
# with one sample per grasp the hand tends to come over the mug's rim and parts of the fingers pass through the
# thin wall (about 4 % of the hand's vertices inside the mug). That is why the widget draws several candidates and
# keeps the best (next section).

# %%
if TRAINED:
    raw = out.unrefined()
    raw_dev = click_deviation(raw.vertices, w.clicks, hand.scm_labels)
    header = "  ".join(f"{FINGERS[f]:>7}" for f in clicked)
    print(f"mean click deviation over the 4 grasps (mm)   {header}     all")
    for name, d in (("raw diffusion sample (no refinement)", raw_dev),
                    ("refined (the widget's: best of 4, strict)", dev)):
        print(f"{name:<44} " + "  ".join(f"{v:7.1f}" for v in d.mean(0)) + f"  {d.mean():6.1f}")
    compare = gallery_figure(
        [dict(obj=mesh, hand_vertices=g.vertices[0].numpy(), hand_faces=hand.faces, finger_labels=hand.finger_labels,
              scm=scm, obj_points=points, click_points=[p for p, _ in clicks], click_fingers=clicked,
              title=f"{label}: {d[0].mean():.1f} mm")
         for label, g, d in (("raw sample", raw, raw_dev), ("refined (best of 4)", out, dev))],
        title=f"refinement: beyond the paper (grasp 1; mean click deviation; {HAND})")
else:
    compare = grasp_figure(mesh, title="placeholder generator: no raw sample to compare (no trained checkpoint)")
compare

# %% [markdown]
# ## Choosing a better posture: best of 4 (beyond the paper)
# The widget, like `clickdiff-lite demo`, generates 4 candidates per grasp, refines every one with a firmer penetration term
# (`RefineConfig.strict()`: the skin kept 1.5 mm off the surface, 80 steps) and keeps the lowest-energy ones
# (`generate(best_of=4, rank="refined", ...)`, `clickdiff_lite.demo.demo_generate_kwargs`). Over 8 grasps x 3 seeds
# that is 2.8 mm from the clicks and 0.2 % of the hand inside the mug (`tests/test_demo.py`), for about 6x the time
# of one refined sample (`benchmarks/bench_click_to_grasp.py`: 1.05 s against 0.16 s). Against `ClickDiff.generate`'s
# own default (one refined sample per grasp), the same clicks, the same seed:

# %%
if TRAINED:
    best = out  # the widget's grasps: generate(..., **demo_generate_kwargs())
    assert best.info["best_of"] == demo_generate_kwargs()["best_of"] and best.info["rank"] == "refined"
    grid = sdf_grid(mesh)  # the mug's signed distance: the refinement's penetration term (as the widget passes it)
    one = generate_fn.model.generate(points, scm, 4, seed=0, sdf=grid)  # one refined sample per grasp
    with torch.no_grad():
        inside = {name: float((grid.query(g.vertices.float()) < 0).float().mean() * 100)
                  for name, g in (("one sample (default)", one), ("best of 4, strict", best))}
    one_dev = click_deviation(one.vertices, w.clicks, hand.scm_labels)
    for name, g, d in (("one sample (default)", one, one_dev), ("best of 4, strict", best, dev)):
        print(f"{name:<22} {d.mean():5.1f} mm from the clicks, {inside[name]:4.1f} % of the hand inside the mug")
    assert inside["best of 4, strict"] < inside["one sample (default)"]
    chosen = gallery_figure(
        [dict(obj=mesh, hand_vertices=g.vertices[0].numpy(), hand_faces=hand.faces, finger_labels=hand.finger_labels,
              scm=scm, obj_points=points, click_points=[p for p, _ in clicks], click_fingers=clicked,
              title=f"{name}: {inside[name]:.1f} % inside")
         for name, g in (("one sample (default)", one), ("best of 4, strict", best))],
        title=f"grasp 1, one sample vs the best of 4 (beyond the paper; {HAND})")
else:
    chosen = grasp_figure(mesh, title="placeholder generator: no candidates to choose from (no trained checkpoint)")
chosen

# %% [markdown]
# ## Browse
# ◀ ▶ in the widget; from Python `next_grasp()` / `prev_grasp()` / `show_grasp(i)`.

# %%
w.next_grasp()
assert w.current == 1 and "Grasp 2 / 4" in w.status
print(w.status)
w.prev_grasp()
assert w.current == 0

# %% [markdown]
# ## Save
# The scene as a PNG (matplotlib: `fig.savefig(path)`) and as a standalone HTML page (meshcat's viewer inlined,
# opens offline, `widget.to_html(path)`).

# %%
what = (f"grasp 1 of 4 from {out.label}" if TRAINED else "grasp 1 of 4 from the PLACEHOLDER generator") + f"; {HAND}"
fig = grasp_figure(mesh, scm=scm, obj_points=points, click_points=[p for p, _ in clicks], click_fingers=clicked,
                   title=f"clicks -> SCM; {what}", hand_vertices=out.vertices[0].numpy(), hand_faces=out.faces,
                   finger_labels=hand.finger_labels)
with tempfile.TemporaryDirectory() as tmp:
    png = Path(tmp) / "click_demo.png"
    fig.savefig(png)
    page = w.to_html(Path(tmp) / "click_demo.html", caption=f"clicks -> SCM; {what}")
    print(f"PNG {png.stat().st_size // 1024} KiB; HTML {page.stat().st_size // 1024} KiB, no network needed")
    assert not re.search(r"<script[^>]*\bsrc\s*=", page.read_text())  # nothing loaded from anywhere
fig

# %% [markdown]
# ## Keep the grasp and the clicks
# The file row under the viewer. **Save grasp** writes the grasp shown with `Grasps.save(folder)`: `grasps.npz`
# (MANO params (S, 61) with their layout written in the file, vertices, joints, contact map, SCM), the hand as
# `hand_0.obj` and `hand_0.ply` (object frame, metres: any mesh tool opens them), the object as `object.ply` and
# `grasps.json` with the grasp's metrics (click deviation, penetration against the object's signed distance) and
# the clicks. **Save clicks** writes the clicks as JSON (`clickdiff_lite.io.save_clicks`: the object's name, or its
# mesh file and SHA-256, and each click's point, finger, hand and radius) with the SCM beside them
# (`clicks.scm.npz`); **Load clicks** reads them back, and so do `clickdiff-lite demo --clicks FILE` and
# `clickdiff-lite sample --clicks FILE`. The box on the left holds the file name; from Python, pass the path.

# %%
from clickdiff_lite.grasps import Grasps
from clickdiff_lite.io import load_clicks

with tempfile.TemporaryDirectory() as tmp:
    files = w.save_grasp(Path(tmp) / "mug_grasp")  # the grasp shown (grasp 1)
    print(w.status)
    print("files:", ", ".join(sorted(p.name for p in files.values())))
    kept = Grasps.load(files["npz"])
    assert torch.equal(kept.vertices, w.shown_grasps.vertices[:1]) and torch.equal(kept.mano, w.shown_grasps.mano[:1])
    print("Grasps.load(grasps.npz): the same vertices and MANO params, bit for bit; layout:",
          str(np.load(files["npz"])["mano_layout"]).split(" | ")[0], "| ...")

    saved = w.save_clicks(Path(tmp) / "mug_clicks.json")
    back = load_clicks(saved)
    assert back.clicks == w.clicks and back.object == "mug" and np.array_equal(back.scm, w.scm)
    doc = json.loads(saved.read_text())
    print(f"{saved.name}: object {doc['object']}, {len(doc['clicks'])} clicks, the first {doc['clicks'][0]}; "
          f"SCM in {doc['scm_file']}")
    w.clear()
    assert w.load_clicks(saved) and np.array_equal(w.scm, scm)  # the same clicks, the same SCM
    print(w.status)

# %% [markdown]
# ## A gallery: the unseen test objects
# One grasp per unseen test object of the bundled synthetic data, each conditioned on the SCM of that object's first
# test grasp (`clickdiff_lite.pipeline.gallery`): top row the raw diffusion sample (no refinement), bottom row
# the same sample refined (the default). Judge for yourself whether each is a grasp; what refinement cannot do is
# choose another mode (a hand on the wrong side stays there: `best_of=K` draws K candidates and keeps the lowest
# energy ones).

# %%
if TRAINED:
    from clickdiff_lite.pipeline import gallery

    t0 = time.perf_counter()
    items = gallery(generate_fn.model, "synthetic", "test", n_samples=1, seed=0)
    panels = [dict(obj=m, hand_vertices=(g.unrefined() if raw else g).vertices[0].numpy(), hand_faces=hand.faces,
                   finger_labels=hand.finger_labels, title=name)
              for raw in (True, False) for name, m, _, g in items]
    print(f"{len(items)} objects in {time.perf_counter() - t0:.1f} s")
    assert all(g.refined for *_, g in items)
    gal = gallery_figure(panels, rows=["raw sample", "refined (default)"],
                         title=f"unseen test objects, bundled synthetic checkpoint ({HAND})")
else:
    gal = grasp_figure(mesh, title="no trained checkpoint: no gallery "
                                   "(train with `bash tools/train_bundled.sh synthetic`)")
gal
