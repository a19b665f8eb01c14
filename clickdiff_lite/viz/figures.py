"""Matplotlib pictures of a grasp scene (PNG), for places without a browser (CLI, CI logs, READMEs).

The same convention as the meshcat scene (:mod:`.scene`): object-frame metres, +Z up, views given as
``(elevation, azimuth)`` degrees (matplotlib's convention; ``"front"`` is :data:`.scene.DEFAULT_VIEW`, the
HTML's default camera direction). Rendering is an orthographic projection with painter's-algorithm depth
order on plain 2-D axes (one collection of triangles and point discs sorted far to near), so hands, object
surface and points occlude each other correctly, which mplot3d does not do across artists.

API: :func:`plot_grasp` draws into an ``ax``; :func:`grasp_figure` builds a figure with several views and a
finger legend (and a colour bar for heatmaps, :func:`heat_colorbar`); :func:`save_png` writes it atomically.

Every figure the library returns is a :class:`Figure`: a plain ``matplotlib.figure.Figure`` (no pyplot, no
global figure registry) that also has ``_repr_png_``, so ``display(fig)`` or a cell ending in ``fig`` shows the
picture in Jupyter whatever matplotlib backend is active (a bare ``Figure`` only prints ``<Figure size ...>``
until pyplot's inline backend has been loaded).
"""
from __future__ import annotations

import math

import numpy as np

from .._figure import NOTEBOOK_DPI, Figure, png_bytes, save_png  # noqa: F401 - re-exported
from ..constants import FINGERS
from ..errors import InputError
from . import colors as C
from .scene import DEFAULT_VIEW, camera_position, display_mesh

#: Named views, (elevation, azimuth) degrees.
VIEWS = {
    "front": DEFAULT_VIEW,
    "back": (DEFAULT_VIEW[0], DEFAULT_VIEW[1] + 180.0),
    "side": (15.0, 30.0),
    "top": (89.0, -90.0),
    "bottom": (-89.0, -90.0),
}


def view_towards(p) -> tuple[float, float]:
    """(elevation, azimuth) degrees of a view that looks at the origin from direction ``p`` (3,), e.g. the
    centroid of the touched points, so the contact faces the camera (elevation clipped to -60..70)."""
    p = np.asarray(p, np.float64)
    elev = np.degrees(np.arcsin(np.clip(p[2] / max(np.linalg.norm(p), 1e-9), -1, 1)))
    return (float(np.clip(elev, -60, 70)), float(np.degrees(np.arctan2(p[1], p[0]))))


def view_basis(view) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, towards_camera) unit vectors (3,) of a view; +Z is up on screen, as in meshcat."""
    if isinstance(view, str):
        if view not in VIEWS:
            raise InputError(f"view must be (elev, azim) degrees or one of {sorted(VIEWS)}, got {view!r}.")
        view = VIEWS[view]
    d = camera_position(view, 1.0)
    d /= np.linalg.norm(d)
    r = np.cross([0.0, 0.0, 1.0], d)
    if np.linalg.norm(r) < 1e-9:
        r = np.array([1.0, 0.0, 0.0])
    r /= np.linalg.norm(r)
    u = np.cross(d, r)
    return r, u, d


def _shade(tri: np.ndarray, d: np.ndarray) -> np.ndarray:
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    light = d + np.array([0.0, 0.0, 0.6])  # from the camera, a little from above
    light /= np.linalg.norm(light)
    return 0.45 + 0.55 * np.abs(n @ light)


#: The object surface behind a point cloud (lighter than untouched points, so those still show).
SURFACE_RGB = (0.93, 0.93, 0.94)


def auto_point_size(points) -> float:
    """Disc radius (m) for drawing ``points`` (N, 3): a third of their median nearest-neighbour spacing,
    clipped to 1.2-5 mm."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, np.float64)
    if len(p) < 2:
        return 0.003
    spacing = float(np.median(cKDTree(p).query(p, k=2)[0][:, 1]))
    return float(np.clip(spacing / 3, 0.0012, 0.005))


def _visible(points, triangles, towards_camera, offset: float) -> np.ndarray:
    """(N,) bool: the ray from each point (moved ``offset`` m towards the camera) to the camera misses every
    triangle (T, 3, 3): the point is not hidden by the object's surface or a hand."""
    import trimesh

    tri = np.asarray(triangles, np.float64).reshape(-1, 3)
    mesh = trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)
    origins = np.asarray(points, np.float64) + offset * towards_camera[None]
    dirs = np.repeat(towards_camera[None], len(origins), 0)
    return ~mesh.ray.intersects_any(origins, dirs)


def _disc(n: int = 8) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], 1)


def plot_grasp(ax, obj=None, hand_vertices=None, hand_faces=None, scm=None, weights=None, heat=None,
               obj_points=None, finger_labels=None, hand_color=None, hand_alpha: float = 1.0, view="front",
               click_points=None, click_fingers=None, point_size: float | None = None, title: str | None = None,
               triad: bool = True, pad: float = 0.08, surface=None):
    """Draw an object and hands into a matplotlib ``ax`` (2-D axes), viewed from ``view``.

    obj: trimesh mesh or object points (N, 3), metres. scm (N, 5) / weights (N, 5) / heat (N,) paint it, on
    ``obj_points`` (N, 3) when ``obj`` is a mesh. hand_vertices: (778, 3) or (S, 778, 3), hand_faces (F, 3);
    finger_labels (778,) colours the hand by finger (else ``hand_color``, default skin). click_points (K, 3)
    with click_fingers (K,) are drawn as markers. point_size: disc radius of a point, metres (default: a third
    of the points' median spacing, 1.2-5 mm, so a sparse cloud of 256 points reads as well as 2048).
    surface: a trimesh mesh drawn in light grey behind object points (``obj`` given as points), so that a
    sparse point cloud is seen on its object and points on the far side are hidden.
    Returns ``ax``.
    """
    from matplotlib.collections import PolyCollection

    r, u, d = view_basis(view)
    P = np.stack([r, u], 1)  # (3, 2)
    polys, cols, depth = [], [], []
    occluders = []  # triangles (T, 3, 3) that can hide the points drawn on top (with ``surface``)
    on_top = None

    def add_tris(v, f, fc, alpha=1.0):
        tri = np.asarray(v, np.float64)[np.asarray(f)]
        occluders.append(tri)
        s = _shade(tri, d)[:, None]
        rgba = np.concatenate([np.clip(fc * s, 0, 1), np.full((len(tri), 1), alpha)], 1)
        polys.append(tri @ P)
        cols.append(rgba)
        depth.append(tri.mean(1) @ d)

    def add_points(p, pc, radius, depth_cue=True):
        p = np.asarray(p, np.float64)
        disc = _disc()[None] * radius
        polys.append((p @ P)[:, None, :2] + disc)
        z = p @ d
        cue = 0.55 + 0.45 * (z - z.min()) / max(np.ptp(z), 1e-9) if depth_cue and len(p) > 1 else np.ones(len(p))
        cols.append(np.concatenate([np.clip(pc * cue[:, None], 0, 1), np.ones((len(p), 1))], 1))
        depth.append(p @ d + radius)

    pts_colors = None
    if scm is not None:
        pts_colors = C.scm_colors(scm, weights)
    elif heat is not None:
        pts_colors = C.heat_colors(heat)
    extent = []
    if obj is not None:
        if hasattr(obj, "vertices") and hasattr(obj, "faces"):
            v, f = np.asarray(obj.vertices), np.asarray(obj.faces)
            if pts_colors is not None:
                src = v if obj_points is None else np.asarray(obj_points)
                if len(src) != len(pts_colors):
                    raise InputError(f"the SCM/heatmap has {len(pts_colors)} rows but obj_points has {len(src)}.")
                # small faces where the map is painted, so a 1 cm click shows as a 1 cm patch
                painted = np.abs(pts_colors - C.to_rgb(C.OBJECT_RGB)[None]).max(1) > 0.02
                v, f = display_mesh(v, f, max_edge=0.0025, max_faces=40000, near=src[painted])
                vc = C.transfer_colors(src, pts_colors, v)
                fc = vc[f].mean(1)
            else:
                fc = np.repeat(C.to_rgb(C.OBJECT_RGB)[None], len(f), 0)
            add_tris(v, f, fc)
            extent.append(np.asarray(v))
        else:
            p = np.asarray(obj, np.float64)
            if p.ndim != 2 or p.shape[1] != 3:
                raise InputError(f"obj must be a trimesh mesh or points (N, 3), got shape {p.shape}.")
            pc = np.repeat(C.to_rgb(C.OBJECT_RGB)[None], len(p), 0) if pts_colors is None else pts_colors
            if len(pc) != len(p):
                raise InputError(f"the SCM/heatmap has {len(pc)} rows but the object has {len(p)} points.")
            radius = auto_point_size(p) if point_size is None else point_size
            if surface is not None:
                sf = np.asarray(surface.faces)
                add_tris(np.asarray(surface.vertices), sf, np.repeat(C.to_rgb(SURFACE_RGB)[None], len(sf), 0))
                on_top = (p, pc, radius)  # drawn last, those not hidden by the surface or a hand
            else:
                add_points(p, pc, radius)
            extent.append(p)
    if hand_vertices is not None:
        hv = np.asarray(hand_vertices, np.float64)
        hv = hv[None] if hv.ndim == 2 else hv
        if hv.ndim != 3 or hv.shape[-1] != 3:
            raise InputError(f"hand_vertices must be (778, 3) or (S, 778, 3), got {hv.shape}.")
        if hand_faces is None:
            raise InputError("hand_faces (1538, 3) is needed to draw hands: pass load_hand().faces.")
        hf = np.asarray(hand_faces)
        vc = C.hand_colors(finger_labels, hv.shape[1], hand_color)
        for v in hv:
            add_tris(v, hf, vc[hf].mean(1), hand_alpha)
            extent.append(v)
    if click_points is not None:
        cp = np.asarray(click_points, np.float64).reshape(-1, 3)
        cf = np.zeros(len(cp), int) if click_fingers is None else np.asarray(click_fingers).reshape(-1)
        add_points(cp, np.stack([C.marker_rgb(int(f)) for f in cf]), 0.003, depth_cue=False)
        extent.append(cp)
    if polys:
        order = np.argsort(np.concatenate(depth), kind="stable")
        allc = np.concatenate(cols)[order]
        if len({g.shape[1] for g in polys}) == 1:  # all triangles (or all discs): one (M, k, 2) array, which
            verts = np.concatenate(polys)[order]   # matplotlib turns into paths ~2x faster than a list
        else:
            allp = [q for group in polys for q in group]
            verts = [allp[i] for i in order]
        coll = PolyCollection(verts, facecolors=allc, edgecolors=allc, linewidths=0.25)
        ax.add_collection(coll)
    if on_top is not None:
        p, pc, radius = on_top
        seen = _visible(p, np.concatenate(occluders), d, offset=max(1.5 * radius, 0.0015))
        q = p[seen] @ P
        order = np.argsort(p[seen] @ d, kind="stable")
        discs = q[order, None, :] + _disc(12)[None] * radius
        ax.add_collection(PolyCollection(list(discs), facecolors=pc[seen][order],
                                         edgecolors=np.clip(0.55 * pc[seen][order], 0, 1), linewidths=0.4,
                                         zorder=3))
    if extent:
        xy = np.concatenate(extent) @ P
        lo, hi = xy.min(0), xy.max(0)
        c, half = (lo + hi) / 2, (hi - lo).max() / 2 * (1 + pad) + 1e-4
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)
    if triad:
        o = np.array([0.08, 0.08])
        for e, name, col in zip(np.eye(3), "xyz", ("#d62728", "#2ca02c", "#1f77b4")):
            tip = o + 0.07 * (e @ P)
            ax.annotate("", xy=tip, xytext=o, xycoords="axes fraction",
                        arrowprops=dict(arrowstyle="-|>", color=col, lw=1.2, mutation_scale=7))
            ax.text(*(o + 0.095 * (e @ P)), name, transform=ax.transAxes, color=col, fontsize=7,
                    ha="center", va="center")
    if title is None:
        title = view if isinstance(view, str) else f"elev {view[0]:.0f}, azim {view[1]:.0f}"
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def heat_colorbar(fig, axes=None, label: str = "contact heatmap (1 = touching)", cax=None, **kwargs):
    """Add a colour bar for heatmaps painted with :func:`~clickdiff_lite.viz.colors.heat_colors` (the same blend
    of the colour map into the untouched grey) beside ``axes`` (one axes or a list), or into ``cax``.
    Returns the colour bar."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize

    cmap = ListedColormap(C.heat_colors(np.linspace(0.0, 1.0, 256)))
    if cax is None:
        kwargs.setdefault("fraction", 0.035)
        kwargs.setdefault("pad", 0.02)
    cb = fig.colorbar(ScalarMappable(Normalize(0.0, 1.0), cmap), ax=axes, cax=cax, **kwargs)
    cb.set_label(label, fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return cb


def grasp_figure(obj=None, hand_vertices=None, hand_faces=None, views=("front", "side", "top"),
                 title: str | None = None, legend: bool = True, panel_size: float = 3.2,
                 colorbar: str | bool | None = None, **kwargs):
    """A figure with one panel per view of :func:`plot_grasp` (same keyword arguments) and a finger legend.

    ``title`` goes on top (say there which hand model and which generator produced the grasp, e.g.
    "stand-in hand, not MANO"). ``colorbar``: with ``heat=``, a colour bar is added (``True`` or a label
    string; default on); ``False`` leaves it out. The finger legend is shown only where fingers are drawn (a hand
    or an SCM). Returns a :class:`Figure` (shown when it is a cell's result; :func:`save_png` writes it).
    """
    from matplotlib.patches import Patch

    single = isinstance(views, str) or (len(views) == 2 and all(isinstance(a, (int, float)) for a in views))
    views = [views] if single else list(views)
    show_bar = kwargs.get("heat") is not None and kwargs.get("scm") is None and colorbar is not False
    legend = legend and (hand_vertices is not None or kwargs.get("scm") is not None
                         or kwargs.get("click_points") is not None)
    width = panel_size * len(views) + (0.9 if show_bar else 0)
    fig = Figure(figsize=(width, panel_size + (0.5 if legend else 0) + (0.3 if title else 0)))
    axes = fig.subplots(1, len(views), squeeze=False)[0]
    for ax, v in zip(axes, views):
        plot_grasp(ax, obj, hand_vertices, hand_faces, view=v, **kwargs)
    if legend:
        handles = [Patch(color=C.FINGER_RGB[f], label=name) for f, name in enumerate(FINGERS)]
        if hand_vertices is not None:
            handles.append(Patch(color=C.PALM_RGB, label="palm"))
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    bar = 0.9 / width if show_bar else 0.0  # the colour bar's share of the width, on the right
    fig.tight_layout(rect=(0, 0.08 if legend else 0, 1 - bar, 0.94 if title else 1))
    if show_bar:
        cax = fig.add_axes((1 - 0.8 * bar, 0.2, 0.12 * bar, 0.6))
        heat_colorbar(fig, cax=cax, **({"label": colorbar} if isinstance(colorbar, str) else {}))
    return fig


def gallery_figure(panels, *, rows=None, title: str | None = None, panel_size: float = 2.6, view="front"):
    """A grid of grasps, one panel each: ``panels`` is a list of dicts with ``obj`` (a mesh), ``hand_vertices``
    (778, 3), ``hand_faces``, ``finger_labels`` and optionally ``scm`` / ``obj_points`` / ``title`` / ``view``
    (anything :func:`plot_grasp` takes). ``rows``: a list of row labels (the panels fill the rows in order, as many
    per row as ``len(panels) // len(rows)``); default one row. Returns a :class:`Figure` with a finger legend."""
    from matplotlib.patches import Patch

    if not panels:
        raise InputError("gallery_figure needs at least one panel.")
    n_rows = len(rows) if rows else 1
    n_cols = math.ceil(len(panels) / n_rows)
    fig = Figure(figsize=(panel_size * n_cols + (0.4 if rows else 0), panel_size * n_rows + 0.5 + (0.3 if title else 0)))
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    for k, ax in enumerate(axes.reshape(-1)):
        if k >= len(panels):
            ax.set_axis_off()
            continue
        p = dict(panels[k])
        p.setdefault("view", view)
        plot_grasp(ax, p.pop("obj", None), p.pop("hand_vertices", None), p.pop("hand_faces", None), triad=False,
                   **p)
        ax.title.set_fontsize(8)
    if rows:
        for r, label in enumerate(rows):
            axes[r, 0].annotate(label, xy=(-0.08, 0.5), xycoords="axes fraction", rotation=90, ha="center",
                                va="center", fontsize=9)
    handles = [Patch(color=C.FINGER_RGB[f], label=name) for f, name in enumerate(FINGERS)]
    handles.append(Patch(color=C.PALM_RGB, label="palm"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0.02 if rows else 0, 0.06, 1, 0.94 if title else 1))
    return fig
