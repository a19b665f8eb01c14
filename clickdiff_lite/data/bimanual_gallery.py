"""A matplotlib picture of two-handed grasps (PNG): one panel per articulated object, its moving part and base in two
colours, the right hand red, the left hand green (the datasheet's gallery of ``data_samples/synthetic_bimanual``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_write

#: Colours (RGB in [0, 1]): moving part, base, right hand, left hand.
COLORS = {"moving": (0.93, 0.62, 0.45), "base": (0.55, 0.68, 0.85), "right": (0.85, 0.25, 0.25),
          "left": (0.25, 0.65, 0.30)}


def _shaded(tri: np.ndarray, base, eye: np.ndarray, light=(0.4, -0.6, 0.7)):
    """Front-facing triangles of ``tri`` (F, 3, 3) and their Lambert-shaded colours."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-18)
    front = n @ eye > 0
    light = np.asarray(light, float) / np.linalg.norm(light)
    k = (0.35 + 0.65 * np.clip(n[front] @ light, 0, 1))[:, None]
    return tri[front], np.clip(np.asarray(base)[None] * k, 0, 1)


def pick_pairs(b: dict, per_object: int = 1) -> list[int]:
    """Indices of ``per_object`` grasps per object, preferring hands on different parts (a seeded-free, stable
    choice: the first such grasps in file order)."""
    out = []
    obj, mp = np.asarray(b["object"]).astype(str), np.asarray(b["main_part"])
    for name in dict.fromkeys(obj.tolist()):
        idx = np.nonzero(obj == name)[0]
        split = idx[(mp[idx, 0] != mp[idx, 1]) & (mp[idx] > 0).all(1)]
        out += (list(split) + [i for i in idx if i not in set(split)])[:per_object]
    return out


def render_bimanual_gallery(npz_path, path, *, per_object: int = 1, elev: float = 28.0, azim: float = -60.0,
                            dpi: int = 80, columns: int = 3) -> Path:
    """Draw grasps of a two-handed ``grasps.npz`` and save a PNG atomically; returns the path."""
    import torch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._figure import Figure
    from ..hand import load_hand
    from ..objects.articulated import articulated_object
    from ..objects.gallery import _eye, _frame_cube
    from .synthetic_bimanual import read_bimanual_bundle

    b = read_bimanual_bundle(Path(npz_path))
    picks = pick_pairs(b, per_object)
    hands = (load_hand("right"), load_hand("left"))
    kind = " (stand-in hand, not MANO)" if hands[0].is_standin else " (MANO)"
    rows = int(np.ceil(len(picks) / columns))
    fig = Figure(figsize=(3.0 * columns, 3.0 * rows), dpi=dpi)
    eye = _eye(elev, azim)
    for k, i in enumerate(picks):
        name, angle = str(b["object"][i]), float(b["articulation"][i])
        shape = articulated_object(name)
        v = shape.vertices(angle)
        ax = fig.add_subplot(rows, columns, k + 1, projection="3d")
        groups = []
        for part, key in ((1, "moving"), (2, "base")):
            f = shape.faces[shape.parts[shape.faces[:, 0]] == part]
            groups.append(_shaded(v[f], COLORS[key], eye))
        with torch.no_grad():
            for h, (side, hand) in enumerate(zip(("right", "left"), hands)):
                hv = hand(torch.as_tensor(b["params"][i, h][None])).vertices[0].double().numpy()
                groups.append(_shaded(hv[np.asarray(hand.faces)], COLORS[side], eye))
        tri = np.concatenate([g[0] for g in groups])
        col = np.concatenate([g[1] for g in groups])
        ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors=col, linewidths=0.1))
        allp = tri.reshape(-1, 3)
        c, h = (allp.max(0) + allp.min(0)) / 2, (allp.max(0) - allp.min(0)).max() / 2
        _frame_cube(ax, c, h, elev, azim)
        ax.set_title(f"{name} at {np.degrees(angle):.0f} deg ({b['split'][i]}, {b['domain'][i]}-domain)\n"
                     f"right hand red, left green{kind}", fontsize=7, pad=0)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.93, wspace=0, hspace=0.12)
    path = Path(path)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi))
    return path
