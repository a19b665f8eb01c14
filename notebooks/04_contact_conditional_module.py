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
# # 04 · The Contact Conditional Module: contact map → MANO grasp
#
# ClickDiff's second stage (paper Sec. 4.2) generates the hand: a conditional diffusion over the 61 MANO
# parameters `M` (global orientation 3 | finger pose 45, axis-angle | translation 3 | shape 10), conditioned on
# the contact map `C` and the object points `O`, predicting the clean parameters directly (Eq. 3):
#
# $$\tilde M^0 = \mathcal{CGM}(\tilde M^n \mid \tilde C^0, O)$$
#
# The parameters are standardised per dimension (`ParamNormalizer`, fitted on the training grasps) before the
# diffusion, because radians, metres and shape units have different scales.
#
# **Loss** (Eqs. 5, 7, 10, 12), with the hand layer applied to the predicted $\tilde M$ so that the gradients of
# the geometric terms reach the network *through the hand*:
#
# $$\mathcal L_{contact} = \lambda_\alpha \mathcal L_R + \lambda_\beta \mathcal L_V + \lambda_\theta \mathcal L_{TGC},
#   \quad \mathcal L_R = \lVert \tilde M - M\rVert_2^2,\quad \mathcal L_V = \lVert \tilde V - V\rVert_2^2,\quad
#   \mathcal L_{TGC} = \sum_{k} \lVert O(i_k) - H(j_k)\rVert_2$$
#
# $\lambda_\alpha = 2$, $\lambda_\beta = 0.5$, $\lambda_\theta = 1$. **TGC** (Tactile-Guided Constraint): for every
# (point $i_k$, finger $j_k$) pair the SCM marks as touching, the distance from the object point to the finger's
# *touch centroid* $H(j_k)$, the weighted mean of a predefined set of pad vertices on the palmar side of that
# finger's distal segment. It tells the model *which finger* goes where, which the contact map alone cannot.
# Lengths in $\mathcal L_V$ and $\mathcal L_{TGC}$ are in centimetres so the three terms have comparable scales
# (`clickdiff_lite.losses`).
#
# The network (`ContactDenoiser`): a PointNet over `[xyz, contact value]` gives a global object/contact feature;
# with the timestep embedding it modulates residual MLP blocks over the noisy parameters.
#
# Here the module is trained alone on ground-truth contact maps (notebook 06 chains it after the semantic
# module). *Honest labels:* the hand is the built-in **stand-in** (not MANO) unless `CLICKDIFF_MANO_DIR` is set;
# `CLICKDIFF_PRESET=quick` (CI) trains for seconds.

# %%
import os
import time

import torch

from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.hand import load_hand
from clickdiff_lite.metrics import cdev, mpjpe
from clickdiff_lite.models import ContactModule
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.pipeline import held_out_loss, train_module
from clickdiff_lite.tgc import compute_pads, finger_centroids
from clickdiff_lite.train import TrainConfig
from clickdiff_lite.viz import Figure, grasp_figure

PRESET, SIZE, SOURCE = notebook_setup({"quick": dict(n_points=256, steps=300, batch_size=32, n_train=400),
                                       "paper": dict(n_points=512, steps=3000, batch_size=64, n_train=None)})
hand = load_hand()
print("hand:", "built-in stand-in (not MANO)" if hand.is_standin else f"MANO from {hand.model_path}")

# %% [markdown]
# ## The touch centroids of TGC
# Each finger's pad vertices and weights come from the hand model itself (`tgc.compute_pads`); on a
# ground-truth grasp the centroids of the touching fingers lie close to the points the SCM marks.

# %%
N = SIZE["n_points"]
train_all = load_samples(SOURCE, "train", N)
test = load_samples(SOURCE, "test", N)
pick = torch.randperm(len(train_all), generator=torch.Generator().manual_seed(0))
train = train_all.subset(pick[:SIZE["n_train"]] if SIZE["n_train"] else pick)
print(f"{SOURCE}: {len(train)} train grasps, {len(test)} test grasps of unseen objects {test.objects}")
pads = compute_pads(hand)
H = finger_centroids(test.hand_vertices, pads)  # (S, 5, 3)
d = (test.obj_points[:, :, None] - H[:, None]).norm(dim=-1)  # (S, N, 5)
pair_d = d[test.scm > 0]
print("pad vertices per finger:", dict(zip(("thumb", "index", "middle", "ring", "pinky"), [len(x) for x in pads.sets])))
print(f"ground truth: touched point -> its finger's touch centroid {1000 * pair_d.mean():.1f} mm on average "
      f"(any point -> that centroid: {1000 * d.mean():.1f} mm)")
assert pair_d.mean() < 0.5 * d.mean()

# %% [markdown]
# ## Training on ground-truth contact maps

# %%
out_dir = os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb04_contact")
cfg = TrainConfig.preset("quick", module="contact", use_contact_map=True, n_points=N, steps=SIZE["steps"],
                         batch_size=SIZE["batch_size"], ema_decay=0.98, warmup_steps=30, log_every=10, out_dir=out_dir)
res = train_module(cfg, train, hand=hand, resume=False, progress=False)
model = res.model
h = res.history
print(f"trained {cfg.steps} steps in {res.seconds:.0f} s; loss {h[0]['loss']:.2f} -> {h[-1]['loss']:.2f} "
      f"(L_R {h[-1]['L_R']:.3f}, L_V {h[-1]['L_V']:.2f} cm^2, L_TGC {h[-1]['L_TGC']:.2f} cm)")


torch.manual_seed(0)
untrained = ContactModule.from_train_config(cfg, hand=hand).fit_normalizer(train.mano).eval()
l_t, l_u = held_out_loss(model, test), held_out_loss(untrained, test)
print(f"L_contact on unseen test objects: trained {l_t:.2f}, untrained {l_u:.2f}")
assert l_t < 0.7 * l_u

fig = Figure(figsize=(5, 3))
ax = fig.subplots()
for key in ("loss", "L_R", "L_V", "L_TGC"):
    ax.plot([r["step"] for r in h], [r[key] for r in h], label="L_contact" if key == "loss" else key)
ax.set_yscale("log"), ax.set_xlabel("step"), ax.legend(), ax.set_title("training loss (quick model)")
fig.tight_layout()
fig

# %% [markdown]
# ## Sampling grasps from a contact map
# 20 DDIM steps from noise, conditioned on the ground-truth contact map of test grasps of unseen objects; scored
# against those grasps (CDev: how far the generated hand's vertices are from the object points the real hand
# touched; MPJPE: wrist-relative joint error).

# %%
idx = torch.tensor([test.object_names.index(o) for o in test.objects])
K = 4
rep = idx.repeat_interleave(K)
t0 = time.perf_counter()
params = model.sample(test.obj_points[rep], test.contact_heatmap[rep], steps=20, seed=0)
print(f"{len(rep)} grasps in {time.perf_counter() - t0:.2f} s")
params_u = untrained.sample(test.obj_points[rep], test.contact_heatmap[rep], steps=20, seed=0)
out, out_u = hand(params), hand(params_u)
gv, gj, op = test.hand_vertices[rep], test.hand_joints[rep], test.obj_points[rep]
c_t, c_u = cdev(out.vertices, gv, op), cdev(out_u.vertices, gv, op)
m_t, m_u = mpjpe(out.joints, gj), mpjpe(out_u.joints, gj)
print(f"trained:   CDev {c_t:6.1f} mm, MPJPE {m_t:5.1f} mm\nuntrained: CDev {c_u:6.1f} mm, MPJPE {m_u:5.1f} mm")
assert c_t < c_u

# %%
i = 0
surface = object_surface(test, int(rep[i]))  # the object's surface behind its points
fig = grasp_figure(test.obj_points[rep[i]].numpy(), hand_vertices=out.vertices[i].detach().numpy(), surface=surface,
                   hand_faces=hand.faces, finger_labels=hand.finger_labels, heat=test.contact_heatmap[rep[i]].numpy(),
                   title=f"generated grasp of unseen '{test.object_names[int(rep[i])]}' from its contact map "
                         f"(quick model, {'stand-in hand' if hand.is_standin else 'MANO'})")
fig_gt = grasp_figure(test.obj_points[rep[i]].numpy(), hand_vertices=gv[i].numpy(), hand_faces=hand.faces, surface=surface,
                      finger_labels=hand.finger_labels, heat=test.contact_heatmap[rep[i]].numpy(),
                      title="the ground-truth grasp whose contact map was the condition")
fig

# %%
fig_gt
