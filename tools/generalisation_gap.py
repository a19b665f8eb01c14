"""Where the contact module's error comes from: train vs test, given the ground-truth contact map and end to end.

    python tools/generalisation_gap.py --data grab|synthetic [--checkpoint DIR] [--train-per-object 6]
                                       [--test-per-object 25] [--threads 1]

For each split it scores (paper Sec. 5.1 metrics, :func:`clickdiff_lite.evaluate.score`) the bundled ClickDiff's raw
samples (DDIM 40, 4 per condition, seed 0) two ways: the contact module conditioned on the ground-truth contact map
of each grasp (``evaluate.generate_for_conditions(..., contact_maps=...)``, the "given the GT map" row of
``clickdiff-lite eval``) and end to end (the default dual loop). A small train-test gap with a large train error
says the module under-fits (train longer, a bigger net); a large gap says it does not generalise to unseen objects
(more object variety, regularisation). Issue 12's numbers (2026-12-16): GRAB CDev 17.3 / 27.7 mm given the GT map
(train / test), synthetic 32.0 / 46.3 mm. About 2 min per data set on one thread.
"""
from __future__ import annotations

import argparse

import torch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="grab", choices=("grab", "synthetic"))
    ap.add_argument("--checkpoint", default=None, help="checkpoint folder (default: the bundled one of --data)")
    ap.add_argument("--train-per-object", type=int, default=6, help="training grasps scored per object")
    ap.add_argument("--test-per-object", type=int, default=25, help="test grasps scored per object")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from clickdiff_lite import evaluate as E
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.models.dual import ClickDiff

    model = ClickDiff.from_pretrained(args.checkpoint or args.data)
    cfg = E.EvalConfig()
    print(f"{args.data}: contact module given the ground-truth map vs end to end (raw samples, "
          f"{cfg.n_per_condition} per condition, stand-in hand)")
    print(f"{'split':6s} {'grasps':>6s} {'CDev GT map':>12s} {'MPJPE GT map':>13s} {'CDev e2e':>9s} {'MPJPE e2e':>10s}")
    for split, per in (("train", args.train_per_object), ("test", args.test_per_object)):
        metric = load_samples(args.data, split, cfg.metric_points)
        cond = load_samples(args.data, split, model.n_points)
        rows = E.select_conditions(metric.object_names, per)
        sdfs = E.ObjectSDFs.for_samples(args.data, split, metric, None)
        _, v, j, _ = E.generate_for_conditions(model, cond, rows, cfg, contact_maps=cond.contact_heatmap)
        given = E.score(v, j, metric, rows, sdfs, volume=False)
        _, v, j, _ = E.generate_for_conditions(model, cond, rows, cfg)
        e2e = E.score(v, j, metric, rows, sdfs, volume=False)
        print(f"{split:6s} {len(rows):6d} {given['cdev_mm']:12.1f} {given['mpjpe_mm']:13.1f} {e2e['cdev_mm']:9.1f} "
              f"{e2e['mpjpe_mm']:10.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
