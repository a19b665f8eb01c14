"""Colours shared by the meshcat scene, the matplotlib figures and the click widget.

Every function returns float32 RGB in [0, 1]. Finger colours come from
:data:`clickdiff_lite.constants.FINGER_COLORS` (thumb, index, middle, ring, pinky).
"""
from __future__ import annotations

import numpy as np

from ..constants import FINGER_COLORS, N_FINGERS
from ..errors import InputError

#: Untouched object surface (light grey).
OBJECT_RGB = (0.78, 0.78, 0.80)
#: Palm vertices (finger label -1) and hands drawn without finger labels.
PALM_RGB = (0.93, 0.80, 0.70)
#: How far finger colours on a hand are pulled towards white, so that the SCM painted on the
#: object (full colour) stands out against the fingers that touch it.
HAND_LIGHTEN = 0.35

FINGER_RGB = np.asarray(FINGER_COLORS, dtype=np.float32)  # (5, 3)


def to_rgb(color) -> np.ndarray:
    """One colour as float32 RGB (3,) in [0, 1]: an RGB triple in [0, 1], a '#rrggbb' string,
    an int 0xRRGGBB, or a finger id / finger name."""
    from ..constants import FINGERS

    if isinstance(color, str):
        if color in FINGERS:
            return FINGER_RGB[FINGERS.index(color)].copy()
        s = color.lstrip("#")
        if len(s) != 6:
            raise InputError(f"color {color!r} is not '#rrggbb' or a finger name {FINGERS}.")
        return np.array([int(s[i:i + 2], 16) / 255.0 for i in (0, 2, 4)], dtype=np.float32)
    if isinstance(color, (int, np.integer)) and not isinstance(color, bool):
        c = int(color)
        if 0 <= c < N_FINGERS:
            return FINGER_RGB[c].copy()
        return np.array([(c >> 16) & 255, (c >> 8) & 255, c & 255], dtype=np.float32) / 255.0
    rgb = np.asarray(color, dtype=np.float32).reshape(-1)
    if rgb.shape != (3,) or rgb.min() < 0 or rgb.max() > 1:
        raise InputError(f"color must be RGB in [0, 1], '#rrggbb' or 0xRRGGBB, got {color!r}.")
    return rgb


def rgb_to_int(rgb) -> int:
    """RGB in [0, 1] -> 0xRRGGBB (meshcat's material colour)."""
    r, g, b = (int(round(255 * float(c))) for c in to_rgb(rgb))
    return (r << 16) | (g << 8) | b


def marker_rgb(finger: int) -> np.ndarray:
    """Colour of a click marker: the finger's colour, darkened so it shows on its own painted patch."""
    return (0.55 * FINGER_RGB[int(finger)]).astype(np.float32)


def scm_colors(scm, weights=None, base=OBJECT_RGB, floor: float = 0.75) -> np.ndarray:
    """Paint a Semantic Contact Map: object points (N,) -> RGB (N, 3).

    scm: (N, 5) in {0, 1} (1 = touched by that finger). weights: optional (N, 5) in [0, 1] (a click's
    fall-off); the touched colour then goes from ``floor`` (weight 0) to full finger colour (weight 1).
    A point touched by several fingers shows the one with the largest weight. Untouched points are ``base``.
    """
    scm = np.asarray(scm, dtype=np.float32)
    if scm.ndim != 2 or scm.shape[1] != N_FINGERS:
        raise InputError(f"scm must have shape (N, 5), got {scm.shape}.")
    w = scm if weights is None else np.asarray(weights, dtype=np.float32) * (scm > 0)
    if w.shape != scm.shape:
        raise InputError(f"weights must have the SCM's shape {scm.shape}, got {w.shape}.")
    score = np.where(scm > 0, w + 1e-3, -1.0)  # touched fingers only
    finger = score.argmax(1)
    touched = score.max(1) > 0
    alpha = np.where(touched, floor + (1 - floor) * np.clip(w.max(1), 0, 1), 0.0)[:, None]
    out = (1 - alpha) * to_rgb(base)[None] + alpha * FINGER_RGB[finger]
    return out.astype(np.float32)


def heat_colors(values, cmap: str = "YlOrRd", base=OBJECT_RGB) -> np.ndarray:
    """A contact heatmap (N,) in [0, 1] -> RGB (N, 3); 0 blends into ``base``."""
    from matplotlib import colormaps

    v = np.clip(np.asarray(values, dtype=np.float32).reshape(-1), 0, 1)
    rgb = colormaps[cmap](0.15 + 0.85 * v)[:, :3].astype(np.float32)
    a = v[:, None]
    return ((1 - a) * to_rgb(base)[None] + a * rgb).astype(np.float32)


def hand_colors(finger_labels=None, n_vertices: int | None = None, color=None) -> np.ndarray:
    """Per-vertex hand colours (V, 3): finger colours (lightened) by ``finger_labels`` (V,) in -1..4
    (-1 = palm), or one uniform ``color`` for every vertex."""
    if color is not None or finger_labels is None:
        if n_vertices is None:
            n_vertices = len(finger_labels)
        c = to_rgb(PALM_RGB if color is None else color)
        return np.repeat(c[None], n_vertices, 0).astype(np.float32)
    lab = np.asarray(finger_labels).astype(np.int64).reshape(-1)
    if n_vertices is not None and len(lab) != n_vertices:
        raise InputError(f"finger_labels has {len(lab)} entries but the hand has {n_vertices} vertices.")
    if lab.min() < -1 or lab.max() >= N_FINGERS:
        raise InputError("finger_labels must be in -1..4 (-1 = palm, 0..4 = thumb..pinky).")
    light = FINGER_RGB + HAND_LIGHTEN * (1 - FINGER_RGB)
    out = np.where((lab >= 0)[:, None], light[np.clip(lab, 0, None)], to_rgb(PALM_RGB)[None])
    return out.astype(np.float32)


def transfer_colors(src_points, src_colors, dst_points, k: int = 8, sigma: float | None = None) -> np.ndarray:
    """Carry per-point colours (N, 3) at ``src_points`` (N, 3) to ``dst_points`` (M, 3) (e.g. an SCM on sampled
    object points -> the displayed mesh's vertices): Gaussian-weighted mean of the ``k`` nearest source points,
    ``sigma`` (m) defaulting to the source's median nearest-neighbour spacing (smooth, no bull's-eyes).

    The same as ``apply_transfer(transfer_weights(src_points, dst_points, k, sigma), src_colors)``: repainting one
    geometry many times (the click widget) computes :func:`transfer_weights` once."""
    return apply_transfer(transfer_weights(src_points, dst_points, k, sigma), src_colors)


def transfer_weights(src_points, dst_points, k: int = 8, sigma: float | None = None):
    """The geometry part of :func:`transfer_colors`: a sparse (M, N) matrix (``scipy.sparse.csr_matrix``, rows sum
    to 1) whose row m holds the weights of destination point m's ``k`` nearest source points."""
    from scipy.sparse import csr_matrix
    from scipy.spatial import cKDTree

    src = np.asarray(src_points, dtype=np.float64)
    tree = cKDTree(src)
    k = max(1, min(k, len(src)))
    if sigma is None:
        sigma = float(np.median(tree.query(src, k=2)[0][:, 1])) if len(src) > 1 else 1e-3
    d, i = tree.query(np.asarray(dst_points, dtype=np.float64), k=k)
    if k == 1:
        d, i = d[:, None], i[:, None]
    w = np.exp(-0.5 * (d - d[:, :1]) ** 2 / max(sigma, 1e-6) ** 2)  # relative to the nearest: never all zero
    w /= w.sum(1, keepdims=True)
    m = len(i)
    return csr_matrix((w.ravel(), i.ravel(), np.arange(0, m * k + 1, k)), shape=(m, len(src)))


def apply_transfer(transfer, src_colors) -> np.ndarray:
    """Colours (N, 3) at the source points -> (M, 3) at the destination, with ``transfer = transfer_weights(...)``."""
    return np.asarray(transfer @ np.asarray(src_colors, dtype=np.float64), dtype=np.float32)
