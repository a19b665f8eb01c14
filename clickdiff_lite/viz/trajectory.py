"""Picture strips of a reverse-diffusion trajectory: one panel per recorded timestep, noise on the left, the
sample on the right.

:func:`trajectory_figure` draws, for K recorded steps of a sampler (e.g. the ``callback(i, t, x_t, x0_hat)`` of
:func:`clickdiff_lite.models.diffusion.sample`), either

* a contact map on the object points (the Semantic Conditional Module: ``heat`` (K, N), one map per panel), or
* a hand around the object (the Contact Conditional Module: ``hand_vertices`` (K, 778, 3), one hand per panel,
  optionally over one fixed map ``heat`` (N,), its condition),

and several such rows at once (``heat`` (R, K, N) / ``hand_vertices`` (R, K, V, 3), e.g. the noisy state ``x_t``
in one row and the network's clean estimate ``x0_hat`` in the other). Units are the package's: metres in the
object frame, +Z up; heat values are contact heatmap values (1 = touching); values outside [0, 1], as a noisy
``x_t`` has, are shown clipped.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..errors import InputError
from .figures import Figure, heat_colorbar, plot_grasp

__all__ = ["trajectory_figure"]


def _rows(name: str, x, per_panel_ndim: int, k: int, trailing: tuple, hint: str) -> Optional[np.ndarray]:
    """``x`` as (R, K, *trailing) float64, from (K, *trailing) (one row) or (R, K, *trailing); None stays None."""
    if x is None:
        return None
    a = np.asarray(x.detach().cpu() if hasattr(x, "detach") else x, dtype=np.float64)
    if a.ndim == per_panel_ndim + 1:
        a = a[None]
    want = "(K, " + ", ".join(map(str, trailing)) + ") or (R, K, " + ", ".join(map(str, trailing)) + ")"
    if a.ndim != per_panel_ndim + 2 or a.shape[1] != k or tuple(a.shape[2:]) != trailing:
        raise InputError(f"{name} must have shape {want} with K = {k} (one per label), got {a.shape}. {hint}")
    if not np.isfinite(a).all():
        raise InputError(f"{name} has NaN or infinite values.")
    return a


def trajectory_figure(obj_points, labels: Sequence[str], *, heat=None, hand_vertices=None, hand_faces=None,
                      finger_labels=None, row_labels: Optional[Sequence[str]] = None, surface=None, view="front",
                      title: Optional[str] = None, panel_size: float = 2.1, point_size: Optional[float] = None,
                      colorbar: str = "contact heatmap (1 = touching)") -> Figure:
    """A grid of R rows x K panels, one panel per recorded step of a reverse diffusion, left to right.

    obj_points: (N, 3) metres, the object's points in its frame. labels: K panel titles (e.g. ``"n = 1000"``
    ... ``"n = 0"``: the paper's noise level n, 0 = the sample); their number K fixes the number of columns.

    heat: the contact maps painted on the points, heatmap values (1 = touching; outside [0, 1] shown clipped):
    (K, N) one map per panel (one row), (R, K, N) R rows, or (N,) one map on every panel (the fixed condition
    of a hand trajectory; needs ``hand_vertices``). hand_vertices: (K, V, 3) or (R, K, V, 3) metres, one hand per
    panel, with hand_faces (F, 3) and optionally finger_labels (V,) in -1..4 (the hand's colours). At least one of
    the two must vary per panel. When both have rows they must agree on R.

    row_labels: R strings written left of the rows. surface: a trimesh mesh drawn in light grey behind the points
    (hides points on the far side). view: "front" | "side" | ... or (elevation, azimuth) degrees, the same for every
    panel. point_size: disc radius in metres (default: :func:`plot_grasp`'s). Returns a :class:`Figure` with a
    colour bar when ``heat`` is given and a finger legend when hands are drawn. Raises
    :class:`~clickdiff_lite.errors.InputError` naming the argument whose shape does not fit.
    """
    from matplotlib.patches import Patch

    from ..constants import FINGERS
    from . import colors as C

    pts = np.asarray(obj_points.detach().cpu() if hasattr(obj_points, "detach") else obj_points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
        raise InputError(f"obj_points must have shape (N, 3) (one object's points, metres), got {pts.shape}.")
    labels = [str(s) for s in labels] if not isinstance(labels, str) else None
    if not labels:
        raise InputError("labels must be a non-empty sequence of panel titles (one per recorded step), e.g. "
                         "['n = 1000', 'n = 500', 'n = 0'].")
    k, n = len(labels), len(pts)
    fixed_heat = None
    if heat is not None and np.ndim(heat) == 1:
        fixed_heat = np.asarray(heat, dtype=np.float64)
        if fixed_heat.shape != (n,):
            raise InputError(f"a fixed heat map must have shape (N,) = ({n},) (one value per object point), got "
                             f"{fixed_heat.shape}.")
        if hand_vertices is None:
            raise InputError("heat of shape (N,) is one map for every panel: pass hand_vertices (K, V, 3) for the "
                             "panels to differ, or heat (K, N) for one map per panel.")
        heat = None
    heat_r = _rows("heat", heat, 1, k, (n,), "One contact map (N values) per panel.")
    hands_r = None
    if hand_vertices is not None:
        hv = np.asarray(hand_vertices.detach().cpu() if hasattr(hand_vertices, "detach") else hand_vertices)
        v = hv.shape[-2] if hv.ndim >= 3 else -1
        hands_r = _rows("hand_vertices", hv, 2, k, (v, 3), "One hand (V, 3) per panel.")
        if hand_faces is None:
            raise InputError("hand_faces (F, 3) is needed to draw hands: pass load_hand().faces.")
    if heat_r is None and hands_r is None:
        raise InputError("trajectory_figure needs heat (K, N) and/or hand_vertices (K, V, 3): what changes from "
                         "panel to panel.")
    n_rows = {len(a) for a in (heat_r, hands_r) if a is not None}
    if len(n_rows) != 1:
        raise InputError(f"heat and hand_vertices have different numbers of rows: {heat_r.shape[0]} and "
                         f"{hands_r.shape[0]}.")
    r = n_rows.pop()
    if row_labels is not None and len(row_labels) != r:
        raise InputError(f"row_labels must have one label per row ({r}), got {len(row_labels)}.")

    show_bar = heat_r is not None or fixed_heat is not None
    legend = hands_r is not None
    left = 0.35 if row_labels is not None else 0.0
    bar_w = 0.8 if show_bar else 0.0
    width = left + panel_size * k + bar_w
    height = panel_size * r + (0.4 if legend else 0.0) + (0.35 if title else 0.0)
    fig = Figure(figsize=(width, height))
    axes = fig.subplots(r, k, squeeze=False)
    for i in range(r):
        for j in range(k):
            h = heat_r[i, j] if heat_r is not None else fixed_heat
            plot_grasp(axes[i, j], pts, hand_vertices=None if hands_r is None else hands_r[i, j],
                       hand_faces=hand_faces, finger_labels=finger_labels,
                       heat=None if h is None else np.clip(h, 0.0, 1.0), view=view, surface=surface,
                       point_size=point_size, triad=False, title=labels[j] if i == 0 else "")
    if row_labels is not None:
        for i, lab in enumerate(row_labels):
            axes[i, 0].annotate(lab, xy=(-0.06, 0.5), xycoords="axes fraction", rotation=90, ha="center",
                                va="center", fontsize=8)
    if legend:
        handles = [Patch(color=C.FINGER_RGB[f], label=name) for f, name in enumerate(FINGERS)]
        handles.append(Patch(color=C.PALM_RGB, label="palm"))
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(left / width, (0.4 / height) if legend else 0.0, 1 - bar_w / width,
                           1 - (0.35 / height if title else 0.0)))
    if show_bar:
        cax = fig.add_axes((1 - 0.62 * bar_w / width, 0.2, 0.1 * bar_w / width, 0.6))
        heat_colorbar(fig, cax=cax, label=colorbar)
    return fig
