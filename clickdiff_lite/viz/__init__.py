"""Visualisation: meshcat scenes (HTML, live viewer, widget), matplotlib figures (PNG), the click widget.

* :mod:`.scene` -- :class:`Scene` (meshcat commands as msgpack bytes), :func:`show_grasp`, ``Scene.to_html``.
* :mod:`.figures` -- :class:`Figure` (a matplotlib figure that shows itself in Jupyter), :func:`plot_grasp`,
  :func:`grasp_figure`, :func:`gallery_figure`, :func:`heat_colorbar`, :func:`save_png` (matplotlib, no browser needed).
* :mod:`.trajectory` -- :func:`trajectory_figure` (a strip of panels along a reverse diffusion: contact maps or
  hands at several timesteps).
* :mod:`.widget` -- :class:`ClickWidget` (click-to-SCM in a notebook; imported lazily: needs anywidget),
  :func:`placeholder_generate_fn` (labelled placeholder hands). A trained ClickDiff goes behind its Generate button
  through :func:`clickdiff_lite.pipeline.widget_generate_fn` (this package imports nothing from ``models``).

Convention everywhere: object-frame metres drawn as they are, +Z up; views are (elevation, azimuth) degrees.
"""
from __future__ import annotations

from .colors import FINGER_RGB, heat_colors, hand_colors, scm_colors  # noqa: F401
from .figures import Figure, gallery_figure, grasp_figure, heat_colorbar, plot_grasp, save_png, view_towards  # noqa: F401
from .scene import DEFAULT_VIEW, Scene, show_grasp  # noqa: F401
from .trajectory import trajectory_figure  # noqa: F401


def __getattr__(name):  # the widget pulls in anywidget/ipywidgets: load it only when asked for
    if name in ("ClickWidget", "MeshcatView", "placeholder_generate_fn"):
        from . import widget

        return getattr(widget, name)
    raise AttributeError(name)
