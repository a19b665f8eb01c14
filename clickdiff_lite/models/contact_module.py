"""The Contact Conditional Module (paper Sec. 4.2, Eq. 3): contact map + object points -> MANO grasp.

``M~0 = CGM(M~n | C~0, O)``: a Gaussian diffusion over the 61 MANO parameters (global_orient | hand_pose |
transl | betas), standardised per dimension by a :class:`~.denoisers.ParamNormalizer` fitted on the training
params, whose network (:class:`~.denoisers.ContactDenoiser`) predicts the clean params from the noisy ones, the
contact heatmap and the object points. Trained with (paper Eq. 12, :mod:`clickdiff_lite.losses`)::

    L_contact = lambda_alpha L_R + lambda_beta L_V + lambda_theta L_TGC

L_R on the standardised params; L_V and L_TGC on the hand that the differentiable hand layer
(:func:`clickdiff_lite.hand.load_hand`) makes of the *denormalised* x0 estimate, so their gradients reach the
network through the hand layer; L_TGC (paper Eq. 5) uses the sample's ground-truth SCM. ``use_contact_map=False``
is the single-stage unconditioned baseline (paper Sec. 5.3, "Impact of dual framework", strategy (4): the same
network fed zeros instead of the contact map).

The hand layer is not a submodule: its buffers stay out of this module's checkpoints, the EMA and DDP (it has no
trainable parameters of ours). Fit the normaliser (:meth:`ContactModule.fit_normalizer`) before training, and
before the training loop creates its EMA copy.
"""
from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field
from typing import Any, ClassVar, Optional

import torch
from torch import Tensor, nn

from ..constants import N_FINGERS, N_MANO
from ..errors import InputError
from ..losses import DEFAULT_UNIT, LossWeights, contact_loss
from .checkpoint import checkpoint_extra, module_from_state
from .config import DiffusionModuleConfig, resolve_config
from .denoisers import ContactDenoiser, ContactDenoiserConfig, ParamNormalizer
from .diffusion import NoiseSchedule, sample as diffusion_sample, x0_prediction_loss

log = logging.getLogger(__name__)

__all__ = ["ContactModuleConfig", "ContactModule"]


@dataclass(frozen=True)
class ContactModuleConfig(DiffusionModuleConfig):
    """Everything that defines a Contact Conditional Module (stored in its checkpoints).

    use_contact_map: condition on the contact map (False: the unconditioned baseline; checkpoints written before
    the rename store it as ``use_contact``, read through :attr:`RENAMED`). width: denoiser preset
    "quick" | "paper". n_points: the N it is trained at. timesteps / schedule: the diffusion (must match the
    semantic module's T for the dual loop). lambda_alpha / lambda_beta / lambda_theta: weights of L_R / L_V /
    L_TGC (paper 2, 0.5, 1; 0 switches a term off). unit: length unit of L_V and L_TGC in metres (0.01 = cm,
    see :mod:`clickdiff_lite.losses`). hand_side: "right" | "left". net: overrides of the denoiser config.
    hands: 1 (61 params of the ``hand_side`` hand) | 2 (the bimanual model, paper Sec. 5 / Table 2: right | left
    params (2, 61) denoised as one 122-vector given both hands' maps; :class:`~.bimanual.BimanualContactModule`);
    a stored config without the field is 1. scm_condition: also condition on the SCM (B, N, 5) beside the contact
    map, per point ``[C, SCM]`` (6 channels; beyond the paper, whose Eq. 3 sees C and O only: the map says where
    the hand touches, not which finger touches where, so a map touched on two opposite sides fits a hand turned
    either way - ``docs/headroom.md``); one hand only; a stored config without the field is False.
    """

    use_contact_map: bool = True
    scm_condition: bool = False
    lambda_theta: float = 1.0
    unit: float = DEFAULT_UNIT
    hand_side: str = "right"
    net: dict[str, Any] = field(default_factory=dict)
    hands: int = 1

    RENAMED: ClassVar[dict[str, str]] = {"use_contact": "use_contact_map"}

    def __post_init__(self):
        LossWeights(self.lambda_alpha, self.lambda_beta, self.lambda_theta)
        if not self.unit > 0:
            raise InputError(f"unit must be a positive length in metres (0.01 = cm), got {self.unit}.")
        if self.hands not in (1, 2):
            raise InputError(f"hands must be 1 (one hand) or 2 (both hands, paper Table 2), got {self.hands!r}.")
        if self.scm_condition and (self.hands != 1 or not self.use_contact_map):
            raise InputError("scm_condition=True needs one hand (hands=1) and the contact map (use_contact_map=True), "
                             f"got hands={self.hands}, use_contact_map={self.use_contact_map}.")


class ContactModule(nn.Module):
    """The Contact Conditional Module: a diffusion over standardised MANO params conditioned on a contact map.

    ``training_loss(batch, generator)`` (the batch fields it reads: :attr:`batch_fields`);
    ``sample(obj_points, contact)`` -> MANO params (B, 61); ``model_fn(obj_points)``
    -> the x0 predictor that :class:`~.dual.ClickDiff` interleaves with the semantic module; ``hand_output(params)``
    -> vertices and joints; ``checkpoint_extra()`` / ``from_checkpoint(path)``.
    """

    kind = "contact"
    config_class = ContactModuleConfig
    #: The ``config.hands`` this class builds (two hands: :class:`~.bimanual.BimanualContactModule`).
    HANDS = 1

    def __init__(self, config: Optional[ContactModuleConfig] = None, *, hand=None, **overrides):
        super().__init__()
        self.config = c = resolve_config(ContactModuleConfig, config, overrides, "ContactModule")
        if c.hands != self.HANDS:
            raise InputError(f"{type(self).__name__} builds hands={self.HANDS}, the config says hands={c.hands}: for "
                             f"two hands use clickdiff_lite.models.bimanual.BimanualContactModule.")
        channels = c.hands * (1 + N_FINGERS if c.scm_condition else 1)
        self.net_config = ContactDenoiserConfig.preset(c.width, use_contact_map=c.use_contact_map,
                                                       n_params=N_MANO * c.hands, contact_channels=channels, **c.net)
        self.net = ContactDenoiser(self.net_config)
        self.normalizer = ParamNormalizer(N_MANO * c.hands)
        self.schedule = NoiseSchedule.make(c.schedule, c.timesteps)
        self.weights = LossWeights(c.lambda_alpha, c.lambda_beta, c.lambda_theta)
        # not submodules: kept out of state_dict / EMA / DDP (see the module docstring)
        self.__dict__["_hand_by_device"] = {} if hand is None else {str(hand.device): hand}
        self.__dict__["_pads"] = None

    # ----------------------------------------------------------------------------------------- construction
    @classmethod
    def from_train_config(cls, cfg, hand=None) -> "ContactModule":
        """Build from a :class:`clickdiff_lite.train.TrainConfig`: ``cfg.use_contact_map`` (False: the
        unconditioned baseline), ``cfg.width``, ``cfg.n_points``, ``cfg.timesteps``, ``cfg.schedule``,
        ``cfg.lambda_*``, ``cfg.unit``, ``cfg.net`` (the denoiser overrides)."""
        return cls(ContactModuleConfig(
            use_contact_map=bool(cfg.use_contact_map), width=cfg.width, n_points=cfg.n_points,
            timesteps=cfg.timesteps, schedule=cfg.schedule, lambda_alpha=cfg.lambda_alpha,
            lambda_beta=cfg.lambda_beta, lambda_theta=cfg.lambda_theta, unit=float(cfg.unit), net=dict(cfg.net),
            scm_condition=bool(getattr(cfg, "scm_condition", False))), hand=hand)

    def checkpoint_extra(self) -> dict[str, Any]:
        """What :func:`clickdiff_lite.train.save_checkpoint` stores beside the weights to rebuild this module
        (:func:`~.checkpoint.checkpoint_extra`, plus the kind of hand it was trained with)."""
        hand = self.hand()
        return checkpoint_extra(self, hand={"side": hand.side, "is_standin": bool(hand.is_standin),
                                            "model_path": str(hand.model_path)})

    @classmethod
    def from_checkpoint(cls, path_or_state, *, ema: bool = True, map_location="cpu", hand=None) -> "ContactModule":
        """Rebuild from a checkpoint (EMA weights when present and ``ema``); warns when the checkpoint was trained
        with another kind of hand (stand-in vs MANO) than the one loaded now."""
        module, state, where = module_from_state(cls, path_or_state, ema=ema, map_location=map_location, hand=hand)
        trained = state["extra"].get("hand", {})
        if "is_standin" in trained and bool(trained["is_standin"]) != bool(module.hand().is_standin):
            log.warning("%s was trained with the %s hand but the %s hand is loaded now: grasps will be off", where,
                        "stand-in" if trained["is_standin"] else "MANO", "stand-in" if module.hand().is_standin else "MANO")
        return module

    # ------------------------------------------------------------------------------------------------- hand
    def hand(self, device=None):
        """The hand layer on ``device`` (default: the module's device), loaded on first use."""
        device = torch.device(device) if device is not None else self.normalizer.mean.device
        cache = self.__dict__["_hand_by_device"]
        key = str(device)
        if key not in cache:
            if cache:
                cache[key] = next(iter(cache.values())).to(device)
            else:
                from ..hand import load_hand

                cache[key] = load_hand(side=self.config.hand_side, device=device)
        return cache[key]

    def pads(self):
        """The hand's TGC finger pads (``tgc.compute_pads``), computed once."""
        if self.__dict__["_pads"] is None:
            from ..tgc import compute_pads

            self.__dict__["_pads"] = compute_pads(self.hand("cpu"))
        return self.__dict__["_pads"]

    def hand_output(self, params: Tensor):
        """MANO params (B, 61) -> HandOutput(vertices (B, 778, 3), joints (B, 21, 3)) metres, differentiable."""
        return self.hand(params.device)(params)

    # ------------------------------------------------------------------------------------------- normaliser
    def fit_normalizer(self, mano: Tensor) -> "ContactModule":
        """Fit the per-dimension mean / std of the MANO params on the training set's ``mano`` (S, 61). Call it
        before training (the training loop's EMA copies the buffers when it starts)."""
        self.normalizer.fit(mano.to(self.normalizer.mean.device))
        return self

    @property
    def use_contact_map(self) -> bool:
        """Whether the module is conditioned on the contact map (False: the unconditioned baseline)."""
        return self.config.use_contact_map

    @property
    def use_contact(self) -> bool:
        """Deprecated name of :attr:`use_contact_map`."""
        warnings.warn("ContactModule.use_contact is deprecated: use use_contact_map", DeprecationWarning, stacklevel=2)
        return self.use_contact_map

    @property
    def n_points(self) -> int:
        return self.config.n_points

    # ---------------------------------------------------------------------------------------------- network
    @property
    def scm_condition(self) -> bool:
        """Whether the module also reads the SCM (``ContactModuleConfig.scm_condition``, beyond the paper)."""
        return bool(self.config.scm_condition)

    def model_fn(self, obj_points: Tensor, scm: Optional[Tensor] = None):
        """The x0 predictor ``fn(m_t (B, 61), t (B,), contact (B, N) | None) -> m0_hat (B, 61)`` (standardised)
        for fixed object points (B, N, 3) and, with :attr:`scm_condition`, a fixed SCM (B, N, 5) in {0, 1}.

        Without gradients (sampling), the encoding of the object and its contact map (``ContactDenoiser.encode``,
        which sees neither m_t nor t) is kept while ``fn`` is called with the same contact tensor: a sampler that
        passes one fixed map to every step (the mean-map loop, a given map) encodes it once, not once a step."""
        if self.scm_condition and (scm is None or tuple(scm.shape) != (*obj_points.shape[:2], N_FINGERS)):
            got = None if scm is None else tuple(scm.shape)
            raise InputError(f"this contact module is conditioned on the SCM too (scm_condition=True): pass scm of "
                             f"shape ({obj_points.shape[0]}, {obj_points.shape[1]}, {N_FINGERS}), got {got}.")
        scm = scm.to(obj_points.dtype) if self.scm_condition else None
        last: list = []  # [the contact tensor, its encoding] of the last call without gradients

        def condition(contact):
            if not self.use_contact_map:
                return None
            if scm is None:
                return contact
            if contact is None:
                raise InputError("this contact module needs the contact map (B, N) beside the SCM.")
            c = contact[..., None] if contact.dim() == 2 else contact
            return torch.cat([c.to(scm.dtype), scm], dim=-1)

        def fn(m, t, contact=None):
            if torch.is_grad_enabled():
                return self.net(m, t, obj_points, condition(contact))
            if not last or last[0] is not contact:
                last[:] = [contact, self.net.encode(obj_points, condition(contact))]
            return self.net(m, t, obj_points, encoded=last[1])
        return fn

    #: Batch fields :meth:`training_loss` reads when a batch has them: none (all it reads is :attr:`batch_fields`).
    optional_batch_fields: tuple[str, ...] = ()

    @property
    def batch_fields(self) -> tuple[str, ...]:
        """The batch fields :meth:`training_loss` reads with this config: ``obj_points`` (B, N, 3), ``mano``
        (B, 61), ``contact_heatmap`` (B, N; when ``use_contact_map``), ``hand_vertices`` (B, 778, 3; for L_V, when
        lambda_beta > 0) and ``scm`` (B, N, 5; for L_TGC, when lambda_theta > 0).
        :func:`clickdiff_lite.train.train` checks at set-up that its batch source provides them."""
        fields = ["obj_points", "mano"]
        if self.use_contact_map:
            fields.append("contact_heatmap")
        if self.weights.beta > 0:
            fields.append("hand_vertices")
        if self.weights.theta > 0 or self.scm_condition:
            fields.append("scm")
        return tuple(fields)

    def training_loss(self, batch: dict[str, Tensor], generator: torch.Generator) -> tuple[Tensor, dict[str, Tensor]]:
        """One x0-prediction step on the standardised params (paper Eq. 3; batch: :attr:`batch_fields`); L_V /
        L_TGC on ``hand(denormalise(x0_hat))`` (paper Eq. 12). Every parameter is used (DDP-safe)."""
        if not bool(self.normalizer.fitted):
            raise InputError("the contact module's ParamNormalizer is not fitted: call module.fit_normalizer("
                             "train_samples.mano) before training (before train(), which copies it into the EMA).")
        pts = batch["obj_points"]
        contact = batch["contact_heatmap"] if self.use_contact_map else None
        fn = self.model_fn(pts, batch["scm"] if self.scm_condition else None)
        x0 = self.normalizer.normalize(batch["mano"])
        pred = x0_prediction_loss(self.schedule, lambda m, t: fn(m, t, contact), x0, generator=generator)
        w = self.weights
        verts = None
        if w.beta > 0 or w.theta > 0:
            params = self.normalizer.denormalize(pred.x0_hat).float()
            verts = self.hand_output(params).vertices
        pads = self.pads() if w.theta > 0 else None
        return contact_loss(pred.x0_hat, x0, w, pred_vertices=verts,
                            gt_vertices=batch["hand_vertices"] if w.beta > 0 else None, obj_points=pts,
                            scm=batch["scm"] if w.theta > 0 else None, pads=pads, unit=self.config.unit)

    @torch.no_grad()
    def sample(self, obj_points: Tensor, contact: Optional[Tensor] = None, *, sampler: str = "ddim",
               steps: Optional[int] = None, eta: Optional[float] = None, generator: Optional[torch.Generator] = None,
               seed: Optional[int] = None, progress: bool = False, scm: Optional[Tensor] = None) -> Tensor:
        """Sample MANO params (B, 61) (physical units) for object points (B, N, 3) and a fixed contact map (B, N)
        (ignored when ``use_contact_map=False``), without the semantic module; ``scm`` (B, N, 5) with
        :attr:`scm_condition`."""
        if self.use_contact_map and contact is None:
            raise InputError("this contact module is conditioned on a contact map: pass contact (B, N) in [0, 1].")
        if generator is None:
            generator = torch.Generator().manual_seed(0 if seed is None else int(seed))
        fn = self.model_fn(obj_points, scm)
        z = diffusion_sample(self.schedule, lambda m, t: fn(m, t, contact), (obj_points.shape[0], self.normalizer.dim),
                             kind=sampler, steps=steps, eta=eta, generator=generator, device=obj_points.device,
                             progress=progress)
        return self.normalizer.denormalize(z)
