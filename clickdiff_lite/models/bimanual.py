"""Bimanual ClickDiff (paper Sec. 5, Table 2, the ARCTIC experiments): "synchronized generation of bimanual
parameters" with the same two modules, both hands at once.

==============================  ===================================================================================
:class:`BimanualSemanticModule`  the Semantic Conditional Module with ``hands=2``: the 10-column SCM (N, 10) (right
                                thumb..pinky, then left) and the object points -> the right | left contact maps
                                (2, N), denoised together (one per-point network, two output channels; Eq. 2)
:class:`BimanualContactModule`   the Contact Conditional Module with ``hands=2``: both maps (2 channels) and the
                                points -> right | left MANO params (2, 61), one 122-d diffusion (Eq. 3); L_V and
                                L_TGC (Eq. 5, 12) per hand, each through its own side's hand model
                                (``load_hand("right")`` / ``load_hand("left")``) with its own finger pads
:class:`BimanualClickDiff`       the Dual Generation Framework (Eq. 4) over the two: ``sample_batch``, ``generate``,
                                ``generate_from_clicks`` (clicks that name their hand, ``Click.hand``)
==============================  ===================================================================================

Nothing is copied from the one-hand models: the modules are :class:`~.semantic_module.SemanticModule` and
:class:`~.contact_module.ContactModule` with their config's ``hands = 2`` (the denoisers' ``map_channels``,
``cond_channels``, ``n_params`` and ``contact_channels`` follow from it), the same noise schedules, losses and
training loop (:func:`clickdiff_lite.pipeline_bimanual.train_bimanual_module`). What differs is the layout:
maps (B, 2, N) hand-major, params flattened right | left to (B, 122) for
the diffusion and its :class:`~.denoisers.ParamNormalizer`. Their checkpoints have their own kinds
("semantic-bimanual", "contact-bimanual"), so a one-hand loader refuses them with a clear error (and vice versa).

The bundled checkpoint (``data_samples/checkpoints/synthetic_bimanual``) is trained on the synthetic two-handed
grasps of ``data_samples/synthetic_bimanual`` (stand-in hand, not MANO), N = 600 object points as the paper's
ARCTIC runs. Sampling: the modes of :class:`~clickdiff_lite.models.dual.ClickDiff` ("mean-map" by default, beyond
the paper; "interleaved" is the paper's Eq. 4), raw diffusion samples (no test-time refinement for two hands).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..constants import N_FINGERS, N_MANO, TRANSL
from ..errors import CheckpointError, InputError
from ..losses import LossWeights, contact_loss
from .checkpoint import bundled_checkpoint_dir
from .config import resolve_config
from .contact_module import ContactModule, ContactModuleConfig
from .diffusion import randn, x0_prediction_loss
from .semantic_module import SemanticModule, SemanticModuleConfig

__all__ = ["SIDES", "BimanualSemanticModule", "BimanualContactModule", "BimanualClickDiff", "BimanualGrasps",
           "bimanual_scm_from_clicks", "BUNDLED_NAME", "MODES"]

#: Hand order of every two-handed array (design.md, section 5).
SIDES = ("right", "left")
#: ``data_samples/checkpoints/<BUNDLED_NAME>``: the bundled bimanual checkpoint.
BUNDLED_NAME = "synthetic_bimanual"
#: Sampling modes of :meth:`BimanualClickDiff.sample_batch` (as :data:`clickdiff_lite.models.dual.MODES`).
MODES = ("interleaved", "sequential", "mean-map")


def _columns(side: str) -> slice:
    """The SCM columns of ``side``: 0-4 right, 5-9 left."""
    return slice(SIDES.index(side) * N_FINGERS, (SIDES.index(side) + 1) * N_FINGERS)


# ------------------------------------------------------------------------------------------------ modules
class BimanualSemanticModule(SemanticModule):
    """SCM (B, N, 10) + object points -> right | left contact maps (B, 2, N) (paper Eq. 2 for both hands at once).

    A :class:`SemanticModule` with ``hands=2`` (any other ``hands`` given is overridden): condition "scm" (with
    ``cond_features="proximity"`` the network reads 20 channels: the SCM and each finger's proximity field), the
    per-point denoiser with two map channels, L_R + L_C per hand map (Eq. 11)."""

    kind = "semantic-bimanual"
    HANDS = 2

    def __init__(self, config: Optional[SemanticModuleConfig] = None, **overrides):
        super().__init__(resolve_config(SemanticModuleConfig, config, {**overrides, "hands": 2},
                                        "BimanualSemanticModule"))


class BimanualContactModule(ContactModule):
    """Right | left contact maps (B, 2, N) + object points -> MANO params (B, 2, 61) (paper Eq. 3, both hands).

    A :class:`ContactModule` with ``hands=2``: one diffusion over the 122 standardised params (right 61 | left 61),
    so the two hands are generated jointly (the paper's "synchronized generation"); the loss is L_R on all 122
    values plus, for each hand, L_V and L_TGC through that side's hand model and its own finger pads with its five
    SCM columns (Eq. 12 per hand, summed: each hand weighs as much as in the one-hand model).
    ``hands``: the (right, left) hand models (default ``load_hand("right")``, ``load_hand("left")``, on first use).
    """

    kind = "contact-bimanual"
    HANDS = 2

    def __init__(self, config: Optional[ContactModuleConfig] = None, *, hand=None, hands=None, **overrides):
        super().__init__(resolve_config(ContactModuleConfig, config, {**overrides, "hands": 2},
                                        "BimanualContactModule"))
        self.__dict__["_side_hands"] = {}
        self.__dict__["_side_pads"] = {}
        self.use_hands(list(hands or ()) + ([hand] if hand is not None else []))

    def use_hands(self, hands) -> "BimanualContactModule":
        """Use these hand models (each for its ``side``, on its device) instead of loading ``load_hand(side)``."""
        self.__dict__["_side_hands"].update({(h.side, str(h.device)): h for h in hands})
        return self

    def hand(self, device=None, side: str = "right"):
        """The ``side`` hand layer on ``device`` (default: the module's device), loaded on first use."""
        if side not in SIDES:
            raise InputError(f"side must be 'right' or 'left', got {side!r}.")
        device = torch.device(device) if device is not None else self.normalizer.mean.device
        cache = self.__dict__["_side_hands"]
        if (side, str(device)) not in cache:
            other = [h for (s, _), h in cache.items() if s == side]
            if other:
                cache[(side, str(device))] = other[0].to(device)
            else:
                from ..hand import load_hand

                cache[(side, str(device))] = load_hand(side=side, device=device)
        return cache[(side, str(device))]

    def hands(self, device=None) -> tuple:
        """(right, left) hand layers."""
        return tuple(self.hand(device, s) for s in SIDES)

    def pads(self, side: str = "right"):
        """The ``side`` hand's TGC finger pads (``tgc.compute_pads`` on that hand), computed once."""
        if side not in self.__dict__["_side_pads"]:
            from ..tgc import compute_pads

            self.__dict__["_side_pads"][side] = compute_pads(self.hand("cpu", side))
        return self.__dict__["_side_pads"][side]

    def hand_output(self, params: Tensor) -> tuple[Tensor, Tensor]:
        """MANO params (B, 2, 61) -> (vertices (B, 2, 778, 3), joints (B, 2, 21, 3)) metres, each hand through its
        own side's model, differentiable."""
        outs = [self.hand(params.device, s)(params[:, h]) for h, s in enumerate(SIDES)]
        return torch.stack([o.vertices for o in outs], 1), torch.stack([o.joints for o in outs], 1)

    def checkpoint_extra(self):
        out = super().checkpoint_extra()
        out["hand"]["sides"] = list(SIDES)
        return out

    def fit_normalizer(self, mano: Tensor) -> "BimanualContactModule":
        """Fit the normaliser on the training params (S, 2, 61) (flattened right | left to 122 values)."""
        return super().fit_normalizer(mano.reshape(mano.shape[0], -1))

    def model_fn(self, obj_points: Tensor):
        """``fn(m_t (B, 122), t, contact (B, 2, N) | None) -> m0_hat (B, 122)`` (standardised) for points (B, N, 3)."""
        return lambda m, t, contact=None: self.net(
            m, t, obj_points, contact.transpose(1, 2) if (contact is not None and self.use_contact_map) else None)

    def training_loss(self, batch: dict[str, Tensor], generator: torch.Generator):
        """One x0-prediction step on the 122 standardised params (Eq. 3); L_R once, L_V + L_TGC per hand (Eq. 12)
        on ``hand_side(denormalise(x0_hat))``. Batch: :attr:`batch_fields` in the bimanual layout."""
        if not bool(self.normalizer.fitted):
            raise InputError("the bimanual contact module's ParamNormalizer is not fitted: call "
                             "module.fit_normalizer(train_samples.mano) before training.")
        pts = batch["obj_points"]
        B = pts.shape[0]
        contact = batch["contact_heatmap"] if self.use_contact_map else None
        fn = self.model_fn(pts)
        x0 = self.normalizer.normalize(batch["mano"].reshape(B, -1))
        pred = x0_prediction_loss(self.schedule, lambda m, t: fn(m, t, contact), x0, generator=generator)
        w = self.weights
        verts = None
        if w.beta > 0 or w.theta > 0:
            verts = self.hand_output(self.normalizer.denormalize(pred.x0_hat).float().reshape(B, 2, N_MANO))[0]
        total, logs = 0.0, {}
        for h, side in enumerate(SIDES):  # L_R (all 122 values) with the right hand only, so it counts once
            wh = w if h == 0 else LossWeights(0.0, w.beta, w.theta)
            loss, lg = contact_loss(pred.x0_hat, x0, wh, pred_vertices=None if verts is None else verts[:, h],
                                    gt_vertices=batch["hand_vertices"][:, h] if w.beta > 0 else None, obj_points=pts,
                                    scm=batch["scm"][..., _columns(side)] if w.theta > 0 else None,
                                    pads=self.pads(side) if w.theta > 0 else None, unit=self.config.unit)
            total = total + loss
            logs.update({(k if k == "L_R" else f"{k}_{side}"): v for k, v in lg.items()})
        return total, logs

    @torch.no_grad()
    def sample(self, obj_points: Tensor, contact: Optional[Tensor] = None, **kwargs) -> Tensor:
        """MANO params (B, 2, 61) for object points (B, N, 3) and fixed maps (B, 2, N) (``ContactModule.sample``)."""
        return super().sample(obj_points, contact, **kwargs).reshape(obj_points.shape[0], 2, N_MANO)


# ------------------------------------------------------------------------------------------------ grasps
@dataclass
class BimanualGrasps:
    """S two-handed grasps of one object, metres, the frame of the given points: ``mano`` (S, 2, 61),
    ``vertices`` (S, 2, 778, 3), ``joints`` (S, 2, 21, 3), ``contact_maps`` (S, 2, N) on ``obj_points`` (N, 3),
    ``scm`` (N, 10); hand order right, left. :meth:`hand` gives one side as one-hand
    :class:`~clickdiff_lite.grasps.Grasps` (for the one-hand viewers and metrics)."""

    mano: Tensor
    vertices: Tensor
    joints: Tensor
    contact_maps: Optional[Tensor]
    obj_points: Tensor
    scm: Optional[Tensor] = None
    subset: Optional[Tensor] = None
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.mano.shape[0])

    def hand(self, side: str, hand_model=None):
        """The ``side`` hand's grasps as :class:`~clickdiff_lite.grasps.Grasps` (its 5 SCM columns; faces and
        labels of ``hand_model``, default ``load_hand(side)``)."""
        from ..grasps import Grasps

        if side not in SIDES:
            raise InputError(f"side must be 'right' or 'left', got {side!r}.")
        if hand_model is None:
            from ..hand import load_hand

            hand_model = load_hand(side)
        h = SIDES.index(side)
        return Grasps(vertices=self.vertices[:, h], joints=self.joints[:, h], mano=self.mano[:, h],
                      contact_maps=None if self.contact_maps is None else self.contact_maps[:, h],
                      obj_points=self.obj_points, scm=None if self.scm is None else self.scm[:, _columns(side)],
                      subset=self.subset, info={**self.info, "side": side}, faces=hand_model.faces,
                      finger_labels=hand_model.finger_labels, scm_labels=hand_model.scm_labels,
                      label=f"Bimanual ClickDiff, {side} hand")


def bimanual_scm_from_clicks(click_scm, clicks: Sequence) -> tuple[Tensor, list]:
    """(N, 10) click weights in [0, 1] on ``click_scm``'s points (a :class:`~clickdiff_lite.contact.ClickSCM`) for
    clicks that name their hand (``Click.hand``, default "right"), and the clicks as applied (with their hand):
    each click's weights (``ClickSCM.click_weights``) go to column ``finger`` (right) or ``5 + finger`` (left),
    several clicks of one column combining by maximum."""
    from dataclasses import replace

    from ..contact import Click

    w = np.zeros((click_scm.n_points, 2 * N_FINGERS))
    applied = []
    for k, c in enumerate(clicks):
        side = Click.coerce(c, click_scm.points, k=k).hand  # ClickSCM records the finger, not the hand
        rec = replace(click_scm.add(c, k=k), hand=side)
        col = SIDES.index(side) * N_FINGERS + int(rec.finger)
        w[:, col] = np.maximum(w[:, col], click_scm.click_weights(rec))
        applied.append(rec)
    return torch.as_tensor(w, dtype=torch.float32), applied


# --------------------------------------------------------------------------------------------- framework
class BimanualClickDiff(nn.Module):
    """The Dual Generation Framework (paper Eq. 4) for two hands: a :class:`BimanualSemanticModule` and a
    :class:`BimanualContactModule` sampled together. :meth:`from_pretrained` loads a folder holding
    ``semantic_scm.pt`` and ``contact.pt`` (default: the bundled ``data_samples/checkpoints/synthetic_bimanual``)."""

    def __init__(self, semantic: BimanualSemanticModule, contact: BimanualContactModule):
        super().__init__()
        if not isinstance(semantic, BimanualSemanticModule) or not isinstance(contact, BimanualContactModule):
            raise InputError(f"BimanualClickDiff needs a BimanualSemanticModule and a BimanualContactModule, got "
                             f"{type(semantic).__name__} and {type(contact).__name__}.")
        if semantic.schedule.T != contact.schedule.T:
            raise InputError(f"the two modules must share T for the dual loop, got {semantic.schedule.T} and "
                             f"{contact.schedule.T}.")
        self.semantic, self.contact = semantic, contact
        self.sources: dict[str, str] = {}

    @classmethod
    def from_pretrained(cls, path=None, *, device="cpu", hands=None) -> "BimanualClickDiff":
        """Load from a folder (None: the bundled checkpoint; a name: ``data_samples/checkpoints/<name>``)."""
        folder = bundled_checkpoint_dir(BUNDLED_NAME) if path is None else Path(os.fspath(path)).expanduser()
        if path is not None and not folder.exists() and "/" not in str(path) and os.sep not in str(path):
            folder = bundled_checkpoint_dir(str(path))
        files = {"semantic": folder / "semantic_scm.pt", "contact": folder / "contact.pt"}
        missing = [str(p) for p in files.values() if not p.is_file()]
        if missing:
            raise CheckpointError(f"no bimanual ClickDiff checkpoint at {folder}: missing {', '.join(missing)}. Train "
                                  f"it with `clickdiff-lite train --data synthetic-bimanual --module semantic --export "
                                  f"DIR/semantic_scm.pt` and `... --module contact --export DIR/contact.pt` (the "
                                  f"recipe: tools/train_bimanual.sh).")
        sem = BimanualSemanticModule.from_checkpoint(files["semantic"], map_location=device)
        con = BimanualContactModule.from_checkpoint(files["contact"], map_location=device, hand=None)
        con.use_hands(hands or ())
        model = cls(sem, con).to(device).eval()
        model.sources = {k: str(v) for k, v in files.items()}
        return model

    #: The number of object points the modules sample at (the semantic module's training N; 600 bundled).
    n_points = property(lambda self: self.semantic.n_points)
    #: The diffusion steps T the two modules share.
    T = property(lambda self: self.contact.schedule.T)
    #: The modules' device.
    device = property(lambda self: self.contact.normalizer.mean.device)

    def hand(self, side: str = "right"):
        """The ``side`` hand layer on the model's device."""
        return self.contact.hand(self.device, side)

    @torch.no_grad()
    def sample_batch(self, obj_points: Tensor, scm: Optional[Tensor], *, sampler: str = "ddim",
                     steps: Optional[int] = None, eta: Optional[float] = None, spacing: str = "trailing",
                     generator: Optional[torch.Generator] = None, mode: str = "mean-map",
                     contact_map: Optional[Tensor] = None) -> tuple[Tensor, Tensor]:
        """The dual loop on a batch: obj_points (B, n, 3) at the modules' N, scm (B, n, 10) -> (maps (B, 2, n) in
        [0, 1], MANO params (B, 2, 61)). Modes and sampler as :meth:`clickdiff_lite.ClickDiff.sample_batch`
        ("interleaved": paper Eq. 4; "sequential"; "mean-map", the default: the semantic module's one-step mean map
        conditions the whole contact chain); ``contact_map`` (B, 2, n): condition the contact chain on these maps
        (the semantic chain is not run). Noise: the two initial draws, then per step the semantic and the contact
        noise, all from ``generator``."""
        from .dual import DEFAULT_DDIM_STEPS

        if mode not in MODES:
            raise InputError(f"mode must be one of {MODES}, got {mode!r}.")
        if sampler not in ("ddpm", "ddim"):
            raise InputError(f"sampler must be 'ddpm' or 'ddim', got {sampler!r}.")
        sem, con, dev = self.semantic, self.contact, self.device
        pts = obj_points.to(dev)
        g = generator if generator is not None else torch.Generator().manual_seed(0)
        eta = con.schedule.default_eta(sampler) if eta is None else float(eta)
        pairs = con.schedule.sampling_timesteps(sampler, DEFAULT_DDIM_STEPS if steps is None and sampler == "ddim"
                                                else steps, spacing)
        con_fn = con.model_fn(pts)
        B = pts.shape[0]
        c = randn(sem.map_shape(pts), g, device=dev)
        m = randn((B, 2 * N_MANO), g, device=dev)
        tb = lambda t: torch.full((B,), t, dtype=torch.long, device=dev)  # noqa: E731

        def con_step(m, t, tp, y0):  # M~0 = CGM_cont(M~n | C~0, O), both hands
            return con.schedule.step(m, con_fn(m, tb(t), sem.to_heatmap(y0)), t, tp, eta=eta, generator=g)

        if contact_map is not None:
            fixed = sem.to_diffusion(contact_map.to(dev).float().clamp(0.0, 1.0))
            for t, tp in pairs:
                m = con_step(m, t, tp, fixed)
            return contact_map.to(dev).float(), con.normalizer.denormalize(m).reshape(B, 2, N_MANO)
        if scm is None:
            raise InputError("the bimanual model is conditioned on the 10-column SCM: pass scm (B, n, 10).")
        sem_fn = sem.model_fn(pts, scm.to(dev).float())
        sem_pairs = {"interleaved": pairs, "sequential": pairs,
                     "mean-map": sem.schedule.sampling_timesteps("ddim", 1)}[mode]
        y0 = None
        for k, (t, tp) in enumerate(sem_pairs):  # C~0 = CGM_seman(C~n | SCM, O); interleaved: one contact step each
            y0 = sem_fn(c, tb(t)).clamp(-1.0, 1.0)
            c = sem.schedule.step(c, y0, t, tp, eta=eta, generator=g)
            if mode == "interleaved":
                m = con_step(m, t, tp, y0)
        if mode != "interleaved":
            y0 = c.clamp(-1.0, 1.0)
            for t, tp in pairs:
                m = con_step(m, t, tp, y0)
        return sem.to_heatmap(c).clamp(0.0, 1.0), con.normalizer.denormalize(m).reshape(B, 2, N_MANO)

    @torch.no_grad()
    def generate(self, obj_points, scm, n_samples: int = 4, *, sampler: str = "ddim", steps: Optional[int] = None,
                 seed: int = 0, mode: str = "mean-map", check_size: bool = True) -> BimanualGrasps:
        """``n_samples`` two-handed grasps of one object for one 10-column SCM.

        obj_points (N, 3) metres, any N (a seeded subset of ``n_points`` is used, the SCM pooled onto it and the maps
        interpolated back, as :meth:`clickdiff_lite.ClickDiff.generate`; the points are centred for sampling and the
        grasps moved back); scm (N, 10), right thumb..pinky then left thumb..pinky, thresholded at 0; a hand whose
        five columns are empty still gets a grasp (the model decides where). Pure diffusion (no refinement)."""
        from ..objects import check_object_size
        from .dual import GENERATE_CHUNK, check_n_samples, points_tensor, interpolate_from_subset, pool_to_subset
        from .dual import subsample_indices

        t0 = time.perf_counter()
        n_samples = check_n_samples(n_samples)
        pts = points_tensor("obj_points", obj_points)
        check_object_size(pts.numpy(), "obj_points", check=check_size)
        N = pts.shape[0]
        s = torch.as_tensor(np.asarray(scm.detach().cpu() if isinstance(scm, Tensor) else scm), dtype=torch.float32)
        s = s[0] if s.dim() == 3 and s.shape[0] == 1 else s
        if tuple(s.shape) != (N, 2 * N_FINGERS):
            raise InputError(f"scm must have shape (N, 10) = ({N}, 10) (right thumb..pinky, left thumb..pinky) to "
                             f"match obj_points, got {tuple(s.shape)}.")
        s = (s > 0).float()
        if not bool(s.any()):
            raise InputError("the SCM touches no point: click on the object first (a click names its hand).")
        centre = pts.mean(0)
        subset = subsample_indices(N, self.n_points, seed)
        sub_pts = pts[subset] - centre
        sub_scm = pool_to_subset(s, pts, subset) if len(subset) < N else s
        g = torch.Generator().manual_seed(int(seed))
        maps, params = [], []
        for i in range(0, n_samples, GENERATE_CHUNK):  # one generator, chunk after chunk
            S = min(GENERATE_CHUNK, n_samples - i)
            heat, p = self.sample_batch(sub_pts[None].expand(S, -1, -1), sub_scm[None].expand(S, -1, -1),
                                        sampler=sampler, steps=steps, generator=g, mode=mode)
            maps.append(interpolate_from_subset(heat.cpu().reshape(2 * S, -1), pts, subset).reshape(S, 2, N))
            params.append(p.cpu())
        mano = torch.cat(params)
        mano[..., TRANSL] += centre  # MANO's transl moves every vertex and joint alike
        verts, joints = self.contact.hand_output(mano.to(self.device))
        hand = self.hand("right")
        info = {"sampler": sampler, "steps": steps, "seed": seed, "mode": mode, "n_points_model": int(len(subset)),
                "hand": "stand-in (not MANO)" if hand.is_standin else "MANO", "refined": False,
                "hand_order": list(SIDES), "seconds": time.perf_counter() - t0}
        return BimanualGrasps(mano=mano, vertices=verts.cpu(), joints=joints.cpu(), contact_maps=torch.cat(maps),
                              obj_points=pts, scm=s, subset=subset, info=info)

    def generate_from_clicks(self, mesh_or_points, clicks: Sequence, n_samples: int = 4, *, n_points: int = 2048,
                             normals=None, sample_seed: int = 0, **kwargs) -> BimanualGrasps:
        """Two-handed grasps from clicks: each a :class:`clickdiff_lite.contact.Click` (its ``hand`` "right" or
        "left" says whose finger it is), its dict form or a tuple ``(point_or_index, finger[, radius])`` (a right-hand
        click). mesh_or_points: a trimesh mesh (``n_points`` surface points sampled, seeded by ``sample_seed``) or
        object points (N, 3). Other keyword arguments go to :meth:`generate`; ``info["clicks"]`` holds the clicks."""
        from ..contact import ClickSCM
        from .dual import points_tensor

        if not clicks:
            raise InputError("clicks is empty: give at least one click (Click(..., hand='right'|'left')).")
        if hasattr(mesh_or_points, "vertices") and hasattr(mesh_or_points, "faces"):
            from ..objects import sample_points

            pts, normals = sample_points(mesh_or_points, n_points, seed=sample_seed)
        else:
            pts = points_tensor("mesh_or_points", mesh_or_points).numpy()
        cs = ClickSCM(pts, normals, precompute_max=0)
        weights, applied = bimanual_scm_from_clicks(cs, clicks)
        grasps = self.generate(torch.as_tensor(np.asarray(pts), dtype=torch.float32), weights, n_samples, **kwargs)
        grasps.info["clicks"] = [c.to_dict() for c in applied]
        return grasps
