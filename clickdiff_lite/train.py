"""One readable training loop for both ClickDiff modules (paper section 5.1, "Implementation Details").

The loop knows nothing about contact maps or hands: it trains any ``torch.nn.Module`` that has a method
``training_loss(batch: dict[str, Tensor], generator: torch.Generator) -> (loss: Tensor, logs: dict[str, float])``
on batches drawn from a *batch source* (``len(source)`` samples, ``source.batch(indices, generator, device)``
-> dict of tensors). The Semantic and Contact Conditional Modules implement ``training_loss`` and declare the batch
fields it reads (``batch_fields``); the data module implements the batch source (its ``fields``: what its batches
hold). Before the first step :func:`check_batch_fields` compares the two.

What it does, in order, each step ``k``:

1. global batch = ``batch_indices(seed, k, len(source), batch_size)`` (a fixed function of the seed and the step:
   epochs are seeded permutations), split evenly across data-parallel ranks;
2. every random draw of the step (augmentation, diffusion time steps and noise) comes from
   ``step_generator(seed, k, rank)``, so a run that stops and resumes from a checkpoint repeats exactly the same
   computation as an uninterrupted one;
3. forward + backward (optionally under CUDA autocast: ``precision="bf16"|"fp16"``), gradient clipping, Adam step,
   EMA update of the weights;
4. every ``ckpt_every`` steps and at the end, rank 0 writes ``<out_dir>/last.pt`` atomically (model, EMA,
   optimiser, step, loss history, config, training-set size), plain values only, so that :func:`load_checkpoint`
   reads it with ``weights_only=True``.

A resume first compares the saved config with the requested one (:func:`check_resume_config`); while a run writes
``out_dir``, rank 0 holds the folder's :class:`RunLock` (``<out_dir>/.lock``).

Multi-process data parallel: launch with ``torchrun --nproc_per_node=P -m clickdiff_lite.cli train ...`` (as
``tools/full_run.sh`` does with ``GPUS=P``); the loop
reads ``WORLD_SIZE``/``RANK``/``LOCAL_RANK``, initialises ``torch.distributed`` (NCCL on CUDA, gloo on CPU) and
wraps the module in ``DistributedDataParallel``. The global batch is the same as with one process, so P processes
follow the single-process trajectory up to floating-point reduction order.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import numbers
import os
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import torch
from torch import nn

from ._io import atomic_torch_save, atomic_write_text
from .errors import CheckpointError, InputError
from .losses import DEFAULT_UNIT
from .runlock import RunLock  # noqa: F401 - re-exported: the lock train() holds on its out_dir

log = logging.getLogger(__name__)

CKPT_FORMAT = "clickdiff_lite.checkpoint/1"


# ----------------------------------------------------------------------------------------------------- config
@dataclass
class TrainConfig:
    """Everything a training run needs. ``TrainConfig.preset("quick"|"paper", **overrides)`` gives the two presets.

    The paper recipe: Adam, lr 1e-5, betas (0.9, 0.999), batch 256, 600k steps, N = 2048 object points
    (600 for ARCTIC), T = 1000 diffusion steps with x0-prediction, loss weights lambda_alpha = 2 (L_R),
    lambda_beta = 0.5 (L_C in the semantic module, L_V in the contact module), lambda_theta = 1 (L_TGC).
    """

    module: str = "semantic"            # "semantic" (SCM -> contact map) | "contact" (contact map -> MANO)
    data: str = "synthetic"             # "synthetic" (data_samples/) | "grab"
    condition: str = "scm"              # the semantic module's condition: "scm" | "bm" | "gm" | "none"
    preset: str = "quick"
    n_points: int = 512                 # object points per sample
    batch_size: int = 64                # global batch (split across ranks)
    steps: int = 3000
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0
    warmup_steps: int = 100
    lr_decay: str = "cosine"            # "cosine" (to 10%) | "none"
    grad_clip: float | None = 1.0
    ema_decay: float = 0.999
    seed: int = 0
    device: str = "auto"                # "auto" | "cpu" | "cuda" | "cuda:1" ...
    precision: str = "fp32"             # "fp32" | "bf16" | "fp16" (autocast on CUDA)
    augment: bool = True                # random rotation of object and hand about the vertical axis
    out_dir: str = "runs/quick"
    ckpt_every: int = 500
    log_every: int = 25
    # diffusion (paper: T = 1000, x0-prediction)
    timesteps: int = 1000
    schedule: str = "cosine"
    # loss weights (paper values)
    lambda_alpha: float = 2.0           # L_R
    lambda_beta: float = 0.5            # L_C (semantic) / L_V (contact)
    lambda_theta: float = 1.0           # L_TGC (contact)
    # network size: "quick" (CPU minutes) | "paper" (GPU)
    width: str = "quick"
    # module options (checkpoints written before these fields stored them in ``extra``: :func:`upgrade_config_dict`)
    denoiser: str = "point"             # semantic: "point" (per-point, any N) | "flat" (official layout, fixed N)
    use_contact_map: bool = True        # contact: condition on the contact map (False: the unconditioned baseline)
    scm_condition: bool = False         # contact: also condition on the SCM (beyond the paper's Eq. 3)
    unit: float = DEFAULT_UNIT          # contact: length unit of L_V and L_TGC in metres (0.01 = cm)
    net: dict[str, Any] = field(default_factory=dict)  # overrides of the denoiser's config fields
    cond_features: str = "proximity"    # semantic: "raw" (the paper) | "proximity" (+ the SCM's proximity field)
    lc_target: str = "union"            # semantic: the form of L_C, "union" | "gt" | "one" (literal); losses.py
    prior_map: str = "none"             # semantic: "none" (the paper) | "scm" (a correction to the SCM-derived map)

    PRESETS = {
        "quick": dict(n_points=512, batch_size=64, steps=3000, lr=1e-3, width="quick", ckpt_every=500),
        "paper": dict(n_points=2048, batch_size=256, steps=600_000, lr=1e-5, warmup_steps=0, lr_decay="none",
                      width="paper", ckpt_every=10_000, log_every=100),
    }

    def __post_init__(self):
        if not isinstance(self.preset, str):
            # the field's default ("quick") is shadowed by the ``preset()`` classmethod below, so a bare
            # ``TrainConfig()`` got the bound method (unpicklable with weights_only=True); its defaults are "quick"'s
            self.preset = "quick"
        if self.module == "contact" and self.condition != "scm":
            self._legacy_contact_condition()
        steps = self.steps
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
            last = Path(self.out_dir) / "last.pt"
            hint = (f" {last} already exists: to continue that run pass steps greater than the step it reached; to "
                    f"use it as it is, load it (load_checkpoint / ClickDiff.from_pretrained) instead of training."
                    if last.is_file() else "")
            raise InputError(f"TrainConfig.steps (--steps) must be an integer >= 1 (the total number of training "
                             f"steps), got {steps!r}.{hint}")

    def _legacy_contact_condition(self) -> None:
        """A contact module's ``condition`` "map" / "none" (the old spelling of ``use_contact_map`` True / False):
        translated, with a DeprecationWarning; any other value but the default "scm" is an error."""
        if self.condition not in ("map", "none"):
            raise InputError(f"the contact module's condition is use_contact_map (True: the contact map, False: the "
                             f"unconditioned baseline); condition is the semantic module's (scm | bm | gm | none), "
                             f"got condition={self.condition!r} for module='contact'.")
        import warnings

        use = self.condition == "map"
        if use and not self.use_contact_map:
            raise InputError("condition='map' and use_contact_map=False contradict each other: pass "
                             "use_contact_map only.")
        warnings.warn(f"TrainConfig(module='contact', condition={self.condition!r}) is deprecated: use "
                      f"use_contact_map={use}", DeprecationWarning, stacklevel=_caller_level())
        self.use_contact_map, self.condition = use, "scm"

    @classmethod
    def preset(cls, name: str = "quick", **overrides) -> "TrainConfig":
        if name not in cls.PRESETS:
            raise InputError(f"preset must be one of {sorted(cls.PRESETS)}, got {name!r}.")
        if "extra" in overrides:
            import warnings

            warnings.warn("TrainConfig(extra={...}) is deprecated: pass denoiser=, net=, unit= as fields",
                          DeprecationWarning, stacklevel=_caller_level())
            overrides = upgrade_config_dict(overrides)
        values = {**cls.PRESETS[name], "preset": name, **overrides}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InputError(f"unknown TrainConfig field(s) {unknown}; valid fields: {sorted(known)}.")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """The config of a saved ``to_dict()`` (a checkpoint's ``config``; old layouts through
        :func:`upgrade_config_dict`); keys that are no field are dropped."""
        known = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in upgrade_config_dict(d).items() if k in known}
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        return cls(**d)


def _caller_level() -> int:
    """The ``stacklevel`` of a warning raised here that names the first caller outside this file (and outside the
    dataclass-generated ``__init__``)."""
    import sys

    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename in (__file__, "<string>"):
        frame, level = frame.f_back, level + 1
    return level


#: Keys of the old ``TrainConfig.extra`` dict that are fields now (checkpoints written before keep loading).
LEGACY_EXTRA_KEYS = ("denoiser", "net", "unit")


def upgrade_config_dict(d: dict[str, Any]) -> dict[str, Any]:
    """A saved TrainConfig dict in today's layout: the old ``extra`` dict's ``denoiser`` / ``net`` / ``unit``
    (:data:`LEGACY_EXTRA_KEYS`) become the fields of those names (other ``extra`` keys, read by nothing, are
    dropped with a warning), and a contact module's old ``condition`` ("map" | "scm" | "none") becomes
    ``use_contact_map`` (True | True | False) with ``condition`` back at its default "scm"; a semantic config
    without ``cond_features`` / ``lc_target`` / ``prior_map`` was trained on the raw condition ("raw") with the
    literal L_C ("one"), predicting the whole map ("none")."""
    out = dict(d)
    extra = out.pop("extra", None) or {}
    for k in LEGACY_EXTRA_KEYS:
        if k in extra and k not in out:
            out[k] = extra[k]
    ignored = sorted(set(extra) - set(LEGACY_EXTRA_KEYS))
    if ignored:
        log.warning("ignoring the old TrainConfig.extra key(s) %s (no field reads them)", ignored)
    if out.get("module") == "semantic" and "cond_features" not in out:
        out["cond_features"] = "raw"  # saved before the field existed: trained on the raw condition
    if out.get("module") == "semantic" and "lc_target" not in out:
        out["lc_target"] = "one"  # ... and with the literal L_C
    if out.get("module") == "semantic" and "prior_map" not in out:
        out["prior_map"] = "none"  # ... and predicting the whole map
    if out.get("module") == "contact" and "use_contact_map" not in out and out.get("condition") in ("map", "scm",
                                                                                                    "none"):
        out["use_contact_map"], out["condition"] = out["condition"] != "none", "scm"
    return out


# ------------------------------------------------------------------------------------------------- protocols
class BatchSource(Protocol):
    """What :func:`train` draws batches from. ``fields`` (optional): the names of the tensors its batches hold,
    checked against the module's ``batch_fields`` before the first step (:func:`check_batch_fields`)."""

    def __len__(self) -> int: ...

    def batch(self, indices: torch.Tensor, generator: torch.Generator, device: torch.device) -> dict[str, torch.Tensor]: ...


def check_batch_fields(model: nn.Module, source=None, *, batch: dict | None = None) -> None:
    """Every field ``model.batch_fields`` declares (what its ``training_loss`` reads) must be among the source's
    ``fields`` (or the keys of ``batch``, a drawn batch), else an :class:`InputError` naming the missing fields.
    Nothing is checked when the model or the source does not declare its fields."""
    need = getattr(model, "batch_fields", None)
    have = list(batch) if batch is not None else getattr(source, "fields", None)
    if need is None or have is None:
        return
    missing = [f for f in need if f not in set(have)]
    if missing:
        what = "the first batch" if batch is not None else f"the batch source ({type(source).__name__})"
        raise InputError(f"{type(model).__name__}.training_loss reads the batch field(s) {missing}, which {what} "
                         f"does not provide (it has {sorted(have)}); give the source every field of "
                         f"{type(model).__name__}.batch_fields = {list(need)} (e.g. GraspBatchSource(samples, "
                         f"fields=module.batch_fields)).")


class TensorBatchSource:
    """The simplest batch source: a dict of tensors with a common first dimension (no augmentation)."""

    def __init__(self, tensors: dict[str, torch.Tensor]):
        sizes = {k: v.shape[0] for k, v in tensors.items()}
        if len(set(sizes.values())) != 1:
            raise InputError(f"all tensors need the same first dimension, got {sizes}.")
        self.tensors = tensors

    def __len__(self) -> int:
        return next(iter(self.tensors.values())).shape[0]

    @property
    def fields(self) -> tuple[str, ...]:
        """The names of the tensors its batches hold."""
        return tuple(self.tensors)

    def batch(self, indices, generator, device):
        return {k: v[indices].to(device) for k, v in self.tensors.items()}


# ------------------------------------------------------------------------------------------ pure schedule bits
def _mix(*ints: int) -> int:
    """A 63-bit seed from several integers (splitmix-style), so nearby steps get unrelated streams."""
    x = 0x9E3779B97F4A7C15
    for i in ints:
        x = (x ^ (int(i) + 0x9E3779B97F4A7C15 + ((x << 6) & (2**64 - 1)) + (x >> 2))) & (2**64 - 1)
        x = (x * 0xBF58476D1CE4E5B9) & (2**64 - 1)
        x ^= x >> 31
    return x & (2**63 - 1)


def step_generator(seed: int, step: int, rank: int = 0) -> torch.Generator:
    """The CPU generator for every random draw of training step ``step`` on rank ``rank``."""
    return torch.Generator().manual_seed(_mix(seed, step, rank, 1))


def batch_indices(seed: int, step: int, n_samples: int, batch_size: int) -> torch.Tensor:
    """Sample indices of the global batch at ``step``: consecutive slices of seeded per-epoch permutations.

    A batch that straddles two epochs takes the tail of one permutation and the head of the next, so every
    sample is seen once per epoch. Returns ``(batch_size,)`` int64.
    """
    if n_samples <= 0:
        raise InputError("the training set is empty: build or point to a dataset with at least one sample.")
    start = step * batch_size
    out, pos = [], start
    while len(out) < batch_size:
        epoch, offset = divmod(pos, n_samples)
        perm = torch.randperm(n_samples, generator=torch.Generator().manual_seed(_mix(seed, epoch, 7)))
        take = perm[offset: offset + batch_size - len(out)]
        out.extend(take.tolist())
        pos += len(take)
    return torch.tensor(out, dtype=torch.long)


def learning_rate(cfg: TrainConfig, step: int) -> float:
    """Linear warm-up, then constant (``lr_decay="none"``, the paper) or cosine decay to 10% of ``cfg.lr``."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_decay == "none":
        return cfg.lr
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


# ------------------------------------------------------------------------------------------------------ EMA
class EMA:
    """Exponential moving average of a module's floating-point parameters and buffers (used for sampling)."""

    def __init__(self, model: nn.Module, decay: float):
        self.decay = decay
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        for k, v in model.state_dict().items():
            s = self.shadow[k]
            if v.dtype.is_floating_point:
                s.mul_(self.decay).add_(v.detach(), alpha=1 - self.decay)
            else:
                s.copy_(v)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.shadow

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for k, v in state.items():
            self.shadow[k].copy_(v)

    def copy_to(self, model: nn.Module) -> None:
        model.load_state_dict(self.shadow)


# ------------------------------------------------------------------------------------------------ distributed
@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")
    initialised_here: bool = False


def _resolve_device(spec: str, local_rank: int = 0) -> torch.device:
    if spec == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(spec)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device={spec!r} but CUDA is not available here; use device='cpu' or 'auto'.")
    return dev


def init_distributed(cfg: TrainConfig) -> DistInfo:
    """Read torchrun's environment; start ``torch.distributed`` when ``WORLD_SIZE > 1``."""
    import torch.distributed as dist

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo(device=_resolve_device(cfg.device))
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    device = _resolve_device(cfg.device, local)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    here = False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        here = True
    if cfg.batch_size % world:
        raise InputError(f"batch_size={cfg.batch_size} must be divisible by the number of processes ({world}).")
    return DistInfo(rank=rank, world=world, device=device, initialised_here=here)


class _LossForward(nn.Module):
    """Makes ``training_loss`` the forward pass, so DistributedDataParallel sees (and syncs) it."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch, generator):
        return self.model.training_loss(batch, generator)


# ------------------------------------------------------------------------------------------------- checkpoints
def save_checkpoint(path: str | os.PathLike, model: nn.Module, cfg: TrainConfig, *, ema: EMA | None = None,
                    optimizer: torch.optim.Optimizer | None = None, step: int = 0,
                    history: list[dict[str, float]] | None = None, n_samples: int | None = None) -> Path:
    """Write a checkpoint atomically. ``model.checkpoint_extra()`` (if defined) is stored too (e.g. normaliser
    statistics and network sizes needed to rebuild the module); ``n_samples`` is the training set size (a resume
    on another number of samples draws other batches).

    Everything but the tensors is plain Python (dict, list, str, int, float, bool, None), so the file loads with
    ``torch.load(..., weights_only=True)`` (:func:`load_checkpoint`)."""
    extra = model.checkpoint_extra() if hasattr(model, "checkpoint_extra") else {}
    state = {
        "format": CKPT_FORMAT,
        "module": cfg.module,
        "config": cfg.to_dict(),
        "step": step,
        "model": model.state_dict(),
        "ema": ema.state_dict() if ema is not None else None,
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "history": history or [],
        "extra": extra,
        "n_samples": None if n_samples is None else int(n_samples),
    }
    return atomic_torch_save(state, path)


def _first_non_finite(weights: dict | None) -> str | None:
    """The key of the first floating-point tensor of ``weights`` (a state dict) holding NaN or inf, else None."""
    for k, v in (weights or {}).items():
        if isinstance(v, torch.Tensor) and (v.is_floating_point() or v.is_complex()) and not bool(torch.isfinite(v).all()):
            return k
    return None


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` (or :func:`clickdiff_lite.pipeline.export_checkpoint`)
    and return its dict; raise :class:`CheckpointError` (naming the file and the fix) on anything else.

    Every model-loading entry point goes through here (resume, ``*.from_checkpoint``, ``ClickDiff.from_pretrained``,
    the demo, eval). In order:

    1. the SHA-256 and size, when the folder's ``MANIFEST.json`` lists the file (:mod:`clickdiff_lite.manifest`);
    2. the zip container's CRC-32 of every record (``torch.load`` does not check them);
    3. ``torch.load(..., weights_only=True)``: a pickle that references anything but tensors and plain Python
       values (e.g. ``os.system`` through ``__reduce__``) is refused *before* any of it runs;
    4. the format tag, and finite values (no NaN / inf) in the ``model`` and ``ema`` weights.
    """
    from .manifest import check_zip_crc, verify_manifest

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist: train one first (clickdiff-lite train ...) or pass "
                              f"the path of an existing .pt file.")
    if not verify_manifest(path):
        check_zip_crc(path)
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        text = str(e)
        # weights_only refusals name the global or call the pickle wanted ("Unsupported global: GLOBAL os.system",
        # "... unsupported GLOBAL posix.system whose module posix is blocked", "... call reduce ..."); other
        # messages ("Unsupported operand 110") mean bytes that are no pickle at all
        detail = next((ln.strip() for ln in text.splitlines() if "GLOBAL" in ln or "global" in ln.lower()
                       or "reduce" in ln.lower()), "")
        if "Weights only load failed" in text and detail:
            raise CheckpointError(
                f"checkpoint {path} is not a plain-tensor checkpoint: its pickle needs more than tensors and plain "
                f"Python values ({detail}), and such a pickle can run code when it is loaded, "
                f"so it was refused without running it. Use a checkpoint written by clickdiff_lite (train / "
                f"export_checkpoint) from a source you trust.") from e
        first = next((ln.strip() for ln in reversed(text.splitlines()) if ln.strip() and "documentation" not in ln),
                     text)
        raise CheckpointError(f"checkpoint {path} could not be read (UnpicklingError: {first}); it is corrupt or not "
                              f"a clickdiff_lite checkpoint: restore or re-export it.") from e
    except Exception as e:  # noqa: BLE001 - any other unpickling failure means a bad file
        raise CheckpointError(f"checkpoint {path} could not be read ({type(e).__name__}: {e}); it is corrupt or "
                              f"not a clickdiff_lite checkpoint.") from e
    if not isinstance(state, dict) or state.get("format") != CKPT_FORMAT:
        raise CheckpointError(f"{path} is not a clickdiff_lite checkpoint (expected format {CKPT_FORMAT!r}).")
    for part in ("model", "ema"):
        bad = _first_non_finite(state.get(part))
        if bad is not None:
            raise CheckpointError(f"checkpoint {path} holds non-finite weights (NaN or inf): {part}[{bad!r}] is the "
                                  f"first such tensor. The run diverged or the file is damaged: use an earlier "
                                  f"checkpoint, or retrain with a lower lr.")
    return state


# ------------------------------------------------------------------------------------------------ resume checks
#: TrainConfig fields that may differ between the run saved in ``last.pt`` and the call that resumes it, because
#: they do not change the computation of a step: ``steps`` (extends or shortens the run; with ``lr_decay="cosine"``
#: the schedule is recomputed for the new length from the resume step on, which is logged as a warning),
#: ``ckpt_every`` / ``log_every`` (when to write and log), ``out_dir`` (a moved folder), ``device`` (the same
#: computation elsewhere; floating-point results may differ in the last bits) and ``preset`` (a label: the values it
#: sets are compared field by field). Every other field (data, module, condition, n_points, batch_size, lr, betas,
#: weight_decay, warmup_steps, lr_decay, grad_clip, ema_decay, seed, precision, augment, timesteps, schedule,
#: lambda_*, width, denoiser, use_contact_map, unit, net) changes what a step computes, and so does the number of
#: training samples.
RESUME_FREE_FIELDS = ("steps", "ckpt_every", "log_every", "out_dir", "device", "preset")


def _plain(x):
    """Tuples as lists, recursively, so a saved (JSON-like) config compares equal to a live one."""
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    return x


def resume_differences(saved: dict[str, Any], cfg: TrainConfig, *, saved_n_samples: int | None = None,
                       n_samples: int | None = None) -> list[tuple[str, Any, Any]]:
    """``(field, saved value, requested value)`` for every field outside :data:`RESUME_FREE_FIELDS` in which the
    saved config (``state["config"]``, old layouts read through :func:`upgrade_config_dict`; a field it lacks counts
    as the dataclass default) and ``cfg`` differ, plus ``("training samples", saved, requested)`` when both sizes
    are known and differ."""
    saved = upgrade_config_dict(saved)
    now = cfg.to_dict()
    out = []
    for f in dataclasses.fields(TrainConfig):
        if f.name in RESUME_FREE_FIELDS:
            continue
        if f.name in saved:
            old = saved[f.name]
        elif f.default is not dataclasses.MISSING:
            old = f.default
        else:
            old = f.default_factory()  # type: ignore[misc]
        if _plain(old) != _plain(now[f.name]):
            out.append((f.name, _plain(old), _plain(now[f.name])))
    if saved_n_samples is not None and n_samples is not None and int(saved_n_samples) != int(n_samples):
        out.append(("training samples", int(saved_n_samples), int(n_samples)))
    return out


def check_resume_config(ckpt_path: Path, state: dict[str, Any], cfg: TrainConfig, *, n_samples: int | None = None,
                        resume_anyway: bool = False) -> list[tuple[str, Any, Any]]:
    """Compare the config saved in ``state`` (a :func:`load_checkpoint` dict from ``ckpt_path``) with ``cfg``.

    Differences that break an exact resume (:func:`resume_differences`) are a :class:`CheckpointError` listing each
    field with its saved and requested value and the fixes; with ``resume_anyway=True`` they are logged as one
    warning instead (the run continues with the requested values). Returns the differences."""
    diffs = resume_differences(state.get("config") or {}, cfg, saved_n_samples=state.get("n_samples"),
                               n_samples=n_samples)
    listing = "; ".join(f"{k}: saved {a!r}, requested {b!r}" for k, a, b in diffs)
    if diffs and not resume_anyway:
        raise CheckpointError(
            f"{ckpt_path} was written by a run with another configuration, so resuming it with this one would not "
            f"continue that run exactly: {listing}. Fix: train into another folder (--out DIR / TrainConfig.out_dir), "
            f"pass the saved values, start over here (--fresh / resume=False: overwrites {ckpt_path}), or continue "
            f"with the new values anyway (--resume-anyway / resume_anyway=True; impossible when the network size "
            f"differs).")
    if diffs:
        log.warning("resuming %s with a changed configuration (not an exact continuation): %s", ckpt_path, listing)
    saved_steps = (state.get("config") or {}).get("steps")
    if (saved_steps is not None and saved_steps != cfg.steps and cfg.lr_decay == "cosine"
            and cfg.warmup_steps < cfg.steps and int(state.get("step", 0)) < cfg.steps):
        log.warning("resuming %s with steps=%d instead of %d: the cosine learning-rate schedule is recomputed for %d "
                    "steps from step %s on, so the result matches neither an uninterrupted run of %d nor one of %d "
                    "steps", ckpt_path, cfg.steps, saved_steps, cfg.steps, state.get("step"), saved_steps, cfg.steps)
    return diffs


# --------------------------------------------------------------------------------------------------- the loop
@dataclass
class TrainResult:
    model: nn.Module                   # the trained module with EMA weights loaded (ready to sample)
    history: list[dict[str, float]]    # one row per logged step: step, loss, lr, and the module's own logs
    checkpoint: Path | None            # <out_dir>/last.pt on rank 0 when it exists, else None
    seconds: float
    start_step: int = 0                # the step this call started from (> 0 when it resumed)
    end_step: int = 0                  # the step the run is at when this call returns


def train(cfg: TrainConfig, model: nn.Module, source: BatchSource, *, resume: bool = True, progress: bool = True,
          stop_after: int | None = None, on_log: Callable[[dict[str, float]], None] | None = None,
          resume_anyway: bool = False) -> TrainResult:
    """Train ``model`` on ``source`` as configured; resume from ``<out_dir>/last.pt`` when it exists.

    ``stop_after=k`` interrupts the run after step ``k`` (checkpointed): calling ``train`` again with the same
    config continues it exactly (the learning-rate schedule still spans ``cfg.steps``). A resume first compares
    the saved config with ``cfg`` (:func:`check_resume_config`; fields in :data:`RESUME_FREE_FIELDS` may differ):
    a difference that breaks exactness is a :class:`CheckpointError` unless ``resume_anyway``. While the run writes
    ``out_dir``, rank 0 holds its :class:`RunLock` (``<out_dir>/.lock``; released on return and on exceptions), so a
    second run into the same folder is an error. A resume of a run that already reached ``cfg.steps`` trains
    nothing (``start_step == end_step``) and says so in the log.
    Returns the module with its EMA weights loaded, the loss history and the checkpoint path (rank 0).
    """
    if not hasattr(model, "training_loss"):
        raise InputError(f"{type(model).__name__} has no training_loss(batch, generator) method.")
    check_batch_fields(model, source)
    info = init_distributed(cfg)
    lock = RunLock(cfg.out_dir).acquire() if info.rank == 0 else None
    try:
        return _train_loop(cfg, model, source, info, resume=resume, resume_anyway=resume_anyway, progress=progress,
                           stop_after=stop_after, on_log=on_log)
    finally:
        if lock is not None:
            lock.release()


def _train_loop(cfg: TrainConfig, model: nn.Module, source: BatchSource, info: DistInfo, *, resume: bool,
                resume_anyway: bool, progress: bool, stop_after: int | None,
                on_log: Callable[[dict[str, float]], None] | None) -> TrainResult:
    """The body of :func:`train` (run while rank 0 holds the run folder's lock)."""
    from tqdm.auto import tqdm

    model = model.to(info.device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    ema = EMA(model, cfg.ema_decay)
    out_dir = Path(cfg.out_dir)
    ckpt_path = out_dir / "last.pt"
    start, history = 0, []
    if resume and ckpt_path.exists():
        state = load_checkpoint(ckpt_path, map_location=info.device)
        if state["module"] != cfg.module:
            raise CheckpointError(f"{ckpt_path} holds a {state['module']!r} module, not {cfg.module!r}: use another "
                                  f"out_dir or resume=False.")
        check_resume_config(ckpt_path, state, cfg, n_samples=len(source), resume_anyway=resume_anyway)
        try:
            model.load_state_dict(state["model"])
            ema.load_state_dict(state["ema"])
            opt.load_state_dict(state["optimizer"])
        except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as e:
            first = " ".join(ln.strip() for ln in str(e).strip().splitlines()[:2]) or type(e).__name__
            raise CheckpointError(f"{ckpt_path} does not fit this module ({type(e).__name__}: {first}): it holds "
                                  f"another network (or no training state) and cannot be resumed, not even with "
                                  f"resume_anyway. Train into another folder (--out DIR) or start over here "
                                  f"(--fresh / resume=False).") from e
        start, history = int(state["step"]), list(state["history"])
        if info.rank == 0:
            if start >= cfg.steps:
                log.info("%s is already at step %d >= steps=%d: nothing to train (pass a larger steps to continue)",
                         ckpt_path, start, cfg.steps)
            else:
                log.info("resuming %s from step %d (%s)", cfg.module, start, ckpt_path)
    wrapped: nn.Module = _LossForward(model)
    if info.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        wrapped = DDP(wrapped, device_ids=[info.device.index] if info.device.type == "cuda" else None)
    use_amp = info.device.type == "cuda" and cfg.precision in ("bf16", "fp16")
    amp_dtype = torch.bfloat16 if cfg.precision == "bf16" else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and cfg.precision == "fp16")
    per_rank = cfg.batch_size // info.world

    t0 = time.time()
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, disable=not progress or info.rank != 0,
               desc=f"train {cfg.module}", dynamic_ncols=True)
    running = None
    model.train()
    end = cfg.steps if stop_after is None else min(cfg.steps, stop_after)
    for step in bar:
        if step >= end:
            break
        for group in opt.param_groups:
            group["lr"] = learning_rate(cfg, step)
        idx = batch_indices(cfg.seed, step, len(source), cfg.batch_size)[info.rank * per_rank:(info.rank + 1) * per_rank]
        gen = step_generator(cfg.seed, step, info.rank)
        batch = source.batch(idx, gen, info.device)
        if step == start and getattr(source, "fields", None) is None:
            check_batch_fields(model, batch=batch)  # a source that does not say what its batches hold
        with torch.autocast(device_type=info.device.type, dtype=amp_dtype, enabled=use_amp):
            loss, logs = wrapped(batch, gen)
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        if cfg.grad_clip:
            scaler.unscale_(opt)
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        scaler.step(opt)
        scaler.update()
        ema.update(model)
        done = step + 1
        if done % cfg.log_every == 0 or done == cfg.steps:  # the only host sync of a step
            value = float(loss.detach())
            if not math.isfinite(value):
                raise FloatingPointError(f"loss became {value} at step {done}; lower lr (now {cfg.lr}) or check the data.")
            running = value if running is None else 0.8 * running + 0.2 * value
            row = {"step": done, "loss": value, "lr": opt.param_groups[0]["lr"],
                   **{k: float(v) for k, v in logs.items()}}
            history.append(row)
            if on_log and info.rank == 0:
                on_log(row)
            bar.set_postfix(loss=f"{running:.4f}")
        if info.rank == 0 and (done % cfg.ckpt_every == 0 or done == end):
            save_checkpoint(ckpt_path, model, cfg, ema=ema, optimizer=opt, step=done, history=history,
                            n_samples=len(source))
    bar.close()
    if info.rank == 0 and start < cfg.steps:
        atomic_write_text(out_dir / "config.json", json.dumps(cfg.to_dict(), indent=2))
    ema.copy_to(model)
    model.eval()
    if info.initialised_here:
        import torch.distributed as dist

        dist.barrier()
        dist.destroy_process_group()
    return TrainResult(model=model, history=history,
                       checkpoint=ckpt_path if info.rank == 0 and ckpt_path.is_file() else None,
                       seconds=time.time() - t0, start_step=start, end_step=max(start, end))
