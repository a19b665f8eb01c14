"""How the bimanual ClickDiff (:mod:`clickdiff_lite.models.bimanual`, paper Sec. 5 / Table 2) is trained: the
two-handed counterpart of :func:`clickdiff_lite.pipeline.train_module`, on the same loop
(:func:`clickdiff_lite.train.train`) with :class:`~clickdiff_lite.data.bimanual.BimanualBatchSource` batches.

The bundled checkpoint's recipe (``data_samples/checkpoints/synthetic_bimanual/README.md``)::

    clickdiff-lite train --data synthetic-bimanual --module semantic --condition scm --steps 2500 --batch-size 32 \
        --lambda-beta 0 --ema-decay 0.999 --threads 1 --out runs/bimanual/semantic_scm --export DIR/semantic_scm.pt
    clickdiff-lite train --data synthetic-bimanual --module contact --condition scm --steps 4500 --batch-size 64 \
        --ema-decay 0.999 --threads 1 --out runs/bimanual/contact --export DIR/contact.pt
"""
from __future__ import annotations

import torch

from .errors import InputError
from .models.bimanual import BimanualContactModule, BimanualSemanticModule
from .pipeline import FeatureBatchSource, KnnBatchSource

__all__ = ["train_bimanual_module"]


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
