"""Benchmark: the intersection volume (issue 13, item 1: <= 1 s per hand on one thread).

    python benchmarks/bench_intersection_volume.py [--hands 20] [--pitch 0.001]

Data: the bundled synthetic test grasps (``data_samples/``), each hand pushed 8 mm towards its object's centre so
that every hand overlaps its object (a few cm^3), scored against the object's library mesh.

Timed in the same run, one torch thread, wall clock and this process's CPU time:
  * ``metrics.intersection_volume`` (ray parity on the sealed hand and on the object mesh, 1 mm voxel centres);
  * the reference it replaced: the same voxel centres tested with the generalised winding number of the sealed
    hand (``metrics.winding_number``) after the object test - exact too, O(voxels x faces). It is timed on the
    first ``--ref-hands`` hands only (seconds each) and must give the same count.
Prints the time per hand of both and their ratio, and the load average (a busy machine inflates the wall clock).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hands", type=int, default=20)
    ap.add_argument("--ref-hands", type=int, default=2)
    ap.add_argument("--pitch", type=float, default=0.001)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    from clickdiff_lite import metrics
    from clickdiff_lite.hand import load_hand
    from clickdiff_lite.objects import load_object
    from clickdiff_lite.pipeline import load_training_samples

    hand = load_hand()
    fc = hand.faces_closed
    s = load_training_samples("synthetic", "test", 512)
    idx = np.linspace(0, len(s) - 1, a.hands).astype(int)
    cases = []
    for i in idx:
        mesh = load_object(s.object_names[int(i)])
        v = s.hand_vertices[int(i)].double()
        d = torch.as_tensor(mesh.vertices.mean(0)) - v.mean(0)
        cases.append((v + 0.008 * d / d.norm(), mesh))

    def timed(fn):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        return out, time.perf_counter() - w, time.process_time() - c

    vols, wall, cpu = [], 0.0, 0.0
    for v, mesh in cases:
        vol, w, c = timed(lambda: metrics.intersection_volume(v, fc, mesh, pitch=a.pitch))
        vols.append(vol)
        wall, cpu = wall + w, cpu + c
    n = len(cases)
    print(f"intersection_volume: {n} hands, mean {np.mean(vols):.3f} cm^3, {wall / n * 1000:.1f} ms wall / "
          f"{cpu / n * 1000:.1f} ms CPU per hand (bar: <= 1000 ms)")

    def winding_reference(v, mesh):
        lo = np.maximum(v.numpy().min(0), mesh.vertices.min(0))
        hi = np.minimum(v.numpy().max(0), mesh.vertices.max(0))
        shape = np.ceil((hi - lo) / a.pitch).astype(int)
        in_obj = metrics.voxel_inside_mesh(mesh.vertices, mesh.faces, lo, shape, a.pitch)
        centres = torch.as_tensor(lo + (np.argwhere(in_obj) + 0.5) * a.pitch)
        w = metrics.winding_number(centres, v, fc)
        return int((w.abs() > 0.5).sum()) * a.pitch ** 3 * 1e6

    rw, rc = 0.0, 0.0
    for k, (v, mesh) in enumerate(cases[:a.ref_hands]):
        ref, w, c = timed(lambda: winding_reference(v, mesh))
        rw, rc = rw + w, rc + c
        status = "same" if abs(ref - vols[k]) < 1e-9 else f"differs ({vols[k]:.3f})"
        print(f"  reference hand {k}: {ref:.3f} cm^3 ({status}), {w:.2f} s wall")
    m = max(1, min(a.ref_hands, n))
    print(f"winding-number reference: {rw / m:.2f} s wall / {rc / m:.2f} s CPU per hand; "
          f"ratio reference / intersection_volume (CPU): {(rc / m) / max(cpu / n, 1e-9):.0f}x")
    print(f"load average: {os.getloadavg()[0]:.2f} (2 cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
