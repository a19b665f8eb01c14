"""ClickDiff's models (paper Sec. 4.2): what ClickDiff *is*. How it is trained, exported and put behind the click
widget is :mod:`clickdiff_lite.pipeline`.

- :mod:`.diffusion`: :class:`NoiseSchedule` (linear / cosine; ``q_sample``, the step-level reverse API
  ``sampling_timesteps`` + ``step``), :func:`x0_prediction_loss`, :func:`ddpm_sample`, :func:`ddim_sample`.
- :mod:`.pointnet`: :class:`PointNetEncoder` (per-point + global features), the sinusoidal timestep embedding.
- :mod:`.denoisers`: :class:`SemanticDenoiser` (per-point, any N), :class:`FlatSemanticDenoiser` (official-like,
  fixed N), :class:`ContactDenoiser` (61 MANO params), :class:`ParamNormalizer`, and their size configs.
- :mod:`.semantic_module`: :class:`SemanticModule` (SCM / BM / GM / no condition -> contact map, Eq. 2,
  L_semantic Eq. 11).
- :mod:`.contact_module`: :class:`ContactModule` (contact map -> 61 MANO params, Eq. 3, L_contact Eq. 12 through
  the hand, with TGC Eq. 5).
- :mod:`.dual`: :class:`ClickDiff`, the Dual Generation Framework (Eq. 4): ``from_pretrained``, ``generate``,
  ``generate_from_clicks``, ``sample_batch``.
- :mod:`.bimanual`: the two-handed model (paper Sec. 5, Table 2): :class:`BimanualSemanticModule` /
  :class:`BimanualContactModule` (the two modules with ``hands=2``: SCM (N, 10) -> maps (2, N) -> params (2, 61)),
  :class:`BimanualClickDiff` (their dual loop, ``generate``, ``generate_from_clicks``), :class:`BimanualGrasps`.
- :mod:`.config`: :class:`DictConfig`, the dict round trip of every config (with field renames).
- :mod:`.checkpoint`: what a module checkpoint stores and how a module is rebuilt from one;
  :func:`bundled_checkpoint_dir`.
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
from .dual import ClickDiff, Grasps  # noqa: F401
from .bimanual import BimanualClickDiff, BimanualContactModule, BimanualGrasps, BimanualSemanticModule  # noqa: F401
from .checkpoint import bundled_checkpoint_dir  # noqa: F401
from .config import DictConfig  # noqa: F401

__all__ = [
    "NoiseSchedule", "X0Prediction", "cosine_betas", "linear_betas", "randn", "sample", "ddpm_sample",
    "ddim_sample", "sample_timesteps_and_noise", "x0_prediction_loss",
    "PointNetEncoder", "TimestepEmbedding", "timestep_embedding",
    "SemanticDenoiser", "SemanticDenoiserConfig", "FlatSemanticDenoiser", "FlatSemanticDenoiserConfig",
    "ContactDenoiser", "ContactDenoiserConfig", "ParamNormalizer",
    "SemanticModule", "SemanticModuleConfig", "ContactModule", "ContactModuleConfig",
    "ClickDiff", "Grasps", "bundled_checkpoint_dir", "DictConfig",
    "BimanualSemanticModule", "BimanualContactModule", "BimanualClickDiff", "BimanualGrasps",
]
