"""The datasheet of the bundled synthetic dataset: ``data_samples/README.md`` and a gallery picture.

Every number on the sheet is computed here from ``grasps.npz`` itself (its arrays and its ``meta`` JSON, which holds
the spec, the seed and the per-object synthesis reports), so the sheet is regenerated, never edited, with (``--force``: the bundled ``data_samples/`` folder)::

    clickdiff-lite make-data --datasheet-only --force

The sheet names the file it describes (size and SHA-256), so a sheet that no longer matches its data shows.

API::

    datasheet_stats(npz_path) -> dict          every number of the sheet
    render_markdown(stats, gallery_rel) -> str       the sheet's markdown
    (clickdiff_lite.viz.datasheet.write_datasheet writes README.md and the gallery picture, a layer above)

Where a key is missing (older files), the sheet says so instead of inventing a number.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..constants import FINGERS, N_FINGERS

#: The issue's bars the sheet checks (issue 4, acceptance).
BARS = {"min_grasps": 3000, "min_train_objects": 16, "min_test_objects": 4, "min_frac_3_fingers": 0.90,
        "max_median_penetration_mm": 3.0, "max_storage_mb": 30.0}


def default_paths(npz: Path) -> tuple[Path, Path]:
    """README beside the data folder (``data_samples/README.md`` for ``data_samples/synthetic/grasps.npz``)."""
    readme = (npz.parent.parent if npz.parent.name == "synthetic" else npz.parent) / "README.md"
    return readme, npz.parent / "gallery.png"


def _is_bundled(npz: Path) -> bool:
    """Whether ``npz`` is the bundled ``data_samples/synthetic/grasps.npz`` (make-data writes it only with --force)."""
    from .bundle import FILE_NAME, default_dir

    return npz.resolve() == (default_dir() / FILE_NAME).resolve()


def _command(meta: dict) -> str:
    """The ``clickdiff-lite make-data`` command that reproduces the file, from its stored spec."""
    spec = meta.get("spec", {}) or {}
    parts = ["clickdiff-lite make-data"]
    if "per_train_object" in spec:
        parts.append(f"--per-train-object {spec['per_train_object']}")
    if "per_test_object" in spec:
        parts.append(f"--per-test-object {spec['per_test_object']}")
    if meta.get("seed", 0) != 0:
        parts.append(f"--seed {meta['seed']}")
    try:
        from ..objects import list_objects

        if list(spec.get("objects_train", [])) != list_objects("train"):
            parts.append("--objects-train " + " ".join(spec.get("objects_train", [])))
        if list(spec.get("objects_test", [])) != list_objects("test"):
            parts.append("--objects-test " + " ".join(spec.get("objects_test", [])))
    except Exception:  # pragma: no cover - the library is part of the package
        pass
    power = ((spec.get("synthesis") or {}).get("power_prob") or 0)
    if power:
        parts.append(f"--power-prob {power:g}")
    parts.append(f"--workers {meta.get('workers', 2)}")
    return " ".join(parts)


def _quantiles(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {}
    q = np.quantile(x, [0.1, 0.25, 0.5, 0.75, 0.9, 0.99])
    return {"mean": float(x.mean()), "p10": float(q[0]), "p25": float(q[1]), "median": float(q[2]),
            "p75": float(q[3]), "p90": float(q[4]), "p99": float(q[5]), "max": float(x.max())}


def _pose_spread(params: np.ndarray, objects: np.ndarray, hand=None) -> dict:
    """How varied the grasps are: finger-pose spread, approach directions, per-object joint diversity."""
    from ..metrics import diversity

    pose = params[:, 3:48].astype(np.float64)
    var = pose.var(0)
    ev = np.sort(np.linalg.eigvalsh(np.cov(pose.T)))[::-1] if len(pose) > 2 else np.zeros(45)
    ev = np.clip(ev, 0, None)
    k90 = int(np.searchsorted(np.cumsum(ev) / max(ev.sum(), 1e-12), 0.9) + 1) if ev.sum() > 0 else 0
    out = {"finger_pose_mean_std_rad": float(np.sqrt(var).mean()), "finger_pose_total_std_rad": float(np.sqrt(var.sum())),
           "finger_pose_pca_components_90": k90,
           "betas_nonzero_frac": float((np.abs(params[:, 51:61]).max(1) > 0).mean())}
    try:
        from ..hand.prior import load_grasp_prior

        out["grab_prior_total_std_rad"] = float(np.sqrt((load_grasp_prior().stddev ** 2).sum()))
    except Exception:  # pragma: no cover
        pass
    if hand is None:
        from ..hand import load_hand

        hand = load_hand()
    import torch

    with torch.no_grad():
        joints = torch.cat([hand(torch.as_tensor(params[i:i + 512])).joints for i in range(0, len(params), 512)])
    wrist = joints[:, 0].double().numpy()
    u = wrist / np.maximum(np.linalg.norm(wrist, axis=1, keepdims=True), 1e-12)
    out["approach_resultant_length"] = float(np.linalg.norm(u.mean(0)))  # 0 = all around, 1 = one direction
    out["wrist_distance_mm"] = _quantiles(np.linalg.norm(wrist, axis=1) * 1000)
    div = {}
    for name in dict.fromkeys(objects.tolist()):
        m = objects == name
        if m.sum() >= 2:
            idx = np.nonzero(m)[0][:200]
            div[name] = float(diversity(joints[idx]))
    out["diversity_mm_per_object"] = div
    out["diversity_mm_median"] = float(np.median(list(div.values()))) if div else float("nan")
    return out


def datasheet_stats(npz_path, hand=None) -> dict:
    """Every number of the datasheet, computed from ``grasps.npz`` (see the module docstring)."""
    from .bundle import read_bundle

    npz = Path(npz_path)
    b = read_bundle(npz)
    meta = b["meta"]
    objects, split = np.asarray(b["object"]).astype(str), np.asarray(b["split"]).astype(str)
    S = len(objects)
    names = list(dict.fromkeys(objects.tolist()))
    counts = {n: {s: int(((objects == n) & (split == s)).sum()) for s in ("train", "val", "test")} for n in names}
    train_objs = [n for n in names if counts[n]["train"] + counts[n]["val"] > 0]
    test_objs = [n for n in names if counts[n]["test"] > 0]
    import hashlib

    bundled = _is_bundled(npz)
    st = {"path": str(npz), "file": {"name": npz.name, "bytes": npz.stat().st_size,
                                     "sha256": hashlib.sha256(npz.read_bytes()).hexdigest()},
          "n": S, "counts": counts, "split_counts": {s: int((split == s).sum()) for s in ("train", "val", "test")},
          "train_objects": train_objs, "test_objects": test_objs, "meta": meta, "bundled": bundled,
          "command": _command(meta) + (" --force" if bundled else f" --out {npz.parent}")}
    for key, label in (("touching", "pad"), ("scm_touching", "scm")):
        if key in b:
            t = np.asarray(b[key], bool)
            k = t.sum(1)
            st[f"{label}_fingers_hist"] = [int((k == i).sum()) for i in range(N_FINGERS + 1)]
            st[f"{label}_frac_3plus"] = float((k >= 3).mean()) if S else float("nan")
            st[f"{label}_per_finger_frac"] = [float(t[:, f].mean()) for f in range(N_FINGERS)]
    if "chosen" in b:
        st["chosen_fingers_hist"] = [int((np.asarray(b["chosen"], bool).sum(1) == i).sum()) for i in range(N_FINGERS + 1)]
    st["penetration_mm"] = _quantiles(np.asarray(b["penetration_mm"], np.float64))
    st["penetration_frac_le_3mm"] = float((np.asarray(b["penetration_mm"]) <= 3.0).mean()) if S else float("nan")
    if "self_overlap_mm" in b:
        st["self_overlap_mm"] = _quantiles(np.asarray(b["self_overlap_mm"], np.float64))
    if "finger_distance_mm" in b and "touching" in b:
        fd = np.asarray(b["finger_distance_mm"], np.float64)
        st["touching_pad_distance_mm"] = _quantiles(fd[np.asarray(b["touching"], bool)])
    st["pose"] = _pose_spread(np.asarray(b["params"], np.float32), objects, hand) if S else {}
    reports = meta.get("reports", []) or []
    st["reports"] = reports
    if reports:
        att = sum(r.get("attempted", 0) for r in reports)
        passed = sum(r.get("kept", 0) + r.get("surplus", 0) for r in reports)
        kept = sum(r.get("kept", 0) for r in reports)
        secs = sum(r.get("seconds", 0.0) for r in reports)
        rej: dict = {}
        for r in reports:
            for k, v in (r.get("rejected") or {}).items():
                rej[k] = rej.get(k, 0) + int(v)
        st["total_report"] = {"attempted": att, "passed": passed, "kept": kept, "acceptance_rate": passed / att if att else float("nan"),
                              "seconds": secs, "grasps_per_s": kept / secs if secs > 0 else float("nan"), "rejected": rej}
    st["storage_mb"] = npz.stat().st_size / 1e6
    st["bars"] = _bars(st)
    return st


def _bars(st: dict) -> list:
    frac = st.get("scm_frac_3plus", st.get("pad_frac_3plus", float("nan")))
    which = "SCM sense" if "scm_frac_3plus" in st else "pad sense"
    med = st["penetration_mm"].get("median", float("nan"))
    return [
        (f">= {BARS['min_grasps']} grasps", st["n"] >= BARS["min_grasps"], f"{st['n']}"),
        (f">= {BARS['min_train_objects']} training objects", len(st["train_objects"]) >= BARS["min_train_objects"],
         f"{len(st['train_objects'])}"),
        (f">= {BARS['min_test_objects']} unseen test objects", len(st["test_objects"]) >= BARS["min_test_objects"],
         f"{len(st['test_objects'])}"),
        (f">= {BARS['min_frac_3_fingers']:.0%} of grasps with 3+ touching fingers ({which})",
         frac >= BARS["min_frac_3_fingers"], f"{frac:.1%}"),
        (f"median deepest penetration <= {BARS['max_median_penetration_mm']} mm", med <= BARS["max_median_penetration_mm"],
         f"{med:.2f} mm"),
        (f"grasps.npz <= {BARS['max_storage_mb']:.0f} MB", st["storage_mb"] <= BARS["max_storage_mb"], f"{st['storage_mb']:.2f} MB"),
    ]


# ---------------------------------------------------------------------------------------------- gallery
def pick_grasps(objects: np.ndarray, split: np.ndarray, score: np.ndarray, n_objects: int, per_object: int, seed: int):
    """(object, [indices]) for a spread of objects (training and test), the highest-scored grasps of a seeded shuffle
    (equal scores: the shuffle's order)."""
    rng = np.random.default_rng(seed)
    names = list(dict.fromkeys(objects.tolist()))
    test = [n for n in names if (split[objects == n] == "test").all()]
    train = [n for n in names if n not in test]
    order = []
    n_test = min(len(test), max(1, n_objects // 3)) if test else 0
    pick_tr = list(np.asarray(train)[np.linspace(0, len(train) - 1, min(len(train), n_objects - n_test)).round().astype(int)]) if train else []
    pick_te = list(np.asarray(test)[np.linspace(0, len(test) - 1, n_test).round().astype(int)]) if n_test else []
    order = list(dict.fromkeys(pick_tr + pick_te))
    out = []
    for name in order:
        idx = np.nonzero(objects == name)[0]
        idx = idx[rng.permutation(len(idx))]
        idx = idx[np.argsort(-score[idx], kind="stable")][:per_object]
        out.append((name, idx.tolist()))
    return out


# ---------------------------------------------------------------------------------------------- README
def _fmt_q(q: dict, unit: str = "mm") -> str:
    if not q:
        return "n/a"
    return (f"median {q['median']:.2f} {unit}, mean {q['mean']:.2f}, p10 {q['p10']:.2f}, p25 {q['p25']:.2f}, "
            f"p75 {q['p75']:.2f}, p90 {q['p90']:.2f}, p99 {q['p99']:.2f}, max {q['max']:.2f}")


def _hist_table(hist: list, title: str) -> list:
    total = max(sum(hist), 1)
    lines = [f"| {title} | " + " | ".join(str(i) for i in range(len(hist))) + " |",
             "|---|" + "---:|" * len(hist),
             "| grasps | " + " | ".join(str(h) for h in hist) + " |",
             "| share | " + " | ".join(f"{h / total:.1%}" for h in hist) + " |"]
    return lines


def render_markdown(st: dict, gallery_rel: str | None) -> str:
    from .bundle import POWER_FIELDS

    meta = st["meta"]
    bundled = st.get("bundled", True)
    again = "`clickdiff-lite make-data --datasheet-only --force`" if bundled else \
        f"`clickdiff-lite make-data --datasheet-only --out {Path(st['path']).parent}`"
    L = ["# data_samples: the bundled synthetic grasp dataset" if bundled else
         f"# A synthetic grasp dataset (`{Path(st['path']).parent}`, not the bundled one)", "",
         f"<!-- generated by clickdiff_lite.data.datasheet from synthetic/grasps.npz; do not edit: rerun {again} -->",
         "",
         "Grasps synthesised by this workbook's own generator (`clickdiff_lite.data.synthetic`: batched optimisation of "
         "the 61 MANO parameters against contact, penetration, self-collision, pose-prior and joint-limit energies) on "
         "its own procedural objects (`clickdiff_lite.objects`), with the built-in **stand-in hand (not MANO)** unless "
         "stated otherwise. No licensed data is in here. `clickdiff_lite.data.load_samples(\"synthetic\", split)` turns "
         "it into training samples (object points, contact maps, SCMs).", "",
         "## How it was made", "",
         "```", st["command"], "```", "",
         f"Seed {meta.get('seed')}, synthesis version {meta.get('synthesis_version')}, bundle key `{meta.get('key')}`. "
         "The same command with the same seed reproduces the same grasps (tested in `tests/test_synthetic.py` on a "
         "small count); the number of workers does not change the result.",
         f"Every number below is computed from `synthetic/grasps.npz` by {again}"
         + (" (`--force`: the bundled folder)." if bundled else "."), ""]
    f = st.get("file")
    if f:
        L += ["Files this sheet describes:", "",
              f"- `synthetic/{f['name']}`: {f['bytes']:,} bytes, SHA-256 `{f['sha256']}`",
              "- `synthetic/gallery.png`: drawn from it by the same command", ""]
    syn = (meta.get("spec") or {}).get("synthesis") or {}
    if syn:
        keys = [k for k in ("batch_size", "steps", "min_touching", "min_scm_fingers", "contact_tol", "max_penetration",
                            "max_limit_excess", "max_self_overlap", "w_pen_start", "w_pen", "finger_count_probs") if k in syn]
        keys += [k for k in POWER_FIELDS if syn.get("power_prob")]
        L += ["Synthesis settings: " + ", ".join(f"`{k}={syn[k]}`" for k in keys) + ".", ""]
    L += ["## Issue bars", "", "| bar | value | |", "|---|---:|---|"]
    L += [f"| {name} | {val} | {'pass' if ok else '**FAIL**'} |" for name, ok, val in st["bars"]]
    sc = st["split_counts"]
    L += ["", "## Counts", "",
          f"{st['n']} grasps: {sc['train']} train, {sc['val']} val, {sc['test']} test; "
          f"{len(st['train_objects'])} training objects (10 % of each one's grasps are validation), "
          f"{len(st['test_objects'])} unseen test objects of other shapes.", "",
          "| object | split | train | val | test | attempts | acceptance | grasps/s |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    rep = {r.get("object"): r for r in st["reports"]}
    for name, c in st["counts"].items():
        r = rep.get(name, {})
        kind = "test" if c["test"] else "train"
        acc = r.get("acceptance_rate")
        gps = r.get("grasps_per_s")
        L.append(f"| {name} | {kind} | {c['train']} | {c['val']} | {c['test']} | {r.get('attempted', 'n/a')} | "
                 f"{'n/a' if acc is None else f'{acc:.1%}'} | {'n/a' if gps is None else f'{gps:.3f}'} |")
    tot = st.get("total_report")
    if tot:
        rej = ", ".join(f"{k} {v}" for k, v in tot["rejected"].items() if v) or "none"
        L += ["", f"Synthesis overall: {tot['attempted']} attempts, {tot['passed']} passed the quality bar "
              f"(acceptance {tot['acceptance_rate']:.1%}), {tot['kept']} kept; rejected by first failed criterion: {rej}. "
              f"{tot['seconds'] / 60:.1f} CPU-process minutes in all ({tot['grasps_per_s']:.3f} kept grasps/s per process; "
              f"wall time of the run {meta.get('seconds', float('nan')) / 60:.1f} min)."]
    L += ["", "## Quality", ""]
    if "scm_fingers_hist" in st:
        L += ["Touching fingers per grasp, **SCM sense** (a fingertip-region vertex within 5 mm of the surface: the "
              "finger has a non-empty SCM column):", ""] + _hist_table(st["scm_fingers_hist"], "fingers") + [
              "", f"{st['scm_frac_3plus']:.1%} of the grasps have 3 or more fingers touching in the SCM sense.", ""]
    if "pad_fingers_hist" in st:
        L += ["Touching fingers per grasp, **pad sense** (the quality bar's: a pad vertex within 2 mm of the surface):", ""]
        L += _hist_table(st["pad_fingers_hist"], "fingers") + ["", f"{st['pad_frac_3plus']:.1%} have 3 or more.", ""]
    key = "scm_per_finger_frac" if "scm_per_finger_frac" in st else "pad_per_finger_frac"
    if key in st:
        L += ["Share of grasps each finger touches (" + ("SCM" if key.startswith("scm") else "pad") + " sense): "
              + ", ".join(f"{FINGERS[f]} {st[key][f]:.0%}" for f in range(N_FINGERS)) + ".", ""]
    if "chosen_fingers_hist" in st:
        L += ["Fingers the optimisation was asked to touch (0..5): " + ", ".join(str(h) for h in st["chosen_fingers_hist"]) + ".", ""]
    L += [f"Deepest penetration of a hand vertex into the object: {_fmt_q(st['penetration_mm'])}; "
          f"{st['penetration_frac_le_3mm']:.1%} of grasps at or below 3 mm (the bar rejects above 5 mm).", ""]
    if "touching_pad_distance_mm" in st:
        L += [f"Nearest pad vertex of the touching fingers (signed, negative inside): {_fmt_q(st['touching_pad_distance_mm'])}.", ""]
    if "self_overlap_mm" in st:
        L += [f"Finger sphere-chain overlap (self-collision proxy, rejected above 4 mm): {_fmt_q(st['self_overlap_mm'])}.", ""]
    p = st.get("pose") or {}
    if p:
        L += ["## Pose spread", "",
              f"- finger pose (45 axis-angle numbers): mean per-number standard deviation {p['finger_pose_mean_std_rad']:.3f} rad, "
              f"total {p['finger_pose_total_std_rad']:.2f} rad" + (f" (GRAB's grasp prior: {p['grab_prior_total_std_rad']:.2f} rad)"
                                                                  if "grab_prior_total_std_rad" in p else "")
              + f"; {p['finger_pose_pca_components_90']} principal components hold 90 % of its variance;",
              f"- approach directions (object centre to wrist): mean resultant length {p['approach_resultant_length']:.2f} "
              "(0 = from all around, 1 = all from one side); wrist distance from the object centre "
              + _fmt_q(p["wrist_distance_mm"]) + ";",
              f"- per-object diversity (mean pairwise per-joint distance of the 21 joints, `metrics.diversity`): median "
              f"{p['diversity_mm_median']:.1f} mm over objects;",
              f"- {p['betas_nonzero_frac']:.0%} of the grasps use non-zero hand shape (betas).", ""]
    if gallery_rel:
        L += ["## Gallery", "", f"![a few grasps on several objects]({gallery_rel})", ""]
    L += ["## Storage", "", f"`synthetic/grasps.npz`: {st['storage_mb']:.2f} MB (compressed npz: MANO parameters and "
          "quality numbers only; object points, contact maps and SCMs are recomputed by `load_samples` and cached "
          "outside the repository). Keys: see `clickdiff_lite/data/bundle.py`.", ""]
    return "\n".join(L)


def stats_json(st: dict) -> str:
    """The stats as JSON (for notebooks and tests), without the bulky meta reports."""
    slim = {k: v for k, v in st.items() if k not in ("meta",)}
    return json.dumps(slim, indent=1, default=str)
