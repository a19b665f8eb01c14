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
#     images: 3
#     images_need_grab: 1
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 · Full GRAB and ARCTIC runs: Table 1, the bimanual model and Table 2, the GPU recipe
#
# The paper evaluates ClickDiff twice (Sec. 5): one hand on **GRAB** (Table 1: six unseen test objects, MPJPE,
# CDev, Success Rate) and two hands on **ARCTIC** (Table 2: articulated objects, left / right / both hands, in- and
# out-of-domain objects, MPJPE, MRRPE, CDev, Success Rate). This notebook shows both at the sizes this workbook
# bundles, and how to launch the full runs:
#
# 1. **GRAB** - the bundled GRAB checkpoint's evaluation (`data_samples/checkpoints/grab/eval_test.json`) in the
#    layout of Table 1, beside the paper's numbers; with `../shared` present, grasps generated live on a GRAB test
#    object.
# 2. **Bimanual ClickDiff** (`clickdiff_lite.models.bimanual`) - the same two modules with `hands=2`: the 10-column
#    SCM (right thumb..pinky, left thumb..pinky) -> both hands' contact maps -> both hands' MANO parameters, one
#    122-d diffusion ("synchronized generation of bimanual parameters"); its training curves, pictures of generated
#    two-handed grasps on the articulated objects, beside the ground truth and the **independent-hands baseline**
#    (the one-hand model run for each hand alone), and Table 2's layout from the bundled evaluation.
# 3. **The full runs** (`tools/full_run.sh`, `clickdiff-lite train --preset paper`) and what changes with real
#    MANO, full GRAB and ARCTIC.
#
# *Honest labels:* the hand is the built-in **stand-in** unless `CLICKDIFF_MANO_DIR` points at real MANO; the
# two-handed grasps are **synthetic** (`data_samples/synthetic_bimanual`, made by this workbook on its own
# procedural articulated objects), not ARCTIC captures; the paper's numbers are printed beside ours **not comparable
# one to one**. Cells that need licensed data (GRAB, ARCTIC) skip with a message.

# %%
import json
import time

import numpy as np
import torch
from IPython.display import display

from clickdiff_lite import ClickDiff
from clickdiff_lite.data import load_samples
from clickdiff_lite.evaluate import EvalConfig, EvalReport, PAPER_GRAB
from clickdiff_lite.evaluate_bimanual import (BimanualReport, format_table2, generate_bimanual_for_conditions,
                                              independent_hands_for_conditions)
from clickdiff_lite.hand import load_hand
from clickdiff_lite.models.bimanual import BimanualClickDiff
from clickdiff_lite.models.checkpoint import bundled_checkpoint_dir
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.paths import arctic_dir, grab_subset_dir, mano_dir
from clickdiff_lite.train import load_checkpoint
from clickdiff_lite.viz import Figure, grasp_figure
from clickdiff_lite.viz.bimanual import BimanualPanel, bimanual_figure

PRESET, SIZE, SOURCE = notebook_setup({"quick": dict(per_domain=2), "paper": dict(per_domain=3)}, threads=1)
right_hand, left_hand = load_hand("right"), load_hand("left")
HAND = "stand-in hand, not MANO" if right_hand.is_standin else "MANO"
print("hand:", HAND, "| GRAB subset:", grab_subset_dir(), "| ARCTIC:", arctic_dir(), "| MANO:", mano_dir())

# %% [markdown]
# ## 1 · GRAB: Table 1's layout
# The bundled GRAB checkpoint (trained on the 903 training frames of the GRAB subset the official release ships) was
# evaluated with `clickdiff-lite eval --data grab --split test --json data_samples/checkpoints/grab/eval_test.json`:
# the SCM of each test frame, 4 grasps per condition, DDIM 40, scored against that frame's hand. Per test object,
# beside the paper's "Ours" (Table 1). Success Rate is our reading of the paper's garbled definition,
# |A∩B|/|A| (`clickdiff_lite.metrics.success_rate`; the IoU mode is in the JSON).

# %%
#: The paper's Table 1, "Ours": object -> MPJPE (mm), CDev (mm), Success Rate (%).
PAPER_TABLE1 = {"binoculars": (40.09, 43.42, 75.69), "camera": (29.98, 48.91, 76.29),
                "fryingpan": (45.40, 76.35, 75.73), "mug": (51.53, 53.26, 72.45),
                "toothpaste": (29.34, 46.33, 71.54), "wineglass": (44.26, 46.11, 68.55)}
grab = EvalReport(**json.loads((bundled_checkpoint_dir("grab") / "eval_test.json").read_text()))
rows = {"mean-map": grab.methods["ClickDiff (SCM, dual)"]}  # the dual loop's default (beyond the paper)
rows.update({"Eq. 4": v for k, v in grab.methods.items() if "interleaved" in k})  # the paper's sampler, when scored
ours = rows["mean-map"]
print(f"GRAB test (Table 1 layout), {HAND}; ours = bundled checkpoint, raw samples ({' | '.join(rows)}) | paper = "
      "Table 1 'Ours' (real MANO, full GRAB: not comparable one to one)")
print(f"{'object':<12}" + "".join(f"{f'{m} {k}':>16}" for m in ("MPJPE", "CDev", "SR") for k in (*rows, "paper")))
for name, paper in [*PAPER_TABLE1.items(), ("Average", tuple(PAPER_GRAB[k] for k in ("mpjpe_mm", "cdev_mm",
                                                                                      "sr_precision_pct")))]:
    cells = []
    for j, key in enumerate(("mpjpe_mm", "cdev_mm", "sr_precision_pct")):
        cells += [r[key] if name == "Average" else r["per_object"][name][key] for r in rows.values()] + [paper[j]]
    print(f"{name:<12}" + "".join(f"{v:>16.2f}" for v in cells))
assert set(PAPER_TABLE1) <= set(ours["per_object"])

# %% [markdown]
# Live, on the GRAB subset (needs `../shared/data/grab_subset`): the bundled GRAB checkpoint generates four grasps
# from the SCM of one test frame of an unseen object, scored against that frame (raw diffusion samples, no
# refinement).

# %%
if grab_subset_dir() is None:
    print("skipped: ../shared/data/grab_subset is absent (licensed GRAB frames; a fresh clone has no ../shared)")
else:
    from clickdiff_lite import metrics

    grab_model = ClickDiff.from_pretrained("grab")
    grab_test = load_samples("grab", "test", grab_model.n_points)
    i = grab_test.object_names.index("mug")
    t0 = time.perf_counter()
    g = grab_model.generate(grab_test.obj_points[i], grab_test.scm[i], 4, seed=0, refine=False)
    gt_j, gt_v = grab_test.hand_joints[i:i + 1].expand(4, -1, -1), grab_test.hand_vertices[i:i + 1].expand(4, -1, -1)
    cdev = metrics.cdev(g.vertices, gt_v, grab_test.obj_points[i])
    print(f"mug, test frame {i}: 4 grasps in {time.perf_counter() - t0:.1f} s; MPJPE "
          f"{metrics.mpjpe(g.joints, gt_j):.1f} mm, CDev {cdev:.1f} mm (raw samples)")
    display(grasp_figure(grab_test.obj_points[i].numpy(), g.vertices[0].numpy(), right_hand.faces,
                         scm=grab_test.scm[i].numpy(), finger_labels=right_hand.finger_labels,
                         title=f"GRAB mug (unseen), ClickDiff from the frame's SCM ({HAND})"))

# %% [markdown]
# ## 2 · Bimanual ClickDiff on the articulated objects
# The bundled two-handed checkpoint (`data_samples/checkpoints/synthetic_bimanual`, its README has the exact commands,
# steps and wall times): the Semantic Conditional Module with `hands=2` reads the 10-column SCM and the object's
# N = 600 points (the paper's ARCTIC N) and denoises both contact maps together (two output channels of one
# per-point network); the Contact Conditional Module with `hands=2` denoises the 122 parameters (right 61 | left 61)
# given both maps, trained with L_R on all 122 values and, per hand, L_V and L_TGC through that side's hand model
# (`load_hand("right")`, `load_hand("left")`) with its own finger pads and its five SCM columns.

# %%
model = BimanualClickDiff.from_pretrained()
n_params = {k: sum(p.numel() for p in m.parameters()) for k, m in (("semantic", model.semantic),
                                                                  ("contact", model.contact))}
print("bimanual checkpoint:", model.sources)
print(f"N = {model.n_points}, T = {model.T}; semantic net cond channels {model.semantic.net_config.cond_channels}, "
      f"map channels {model.semantic.net_config.map_channels}; contact net params {model.contact.net_config.n_params}, "
      f"contact channels {model.contact.net_config.contact_channels}; weights {n_params}")
history = {k: load_checkpoint(p)["history"] for k, p in model.sources.items()}
fig = Figure(figsize=(8, 2.6))
for ax, (k, rows) in zip(fig.subplots(1, 2), history.items()):
    ax.plot([r["step"] for r in rows], [r["loss"] for r in rows], lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(f"bimanual {k} module: training loss", fontsize=9)
fig.tight_layout()
fig

# %% [markdown]
# Two-handed grasps generated from the SCM of held-out test grasps: two of training objects (in-domain) and two of
# objects never trained on (out-of-domain, flip phone and scissors). Top row the ground truth, middle the bimanual
# model (one sample, raw), bottom the independent-hands baseline: the bundled **one-hand** checkpoint run for each
# hand alone (right hand from the right SCM columns; left hand = a right hand generated on the object mirrored in x
# from the left SCM columns, mirrored back: the stand-in's left hand is the exact mirror of its right one). Right
# hand red, left hand green.

# %%
test = load_samples("synthetic-bimanual", "test", n_points=model.n_points)
one_hand = ClickDiff.from_pretrained()  # the bundled one-hand synthetic checkpoint
test_one = load_samples("synthetic-bimanual", "test", n_points=one_hand.n_points)
domain = test.meta["domain"]
picks = []
for dom in ("in", "out"):
    seen = []
    for i, name in enumerate(test.object_names):
        if domain[i] == dom and name not in seen and len(seen) < SIZE["per_domain"]:
            seen.append(name)
            picks.append(i)
rows = torch.tensor(picks)
cfg = EvalConfig(n_per_condition=1, seed=0)
t0 = time.perf_counter()
joint_v, _, _ = generate_bimanual_for_conditions(model, test, rows, cfg)
indep_v, _, _ = independent_hands_for_conditions(one_hand, test_one, rows, cfg)
print(f"{len(rows)} conditions, both methods, in {time.perf_counter() - t0:.1f} s")
panels = []
for label, verts in (("ground truth", test.hand_vertices[rows][:, None]), ("bimanual ClickDiff", joint_v),
                     ("independent hands", indep_v)):
    for r, i in enumerate(picks):
        panels.append(BimanualPanel(test.object_names[i], float(test.articulation[i]), verts[r, 0, 0].numpy(),
                                    verts[r, 0, 1].numpy(), f"{label}: {test.object_names[i]} "
                                    f"{np.degrees(float(test.articulation[i])):.0f} deg ({domain[i]})"))
bimanual_figure(panels, columns=len(picks), suptitle=f"two-handed grasps from the test SCMs; right red, left green "
                f"({HAND})")

# %% [markdown]
# Clicks that name their hand (`Click.hand`, "right" or "left") build the 10-column SCM: here a right thumb and index
# at the highest point of the opened box (its lid) and a left thumb at its lowest (the base), on 2048 surface
# points (the model runs on a seeded subset of 600 and the SCM is pooled onto it).

# %%
from clickdiff_lite.contact import CLICK_RADIUS, Click  # noqa: E402
from clickdiff_lite.objects import sample_points  # noqa: E402
from clickdiff_lite.objects.articulated import articulated_object  # noqa: E402

box = articulated_object("box_lid").mesh(np.radians(40))
pts, nrm = sample_points(box, 2048, seed=0)
top, low = int(pts[:, 2].argmax()), int(pts[:, 2].argmin())
clicks = [Click(top, 0, CLICK_RADIUS, tuple(pts[top]), hand="right"), Click(top, 1, CLICK_RADIUS, tuple(pts[top])),
          Click(low, 0, CLICK_RADIUS, tuple(pts[low]), hand="left")]
g2 = model.generate_from_clicks(pts, clicks, 2, normals=nrm, seed=0)
cols = g2.scm.sum(0).int().tolist()
print("SCM points per column (right thumb..pinky | left thumb..pinky):", cols[:5], "|", cols[5:])
print("clicks as applied:", [(c["hand"], c["finger"]) for c in g2.info["clicks"]])
assert cols[0] > 0 and cols[1] > 0 and cols[5] > 0 and sum(cols[6:]) == 0 and sum(cols[2:5]) == 0
print("grasps:", tuple(g2.mano.shape), "| left hand's fingertips nearer the left click than the right hand's:",
      bool((g2.joints[:, 1, 16:].mean(1) - torch.as_tensor(pts[low])).norm(dim=-1).mean()
           < (g2.joints[:, 0, 16:].mean(1) - torch.as_tensor(pts[low])).norm(dim=-1).mean()))

# %% [markdown]
# ### Table 2's layout
# `clickdiff-lite eval --data synthetic-bimanual --split test --json data_samples/checkpoints/synthetic_bimanual/
# eval_test.json` (`clickdiff_lite.evaluate_bimanual`) scores every method against the ground truth of the test
# grasps, per hand and for both, on in-domain and out-of-domain objects; MRRPE (paper Eq. 13) between the left wrist,
# the right wrist and the object's centre. The bundled numbers, with the paper's Table 2 figures ("Ours (SCM)" and
# GraspTTA, the paper's unimanual baseline applied to two hands) beside them:

# %%
table2 = BimanualReport.from_json(bundled_checkpoint_dir("synthetic_bimanual") / "eval_test.json")
print(format_table2(table2))
joint, indep = (table2.methods[m] for m in ("Bimanual ClickDiff (joint)", "Independent hands (one-hand model)"))
for dom in joint:
    j, b = joint[dom]["both"], indep[dom]["both"]
    print(f"{ {'in': 'in-domain', 'out': 'out-of-domain'}[dom]}, both hands: MRRPE l->r {j['mrrpe_lr_mm']:.1f} vs {b['mrrpe_lr_mm']:.1f} mm, "
          f"CDev {j['cdev_mm']:.1f} vs {b['cdev_mm']:.1f} mm (joint vs independent)")

# %% [markdown]
# ## 3 · The full runs
# The same code at the paper's sizes (Sec. 5.1: Adam lr 1e-5, batch 256, 600k steps, T = 1000, N = 2048 for GRAB
# and 600 for ARCTIC), on one GPU or several (PyTorch's `torchrun`, the same global batch), resumable from
# `<run>/last.pt`. `tools/full_run.sh` holds the commands (`bash tools/full_run.sh grab|arctic`, `GPUS=P` for
# torchrun, `SMOKE=1` for the tiny CPU run that CI makes of both):

# %%
script = open(bundled_checkpoint_dir("grab").parents[2] / "tools" / "full_run.sh").read().splitlines()
print("\n".join(line for line in script[1:20] if line.startswith("#")))
print("""
ARCTIC (bimanual, N = 600; CLICKDIFF_ARCTIC_DIR = arctic_data/data with raw_seqs/ and meta/):
  bash tools/full_run.sh arctic     # = these three commands (paper preset), resumable:
  clickdiff-lite train --data arctic --module semantic --condition scm --preset paper --n-points 600 --out runs/arctic/semantic_scm --export CKPT/semantic_scm.pt
  clickdiff-lite train --data arctic --module contact  --condition scm --preset paper --n-points 600 --out runs/arctic/contact --export CKPT/contact.pt
  clickdiff-lite eval --data arctic --checkpoint CKPT --json CKPT/eval_test.json
  (several GPUs: python -m torch.distributed.run --standalone --nproc_per_node=P -m clickdiff_lite.cli train ...)""")

# %% [markdown]
# ### What changes with real MANO, full GRAB and ARCTIC
#
# | | here (bundled) | with the licensed data |
# |---|---|---|
# | hand | built-in stand-in in MANO's file layout (not MANO) | `CLICKDIFF_MANO_DIR` with `MANO_RIGHT.pkl` / `MANO_LEFT.pkl`: the same `smplx.MANO` code path; retrain (a checkpoint warns when the hand kind differs) |
# | GRAB | the 903 + 85 + 178 frames of the official release's subset (`../shared`), quick preset | `CLICKDIFF_GRAB_DIR` (GrabNet-format GRAB): `bash tools/full_run.sh grab`, paper preset; Table 1 from its `eval_test.json` |
# | two hands | 648 synthetic two-handed grasps on nine procedural articulated objects (seven for training), N = 600 | `CLICKDIFF_ARCTIC_DIR`: `load_samples("arctic", ...)` reads ARCTIC's raw sequences (subject split, s10 test), the same bimanual modules and `clickdiff-lite eval --data arctic` |
# | compute | one CPU thread, minutes | one or more GPUs, days (600k steps) |
#
# With ARCTIC present, its test frames load in the same two-handed format (skipped otherwise):

# %%
if arctic_dir() is None:
    print("skipped: CLICKDIFF_ARCTIC_DIR is not set (ARCTIC is licensed: https://arctic.is.tue.mpg.de; point the "
          "variable at arctic_data/data)")
else:
    arctic = load_samples("arctic", "test", n_points=600)
    print(f"ARCTIC test: {len(arctic)} frames of {arctic.objects}, SCM {tuple(arctic.scm.shape)}, "
          f"params {tuple(arctic.mano.shape)}; next: clickdiff-lite eval --data arctic")
