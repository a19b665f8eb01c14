"""A GrabNet-style grasp CVAE: object points -> MANO grasp, the baseline a user would pick instead of ClickDiff.

GrabNet's CoarseNet (Taheri et al., ECCV 2020; the paper's "GN" column of Table 1) is a conditional VAE: an encoder
reads the object's encoding and the hand's parameters and gives a 16-d latent, a decoder maps (latent, object
encoding) back to the hand; at test time the latent is drawn from N(0, I) and decoded, so the grasp depends on the
object alone (no contact condition). Here the object encoding is a PointNet global feature
(:class:`~.pointnet.PointNetEncoder`, as ClickDiff's denoisers use, instead of GrabNet's basis point set) and the
hand is our 61-d MANO vector, standardised by a :class:`~.denoisers.ParamNormalizer`.

Training loss (``training_loss``, for :func:`clickdiff_lite.train.train`): ``lambda_r L_R + lambda_v L_V +
lambda_kl KL`` with L_R and L_V those of ClickDiff's contact module (:func:`clickdiff_lite.losses.contact_loss`,
paper Eq. 7 and 10: standardised params, hand vertices in ``unit``) and KL the usual Gaussian KL divergence of the
posterior from N(0, I) (GrabNet weights it 5e-3). The GraspTTA-style variant ("GA" in Table 1) is this CVAE
followed by test-time contact fitting (:mod:`clickdiff_lite.refine`), done by the caller
(:mod:`clickdiff_lite.ablate`'s "baselines" table).

The sampling side offers what :func:`clickdiff_lite.evaluate.generate_for_conditions` uses of a ClickDiff
(``semantic`` None, ``sample_batch``, ``hand``, ``device``, ``n_points``), so the CVAE is scored by the same code.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Optional

import torch
from torch import Tensor, nn

from ..constants import N_MANO
from ..errors import InputError
from ..losses import DEFAULT_UNIT, LossWeights, contact_loss
from .checkpoint import module_from_state
from .config import DictConfig, resolve_config
from .contact_module import ContactModule
from .denoisers import ParamNormalizer
from .diffusion import randn
from .pointnet import PointNetEncoder

__all__ = ["CVAEConfig", "GraspCVAE"]


@dataclasses.dataclass(frozen=True)
class CVAEConfig(DictConfig):
    """Everything that defines a :class:`GraspCVAE` (stored in its checkpoints).

    n_points: the N it is trained at (any N works: the encoder max-pools). latent_dim: GrabNet's 16.
    point_widths / global_dim: the object PointNet. hidden / n_layers: the encoder and decoder MLPs.
    lambda_r / lambda_v / lambda_kl: weights of L_R (standardised params), L_V (vertices, ``unit`` metres) and the
    KL term (0 switches L_R or L_V off). hand_side: "right" | "left".
    """

    n_points: int = 512
    latent_dim: int = 16
    point_widths: tuple[int, ...] = (32, 64)
    global_dim: int = 128
    hidden: int = 256
    n_layers: int = 2
    lambda_r: float = 1.0
    lambda_v: float = 0.5
    lambda_kl: float = 5e-3
    unit: float = DEFAULT_UNIT
    hand_side: str = "right"

    def __post_init__(self):
        if self.latent_dim < 1 or self.hidden < 1 or self.n_layers < 1:
            raise InputError(f"latent_dim, hidden and n_layers must be >= 1, got {self.latent_dim}, {self.hidden}, "
                             f"{self.n_layers}.")
        LossWeights(self.lambda_r, self.lambda_v, self.lambda_kl)  # each a number >= 0


def _mlp(d_in: int, hidden: int, n_layers: int, d_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(n_layers):
        layers += [nn.Linear(d_in if i == 0 else hidden, hidden), nn.LayerNorm(hidden), nn.SiLU()]
    return nn.Sequential(*layers, nn.Linear(hidden, d_out))


class GraspCVAE(nn.Module):
    """GrabNet-style CVAE (module docstring). ``encode(obj_points (B, N, 3), mano (B, 61))`` -> (mu, logvar)
    (B, latent); ``decode(obj_points, z (B, latent))`` -> MANO params (B, 61), physical units; ``sample(obj_points,
    generator)`` draws z ~ N(0, I); ``training_loss(batch, generator)``; ``from_checkpoint(path)``."""

    kind = "cvae"
    config_class = CVAEConfig
    semantic = None          # the ClickDiff sampling interface: no semantic module, no contact condition
    condition = "none"
    optional_batch_fields: tuple[str, ...] = ()

    def __init__(self, config: Optional[CVAEConfig] = None, *, hand=None, **overrides):
        super().__init__()
        self.config = c = resolve_config(CVAEConfig, config, overrides, "GraspCVAE")
        self.net_config = c  # what checkpoint_extra stores as the network's sizes
        self.object_encoder = PointNetEncoder(3, c.point_widths, c.global_dim)
        g = self.object_encoder.global_dim
        self.encoder = _mlp(g + N_MANO, c.hidden, c.n_layers, 2 * c.latent_dim)
        self.decoder = _mlp(g + c.latent_dim, c.hidden, c.n_layers, N_MANO)
        self.normalizer = ParamNormalizer(N_MANO)
        self.__dict__["_hand_by_device"] = {} if hand is None else {str(hand.device): hand}

    # ----------------------------------------------------------------------------------------- construction
    @classmethod
    def from_train_config(cls, cfg, hand=None) -> "GraspCVAE":
        """From a :class:`clickdiff_lite.train.TrainConfig` (``module="cvae"``): ``n_points``, ``lambda_alpha``
        -> ``lambda_r``, ``lambda_beta`` -> ``lambda_v``, ``unit``, and ``cfg.net`` (any :class:`CVAEConfig`
        field, e.g. ``latent_dim`` or ``lambda_kl``)."""
        return cls(CVAEConfig(**{"n_points": cfg.n_points, "lambda_r": cfg.lambda_alpha, "lambda_v": cfg.lambda_beta,
                                 "unit": float(cfg.unit), **dict(cfg.net)}), hand=hand)

    def checkpoint_extra(self) -> dict[str, Any]:
        """What :func:`clickdiff_lite.train.save_checkpoint` stores to rebuild this module."""
        from .checkpoint import checkpoint_extra

        return checkpoint_extra(self)

    @classmethod
    def from_checkpoint(cls, path_or_state, *, ema: bool = True, map_location="cpu", hand=None) -> "GraspCVAE":
        """Rebuild from a training checkpoint (``last.pt``; EMA weights when present and ``ema``)."""
        return module_from_state(cls, path_or_state, ema=ema, map_location=map_location, hand=hand)[0]

    #: Fit the MANO standardisation on the training set's ``mano`` (S, 61), before training: the contact module's own
    #: method (it reads only ``normalizer``).
    fit_normalizer = ContactModule.fit_normalizer

    # ----------------------------------------------------------------------------------------- the ClickDiff side
    @property
    def n_points(self) -> int:
        return self.config.n_points

    @property
    def device(self) -> torch.device:
        return self.normalizer.mean.device

    #: The hand layer on ``device`` (default: the module's), loaded on first use and kept out of the state dict:
    #: the contact module's own method (it reads ``_hand_by_device``, ``normalizer`` and ``config.hand_side``).
    hand = ContactModule.hand

    # ----------------------------------------------------------------------------------------- the network
    def _object(self, obj_points: Tensor) -> Tensor:
        if obj_points.dim() != 3 or obj_points.shape[-1] != 3:
            raise InputError(f"obj_points must have shape (B, N, 3), got {tuple(obj_points.shape)}.")
        return self.object_encoder(obj_points * 10.0)[1]  # decimetres, as the denoisers' xyz_scale

    def encode(self, obj_points: Tensor, mano: Tensor) -> tuple[Tensor, Tensor]:
        h = self.encoder(torch.cat([self._object(obj_points), self.normalizer.normalize(mano)], dim=-1))
        mu, logvar = h.chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 10.0)

    def decode_std(self, obj_points: Tensor, z: Tensor, feature: Optional[Tensor] = None) -> Tensor:
        """The standardised params (B, 61) decoded from z (B, latent)."""
        g = self._object(obj_points) if feature is None else feature
        return self.decoder(torch.cat([g, z], dim=-1))

    def decode(self, obj_points: Tensor, z: Tensor) -> Tensor:
        return self.normalizer.denormalize(self.decode_std(obj_points, z))

    @property
    def batch_fields(self) -> tuple[str, ...]:
        """``obj_points`` (B, N, 3), ``mano`` (B, 61) and, when lambda_v > 0, ``hand_vertices`` (B, 778, 3)."""
        return ("obj_points", "mano") + (("hand_vertices",) if self.config.lambda_v > 0 else ())

    def training_loss(self, batch: dict[str, Tensor], generator: torch.Generator) -> tuple[Tensor, dict[str, Tensor]]:
        """``lambda_r L_R + lambda_v L_V + lambda_kl KL`` on one batch (module docstring); logs each term."""
        if not bool(self.normalizer.fitted):
            raise InputError("the CVAE's ParamNormalizer is not fitted: call fit_normalizer(train_samples.mano) "
                             "before training.")
        c = self.config
        pts, mano = batch["obj_points"], batch["mano"]
        g = self._object(pts)
        x0 = self.normalizer.normalize(mano)
        mu, logvar = self.encoder(torch.cat([g, x0], dim=-1)).chunk(2, dim=-1)
        logvar = logvar.clamp(-10.0, 10.0)
        eps = randn(mu.shape, generator, device=mu.device)
        recon = self.decode_std(pts, mu + (0.5 * logvar).exp() * eps, feature=g)
        verts = self.hand(recon.device)(self.normalizer.denormalize(recon).float()).vertices if c.lambda_v > 0 else None
        loss, logs = contact_loss(recon, x0, LossWeights(c.lambda_r, c.lambda_v, 0.0), pred_vertices=verts,
                                  gt_vertices=batch.get("hand_vertices") if c.lambda_v > 0 else None, unit=c.unit)
        kl = (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()
        logs["KL"] = kl.detach()
        return loss + c.lambda_kl * kl, logs

    @torch.no_grad()
    def sample(self, obj_points: Tensor, generator: Optional[torch.Generator] = None) -> Tensor:
        """MANO params (B, 61) for object points (B, N, 3): z ~ N(0, I) from ``generator``, decoded."""
        z = randn((obj_points.shape[0], self.config.latent_dim), generator, device=obj_points.device)
        return self.decode(obj_points, z)

    @torch.no_grad()
    def sample_batch(self, obj_points: Tensor, cond=None, *, generator: Optional[torch.Generator] = None,
                     contact_map=None, **_) -> tuple[None, Tensor]:
        """ClickDiff's ``sample_batch`` signature: (None, MANO params (B, 61)); the condition is ignored (the CVAE
        sees the object alone) and so are the sampler settings (one decoder pass)."""
        return None, self.sample(obj_points.to(self.device), generator)
