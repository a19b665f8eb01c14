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
#     images: 7
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 10 · Evaluation: what each number measures
#
# `clickdiff-lite eval` (`clickdiff_lite.evaluate.evaluate`) prints one table. Each of its rows is a metric of
# `clickdiff_lite.metrics`, and each generated grasp is scored against the **ground-truth grasp whose SCM it was
# generated from** (paper section 5.1, "Evaluation Metrics"):
#
# | row | unit | better | what it asks | where it comes from |
# |---|---|---|---|---|
# | MPJPE | mm | lower | is the hand *shaped* like the real one? | paper 5.1 (text) |
# | CDev | mm | lower | are the real contact vertices where the real hand touched? | paper 5.1, Eq. 14 |
# | Success Rate, precision / IoU | % | higher | does the hand touch with the same vertices? | paper 5.1 (garbled; two readings) |
# | Penetration depth | mm here, cm in the table | lower | how deep is the deepest vertex inside the object? | GraspTTA / HALO, not in the paper |
# | Hand vertices inside | % | lower | how much of the hand is inside? | ours, not in the paper |
# | Contact ratio | % | higher | does the hand touch the object at all? | GraspTTA (and HALO's variant), not in the paper |
# | Diversity | mm | higher | how different are the grasps generated for one SCM? | ours (HALO's entropy beside it), not in the paper |
#
# The table has a few more rows, variants of these (CDev on mesh vertices, HALO's contact ratio, entropy and
# cluster size: said in the sections) and the intersection volume (see the note after section 7).
#
# For each metric below: what it measures, then a good and a bad grasp of the same object with the value printed
# on each (the bad ones are the ground truth moved, rotated or pushed into the object, so the cause of every
# number is known), and an `assert` that the good one scores better. Then the **calibration rows** (what a
# number means: the ground truth moved 2 / 5 / 10 mm; another real grasp of the same object), and the table
# itself at a small size.
#
# *Honest labels:* the hand is the built-in **stand-in** unless `CLICKDIFF_MANO_DIR` points at real MANO; the
# "ground truth" grasps are **synthetic** grasps from our own generator (the bundled `data_samples/`, test split:
# objects never seen in training), not recorded human grasps.

# %%
import time

import numpy as np
import torch

from clickdiff_lite import metrics
from clickdiff_lite.constants import FINGERS, TAU_CONTACT
from clickdiff_lite.evaluate import ObjectSDFs
from clickdiff_lite.hand import load_hand
from clickdiff_lite.hand.rotations import axis_angle_to_rotmat
from clickdiff_lite.objects import load_object
from clickdiff_lite.pipeline import load_training_samples
from clickdiff_lite.viz import Figure, plot_grasp, view_towards
from clickdiff_lite.viz.figures import view_basis

torch.set_num_threads(1)  # small problems, and the notebooks run next to other jobs
hand = load_hand()
HAND_TXT = "stand-in hand, not MANO" if hand.is_standin else "MANO hand"
test = load_training_samples("synthetic", "test", 2048)  # the metrics' N, as in `clickdiff-lite eval`
sdfs = ObjectSDFs.for_samples("synthetic", "test", test)  # object SDFs (negative inside), as in the eval
print(f"{len(test)} synthetic test grasps of {len(test.objects)} unseen objects: {test.objects} ({HAND_TXT})")

# %% [markdown]
# ## The grasp every example starts from
# One synthetic test grasp of the camera body (the one touching with the most fingers). All "bad" grasps below are
# this hand moved as a rigid body (vertices and joints together), so MANO, the generator and the models play no
# part: only the metric does. The object is painted with the ground truth's SCM (which finger touched where), so
# the pictures show where the real contact was; they look from the side of the "into the object" direction (from
# the hand's contact towards the object's centre), so a push into the object is seen.

# %%
OBJ = "camera"
cam = test.of_object(OBJ)
mesh, sdf = load_object(OBJ), sdfs.grid(OBJ)
O = cam.obj_points[0]  # (2048, 3) object points (the same for every grasp of a synthetic object)
touched = cam.scm.sum(1) > 0  # (S, 5) fingers that touch
g = int(np.lexsort((cam.scm.sum((1, 2)).numpy(), touched.sum(1).numpy()))[-1])
gt_v, gt_j, gt_scm = cam.hand_vertices[g], cam.hand_joints[g], cam.scm[g].numpy()
# "into the object": from the ground truth's contact vertices towards the object's centre
contact = metrics.contact_vertices(gt_v[None], sdf, TAU_CONTACT)[0]
INWARD = O.mean(0) - gt_v[contact].mean(0)
INWARD = INWARD / INWARD.norm()


def side_view(direction):
    """(elevation, azimuth) of a view from the side of ``direction`` (3,): a push along it is seen in the picture."""
    p = torch.linalg.cross(torch.tensor([0.0, 0.0, 1.0]), direction).numpy()
    return (15.0, view_towards(p)[1])


VIEW = side_view(INWARD)
RIGHT, UP, TOWARDS = (torch.as_tensor(x, dtype=torch.float32) for x in view_basis(VIEW))
AWAY = gt_v.mean(0) - O.mean(0)  # "away": from the object's centre towards the hand (the hand wraps the object)
AWAY = AWAY / AWAY.norm()


def moved(shift_m, direction):
    """The ground-truth hand (vertices, joints) translated by ``shift_m`` metres along ``direction`` (3,)."""
    d = shift_m * direction
    return gt_v + d, gt_j + d


def rotated(degrees, axis=TOWARDS):
    """The ground-truth hand rotated by ``degrees`` about its wrist (joint 0), about ``axis`` (default: the view
    direction, so the turn is seen in the picture)."""
    R = torch.as_tensor(axis_angle_to_rotmat(np.radians(degrees) * axis.numpy()), dtype=torch.float32)
    w = gt_j[0]
    return (gt_v - w) @ R.T + w, (gt_j - w) @ R.T + w


def panels(variants, values, title, scm=gt_scm, hand_alpha=0.75, size=3.3, zoom=None):
    """A row of pictures, one per variant: ``variants`` name -> (vertices (778, 3) or (S, 778, 3), ...),
    ``values`` name -> the line printed under the name; ``zoom``: half-width (m) of a window around the ground
    truth's contact (default: the whole scene)."""
    fig = Figure(figsize=(size * len(variants), size + 0.5))
    axes = fig.subplots(1, len(variants), squeeze=False)[0]
    for ax, (name, hv) in zip(axes, variants.items()):
        plot_grasp(ax, mesh, hand_vertices=hv[0].numpy(), hand_faces=hand.faces, scm=scm, obj_points=O.numpy(),
                   finger_labels=hand.finger_labels, hand_alpha=hand_alpha, view=VIEW, title=f"{name}\n{values[name]}")
        if zoom:
            cx, cy = float(gt_v[contact].mean(0) @ RIGHT), float(gt_v[contact].mean(0) @ UP)
            ax.set(xlim=(cx - zoom, cx + zoom), ylim=(cy - zoom, cy + zoom))
    fig.suptitle(f"{title} ({OBJ}; {HAND_TXT}; ground truth = synthetic grasp)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


print(f"ground truth: grasp {g} of {len(cam)} of the {OBJ}; fingers touching:",
      [FINGERS[f] for f in np.flatnonzero(gt_scm.sum(0))], f"| {int(contact.sum())} hand vertices within 3 mm")

# %% [markdown]
# ## 1. MPJPE: the shape of the hand
# **Mean Per-Joint Position Error** (paper 5.1: "the L2 distance between the 21 predicted and ground-truth
# joints for each hand after subtracting its root"): subtract each hand's wrist (joint 0) from its 21 joints
# (16 MANO joints + 5 fingertips), then the mean distance between corresponding joints, in **mm**. Lower is
# better; 0 = the same hand shape and orientation.
#
# Because the wrist is subtracted, **MPJPE does not see where the hand is**: a hand moved 10 mm (or 10 cm) away
# scores 0. It does see a turn about the wrist, and any change of the finger pose.

# %%
var = {"ground truth": (gt_v, gt_j), "moved 10 mm up": moved(0.010, UP), "turned 20° about the wrist": rotated(20)}
mpjpe = {k: metrics.mpjpe(j[None], gt_j[None]) for k, (v, j) in var.items()}
print({k: round(x, 1) for k, x in mpjpe.items()}, "mm")
assert mpjpe["ground truth"] < 1e-3 < mpjpe["turned 20° about the wrist"]  # the good one scores better
assert mpjpe["moved 10 mm up"] < 1e-3  # blind to translation: CDev (next) is not
panels(var, {k: f"MPJPE {x:.1f} mm" for k, x in mpjpe.items()}, "MPJPE: wrist-relative joints")

# %% [markdown]
# ## 2. CDev: is the hand where the real hand touched?
# **Contact Deviation** (paper 5.1, Eq. 14, after ARCTIC): take the ground-truth hand's vertices closer than
# 3 mm to the object, each paired with its nearest object point $o_i$; CDev is the mean distance from the
# *generated* hand's vertex with the same index $\hat h_i$ to that point,
# $\frac{1}{C}\sum_{i=1}^{C} \lVert \hat h_i - o_i \rVert$, in **mm** (lower is better). It only looks at the
# vertices that were in contact, and unlike MPJPE it sees translation: a rigid move of *s* mm gives CDev of about
# *s* mm. Its floor is not 0: the ground truth itself scores the mean distance of its contact pairs (< 3 mm).
# Here the object is its 2048 surface samples (the table's "CDev on surface samples"); the table's "CDev" row
# pairs with the object's mesh vertices instead, the paper's / ARCTIC's setting.

# %%
var = {"ground truth": (gt_v, gt_j), "moved 2 mm up": moved(0.002, UP), "moved 10 mm up": moved(0.010, UP)}
cdev = {k: metrics.cdev(v[None], gt_v[None], O) for k, (v, j) in var.items()}
print({k: round(x, 1) for k, x in cdev.items()}, "mm")
assert cdev["ground truth"] < cdev["moved 2 mm up"] < cdev["moved 10 mm up"]  # the good one scores better
assert cdev["ground truth"] < TAU_CONTACT * 1000 and abs(cdev["moved 10 mm up"] - 10) < 3  # floor < 3 mm; ~ the shift
panels(var, {k: f"CDev {x:.1f} mm" for k, x in cdev.items()}, "CDev: contact vertices vs the real contact points",
       zoom=0.045)

# %% [markdown]
# ## 3. Success Rate: the same contact vertices, two readings
# The paper's sentence (5.1) is garbled ("the ratio of the size of the union of ... A ... to the size of ... B
# ..., relative to the size of set A"). With A = the generated hand's vertices in contact (inside the object or
# within 3 mm, by the object SDF) and B = the same set of the ground-truth hand, `metrics.success_rate` offers
# two readings, in **%** (higher is better):
#
# - `mode="precision"` (the table's default, our reading): $|A \cap B| / |A|$: how much of the generated contact
#   lies where the real hand touched. A hand that touches *less* (a subset of B) still scores 100 %.
# - `mode="iou"`: $|A \cap B| / |A \cup B|$: it also penalises the real contact the hand missed.
#
# In the pictures the hand is see-through and its contact vertices are dots: green = in both A and B, red = A
# only (touching where the real hand did not), blue = B only (missed). Dots are drawn on top, also those behind
# the object.

# %%
var = {"ground truth": (gt_v, gt_j), "pulled back 2 mm": moved(-0.002, INWARD), "pushed in 5 mm": moved(0.005, INWARD)}
sr = {k: (metrics.success_rate(v[None], gt_v[None], sdf, mode="precision"),
          metrics.success_rate(v[None], gt_v[None], sdf, mode="iou")) for k, (v, j) in var.items()}
print({k: tuple(round(x) for x in s) for k, s in sr.items()}, "(precision %, IoU %)")
assert sr["ground truth"] == (100.0, 100.0) and all(x < 100 for x in sr["pushed in 5 mm"])  # good beats bad
assert sr["pulled back 2 mm"][0] > sr["pulled back 2 mm"][1]  # touching less: precision forgives, IoU does not
fig = panels(var, {k: f"SR precision {p:.0f} %, IoU {i:.0f} %" for k, (p, i) in sr.items()},
             "Success Rate: contact vertices A (generated) vs B (ground truth)", hand_alpha=0.3, zoom=0.05)
P2 = torch.stack([RIGHT, UP], 1)  # (3, 2): the pictures' projection
B = metrics.contact_vertices(gt_v[None], sdf, TAU_CONTACT)[0]
for ax, (v, j) in zip(fig.axes, var.values()):
    A = metrics.contact_vertices(v[None], sdf, TAU_CONTACT)[0]
    for sel, color, label in ((A & B, "#2ca02c", "A ∩ B"), (A & ~B, "#d62728", "A only"),
                              (B & ~A, "#1f77b4", "B only (missed)")):
        xy = (v[sel] @ P2).numpy()
        ax.scatter(xy[:, 0], xy[:, 1], s=4, color=color, zorder=4, label=f"{label}: {int(sel.sum())}")
    ax.legend(fontsize=7, loc="upper left", markerscale=2, frameon=False)
fig

# %% [markdown]
# ## 4. Penetration depth: the deepest vertex
# `metrics.penetration_depth`: the depth of the deepest hand vertex inside the object, $\max(0, -\min_v
# \phi(v))$ with $\phi$ the object's signed distance (negative inside), in **mm** (lower is better; 0 = no
# vertex inside). Not a metric of the ClickDiff paper (GraspTTA and most grasp papers report it): without it a
# grasp can score well on CDev and Success Rate by sinking into the object. `metrics.penetration_depth` returns
# mm; the table prints the same number in cm, the unit of the grasp-generation papers.

# %%
var = {"ground truth": (gt_v, gt_j), "pushed in 5 mm": moved(0.005, INWARD), "pushed in 10 mm": moved(0.010, INWARD)}
pen = {k: metrics.penetration_depth(v[None], sdf) for k, (v, j) in var.items()}
print({k: round(x, 1) for k, x in pen.items()}, "mm")
assert pen["ground truth"] < pen["pushed in 5 mm"] < pen["pushed in 10 mm"]  # the good one scores better
panels(var, {k: f"penetration {x:.1f} mm" for k, x in pen.items()}, "Penetration depth: deepest vertex inside",
       zoom=0.045)

# %% [markdown]
# ## 5. Hand vertices inside the object: how much of the hand
# The table's "Hand vertices inside the object (%)": the share of the 778 hand vertices with $\phi(v) < 0$, in
# **%** (lower is better; ours, not in the paper). Depth looks at one vertex, this at all of them; it matters on
# **thin walls**: a vertex can never be deeper than half the wall, so a hand pushed right through the wall of a
# mug keeps a small depth. Here the mug (a synthetic test grasp of it, pushed 2 cm towards the mug's centre,
# through the wall into the cup) beside the camera above.

# %%
mug = test.of_object("mug")
mug_mesh, mug_sdf = load_object("mug"), sdfs.grid("mug")
mv, mo = mug.hand_vertices[0], mug.obj_points[0]
mug_in = mo.mean(0) - mv[metrics.contact_vertices(mv[None], mug_sdf, TAU_CONTACT)[0]].mean(0)
mug_in = mug_in / mug_in.norm()
cases = {("mug", "ground truth"): (mug_mesh, mug_sdf, mv, mo, mug.scm[0]),
         ("mug", "pushed in 20 mm"): (mug_mesh, mug_sdf, mv + 0.020 * mug_in, mo, mug.scm[0]),
         ("camera", "ground truth"): (mesh, sdf, gt_v, O, cam.scm[g]),
         ("camera", "pushed in 20 mm"): (mesh, sdf, moved(0.020, INWARD)[0], O, cam.scm[g])}
inside = {k: (metrics.contact_vertices(v[None], s, 0.0).double().mean().item() * 100,  # phi < 0: inside
              metrics.penetration_depth(v[None], s)) for k, (m, s, v, o, c) in cases.items()}
for k, (share, depth) in inside.items():
    print(f"{k[0]:7s} {k[1]:16s} inside {share:5.1f} %   depth {depth:5.1f} mm")
for obj in ("mug", "camera"):
    assert inside[(obj, "ground truth")][0] < inside[(obj, "pushed in 20 mm")][0]  # the good one scores better
assert inside[("mug", "pushed in 20 mm")][1] < 6 < inside[("camera", "pushed in 20 mm")][1]  # thin wall: small depth
fig = Figure(figsize=(13, 3.8))
for ax, ((obj, name), (m, s, v, o, c)) in zip(fig.subplots(1, 4), cases.items()):
    view = side_view(mug_in) if obj == "mug" else VIEW
    plot_grasp(ax, m, hand_vertices=v.numpy(), hand_faces=hand.faces, scm=c.numpy(), obj_points=o.numpy(),
               finger_labels=hand.finger_labels, hand_alpha=0.6, view=view,
               title=f"{obj}, {name}\ninside {inside[(obj, name)][0]:.1f} %, depth {inside[(obj, name)][1]:.1f} mm")
fig.suptitle(f"Share of hand vertices inside vs depth: the mug's wall is thin ({HAND_TXT})", fontsize=10)
fig.tight_layout(rect=(0, 0, 1, 0.93))
fig

# %% [markdown]
# ## 6. Contact ratio: does it touch at all?
# `metrics.contact_ratio` (GraspTTA): the **%** of grasps with at least one hand vertex inside the object or
# within 5 mm of it (higher is better). Per grasp it is yes or no; the table averages it over all generated
# grasps. It is a weak test: one vertex near the object is enough (this hand wraps the camera: moved 2 cm away
# from it, a finger is still within 5 mm), and a hand *through* the object passes. The table also has HALO /
# ContactGen's variant, "penetrating": a vertex *inside* the object (`metrics.contact_vertices(..., tau=0)`).

# %%
var = {"ground truth": (gt_v, gt_j), "moved 3 cm away": moved(0.030, AWAY), "pushed in 10 mm": moved(0.010, INWARD)}
ratio = {k: metrics.contact_ratio(v[None], sdf) for k, (v, j) in var.items()}
halo = {k: metrics.contact_vertices(v[None], sdf, 0.0).any(1).double().mean().item() * 100 for k, (v, j) in var.items()}
print({k: x for k, x in ratio.items()}, "% | penetrating (HALO):", halo, "%")
assert ratio["ground truth"] == 100.0 > ratio["moved 3 cm away"]  # the good one scores better
assert ratio["pushed in 10 mm"] == 100.0  # blind to penetration: that is what the two rows above are for
panels(var, {k: f"contact ratio {x:.0f} % (HALO {halo[k]:.0f} %)" for k, x in ratio.items()},
       "Contact ratio: any vertex within 5 mm")

# %% [markdown]
# ## 7. Diversity: how different are the grasps of one SCM?
# `metrics.diversity` (the table's row): for the grasps generated for one condition, the mean over all pairs of
# the mean distance between their 21 joints, in the object frame (no wrist subtraction: where the hand is
# matters), in **mm**; the table averages it over the conditions. Higher = more varied, which is good only next to
# the accuracy rows: random hands in the air are very diverse. Not in the ClickDiff paper. The table also has
# HALO / ContactGen's numbers (`mode="entropy"`: k-means with 20 clusters on the joints in the hand's own frame,
# the entropy of the cluster sizes in nats; `mode="cluster_size"`, cm), pooled over all generated grasps: they
# need many more grasps than clusters to mean anything (4 grasps here: printed, not trusted).
#
# Good: four different real grasps of the camera. Bad ("mode collapse"): the same grasp four times, each moved
# 2 mm in a random direction.

# %%
gen = torch.Generator().manual_seed(0)
others = [i for i in range(len(cam)) if i != g][:: max(1, (len(cam) - 1) // 3)][:3]
varied_v, varied_j = cam.hand_vertices[[g, *others]], cam.hand_joints[[g, *others]]
d = torch.randn(4, 1, 3, generator=gen)
d = 0.002 * d / d.norm(dim=-1, keepdim=True)
same_v, same_j = gt_v[None] + d, gt_j[None] + d
sets = {"four different real grasps": (varied_v, varied_j), "one grasp, 4 x (moved 2 mm)": (same_v, same_j)}
div = {k: metrics.diversity(j) for k, (v, j) in sets.items()}
ent = {k: metrics.diversity(j, mode="entropy") for k, (v, j) in sets.items()}
print({k: round(x, 1) for k, x in div.items()}, "mm | HALO entropy (nats):", {k: round(x, 2) for k, x in ent.items()})
assert div["four different real grasps"] > 10 * div["one grasp, 4 x (moved 2 mm)"]  # the good one scores better
fig = Figure(figsize=(7, 3.8))
for ax, (name, (v, j)) in zip(fig.subplots(1, 2), sets.items()):
    plot_grasp(ax, mesh, hand_vertices=v.numpy(), hand_faces=hand.faces, finger_labels=hand.finger_labels,
               hand_alpha=0.55, view=VIEW, title=f"{name}\ndiversity {div[name]:.1f} mm")
fig.suptitle(f"Diversity: mean pairwise joint distance ({OBJ}; {HAND_TXT})", fontsize=10)
fig.tight_layout(rect=(0, 0, 1, 0.92))
fig

# %% [markdown]
# Two more functions of `clickdiff_lite.metrics` are not rows of the table: `mrrpe` (paper Eq. 13, the
# relative-root error, which the paper reports only on ARCTIC, between two hands and the object) and
# `click_deviation` (the demo's number: how far each click is from its finger's tip region).
# Intersection volume (cm³, now a row) and simulation displacement (`EvalConfig(simulate=True)`, `clickdiff-lite eval --full`) come from issue 13 and are not explained here.
#
# ## 8. Calibration: placing a number
# `evaluate.calibration_rows` scores known grasps like generated ones: the ground truth moved 2 / 5 / 10 mm (one
# random direction per grasp, seeded), and **another real grasp of the same object** (the next test grasp of that
# object): a grasp that is right for the object but not for this SCM. Beside them the ground truth itself, the
# data's own level. `evaluate.calibration_report` scores them like generated grasps (`python -m
# clickdiff_lite.evaluate calibration` prints the same); here on 5 test grasps per object (35 conditions).

# %%
from clickdiff_lite.evaluate import EvalConfig, calibration_report, format_table  # noqa: E402

cal = calibration_report("synthetic", "test", cfg=EvalConfig(max_per_object=5))
print(format_table(cal))
c = {k.split(" (")[0]: v for k, v in cal.methods.items()}
assert c["Ground truth"]["cdev_samples_mm"] < c["Ground truth moved 2 mm"]["cdev_samples_mm"] < \
    c["Ground truth moved 5 mm"]["cdev_samples_mm"] < c["Ground truth moved 10 mm"]["cdev_samples_mm"] < \
    c["Another real grasp of the same object"]["cdev_samples_mm"]
assert c["Ground truth moved 10 mm"]["mpjpe_mm"] < 1e-3 < c["Another real grasp of the same object"]["mpjpe_mm"]

# %% [markdown]
# How to read it: a generated grasp with CDev near 10 mm is as close to the real contact as the real hand moved
# by a centimetre; one near the "another real grasp" column touches the object plausibly but not where the SCM
# asked.
# MPJPE is 0 for every moved hand (it is wrist-relative) and large for another grasp, which has another shape.
# Success Rate falls fast with small moves (3 mm is the contact tolerance), IoU faster than precision. The
# penetration, volume and inside rows of the ground truth are the data's own level (synthetic grasps touch
# slightly inside); HALO's entropy there is that of the real grasps themselves (ln 20 = 3.00 at most).

# %% [markdown]
# ## 9. The table: `clickdiff-lite eval` at a small size
# The same function the command line runs, with the bundled checkpoints on the bundled synthetic test split, at a
# small size: 1 ground-truth grasp per test object (7 conditions), 2 generated grasps per condition, no
# diagnostic rows and no calibration rows (they are above, on more grasps). The command line equivalent:
#
# ```bash
# clickdiff-lite eval --data synthetic --split test --max-per-object 1 --n-per-condition 2 --no-diagnostics --no-calibration
# ```

# %%
from clickdiff_lite.evaluate import evaluate  # noqa: E402

t0 = time.perf_counter()
cfg = EvalConfig(n_per_condition=2, max_per_object=1, diagnostics=False, calibration=False)
report = evaluate("synthetic", "test", cfg=cfg, progress=False)
print(format_table(report))
print(f"\n({time.perf_counter() - t0:.0f} s)")
assert {"mpjpe_mm", "cdev_mm", "sr_precision_pct", "sr_iou_pct", "inside_pct", "contact_ratio_pct",
        "diversity_mm"} <= set(report.methods["ClickDiff (SCM, dual)"])
assert report.methods["ClickDiff (SCM, dual)"]["n_grasps"] == 2 * len(test.objects)

# %% [markdown]
# How to read it (a column per method, a row per metric): the columns without a suffix (**ClickDiff (SCM,
# dual)**, and the baseline trained without any contact condition) are the paper's protocol: raw diffusion
# samples scored against the grasp whose SCM conditioned them; only these compare with the paper's Table 1, and
# not one to one (stand-in hand, synthetic data, 14 grasps here, so a few mm either way is noise). The
# **"+ refinement (beyond the paper)"** columns are the same samples after `clickdiff_lite.refine` (a rigid fit of
# the hand onto the SCM, then TGC + touch + penetration + a pose prior, Adam): our addition, not ClickDiff. Place each number on the calibration table
# above, and read the penetration, volume and inside rows beside CDev and Success Rate, never alone. The full-size table (30 conditions per object, 4 grasps each, with the
# diagnostic and calibration rows) is bundled in `data_samples/checkpoints/synthetic/eval_test.json`.
#
# ## What these metrics cannot tell
# - **None of them says the grasp would hold.** A hand can touch the right vertices without penetrating and still
#   drop the object: that needs a physics test (the simulation displacement of issue 13).
# - **They compare with one ground truth.** An SCM allows many good grasps; MPJPE and CDev punish every grasp
#   that is not *this* one (the "another real grasp" column is a good grasp that scores badly).
# - **Each one has a blind spot**, shown above: MPJPE ignores where the hand is, precision-mode Success Rate
#   forgives missing contact, depth stops at half a thin wall, contact ratio passes a hand through the object,
#   diversity rewards randomness. Read them together.
