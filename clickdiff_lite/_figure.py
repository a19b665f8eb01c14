"""The figure type every picture of the package is drawn on: a ``matplotlib.figure.Figure`` that shows itself in
Jupyter (``_repr_png_``), its PNG bytes, and an atomic PNG writer. Base layer (matplotlib only): the object gallery,
the training curves and the grasp pictures of :mod:`clickdiff_lite.viz` all use it.

A bare ``matplotlib.figure.Figure`` (no pyplot, no global figure registry) only prints ``<Figure size ...>`` in a
notebook until pyplot's inline backend has been loaded; this one is displayed as a PNG under any backend.
"""
from __future__ import annotations

import io

from matplotlib.figure import Figure as _MplFigure

from ._io import atomic_write_bytes

#: Resolution of a figure shown in a notebook (dots per inch).
NOTEBOOK_DPI = 100


def png_bytes(fig, dpi: int = NOTEBOOK_DPI, tight: bool = True) -> bytes:
    """``fig`` rendered as PNG bytes on a white background (``tight``: cropped to what is drawn)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white", bbox_inches="tight" if tight else None)
    return buf.getvalue()


class Figure(_MplFigure):
    """A ``matplotlib.figure.Figure`` that shows itself in Jupyter under any backend (``_repr_png_``).

    Use it like matplotlib's: ``fig = Figure(figsize=(6, 3)); ax = fig.subplots(); ...; fig``. Where the inline
    backend is active IPython's own figure formatter takes precedence, so a figure is never shown twice.
    """

    def _repr_png_(self) -> bytes:
        return png_bytes(self)


def save_png(fig, path, dpi: int = 120):
    """Write ``fig`` as PNG to ``path`` atomically; returns the path."""
    return atomic_write_bytes(path, png_bytes(fig, dpi=dpi, tight=False))
