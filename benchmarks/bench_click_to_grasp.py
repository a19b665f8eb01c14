"""Benchmark: one click-to-grasp call, plain sampling vs refined vs best-of-K vs DDPM-1000, in the same run.

    python benchmarks/bench_click_to_grasp.py [--checkpoint synthetic|grab|DIR] [--object mug] [--calls 5]
                                              [--best-of 4] [--skip-ddpm] [--threads 1]

One call = ``ClickDiff.generate_from_clicks(points, clicks, n_samples=8, normals=..., sdf=sdf_grid(mesh))`` on
N = 2048 surface points of a library object (default the mug; the refinement's penetration term reads the mesh's SDF
grid, built once) with the demo's three default clicks (``clickdiff_lite.demo.default_clicks``):
everything the demo and the click widget do per click set. Variants, each timed in the same rounds (every round
runs every variant once, so a change of the machine's load affects all alike; medians over ``--calls`` rounds, one
warm-up call each; seed = round):

- ``plain``: ``refine=False``, DDIM (the default steps), the default dual loop ("mean-map": one semantic step, then
  the contact chain; :mod:`clickdiff_lite.models.dual`);
- ``plain, interleaved``: the same with the paper's interleaved loop (Eq. 4: both chains step together);
- ``refined`` (the default of ``generate``): the same samples refined (:mod:`clickdiff_lite.refine`);
- ``best-of-K``: K candidates per grasp ranked by their energy, the kept ones refined (``best_of=K``);
- ``demo``: what ``clickdiff-lite demo`` does (``clickdiff_lite.demo.demo_generate_kwargs``: 4 candidates per grasp,
  each refined with ``RefineConfig.strict()``, the lowest-energy ones kept);
- ``ddpm-1000``: ``refine=False``, ``sampler="ddpm"`` (T = 1000 steps), one call per round.

CDev to clicks = the mean over grasps and clicks of :func:`clickdiff_lite.metrics.click_deviation` (mm); inside =
the share of hand vertices inside the object (its SDF grid); diversity = the mean pairwise joint distance of a
call's grasps (:func:`clickdiff_lite.metrics.diversity`, mm: does best-of-K keep them apart?). The machine's load average is printed: timings mean
something only on an otherwise idle machine, one torch thread per process.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=None, help="checkpoint name or folder (default: the bundled synthetic)")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--calls", type=int, default=5, help="timed rounds")
    ap.add_argument("--n-samples", type=int, default=8)
    ap.add_argument("--best-of", type=int, default=4)
    ap.add_argument("--skip-ddpm", action="store_true", help="leave out DDPM-1000 (about 25x a DDIM call)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from clickdiff_lite import metrics
    from clickdiff_lite.demo import default_clicks
    from clickdiff_lite.models.dual import ClickDiff
    from clickdiff_lite.objects import load_object, sample_points, sdf_grid

    model = ClickDiff.from_pretrained(args.checkpoint)
    hand = model.hand()
    mesh = load_object(args.object, center=True)
    grid = sdf_grid(mesh)
    from clickdiff_lite.demo import demo_generate_kwargs

    variants = {"plain": dict(refine=False), "plain, interleaved": dict(refine=False, mode="interleaved"),
                "refined": dict(), f"best-of-{args.best_of}": dict(best_of=args.best_of),
                "demo": demo_generate_kwargs()}
    if not args.skip_ddpm:
        variants["ddpm-1000"] = dict(refine=False, sampler="ddpm")
    times = {k: [] for k in variants}
    dev = {k: [] for k in variants}
    inside = {k: [] for k in variants}
    spread = {k: [] for k in variants}

    def call(kw, seed):
        pts, nrm = sample_points(mesh, 2048, seed=seed)
        clicks = default_clicks(pts)
        t0 = time.perf_counter()
        g = model.generate_from_clicks(pts, clicks, args.n_samples, normals=nrm, sdf=grid, seed=seed, progress=False,
                                       **kw)
        dt = time.perf_counter() - t0
        d = metrics.click_deviation(g.vertices, clicks, hand.scm_labels)
        with torch.no_grad():
            ins = float((grid.query(g.vertices.float()) < 0).float().mean() * 100.0)
        return dt, float(d.mean()), ins, metrics.diversity(g.joints)

    for kw in variants.values():  # warm-up (SDF grid, pads, prior, kd-trees)
        call(kw, 100)
    for r in range(args.calls):
        for name, kw in variants.items():
            dt, d, ins, div = call(kw, r)
            spread[name].append(div)
            times[name].append(dt)
            dev[name].append(d)
            inside[name].append(ins)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    plain = statistics.median(times["plain"])
    print(f"{args.n_samples}-grasp calls on the {args.object} (N = 2048, 3 default clicks), {args.calls} rounds, "
          f"{args.threads} torch thread(s), load average {load:.2f}; checkpoint {model.sources.get('contact')}")
    print(f"{'variant':18s} {'s / call':>9s} {'x plain':>8s} {'CDev to clicks (mm)':>20s} {'inside (%)':>11s} "
          f"{'diversity (mm)':>15s}")
    for name in variants:
        t = statistics.median(times[name])
        print(f"{name:18s} {t:9.3f} {t / plain:8.2f} {np.mean(dev[name]):20.1f} {np.mean(inside[name]):11.2f} "
              f"{np.mean(spread[name]):15.1f}")
    ref = statistics.median(times["refined"])
    inter = statistics.median(times["plain, interleaved"])
    print(f"refined default: {ref / plain:.2f}x plain (bar <= 2x; {ref / inter:.2f}x the interleaved plain), "
          f"{ref:.3f} s per call (bar <= 0.6 s, quiet machine)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
