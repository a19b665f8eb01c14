"""The grasp pose prior: statistics of real human finger poses while grasping.

Where the numbers come from: the 988 train + val frames of the GRAB subset the official ClickDiff release ships
(GrabNet format, ``../shared/data/grab_subset/{train,val}/grabnet_*.npz``, key ``fpose_rhand_rotmat``
(S, 15, 3, 3), standard ``R = exp(axis-angle)``), converted to the 45-d axis-angle finger pose of MANO
(``flat_hand_mean=True``: zero = flat hand; joint order index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3).
The 178 test frames (the 6 unseen objects) are never read here.

Fitted statistics (right hand, radians), committed as ``hand/assets/grasp_prior.npz`` because a fresh clone has no
``../shared``:

- ``mean`` (45,), ``components`` (45, 45) PCA basis, one unit row per component, by decreasing variance;
  ``stddev`` (45,) the standard deviation along each component;
- ``lower``/``upper`` (45,) per-joint-per-axis limits: the 1st/99th percentiles widened by 10 % of their span on
  each side, then extended to include 0 (the flat rest pose).

The stand-in hand uses ``components``/``mean`` as its ``hands_components``/``hands_mean`` (mirrored for the left
hand). Regenerate with ``python -m clickdiff_lite.data.grasp_prior [GRAB_ROOT]`` (it reads GRAB, a layer above).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import DataError, InputError
from .rotations import mirror_axis_angle

PRIOR_PATH = Path(__file__).resolve().parent / "assets" / "grasp_prior.npz"
FIT_SPLITS = ("train", "val")
#: Per-joint ranges of the prior: these percentiles of the fitted poses, widened by this share of their span.
LO_PCT, HI_PCT, WIDEN = 1.0, 99.0, 0.10


@dataclass(frozen=True)
class GraspPrior:
    """Finger-pose statistics (45-d axis-angle, radians) for one hand side.

    Attributes:
        mean: (45,) mean pose.  components: (45, 45) unit PCA rows.  stddev: (45,) std along each row.
        lower, upper: (45,) joint limits.  n_frames: frames fitted.  side: 'right' | 'left'.  source: provenance.
    """

    mean: np.ndarray
    components: np.ndarray
    stddev: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n_frames: int
    side: str = "right"
    source: str = ""

    def mirrored(self) -> "GraspPrior":
        """The same statistics for the other hand (axis-angle mirrored through x = 0, see ``mirror_axis_angle``)."""
        lo, hi = mirror_axis_angle(self.lower), mirror_axis_angle(self.upper)
        return replace(
            self,
            mean=mirror_axis_angle(self.mean),
            components=mirror_axis_angle(self.components),
            lower=np.minimum(lo, hi),
            upper=np.maximum(lo, hi),
            side="left" if self.side == "right" else "right",
        )

    def to_coeffs(self, pose) -> np.ndarray:
        """Finger poses (..., 45) -> PCA coefficients (..., 45)."""
        return (np.asarray(pose, dtype=np.float64) - self.mean) @ self.components.T

    def from_coeffs(self, coeffs) -> np.ndarray:
        """PCA coefficients (..., k), k <= 45 -> finger poses (..., 45)."""
        c = np.asarray(coeffs, dtype=np.float64)
        return self.mean + c @ self.components[: c.shape[-1]]


def fit_grasp_prior(poses, source: str = "") -> GraspPrior:
    """Fit mean, PCA and joint limits to finger poses ``(S, 45)`` (axis-angle, radians, right hand)."""
    X = np.asarray(poses, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 45 or X.shape[0] < 2:
        raise InputError(f"poses must have shape (S>=2, 45), got {X.shape}.")
    mean = X.mean(0)
    _, s, vt = np.linalg.svd(X - mean, full_matrices=True)
    sv = np.zeros(45)
    sv[: len(s)] = s
    # a deterministic sign: the largest-magnitude entry of every component is positive
    signs = np.sign(vt[np.arange(45), np.abs(vt).argmax(1)])
    vt = vt * signs[:, None]
    lo, hi = np.percentile(X, [LO_PCT, HI_PCT], axis=0)
    span = hi - lo
    lower = np.minimum(lo - WIDEN * span, 0.0)
    upper = np.maximum(hi + WIDEN * span, 0.0)
    return GraspPrior(
        mean=mean, components=vt, stddev=sv / np.sqrt(len(X) - 1), lower=lower, upper=upper,
        n_frames=len(X), side="right", source=source,
    )


@functools.lru_cache(maxsize=4)
def _load(path: str) -> GraspPrior:
    p = Path(path)
    if not p.is_file():
        raise DataError(f"grasp prior asset {p} is missing; regenerate it with `python -m clickdiff_lite.data.grasp_prior`.")
    with np.load(p) as d:
        return GraspPrior(
            mean=d["mean"], components=d["components"], stddev=d["stddev"], lower=d["lower"], upper=d["upper"],
            n_frames=int(d["n_frames"]), side="right", source=str(d["source"]),
        )


def load_grasp_prior(side: str = "right", path=PRIOR_PATH) -> GraspPrior:
    """The committed grasp prior for ``side`` ('right' or 'left', mirrored)."""
    if side not in ("right", "left"):
        raise InputError(f"side must be 'right' or 'left', got {side!r}.")
    prior = _load(str(path))
    return prior if side == "right" else prior.mirrored()


def prior_asset_bytes(path=PRIOR_PATH) -> bytes:
    """The asset's bytes (hashed into the stand-in cache key)."""
    return Path(path).read_bytes()
