"""How far a change could take issue 12's unmet numbers: oracle bounds for the contact and the semantic module.

    python tools/headroom.py [--data grab|synthetic] [--checkpoint DIR] [--contact-file contact_map_only.pt]
                             [--per-object 30] [--k 16] [--train-per-object 10] [--threads 1]

1. The contact module given the ground-truth contact map (the "given the GT map" row of ``clickdiff-lite eval``,
   raw DDIM-40 samples, no refinement): K samples per condition, then
   - the mean CDev of single samples (the eval row's number);
   - best-of-k chosen by the ground truth itself (:func:`clickdiff_lite.headroom.oracle_best_of`): no ranking of k
     samples can do better;
   - best-of-K ranked by a fair score (each sample's own contact map against the given map, mean squared
     difference: what a best-of-K could use without the ground truth);
   - the global orientation error (:func:`~clickdiff_lite.headroom.rotation_error_deg`) and the CDev left when an
     oracle moves each hand rigidly onto the ground truth (:func:`~clickdiff_lite.headroom.rigid_oracle`).
2. The semantic module's map against the SCM-derived map (``clickdiff-lite eval``'s contact-map table) on the test
   and the train split: which ground-truth contacts the SCM misses and how precise the semantic module's own added
   points are, against the precision they must have to raise the IoU
   (:func:`~clickdiff_lite.headroom.map_headroom`), and how precise the points are that a geometric rule on the
   SCM alone adds (:func:`~clickdiff_lite.headroom.scm_rules`: a dilation, filled holes).

CDev here is on the metrics' 2048 surface samples (``clickdiff-lite eval``'s "CDev on surface samples" row; within
0.1 mm of the mesh-vertex row). About 3 min on one thread for GRAB. Figures of the bundled checkpoints:
``docs/headroom.md``.
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import torch


def contact_rows(model, data: str, per_object: int, k: int) -> dict[str, float]:
    """Part 1 of the module docstring on the test split of ``data``: a dict of mm / degree figures."""
    from clickdiff_lite import evaluate as E
    from clickdiff_lite.contact import contact_heatmap
    from clickdiff_lite.contact.distance import contact_distance
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.headroom import oracle_best_of, rigid_oracle, rotation_error_deg
    from clickdiff_lite.metrics import cdev

    metric = load_samples(data, "test", E.EvalConfig().metric_points)
    cond = load_samples(data, "test", model.n_points)
    rows = E.select_conditions(metric.object_names, per_object)
    cfg = replace(E.EvalConfig(), n_per_condition=k)
    _, v, _, _ = E.generate_for_conditions(model, cond, rows, cfg, contact_maps=cond.contact_heatmap)
    R = len(rows)
    gt = model.hand()(metric.mano[rows]).vertices                                    # (R, 778, 3)
    obj = metric.obj_points[rows]
    per = torch.stack([cdev(v[:, i], gt, obj, reduction="none") for i in range(k)], 1)   # (R, K) mm
    given = cond.contact_heatmap[rows]
    own = torch.stack([((contact_heatmap(contact_distance(cond.obj_points[rows], v[:, i])) - given) ** 2).mean(-1)
                       for i in range(k)], 1)                                         # (R, K)
    fair = per[torch.arange(R), own.argmin(1)]
    flat_v, flat_gt = v.reshape(R * k, -1, 3), gt[:, None].expand(-1, k, -1, -1).reshape(R * k, -1, 3)
    flat_obj = obj[:, None].expand(-1, k, -1, -1).reshape(R * k, -1, 3)
    ang = rotation_error_deg(flat_v, flat_gt).float()
    q = torch.quantile(ang, torch.tensor([0.25, 0.5, 0.75]))
    out = {"conditions": float(R), "samples per condition": float(k), "CDev, single samples (mm)": float(per.nanmean())}
    for kk, val in oracle_best_of(per, sorted({1, 4, k})).items():
        if kk > 1:
            out[f"CDev, best of {kk} chosen by the ground truth (oracle, mm)"] = val
    out[f"CDev, best of {k} ranked by its own map vs the given map (fair, mm)"] = float(fair.nanmean())
    out["orientation error, quartiles (deg)"] = (float(q[0]), float(q[1]), float(q[2]))
    out["CDev after an oracle rigid move onto the ground truth (mm)"] = cdev(rigid_oracle(flat_v, flat_gt), flat_gt,
                                                                            flat_obj)
    return out


def map_rows(model, data: str, split: str, per_object: int) -> dict[str, float]:
    """Part 2 of the module docstring on ``split``: the IoUs and :func:`map_headroom`'s figures."""
    from clickdiff_lite import evaluate as E
    from clickdiff_lite.contact import scm_heatmap
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.headroom import map_headroom, scm_rules

    cond = load_samples(data, split, model.n_points)
    rows = E.select_conditions(cond.object_names, per_object)
    cfg = E.EvalConfig()
    *_, heats = E.generate_for_conditions(model, cond, rows, cfg, return_maps=True)   # (R, K, n)
    R, K, n = heats.shape
    gt = cond.contact_heatmap[rows]
    scm_map = scm_heatmap(cond.obj_points[rows], cond.scm[rows])
    out = {"conditions": float(R),
           "IoU, semantic module's map": E.map_quality(heats, gt[:, None])["iou"],
           "IoU, SCM-derived map": E.map_quality(scm_map, gt)["iou"]}
    scm_set = cond.scm[rows].amax(-1) > 0.5                                            # (R, n) touched points
    rep = lambda x: x[:, None].expand(-1, K, -1).reshape(R * K, n)  # noqa: E731 - one line, used twice
    h = map_headroom(heats.reshape(R * K, n), rep(gt), rep(scm_set))
    out["SCM points that are ground-truth contacts (%)"] = h.pop("scm_in_gt_pct")
    out["ground-truth contacts the SCM does not mark (%)"] = h.pop("gt_outside_scm_pct")
    out["break-even precision of added points"] = h.pop("break_even_precision")
    for key, val in h.items():
        kind, t = key.rsplit("_at_", 1)
        label = "precision of" if kind == "precision" else "count of"
        out[f"{label} the module's points above {t} outside the SCM"] = val
    G = gt > 0.75
    out["IoU, the SCM set itself (the touched points, no 5 mm ramp)"] = E.map_quality(scm_set.float(), gt)["iou"]
    for name, added in scm_rules(cond.obj_points[rows], scm_set).items():   # no model: the SCM's geometry alone
        n_added = int(added.sum())
        out[f"precision of a rule's added points: {name}"] = float(G[added].double().mean()) if n_added else float("nan")
        out[f"IoU, the SCM set and {name}"] = E.map_quality((scm_set | added).float(), gt)["iou"]
    return out


def _print(title: str, rows: dict) -> None:
    print(title)
    for key, val in rows.items():
        txt = " / ".join(f"{x:.1f}" for x in val) if isinstance(val, tuple) else (
            f"{val:.0f}" if key.startswith(("conditions", "samples", "count")) else
            f"{val:.4f}" if key.startswith(("IoU", "break", "precision")) else f"{val:.1f}")
        print(f"  {key:72s} {txt}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="grab", choices=("grab", "synthetic"))
    ap.add_argument("--checkpoint", default=None, help="checkpoint folder (default: the bundled one of --data)")
    ap.add_argument("--contact-file", default=None,
                    help="the contact module's file in the folder (default contact.pt; contact_map_only.pt: the "
                         "paper's)")
    ap.add_argument("--per-object", type=int, default=30, help="test conditions per object (the eval's default)")
    ap.add_argument("--k", type=int, default=16, help="samples per condition for the best-of-k oracle")
    ap.add_argument("--train-per-object", type=int, default=10, help="train conditions per object (maps only)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from clickdiff_lite.models.dual import ClickDiff

    model = ClickDiff.from_pretrained(args.checkpoint or args.data, contact_file=args.contact_file)
    print(f"{args.data}, stand-in hand, raw DDIM-40 samples, seed 0")
    _print("1. contact module given the ground-truth map (test)",
           contact_rows(model, args.data, args.per_object, args.k))
    for split, per in (("test", args.per_object), ("train", args.train_per_object)):
        _print(f"2. semantic module's map vs the SCM-derived map ({split}; heat > 0.75)",
               map_rows(model, args.data, split, per))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
