"""Two-handed evaluation in the layout of the paper's Table 2 (ARCTIC): left / right / both hands, in-domain /
out-of-domain objects, MPJPE, MRRPE, CDev, Success Rate.

Protocol (``clickdiff-lite eval --data synthetic-bimanual|arctic``). For each ground-truth two-handed test grasp g
(object points O at its articulation, its 10-column SCM, both hands), every method generates ``n_per_condition``
two-handed grasps of O from g's SCM, each scored against g per hand with the one-hand metrics of
:func:`clickdiff_lite.evaluate.score` (MPJPE wrist-relative, CDev on the object's mesh vertices, Success Rate in
both modes, penetration, contact ratios, diversity; the object's SDF and mesh at the sample's articulation angle),
plus MRRPE (paper Eq. 13, :func:`clickdiff_lite.metrics.mrrpe`) between the roots of the left hand (l), the right
hand (r) and the object (o, the centroid of its points):

==========  ==================================================================================================
left        the left hand's metrics; MRRPE l->o
right       the right hand's metrics; MRRPE r->o
both        the mean of the two hands' metrics (each grasp has both); MRRPE l->r, l->o and r->o
==========  ==================================================================================================

Domains: "in" = held-out grasps of the training objects, "out" = objects never trained on (the synthetic data's
``domain`` of each grasp; ARCTIC's subject split keeps every object in training, so its test grasps are all "in").

Methods (raw diffusion samples, no refinement; both in the dual loop's default mode "mean-map", beyond the paper: the
paper's interleaved loop, Eq. 4, is ``EvalConfig(mode="interleaved")``):

- **Bimanual ClickDiff (joint)**: :class:`~clickdiff_lite.models.bimanual.BimanualClickDiff` (bundled:
  ``data_samples/checkpoints/synthetic_bimanual``), both hands in one 122-d diffusion from the 10-column SCM.
- **Independent hands (one-hand model)**: the bundled one-hand checkpoint (``data_samples/checkpoints/synthetic``,
  trained on single-hand grasps of other objects) applied to each hand alone: the right hand from the right SCM
  columns; the left hand by mirroring the object in x (``x -> -x``, with its normals), generating a *right* hand from
  the left SCM columns and mirroring that hand back (vertices and joints; the stand-in's left hand is the exact
  mirror image of its right hand, vertex for vertex, so the mirrored hand is a left hand of the left model's
  topology). The paper's GraspTTA rows play this part (a unimanual method applied to two hands).

The paper's numbers are printed beside ours, marked not comparable one to one: real MANO and real ARCTIC captures
there, a stand-in hand and synthetic grasps (or our ARCTIC frame selection) here.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from .errors import InputError
from .evaluate import METRIC_KEYS, EvalConfig, ObjectSDFs, generate_for_conditions, score, select_conditions

__all__ = ["PAPER_TABLE2", "PAPER_NOTE", "BIMANUAL_METHODS", "TABLE2_KEYS", "EXTRA_KEYS", "BimanualReport",
           "bimanual_sdfs", "generate_bimanual_for_conditions", "independent_hands_for_conditions",
           "score_bimanual", "evaluate_bimanual", "format_table2", "DOMAINS", "HAND_ROWS"]

#: Rows of Table 2.
DOMAINS = ("in", "out")
HAND_ROWS = ("left", "right", "both")

#: The paper's Table 2 (ARCTIC): method -> (domain, hand row) -> MPJPE, MRRPE, CDev (mm), Success Rate (%).
PAPER_TABLE2: dict[str, dict[tuple[str, str], tuple[float, float, float, float]]] = {
    "ClickDiff (SCM)": {("in", "left"): (39.48, 66.79, 70.27, 81.44), ("in", "right"): (37.58, 65.02, 65.16, 82.78),
                        ("in", "both"): (38.53, 65.91, 67.75, 82.11), ("out", "left"): (47.16, 102.54, 92.06, 84.01),
                        ("out", "right"): (48.21, 84.60, 92.10, 72.87), ("out", "both"): (47.69, 93.57, 92.08, 78.44)},
    "ClickDiff (w/o SCM)": {("in", "left"): (48.65, 75.72, 77.67, 78.46), ("in", "right"): (43.35, 69.54, 78.97, 79.23),
                            ("in", "both"): (46.00, 72.63, 78.32, 78.85),
                            ("out", "left"): (51.78, 119.20, 112.35, 79.16),
                            ("out", "right"): (53.39, 90.36, 102.12, 70.68),
                            ("out", "both"): (52.59, 104.78, 107.24, 74.92)},
    "GraspTTA": {("in", "left"): (61.57, 1183.05, 1174.30, 53.41), ("in", "right"): (54.13, 678.45, 657.08, 50.64),
                 ("in", "both"): (57.85, 930.75, 915.69, 52.03), ("out", "left"): (51.53, 876.59, 1007.14, 58.89),
                 ("out", "right"): (57.61, 612.74, 571.70, 50.72), ("out", "both"): (54.57, 749.15, 789.42, 54.81)},
}
PAPER_NOTE = ("paper Table 2 (real MANO, ARCTIC): not comparable one to one (stand-in hand, synthetic two-handed "
              "grasps on procedural articulated objects)")

#: Method names of the report.
BIMANUAL_METHODS = ("Bimanual ClickDiff (joint)", "Independent hands (one-hand model)")

#: Table 2 columns: key -> label.
TABLE2_KEYS = {
    "mpjpe_mm": "MPJPE (mm)",
    "mrrpe_lr_mm": "MRRPE l->r (mm)",
    "mrrpe_lo_mm": "MRRPE l->o (mm)",
    "mrrpe_ro_mm": "MRRPE r->o (mm)",
    "cdev_mm": "CDev (mm)",
    "sr_precision_pct": "SR |A∩B|/|A| (%)",
    "sr_iou_pct": "SR IoU (%)",
}
#: The single-hand table's other metrics (:data:`clickdiff_lite.evaluate.METRIC_KEYS` names them in full), per hand
#: row: key -> short column label.
EXTRA_KEYS = {"cdev_samples_mm": "CDev samples (mm)", "penetration_cm": "Penetration (cm)", "inside_pct": "Inside (%)",
              "contact_ratio_pct": "Contact 5 mm (%)", "contact_ratio_pen_pct": "Contact pen. (%)",
              "diversity_mm": "Diversity (mm)"}


@dataclass
class BimanualReport:
    """What :func:`evaluate_bimanual` returns: ``methods`` name -> domain -> hand row -> metrics (the keys of
    :data:`TABLE2_KEYS` and :data:`EXTRA_KEYS`, ``n_conditions``, ``n_grasps``), ``seconds`` per method."""

    data: str
    split: str
    methods: dict[str, dict[str, dict[str, dict[str, Any]]]]
    config: dict[str, Any]
    notes: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> str:
        from .evaluate import _jsonable

        paper = {m: {f"{d}/{h}": dict(zip(("mpjpe_mm", "mrrpe_mm", "cdev_mm", "sr_pct"), v)) for (d, h), v in t.items()}
                 for m, t in PAPER_TABLE2.items()}
        return json.dumps(_jsonable({**asdict(self), "paper_table2": paper, "paper_note": PAPER_NOTE}), indent=2)

    def write_json(self, path) -> Path:
        from ._io import atomic_write_text

        return atomic_write_text(Path(path), self.to_json())

    @classmethod
    def from_json(cls, path) -> "BimanualReport":
        d = json.loads(Path(path).read_text())
        return cls(**{k: d[k] for k in ("data", "split", "methods", "config", "notes", "seconds")})


# ------------------------------------------------------------------------------------------------ objects
def _keys(samples) -> list[str]:
    """One key per sample, ``name@angle``: the object *at its articulation* (the SDF differs with the angle)."""
    return [f"{n}@{float(a):.5f}" for n, a in zip(samples.object_names, samples.articulation.tolist())]


def bimanual_sdfs(samples, shape_of) -> ObjectSDFs:
    """:class:`~clickdiff_lite.evaluate.ObjectSDFs` of two-handed samples: one SDF grid and mesh per object and
    articulation angle (``shape_of(name).mesh(angle)``, the centred object frame of the samples; grids cached on
    disk by ``objects.sdf_grid``), keyed ``name@angle`` (:func:`_keys`)."""
    meshes = {k: (n, float(a)) for k, n, a in zip(_keys(samples), samples.object_names, samples.articulation.tolist())}
    return ObjectSDFs.from_meshes(_keys(samples), lambda k: shape_of(meshes[k][0]).mesh(meshes[k][1]))


def _hand_samples(samples, side: str):
    """One hand's view (``BimanualSamples.one_hand``) with the ``name@angle`` keys as object names (for ``score``)."""
    return replace(samples.one_hand(side), object_names=_keys(samples))


# ------------------------------------------------------------------------------------------------ methods
@torch.no_grad()
def generate_bimanual_for_conditions(model, cond_samples, rows: torch.Tensor, cfg: EvalConfig):
    """``cfg.n_per_condition`` two-handed grasps per sample ``rows`` of ``cond_samples`` (at the model's N), batched
    (``cfg.batch`` grasps per :meth:`BimanualClickDiff.sample_batch` call, chunk k seeded ``cfg.seed + k``):
    (vertices (R, K, 2, 778, 3), joints (R, K, 2, 21, 3), seconds)."""
    K = cfg.n_per_condition
    per_call = max(1, cfg.batch // K)
    params = []
    t0 = time.perf_counter()
    for k, i in enumerate(range(0, len(rows), per_call)):
        rep = rows[i:i + per_call].repeat_interleave(K)
        g = torch.Generator().manual_seed(cfg.seed + k)
        _, p = model.sample_batch(cond_samples.obj_points[rep], cond_samples.scm[rep], sampler=cfg.sampler,
                                  steps=cfg.steps, generator=g, mode=cfg.mode or "mean-map")
        params.append(p.cpu())
    seconds = time.perf_counter() - t0
    v, j = model.contact.hand_output(torch.cat(params).to(model.device))
    R = len(rows)
    return v.cpu().reshape(R, K, 2, *v.shape[2:]), j.cpu().reshape(R, K, 2, *j.shape[2:]), seconds


def _mirror_x(x: torch.Tensor) -> torch.Tensor:
    """Points (..., 3) mirrored through the plane x = 0."""
    return x * torch.tensor([-1.0, 1.0, 1.0], dtype=x.dtype)


@torch.no_grad()
def independent_hands_for_conditions(model, cond_samples, rows: torch.Tensor, cfg: EvalConfig):
    """The independent-hands baseline (module docstring) with a one-hand :class:`~clickdiff_lite.ClickDiff`
    ``model`` on two-handed ``cond_samples`` at its N: the right hand from the right SCM columns, the left hand as
    the mirror image of a right hand generated on the x-mirrored object from the left SCM columns. Returns
    (vertices (R, K, 2, 778, 3), joints (R, K, 2, 21, 3), seconds), hand order right, left."""
    right = cond_samples.one_hand("right")
    left = cond_samples.one_hand("left")
    left = replace(left, obj_points=_mirror_x(left.obj_points), obj_normals=_mirror_x(left.obj_normals))
    _, vr, jr, sr = generate_for_conditions(model, right, rows, cfg)
    _, vl, jl, sl = generate_for_conditions(model, left, rows, cfg)
    return torch.stack([vr, _mirror_x(vl)], 2), torch.stack([jr, _mirror_x(jl)], 2), sr + sl


# ------------------------------------------------------------------------------------------------ scoring
def _mean_of(*values: float) -> float:
    """The mean of the finite values (NaN, e.g. a diversity of one grasp per condition, when none is)."""
    ok = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(ok)) if ok else float("nan")


def score_bimanual(vertices: torch.Tensor, joints: torch.Tensor, metric_samples, rows: torch.Tensor,
                   sdfs: ObjectSDFs) -> dict[str, dict[str, Any]]:
    """Table 2 rows of generated two-handed grasps (R, K, 2, ...) against ``metric_samples[rows]``: hand row ->
    metrics (module docstring; ``score`` per hand without the intersection volume, MRRPE from the wrists and the
    object's point centroid)."""
    from .metrics import hand_root, mrrpe, object_root

    R, K = vertices.shape[:2]
    rep = rows.repeat_interleave(K)
    out = {}
    for h, side in enumerate(("right", "left")):
        s = score(vertices[:, :, h], joints[:, :, h], _hand_samples(metric_samples, side), rows, sdfs, volume=False)
        out[side] = {k: s[k] for k in (*TABLE2_KEYS, *EXTRA_KEYS, "n_conditions", "n_grasps") if k in s}
    pred = {side: hand_root(joints[:, :, h].reshape(R * K, -1, 3)) for h, side in enumerate(("right", "left"))}
    gt = {side: hand_root(metric_samples.hand_joints[rep, h]) for h, side in enumerate(("right", "left"))}
    pred["object"] = gt["object"] = object_root(metric_samples.obj_points[rep])
    rr = {f"mrrpe_{a[0]}{b[0]}_mm": mrrpe(pred[a], pred[b], gt[a], gt[b])
          for a, b in (("left", "right"), ("left", "object"), ("right", "object"))}
    out["left"]["mrrpe_lo_mm"] = rr["mrrpe_lo_mm"]
    out["right"]["mrrpe_ro_mm"] = rr["mrrpe_ro_mm"]
    both = {k: _mean_of(out["left"][k], out["right"][k]) for k in (*TABLE2_KEYS, *EXTRA_KEYS)
            if k in out["left"] and k in out["right"]}
    out["both"] = {**both, **rr, "n_conditions": int(R), "n_grasps": int(R * K)}
    return out


# ------------------------------------------------------------------------------------------------ entry
def _domains(samples) -> list[str]:
    """Each sample's domain: the synthetic data's own ("in" | "out"); ARCTIC: "in" (every object is trained on)."""
    d = samples.meta.get("domain")
    return [str(x) for x in d] if d is not None and len(d) == len(samples) else ["in"] * len(samples)


def evaluate_bimanual(data: str = "synthetic-bimanual", split: str = "test", *, cfg: EvalConfig = EvalConfig(),
                      model=None, one_hand=None, folder=None, root=None, baseline: bool = True,
                      **source_options) -> BimanualReport:
    """Table 2 for ``data`` ("synthetic-bimanual" | "arctic", the latter under ``CLICKDIFF_ARCTIC_DIR`` or ``root``).

    model: a :class:`~clickdiff_lite.models.bimanual.BimanualClickDiff` (default: ``from_pretrained(folder)``, the
    bundled checkpoint); one_hand: the one-hand :class:`~clickdiff_lite.ClickDiff` of the independent-hands baseline
    (default: the bundled synthetic checkpoint; ``baseline=False`` leaves it out). ``cfg``: n_per_condition,
    max_per_object (per object, evenly spaced), sampler / steps / mode, batch, metric_points, seed (the rest of
    :class:`~clickdiff_lite.evaluate.EvalConfig` does not apply: raw samples, no volume). ``source_options`` go to
    the data source (``load_samples``; ARCTIC: ``selection=ArcticSelection(...)``, ``subjects``)."""
    from .data import load_samples
    from .data.bimanual import BIMANUAL_SOURCES, bimanual_records
    from .models.bimanual import BimanualClickDiff

    if data not in BIMANUAL_SOURCES:
        raise InputError(f"data must be one of {BIMANUAL_SOURCES} (the two-handed sources), got {data!r}.")
    t_all = time.perf_counter()
    def samples_at(n: int):
        return load_samples(data, split, n_points=n, root=root, **source_options)

    metric = samples_at(cfg.metric_points)  # first: a missing ARCTIC folder is the first error
    model = model if model is not None else BimanualClickDiff.from_pretrained(folder)
    cond = metric if model.n_points == metric.n_points else samples_at(model.n_points)
    sdfs = bimanual_sdfs(metric, bimanual_records(data, split, root, **source_options).shape)
    domains = _domains(metric)
    rows_all = select_conditions(metric.object_names, cfg.max_per_object)
    methods = {BIMANUAL_METHODS[0]: lambda r: generate_bimanual_for_conditions(model, cond, r, cfg)}
    if baseline:
        from .models.dual import ClickDiff

        one_hand = one_hand if one_hand is not None else ClickDiff.from_pretrained(None)
        base_cond = next((s for s in (cond, metric) if s.n_points == one_hand.n_points), None) or \
            samples_at(one_hand.n_points)
        methods[BIMANUAL_METHODS[1]] = lambda r: independent_hands_for_conditions(one_hand, base_cond, r, cfg)
    out: dict[str, dict] = {m: {} for m in methods}
    seconds: dict[str, float] = {m: 0.0 for m in methods}
    for dom in DOMAINS:
        rows = rows_all[torch.tensor([domains[i] == dom for i in rows_all.tolist()], dtype=torch.bool)]
        if len(rows) == 0:
            continue
        for name, run in methods.items():
            v, j, sec = run(rows)
            seconds[name] += sec
            out[name][dom] = score_bimanual(v, j, metric, rows, sdfs)
    hand = model.hand("right")
    notes = [f"{'stand-in hand (not MANO)' if hand.is_standin else 'MANO'}; raw diffusion samples (no refinement); {cfg.sampler} {cfg.steps or 'default'} steps, mode {cfg.mode or 'mean-map'}; "
             f"{cfg.n_per_condition} grasps per test grasp's SCM, at most {cfg.max_per_object} test grasps per object",
             "SR: |A∩B|/|A| (precision, our reading of the paper), IoU beside it; CDev on the object's mesh vertices "
             "at the sample's articulation; MRRPE from the wrists and the object's point centroid",
             "Independent hands: the bundled one-hand checkpoint per hand, the left one generated as a right hand on "
             "the x-mirrored object and mirrored back (clickdiff_lite.evaluate_bimanual)",
             PAPER_NOTE]
    if data == "arctic":
        notes.append("ARCTIC: subject split (s10 test), every object also in training, so only in-domain rows")
    seconds["total"] = time.perf_counter() - t_all
    return BimanualReport(data=data, split=split, methods=out, seconds=seconds, notes=notes,
                          config={**asdict(cfg), "n_points_model": model.n_points, "sources": dict(model.sources)})


def _fmt(x) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.2f}"


def format_table2(report: BimanualReport, paper_method: str = "ClickDiff (SCM)") -> str:
    """The report in Table 2's layout: one line per (domain, hand row, method), the Table 2 columns, then the
    paper's figures of ``paper_method`` and GraspTTA for that (domain, hand) (not comparable one to one); below,
    the single-hand table's other metrics (:data:`EXTRA_KEYS`) per hand row."""
    cols = list(TABLE2_KEYS.values())
    paper_cols = ["paper MPJPE", "paper MRRPE", "paper CDev", "paper SR"]
    width = max(len(m) for m in report.methods) + 2
    head = f"{'domain':<7}{'hand':<7}{'method':<{width}}" + "".join(f"{c:>17}" for c in cols)
    lines = [f"Table 2 layout: {report.data} / {report.split} (bimanual)", *[f"  note: {n}" for n in report.notes],
             "", head + " | " + "".join(f"{c:>13}" for c in paper_cols), "-" * (len(head) + 3 + 13 * len(paper_cols))]
    for dom in DOMAINS:
        for hand in HAND_ROWS:
            for m, per in report.methods.items():
                row = per.get(dom, {}).get(hand)
                if row is None:
                    continue
                lines.append(f"{dom:<7}{hand:<7}{m:<{width}}" + "".join(f"{_fmt(row.get(k)):>17}" for k in TABLE2_KEYS))
            for pm in (paper_method, "GraspTTA"):
                ref = PAPER_TABLE2.get(pm, {}).get((dom, hand))
                if ref is not None and any(dom in per for per in report.methods.values()):
                    lines.append(f"{'':<14}{'(paper: ' + pm + ')':<{width}}" + "".join(f"{'':>17}" for _ in cols)
                                 + " | " + "".join(f"{v:>13.2f}" for v in ref))
    lines += ["", "Single-hand table metrics per hand row: " + "; ".join(f"{v} = {METRIC_KEYS[k]}"
                                                                       for k, v in EXTRA_KEYS.items())]
    head2 = f"{'domain':<7}{'hand':<7}{'method':<{width}}" + "".join(f"{v:>20}" for v in EXTRA_KEYS.values())
    lines += [head2, "-" * len(head2)]
    for dom in DOMAINS:
        for hand in HAND_ROWS:
            for m, per in report.methods.items():
                row = per.get(dom, {}).get(hand)
                if row is not None:
                    lines.append(f"{dom:<7}{hand:<7}{m:<{width}}"
                                 + "".join(f"{_fmt(row.get(k)):>20}" for k in EXTRA_KEYS))
    lines.append("")
    lines.append("grasps scored per method and domain: " + ", ".join(
        f"{m} {dom} {per[dom]['both']['n_grasps']}" for m, per in report.methods.items() for dom in per))
    return "\n".join(lines)


def main(data: str, split: str, cfg: EvalConfig, *, folder=None, root=None, json_path: Optional[str] = None) -> str:
    """``clickdiff-lite eval --data synthetic-bimanual|arctic``: the table (and the JSON at ``json_path``)."""
    report = evaluate_bimanual(data, split, cfg=cfg, folder=folder, root=root)
    text = format_table2(report)
    if json_path:
        text += f"\nwrote {report.write_json(json_path)}"
    return text
