# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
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
# *Honest labels:* the hand is the built-in **stand-in** unless `CLICKDIFF_MANO_DIR` points at real MANO files,
# and until a trained ClickDiff checkpoint is wired into this notebook, **Generate uses a placeholder** (the
# rest-pose hand rigidly moved so its clicked fingertips sit near the clicks: not a model output). The status line
# says which one produced the grasps.

# %%
import re
import tempfile
from pathlib import Path

import numpy as np

from clickdiff_lite.constants import FINGERS
from clickdiff_lite.contact import ClickSCM
from clickdiff_lite.objects import load_object, sample_points
from clickdiff_lite.viz import grasp_figure
from clickdiff_lite.viz.widget import PLACEHOLDER_LABEL, ClickWidget, placeholder_generate_fn

try:  # the hand model (clickdiff_lite.hand) is built in parallel; without it only the SCM part runs
    from clickdiff_lite.hand import load_hand
except ImportError as e:
    hand = None
    print("hand model not available in this checkout, grasp cells are skipped:", e)
else:
    hand = load_hand()
    print("hand:", "built-in stand-in (not MANO)" if hand.is_standin else f"MANO from {hand.model_path}")
mesh = load_object("mug")
points, normals = sample_points(mesh, 2048, seed=0)
print("object: mug,", points.shape, "points, extent (m):", np.ptp(points, axis=0).round(3))
assert points.shape == (2048, 3) and np.abs(points.mean(0)).max() < 0.01  # centred on the centroid

# %% [markdown]
# ## The widget
# `generate_fn(obj_points (N,3), scm (N,5), n_samples, seed) -> dict(vertices (S,778,3), ...)` is pluggable; here
# it is the clearly labelled placeholder.

# %%
# NBVAL_IGNORE_OUTPUT
generate_fn = placeholder_generate_fn(hand) if hand is not None else None
w = ClickWidget(mesh, obj_points=points, normals=normals, generate_fn=generate_fn, n_samples=4)
w

# %% [markdown]
# ## Clicking from Python
# Three clicks, like a tripod grasp of the mug's body: the thumb on one side, index and middle fingers on the
# other. (Run this cell and watch the widget above: the SCM is painted in the finger colours.)


# %%
def surface_point(direction, height):
    """The object point farthest along a horizontal ``direction`` among points near ``height`` (m)."""
    near = np.abs(points[:, 2] - height) < 0.006
    idx = np.flatnonzero(near)
    return points[idx[np.argmax(points[idx, :2] @ np.asarray(direction, float))]]


clicks = [(surface_point([0, -1], 0.0), "thumb"), (surface_point([0, 1], 0.012), "index"),
          (surface_point([0, 1], -0.012), "middle")]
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
# The *click deviation* of a grasp: for each click, the distance (mm) from the clicked point to the nearest
# vertex of the clicked finger's fingertip region (its distal segment, `hand.scm_labels`), the click-time analogue
# of the paper's CDev (which needs a ground-truth hand). With the placeholder only what is true by construction is
# asserted; once a trained model is wired here, this cell asserts a bound on it.

# %%
out = w.generate(n_samples=4, seed=0)
print(w.status)
if hand is None:
    assert out is None and "No model loaded" in w.status
else:
    assert out is not None and out["vertices"].shape == (4, 778, 3)
    assert w.n_grasps == 4 and out.get("label") == PLACEHOLDER_LABEL
    tips = np.asarray(hand.scm_labels)

    def click_deviation(vertices):
        """(K,) mm: each click to the nearest fingertip-region vertex of its finger."""
        return np.array([np.linalg.norm(vertices[tips == FINGERS.index(f)] - p, axis=1).min() * 1000
                         for p, f in clicks])

    dev = np.stack([click_deviation(v) for v in out["vertices"]])
    print("click deviation (mm), grasp x click:\n", dev.round(1))
    assert np.isfinite(dev).all()
    # the placeholder places the rest-pose fingertips on the per-finger SCM centroids in least squares:
    centroids = np.stack([points[scm[:, f] > 0].mean(0) for f in range(3)])
    tip_pos = out["vertices"][:, np.asarray(hand.tip_ids)[:3]]
    assert np.allclose(np.linalg.norm(tip_pos - centroids, axis=-1).mean(1), out["tip_residual_m"], atol=1e-5)

    w.next_sample()
    assert w.current == 1 and "Grasp 2 / 4" in w.status
    w.prev_sample()
    assert w.current == 0

# %% [markdown]
# ## Without a browser
# The same scene as a PNG (matplotlib) and as a standalone HTML page (meshcat's viewer inlined, opens offline).

# %%
hand_args = {} if hand is None else dict(hand_vertices=out["vertices"][0], hand_faces=hand.faces,
                                         finger_labels=hand.finger_labels)
what = "no hand model" if hand is None else "grasp 1 of 4 from the PLACEHOLDER generator" + (
    " (stand-in hand, not MANO)" if hand.is_standin else "")
fig = grasp_figure(mesh, scm=scm, obj_points=points, click_points=[p for p, _ in clicks], click_fingers=[0, 1, 2],
                   title=f"clicks -> SCM; {what}", **hand_args)
with tempfile.TemporaryDirectory() as tmp:
    page = w.to_html(Path(tmp) / "click_demo.html", caption=f"clicks -> SCM; {what}")
    print("HTML export:", page.stat().st_size // 1024, "KiB, no network needed")
    assert not re.search(r"<script[^>]*\bsrc\s*=", page.read_text())  # nothing loaded from anywhere
fig
