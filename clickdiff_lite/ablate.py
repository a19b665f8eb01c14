"""The paper's ablations (Sec. 5.3, Tables 3-5) and a sampling table beyond them, rerun in one call.

``clickdiff-lite ablate --data synthetic|grab --table condition|dual|losses|sampling|all [--seeds 2]`` (issue 15)
trains every variant a table needs, with the project's own training entry points
(:func:`clickdiff_lite.pipeline.train_module`, :func:`clickdiff_lite.train.train`), evaluates them all on the same
test conditions with the same sampling seeds (:func:`clickdiff_lite.evaluate.generate_for_conditions`,
:func:`~clickdiff_lite.evaluate.score`) and prints each table in the paper's layout, the paper's GRAB figures beside
ours (not comparable one to one) and ours as mean ± std over seeds.

=============  ====================================================================================================
``condition``  Table 3: the Semantic Conditional Module's contact condition, none | BM | GM | SCM; the same
               Contact Conditional Module (dual framework) for every row.
``dual``       Table 4: single stage (the contact module conditioned directly on nothing | BM | GM | SCM, no
               semantic module) against dual with SCM (paper Sec. 5.3 "Impact of dual framework", strategies 1-5).
``losses``     Table 5: L_TGC / L_V (contact module, Eq. 12) and L_C (semantic module, Eq. 11) off or on; a weight
               of 0 switches a term off; "on" is the paper weight (TrainConfig's default).
``baselines``  what a user would pick instead (paper Table 1's GrabNet and GraspTTA columns): a GrabNet-style CVAE
               (:mod:`clickdiff_lite.models.cvae`, object -> MANO) and the same followed by test-time contact
               fitting (GraspTTA-style, :mod:`clickdiff_lite.refine` towards the SCM), against ClickDiff.
``sampling``   beyond the paper: DDIM steps, the test-time refinement (:mod:`clickdiff_lite.refine`) and best-of-K
               (ranked by the refinement energy), on the full model; evaluation only, nothing more is trained.
``clicks``     beyond the paper: robustness to imperfect clicks; the full model conditioned on the ground truth's
               SCM rebuilt from one click per finger (as a user clicks), then with each click moved 5 / 10 / 20 mm
               along the surface (:func:`clicked_scm`); scored against the same ground truth.
=============  ====================================================================================================

A *module* is trained once per (config, seed): its folder is ``<out>/<data>/<module>-<hash>`` with the hash of its
TrainConfig (less the folder and device) and its input, so a rerun trains nothing new (the same module serves every
row and table that uses it, e.g. the contact module of Table 3 is also the dual row of Table 4), and an interrupted
run resumes from its last checkpoint (:func:`clickdiff_lite.train.train`). The scores of a (variant, seed) are cached
the same way under ``<out>/<data>/scores/``.

Seed ``s`` of a row trains its modules with seed ``s`` and samples with seed ``s``: every row sees the same test
conditions (:func:`~clickdiff_lite.evaluate.select_conditions`) and the same sampling seeds, and the spread over
seeds (training and sampling noise together) is printed with each mean. A claim's verdict
(:func:`claim_verdicts`) compares the difference of two rows with that noise.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from .constants import N_FINGERS
from .errors import DataError, InputError
from .models.contact_module import ContactModule
from .models.dual import DEFAULT_MODE
from .refine import RefineConfig

__all__ = ["AblateConfig", "Variant", "TABLES", "PAPER", "SIZES", "AblationResult", "SingleStage", "run_ablation",
           "FingerContactModule", "condition_table", "dual_table", "losses_table", "sampling_variants", "format_table", "claim_verdicts",
           "plot_table", "format_claims", "plot_claims"]

#: The tables ``ablate`` knows, in the order ``--table all`` runs them.
TABLES = ("condition", "dual", "losses", "baselines", "sampling", "clicks")

#: The paper's GRAB figures (Tables 3, 4, 5): row key -> (MPJPE mm, CDev mm, SR %).
PAPER = {
    "condition": {"none": (44.87, 70.92, 66.35), "bm": (46.13, 68.71, 67.97), "gm": (43.17, 62.77, 68.47),
                  "scm": (40.57, 52.05, 72.85)},
    "dual": {"single-none": (45.92, 71.07, 66.34), "single-bm": (44.74, 66.28, 66.96),
             "single-gm": (44.81, 62.02, 67.88), "single-scm": (42.54, 59.91, 68.23), "dual-scm": (40.57, 52.05, 72.85)},
    "losses": {"none": (44.11, 59.35, 68.76), "tgc": (42.02, 53.24, 71.87), "v": (40.83, 60.88, 68.87),
               "c": (41.58, 66.62, 68.92), "all": (40.57, 52.05, 72.85)},
    # Table 1, GRAB averages: GrabNet (GN), GraspTTA (GA), ClickDiff
    "baselines": {"cvae": (80.35, 93.95, 55.90), "cvae-tta": (61.36, 81.90, 66.78), "clickdiff": (40.57, 52.05, 72.85)},
}
PAPER_KEYS = ("mpjpe_mm", "cdev_mm", "sr_precision_pct")
PAPER_NOTE = "paper: GRAB, MANO, 600k steps; not comparable one to one"

#: The columns of every table: metric key -> (header, lower is better).
COLUMNS = {"mpjpe_mm": ("MPJPE (mm)", True), "cdev_mm": ("CDev (mm)", True),
           "sr_precision_pct": ("SR |A∩B|/|A| (%)", False), "sr_iou_pct": ("SR IoU (%)", False),
           "penetration_cm": ("Pen. (cm)", True)}

#: Named sizes: "tiny" runs in CI in seconds, "quick" on a laptop CPU in about an hour per table.
SIZES = {
    "tiny": dict(n_points=64, batch_size=16, steps=40, max_per_object=2, n_per_condition=2, sample_steps=5,
                 metric_points=256, sampling_steps=(2, 5, 10), best_of=2),
    "quick": dict(n_points=128, batch_size=32, steps=1500, max_per_object=8, n_per_condition=4, sample_steps=None,
                  metric_points=2048, sampling_steps=(10, 25, 40, 1000), best_of=4),
}


@dataclass(frozen=True)
class AblateConfig:
    """What every variant of an ablation shares.

    data: "synthetic" | "grab" (train split for training, test split for the scores). seeds: training and sampling
    seeds 0..seeds-1 (>= 2 for a spread). steps / batch_size / n_points / lr: the training of every module (the
    quick preset otherwise; EMA decay ``min(0.999, 1 - 10 / steps)``). max_per_object / n_per_condition: test
    conditions per object and grasps per condition. sampler / sample_steps: DDIM with ``sample_steps`` (None: the
    default 40) or DDPM. metric_points: the test points the metrics use. sampling_steps / best_of: the rows of the
    "sampling" table. out: the folder of the cached modules and scores. progress: tqdm bars.
    """

    data: str = "synthetic"
    seeds: int = 2
    steps: int = 1500
    batch_size: int = 32
    n_points: int = 128
    lr: float = 1e-3
    max_per_object: int = 8
    n_per_condition: int = 4
    sampler: str = "ddim"
    sample_steps: Optional[int] = None
    metric_points: int = 2048
    sampling_steps: tuple[int, ...] = (10, 25, 40, 1000)
    best_of: int = 4
    out: str = "runs/ablate"
    progress: bool = True

    def __post_init__(self):
        if self.data not in ("synthetic", "grab"):
            raise InputError(f"data must be 'synthetic' or 'grab', got {self.data!r}.")
        for name in ("seeds", "steps", "batch_size", "max_per_object", "n_per_condition", "best_of"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"AblateConfig.{name} must be an integer >= 1, got {v!r}.")

    @classmethod
    def sized(cls, size: str = "quick", **overrides) -> "AblateConfig":
        """The config of a named size (:data:`SIZES`), with ``overrides`` (None values are ignored)."""
        if size not in SIZES:
            raise InputError(f"size must be one of {sorted(SIZES)}, got {size!r}.")
        return cls(**{**SIZES[size], **{k: v for k, v in overrides.items() if v is not None}})

    def train_config(self, module: str, seed: int, **overrides):
        """The :class:`~clickdiff_lite.train.TrainConfig` of one module of a variant (out_dir set later)."""
        from .train import TrainConfig

        steps = self.steps
        base = dict(module=module, data=self.data, n_points=self.n_points, batch_size=self.batch_size, steps=steps,
                    lr=self.lr, warmup_steps=min(100, steps // 10), ema_decay=min(0.999, 1.0 - 10.0 / steps),
                    log_every=max(1, steps // 20), ckpt_every=max(50, steps // 5), seed=int(seed), device="cpu")
        return TrainConfig.preset("quick", **{**base, **overrides})


@dataclass(frozen=True)
class Variant:
    """One row of a table: ``key`` (its id in :data:`PAPER`), ``label``, ``flags`` (the paper's check-mark
    columns), the semantic module's TrainConfig overrides (None: no semantic module, single stage), the contact
    module's overrides, ``single_input``: the samples' field ("binary" | "gaussian" | "scm") a single-stage contact
    module reads instead of the contact map (None: the map, or nothing with ``use_contact_map=False``), and
    ``sampling``: evaluation settings (steps, refine, best_of); ``baseline``: "cvae" for the GrabNet-style CVAE
    (``contact`` then holds its TrainConfig overrides)."""

    key: str
    label: str
    flags: dict[str, bool]
    semantic: Optional[dict[str, Any]]
    contact: dict[str, Any]
    single_input: Optional[str] = None
    sampling: dict[str, Any] = field(default_factory=dict)
    baseline: Optional[str] = None


# ------------------------------------------------------------------------------------------------- the tables
def condition_table() -> list[Variant]:
    """Table 3 (paper Sec. 5.3, "Impact of contact condition"): the semantic module conditioned on nothing, the
    binary map (BM), the Gaussian map (GM) or the SCM; the same contact module (dual framework) for all."""
    flags = {"none": (0, 0, 0), "bm": (1, 0, 0), "gm": (0, 1, 0), "scm": (0, 0, 1)}
    names = {"none": "no condition", "bm": "BM", "gm": "GM", "scm": "SCM (ClickDiff)"}
    return [Variant(c, names[c], dict(zip(("BM", "GM", "SCM"), map(bool, f))), dict(condition=c), {})
            for c, f in flags.items()]


def dual_table() -> list[Variant]:
    """Table 4 (paper Sec. 5.3, "Impact of dual framework"): single stage, the contact module conditioned directly
    on nothing (strategy 4), BM (1), GM (2) or the SCM (3, its 5 finger channels), against the Dual Generation
    Framework with SCM (5)."""
    rows = [Variant("single-none", "single, no condition", dict(Frame="Single", BM=False, GM=False, SCM=False),
                    None, dict(use_contact_map=False))]
    for key, fld, f in (("bm", "binary", (1, 0, 0)), ("gm", "gaussian", (0, 1, 0)), ("scm", "scm", (0, 0, 1))):
        rows.append(Variant(f"single-{key}", f"single, {key.upper()}",
                            dict(Frame="Single", **dict(zip(("BM", "GM", "SCM"), map(bool, f)))), None, {},
                            single_input=fld))
    rows.append(Variant("dual-scm", "dual, SCM (ClickDiff)", dict(Frame="Dual", BM=False, GM=False, SCM=True),
                        dict(condition="scm"), {}))
    return rows


def losses_table() -> list[Variant]:
    """Table 5 (paper Sec. 5.3, "Impact of loss selection"): L_TGC and L_V of the contact module (Eq. 12) and L_C
    of the semantic module (Eq. 11) each off (weight 0) or at the paper weight (TrainConfig's default)."""
    from .train import TrainConfig

    d = TrainConfig()
    rows = []
    for key, (tgc, v, c) in (("none", (0, 0, 0)), ("tgc", (1, 0, 0)), ("v", (0, 1, 0)), ("c", (0, 0, 1)),
                             ("all", (1, 1, 1))):
        label = {"none": "none", "all": "all three (ClickDiff)"}.get(key, {"tgc": "L_TGC", "v": "L_V", "c": "L_C"}
                                                                    .get(key))
        rows.append(Variant(key, label, {"L_TGC": bool(tgc), "L_V": bool(v), "L_C": bool(c)},
                            dict(condition="scm", lambda_beta=d.lambda_beta if c else 0.0),
                            dict(lambda_theta=d.lambda_theta if tgc else 0.0, lambda_beta=d.lambda_beta if v else 0.0)))
    return rows


def baselines_table() -> list[Variant]:
    """Baselines a user would pick instead (issue 15; paper Table 1's GN and GA columns), trained on the same data:
    the GrabNet-style CVAE (object only, no contact condition), the same CVAE's samples fitted at test time to the
    SCM's contact (GraspTTA-style: GraspTTA fits to the contact its ContactNet predicts; ours fits with
    :mod:`clickdiff_lite.refine` to the given SCM), ClickDiff, and ClickDiff with the same fitting (beyond the
    paper)."""
    return [Variant("cvae", "GrabNet-style CVAE", {"SCM": False, "TTA": False}, None, {}, baseline="cvae"),
            Variant("cvae-tta", "CVAE + contact fitting (GraspTTA-style)", {"SCM": True, "TTA": True}, None, {},
                    baseline="cvae", sampling=dict(refine=True)),
            Variant("clickdiff", "ClickDiff (SCM, dual)", {"SCM": True, "TTA": False}, dict(condition="scm"), {}),
            Variant("clickdiff-refine", "ClickDiff + refinement", {"SCM": True, "TTA": True}, dict(condition="scm"),
                    {}, sampling=dict(refine=True))]


def sampling_variants(cfg: AblateConfig) -> list[Variant]:
    """The "sampling" table (beyond the paper): the full model sampled with DDIM at each of ``cfg.sampling_steps``
    steps and at ``cfg.sample_steps`` (the reference row, "ddim<k>"), then at those steps with the test-time
    refinement, with best-of-K (K = ``cfg.best_of`` candidates per grasp, ranked by the refinement energy) and with
    both."""
    full = dict(condition="scm")
    steps = sorted({*cfg.sampling_steps, _default_steps(cfg.sample_steps)})
    rows = [Variant(f"ddim{k}", f"DDIM {k} steps", {}, full, {}, sampling=dict(steps=k)) for k in steps]
    for key, label, s in (("refine", "+ refinement", dict(refine=True)),
                          ("bestof", f"best of {cfg.best_of}", dict(best_of=cfg.best_of)),
                          ("bestof-refine", f"best of {cfg.best_of} + refinement", dict(best_of=cfg.best_of, refine=True))):
        rows.append(Variant(key, label, {}, full, {}, sampling=s))
    return rows


#: The click displacements of the "clicks" table (m).
CLICK_JITTER = (0.005, 0.010, 0.020)


def clicks_variants() -> list[Variant]:
    """The "clicks" table (beyond the paper; issue 15 Deliver 3): the full model given the ground truth's SCM, the
    SCM rebuilt from one click per touching finger, and that with each click moved by :data:`CLICK_JITTER`."""
    full = dict(condition="scm")
    rows = [Variant("gt-scm", "SCM of the ground truth", {}, full, {}),
            Variant("clicks", "one click per finger", {}, full, {}, sampling=dict(clicks=0.0))]
    rows += [Variant(f"clicks-{j * 1000:.0f}mm", f"one click per finger, moved {j * 1000:.0f} mm", {}, full, {},
                     sampling=dict(clicks=j)) for j in CLICK_JITTER]
    return rows


def clicked_scm(points, normals, scm, jitter: float = 0.0, seed: int = 0, k: int = 16):
    """The SCM (N, 5) a user would make of ``scm`` (N, 5) on ``points`` / ``normals`` (N, 3): one click per touching
    finger at the centroid of its touched points (:func:`clickdiff_lite.contact.clicks_from_scm`), moved by
    ``jitter`` metres in a seeded random direction of the surface's tangent plane and snapped to the nearest point,
    with the radius that covers as many points as the finger touched (``ClickSCM.radius_covering``; the rule of
    :func:`clickdiff_lite.evaluate.grab_click_rebuild_iou`)."""
    from .contact import ClickSCM, clicks_from_scm

    pts, nrm = np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64)
    rng = np.random.default_rng(seed)
    clicker = ClickSCM(pts, nrm, k=k, max_radius=0.05, precompute_max=0)
    for loc, f in clicks_from_scm(scm, pts):
        j = int(np.argmin(np.linalg.norm(pts - loc, axis=1)))
        if jitter > 0:
            d = rng.normal(size=3)
            d -= (d @ nrm[j]) * nrm[j]  # along the surface
            j = int(np.argmin(np.linalg.norm(pts - (pts[j] + jitter * d / max(np.linalg.norm(d), 1e-12)), axis=1)))
        r = clicker.radius_covering(j, int(np.asarray(scm)[:, f].sum()))
        clicker.click(j, f, radius=min(max(r, 1e-6), clicker.max_radius))
    return clicker.scm


def variants_of(table: str, cfg: AblateConfig) -> list[Variant]:
    """The rows of ``table`` (one of :data:`TABLES`)."""
    makers = {"condition": condition_table, "dual": dual_table, "losses": losses_table, "baselines": baselines_table,
              "sampling": lambda: sampling_variants(cfg), "clicks": clicks_variants}
    if table not in makers:
        raise InputError(f"table must be one of {list(TABLES)} or 'all', got {table!r}.")
    return makers[table]()


#: The reference row each table's differences are taken against (the paper's bold row; "sampling": the DDIM row
#: at the config's sampling steps).
REFERENCE = {"condition": "scm", "dual": "dual-scm", "losses": "all", "baselines": "clickdiff", "sampling": "default",
             "clicks": "gt-scm"}


def _default_steps(sample_steps: Optional[int]) -> int:
    from .models.dual import DEFAULT_DDIM_STEPS

    return int(sample_steps or DEFAULT_DDIM_STEPS)


def _row_key(result: "AblationResult", table: str, key: str) -> str:
    """``key``, with "default" of the sampling table resolved to its reference DDIM row."""
    return f"ddim{_default_steps(result.config['sample_steps'])}" if (table, key) == ("sampling", "default") else key


# ------------------------------------------------------------------------------------------------- single stage
class SingleStage:
    """A single-stage grasp generator (Table 4, strategies 1-3): the Contact Conditional Module conditioned
    directly on the samples' ``field`` (BM (B, n), GM (B, n) or SCM (B, n, 5)) instead of a generated contact map;
    no semantic module. It offers what :func:`clickdiff_lite.evaluate.generate_for_conditions` uses of a
    ClickDiff (``semantic`` None, ``sample_batch``, ``hand``, ``device``, ``n_points``); pass the condition as
    its ``contact_maps``."""

    semantic = None

    def __init__(self, contact, field: str):
        self.contact, self.field = contact, field

    @property
    def n_points(self) -> int:
        return self.contact.n_points

    @property
    def device(self) -> torch.device:
        return self.contact.normalizer.mean.device

    @property
    def condition(self) -> str:
        return self.field

    def hand(self):
        return self.contact.hand(self.device)

    @torch.no_grad()
    def sample_batch(self, obj_points, cond=None, *, sampler="ddim", steps=None, generator=None, contact_map=None,
                     **_):
        """(None, MANO params (B, 61)) for object points (B, n, 3) and the condition ``contact_map``."""
        if contact_map is None:
            raise InputError(f"this single-stage model reads the samples' {self.field!r}: pass it as contact_map.")
        from .models.dual import DEFAULT_DDIM_STEPS

        steps = steps if steps is not None or sampler != "ddim" else DEFAULT_DDIM_STEPS
        return None, self.contact.sample(obj_points.to(self.device), contact_map.to(self.device).float(),
                                         sampler=sampler, steps=steps, generator=generator)


class FingerContactModule(ContactModule):
    """The Contact Conditional Module reading the SCM's 5 finger channels (B, N, 5) where the dual model reads the
    contact map (B, N): Table 4's single stage with SCM, the same network with a wider first layer. (Built here,
    not through ``net={"contact_channels": 5}``, which the module's own channel count overrides.)"""

    def __init__(self, config=None, *, hand=None, **overrides):
        from .models.denoisers import ContactDenoiser

        super().__init__(config, hand=hand, **overrides)
        self.net_config = dataclasses.replace(self.net_config, contact_channels=N_FINGERS)
        self.net = ContactDenoiser(self.net_config)


def _contact_module_class(single_input: Optional[str]):
    """The contact module class of a variant: :class:`FingerContactModule` for the single stage on the SCM."""
    return FingerContactModule if single_input == "scm" else ContactModule


class _InputAsContactMap:
    """A batch source whose ``contact_heatmap`` is the samples' ``field`` (BM, GM or SCM): how a single-stage
    contact module is trained on the condition itself (rotation-invariant, so the augmentation keeps it)."""

    def __init__(self, source, field: str):
        self.source, self.field = source, field

    def __len__(self) -> int:
        return len(self.source)

    @property
    def fields(self):
        return (*self.source.fields, "contact_heatmap")

    def batch(self, indices, generator, device):
        out = self.source.batch(indices, generator, device)
        out["contact_heatmap"] = out[self.field]
        return out


# ------------------------------------------------------------------------------------------------- training cache
def score_spec(modules: list, eval_config: dict, sampling: dict, seed: int) -> dict:
    """What a variant's cached scores depend on (hashed into the cache file's name): its modules, the evaluation
    config, its sampling settings and the seed, and, when it refines or ranks candidates (best-of-K), the
    refinement's config (so a change of :class:`~clickdiff_lite.refine.RefineConfig`'s defaults re-scores those
    variants, and only those)."""
    spec = {"modules": modules, "eval": eval_config, "sampling": sampling, "seed": seed}
    if sampling.get("refine") or int(sampling.get("best_of", 1)) > 1:
        spec["refine"] = dataclasses.asdict(RefineConfig())
    return spec


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _module_key(train_cfg, single_input: Optional[str]) -> str:
    d = train_cfg.to_dict()
    for k in ("out_dir", "device", "precision"):
        d.pop(k, None)
    return f"{train_cfg.module}-{_digest({'config': d, 'input': single_input})}"


class _Trainer:
    """Trains (or loads from the cache) the modules of the variants, one folder per module key."""

    def __init__(self, cfg: AblateConfig, root: Path):
        from .hand import load_hand
        from .pipeline import load_training_samples

        self.cfg, self.root = cfg, root
        self.hand = load_hand()
        self.samples = load_training_samples(cfg.data, "train", cfg.n_points)
        self.trained: list[str] = []
        self.cached: list[str] = []
        self._loaded: dict[str, Any] = {}

    def specs(self, v: Variant, seed: int) -> list[tuple[str, Any, Optional[str]]]:
        """(key, TrainConfig, single input) of the modules of variant ``v`` at ``seed``."""
        if v.baseline == "cvae":
            c = self.cfg.train_config("cvae", seed, **v.contact)
            return [(_module_key(c, None), c, None)]
        out = []
        if v.semantic is not None:
            c = self.cfg.train_config("semantic", seed, **v.semantic)
            out.append((_module_key(c, None), c, None))
        c = self.cfg.train_config("contact", seed, **v.contact)
        out.append((_module_key(c, v.single_input), c, v.single_input))
        return out

    def module(self, key: str, train_cfg, single_input: Optional[str]):
        """The trained module of ``key``: from memory, from ``<root>/<key>/last.pt`` when it reached its steps, or
        trained now (resuming a partial checkpoint)."""
        if key in self._loaded:
            return self._loaded[key]
        from .models.cvae import GraspCVAE
        from .models.semantic_module import SemanticModule
        from .train import load_checkpoint

        folder = self.root / key
        cfg = dataclasses.replace(train_cfg, out_dir=str(folder))
        ckpt = folder / "last.pt"
        if ckpt.is_file() and int(load_checkpoint(ckpt)["step"]) >= cfg.steps:
            self.cached.append(key)
            cls = {"semantic": SemanticModule, "contact": _contact_module_class(single_input),
                   "cvae": GraspCVAE}[cfg.module]
            kw = {} if cfg.module == "semantic" else dict(hand=self.hand)
            module = cls.from_checkpoint(ckpt, **kw)
        else:
            module = self._train(cfg, single_input).model
            self.trained.append(key)
            from ._io import atomic_write_text

            atomic_write_text(folder / "variant.json", json.dumps({"key": key, "input": single_input,
                                                                   "config": cfg.to_dict()}, indent=2))
        self._loaded[key] = module.eval()
        return module

    def _train(self, cfg, single_input: Optional[str]):
        from .pipeline import train_module

        if single_input is None:  # semantic, contact and the CVAE: pipeline.build_module knows them
            return train_module(cfg, self.samples, hand=self.hand, progress=False)
        from .data.dataset import GraspBatchSource
        from .train import train

        cls = _contact_module_class(single_input)
        with torch.random.fork_rng(devices=[]):  # seeded initial weights, as build_module
            torch.manual_seed(int(cfg.seed))
            module = cls.from_train_config(cfg, hand=self.hand).fit_normalizer(self.samples.mano)
        fields = [single_input if f == "contact_heatmap" else f for f in module.batch_fields]
        source = GraspBatchSource(self.samples, augment=cfg.augment, hand=self.hand, fields=list(dict.fromkeys(fields)))
        return train(cfg, module, _InputAsContactMap(source, single_input), progress=False)

    def model(self, v: Variant, seed: int):
        """The generator of variant ``v`` at ``seed``: a ClickDiff (dual, or the unconditioned single stage) or a
        :class:`SingleStage`."""
        from .models.dual import ClickDiff

        mods = [self.module(*s) for s in self.specs(v, seed)]
        if v.baseline is not None:
            return mods[0]
        if v.semantic is not None:
            return ClickDiff(mods[0], mods[1]).eval()
        if v.single_input is not None:
            return SingleStage(mods[0], v.single_input)
        return ClickDiff(None, mods[0]).eval()


# ------------------------------------------------------------------------------------------------- evaluation
class _Scorer:
    """The test conditions, samples and SDFs every variant is scored on."""

    def __init__(self, cfg: AblateConfig):
        from .data import load_samples
        from .evaluate import ObjectSDFs, select_conditions

        self.cfg = cfg
        self.metric = load_samples(cfg.data, "test", cfg.metric_points)
        self.cond = self.metric if cfg.n_points == cfg.metric_points else load_samples(cfg.data, "test", cfg.n_points)
        if self.cond.object_names != self.metric.object_names or not torch.equal(self.cond.mano, self.metric.mano):
            raise DataError(f"the {cfg.data} test samples at N={cfg.n_points} and N={cfg.metric_points} are not the "
                            "same grasps in the same order; clear the features cache (cache_dir()/features).")
        self.sdfs = ObjectSDFs.for_samples(cfg.data, "test", self.metric)
        self.rows = select_conditions(self.metric.object_names, cfg.max_per_object)

    def eval_config(self, seed: int, n_per_condition: int, steps):
        from .evaluate import EvalConfig

        c = self.cfg
        return EvalConfig(n_per_condition=n_per_condition, max_per_object=c.max_per_object, sampler=c.sampler,
                          steps=steps, metric_points=c.metric_points, seed=int(seed), refine=False,
                          diagnostics=False, calibration=False, volume=False)

    def score(self, model, v: Variant, seed: int) -> dict[str, float]:
        from .evaluate import generate_for_conditions, refine_for_conditions, score

        s = v.sampling
        K = int(s.get("best_of", 1))
        n = self.cfg.n_per_condition
        ecfg = self.eval_config(seed, n * K, s.get("steps", self.cfg.sample_steps))
        maps = getattr(self.cond, model.field) if isinstance(model, SingleStage) else None
        cond = self.cond if "clicks" not in s else self._clicked(float(s["clicks"]), seed)
        t0 = time.perf_counter()
        mano, verts, joints, _ = generate_for_conditions(model, cond, self.rows, ecfg, contact_maps=maps)
        if K > 1:
            mano, verts, joints = self._best_of(model, mano, verts, joints, n)
        if s.get("refine"):
            mano, verts, joints, _ = refine_for_conditions(model, mano, self.metric, self.rows, sdfs=self.sdfs)
        seconds = time.perf_counter() - t0
        out = score(verts, joints, self.metric, self.rows, self.sdfs, volume=False)
        return {k: float(out[k]) for k in (*COLUMNS, "contact_ratio_pct", "diversity_mm")} | {"seconds": seconds}

    def _clicked(self, jitter: float, seed: int):
        """The conditioning samples with the SCM of each test condition rebuilt from clicks (:func:`clicked_scm`,
        seeded by the condition and ``seed``)."""
        scm = self.cond.scm.clone()
        for r in self.rows.tolist():
            scm[r] = clicked_scm(self.cond.obj_points[r], self.cond.obj_normals[r], self.cond.scm[r], jitter,
                                 seed=seed * 100_003 + r)
        return dataclasses.replace(self.cond, scm=scm)

    def _best_of(self, model, mano, verts, joints, keep: int):
        """Per condition, the ``keep`` of its candidates with the lowest refinement energy that differ
        (:func:`clickdiff_lite.refine.select_best_of`); the energy is the one :meth:`ClickDiff.generate` ranks by
        (``rank="raw"``: of each candidate as the refinement starts it, rigidly aligned onto the SCM)."""
        from .refine import GraspEnergy, select_best_of, starting_params

        hand = model.hand()
        pads = model.contact.pads()  # the hand's TGC pads, once
        picks = []
        for j, r in enumerate(self.rows.tolist()):
            energy = GraspEnergy(hand, self.metric.obj_points[r], self.metric.scm[r], sdf=self.sdfs.for_row(r),
                                 pads=pads)
            with torch.no_grad():
                e = energy.total(starting_params(mano[j].to(model.device), energy)).cpu()
            picks.append(select_best_of(e, joints[j], keep))
        idx = torch.stack(picks)
        take = lambda x: torch.stack([x[j, idx[j]] for j in range(len(idx))])  # noqa: E731
        return take(mano), take(verts), take(joints)


# ------------------------------------------------------------------------------------------------- the run
@dataclass
class AblationResult:
    """What :func:`run_ablation` returns: ``tables`` name -> rows (``key``, ``label``, ``flags``, ``values``
    metric -> per-seed list, ``mean``, ``std`` (ddof 1; NaN for one seed), ``paper`` (MPJPE, CDev, SR) or None),
    the module keys ``trained`` now and those ``cached``, the config and the wall time."""

    config: dict[str, Any]
    tables: dict[str, list[dict[str, Any]]]
    trained: list[str]
    cached: list[str]
    seconds: float
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> str:
        from .evaluate import _jsonable

        return json.dumps(_jsonable(dataclasses.asdict(self) | {"claims": claim_verdicts(self)}), indent=2)

    def write_json(self, path) -> Path:
        from ._io import atomic_write_text

        return atomic_write_text(Path(path), self.to_json())

    @classmethod
    def from_json(cls, path) -> "AblationResult":
        """A result written by :meth:`write_json` (``--json``); missing numbers (JSON null) come back as NaN."""
        d = json.loads(Path(path).read_text())
        for rows in d["tables"].values():
            for r in rows:
                for part in ("mean", "std"):
                    r[part] = {k: float("nan") if v is None else v for k, v in r[part].items()}
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def _mean_std(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), (float(a.std(ddof=1)) if len(a) > 1 else float("nan"))


def run_ablation(tables=("condition",), cfg: AblateConfig = AblateConfig()) -> AblationResult:
    """Train (or load) and score every variant of ``tables`` (names of :data:`TABLES`, or "all") at every seed;
    returns the :class:`AblationResult`. A tqdm bar counts the (variant, seed) pairs."""
    from tqdm.auto import tqdm

    from ._io import atomic_write_text

    tables = list(TABLES) if tables == "all" or "all" in tables else list(tables)
    variants = {t: variants_of(t, cfg) for t in tables}
    t0 = time.perf_counter()
    root = Path(cfg.out) / cfg.data
    trainer, scorer = _Trainer(cfg, root), _Scorer(cfg)
    ecfg = dataclasses.asdict(scorer.eval_config(0, cfg.n_per_condition, cfg.sample_steps)) | {"seed": None}
    ecfg["mode"] = ecfg["mode"] or DEFAULT_MODE  # the mode in use, so a change of the default re-scores
    jobs = [(t, v, s) for t in tables for v in variants[t] for s in range(cfg.seeds)]
    scores: dict[tuple[str, str, int], dict[str, float]] = {}
    for t, v, s in tqdm(jobs, desc="ablation variants", disable=not cfg.progress, dynamic_ncols=True):
        keys = [k for k, _, _ in trainer.specs(v, s)]
        cache = root / "scores" / f"{_digest(score_spec(keys, ecfg, v.sampling, s))}.json"
        if cache.is_file():
            trainer.cached.extend(k for k in keys if k not in trainer.cached)
            scores[(t, v.key, s)] = json.loads(cache.read_text())
            continue
        scores[(t, v.key, s)] = scorer.score(trainer.model(v, s), v, s)
        atomic_write_text(cache, json.dumps(scores[(t, v.key, s)]))
    out = {}
    for t in tables:
        rows = []
        for v in variants[t]:
            per = [scores[(t, v.key, s)] for s in range(cfg.seeds)]
            vals = {k: [p[k] for p in per] for k in per[0]}
            paper = PAPER.get(t, {}).get(v.key)
            rows.append(dict(key=v.key, label=v.label, flags=v.flags, values=vals,
                             mean={k: _mean_std(x)[0] for k, x in vals.items()},
                             std={k: _mean_std(x)[1] for k, x in vals.items()},
                             paper=None if paper is None else dict(zip(PAPER_KEYS, paper))))
        out[t] = rows
    hand = "stand-in hand (not MANO)" if bool(scorer.metric.meta.get("hand_is_standin", True)) else "MANO"
    notes = [f"{cfg.data} test split: {len(scorer.rows)} conditions (SCM of ground-truth grasps) on "
             f"{len(set(scorer.metric.object_names[int(i)] for i in scorer.rows))} unseen objects, "
             f"{cfg.n_per_condition} grasps each; {cfg.seeds} seeds (training and sampling seed s for every row); "
             f"{cfg.steps} training steps of batch {cfg.batch_size} at N={cfg.n_points}; {hand}.",
             f"Ours: mean ± std over seeds; '~' marks a difference to the reference row within 2 std of the seed "
             f"noise. {PAPER_NOTE}."]
    return AblationResult(config=dataclasses.asdict(cfg), tables=out, trained=list(trainer.trained),
                          cached=sorted(set(trainer.cached) - set(trainer.trained)),
                          seconds=time.perf_counter() - t0, notes=notes)


# ------------------------------------------------------------------------------------------------- printing
TITLES = {"condition": "Table 3 · contact condition of the Semantic Conditional Module",
          "dual": "Table 4 · dual framework against single stage",
          "losses": "Table 5 · loss selection",
          "baselines": "Baselines · what a user would pick instead (paper Table 1: GrabNet, GraspTTA)",
          "clicks": "Imperfect clicks (beyond the paper) · the full model on SCMs rebuilt from clicks",
          "sampling": "Sampling (beyond the paper) · DDIM steps, refinement, best-of-K on the full model"}


def _noise(a: float, b: float) -> float:
    """The noise of a difference of two rows' means: the combined std of the two (NaN with one seed)."""
    return math.sqrt(a * a + b * b) if math.isfinite(a) and math.isfinite(b) else float("nan")


def format_table(result: AblationResult, table: str) -> str:
    """One table as text, in the paper's layout: its check-mark columns, then per metric ours (mean ± std over
    seeds) and, for Tables 3-5, the paper's GRAB figure; last, CDev minus the reference row's (the paper's bold
    row), marked '~' when within 2 std of the seed noise."""
    rows = result.tables[table]
    ref = next((r for r in rows if r["key"] == _row_key(result, table, REFERENCE[table])), None)
    flag_names = list(rows[0]["flags"])
    has_paper = any(r["paper"] for r in rows)

    def mark(v):
        if isinstance(v, str):
            return v
        return "✓" if v else "✗"

    label_w = max(len("variant"), *(len(r["label"]) for r in rows))
    heads = ["variant".ljust(label_w)] + [f"{n:^6}" for n in flag_names]
    for k, (h, low) in COLUMNS.items():
        heads.append(f"{h + (' ↓' if low else ' ↑'):>17}")
        if has_paper and k in PAPER_KEYS:
            heads.append(f"{'paper':>7}")
    heads.append(f"{'ΔCDev vs ref':>15}")
    lines = [TITLES[table] + f" ({result.config['data']}, {result.config['seeds']} seeds)", "  ".join(heads)]
    lines.append("-" * len(lines[1]))
    for r in rows:
        cells = [r["label"].ljust(label_w)] + [f"{mark(r['flags'][n]):^6}" for n in flag_names]
        for k in COLUMNS:
            m, s = r["mean"][k], r["std"][k]
            cells.append(f"{m:>9.2f} ± {s:<5.2f}" if math.isfinite(s) else f"{m:>17.2f}")
            if has_paper and k in PAPER_KEYS:
                cells.append(f"{r['paper'][k]:>7.2f}" if r["paper"] else f"{'-':>7}")
        if ref is None or r is ref:
            cells.append(f"{'(reference)' if r is ref else '':>15}")
        else:
            d = r["mean"]["cdev_mm"] - ref["mean"]["cdev_mm"]
            n = _noise(r["std"]["cdev_mm"], ref["std"]["cdev_mm"])
            tag = "~" if math.isfinite(n) and abs(d) <= 2 * n else " "
            cells.append(f"{d:>+8.2f}{tag} ±{n:<4.1f}" if math.isfinite(n) else f"{d:>+15.2f}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


#: The paper's claims, per table (and what we expect of the tables beyond the paper): (text, row, against row,
#: metric, the sign expected of row minus against row (-1: row lower)).
CLAIMS = {
    "condition": [("SCM lowers CDev against no condition (paper -18.87 mm)", "scm", "none", "cdev_mm", -1),
                  ("SCM lowers CDev against BM (paper -16.66 mm)", "scm", "bm", "cdev_mm", -1),
                  ("SCM lowers CDev against GM (paper -10.72 mm)", "scm", "gm", "cdev_mm", -1),
                  ("SCM raises SR against no condition (paper +6.50 %)", "scm", "none", "sr_precision_pct", 1),
                  ("SCM lowers MPJPE against no condition (paper -4.30 mm)", "scm", "none", "mpjpe_mm", -1)],
    "dual": [("dual lowers CDev against single stage with SCM (paper -7.86 mm)", "dual-scm", "single-scm",
              "cdev_mm", -1),
             ("dual raises SR against single stage with SCM (paper +4.62 %)", "dual-scm", "single-scm",
              "sr_precision_pct", 1),
             ("single stage with SCM lowers CDev against no condition (paper -11.16 mm)", "single-scm",
              "single-none", "cdev_mm", -1)],
    "losses": [("L_TGC lowers CDev (TGC only vs none; paper -6.11 mm)", "tgc", "none", "cdev_mm", -1),
               ("L_V lowers MPJPE (V only vs none; paper -3.28 mm)", "v", "none", "mpjpe_mm", -1),
               ("L_C lowers CDev (text; the paper's own table says +7.27 mm)", "c", "none", "cdev_mm", -1),
               ("L_C raises SR (C only vs none; paper +0.16 %)", "c", "none", "sr_precision_pct", 1),
               ("all three lower CDev against none (paper -7.30 mm)", "all", "none", "cdev_mm", -1)],
    "baselines": [("ClickDiff lowers CDev against the GrabNet-style CVAE (paper -41.90 mm)", "clickdiff", "cvae",
                   "cdev_mm", -1),
                  ("ClickDiff lowers CDev against CVAE + contact fitting (paper -29.85 mm)", "clickdiff", "cvae-tta",
                   "cdev_mm", -1),
                  ("ClickDiff lowers MPJPE against the GrabNet-style CVAE (paper -39.78 mm)", "clickdiff", "cvae",
                   "mpjpe_mm", -1)],
    "clicks": [("one click per finger raises CDev against the GT's SCM (beyond the paper)", "clicks", "gt-scm",
                "cdev_mm", 1),
               ("clicks moved 20 mm raise CDev (beyond the paper)", "clicks-20mm", "gt-scm", "cdev_mm", 1)],
    "sampling": [("refinement lowers CDev (beyond the paper)", "refine", "default", "cdev_mm", -1),
                 ("best-of-K ranking lowers CDev (beyond the paper)", "bestof", "default", "cdev_mm", -1)],
}


def claim_verdicts(result: AblationResult) -> list[dict[str, Any]]:
    """For each claim of the tables present (:data:`CLAIMS`): our difference (row minus the other row, the mean
    over seeds), its noise (the combined std of the two rows) and the verdict: "holds" (the paper's direction and
    more than 2 std), "does not hold" (the other direction, more than 2 std), "within noise", or "one seed" (no
    spread to judge)."""
    out = []
    for table, claims in CLAIMS.items():
        rows = {r["key"]: r for r in result.tables.get(table, [])}
        for text, a, b, k, sign in claims:
            a, b = _row_key(result, table, a), _row_key(result, table, b)
            if a not in rows or b not in rows:
                continue
            d = rows[a]["mean"][k] - rows[b]["mean"][k]
            n = _noise(rows[a]["std"][k], rows[b]["std"][k])
            if not math.isfinite(n):
                verdict = "one seed"
            elif abs(d) <= 2 * n:
                verdict = "within noise"
            else:
                verdict = "holds" if d * sign > 0 else "does not hold"
            pa, pb = PAPER.get(table, {}).get(a), PAPER.get(table, {}).get(b)
            paper = pa[PAPER_KEYS.index(k)] - pb[PAPER_KEYS.index(k)] if pa and pb and k in PAPER_KEYS else None
            out.append(dict(table=table, claim=text, metric=k, ours=d, noise=n, verdict=verdict, paper=paper))
    return out


def format_claims(result: AblationResult) -> str:
    """The verdicts of :func:`claim_verdicts` as lines."""
    lines = ["Claims (ours: difference of means ± combined seed std):"]
    for c in claim_verdicts(result):
        lines.append(f"  [{c['verdict']:>13}] {c['claim']}: ours {c['ours']:+.2f} ± {c['noise']:.2f}")
    return "\n".join(lines)


def plot_table(result: AblationResult, table: str):
    """A :class:`~clickdiff_lite._figure.Figure` of one table: per metric (MPJPE, CDev, SR) a bar per row, ours
    as mean with the seeds' std as error bar and each seed as a dot, the paper's GRAB figure as a black tick."""
    from ._figure import Figure

    rows = result.tables[table]
    keys = ("mpjpe_mm", "cdev_mm", "sr_precision_pct")
    fig = Figure(figsize=(4.0 * len(keys), 0.45 * len(rows) + 2.2))
    axes = fig.subplots(1, len(keys), sharey=True)
    y = np.arange(len(rows))
    for ax, k in zip(axes, keys):
        means = [r["mean"][k] for r in rows]
        stds = [r["std"][k] if math.isfinite(r["std"][k]) else 0.0 for r in rows]
        ax.barh(y, means, xerr=stds, color="#8fb3d9", edgecolor="#335577", capsize=3, label="ours (mean ± std)")
        for i, r in enumerate(rows):
            ax.plot(r["values"][k], [i] * len(r["values"][k]), "o", ms=3, color="#223344")
        py = [(i, r["paper"][k]) for i, r in enumerate(rows) if r["paper"]]
        if py:
            ax.plot([p for _, p in py], [i for i, _ in py], "|", ms=14, mew=2, color="k",
                    label="paper, GRAB (not 1:1)")
        ax.set_title(COLUMNS[k][0] + (" ↓" if COLUMNS[k][1] else " ↑"), fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [r["label"] for r in rows], fontsize=8)
    axes[0].invert_yaxis()
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{TITLES[table]} ({result.config['data']}, {result.config['seeds']} seeds)", fontsize=10)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------------- command line
def configure_parser(p) -> None:
    """The options of ``clickdiff-lite ablate`` (registered in :mod:`clickdiff_lite.cli`)."""
    from . import cli_types as T

    p.add_argument("--data", default="synthetic", choices=["synthetic", "grab"])
    p.add_argument("--table", default="condition", choices=[*TABLES, "all"],
                   help="condition (Table 3) | dual (Table 4) | losses (Table 5) | sampling (beyond the paper) | all")
    p.add_argument("--size", default="quick", choices=sorted(SIZES),
                   help="tiny: CI seconds; quick: CPU, about an hour a table (the sizes: clickdiff_lite.ablate.SIZES)")
    p.add_argument("--seeds", type=T.positive_int, default=2, help="training and sampling seeds per row (>= 2 for a spread)")
    p.add_argument("--steps", type=T.positive_int, default=None, help="training steps of every module")
    p.add_argument("--n-points", type=T.n_points, default=None)
    p.add_argument("--batch-size", type=T.positive_int, default=None)
    p.add_argument("--per-object", type=T.positive_int, default=None, help="test conditions per object")
    p.add_argument("--n-per-condition", type=T.n_samples, default=None, help="grasps per condition")
    p.add_argument("--sample-steps", type=T.positive_int, default=None, help="DDIM steps (default 40)")
    p.add_argument("--out", default="runs/ablate", type=T.out_dir, help="folder of the cached modules and scores")
    p.add_argument("--json", default=None, type=T.out_file, help="write the tables and verdicts to this JSON file")
    p.add_argument("--figures", default=None, type=T.out_dir,
                   help="write <data>_<table>.png per table and <data>_claims.png (the verdicts) into this folder")
    p.add_argument("--threads", type=T.threads, default=None, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true")


def main(args) -> int:
    """``clickdiff-lite ablate``: run, print every table and the claims' verdicts, write the JSON / PNGs."""
    if args.threads:
        torch.set_num_threads(int(args.threads))
    cfg = AblateConfig.sized(args.size, data=args.data, seeds=args.seeds, steps=args.steps, n_points=args.n_points,
                             batch_size=args.batch_size, max_per_object=args.per_object,
                             n_per_condition=args.n_per_condition, sample_steps=args.sample_steps, out=args.out,
                             progress=not args.no_progress)
    res = run_ablation([args.table], cfg)
    for t in res.tables:
        print(format_table(res, t), end="\n\n")
    print(format_claims(res))
    print("\n".join(f"* {n}" for n in res.notes))
    print(f"trained {len(res.trained)} module(s), {len(res.cached)} from the cache ({Path(cfg.out) / cfg.data}); "
          f"{res.seconds:.0f} s")
    if args.json:
        print(f"wrote {res.write_json(args.json)}")
    if args.figures:
        from ._figure import save_png

        for t in res.tables:
            print(f"wrote {save_png(plot_table(res, t), Path(args.figures) / f'{cfg.data}_{t}.png')}")
        print(f"wrote {save_png(plot_claims(res), Path(args.figures) / f'{cfg.data}_claims.png')}")
    return 0


def plot_claims(result: AblationResult):
    """A :class:`~clickdiff_lite._figure.Figure` of the verdicts: per claim our difference with a bar of 2 std of
    the seed noise either side (a bar that crosses 0 is "within noise") and the paper's difference as a black tick,
    both signed so that the paper's direction is to the left for "lowers" claims and to the right for "raises"."""
    from ._figure import Figure

    claims = claim_verdicts(result)
    fig = Figure(figsize=(11.0, 0.42 * len(claims) + 1.6))
    ax = fig.subplots()
    colour = {"holds": "#2a9d55", "does not hold": "#c0392b", "within noise": "#999999", "one seed": "#999999"}
    for i, c in enumerate(claims):
        n = c["noise"] if math.isfinite(c["noise"]) else 0.0
        ax.errorbar(c["ours"], i, xerr=2 * n, fmt="o", color=colour[c["verdict"]], capsize=3)
        if c["paper"] is not None:
            ax.plot(c["paper"], i, "|", ms=14, mew=2, color="k")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(range(len(claims)), [f"[{c['verdict']}] {c['claim']}" for c in claims], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("row difference (mm; % for SR): ours ± 2 std (dot), the paper on GRAB (|)")
    ax.grid(axis="x", alpha=0.3)
    ax.set_title(f"The paper's ablation claims on {result.config['data']} ({result.config['seeds']} seeds)",
                 fontsize=10)
    fig.tight_layout()
    return fig
