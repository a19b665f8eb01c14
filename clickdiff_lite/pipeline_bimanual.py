"""How the bimanual ClickDiff (:mod:`clickdiff_lite.models.bimanual`, paper Sec. 5 / Table 2) is trained: the
two-handed counterpart of :func:`clickdiff_lite.pipeline.train_module`, on the same loop
(:func:`clickdiff_lite.train.train`) with :class:`~clickdiff_lite.data.bimanual.BimanualBatchSource` batches.

The bundled checkpoint's recipe (``data_samples/checkpoints/synthetic_bimanual/README.md``)::

    clickdiff-lite train --data synthetic-bimanual --module semantic --condition scm --steps 2500 --batch-size 32 \
        --lambda-beta 0 --ema-decay 0.999 --threads 1 --out runs/bimanual/semantic_scm --export DIR/semantic_scm.pt
    clickdiff-lite train --data synthetic-bimanual --module contact --condition scm --steps 4500 --batch-size 64 \
        --ema-decay 0.999 --threads 1 --out runs/bimanual/contact --export DIR/contact.pt

:func:`widget_generate_fn_bimanual` is the two-handed counterpart of :func:`clickdiff_lite.pipeline.widget_generate_fn`:
a :class:`~clickdiff_lite.models.bimanual.BimanualClickDiff` as the ``generate_fn`` of
:class:`clickdiff_lite.viz.widget.ClickWidget` (which then shows its hand selector and draws both hands).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import torch

from .constants import N_FINGERS
from .errors import InputError
from .grasps import Grasps
from .models.bimanual import SIDES, BimanualClickDiff, BimanualContactModule, BimanualSemanticModule
from .pipeline import FeatureBatchSource, KnnBatchSource

__all__ = ["train_bimanual_module", "widget_generate_fn_bimanual"]


def train_bimanual_module(cfg, samples=None, *, hands=None, progress: bool = True, resume: bool = True,
                          stop_after=None, on_log=None, resume_anyway: bool = False):
    """Train the bimanual module ``cfg.module`` ("semantic" | "contact") of a
    :class:`~clickdiff_lite.train.TrainConfig` with :func:`clickdiff_lite.train.train` and return its
    ``TrainResult``. samples: training :class:`~clickdiff_lite.data.bimanual.BimanualSamples` (default
    ``load_samples(cfg.data, "train", cfg.n_points)``, ``cfg.data`` "synthetic-bimanual" | "arctic"); batches
    from :class:`~clickdiff_lite.data.bimanual.BimanualBatchSource` (z-rotation of object and both hands when
    ``cfg.augment``), the semantic module's kNN graph and condition features precomputed as for one hand
    (:class:`clickdiff_lite.pipeline.KnnBatchSource`, :class:`~clickdiff_lite.pipeline.FeatureBatchSource`)."""
    from .data import load_samples
    from .data.bimanual import BimanualBatchSource, BimanualSamples
    from .train import train

    if cfg.module not in ("semantic", "contact"):
        raise InputError(f"module must be 'semantic' or 'contact', got {cfg.module!r}.")
    if samples is None:
        samples = load_samples(cfg.data, "train", cfg.n_points)
    if not isinstance(samples, BimanualSamples) or samples.n_points != cfg.n_points:
        raise InputError(f"train_bimanual_module needs BimanualSamples at the config's n_points={cfg.n_points} "
                         f"(load_samples('synthetic-bimanual', 'train', n_points={cfg.n_points})), got "
                         f"{type(samples).__name__} with N={getattr(samples, 'n_points', '?')}.")
    if hands is None:
        from .hand import load_hand

        hands = (load_hand("right"), load_hand("left"))
    with torch.random.fork_rng(devices=[]):  # initial weights from cfg.seed (as pipeline.build_module)
        torch.manual_seed(int(cfg.seed))
        module = (BimanualSemanticModule.from_train_config(cfg) if cfg.module == "semantic" else
                  BimanualContactModule.from_train_config(cfg))
    if cfg.module == "contact":
        module.use_hands(hands).fit_normalizer(samples.mano)
    source = BimanualBatchSource(samples, augment=cfg.augment, hands=hands, fields=list(module.batch_fields))
    if cfg.module == "semantic":
        if getattr(module.net_config, "local_k", 0) > 0:
            source = KnnBatchSource(source, samples.obj_points, module.net_config.local_k)
        if module.config.cond_features != "raw":
            source = FeatureBatchSource(source, samples, module)
    return train(cfg, module, source, resume=resume, progress=progress, stop_after=stop_after, on_log=on_log,
                 resume_anyway=resume_anyway)


# ------------------------------------------------------------------------------------------------- the widget
def widget_generate_fn_bimanual(model_or_checkpoint=None, *, steps: Optional[int] = None, sampler: str = "ddim",
                                **generate_kwargs):
    """A two-handed ``generate_fn`` for :class:`clickdiff_lite.viz.widget.ClickWidget`: ``(obj_points (N, 3),
    scm (N, 10), n_samples, seed) -> {"right": Grasps, "left": Grasps}``, running the bimanual ClickDiff (paper
    Sec. 5, both hands generated jointly) through :meth:`BimanualClickDiff.generate
    <clickdiff_lite.models.bimanual.BimanualClickDiff.generate>`.

    ``model_or_checkpoint``: a :class:`~clickdiff_lite.models.bimanual.BimanualClickDiff`, or what its
    ``from_pretrained`` takes (None = the bundled ``data_samples/checkpoints/synthetic_bimanual``, a name or a folder);
    a missing checkpoint raises :class:`~clickdiff_lite.errors.CheckpointError` naming the missing files.
    ``steps`` / ``sampler`` and ``generate_kwargs`` (e.g. ``mode``) go to ``generate``.

    ``scm`` (N, 10): right thumb..pinky, then left thumb..pinky (the widget's ``bimanual_scm``). Each hand's
    :class:`~clickdiff_lite.grasps.Grasps` is ``BimanualGrasps.hand(side)`` with that side's hand model (the left
    hand's own faces, finger labels and fingertip regions): ``vertices`` (S, 778, 3) m, ``joints``, ``mano`` (S, 61),
    ``contact_maps`` (S, N), ``scm`` (N, 5) its columns; grasp i of both is one two-handed grasp; raw diffusion
    samples (no refinement). ``label`` "Bimanual ClickDiff (<folder> checkpoint)" ("in-memory" for a model not
    loaded from a folder). The function carries ``label``, ``model`` and ``hands = ("right", "left")`` (what makes
    the widget two-handed).
    """
    model = model_or_checkpoint if isinstance(model_or_checkpoint, BimanualClickDiff) else \
        BimanualClickDiff.from_pretrained(model_or_checkpoint)
    sources = getattr(model, "sources", {}) or {}
    source = sources.get("semantic") or sources.get("contact")
    label = f"Bimanual ClickDiff ({Path(source).parent.name if source else 'in-memory'} checkpoint)"

    def generate(obj_points, scm, n_samples: int = 4, seed: int = 0) -> dict[str, Grasps]:
        pts = np.asarray(obj_points, dtype=np.float32)
        s = None if scm is None else np.asarray(scm, dtype=np.float32)
        if s is None or s.ndim != 2 or s.shape != (len(pts), 2 * N_FINGERS):
            raise InputError(f"the bimanual generate_fn needs the two-handed SCM (N, 10) = ({len(pts)}, 10) (right "
                             f"thumb..pinky, then left; the widget's bimanual_scm), got "
                             f"{None if s is None else tuple(s.shape)}.")
        bg = model.generate(pts, s, int(n_samples), seed=int(seed), steps=steps, sampler=sampler,
                            **generate_kwargs)
        out = {}
        for side in SIDES:
            g = bg.hand(side, model.hand(side))
            g.label = label
            out[side] = g
        return out

    generate.label = label
    generate.hands = tuple(SIDES)  # the widget shows its hand selector and passes the (N, 10) SCM
    generate.model = model
    return generate
