"""Training samples from any data source: object points, the hand, contact maps and SCMs (paper section 4.1).

:func:`load_samples` turns a list of grasps (61 MANO parameters + an object mesh + the object's pose) into the one
sample format every later stage reads, :class:`~clickdiff_lite.data.dataset.GraspSamples`:

- ``obj_points``, ``obj_normals`` (S, N, 3): ``N`` points sampled on the object's surface, area-weighted, seeded
  (``sample_points(mesh, N, seed=point_seed)``: the same points for every grasp of one object, posed with the
  grasp's object pose), with their unit outward normals;
- ``mano`` (S, 61), ``hand_vertices`` (S, 778, 3), ``hand_joints`` (S, 21, 3): the hand layer's output;
- ``contact_distance`` (S, N): metres from each object point to the nearest hand vertex
  (:func:`~clickdiff_lite.contact.contact_distance`, ARCTIC's ``dist.or``; the official release feeds this raw);
- ``contact_heatmap`` (S, N) = ``1 - clip(d / tau_heatmap, 0, 1)``, the contact map C the semantic module generates;
- ``binary`` (S, N) = BM, 1 where ``d < tau_binary`` (the paper's ``1 - B``);
- ``gaussian`` (S, N) = GM, BM smoothed over the point cloud: ``gm_i = sum_j K_ij b_j / sum_j K_ij`` with
  ``K_ij = exp(-|p_i - p_j|^2 / (2 sigma^2))`` (:func:`~clickdiff_lite.contact.gaussian_map`, the same function
  inference calls; one kernel per object on its template points, shared by all its grasps, because ``K`` depends
  on the object's points only and distances do not change with the object pose);
- ``scm`` (S, N, 5): SCM = FingertouchAnalysis(O, H) (Eq. 1) with ``HandModel.scm_labels`` (fingertip regions) and
  ``tau_scm`` = 5 mm, 1 = touched (:func:`~clickdiff_lite.contact.semantic_contact_map`).

Frames. Synthetic grasps live in the library object's frame (centred on its centroid). GRAB frames keep the
GrabNet convention: the object's template points posed as ``p @ R + t`` (``t = 0`` in the shipped subset: the
object is centred) and the hand's parameters as stored; normals are rotated the same way (``n @ R``).

Caching. The features are computed once per (source, split, N, thresholds, point seed, data-file hash, hand-model
hash, feature version) and written atomically to ``cache_dir()/features/`` in a compact form (per-object points,
distances, GM, SCM bits, hand vertices); the next call only reads and expands it (seconds). Delete the folder to
force a recomputation.

Memory: a sample holds ``15 N + 2,460`` float32 numbers (N = 2048: ~130 kB), so 2,500 training samples at
N = 2048 take ~330 MB; quick runs use a smaller N.
"""
from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from .._io import atomic_save_npz, cache_dir
from ..constants import N_FINGERS, TAU_BINARY, TAU_HEATMAP, TAU_SCM
from ..errors import DataError, InputError
from .dataset import GraspSamples

log = logging.getLogger(__name__)

#: Bump when the computed features change for the same inputs (invalidates every cache entry).
#: 2: GM from ``contact.gaussian_map`` (exact squared distances; changes GM by up to ~4e-6).
FEATURES_VERSION = 2

SOURCES = ("synthetic", "grab")
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class FeatureConfig:
    """What a sample's features depend on besides the data: point count, seed, thresholds (metres).

    Attributes:
        n_points: N object points per sample (2048 paper/GRAB, 600 ARCTIC, smaller for quick runs).
        point_seed: seed of ``sample_points`` (one point set per object).
        tau_heatmap: distance at which the contact heatmap reaches 0.
        tau_binary: BM threshold.
        tau_scm: SCM threshold (fingertip region within this of a point).
        sigma_gaussian: GM kernel width.
    """

    n_points: int = 2048
    point_seed: int = 0
    tau_heatmap: float = TAU_HEATMAP
    tau_binary: float = TAU_BINARY
    tau_scm: float = TAU_SCM
    sigma_gaussian: float = 0.005

    def __post_init__(self):
        if isinstance(self.n_points, bool) or not isinstance(self.n_points, (int, np.integer)) or self.n_points < 1:
            raise InputError(f"n_points must be a positive int (object points per sample), got {self.n_points!r}.")
        for name in ("tau_heatmap", "tau_binary", "tau_scm", "sigma_gaussian"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f"{name} must be a positive distance in metres, got {v!r}.")


# --------------------------------------------------------------------------------------------- records
@dataclass
class GraspRecords:
    """Grasps before featurisation (what a data source hands to :func:`compute_features`).

    Attributes:
        source, split: names stored with the samples.
        object_names: (S,) object of each grasp.
        params: (S, 61) float32 MANO parameters (object frame).
        obj_rotmat: (S, 3, 3) float32 object rotation applied to template points as ``p @ R`` (row vectors).
        obj_transl: (S, 3) float32 object translation (m).
        mesh: ``name -> trimesh.Trimesh`` (template frame).
        data_key: a string that changes whenever the data changes (file hashes).
        meta: extra facts stored with the samples (e.g. GRAB frame names).
    """

    source: str
    split: str
    object_names: list
    params: np.ndarray
    obj_rotmat: np.ndarray
    obj_transl: np.ndarray
    mesh: Callable[[str], Any]
    data_key: str
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.object_names)


def _file_sha1(path: Path, _memo: dict = {}) -> str:  # noqa: B006 - deliberate per-process memo
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _memo:
        h = hashlib.sha1()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _memo[key] = h.hexdigest()
    return _memo[key]


def hand_key(hand) -> str:
    """A string identifying the hand model (side + hash of its model file)."""
    p = Path(getattr(hand, "model_path", ""))
    body = _file_sha1(p) if p.is_file() else str(p)
    return f"{getattr(hand, 'side', 'right')}:{body}"


# -------------------------------------------------------------------------------------- data sources
def synthetic_file(root=None) -> Path:
    """The synthetic ``grasps.npz``: ``root`` may be the file, its folder, or a folder holding ``synthetic/``;
    default ``data_samples/synthetic/grasps.npz``."""
    from .bundle import _find_grasp_file, default_dir

    return _find_grasp_file(root, default_dir, "synthetic", "synthetic grasp", "clickdiff-lite make-data")


def synthetic_records(split: str, root=None) -> GraspRecords:
    """The bundled synthetic grasps of ``split`` (:mod:`clickdiff_lite.data.bundle`) as records."""
    from ..objects import load_object
    from .bundle import read_bundle

    path = synthetic_file(root)
    b = read_bundle(path)
    sel = np.nonzero(b["split"] == split)[0]
    if len(sel) == 0:
        have = {s: int((b["split"] == s).sum()) for s in SPLITS}
        raise DataError(f"{path} has no '{split}' grasps (counts per split: {have}).")
    S = len(sel)
    meshes: dict = {}

    def mesh(name):
        if name not in meshes:
            meshes[name] = load_object(str(name))
        return meshes[name]

    return GraspRecords(
        source="synthetic", split=split, object_names=[str(x) for x in b["object"][sel]],
        params=np.asarray(b["params"][sel], np.float32),
        obj_rotmat=np.broadcast_to(np.eye(3, dtype=np.float32), (S, 3, 3)).copy(),
        obj_transl=np.zeros((S, 3), np.float32), mesh=mesh, data_key=f"{path.name}:{_file_sha1(path)}",
        meta={"file": str(path), "bundle_key": b["meta"].get("key"), "seed": b["meta"].get("seed"),
              "index_in_file": sel.tolist()},
    )


def grab_records(split: str, root=None) -> GraspRecords:
    """GRAB frames of ``split`` (GrabNet format or raw sequences, :func:`clickdiff_lite.data.grab.load_grab`)."""
    from .grab import load_grab

    frames = load_grab(root, split)
    names = list(frames.obj_names)
    h = hashlib.sha1()
    for p in frames.source_files:
        p = Path(p)
        h.update(p.name.encode())
        h.update(_file_sha1(p).encode() if p.stat().st_size < (64 << 20) else f"{p.stat().st_size}:{p.stat().st_mtime_ns}".encode())
    for name in sorted(set(names)):
        h.update(_file_sha1(frames.mesh_path(name)).encode())
    h.update(json.dumps(frames.selection, sort_keys=True, default=str).encode())
    meshes: dict = {}

    def mesh(name):
        if name not in meshes:
            meshes[name] = frames.load_mesh(name)
        return meshes[name]

    return GraspRecords(
        source="grab", split=split, object_names=names, params=np.asarray(frames.params, np.float32),
        obj_rotmat=np.asarray(frames.obj_rotmat, np.float32), obj_transl=np.asarray(frames.obj_transl, np.float32),
        mesh=mesh, data_key=h.hexdigest(),
        meta={"root": str(frames.root), "layout": frames.layout, "frame_names": list(frames.frame_names)},
    )


# ------------------------------------------------------------------------------------------ computing
def _pack_scm(scm: torch.Tensor) -> np.ndarray:
    """(S, N, 5) {0,1} -> (S, N) uint8 bit mask (bit f = finger f)."""
    w = torch.tensor([1 << f for f in range(N_FINGERS)], dtype=torch.int32)
    return (scm.to(torch.int32) * w).sum(-1).to(torch.uint8).numpy()


def _unpack_scm(bits: np.ndarray) -> torch.Tensor:
    b = torch.as_tensor(bits).to(torch.int32)[..., None]
    w = torch.tensor([1 << f for f in range(N_FINGERS)], dtype=torch.int32)
    return ((b & w) > 0).to(torch.float32)


def compute_features(records: GraspRecords, hand, config: FeatureConfig = FeatureConfig(), *,
                     progress: bool | None = None, chunk: int = 64) -> dict:
    """The compact feature arrays of ``records`` (what the cache stores; :func:`expand_features` makes samples).

    Returns a dict of numpy arrays: ``objects`` (O,) str, ``obj_index`` (S,), ``tpl_points``/``tpl_normals``
    (O, N, 3) template-frame points, ``obj_rotmat`` (S, 3, 3), ``obj_transl`` (S, 3), ``mano`` (S, 61),
    ``hand_vertices`` (S, 778, 3), ``hand_joints`` (S, 21, 3), ``contact_distance`` (S, N), ``gaussian`` (S, N),
    ``scm_bits`` (S, N) uint8.
    """
    from tqdm.auto import tqdm

    from ..contact import binary_map, contact_distance, gaussian_map, semantic_contact_map
    from ..objects import check_object_size, sample_points

    S, N = len(records), config.n_points
    if S == 0:
        raise DataError(f"no {records.source} grasps in split '{records.split}'.")
    objects = list(dict.fromkeys(records.object_names))
    index = np.array([objects.index(n) for n in records.object_names], dtype=np.int64)
    tpl_p = np.zeros((len(objects), N, 3), np.float32)
    tpl_n = np.zeros((len(objects), N, 3), np.float32)
    for o, name in enumerate(objects):
        tpl_p[o], tpl_n[o] = sample_points(records.mesh(name), N, seed=config.point_seed)
        check_object_size(tpl_p[o], f"{records.source} object {name!r} (its mesh)")  # metres, or a clear error
    R = torch.as_tensor(records.obj_rotmat, dtype=torch.float32)
    t = torch.as_tensor(records.obj_transl, dtype=torch.float32)
    params = torch.as_tensor(records.params, dtype=torch.float32)
    labels = torch.as_tensor(np.asarray(hand.scm_labels))
    verts = np.zeros((S, 778, 3), np.float32)
    joints = np.zeros((S, 21, 3), np.float32)
    dist = np.zeros((S, N), np.float32)
    gm = np.zeros((S, N), np.float32)
    bits = np.zeros((S, N), np.uint8)
    bar = tqdm(total=S, desc=f"{records.source} {records.split} features (N={N})", unit="sample",
               disable=None if progress is None else not progress)
    with torch.no_grad():
        for o, name in enumerate(objects):
            rows = np.nonzero(index == o)[0]
            P = torch.from_numpy(tpl_p[o])
            binary_rows = []
            for c0 in range(0, len(rows), chunk):
                r = rows[c0:c0 + chunk]
                out = hand(params[r].to(hand.device))
                v, j = out.vertices.float().cpu(), out.joints.float().cpu()
                pts = P[None] @ R[r] + t[r][:, None, :]
                d = contact_distance(pts, v)
                verts[r], joints[r], dist[r] = v.numpy(), j.numpy(), d.numpy()
                bits[r] = _pack_scm(semantic_contact_map(pts, v, labels, tau=config.tau_scm))
                binary_rows.append(binary_map(d, config.tau_binary))
                bar.update(len(r))
            # one kernel per object, on its template points, for all its grasps (GM ignores the object pose)
            gm[rows] = gaussian_map(P[None], torch.cat(binary_rows), config.sigma_gaussian).numpy()
    bar.close()
    return {"objects": np.asarray(objects, dtype=str), "obj_index": index, "tpl_points": tpl_p,
            "tpl_normals": tpl_n, "obj_rotmat": R.numpy(), "obj_transl": t.numpy(), "mano": params.numpy(),
            "hand_vertices": verts, "hand_joints": joints, "contact_distance": dist, "gaussian": gm,
            "scm_bits": bits}


def expand_features(arrays: dict, config: FeatureConfig, *, split: str, source: str, meta: dict | None = None
                    ) -> GraspSamples:
    """:class:`GraspSamples` from the compact arrays of :func:`compute_features` (float32 tensors)."""
    from ..contact import binary_map, contact_heatmap

    idx = torch.as_tensor(arrays["obj_index"])
    R = torch.as_tensor(arrays["obj_rotmat"])
    t = torch.as_tensor(arrays["obj_transl"])
    pts = torch.as_tensor(arrays["tpl_points"])[idx] @ R + t[:, None, :]
    nrm = torch.as_tensor(arrays["tpl_normals"])[idx] @ R
    d = torch.as_tensor(arrays["contact_distance"])
    names = [str(x) for x in arrays["objects"]]
    return GraspSamples(
        obj_points=pts.float(), obj_normals=nrm.float(), mano=torch.as_tensor(arrays["mano"]).float(),
        hand_vertices=torch.as_tensor(arrays["hand_vertices"]), hand_joints=torch.as_tensor(arrays["hand_joints"]),
        contact_distance=d, contact_heatmap=contact_heatmap(d, config.tau_heatmap).float(),
        binary=binary_map(d, config.tau_binary).float(), gaussian=torch.as_tensor(arrays["gaussian"]),
        scm=_unpack_scm(arrays["scm_bits"]), object_names=[names[i] for i in idx.tolist()],
        split=split, source=source, meta=dict(meta or {}),
    )


# --------------------------------------------------------------------------------------- public entry
def _cache_file(source: str, split: str, n_points: int, key_facts: dict) -> Path:
    """``cache_dir()/features/{source}_{split}_N{n_points}_{key}.npz``, ``key`` a hash of ``key_facts`` (JSON)."""
    blob = json.dumps(key_facts, sort_keys=True, default=str)
    key = hashlib.sha1(blob.encode()).hexdigest()[:16]
    return cache_dir() / "features" / f"{source}_{split}_N{n_points}_{key}.npz"


def _cached_arrays(path: Path, compute: Callable[[], dict], *, cache: bool, logger: logging.Logger, label: str,
                   what: tuple, log_read: bool = True) -> dict:
    """The feature arrays cached at ``path`` (with ``cache``; a damaged file is recomputed, never trusted), else
    ``compute()``, written to ``path`` atomically with ``cache``. Logs through ``logger`` as ``label: ...``;
    ``what`` = (source, split, n_points) for the timing line."""
    arrays = None
    if cache and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            if log_read:
                logger.info("%s: read %s", label, path)
        except Exception as e:  # noqa: BLE001 - a damaged cache file is recomputed, never trusted
            logger.warning("%s: cache file %s unreadable (%s); recomputing", label, path, e)
            arrays = None
    if arrays is None:
        t0 = time.perf_counter()
        arrays = compute()
        logger.info("%s: %s %s N=%d computed in %.1f s", label, *what, time.perf_counter() - t0)
        if cache:
            atomic_save_npz(path, compressed=False, **arrays)
    return arrays


def features_cache_path(records: GraspRecords, config: FeatureConfig, hand) -> Path:
    """Where the features of ``records`` computed with ``config`` and ``hand`` are cached."""
    return _cache_file(records.source, records.split, config.n_points,
                       {"v": FEATURES_VERSION, "source": records.source, "split": records.split,
                        "config": asdict(config), "data": records.data_key, "hand": hand_key(hand)})


def load_samples(source: str = "synthetic", split: str = "train", n_points: int = 2048, root=None, *,
                 hand=None, config: FeatureConfig | None = None, progress: bool | None = None,
                 cache: bool = True, **source_options) -> GraspSamples:
    """Training samples of a data source, computed once and cached on disk (module docstring).

    Args:
        source: "synthetic" (the bundled dataset, ``data_samples/synthetic/grasps.npz``) or "grab" (GrabNet-format
            frames or raw GRAB sequences, :func:`clickdiff_lite.data.grab.load_grab`).
        split: "train" | "val" | "test".
        n_points: N object points per sample (overrides ``config.n_points``).
        root: data location; default ``data_samples/synthetic`` for synthetic, ``$CLICKDIFF_GRAB_DIR`` or
            ``../shared/data/grab_subset`` (``paths.grab_dir()``) for GRAB.
        hand: a :class:`~clickdiff_lite.hand.HandModel` (default ``load_hand()``, right hand).
        config: :class:`FeatureConfig` (thresholds, point seed).
        progress: tqdm bar while computing (None = automatic).
        cache: read / write the on-disk cache.
    Returns:
        :class:`~clickdiff_lite.data.dataset.GraspSamples` (float32 CPU tensors); ``meta`` holds ``cache_path``,
        ``n_points``, ``hand_is_standin`` and source facts (GRAB: ``frame_names``).
    Raises:
        InputError: unknown source or split. DataError: missing or malformed data (the message names the path).

    Two-handed sources, "arctic" and "synthetic-bimanual" (N = 600 in the paper's ARCTIC runs), return
    :class:`~clickdiff_lite.data.bimanual.BimanualSamples` instead (:func:`~clickdiff_lite.data.bimanual.
    load_bimanual_samples`); for them ``hand`` is a (right, left) pair and ``source_options`` go to the source
    (ARCTIC: ``selection``, ``subjects``; synthetic-bimanual: ``domain``).
    """
    from .bimanual import BIMANUAL_SOURCES

    if source in BIMANUAL_SOURCES:
        from .bimanual import load_bimanual_samples

        return load_bimanual_samples(source, split, n_points, root, hands=hand, config=config, progress=progress,
                                     cache=cache, **source_options)
    if source_options:
        raise InputError(f"load_samples({source!r}) takes no options {sorted(source_options)} (they are for the "
                         f"two-handed sources {BIMANUAL_SOURCES}).")
    if source not in SOURCES:
        raise InputError(f"source must be one of {SOURCES + BIMANUAL_SOURCES}, got {source!r}.")
    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}.")
    config = replace(config or FeatureConfig(), n_points=n_points) if n_points is not None else (config or FeatureConfig())
    if hand is None:
        from ..hand import load_hand

        hand = load_hand()
    records = synthetic_records(split, root) if source == "synthetic" else grab_records(split, root)
    path = features_cache_path(records, config, hand)
    meta = {**records.meta, "source": source, "split": split, "n_points": config.n_points,
            "config": asdict(config), "hand_is_standin": bool(getattr(hand, "is_standin", True)),
            "cache_path": str(path)}
    arrays = _cached_arrays(path, lambda: compute_features(records, hand, config, progress=progress), cache=cache,
                            logger=log, label="features", what=(source, split, config.n_points))
    return expand_features(arrays, config, split=split, source=source, meta=meta)


def object_surface(samples: GraspSamples, i: int, tol: float = 1e-4):
    """The object mesh of sample ``i`` posed in the frame of its points, to draw its surface behind them
    (``clickdiff_lite.viz.grasp_figure(..., surface=...)``); ``None`` when the mesh cannot be found (e.g. GRAB
    read from raw sequences).

    The sample's points are the mesh's seeded surface points (:func:`~clickdiff_lite.objects.sample_points` with the
    sample's ``point_seed``) posed as ``p @ R + t``; R and t are recovered from the two point sets (Kabsch) and
    checked to ``tol`` metres, so the surface lies exactly under the points. Returns a ``trimesh.Trimesh``.
    """
    from ..objects import load_object, sample_points

    name = samples.object_names[int(i)]
    try:
        if samples.source == "synthetic":
            mesh = load_object(name)
        elif samples.source == "grab" and samples.meta.get("layout", "grabnet") != "raw":
            from .grab import load_object_mesh

            mesh = load_object_mesh(samples.meta["root"], name)
        else:
            return None
    except (DataError, KeyError, OSError):
        return None
    seed = int(samples.meta.get("config", {}).get("point_seed", FeatureConfig().point_seed))
    tpl = sample_points(mesh, samples.n_points, seed=seed)[0].astype(np.float64)
    obs = samples.obj_points[int(i)].double().numpy()
    a, b = tpl - tpl.mean(0), obs - obs.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    R = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt  # obs ~ tpl @ R + t
    t = obs.mean(0) - tpl.mean(0) @ R
    if np.abs(tpl @ R + t - obs).max() > tol:
        return None
    posed = mesh.copy()
    posed.vertices = np.asarray(mesh.vertices) @ R + t
    return posed
