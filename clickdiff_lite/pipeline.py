"""How ClickDiff is run: building, training, exporting and loading its modules, and the adapter to the click widget.

:mod:`clickdiff_lite.models` holds what ClickDiff *is* (the denoisers, the diffusion, the two modules, the Eq. 4
loop); this module puts them to work, on top of :mod:`clickdiff_lite.data` and :mod:`clickdiff_lite.train`:

- :func:`build_module`: the module a :class:`~clickdiff_lite.train.TrainConfig` describes, seeded.
- :func:`load_training_samples`: the training split of a dataset (``data.load_samples``).
- :func:`train_module`: one module trained by :func:`clickdiff_lite.train.train` on the batch fields it declares
  (``module.batch_fields``, checked before the first step).
- :class:`KnnBatchSource`: a batch source adding the semantic denoiser's precomputed kNN graph.
- :func:`export_checkpoint`: a training checkpoint -> the small inference file (EMA weights, manifest entry).
- :func:`bundled_checkpoint_dir`: where the bundled checkpoints are (:meth:`ClickDiff.from_pretrained` loads a
  folder of them; ``SemanticModule`` / ``ContactModule.from_checkpoint`` one file).
- :func:`held_out_loss`: a module's own training loss on held-out samples, averaged over seeded noise draws.
- :func:`widget_generate_fn`: a trained ClickDiff (or a checkpoint folder) as the ``generate_fn`` of
  :class:`clickdiff_lite.viz.widget.ClickWidget` (a :class:`~clickdiff_lite.grasps.GenerateFn`: it returns
  :class:`~clickdiff_lite.grasps.Grasps`).

The training recipe is the paper's Sec. 5.1 ("Implementation Details"); the losses are Eq. 11 (semantic) and
Eq. 12 (contact), the sampling loop Eq. 4 (:meth:`ClickDiff.sample_batch`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from torch import Tensor, nn

from .errors import CheckpointError, InputError
from .grasps import GenerateFn, Grasps
from .models.checkpoint import bundled_checkpoint_dir
from .models.contact_module import ContactModule
from .models.dual import ClickDiff
from .models.semantic_module import SemanticModule

__all__ = ["build_module", "load_training_samples", "train_module", "KnnBatchSource", "export_checkpoint",
           "bundled_checkpoint_dir", "widget_generate_fn", "held_out_loss"]


# ---------------------------------------------------------------------------------------------------- training
def build_module(cfg, samples=None, hand=None) -> nn.Module:
    """The module a :class:`clickdiff_lite.train.TrainConfig` describes (``cfg.module`` "semantic" | "contact" |
    "cvae": the GrabNet-style baseline, :mod:`clickdiff_lite.models.cvae`), its initial weights drawn from
    ``cfg.seed`` (torch's global RNG is left as it was), so a training run is a function of its config; a contact
    module's or a CVAE's normaliser is fitted on ``samples.mano`` (the training split)."""
    if cfg.module not in ("semantic", "contact", "cvae"):
        raise InputError(f"module must be 'semantic', 'contact' or 'cvae', got {cfg.module!r}.")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(cfg.seed))
        if cfg.module == "semantic":
            return SemanticModule.from_train_config(cfg)
        if cfg.module == "cvae":
            from .models.cvae import GraspCVAE

            module = GraspCVAE.from_train_config(cfg, hand=hand)
        else:
            module = ContactModule.from_train_config(cfg, hand=hand)
    if samples is not None:
        module.fit_normalizer(samples.mano)
    return module


def load_training_samples(data: str, split: str, n_points: int, root=None):
    """``clickdiff_lite.data.load_samples(data, split, n_points, root)``: the grasp samples of a split (the bundled
    synthetic data, ``data_samples/``, or the GRAB subset)."""
    from .data import load_samples

    return load_samples(data, split=split, n_points=n_points, root=root)


def train_module(cfg, samples=None, *, hand=None, progress: bool = True, resume: bool = True, stop_after=None,
                 on_log=None, resume_anyway: bool = False):
    """Train the module ``cfg`` describes with :func:`clickdiff_lite.train.train` and return its ``TrainResult``
    (``resume`` / ``resume_anyway``: see there: a resume with a config that breaks exactness is an error unless
    ``resume_anyway``).

    samples: the training :class:`~clickdiff_lite.data.dataset.GraspSamples` (default: ``load_samples(cfg.data,
    "train", cfg.n_points)``). The batches hold the fields the module declares (``module.batch_fields``); the batch
    source applies the z-rotation augmentation when ``cfg.augment``; a semantic module with a local kNN reach gets
    the neighbour graph precomputed (:class:`KnnBatchSource`).
    """
    from .data.dataset import GraspBatchSource
    from .train import train

    if samples is None:
        samples = load_training_samples(cfg.data, "train", cfg.n_points)
    if samples.n_points != cfg.n_points:
        raise InputError(f"the samples have N={samples.n_points} points but the config says n_points={cfg.n_points}; "
                         "load the samples with the config's n_points.")
    if hand is None and (cfg.augment or cfg.module in ("contact", "cvae")):
        from .hand import load_hand

        hand = load_hand()
    module = build_module(cfg, samples, hand=hand)
    source = GraspBatchSource(samples, augment=cfg.augment, hand=hand, fields=list(module.batch_fields))
    if isinstance(module, SemanticModule) and getattr(module.net_config, "local_k", 0) > 0:
        source = KnnBatchSource(source, samples.obj_points, module.net_config.local_k)
    if isinstance(module, SemanticModule) and module.config.cond_features != "raw":
        source = FeatureBatchSource(source, samples, module)
    return train(cfg, module, source, resume=resume, progress=progress, stop_after=stop_after, on_log=on_log,
                 resume_anyway=resume_anyway)


class KnnBatchSource:
    """A batch source that adds ``knn`` (B, N, k) int64, each sample's k-nearest-neighbour indices computed once
    for all samples (rotation augmentation keeps them), to the batches of ``source``. It saves the semantic
    denoiser's per-step kNN search (about a quarter of a CPU training step at N = 512)."""

    def __init__(self, source, obj_points: Tensor, k: int, chunk: int = 64):
        from .models.pointnet import knn_indices

        self.source = source
        self.knn = torch.cat([knn_indices(obj_points[i:i + chunk], k).to(torch.int32)
                              for i in range(0, obj_points.shape[0], chunk)])

    def __len__(self) -> int:
        return len(self.source)

    @property
    def fields(self) -> Optional[tuple[str, ...]]:
        """The fields of its batches: the wrapped source's (when it says) and ``knn``."""
        inner = getattr(self.source, "fields", None)
        return None if inner is None else (*inner, "knn")

    def batch(self, indices: Tensor, generator: torch.Generator, device) -> dict[str, Tensor]:
        out = self.source.batch(indices, generator, device)
        out["knn"] = self.knn[indices].to(device=device, dtype=torch.long)
        return out


class FeatureBatchSource:
    """A batch source that adds ``cond_features`` (B, N, C), the semantic module's condition features
    (:meth:`SemanticModule.condition_features`: the condition and its proximity field) computed once for all
    samples: they are distances between object points, unchanged by the rotation augmentation, and computing them
    per step cost about 40 % of a CPU training step at N = 512."""

    def __init__(self, source, samples, module, chunk: int = 64):
        name = {"scm": "scm", "bm": "binary", "gm": "gaussian"}.get(module.condition)
        self.source = source
        self.features = None
        if name is not None:
            parts = []
            with torch.no_grad():
                for i in range(0, len(samples), chunk):
                    b = {name: getattr(samples, name)[i:i + chunk]}
                    pts = samples.obj_points[i:i + chunk]
                    parts.append(module.condition_features(pts, module.condition_from_batch(b)))
            self.features = torch.cat(parts)

    def __len__(self) -> int:
        return len(self.source)

    @property
    def fields(self) -> Optional[tuple[str, ...]]:
        inner = getattr(self.source, "fields", None)
        return None if inner is None or self.features is None else (*inner, "cond_features")

    def batch(self, indices: Tensor, generator: torch.Generator, device) -> dict[str, Tensor]:
        out = self.source.batch(indices, generator, device)
        if self.features is not None:
            out["cond_features"] = self.features[indices].to(device)
        return out


# -------------------------------------------------------------------------------------------------- checkpoints
def export_checkpoint(src, dst, *, extra_meta: Optional[dict[str, Any]] = None) -> Path:
    """Write a small inference checkpoint from a training checkpoint: the EMA weights as ``model``, no optimiser or
    EMA copy, the loss history and config kept (loadable by ``*.from_checkpoint``). ``extra_meta`` is stored
    under ``extra["meta"]`` (e.g. the command that trained it), converted to plain JSON values so the file loads
    with ``weights_only=True``. The SHA-256 and size of ``dst`` are then recorded in ``MANIFEST.json`` of its
    folder (:func:`clickdiff_lite.manifest.update_manifest`, atomic), which :func:`~clickdiff_lite.train.load_checkpoint`
    checks."""
    from ._io import atomic_torch_save
    from .manifest import update_manifest
    from .train import load_checkpoint

    state = load_checkpoint(src)
    if not (state.get("extra") or {}).get("kind"):
        raise CheckpointError(f"{src} is not a SemanticModule / ContactModule checkpoint (no extra['kind']).")
    out = dict(state)
    out["model"] = state["ema"] if state.get("ema") is not None else state["model"]
    out["ema"] = None
    out["optimizer"] = None
    out["extra"] = dict(state["extra"])
    if extra_meta:
        out["extra"]["meta"] = json.loads(json.dumps(dict(extra_meta), default=lambda o: o.item() if hasattr(o, "item")
                                                     else str(o)))
    path = atomic_torch_save(out, dst)
    update_manifest(path.parent, [path])
    return path


# ------------------------------------------------------------------------------------------------- the widget
def widget_generate_fn(model_or_checkpoint=None, *, steps: Optional[int] = None, sampler: str = "ddim",
                       best_of: Optional[int] = None, **generate_kwargs) -> GenerateFn:
    """The :class:`~clickdiff_lite.grasps.GenerateFn` ``(obj_points (N, 3), scm (N, 5) or None, n_samples, seed) ->
    Grasps`` of :class:`clickdiff_lite.viz.widget.ClickWidget`, running a trained ClickDiff (the Dual Generation
    Framework, paper Sec. 4.2) through :meth:`ClickDiff.generate`.

    ``model_or_checkpoint``: a :class:`ClickDiff`, or what :meth:`ClickDiff.from_pretrained` takes (None = the
    bundled checkpoint, a name such as "grab", or a folder); a missing checkpoint raises
    :class:`~clickdiff_lite.errors.CheckpointError` naming the missing file, so callers can fall back to the
    widget's placeholder *visibly*. ``steps`` / ``sampler`` and ``generate_kwargs`` go to :meth:`ClickDiff.generate`.
    How the grasps are chosen: as ``clickdiff-lite demo`` does (``best_of`` candidates per grasp, default
    :data:`clickdiff_lite.refine.CHOOSE_BEST_OF`, each refined with :meth:`~clickdiff_lite.refine.RefineConfig.strict`,
    the lowest-energy ones kept: :func:`clickdiff_lite.refine.choose_kwargs`), unless ``generate_kwargs``
    set ``refine`` / ``rank`` themselves; ``best_of=1``: one refined sample per grasp, :meth:`ClickDiff.generate`'s
    defaults (about 4x faster; on the demo's mug about 4 % of the hand's vertices end up inside its thin wall,
    against 0.4 %, and the hand often hooks over the rim: ``benchmarks/bench_click_to_grasp.py``).

    The result is :meth:`ClickDiff.generate`'s :class:`~clickdiff_lite.grasps.Grasps` (``vertices`` (S, 778, 3),
    ``joints``, ``mano`` (S, 61), ``contact_maps`` (S, N) or None for the unconditioned baseline, the hand's
    ``faces`` / ``finger_labels`` / ``scm_labels``, ``info``, ``seconds``) with ``label`` "ClickDiff (<folder>
    checkpoint)" ("in-memory" for a model not loaded from a folder). The function carries ``label`` and ``model``,
    and takes optional ``normals`` (N, 3) and ``sdf`` keywords (``accepts_normals`` / ``accepts_sdf``: the widget
    passes its points' normals and its mesh's SDF grid, so the refinement, on by default, has its penetration term;
    the grid when given, :mod:`clickdiff_lite.refine`).
    """
    from .refine import CHOOSE_BEST_OF, choose_kwargs

    choose = choose_kwargs(CHOOSE_BEST_OF if best_of is None else best_of)
    if "refine" in generate_kwargs or "rank" in generate_kwargs:
        choose = {"best_of": choose["best_of"]} if choose else {}
    generate_kwargs = {**choose, **generate_kwargs}
    model = model_or_checkpoint if isinstance(model_or_checkpoint, ClickDiff) else \
        ClickDiff.from_pretrained(model_or_checkpoint)
    sources = getattr(model, "sources", {}) or {}
    source = sources.get("semantic") or sources.get("contact")
    label = f"ClickDiff ({Path(source).parent.name if source else 'in-memory'} checkpoint)"

    def generate(obj_points, scm, n_samples: int = 4, seed: int = 0, normals=None, sdf=None) -> Grasps:
        kw = dict(generate_kwargs)
        if sdf is not None:
            kw.setdefault("sdf", sdf)
        if normals is not None and "sdf" not in kw:
            kw.setdefault("normals", np.asarray(normals, dtype=np.float32))
        g = model.generate(np.asarray(obj_points, dtype=np.float32), None if scm is None else np.asarray(scm),
                           int(n_samples), seed=int(seed), steps=steps, sampler=sampler, **kw)
        g.label = label
        return g

    generate.label = label
    generate.accepts_normals = True  # the widget passes the points' normals (the refinement's penetration term)
    generate.accepts_sdf = True  # ... and its mesh's SDF grid, which the penetration term prefers
    generate.model = model
    return generate


def held_out_loss(module: nn.Module, samples, draws: int = 4, batch: int = 64) -> float:
    """The mean of ``module.training_loss`` (Eq. 11 or Eq. 12) on the first ``batch`` of ``samples`` (e.g. the test
    split of unseen objects) over ``draws`` seeded draws of the diffusion time steps and noise (seeds 0..draws-1),
    so two modules compared with it see the same noise. Reads only the fields the module declares
    (``module.batch_fields``)."""
    b = {k: getattr(samples, k)[:batch] for k in module.batch_fields}
    with torch.no_grad():
        return float(np.mean([float(module.training_loss(b, torch.Generator().manual_seed(s))[0])
                              for s in range(draws)]))



def gallery(model, data: str = "synthetic", split: str = "test", *, n_samples: int = 4, seed: int = 0,
            objects: Optional[list] = None, n_points: int = 2048, root=None, **generate_kwargs):
    """Grasps generated on each object of a split, for a picture a person can judge (issue 12's gallery).

    For each object (default: every object of ``split``; for synthetic data the unseen test objects) the SCM of
    its first ``split`` grasp (``data.load_samples(data, split, n_points)``) conditions :meth:`ClickDiff.generate`
    (defaults: refined; ``generate_kwargs`` go there, e.g. ``best_of=2`` or ``refine=False``), with the mesh's
    SDF grid for the refinement's penetration term. Returns ``[(object name, mesh, sample index, Grasps)]``; the mesh is in the samples' frame (for GRAB,
    posed like the frame). Draw with :func:`clickdiff_lite.viz.gallery_figure` (each grasp's ``unrefined()``
    for the paper's raw samples).
    """
    from .data import load_samples
    from .evaluate import ObjectSDFs
    from .objects import sdf_grid

    samples = load_samples(data, split, n_points, root)
    names = list(dict.fromkeys(samples.object_names))
    if objects is not None:
        unknown = sorted(set(objects) - set(names))
        if unknown:
            raise InputError(f"no {data} {split} grasps of {unknown}; the {split} objects are {names}.")
        names = list(objects)
    if data == "synthetic":
        from .objects import load_object

        mesh_of = lambda name, i: load_object(name)  # noqa: E731 - the library mesh, the samples' frame
        sdf_of = lambda mesh, i: sdf_grid(mesh)  # noqa: E731 - its SDF grid (built once, cached)
    else:
        from .data.features import grab_records

        rec = grab_records(split, root)
        sdfs = ObjectSDFs.from_meshes(rec.object_names, rec.mesh, rec.obj_rotmat, rec.obj_transl)

        def mesh_of(name, i):
            m = rec.mesh(name).copy()
            m.vertices = m.vertices @ sdfs.rotmat[i].numpy().astype(np.float64) + sdfs.transl[i].numpy()
            return m

        sdf_of = lambda mesh, i: sdfs.for_row(i)  # noqa: E731 - the template's grid, posed: no grid per frame
    out = []
    for name in names:
        i = samples.object_names.index(name)
        mesh = mesh_of(name, i)
        kw = {"sdf": sdf_of(mesh, i), **generate_kwargs}  # the refinement's penetration term reads the mesh
        g = model.generate(samples.obj_points[i], samples.scm[i], n_samples, seed=seed,
                           normals=samples.obj_normals[i], progress=False, **kw)
        out.append((name, mesh, i, g))
    return out
