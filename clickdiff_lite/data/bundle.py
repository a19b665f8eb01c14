"""The bundled synthetic dataset (``data_samples/synthetic/``): what ``clickdiff-lite make-data`` writes.

One file, ``grasps.npz``, holds every kept grasp of the procedural library's objects (the grasp itself is 61
MANO numbers; object points, contact maps and SCMs are recomputed from it by :func:`clickdiff_lite.data.load_samples`
and cached, so the file stays small):

==================  ===========  ==========================================================================
key                 shape        meaning
==================  ===========  ==========================================================================
params              (S, 61)      MANO parameters in the object frame (clickdiff_lite.constants layout), float32
object              (S,)         object name (library name), str
split               (S,)         "train" | "val" | "test"
chosen, touching    (S, 5)       fingers asked to touch / fingers with a pad vertex within 2 mm (bool)
scm_touching        (S, 5)       fingers whose fingertip region is within 5 mm (non-empty SCM column)
finger_distance_mm  (S, 5)       nearest pad vertex to the surface per finger (mm, negative inside)
penetration_mm      (S,)         deepest hand vertex inside the object (mm)
self_overlap_mm     (S,)         largest finger sphere-chain overlap (mm)
attempt             (S,)         seeded attempt index within its object (reproducibility)
meta                ()           JSON: seed, counts, synthesis config, versions, per-object reports
==================  ===========  ==========================================================================

Splits: the training objects' grasps are split 90 / 10 into train / val (seeded, per object); the test objects
(:data:`clickdiff_lite.objects.TEST_OBJECTS`, other shapes than any training family) are the unseen split.

Making it is resumable: each object's grasps are written atomically to a part file in the cache before the
final file is assembled, so an interrupted run continues where it stopped.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .._io import atomic_save_npz, cache_dir
from ..errors import DataError, InputError
from .synthetic import SYNTHESIS_VERSION, SynthesisConfig, synthesize_grasps

log = logging.getLogger(__name__)

BUNDLE_FORMAT = "clickdiff_lite.synthetic_grasps/1"
#: SynthesisConfig fields of the power grasps (issue 12), left out of a spec's key when power_prob is 0.
POWER_FIELDS = ("power_prob", "w_palm", "palm_tol")
FILE_NAME = "grasps.npz"

#: Synthesis settings of the bundled dataset: the quality bar tightened to >= 3 fingers with a pad vertex within
#: 2 mm, plus >= 3 fingers touching in the SCM's sense (fingertip region within tau = 5 mm: 3+ non-empty SCM
#: columns), and mostly 3-5 chosen fingers.
BUNDLE_SYNTHESIS = SynthesisConfig(min_touching=3, min_scm_fingers=3, finger_count_probs=(0.02, 0.28, 0.30, 0.40))


@dataclass(frozen=True)
class BundleSpec:
    """What to make: grasps per training / test object, validation fraction, seed, synthesis settings."""

    per_train_object: int = 125
    per_test_object: int = 95
    val_fraction: float = 0.1
    seed: int = 0
    synthesis: SynthesisConfig = BUNDLE_SYNTHESIS
    objects_train: tuple = ()
    objects_test: tuple = ()
    max_attempts_per_object: int = 1600

    def resolved(self) -> "BundleSpec":
        from ..objects import list_objects

        return _with_objects(self, list_objects)

    def key(self) -> str:
        return _spec_key(self)


def _with_objects(spec, list_objects: Callable[[str], list]):
    """``spec`` (a dataclass with ``objects_train`` / ``objects_test``) with empty object lists filled in from
    ``list_objects("train" | "test")``."""
    return replace(spec, objects_train=tuple(spec.objects_train or list_objects("train")),
                   objects_test=tuple(spec.objects_test or list_objects("test")))


def _spec_key(spec) -> str:
    """12 hex digits that change with the spec (a dataclass), the synthesis version and the stand-in hand."""
    from ..hand.standin import _cache_key

    d = asdict(spec)
    syn = d.get("synthesis")
    if isinstance(syn, dict) and not syn.get("power_prob"):  # without power grasps, the keys made before they existed
        for k in POWER_FIELDS:
            syn.pop(k, None)
    blob = json.dumps({"spec": d, "v": SYNTHESIS_VERSION, "hand": _cache_key()}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def _check_object_lists(spec) -> None:
    """InputError when an object is in both ``spec.objects_train`` and ``spec.objects_test``."""
    overlap = set(spec.objects_train) & set(spec.objects_test)
    if overlap:
        raise InputError(f"objects {sorted(overlap)} are in both the training and the test list.")


def default_dir() -> Path:
    from ..paths import data_samples_dir

    return data_samples_dir() / "synthetic"


def _object_seed(seed: int, name: str) -> int:
    return int(np.random.SeedSequence([int(seed), int(hashlib.sha1(name.encode()).hexdigest()[:8], 16)])
               .generate_state(1)[0] % (2 ** 31))


_PART_KEYS = ("params", "chosen", "touching", "scm_touching", "finger_distance_mm", "penetration_mm",
              "self_overlap_mm", "attempt", "report")


def _part_ok(part: Path) -> bool:
    """Whether a cached per-object part file reads back whole (every array, the report JSON)."""
    try:
        with np.load(part, allow_pickle=False) as z:
            if any(k not in z.files for k in _PART_KEYS):
                return False
            n = {len(z[k]) for k in _PART_KEYS if k != "report"}
            json.loads(str(z["report"]))
        return len(n) == 1
    except Exception:  # noqa: BLE001 - any failure to read means: make it again
        return False


def _make_part(args) -> Path:
    name, n, spec, part = args
    import torch

    if os.environ.get("CLICKDIFF_WORKER_THREADS"):
        torch.set_num_threads(int(os.environ["CLICKDIFF_WORKER_THREADS"]))
    if part.is_file():
        if _part_ok(part):
            return part
        log.warning("make-data: part file %s is unreadable or incomplete (an interrupted or damaged write); "
                    "synthesising %s again", part, name)
    res = synthesize_grasps(name, n, seed=_object_seed(spec.seed, name), config=spec.synthesis,
                            max_attempts=spec.max_attempts_per_object, object_name=name, progress=False)
    if len(res) < n:
        log.warning("%s: only %d of %d grasps passed within %d attempts", name, len(res), n, res.report.attempted)
    atomic_save_npz(part, params=res.params, chosen=res.chosen, touching=res.touching, scm_touching=res.scm_touching,
                    finger_distance_mm=res.finger_distance_mm, penetration_mm=res.penetration_mm,
                    self_overlap_mm=res.self_overlap_mm, attempt=res.attempt,
                    report=np.asarray(json.dumps(res.report.as_dict())))
    return part


def make_bundle(spec: BundleSpec = BundleSpec(), out_dir=None, *, workers: int = 1, progress: bool = True) -> Path:
    """Synthesise the dataset of ``spec`` and write ``out_dir/grasps.npz`` (atomically); returns its path.

    ``workers`` > 1 runs objects in parallel processes (one torch thread each). Same spec -> same file contents.
    """
    from tqdm.auto import tqdm

    spec = spec.resolved()
    if not 0 <= spec.val_fraction < 1:
        raise InputError(f"val_fraction must be in [0, 1), got {spec.val_fraction}.")
    _check_object_lists(spec)
    out_dir = Path(out_dir) if out_dir is not None else default_dir()
    parts_dir = cache_dir() / "synthetic_parts" / spec.key()
    train_jobs = [(o, spec.per_train_object, spec, parts_dir / f"{o}.npz") for o in spec.objects_train]
    test_jobs = [(o, spec.per_test_object, spec, parts_dir / f"{o}.npz") for o in spec.objects_test]
    jobs = []  # interleaved (one test object after every few training objects): partial runs cover both splits
    step = max(1, len(train_jobs) // max(1, len(test_jobs)))
    while train_jobs or test_jobs:
        jobs += train_jobs[:step] + test_jobs[:1]
        train_jobs, test_jobs = train_jobs[step:], test_jobs[1:]
    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc="objects", unit="object", disable=not progress)
    if workers > 1:
        import multiprocessing as mp

        os.environ.setdefault("CLICKDIFF_WORKER_THREADS", "1")
        with mp.get_context("spawn").Pool(workers) as pool:
            for _ in pool.imap_unordered(_make_part, jobs):
                bar.update(1)
    else:
        for job in jobs:
            _make_part(job)
            bar.update(1)
    bar.close()
    return assemble(spec, parts_dir, out_dir, seconds=time.perf_counter() - t0)


def assemble(spec: BundleSpec, parts_dir: Path, out_dir: Path, seconds: float = float("nan")) -> Path:
    """Join the per-object part files into one ``grasps.npz`` with splits and metadata."""
    cols = {k: [] for k in ("params", "chosen", "touching", "scm_touching", "finger_distance_mm", "penetration_mm",
                            "self_overlap_mm", "attempt")}
    objects, splits, reports = [], [], []
    for name in list(spec.objects_train) + list(spec.objects_test):
        with np.load(parts_dir / f"{name}.npz") as z:
            K = len(z["params"])
            for k in cols:
                cols[k].append(z[k])
            reports.append(json.loads(str(z["report"])))
        split = np.full(K, "test" if name in spec.objects_test else "train", dtype=object)
        if name in spec.objects_train and K > 1:
            rng = np.random.default_rng(_object_seed(spec.seed + 1, name))
            n_val = int(round(spec.val_fraction * K))
            split[rng.permutation(K)[:n_val]] = "val"
        objects += [name] * K
        splits += list(split)
    arrays = {k: np.concatenate(v) for k, v in cols.items()}
    meta = {"format": BUNDLE_FORMAT, "seed": spec.seed, "synthesis_version": SYNTHESIS_VERSION,
            "key": spec.key(), "spec": asdict(spec), "reports": reports, "seconds": seconds,
            "counts": {s: int(np.sum(np.asarray(splits) == s)) for s in ("train", "val", "test")}}
    out = Path(out_dir) / FILE_NAME
    atomic_save_npz(out, object=np.asarray(objects, dtype=str), split=np.asarray(splits, dtype=str),
                    meta=np.asarray(json.dumps(meta, default=str)), **arrays)
    log.info("wrote %s (%d grasps)", out, len(objects))
    return out


def _find_grasp_file(root, default_dir: Callable[[], Path], folder: str, what: str, make_command: str) -> Path:
    """The ``grasps.npz`` of ``root``: ``default_dir()/grasps.npz`` when ``root`` is None, else ``root`` itself when it
    is a file, else ``root/grasps.npz`` or ``root/{folder}/grasps.npz``; DataError (naming ``what`` file and how to
    write one, ``make_command --out root``) when none is there."""
    if root is None:
        return default_dir() / FILE_NAME
    root = Path(os.fspath(root)).expanduser()
    if root.is_file():
        return root
    for cand in (root / FILE_NAME, root / folder / FILE_NAME):
        if cand.is_file():
            return cand
    raise DataError(f"no {what} file under {root}: expected {root / FILE_NAME} or "
                    f"{root / folder / FILE_NAME}. Write one with `{make_command} --out {root}`.")


def read_bundle(path=None) -> dict:
    """Read ``grasps.npz`` (default: the bundled one) into a dict of arrays plus ``meta`` (a dict)."""
    path = Path(path) if path is not None else default_dir() / FILE_NAME
    if path.is_dir():
        path = path / FILE_NAME
    if not path.is_file():
        raise DataError(f"no synthetic grasp file at {path}. Run `clickdiff-lite make-data` to write it "
                        f"(or pass the folder that holds {FILE_NAME}).")
    return _read_npz_with_meta(path, BUNDLE_FORMAT)


def _read_npz_with_meta(path: Path, fmt: str) -> dict:
    """Every array of the npz at ``path``, its ``meta`` (JSON) read into a dict, which must say ``format`` ``fmt``
    (DataError otherwise)."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    meta = json.loads(str(out.pop("meta")))
    if meta.get("format") != fmt:
        raise DataError(f"{path} is not a {fmt} file (format {meta.get('format')!r}).")
    out["meta"] = meta
    return out
