"""ClickDiff's Dual Generation Framework (paper Sec. 4.2, Eq. 4): SCM -> contact map -> MANO grasps.

At test time the two modules denoise *together*, one step each per timestep n (paper Eq. 4)::

    C~^{n-1} = CGM_seman(C~^n | SCM, O),     M~^{n-1} = CGM_cont(M~^n | C~^0, O)

where C~^0 is the semantic module's clean estimate *at this step*. In code (:meth:`ClickDiff.sample_batch`), for
each (t, t_prev) of a DDPM (T steps) or DDIM (k steps) schedule::

    c0 = semantic(c_t, t | cond, O).clamp(-1, 1)       # C~0 = CGM_seman(C~n | SCM, O)
    c_t = step(c_t, c0, t, t_prev)                       # C~n -> C~n-1
    m0 = contact(m_t, t | heatmap(c0), O)                # M~0 = CGM_cont(M~n | C~0, O)
    m_t = step(m_t, m0, t, t_prev)                       # M~n -> M~n-1

Both modules share T (their schedules may differ in kind). ``mode="sequential"`` instead runs the semantic chain
to the end first and conditions the whole contact chain on its final map (a literal reading of Sec. 4.2's "we
first ... infer the most probable contact maps based on SCM, then generate controllable grasps").

``mode="mean-map"`` (the default, beyond the paper) is "sequential" with a one-step semantic chain: the semantic
module's x0 estimate from pure noise, i.e. (its training loss being a mean squared error) its estimate of the
*mean* contact map given the SCM and the object, which then conditions the whole contact chain. A sampled map marks
each uncertain point with the probability that it is a contact, so a sampled map is noisier than the mean; measured
on the GRAB test split (bundled checkpoint, 10 grasps per object x 4, DDIM 40) against the paper's interleaved loop:
semantic map IoU with the ground truth 0.68 vs 0.56 (correlation 0.84 vs 0.76), CDev 34.2 vs 41.5 mm, MPJPE 72.6
vs 80.3 mm, SR IoU 12.5 vs 11.7 %; the cost is diversity (mean pairwise joint distance 22 vs 41 mm: the grasps of
one SCM now vary only through the contact chain) - see docs/metrics.md. The paper's loop stays one switch away
(``mode="interleaved"``) and in every evaluation table.

Training each module, exporting and loading checkpoints, and the adapter to the click widget are in
:mod:`clickdiff_lite.pipeline`; the checkpoint helpers the modules use in :mod:`.checkpoint`.

Points. The modules are trained at ``n_points`` (the semantic denoiser's kNN reach is k points, so it must sample
at its training density). :meth:`ClickDiff.generate` takes an object with any N: it draws a seeded random subset of
``n_points`` (a random subset of area-weighted samples is again area-weighted: the training distribution), pools
the SCM onto it (each point of the subset takes the maximum over the original points nearest to it, so no clicked
patch is lost), runs the dual loop there, and interpolates the sampled contact maps back to all N points (inverse
distance weights of the 3 nearest subset points).
"""
from __future__ import annotations

import dataclasses
import logging
import os
import time
import warnings
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..constants import MAX_SAMPLES as _MAX_SAMPLES
from ..constants import N_FINGERS, N_MANO
from ..errors import CheckpointError, InputError
from ..grasps import Grasps  # noqa: F401 - re-exported: it lives in clickdiff_lite.grasps, below the models
from .checkpoint import bundled_checkpoint_dir
from .contact_module import ContactModule
from .diffusion import randn
from .semantic_module import CONDITIONS, SemanticModule

log = logging.getLogger(__name__)

__all__ = ["Grasps", "ClickDiff", "subsample_indices", "pool_to_subset", "interpolate_from_subset",
           "DEFAULT_DDIM_STEPS", "DEFAULT_MODE", "MODES", "GENERATE_CHUNK", "MAX_SAMPLES", "check_n_samples",
           "points_tensor"]

#: Default DDIM steps of :meth:`ClickDiff.generate`. benchmarks/bench_sampling.py compares it with DDPM-1000 in one
#: run: 40 steps keep a margin over the 20x speed-up at any load (the ratio is ~1000/steps, per-step costs being
#: equal), with a CDev within 10 % of DDPM-1000's on the bundled synthetic checkpoint.
DEFAULT_DDIM_STEPS = 40

#: Sampling modes of :meth:`ClickDiff.sample_batch` / :meth:`ClickDiff.generate` (module docstring):
#: "interleaved" (paper Eq. 4), "sequential" (Sec. 4.2 read literally), "mean-map" (default, beyond the paper).
MODES = ("interleaved", "sequential", "mean-map")
#: The default mode (module docstring: measured against the paper's "interleaved").
DEFAULT_MODE = "mean-map"


# ------------------------------------------------------------------------------------------- point subsets
def subsample_indices(n_total: int, n: int, seed: int = 0) -> Tensor:
    """(n,) int64: all points (``arange``) when ``n >= n_total``, else a seeded random subset, sorted."""
    if n >= n_total:
        return torch.arange(n_total)
    g = torch.Generator().manual_seed(int(seed))
    return torch.randperm(n_total, generator=g)[:n].sort().values


def _exact_cdist(a: Tensor, b: Tensor) -> Tensor:
    """(N, 3), (n, 3) -> (N, n) distances computed directly (not via the matrix-product expansion, whose roundoff
    gives a point a distance of ~1e-5 m to itself)."""
    return torch.cdist(a.float(), b.float(), compute_mode="donot_use_mm_for_euclid_dist")


def pool_to_subset(values: Tensor, points: Tensor, subset: Tensor) -> Tensor:
    """values (N, K) on points (N, 3) -> (n, K) on ``points[subset]``: each subset point takes the maximum over
    the original points whose nearest subset point it is (itself included), so a touched patch always survives."""
    sub = points[subset]
    owner = _exact_cdist(points, sub).argmin(1)  # (N,)
    out = values.new_zeros(len(subset), values.shape[1])
    return out.scatter_reduce(0, owner[:, None].expand_as(values), values, reduce="amax", include_self=True)


def interpolate_from_subset(values: Tensor, points: Tensor, subset: Tensor, k: int = 3) -> Tensor:
    """values (S, n) on ``points[subset]`` -> (S, N) on all points: inverse-distance weights of the k nearest subset
    points (exact on the subset points themselves)."""
    if len(subset) == points.shape[0]:
        return values
    d = _exact_cdist(points, points[subset])  # (N, n)
    dk, ik = d.topk(min(k, len(subset)), dim=1, largest=False)
    w = 1.0 / dk.clamp_min(1e-6)
    w = torch.where(dk[:, :1] < 1e-6, (dk < 1e-6).float(), w)  # a subset point keeps its own value
    w = w / w.sum(1, keepdim=True)
    return (values[:, ik] * w[None]).sum(-1)


#: :meth:`ClickDiff.generate` samples at most this many grasps per batch; more are generated in chunks of this size
#: (one generator, chunk after chunk, so the first chunk is what ``n_samples = GENERATE_CHUNK`` gives) with a
#: progress bar, so memory stays bounded.
GENERATE_CHUNK = 64
#: Hard cap of ``n_samples`` per :meth:`ClickDiff.generate` call (more: call again with other seeds).
MAX_SAMPLES = _MAX_SAMPLES


def check_n_samples(n_samples) -> int:
    """``n_samples`` as an int in 1..MAX_SAMPLES, else an InputError naming the value and the fix."""
    if isinstance(n_samples, (bool, np.bool_)) or not isinstance(n_samples, (int, np.integer)):
        raise InputError(f"n_samples must be a positive int (grasps to generate), got {n_samples!r} "
                         f"({type(n_samples).__name__}); e.g. n_samples=8.")
    n = int(n_samples)
    if n < 1:
        raise InputError(f"n_samples must be a positive int (grasps to generate), got {n}.")
    if n > MAX_SAMPLES:
        raise InputError(f"n_samples={n} is above the cap of {MAX_SAMPLES} grasps per call (MAX_SAMPLES): call "
                         f"generate several times with different seeds (e.g. seed=0, 1, ...) and concatenate.")
    return n


def _check_best_of(best_of, n_samples: int) -> int:
    """``best_of`` as an int K >= 1 with ``n_samples * K <= MAX_SAMPLES``, else an InputError."""
    if isinstance(best_of, (bool, np.bool_)) or not isinstance(best_of, (int, np.integer)) or best_of < 1:
        raise InputError(f"best_of must be an int >= 1 (candidates drawn per requested grasp), got {best_of!r}.")
    if n_samples * int(best_of) > MAX_SAMPLES:
        raise InputError(f"n_samples * best_of = {n_samples} * {best_of} is above the cap of {MAX_SAMPLES} "
                         f"candidates per call: lower best_of or n_samples.")
    return int(best_of)


def _shift(params: Tensor, by: Tensor) -> Tensor:
    """MANO params (S, 61) with ``by`` (3,) added to the translation (every vertex and joint moves by it)."""
    out = params.clone()
    out[:, 48:51] += by.to(out.dtype)
    return out


def _surface_sdf(pts: Tensor, normals, sdf, centre: Tensor):
    """The refinement's object SDF in the frame centred on ``centre`` (``pts`` are already centred): ``sdf`` as
    given (an SDFGrid or a callable, in the frame of the caller's points, queried at ``x + centre``), else the
    point-plane SDF of the points and their ``normals``, else None (no penetration term)."""
    if sdf is not None:
        if not callable(sdf):
            raise InputError(f"sdf must be an SDFGrid or a callable (..., 3) -> (...) signed distance in metres, "
                             f"got {type(sdf).__name__}.")
        return lambda x: sdf(x + centre.to(x.dtype))
    if normals is None:
        return None
    from ..refine import PointPlaneSDF

    n = normals.detach().float().cpu() if isinstance(normals, Tensor) else torch.as_tensor(np.asarray(normals)).float()
    if tuple(n.shape) != tuple(pts.shape):
        raise InputError(f"normals must have the points' shape {tuple(pts.shape)} (one outward normal per point), "
                         f"got {tuple(n.shape)}.")
    return PointPlaneSDF(pts, n)


def points_tensor(name: str, x) -> Tensor:
    """Object points ``x`` (N, 3) metres (array or tensor) as a float32 CPU tensor; an InputError naming ``name``,
    the shape and the fix for anything else (a path, another shape, NaN). Shared with :mod:`.bimanual`."""
    if isinstance(x, (str, bytes, os.PathLike)):
        raise InputError(
            f"{name} must be object points (N, 3) in metres (a numpy array or tensor), got the {type(x).__name__} "
            f"{x!r}. Load the object first: mesh = clickdiff_lite.objects.load_object({str(x)!r}) (a library name "
            "or a mesh file), then pts, normals = clickdiff_lite.objects.sample_points(mesh, 2048, seed=0) and pass "
            "pts (or pass the mesh and clicks to ClickDiff.generate_from_clicks).")
    try:
        t = x.detach() if isinstance(x, Tensor) else torch.as_tensor(np.asarray(x, dtype=np.float32))
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be object points (N, 3) in metres (a numpy array or tensor), got "
                         f"{type(x).__name__} {_short(x)} ({e}).") from None
    t = t.float().cpu()
    if t.dim() == 3 and t.shape[0] == 1:
        t = t[0]
    if t.dim() != 2 or t.shape[-1] != 3:
        raise InputError(f"{name} must have shape (N, 3) (one object's points, metres, object frame), got "
                         f"{tuple(t.shape)}.")
    if t.shape[0] < 8 or not bool(torch.isfinite(t).all()):
        raise InputError(f"{name} needs at least 8 finite points, got {t.shape[0]} (or NaN/inf values).")
    return t


def _short(x, n: int = 60) -> str:
    r = repr(x)
    return r if len(r) <= n else r[: n - 3] + "..."


# ---------------------------------------------------------------------------------------------- the framework
class ClickDiff(nn.Module):
    """The Dual Generation Framework: a :class:`SemanticModule` and a :class:`ContactModule` sampled together.

    Build with :meth:`from_pretrained` (the bundled checkpoint or a folder of module checkpoints) or from two
    modules. :meth:`generate` (object points + SCM) and :meth:`generate_from_clicks` (object + clicks) return
    :class:`Grasps`; :meth:`sample_batch` is the Eq. 4 loop on a batch of conditions at the modules' N.

    The unconditioned single-stage baseline (paper Sec. 5.3 "Impact of dual framework" and Table 4, strategy (4):
    "a single-stage generation model without any conditions") is
    ``ClickDiff(None, contact)`` with a contact module trained with ``use_contact_map=False``: no semantic module,
    no contact map, grasps from the object points alone, with the same sampling code.
    """

    def __init__(self, semantic: Optional[SemanticModule], contact: ContactModule):
        super().__init__()
        if not isinstance(contact, ContactModule) or not (semantic is None or isinstance(semantic, SemanticModule)):
            raise InputError("ClickDiff needs a SemanticModule (or None for the unconditioned baseline) and a "
                             f"ContactModule, got {type(semantic).__name__} and {type(contact).__name__}.")
        if semantic is None and contact.use_contact_map:
            raise InputError("this contact module is conditioned on a contact map, so ClickDiff needs the semantic "
                             "module that generates it; only a use_contact_map=False module runs without one.")
        if getattr(contact, "scm_condition", False) and (semantic is None or semantic.condition != "scm"):
            got = ("no semantic module" if semantic is None else
                   f"a semantic module conditioned on {semantic.condition!r}")
            raise InputError(f"this contact module reads the SCM beside the contact map (scm_condition=True), so it "
                             f"needs a semantic module conditioned on the SCM, got {got}; pair the other semantic "
                             f"modules with a map-only contact module (contact_file='contact_map_only.pt').")
        if semantic is not None and semantic.schedule.T != contact.schedule.T:
            raise InputError(f"the two modules must share the number of diffusion steps T for the dual loop, got "
                             f"semantic T={semantic.schedule.T} and contact T={contact.schedule.T}.")
        self.semantic = semantic
        self.contact = contact
        self.sources: dict[str, str] = {}

    # ------------------------------------------------------------------------------------------ loading
    @classmethod
    def from_pretrained(cls, path=None, *, condition: str = "scm", device="cpu", contact_file: Optional[str] = None,
                        hand=None, **deprecated) -> "ClickDiff":
        """Load a ClickDiff from a folder of module checkpoints.

        path: None = the bundled checkpoint ``data_samples/checkpoints/synthetic``; a name such as "grab" =
        ``data_samples/checkpoints/<name>``; or any folder. The folder holds ``semantic_<condition>.pt`` (the
        semantic module's condition, "scm" | "bm" | "gm" | "none") and ``contact.pt`` (or the file named by
        ``contact_file``). ``contact_file="contact_none.pt"`` (a contact module trained without the contact map)
        loads the unconditioned single-stage baseline, which needs no semantic module. Raises
        :class:`CheckpointError` naming the missing path. (``contact=`` is the deprecated name of ``contact_file``.)
        """
        if "contact" in deprecated:
            if contact_file is not None:
                raise InputError("give contact_file (the current name) or contact (its old name), not both.")
            warnings.warn("ClickDiff.from_pretrained(contact=...) is deprecated: use contact_file=...",
                          DeprecationWarning, stacklevel=2)
            contact_file = deprecated.pop("contact")
        if deprecated:
            raise TypeError(f"ClickDiff.from_pretrained() got unexpected keyword argument(s) {sorted(deprecated)}")
        if condition not in CONDITIONS:
            raise InputError(f"condition must be one of {sorted(CONDITIONS)}, got {condition!r}.")
        if path is None:
            folder = bundled_checkpoint_dir()
        else:
            p = Path(os.fspath(path)).expanduser()
            folder = p if (p.exists() or os.sep in str(path) or "/" in str(path)) else bundled_checkpoint_dir(str(path))
        if folder.is_file():
            raise CheckpointError(f"{folder} is a file; ClickDiff.from_pretrained expects a folder holding "
                                  f"semantic_{condition}.pt and contact.pt (load one module with "
                                  "SemanticModule.from_checkpoint / ContactModule.from_checkpoint).")
        sem_path, con_path = folder / f"semantic_{condition}.pt", folder / (contact_file or "contact.pt")
        con = None
        if con_path.is_file():
            con = ContactModule.from_checkpoint(con_path, map_location=device, hand=hand)
            if not con.use_contact_map:  # the unconditioned baseline: no semantic module
                model = cls(None, con).to(device).eval()
                model.sources = {"contact": str(con_path)}
                return model
        missing = [str(p) for p in (sem_path, con_path) if not p.is_file()]
        if missing:
            have = sorted(x.name for x in folder.glob("*.pt")) if folder.is_dir() else []
            raise CheckpointError(
                f"no ClickDiff checkpoint at {folder}: missing {', '.join(missing)}"
                + (f" (the folder has {have})" if folder.is_dir() else " (the folder does not exist)")
                + ". Train the modules with `clickdiff-lite train --module semantic --condition "
                f"{condition} --out DIR` and `clickdiff-lite train --module contact --out DIR`, then pass path=DIR.")
        sem = SemanticModule.from_checkpoint(sem_path, map_location=device)
        model = cls(sem, con).to(device).eval()
        model.sources = {"semantic": str(sem_path), "contact": str(con_path)}
        return model

    @property
    def n_points(self) -> int:
        """The number of object points the modules sample at (the semantic module's training N)."""
        return self.semantic.n_points if self.semantic is not None else self.contact.n_points

    @property
    def condition(self) -> str:
        """The semantic module's condition ("scm" | "bm" | "gm" | "none"); "none" for the baseline."""
        return self.semantic.condition if self.semantic is not None else "none"

    @property
    def T(self) -> int:
        return self.contact.schedule.T

    @property
    def device(self) -> torch.device:
        return self.contact.normalizer.mean.device

    def hand(self):
        return self.contact.hand(self.device)

    # ------------------------------------------------------------------------------------------ sampling
    @torch.no_grad()
    def sample_batch(self, obj_points: Tensor, cond: Optional[Tensor] = None, *, sampler: str = "ddim",
                     steps: Optional[int] = None, eta: Optional[float] = None, spacing: str = "trailing",
                     generator: Optional[torch.Generator] = None, mode: str = DEFAULT_MODE,
                     progress: bool = False, trace: Optional[list] = None,
                     contact_map: Optional[Tensor] = None) -> tuple[Optional[Tensor], Tensor]:
        """The dual loop (paper Eq. 4) on a batch: obj_points (B, n, 3) at the modules' N, cond (B, n, K) of the
        semantic module's kind (None for "none") -> (heatmaps (B, n) in [0, 1], MANO params (B, 61)).
        The unconditioned baseline (no semantic module) runs the contact chain alone and returns heatmaps None.

        sampler "ddpm": all T steps, eta = 1 (paper); "ddim": ``steps`` (default :data:`DEFAULT_DDIM_STEPS`)
        steps, eta = 0. All noise (the two initial draws, then per step the semantic and the contact step noise)
        comes from ``generator`` in that order. ``trace``: a list that receives ``(module, t, tensor)`` records in
        call order (for tests). ``contact_map`` (B, n) in [0, 1]: condition the contact chain on this map
        instead of the semantic module's (the semantic chain is not run; e.g. the ground-truth map, to measure
        the contact module alone); it is returned as the heatmaps. ``mode``: one of :data:`MODES` (module
        docstring); "mean-map" runs one semantic step (at t = T-1, from the initial draw) whatever ``steps`` is.
        """
        if sampler not in ("ddpm", "ddim"):
            raise InputError(f"sampler must be 'ddpm' (T steps) or 'ddim' (k steps), got {sampler!r}.")
        if mode not in MODES:
            raise InputError(f"mode must be 'interleaved' (paper Eq. 4), 'sequential' or 'mean-map' (the default: one "
                             f"semantic step, its mean map), got {mode!r}.")
        if steps is None and sampler == "ddim":
            steps = DEFAULT_DDIM_STEPS
        sem, con = self.semantic, self.contact
        dev = self.device
        obj_points = obj_points.to(dev)
        cond = cond.to(dev) if cond is not None else None
        B, n = obj_points.shape[:2]
        g = generator if generator is not None else torch.Generator().manual_seed(0)
        eta = con.schedule.default_eta(sampler) if eta is None else float(eta)
        pairs = con.schedule.sampling_timesteps(sampler, steps, spacing)
        sem_fn = sem.model_fn(obj_points, cond) if sem is not None else None
        con_fn = con.model_fn(obj_points, self._scm_for_contact(cond))
        c = randn((B, n), g, device=dev) if sem is not None else None
        m = randn((B, N_MANO), g, device=dev)
        try:
            from tqdm.auto import tqdm
            it = tqdm(pairs, desc=f"ClickDiff {sampler}", disable=not progress, leave=False)
        except ImportError:  # pragma: no cover
            it = pairs

        def sem_step(c, t, tp):
            tb = torch.full((B,), t, dtype=torch.long, device=dev)
            c0 = sem_fn(c, tb).clamp(-1.0, 1.0)                     # C~0 = CGM_seman(C~n | SCM, O)
            if trace is not None:
                trace.append(("semantic", t, c0))
            return sem.schedule.step(c, c0, t, tp, eta=eta, generator=g), c0

        def con_step(m, t, tp, heat0):  # heat0: the heatmap of C~0; one tensor for a fixed map (encoded once)
            tb = torch.full((B,), t, dtype=torch.long, device=dev)
            if trace is not None:
                trace.append(("contact", t, heat0))
            m0 = con_fn(m, tb, heat0)                                 # M~0 = CGM_cont(M~n | C~0, O)
            return con.schedule.step(m, m0, t, tp, eta=eta, generator=g)

        if sem is None:                                               # unconditioned single-stage baseline
            for t, tp in it:
                m = con_step(m, t, tp, None)
            return None, con.normalizer.denormalize(m)
        if contact_map is not None:                                   # the contact module on a given map
            fixed = sem.to_heatmap(sem.to_diffusion(contact_map.to(dev).float().clamp(0.0, 1.0)))
            for t, tp in it:
                m = con_step(m, t, tp, fixed)
            return contact_map.to(dev).float(), con.normalizer.denormalize(m)
        if mode == "interleaved":
            for t, tp in it:
                c, c0 = sem_step(c, t, tp)
                m = con_step(m, t, tp, sem.to_heatmap(c0))
        else:  # sequential: the semantic chain first ("mean-map": one step, t = T-1 -> clean)
            sem_pairs = pairs if mode == "sequential" else sem.schedule.sampling_timesteps(sampler, 1)
            for t, tp in sem_pairs:
                c, c0 = sem_step(c, t, tp)
            fixed = sem.to_heatmap(c.clamp(-1.0, 1.0))
            for t, tp in pairs:
                m = con_step(m, t, tp, fixed)
        heat = sem.to_heatmap(c).clamp(0.0, 1.0)
        return heat, con.normalizer.denormalize(m)

    def _scm_for_contact(self, cond: Optional[Tensor]) -> Optional[Tensor]:
        """The SCM (B, n, 5) a contact module with ``scm_condition`` reads (beyond the paper): the semantic module's
        condition when that is the SCM; None for a contact module that reads the contact map only."""
        if not getattr(self.contact, "scm_condition", False):
            return None
        if cond is None:  # the semantic module is SCM-conditioned: __init__ checks it
            raise InputError("this contact module is conditioned on the SCM too (scm_condition=True): it needs a "
                             "semantic module conditioned on the SCM and the SCM as cond (B, n, 5).")
        return cond

    @torch.no_grad()
    def generate(self, obj_points, scm=None, n_samples: int = 8, *, sampler: str = "ddim",
                 steps: Optional[int] = None, seed: int = 0, eta: Optional[float] = None, mode: str = DEFAULT_MODE,
                 progress: Optional[bool] = None, check_size: bool = True, refine=True, best_of: int = 1,
                 normals=None, sdf=None, diverse_mm: float = 10.0, rank: str = "raw") -> Grasps:
        """Generate ``n_samples`` grasps of one object for one SCM.

        ``n_samples``: 1 .. :data:`MAX_SAMPLES` (1024; an int, not a bool). Above :data:`GENERATE_CHUNK` (64) the
        grasps are generated in chunks of that size, one after the other from one generator, with a progress bar
        over the grasps (``progress=None``, the default; ``True`` adds per-step bars, ``False`` shows none).

        obj_points (N, 3) metres. The modules work in the object frame centred on the object (training data): the
        points are centred on their centroid for sampling and the grasps moved back, so the outputs are always in
        the frame of the given points (and shifting the points shifts the grasps alike). scm (N, 5) in {0, 1},
        1 = touched (or click weights in [0, 1], thresholded at 0); not needed by an unconditioned model.
        sampler "ddim" (default, ``steps`` default :data:`DEFAULT_DDIM_STEPS`) | "ddpm" (T = 1000 steps, the
        paper's). ``seed`` fixes the point subset and all noise. ``check_size``: refuse points whose size is
        implausible in metres (:func:`clickdiff_lite.objects.check_object_size`; e.g. millimetres). Returns
        :class:`Grasps` with the contact maps on all N given points.

        Beyond the paper (:mod:`clickdiff_lite.refine`):

        - ``refine``: True (default) refines every sample with :class:`~clickdiff_lite.refine.RefineConfig`'s
          defaults (a RefineConfig or a dict of its fields for others); False gives the paper's pure diffusion
          output. Refined grasps keep the samples they came from (``Grasps.unrefined()``).
        - The penetration term needs the object's surface: ``sdf`` (an :class:`~clickdiff_lite.objects.SDFGrid`
          or any callable ``(..., 3) -> (...)`` signed distance in metres, in the frame of ``obj_points``) or
          ``normals`` (N, 3), outward, of the points (:class:`~clickdiff_lite.refine.PointPlaneSDF`). Without
          either the term is off (``info["refine_note"]`` says so).
        - ``best_of`` K >= 1: draw K candidates per requested grasp (``n_samples * K`` in all, at most
          MAX_SAMPLES), refine them (when ``refine``) and keep the ``n_samples`` of lowest energy whose joints differ
          by at least ``diverse_mm`` (mean joint distance) from those kept before (:func:`~clickdiff_lite.refine.
          select_best_of`). ``rank="raw"`` (default) ranks the samples by their energy as the refinement starts
          them (rigidly aligned onto the SCM when ``RefineConfig.align``, :func:`~clickdiff_lite.refine.
          rigid_align`) and refines only the kept ones (K samples cost K sampling runs and one refinement);
          ``rank="refined"`` refines all K candidates first and ranks them after (better: the demo's choice,
          K times the refinement). ``info`` has the mean energy of
          all candidates and of the kept ones.
        """
        from ..objects import check_object_size
        from ..refine import RefineConfig

        t0 = time.perf_counter()
        n_samples = check_n_samples(n_samples)
        rcfg = RefineConfig.coerce(refine)
        K = _check_best_of(best_of, n_samples)
        if rank not in ("raw", "refined"):
            raise InputError(f"rank must be 'raw' (rank the samples, refine the kept) or 'refined' (refine all, "
                             f"then rank), got {rank!r}.")
        pts = points_tensor("obj_points", obj_points)
        check_object_size(pts.numpy(), "obj_points", check=check_size)
        N = pts.shape[0]
        scm_t = None
        if scm is not None:
            scm_t = scm.detach().float().cpu() if isinstance(scm, Tensor) else torch.as_tensor(np.asarray(scm)).float()
            if scm_t.dim() == 3 and scm_t.shape[0] == 1:
                scm_t = scm_t[0]
            if tuple(scm_t.shape) != (N, N_FINGERS):
                raise InputError(f"scm must have shape (N, 5) = ({N}, 5) to match obj_points, got {tuple(scm_t.shape)}.")
            scm_t = (scm_t > 0).float()
            if self.condition != "none" and not bool(scm_t.any()):
                raise InputError("the SCM touches no point: click on the object first (or use an unconditioned model).")
        elif self.condition != "none":
            raise InputError(f"this ClickDiff is conditioned on {self.condition!r}: pass scm (N, 5), e.g. ClickSCM.scm.")
        centre = pts.mean(0)
        surface_sdf = _surface_sdf(pts - centre, normals, sdf, centre)  # the refinement runs in the centred frame
        subset = subsample_indices(N, self.n_points, seed)
        sub_pts = pts[subset] - centre
        sub_scm = pool_to_subset(scm_t, pts, subset) if (scm_t is not None and len(subset) < N) else scm_t
        cond = (self.semantic.condition_from_scm(sub_scm[None] if sub_scm is not None else None, sub_pts[None])
                if self.semantic is not None else None)
        g = torch.Generator().manual_seed(int(seed))
        total = n_samples * K
        sizes = [min(GENERATE_CHUNK, total - i) for i in range(0, total, GENERATE_CHUNK)]
        bar = None
        if len(sizes) > 1 and progress is not False:  # chunked: a bar over the grasps (progress=False: none)
            from tqdm.auto import tqdm

            bar = tqdm(total=total, desc=f"ClickDiff generate ({len(sizes)} chunks of <= {GENERATE_CHUNK})",
                       unit="grasp", leave=False)
        hand = self.hand()
        energy_fn = None
        if rcfg is not None or K > 1:
            from ..refine import GraspEnergy

            energy_fn = GraspEnergy(hand, (pts - centre).to(self.device), (scm_t if scm_t is not None else
                                    torch.zeros(N, N_FINGERS)).to(self.device),
                                    sdf=surface_sdf, config=rcfg or RefineConfig(), pads=self.contact.pads())
        parts = []
        try:
            for S in sizes:  # one generator throughout: chunk after chunk
                batch_pts = sub_pts[None].expand(S, -1, -1).contiguous()
                batch_cond = cond.expand(S, *cond.shape[1:]).contiguous() if cond is not None else None
                heat, params = self.sample_batch(batch_pts, batch_cond, sampler=sampler, steps=steps, eta=eta,
                                                 generator=g, mode=mode, progress=bool(progress))
                params = params.cpu()
                params[:, 48:51] += centre  # MANO's transl moves every vertex and joint alike
                raw = self.hand()(params.to(self.device))
                parts.append({"maps": interpolate_from_subset(heat.cpu(), pts, subset) if heat is not None else None,
                              "mano": params, "vertices": raw.vertices.cpu(), "joints": raw.joints.cpu()})
                del batch_pts, batch_cond, heat, raw
                if bar is not None:
                    bar.update(S)
        finally:
            if bar is not None:
                bar.close()
        raw = {k: (None if parts[0][k] is None else torch.cat([q[k] for q in parts])) for k in parts[0]}
        info = {"sampler": sampler, "steps": steps if steps is not None else
                (DEFAULT_DDIM_STEPS if sampler == "ddim" else self.T), "seed": seed, "mode": mode,
                "n_points_model": int(len(subset)), "condition": self.condition, "centre": centre.tolist(),
                "hand": "stand-in (not MANO)" if hand.is_standin else "MANO", "refined": rcfg is not None,
                "refine": None if rcfg is None else dataclasses.asdict(rcfg), "best_of": K, "rank": rank,
                "refine_sdf": (None if energy_fn is None or surface_sdf is None else
                               "given sdf" if sdf is not None else "point-plane (normals)")}
        if energy_fn is not None and energy_fn.sdf is None:
            info["refine_note"] = ("no object surface given (normals= or sdf=): the penetration term of the "
                                   "refinement is off")
        keep = torch.arange(total)
        if K > 1 and (rank == "raw" or rcfg is None):  # rank the raw samples, refine only the kept ones
            from ..refine import select_best_of

            from ..refine import starting_params

            def candidate_energy(part):  # each candidate as the refinement would start it (rigidly aligned)
                p = _shift(part, -centre).to(self.device)
                return energy_fn.total(starting_params(p, energy_fn) if rcfg is not None else p).cpu()

            e_raw = torch.cat([candidate_energy(raw["mano"][i:i + GENERATE_CHUNK])
                               for i in range(0, total, GENERATE_CHUNK)])
            keep = select_best_of(e_raw, raw["joints"], n_samples, diverse_mm / 1000.0)
            info["energy_candidates_mean"] = float(e_raw.mean())
        raw = {k: (None if v is None else v[keep]) for k, v in raw.items()}
        out, energy = {k: raw[k] for k in ("mano", "vertices", "joints")}, None
        if rcfg is not None:
            done = [self._refine_part(raw["mano"][i:i + GENERATE_CHUNK], energy_fn, rcfg, centre)
                    for i in range(0, len(keep), GENERATE_CHUNK)]
            out = {k: torch.cat([d[k] for d in done]) for k in ("mano", "vertices", "joints")}
            energy = torch.cat([d["energy"] for d in done])
            info["energy_before_mean"] = float(torch.cat([d["energy_before"] for d in done]).mean())
            out.update(raw_mano=raw["mano"], raw_vertices=raw["vertices"], raw_joints=raw["joints"])
        elif energy_fn is not None:
            energy = energy_fn.total(_shift(raw["mano"], -centre).to(self.device)).cpu()
        maps = raw["maps"]
        if len(keep) > n_samples:  # best-of-K on the refined grasps
            from ..refine import select_best_of

            info["energy_candidates_mean"] = float(energy.mean())
            best = select_best_of(energy, out["joints"], n_samples, diverse_mm / 1000.0)
            keep = keep[best]
            out = {k: v[best] for k, v in out.items()}
            energy = energy[best]
            maps = None if maps is None else maps[best]
        if K > 1:
            info["best_of_kept"] = keep.tolist()
        if energy is not None:
            info["energy_mean"] = float(energy.mean())
        info["seconds"] = time.perf_counter() - t0
        return Grasps(contact_maps=maps, obj_points=pts, scm=scm_t, subset=subset, info=info, faces=hand.faces,
                      finger_labels=hand.finger_labels, scm_labels=hand.scm_labels, energy=energy, **out)

    def _refine_part(self, params: Tensor, energy_fn, rcfg, centre: Tensor) -> dict[str, Tensor]:
        """One chunk's refined params (when ``rcfg``), their hand and their energies (:mod:`clickdiff_lite.refine`).
        params (S, 61) in the given frame; ``energy_fn`` is in the frame centred on ``centre`` (so the refinement is
        the same wherever the object is)."""
        from ..refine import refine_grasps

        p = _shift(params, -centre).to(self.device)
        with torch.enable_grad():
            if rcfg is not None:
                res = refine_grasps(p, energy_fn)
                final, before, after = res.params, res.energy_before, res.energy_after
            else:
                final = p
                before = after = energy_fn.total(p).detach()
        final = _shift(final.detach().cpu(), centre)
        out = self.hand()(final.to(self.device))
        return {"mano": final, "vertices": out.vertices.cpu(), "joints": out.joints.cpu(),
                "energy_before": before.cpu(), "energy": after.cpu()}

    def generate_from_clicks(self, mesh_or_points, clicks: Sequence, n_samples: int = 8, *, n_points: int = 2048,
                             normals=None, sample_seed: int = 0, **kwargs) -> Grasps:
        """Generate grasps from clicks: each a :class:`clickdiff_lite.contact.Click` (e.g. ``widget.clicks``; its
        dict form ``Click.to_dict()``) or a tuple ``(point_or_index, finger[, radius])`` (point = 3 floats in metres
        on the surface, or an object point index; finger 0..4 or a name; radius in metres, default 1 cm), read by
        ``Click.coerce`` and turned into an SCM by :class:`clickdiff_lite.contact.ClickSCM` (``ClickSCM.add``: a Click
        made on these points by its index, any other by its location).

        mesh_or_points: a ``trimesh.Trimesh`` (``n_points`` surface points are sampled with normals, seeded by
        ``sample_seed``; the refinement's penetration term reads the mesh's SDF grid, ``objects.sdf_grid``, built in
        1-3 s and cached, unless ``sdf=`` is given) or object points (N, 3) (with optional ``normals``: then the
        point-plane SDF of the points, coarser: pass ``sdf=sdf_grid(mesh)`` when the mesh is at hand), metres.
        Other keyword arguments go to
        :meth:`generate`. The returned ``info`` holds the clicks as applied (``info["clicks"]``, each
        ``Click.to_dict()``: read back with ``Click.from_dict``) and their weights (``info["click_weights"]``).
        """
        from ..contact import ClickSCM

        check_n_samples(n_samples)  # before the (slower) point sampling and geodesics
        if isinstance(mesh_or_points, (str, bytes, os.PathLike)):
            mesh_or_points = _load_mesh_arg(mesh_or_points, kwargs.get("check_size", True))
        if hasattr(mesh_or_points, "vertices") and hasattr(mesh_or_points, "faces"):
            from ..objects import sample_points, sdf_grid

            pts, nrm = sample_points(mesh_or_points, n_points, seed=sample_seed)
            ranks = kwargs.get("refine", True) not in (False, None) or kwargs.get("best_of", 1) != 1
            if kwargs.get("sdf") is None and ranks:  # the refinement's (or best-of-K's) penetration term: the mesh
                kwargs["sdf"] = sdf_grid(mesh_or_points)
        else:
            pts, nrm = points_tensor("mesh_or_points", mesh_or_points).numpy(), normals
        if not clicks:
            raise InputError("clicks is empty: give at least one (point_or_index, finger[, radius]) click.")
        cs = ClickSCM(pts, nrm, precompute_max=0)  # geodesics from the clicked points only (not all pairs)
        for k, c in enumerate(clicks):
            cs.add(c, k=k)
        if nrm is not None and kwargs.get("sdf") is None:
            kwargs.setdefault("normals", nrm)  # the refinement's penetration term (point-plane SDF)
        grasps = self.generate(torch.as_tensor(np.asarray(pts), dtype=torch.float32), cs.scm, n_samples, **kwargs)
        grasps.info["clicks"] = [c.to_dict() for c in cs.clicks]
        grasps.info["click_weights"] = cs.weights
        return grasps


def _load_mesh_arg(path, check_size: bool = True):
    """``generate_from_clicks(path, ...)``: an existing mesh file is loaded with ``objects.load_object``; any other
    string is an InputError saying what to pass."""
    from ..objects import load_object

    text = os.fsdecode(path)
    if Path(text).expanduser().is_file():
        return load_object(Path(text).expanduser(), check_size=check_size)
    raise InputError(
        f"mesh_or_points is the string {text!r}, which is not an existing mesh file. Pass a trimesh mesh or object "
        f"points (N, 3) in metres: mesh = clickdiff_lite.objects.load_object('mug') (a library name, see "
        "clickdiff_lite.objects.list_objects()) or load_object('path/to/mesh.ply'), then "
        "generate_from_clicks(mesh, clicks).")

