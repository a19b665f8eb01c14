"""What the refinement's contact / penetration trade buys: issue 12's Success Rate (IoU mode) against penetration.

    python tools/refine_frontier.py [--data grab|synthetic] [--variant "pen_margin=-0.002,w_cover=150" ...]
                                    [--per-object 30] [--threads 1] [--json F]

Generates the eval's raw samples once (``clickdiff-lite eval``'s conditions, seed and sampler: DDIM 40, 4 grasps per
condition, ``EvalConfig()``), then refines them with the default :class:`~clickdiff_lite.refine.RefineConfig` and with
each variant (fields of ``RefineConfig`` overridden, ``name=value`` pairs joined by commas) and scores each as ``eval``
scores its "+ refinement" row: CDev, MPJPE, Success Rate (IoU mode), penetration depth, hand vertices inside.

The default variants are the frontier of ``docs/headroom.md`` part 3: a negative ``pen_margin`` lets the skin press
that far into the object (GRAB's real grasps sit about 5 mm in on the stand-in hand, so their contact sets are deep
ones), stronger cover / touch terms press the fingers onto their SCM patches. Each variant takes about 3.5 minutes on
one thread for GRAB (150 conditions x 4 grasps), the raw samples about 20 s. The default row equals ``eval``'s.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields, replace

import torch

#: docs/headroom.md part 3, measured on GRAB test 2026-12-17
DEFAULT_VARIANTS = (
    "pen_margin=-0.001",
    "pen_margin=-0.002",
    "pen_margin=-0.003",
    "pen_margin=-0.002,w_cover=150,w_touch=50",
    "pen_margin=-0.003,w_cover=150,w_touch=50,steps=20",
    "pen_margin=-0.004,w_cover=150,w_touch=50,steps=20",
    "pen_margin=-0.003,w_cover=300,w_touch=100,steps=24",
)


def parse_variant(text: str) -> dict:
    """``"pen_margin=-0.002,steps=20"`` -> ``{"pen_margin": -0.002, "steps": 20}`` (ints for the int fields of
    :class:`~clickdiff_lite.refine.RefineConfig`); raises InputError naming a bad pair or an unknown field."""
    from clickdiff_lite.errors import InputError
    from clickdiff_lite.refine import RefineConfig

    kinds = {f.name: f.type for f in fields(RefineConfig)}
    out = {}
    for pair in filter(None, (p.strip() for p in text.split(","))):
        name, eq, value = pair.partition("=")
        if not eq or name not in kinds:
            raise InputError(f"variant {text!r}: {pair!r} is not name=value with a RefineConfig field "
                             f"(fields: {', '.join(kinds)}).")
        try:
            out[name] = {"int": int, "bool": lambda s: s.lower() in ("1", "true", "yes")}.get(kinds[name], float)(value)
        except ValueError:
            need = {"int": "an integer", "bool": "true or false"}.get(kinds[name], "a number")
            raise InputError(f"variant {text!r}: {name} needs {need}, got {value!r}.") from None
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="grab", choices=("grab", "synthetic"))
    ap.add_argument("--variant", action="append", default=None,
                    help="RefineConfig overrides, e.g. 'pen_margin=-0.002,w_cover=150' (repeatable; default: the "
                         "frontier of docs/headroom.md part 3)")
    ap.add_argument("--per-object", type=int, default=30, help="test conditions per object (the eval's default)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from clickdiff_lite import evaluate as E
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.models.dual import DEFAULT_DDIM_STEPS, ClickDiff
    from clickdiff_lite.refine import RefineConfig

    from clickdiff_lite.errors import ClickDiffError

    try:  # every variant validated before the work
        configs = {name: replace(RefineConfig(), **parse_variant(name)) for name in args.variant or DEFAULT_VARIANTS}
    except ClickDiffError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    configs = {"default": RefineConfig(), **configs}
    model = ClickDiff.from_pretrained(args.data)
    cfg = replace(E.EvalConfig(), max_per_object=args.per_object)
    metric = load_samples(args.data, "test", cfg.metric_points)
    sdfs = E.ObjectSDFs.for_samples(args.data, "test", metric, None)
    cond = load_samples(args.data, "test", model.n_points)
    rows = E.select_conditions(metric.object_names, cfg.max_per_object)
    mano, v, j, _ = E.generate_for_conditions(model, cond, rows, cfg)
    print(f"{args.data} test, {len(rows)} conditions x {cfg.n_per_condition} grasps, bundled checkpoint, stand-in "
          f"hand, DDIM {cfg.steps or DEFAULT_DDIM_STEPS}, seed {cfg.seed}")
    head = f"{'refinement':54s} {'CDev':>6s} {'MPJPE':>6s} {'SR IoU':>7s} {'pen':>6s} {'inside':>7s}"
    print(head + "\n" + f"{'':54s} {'mm':>6s} {'mm':>6s} {'%':>7s} {'mm':>6s} {'%':>7s}")
    table = {}

    def row(name, s):
        table[name] = {k: float(s[k]) for k in ("cdev_mm", "mpjpe_mm", "sr_iou_pct", "penetration_cm", "inside_pct")}
        print(f"{name:54s} {s['cdev_mm']:6.2f} {s['mpjpe_mm']:6.2f} {s['sr_iou_pct']:7.2f} "
              f"{s['penetration_cm'] * 10:6.2f} {s['inside_pct']:7.2f}", flush=True)

    row("raw samples (the paper's output)", E.score(v, j, metric, rows, sdfs, volume=False))
    for name, rc in configs.items():
        _, rv, rj, _ = E.refine_for_conditions(model, mano, metric, rows, config=rc, sdfs=sdfs)
        row(name, E.score(rv, rj, metric, rows, sdfs, volume=False))
    if args.json:
        from clickdiff_lite._io import atomic_write_text

        atomic_write_text(args.json, json.dumps({"data": args.data, "rows": table}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
