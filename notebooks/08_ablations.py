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
#     images: 15
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 08 · Ablations: does each part of ClickDiff do what the paper says?
#
# The paper's ablation study (Sec. 5.3) takes the model apart three ways, on GRAB, and reads MPJPE, CDev and the
# Success Rate of each variant:
#
# | table | what changes | the paper's claim (GRAB, CDev mm) |
# |---|---|---|
# | 3 · contact condition | the Semantic Conditional Module's condition: none, binary map (BM), Gaussian map (GM), SCM | none 70.92 -> BM 68.71 -> GM 62.77 -> **SCM 52.05** (SR 66.35 -> 72.85) |
# | 4 · dual framework | one stage (the grasp straight from the condition) against the two-stage Dual Generation Framework | single-stage SCM 59.91 -> **dual 52.05** (SR +4.62) |
# | 5 · losses | L_TGC and L_V of the contact module, L_C of the semantic module, each off or on | without L_TGC CDev +6.11; L_V steadies MPJPE; L_C helps CDev and SR |
#
# `clickdiff-lite ablate --data synthetic|grab --table condition|dual|losses|sampling|all --seeds 2`
# (`clickdiff_lite.ablate`) reruns them: it trains every variant with the project's training loop (same data, steps
# and seeds; each module cached under a hash of its config, so a rerun trains nothing new), scores all of them on
# the same test conditions with the same sampling seeds (`clickdiff_lite.evaluate`), and prints each table in the
# paper's layout, the paper's figures beside ours, ours as **mean ± std over seeds**. Three more tables:
#
# | table | what it asks |
# |---|---|
# | `baselines` | what a user would pick instead (paper Table 1's GrabNet and GraspTTA columns): a GrabNet-style CVAE, object -> MANO (`clickdiff_lite.models.cvae`), and the same fitted at test time to the SCM's contact (GraspTTA-style, `clickdiff_lite.refine`), trained on the same data |
# | `sampling` | beyond the paper: DDIM steps, the test-time refinement and best-of-K on the full model |
# | `clicks` | beyond the paper: the ground truth's SCM rebuilt from one click per finger, as a user clicks, then with the clicks moved 5 / 10 / 20 mm along the surface: how CDev and SR degrade |
#
# How to read a difference: two rows differ by Δ (the difference of their means); the seed noise of Δ is the
# combined std of the two rows, σ = sqrt(σ_a² + σ_b²). A claim **holds** when Δ points the paper's way and
# |Δ| > 2σ, **does not hold** when it points the other way by more than 2σ, and is **within noise** otherwise
# (marked `~` in the tables). With 2 seeds σ itself is rough: "within noise" means "not shown", not "no effect".
#
# *Honest labels:* the hand is the built-in **stand-in** unless `CLICKDIFF_MANO_DIR` points at real MANO; the
# synthetic "ground truth" grasps come from our own generator; every model here is trained for minutes on a CPU,
# not 600k steps on a GPU. The paper's numbers are printed beside ours to show the direction, **not comparable one
# to one**.

# %%
import os
import time
from pathlib import Path

from IPython.display import Image, display

from clickdiff_lite import ablate
from clickdiff_lite.ablate import AblateConfig, AblationResult, run_ablation
from clickdiff_lite.notebook import notebook_setup

PRESET, SIZE, SOURCE = notebook_setup({"quick": dict(size="tiny", seeds=2), "paper": dict(size="quick", seeds=2)},
                                      threads=1)  # one thread: small tensors, and a shared machine
BUNDLED = Path("..") / "data_samples" / "ablations"
RUNS = os.path.join(os.environ.get("CLICKDIFF_CACHE_DIR", ".cache"), "nb08")
print("bundled results:", sorted(p.name for p in BUNDLED.glob("*")) if BUNDLED.is_dir() else "none")


# %% [markdown]
# ## 1 · The bundled tables
#
# `data_samples/ablations/` holds the tables run at a size that fits a CPU (its README says the command, the steps
# and the time), one JSON and one picture per table and data set. The next cell shows each one that is there and
# says so when it is absent (a checkout without the bundle still runs the rest).

# %%
def show_bundled(data: str):
    """Print the bundled tables of ``data`` and show their pictures; returns the result or None."""
    path = BUNDLED / f"{data}.json"
    if not path.is_file():
        print(f"no bundled ablation for {data} ({path} is absent): skipped; `clickdiff-lite ablate --data {data} "
              f"--table all --json {path}` makes it")
        return None
    res = AblationResult.from_json(path)
    for table in res.tables:
        print(ablate.format_table(res, table), end="\n\n")
        png = BUNDLED / f"{data}_{table}.png"
        if png.is_file():
            display(Image(filename=str(png)))
    print(ablate.format_claims(res))
    print("\n".join(f"* {n}" for n in res.notes))
    return res


bundled = {d: show_bundled(d) for d in ("synthetic", "grab")}

# %% [markdown]
# ## 2 · Table 3, rerun live at CI size
#
# The contact condition of the Semantic Conditional Module: four semantic modules (conditioned on nothing, BM, GM,
# the SCM) in front of the same Contact Conditional Module, for two seeds: ten trainings of a few dozen steps at
# N = 64 object points, then 14 test conditions (2 per unseen object), 2 grasps each. It takes about half a
# minute the first time and seconds after (the modules are cached in `RUNS`). At this size the models have barely
# started learning: the point of the cell is the procedure and how the noise is shown, not the numbers.

# %%
cfg = AblateConfig.sized(SIZE["size"], data=SOURCE, seeds=SIZE["seeds"], out=RUNS, progress=False)
t0 = time.perf_counter()
live = run_ablation(["condition"], cfg)
print(ablate.format_table(live, "condition"))
print(f"\ntrained {len(live.trained)} module(s) now, {len(live.cached)} from the cache; {time.perf_counter() - t0:.0f} s")
rows = {r["key"]: r for r in live.tables["condition"]}
assert list(rows) == ["none", "bm", "gm", "scm"] and all(len(r["values"]["cdev_mm"]) == cfg.seeds for r in rows.values())

# %% [markdown]
# The same table as a picture: per metric a bar per row (ours, the mean; the error bar the std over seeds; a dot
# per seed) and the paper's GRAB figure as a black tick.

# %%
ablate.plot_table(live, "condition")

# %% [markdown]
# ## 3 · The verdicts
#
# Each claim of the paper, as a difference of two rows: ours (a dot, with 2σ of the seed noise either side) and the
# paper's (the tick). A grey dot is within noise, green holds, red does not hold. One picture per bundled data set
# (larger models, more conditions); without the bundle, the live run above.

# %%
judged = {d: r for d, r in bundled.items() if r is not None} or {"live (CI size)": live}
for name, res in judged.items():
    print(f"{name}: {res.config['data']}, {res.config['seeds']} seeds, {res.config['steps']} training steps")
    display(ablate.plot_claims(res))

# %%
for name, res in judged.items():
    verdicts = ablate.claim_verdicts(res)
    counts = {v: sum(c["verdict"] == v for c in verdicts) for v in ("holds", "does not hold", "within noise")}
    print(f"{name}: {counts}")
    for c in verdicts:
        print(f"  - {c['claim']}: ours {c['ours']:+.2f} against a seed noise of {c['noise']:.2f} -> {c['verdict']}")
    assert len(verdicts) >= 5 and sum(counts.values()) == len(verdicts)

# %% [markdown]
# ## What this shows, and what it does not
#
# - **Each claim is read against its own noise.** A difference of a few mm between two rows is routine between two
#   seeds of the same variant here; a claim is only called "holds" above twice that noise.
# - **The live run is too small to judge the paper.** Ten trainings of a few dozen steps learn the rough shape of
#   a grasp, not the contact; the condition barely matters yet, so most claims are within noise at that size. The
#   bundled tables (when present) are the ones to quote.
# - **What the bundled tables say** (600 training steps per module, 2 seeds; `data_samples/ablations/README.md`
#   has every number). Holds on both data sets: any contact condition against none (Table 3, SCM vs none: CDev
#   -20.8 ± 1.8 mm synthetic, -16.2 ± 2.5 mm GRAB; SR up 4-5 points), L_TGC (Table 5, CDev -78.7 ± 2.9 and
#   -23.8 ± 1.5 mm), ClickDiff against the GrabNet-style CVAE (CDev about -40 mm), and the refinement (beyond the
#   paper). Does not hold: the SCM against BM / GM (within noise on synthetic; BM and GM about 8 mm *better* on
#   GRAB), the dual framework against the single stage fed the SCM directly (the single stage is 4.4 / 12.6 mm
#   better), and raw ClickDiff against the CVAE fitted at test time to the SCM (which sees the SCM through the
#   fitting). Within noise: L_C (either way), best-of-4, and one click per finger instead of the ground truth's SCM
#   (moving the clicks 20 mm costs 1.8-2.6 mm of CDev).
# - **Not the paper's setting.** Stand-in hand, synthetic grasps or the 903-frame GRAB subset, minutes of CPU
#   training: a claim that holds here says the mechanism works in our reproduction, not that the paper's
#   magnitudes are reproduced; one that does not hold may need the paper's training length.
# - **Table 4's single-stage rows** feed the condition (BM, GM or the SCM's five finger channels) straight into the
#   Contact Conditional Module (`clickdiff_lite.ablate.SingleStage`); the paper does not say how its single-stage
#   models read the SCM, so this is our reading.
# - **Table 5's "L_C"** is the semantic module's contact-map loss; the paper's text says it improves CDev, its own
#   table shows CDev 66.62 against 59.35 without any loss: the claim is checked as the text states it.
