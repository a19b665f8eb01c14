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
# (`clickdiff_lite.losses`). Each term is opened up below, on a real batch.
#
# The network (`ContactDenoiser`): a PointNet over `[xyz, contact value]` gives a global object/contact feature;
# with the timestep embedding it modulates residual MLP blocks over the noisy parameters.
#
# The course of this notebook: TGC's touch centroids → diffusion in 20 lines, on MANO parameters → one training
# step opened up (L_R, L_V, L_TGC on a real batch, one Adam step) → a quick training run on ground-truth contact
# maps (notebook 06 chains the module after the semantic one) → sampled grasps of unseen objects → DDPM vs DDIM
# and the denoising trajectory, noise to hand. *Honest labels:* the hand is the built-in **stand-in** (not MANO)
# unless `CLICKDIFF_MANO_DIR` is set; `CLICKDIFF_PRESET=quick` (CI) trains for seconds.

# %%
import inspect
import os
import time

import torch

from clickdiff_lite import losses, tgc
from clickdiff_lite.constants import FINGERS
from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.data.dataset import GraspBatchSource
from clickdiff_lite.hand import load_hand
from clickdiff_lite.metrics import cdev, mpjpe
from clickdiff_lite.models import ContactModule
from clickdiff_lite.models import diffusion
from clickdiff_lite.models.diffusion import NoiseSchedule
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.pipeline import build_module, held_out_loss, train_module
from clickdiff_lite.tgc import compute_pads, finger_centroids
from clickdiff_lite.train import TrainConfig, batch_indices, step_generator
from clickdiff_lite.viz import Figure, grasp_figure, trajectory_figure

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
print("pad vertices per finger:", dict(zip(FINGERS, [len(x) for x in pads.sets])))
print(f"ground truth: touched point -> its finger's touch centroid {1000 * pair_d.mean():.1f} mm on average "
      f"(any point -> that centroid: {1000 * d.mean():.1f} mm)")
assert pair_d.mean() < 0.5 * d.mean()

# %% [markdown]
# ## Diffusion in 20 lines
# The same diffusion as the semantic module's (notebook 03 walks through it on contact maps), here on the
# standardised MANO vector $x_0 = (M - \mu) / s$ (61 numbers per grasp). Schedule $\beta_1..\beta_T$,
# $\alpha_n = 1 - \beta_n$, $\bar\alpha_n = \prod_{s \le n} \alpha_s$; the library counts timesteps from 0 (its `t`
# is the paper's $n - 1$; `t_prev = -1` means "clean").
#
# ### The forward step $q(x_n \mid x_0)$ (DDPM Eq. 4)
# $$x_n = \sqrt{\bar\alpha_n}\,x_0 + \sqrt{1 - \bar\alpha_n}\,\epsilon,\qquad \epsilon \sim \mathcal N(0, I).$$

# %%
print(inspect.getsource(NoiseSchedule.q_sample))

# %% [markdown]
# Written from the equation, checked against the library on the standardised parameters of eight training
# grasps at random levels:

# %%
untrained0 = ContactModule(n_points=N, hand=hand).fit_normalizer(train.mano).eval()
sched = untrained0.schedule
assert sched.kind == "cosine"
betas = diffusion.cosine_betas(sched.T)  # (T,) float64, beta_n at index n - 1
abar = torch.cumprod(1 - betas, 0)  # abar[t] = \bar\alpha_{t+1} (0-based t)


def q_sample(x0, t, eps):  # x_n = sqrt(abar) x0 + sqrt(1 - abar) eps, one t per row
    a = abar[t].float()[:, None]
    return a.sqrt() * x0 + (1 - a).sqrt() * eps


x0 = untrained0.normalizer.normalize(train.mano[:8])  # (8, 61)
t, eps = diffusion.sample_timesteps_and_noise(sched, x0, generator=torch.Generator().manual_seed(0))
torch.testing.assert_close(q_sample(x0, t, eps), sched.q_sample(x0, t, eps))
print(f"{sched}: x0 {tuple(x0.shape)}, mean {x0.mean():.2f}, std {x0.std():.2f} (standardised); "
      f"at n = 500, x_n = {abar[499].sqrt():.2f} x0 + {(1 - abar[499]).sqrt():.2f} eps")

# %% [markdown]
# ### The reverse step with x0-prediction
# The network predicts $\hat x_0 = \tilde M^0$ from $x_n$ (Eq. 3). **DDPM** steps one level down by sampling the
# forward process's posterior at $x_0 = \hat x_0$ (DDPM Eqs. 6-7):
#
# $$x_{n-1} = \tilde\mu_n + \sqrt{\tilde\beta_n}\,z,\quad
#   \tilde\mu_n = \frac{\sqrt{\bar\alpha_{n-1}}\,\beta_n}{1 - \bar\alpha_n}\,\hat x_0
#   + \frac{\sqrt{\alpha_n}\,(1 - \bar\alpha_{n-1})}{1 - \bar\alpha_n}\,x_n,\quad
#   \tilde\beta_n = \frac{1 - \bar\alpha_{n-1}}{1 - \bar\alpha_n}\,\beta_n,\quad z \sim \mathcal N(0, I).$$
#
# **DDIM** jumps to any $n' < n$ without new noise (DDIM Eq. 12, $\sigma = 0$):
# $\hat\epsilon = (x_n - \sqrt{\bar\alpha_n}\,\hat x_0) / \sqrt{1 - \bar\alpha_n}$,
# $x_{n'} = \sqrt{\bar\alpha_{n'}}\,\hat x_0 + \sqrt{1 - \bar\alpha_{n'}}\,\hat\epsilon$.
# The library's one `NoiseSchedule.step` is the general form
# $x_{n'} = \sqrt{\bar\alpha_{n'}}\,\hat x_0 + \sqrt{1 - \bar\alpha_{n'} - \sigma^2}\,\hat\epsilon + \sigma z$ with
# $\sigma = \eta \sqrt{\tfrac{1 - \bar\alpha_{n'}}{1 - \bar\alpha_n}}\sqrt{1 - \tfrac{\bar\alpha_n}{\bar\alpha_{n'}}}$
# (DDIM Eq. 16): $\eta = 0$ is DDIM, $\eta = 1$ with $n' = n - 1$ is the DDPM step.

# %%
print(inspect.getsource(NoiseSchedule.step))

# %% [markdown]
# Both steps written from the equations, checked against `NoiseSchedule.step` with the untrained module's
# estimate $\hat x_0$ of noisy training grasps (conditioned on their contact maps):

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


fn0 = untrained0.model_fn(train.obj_points[:8])
worst = 0.0
for t_now, t_prev in [(999, 949), (500, 450), (10, -1)]:
    x_t = sched.q_sample(x0, torch.full((8,), t_now), eps)
    with torch.no_grad():
        x0_hat = fn0(x_t, torch.full((8,), t_now), train.contact_heatmap[:8])
    z = diffusion.randn(x_t.shape, torch.Generator().manual_seed(t_now))
    for mine, lib in ((ddpm_step(x_t, x0_hat, t_now, z), sched.step(x_t, x0_hat, t_now, t_now - 1, eta=1.0, noise=z)),
                      (ddim_step(x_t, x0_hat, t_now, t_prev), sched.step(x_t, x0_hat, t_now, t_prev, eta=0.0))):
        worst = max(worst, (mine - lib).abs().max().item())
        torch.testing.assert_close(mine.float(), lib, atol=1e-4, rtol=1e-4)  # float64 here, float32 in the library
print(f"ddpm_step == NoiseSchedule.step(eta=1, t_prev=t-1) and ddim_step == NoiseSchedule.step(eta=0) at "
      f"n = 1000, 501, 11: largest difference {worst:.1e} (float32 rounding)")

# %% [markdown]
# ## A training step opened up
# One step of `clickdiff_lite.train.train`, by hand: the batch `clickdiff_lite.pipeline.train_module` would draw
# at step 0 (its batch source, the indices and the random generator of that step: grasps randomly rotated about
# z, object and hand together), with the fields the module declares (`module.batch_fields`):

# %%
cfg = TrainConfig.preset("quick", module="contact", use_contact_map=True, n_points=N, steps=SIZE["steps"],
                         batch_size=SIZE["batch_size"], ema_decay=0.98, warmup_steps=30, log_every=10,
                         out_dir=os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb04_contact"))
module = build_module(cfg, train, hand=hand)  # the untrained module train_module starts from, normaliser fitted
source = GraspBatchSource(train, augment=cfg.augment, hand=hand, fields=list(module.batch_fields))
batch = source.batch(batch_indices(cfg.seed, 0, len(source), cfg.batch_size), step_generator(cfg.seed, 0), "cpu")
for name, value in batch.items():
    print(f"{name:>16}: {tuple(value.shape)} {str(value.dtype).replace('torch.', '')}")

# %% [markdown]
# **Noising the batch and predicting.** One level and one noise draw per grasp from a seeded generator (so the
# loss can be compared before and after the optimiser step on the same draws); the network's estimate
# $\tilde M$ of the standardised parameters, and the hand the hand layer makes of it, de-standardised:
# $\tilde V$ (B, 778, 3) metres.

# %%
def predict(module, batch, seed=1):
    """(M~ standardised (B, 61), its hand vertices V~ (B, 778, 3) m, t (B,)), with gradients."""
    x0 = module.normalizer.normalize(batch["mano"])
    t, eps = diffusion.sample_timesteps_and_noise(module.schedule, x0, generator=torch.Generator().manual_seed(seed))
    M_hat = module.model_fn(batch["obj_points"])(module.schedule.q_sample(x0, t, eps), t, batch["contact_heatmap"])
    return M_hat, module.hand_output(module.normalizer.denormalize(M_hat)).vertices, t


M_hat, V_hat, t = predict(module, batch)
M = module.normalizer.normalize(batch["mano"])
print(f"M~ {tuple(M_hat.shape)}, V~ {tuple(V_hat.shape)}; levels n drawn: {sorted((t + 1).tolist())[:8]} ...")

# %% [markdown]
# **$\mathcal L_R$** (Eq. 7), the reconstruction loss on the MANO parameters, $\lVert \tilde M - M\rVert_2^2$:
# mean squared error over the 61 standardised numbers and the batch.

# %%
print(inspect.getsource(losses.reconstruction_loss))
L_R = losses.reconstruction_loss(M_hat, M)
print(f"L_R = {L_R:.4f}")

# %% [markdown]
# **$\mathcal L_V$** (Eq. 10), the vertex loss, $\lVert \tilde V - V\rVert_2^2$: mean over the 778 vertices of the
# squared distance between the predicted hand and the ground-truth hand, in cm².

# %%
print(inspect.getsource(losses.vertex_loss))
L_V = losses.vertex_loss(V_hat, batch["hand_vertices"], unit=module.config.unit)
print(f"L_V = {L_V:.3f} cm^2 (root mean square vertex error {L_V.sqrt():.2f} cm)")

# %% [markdown]
# **$\mathcal L_{TGC}$** (Eq. 5), the Tactile-Guided Constraint, $\sum_{k} \lVert O(i_k) - H(j_k)\rVert_2$ over the
# SCM's touched (point, finger) pairs: the distance from each touched object point to the touch centroid of the
# finger that touches it, normalised by the number of pairs, in cm. `losses.tgc_term` converts
# `tgc.tgc_loss` (metres) to the loss unit:

# %%
print(inspect.getsource(losses.tgc_term))
print(inspect.getsource(tgc.tgc_loss))
L_TGC = losses.tgc_term(V_hat, batch["obj_points"], batch["scm"], module.pads(), unit=module.config.unit)
pairs = batch["scm"].sum((1, 2))
print(f"L_TGC = {L_TGC:.2f} cm over {pairs.mean():.1f} touched (point, finger) pairs per grasp")

# %% [markdown]
# **$\mathcal L_{contact}$** (Eq. 12) $= \lambda_\alpha \mathcal L_R + \lambda_\beta \mathcal L_V
# + \lambda_\theta \mathcal L_{TGC}$: the three terms above add up to exactly what the module's own
# `training_loss` returns for this batch and these draws.

# %%
w = module.weights
L_contact = w.alpha * L_R + w.beta * L_V + w.theta * L_TGC
loss_lib, logs = module.training_loss(batch, torch.Generator().manual_seed(1))
print(f"L_contact = {w.alpha} * {L_R:.3f} + {w.beta} * {L_V:.3f} + {w.theta} * {L_TGC:.3f} = {L_contact:.3f}; "
      f"module.training_loss: {loss_lib:.3f} {dict((k, round(float(v), 3)) for k, v in logs.items())}")
torch.testing.assert_close(L_contact, loss_lib)

# %% [markdown]
# **One optimiser step** (Adam at a tenth of the run's peak learning rate, as in the first steps of its
# warm-up): the gradients of $\mathcal L_{contact}$ reach the network through the hand layer; after one update
# the loss on the same batch, with the same levels and noise, must be lower.

# %%
opt = torch.optim.Adam(module.parameters(), lr=0.1 * cfg.lr, betas=tuple(cfg.betas))
opt.zero_grad()
L_contact.backward()
opt.step()
with torch.no_grad():
    M2, V2, _ = predict(module, batch)
    after = (w.alpha * losses.reconstruction_loss(M2, M)
             + w.beta * losses.vertex_loss(V2, batch["hand_vertices"], unit=module.config.unit)
             + w.theta * losses.tgc_term(V2, batch["obj_points"], batch["scm"], module.pads(), unit=module.config.unit))
print(f"L_contact on the same batch and noise: before {L_contact:.3f}, after one Adam step {after:.3f}")
assert after < L_contact

# %% [markdown]
# ## Training on ground-truth contact maps
# The same step, repeated by `clickdiff_lite.train.train` (Adam, warm-up then cosine learning rate, EMA weights
# for sampling).

# %%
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

# %% [markdown]
# ## The reverse process, step by step
# ### DDPM vs DDIM
# The same trained network under both samplers, from the same start $x_T$ (twice in one batch), conditioned on
# the contact map of the grasp above: **DDPM** visits all 1000 levels and adds fresh noise at each ($\eta = 1$),
# so the two runs end in different grasps; **DDIM** visits 20 levels without new noise ($\eta = 0$): the same
# start gives the same grasp, with 50x fewer network calls. `diffusion.sample` is the loop over
# `NoiseSchedule.step` that `ContactModule.sample` runs. With this quick model the two DDPM grasps differ only a
# little (the printed joint distance): its estimate $\hat x_0$ depends on the contact map much more than on the
# noisy input, so the noise a DDPM step adds is mostly taken out again by the next estimate.

# %%
obj2, heat2 = test.obj_points[rep[:1]].repeat(2, 1, 1), test.contact_heatmap[rep[:1]].repeat(2, 1)
fn = model.model_fn(obj2)
x_T = diffusion.randn((1, 61), torch.Generator().manual_seed(0)).repeat(2, 1)  # one start, twice
grasps = {}
for kind, steps in (("ddpm", None), ("ddim", 20)):
    t0 = time.perf_counter()
    z = diffusion.sample(model.schedule, lambda m, t: fn(m, t, heat2), (2, 61), kind=kind, steps=steps, x_T=x_T,
                         generator=torch.Generator().manual_seed(1))
    grasps[kind] = hand(model.normalizer.denormalize(z))
    apart = (grasps[kind].joints[0] - grasps[kind].joints[1]).norm(dim=-1).mean()
    print(f"{kind}: {len(model.schedule.sampling_timesteps(kind, steps))} steps in {time.perf_counter() - t0:5.2f} s; "
          f"CDev {cdev(grasps[kind].vertices, gv[:1].repeat(2, 1, 1), op[:1].repeat(2, 1, 1)):5.1f} mm; "
          f"the two runs' joints {1000 * apart:.1f} mm apart")
assert torch.equal(grasps["ddim"].joints[0], grasps["ddim"].joints[1])  # deterministic given x_T
assert not torch.equal(grasps["ddpm"].joints[0], grasps["ddpm"].joints[1])  # the step noise changes the result

# %% [markdown]
# ### The denoising trajectory
# The DDIM-20 run that made the generated grasp above, recorded with the sampler's `callback` (called before
# each step with the noisy parameters $x_n$ and the network's estimate $\hat x_0 = \tilde M^0$), each put through
# the hand layer, seen from the side. Top row: the hand of the noisy parameters, from pure noise at $n = 1000$
# (random orientation, pose and place) to the grasp at $n = 0$; bottom row: the hand the network predicts at that
# level, which starts near the object (the contact map says where) and moves a few centimetres into the final
# grasp. The contact map it is conditioned on is painted on the object in every panel.

# %%
record = []
fn_all = model.model_fn(test.obj_points[rep])
z = diffusion.sample(model.schedule, lambda m, t: fn_all(m, t, test.contact_heatmap[rep]), (len(rep), 61),
                     kind="ddim", steps=20, generator=torch.Generator().manual_seed(0),
                     callback=lambda i, t, x_t, x0_hat: record.append((t, x_t[0], x0_hat[0])))  # grasp 0's path
final = model.normalizer.denormalize(z[:1])
torch.testing.assert_close(final, params[:1])  # the run model.sample(..., seed=0) made above
obj1, heat1 = test.obj_points[rep[:1]], test.contact_heatmap[rep[:1]]
shown = [0, 4, 8, 12, 16]
labels = [f"n = {record[k][0] + 1}" for k in shown] + ["n = 0 (grasp)"]
hands_of = lambda xs: hand(model.normalizer.denormalize(torch.stack(xs))).vertices  # noqa: E731
noisy = torch.cat([hands_of([record[k][1] for k in shown]), hand(final).vertices])
est = torch.cat([hands_of([record[k][2] for k in shown]), hand(final).vertices])
fig_traj = trajectory_figure(obj1[0], labels, heat=heat1[0], hand_vertices=torch.stack([noisy, est]),
                             hand_faces=hand.faces, finger_labels=hand.finger_labels, surface=surface, view="side",
                             row_labels=["hand of x_n", "hand of x0_hat"],
                             title=f"DDIM-20 from noise to a grasp of unseen '{test.object_names[int(rep[0])]}' "
                                   f"(quick model, {'stand-in hand' if hand.is_standin else 'MANO'})")
err = [1000 * (v - hand(final).vertices[0]).norm(dim=-1).mean() for v in est]
print("estimate's mean vertex distance to the final grasp (mm):", " ".join(f"{e:.0f}" for e in err))
assert err[0] > err[-2] > err[-1] == 0
fig_traj
