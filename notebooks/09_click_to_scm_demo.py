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
#     images: 2
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 09 · Click to induce a Semantic Contact Map
#
# The paper's promise is in its title: **click** points on an object, say which finger touches each one, and the
# Semantic Contact Map (SCM, `(N, 5)`, 1 = touched, columns thumb..pinky) follows; ClickDiff then generates MANO
# grasps that touch the object there.
#
# The widget below is meshcat's own viewer (inlined from the installed `meshcat` package: no CDN, works offline)
# inside an ipywidget. **Click** on the object to add a contact (a press and release within 4 px; dragging orbits
# the view), choose the finger with the coloured buttons, set the contact radius, **Undo** / **Clear**, then
# **Generate** and browse the grasps with ◀ ▶. Every click goes through `widget.click(point, finger)`, so this
# notebook can drive the widget from Python, which is what the cells after the widget do (and what CI checks).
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
# files. If the bundled checkpoint is missing (a checkout where it has not been trained yet:
# `bash tools/train_bundled.sh synthetic`), Generate falls back, visibly, to a **placeholder** (the rest-pose hand
# rigidly moved so its clicked fingertips sit near the clicks: not a model output). The status line and every
# picture say which one produced the grasps.

# %%
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from clickdiff_lite.constants import FINGERS
from clickdiff_lite.contact import ClickSCM
from clickdiff_lite.demo import default_clicks
from clickdiff_lite.errors import CheckpointError
from clickdiff_lite.hand import load_hand
from clickdiff_lite.objects import load_object, sample_points
from clickdiff_lite.pipeline import widget_generate_fn
from clickdiff_lite.viz import grasp_figure
from clickdiff_lite.viz.widget import PLACEHOLDER_LABEL, ClickWidget, placeholder_generate_fn

torch.set_num_threads(1)  # small work; CI machines are shared (raise it on your own machine)
hand = load_hand()
print("hand:", "built-in stand-in (not MANO)" if hand.is_standin else f"MANO from {hand.model_path}")
mesh = load_object("mug")
points, normals = sample_points(mesh, 2048, seed=0)
print("object: mug,", points.shape, "points, extent (m):", np.ptp(points, axis=0).round(3))
assert points.shape == (2048, 3) and np.abs(points.mean(0)).max() < 0.01  # centred on the centroid

# %% [markdown]
# ## The widget
# `generate_fn(obj_points (N,3), scm (N,5), n_samples, seed) -> Grasps` (`clickdiff_lite.grasps`: `vertices` (S,778,3),
# the hand's faces and labels, a `label`) is pluggable: `clickdiff_lite.pipeline.widget_generate_fn()` loads the
# bundled ClickDiff checkpoint; without one, the placeholder (labelled).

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
# ## Clicking from Python
# Three clicks, like a tripod grasp of the mug's body: the thumb on one side at mid-height, the index finger on
# the other side about 1.2 cm above that height and the middle finger about 1.2 cm below it (each the outermost
# sampled point within 6 mm of its height, so the two are 1.2-3.6 cm apart; `clickdiff_lite.demo.default_clicks`,
# the clicks `clickdiff-lite demo` uses). Run this cell and watch the widget above: the SCM is painted in the
# finger colours.

# %%
clicks = [(p, finger) for p, finger, _ in default_clicks(points)]
for p, finger in clicks:
    assert w.click(p, finger, radius=0.01), w.status
print(w.status)

scm = w.scm
touched = scm.sum(0).astype(int)
print("touched points per finger:", dict(zip(FINGERS, touched.tolist())))
assert scm.shape == (2048, 5) and set(np.unique(scm)) <= {0.0, 1.0}
assert (touched[:3] > 3).all() and touched[3:].sum() == 0  # thumb, index, middle; no ring, no pinky
for (p, finger), f in zip(clicks, range(3)):
    area = points[scm[:, f] > 0]
    assert np.linalg.norm(area - p, axis=1).max() <= 0.01 + 1e-6  # within the 1 cm radius of its click
# the widget's SCM is exactly what ClickSCM gives for the same clicks
ref = ClickSCM(points, normals=normals)
for p, finger in clicks:
    ref.click(p, finger, radius=0.01)
assert np.array_equal(np.asarray(ref.scm), scm)

# %% [markdown]
# Mistakes give a message in the status line, never an exception: a click off the object, a click before any
# object is shown, Generate with no clicks.

# %%
before = w.scm.copy()
assert w.click([0.3, 0.3, 0.3], "ring") is False
print("off the object ->", w.status)
assert w.status_level == "warn" and np.array_equal(w.scm, before)

empty = ClickWidget(generate_fn=generate_fn)
assert empty.click([0, 0, 0], "thumb") is False
print("no object yet  ->", empty.status)
empty.set_object(mesh, obj_points=points, normals=normals)
assert empty.generate() is None
print("no clicks yet  ->", empty.status)
assert "No clicks yet" in empty.status
empty.close()

w.undo()
assert w.scm[:, 2].sum() == 0 and w.scm[:, :2].sum() > 0  # the middle-finger click is gone
w.click(*clicks[2], radius=0.01)
assert np.array_equal(w.scm, scm)

# %% [markdown]
# ## Generate and browse
# The *click deviation* of a grasp: for each click, the distance (mm) from the clicked point to the nearest vertex of
# the clicked finger's fingertip region (its distal segment, `hand.scm_labels`): the click-time analogue of the
# paper's CDev (which averages, over a ground-truth hand's contact vertices, the distance to their object points;
# clicks have no ground-truth hand, so the clicks are the contacts). `clickdiff-lite demo` prints the same number.
#
# **Refinement (beyond the paper).** `ClickDiff.generate` refines each diffusion sample by default: about 80 Adam
# steps on its MANO parameters that pull each clicked finger onto its click (the paper's L_TGC, Eq. 5, plus a
# *touch* term on the fingertip's skin), push the hand out of the object (through the object's signed distance) and
# keep the pose plausible and near the sample (`clickdiff_lite.refine`). The paper's output is the raw sample:
# `grasps.unrefined()`, `generate(..., refine=False)`, and the widget's **raw sample** box. This cell prints both,
# labelled, and a control: grasps generated from the *mirrored* clicks (each click moved to the other side of the
# mug), measured from these clicks. A model that follows the clicks puts its own grasps much closer.

# %%
from clickdiff_lite.metrics import click_deviation

CLICK_BOUND_MM = 20.0  # refined grasps; measured 2026-12-16 with the bundled checkpoint: see the print below
t0 = time.perf_counter()
out = w.generate(n_samples=4, seed=0)
print(w.status, f"({time.perf_counter() - t0:.1f} s)")
assert out is not None and out.vertices.shape == (4, 778, 3) and w.n_grasps == 4
dev = click_deviation(out.vertices, w.clicks, hand.scm_labels)  # (grasps, clicks) mm
print("click deviation (mm), grasp x click (thumb, index, middle):\n", dev.round(1))
assert np.isfinite(dev).all()
assert np.allclose(dev[0] / 1000, w.click_distances(0), atol=1e-6)  # what the status line reports
if TRAINED:
    assert out.label.startswith("ClickDiff") and out.label != PLACEHOLDER_LABEL and out.refined
    raw_dev = click_deviation(out.unrefined().vertices, w.clicks, hand.scm_labels)
    mirrored = ClickSCM(points, normals=normals)  # each click moved to the other side of the mug (y -> -y)
    for p, f in clicks:
        mirrored.click(points[np.argmin(np.linalg.norm(points - p * [1, -1, 1], axis=1))], f, radius=0.01)
    ctrl = generate_fn(points, np.asarray(mirrored.scm), 4, 0, normals=normals)
    dev_ctrl = click_deviation(ctrl.vertices, w.clicks, hand.scm_labels)
    print(f"mean click deviation: raw samples (the paper's output) {raw_dev.mean():.1f} mm; refined (the default, "
          f"beyond the paper) {dev.mean():.1f} mm; grasps of the mirrored clicks {dev_ctrl.mean():.1f} mm")
    assert dev.mean() <= CLICK_BOUND_MM and dev.mean() < 0.5 * dev_ctrl.mean()
else:
    assert out.label == PLACEHOLDER_LABEL and w.status_level == "warn"
    # the placeholder places the rest-pose fingertips on the per-finger SCM centroids in least squares:
    centroids = np.stack([points[scm[:, f] > 0].mean(0) for f in range(3)])
    tip_pos = out.vertices.numpy()[:, np.asarray(hand.tip_ids)[:3]]
    assert np.allclose(np.linalg.norm(tip_pos - centroids, axis=-1).mean(1), out.info["tip_residual_m"], atol=1e-5)

w.next_grasp()
assert w.current == 1 and "Grasp 2 / 4" in w.status
w.prev_grasp()
assert w.current == 0

# %% [markdown]
# ## Without a browser
# The same scene as a PNG (matplotlib) and as a standalone HTML page (meshcat's viewer inlined, opens offline).

# %%
what = (f"grasp 1 of 4 from {out.label}" if TRAINED else "grasp 1 of 4 from the PLACEHOLDER generator") + (
    "; stand-in hand, not MANO" if hand.is_standin else "")
fig = grasp_figure(mesh, scm=scm, obj_points=points, click_points=[p for p, _ in clicks], click_fingers=[0, 1, 2],
                   title=f"clicks -> SCM; {what}", hand_vertices=out.vertices[0].numpy(), hand_faces=out.faces,
                   finger_labels=hand.finger_labels)
with tempfile.TemporaryDirectory() as tmp:
    page = w.to_html(Path(tmp) / "click_demo.html", caption=f"clicks -> SCM; {what}")
    print("HTML export:", page.stat().st_size // 1024, "KiB, no network needed")
    assert not re.search(r"<script[^>]*\bsrc\s*=", page.read_text())  # nothing loaded from anywhere
fig


# %% [markdown]
# ## A gallery: the unseen test objects
# One grasp per unseen test object of the bundled synthetic data, each conditioned on the SCM of that object's first
# test grasp (`clickdiff_lite.pipeline.gallery`): top row the raw diffusion sample (the paper's output), bottom row
# the same sample refined (the default). Judge for yourself whether each is a grasp; what refinement cannot do is
# choose another mode (a hand on the wrong side stays there: `best_of=K` draws K candidates and keeps the lowest
# energy ones).

# %%
if TRAINED:
    from clickdiff_lite.pipeline import gallery
    from clickdiff_lite.viz import gallery_figure

    t0 = time.perf_counter()
    items = gallery(generate_fn.model, "synthetic", "test", n_samples=1, seed=0)
    panels = [dict(obj=m, hand_vertices=(g.unrefined() if raw else g).vertices[0].numpy(), hand_faces=hand.faces,
                   finger_labels=hand.finger_labels, title=name)
              for raw in (True, False) for name, m, _, g in items]
    print(f"{len(items)} objects in {time.perf_counter() - t0:.1f} s")
    assert all(g.refined for *_, g in items)
    gal = gallery_figure(panels, rows=["raw sample (paper)", "refined (default)"],
                         title="unseen test objects, bundled synthetic checkpoint" + (
                             " (stand-in hand, not MANO)" if hand.is_standin else ""))
else:
    from clickdiff_lite.viz import grasp_figure as _gf

    gal = _gf(mesh, title="no trained checkpoint: no gallery (train with `bash tools/train_bundled.sh synthetic`)")
gal
