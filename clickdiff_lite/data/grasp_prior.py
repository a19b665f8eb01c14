"""Fitting the grasp pose prior (:mod:`clickdiff_lite.hand.prior`) to real GRAB finger poses.

The prior itself (mean, PCA, per-joint ranges) and its committed asset live with the hand model; fitting it needs the
GRAB reader, so it lives here, one layer above. Regenerate the asset with
``python -m clickdiff_lite.data.grasp_prior [GRAB_ROOT]`` (train + val frames only, never the unseen test objects).
"""
from __future__ import annotations

import io

import numpy as np

from ..errors import InputError
from ..hand.prior import HI_PCT, LO_PCT, WIDEN, FIT_SPLITS, PRIOR_PATH, GraspPrior, fit_grasp_prior


def grab_finger_poses(root=None, splits=FIT_SPLITS) -> np.ndarray:
    """Real right-hand finger poses ``(S, 45)`` (axis-angle) of the given GrabNet splits (never 'test')."""
    if "test" in splits:
        raise InputError("the grasp prior must not be fitted on the GRAB test split (unseen objects).")
    from .grab import load_grab_split

    return np.concatenate([load_grab_split(root, s).params[:, 3:48] for s in splits]).astype(np.float64)


def build_grasp_prior_asset(root=None, path=PRIOR_PATH) -> GraspPrior:
    """Refit the prior on GRAB train + val and write it (atomically) to ``path``; returns it."""
    from .._io import atomic_save_npz

    poses = grab_finger_poses(root, FIT_SPLITS)
    prior = fit_grasp_prior(
        poses,
        source=f"GRAB subset (GrabNet format, official ClickDiff release) splits {'+'.join(FIT_SPLITS)}, "
        f"{len(poses)} frames, fpose_rhand_rotmat -> axis-angle; percentiles {LO_PCT}/{HI_PCT} widened {WIDEN:.0%}",
    )
    atomic_save_npz(
        path, compressed=False, mean=prior.mean, components=prior.components, stddev=prior.stddev,
        lower=prior.lower, upper=prior.upper, n_frames=np.int64(prior.n_frames), source=np.str_(prior.source),
    )
    return prior


def _main(argv=None) -> int:
    import sys

    args = sys.argv[1:] if argv is None else argv
    prior = build_grasp_prior_asset(args[0] if args else None)
    buf = io.StringIO()
    var = prior.stddev**2
    print(f"wrote {PRIOR_PATH}: {prior.n_frames} frames; first 6 components explain "
          f"{var[:6].sum() / var.sum():.1%} of the variance", file=buf)
    print(buf.getvalue().strip())
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
