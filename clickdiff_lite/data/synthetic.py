"""Synthetic grasps: batched optimisation of the 61 MANO parameters around an object (our stand-in for the paper's training data, Sec. 5: GRAB / ARCTIC).

The workbook's own training data. For each attempt the generator picks an **approach** (a surface point ``s``
with outward normal ``n``, a roll about ``n``, a small tilt), a set of **touching fingers** ``F`` (2 to 5 of
them, the thumb usually among them), **betas** (zero for most hands, small random values for the rest) and a
half-open finger pose drawn from the grasp prior. The hand starts with its palm facing the surface, just
outside the object, and a batch of attempts (default 64) is optimised together with Adam on

    E(theta) =  w_c  E_contact  +  w_p E_pen  +  w_s E_self  +  w_m E_prior  +  w_l E_limit

over the global rotation (axis-angle, 3), the translation (3) and the finger pose, written as coefficients
``c`` of the grasp prior's PCA (``theta_pose = mu + c C``, 24 components: GRAB's poses span 24 dimensions).
With ``phi(x)`` the object SDF (negative inside, :class:`~clickdiff_lite.objects.SDFGrid`, millimetres here),
``P_f`` the pad vertices of finger f (palmar distal and middle segments, :mod:`clickdiff_lite.tgc`) with pad
weights ``w_v`` and ``V`` all 778 hand vertices:

- contact (touching fingers' pads on the surface)::

      E_contact = sum_{f in F} [ softmin_{v in P_f} phi(v) ]^2 + 0.1 [ sum_{v in P_f} w_v relu(phi(v)) ]^2

  ``softmin`` with temperature 1 mm; the second term lays the pad flat rather than touching with its rim;
- palm (power grasps only, ``SynthesisConfig.power_prob``, off by default; issue 12: grasps that hold rather
  than graze): all five fingers are chosen and ``w_palm [ softmin_{v in palm} phi(v) ]^2`` pulls the palm's palmar
  vertices onto the surface too; a power grasp is kept only with a palm vertex within ``palm_tol`` (8 mm: with
  the fingers on the surface as well, the palm of this hand rarely gets closer on a box's flat side);
- penetration (no hand vertex inside the object)::

      E_pen = sum_{v in V} relu(-phi(v)) + relu(-phi(v))^2

- finger self-collision (fingers must not cross through each other): every finger is a chain of spheres
  along its bones (joints, tips and points between them) with radii measured on the hand's own mesh;
  ``E_self = sum_{f < g} sum_{a in f, b in g} relu(r_a + r_b - |x_a - x_b|)^2`` (mm^2);
- pose prior (Mahalanobis distance to the mean grasp, prior fitted on GRAB train+val)::

      E_prior = sum_k (c_k / sigma_k)^2

- joint limits (the prior's per-joint-per-axis ranges ``[l, u]``, shrunk by a 0.02 rad margin)::

      E_limit = sum_j relu(theta_j - u_j)^2 + relu(l_j - theta_j)^2      (rad^2)

The weights ramp: the contact term dominates early (fingers close onto the surface), the penetration weight
grows through the run (the hand settles outside). After the last step the pose is clamped to the joint limits
and every attempt is checked against the **quality bar** with exact point-to-mesh signed distances
(:func:`clickdiff_lite.objects.signed_distance`, not the grid the optimisation used):

- at least 2 fingers with a pad vertex within 2 mm of the surface (``contact_tol``; a pad vertex slightly
  inside counts, penetration is bounded separately),
- deepest penetration of any hand vertex <= 5 mm (``max_penetration``),
- no joint beyond its limit (an optimised pose more than 0.1 rad past a limit is rejected; a smaller excess is
  clamped before the check),
- no finger crossing through another (sphere-chain overlap <= 4 mm, a stricter bar than the issue's),
- finite numbers.

Attempts that miss it are rejected and counted by reason (:class:`SynthesisReport`), never kept.

Betas: 60 % of attempts use betas = 0 (the mean stand-in hand), 40 % draw every beta from N(0, 0.5^2), clipped
to +-1 (roughly +-1 population standard deviation of size, finger length, palm width, ...).

Public API::

    synthesize_grasps(mesh, n, seed, *, hand=None, config=SynthesisConfig(), ...) -> SynthesisResult
    grasp_quality(hand_vertices (B,778,3), mesh, pads, ...) -> dict of per-grasp quality numbers
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from ..constants import BETAS, FINGER_JOINTS, FINGERS, GLOBAL_ORIENT, HAND_POSE, N_FINGERS, N_MANO, TRANSL
from ..errors import InputError
from ..hand.rotations import matrix_to_axis_angle

log = logging.getLogger(__name__)

#: Bump when the generator's output for a given seed changes (stored with every dataset).
SYNTHESIS_VERSION = 1

REJECTION_REASONS = ("contact", "penetration", "joint_limit", "self_collision", "nonfinite")


# ----------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class SynthesisConfig:
    """Knobs of :func:`synthesize_grasps` (units: metres, radians; energies in mm / rad as documented).

    Attributes:
        batch_size: attempts optimised together.
        steps: Adam steps per batch.
        lr_transl, lr_orient, lr_pose: Adam step sizes (m, rad, PCA coefficient units).
        n_components: PCA components of the pose prior that are optimised (the rest stay at the mean).
        finger_count_probs: probability of 2, 3, 4, 5 touching fingers.
        thumb_prob: probability that the thumb is among the touching fingers (always for 5).
        betas_zero_prob: fraction of attempts with betas = 0; the others draw N(0, betas_std^2) clipped to +-1.
        w_contact, w_pen, w_self, w_prior, w_limit: energy weights (w_pen ramps from ``w_pen_start`` to w_pen).
        contact_tol: quality bar, a touching finger has a pad vertex within this of the surface (m).
        min_touching: quality bar, at least this many touching fingers (pad vertex within ``contact_tol``).
        min_scm_fingers: optional extra bar: at least this many fingers touch in the SCM's sense (a fingertip
            vertex, ``HandModel.scm_labels``, within ``scm_tau`` of the surface: the finger has a non-empty SCM
            column). 0 = off; the bundled dataset asks for 3 (:mod:`clickdiff_lite.data.bundle`).
        max_penetration: quality bar, deepest hand vertex inside the object (m).
        max_limit_excess: quality bar, largest joint excess beyond a limit before clamping (rad).
        max_self_overlap: quality bar, finger sphere-chain overlap (m).
        sdf_pitch: target SDF grid pitch (m); the resolution follows, capped by ``sdf_max_resolution``.
        init_tilt_deg: largest tilt of the palm normal away from the surface normal at the start.
        power_prob: fraction of attempts that are **power grasps** (0 = off, the bundled dataset's setting): all
            five fingers touch and the palm is pulled onto the surface too, by ``w_palm * E_palm`` with
            ``E_palm = [softmin_{v in palm} phi(v)]^2`` (mm^2, the palm's palmar vertices, temperature 1 mm); a
            power attempt is kept only if a palm vertex ends within ``palm_tol`` of the surface.
        w_palm, palm_tol: the palm term's weight and the power grasps' quality bar (m).
    """

    batch_size: int = 64
    steps: int = 160
    lr_transl: float = 0.002
    lr_orient: float = 0.03
    lr_pose: float = 0.08
    n_components: int = 24
    finger_count_probs: tuple = (0.04, 0.26, 0.30, 0.40)
    thumb_prob: float = 0.9
    betas_zero_prob: float = 0.6
    betas_std: float = 0.5
    w_contact: float = 1.0
    w_pen: float = 10.0
    w_pen_start: float = 1.0
    w_self: float = 1.0
    w_prior: float = 0.05
    w_limit: float = 1000.0
    limit_margin: float = 0.02
    contact_tol: float = 0.002
    min_touching: int = 2
    min_scm_fingers: int = 0
    scm_tau: float = 0.005
    max_penetration: float = 0.005
    max_limit_excess: float = 0.1
    max_self_overlap: float = 0.004
    sdf_pitch: float = 0.0012
    sdf_max_resolution: int = 224
    init_tilt_deg: float = 25.0
    init_open: tuple = (0.2, 0.7)
    init_depth: tuple = (0.0, 0.02)
    power_prob: float = 0.0
    w_palm: float = 2.0
    palm_tol: float = 0.008

    def __post_init__(self):
        p = np.asarray(self.finger_count_probs, dtype=np.float64)
        if p.shape != (4,) or (p < 0).any() or not np.isclose(p.sum(), 1.0):
            raise InputError(f"finger_count_probs must be 4 probabilities (2, 3, 4, 5 fingers) summing to 1, "
                             f"got {self.finger_count_probs}.")
        if self.batch_size < 1 or self.steps < 0:
            raise InputError(f"batch_size must be >= 1 and steps >= 0, got {self.batch_size}, {self.steps}.")
        if not 0 <= self.min_scm_fingers <= 5:
            raise InputError(f"min_scm_fingers must be in 0..5, got {self.min_scm_fingers}.")
        if not 2 <= self.min_touching <= 5:
            raise InputError(f"min_touching must be in 2..5 (touching fingers a kept grasp needs), got {self.min_touching}.")
        if not 0.0 <= self.power_prob <= 1.0:
            raise InputError(f"power_prob must be a probability in [0, 1] (0 = fingertip grasps only), got {self.power_prob}.")
        if not 1 <= self.n_components <= 45:
            raise InputError(f"n_components must be in 1..45, got {self.n_components}.")


# ----------------------------------------------------------------------------------------------- results
@dataclass
class SynthesisReport:
    """What one :func:`synthesize_grasps` call did.

    ``attempted`` attempts were optimised, ``kept`` passed the quality bar and were returned, ``surplus`` passed but
    were not needed (the last batch overshoots ``n``); ``rejected`` counts the others by their first failed
    criterion (order of :data:`REJECTION_REASONS`). ``seconds`` is wall time, ``grasps_per_s`` = kept / seconds.
    """

    object_name: str
    attempted: int = 0
    kept: int = 0
    surplus: int = 0
    rejected: dict = field(default_factory=lambda: {r: 0 for r in REJECTION_REASONS})
    seconds: float = 0.0
    batches: int = 0

    @property
    def passed(self) -> int:
        return self.kept + self.surplus

    @property
    def acceptance_rate(self) -> float:
        """Fraction of attempts that passed the quality bar."""
        return self.passed / self.attempted if self.attempted else float("nan")

    @property
    def grasps_per_s(self) -> float:
        return self.kept / self.seconds if self.seconds > 0 else float("nan")

    def merge(self, other: "SynthesisReport") -> "SynthesisReport":
        out = SynthesisReport(self.object_name if self.object_name == other.object_name else "several")
        out.attempted = self.attempted + other.attempted
        out.kept = self.kept + other.kept
        out.surplus = self.surplus + other.surplus
        out.rejected = {r: self.rejected.get(r, 0) + other.rejected.get(r, 0) for r in REJECTION_REASONS}
        out.seconds = self.seconds + other.seconds
        out.batches = self.batches + other.batches
        return out

    def as_dict(self) -> dict:
        return {"object": self.object_name, "attempted": self.attempted, "kept": self.kept, "surplus": self.surplus,
                "acceptance_rate": self.acceptance_rate, "rejected": dict(self.rejected), "seconds": self.seconds,
                "grasps_per_s": self.grasps_per_s, "batches": self.batches}

    def __str__(self) -> str:
        rej = ", ".join(f"{k} {v}" for k, v in self.rejected.items() if v)
        return (f"{self.object_name}: {self.kept} kept of {self.attempted} attempts "
                f"(acceptance {self.acceptance_rate:.1%}; rejected: {rej or 'none'}) in {self.seconds:.1f} s, "
                f"{self.grasps_per_s:.2f} grasps/s")


@dataclass
class SynthesisResult:
    """Kept grasps of one object (K of them) and the report.

    Attributes:
        params: (K, 61) float32 MANO parameters in the object frame (metres, radians).
        chosen: (K, 5) bool, the fingers the optimisation asked to touch.
        touching: (K, 5) bool, fingers with a pad vertex within ``contact_tol`` of the surface (exact distance).
        finger_distance_mm: (K, 5) float32, nearest pad vertex to the surface per finger (mm, negative inside).
        penetration_mm: (K,) float32, deepest hand vertex inside the object (mm, 0 if none).
        self_overlap_mm: (K,) float32, largest finger sphere-chain overlap (mm).
        attempt: (K,) int64, index of the attempt (seeded: batch b, slot i -> b * batch_size + i).
        report: :class:`SynthesisReport`.
        scm_touching: (K, 5) bool, fingers whose fingertip region (``scm_labels``) is within ``scm_tau`` of the
            surface (the fingers with a non-empty SCM column).
    """

    params: np.ndarray
    chosen: np.ndarray
    touching: np.ndarray
    finger_distance_mm: np.ndarray
    penetration_mm: np.ndarray
    self_overlap_mm: np.ndarray
    attempt: np.ndarray
    report: SynthesisReport
    trace: list | None = None
    scm_touching: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.params)


# ------------------------------------------------------------------------------------------ hand set-up
@dataclass
class _HandKit:
    """Everything the optimisation needs from the hand, precomputed once per hand model."""

    hand: Any
    pads_ids: torch.Tensor        # (5, K)
    pads_w: torch.Tensor          # (5, K)
    pad_mask: torch.Tensor        # (5, K) bool, real entries
    mean: torch.Tensor            # (45,)
    comps: torch.Tensor           # (k, 45)
    sigma: torch.Tensor           # (k,)
    lower: torch.Tensor           # (45,)
    upper: torch.Tensor           # (45,)
    chain_a: torch.Tensor         # (S,) joint index of the segment start per sphere
    chain_b: torch.Tensor         # (S,) joint index of the segment end
    chain_t: torch.Tensor         # (S,) interpolation parameter
    chain_r: torch.Tensor         # (S,) radius (m)
    chain_f: torch.Tensor         # (S,) finger id
    palm_ids: list                # joints whose mean is the palm centre
    palmar_ids: torch.Tensor      # (P,) the palm's vertices on its palmar side (the power grasps' E_palm)


def _segment_points(f: int):
    """Joint pairs (a, b) and parameters t of the spheres along finger f's bones (MCP..tip)."""
    chain = list(FINGER_JOINTS[f]) + [16 + f]
    out = []
    for k in range(len(chain) - 1):
        ts = (0.0, 0.5) if k < len(chain) - 2 else (0.0, 0.5, 1.0)
        if k == 0:
            ts = (0.5,) if f else (0.5,)  # skip the MCP itself: neighbouring knuckles may touch
        for t in ts:
            out.append((chain[k], chain[k + 1], t))
    return out


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _hand_kit(hand, n_components: int) -> _HandKit:
    key = (id(hand), n_components)
    kit = _KIT_CACHE.get(key)
    if kit is not None and kit.hand is hand:
        return kit
    from ..hand.prior import load_grasp_prior
    from ..tgc import compute_pads

    pads = compute_pads(hand)
    prior = load_grasp_prior(getattr(hand, "side", "right"))
    V = np.asarray(hand.rest_vertices)
    J = np.asarray(hand.rest_joints)
    fl = np.asarray(hand.finger_labels)
    sl = np.asarray(hand.segment_labels)
    a_list, b_list, t_list, r_list, f_list = [], [], [], [], []
    for f in range(N_FINGERS):
        chain = list(FINGER_JOINTS[f]) + [16 + f]
        for a, b, t in _segment_points(f):
            seg = chain.index(a)
            ids = np.nonzero((fl == f) & (sl == seg))[0] if seg < 3 else np.nonzero(fl == f)[0]
            if len(ids) == 0:
                ids = np.nonzero(fl == f)[0]
            r = float(np.median(_point_segment_distance(V[ids], J[a], J[b])))
            a_list.append(a)
            b_list.append(b)
            t_list.append(t)
            r_list.append(0.8 * r)  # the skin squashes: a little overlap is no crossing
            f_list.append(f)
    k = int(n_components)
    kit = _HandKit(
        hand=hand,
        pads_ids=pads.ids.clone(),
        pads_w=pads.weights.clone(),
        pad_mask=pads.weights > 0,
        mean=torch.as_tensor(prior.mean, dtype=torch.float32),
        comps=torch.as_tensor(prior.components[:k], dtype=torch.float32),
        sigma=torch.as_tensor(np.maximum(prior.stddev[:k], 1e-3), dtype=torch.float32),
        lower=torch.as_tensor(prior.lower, dtype=torch.float32),
        upper=torch.as_tensor(prior.upper, dtype=torch.float32),
        chain_a=torch.tensor(a_list), chain_b=torch.tensor(b_list), chain_t=torch.tensor(t_list, dtype=torch.float32),
        chain_r=torch.tensor(r_list, dtype=torch.float32), chain_f=torch.tensor(f_list),
        palm_ids=[0] + [FINGER_JOINTS[f][0] for f in range(1, 5)],
        palmar_ids=torch.as_tensor(_palmar_vertices(V, J, fl)),
    )
    _KIT_CACHE[key] = kit
    return kit


_KIT_CACHE: dict = {}


def _palmar_vertices(V: np.ndarray, J: np.ndarray, finger_labels: np.ndarray) -> np.ndarray:
    """Ids of the rest hand's palm vertices (no finger label) on the palmar side: more than 3 mm in front of
    the plane through the wrist and the index and pinky MCPs (:func:`clickdiff_lite.hand.parts.palm_normal`) and
    beyond the wrist's first 2 cm."""
    from ..hand.parts import palm_normal

    wrist, n = J[0], palm_normal(J)
    along = J[4] - wrist
    along /= np.linalg.norm(along)
    ids = np.nonzero((finger_labels < 0) & ((V - wrist) @ n > 0.003) & ((V - wrist) @ along > 0.02))[0]
    return ids if len(ids) else np.nonzero(finger_labels < 0)[0]


def _sphere_chain(kit: _HandKit, joints: torch.Tensor) -> torch.Tensor:
    """(B, S, 3) sphere centres along the finger bones."""
    a, b = joints[:, kit.chain_a], joints[:, kit.chain_b]
    return a + kit.chain_t[None, :, None] * (b - a)


def self_overlap(kit: _HandKit, joints: torch.Tensor) -> torch.Tensor:
    """(B, S, S) overlap (m) ``relu(r_a + r_b - |x_a - x_b|)`` of spheres on different fingers (0 elsewhere)."""
    x = _sphere_chain(kit, joints)
    d = torch.cdist(x, x)
    rr = kit.chain_r[:, None] + kit.chain_r[None, :]
    diff = kit.chain_f[:, None] != kit.chain_f[None, :]
    return torch.relu(rr[None] - d) * diff[None]


# ------------------------------------------------------------------------------------------------ helpers
def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _frame_from(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) whose columns are an orthonormal frame with first axis a, second ~b."""
    e1 = _unit(a)
    e2 = _unit(b - (b * e1).sum(-1, keepdim=True) * e1)
    e3 = torch.cross(e1, e2, dim=-1)
    return torch.stack([e1, e2, e3], dim=-1)


def _batch_seed(seed: int, batch: int) -> int:
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(batch), SYNTHESIS_VERSION]).generate_state(1)[0])


def _choose_fingers(g: torch.Generator, B: int, cfg: SynthesisConfig) -> torch.Tensor:
    """(B, 5) bool touching-finger sets: 2..5 fingers, the thumb usually first, the others adjacent."""
    probs = torch.tensor(cfg.finger_count_probs, dtype=torch.float64)
    counts = torch.multinomial(probs, B, replacement=True, generator=g) + 2
    thumb = torch.rand(B, generator=g) < cfg.thumb_prob
    start = torch.rand(B, generator=g)
    out = torch.zeros(B, N_FINGERS, dtype=torch.bool)
    for i in range(B):
        k = int(counts[i])
        if k == 5:
            out[i] = True
            continue
        if thumb[i]:
            out[i, 0] = True
            rest = k - 1
            # mostly index-first (tripod, quadpod), sometimes shifted by one finger
            s = 1 if start[i] < 0.8 else min(2, 5 - rest)
        else:
            rest = k
            s = 1 + int(start[i] * (5 - rest))
        out[i, s:s + rest] = True
    return out


# ----------------------------------------------------------------------------------------- quality check
def grasp_quality(hand_vertices, mesh, pads_ids, pads_w=None, *, sdf=None, near: float = 0.006,
                  region_labels=None, palm_ids=None) -> dict:
    """Exact quality numbers of grasps of one object.

    Args:
        hand_vertices: (B, 778, 3) metres, object frame.
        mesh: the object's ``trimesh.Trimesh`` (exact signed distance, :func:`objects.signed_distance`).
        pads_ids: (5, K) pad vertex ids (``tgc.FingerPads.ids``); pads_w (5, K) weights (0 = padding).
        sdf: optional grid; vertices whose grid value exceeds ``near`` keep the grid value (they are far from
            the surface either way), the rest get the exact distance.
        region_labels: optional (778,) finger id per vertex (-1 = none), e.g. ``HandModel.scm_labels``.
        palm_ids: optional (P,) vertex ids (the power grasps' palmar palm vertices).
    Returns:
        dict of numpy arrays: ``finger_distance`` (B, 5) m, nearest pad vertex to the surface per finger (negative
        inside); ``penetration`` (B,) m, deepest vertex inside (>= 0); with ``region_labels`` also
        ``region_distance`` (B, 5) m, the smallest signed distance of finger f's labelled vertices (a finger
        "touches" in the SCM's sense when this is <= tau: some fingertip vertex is within tau of the surface);
        with ``palm_ids`` also ``palm_distance`` (B,) m, the smallest signed distance of those vertices.
    """
    from ..objects import signed_distance

    v = torch.as_tensor(hand_vertices).detach().double().cpu()
    B, V, _ = v.shape
    flat = v.reshape(-1, 3).numpy()
    if sdf is not None:
        with torch.no_grad():
            coarse = sdf.query(v.reshape(-1, 3).to(sdf.device).to(sdf.values.dtype)).double().cpu().numpy()
        exact = coarse.copy()
        idx = np.nonzero(coarse < near)[0]
    else:
        exact = np.full(len(flat), np.inf)
        idx = np.arange(len(flat))
    if len(idx):
        exact[idx] = signed_distance(mesh, flat[idx])
    d = torch.as_tensor(exact.reshape(B, V))
    ids = torch.as_tensor(pads_ids)
    mask = torch.ones_like(ids, dtype=torch.bool) if pads_w is None else torch.as_tensor(pads_w) > 0
    pad_d = d[:, ids]  # (B, 5, K)
    pad_d = torch.where(mask[None], pad_d, torch.full_like(pad_d, float("inf")))
    out = {"finger_distance": pad_d.amin(-1).numpy(), "penetration": (-d.amin(1)).clamp_min(0).numpy()}
    if palm_ids is not None:
        out["palm_distance"] = d[:, torch.as_tensor(palm_ids)].amin(1).numpy()
    if region_labels is not None:
        lab = torch.as_tensor(np.asarray(region_labels))
        out["region_distance"] = torch.stack(
            [d[:, lab == f].amin(1) if bool((lab == f).any()) else torch.full((B,), float("inf"), dtype=d.dtype)
             for f in range(N_FINGERS)], 1).numpy()
    return out


# --------------------------------------------------------------------------------------------- generator
def _sdf_for(mesh, cfg: SynthesisConfig):
    from ..objects import sdf_grid

    ext = float(np.max(mesh.extents)) + 2 * 0.025
    res = int(min(cfg.sdf_max_resolution, max(96, math.ceil(ext / cfg.sdf_pitch) + 1)))
    return sdf_grid(mesh, resolution=res)


def _initial_state(kit: _HandKit, pts: torch.Tensor, nrm: torch.Tensor, g: torch.Generator, B: int,
                   cfg: SynthesisConfig, sdf) -> dict:
    """Seeded start of B attempts: approach, fingers, betas, pose; the hand is backed off until outside."""
    hand = kit.hand
    k = kit.comps.shape[0]
    idx = torch.randint(0, pts.shape[0], (B,), generator=g)
    s, n = pts[idx], _unit(nrm[idx])
    chosen = _choose_fingers(g, B, cfg)
    # power grasps (cfg.power_prob; drawn only when on, so the fingertip-only stream of draws is unchanged)
    power = (torch.rand(B, generator=g) < cfg.power_prob) if cfg.power_prob > 0 else torch.zeros(B, dtype=torch.bool)
    chosen[power] = True
    betas = torch.zeros(B, 10)
    rnd = torch.rand(B, generator=g) >= cfg.betas_zero_prob
    betas[rnd] = (cfg.betas_std * torch.randn(int(rnd.sum()), 10, generator=g)).clamp(-1.0, 1.0)
    # finger pose: a prior sample, opened toward the flat hand by a random factor
    c = 0.6 * torch.randn(B, k, generator=g) * kit.sigma
    lo, hi = cfg.init_open
    openf = lo + (hi - lo) * torch.rand(B, 1, generator=g)
    pose = kit.mean + c @ kit.comps
    pose = pose * (1 - openf)
    c0 = ((pose - kit.mean) @ kit.comps.T)
    params = torch.zeros(B, N_MANO)
    params[:, HAND_POSE] = kit.mean + c0 @ kit.comps
    params[:, BETAS] = betas
    with torch.no_grad():
        out = hand(params)
    J = out.joints
    palm = J[:, kit.palm_ids].mean(1)
    tips = J[:, 16:21]
    centre = torch.cat([tips, palm[:, None]], 1).mean(1)
    palmar = centre - palm
    along = J[:, 4] - J[:, 0]  # wrist -> middle MCP
    # hand frame (palmar, along) -> world frame (-n tilted, random direction perpendicular to n)
    tilt = math.radians(cfg.init_tilt_deg) * torch.rand(B, 1, generator=g).sqrt()
    helper = torch.randn(B, 3, generator=g)
    perp = _unit(helper - (helper * n).sum(-1, keepdim=True) * n)
    target = _unit(-n * torch.cos(tilt) + perp * torch.sin(tilt))
    roll = torch.randn(B, 3, generator=g)
    Rh = _frame_from(palmar, along)          # columns: palmar, along, third (hand frame)
    Rw = _frame_from(target, roll)           # columns in world frame
    R = Rw @ Rh.transpose(1, 2)
    j0 = J[:, 0]
    depth = cfg.init_depth[0] + (cfg.init_depth[1] - cfg.init_depth[0]) * torch.rand(B, 1, generator=g)
    # grasp centre at s - n * depth: w = R (q - j0) + j0 + t
    want = s - n * depth
    t = want - ((centre - j0)[:, None, :] @ R.transpose(1, 2))[:, 0] - j0
    params[:, GLOBAL_ORIENT] = matrix_to_axis_angle(R)
    params[:, TRANSL] = t
    # back off along n until no vertex is deeper than 1 mm (vectorised over candidate offsets)
    with torch.no_grad():
        v = hand(params).vertices
        offsets = torch.tensor([0.0, 0.004, 0.008, 0.012, 0.018, 0.025, 0.035, 0.05, 0.07, 0.1])
        pen = []
        for o in offsets:
            q = v + (n * o)[:, None, :]
            pen.append((-sdf.query(q)).amax(1))
        pen = torch.stack(pen, 1)  # (B, O)
        ok = pen <= 0.001
        first = torch.where(ok.any(1), ok.float().argmax(1), torch.full((B,), len(offsets) - 1))
        params[:, TRANSL] = t + n * offsets[first][:, None]
    return {"params": params, "chosen": chosen, "coeffs": c0, "approach": n, "surface_point": s, "power": power}


def _softmin(x: torch.Tensor, tau: float, mask: torch.Tensor) -> torch.Tensor:
    """Soft minimum over the last axis, ``-tau log mean exp(-x / tau)`` (>= the minimum, so driving it to 0
    brings the nearest entry to or below 0); entries where ``mask`` is False are ignored."""
    x = torch.where(mask, x, torch.full_like(x, 1e6))
    count = mask.sum(-1).clamp_min(1).to(x.dtype)
    return -tau * (torch.logsumexp(-x / tau, dim=-1) - torch.log(count))


def _energies(kit: _HandKit, sdf, params: torch.Tensor, coeffs: torch.Tensor, chosen: torch.Tensor,
              w_pen: float, cfg: SynthesisConfig, power: torch.Tensor | None = None):
    """Per-attempt energy terms (B,) and the hand output; ``power`` (B,) bool: the attempts with E_palm."""
    out = kit.hand(params)
    v, j = out.vertices, out.joints
    B = v.shape[0]
    phi = sdf.query(v) * 1000.0  # (B, 778) mm
    pad_phi = phi[:, kit.pads_ids]  # (B, 5, K)
    mask = kit.pad_mask[None].expand(B, -1, -1)
    near = _softmin(pad_phi, 1.0, mask)  # (B, 5) mm
    flat = (kit.pads_w[None] * torch.relu(pad_phi)).sum(-1)
    e_contact = ((near ** 2 + 0.1 * flat ** 2) * chosen).sum(-1)
    inside = torch.relu(-phi)
    e_pen = (inside + inside ** 2).sum(-1)
    ov = self_overlap(kit, j) * 1000.0
    e_self = (ov ** 2).sum((1, 2)) / 2
    e_prior = ((coeffs / kit.sigma) ** 2).sum(-1)
    pose = params[:, HAND_POSE]
    lo, hi = kit.lower + cfg.limit_margin, kit.upper - cfg.limit_margin
    e_limit = (torch.relu(pose - hi) ** 2 + torch.relu(lo - pose) ** 2).sum(-1)
    total = (cfg.w_contact * e_contact + w_pen * e_pen + cfg.w_self * e_self + cfg.w_prior * e_prior
             + cfg.w_limit * e_limit)
    terms = {"contact": e_contact, "pen": e_pen, "self": e_self, "prior": e_prior, "limit": e_limit}
    if power is not None and bool(power.any()):
        palm_phi = phi[:, kit.palmar_ids]
        e_palm = _softmin(palm_phi, 1.0, torch.ones_like(palm_phi, dtype=torch.bool)) ** 2 * power
        total = total + cfg.w_palm * e_palm
        terms["palm"] = e_palm
    return total, terms, out


def _optimise(kit: _HandKit, sdf, init: dict, cfg: SynthesisConfig, trace_every: int = 0):
    """Run Adam on a batch; returns final params (B, 61) and an optional trace of params."""
    p0 = init["params"]
    orient = p0[:, GLOBAL_ORIENT].clone().requires_grad_(True)
    transl = p0[:, TRANSL].clone().requires_grad_(True)
    coeffs = init["coeffs"].clone().requires_grad_(True)
    betas = p0[:, BETAS].clone()
    chosen = init["chosen"].float()
    opt = torch.optim.Adam([
        {"params": [transl], "lr": cfg.lr_transl},
        {"params": [orient], "lr": cfg.lr_orient},
        {"params": [coeffs], "lr": cfg.lr_pose},
    ])
    # cosine decay of every group's step size to 5 % of its own start (a factor: CosineAnnealingLR's eta_min
    # is an absolute rate and would *raise* the small translation rate at the end)
    T = max(cfg.steps, 1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(k, T) / T)))
    trace = []

    def assemble():
        pose = kit.mean + coeffs @ kit.comps
        return torch.cat([orient, pose, transl, betas], dim=1)

    for step in range(cfg.steps):
        frac = step / max(cfg.steps - 1, 1)
        w_pen = cfg.w_pen_start + (cfg.w_pen - cfg.w_pen_start) * min(1.0, 1.5 * frac)
        params = assemble()
        total, terms, _ = _energies(kit, sdf, params, coeffs, init["chosen"].float(), w_pen, cfg, init.get("power"))
        if trace_every and step % trace_every == 0:
            trace.append((step, params.detach().clone(), {k: v.detach().clone() for k, v in terms.items()}))
        opt.zero_grad(set_to_none=True)
        total.sum().backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        params = assemble()
    del chosen
    return params.detach(), trace


def synthesize_grasps(mesh, n: int, seed: int = 0, *, hand=None, config: SynthesisConfig | None = None,
                      max_attempts: int | None = None, object_name: str | None = None, progress: bool | None = None,
                      trace_every: int = 0, **overrides) -> SynthesisResult:
    """Synthesise ``n`` grasps of ``mesh`` that pass the quality bar (module docstring).

    Args:
        mesh: a ``trimesh.Trimesh`` in its object frame (metres; library objects are centred on their centroid)
            or a library object name.
        n: number of grasps wanted (>= 1).
        seed: everything random derives from it (batch b uses a generator seeded from (seed, b)); the same seed,
            config and hand give the same grasps.
        hand: a :class:`~clickdiff_lite.hand.HandModel` (default ``load_hand()``).
        config: :class:`SynthesisConfig`; keyword ``overrides`` replace its fields (e.g. ``steps=60``).
        max_attempts: stop after this many attempts even if fewer than ``n`` passed (default ``6 n + batch``).
        trace_every: keep the parameters of the first batch every this many steps (``result.trace``, for plots).
    Returns:
        :class:`SynthesisResult` with at most ``n`` grasps (fewer only when ``max_attempts`` ran out: check
        ``len(result)`` and ``result.report``).
    """
    from ..objects import load_object, sample_points

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"n must be a positive int (grasps wanted), got {n!r}.")
    cfg = replace(config or SynthesisConfig(), **overrides) if overrides else (config or SynthesisConfig())
    if isinstance(mesh, str):
        object_name = object_name or mesh
        mesh = load_object(mesh)
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise InputError(f"mesh must be a trimesh.Trimesh with faces or a library object name, got {type(mesh).__name__}.")
    name = object_name or str(getattr(mesh, "metadata", {}).get("name", "object"))
    if hand is None:
        from ..hand import load_hand

        hand = load_hand()
    kit = _hand_kit(hand, cfg.n_components)
    sdf = _sdf_for(mesh, cfg)
    pts, nrm = sample_points(mesh, 4096, seed=int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 7]).generate_state(1)[0]) % (2**31))
    pts, nrm = torch.as_tensor(pts), torch.as_tensor(nrm)
    max_attempts = int(max_attempts) if max_attempts is not None else 6 * int(n) + cfg.batch_size
    report = SynthesisReport(name)
    kept: dict[str, list] = {k: [] for k in ("params", "chosen", "touching", "scm", "fd", "pen", "self", "attempt")}
    trace = None
    t0 = time.perf_counter()
    from tqdm.auto import tqdm

    bar = tqdm(total=int(n), desc=f"grasps of {name}", unit="grasp", leave=False,
               disable=(None if progress is None else not progress))
    b = 0
    n_kept = 0
    while n_kept < n and report.attempted < max_attempts:
        B = min(cfg.batch_size, max_attempts - report.attempted)
        g = torch.Generator().manual_seed(_batch_seed(seed, b))
        init = _initial_state(kit, pts, nrm, g, B, cfg, sdf)
        params, tr = _optimise(kit, sdf, init, cfg, trace_every if (trace_every and b == 0) else 0)
        if b == 0 and trace_every:
            trace = [(s, p, t) for s, p, t in tr] + [(cfg.steps, params.clone(), None)]
            trace = {"steps": trace, "init": init}
        verdict = _judge(kit, sdf, mesh, params, cfg, init["power"].numpy())
        report.attempted += B
        report.batches += 1
        for i in range(B):
            reason = verdict["reason"][i]
            if reason is not None:
                report.rejected[reason] += 1
                continue
            if n_kept >= n:
                report.surplus += 1
                continue
            n_kept += 1
            kept["params"].append(verdict["params"][i])
            kept["chosen"].append(init["chosen"][i].numpy())
            kept["touching"].append(verdict["touching"][i])
            kept["scm"].append(verdict["scm_touching"][i])
            kept["fd"].append(verdict["finger_distance"][i] * 1000.0)
            kept["pen"].append(verdict["penetration"][i] * 1000.0)
            kept["self"].append(verdict["self_overlap"][i] * 1000.0)
            kept["attempt"].append(b * cfg.batch_size + i)
        bar.update(min(n_kept, n) - bar.n)
        b += 1
    bar.close()
    report.kept = n_kept
    report.seconds = time.perf_counter() - t0

    def stack(key, shape, dtype):
        return np.stack(kept[key]).astype(dtype) if kept[key] else np.zeros((0,) + shape, dtype)

    return SynthesisResult(
        params=stack("params", (N_MANO,), np.float32), chosen=stack("chosen", (5,), bool),
        touching=stack("touching", (5,), bool), finger_distance_mm=stack("fd", (5,), np.float32),
        penetration_mm=np.asarray(kept["pen"], np.float32), self_overlap_mm=np.asarray(kept["self"], np.float32),
        attempt=np.asarray(kept["attempt"], np.int64), report=report, trace=trace,
        scm_touching=stack("scm", (5,), bool),
    )


def _judge(kit: _HandKit, sdf, mesh, params: torch.Tensor, cfg: SynthesisConfig, power=None) -> dict:
    """Clamp poses to the joint limits and check the quality bar with exact distances; reason per attempt
    (``power`` (B,) bool: attempts that also need the palm within ``cfg.palm_tol`` of the surface)."""
    pose = params[:, HAND_POSE]
    excess = torch.maximum(pose - kit.upper, kit.lower - pose).amax(-1).clamp_min(0).numpy()
    final = params.clone()
    final[:, HAND_POSE] = torch.maximum(torch.minimum(pose, kit.upper), kit.lower)
    finite = torch.isfinite(final).all(-1).numpy()
    safe = torch.where(torch.isfinite(final), final, torch.zeros_like(final))
    with torch.no_grad():
        out = kit.hand(safe)
        ov = self_overlap(kit, out.joints).amax((1, 2)).numpy()
    power = np.zeros(len(final), dtype=bool) if power is None else np.asarray(power, dtype=bool)
    q = grasp_quality(out.vertices, mesh, kit.pads_ids, kit.pads_w, sdf=sdf,
                      region_labels=np.asarray(kit.hand.scm_labels), palm_ids=kit.palmar_ids if power.any() else None)
    touching = q["finger_distance"] <= cfg.contact_tol
    scm_touching = q["region_distance"] <= cfg.scm_tau
    palm_off = power & (q["palm_distance"] > cfg.palm_tol) if power.any() else power
    reasons = []
    for i in range(len(final)):
        if not finite[i]:
            reasons.append("nonfinite")
        elif touching[i].sum() < cfg.min_touching or scm_touching[i].sum() < cfg.min_scm_fingers or palm_off[i]:
            reasons.append("contact")
        elif q["penetration"][i] > cfg.max_penetration:
            reasons.append("penetration")
        elif excess[i] > cfg.max_limit_excess:
            reasons.append("joint_limit")
        elif ov[i] > cfg.max_self_overlap:
            reasons.append("self_collision")
        else:
            reasons.append(None)
    return {"params": final.numpy(), "reason": reasons, "touching": touching, "scm_touching": scm_touching,
            "finger_distance": q["finger_distance"], "penetration": q["penetration"], "self_overlap": ov}


def touching_fingers_text(mask) -> str:
    """'thumb+index+middle' for a (5,) bool mask."""
    return "+".join(FINGERS[f] for f in range(N_FINGERS) if mask[f]) or "none"
