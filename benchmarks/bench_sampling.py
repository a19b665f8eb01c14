"""Benchmark: ClickDiff Dual Generation with DDIM (k steps) against DDPM (T = 1000 steps), in the same run.

    python benchmarks/bench_sampling.py [--checkpoint DIR] [--data synthetic|grab] [--steps 50 25 10]
                                        [--calls 6] [--cdev-per-object 4] [--threads 2]

Timing: one call = ``ClickDiff.generate(points, scm, n_samples=8)`` on N = 2048 object points of a test grasp
(the SCM of that ground-truth grasp), i.e. everything a user call does: point subset, SCM pooling, the Eq. 4 loop
of both modules, the hand layer and the contact-map interpolation back to 2048 points. ``--calls`` calls per
sampler on distinct test grasps (one per test object, cycling), after one warm-up call each, in rounds (each
round runs every sampler once, so a change of the machine's load affects all alike); the median is reported.

CDev: on the test split, ``--cdev-per-object`` ground-truth grasps per unseen object, 4 grasps generated per SCM
(batched :func:`clickdiff_lite.evaluate.evaluate_model`, same seeds for every sampler), CDev / MPJPE / Success
Rate of each sampler against the ground truth; the DDIM CDev is compared with the DDPM-1000 CDev measured here.

The machine's load average is printed: timings are only meaningful on an otherwise idle machine.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import torch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=None, help="checkpoint folder (default: data_samples/checkpoints/<data>)")
    ap.add_argument("--data", default="synthetic", choices=["synthetic", "grab"])
    ap.add_argument("--steps", type=int, nargs="+", default=None, help="DDIM step counts (default: the default)")
    ap.add_argument("--calls", type=int, default=6, help="timed generate() calls per sampler")
    ap.add_argument("--n-samples", type=int, default=8, help="grasps per call")
    ap.add_argument("--cdev-per-object", type=int, default=4, help="test grasps per object for CDev (0 = skip)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--skip-ddpm-timing", action="store_true")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.evaluate import EvalConfig, ObjectSDFs, evaluate_model, select_conditions
    from clickdiff_lite.models.dual import DEFAULT_DDIM_STEPS, ClickDiff
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    folder = args.checkpoint or bundled_checkpoint_dir(args.data)
    model = ClickDiff.from_pretrained(folder)
    steps_list = args.steps or [DEFAULT_DDIM_STEPS]
    T = model.T
    dense = load_samples(args.data, "test", 2048)
    cond = load_samples(args.data, "test", model.n_points)
    first = {}
    for i, n in enumerate(dense.object_names):
        first.setdefault(n, []).append(i)
    order = [rows[k] for k in range(max(len(r) for r in first.values())) for rows in first.values() if k < len(rows)]
    call_rows = order[:args.calls]
    print(f"model: {folder} (N_model={model.n_points}, T={T}, hand {'stand-in' if model.hand().is_standin else 'MANO'});"
          f" torch threads {torch.get_num_threads()}; load average {os.getloadavg()[0]:.2f} (1 min)")
    print(f"one call = generate({args.n_samples} grasps, N=2048 object points) on {len(call_rows)} test grasps")

    samplers = [("ddim", k) for k in steps_list] + ([] if args.skip_ddpm_timing else [("ddpm", T)])
    i0 = call_rows[0]
    for sampler, k in samplers:  # warm-up
        model.generate(dense.obj_points[i0], dense.scm[i0], args.n_samples, sampler=sampler, steps=k, seed=0)
    times: dict = {key: [] for key in samplers}
    for c, i in enumerate(call_rows):  # rounds: every sampler once per test grasp, so load drift hits all alike
        for sampler, k in samplers:
            t0 = time.perf_counter()
            model.generate(dense.obj_points[i], dense.scm[i], args.n_samples, sampler=sampler, steps=k, seed=c)
            times[(sampler, k)].append(time.perf_counter() - t0)
    timings = {key: statistics.median(v) for key, v in times.items()}
    for (sampler, k), med in timings.items():
        print(f"  {sampler.upper()} {k:4d} steps: {med:7.3f} s per call (median of {len(call_rows)}; "
              f"min {min(times[(sampler, k)]):.3f})", flush=True)

    cdevs = {}
    if args.cdev_per_object > 0:
        sdfs = ObjectSDFs.for_samples(args.data, "test", dense)
        sel = select_conditions(dense.object_names, args.cdev_per_object)
        print(f"CDev on {len(sel)} test grasps of {len(set(dense.object_names))} unseen objects, 4 grasps each:")
        for sampler, k in [("ddpm", None)] + [("ddim", s) for s in steps_list]:
            cfg = EvalConfig(n_per_condition=4, sampler=sampler, steps=k, seed=0, batch=128)
            t0 = time.perf_counter()
            m = evaluate_model(model, cond, dense, sdfs, cfg, rows=sel)
            key = (sampler, k or T)
            cdevs[key] = m
            print(f"  {sampler.upper()} {k or T:4d} steps: CDev {m['cdev_mm']:6.2f} mm  MPJPE {m['mpjpe_mm']:6.2f} mm  "
                  f"SR {m['sr_precision_pct']:5.1f} %  ({time.perf_counter() - t0:.0f} s)", flush=True)

    print("\nsummary (DDPM-1000 measured in this run as the reference)")
    print(f"{'sampler':<12}{'s / call':>10}{'speed-up':>10}{'CDev mm':>10}{'vs DDPM':>10}")
    ref_t = timings.get(("ddpm", T))
    ref_c = cdevs.get(("ddpm", T), {}).get("cdev_mm")
    for key in [("ddpm", T)] + [("ddim", s) for s in steps_list]:
        t = timings.get(key)
        c = cdevs.get(key, {}).get("cdev_mm")
        sp = f"{ref_t / t:9.1f}x" if (t and ref_t) else f"{'-':>10}"
        rel = f"{100 * (c - ref_c) / ref_c:+9.1f}%" if (c is not None and ref_c) else f"{'-':>10}"
        ts = f"{t:10.3f}" if t else f"{'-':>10}"
        cs = f"{c:10.2f}" if c is not None else f"{'-':>10}"
        print(f"{key[0].upper() + ' ' + str(key[1]):<12}{ts}{sp}{cs}{rel}")
    print(f"load average after the run: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
