"""Test-time refinement of sampled grasps (beyond the paper): a few Adam steps on the MANO parameters.

The paper's grasps are the contact module's diffusion samples as they come (Sec. 4.2). A small, under-trained
model on a CPU puts the clicked fingers centimetres from their clicks and the palm through the object, so
:meth:`clickdiff_lite.models.ClickDiff.generate` refines each sample by default (``refine=False``: the paper's pure
diffusion output; every table shows both, labelled). The energy, per grasp, with the hand ``H(params)``::

    E = w_tgc   L_TGC(H, O, SCM)                 paper Eq. 5: each finger's pad centroid to its SCM points (cm)
      + w_touch mean_f min_v |T_f - v|           each touching finger's skin to its SCM patch centre T_f (cm)
      + w_cover mean_(i,f) relu(min_v |o_i - v| - cover_tol)   every SCM point of finger f to f's fingertip (cm)
      + w_pen   sum_v (d_v + d_v^2), d = relu(-sdf) hand vertices inside the object (d in cm, the object SDF)
      + w_depth max_v d_v                        the deepest vertex inside (cm): what the penetration metric reads
      + w_limit sum_j relu(beyond limit_j)^2     finger joints past the grasp prior's limits (rad^2)
      + w_prior |(pose - mean) / sigma|^2 / 45   the grasp prior's Mahalanobis distance (PCA, hand.prior)
      + w_stay  |pose - pose_0|^2                stay near the sampled pose (rad^2): refine, do not replace

minimised over the global orientation, the finger pose and the translation (the shape ``betas`` stays fixed) for
``steps`` Adam steps (step sizes per group, cosine decay; the penetration weight ramped up over the first steps,
``RefineConfig.pen_start``), all samples of a call in one batch, after a rigid alignment of each hand onto the SCM
(``RefineConfig.align``, :func:`rigid_align`: a three-round ICP, Kabsch's rotation and translation that best map
each SCM point's nearest fingertip vertex of its finger onto it; until 2026-12-17 the touching fingers' pad
centroids onto their patches' means, which moved even real grasps by 25 mm). The alignment does in one step what the
Adam steps did slowly (turn the whole hand by tens of degrees), so 30 steps after it did better than 80 without it
(GRAB test split, 150 conditions x 4 grasps, the map-only contact module: CDev 20.4 -> 19.1 mm, MPJPE 78.4 ->
67.1 mm, with the pad-centroid alignment).

The cover and depth terms (2026-12-17) let 16 steps do what 30 did: every point of a finger's SCM patch wants
some vertex of that finger's fingertip within ``cover_tol`` (the SCM's own definition, paper Sec. 4.1: a point is
touched by finger f when f's fingertip is that near), which turns the pad onto the patch instead of pulling one
vertex to its centre; the depth term pushes the deepest vertex out, which the summed penetration term (small
while only a few vertices are inside) leaves in. Measured with the bundled contact modules (the tuning script's
numbers; ``clickdiff-lite eval`` prints them): GRAB test (150 x 4) CDev 18.0 -> 17.7 mm, penetration 3.2 -> 2.8 mm,
SR IoU 19.4 -> 18.8 %; synthetic test (210 x 4) CDev 19.8 -> 19.5 mm, penetration 2.6 -> 2.4 mm (the old
defaults, 30 steps, no cover or depth term -> these); 16 steps without them: synthetic CDev 20.4 mm. A stronger
penetration term trades CDev for depth (synthetic, 20 steps: w_depth 60 gives 1.9 mm at CDev 20.3 mm; the
settle phase, ``settle_steps``, lifts the fingers off: SR IoU 20 -> 9 %).

The object's signed distance comes from an :class:`~clickdiff_lite.objects.SDFGrid` when one is given (the mesh's:
``generate_from_clicks(mesh, ...)``, the demo, the widget, the gallery and ``clickdiff-lite eval`` pass it), else
from the object points and their normals (:class:`PointPlaneSDF`: signed distance to the tangent plane of the nearest
point). The mesh's grid is much the better one. On 2,048 points the point-plane SDF calls vertices deep inside that
are not: at the refined synthetic test grasps it reads a mean deepest-vertex depth of 5.0 mm where the mesh has
2.4 mm (the frying pan 7.1 against 2.6, the wine glass 8.5 against 1.3: thin rims and stems between sparse points),
so its penetration term fought contacts that were fine. With the mesh's grid (2026-12-17; the same samples, the
defaults of then -> now, ``w_pen`` 3 -> 4, ``w_depth`` 20 -> 40, ``pen_margin`` 0 -> 0.5 mm; both with the
pad-centroid alignment of then, :func:`rigid_align` says what its ICP adds): synthetic test CDev
19.5 -> 19.7 mm, penetration 2.4 -> 1.4 mm (the defaults of then on the grid: 19.1 / 1.95 mm); GRAB test
17.7 -> 17.6 mm, 2.8 -> 1.3 mm, SR IoU 18.8 -> 16.5 % (contact traded for depth). The point-plane SDF stays for
points without a mesh (it is accurate to a fraction of the point spacing near smooth surfaces).

With the ICP alignment (:func:`rigid_align`, 2026-12-17), which starts the steps nearer, 14 steps replace 16 for
speed: GRAB test CDev 17.2 -> 17.5 mm, SR IoU 18.4 -> 17.8 %, penetration 1.15 -> 1.2 mm; synthetic test 19.0 ->
19.4 mm, 1.31 -> 1.38 mm (``clickdiff-lite eval``; ``benchmarks/bench_click_to_grasp.py``: refined 1.75x-2.04x
plain in two runs).

Each step costs about a quarter less since 2026-12-17 with the same energy (the metrics agree to float rounding):
the SDF grid's gradient is written out (:class:`~clickdiff_lite.objects.SDFGrid`), so is the fixed-shape hand's
backward pass (:class:`~clickdiff_lite.hand.fixed_shape.FixedShapeHand`), and the distance terms read the vertices
coordinate-major. Stronger cover and touch terms were measured then and not kept: with ``w_cover`` 150, ``w_touch``
50, ``w_pen`` 6, ``w_depth`` 60 and 12 steps, GRAB test SR IoU rises 17.8 -> 19.3 % (CDev 17.5 -> 17.1 mm), but
synthetic penetration rises 1.38 -> 1.82 mm, over its 1.5 mm bar. A stronger penetration term (``w_pen`` 8,
``w_depth`` 80) still leaves 1.58 mm there and brings GRAB SR IoU back to 17.5 %: pressing the fingers onto their
patches and keeping them out of the object pull against each other (GRAB's real hands are 5.3 mm inside on the
stand-in hand).

Why a touch term beside L_TGC: the pad centroid H_f of a curled finger lies off its skin (in front of the
inner corner between the middle and distal segments), so pulling H_f onto the surface presses the segments into
the object by a millimetre or two, and the penetration term then fights the contact. ``w_touch`` pulls the
nearest skin vertex of the finger's fingertip region (``HandModel.scm_labels``) to the centre of that finger's
SCM patch (the touched point nearest the patch's mean; for a click, the clicked point): what the click
deviation measures (:func:`clickdiff_lite.metrics.click_deviation`).

What it cannot do: move a grasp to another mode (a wine glass held by the bowl stays held by the bowl; choosing
among modes is best-of-K's job, :func:`select_best_of`), or fix a wrong contact map (the SCM is the target).
No contact-map attraction term: it added nothing and cost 4x in the experiments behind issue 12.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Callable, Optional

import numpy as np
import torch
from torch import Tensor

from .constants import BETAS, GLOBAL_ORIENT, HAND_POSE, N_FINGERS, N_MANO, TRANSL
from .errors import InputError, check_shape

__all__ = ["RefineConfig", "PointPlaneSDF", "GraspEnergy", "rigid_align", "starting_params", "refine_grasps",
           "select_best_of", "RefineResult", "CHOOSE_BEST_OF", "choose_kwargs"]

#: Length unit of the energies (cm): distances are divided by it.
UNIT = 0.01


@dataclass(frozen=True)
class RefineConfig:
    """The refinement's energy weights and optimiser (module docstring). Lengths in the energy are in cm.

    steps: Adam steps (0 = no refinement). align: first move each hand rigidly onto the SCM (:func:`rigid_align`:
    an ICP of ``align_iters`` rounds, each SCM point paired with its finger's nearest fingertip vertex), then
    take the Adam steps. lr_orient / lr_pose (rad), lr_transl (m): initial Adam step sizes,
    decayed by a cosine to 10 %. w_tgc (per cm), w_pen (per cm^2 summed over vertices), w_limit (per rad^2),
    w_prior (per unit of the mean squared Mahalanobis distance), w_stay (per rad^2 summed over the 45 pose values):
    the energy weights. w_cover (per cm, the mean over the SCM's touched points of the distance beyond cover_tol
    (m) to the nearest fingertip vertex of their finger), w_depth (per cm of the deepest vertex's depth): the
    cover and depth terms (module docstring). pen_margin: a vertex counts as inside below this signed distance (m; slightly > 0 keeps
    the skin off the surface by a hair instead of in it; < 0 lets the skin press that far into the object unpenalised,
    as soft fingertips do: GRAB's real grasps sit about 5 mm in on the stand-in hand; ``tools/refine_frontier.py``
    measures what that buys and costs, ``docs/headroom.md`` part 3). pen_start, pen_ramp: the penetration weight starts at
    ``pen_start * w_pen`` and grows linearly to ``w_pen`` over the first ``pen_ramp`` of the steps (then on to
    ``pen_final * w_pen`` at the last step), so the
    fingers first reach their SCM points (through the object if need be) and are then pushed out to its surface:
    a full barrier from the start keeps a finger on the wrong side of a wall. tgc_offset (m): with an object SDF,
    the L_TGC targets are the SCM points moved this far out along the surface normal (the SDF's gradient): a
    pad's centroid lies inside its curved skin, about this deep under the pad's rim, so a centroid *on* the
    surface would push the rim into the object. touch_offset (m): likewise for the touch targets (the skin is
    pulled to a point this far out, so it rests on the surface instead of being pulled into it). settle_steps, settle_tgc: the last ``settle_steps`` of the
    ``steps`` weigh L_TGC by ``settle_tgc`` only, so the penetration term lifts the pads the millimetre or two that
    L_TGC pressed them in (its targets, the touched points, lie on a curved patch whose mean is under it), with a
    fresh Adam at ``settle_lr`` times the initial step sizes (the main phase decays them by a cosine to 10 %).
    """

    steps: int = 14
    align: bool = True
    align_iters: int = 3
    lr_orient: float = 0.035
    lr_pose: float = 0.05
    lr_transl: float = 0.004
    w_tgc: float = 2.0
    w_touch: float = 20.0
    w_cover: float = 60.0
    cover_tol: float = 0.002
    w_pen: float = 4.0
    w_depth: float = 40.0
    w_limit: float = 10.0
    w_prior: float = 0.05
    w_stay: float = 0.01
    pen_margin: float = 0.0005
    pen_start: float = 0.05
    pen_ramp: float = 0.7
    pen_final: float = 1.0
    tgc_offset: float = 0.003
    touch_offset: float = 0.0
    settle_steps: int = 0
    settle_tgc: float = 0.05
    settle_lr: float = 0.5

    def __post_init__(self):
        for name in ("steps", "settle_steps", "align_iters"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise InputError(f"RefineConfig.{name} must be an int >= 0 (steps 0 = no refinement), got {v!r}.")
        if self.settle_steps > self.steps:
            raise InputError(f"RefineConfig.settle_steps ({self.settle_steps}) is part of steps ({self.steps}): "
                             f"give settle_steps <= steps.")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "align":
                if not isinstance(v, bool):
                    raise InputError(f"RefineConfig.align must be True or False, got {v!r}.")
                continue
            if f.name in ("steps", "settle_steps", "align_iters"):
                continue
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise InputError(f"RefineConfig.{f.name} must be a finite number, got {v!r}.")
            if f.name == "pen_margin":
                if abs(v) >= 0.02:
                    raise InputError(f"RefineConfig.pen_margin is a skin depth in metres (about -0.005 to 0.002), got "
                                     f"{v!r}: was it given in mm?")
            elif v < 0:
                raise InputError(f"RefineConfig.{f.name} must be a finite number >= 0, got {v!r}.")

    @classmethod
    def strict(cls, **overrides) -> "RefineConfig":
        """The defaults with a firm penetration term (``w_pen`` 6, ``pen_margin`` 1.5 mm) and 80 steps: the skin is
        kept off the surface, which keeps finger segments out of thin walls (a mug's 3 mm) at the cost of some click
        distance. Meant with best-of-K on the refined candidates (``generate(best_of=4, rank="refined")``), which
        picks the samples whose grasp mode allows both; the demo's setting (``clickdiff_lite.demo.
        demo_generate_kwargs``). Measured (bundled synthetic checkpoint, mug, 3 default clicks, 8 grasps x seeds
        0-2, rigid alignment on, the mug's SDF grid as the demo passes it, 2026-12-17): clicked fingers 2.8 mm from
        their clicks, worst click 4.6 mm on average over the grasps, 0.21 % of hand vertices inside (with the
        pad-centroid alignment: 2.5 / 3.6 mm / 0.35 %, ``w_pen`` 4: 2.3 / 3.6 mm / 0.6 %; that and the point-plane
        SDF of the points: 2.4 / 5.7 mm / 1.35 %); the defaults with
        K = 1 put 4 % of the vertices inside (``benchmarks/bench_click_to_grasp.py``)."""
        return replace(cls(w_pen=6.0, pen_margin=0.0015, steps=80), **overrides)

    @classmethod
    def coerce(cls, refine) -> Optional["RefineConfig"]:
        """``generate(refine=...)``: True -> the defaults, False / None -> None (no refinement), a RefineConfig as
        it is, a dict -> ``RefineConfig(**dict)``."""
        if refine is None or refine is False:
            return None
        if refine is True:
            return cls()
        if isinstance(refine, cls):
            return refine if refine.steps > 0 else None
        if isinstance(refine, dict):
            unknown = sorted(set(refine) - {f.name for f in fields(cls)})
            if unknown:
                raise InputError(f"unknown RefineConfig field(s) {unknown}; valid: {[f.name for f in fields(cls)]}.")
            return cls.coerce(cls(**refine))
        raise InputError(f"refine must be True (the default refinement), False (the paper's raw samples), a "
                         f"RefineConfig or a dict of its fields, got {refine!r}.")


class PointPlaneSDF:
    """Approximate signed distance (m, negative inside) of an object known by surface points and outward normals.

    points, normals (N, 3). ``sdf(x)`` for x (..., 3): ``(x - p) . n`` with p, n the nearest point and its normal
    (the nearest index is found without gradient; the value is differentiable in x). Near the surface (within a
    point spacing or so) it matches the true signed distance to a fraction of the spacing; far away it
    under-estimates |distance| (the tangent plane), which keeps its sign. ``refresh``: the nearest points are
    searched again every ``refresh`` calls with the same number of query points (an optimisation moves the hand
    by millimetres a step; between searches the tangent planes of the last ones are used), and on every call
    with another number (or after :meth:`reset`). ``near`` (m): those searches look only within ``near`` of each
    query (a k-d tree search bounded by ``distance_upper_bound``, a third of a full one's time on a hand beside an
    object); a query with no point that near keeps its last tangent plane (it is more than ``near`` from the
    surface: in the few steps between searches it cannot cross it, and the plane keeps its sign). So every query
    within ``near`` of the object gets its exact nearest point at each search. ``near=0``: every search is full.
    """

    def __init__(self, points, normals, refresh: int = 4, near: float = 0.015):
        p = torch.as_tensor(np.asarray(points) if not isinstance(points, Tensor) else points).float()
        n = torch.as_tensor(np.asarray(normals) if not isinstance(normals, Tensor) else normals).float()
        check_shape("points", p, (None, 3), "Pass the object's surface points (N, 3) in metres.")
        check_shape("normals", n, tuple(p.shape), "Pass one outward unit normal per point (N, 3).")
        if not (torch.isfinite(p).all() and torch.isfinite(n).all()):
            raise InputError("PointPlaneSDF: points and normals must be finite.")
        self.points = p
        self.normals = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        if isinstance(refresh, bool) or not isinstance(refresh, (int, np.integer)) or refresh < 1:
            raise InputError(f"PointPlaneSDF: refresh must be an int >= 1, got {refresh!r}.")
        if not (isinstance(near, (int, float)) and math.isfinite(near) and near >= 0):
            raise InputError(f"PointPlaneSDF: near must be a distance >= 0 (m), got {near!r}.")
        self.refresh, self.near = int(refresh), float(near)
        self._tree = None  # a cKDTree of the points, built on the first query
        self._idx, self._calls, self._planes, self._searches = None, 0, None, 0

    def reset(self) -> None:
        """Forget the last nearest points: the next call searches again (after the queries moved far)."""
        self._idx, self._planes = None, None

    def planes(self, flat: Tensor) -> tuple[Tensor, Tensor]:
        """The tangent planes of the queries flat (M, 3): their nearest points' positions and normals, (M, 3) each,
        without gradient (searched again as the class docstring says; gathered once per search)."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.points.numpy().astype(np.float64))
        self._calls += 1
        fresh = self._idx is None or self._idx.shape[0] != flat.shape[0]
        if fresh or self._calls % self.refresh == 0:
            q = flat.detach().cpu().double().numpy()
            self._searches = 0 if fresh else self._searches + 1
            dev = self.points.device
            if fresh or self.near <= 0:
                _, idx = self._tree.query(q, k=1)
                self._idx = torch.as_tensor(idx, device=dev)
            else:  # within `near` only; a query with no point that near (index N) keeps its last one
                _, idx = self._tree.query(q, k=1, distance_upper_bound=self.near)
                idx = torch.as_tensor(idx, device=dev)
                self._idx = torch.where(idx < self.points.shape[0], idx, self._idx)
            self._planes = (self.points[self._idx], self.normals[self._idx])
        return self._planes

    def __call__(self, x: Tensor) -> Tensor:
        flat = x.reshape(-1, 3)
        p, n = self.planes(flat)
        return ((flat - p.to(x.dtype)) * n.to(x.dtype)).sum(-1).reshape(x.shape[:-1])


def surface_normals(sdf: Callable, points: Tensor) -> Tensor:
    """(P, 3) unit outward normals at points (P, 3) near the surface: the normalised gradient of ``sdf``."""
    with torch.enable_grad():
        x = points.detach().clone().float().requires_grad_(True)
        (grad,) = torch.autograd.grad(sdf(x).sum(), x)
    return grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-12)


@dataclass
class _Prior:
    mean: Tensor     # (45,)
    comps: Tensor    # (45, 45) unit rows
    sigma: Tensor    # (45,)
    lower: Tensor    # (45,)
    upper: Tensor    # (45,)


def _prior_for(hand) -> _Prior:
    from .hand.prior import load_grasp_prior

    p = load_grasp_prior(getattr(hand, "side", "right"))
    f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
    return _Prior(f(p.mean), f(p.components), f(np.maximum(p.stddev, 1e-3)), f(p.lower), f(p.upper))


class GraspEnergy:
    """The refinement energy of one object (module docstring), for batches of MANO parameters.

    hand: the hand layer (``params (B, 61) -> out.vertices (B, 778, 3), out.joints``); obj_points (N, 3) and scm
    (N, 5) (1 = touched, the SCM that conditioned the samples); sdf: a callable ``(..., 3) -> (...)`` signed
    distance in metres (an ``SDFGrid``, a :class:`PointPlaneSDF`) or None (no penetration term).
    ``terms(params, pose0)`` -> dict of (B,) energies (weighted by ``config``), ``total`` -> (B,).
    """

    def __init__(self, hand, obj_points, scm, sdf: Optional[Callable] = None, config: RefineConfig = RefineConfig(),
                 pads=None):
        from .tgc import compute_pads

        self.hand = hand
        self.obj = torch.as_tensor(obj_points).float()
        self.scm = torch.as_tensor(scm).float()
        check_shape("obj_points", self.obj, (None, 3), "Pass one object's points (N, 3) in metres.")
        check_shape("scm", self.scm, (self.obj.shape[0], N_FINGERS), "The SCM is (N, 5) on the object points.")
        self.sdf = sdf
        self.config = config
        self.pads = pads if pads is not None else compute_pads(hand)
        self.prior = _prior_for(hand)
        # the SCM's touched pairs (point i, finger f), once: L_TGC over them is tgc.tgc_loss on a binary SCM
        pairs = torch.nonzero(self.scm > 0.5)
        self.pair_points, self.pair_fingers = self.obj[pairs[:, 0]], pairs[:, 1]
        # the touch term: per touching finger the patch centre T_f and the finger's fingertip vertices (padded)
        tips = np.asarray(hand.scm_labels).reshape(-1)
        self.touch_fingers = [f for f in range(N_FINGERS) if bool((self.scm[:, f] > 0.5).any()) and (tips == f).any()]
        centres = []
        for f in self.touch_fingers:
            patch = self.obj[self.scm[:, f] > 0.5]
            centres.append(patch[(patch - patch.mean(0)).norm(dim=-1).argmin()])
        self.touch_targets = torch.stack(centres) if centres else self.obj.new_zeros(0, 3)
        if sdf is not None and config.touch_offset > 0 and len(centres):
            self.touch_targets = self.touch_targets + config.touch_offset * surface_normals(sdf, self.touch_targets)
        width = max([int((tips == f).sum()) for f in self.touch_fingers], default=1)
        ids = torch.zeros(len(self.touch_fingers), width, dtype=torch.long)
        mask = torch.zeros(len(self.touch_fingers), width, dtype=torch.bool)
        for r, f in enumerate(self.touch_fingers):
            v = torch.as_tensor(np.nonzero(tips == f)[0])
            ids[r, :len(v)], mask[r, :len(v)] = v, True
        self.touch_ids, self.touch_mask = ids, mask
        # the cover term: per touching finger its SCM points (padded to the largest patch)
        patches = [self.obj[self.scm[:, f] > 0.5] for f in self.touch_fingers]
        width = max([len(q) for q in patches], default=1)
        self.cover_points = self.obj.new_zeros(len(patches), width, 3)
        self.cover_mask = torch.zeros(len(patches), width, dtype=torch.bool)
        for r, q in enumerate(patches):
            self.cover_points[r, :len(q)], self.cover_mask[r, :len(q)] = q, True
        self.cover_count = max(1.0, float(self.cover_mask.sum()))
        if sdf is not None and config.tgc_offset > 0 and len(pairs) and config.w_tgc > 0:
            self.pair_points = self.pair_points + config.tgc_offset * surface_normals(sdf, self.pair_points)
        # the same targets coordinate-major, as terms_of reads them from the vertices (B, 3, V): torch's sums over a
        # length-3 last axis are several times slower than over a leading one. Padded fingertip entries get a
        # huge squared distance added, so a minimum over a finger's vertices never picks them
        ids = torch.as_tensor(self.pads.ids)
        self._pad_ids, self._pad_w = ids.reshape(-1), torch.as_tensor(self.pads.weights).float()  # (5 K,), (5, K)
        self._pair_points_t = self.pair_points.T.contiguous()                                      # (3, P)
        self._touch_targets_t = self.touch_targets.T.contiguous()[..., None]                       # (3, F', 1)
        self._cover_t = self.cover_points.permute(2, 0, 1).contiguous()[..., None]                 # (3, F', P, 1)
        self._tip_pad = (~self.touch_mask).float() * 1e6                                           # (F', M) m^2

    def terms(self, params: Tensor, pose0: Tensor, pen_scale: float = 1.0,
              tgc_scale: float = 1.0) -> tuple[dict[str, Tensor], Tensor]:
        """Weighted energy terms (each (B,)) of params (B, 61) and the hand vertices (B, 778, 3). "tgc" is
        :func:`clickdiff_lite.tgc.tgc_loss` (paper Eq. 5) over the SCM's touched pairs, computed on those pairs
        only (the SCM thresholded at 0.5)."""
        v = self.hand(params).vertices
        return self.terms_of(params, v, pose0, pen_scale, tgc_scale), v

    def terms_of(self, params: Tensor, v: Tensor, pose0: Tensor, pen_scale: float = 1.0,
                 tgc_scale: float = 1.0) -> dict[str, Tensor]:
        """:meth:`terms` of params (B, 61) whose hand vertices v (B, 778, 3) are already posed (the refinement
        poses them with :class:`~clickdiff_lite.hand.fixed_shape.FixedShapeHand`, the same vertices, faster)."""
        c = self.config
        t: dict[str, Tensor] = {}
        B, dt = v.shape[0], v.dtype
        vt = v.transpose(1, 2)  # (B, 3, V): contiguous when v comes from FixedShapeHand (a view of its layout)
        if c.w_tgc > 0 and len(self.pair_fingers):  # paper Eq. 5, the mean over the touched pairs
            picked = vt.index_select(2, self._pad_ids).reshape(B, 3, *self._pad_w.shape)         # (B, 3, 5, K)
            H = (picked * self._pad_w.to(dt)).sum(-1).index_select(2, self.pair_fingers)        # (B, 3, P) H_f
            diff = self._pair_points_t.to(dt) - H
            d = (diff * diff).sum(1).clamp_min(1e-12).sqrt()                                     # (B, P)
            t["tgc"] = d.mean(1) * (tgc_scale * c.w_tgc / UNIT)
        tip = None  # (B, 3, F', M) the touching fingertips (index_select: its backward is much cheaper than [])
        if len(self.touch_fingers):
            tip = vt.index_select(2, self.touch_ids.reshape(-1)).reshape(B, 3, *self.touch_ids.shape)
        if c.w_touch > 0 and tip is not None:
            diff = tip - self._touch_targets_t.to(dt)
            d = ((diff * diff).sum(1) + self._tip_pad.to(dt)).amin(-1).clamp_min(1e-12).sqrt()  # (B, F')
            t["touch"] = d.mean(1) * (tgc_scale * c.w_touch / UNIT)
        if c.w_cover > 0 and tip is not None:  # every SCM point of finger f near some fingertip-f vertex
            diff = self._cover_t.to(dt) - tip[:, :, :, None, :]                                  # (B, 3, F', P, M)
            d = ((diff * diff).sum(1) + self._tip_pad[:, None].to(dt)).amin(-1)                  # (B, F', P)
            d = torch.relu(d.clamp_min(1e-12).sqrt() - c.cover_tol)
            t["cover"] = (d * self.cover_mask.to(dt)).sum((1, 2)) * (tgc_scale * c.w_cover / UNIT / self.cover_count)
        if (c.w_pen > 0 or c.w_depth > 0) and self.sdf is not None:
            inside = torch.relu(c.pen_margin - self.sdf(v)) * (1.0 / UNIT)  # (B, V) cm
            if c.w_pen > 0:
                t["pen"] = (inside + inside * inside).sum(-1) * (pen_scale * c.w_pen)
            if c.w_depth > 0:  # the deepest vertex: what the penetration depth metric reads
                t["depth"] = inside.amax(-1) * (pen_scale * c.w_depth)
        pose = params[:, HAND_POSE]
        p = self.prior
        if c.w_limit > 0:
            # relu(pose - upper)^2 + relu(lower - pose)^2, as the distance to the clamped pose (the same numbers)
            t["limit"] = c.w_limit * (pose - torch.maximum(torch.minimum(pose, p.upper), p.lower)).pow(2).sum(-1)
        if c.w_prior > 0:
            z = ((pose - p.mean) @ p.comps.T) / p.sigma
            t["prior"] = c.w_prior * (z ** 2).mean(-1)
        if c.w_stay > 0:
            t["stay"] = c.w_stay * ((pose - pose0) ** 2).sum(-1)
        return t

    def total(self, params: Tensor, pose0: Optional[Tensor] = None, vertices: Optional[Tensor] = None) -> Tensor:
        """(B,) total energy of params (B, 61) (``pose0`` None: the stay term is 0); ``vertices`` (B, 778, 3): the
        hand of params when already posed (else posed here)."""
        pose0 = params[:, HAND_POSE] if pose0 is None else pose0
        v = self.hand(params).vertices if vertices is None else vertices
        terms = self.terms_of(params, v, pose0)
        return sum(terms.values()) if terms else params.new_zeros(params.shape[0])


@dataclass
class RefineResult:
    """params (S, 61) refined; energy_before / energy_after (S,) the total energy where the Adam steps start (the
    samples rigidly aligned onto the SCM when ``RefineConfig.align``: what best-of-K ranks; the stay term is 0
    there) and where they end; terms_after: dict of (S,) weighted terms at the end."""

    params: Tensor
    energy_before: Tensor
    energy_after: Tensor
    terms_after: dict


def rigid_align(params: Tensor, energy: "GraspEnergy", posed=None) -> Tensor:
    """Move whole hands rigidly onto the SCM: MANO params (S, 61) -> (S, 61), the finger pose and shape unchanged.

    An ICP on the SCM's own definition (paper Sec. 4.1: a point is touched by finger f when f's fingertip is near
    it): each SCM point of a touching finger f is paired with the nearest vertex of f's fingertip region
    (``HandModel.scm_labels``), and the rotation R and translation s that best map those vertices onto their points
    (Kabsch's SVD solution, least squares, each finger weighted equally whatever its patch's size) move the hand;
    pairing and moving are repeated ``RefineConfig.align_iters`` times. With one or two touching fingers (a rotation
    about their axis is nearly free) only the translation moves. The hand's vertices become ``R v + s``: the global
    orientation becomes ``R R_orient`` and the translation follows from the root joint, about which MANO rotates
    (``transl' = R root + s - (root - transl)``).

    Why: the sampled finger pose is usually plausible while the whole hand sits centimetres and tens of degrees
    off its clicks, which the Adam steps (at most ``lr_orient`` radians a step) undo only slowly. Why pairs of
    points and nearest vertices rather than the TGC pad centroids onto their patches' means (this function until
    2026-12-17): a pad's centroid lies inside the finger, millimetres from where the skin touches, so that fit moved
    even the ground-truth hand, by 25 mm mean joint error (GRAB test, 150 grasps; after the 16 Adam steps its SR IoU
    with itself was 24 %), and every sample with it. This fit leaves a real grasp nearly where it is (6 mm; SR IoU
    33 % after the steps). Measured on the bundled checkpoints' samples (16 Adam steps after it, 2026-12-17):
    GRAB test CDev 17.6 -> 17.2 mm, MPJPE 55.9 -> 53.1 mm, SR IoU 16.5 -> 18.4 %, penetration 1.33 -> 1.15 mm;
    synthetic test 19.7 -> 19.0 mm, 63.3 -> 61.4 mm, 18.7 -> 20.0 %, 1.38 -> 1.31 mm.
    """
    from .hand.rotations import axis_angle_to_matrix, kabsch, matrix_to_axis_angle

    if not len(energy.touch_fingers) or energy.config.align_iters == 0:
        return params
    with torch.no_grad():
        if posed is not None:  # a FixedShapeHand of these shapes: the same vertices; MANO's root is J_0 + transl
            verts = posed(params[:, GLOBAL_ORIENT], params[:, HAND_POSE], params[:, TRANSL])
            root = posed.joints[:, 0] + params[:, TRANSL]
        else:
            out = energy.hand(params)
            verts, root = out.vertices, out.joints[:, 0]                                # (S, V, 3), (S, 3)
        S, dt = params.shape[0], verts.dtype
        Q = energy.cover_points.to(dt)                                                  # (F', P, 3) the SCM points
        mask = energy.cover_mask
        w = (mask.to(dt) / mask.sum(1, keepdim=True).clamp_min(1).to(dt)).reshape(1, -1).expand(S, -1)  # (S, F'P)
        Qf = Q.reshape(1, -1, 3).expand(S, -1, -1)
        R_all = torch.eye(3, dtype=dt).expand(S, 3, 3)
        s_all = verts.new_zeros(S, 3)
        for _ in range(energy.config.align_iters):
            tip = (verts @ R_all.transpose(1, 2) + s_all[:, None])[:, energy.touch_ids]  # (S, F', M, 3)
            d = (Q[None, :, :, None] - tip[:, :, None]).pow(2).sum(-1)                   # (S, F', P, M)
            d = torch.where(energy.touch_mask[None, :, None], d, d.new_full((), float("inf")))
            P = torch.gather(tip, 2, d.argmin(-1)[..., None].expand(-1, -1, -1, 3)).reshape(S, -1, 3)
            if len(energy.touch_fingers) >= 3:
                R, s = kabsch(P, Qf, w)
            else:
                R = torch.eye(3, dtype=dt).expand(S, 3, 3)
                s = (w[..., None] * (Qf - P)).sum(1) / w.sum(1, keepdim=True)
            R_all, s_all = R @ R_all, (R @ s_all[..., None])[..., 0] + s
        out_params = params.clone()
        out_params[:, GLOBAL_ORIENT] = matrix_to_axis_angle(R_all @ axis_angle_to_matrix(params[:, GLOBAL_ORIENT]))
        out_params[:, TRANSL] = (R_all @ root[..., None])[..., 0] + s_all - (root - params[:, TRANSL])
    return out_params


def starting_params(params: Tensor, energy: "GraspEnergy", posed=None) -> Tensor:
    """MANO params (S, 61) as :func:`refine_grasps` starts from them: rigidly aligned onto the SCM
    (:func:`rigid_align`) when ``energy.config.align``, else as given. Best-of-K ranks candidates by the energy of
    these. After the alignment the energy's SDF forgets its cached nearest points (``reset``, a
    :class:`PointPlaneSDF`'s): the hands moved by centimetres. ``posed``: a
    :class:`~clickdiff_lite.hand.fixed_shape.FixedShapeHand` of the params' shapes (the same hands, faster)."""
    if not energy.config.align:
        return params
    out = rigid_align(params, energy, posed)
    reset = getattr(energy.sdf, "reset", None)
    if callable(reset):
        reset()
    return out


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam, fused (one kernel a step instead of about fifteen small operations) where this torch has it."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # an older torch, or a device without the fused kernel
        return torch.optim.Adam(params, lr=lr)


def _pen_scale(c: RefineConfig, step: int) -> float:
    """The penetration weight's factor at ``step``: pen_start -> 1 over the first pen_ramp of the steps, then
    1 -> pen_final at the last step before the settle steps (which keep pen_final)."""
    main = c.steps - c.settle_steps
    knee = max(1.0, c.pen_ramp * main)
    if step <= knee:
        return c.pen_start + (1.0 - c.pen_start) * step / knee
    return 1.0 + (c.pen_final - 1.0) * min(1.0, (step - knee) / max(1.0, main - 1 - knee))


def refine_grasps(params: Tensor, energy: GraspEnergy) -> RefineResult:
    """Refine MANO params (S, 61) (object frame, metres) on ``energy`` for ``energy.config.steps`` Adam steps.

    All S samples are one batch; ``betas`` stay as given. Returns a :class:`RefineResult`. Differentiable inputs
    are detached (this is an optimisation, not a layer); the hand and the SDF must be on ``params``' device.
    """
    check_shape("params", params, (None, N_MANO), "Pass MANO parameters (S, 61).")
    c = energy.config
    p0 = params.detach().float()
    pose0 = p0[:, HAND_POSE]
    betas = p0[:, BETAS]
    from .hand.fixed_shape import FixedShapeHand

    # the shape is fixed: its blend shapes and rest joints once (a hand layer without MANO's buffers: posed whole)
    posed = FixedShapeHand(energy.hand, betas) if hasattr(energy.hand, "mano") else None

    def vertices(x: Tensor) -> Tensor:  # (S, >= 51) [orient | pose | transl | ...] -> (S, V, 3)
        if posed is None:
            return energy.hand(torch.cat([x[:, :TRANSL.stop], betas], dim=1)).vertices
        return posed(x[:, GLOBAL_ORIENT], x[:, HAND_POSE], x[:, TRANSL])

    if c.steps == 0:
        with torch.no_grad():
            before = energy.total(p0, pose0, vertices(p0))
        return RefineResult(p0.clone(), before, before.clone(), {})
    p0 = starting_params(p0, energy, posed)
    main = c.steps - c.settle_steps
    # the energy where the Adam steps start: the first step evaluates it (u = 0, the stay term 0) with the
    # penetration terms weighted by pen_scale(0); read off there (rescaled) rather than evaluated once more
    reuse = main > 0 and _pen_scale(c, 0) > 0
    before = None
    if not reuse:
        with torch.no_grad():
            before = energy.total(p0, pose0, vertices(p0))
    # one Adam over the moved parameters (S, 51) = [orient | pose | transl], as offsets u from the start scaled
    # per column by its group's step size: x = x_0 + lr_group * u. Adam's steps are invariant to the gradient's
    # scale, so a step of size 1 on u is a step of lr_group on x (per-group step sizes, one optimiser tensor)
    moved = p0[:, :TRANSL.stop].clone()  # the rigid fit keeps the finger pose: moved[:, HAND_POSE] is pose0
    scale = torch.cat([torch.full((3,), c.lr_orient), torch.full((45,), c.lr_pose),
                       torch.full((3,), c.lr_transl)]).to(moved)
    u = torch.zeros_like(moved, requires_grad=True)
    opt = _adam([u], 1.0)
    for step in range(c.steps):
        if step == main:  # the settle phase: a fresh optimiser (no momentum toward the SCM points), smaller steps
            opt = _adam([u], c.settle_lr)
        elif step < main:  # cosine decay to 10 % over the main phase
            opt.param_groups[0]["lr"] = 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * step / max(1, main)))
        x = moved + scale * u
        cur = torch.cat([x, betas], dim=1)
        terms = energy.terms_of(cur, vertices(x), pose0, _pen_scale(c, step), c.settle_tgc if step >= main else 1.0)
        total = sum(terms.values())
        if before is None:  # step 0 (reuse): the start's energy, the penetration terms at their full weight
            ps = _pen_scale(c, 0)
            before = sum((v / ps if k in ("pen", "depth") else v) for k, v in terms.items()).detach()
        opt.zero_grad(set_to_none=True)
        total.sum().backward()
        opt.step()
    with torch.no_grad():
        final = torch.cat([moved + scale * u, betas], dim=1)
        terms = energy.terms_of(final, vertices(final), pose0)  # the energy of the config's weights (pen factor 1)
        after = sum(terms.values())
    return RefineResult(final.detach(), before, after.detach(), {k: v.detach() for k, v in terms.items()})


#: Candidates per grasp when grasps are chosen for a person to look at (the demo and the click widget).
CHOOSE_BEST_OF = 4


def choose_kwargs(best_of: int = CHOOSE_BEST_OF) -> dict:
    """The keyword arguments of :meth:`ClickDiff.generate` that choose each grasp among ``best_of`` candidates, every
    one refined with :meth:`RefineConfig.strict` and the lowest-energy ones kept (``rank="refined"``): how the demo
    (``clickdiff_lite.demo.demo_generate_kwargs``) and the click widget (``pipeline.widget_generate_fn``) generate.
    ``best_of=1``: {} (generate's defaults, one refined sample per grasp)."""
    if isinstance(best_of, bool) or not isinstance(best_of, (int, np.integer)) or best_of < 1:
        raise InputError(f"best_of must be a positive int (candidates per grasp), got {best_of!r}.")
    return dict(best_of=int(best_of), refine=RefineConfig.strict(), rank="refined") if best_of > 1 else {}


def select_best_of(energy: Tensor, joints: Tensor, keep: int, min_distance: float = 0.01) -> Tensor:
    """Best-of-K: ``keep`` indices of low-energy grasps that differ from each other.

    energy (M,) and joints (M, 21, 3) metres of M candidates -> (keep,) int64 indices, in increasing energy.
    Greedy: go through the candidates by increasing energy and keep one when its mean joint distance to every
    grasp kept so far is at least ``min_distance`` (m); if fewer than ``keep`` pass, the rest are filled with the
    lowest-energy candidates left out (so near-duplicates are taken only when nothing else is left).
    """
    e = torch.as_tensor(energy).reshape(-1)
    M = e.shape[0]
    if not 1 <= keep <= M:
        raise InputError(f"keep={keep} must be in 1..{M} (the number of candidates).")
    order = e.argsort().tolist()
    J = torch.as_tensor(joints).float().reshape(M, -1, 3)
    kept: list[int] = []
    for i in order:
        if len(kept) == keep:
            break
        if not kept or float((J[kept] - J[i]).norm(dim=-1).mean(-1).min()) >= min_distance:
            kept.append(i)
    for i in order:
        if len(kept) == keep:
            break
        if i not in kept:
            kept.append(i)
    kept.sort(key=lambda i: float(e[i]))
    return torch.tensor(kept, dtype=torch.long)
