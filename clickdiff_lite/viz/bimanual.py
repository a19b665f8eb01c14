"""Pictures of two-handed grasps on the articulated objects (matplotlib, the package's :class:`~clickdiff_lite._figure.
Figure`, shown as PNG in notebooks): one panel per grasp, the object's moving part and base in two colours, the right
hand red and the left hand green (the colours of the bundled dataset's gallery,
:mod:`clickdiff_lite.data.bimanual_gallery`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .._figure import Figure
from ..data.bimanual_gallery import COLORS, _shaded

__all__ = ["BimanualPanel", "bimanual_figure"]


@dataclass
class BimanualPanel:
    """One panel: the articulated object ``name`` at ``angle`` (rad, its centred object frame) and the two hands'
    vertices (778, 3) each (None: that hand is not drawn), metres, in that frame; ``title`` above it."""

    name: str
    angle: float
    right: Optional[np.ndarray]
    left: Optional[np.ndarray]
    title: str = ""


def bimanual_figure(panels: Sequence[BimanualPanel], *, columns: int = 3, size: float = 2.6, elev: float = 28.0,
                    azim: float = -60.0, shape_of=None, faces=None, suptitle: str = "") -> Figure:
    """A :class:`~clickdiff_lite._figure.Figure` with one 3D panel per :class:`BimanualPanel` (``columns`` per row).

    ``shape_of``: name -> :class:`~clickdiff_lite.objects.articulated.ArticulatedMesh` (default the procedural
    library's ``articulated_object``; ARCTIC: ``clickdiff_lite.data.arctic.arctic_shape``); ``faces``: the hands'
    (right, left) triangles (default ``load_hand(side).faces``)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if shape_of is None:
        from ..objects.articulated import articulated_object as shape_of
    if faces is None:
        from ..hand import load_hand

        faces = tuple(np.asarray(load_hand(s).faces) for s in ("right", "left"))
    rows = int(np.ceil(len(panels) / columns))
    fig = Figure(figsize=(size * columns, size * rows + (0.3 if suptitle else 0.0)))
    e, a = np.deg2rad(elev), np.deg2rad(azim)
    eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    for k, p in enumerate(panels):
        shape = shape_of(p.name)
        v = shape.vertices(float(p.angle), check=False)
        parts = [shape.faces[shape.parts[shape.faces[:, 0]] == part] for part in (1, 2)]
        groups = [_shaded(v[f], COLORS[key], eye) for f, key in zip(parts, ("moving", "base"))]
        for side, hv, f in (("right", p.right, faces[0]), ("left", p.left, faces[1])):
            if hv is not None:
                groups.append(_shaded(np.asarray(hv, dtype=np.float64)[f], COLORS[side], eye))
        tri = np.concatenate([g[0] for g in groups])
        col = np.concatenate([g[1] for g in groups])
        ax = fig.add_subplot(rows, columns, k + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors=col, linewidths=0.1))
        lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
        mid, half = (lo + hi) / 2, float((hi - lo).max()) / 2
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
            setter(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.set_title(p.title, fontsize=7, pad=0)
    if suptitle:
        fig.suptitle(suptitle, fontsize=8)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.9 if suptitle else 0.95, wspace=0, hspace=0.15)
    return fig
