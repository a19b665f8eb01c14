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
#     images_need_grab: 1
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 00 · A tour of clickdiff_lite
#
# `clickdiff_lite` is a small, CPU-friendly workbook around **ClickDiff** (ACM MM 2024): click points on an
# object, say which finger touches each one, and get MANO hand grasps that touch it there. This notebook checks
# the ground everything else stands on:
#
# 1. the environment (versions, device);
# 2. the **hand model** in use and why (the built-in stand-in unless you point `CLICKDIFF_MANO_DIR` at real MANO);
# 3. the built-in **object library** (a picture);
# 4. the hand posed with a **real GRAB frame** (needs `../shared`, skipped otherwise) and with a **synthetic** pose;
# 5. the same scene in **meshcat** (an interactive 3-D view inline, offline);
# 6. the stand-in's **nail side vs pad side**, which the contact maps and the TGC loss rely on.
#
# Every cell asserts what it shows. Units are metres in the object's frame (centred on its centroid), +Z up.

# %% [markdown]
# ## The course
# This tour is the first of the notebooks; take them in this order (times: all cells at quick size, measured on 2
# CPU cores shared with a training run; * = an estimate):
#
# | # | notebook | what it teaches | time |
# |---|---|---|---|
# | 00 | `00_tour.py` | the ground: the hand model, the object library, GRAB and synthetic grasps, meshcat, the finger pads | ~1 min |
# | 01 | `01_semantic_contact_map.py` | the Semantic Contact Map (paper Eq. 1) from GRAB, a synthetic grasp and clicks; heatmap, BM, GM | ~1 min |
# | 02 | `02_data_and_grasp_synthesis.py` | where the training pairs come from: grasp synthesis, the quality bar, the bundled dataset, GRAB | ~30 s |
# | 03 | `03_semantic_conditional_module.py` | the Semantic Conditional Module, SCM -> contact map (Eq. 2) | ~1 min* |
# | 04 | `04_contact_conditional_module.py` | the Contact Conditional Module, contact map -> MANO grasp (Eq. 3) | ~1 min* |
# | 05 | `05_tactile_guided_constraint.py` | the Tactile-Guided Constraint (Eq. 5): pads, centroids, what it can and cannot do | ~30 s |
# | 06 | `06_training_small_subsets.py` | the training loop on small subsets, both modules chained | ~1 min* |
# | 09 | `09_click_to_scm_demo.py` | the whole method in the click widget: click, pick a finger, Generate, browse | ~1 min* |
# | 10 | `10_evaluation.py` (being written) | what each evaluation number measures: MPJPE, CDev, success rate, penetration | ~2 min* |

# %%
import os
import platform
import re
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import torch
from IPython.display import Image, display

import clickdiff_lite
from clickdiff_lite import paths

t_start, cpu_start = time.perf_counter(), time.process_time()
torch.set_num_threads(1)  # small work; CI machines are shared (raise it on your own machine)
print(f"clickdiff_lite {clickdiff_lite.__version__}, python {platform.python_version()} on {platform.system()} "
      f"{platform.machine()}")
for pkg in ["torch", "numpy", "scipy", "trimesh", "smplx", "matplotlib", "meshcat", "ipywidgets", "anywidget"]:
    print(f"  {pkg:<11} {metadata.version(pkg)}")
device = "cuda" if torch.cuda.is_available() else "cpu"
print("device:", torch.cuda.get_device_name(0) if device == "cuda" else "CPU (no CUDA device; a GPU is optional)")
print("preset:", os.environ.get("CLICKDIFF_PRESET", "(unset: library defaults)"))
print("shared folder (real GRAB subset):", paths.grab_subset_dir() or "absent (fresh clone): GRAB cells skip")
assert sys.version_info >= (3, 10)
assert int(torch.__version__.split(".")[0]) >= 2

# %% [markdown]
# ## 1 · The hand model
# `load_hand()` loads **real MANO** (through `smplx.MANO`, `use_pca=False`, `flat_hand_mean=True`) when
# `CLICKDIFF_MANO_DIR` (or `model_dir=`) names a folder with `MANO_RIGHT.pkl` / `MANO_LEFT.pkl` (licensed, from
# https://mano.is.tue.mpg.de). Without it, it builds once (into the cache folder) and loads the **stand-in**: our own
# hand model written in MANO's pickle layout and loaded by the same unchanged `smplx.MANO` code. Same topology
# (778 vertices, 1538 faces, 16 joints + 5 tips, the same tip vertex ids), MANO-like rest skeleton, but **not MANO**:
# results with it are not MANO results, and every figure says so.
#
# To switch: `export CLICKDIFF_MANO_DIR=/path/to/mano/models` before starting Jupyter (or
# `load_hand(model_dir=...)`), then rerun; this cell then says "real MANO".

# %%
from clickdiff_lite.constants import FINGERS, N_FINGERS, TIP_VERTEX_IDS
from clickdiff_lite.hand import load_hand

hand = load_hand()
if hand.is_standin:
    why = ("CLICKDIFF_MANO_DIR is not set" if paths.mano_dir() is None else
           f"CLICKDIFF_MANO_DIR={paths.mano_dir()} did not hold MANO")
    print(f"hand: built-in STAND-IN (not MANO), because {why}.\n  model file: {hand.model_path}")
else:
    print(f"hand: real MANO from {hand.model_path}")
HAND_TAG = "stand-in hand, not MANO" if hand.is_standin else "MANO hand"
with torch.no_grad():
    out = hand(torch.zeros(1, 61))
print("vertices", tuple(out.vertices.shape), " joints", tuple(out.joints.shape), " faces", hand.faces.shape)
print("tip vertex ids (thumb..pinky):", list(np.asarray(hand.tip_ids)))
length = np.ptp(np.asarray(hand.rest_vertices), axis=0).max()
print(f"hand length at rest (largest extent): {length * 100:.1f} cm")
assert tuple(out.vertices.shape) == (1, 778, 3) and tuple(out.joints.shape) == (1, 21, 3)
assert hand.faces.shape == (1538, 3) and list(np.asarray(hand.tip_ids)) == list(TIP_VERTEX_IDS)
assert np.allclose(out.joints[0, 16:].numpy(), out.vertices[0, list(TIP_VERTEX_IDS)].numpy())  # tips = tip vertices
assert sorted(set(np.asarray(hand.finger_labels).tolist())) == [-1, *range(N_FINGERS)]
assert 0.15 <= length <= 0.22  # an adult hand
assert hand.is_standin == (paths.mano_dir() is None)

# %% [markdown]
# ## 2 · The object library
# Procedural, watertight, real-world sizes (metres), centred on their centroids. Blue objects are the training
# split; orange are the **unseen test** families (mugs, wine glass, frying pan, camera, toothpaste, binoculars:
# the shapes of GRAB's unseen test objects), which never appear in training.

# %%
from clickdiff_lite.objects import list_objects, load_object, object_info, render_gallery

names = list_objects()
families = {object_info(n).family for n in names}
print(f"{len(names)} objects in {len(families)} families; train {len(list_objects('train'))}, "
      f"test {len(list_objects('test'))}")
tmp = Path(tempfile.mkdtemp(prefix="clickdiff-tour-"))
gallery = render_gallery(path=tmp / "gallery.png", dpi=70)
display(Image(filename=str(gallery)))
assert len(names) >= 15 and len(families) >= 8
assert not set(list_objects("train")) & set(list_objects("test"))
mesh = load_object("mug")
assert mesh.is_watertight and np.abs(mesh.centroid).max() < 1e-6
assert 0.07 < mesh.extents[2] < 0.13  # a mug is about 10 cm tall

# %% [markdown]
# ## 3 · The hand on real GRAB grasps
# GRAB's own MANO parameters (the subset the official ClickDiff release ships, in `../shared`) pose the hand; the
# object is posed with its own rotation and translation (`verts @ R + t`). If the hand model is right, the fingers
# are **on** the surface and only a few millimetres **in** it (real hands are soft). Over all 903 training frames:
# the median of the smallest finger-to-surface distance must be <= 3 mm and the median of the deepest
# penetration <= 10 mm (the same check as `tests/test_hand.py`).

# %%
from clickdiff_lite.viz import grasp_figure

grab_root = paths.grab_subset_dir()
if grab_root is None:
    print("SKIPPED: ../shared/data/grab_subset is absent (a fresh clone has no ../shared); this check needs the "
          "real GRAB frames.")
else:
    from clickdiff_lite.data.grab import load_grab_split, load_object_mesh
    from clickdiff_lite.data.grab_check import grab_contact_check

    t0 = time.perf_counter()
    stats = grab_contact_check(hand, grab_root, "train")
    print(stats.summary(), f"({time.perf_counter() - t0:.0f} s)")
    print(f"  median finger-to-surface distance: {stats.median_contact_mm:.2f} mm (bound 3 mm)")
    print(f"  median deepest penetration:        {stats.median_penetration_mm:.2f} mm (bound 10 mm)")
    assert len(stats.contact_mm) == 903
    assert stats.median_contact_mm <= 3.0 and stats.median_penetration_mm <= 10.0

# %% [markdown]
# One frame to look at: the one whose penetration is closest to the median, with a finger on the surface, moved
# into its object's template frame (centroid at the origin).

# %%
if grab_root is not None:
    g = load_grab_split(grab_root, "train")
    ok = np.flatnonzero(stats.contact_mm < 0.5)
    i = int(ok[np.argmin(np.abs(stats.penetration_mm[ok] - stats.median_penetration_mm))])
    obj = load_object_mesh(g.root, g.obj_names[i])
    with torch.no_grad():
        v = hand(torch.as_tensor(g.params[i:i + 1])).vertices[0].double().numpy()
    v_obj = (v - g.obj_transl[i]) @ g.obj_rotmat[i].astype(np.float64).T  # into the object's template frame
    c = obj.centroid
    obj.apply_translation(-c)
    fig = grasp_figure(obj, v_obj - c, hand.faces, finger_labels=hand.finger_labels, views=("front", "side", "top"),
                       title=f"GRAB frame {g.frame_names[i]} ({g.obj_names[i]}): {HAND_TAG}, "
                             f"penetration {stats.penetration_mm[i]:.1f} mm")
    display(fig)
    assert stats.contact_mm[i] < 0.5

# %% [markdown]
# ## 4 · A synthetic grasp
# The bundled training data are synthetic: the hand's 61 parameters are optimised so that chosen fingers' pads
# touch the surface, nothing penetrates, the joints stay in GRAB's ranges and the pose stays near GRAB's grasp
# prior (`clickdiff_lite.data.synthetic`). One grasp of the mug, and its quality numbers:

# %%
from clickdiff_lite.data.synthetic import synthesize_grasps

t0 = time.perf_counter()
syn = synthesize_grasps(mesh, 1, seed=6, hand=hand, batch_size=16, progress=False)
print(syn.report, f"({time.perf_counter() - t0:.0f} s)")
assert len(syn) == 1, "no synthetic grasp passed the quality bar"
touch = [FINGERS[f] for f in np.flatnonzero(syn.touching[0])]
print("touching fingers:", touch, " nearest pad vertex per finger (mm):", syn.finger_distance_mm[0].round(1),
      f" deepest penetration {syn.penetration_mm[0]:.1f} mm")
assert len(touch) >= 2 and syn.penetration_mm[0] <= 5.0
assert (syn.finger_distance_mm[0][syn.touching[0]] <= 2.0 + 1e-3).all()  # within 2 mm (slightly inside counts)

# %% [markdown]
# The grasp drawn (hand coloured by finger).

# %%
with torch.no_grad():
    syn_v = hand(torch.as_tensor(syn.params)).vertices[0].numpy()
fig = grasp_figure(mesh, syn_v, hand.faces, finger_labels=hand.finger_labels,
                   title=f"synthetic grasp of the mug ({HAND_TAG}), touching: {', '.join(touch)}")
display(fig)

# %% [markdown]
# ## 5 · The same scene in meshcat
# `show_grasp` builds a meshcat scene (the viewer is the JavaScript bundled in the `meshcat` Python package, inlined:
# no server, no CDN, works offline). Drag to orbit, scroll to zoom. `scene.to_html(path)` writes the same view as a
# standalone page; `clickdiff-lite demo` writes one of those too.

# %%
from clickdiff_lite.viz import show_grasp

scene = show_grasp(mesh, syn_v, hand.faces, finger_labels=hand.finger_labels)
page = scene.to_html(caption=f"synthetic grasp of the mug ({HAND_TAG})")
print(f"{len(scene)} meshcat commands, {len(page) // 1024} KiB of self-contained HTML")
assert set(scene.paths("set_object")) >= {scene.path("object"), scene.path("hands/0")}
assert not re.search(r"<script[^>]*\bsrc\s*=", page)  # nothing loaded from the network
display(scene)  # Scene._repr_html_: the viewer in an iframe

# %% [markdown]
# ## 6 · Nail side and pad side
# Contact maps and the TGC loss (paper Eq. 5) use the **pads** (the palmar side of the fingertips), so the hand must
# have a recognisable inner and outer side, and the TGC pad vertices (`clickdiff_lite.tgc`, computed from the hand
# model itself) must be on the inner one. Below, the rest hand from the back (nail side, camera at +y) and from the
# palm (pad side, camera at -y), with the pad vertices as dots in full finger colour on the paler fingers: they show
# from the palm and are hidden from the back. The numbers: the share of each finger's pad vertices whose outward
# normal faces the palm (-y). The thumb is rolled about its own axis to oppose the fingers, so its pad faces the
# index finger as much as the palm.

# %%
import trimesh

from clickdiff_lite.tgc import default_pads

rest_v, fl = np.asarray(hand.rest_vertices), np.asarray(hand.finger_labels)
pads = default_pads(hand.side)
normals = trimesh.Trimesh(rest_v, hand.faces, process=False).vertex_normals
palm_dir = np.array([0.0, -1.0, 0.0])  # MANO's canonical frame: fingers toward -x, palm toward -y, thumb at +z
facing = [float(np.mean(normals[pads.sets[f]] @ palm_dir > 0)) for f in range(N_FINGERS)]
print("pad vertices facing the palm:", ", ".join(f"{FINGERS[f]} {facing[f]:.0%}" for f in range(N_FINGERS)))
assert all(facing[f] >= 0.8 for f in range(1, N_FINGERS)), facing  # index..pinky pads face the palm
assert facing[0] >= 0.5, facing  # the thumb's pad: half toward the palm, the rest toward the fingers

# %% [markdown]
# The rest hand from the back and from the palm, the pad vertices as dots.

# %%
pad_pts = rest_v[np.concatenate([pads.sets[f] for f in range(N_FINGERS)])]
pad_f = np.concatenate([np.full(len(pads.sets[f]), f) for f in range(N_FINGERS)])
fig = grasp_figure(pad_pts, rest_v, hand.faces, finger_labels=fl, views=[(0.0, 90.0), (0.0, -90.0)],
                   scm=np.eye(N_FINGERS, dtype=np.float32)[pad_f], point_size=0.0012, panel_size=4.0,
                   title=f"the hand at rest ({HAND_TAG}), TGC pad vertices as dots")
for ax, label in zip(fig.axes, ["nail side (back of the hand, +y)", "pad side (palm, -y)"]):
    ax.set_title(label, fontsize=9)
display(fig)

# %% [markdown]
# The tour's own time (CPU seconds, so a shared machine does not fail it).

# %%
cpu = time.process_time() - cpu_start
print(f"tour finished in {time.perf_counter() - t_start:.0f} s wall, {cpu:.0f} s CPU")
assert cpu < 120  # CPU, not wall time: CI machines are shared
