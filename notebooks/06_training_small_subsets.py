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
# (every random draw of step *k* comes from a generator seeded by (seed, k), so an interrupted run continues
# bit-for-bit), runs on CPU or CUDA (optionally mixed precision) and data-parallel with
# `torchrun --nproc_per_node=P -m clickdiff_lite.cli train ...` (PyTorch DDP). The command line is
# `clickdiff-lite train --module semantic|contact --preset quick|paper --data synthetic|grab`.
#
# This notebook (1) shows the exact resume, (2) trains both modules on a small subset of the training grasps and
# chains them with the **Dual Generation Framework** (paper Eq. 4: at each denoising step the semantic module's
# clean estimate $\tilde C^0$ conditions the contact module's step)
#
# $$\tilde C^{n-1} = \mathcal{CGM}_{seman}(\tilde C^n \mid SCM, O),\qquad
#   \tilde M^{n-1} = \mathcal{CGM}_{cont}(\tilde M^n \mid \tilde C^0, O)$$
#
# and (3) compares subset sizes. *Honest labels:* stand-in hand (not MANO) unless `CLICKDIFF_MANO_DIR` is set;
# at `CLICKDIFF_PRESET=quick` (CI) everything is tiny; the bundled checkpoints (`data_samples/checkpoints/`) are
# the properly trained models.

# %%
import os
import time

import matplotlib.ticker
import torch

from clickdiff_lite import ClickDiff
from clickdiff_lite.data import load_samples, object_surface
from clickdiff_lite.evaluate import ObjectSDFs, score
from clickdiff_lite.hand import load_hand
from clickdiff_lite.models import ContactModule, SemanticModule
from clickdiff_lite.notebook import notebook_setup
from clickdiff_lite.pipeline import bundled_checkpoint_dir, held_out_loss, train_module
from clickdiff_lite.train import TrainConfig
from clickdiff_lite.viz import Figure, grasp_figure

PRESET, SIZE, SOURCE = notebook_setup({
    "quick": dict(n_points=256, sem_steps=300, con_steps=300, subsets=(50, 400)),
    "paper": dict(n_points=512, sem_steps=3000, con_steps=3000, subsets=(100, 400, 1600))})
hand = load_hand()
N = SIZE["n_points"]
train_all = load_samples(SOURCE, "train", N)
test = load_samples(SOURCE, "test", N)
perm = torch.randperm(len(train_all), generator=torch.Generator().manual_seed(0))
print(f"{SOURCE}: {len(train_all)} train grasps, {len(test)} test grasps of unseen objects {test.objects}")
RUNS = os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb06")

# %% [markdown]
# ## Exact resume
# Train 24 steps in one go, and 12 + 12 steps with an interruption (`stop_after=12`, then the same call again):
# the parameters are identical.

# %%
small = train_all.subset(perm[:64])


def cfg_for(module, name, **kw):
    base = dict(module=module, n_points=N, batch_size=8, warmup_steps=5, log_every=4,
                ckpt_every=1000, ema_decay=0.98, out_dir=os.path.join(RUNS, name))
    return TrainConfig.preset("quick", **{**base, **kw})


import shutil  # noqa: E402

for name in ("straight", "resumed"):
    shutil.rmtree(os.path.join(RUNS, name), ignore_errors=True)
a = train_module(cfg_for("contact", "straight", steps=24), small, hand=hand, progress=False)
train_module(cfg_for("contact", "resumed", steps=24), small, hand=hand, progress=False, stop_after=12)
b = train_module(cfg_for("contact", "resumed", steps=24), small, hand=hand, progress=False)
same = all(torch.equal(x, y) for x, y in zip(a.model.state_dict().values(), b.model.state_dict().values()))
print("interrupted + resumed == uninterrupted:", same)
assert same

# %% [markdown]
# ## Both modules on a small subset, chained by the Dual Generation Framework

# %%
n_sub = SIZE["subsets"][-1]
sub = train_all.subset(perm[:n_sub])
t0 = time.perf_counter()
sem = train_module(cfg_for("semantic", "sem", steps=SIZE["sem_steps"], batch_size=16, warmup_steps=30, log_every=10),
                   sub, progress=False, resume=False).model
t_sem = time.perf_counter() - t0
con = train_module(cfg_for("contact", "con", steps=SIZE["con_steps"], batch_size=32, warmup_steps=30, log_every=10),
                   sub, hand=hand, progress=False, resume=False).model
print(f"semantic module: {t_sem:.0f} s, contact module: {time.perf_counter() - t0 - t_sem:.0f} s "
      f"({n_sub} training grasps, N={N})")
dual = ClickDiff(sem, con).eval()
torch.manual_seed(0)
scratch = ClickDiff(SemanticModule(n_points=N).eval(),
                    ContactModule(n_points=N, hand=hand).fit_normalizer(sub.mano).eval())


def own_losses(model, samples):
    """Each module's own training loss on held-out samples (Eq. 11, Eq. 12), the same 3 noise draws for all."""
    return [held_out_loss(m, samples, draws=3) for m in (model.semantic, model.contact)]


(ls, lc), (us, uc) = own_losses(dual, test), own_losses(scratch, test)
print(f"on unseen objects: L_semantic trained {ls:.3f} vs untrained {us:.3f}; L_contact {lc:.2f} vs {uc:.2f}")
assert ls < us and lc < uc

# %% [markdown]
# Dual generation for the SCMs of test grasps of unseen objects (8 grasps per SCM, 20 DDIM steps), scored
# against those grasps. The bundled checkpoint, when present, is shown for comparison.

# %%
rows = torch.tensor([test.object_names.index(o) for o in test.objects])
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
          f"{m['sr_precision_pct']:4.1f} %  penetration {m['penetration_mm']:4.1f} mm  ({len(rep)} grasps, {secs:.1f} s)")
    return out.vertices.detach(), m


v_dual, m_dual = run(dual, f"quick dual model ({n_sub} grasps)")
v_scr, m_scr = run(scratch, "untrained dual model")
assert m_dual["cdev_mm"] < m_scr["cdev_mm"]
bundled = bundled_checkpoint_dir(SOURCE)
if (bundled / "semantic_scm.pt").is_file() and (bundled / "contact.pt").is_file():
    pre = ClickDiff.from_pretrained(bundled, hand=hand)
    data = test if pre.n_points == N else load_samples(SOURCE, "test", pre.n_points)
    v_pre, m_pre = run(pre, f"bundled checkpoint ({bundled.name}, N={pre.n_points})", data)
else:
    print(f"no bundled checkpoint in {bundled}: skipped")

# %%
i = 0
surface = object_surface(test, int(rows[0]))  # the object's surface behind its points
fig = grasp_figure(test.obj_points[rows[0]].numpy(), hand_vertices=v_dual[i].numpy(), hand_faces=hand.faces,
                   surface=surface,
                   finger_labels=hand.finger_labels, scm=test.scm[rows[0]].numpy(),
                   title=f"dual generation (quick model) for an SCM on unseen '{test.objects[0]}'"
                         f" ({'stand-in hand' if hand.is_standin else 'MANO'})")
fig

# %% [markdown]
# ## Subset size
# The contact module trained with the same number of steps on growing subsets: its loss on the unseen objects.
# At CI size (150 steps) the steps, not the data, limit the model, so the subsets land close together (within the
# noise of the loss estimate); `CLICKDIFF_PRESET=paper` trains long enough for the data to matter.

# %%
losses = {}
for n in SIZE["subsets"]:
    r = train_module(cfg_for("contact", f"sub{n}", steps=SIZE["con_steps"] // 2, batch_size=32, warmup_steps=20,
                             log_every=10), train_all.subset(perm[:n]), hand=hand, progress=False, resume=False)
    losses[n] = own_losses(ClickDiff(sem, r.model), test)[1]
    print(f"{n:5d} training grasps: L_contact on unseen objects {losses[n]:.2f} ({r.seconds:.0f} s)")
assert all(v < uc for v in losses.values())

fig = Figure(figsize=(4.5, 3))
ax = fig.subplots()
ax.plot(list(losses), list(losses.values()), "o-")
ax.axhline(uc, color="gray", ls="--", label="untrained")
ax.set_xscale("log"), ax.set_xlabel("training grasps"), ax.set_ylabel("test L_contact"), ax.legend(fontsize=8)
ax.set_xticks(list(losses), [str(n) for n in losses], minor=False)
ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())  # only the subset sizes, no overlapping log labels
ax.set_title("contact module: subset size vs test loss", fontsize=9)
fig.tight_layout()
fig
