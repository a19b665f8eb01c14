"""The Semantic Conditional Module (paper Sec. 4.2, Eq. 2): SCM + object points -> contact map.

``C~0 = CGM(C~n | SCM, O)``: a Gaussian diffusion over the contact map of the N object points, whose network
predicts the clean map (x0-prediction) from the noisy one, the condition and the points. Trained with
``L_semantic = lambda_alpha L_R + lambda_beta L_C`` (Eq. 11, :mod:`clickdiff_lite.losses`).

Process vs network: this module owns the *process* (noise schedule, the diffusion space, which condition, the
loss); the *network* is :class:`~.denoisers.SemanticDenoiser` (per-point, any N; the default) or
:class:`~.denoisers.FlatSemanticDenoiser` (the official release's flat layout, fixed N).

Diffusion space: the heatmap ``C in [0, 1]`` (``data.dataset``: 1 at contact) is mapped to ``y = 2 C - 1`` in
[-1, 1], the usual data range of a diffusion with unit-variance noise; x0 estimates are clamped to [-1, 1] while
sampling. Losses are computed on ``C~ = (y~ + 1) / 2``.

Conditions (paper Table 3): ``"scm"`` the Semantic Contact Map (N, 5); ``"bm"`` the binary map (N, 1);
``"gm"`` the Gaussian map (N, 1); ``"none"`` no condition (the unconditioned baseline: the same network without
condition channels).
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any, Optional

import torch
from torch import Tensor, nn

from ..constants import N_FINGERS
from ..errors import CheckpointError, InputError
from ..losses import LossWeights, semantic_loss
from .denoisers import DictConfig, FlatSemanticDenoiser, FlatSemanticDenoiserConfig, SemanticDenoiser, SemanticDenoiserConfig
from .diffusion import NoiseSchedule, sample as diffusion_sample, x0_prediction_loss
from .pointnet import knn_indices

__all__ = ["SemanticModuleConfig", "SemanticModule", "CONDITIONS", "condition_channels", "load_module_state"]

#: Condition kinds of the Semantic Conditional Module -> (batch field, channels).
CONDITIONS: dict[str, tuple[Optional[str], int]] = {
    "scm": ("scm", N_FINGERS),
    "bm": ("binary", 1),
    "gm": ("gaussian", 1),
    "none": (None, 0),
}


def condition_channels(kind: str) -> int:
    """Channels K of a condition kind ("scm" 5, "bm"/"gm" 1, "none" 0)."""
    if kind not in CONDITIONS:
        raise InputError(f"condition must be one of {sorted(CONDITIONS)} (paper Table 3), got {kind!r}.")
    return CONDITIONS[kind][1]


@dataclass(frozen=True)
class SemanticModuleConfig(DictConfig):
    """Everything that defines a Semantic Conditional Module (stored in its checkpoints).

    condition: "scm" | "bm" | "gm" | "none". denoiser: "point" (:class:`SemanticDenoiser`) | "flat"
    (:class:`FlatSemanticDenoiser`). width: the denoiser preset, "quick" | "paper". n_points: the N the module is
    trained at (the flat denoiser needs exactly this N; the per-point one's kNN reach depends on it, so
    :class:`~.dual.ClickDiff` samples at this N). timesteps / schedule: the diffusion (paper T = 1000).
    lambda_alpha / lambda_beta: weights of L_R / L_C (paper 2, 0.5; 0 switches a term off).
    net: overrides of the denoiser config fields.
    """

    condition: str = "scm"
    denoiser: str = "point"
    width: str = "quick"
    n_points: int = 512
    timesteps: int = 1000
    schedule: str = "cosine"
    lambda_alpha: float = 2.0
    lambda_beta: float = 0.5
    net: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        condition_channels(self.condition)
        if self.denoiser not in ("point", "flat"):
            raise InputError(f"denoiser must be 'point' or 'flat', got {self.denoiser!r}.")
        LossWeights(self.lambda_alpha, self.lambda_beta, 0.0)


class SemanticModule(nn.Module):
    """The Semantic Conditional Module: a diffusion over the contact map conditioned on SCM / BM / GM / nothing.

    ``training_loss(batch, generator)`` for :func:`clickdiff_lite.train.train` (batch fields ``obj_points``,
    ``contact_heatmap``, ``binary`` and the condition's field); ``sample(obj_points, cond, ...)`` -> heatmaps;
    ``model_fn(obj_points, cond)`` -> the x0 predictor that :class:`~.dual.ClickDiff` interleaves with the contact
    module; ``checkpoint_extra()`` / ``from_checkpoint(path)``.
    """

    kind = "semantic"

    def __init__(self, config: Optional[SemanticModuleConfig] = None, **overrides):
        super().__init__()
        config = config or SemanticModuleConfig()
        if overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        c = config
        k = condition_channels(c.condition)
        if c.denoiser == "point":
            self.net_config = SemanticDenoiserConfig.preset(c.width, cond_channels=k, **c.net)
            self.net = SemanticDenoiser(self.net_config)
        else:
            self.net_config = FlatSemanticDenoiserConfig.preset(c.width, cond_channels=k, n_points=c.n_points, **c.net)
            self.net = FlatSemanticDenoiser(self.net_config)
        self.schedule = NoiseSchedule.make(c.schedule, c.timesteps)
        self.weights = LossWeights(c.lambda_alpha, c.lambda_beta, 0.0)

    # ----------------------------------------------------------------------------------------- construction
    @classmethod
    def from_train_config(cls, cfg) -> "SemanticModule":
        """Build from a :class:`clickdiff_lite.train.TrainConfig` (``cfg.condition``, ``cfg.width``,
        ``cfg.n_points``, ``cfg.timesteps``, ``cfg.schedule``, ``cfg.lambda_alpha``, ``cfg.lambda_beta``;
        ``cfg.extra["denoiser"]`` = "point" | "flat", ``cfg.extra["net"]`` = denoiser overrides)."""
        return cls(SemanticModuleConfig(
            condition=cfg.condition, denoiser=cfg.extra.get("denoiser", "point"), width=cfg.width,
            n_points=cfg.n_points, timesteps=cfg.timesteps, schedule=cfg.schedule, lambda_alpha=cfg.lambda_alpha,
            lambda_beta=cfg.lambda_beta, net=dict(cfg.extra.get("net", {}))))

    def checkpoint_extra(self) -> dict[str, Any]:
        """What :func:`clickdiff_lite.train.save_checkpoint` stores beside the weights to rebuild this module."""
        return {"kind": self.kind, "config": self.config.to_dict(), "net_config": self.net_config.to_dict()}

    @classmethod
    def from_checkpoint(cls, path_or_state, *, ema: bool = True, map_location="cpu") -> "SemanticModule":
        """Rebuild from a checkpoint written by the training loop or :func:`~.dual.export_checkpoint`
        (the EMA weights when present and ``ema``). Raises :class:`CheckpointError` naming the path."""
        state, where = load_module_state(path_or_state, cls.kind, map_location)
        try:
            module = cls(SemanticModuleConfig.from_dict(state["extra"]["config"]))
            module.load_state_dict(_weights(state, ema))
        except (KeyError, RuntimeError, InputError) as e:
            raise CheckpointError(f"checkpoint {where} does not match a SemanticModule ({type(e).__name__}: {e}).") from e
        return module.to(map_location).eval()

    # -------------------------------------------------------------------------------------- diffusion space
    @staticmethod
    def to_diffusion(heatmap: Tensor) -> Tensor:
        """heatmap C in [0, 1] -> y = 2 C - 1."""
        return 2.0 * heatmap - 1.0

    @staticmethod
    def to_heatmap(y: Tensor) -> Tensor:
        """y -> C = (y + 1) / 2 (not clamped)."""
        return 0.5 * (y + 1.0)

    @property
    def condition(self) -> str:
        return self.config.condition

    @property
    def n_points(self) -> int:
        return self.config.n_points

    def condition_from_batch(self, batch: dict[str, Tensor]) -> Optional[Tensor]:
        """The condition tensor (B, N, K) of a batch of samples (None for "none")."""
        name, k = CONDITIONS[self.condition]
        if name is None:
            return None
        if name not in batch:
            raise InputError(f"this semantic module is conditioned on {self.condition!r} and needs batch[{name!r}]; "
                             f"the batch has {sorted(batch)}.")
        x = batch[name]
        return x[..., None] if k == 1 and x.dim() == 2 else x

    def condition_from_scm(self, scm: Optional[Tensor], obj_points: Tensor) -> Optional[Tensor]:
        """The condition derived from an SCM (B, N, 5), e.g. from clicks: the SCM itself; BM = any finger touches;
        GM = that BM smoothed over the points (``contact.gaussian_map``, sigma 5 mm); None for "none"."""
        if self.condition == "none":
            return None
        if scm is None:
            raise InputError(f"this semantic module is conditioned on {self.condition!r}: pass an SCM (B, N, 5).")
        if self.condition == "scm":
            return scm
        bm = scm.amax(-1)
        if self.condition == "bm":
            return bm[..., None]
        from ..contact import gaussian_map

        return gaussian_map(obj_points, bm)[..., None].to(obj_points.dtype)

    # ---------------------------------------------------------------------------------------------- network
    def model_fn(self, obj_points: Tensor, cond: Optional[Tensor] = None, knn: Optional[Tensor] = None):
        """The x0 predictor ``fn(y_t (B, N), t (B,)) -> y0_hat (B, N)`` for fixed object points (B, N, 3) and
        condition; the kNN graph (B, N, local_k) of the per-point denoiser is computed once here unless given
        (it is invariant to rigid motion, so :func:`~.dual.train_module` computes it once per training sample)."""
        if isinstance(self.net, SemanticDenoiser) and self.net_config.local_k > 0:
            if knn is None or knn.shape[-1] != self.net_config.local_k:
                knn = knn_indices(obj_points, self.net_config.local_k)
            knn = knn.to(device=obj_points.device, dtype=torch.long)
            return lambda y, t: self.net(y, t, obj_points, cond, knn=knn)
        return lambda y, t: self.net(y, t, obj_points, cond)

    def training_loss(self, batch: dict[str, Tensor], generator: torch.Generator) -> tuple[Tensor, dict[str, Tensor]]:
        """One x0-prediction step: ``t ~ U{0..T-1}``, ``y_t = q_sample(2 C - 1, t, eps)``, ``C~ = (net(y_t) + 1)/2``,
        (batch: ``obj_points`` (B, N, 3), ``contact_heatmap`` and ``binary`` (B, N), the condition's field, and
        optionally ``knn`` (B, N, local_k), the precomputed neighbour indices),
        loss = lambda_alpha L_R(C~, C) + lambda_beta L_C(C~, BM) (paper Eq. 11). Every parameter is used (DDP-safe).
        """
        pts = batch["obj_points"]
        heat = batch["contact_heatmap"]
        fn = self.model_fn(pts, self.condition_from_batch(batch), batch.get("knn"))
        pred = x0_prediction_loss(self.schedule, fn, self.to_diffusion(heat), generator=generator)
        loss, logs = semantic_loss(self.to_heatmap(pred.x0_hat), heat, batch["binary"], self.weights)
        return loss, logs

    @torch.no_grad()
    def sample(self, obj_points: Tensor, cond: Optional[Tensor] = None, *, sampler: str = "ddim",
               steps: Optional[int] = None, eta: Optional[float] = None, generator: Optional[torch.Generator] = None,
               seed: Optional[int] = None, progress: bool = False) -> Tensor:
        """Sample contact heatmaps (B, N) in [0, 1] for object points (B, N, 3) and a condition (B, N, K) alone
        (without the contact module). sampler "ddpm" (T steps) | "ddim" (``steps``, default 50)."""
        if generator is None:
            generator = torch.Generator().manual_seed(0 if seed is None else int(seed))
        y = diffusion_sample(self.schedule, self.model_fn(obj_points, cond), tuple(obj_points.shape[:2]), kind=sampler,
                             steps=steps, eta=eta, clip_x0=(-1.0, 1.0), generator=generator,
                             device=obj_points.device, progress=progress)
        return self.to_heatmap(y).clamp(0.0, 1.0)


# ------------------------------------------------------------------------------------------ checkpoint helpers
def load_module_state(path_or_state, kind: str, map_location="cpu") -> tuple[dict, str]:
    """A checkpoint dict (from a path or already loaded) whose ``extra["kind"]`` is ``kind``, and a name for errors."""
    from ..train import load_checkpoint

    if isinstance(path_or_state, (str, os.PathLike)):
        where = str(path_or_state)
        state = load_checkpoint(path_or_state, map_location=map_location)
    elif isinstance(path_or_state, dict):
        where, state = "<state dict>", path_or_state
    else:
        raise InputError(f"expected a checkpoint path or a loaded checkpoint dict, got {type(path_or_state).__name__}.")
    got = (state.get("extra") or {}).get("kind")
    if got != kind:
        raise CheckpointError(f"checkpoint {where} holds a {got or 'non-module'!r} checkpoint, not a {kind!r} module: "
                              f"pass the {kind} module's .pt file (e.g. data_samples/checkpoints/synthetic/).")
    return state, where


def _weights(state: dict, ema: bool) -> dict:
    return state["ema"] if ema and state.get("ema") is not None else state["model"]
