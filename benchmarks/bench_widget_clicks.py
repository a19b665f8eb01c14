"""Click cost in the click widget against the number of clicks already made (issue 10, row 8).

Clicks K programmatic clicks on the mug (2048 points) and prints the time of the first and the last 100 clicks
and their ratio, measured in the same run (the claim is "click k costs about the same at any k"; it was 34 ms for
click 1 and 203 ms for click 150 before the per-click weight cache), and the issue's bar (1000 clicks in under
10 s: met or not). Also prints the load average, since the machine may be shared. What still grows with k: each
click re-sends the scene's whole command list to the front end (``MeshcatView.refresh``). Three runs on the
project's 2-core machine, 2026-12-17: 1000 clicks in 8.4-9.8 s, the last 100 clicks 1.0-1.6x the first 100.

    python benchmarks/bench_widget_clicks.py [--clicks 1000]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clicks", type=int, default=1000)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from clickdiff_lite.objects import load_object, sample_points
    from clickdiff_lite.viz.widget import ClickWidget

    mesh = load_object("mug")
    pts, nrm = sample_points(mesh, 2048, seed=0)
    w = ClickWidget(mesh, obj_points=pts, normals=nrm)
    idx = np.random.default_rng(0).integers(0, len(pts), a.clicks)
    times = []
    for k in range(a.clicks):
        t = time.perf_counter()
        w.click(pts[idx[k]], int(k % 5), radius=0.01)
        times.append(time.perf_counter() - t)
    t = np.asarray(times)
    m = min(100, len(t) // 2)
    first, last = t[:m].sum(), t[-m:].sum()
    print(f"load average {os.getloadavg()[0]:.2f}; {a.clicks} clicks in {t.sum():.2f} s")
    print(f"first {m} clicks {first:.3f} s, last {m} clicks {last:.3f} s: ratio {last / first:.2f}x "
          f"(click 1 {t[0] * 1e3:.1f} ms, click {a.clicks} {t[-1] * 1e3:.1f} ms)")
    if a.clicks == 1000:
        print(f"issue 10, row 8: 1000 clicks in under 10 s: {'met' if t.sum() < 10.0 else 'NOT met'} ({t.sum():.2f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
