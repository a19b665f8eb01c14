"""ClickDiff's models (paper Sec. 4.2): the diffusion process and the x0-predicting networks.

- :mod:`.diffusion`: :class:`NoiseSchedule` (linear / cosine; ``q_sample``, the step-level reverse API
  ``sampling_timesteps`` + ``step``), :func:`x0_prediction_loss`, :func:`ddpm_sample`, :func:`ddim_sample`.
- :mod:`.pointnet`: :class:`PointNetEncoder` (per-point + global features), the sinusoidal timestep embedding.
- :mod:`.denoisers`: :class:`SemanticDenoiser` (per-point, any N), :class:`FlatSemanticDenoiser` (official-like,
  fixed N), :class:`ContactDenoiser` (61 MANO params), :class:`ParamNormalizer`, and their size configs.
- :mod:`.semantic_module`: :class:`SemanticModule` (SCM / BM / GM / no condition -> contact map, Eq. 2, L_semantic).
- :mod:`.contact_module`: :class:`ContactModule` (contact map -> 61 MANO params, Eq. 3, L_contact through the hand).
- :mod:`.dual`: :class:`ClickDiff`, the Dual Generation Framework (Eq. 4): ``from_pretrained``, ``generate``,
  ``generate_from_clicks``; :func:`train_module`, :func:`export_checkpoint`.
"""
from __future__ import annotations

from .denoisers import (  # noqa: F401
    ContactDenoiser, ContactDenoiserConfig, FlatSemanticDenoiser, FlatSemanticDenoiserConfig, ParamNormalizer,
    SemanticDenoiser, SemanticDenoiserConfig,
)
from .diffusion import (  # noqa: F401
    NoiseSchedule, X0Prediction, cosine_betas, ddim_sample, ddpm_sample, linear_betas, randn, sample,
    sample_timesteps_and_noise, x0_prediction_loss,
)
from .pointnet import PointNetEncoder, TimestepEmbedding, timestep_embedding  # noqa: F401
from .semantic_module import SemanticModule, SemanticModuleConfig  # noqa: F401
from .contact_module import ContactModule, ContactModuleConfig  # noqa: F401
from .dual import ClickDiff, Grasps, bundled_checkpoint_dir, export_checkpoint, train_module  # noqa: F401

__all__ = [
    "NoiseSchedule", "X0Prediction", "cosine_betas", "linear_betas", "randn", "sample", "ddpm_sample",
    "ddim_sample", "sample_timesteps_and_noise", "x0_prediction_loss",
    "PointNetEncoder", "TimestepEmbedding", "timestep_embedding",
    "SemanticDenoiser", "SemanticDenoiserConfig", "FlatSemanticDenoiser", "FlatSemanticDenoiserConfig",
    "ContactDenoiser", "ContactDenoiserConfig", "ParamNormalizer",
    "SemanticModule", "SemanticModuleConfig", "ContactModule", "ContactModuleConfig",
    "ClickDiff", "Grasps", "bundled_checkpoint_dir", "export_checkpoint", "train_module",
]
