"""A matplotlib gallery of library objects (PNG), for notebooks and places without a browser."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_write
from ..errors import InputError
from .io import load_object
from .library import list_objects, object_info

_SPLIT_COLOR = {"train": (0.55, 0.68, 0.85), "test": (0.93, 0.62, 0.45)}


def _shade(mesh, base, light=(0.4, -0.6, 0.7)):
    light = np.asarray(light, float) / np.linalg.norm(light)
    lam = np.clip(mesh.face_normals @ light, 0, 1)
    k = (0.35 + 0.65 * lam)[:, None]
    return np.clip(np.asarray(base)[None] * k, 0, 1)


def _eye(elev: float, azim: float) -> np.ndarray:
    """Unit vector towards the viewer of matplotlib's 3-D axes at ``elev``, ``azim`` (degrees)."""
    e, a = np.deg2rad(elev), np.deg2rad(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _frame_cube(ax, c, h, elev: float, azim: float) -> None:
    """Show the cube of half-width ``h`` about ``c`` on 3-D axes ``ax``, equal aspect, from ``elev``, ``azim``,
    without axes."""
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def render_gallery(names=None, path="object_gallery.png", columns: int = 6, elev: float = 22.0,
                   azim: float = -60.0, dpi: int = 90, same_scale: bool = False) -> Path:
    """Draw library objects in a grid and save a PNG (atomically).

    Args:
        names: library names (default: all, train first); each panel says its family, split and size.
        path: output PNG path.
        columns: panels per row.
        elev, azim: view angles (degrees) of matplotlib's 3-D axes.
        same_scale: draw every object at the same scale (else each fills its panel).
    Returns: the path written. Train objects are blue, unseen test objects orange.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._figure import Figure

    names = list(names) if names is not None else list_objects("train") + list_objects("test")
    if not names:
        raise InputError("render_gallery needs at least one object name.")
    meshes = [load_object(n) for n in names]
    rows = int(np.ceil(len(names) / columns))
    fig = Figure(figsize=(2.4 * columns, 2.6 * rows), dpi=dpi)
    half_common = max(m.extents.max() for m in meshes) / 2
    for k, (name, mesh) in enumerate(zip(names, meshes)):
        ax = fig.add_subplot(rows, columns, k + 1, projection="3d")
        info = object_info(name) if name in list_objects() else None
        base = _SPLIT_COLOR[info.split] if info else (0.7, 0.7, 0.7)
        # back-face culling: matplotlib sorts faces by depth only, so hidden back faces would show through
        eye = _eye(elev, azim)
        front = mesh.face_normals @ eye > 0
        tri = mesh.triangles[front]
        colors = _shade(mesh, base)[front]
        coll = Poly3DCollection(tri, facecolors=colors, edgecolors=colors, linewidths=0.15)
        ax.add_collection3d(coll)
        c = mesh.bounds.mean(0)
        h = half_common if same_scale else mesh.extents.max() / 2
        _frame_cube(ax, c, h, elev, azim)
        ext = " x ".join(f"{100 * e:.1f}" for e in mesh.extents)
        label = f"{name}\n{info.family} / {info.split}\n{ext} cm" if info else f"{name}\n{ext} cm"
        ax.set_title(label, fontsize=7.5, pad=0)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.95, wspace=0, hspace=0.15)
    path = Path(path)

    def write(f):
        fig.savefig(f, format="png", dpi=dpi)

    atomic_write(path, write)
    return path
