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
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 05 · The Tactile-Guided Constraint
#
# The Contact Conditional Module is trained with three losses; the third, the **Tactile-Guided Constraint**
# (paper section 4.3, Eq. 5), ties the generated hand to the Semantic Contact Map:
#
# $$L_{TGC} = \sum_{(i, f):\ SCM_{i,f} = 1} \lVert O_i - H_f \rVert_2$$
#
# where `O_i` are the object points the SCM marks for finger `f` and `H_f` is that finger's **touch centroid**:
# the weighted mean of a predefined set of *pad vertices* on the inner (palmar) surface of the finger's distal
# and middle segments, weights falling with distance to the pad centre. We normalise by the number of touched
# pairs (the paper sums them), so `L_TGC` reads as a mean distance in metres.
#
# This notebook draws the pads and centroids, then runs a small optimisation that moves a hand onto clicked
# points with `L_TGC` plus a penetration penalty only (no pose prior, no data), to show what the constraint does
# and what it cannot do alone.
#
# *Honest labels:* the hand is the built-in **stand-in** unless `CLICKDIFF_MANO_DIR` points at real MANO; the
# "ground truth" grasp below is a **synthetic** grasp from our own generator, not a recorded human grasp.

# %%
import os
import time

import numpy as np
import torch

from clickdiff_lite import contact, metrics, tgc
from clickdiff_lite.constants import FINGERS, HAND_POSE, N_FINGERS, TIP_VERTEX_IDS
from clickdiff_lite.hand import load_grasp_prior, load_hand
from clickdiff_lite.objects import load_object, sample_points, sdf_grid
from clickdiff_lite.viz import Figure, plot_grasp, show_grasp

torch.set_num_threads(1)  # small problems, and the notebooks run next to other jobs
QUICK = os.environ.get("CLICKDIFF_PRESET", "quick") == "quick"
hand = load_hand()
HAND_TXT = "stand-in hand, not MANO" if hand.is_standin else "MANO hand"
pads = tgc.compute_pads(hand)
print("hand:", HAND_TXT, "| pads built in:", pads.info["reference_pose"])
print("pad vertices per finger:", dict(zip(FINGERS, [len(s) for s in pads.sets])))
assert pads.ids.shape[0] == N_FINGERS and torch.allclose(pads.weights.sum(1), torch.ones(N_FINGERS))
assert all(len(s) >= 10 for s in pads.sets)

# %% [markdown]
# ## 1. Pads and touch centroids
# Pad vertices (object-point markers here) coloured by finger, brighter where the weight is larger; the large
# markers are the centroids `H_f`. Left: the rest pose (flat hand) seen from the palm; right: the curled pose the
# pads are computed in (the mean grasp pose of the GRAB pose prior).

# %%
def pad_points(vertices):
    """Pad vertices (K, 3), one-hot finger (K, N_FINGERS) and weights (K, N_FINGERS) of one posed hand (778, 3)."""
    ids = np.concatenate(pads.sets)
    fing = np.concatenate([np.full(len(s), f) for f, s in enumerate(pads.sets)])
    w = np.concatenate([pads.weights[f, : len(s)].numpy() for f, s in enumerate(pads.sets)])
    onehot = np.eye(N_FINGERS, dtype=np.float32)[fing]
    return vertices[ids], onehot, onehot * (w / w.max())[:, None]


# %% [markdown]
# The touch centroids `H_f` of two poses: the rest pose and the mean grasp pose of the prior. Each centroid lies
# within 3 cm of its finger's tip vertex.

# %%
prior = load_grasp_prior()
params = torch.zeros(2, 61)
params[1, HAND_POSE] = torch.as_tensor(prior.mean, dtype=torch.float32)
with torch.no_grad():
    posed = hand(params)
H = tgc.finger_centroids(posed.vertices, pads)  # (2, 5, 3)
tips = posed.vertices[:, list(TIP_VERTEX_IDS)]
print("centroid to fingertip vertex (mm), rest / curled:\n", ((H - tips).norm(dim=-1) * 1000).numpy().round(1))
assert H.shape == (2, 5, 3) and float((H - tips).norm(dim=-1).max()) < 0.03
n = tgc.vertex_normals(posed.vertices[0], hand.faces)[np.concatenate(pads.sets)].mean(0).numpy().astype(float)
palm_view = (float(np.degrees(np.arcsin(n[2] / np.linalg.norm(n)))), float(np.degrees(np.arctan2(n[1], n[0]))))

# %% [markdown]
# The pads and centroids of both poses drawn on the hand (the rest pose seen from the palm).

# %%
fig = Figure(figsize=(9, 4.4))
axes = fig.subplots(1, 2)
for ax, k, view, title in ((axes[0], 0, palm_view, "rest pose, palm side"),
                           (axes[1], 1, (20, -60), "curled (prior mean) pose")):
    v = posed.vertices[k].numpy()
    pp, onehot, w = pad_points(v)
    plot_grasp(ax, pp, hand_vertices=v, hand_faces=hand.faces, scm=onehot, weights=w, hand_alpha=0.25,
               point_size=0.0012, click_points=H[k].numpy(), click_fingers=range(N_FINGERS), view=view, title=title)
fig.suptitle(f"TGC pads (weights: brighter = larger) and touch centroids ({HAND_TXT})", fontsize=10)
fig.tight_layout()
fig

# %% [markdown]
# The curled pose in meshcat (drag to orbit).

# %%
# NBVAL_IGNORE_OUTPUT
pp, onehot, w = pad_points(posed.vertices[1].numpy())
show_grasp(pp, hand_vertices=posed.vertices[1].numpy(), hand_faces=hand.faces, scm=onehot, weights=w,
           finger_labels=hand.finger_labels, opacity=0.5, click_points=H[1].numpy(), click_fingers=range(N_FINGERS))

# %% [markdown]
# ## 2. A target from clicks
# Object: the library water bottle. The "ground truth" is a synthetic grasp of it (our generator, seeded; the
# passing grasp whose SCM has the most fingers). Its SCM gives one click per touching finger (at the finger's
# contact centroid, radius covering the finger's touched points, as in notebook 01), and **the click SCM** is
# the target of the optimisation. The ground-truth hand is used only to score the result (CDev, MPJPE).

# %%
from clickdiff_lite.data.synthetic import synthesize_grasps

mesh = load_object("bottle_water")
sdf = sdf_grid(mesh, resolution=128)  # object SDF, negative inside (cached on disk)
points, normals = sample_points(mesh, 2048, seed=0)
P = torch.from_numpy(points)[None]  # (1, 2048, 3)
t0 = time.perf_counter()
res = synthesize_grasps(mesh, n=4, seed=1, hand=hand, batch_size=8, steps=100 if QUICK else 160, progress=False)
print(res.report, f"({time.perf_counter() - t0:.0f} s)")
with torch.no_grad():
    gts = hand(torch.as_tensor(res.params))
scms = contact.semantic_contact_map(P, gts.vertices, hand.scm_labels)  # (K, 2048, 5)
j = int(np.lexsort((scms.sum((1, 2)).numpy(), (scms.sum(1) > 0).sum(1).numpy()))[-1])
gt_params = torch.as_tensor(res.params[j:j + 1])
gt_v, gt_j = gts.vertices[j:j + 1], gts.joints[j:j + 1]
gt_scm = scms[j].numpy()
print("ground-truth SCM, touching fingers:", [FINGERS[f] for f in np.flatnonzero(gt_scm.sum(0) > 0)])

# %% [markdown]
# One click per touching finger of the ground truth gives the click SCM, the optimisation's target.

# %%
clicker = contact.ClickSCM(points, normals)
for loc, f in contact.clicks_from_scm(gt_scm, points):
    i = clicker.snap(loc)[0]
    clicker.click(i, f, radius=clicker.radius_covering(i, int(gt_scm[:, f].sum())))
target = clicker.scm[None]  # (1, 2048, 5)
print(clicker)
iou = contact.per_finger_iou(target[0], gt_scm)
print("click SCM vs the ground-truth SCM, per-finger IoU:", {FINGERS[f]: round(float(v), 2) for f, v in enumerate(iou)
                                                             if np.isfinite(v)})
assert target.shape == (1, 2048, 5) and (target.sum(1) > 0).sum() >= 3
assert np.array_equal(target[0].sum(0).numpy() > 0, gt_scm.sum(0) > 0)

# %% [markdown]
# ## 3. Moving a hand onto the clicks
# Start: the flat rest-pose hand with the ground truth's orientation, pulled 6 cm away from the object. Adam on
# all 48 pose parameters and the translation (betas fixed at 0), 300 steps (step size 0.01 decaying to 0.001),
# two objectives:
#
# - **TGC only**: `L_TGC(hand(theta), O, SCM_click)`;
# - **TGC + penetration**: `L_TGC + w(t) * sum_v relu(-phi(v))` with `phi` the object SDF and `w` ramped from 0 to
#   0.1 over the run (the fingers first reach, then get pushed out).
#
# Nothing else: no pose prior, no joint limits, no data.

# %%
init = torch.zeros(1, 61)
init[:, :3] = gt_params[:, :3]
init[:, 48:51] = gt_params[:, 48:51] + 0.06 * gt_j[0, 0] / gt_j[0, 0].norm()
STEPS = 300


# %% [markdown]
# `fit(w_pen)`: the optimisation loop, one objective for both runs (`w_pen = 0` is TGC only).

# %%
def fit(w_pen: float, steps: int = STEPS, lr: float = 0.01):
    """Adam on (global orient, finger pose, translation); returns final params and per-step (L_TGC, pen) in mm."""
    q = init[:, :51].clone().requires_grad_(True)  # orient (3) | finger pose (45) | translation (3)
    betas = init[:, 51:]  # fixed
    opt = torch.optim.Adam([q], lr=lr)
    trace = []
    for s in range(steps):
        for g in opt.param_groups:  # linear decay to 10 %: the end of the run settles
            g["lr"] = lr * (1.0 - 0.9 * s / steps)
        out = hand(torch.cat([q, betas], 1))
        l_tgc = tgc.tgc_loss(out.vertices, P, target, pads)
        pen = torch.relu(-sdf.query(out.vertices)).sum()
        loss = l_tgc + w_pen * (s / steps) * pen
        opt.zero_grad()
        loss.backward()
        opt.step()
        trace.append((float(l_tgc.detach()) * 1000, float(pen.detach()) * 1000))
    return torch.cat([q.detach(), betas], 1), np.asarray(trace)


# %% [markdown]
# Run both objectives from the same start.

# %%
t0 = time.perf_counter()
p_tgc, tr_tgc = fit(0.0)
p_pen, tr_pen = fit(0.1)
print(f"two fits of {STEPS} steps: {time.perf_counter() - t0:.1f} s")


# %% [markdown]
# `score(p)`: the numbers of one hand: its own `L_TGC`, CDev and MPJPE against the ground truth, penetration, and
# how far its joints leave the ranges seen in GRAB.

# %%
def score(p):
    """The numbers of one hand (1, 61) against the target SCM and the ground-truth grasp."""
    with torch.no_grad():
        out = hand(p)
    pose = p[0, HAND_POSE].numpy()
    excess = np.maximum(pose - prior.upper, 0) + np.maximum(prior.lower - pose, 0)
    return {
        "L_TGC (mm)": float(tgc.tgc_loss(out.vertices, P, target, pads)) * 1000,
        "CDev vs GT (mm)": metrics.cdev(out.vertices, gt_v, P),
        "penetration (mm)": metrics.penetration_depth(out.vertices, sdf),
        "MPJPE vs GT (mm)": metrics.mpjpe(out.joints, gt_j),
        "joint axes outside GRAB range": int((excess > 0).sum()),
        "largest excess (deg)": float(np.degrees(excess.max())),
    }, out.vertices[0].numpy()


# %% [markdown]
# The table: the start pose, both fits and the ground-truth hand.

# %%
rows = {"start": score(init), "TGC only": score(p_tgc), "TGC + penetration": score(p_pen),
        "ground truth": score(gt_params)}
print(f"{'':32s}" + "".join(f"{k:>19s}" for k in rows))
for key in rows["start"][0]:
    print(f"{key:32s}" + "".join(f"{r[0][key]:19.1f}" for r in rows.values()))
s0, s1, s2, sg = (r[0] for r in rows.values())

# %% [markdown]
# What the table must show: both fits pull the fingers onto the clicks; only the penalty keeps the hand outside;
# neither recovers the real pose.

# %%
assert s1["L_TGC (mm)"] < 0.25 * s0["L_TGC (mm)"] and s2["L_TGC (mm)"] < 0.25 * s0["L_TGC (mm)"]  # it pulls
assert s2["CDev vs GT (mm)"] < 0.25 * s0["CDev vs GT (mm)"]  # ... onto where the real hand touched
assert s1["penetration (mm)"] > 5 and s2["penetration (mm)"] < 2  # alone it goes through the object
assert s2["MPJPE vs GT (mm)"] > 5  # the pose is not the real grasp's: the constraint fixes 5 points, not a hand
assert s2["L_TGC (mm)"] < sg["L_TGC (mm)"]  # it beats the real hand on its own loss: the loss is not the grasp

# %% [markdown]
# The loss curves: `L_TGC` drops within ~100 steps; with the penalty, penetration rises while the fingers reach
# and is pushed back as the weight ramps up.

# %%
fig = Figure(figsize=(9, 3))
ax1, ax2 = fig.subplots(1, 2)
ax1.plot(tr_tgc[:, 0], label="TGC only")
ax1.plot(tr_pen[:, 0], label="TGC + penetration")
ax1.axhline(sg["L_TGC (mm)"], color="grey", ls=":", label="ground-truth hand")
ax1.set(xlabel="step", ylabel="L_TGC (mm)", yscale="log")
ax2.plot(tr_tgc[:, 1], label="TGC only")
ax2.plot(tr_pen[:, 1], label="TGC + penetration")
ax2.set(xlabel="step", ylabel="sum of depths inside (mm)", yscale="symlog")
ax1.legend(fontsize=8)
fig.tight_layout()
fig

# %% [markdown]
# Before and after (the click SCM painted on the bottle, hands coloured by finger).

# %%
fig = Figure(figsize=(13, 3.8))
axes = fig.subplots(1, 4)
view = (15, float(np.degrees(np.arctan2(*(points[target[0].numpy().sum(1) > 0].mean(0)[[1, 0]])))))
for ax, (name, (_, v)) in zip(axes, rows.items()):
    plot_grasp(ax, mesh, hand_vertices=v, hand_faces=hand.faces, scm=target[0].numpy(), obj_points=points,
               finger_labels=hand.finger_labels, hand_alpha=0.55, view=view, title=name)
fig.suptitle(f"L_TGC moves a hand onto clicked points (bottle; {HAND_TXT}; GT = synthetic grasp)", fontsize=10)
fig.tight_layout()
fig

# %% [markdown]
# The "TGC + penetration" hand in meshcat (drag to orbit).

# %%
# NBVAL_IGNORE_OUTPUT
show_grasp(mesh, hand_vertices=rows["TGC + penetration"][1], hand_faces=hand.faces, scm=target[0].numpy(),
           obj_points=points, finger_labels=hand.finger_labels)

# %% [markdown]
# ## What the constraint does, and what it cannot do alone
# - **It pulls the right fingers to the right places.** `L_TGC` and CDev (the paper's contact-deviation metric,
#   measured against the ground-truth grasp) fall several-fold from the start pose (table above): the pads of
#   the clicked fingers end where the clicks are.
# - **Alone it goes through the object.** The minimiser of `||O_i - H_f||` over a curved patch lies under the
#   surface, and nothing keeps the palm and the other segments outside: the TGC-only hand penetrates by
#   centimetres. The SDF penalty fixes that, at the price of a slightly larger `L_TGC`.
# - **It does not make a grasp.** Five centroids do not determine 51 parameters: the optimised hand reaches a
#   *lower* `L_TGC` than the real hand (a real contact patch spreads ~1 cm around its centroid), yet its pose is
#   no closer to the real grasp (MPJPE), CDev stays well above the real hand's, and it bends joints outside the
#   ranges seen in GRAB. In ClickDiff the pose comes
#   from the Contact Conditional Module's diffusion prior (trained with `L_R` and `L_V`); `L_TGC` is the term
#   that makes its samples honour the SCM.
