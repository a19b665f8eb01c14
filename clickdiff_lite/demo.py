"""``clickdiff-lite demo``: the README's main job. Clicks on an object -> ClickDiff grasps -> HTML + PNG + files.

What it does (:func:`run_demo`):

1. loads the bundled ClickDiff checkpoint (``data_samples/checkpoints/synthetic``: ``semantic_scm.pt`` and
   ``contact.pt``; any other folder with ``checkpoint=``). No checkpoint is an error that names the missing file
   and the command that trains it; there is no silent fallback.
2. samples ``n_points`` surface points of the object (a library name such as ``"mug"``, or any mesh file in
   metres, centred: its size is checked, its watertightness reported, its SDF grid built once and cached),
3. places the clicks (a clicks file, :func:`clickdiff_lite.io.load_clicks`, whose object is the default object; else
   :func:`default_clicks`: a tripod, thumb on one side of the object, index and middle fingers on the other) and
   turns them into a Semantic Contact Map with :class:`clickdiff_lite.contact.ClickSCM`,
4. generates ``samples`` grasps with :meth:`ClickDiff.generate_from_clicks` (Dual Generation Framework, paper
   Eq. 4; DDIM, seeded),
5. measures them (:func:`grasp_report`) and writes into ``out``:

   ``demo.html``          meshcat view (the viewer inlined: opens offline), grasp 1 shown, the others in its
                          "Scene" menu (tick ``hands/k`` to see grasp k+1)
   ``demo.png``           grasp 1 from three views, the SCM painted on the object, the clicks as dots
   ``demo_grasps.png``    every grasp, one panel each
   ``grasps.npz``         MANO parameters (S, 61), vertices (S, 778, 3), joints, contact maps (S, N), object
                          points (N, 3), SCM (N, 5), click points / fingers / radii (:meth:`Grasps.save
                          <clickdiff_lite.grasps.Grasps.save>`, with ``hand_<k>.obj`` / ``.ply``, ``object.ply``
                          and ``grasps.json``)
   ``clicks.json``        the clicks (:func:`clickdiff_lite.io.save_clicks`; ``--clicks`` reads it back), with
                          ``clicks.scm.npz``, the SCM they made
   ``metrics.json``       the numbers printed, and the object mesh's facts (``mesh``: vertices, faces, watertight,
                          size, file hash)

Metrics (all per grasp, then the mean over grasps):

- **click deviation** (mm): for each click, the distance from the clicked point to the nearest vertex of the
  clicked finger's fingertip region (its distal segment, ``hand.scm_labels``). It is the click-time analogue of
  the paper's CDev, which needs a ground-truth hand (there is none for clicks): CDev averages the distance of
  ground-truth contact vertices to their object points; here the "contacts" are the clicks
  (:func:`clickdiff_lite.metrics.click_deviation`, also what the click widget's status line reports).
- **penetration** (mm, %, cm^3): deepest hand vertex inside the object (SDF grid,
  :func:`clickdiff_lite.metrics.penetration_depth`) and the share of hand vertices inside it, and the hand/object
  intersection volume on 1 mm voxels against the object's mesh (:func:`clickdiff_lite.metrics.intersection_volume`,
  HALO's definition, ~20-40 ms per grasp; ``volume=False`` / ``--no-volume`` leaves it out; NaN for a grasp with
  more than 20 % of its vertices inside the object, which is not grasping it).
- **contact ratio** (%): grasps with a hand vertex inside or within 5 mm of the object
  (:func:`clickdiff_lite.metrics.contact_ratio`).
- **diversity** (mm): mean pairwise joint distance between the grasps (:func:`clickdiff_lite.metrics.diversity`).
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .errors import CheckpointError, InputError
from .grasps import json_safe
from .refine import CHOOSE_BEST_OF, choose_kwargs

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_OBJECT", "DEFAULT_SAMPLES", "TRAIN_COMMAND", "DemoResult", "default_clicks", "grasp_report",
           "load_demo_model", "run_demo", "format_report"]

#: The object of the demo: an unseen test object (its family never appears in the training data).
DEFAULT_OBJECT = "mug"
DEFAULT_SAMPLES = 4
#: Where the demo's model comes from, and how it is made.
CHECKPOINT_NAME = "synthetic"
TRAIN_COMMAND = "bash tools/train_bundled.sh synthetic"
#: How the demo generates (beyond the paper, labelled in its output): best-of-K candidates per grasp with the strict
#: refinement (:meth:`clickdiff_lite.refine.RefineConfig.strict`), which keeps the fingers out of thin walls, every
#: candidate refined and the lowest-energy ones kept. It costs about K times one refined sample;
#: ``ClickDiff.generate``'s own default is K = 1 with the default refinement (fast).
DEMO_BEST_OF = CHOOSE_BEST_OF  # the click widget's too (clickdiff_lite.refine.choose_kwargs)
#: Click radius of the default clicks (m), about a finger pad.
CLICK_RADIUS = 0.01
#: Voxel size of the intersection volume (m), and the share of hand vertices inside the object (%) above which
#: a grasp's volume is not computed (reported as NaN: such a hand is inside the object, not grasping it).
VOLUME_PITCH = 0.001
MAX_INSIDE_FOR_VOLUME = 20.0
#: Vertical offset of the index (+) and middle (-) clicks from the thumb's height (m).
FINGER_SPACING = 0.012


# ------------------------------------------------------------------------------------------------ the clicks
def default_clicks(points, radius: float = CLICK_RADIUS, spacing: float = FINGER_SPACING, band: float = 0.006):
    """A tripod grasp's clicks on an object: ``[(point (3,), finger name, radius), ...]`` (metres).

    Across the object's narrowest horizontal width (the horizontal direction ``d`` of least spread of the points,
    so a mug is gripped across its body, not along its handle), at the middle of its height ``z_c``: the thumb
    on the far side along ``-d`` at ``z_c``, the index finger on the far side along ``+d`` at ``z_c + spacing``
    and the middle finger there at ``z_c - spacing``. "Far side" = the object point within ``band`` of that
    height that lies farthest along the direction (the outer surface).

    Args: points (N, 3) object points, metres, object frame (+Z up).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 16:
        raise InputError(f"default_clicks needs object points (N, 3) with N >= 16, got shape {p.shape}.")
    xy = p[:, :2] - p[:, :2].mean(0)
    w, v = np.linalg.eigh(xy.T @ xy)
    d = v[:, 0]  # least spread
    d = d if d[1] >= 0 or abs(d[1]) < 1e-9 and d[0] >= 0 else -d  # a fixed sign (+y-ish) for reproducibility
    lo, hi = p[:, 2].min(), p[:, 2].max()
    zc = 0.5 * (lo + hi)
    spacing = min(spacing, 0.3 * (hi - lo))

    def far(direction, z):
        idx = np.flatnonzero(np.abs(p[:, 2] - z) < band)
        if len(idx) == 0:
            idx = np.argsort(np.abs(p[:, 2] - z))[:16]
        return p[idx[np.argmax(p[idx, :2] @ direction)]]

    return [(far(-d, zc), "thumb", radius), (far(d, zc + spacing), "index", radius),
            (far(d, zc - spacing), "middle", radius)]


# ------------------------------------------------------------------------------------------------ the model
def load_demo_model(checkpoint=None, device: str = "cpu"):
    """``ClickDiff.from_pretrained(checkpoint)``; the bundled one by default. A missing checkpoint raises
    :class:`CheckpointError` naming the missing file(s) and the command that trains the bundled one."""
    from .models.dual import ClickDiff
    from .pipeline import bundled_checkpoint_dir

    if checkpoint is None:
        folder = bundled_checkpoint_dir(CHECKPOINT_NAME)
        missing = [str(folder / f) for f in ("semantic_scm.pt", "contact.pt") if not (folder / f).is_file()]
        if missing:
            raise CheckpointError(
                f"clickdiff-lite demo needs the bundled ClickDiff checkpoint; missing {' and '.join(missing)}"
                + ("" if folder.is_dir() else " (the folder does not exist)")
                + f". Train it with `{TRAIN_COMMAND}` (writes semantic_scm.pt and contact.pt there), or pass "
                "--checkpoint DIR: a folder holding semantic_scm.pt and contact.pt, or a name under "
                "data_samples/checkpoints/ such as 'grab'.")
    try:
        return ClickDiff.from_pretrained(checkpoint, device=device)
    except CheckpointError as e:
        raise CheckpointError(f"clickdiff-lite demo could not load the checkpoint {checkpoint!r}: {e}") from e


# ------------------------------------------------------------------------------------------------ metrics
def grasp_report(vertices, joints, mesh, clicks, hand, *, sdf=None, volume: bool = True) -> dict:
    """The demo's numbers for S grasps of one object (see the module docstring): a dict of floats (means over
    grasps) and ``per_grasp`` lists. vertices (S, 778, 3), joints (S, 21, 3) metres, object frame; clicks: what
    :func:`clickdiff_lite.metrics.click_deviation` takes (:class:`~clickdiff_lite.contact.Click` objects). ``volume``:
    also the intersection volume (against ``mesh``, exact voxel inside tests; NaN when not computed). ``joints``
    may be None (a generator without joints: the diversity is then NaN); ``hand`` needs ``scm_labels`` (and
    ``faces_closed`` for the volume)."""
    import torch

    from . import metrics
    from .objects import sdf_grid

    v = torch.as_tensor(np.asarray(vertices), dtype=torch.float32)
    j = None if joints is None else torch.as_tensor(np.asarray(joints), dtype=torch.float32)
    sdf = sdf if sdf is not None else sdf_grid(mesh)
    dev = metrics.click_deviation(v, clicks, hand.scm_labels)
    with torch.no_grad():
        inside = (sdf.query(v) < 0).double().mean(1).numpy() * 100.0  # (S,) % of hand vertices in the object
    depth = metrics.penetration_depth(v, sdf, reduction="none")
    # intersection volume (voxels at VOLUME_PITCH inside both meshes); its cost grows with the overlap, so a hand
    # that is mostly inside the object (a failed grasp: the depth already says so) is not voxelised
    vol = np.array([metrics.intersection_volume(v[s:s + 1], hand.faces_closed, mesh, pitch=VOLUME_PITCH)
                    if volume and inside[s] <= MAX_INSIDE_FOR_VOLUME else float("nan") for s in range(len(v))])
    out = {
        "n_grasps": int(len(v)),
        "click_deviation_mm": float(dev.mean()),
        "click_deviation_max_mm": float(dev.max()),
        "penetration_depth_mm": float(depth.double().mean()),
        "intersection_volume_cm3": float(np.nanmean(vol)) if np.isfinite(vol).any() else float("nan"),
        "volume_pitch_mm": VOLUME_PITCH * 1000.0,
        "inside_vertices_pct": float(inside.mean()),
        "contact_ratio_pct": metrics.contact_ratio(v, sdf),
        "diversity_mm": metrics.diversity(j) if j is not None and len(v) > 1 else float("nan"),
        "per_grasp": {
            "click_deviation_mm": dev.round(2).tolist(),
            "penetration_depth_mm": [round(float(x), 2) for x in depth],
            "intersection_volume_cm3": [None if not np.isfinite(x) else round(float(x), 3) for x in vol],
            "inside_vertices_pct": [round(float(x), 1) for x in inside],
        },
    }
    return out


def format_report(r: dict) -> str:
    """The metrics as printed lines."""
    dev = np.asarray(r["per_grasp"]["click_deviation_mm"])
    lines = [
        f"  click deviation (CDev to the clicked points): {r['click_deviation_mm']:.1f} mm mean, "
        f"{r['click_deviation_max_mm']:.1f} mm worst click",
        "      per click (mean over grasps): " + ", ".join(f"{x:.1f}" for x in dev.mean(0)) + " mm",
        f"  penetration: deepest hand vertex {r['penetration_depth_mm']:.1f} mm inside the object, "
        f"{r['inside_vertices_pct']:.1f} % of hand vertices inside"
        + (f", intersection volume {r['intersection_volume_cm3']:.2f} cm^3 ({r['volume_pitch_mm']:.0f} mm voxels)"
           if np.isfinite(r["intersection_volume_cm3"]) else "") + " (means over grasps)",
        f"  contact ratio: {r['contact_ratio_pct']:.0f} % of grasps touch the object (<= 5 mm)",
    ]
    if np.isfinite(r.get("diversity_mm", float("nan"))):
        lines.append(f"  diversity: {r['diversity_mm']:.1f} mm mean pairwise joint distance")
    return "\n".join(lines)


def demo_generate_kwargs(best_of: int = DEMO_BEST_OF) -> dict:
    """The keyword arguments the demo adds to ``ClickDiff.generate_from_clicks``: ``best_of`` candidates, each
    refined with the strict refinement and the lowest-energy ones kept (``rank="refined"``), when ``best_of > 1``;
    else nothing (generate's defaults). The same as the click widget's (:func:`clickdiff_lite.refine.choose_kwargs`)."""
    return choose_kwargs(best_of)


# ------------------------------------------------------------------------------------------------ the job
@dataclass
class DemoResult:
    """What :func:`run_demo` made: the output files, the grasps, the numbers."""

    out_dir: Path
    files: dict
    report: dict
    grasps: object  # clickdiff_lite.grasps.Grasps
    clicks: list  # the clicks as applied: clickdiff_lite.contact.Click objects
    object_name: str
    seconds: float
    timings: dict = field(default_factory=dict)


def _figures(mesh, pts, scm, clicks, verts, hand, title: str, out_dir: Path) -> tuple[Path, Path]:
    from .viz import Figure, grasp_figure, plot_grasp, save_png

    cp = [np.asarray(c.point) for c in clicks]
    cf = [c.finger for c in clicks]
    fig = grasp_figure(mesh, verts[0], hand.faces, scm=scm, obj_points=pts, finger_labels=hand.finger_labels,
                       click_points=cp, click_fingers=cf, title=f"grasp 1 of {len(verts)}: {title}")
    png = save_png(fig, out_dir / "demo.png")
    S = len(verts)
    cols = min(S, 4)
    rows = int(np.ceil(S / cols))
    fig = Figure(figsize=(3.0 * cols, 3.0 * rows + 0.4))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
    for s, ax in enumerate(axes):
        if s >= S:
            ax.set_axis_off()
            continue
        plot_grasp(ax, mesh, verts[s], hand.faces, scm=scm, obj_points=pts, finger_labels=hand.finger_labels,
                   click_points=cp, click_fingers=cf, title=f"grasp {s + 1}", triad=s == 0)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    all_png = save_png(fig, out_dir / "demo_grasps.png", dpi=100)
    return png, all_png


def run_demo(out_dir="clickdiff_demo", object_name: Optional[str] = None, samples: int = DEFAULT_SAMPLES,
             seed: int = 0, *, checkpoint=None, clicks: Optional[Sequence] = None, n_points: int = 2048,
             steps: Optional[int] = None, volume: bool = True, progress: Optional[bool] = None, model=None,
             check_size: bool = True, best_of: int = DEMO_BEST_OF) -> DemoResult:
    """Run the demo (module docstring) and write its files into ``out_dir``. Returns :class:`DemoResult`.

    Args:
        object_name: a library object (``clickdiff_lite.objects.list_objects()``) or a mesh file (centred); None:
            the clicks file's object, else :data:`DEFAULT_OBJECT`.
        samples: grasps to generate (>= 1). seed: the point sampling, the model's point subset and all noise.
        checkpoint: None (bundled ``data_samples/checkpoints/synthetic``), a name under
            ``data_samples/checkpoints/`` or a folder; ``model``: an already loaded ClickDiff instead.
        clicks: :class:`~clickdiff_lite.contact.Click` objects (e.g. a widget's ``clicks``) or tuples
            ``(point (3,) or index, finger[, radius])``, or a clicks file (a path, or a
            :class:`~clickdiff_lite.io.ClickFile`); default :func:`default_clicks`.
        steps: DDIM steps (default: ClickDiff's). volume: also the intersection volume (~30 ms a grasp).
        best_of: candidates per grasp (:data:`DEMO_BEST_OF`, with the strict refinement; 1: ``generate``'s
            defaults, the default refinement, about K times faster).
        progress: ClickDiff.generate's (None: a progress bar only when the samples are generated in chunks).
        check_size: refuse a mesh whose size is implausible in metres (``clickdiff_lite.objects.check_object_size``).
    """
    import os

    from ._io import atomic_write_text
    from .contact.clicks import Click
    from .io import ClickFile, load_clicks, save_clicks
    from .objects import load_object, sample_points, sdf_grid
    from .objects.io import mesh_summary
    from .viz import show_grasp

    t0 = time.perf_counter()
    timings = {}
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError(f"samples must be a positive int (grasps to generate), got {samples!r}.")
    model = model if model is not None else load_demo_model(checkpoint)
    hand = model.hand()
    timings["load_model_s"] = time.perf_counter() - t0
    click_file = load_clicks(clicks) if isinstance(clicks, (str, os.PathLike)) else clicks
    if isinstance(click_file, ClickFile):
        object_name = click_file.object if object_name is None else object_name
        clicks = click_file.clicks
    object_name = DEFAULT_OBJECT if object_name is None else object_name
    mesh = load_object(object_name, center=True, check_size=check_size)
    name = str(mesh.metadata.get("name", object_name))
    facts = mesh_summary(mesh)
    if not facts["watertight"]:
        log.warning("the mesh %s is not watertight: inside tests (penetration, volume) are approximate there",
                    facts["source"] or name)
    if isinstance(click_file, ClickFile) and click_file.object_matches(mesh) is False:
        log.warning("the clicks in %s were made on another version of %s (its SHA-256 differs): they are snapped "
                    "to this mesh's surface", click_file.path, facts["source"])
    pts, nrm = sample_points(mesh, n_points, seed=seed)
    clicks = list(clicks) if clicks is not None else default_clicks(pts)
    t1 = time.perf_counter()
    sdf = sdf_grid(mesh)  # the refinement's penetration term and the report read the mesh's own SDF
    grasps = model.generate_from_clicks(pts, clicks, int(samples), normals=nrm, sdf=sdf, seed=int(seed),
                                        steps=steps, progress=progress, check_size=check_size,
                                        **demo_generate_kwargs(best_of))
    timings["generate_s"] = time.perf_counter() - t1
    info = grasps.info
    clicked = [Click.from_dict(d, k=k) for k, d in enumerate(info["clicks"])]
    verts = grasps.vertices.numpy()
    scm = grasps.scm.numpy() if grasps.scm is not None else None
    t1 = time.perf_counter()
    report = grasp_report(verts, grasps.joints.numpy(), mesh, clicked, hand, sdf=sdf, volume=volume)
    timings["metrics_s"] = time.perf_counter() - t1
    ckpt = getattr(model, "sources", {}).get("semantic") or "an in-memory model"
    hand_kind = "stand-in hand, not MANO" if hand.is_standin else "MANO hand"
    folder = Path(ckpt).parent if ckpt != "an in-memory model" else None
    where = "an in-memory model" if folder is None else (
        f"bundled '{folder.name}' checkpoint" if folder.parent.name == "checkpoints" else f"checkpoint {folder}")
    title = f"ClickDiff on the {name} ({hand_kind}; {where})"
    report.update(object=name, samples=int(samples), seed=int(seed), hand=hand_kind,
                  checkpoint=dict(getattr(model, "sources", {})), sampler=info.get("sampler"),
                  steps=info.get("steps"), n_points=int(n_points), n_points_model=info.get("n_points_model"),
                  clicks=[c.to_dict() for c in clicked], best_of=int(best_of), mesh=facts,
                  refinement=("strict, best of %d candidates (beyond the paper)" % best_of if best_of > 1 else
                              "default (beyond the paper)" if info.get("refined", True) else "none"))

    t1 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png, all_png = _figures(mesh, pts, scm, clicked, verts, hand, title, out)
    scene = show_grasp(mesh, verts, hand.faces, scm=scm, obj_points=pts, finger_labels=hand.finger_labels,
                       click_points=[np.asarray(c.point) for c in clicked], click_fingers=[c.finger for c in clicked])
    for s in range(1, len(verts)):
        scene.set_visible(f"hands/{s}", False)
    html = scene.to_html(out / "demo.html", title=f"clickdiff_lite demo: {name}",
                         caption=f"{title}. Grasp 1 of {len(verts)} shown; tick hands/1.. in the Scene menu "
                                 "for the others.")
    saved = grasps.save(out, mesh=mesh, metrics=report, clicks=clicked, extra=dict(
        obj_normals=np.asarray(nrm), click_points=np.stack([np.asarray(c.point) for c in clicked]),
        click_fingers=np.array([c.finger for c in clicked]), click_radii=np.array([c.radius for c in clicked]),
        hand_faces=np.asarray(hand.faces)))
    clicks_json = save_clicks(out / "clicks.json", clicked, mesh, scm=scm, obj_points=pts)
    timings["write_s"] = time.perf_counter() - t1
    seconds = time.perf_counter() - t0
    report["seconds"] = round(seconds, 2)
    report["timings_s"] = {k: round(v, 2) for k, v in timings.items()}
    metrics_path = atomic_write_text(out / "metrics.json", json.dumps(json_safe(report), indent=2) + "\n")
    files = {"html": Path(html), "png": Path(png), "grasps_png": Path(all_png), "npz": saved["npz"],
             "grasps_json": saved["json"], "clicks": Path(clicks_json), "metrics": Path(metrics_path)}
    return DemoResult(out, files, report, grasps, clicked, name, seconds, timings)


# ------------------------------------------------------------------------------------------------ the command
def configure_parser(p) -> None:
    """Flags of ``clickdiff-lite demo``."""
    import argparse

    from . import cli_types as T

    p.add_argument("--out", default="clickdiff_demo", type=T.out_dir, help="output folder (default: ./clickdiff_demo)")
    p.add_argument("--object", default=None, type=T.object_arg,
                   help="library object (see `clickdiff-lite info`) or a mesh file in metres (default: the --clicks "
                        f"file's object, else {DEFAULT_OBJECT})")
    p.add_argument("--clicks", default=None, metavar="FILE",
                   help="a clicks file (JSON, written by the click widget's Save, clickdiff_lite.io.save_clicks or an "
                        "earlier demo's clicks.json; default: a tripod grip)")
    p.add_argument("--samples", type=T.n_samples, default=DEFAULT_SAMPLES,
                   help=f"grasps to generate (default {DEFAULT_SAMPLES}, at most {T.MAX_SAMPLES})")
    p.add_argument("--seed", type=T.seed, default=0, help="seed of the point sampling and the diffusion noise (default 0)")
    p.add_argument("--checkpoint", default=None, type=T.checkpoint,
                   help="ClickDiff checkpoint folder or a name under data_samples/checkpoints/ (default: the bundled "
                        f"'{CHECKPOINT_NAME}')")
    p.add_argument("--steps", type=T.positive_int, default=None, help="DDIM steps (default: ClickDiff's default)")
    p.add_argument("--best-of", type=T.n_samples, default=DEMO_BEST_OF,
                   help=f"candidates per grasp, the best kept after the strict refinement (default {DEMO_BEST_OF}; "
                        "1: one sample each, generate's default refinement, faster)")
    p.add_argument("--no-volume", dest="volume", action="store_false",
                   help="leave out the hand/object intersection volume (1 mm voxels, ~30 ms per grasp)")
    p.add_argument("--volume", dest="volume", action="store_true", help=argparse.SUPPRESS)  # the old opt-in
    p.add_argument("--threads", type=T.threads, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--any-size", action="store_true",
                   help="accept a mesh whose size is implausible in metres (default: refuse, e.g. a mesh in mm)")


def main(args) -> int:
    """``clickdiff-lite demo``: run :func:`run_demo` and print the numbers and the output paths."""
    import torch

    if args.threads:
        torch.set_num_threads(int(args.threads))
    r = run_demo(args.out, args.object, args.samples, args.seed, checkpoint=args.checkpoint, steps=args.steps,
                 volume=args.volume, check_size=not getattr(args, "any_size", False),
                 best_of=getattr(args, "best_of", DEMO_BEST_OF), clicks=getattr(args, "clicks", None))
    rep = r.report
    print(f"clickdiff-lite demo: {rep['samples']} grasps of the {r.object_name} from {len(r.clicks)} clicks "
          f"({', '.join(c.finger_name for c in r.clicks)}), {rep['hand']}")
    m = rep["mesh"]
    where = m["source"] if m["sha256"] else f"{r.object_name} (library)"
    print(f"  object: {where}, {m['vertices']} vertices, {m['faces']} faces, {m['diagonal_m'] * 100:.1f} cm across, "
          + ("watertight" if m["watertight"] else "NOT watertight (inside tests approximate)"))
    print(f"  model: {rep['checkpoint'].get('semantic', '?')} + {rep['checkpoint'].get('contact', '?')}")
    print(f"  sampler: {rep['sampler']} {rep['steps']} steps on {rep['n_points_model']} of {rep['n_points']} "
          f"object points, seed {rep['seed']}; refinement: {rep['refinement']}")
    print(format_report(rep))
    print("wrote:")
    for key in ("html", "png", "grasps_png", "npz", "grasps_json", "clicks", "metrics"):
        print(f"  {r.files[key]}")
    print(f"done in {r.seconds:.1f} s (model {r.timings['load_model_s']:.1f} s, generate {r.timings['generate_s']:.1f} s, "
          f"metrics {r.timings['metrics_s']:.1f} s, files {r.timings['write_s']:.1f} s)")
    return 0
