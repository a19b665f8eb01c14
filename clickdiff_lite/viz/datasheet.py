"""The bundled dataset's datasheet written to disk: ``data_samples/README.md`` (the numbers,
:mod:`clickdiff_lite.data.datasheet`) and its gallery picture (a few grasps drawn on their objects).

```
write_datasheet(npz_path, readme=None, gallery=None) -> Path    README.md (+ gallery PNG), atomically
render_gallery(npz_path, path, ...) -> Path                    a few grasps on several objects (PNG)
```
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_write_text
from ..constants import FINGERS, N_FINGERS
from ..data.datasheet import datasheet_stats, default_paths, pick_grasps, render_markdown


def _view_for(hand_vertices: np.ndarray) -> tuple:
    """(elev, azim) degrees looking across the grasp: the camera a quarter turn around the object from the hand
    (a view from the hand's side shows mostly the back of the hand), a little above."""
    c = hand_vertices.mean(0)
    az = float(np.degrees(np.arctan2(c[1], c[0])))
    return (20.0, az + 80.0)


def render_gallery(npz_path, path, *, n_objects: int = 8, per_object: int = 1, columns: int = 4, seed: int = 0,
                   hand=None, dpi: int = 90, title: str = "Bundled synthetic grasps") -> Path:
    """PNG of ``per_object`` grasps on each of ``n_objects`` objects (training and unseen test objects), the hand
    coloured by finger; returns the path. The grasps are a seeded random choice (not the best ones)."""
    import torch
    from matplotlib.patches import Patch

    from ..data.bundle import read_bundle
    from ..objects import load_object
    from . import colors as C
    from .figures import Figure, plot_grasp, save_png

    b = read_bundle(npz_path)
    objects, split = np.asarray(b["object"]).astype(str), np.asarray(b["split"]).astype(str)
    key = "scm_touching" if "scm_touching" in b else "touching"
    score = np.zeros(len(objects))  # no ranking: seeded random grasps, so the gallery shows typical ones
    if hand is None:
        from ..hand import load_hand

        hand = load_hand()
    picks = [(n, i) for n, idx in pick_grasps(objects, split, score, n_objects, per_object, seed) for i in idx]
    rows = max(1, int(np.ceil(len(picks) / columns)))
    fig = Figure(figsize=(2.6 * columns, 2.7 * rows + 0.6))
    axes = fig.subplots(rows, columns, squeeze=False).ravel()
    with torch.no_grad():
        verts = hand(torch.as_tensor(np.asarray(b["params"])[[i for _, i in picks]])).vertices.numpy() if picks else []
    for ax, (name, i), v in zip(axes, picks, verts):
        fingers = "+".join(FINGERS[f][0].upper() for f in range(N_FINGERS) if b[key][i][f])
        plot_grasp(ax, load_object(name), v, hand.faces, finger_labels=hand.finger_labels, view=_view_for(v),
                   title=f"{name} ({split[i]})\n{fingers}, pen. {float(b['penetration_mm'][i]):.1f} mm", triad=False)
    for ax in axes[len(picks):]:
        ax.axis("off")
    handles = [Patch(color=C.FINGER_RGB[f], label=nm) for f, nm in enumerate(FINGERS)] + [Patch(color=C.PALM_RGB, label="palm")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    label = "stand-in hand, not MANO" if getattr(hand, "is_standin", True) else "MANO hand"
    fig.suptitle(f"{title}, seeded random picks ({label}); letters = touching fingers", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.95))
    return save_png(fig, path, dpi=dpi)


def write_datasheet(npz_path, readme=None, gallery=None, *, hand=None, with_gallery: bool = True) -> Path:
    """Write the datasheet (``data_samples/README.md`` by default) and the gallery PNG; returns the README path."""
    npz = Path(npz_path)
    d_readme, d_gallery = default_paths(npz)
    readme = Path(readme) if readme is not None else d_readme
    gallery = Path(gallery) if gallery is not None else d_gallery
    if hand is None:
        from ..hand import load_hand

        hand = load_hand()
    st = datasheet_stats(npz, hand=hand)
    rel = None
    if with_gallery and st["n"]:
        render_gallery(npz, gallery, hand=hand,
                       title="Bundled synthetic grasps" if st.get("bundled", True) else f"Synthetic grasps ({npz.parent})")
        try:
            rel = gallery.resolve().relative_to(readme.parent.resolve()).as_posix()
        except ValueError:
            rel = gallery.resolve().as_posix()
    atomic_write_text(readme, render_markdown(st, rel))
    return readme
