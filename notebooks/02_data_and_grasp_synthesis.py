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
#     images: 5
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 02 · Data: synthesising grasps, the bundled dataset, and GRAB in the same format
#
# Both ClickDiff modules learn from pairs of an object (N surface points) and a hand grasping it (61 MANO numbers).
# Out of the box the workbook makes its own pairs: it **synthesises grasps** of its procedural objects with its own
# hand by optimisation, keeps only those that pass a quality bar, and bundles ~3,000 of them in
# `data_samples/synthetic/grasps.npz`. With licensed data, GRAB frames are read into **the same sample format**,
# so every later stage runs on either.
#
# This notebook shows (1) the energy a grasp minimises and one optimisation step by step, (2) the quality bar,
# (3) the bundled dataset's statistics and gallery, (4) what one training sample holds, next to a GRAB frame.
#
# *Honest labels:* the hand is the built-in **stand-in** (not MANO) unless `CLICKDIFF_MANO_DIR` points at real
# MANO files; synthetic grasps are optimised, not captured from people.

# %%
import os
import time

import numpy as np
import torch
from IPython.display import Image, display

from clickdiff_lite.constants import FINGERS, N_FINGERS, N_MANO
from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.data.bundle import BUNDLE_SYNTHESIS, FILE_NAME, default_dir
from clickdiff_lite.data.synthetic import synthesize_grasps, touching_fingers_text
from clickdiff_lite.hand import load_hand
from clickdiff_lite.objects import load_object
from clickdiff_lite.paths import grab_dir
from clickdiff_lite.viz import Figure, plot_grasp

# OMP_NUM_THREADS caps the threads when set (a shared machine); else up to 4
torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS") or 0) or max(1, min(4, os.cpu_count() or 1)))
PRESET = os.environ.get("CLICKDIFF_PRESET", "quick")
QUICK = PRESET != "paper"
SIZE = dict(attempts=6, steps=80, n_points=512) if QUICK else dict(attempts=32, steps=160, n_points=2048)
hand = load_hand()
print("preset:", PRESET, SIZE)
print("hand:", "built-in stand-in (not MANO)" if hand.is_standin else f"MANO from {hand.model_path}")

# %% [markdown]
# ## 1 · The energy of a grasp
#
# A batch of attempts is optimised together with Adam (`clickdiff_lite.data.synthetic`). Each attempt starts from
# a seeded **approach**: a surface point with its normal, the palm facing it just outside the object, a half-open
# finger pose from the grasp prior (fitted on GRAB's train+val finger poses), a chosen set of 2–5 **touching
# fingers** (the thumb usually among them) and, for 40 % of attempts, a random hand shape. It then minimises, over
# the global rotation, the translation and 24 PCA coefficients of the finger pose,
#
# $$E = w_c E_{contact} + w_p E_{pen} + w_s E_{self} + w_m E_{prior} + w_l E_{limit}$$
#
# with $\phi$ the object's signed distance (negative inside, mm), $P_f$ the pad vertices of finger $f$:
#
# - **contact**: $\sum_{f \in F} [\mathrm{softmin}_{v \in P_f}\phi(v)]^2 + 0.1\,[\sum_{v\in P_f} w_v\,\mathrm{relu}(\phi(v))]^2$ — the chosen fingers' pads on the surface, laid flat;
# - **penetration**: $\sum_v \mathrm{relu}(-\phi(v)) + \mathrm{relu}(-\phi(v))^2$ over all 778 vertices;
# - **self-collision**: overlap of sphere chains along different fingers' bones (fingers must not cross);
# - **prior**: Mahalanobis distance of the pose coefficients to the mean grasp;
# - **limits**: squared excess beyond per-joint ranges measured on GRAB.
#
# The contact term dominates early (fingers close onto the surface), the penetration weight grows during the run.

# %%
OBJECT = "mug"
mesh = load_object(OBJECT)
t0 = time.perf_counter()
res = synthesize_grasps(mesh, SIZE["attempts"], seed=0, hand=hand, config=BUNDLE_SYNTHESIS, object_name=OBJECT,
                        batch_size=SIZE["attempts"], steps=SIZE["steps"], max_attempts=SIZE["attempts"],
                        trace_every=max(1, SIZE["steps"] // 5), progress=False)
print(res.report)
print(f"{time.perf_counter() - t0:.1f} s for {SIZE['attempts']} attempts of {SIZE['steps']} steps")
steps = res.trace["steps"]
assert len(steps) >= 3 and steps[-1][0] == SIZE["steps"]

# %% [markdown]
# ## 2 · One optimisation, step by step
# The first attempt that passed the quality bar (or attempt 0 when none did), every few steps: the hand closes
# onto the mug while the penetration term pushes it back out. Below, the energy terms of that attempt.

# %%
a = int(res.attempt[0]) if len(res) else 0
snaps = [(s, p[a:a + 1]) for s, p, _ in steps]
with torch.no_grad():
    snap_verts = [hand(p).vertices[0].numpy() for _, p in snaps]
view = (20.0, float(np.degrees(np.arctan2(*snap_verts[-1].mean(0)[[1, 0]]))) + 80.0)
fig = Figure(figsize=(2.6 * len(snaps), 3.0))
for ax, (s, _), v in zip(fig.subplots(1, len(snaps)), snaps, snap_verts):
    plot_grasp(ax, mesh, v, hand.faces, finger_labels=hand.finger_labels, view=view, title=f"step {s}", triad=False)
fig.suptitle(f"attempt {a} on the {OBJECT} ({'kept' if len(res) else 'not kept'}; stand-in hand)"
             if hand.is_standin else f"attempt {a} on the {OBJECT}", fontsize=10)
fig.tight_layout()
fig

# %% [markdown]
# The unweighted energy terms of the same attempt at the traced steps (log scale).

# %%
terms = [(s, t) for s, _, t in steps if t is not None]
fig = Figure(figsize=(7, 3))
ax = fig.subplots()
for name in ("contact", "pen", "self", "prior", "limit"):
    ax.plot([s for s, _ in terms], [float(t[name][a]) + 1e-6 for _, t in terms], marker="o", label=name)
ax.set_yscale("log"), ax.set_xlabel("Adam step"), ax.set_ylabel("energy term (unweighted)"), ax.legend(fontsize=8)
ax.set_title(f"energy terms of attempt {a}", fontsize=10)
fig.tight_layout()
fig

# %% [markdown]
# ## 3 · The quality bar
# After the last step the pose is clamped to the joint limits and every attempt is measured with **exact**
# signed distances (not the optimisation's grid). Kept only if: at least 2 fingers have a pad vertex within 2 mm of
# the surface, no hand vertex is deeper than 5 mm inside, no joint was beyond its limit by more than 0.1 rad, no
# finger crosses another; the bundled dataset also asks for 3+ fingers touching in the SCM's sense (a fingertip
# vertex within 5 mm). Everything else is rejected **and counted** by its first failed criterion.

# %%
rep = res.report
print(f"attempted {rep.attempted}: kept {rep.kept}, surplus {rep.surplus}, rejected {rep.rejected}")
assert rep.attempted == rep.kept + rep.surplus + sum(rep.rejected.values())

# %% [markdown]
# Each kept grasp meets the bar: at least two touching fingers, at most 5 mm deep.

# %%
for i in range(len(res)):
    print(f"grasp {i}: touching {touching_fingers_text(res.touching[i]):<30} penetration {res.penetration_mm[i]:.2f} mm")
    assert res.touching[i].sum() >= 2 and res.penetration_mm[i] <= 5.0

# %% [markdown]
# ## 4 · The bundled dataset
# `clickdiff-lite make-data` synthesises every library object (22 training objects, 7 unseen test objects of other
# shapes), splits 10 % of each training object's grasps off as validation and writes the datasheet
# `data_samples/README.md` — its numbers are recomputed from the file by `clickdiff-lite make-data --datasheet-only`.

# %%
BUNDLE = default_dir() / FILE_NAME
if not BUNDLE.is_file():
    st = None
    print(f"{BUNDLE} is absent: run `clickdiff-lite make-data` to write it; the dataset cells are skipped.")
else:
    from clickdiff_lite.data.datasheet import datasheet_stats

    st = datasheet_stats(BUNDLE, hand=hand)
    sc = st["split_counts"]
    print(f"{st['n']} grasps ({sc['train']} train / {sc['val']} val / {sc['test']} test), "
          f"{len(st['train_objects'])} training + {len(st['test_objects'])} test objects, {st['storage_mb']:.1f} MB")
    print(st["command"])
    for name, ok, value in st["bars"]:
        print(f"  {'pass' if ok else 'FAIL'}  {name}: {value}")
    assert sum(sc.values()) == st["n"]

# %% [markdown]
# Two distributions of the bundle: touching fingers per grasp and the deepest penetration.

# %%
if st is not None:
    key = "scm_fingers_hist" if "scm_fingers_hist" in st else "pad_fingers_hist"
    from clickdiff_lite.data.bundle import read_bundle

    pen = read_bundle(BUNDLE)["penetration_mm"]
    fig = Figure(figsize=(9, 3))
    ax1, ax2 = fig.subplots(1, 2)
    ax1.bar(range(N_FINGERS + 1), st[key], color="#377eb8")
    ax1.set_xlabel("touching fingers per grasp (" + ("SCM" if key.startswith("scm") else "pad") + " sense)")
    ax1.set_ylabel("grasps")
    ax2.hist(pen, bins=40, color="#e41a1c")
    ax2.axvline(np.median(pen), color="k", ls="--", label=f"median {np.median(pen):.2f} mm")
    ax2.set_xlabel("deepest penetration (mm)"), ax2.legend(fontsize=8)
    fig.tight_layout()
    display(fig)

# %% [markdown]
# The bundle's gallery (`make-data` draws it next to the file): one kept grasp per object.

# %%
gallery = BUNDLE.parent / "gallery.png"
if st is not None and gallery.is_file():
    display(Image(filename=str(gallery)))

# %% [markdown]
# ## 5 · One training sample, and a GRAB frame in the same format
# `load_samples(source, split, n_points)` turns grasps into `GraspSamples`: seeded object points and normals, the
# MANO parameters, hand vertices and joints, the contact distance and heatmap, the binary (BM) and Gaussian (GM)
# maps, and the SCM (1 = touched by finger f) — computed once and cached. On the left a synthetic sample, on the
# right a GRAB test frame (when `../shared` or `CLICKDIFF_GRAB_DIR` is there), painted with their SCMs.

# %%
N = SIZE["n_points"]
panels = []
if BUNDLE.is_file():
    syn = load_samples("synthetic", "val", n_points=N, hand=hand)
    i = int((syn.scm.amax(1).sum(1)).argmax())
    panels.append(("synthetic", syn, i))
else:
    print("no bundled dataset: the synthetic sample is skipped")
if grab_dir() is not None:
    grab = load_samples("grab", "test", n_points=N, hand=hand)
    panels.append(("GRAB", grab, 0))
else:
    print("no GRAB folder (../shared/data/grab_subset or CLICKDIFF_GRAB_DIR): the GRAB frame is skipped")

# %% [markdown]
# Both sources hold the same fields with the same shapes.

# %%
for name, s, i in panels:
    shapes = {k: tuple(v.shape) for k, v in s.tensors().items()}
    print(f"{name}: {len(s)} samples of {s.objects[:3]}...; fields {shapes}")
    assert shapes["obj_points"] == (len(s), N, 3) and shapes["scm"] == (len(s), N, N_FINGERS) and shapes["mano"] == (len(s), N_MANO)

# %% [markdown]
# Each sample's SCM seen from where the hand is (hand hidden), then the grasp itself.

# %%
if panels:
    fig = Figure(figsize=(3.4 * 2 * len(panels), 3.8))
    axes = np.atleast_1d(fig.subplots(1, 2 * len(panels)))
    for k, (name, s, i) in enumerate(panels):
        v = s.hand_vertices[i].numpy()
        az = float(np.degrees(np.arctan2(v.mean(0)[1], v.mean(0)[0])))
        touched = ", ".join(FINGERS[f] for f in range(N_FINGERS) if s.scm[i, :, f].any()) or "none"
        # left: the SCM on the object points, seen from where the hand is (hand hidden); right: the grasp
        surface = object_surface(s, i)  # the object's surface behind its N points
        plot_grasp(axes[2 * k], s.obj_points[i].numpy(), scm=s.scm[i].numpy(), view=(20.0, az), triad=False,
                   surface=surface, title=f"{name}: {s.object_names[i]}\nSCM: {touched}")
        plot_grasp(axes[2 * k + 1], s.obj_points[i].numpy(), v, hand.faces, scm=s.scm[i].numpy(), surface=surface,
                   finger_labels=hand.finger_labels, view=(20.0, az + 80.0), triad=False, title="the grasp")
    fig.suptitle("one sample from each source, the same format" + (" (stand-in hand)" if hand.is_standin else ""),
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    display(fig)
