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

Condition features (``cond_features``, beyond the paper). ``"raw"`` feeds the condition as it is (the paper; the
checkpoints written before this option). ``"proximity"`` (the default) adds, for the binary conditions (SCM, BM),
one channel per condition channel: :func:`clickdiff_lite.contact.proximity_field`, how near each point is to that
finger's touched points (1 on them, 0 from 3 cm). It is the same information as the SCM, encoded so that the
per-point network can read it: with 8 neighbours of 512 points its local context is one hop (~1 cm), so from the
raw SCM alone it cannot tell a point 1.5 cm from a touched patch from one 10 cm away, and on GRAB it marked 13-17 %
of the points as contact where the ground truth has 4 % (a map computed from the SCM alone had an IoU of 0.73 with
the ground truth against the module's 0.24; issue 12).

Prior map (``prior_map``, beyond the paper). ``"none"`` (the default; the paper): the network predicts the clean
map. ``"scm"`` (an option): the network predicts a *correction* to the map computed
from the SCM alone (:func:`clickdiff_lite.contact.scm_heatmap`, 1 on the touched points, 0 from 5 mm), i.e.
``y0_hat = (2 C_scm - 1) + net(y_t, t, O, SCM)``, with the output layer zero-initialised so that an untrained module
returns that map. The diffusion itself (paper Eq. 2: noise schedule, x0-prediction, the dual loop of Eq. 4) is
unchanged; the SCM-derived map is the yardstick of issue 12 (GRAB test IoU 0.74 against the trained module's 0.59
without the prior), so the module only has to learn what the fingertip patches do not say: the palm and the
finger sides. Measured (GRAB test, 24 conditions, N = 512, DDIM 40: ``SemanticModule.sample`` against
``contact_heatmap``): after 1,500 steps the module with the prior scores IoU 0.55 / correlation 0.71 against the
SCM-derived map's 0.62 / 0.49 and the bundled 15k-step module's (no prior) 0.50 / 0.76: a sampled correction adds
contact where the real hand might be (the palm), which lowers the thresholded IoU. Trained to 6,000 steps and read as
the dual loop's default "mean-map" reads a module (one DDIM step: its mean map; 150 conditions x 4, N = 512), it
scores IoU 0.70 / correlation 0.83 against the bundled module's (no prior) 0.74 / 0.83 and the SCM-derived map's
0.74 / 0.51. Not the default until it wins.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import torch
from torch import Tensor, nn

from ..constants import N_FINGERS
from ..errors import InputError
from ..losses import LC_TARGETS, LossWeights, semantic_loss
from .checkpoint import checkpoint_extra, module_from_state
from .config import DiffusionModuleConfig, resolve_config
from .denoisers import FlatSemanticDenoiser, FlatSemanticDenoiserConfig, SemanticDenoiser, SemanticDenoiserConfig
from .diffusion import NoiseSchedule, sample as diffusion_sample, x0_prediction_loss
from .pointnet import knn_indices

__all__ = ["SemanticModuleConfig", "SemanticModule", "CONDITIONS", "condition_channels"]

#: Condition kinds of the Semantic Conditional Module -> (batch field, channels).
CONDITIONS: dict[str, tuple[Optional[str], int]] = {
    "scm": ("scm", N_FINGERS),
    "bm": ("binary", 1),
    "gm": ("gaussian", 1),
    "none": (None, 0),
}


#: ``SemanticModuleConfig.cond_features`` values (module docstring).
COND_FEATURES = ("raw", "proximity")

#: ``SemanticModuleConfig.prior_map`` values (module docstring).
PRIOR_MAPS = ("none", "scm")


def condition_channels(kind: str, cond_features: str = "raw") -> int:
    """Network input channels of a condition kind: "scm" 5, "bm"/"gm" 1, "none" 0; with ``cond_features=
    "proximity"`` the binary kinds (scm, bm) have twice as many (their proximity field)."""
    if kind not in CONDITIONS:
        raise InputError(f"condition must be one of {sorted(CONDITIONS)} (paper Table 3), got {kind!r}.")
    k = CONDITIONS[kind][1]
    return 2 * k if cond_features == "proximity" and kind in ("scm", "bm") else k


@dataclass(frozen=True)
class SemanticModuleConfig(DiffusionModuleConfig):
    """Everything that defines a Semantic Conditional Module (stored in its checkpoints).

    condition: "scm" | "bm" | "gm" | "none". denoiser: "point" (:class:`SemanticDenoiser`) | "flat"
    (:class:`FlatSemanticDenoiser`). width: the denoiser preset, "quick" | "paper". n_points: the N the module is
    trained at (the flat denoiser needs exactly this N; the per-point one's kNN reach depends on it, so
    :class:`~.dual.ClickDiff` samples at this N). timesteps / schedule: the diffusion (paper T = 1000).
    lambda_alpha / lambda_beta: weights of L_R / L_C (paper 2, 0.5; 0 switches a term off).
    net: overrides of the denoiser config fields. cond_features: "raw" | "proximity" (module docstring; a stored
    config without the field is "raw", what it was trained with). lc_target: the form of L_C, "union" (the L1
    error on the ground-truth or predicted contact points) | "gt" (on the ground-truth contact points) | "one" (the
    literal reading: those pulled to 1); :mod:`clickdiff_lite.losses`; a stored config without the field is "one".
    prior_map: "none" | "scm" (the network predicts a correction to the SCM-derived map; module docstring; needs
    condition "scm" or "bm" with cond_features "proximity"); a stored config without the field is "none".
    hands: 1 (one hand: SCM (N, 5) -> one map (N,)) | 2 (the bimanual model of paper Sec. 5 / Table 2: SCM (N, 10)
    -> right | left maps (2, N) denoised together; :class:`~.bimanual.BimanualSemanticModule`, condition "scm",
    point denoiser, no prior map); a stored config without the field is 1.
    """

    @classmethod
    def upgrade_dict(cls, d: dict[str, Any]) -> dict[str, Any]:
        out = super().upgrade_dict(d)
        out.setdefault("cond_features", "raw")  # written before the field existed: trained on the raw condition
        out.setdefault("lc_target", "one")      # ... and with the literal L_C
        out.setdefault("prior_map", "none")     # ... and predicting the whole map
        return out

    condition: str = "scm"
    denoiser: str = "point"
    net: dict[str, Any] = field(default_factory=dict)
    cond_features: str = "proximity"
    lc_target: str = "union"
    prior_map: str = "none"
    hands: int = 1

    def __post_init__(self):
        condition_channels(self.condition)
        if self.hands not in (1, 2):
            raise InputError(f"hands must be 1 (one hand) or 2 (both hands, paper Table 2), got {self.hands!r}.")
        if self.hands == 2 and (self.condition != "scm" or self.denoiser != "point" or self.prior_map != "none"):
            raise InputError(f"a two-handed semantic module needs condition='scm' (the 10-column SCM), "
                             f"denoiser='point' and prior_map='none', got condition={self.condition!r}, "
                             f"denoiser={self.denoiser!r}, prior_map={self.prior_map!r}.")
        if self.cond_features not in COND_FEATURES:
            raise InputError(f"cond_features must be one of {COND_FEATURES} ('raw': the condition as it is, the "
                             f"paper; 'proximity': plus its proximity field), got {self.cond_features!r}.")
        if self.denoiser not in ("point", "flat"):
            raise InputError(f"denoiser must be 'point' or 'flat', got {self.denoiser!r}.")
        LossWeights(self.lambda_alpha, self.lambda_beta, 0.0)
        if self.lc_target not in LC_TARGETS:
            raise InputError(f"lc_target must be one of {LC_TARGETS}, got {self.lc_target!r}.")
        if self.prior_map not in PRIOR_MAPS:
            raise InputError(f"prior_map must be one of {PRIOR_MAPS} ('none': the network predicts the map, the "
                             f"paper; 'scm': a correction to the SCM-derived map), got {self.prior_map!r}.")
        if self.prior_map == "scm" and (self.condition not in ("scm", "bm") or self.cond_features != "proximity"):
            raise InputError(f"prior_map='scm' needs condition 'scm' or 'bm' with cond_features='proximity' (the "
                             f"prior is read off the proximity field), got condition={self.condition!r}, "
                             f"cond_features={self.cond_features!r}; pass prior_map='none'.")


class SemanticModule(nn.Module):
    """The Semantic Conditional Module: a diffusion over the contact map conditioned on SCM / BM / GM / nothing.

    ``training_loss(batch, generator)`` for :func:`clickdiff_lite.train.train` (the batch fields it reads:
    :attr:`batch_fields`); ``sample(obj_points, cond, ...)`` -> heatmaps;
    ``model_fn(obj_points, cond)`` -> the x0 predictor that :class:`~.dual.ClickDiff` interleaves with the contact
    module; ``checkpoint_extra()`` / ``from_checkpoint(path)``.
    """

    kind = "semantic"
    config_class = SemanticModuleConfig
    #: The ``config.hands`` this class builds (two hands: :class:`~.bimanual.BimanualSemanticModule`).
    HANDS = 1

    def __init__(self, config: Optional[SemanticModuleConfig] = None, **overrides):
        super().__init__()
        self.config = c = resolve_config(SemanticModuleConfig, config, overrides, "SemanticModule")
        if c.hands != self.HANDS:
            raise InputError(f"{type(self).__name__} builds hands={self.HANDS}, the config says hands={c.hands}: for "
                             f"two hands use clickdiff_lite.models.bimanual.BimanualSemanticModule.")
        k = condition_channels(c.condition, c.cond_features) * c.hands
        if c.denoiser == "point":
            self.net_config = SemanticDenoiserConfig.preset(c.width, cond_channels=k, map_channels=c.hands, **c.net)
            self.net = SemanticDenoiser(self.net_config)
        else:
            self.net_config = FlatSemanticDenoiserConfig.preset(c.width, cond_channels=k, n_points=c.n_points, **c.net)
            self.net = FlatSemanticDenoiser(self.net_config)
        if c.prior_map != "none":  # an untrained module returns the prior map (module docstring)
            nn.init.zeros_(self.net.out.weight)
            nn.init.zeros_(self.net.out.bias)
        self.schedule = NoiseSchedule.make(c.schedule, c.timesteps)
        self.weights = LossWeights(c.lambda_alpha, c.lambda_beta, 0.0)

    # ----------------------------------------------------------------------------------------- construction
    @classmethod
    def from_train_config(cls, cfg) -> "SemanticModule":
        """Build from a :class:`clickdiff_lite.train.TrainConfig` (``cfg.condition``, ``cfg.denoiser``, ``cfg.width``,
        ``cfg.n_points``, ``cfg.timesteps``, ``cfg.schedule``, ``cfg.lambda_alpha``, ``cfg.lambda_beta``,
        ``cfg.net``: the denoiser overrides)."""
        return cls(SemanticModuleConfig(
            condition=cfg.condition, denoiser=cfg.denoiser, width=cfg.width, n_points=cfg.n_points,
            timesteps=cfg.timesteps, schedule=cfg.schedule, lambda_alpha=cfg.lambda_alpha,
            lambda_beta=cfg.lambda_beta, net=dict(cfg.net), cond_features=getattr(cfg, "cond_features", "proximity"),
            lc_target=getattr(cfg, "lc_target", "union"), prior_map=getattr(cfg, "prior_map", "none")))

    def checkpoint_extra(self) -> dict[str, Any]:
        """What :func:`clickdiff_lite.train.save_checkpoint` stores beside the weights to rebuild this module
        (:func:`~.checkpoint.checkpoint_extra`)."""
        return checkpoint_extra(self)

    @classmethod
    def from_checkpoint(cls, path_or_state, *, ema: bool = True, map_location="cpu") -> "SemanticModule":
        """Rebuild from a checkpoint written by the training loop or :func:`clickdiff_lite.pipeline.export_checkpoint`
        (the EMA weights when present and ``ema``). Raises :class:`CheckpointError` naming the path."""
        return module_from_state(cls, path_or_state, ema=ema, map_location=map_location)[0]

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

    def map_shape(self, obj_points: Tensor) -> tuple[int, ...]:
        """The shape of the diffused maps for object points (B, N, 3): (B, N), or (B, hands, N) for two hands."""
        B, N = obj_points.shape[:2]
        return (B, N) if self.config.hands == 1 else (B, self.config.hands, N)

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

    def condition_features(self, obj_points: Tensor, cond: Optional[Tensor]) -> Optional[Tensor]:
        """What the network reads of a condition (B, N, K): the condition itself ("raw"), or with
        ``cond_features="proximity"`` and a binary kind (scm, bm), ``[cond, proximity_field(obj_points, cond)]``
        (B, N, 2K) (module docstring)."""
        if cond is None or self.config.cond_features != "proximity" or self.condition not in ("scm", "bm"):
            return cond
        from ..contact import proximity_field

        return torch.cat([cond, proximity_field(obj_points, cond).to(cond.dtype)], dim=-1)

    # ---------------------------------------------------------------------------------------------- network
    def model_fn(self, obj_points: Tensor, cond: Optional[Tensor] = None, knn: Optional[Tensor] = None,
                 features: Optional[Tensor] = None):
        """The x0 predictor ``fn(y_t (B, N), t (B,)) -> y0_hat (B, N)`` for fixed object points (B, N, 3) and
        condition; the kNN graph (B, N, local_k) of the per-point denoiser is computed once here unless given
        (it is invariant to rigid motion, so :func:`clickdiff_lite.pipeline.train_module` computes it once per
        training sample). ``cond`` is the condition (B, N, K) of :meth:`condition_from_batch` /
        :meth:`condition_from_scm`; its :meth:`condition_features` are computed here, once, unless given as
        ``features`` (B, N, C) (precomputed per training sample: they are invariant to rigid motion).
        """
        cond = features if features is not None else self.condition_features(obj_points, cond)
        if isinstance(self.net, SemanticDenoiser) and self.net_config.local_k > 0:
            if knn is None or knn.shape[-1] != self.net_config.local_k:
                knn = knn_indices(obj_points, self.net_config.local_k)
            knn = knn.to(device=obj_points.device, dtype=torch.long)
            net = lambda y, t: self.net(y, t, obj_points, cond, knn=knn)  # noqa: E731
        else:
            net = lambda y, t: self.net(y, t, obj_points, cond)  # noqa: E731
        if self.config.prior_map == "none":
            return net
        prior = self.to_diffusion(self.prior_from_features(cond))
        return lambda y, t: prior + net(y, t)

    def prior_from_features(self, features: Tensor) -> Tensor:
        """The SCM-derived map (B, N) in [0, 1] (:func:`clickdiff_lite.contact.scm_heatmap`, tau 5 mm) read off the
        proximity channels of :meth:`condition_features` (B, N, 2K): with ``p_k = 1 - d_k / s`` (s the proximity
        scale, 3 cm) the distance to the nearest touched point is ``(1 - max_k p_k) s``, so the map is
        ``clip(1 - (1 - max_k p_k) s / tau, 0, 1)`` - exact, and without a second all-pairs distance."""
        from ..constants import TAU_SCM
        from ..contact.maps import PROXIMITY_SCALE

        k = features.shape[-1] // 2
        near = features[..., k:].amax(-1)
        return (1.0 - (1.0 - near) * (PROXIMITY_SCALE / TAU_SCM)).clamp(0.0, 1.0)

    #: Batch fields :meth:`training_loss` reads when a batch has them (not required): ``knn`` (B, N, local_k), the
    #: precomputed neighbour indices (:class:`clickdiff_lite.pipeline.KnnBatchSource`); ``cond_features`` (B, N, C),
    #: the precomputed :meth:`condition_features` (:class:`clickdiff_lite.pipeline.FeatureBatchSource`).
    optional_batch_fields: tuple[str, ...] = ("knn", "cond_features")

    @property
    def batch_fields(self) -> tuple[str, ...]:
        """The batch fields :meth:`training_loss` reads with this config: ``obj_points`` (B, N, 3),
        ``contact_heatmap`` (B, N), ``binary`` (B, N; for L_C, when lambda_beta > 0) and the condition's field
        (:data:`CONDITIONS`: ``scm`` (B, N, 5), ``binary`` or ``gaussian`` (B, N); none for "none").
        :func:`clickdiff_lite.train.train` checks at set-up that its batch source provides them."""
        fields = ["obj_points", "contact_heatmap"]
        if self.weights.beta > 0:
            fields.append("binary")
        cond = CONDITIONS[self.condition][0]
        if cond is not None and cond not in fields:
            fields.append(cond)
        return tuple(fields)

    def training_loss(self, batch: dict[str, Tensor], generator: torch.Generator) -> tuple[Tensor, dict[str, Tensor]]:
        """One x0-prediction step: ``t ~ U{0..T-1}``, ``y_t = q_sample(2 C - 1, t, eps)``, ``C~ = (net(y_t) + 1)/2``
        (paper Eq. 2; batch: :attr:`batch_fields`, and ``knn`` when present),
        loss = lambda_alpha L_R(C~, C) + lambda_beta L_C(C~, BM) (paper Eq. 11; L_C's target: ``lc_target``). Every parameter is used (DDP-safe).
        """
        pts = batch["obj_points"]
        heat = batch["contact_heatmap"]
        fn = self.model_fn(pts, self.condition_from_batch(batch), batch.get("knn"), batch.get("cond_features"))
        pred = x0_prediction_loss(self.schedule, fn, self.to_diffusion(heat), generator=generator)
        binary = batch["binary"] if self.weights.beta > 0 else None  # L_C only
        n = pts.shape[1]  # two hands: (B, 2, N) -> (2B, N), L_R and L_C per map (one hand: unchanged)
        flat = [None if x is None else x.reshape(-1, n) for x in (self.to_heatmap(pred.x0_hat), heat, binary)]
        loss, logs = semantic_loss(*flat, self.weights, lc_target=self.config.lc_target)
        return loss, logs

    @torch.no_grad()
    def sample(self, obj_points: Tensor, cond: Optional[Tensor] = None, *, sampler: str = "ddim",
               steps: Optional[int] = None, eta: Optional[float] = None, generator: Optional[torch.Generator] = None,
               seed: Optional[int] = None, progress: bool = False) -> Tensor:
        """Sample contact heatmaps (B, N) in [0, 1] for object points (B, N, 3) and a condition (B, N, K) alone
        (without the contact module). sampler "ddpm" (T steps) | "ddim" (``steps``, default 50)."""
        if generator is None:
            generator = torch.Generator().manual_seed(0 if seed is None else int(seed))
        y = diffusion_sample(self.schedule, self.model_fn(obj_points, cond), self.map_shape(obj_points), kind=sampler,
                             steps=steps, eta=eta, clip_x0=(-1.0, 1.0), generator=generator,
                             device=obj_points.device, progress=progress)
        return self.to_heatmap(y).clamp(0.0, 1.0)

