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
#     images: 6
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
# Our contact map is the heatmap $C = 1 - \mathrm{clip}(d / 2\,\mathrm{cm}, 0, 1)$ of the distance $d$ from each
# point to the hand, run through the diffusion as $2C - 1 \in [-1, 1]$; $T = 1000$ noise levels (cosine schedule).
#
# **Loss** (Eqs. 6, 8, 9, 11): $\mathcal L_{semantic} = \lambda_\alpha \mathcal L_R + \lambda_\beta \mathcal L_C$
# with $\lambda_\alpha = 2$, $\lambda_\beta = 0.5$; both terms are opened up below, on a real batch.
#
# **Network** (`SemanticDenoiser`): a per-point PointNet over `[xyz, condition, noisy map]` with a local max-pool
# over each point's nearest neighbours and a global max-pooled feature; every layer is modulated by the timestep
# embedding. Per-point features make it work for any N and for unseen objects.
#
# The course of this notebook: the data and what an SCM looks like → diffusion in 20 lines (forward step, reverse
# step, each next to the library code) → one training step opened up (each loss term on a real batch, one Adam
# step) → a quick training run → DDPM vs DDIM and the denoising trajectory, noise to contact map → sampled maps
# for the SCMs of unseen objects. *Honest labels:* grasps come from the built-in **stand-in hand** (not MANO)
# unless `CLICKDIFF_MANO_DIR` is set; `CLICKDIFF_PRESET=quick` (CI) trains for seconds on few points.

# %%
import inspect
import os
import time

import numpy as np
import torch

from clickdiff_lite import losses
from clickdiff_lite.constants import FINGERS
from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.data.dataset import GraspBatchSource
from clickdiff_lite.hand import load_hand
from clickdiff_lite.models import SemanticModule
from clickdiff_lite.models import diffusion
from clickdiff_lite.models.diffusion import NoiseSchedule
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.pipeline import FeatureBatchSource, KnnBatchSource, build_module, held_out_loss, train_module
from clickdiff_lite.train import TrainConfig, batch_indices, step_generator
from clickdiff_lite.viz import Figure, gallery_figure, grasp_figure, trajectory_figure, view_towards

PRESET, SIZE, SOURCE = notebook_setup({"quick": dict(n_points=256, steps=300, batch_size=16, n_train=400),
                                       "paper": dict(n_points=512, steps=3000, batch_size=32, n_train=None)})
hand = load_hand()
print("hand:", "built-in stand-in (not MANO)" if hand.is_standin else f"MANO from {hand.model_path}")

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
# ### What an SCM looks like
# A training grasp whose SCM has three or more fingers: each finger's touched points get that finger's colour
# (the SCM's columns, in the order of `clickdiff_lite.constants.FINGERS`); a point is touched by a finger when it
# lies within 5 mm of that finger's distal segment. We take the grasp with the most fingers, each with at least
# five touched points, whose touched points are best seen from one side (their normals facing the viewer). Left
# its SCM, seen from the side of the touched points; right the grasp it was computed from, turned by 90°.

# %%
def facing(k):
    """The fraction of sample k's touched points whose normal faces the view from their mean direction."""
    touched = train.scm[k].amax(-1) > 0
    d = torch.nn.functional.normalize(train.obj_points[k][touched].mean(0), dim=0)
    return float(((train.obj_normals[k][touched] @ d) > 0.3).float().mean())


per_finger = train.scm.sum(1)  # (S, 5) touched points per finger
n_fingers = (per_finger > 0).sum(1)
rich = [k for k in range(len(train)) if n_fingers[k] >= 3]
j = max(rich, key=lambda k: (int(n_fingers[k]), bool(per_finger[k][per_finger[k] > 0].min() >= 5), facing(k)))
print(f"training grasp {j} ({train.object_names[j]}): touched points per finger",
      dict(zip(FINGERS, per_finger[j].int().tolist())))
assert n_fingers[j] >= 3
view = view_towards(train.obj_points[j][train.scm[j].amax(-1) > 0].mean(0).numpy())
common = dict(obj=train.obj_points[j].numpy(), scm=train.scm[j].numpy(), surface=object_surface(train, j))
gallery_figure([dict(common, view=view, title="its SCM"),
                dict(common, view=(view[0], view[1] + 90), hand_vertices=train.hand_vertices[j].numpy(),
                     hand_faces=hand.faces, finger_labels=hand.finger_labels, hand_alpha=0.55,
                     title="and the grasp it came from")],
               title=f"an SCM with {int(n_fingers[j])} fingers, training object '{train.object_names[j]}' "
                     f"({'stand-in hand' if hand.is_standin else 'MANO'})")

# %% [markdown]
# ## Diffusion in 20 lines
# Everything the two modules do with noise is in `clickdiff_lite/models/diffusion.py`: a noise schedule
# $\beta_1..\beta_T$ with $\alpha_n = 1 - \beta_n$, $\bar\alpha_n = \prod_{s \le n} \alpha_s$, the forward step
# and one reverse step. Below, each equation, the library's code for it, and a few lines written from the
# equation alone that must give the same numbers. (The library counts timesteps from 0: its `t` is the paper's
# $n - 1$, and `t_prev = -1` means "clean".)
#
# ### The forward step $q(x_n \mid x_0)$
# Noise is added in closed form, at any level $n$ at once (DDPM Eq. 4):
#
# $$q(x_n \mid x_0) = \mathcal N\!\big(\sqrt{\bar\alpha_n}\,x_0,\ (1 - \bar\alpha_n) I\big),\qquad
#   x_n = \sqrt{\bar\alpha_n}\,x_0 + \sqrt{1 - \bar\alpha_n}\,\epsilon,\quad \epsilon \sim \mathcal N(0, I).$$

# %%
print(inspect.getsource(NoiseSchedule.q_sample))

# %% [markdown]
# The same in two lines, checked against the library on real contact maps ($x_0 = 2C - 1$ of eight training
# grasps) at random levels:

# %%
sched = NoiseSchedule.cosine(1000)  # the modules' schedule (TrainConfig: schedule="cosine", timesteps=1000)
betas = diffusion.cosine_betas(1000)  # (T,) float64, beta_n at index n - 1
abar = torch.cumprod(1 - betas, 0)  # abar[t] = \bar\alpha_{t+1} (0-based t)


def q_sample(x0, t, eps):  # x_n = sqrt(abar) x0 + sqrt(1 - abar) eps, one t per row
    a = abar[t].float()[:, None]
    return a.sqrt() * x0 + (1 - a).sqrt() * eps


g = torch.Generator().manual_seed(0)
x0 = SemanticModule.to_diffusion(train.contact_heatmap[:8])
t, eps = diffusion.sample_timesteps_and_noise(sched, x0, generator=g)
torch.testing.assert_close(q_sample(x0, t, eps), sched.q_sample(x0, t, eps))
for n in (1, 250, 500, 750, 1000):
    print(f"n = {n:4d}: x_n = {abar[n - 1].sqrt():.3f} x0 + {(1 - abar[n - 1]).sqrt():.3f} eps")

# %% [markdown]
# ### The reverse step with x0-prediction
# The network sees $x_n$ and predicts the clean sample $\hat x_0$ (ClickDiff Eq. 2). A step down to $x_{n'}$
# ($n' < n$) plugs $\hat x_0$ into the Gaussian posterior of the forward process:
#
# **DDPM** (one level down, $n' = n - 1$; DDPM Eqs. 6-7): $x_{n-1} \sim q(x_{n-1} \mid x_n, x_0 = \hat x_0)
# = \mathcal N(\tilde\mu_n, \tilde\beta_n I)$ with
#
# $$\tilde\mu_n = \frac{\sqrt{\bar\alpha_{n-1}}\,\beta_n}{1 - \bar\alpha_n}\,\hat x_0
#   + \frac{\sqrt{\alpha_n}\,(1 - \bar\alpha_{n-1})}{1 - \bar\alpha_n}\,x_n,\qquad
#   \tilde\beta_n = \frac{1 - \bar\alpha_{n-1}}{1 - \bar\alpha_n}\,\beta_n.$$
#
# **DDIM** (any $n' < n$, deterministic; DDIM Eq. 12 with $\sigma = 0$): read the noise off $x_n$, then put the
# clean estimate back at level $n'$ with that same noise:
#
# $$\hat\epsilon = \frac{x_n - \sqrt{\bar\alpha_n}\,\hat x_0}{\sqrt{1 - \bar\alpha_n}},\qquad
#   x_{n'} = \sqrt{\bar\alpha_{n'}}\,\hat x_0 + \sqrt{1 - \bar\alpha_{n'}}\,\hat\epsilon.$$
#
# The library has **one** step for both (DDIM Eq. 12, $\sigma$ from Eq. 16):
# $x_{n'} = \sqrt{\bar\alpha_{n'}}\,\hat x_0 + \sqrt{1 - \bar\alpha_{n'} - \sigma^2}\,\hat\epsilon + \sigma z$,
# $\sigma = \eta \sqrt{\tfrac{1 - \bar\alpha_{n'}}{1 - \bar\alpha_n}}\sqrt{1 - \tfrac{\bar\alpha_n}{\bar\alpha_{n'}}}$:
# $\eta = 0$ is DDIM; $\eta = 1$ with $n' = n - 1$ is exactly the DDPM posterior above.

# %%
print(inspect.getsource(NoiseSchedule.step))
print(inspect.getsource(NoiseSchedule.step_sigma))

# %% [markdown]
# Both reverse steps written from the equations, checked against `NoiseSchedule.step` on a noisy batch of real
# maps, with the untrained module's $\hat x_0$ (any tensor would do: the step is the same function of it):

# %%
ONE = torch.tensor(1.0, dtype=torch.float64)


def ddpm_step(x_t, x0_hat, t, z):  # DDPM posterior mean + std * z, from x_n down to x_{n-1}
    a, a_prev, beta = abar[t], (abar[t - 1] if t > 0 else ONE), betas[t]
    mean = (a_prev.sqrt() * beta / (1 - a)) * x0_hat + ((1 - beta).sqrt() * (1 - a_prev) / (1 - a)) * x_t
    return mean + (beta * (1 - a_prev) / (1 - a)).sqrt() * z


def ddim_step(x_t, x0_hat, t, t_prev):  # DDIM: the same noise, put back at level t_prev
    a, a_prev = abar[t], (abar[t_prev] if t_prev >= 0 else ONE)
    eps_hat = (x_t - a.sqrt() * x0_hat) / (1 - a).sqrt()
    return a_prev.sqrt() * x0_hat + (1 - a_prev).sqrt() * eps_hat


untrained0 = SemanticModule(n_points=N).eval()
pts8, scm8 = train.obj_points[:8], train.scm[:8]
worst = 0.0
for t_now, t_prev in [(999, 949), (500, 450), (10, -1)]:
    x_t = sched.q_sample(x0, torch.full((8,), t_now), eps)
    with torch.no_grad():
        x0_hat = untrained0.model_fn(pts8, scm8)(x_t, torch.full((8,), t_now)).clamp(-1, 1)
    z = diffusion.randn(x_t.shape, torch.Generator().manual_seed(t_now))
    for mine, lib in ((ddpm_step(x_t, x0_hat, t_now, z), sched.step(x_t, x0_hat, t_now, t_now - 1, eta=1.0, noise=z)),
                      (ddim_step(x_t, x0_hat, t_now, t_prev), sched.step(x_t, x0_hat, t_now, t_prev, eta=0.0))):
        worst = max(worst, (mine - lib).abs().max().item())
        torch.testing.assert_close(mine.float(), lib, atol=1e-4, rtol=1e-4)  # float64 here, float32 in the library
print(f"ddpm_step == NoiseSchedule.step(eta=1, t_prev=t-1) and ddim_step == NoiseSchedule.step(eta=0) at "
      f"n = 1000, 501, 11: largest difference {worst:.1e} (float32 rounding)")

# %% [markdown]
# ## A training step opened up
# `clickdiff_lite.train.train` repeats one step: draw a batch, draw a level and noise per sample, noise the map,
# let the network predict the clean map, compute the loss, take an optimiser step. Here is that step, by hand.
#
# The batch comes from the same batch source `clickdiff_lite.pipeline.train_module` builds (the training samples'
# fields the module needs, randomly rotated about z, plus precomputed neighbour indices and condition features),
# at the indices and with the random generator that `train` uses for step 0:

# %%
cfg = TrainConfig.preset("quick", module="semantic", condition="scm", n_points=N, steps=SIZE["steps"],
                         batch_size=SIZE["batch_size"], ema_decay=0.98, warmup_steps=30, log_every=10,
                         out_dir=os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb03_semantic"))
module = build_module(cfg, train)  # the untrained module train_module starts from (weights seeded by cfg.seed)
assert (module.schedule.kind, module.schedule.T) == (sched.kind, sched.T)  # the schedule of the section above
source = GraspBatchSource(train, augment=cfg.augment, hand=hand, fields=list(module.batch_fields))
source = FeatureBatchSource(KnnBatchSource(source, train.obj_points, module.net_config.local_k), train, module)
batch = source.batch(batch_indices(cfg.seed, 0, len(source), cfg.batch_size), step_generator(cfg.seed, 0), "cpu")
for name, value in batch.items():
    print(f"{name:>16}: {tuple(value.shape)} {str(value.dtype).replace('torch.', '')}")

# %% [markdown]
# **Noising the batch.** One level $n$ and one noise draw per sample from a seeded generator (the same seed gives
# the same draws, so the loss can be compared before and after the optimiser step), then the network's
# prediction $\tilde C = (\hat y_0 + 1) / 2$ of the clean map:

# %%
def predict(module, batch, seed=1):
    """(C~ (B, N) with gradients, t (B,)): the module's clean-map estimate for the batch noised with `seed`."""
    y0 = module.to_diffusion(batch["contact_heatmap"])
    t, eps = diffusion.sample_timesteps_and_noise(module.schedule, y0, generator=torch.Generator().manual_seed(seed))
    fn = module.model_fn(batch["obj_points"], module.condition_from_batch(batch), batch["knn"], batch["cond_features"])
    return module.to_heatmap(fn(module.schedule.q_sample(y0, t, eps), t)), t


C_hat, t = predict(module, batch)
C, B = batch["contact_heatmap"], batch["binary"]
print(f"levels n drawn for the {len(t)} samples: {sorted((t + 1).tolist())}")

# %% [markdown]
# **$\mathcal L_R$** (Eq. 6), the reconstruction loss: $\mathcal L_R = \lVert \tilde C - C \rVert_2^2$, as a mean
# over points and batch (so it does not grow with N):

# %%
print(inspect.getsource(losses.reconstruction_loss))
L_R = losses.reconstruction_loss(C_hat, C)
print(f"L_R = {L_R:.4f}")

# %% [markdown]
# **$\mathcal L_C$** (Eqs. 8-9), the contact-map loss: $B_o = 0$ if $C_o < \tau$ else 1 and
# $\mathcal L_C = \sum \lvert (1 - B) \odot \tilde C \rvert$: it looks at the contact points only. The paper's $C$
# is a distance (small at contact); ours is a heatmap (1 at contact), and our binary map `binary` is already
# the paper's $1 - B$ (1 where the hand is within 5 mm). The form used by default (`lc_target="union"`, see the
# `clickdiff_lite.losses` docstring for why the literal reading biases the map upward) is the L1 error on the
# points that are contact in the ground truth *or* in the prediction:

# %%
print(inspect.getsource(losses.contact_map_loss))
L_C = losses.contact_map_loss(C_hat, B, C, union=module.config.lc_target == "union")
print(f"L_C = {L_C:.4f} (lc_target = {module.config.lc_target!r}; contact points per sample "
      f"{B.sum(1).mean():.1f} of {N})")

# %% [markdown]
# **$\mathcal L_{semantic}$** (Eq. 11) $= \lambda_\alpha \mathcal L_R + \lambda_\beta \mathcal L_C$: the sum of
# the two terms above is exactly what the module's own `training_loss` returns for this batch and these draws.

# %%
w = module.weights
L_semantic = w.alpha * L_R + w.beta * L_C
loss_lib, logs = module.training_loss(batch, torch.Generator().manual_seed(1))
print(f"L_semantic = {w.alpha} * {L_R:.4f} + {w.beta} * {L_C:.4f} = {L_semantic:.4f}; "
      f"module.training_loss: {loss_lib:.4f} {dict((k, round(float(v), 4)) for k, v in logs.items())}")
torch.testing.assert_close(L_semantic, loss_lib)

# %% [markdown]
# **One optimiser step** (Adam, the training run's learning rate, without its warm-up): gradients of
# $\mathcal L_{semantic}$, one update, and the loss again on the same batch with the same levels and noise. It
# must go down.

# %%
opt = torch.optim.Adam(module.parameters(), lr=cfg.lr, betas=tuple(cfg.betas))
opt.zero_grad()
L_semantic.backward()
opt.step()
with torch.no_grad():
    C_after, _ = predict(module, batch)
    after = (w.alpha * losses.reconstruction_loss(C_after, C)
             + w.beta * losses.contact_map_loss(C_after, B, C, union=module.config.lc_target == "union"))
print(f"L_semantic on the same batch and noise: before {L_semantic:.4f}, after one Adam step {after:.4f}")
assert after < L_semantic

# %% [markdown]
# ## Training
# The same step, repeated by the readable loop `clickdiff_lite.train.train`: Adam, warm-up then cosine learning
# rate, EMA weights for sampling, z-rotation augmentation of object and hand. The quick preset's network is small.
#
# *Beyond the paper, an option:* `prior_map="scm"` makes the network predict a *correction* to the map computed
# from the SCM alone (1 on the touched points, 0 from 5 mm); `prior_map="none"` (the default) is the paper's
# module, which predicts the whole map: the option did not beat it (`clickdiff_lite/models/semantic_module.py`
# has the numbers), so it is not the default. A training run takes it from
# `TrainConfig.prior_map` (printed below). The network's input also holds each finger's proximity field
# (`cond_features="proximity"`, beyond the paper too; `"raw"` is the paper's).

# %%
res = train_module(cfg, train, hand=hand, resume=False, progress=False)
print(f"trained {cfg.steps} steps in {res.seconds:.0f} s; loss {res.history[0]['loss']:.3f} -> {res.history[-1]['loss']:.3f}"
      f" (prior_map = {res.model.config.prior_map!r})")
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
# For a test grasp of each of three unseen objects we take the one whose SCM has the most fingers (three or
# more), and sample its contact map: DDIM with 20 steps (the deterministic sampler, eta = 0) from pure noise,
# conditioned on that SCM. A good map is high where the SCM touches and decays away from it.

# %%
def richest(o):
    """The object's test grasp whose SCM has the most fingers (then the most touched points)."""
    rows = [k for k, n in enumerate(test.object_names) if n == o]
    return max(rows, key=lambda k: (int((test.scm[k].sum(0) > 0).sum()), int(test.scm[k].sum())))


idx = [richest(o) for o in test.objects[:3]]
pts, scm, gt = test.obj_points[idx], test.scm[idx], test.contact_heatmap[idx]
for k, o in zip(idx, test.objects[:3]):
    print(f"{o:>12}: fingers in the SCM {[f for f, c in zip(FINGERS, test.scm[k].sum(0)) if c > 0]}")
    assert (test.scm[k].sum(0) > 0).sum() >= 3
t0 = time.perf_counter()
maps = model.sample(pts, scm, sampler="ddim", steps=20, seed=0)
print(f"3 contact maps, 20 DDIM steps: {time.perf_counter() - t0:.2f} s")
for i, o in zip(range(3), test.objects[:3]):
    tch = scm[i].amax(-1) > 0
    corr = np.corrcoef(maps[i].numpy(), gt[i].numpy())[0, 1]
    print(f"{o:>12}: sampled map at touched points {maps[i][tch].mean():.2f}, elsewhere {maps[i][~tch].mean():.2f}; "
          f"correlation with the ground-truth map {corr:.2f}")
    assert maps[i][tch].mean() > maps[i][~tch].mean() + 0.2
untrained_maps = untrained.sample(pts, scm, steps=20, seed=0)
u = scm.amax(-1) > 0
print(f"untrained model: touched {untrained_maps[u].mean():.2f} vs elsewhere {untrained_maps[~u].mean():.2f}")

# %% [markdown]
# The first of them: the SCM it was conditioned on, the sampled map and the ground truth, from the side of the
# touched points (left) and from the side.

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
# ## The reverse process, step by step
# ### DDPM vs DDIM
# Both samplers use the **same trained network** and the step above; they differ in which levels they visit and
# in $\eta$. **DDPM** visits all $T = 1000$ levels with $\eta = 1$: each step adds fresh noise $\sigma z$, so two
# runs from the same start $x_T$ end in different samples (the paper's sampler). **DDIM** jumps over levels
# (here 20 of them) with $\eta = 0$: no noise after $x_T$, so the sample is a deterministic function of $x_T$, and
# the run is 50x shorter. Below, the same start $x_T$ twice in one batch, through both samplers, via
# `diffusion.sample` (the loop over `NoiseSchedule.step` that `SemanticModule.sample` runs):

# %%
fn = model.model_fn(pts[:1].repeat(2, 1, 1), scm[:1].repeat(2, 1, 1))
x_T = diffusion.randn((1, N), torch.Generator().manual_seed(0)).repeat(2, 1)  # one start, twice
print("DDPM levels n:", [t + 1 for t, _ in model.schedule.sampling_timesteps("ddpm")[:3]], "...", "1 -> 0")
print("DDIM levels n:", [t + 1 for t, _ in model.schedule.sampling_timesteps("ddim", 20)], "-> 0")
out = {}
for kind, steps in (("ddpm", None), ("ddim", 20)):
    t0 = time.perf_counter()
    y = diffusion.sample(model.schedule, fn, (2, N), kind=kind, steps=steps, x_T=x_T, clip_x0=(-1.0, 1.0),
                         generator=torch.Generator().manual_seed(1))
    out[kind] = model.to_heatmap(y).clamp(0, 1)
    gap = (out[kind][:, touched_i].mean() - out[kind][:, ~touched_i].mean()).item()
    print(f"{kind}: {time.perf_counter() - t0:5.2f} s; the two runs from the same x_T differ by "
          f"{(out[kind][0] - out[kind][1]).abs().max():.3f} at most; touched minus elsewhere {gap:.2f}")
    assert gap > 0.2
assert torch.equal(out["ddim"][0], out["ddim"][1]) and (out["ddpm"][0] - out["ddpm"][1]).abs().max() > 0.01

# %% [markdown]
# ### The denoising trajectory
# The DDIM-20 run that produced the sampled map above, recorded step by step with the sampler's `callback`
# (called before each step with the noisy map $x_n$ and the network's estimate $\hat x_0$). Top row: the noisy map
# $x_n$ as a heatmap (values outside [0, 1] shown clipped), from pure noise at $n = 1000$ to the sample at $n = 0$;
# bottom row: what the network believes the clean map is at that level. The noisy map loses its noise level by
# level and ends on the estimate. The estimate is close to the final map from the first step on (the correlations
# printed below): the network reads where the fingers touch from the SCM's proximity features and predicts
# nearly the same clean map at every noise level; the noise only decides the details.

# %%
record = []
y = diffusion.sample(model.schedule, model.model_fn(pts[:1], scm[:1]), (1, N), kind="ddim", steps=20,
                     clip_x0=(-1.0, 1.0), generator=torch.Generator().manual_seed(0),
                     callback=lambda i, t, x_t, x0_hat: record.append((t, x_t[0], x0_hat[0])))
sample = model.to_heatmap(y[0]).clamp(0, 1)
torch.testing.assert_close(sample, maps[0])  # the run that model.sample(..., seed=0) made above
shown = [0, 4, 8, 12, 16]
labels = [f"n = {record[k][0] + 1}" for k in shown] + ["n = 0 (sample)"]
noisy = [model.to_heatmap(record[k][1]) for k in shown] + [sample]
est = [model.to_heatmap(record[k][2]) for k in shown] + [sample]
fig_traj = trajectory_figure(pts[0], labels, heat=torch.stack([torch.stack(noisy), torch.stack(est)]),
                             row_labels=["noisy map x_n", "estimate x0_hat"], surface=surface, view=views[0],
                             title=f"DDIM-20 from noise to a contact map, unseen '{test.objects[0]}' (quick model)")
corr = [np.corrcoef(x.numpy(), sample.numpy())[0, 1] for x in noisy]
corr_est = [np.corrcoef(x.numpy(), sample.numpy())[0, 1] for x in est]
print("correlation with the sample, panel by panel: noisy map", " ".join(f"{c:.2f}" for c in corr),
      "| estimate", " ".join(f"{c:.2f}" for c in corr_est))
assert corr[0] < 0.3 and corr[-2] > corr[0] + 0.3 and min(corr_est) > 0.8
fig_traj

# %% [markdown]
# The map follows the clicked patches: each finger's touched area gets a high value and its surroundings a
# gradient, which is what the Contact Conditional Module (notebook 04) turns into a hand pose.
