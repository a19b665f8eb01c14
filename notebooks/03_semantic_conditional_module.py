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
# # 03 · The Semantic Conditional Module: SCM → contact map
#
# ClickDiff's first stage (paper Sec. 4.2) turns the **Semantic Contact Map** (SCM, `(N, 5)`, 1 where finger *f*
# touches object point *i*) into a plausible **contact map** `C` (one value per object point: how close the hand
# is). It is a conditional diffusion model whose network predicts the clean map directly (x0-prediction, Eq. 2):
#
# $$\tilde C^0 = \mathcal{CGM}(\tilde C^n \mid \mathrm{SCM}, O)$$
#
# **Forward process** (DDPM): $C^n = \sqrt{\bar\alpha_n}\,C^0 + \sqrt{1-\bar\alpha_n}\,\epsilon$,
# $\epsilon \sim \mathcal N(0, I)$, $n \in \{1..T\}$, $T = 1000$ (cosine schedule here). Our contact map is the
# heatmap $C = 1 - \mathrm{clip}(d / 2\,\mathrm{cm}, 0, 1)$ of the distance $d$ from each point to the hand, run
# through the diffusion as $2C - 1 \in [-1, 1]$.
#
# **Loss** (Eqs. 6, 8, 9, 11):
#
# $$\mathcal L_{semantic} = \lambda_\alpha \mathcal L_R + \lambda_\beta \mathcal L_C,\qquad
#   \mathcal L_R = \lVert \tilde C - C \rVert_2^2,\qquad \mathcal L_C = \sum \lvert (1 - B) \odot \tilde C \rvert$$
#
# with $\lambda_\alpha = 2$, $\lambda_\beta = 0.5$. The paper's $C$ is distance-like (small at contact) and
# $1 - B$ selects the contact points (distance below 5 mm); in our heatmap convention the same term is
# $\sum_o b_o\,\lvert 1 - \tilde C_o\rvert / \sum_o b_o$ (`clickdiff_lite.losses.contact_map_loss`): it pulls the
# predicted map up to "touching" wherever the real hand touched.
#
# **Network** (`SemanticDenoiser`): a per-point PointNet over `[xyz, SCM (5), noisy map]` with a local max-pool
# over each point's nearest neighbours and a global max-pooled feature; every layer is modulated by the timestep
# embedding. Per-point features make it work for any N and for unseen objects.
#
# This notebook trains a quick model, checks it beats an untrained one on its own loss, samples contact maps for
# the SCMs of unseen objects and pictures them. *Honest labels:* grasps come from the built-in **stand-in hand**
# (not MANO) unless `CLICKDIFF_MANO_DIR` is set; `CLICKDIFF_PRESET=quick` (CI) trains for seconds on few points.

# %%
import os
import time

import numpy as np
import torch

from clickdiff_lite.constants import FINGERS
from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.models import SemanticModule
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.pipeline import held_out_loss, train_module
from clickdiff_lite.train import TrainConfig
from clickdiff_lite.viz import Figure, grasp_figure, view_towards

PRESET, SIZE, SOURCE = notebook_setup({"quick": dict(n_points=256, steps=300, batch_size=16, n_train=400),
                                       "paper": dict(n_points=512, steps=3000, batch_size=32, n_train=None)})

# %% [markdown]
# ## Data
# Training grasps of the known objects, test grasps of **unseen** objects (other shapes than any training
# object). Each sample holds the object points, the ground-truth contact map, its binary map and the SCM.

# %%
N = SIZE["n_points"]
t0 = time.perf_counter()
train_all = load_samples(SOURCE, "train", N)
test = load_samples(SOURCE, "test", N)
pick = torch.randperm(len(train_all), generator=torch.Generator().manual_seed(0))
train = train_all.subset(pick[:SIZE["n_train"]] if SIZE["n_train"] else pick)
print(f"{SOURCE}: {len(train)} train grasps ({len(train.objects)} objects), {len(test)} test grasps of unseen "
      f"objects {test.objects}; N={N}; loaded in {time.perf_counter() - t0:.1f} s")
assert not set(train.objects) & set(test.objects)
touched = test.scm.amax(-1)  # points touched by any finger
print(f"touched points per test grasp: {touched.sum(1).mean():.1f} of {N}; contact-map mean at touched points "
      f"{test.contact_heatmap[touched > 0].mean():.2f}, elsewhere {test.contact_heatmap[touched == 0].mean():.2f}")
assert test.contact_heatmap[touched > 0].mean() > 0.8  # the SCM marks where the map says "touching"

# %% [markdown]
# ## Training
# One readable loop (`clickdiff_lite.train.train`): Adam, warm-up then cosine learning rate, EMA weights for
# sampling, z-rotation augmentation of object and hand. The quick preset's network is small.

# %%
out_dir = os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb03_semantic")
cfg = TrainConfig.preset("quick", module="semantic", condition="scm", n_points=N, steps=SIZE["steps"],
                         batch_size=SIZE["batch_size"], ema_decay=0.98, warmup_steps=30, log_every=10, out_dir=out_dir)
res = train_module(cfg, train, resume=False, progress=False)
print(f"trained {cfg.steps} steps in {res.seconds:.0f} s; loss {res.history[0]['loss']:.3f} -> {res.history[-1]['loss']:.3f}")
model = res.model

# %% [markdown]
# The trained module must beat an untrained one (same architecture, fresh weights) on its own loss, measured on
# the unseen test objects with the same noise draws:

# %%
torch.manual_seed(0)
untrained = SemanticModule.from_train_config(cfg).eval()
l_trained, l_untrained = held_out_loss(model, test), held_out_loss(untrained, test)
print(f"L_semantic on unseen test objects: trained {l_trained:.4f}, untrained {l_untrained:.4f}")
assert l_trained < 0.7 * l_untrained

fig = Figure(figsize=(5, 3))
ax = fig.subplots()
h = res.history
ax.plot([r["step"] for r in h], [r["loss"] for r in h], label="L_semantic")
ax.plot([r["step"] for r in h], [r["L_R"] for r in h], label="L_R")
ax.plot([r["step"] for r in h], [r["L_C"] for r in h], label="L_C")
ax.set_yscale("log"), ax.set_xlabel("step"), ax.legend(), ax.set_title("training loss (quick model)")
fig.tight_layout()
fig

# %% [markdown]
# ## Sampling contact maps from an SCM
# DDIM with few steps (the deterministic sampler, eta = 0) from pure noise, conditioned on the SCM of a test
# grasp of an unseen object. A good map is high where the SCM touches and decays away from it.

# %%
def richest(o):
    """The object's test grasp whose SCM has the most fingers (then the most touched points)."""
    rows = [j for j, n in enumerate(test.object_names) if n == o]
    return max(rows, key=lambda j: (int((test.scm[j].sum(0) > 0).sum()), int(test.scm[j].sum())))


idx = [richest(o) for o in test.objects[:3]]
pts, scm, gt = test.obj_points[idx], test.scm[idx], test.contact_heatmap[idx]
t0 = time.perf_counter()
maps = model.sample(pts, scm, sampler="ddim", steps=20, seed=0)
print(f"3 contact maps, 20 DDIM steps: {time.perf_counter() - t0:.2f} s")
for i, o in zip(range(3), test.objects[:3]):
    t = scm[i].amax(-1) > 0
    corr = np.corrcoef(maps[i].numpy(), gt[i].numpy())[0, 1]
    print(f"{o:>12}: sampled map at touched points {maps[i][t].mean():.2f}, elsewhere {maps[i][~t].mean():.2f}; "
          f"correlation with the ground-truth map {corr:.2f}")
    assert maps[i][t].mean() > maps[i][~t].mean() + 0.2
untrained_maps = untrained.sample(pts, scm, steps=20, seed=0)
u = scm.amax(-1) > 0
print(f"untrained model: touched {untrained_maps[u].mean():.2f} vs elsewhere {untrained_maps[~u].mean():.2f}")

# %%
i = 0
# the object's surface (light grey) behind its N points, so that points on the far side are hidden
surface = object_surface(test, idx[0])
touched_i = scm[i].amax(-1) > 0
views = (view_towards(pts[i][touched_i].mean(0).numpy()), "side")  # first view: facing the touched points
fig = grasp_figure(pts[i].numpy(), heat=maps[i].numpy(), views=views, surface=surface,
                   title=f"sampled contact map, unseen object '{test.objects[0]}' (quick model)")
fig_scm = grasp_figure(pts[i].numpy(), scm=scm[i].numpy(), views=views, surface=surface,
                       title="the SCM it was conditioned on (finger colours)")
fig_gt = grasp_figure(pts[i].numpy(), heat=gt[i].numpy(), views=views, surface=surface,
                      title="ground-truth contact map")
print("fingers in this SCM:", [f for f, c in zip(FINGERS, scm[i].sum(0)) if c > 0])
fig_scm

# %%
fig

# %%
fig_gt

# %% [markdown]
# The map follows the clicked patches: each finger's touched area gets a high value and its surroundings a
# gradient, which is what the Contact Conditional Module (notebook 04) turns into a hand pose.
