"""Synthetic two-handed grasps on the articulated objects (issue 14, item 2): ARCTIC-like training data without ARCTIC.

For each object (:mod:`clickdiff_lite.objects.articulated`) and each of a few seeded articulation angles, the object
mesh at that angle (object frame: centred on its centroid) gets single-hand grasps of the **right** hand and, with
the **left** hand model (``load_hand("left")``, the mirrored stand-in or real ``MANO_LEFT.pkl``), of the left
hand, both from :func:`clickdiff_lite.data.synthetic.synthesize_grasps` (the same optimisation and quality bar as
the one-hand data: each kept hand touches the object with >= 3 fingers and penetrates it by <= 5 mm). The two sets
are then **paired** (:func:`pair_hands`), seeded:

- the two hands must keep ``min_hand_gap`` (1 cm) between any right and any left vertex (no hand-hand collision);
- with probability ``prefer_split_parts`` a pair is drawn among those where the hands mostly touch different parts
  (one holds the base, the other the lid / screen / cap / moving blade: ARCTIC's typical use), else among all;
- every grasp is used at most once.

The bundle (``data_samples/synthetic_bimanual/grasps.npz``, :func:`make_bimanual_bundle`) stores only parameters and
quality numbers; :func:`clickdiff_lite.data.load_samples` ("synthetic-bimanual") recomputes points, contact maps and
the 10-column SCM (:mod:`clickdiff_lite.data.bimanual`).

=================  ============  ==========================================================================
key                shape         meaning
=================  ============  ==========================================================================
params             (S, 2, 61)    right | left MANO parameters in the object frame at ``articulation``, float32
articulation       (S,)          articulation angle of the object, radians
object             (S,)          articulated object name
split              (S,)          "train" | "val" | "test"
domain             (S,)          "in" (a training object's held-out pair) | "out" (an unseen test object)
touching           (S, 2, 5)     fingers with a pad vertex within 2 mm, per hand
scm_touching       (S, 2, 5)     fingers with a non-empty SCM column (fingertip region within 5 mm), per hand
penetration_mm     (S, 2)        deepest vertex of each hand inside the object (mm)
hand_gap_mm        (S,)          smallest right-left vertex distance (mm)
main_part          (S, 2)        the part each hand touches most (1 = moving part, 2 = base; 0 = none)
attempt            (S, 2)        seeded attempt index of each hand's grasp
meta               ()            JSON: format, seed, spec, per-(object, angle) synthesis reports, seconds
=================  ============  ==========================================================================

Splits: training objects' pairs are split 80 / 10 / 10 into train / val / test ("in"-domain test); the test objects
(:func:`~clickdiff_lite.objects.articulated.list_articulated` ("test"): flip phone, scissors) are all "out"-domain
test, the paper's Table 2 distinction.
"""
from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from .._io import atomic_save_npz, atomic_write_text, cache_dir
from ..constants import FINGERS, N_FINGERS, N_MANO
from ..errors import DataError, InputError
from .bimanual import SIDES, BimanualRecords
from .bundle import (BUNDLE_SYNTHESIS, _check_object_lists, _find_grasp_file, _read_npz_with_meta, _spec_key,
                     _with_objects)
from .synthetic import SYNTHESIS_VERSION, SynthesisConfig, synthesize_grasps

log = logging.getLogger(__name__)

BIMANUAL_FORMAT = "clickdiff_lite.synthetic_bimanual_grasps/1"
FILE_NAME = "grasps.npz"


@dataclass(frozen=True)
class BimanualSpec:
    """What to make: articulation angles per object, pairs per angle, hand attempts, pairing rules, seed.

    Attributes:
        angles_per_object: articulation angles per object (stratified over its range, seeded jitter).
        pairs_per_angle: two-hand pairs wanted per angle (fewer when the pairing rules run out of grasps).
        attempts_per_hand: single-hand attempts per hand and angle (``synthesize_grasps``'s ``max_attempts``).
        min_hand_gap: metres between the closest right and left vertices of a pair.
        prefer_split_parts: probability of drawing a partner among grasps of the other part.
        val_fraction, test_fraction: of each training object's pairs (seeded).
        synthesis: single-hand settings (default: the one-hand bundle's, >= 3 touching fingers).
    """

    angles_per_object: int = 3
    pairs_per_angle: int = 24
    attempts_per_hand: int = 64
    min_hand_gap: float = 0.01
    prefer_split_parts: float = 0.7
    val_fraction: float = 0.1
    test_fraction: float = 0.1
    seed: int = 0
    synthesis: SynthesisConfig = BUNDLE_SYNTHESIS
    objects_train: tuple = ()
    objects_test: tuple = ()

    def resolved(self) -> "BimanualSpec":
        from ..objects.articulated import list_articulated

        return _with_objects(self, list_articulated)

    def key(self) -> str:
        return _spec_key(self)


def default_dir() -> Path:
    from ..paths import data_samples_dir

    return data_samples_dir() / "synthetic_bimanual"


def _seed(*parts) -> int:
    ints = [int(hashlib.sha1(str(p).encode()).hexdigest()[:8], 16) if isinstance(p, str) else int(p) for p in parts]
    return int(np.random.SeedSequence(ints).generate_state(1)[0] % (2 ** 31))


def object_angles(name: str, k: int, seed: int) -> np.ndarray:
    """``k`` articulation angles of object ``name``: one per equal slice of its range, at a seeded spot in it."""
    from ..objects.articulated import articulated_object

    lo, hi = articulated_object(name).angle_range
    u = np.random.default_rng(_seed(seed, name, "angles")).random(k)
    return lo + (np.arange(k) + u) / k * (hi - lo)


# ------------------------------------------------------------------------------------------- pairing
def _min_gap(vr: torch.Tensor, vl: torch.Tensor, chunk: int = 8) -> np.ndarray:
    """(Kr, Kl) smallest distance (m) between the vertices of right grasp i and left grasp j."""
    out = np.zeros((len(vr), len(vl)))
    for i in range(len(vr)):
        for j0 in range(0, len(vl), chunk):
            out[i, j0:j0 + chunk] = torch.cdist(vl[j0:j0 + chunk], vr[i][None].expand(len(vl[j0:j0 + chunk]), -1, -1)
                                                ).amin((1, 2)).numpy()
    return out


def _main_part(points: torch.Tensor, parts: np.ndarray, verts: torch.Tensor, tau: float = 0.005) -> np.ndarray:
    """(K,) the part (1 / 2) with most object points within ``tau`` of each hand, 0 when none is."""
    from ..contact import contact_distance

    near = (contact_distance(points[None].expand(len(verts), -1, -1), verts) < tau).numpy()
    counts = np.stack([(near & (parts == p)[None]).sum(1) for p in (1, 2)], 1)
    return np.where(counts.sum(1) > 0, counts.argmax(1) + 1, 0)


def pair_hands(gap: np.ndarray, part_r: np.ndarray, part_l: np.ndarray, n: int, rng: np.random.Generator,
               min_gap: float, prefer_split: float) -> list[tuple[int, int]]:
    """Up to ``n`` (right, left) index pairs (module docstring rules); each grasp is used at most once."""
    used, pairs = set(), []
    for i in rng.permutation(gap.shape[0]):
        if len(pairs) >= n:
            break
        cands = [j for j in range(gap.shape[1]) if j not in used and gap[i, j] >= min_gap]
        if not cands:
            continue
        split = [j for j in cands if part_l[j] != part_r[i] and part_l[j] and part_r[i]]
        pool = split if split and rng.random() < prefer_split else cands
        j = int(pool[rng.integers(len(pool))])
        used.add(j)
        pairs.append((int(i), j))
    return pairs


def synthesize_bimanual(name: str, angle: float, n_pairs: int, seed: int, *, hands=None,
                        spec: BimanualSpec = BimanualSpec()) -> dict:
    """Two-handed grasps of articulated object ``name`` at ``angle`` (rad): numpy arrays with the bundle's keys
    (module docstring) for the pairs found, plus ``reports`` (the two single-hand synthesis reports)."""
    from ..objects import sample_points
    from ..objects.articulated import articulated_object

    if hands is None:
        from ..hand import load_hand

        hands = (load_hand("right"), load_hand("left"))
    t0 = time.perf_counter()
    shape = articulated_object(name)
    mesh = shape.mesh(shape.check_angle(angle))
    per_hand = {}
    for h, hand in zip(SIDES, hands):
        if hand.side != h:
            raise InputError(f"hands must be (right, left) hand models, got a {hand.side} hand as the {h} one.")
        per_hand[h] = synthesize_grasps(mesh, spec.attempts_per_hand, seed=_seed(seed, name, h), hand=hand,
                                        config=spec.synthesis, max_attempts=spec.attempts_per_hand,
                                        object_name=f"{name}@{angle:.2f}", progress=False)
    pts, _, face = sample_points(mesh, 2048, seed=_seed(seed, name, "parts"), return_faces=True)
    pts = torch.as_tensor(pts)
    parts = shape.parts[shape.faces[face, 0]]
    verts, main = {}, {}
    with torch.no_grad():
        for h, hand in zip(SIDES, hands):
            p = torch.as_tensor(per_hand[h].params).reshape(-1, N_MANO)
            verts[h] = hand(p).vertices.float() if len(p) else torch.zeros(0, 778, 3)
            main[h] = _main_part(pts, parts, verts[h]) if len(p) else np.zeros(0, np.int64)
    gap = _min_gap(verts["right"], verts["left"]) if len(verts["right"]) and len(verts["left"]) else np.zeros((0, 0))
    rng = np.random.default_rng(_seed(seed, name, "pairs"))
    pairs = pair_hands(gap, main["right"], main["left"], n_pairs, rng, spec.min_hand_gap, spec.prefer_split_parts)
    r, l = per_hand["right"], per_hand["left"]
    i = np.asarray([p[0] for p in pairs], np.int64)
    j = np.asarray([p[1] for p in pairs], np.int64)

    def both(a, b):
        return np.stack([a[i], b[j]], 1)

    return {"params": both(r.params, l.params).astype(np.float32),
            "articulation": np.full(len(pairs), angle, np.float32),
            "touching": both(r.touching, l.touching), "scm_touching": both(r.scm_touching, l.scm_touching),
            "penetration_mm": both(r.penetration_mm, l.penetration_mm).astype(np.float32),
            "hand_gap_mm": (gap[i, j] * 1000).astype(np.float32) if len(pairs) else np.zeros(0, np.float32),
            "main_part": both(main["right"], main["left"]).astype(np.int64),
            "attempt": both(r.attempt, l.attempt).astype(np.int64),
            "reports": {"right": r.report.as_dict(), "left": l.report.as_dict(), "pairs": len(pairs),
                        "angle": float(angle), "seconds": time.perf_counter() - t0}}


# ------------------------------------------------------------------------------------------- the bundle
_KEYS = ("params", "articulation", "touching", "scm_touching", "penetration_mm", "hand_gap_mm", "main_part", "attempt")


def _object_part(name: str, spec: BimanualSpec, part: Path, hands) -> dict:
    """Every angle of one object (cached as a part file, so an interrupted run resumes)."""
    if part.is_file():
        try:
            with np.load(part, allow_pickle=False) as z:
                return {**{k: z[k] for k in _KEYS}, "reports": json.loads(str(z["reports"]))}
        except Exception:  # noqa: BLE001 - unreadable part: make it again
            log.warning("make-data --bimanual: part file %s unreadable; synthesising %s again", part, name)
    chunks = [synthesize_bimanual(name, float(a), spec.pairs_per_angle, _seed(spec.seed, name, k), hands=hands,
                                  spec=spec)
              for k, a in enumerate(object_angles(name, spec.angles_per_object, spec.seed))]
    out = {k: np.concatenate([c[k] for c in chunks]) for k in _KEYS}
    out["reports"] = [c["reports"] for c in chunks]
    atomic_save_npz(part, **{k: out[k] for k in _KEYS}, reports=np.asarray(json.dumps(out["reports"])))
    return out


def make_bimanual_bundle(spec: BimanualSpec = BimanualSpec(), out_dir=None, *, progress: bool = True) -> Path:
    """Synthesise the two-handed dataset of ``spec`` and write ``out_dir/grasps.npz`` (atomically); returns its path.
    Same spec, same hand models -> same contents."""
    from tqdm.auto import tqdm

    from ..hand import load_hand

    spec = spec.resolved()
    for f in ("val_fraction", "test_fraction"):
        if not 0 <= getattr(spec, f) < 0.5:
            raise InputError(f"{f} must be in [0, 0.5), got {getattr(spec, f)}.")
    _check_object_lists(spec)
    hands = (load_hand("right"), load_hand("left"))
    parts_dir = cache_dir() / "synthetic_bimanual_parts" / spec.key()
    t0 = time.perf_counter()
    cols = {k: [] for k in _KEYS}
    objects, splits, domains, reports = [], [], [], []
    names = list(spec.objects_train) + list(spec.objects_test)
    for name in tqdm(names, desc="articulated objects", unit="object", disable=not progress):
        res = _object_part(name, spec, parts_dir / f"{name}.npz", hands)
        K = len(res["params"])
        for k in _KEYS:
            cols[k].append(res[k])
        reports.append({"object": name, "angles": res["reports"]})
        if name in spec.objects_test:
            split, dom = np.full(K, "test", dtype=object), "out"
        else:
            split, dom = np.full(K, "train", dtype=object), "in"
            perm = np.random.default_rng(_seed(spec.seed + 1, name)).permutation(K)
            n_val, n_test = int(round(spec.val_fraction * K)), int(round(spec.test_fraction * K))
            split[perm[:n_val]] = "val"
            split[perm[n_val:n_val + n_test]] = "test"
        objects += [name] * K
        splits += list(split)
        domains += [dom] * K
    arrays = {k: np.concatenate(v) for k, v in cols.items()}
    meta = {"format": BIMANUAL_FORMAT, "seed": spec.seed, "synthesis_version": SYNTHESIS_VERSION, "key": spec.key(),
            "spec": asdict(spec), "reports": reports, "seconds": time.perf_counter() - t0,
            "hand_is_standin": bool(all(h.is_standin for h in hands)),
            "counts": {s: int(np.sum(np.asarray(splits) == s)) for s in ("train", "val", "test")}}
    out = Path(out_dir if out_dir is not None else default_dir()) / FILE_NAME
    atomic_save_npz(out, object=np.asarray(objects, dtype=str), split=np.asarray(splits, dtype=str),
                    domain=np.asarray(domains, dtype=str), meta=np.asarray(json.dumps(meta, default=str)), **arrays)
    log.info("wrote %s (%d two-handed grasps)", out, len(objects))
    return out


def bimanual_file(root=None) -> Path:
    """The two-handed ``grasps.npz``: ``root`` may be the file, its folder, or a folder holding
    ``synthetic_bimanual/``; default ``data_samples/synthetic_bimanual/grasps.npz``."""
    return _find_grasp_file(root, default_dir, "synthetic_bimanual", "two-handed grasp",
                            "clickdiff-lite make-data --bimanual")


def read_bimanual_bundle(path=None) -> dict:
    """Read a two-handed ``grasps.npz`` (default: the bundled one) into a dict of arrays plus ``meta`` (a dict)."""
    path = bimanual_file(path) if path is None or Path(path).is_dir() else Path(path)
    if not path.is_file():
        raise DataError(f"no two-handed grasp file at {path}. Run `clickdiff-lite make-data --bimanual` to write it.")
    return _read_npz_with_meta(path, BIMANUAL_FORMAT)


def synthetic_bimanual_records(split: str, root=None, domain: str | None = None) -> BimanualRecords:
    """The bundled two-handed grasps of ``split`` as :class:`~clickdiff_lite.data.bimanual.BimanualRecords`;
    ``domain`` "in" | "out" keeps only held-out pairs of training objects / pairs of unseen objects."""
    from ..objects.articulated import articulated_object
    from .features import _file_sha1

    path = bimanual_file(root)
    b = read_bimanual_bundle(path)
    keep = b["split"] == split
    if domain is not None:
        if domain not in ("in", "out"):
            raise InputError(f"domain must be None, 'in' or 'out', got {domain!r}.")
        keep &= b["domain"] == domain
    sel = np.nonzero(keep)[0]
    if len(sel) == 0:
        have = {s: int((b["split"] == s).sum()) for s in ("train", "val", "test")}
        raise DataError(f"{path} has no '{split}' two-handed grasps{'' if domain is None else f' of domain {domain!r}'} "
                        f"(counts per split: {have}).")
    return BimanualRecords(
        source="synthetic-bimanual", split=split, object_names=[str(x) for x in b["object"][sel]],
        articulation=np.asarray(b["articulation"][sel], np.float64), params=np.asarray(b["params"][sel], np.float32),
        shape=articulated_object, data_key=f"{path.name}:{_file_sha1(path)}:{domain}",
        meta={"file": str(path), "bundle_key": b["meta"].get("key"), "domain": [str(x) for x in b["domain"][sel]],
              "index_in_file": sel.tolist()})


# ------------------------------------------------------------------------------------------- datasheet
def _q(x) -> str:
    x = np.asarray(x, np.float64)
    if x.size == 0:
        return "n/a"
    q = np.quantile(x, [0.1, 0.5, 0.9])
    return f"median {q[1]:.2f}, p10 {q[0]:.2f}, p90 {q[2]:.2f}, max {x.max():.2f}"


def make_data_command(meta: dict, bundled: bool = False) -> str:
    """The ``clickdiff-lite make-data --bimanual`` command that reproduces a file, from its stored spec."""
    spec, d = meta.get("spec", {}) or {}, BimanualSpec()
    parts = ["clickdiff-lite make-data --bimanual"]
    for key, flag in (("angles_per_object", "--angles-per-object"), ("pairs_per_angle", "--pairs-per-angle"),
                      ("attempts_per_hand", "--attempts-per-hand"), ("seed", "--seed")):
        if key in spec and spec[key] != getattr(d, key):
            parts.append(f"{flag} {spec[key]}")
    try:
        from ..objects.articulated import list_articulated

        for key, split in (("objects_train", "train"), ("objects_test", "test")):
            if list(spec.get(key, [])) != list_articulated(split):
                parts.append(f"--{key.replace('_', '-')} " + " ".join(spec.get(key, [])))
    except Exception:  # pragma: no cover - the library is part of the package
        pass
    return " ".join(parts + (["--force"] if bundled else []))


def render_bimanual_datasheet(npz_path, command: str = "", gallery_rel: str | None = None) -> str:
    """The datasheet (markdown) of a two-handed ``grasps.npz``: every number computed from the file."""
    from ..objects.articulated import articulated_object

    npz = Path(npz_path)
    b = read_bimanual_bundle(npz)
    meta = b["meta"]
    command = command or make_data_command(meta, npz.resolve() == (default_dir() / FILE_NAME).resolve())
    obj, split, dom = (np.asarray(b[k]).astype(str) for k in ("object", "split", "domain"))
    S = len(obj)
    raw = npz.read_bytes()
    spec = meta.get("spec", {})
    synth_s = sum(a.get("seconds", float("nan")) for r in meta.get("reports", []) for a in r["angles"])
    L = ["# data_samples/synthetic_bimanual: two-handed grasps on articulated objects", "",
         "<!-- generated by clickdiff_lite.data.synthetic_bimanual.render_bimanual_datasheet from grasps.npz; do not "
         "edit: rerun `clickdiff-lite make-data --bimanual --datasheet-only --force` -->", "",
         "Two-handed grasps synthesised by this workbook (`clickdiff_lite.data.synthetic_bimanual`: the one-hand grasp "
         "optimisation of `clickdiff_lite.data.synthetic` run for the right hand and, with the left hand model, for the "
         "left hand, then paired without hand-hand collision) on its own articulated two-part objects "
         "(`clickdiff_lite.objects.articulated`, shaped like ARCTIC's), with the built-in **stand-in hand (not MANO)**"
         + ("" if meta.get("hand_is_standin", True) else " - here real MANO") + ". No licensed data is in here. "
         "`clickdiff_lite.data.load_samples(\"synthetic-bimanual\", split, n_points=600)` turns it into two-handed "
         "samples (object points, per-hand contact maps, the 10-column SCM).", "",
         "## How it was made", "", "```", command, "```", "",
         f"Seed {meta.get('seed')}, synthesis version {meta.get('synthesis_version')}, bundle key `{meta.get('key')}`; "
         f"{synth_s / 60:.1f} min of synthesis (one process, SDF grids included; this run "
         f"{meta.get('seconds', float('nan')) / 60:.1f} min, less when part files were cached). Spec: "
         + ", ".join(f"`{k}={spec[k]}`" for k in ("angles_per_object", "pairs_per_angle", "attempts_per_hand",
                                                   "min_hand_gap", "prefer_split_parts", "val_fraction",
                                                   "test_fraction") if k in spec) + ".", "",
         f"File: `synthetic_bimanual/{npz.name}`, {len(raw):,} bytes, SHA-256 `{hashlib.sha256(raw).hexdigest()}`.", "",
         "## Counts", "",
         f"{S} two-handed grasps: " + ", ".join(f"{int((split == s).sum())} {s}" for s in ("train", "val", "test"))
         + f" ({int(((split == 'test') & (dom == 'in')).sum())} in-domain test, "
           f"{int(((split == 'test') & (dom == 'out')).sum())} out-of-domain test).", "",
         "| object | what | domain | angles (deg) | train | val | test | right attempts / kept | left attempts / kept |",
         "|---|---|---|---|---:|---:|---:|---:|---:|"]
    for rep in meta.get("reports", []):
        name = rep["object"]
        m = obj == name
        shape = articulated_object(name)
        angs = ", ".join(f"{np.degrees(a['angle']):.0f}" for a in rep["angles"])
        ra = sum(a["right"]["attempted"] for a in rep["angles"])
        rk = sum(a["right"]["kept"] for a in rep["angles"])
        la = sum(a["left"]["attempted"] for a in rep["angles"])
        lk = sum(a["left"]["kept"] for a in rep["angles"])
        d = "out" if (dom[m] == "out").any() else "in"
        L.append(f"| {name} | {shape.description} | {d} | {angs} | {int((m & (split == 'train')).sum())} | "
                 f"{int((m & (split == 'val')).sum())} | {int((m & (split == 'test')).sum())} | {ra} / {rk} | {la} / {lk} |")
    sc = np.asarray(b["scm_touching"], bool)
    L += ["", "## Quality", "",
          "Both hands touch the object in every grasp (each hand passed the one-hand quality bar: >= 3 fingers with a pad "
          "vertex within 2 mm and >= 3 fingers with a non-empty SCM column, deepest penetration <= 5 mm).", ""]
    for h, side in enumerate(SIDES):
        k = sc[:, h].sum(1)
        L.append(f"- {side} hand: SCM-sense touching fingers per grasp 0..5: "
                 + ", ".join(str(int((k == i).sum())) for i in range(N_FINGERS + 1))
                 + "; share per finger: " + ", ".join(f"{FINGERS[f]} {sc[:, h, f].mean():.0%}" for f in range(N_FINGERS))
                 + f"; deepest penetration (mm) {_q(np.asarray(b['penetration_mm'])[:, h])}.")
    mp = np.asarray(b["main_part"])
    L += [f"- smallest distance between the two hands (mm): {_q(b['hand_gap_mm'])} (pairs need >= "
          f"{1000 * spec.get('min_hand_gap', 0.01):.0f} mm);",
          f"- the hands touch mostly different parts (one the base, one the moving part) in "
          f"{float(((mp[:, 0] != mp[:, 1]) & (mp > 0).all(1)).mean()) if S else float('nan'):.0%} of the grasps; "
          f"the right hand is mostly on the moving part in {float((mp[:, 0] == 1).mean()) if S else float('nan'):.0%}, "
          f"the left in {float((mp[:, 1] == 1).mean()) if S else float('nan'):.0%}.", "",
          *(["## Gallery", "", f"![one two-handed grasp per object]({gallery_rel})", ""] if gallery_rel else []),
          "## Storage", "",
          f"`synthetic_bimanual/grasps.npz`: {len(raw) / 1e6:.2f} MB (parameters and quality numbers only; object points, "
          "maps and SCMs are recomputed by `load_samples` and cached outside the repository). Keys: see "
          "`clickdiff_lite/data/synthetic_bimanual.py`.", ""]
    return "\n".join(L)


def write_bimanual_datasheet(npz_path, command: str = "", gallery: bool = True) -> Path:
    """Write ``README.md`` (and, with ``gallery``, ``gallery.png``: one grasp per object) beside ``npz_path``
    (atomically); returns the README's path."""
    npz = Path(npz_path)
    rel = None
    if gallery:
        from .bimanual_gallery import render_bimanual_gallery

        rel = render_bimanual_gallery(npz, npz.parent / "gallery.png").name
    return atomic_write_text(npz.parent / "README.md", render_bimanual_datasheet(npz, command, rel))


__all__ = ["BimanualSpec", "synthesize_bimanual", "pair_hands", "make_bimanual_bundle", "read_bimanual_bundle",
           "bimanual_file", "synthetic_bimanual_records", "render_bimanual_datasheet", "write_bimanual_datasheet",
           "object_angles", "default_dir", "make_data_command", "BIMANUAL_FORMAT", "FILE_NAME"]
