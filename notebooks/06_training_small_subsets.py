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
#     images: 2
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 06 · Training ClickDiff on small subsets
#
# Both modules are trained by one loop, `clickdiff_lite.train.train`, configured by a `TrainConfig`:
#
# | preset | N points | batch | steps | lr | network | where |
# |---|---|---|---|---|---|---|
# | `quick` | 512 | 64 | 3,000 | 1e-3 (warm-up, cosine) | small | a laptop CPU, minutes |
# | `paper` | 2,048 | 256 | 600,000 | 1e-5, Adam betas (0.9, 0.999) | PointNet 1024-d | a GPU (paper Sec. 5.1) |
#
# It keeps an **EMA** of the weights (used for sampling), writes **atomic checkpoints**, **resumes exactly**
# (every random draw of step *k* comes from a generator seeded by (seed, k)), runs on CPU or CUDA (optionally mixed
# precision) and data-parallel with `torchrun --nproc_per_node=P -m clickdiff_lite.cli train ...` (PyTorch DDP).
# The command line is `clickdiff-lite train --module semantic|contact --preset quick|paper --data synthetic|grab`.
#
# This notebook (1) opens one training step of the contact module term by term, (2) shows the exact resume,
# (3) trains the contact module on subsets of growing size and (4) chains both modules, trained on a small subset,
# with the **Dual Generation Framework** (paper Eq. 4). *Honest labels:* stand-in hand (not MANO) unless
# `CLICKDIFF_MANO_DIR` is set; everything here is tiny (N = 64 object points, a few hundred steps, seconds per run);
# the bundled checkpoints (`data_samples/checkpoints/`) are the properly trained models.

# %%
import inspect
import os
import shutil
import time

import matplotlib.ticker
import numpy as np
import torch

from clickdiff_lite import ClickDiff
from clickdiff_lite import losses
from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.data.dataset import GraspBatchSource
from clickdiff_lite.evaluate import ObjectSDFs, score
from clickdiff_lite.hand import load_hand
from clickdiff_lite.models import ContactModule, SemanticModule
from clickdiff_lite.models.diffusion import sample_timesteps_and_noise
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.pipeline import build_module, bundled_checkpoint_dir, held_out_loss, train_module
from clickdiff_lite.train import TrainConfig, batch_indices, learning_rate, step_generator
from clickdiff_lite.viz import Figure, grasp_figure

PRESET, SIZE, SOURCE = notebook_setup({
    "quick": dict(n_points=64, sub_steps=100, sem_steps=200, subsets=(6, 50, 400, 1600), seeds=(0, 1)),
    "paper": dict(n_points=512, sub_steps=3000, sem_steps=3000, subsets=(25, 100, 400, 1600), seeds=(0, 1, 2))},
    threads=1)  # one thread: small tensors, and a shared machine (raise it on your own)
hand = load_hand()
N = SIZE["n_points"]
train_all = load_samples(SOURCE, "train", N)
test = load_samples(SOURCE, "test", N)
perm = torch.randperm(len(train_all), generator=torch.Generator().manual_seed(0))
print(f"{SOURCE}: {len(train_all)} train grasps, {len(test)} test grasps of unseen objects {test.objects}")
RUNS = os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb06")


def cfg_for(module, name, **kw):
    """The quick preset at this notebook's size, writing into RUNS/name."""
    base = dict(module=module, n_points=N, batch_size=8, warmup_steps=5, log_every=4, ckpt_every=1000,
                ema_decay=0.95, out_dir=os.path.join(RUNS, name))
    return TrainConfig.preset("quick", **{**base, **kw})


# %% [markdown]
# ## A training step opened up
# What `train()` does at step *k* (`clickdiff_lite.train`), here for the contact module at step 0: the batch
# indices are a fixed function of (seed, k) (`batch_indices`), every random draw of the step comes from one
# generator seeded by (seed, k) (`step_generator`), and the batch source is the one `train_module` builds
# (`GraspBatchSource` with the z-rotation augmentation, holding the fields the module declares).

# %%
sub = train_all.subset(perm[:64])
cfg = cfg_for("contact", "step", steps=1)
module = build_module(cfg, sub, hand=hand).train()  # seeded weights, normaliser fitted on sub.mano
source = GraspBatchSource(sub, augment=cfg.augment, hand=hand, fields=list(module.batch_fields))
gen = step_generator(cfg.seed, 0)
batch = source.batch(batch_indices(cfg.seed, 0, len(source), cfg.batch_size), gen, torch.device("cpu"))
noise_state = gen.get_state()  # what training_loss draws next: the time steps and the noise
print("module.batch_fields:", module.batch_fields)
for k, v in batch.items():
    print(f"  {k:<16} {str(tuple(v.shape)):<14} {v.dtype}")

# %% [markdown]
# The diffusion draw (paper Eq. 3, DDPM's forward process): a time step $t \sim U\{0..T-1\}$ and Gaussian noise
# per sample; the noisy parameters $M^t = \sqrt{\bar\alpha_t} M + \sqrt{1-\bar\alpha_t}\,\epsilon$ (standardised MANO
# parameters), and the denoiser's estimate of the clean parameters $\tilde M$ from $M^t$, the object points and the
# contact map; the hand layer turns $\tilde M$ into vertices $\tilde V$ for the geometric terms.

# %%
x0 = module.normalizer.normalize(batch["mano"])
t, noise = sample_timesteps_and_noise(module.schedule, x0, torch.Generator().set_state(noise_state))
x_t = module.schedule.q_sample(x0, t, noise)
x0_hat = module.model_fn(batch["obj_points"])(x_t, t, batch["contact_heatmap"])
verts = module.hand_output(module.normalizer.denormalize(x0_hat).float()).vertices
print("t:", t.tolist())
print("M (standardised)", tuple(x0.shape), "-> M^t", tuple(x_t.shape), "-> M~", tuple(x0_hat.shape),
      "-> V~", tuple(verts.shape))

# %% [markdown]
# **L_R**, paper Eq. 7: $\mathcal{L}_R = \lVert \tilde M - M \rVert_2^2$ (the semantic module's Eq. 6 is the same on
# the contact map). A mean instead of the paper's sum, so it does not grow with the batch:

# %%
print(inspect.getsource(losses.reconstruction_loss))
L_R = losses.reconstruction_loss(x0_hat, x0)
print(f"L_R = {L_R.item():.4f}")

# %% [markdown]
# **L_V**, paper Eq. 10: $\mathcal{L}_V = \lVert \tilde V - V \rVert_2^2$, the predicted hand's vertices against the
# ground truth's, in cm² (`unit`):

# %%
print(inspect.getsource(losses.vertex_loss))
L_V = losses.vertex_loss(verts, batch["hand_vertices"], unit=module.config.unit)
print(f"L_V = {L_V.item():.2f} cm^2")

# %% [markdown]
# **L_TGC**, paper Eq. 5: $\mathcal{L}_{TGC} = \sum_{k=1}^{N} \lVert O(i_k) - H(j_k) \rVert_2$, for each
# (object point, finger) pair the SCM marks as touched, the distance from the point to the finger's touch centroid
# (`clickdiff_lite.tgc.tgc_loss`; averaged over the pairs), in cm:

# %%
print(inspect.getsource(losses.tgc_term))
L_TGC = losses.tgc_term(verts, batch["obj_points"], batch["scm"], module.pads(), unit=module.config.unit)
print(f"L_TGC = {L_TGC.item():.2f} cm")

# %% [markdown]
# **L_contact**, paper Eq. 12: $\mathcal{L}_{contact} = \lambda_\alpha \mathcal{L}_R + \lambda_\beta \mathcal{L}_V +
# \lambda_\theta \mathcal{L}_{TGC}$ with the paper's weights (2, 0.5, 1). It is what `module.training_loss` returns
# for the same batch and the same generator state. (Equation numbers: the paper's LaTeX has no equation labels;
# they count its numbered `equation` / `align` environments in order, the Eq. 4 `align` counting once.)

# %%
w = module.weights
total = w.alpha * L_R + w.beta * L_V + w.theta * L_TGC
loss, logs = module.training_loss(batch, torch.Generator().set_state(noise_state))
print(f"{w.alpha} * {L_R.item():.4f} + {w.beta} * {L_V.item():.2f} + {w.theta} * {L_TGC.item():.2f} = "
      f"{total.item():.3f}; module.training_loss: {loss.item():.3f}", {k: round(float(v), 4) for k, v in logs.items()})
assert torch.allclose(total, loss) and all(torch.allclose(logs[k], v) for k, v in
                                           (("L_R", L_R), ("L_V", L_V), ("L_TGC", L_TGC)))

# %% [markdown]
# One optimiser step, as `train()` takes it: backward, gradient clipping (`grad_clip`), `torch.optim.Adam` at the
# step's learning rate (the warm-up's first step). The loss on the *same* batch with the *same* time steps and noise
# goes down.

# %%
opt = torch.optim.Adam(module.parameters(), lr=learning_rate(cfg, 0), betas=tuple(cfg.betas))
opt.zero_grad()
loss.backward()
torch.nn.utils.clip_grad_norm_(module.parameters(), cfg.grad_clip)
opt.step()
with torch.no_grad():
    after, logs_after = module.training_loss(batch, torch.Generator().set_state(noise_state))
print(f"lr {learning_rate(cfg, 0):.1e}: L_contact {loss.item():.3f} -> {after.item():.3f} on the same batch and noise;",
      "terms after:", {k: round(float(v), 4) for k, v in logs_after.items()})
assert after < loss

# %% [markdown]
# ## Exact resume
# Train 24 steps in one go, and 12 + 12 steps with an interruption (`stop_after=12`, then the same call again):
# the parameters are identical.

# %%
for name in ("straight", "resumed"):
    shutil.rmtree(os.path.join(RUNS, name), ignore_errors=True)
a = train_module(cfg_for("contact", "straight", steps=24), sub, hand=hand, progress=False)
train_module(cfg_for("contact", "resumed", steps=24), sub, hand=hand, progress=False, stop_after=12)
b = train_module(cfg_for("contact", "resumed", steps=24), sub, hand=hand, progress=False)
same = all(torch.equal(x, y) for x, y in zip(a.model.state_dict().values(), b.model.state_dict().values()))
print("interrupted + resumed == uninterrupted:", same)
assert same

# %% [markdown]
# ## Subset size
# The contact module trained with the same number of steps on subsets of growing size (each drawn at random, for
# each seed), scored by its own loss (Eq. 12) on grasps of the **unseen** test objects
# (`clickdiff_lite.pipeline.held_out_loss`: the same time steps and noise for every model). Held-out grasps are
# spread over all 7 test objects (the first test grasps are all mugs).

# %%
held_out = test.subset(torch.randperm(len(test), generator=torch.Generator().manual_seed(1))[:96])
SIZES, SEEDS = SIZE["subsets"], SIZE["seeds"]
t0 = time.perf_counter()
curve, models = {n: [] for n in SIZES}, {}
for seed in SEEDS:
    order = torch.randperm(len(train_all), generator=torch.Generator().manual_seed(seed))
    for n in SIZES:
        r = train_module(cfg_for("contact", f"sub{n}_seed{seed}", steps=SIZE["sub_steps"], lr=3e-3, warmup_steps=10,
                                 log_every=10, seed=seed), train_all.subset(order[:n]), hand=hand, progress=False,
                         resume=False)
        curve[n].append(held_out_loss(r.model, held_out, draws=4, batch=len(held_out)))
        models[n, seed] = r.model
untrained = held_out_loss(build_module(cfg_for("contact", "none"), train_all, hand=hand), held_out, draws=4,
                          batch=len(held_out))
print(f"{len(SIZES) * len(SEEDS)} runs of {SIZE['sub_steps']} steps in {time.perf_counter() - t0:.0f} s; "
      f"held-out L_contact (seeds {SEEDS}); untrained {untrained:.1f}")
for n, v in curve.items():
    print(f"{n:5d} training grasps: {np.mean(v):6.1f}  (" + ", ".join(f"{x:.1f}" for x in v) + ")")
assert all(max(v) < untrained for v in curve.values())
assert np.mean(curve[SIZES[0]]) > max(np.mean(curve[n]) for n in SIZES[1:])  # the smallest subset is the worst

# %% [markdown]
# The curve: the mean over the seeds, the bars their range. A handful of grasps is memorised (at batch 8 the model
# sees each of 6 grasps ~130 times) and does worst on the unseen objects; from a few dozen grasps on, at this number
# of steps, the steps and not the data limit the model, so the curve flattens (measured, seed 0: at 400 steps the 50-,
# 300- and 2,000-grasp models still land within 2 of each other). `CLICKDIFF_PRESET=paper` trains long enough for
# the larger subsets to separate.

# %%
mean = np.array([np.mean(curve[n]) for n in SIZES])
lo, hi = mean - [min(curve[n]) for n in SIZES], [max(curve[n]) for n in SIZES] - mean
fig = Figure(figsize=(4.8, 3.2))
ax = fig.subplots()
ax.errorbar(SIZES, mean, yerr=[lo, hi], fmt="o-", capsize=4, label=f"trained {SIZE['sub_steps']} steps")
ax.plot([], [], " ", label=f"untrained: {untrained:.0f}")
ax.set_xscale("log")
ax.set_xticks(list(SIZES), [str(n) for n in SIZES])
ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())  # only the subset sizes, no overlapping log labels
ax.set_xlabel("training grasps (log scale)"), ax.set_ylabel("held-out L_contact (unseen objects)")
ax.set_ylim(0, 1.25 * max(max(v) for v in curve.values()))
ax.legend(fontsize=8)
ax.set_title(f"contact module: subset size vs held-out loss ({len(SEEDS)} seeds)", fontsize=9)
fig.tight_layout()
fig

# %% [markdown]
# ## Both modules on a small subset, chained by the Dual Generation Framework
# The semantic module trained on the largest subset of seed 0, and that subset's contact module from above, chained
# (paper Eq. 4: at each denoising step the semantic module's clean estimate $\tilde C^0$ conditions the contact
# module's step)
#
# $$\tilde C^{n-1} = \mathcal{CGM}_{seman}(\tilde C^n \mid SCM, O),\qquad
#   \tilde M^{n-1} = \mathcal{CGM}_{cont}(\tilde M^n \mid \tilde C^0, O)$$

# %%
n_sub = SIZES[-1]
big = train_all.subset(torch.randperm(len(train_all), generator=torch.Generator().manual_seed(SEEDS[0]))[:n_sub])
r = train_module(cfg_for("semantic", "sem", steps=SIZE["sem_steps"], batch_size=16, warmup_steps=20, log_every=10,
                         ema_decay=0.98), big, progress=False, resume=False)
sem, con = r.model, models[n_sub, SEEDS[0]]
dual = ClickDiff(sem, con).eval()
torch.manual_seed(0)
scratch = ClickDiff(SemanticModule(n_points=N).eval(),
                    ContactModule(n_points=N, hand=hand).fit_normalizer(big.mano).eval())
ls, us = held_out_loss(sem, held_out, draws=4, batch=len(held_out)), held_out_loss(scratch.semantic, held_out, draws=4,
                                                                                   batch=len(held_out))
print(f"semantic module: {r.seconds:.0f} s ({n_sub} training grasps, N={N}); held-out L_semantic trained {ls:.3f} vs "
      f"untrained {us:.3f}")
assert ls < us

# %% [markdown]
# Dual generation for the SCMs of test grasps of unseen objects (8 grasps per SCM, 20 DDIM steps), scored
# against those grasps with `clickdiff_lite.evaluate.score`.

# %%
K = 8
sdfs = ObjectSDFs.for_samples(SOURCE, "test", test)  # object SDFs for Success Rate and penetration


def run(model, label, data=test):
    """K grasps per test object (its first test grasp's SCM), scored with clickdiff_lite.evaluate.score."""
    rows = torch.tensor([data.object_names.index(o) for o in data.objects])
    rep = rows.repeat_interleave(K)
    cond = data.scm[rep] if model.condition == "scm" else None
    t0 = time.perf_counter()
    _, params = model.sample_batch(data.obj_points[rep], cond, steps=20, generator=torch.Generator().manual_seed(0))
    secs = time.perf_counter() - t0
    out = hand(params)
    v, j = out.vertices.reshape(len(rows), K, -1, 3), out.joints.reshape(len(rows), K, -1, 3)
    m = score(v, j, data, rows, sdfs)
    print(f"{label:<40} CDev {m['cdev_mm']:5.1f} mm  MPJPE {m['mpjpe_mm']:5.1f} mm  SR(|A∩B|/|A|) "
          f"{m['sr_precision_pct']:4.1f} %  penetration {m['penetration_cm']:4.2f} cm  ({len(rep)} grasps, "
          f"{secs:.1f} s)")
    return out.vertices.detach(), m


v_dual, m_dual = run(dual, f"quick dual model ({n_sub} grasps, N={N})")
v_scr, m_scr = run(scratch, f"untrained dual model (N={N})")
assert m_dual["cdev_mm"] < m_scr["cdev_mm"]

# %% [markdown]
# The bundled checkpoint under the same protocol, when present. It was trained at its own N on all training grasps,
# so it is scored on the same test grasps sampled at its N, and once more at this notebook's N (the very points the
# quick model was trained and scored on). Measured here (the last line below): at its own N the bundled checkpoint
# is better on every metric; scored on 64 points, off its training distribution, it falls behind the quick model on
# CDev and MPJPE. So when a quick model beats the checkpoint on a metric, it is because it is evaluated on its own
# training distribution (the point count of the test conditions), not because it is the better model.

# %%
bundled = bundled_checkpoint_dir(SOURCE)
LOWER_IS_BETTER = {"cdev_mm": True, "mpjpe_mm": True, "sr_precision_pct": False, "penetration_cm": True}
if (bundled / "semantic_scm.pt").is_file() and (bundled / "contact.pt").is_file():
    pre = ClickDiff.from_pretrained(bundled, hand=hand)
    data = test if pre.n_points == N else load_samples(SOURCE, "test", pre.n_points)
    v_pre, m_pre = run(pre, f"bundled checkpoint ({bundled.name}, N={pre.n_points})", data)
    _, m_pre_n = run(pre, f"bundled checkpoint at N={N}", test)
    better = {n: [k for k, low in LOWER_IS_BETTER.items() if (m_dual[k] < m[k] if low else m_dual[k] > m[k])]
              for n, m in ((pre.n_points, m_pre), (N, m_pre_n))}
    print(f"the quick model (N={N}) beats the bundled checkpoint scored at N={pre.n_points} (its training N) on "
          f"{better[pre.n_points] or 'no metric'}, and scored at N={N} (the quick model's N, {N / pre.n_points:.0%} "
          f"of the points it was trained with: CDev {m_pre['cdev_mm']:.1f} -> {m_pre_n['cdev_mm']:.1f} mm) on "
          f"{better[N] or 'no metric'}")
    assert m_pre["cdev_mm"] < m_dual["cdev_mm"]  # on its own terms the properly trained model is the better one
else:
    print(f"no bundled checkpoint in {bundled}: skipped")

# %% [markdown]
# One of the quick model's grasps (N = 64 object points, drawn as discs on the object's surface; the SCM's colours
# on the touched ones): expect a hand that cuts into the object (the penetration above).

# %%
rows = torch.tensor([test.object_names.index(o) for o in test.objects])
surface = object_surface(test, int(rows[0]))  # the object's surface behind its points
fig = grasp_figure(test.obj_points[rows[0]].numpy(), hand_vertices=v_dual[0].numpy(), hand_faces=hand.faces,
                   surface=surface, finger_labels=hand.finger_labels, scm=test.scm[rows[0]].numpy(),
                   title=f"dual generation (quick model, N={N}) for an SCM on unseen '{test.objects[0]}'"
                         f" ({'stand-in hand' if hand.is_standin else 'MANO'})")
fig
