"""Benchmark: batched Semantic Contact Map vs scipy cKDTree references, B=256, N=2048, V=778 (issue 3, item 7).

    python benchmarks/bench_contacts.py [--batch 256] [--points 2048] [--repeats 5] [--threads T] [--device cpu|cuda]

Data: B grasp-like hands (the default hand, ``clickdiff_lite.hand.load_hand()``, in B seeded curled poses) with
N object points on a sphere through each hand's fingertips, so that the SCMs have realistic contact (about 1 %
of the (point, finger) pairs touched). Labels = ``HandModel.scm_labels`` (the paper's SCM, 180 fingertip vertices).

Timed on the same data in the same run (best of --repeats after one warm-up; wall clock and this process's CPU
time, which shows how much a loaded machine distorts the wall clock):
  * batched:      ``contact.semantic_contact_map`` on the whole (B, N, 3) / (B, V, 3) batch;
  * cKDTree (a):  per sample and finger a tree over that finger's vertices, nearest-vertex query of the N object
                  points with ``distance_upper_bound=tau`` (the direct reading of "within tau of a vertex labelled
                  f", and the form the tests use): ``contact.semantic_contact_map_naive``, the slow reference beside
                  the fast kernel;
  * cKDTree (b):  per sample a tree over the N object points (``balanced_tree=False, compact_nodes=False``: the
                  fastest build we found) and one ``query_ball_point`` of all fingertip vertices;
  * cKDTree (c):  per sample two trees and ``sparse_distance_matrix`` between them.
The acceptance line uses reference (a), the cKDTree reference (the definition read directly, as in the tests);
the speed-up against the fastest of (a)-(c) is printed beside it (a stricter bar, not met on CPU: about 2x).
Default: one torch thread, the fair comparison with single-threaded scipy (on a 2-core machine shared with
another busy process, two torch threads spin-wait and run ~10x slower). All references must equal the batched SCM exactly
(pairs within 1e-6 m of tau excepted). Also times ``contact_distance`` (B, N) against its cKDTree reference
``contact.contact_distance_naive`` (informative: no acceptance bar on it).

Acceptance (issue 3): batched SCM >= 5x faster than the cKDTree reference (a) and < 1 s for the batch, on
the project's 2-core machine. Report the load average with the numbers: the wall clock of a multi-threaded torch
call degrades much more under a loaded CPU than a single-threaded scipy loop does.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch
from scipy.spatial import cKDTree


def grasp_batch(B: int, N: int, seed: int = 0):
    """(obj (B,N,3), verts (B,V,3), scm_labels (V,), hand description) with contact at the fingertips."""
    from clickdiff_lite import tgc
    from clickdiff_lite.hand import load_hand

    hand = load_hand()
    g = torch.Generator().manual_seed(seed)
    params = torch.zeros(B, 61)
    params[:, 0:3] = 0.5 * torch.randn(B, 3, generator=g)
    curl = tgc._flexion_pose(hand, 1.0)
    params[:, 3:48] = curl * (0.3 + 0.7 * torch.rand(B, 1, generator=g)) + 0.08 * torch.randn(B, 45, generator=g)
    with torch.no_grad():
        out = hand(params)
    verts = out.vertices
    tips = out.joints[:, 16:21]
    centre = tips.mean(1, keepdim=True) + 0.01 * torch.randn(B, 1, 3, generator=g)
    radius = (tips - centre).norm(dim=-1).mean(1, keepdim=True)[..., None]
    p = torch.randn(B, N, 3, generator=g)
    obj = centre + radius * p / p.norm(dim=-1, keepdim=True)
    return obj.float(), verts.float(), np.asarray(hand.scm_labels), ("stand-in" if hand.is_standin else "MANO")


def scm_ckdtree_b(obj: np.ndarray, verts: np.ndarray, labels: np.ndarray, tau: float) -> np.ndarray:
    """Per sample: tree over the object points, one ball query of all labelled vertices (strictly < tau)."""
    B, N, _ = obj.shape
    tips = labels >= 0
    lab = labels[tips]
    out = np.zeros((B, N, 5), dtype=np.float32)
    for b in range(B):
        tree = cKDTree(obj[b], balanced_tree=False, compact_nodes=False)
        hits = tree.query_ball_point(verts[b, tips], r=tau * (1 - 1e-12), return_sorted=False)
        lens = np.fromiter(map(len, hits), dtype=np.int64, count=len(hits))
        if lens.sum():
            out[b, np.concatenate([h for h in hits if h]), np.repeat(lab, lens)] = 1
    return out


def scm_ckdtree_c(obj: np.ndarray, verts: np.ndarray, labels: np.ndarray, tau: float) -> np.ndarray:
    """Per sample: trees over both sets, ``sparse_distance_matrix`` up to tau (kept where strictly < tau)."""
    B, N, _ = obj.shape
    tips = labels >= 0
    lab = labels[tips]
    out = np.zeros((B, N, 5), dtype=np.float32)
    for b in range(B):
        t_obj = cKDTree(obj[b], balanced_tree=False, compact_nodes=False)
        t_hand = cKDTree(verts[b, tips], balanced_tree=False, compact_nodes=False)
        m = t_obj.sparse_distance_matrix(t_hand, tau, output_type="ndarray")
        m = m[m["v"] < tau]
        out[b, m["i"], lab[m["j"]]] = 1
    return out


def best_time(fn, repeats: int, sync=None):
    """(best wall s, best CPU s of this process, last output) over ``repeats`` runs after one warm-up."""
    fn()  # warm-up
    if sync:
        sync()
    walls, cpus = [], []
    out = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        if sync:
            sync()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), out


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch intra-op threads (default 1: scipy's cKDTree is single-threaded; 0 = torch's own)")
    ap.add_argument("--skip-distance", action="store_true", help="skip the contact_distance comparison")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    from clickdiff_lite import contact
    from clickdiff_lite.constants import TAU_SCM

    obj, verts, labels, which = grasp_batch(args.batch, args.points, args.seed)
    B, N, V = obj.shape[0], obj.shape[1], verts.shape[1]
    dev = torch.device(args.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else None
    o_t, v_t, l_t = obj.to(dev), verts.to(dev), torch.as_tensor(labels).to(dev)
    o_np, v_np = obj.double().numpy(), verts.double().numpy()
    print(f"SCM benchmark: B={B}, N={N}, V={V}, tau={TAU_SCM} m, labels=scm_labels ({int((labels >= 0).sum())} "
          f"fingertip vertices), hand={which}, device={dev}, torch threads={torch.get_num_threads()}, "
          f"cpus={os.cpu_count()}, load average {_load()} (1, 5, 15 min)")

    t_batched, c_batched, scm = best_time(lambda: contact.semantic_contact_map(o_t, v_t, l_t), args.repeats, sync)
    scm = scm.cpu().numpy()
    refs = {}
    for name, fn in (("a", contact.semantic_contact_map_naive), ("b", scm_ckdtree_b), ("c", scm_ckdtree_c)):
        refs[name] = best_time(lambda: fn(o_np, v_np, labels, TAU_SCM), max(1, min(args.repeats, 3)))

    dist = contact.finger_distance(obj, verts, labels).double().numpy()
    clear = np.abs(dist - TAU_SCM) > 1e-6
    ok = all(bool((scm[clear] == r[2][clear]).all()) for r in refs.values())
    touched = float(scm.mean() * 100)
    print(f"  {'':30s} {'wall':>9s} {'cpu':>9s}")
    print(f"  {'batched semantic_contact_map':30s} {t_batched * 1000:7.1f}ms {c_batched * 1000:7.1f}ms   "
          f"({touched:.2f}% of (point, finger) pairs touched)")
    labels_txt = {"a": "cKDTree (a) per-finger query", "b": "cKDTree (b) ball queries", "c": "cKDTree (c) sparse matrix"}
    for name, (w, c, _) in refs.items():
        print(f"  {labels_txt[name]:30s} {w * 1000:7.1f}ms {c * 1000:7.1f}ms   speed-up {w / t_batched:5.1f}x wall, "
              f"{c / c_batched:5.1f}x cpu")
    fastest = min(refs, key=lambda k: refs[k][0])
    t_ref = refs[fastest][0]
    print(f"  speed-up vs the fastest cKDTree ({fastest}): {t_ref / t_batched:.1f}x wall   (identical SCMs: {ok})")

    if not args.skip_distance:
        t_cd, _, d = best_time(lambda: contact.contact_distance(o_t, v_t), max(1, min(args.repeats, 2)), sync)
        t_cdr, _, dref = best_time(lambda: contact.contact_distance_naive(o_np, v_np), 1)
        err = float(np.abs(d.cpu().double().numpy() - dref).max())
        print(f"  contact_distance (B,N)       : {t_cd * 1000:8.1f} ms vs cKDTree {t_cdr * 1000:.1f} ms "
              f"({t_cdr / t_cd:.1f}x), max |diff| {err:.1e} m   (informative, no bar)")
    print(f"  load average at the end: {_load()} (1, 5, 15 min)")
    t_a = refs["a"][0]
    passed = ok and t_batched < 1.0 and t_a / t_batched >= 5.0
    strict = ok and t_batched < 1.0 and t_ref / t_batched >= 5.0
    print(f"acceptance (>= 5x faster than the cKDTree reference (a), < 1 s, identical): {'PASS' if passed else 'FAIL'}"
          f"  ({t_a / t_batched:.1f}x, {t_batched * 1000:.0f} ms)")
    print(f"stricter (>= 5x faster than the fastest cKDTree formulation, {fastest}): {'PASS' if strict else 'not met'}"
          f"  ({t_ref / t_batched:.1f}x)")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
