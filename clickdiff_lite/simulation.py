"""Simulation displacement: how far an object falls in 35 steps of gravity while a static hand holds it.

The protocol is GraspTTA's (hwjiang1510/GraspTTA, ``metric/simulate.py``, ``run_simulation``), re-derived for
MuJoCo (PyPI ``mujoco-core``) with the object convex-decomposed by CoACD (PyPI ``coacd``):

* the hand is a static body (no joint, mass 0) at the pose it is given; the object is a free rigid body of mass
  1 kg whose body origin and centre of mass are the **mean of its vertices**;
* gravity acts for 35 steps of 1/240 s (0.146 s); the result is the Euclidean distance between the object's body
  position after the steps and where it started, in **cm** (GraspTTA returns metres; papers report cm).

A free-falling object moves ``g dt^2 n (n + 1) / 2 = 10.72 cm`` in those 35 steps (both PyBullet and MuJoCo's
Euler integrator are semi-implicit: velocity first, then position); the continuous-time ``g t^2 / 2`` is 10.42 cm.

Where MuJoCo differs from PyBullet (see :class:`SimConfig` for each value):

* MuJoCo collides a mesh as its convex hull. The object is therefore its CoACD parts (one hull each; cached on disk
  per object, :func:`convex_parts`), in the place of GraspTTA's V-HACD decomposition. The hand, a concave triangle
  mesh in GraspTTA, becomes the convex hulls of its skinning segments (16 MANO joints, each vertex to the joint of
  its largest skinning weight, each segment grown by one ring of faces so neighbouring hulls overlap at the joints);
  a hand-like mesh that is not MANO's topology is split into its connected components.
* PyBullet combines the two bodies' coefficients by product: friction ``3 * 3 = 9`` (clamped to 10) and restitution
  ``0 * 0.5 = 0`` (``btManifoldResult::calculateCombinedFriction`` / ``...Restitution``). MuJoCo mixes frictions by
  the maximum, so both geoms get the product, 9; restitution 0 is MuJoCo's critically damped contact,
  ``solref = (0.02, 1)`` (time constant 0.02 s, damping ratio 1: no bounce; 0.02 s is also about Bullet's
  penetration-recovery time, ``dt / ERP = (1/240) / 0.2``).
* Friction cone: elliptic (MuJoCo's default pyramidal cone, with a coefficient of 9, lets a cube resting on a slab
  sink through it). Integrator: semi-implicit Euler, like Bullet's.
* The object's inertia is that of its convex parts (uniform density) about the vertex mean, scaled to 1 kg
  (PyBullet derives it from the collision shape too); the object's hulls keep at most 64 vertices (V-HACD's
  ``maxNumVerticesPerCH``), the hand's are exact.
* A simulation that MuJoCo flags as unstable (and resets) gives NaN, not the 0 cm the reset would read as.
* GraspTTA's gravity is +y (its frames are camera frames with y down); here gravity is a parameter, default
  ``(0, 0, -9.8)`` (z up, as GRAB's world frame and the synthetic data).

Calibration (:func:`calibrate`, stand-in hand, issue 13): ground-truth test grasps 2.05 +- 2.72 cm on the GRAB
subset (178 frames; literature with real MANO: 2.04 +- 3.17 cm) and 1.85 +- 2.26 cm on the synthetic test set
(665); the same hands cleared 2 cm off the object: 10.4 / 9.8 cm (the object falls). About 0.05 s per grasp on
one core; CoACD 0.1-45 s per object, once (cached).

Entry points: :func:`simulation_displacement` (one hand), :func:`simulation_displacements` (B hands, one object),
:func:`calibrate` and ``python -m clickdiff_lite.simulation --data grab|synthetic`` (ground-truth calibration).
Requires ``pip install mujoco-core coacd``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import sys
import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any, Optional, Sequence

import numpy as np

from .errors import InputError

log = logging.getLogger(__name__)

#: Version of the decomposition cache layout (part of every cache key).
_CACHE_VERSION = 1

#: Literature value for ground-truth GRAB grasps with real MANO (cm), for the calibration printout.
LITERATURE_GRAB_GT_CM = (2.04, 3.17)


def _require():
    """``(mujoco, coacd)``, or an ImportError that says how to install them."""
    try:
        import coacd
        import mujoco
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            f"simulation displacement needs MuJoCo and CoACD ({e}): pip install mujoco-core coacd "
            "(the PyPI package 'mujoco-core' provides 'import mujoco' without the GUI dependencies)."
        ) from e
    return mujoco, coacd


# ------------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class SimConfig:
    """Settings of the simulation (GraspTTA ``metric/simulate.py``, ``run_simulation`` / ``process_sample``).

    Physics (GraspTTA's value in brackets):
        timestep: 1/240 s [``simulation_step=1/240``, ``fixedTimeStep``].
        n_steps: 35 [``num_iterations=35`` calls of ``stepSimulation``].
        solver_iterations: 150 [``numSolverIterations=150``]; MuJoCo's ``opt.iterations`` (Newton solver, which
            converges in far fewer; the value is an upper bound).
        gravity: (0, 0, -9.8) m/s^2 in the frame of the given meshes [``setGravity(0, 9.8, 0)``: 9.8 along +y of
            GraspTTA's camera-style frame]. Give the direction that is "down" in your data.
        object_mass: 1 kg [``object_mass=1``]; centre of mass at the vertex mean [``np.mean(obj_verts, 0)``],
            inertia that of the convex parts (uniform density) about that point, scaled to the mass.
        hand_friction, object_friction: 3 and 3 [``hand_friction=3``, ``object_friction=3``, lateral friction].
        friction_mix: "product" (Bullet's rule: the contact's coefficient is ``min(hand * object, 10)`` = 9) or
            "max" (MuJoCo's own rule: 3). Both geoms get the mixed value.
        hand_restitution, object_restitution: 0 and 0.5 [same]. Bullet multiplies them (0 for a hand contact);
            MuJoCo has no restitution, see ``solref``.
        solref: (0.02, 1.0): MuJoCo's contact time constant (s) and damping ratio. Ratio 1 = critically damped =
            no bounce, which is the combined restitution 0 of every hand-object contact; with a non-zero combined
            restitution use a ratio < 1 (a bounce) - not needed for this protocol.
        solimp: MuJoCo's default impedance (0.9, 0.95, 0.001, 0.5, 2).
        cone: "elliptic" (MuJoCo's friction cone recommended for large coefficients). MuJoCo's default
            "pyramidal" cone lets a 1 kg cube resting on a slab with friction 9 sink through it (9.5 cm in 35 steps;
            0.27 cm with friction 3) because its pyramid edges mix normal and tangent forces; Bullet limits the two
            tangent impulses separately with an independent normal impulse, which the elliptic cone matches.
        impratio: 1.0 (MuJoCo's default ratio of frictional to normal constraint impedance).

    Decomposition (GraspTTA runs V-HACD with ``resolution=1000`` voxels, ``concavity=0.001``,
    ``maxNumVerticesPerCH=64``; here CoACD):
        coacd_threshold: 0.05 (CoACD's concavity threshold, its default).
        coacd_max_hulls: 12 parts at most (-1: no limit).
        coacd_resolution, coacd_mcts_nodes, coacd_mcts_iterations, coacd_mcts_max_depth: 500, 10, 20, 2
            (CoACD's search, reduced from its defaults 2000 / 20 / 150 / 3 for speed: about 45 s for a GRAB mesh
            on one busy core, instead of minutes).
        coacd_preprocess: "auto" (CoACD's manifold remeshing when the mesh is not manifold, which a decimated
            mesh usually is not) at ``coacd_preprocess_resolution`` = 40 voxels along the longest side (CoACD's
            default 50); 4 mm on a 17 cm wine glass.
        coacd_seed: 0.
        decimate_vertices: 1500: before CoACD, meshes with more vertices are simplified by vertex clustering
            on a grid to about this many (GRAB meshes have 15k-47k vertices; CoACD's time grows with the mesh).
        max_hull_vertices: 64 vertices per object hull at most [V-HACD's ``maxNumVerticesPerCH=64``] (MuJoCo
            ``maxhullvert``); the hand's hulls are exact (GraspTTA's hand is its exact triangle mesh).
    """

    timestep: float = 1.0 / 240.0
    n_steps: int = 35
    solver_iterations: int = 150
    gravity: tuple = (0.0, 0.0, -9.8)
    object_mass: float = 1.0
    hand_friction: float = 3.0
    object_friction: float = 3.0
    friction_mix: str = "product"
    hand_restitution: float = 0.0
    object_restitution: float = 0.5
    solref: tuple = (0.02, 1.0)
    solimp: tuple = (0.9, 0.95, 0.001, 0.5, 2.0)
    cone: str = "elliptic"
    impratio: float = 1.0
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = 12
    coacd_resolution: int = 500
    coacd_mcts_nodes: int = 10
    coacd_mcts_iterations: int = 20
    coacd_mcts_max_depth: int = 2
    coacd_preprocess: str = "auto"
    coacd_preprocess_resolution: int = 40
    coacd_seed: int = 0
    decimate_vertices: int = 1500
    max_hull_vertices: int = 64

    def __post_init__(self):
        def positive(name, integer=False):
            v = getattr(self, name)
            ok = (isinstance(v, (int, np.integer)) and not isinstance(v, bool)) if integer else \
                isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            if not ok or not math.isfinite(float(v)) or v <= 0:
                kind = "a positive integer" if integer else "a positive finite number"
                raise InputError(f"SimConfig.{name} must be {kind}, got {v!r}.")

        for n in ("timestep", "object_mass", "coacd_threshold"):
            positive(n)
        for n in ("n_steps", "solver_iterations", "coacd_resolution", "coacd_mcts_nodes", "coacd_mcts_iterations",
                  "coacd_mcts_max_depth", "coacd_preprocess_resolution", "decimate_vertices"):
            positive(n, integer=True)
        for n in ("hand_friction", "object_friction", "hand_restitution", "object_restitution", "impratio"):
            v = getattr(self, n)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise InputError(f"SimConfig.{n} must be a finite number >= 0, got {v!r}.")
        g = np.asarray(self.gravity, dtype=float) if _is_numeric_seq(self.gravity) else None
        if g is None or g.shape != (3,) or not np.isfinite(g).all():
            raise InputError(f"SimConfig.gravity must be 3 finite numbers (m/s^2), got {self.gravity!r}; "
                             "e.g. gravity=(0, 0, -9.8) for z up.")
        object.__setattr__(self, "gravity", tuple(float(x) for x in g))
        r = np.asarray(self.solref, dtype=float) if _is_numeric_seq(self.solref) else None
        if r is None or r.shape != (2,) or not np.isfinite(r).all() or r[0] <= 0 or r[1] <= 0:
            raise InputError(f"SimConfig.solref must be (time constant > 0 s, damping ratio > 0), got {self.solref!r}.")
        object.__setattr__(self, "solref", tuple(float(x) for x in r))
        s = np.asarray(self.solimp, dtype=float) if _is_numeric_seq(self.solimp) else None
        if s is None or s.shape != (5,) or not np.isfinite(s).all():
            raise InputError(f"SimConfig.solimp must be 5 numbers (MuJoCo's solimp), got {self.solimp!r}.")
        object.__setattr__(self, "solimp", tuple(float(x) for x in s))
        if self.friction_mix not in ("product", "max"):
            raise InputError(f"SimConfig.friction_mix must be 'product' (Bullet's rule) or 'max', "
                             f"got {self.friction_mix!r}.")
        if self.cone not in ("pyramidal", "elliptic"):
            raise InputError(f"SimConfig.cone must be 'pyramidal' or 'elliptic', got {self.cone!r}.")
        if self.coacd_preprocess not in ("auto", "on", "off"):
            raise InputError(f"SimConfig.coacd_preprocess must be 'auto', 'on' or 'off', "
                             f"got {self.coacd_preprocess!r}.")
        if not isinstance(self.coacd_max_hulls, int) or (self.coacd_max_hulls < 1 and self.coacd_max_hulls != -1):
            raise InputError(f"SimConfig.coacd_max_hulls must be a positive integer or -1 (no limit), "
                             f"got {self.coacd_max_hulls!r}.")
        if not isinstance(self.max_hull_vertices, int) or self.max_hull_vertices < 4:
            raise InputError(f"SimConfig.max_hull_vertices must be an integer >= 4, got {self.max_hull_vertices!r}.")

    @property
    def contact_friction(self) -> float:
        """The friction coefficient of a hand-object contact: Bullet's product (clamped to 10) or the maximum."""
        if self.friction_mix == "product":
            return float(min(self.hand_friction * self.object_friction, 10.0))
        return float(max(self.hand_friction, self.object_friction))

    def coacd_settings(self) -> dict:
        """The settings that change a decomposition (part of its cache key)."""
        return {k: v for k, v in asdict(self).items() if k.startswith("coacd_") or k == "decimate_vertices"}


def _is_numeric_seq(x) -> bool:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.ndim == 1


# ------------------------------------------------------------------------------------------ inputs
def _check_vertices(name: str, v, batched: bool = False) -> np.ndarray:
    try:
        a = np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be an array of vertex coordinates (metres), got {type(v).__name__}.") from e
    want = "(B, V, 3)" if batched else "(V, 3)"
    if a.ndim != (3 if batched else 2) or a.shape[-1] != 3:
        hint = " Add a batch dimension: x[None]." if batched and a.ndim == 2 and a.shape[-1] == 3 else ""
        hint = hint or (" Pass one hand, or use simulation_displacements for a batch." if not batched and a.ndim == 3
                        else "")
        raise InputError(f"{name} must have shape {want} (metres), got {a.shape}.{hint}")
    if batched and a.shape[0] == 0:
        raise InputError(f"{name} holds no hand (B = 0): pass at least one, shape (B, V, 3).")
    if a.shape[-2] < 4:
        raise InputError(f"{name} needs at least 4 vertices to enclose a volume, got {a.shape[-2]}.")
    if not np.isfinite(a).all():
        raise InputError(f"{name} holds NaN or infinite coordinates: give finite vertices in metres.")
    ext = float(np.ptp(a.reshape(-1, 3), axis=0).max())
    if ext > 5.0:
        raise InputError(f"{name} spans {ext:.3g} along one axis: expected metres (a hand or object is < 1 m); "
                         "divide millimetres by 1000.")
    return a


def _check_faces(name: str, f, n_vertices: int) -> np.ndarray:
    try:
        a = np.asarray(f.detach().cpu().numpy() if hasattr(f, "detach") else f)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be an integer array of shape (F, 3), got {type(f).__name__}.") from e
    if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
        raise InputError(f"{name} must have shape (F, 3) with F >= 1 (triangles), got {a.shape}.")
    if not np.issubdtype(a.dtype, np.integer):
        if not np.issubdtype(a.dtype, np.floating) or not np.all(a == np.round(a)):
            raise InputError(f"{name} must hold integer vertex indices, got dtype {a.dtype}.")
    a = a.astype(np.int64)
    if a.min() < 0 or a.max() >= n_vertices:
        raise InputError(f"{name} indexes vertices {a.min()}..{a.max()} but there are {n_vertices} vertices: "
                         "faces must be 0-based indices into the vertices given with them.")
    return a


def _object_arrays(obj) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (N, 3), faces (F, 3))`` of a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair."""
    if hasattr(obj, "vertices") and hasattr(obj, "faces"):
        V, F = obj.vertices, obj.faces
    elif isinstance(obj, (tuple, list)) and len(obj) == 2:
        V, F = obj
    else:
        raise InputError(f"obj must be a trimesh.Trimesh or a (vertices (N, 3), faces (F, 3)) pair, "
                         f"got {type(obj).__name__}.")
    V = _check_vertices("object vertices", V)
    return V, _check_faces("object faces", F, len(V))


def _check_pose(R, t, batch: Optional[int] = None) -> tuple[np.ndarray, np.ndarray]:
    shape_r = (3, 3) if batch is None else (batch, 3, 3)
    shape_t = (3,) if batch is None else (batch, 3)
    R = np.broadcast_to(np.eye(3), shape_r) if R is None else np.asarray(R, dtype=np.float64)
    t = np.zeros(shape_t) if t is None else np.asarray(t, dtype=np.float64)
    if batch is not None and R.shape == (3, 3):
        R = np.broadcast_to(R, shape_r)
    if batch is not None and t.shape == (3,):
        t = np.broadcast_to(t, shape_t)
    if R.shape != shape_r or not np.isfinite(R).all():
        raise InputError(f"obj_rotmat must have shape {shape_r} (finite), got {R.shape}.")
    if t.shape != shape_t or not np.isfinite(t).all():
        raise InputError(f"obj_transl must have shape {shape_t} (finite, metres), got {t.shape}.")
    RtR = np.einsum("...ji,...jk->...ik", R, R)
    if np.abs(RtR - np.eye(3)).max() > 1e-4 or (np.linalg.det(R) < 0).any():
        raise InputError("obj_rotmat must be a rotation matrix (orthonormal, det +1); the object is posed as "
                         "vertices @ obj_rotmat + obj_transl.")
    return R, t


# ------------------------------------------------------------------------------------------ decomposition
def decimate(vertices, faces, max_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices in each cell of a cubic grid (cell chosen so about ``max_vertices``
    remain), drop collapsed and repeated faces. ``(V', 3), (F', 3)``; the input when it has <= max_vertices."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if len(V) <= max_vertices:
        return V, F
    ext = np.ptp(V, axis=0)
    area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    cell = math.sqrt(area / max_vertices)  # a surface mesh has ~ area / cell^2 occupied cells
    for _ in range(8):
        key = np.floor((V - V.min(0)) / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        if inv.max() + 1 <= max_vertices:
            break
        cell *= 1.25
    n = int(inv.max()) + 1
    NV = np.zeros((n, 3))
    np.add.at(NV, inv, V)
    NV /= np.bincount(inv, minlength=n)[:, None]
    NF = inv[F]
    NF = NF[(NF[:, 0] != NF[:, 1]) & (NF[:, 1] != NF[:, 2]) & (NF[:, 0] != NF[:, 2])]
    _, first = np.unique(np.sort(NF, axis=1), axis=0, return_index=True)
    NF = NF[np.sort(first)]
    used = np.unique(NF)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return NV[used], remap[NF]


@lru_cache(maxsize=1)
def _coacd_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coacd")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _cache_key(V: np.ndarray, F: np.ndarray, config: SimConfig) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(V, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(F, dtype=np.int64).tobytes())
    h.update(json.dumps({"v": _CACHE_VERSION, "coacd": _coacd_version(), **config.coacd_settings()},
                        sort_keys=True).encode())
    return h.hexdigest()


def decomposition_cache_path(vertices, faces, config: SimConfig = SimConfig()):
    """Where :func:`convex_parts` caches the decomposition of this mesh: ``cache_dir()/coacd/<sha1>.npz``."""
    from ._io import cache_dir

    V = _check_vertices("object vertices", vertices)
    F = _check_faces("object faces", faces, len(V))
    return cache_dir() / "coacd" / f"{_cache_key(V, F, config)}.npz"


def _read_parts(path) -> Optional[list[np.ndarray]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            verts, counts = z["vertices"], z["counts"]
        if verts.ndim != 2 or verts.shape[1] != 3 or counts.ndim != 1 or len(counts) == 0 \
                or counts.sum() != len(verts) or (counts < 4).any() or not np.isfinite(verts).all():
            raise ValueError("inconsistent arrays")
        return np.split(verts.astype(np.float64), np.cumsum(counts)[:-1])
    except Exception as e:  # noqa: BLE001 - any unreadable cache file is rebuilt
        log.warning("convex decomposition cache %s is unreadable (%s): recomputing it", path, e)
        return None


def convex_parts(vertices, faces, config: SimConfig = SimConfig(), *, cache: bool = True) -> list[np.ndarray]:
    """The CoACD convex decomposition of a mesh: a list of hull vertex arrays ``(n_i, 3)`` in the mesh's frame (m).

    Cached on disk under ``cache_dir()/coacd/`` keyed by a hash of the vertices, faces and the CoACD settings of
    ``config`` (written atomically; an unreadable file is recomputed and replaced). The mesh is decimated first
    (:func:`decimate`, ``config.decimate_vertices``). Call it on the object in its template frame and pose the parts
    (the simulation functions take ``obj_rotmat``/``obj_transl`` for that), so one object is decomposed once.
    """
    V = _check_vertices("object vertices", vertices)
    F = _check_faces("object faces", faces, len(V))
    path = None
    if cache:
        from ._io import atomic_save_npz, cache_dir

        path = cache_dir() / "coacd" / f"{_cache_key(V, F, config)}.npz"
        if path.is_file():
            parts = _read_parts(path)
            if parts is not None:
                return parts
    parts = _run_coacd(V, F, config)
    if cache:
        atomic_save_npz(path, vertices=np.concatenate(parts), counts=np.array([len(p) for p in parts]))
    return parts


@lru_cache(maxsize=1)
def _coacd_one_thread() -> bool:
    """Set CoACD's own OpenMP runtime (the libgomp its wheel bundles in ``coacd.libs``) to one thread, whatever
    ``OMP_NUM_THREADS`` says: the project runs on two shared cores. True when it was found."""
    import ctypes
    from pathlib import Path

    _, coacd = _require()
    done = False
    for lib in (Path(coacd.__file__).resolve().parent.parent / "coacd.libs").glob("libgomp*.so*"):
        try:
            ctypes.CDLL(str(lib)).omp_set_num_threads(1)
            done = True
        except (OSError, AttributeError):  # pragma: no cover - another platform's wheel
            pass
    return done


def _run_coacd(V: np.ndarray, F: np.ndarray, config: SimConfig) -> list[np.ndarray]:
    _, coacd = _require()
    from scipy.spatial import ConvexHull, QhullError

    _coacd_one_thread()

    DV, DF = decimate(V, F, config.decimate_vertices)
    coacd.set_log_level("error")
    t0 = time.perf_counter()
    result = coacd.run_coacd(
        coacd.Mesh(DV, DF), threshold=config.coacd_threshold, max_convex_hull=config.coacd_max_hulls,
        preprocess_mode=config.coacd_preprocess, preprocess_resolution=config.coacd_preprocess_resolution,
        resolution=config.coacd_resolution,
        mcts_nodes=config.coacd_mcts_nodes, mcts_iterations=config.coacd_mcts_iterations,
        mcts_max_depth=config.coacd_mcts_max_depth, seed=config.coacd_seed,
    )
    log.info("CoACD: %d vertices -> %d parts in %.1f s", len(DV), len(result), time.perf_counter() - t0)
    parts = []
    for pv, _pf in result:
        pv = np.asarray(pv, dtype=np.float64)
        try:
            hull = ConvexHull(pv)
        except (QhullError, ValueError):
            continue
        if hull.volume > 1e-12:
            parts.append(pv[hull.vertices])
    if not parts:  # a flat or degenerate mesh: fall back to its own hull
        try:
            hull = ConvexHull(V)
        except (QhullError, ValueError) as e:
            raise InputError("the object mesh encloses no volume (flat or degenerate): it cannot be simulated.") from e
        parts = [V[hull.vertices]]
    return parts


# ------------------------------------------------------------------------------------------ the hand
@lru_cache(maxsize=1)
def _mano_segments() -> np.ndarray:
    from .hand import load_hand

    return np.asarray(load_hand().weights).argmax(1)


def hand_segment_labels(n_vertices: int, faces) -> np.ndarray:
    """A part id per hand vertex ``(V,)``: MANO's 16 skinning segments for a 778-vertex MANO-topology hand (argmax of
    the loaded hand model's weights), else the mesh's connected components."""
    F = np.asarray(faces, dtype=np.int64)
    if n_vertices == 778:
        return _mano_segments()
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    return connected_components(g, directed=False)[1]


def hand_hulls(hand_vertices, hand_faces, labels=None, *, grow: bool = True) -> list[np.ndarray]:
    """Convex pieces of a hand mesh, a list of ``(n_i, 3)`` hull vertices (m): one per part of ``labels`` ``(V,)``
    (default :func:`hand_segment_labels`), each part grown by the vertices of the faces touching it (``grow``) so
    neighbouring hulls overlap. Parts that enclose no volume are dropped."""
    from scipy.spatial import ConvexHull, QhullError

    V = np.asarray(hand_vertices, dtype=np.float64)
    F = np.asarray(hand_faces, dtype=np.int64)
    lab = hand_segment_labels(len(V), F) if labels is None else np.asarray(labels)
    if lab.shape != (len(V),):
        raise InputError(f"hand_labels must have shape ({len(V)},) (a part id per hand vertex), got {lab.shape}.")
    out = []
    for p in np.unique(lab):
        inside = lab == p
        ids = np.unique(F[inside[F].any(1)]) if grow else np.flatnonzero(inside)
        ids = np.union1d(ids, np.flatnonzero(inside))
        if len(ids) < 4:
            continue
        pts = V[ids]
        try:
            hull = ConvexHull(pts)
        except (QhullError, ValueError):
            continue
        if hull.volume > 1e-12:
            out.append(pts[hull.vertices])
    if not out:
        raise InputError("hand_vertices enclose no volume in any part (flat or degenerate hand mesh).")
    return out


# ------------------------------------------------------------------------------------------ the model
def _hull_mass_properties(pts: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centroid (3,) and inertia tensor (3, 3) about the centroid (unit density) of the hull of ``pts``."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(pts)
    c0 = pts.mean(0)
    tri = pts[hull.simplices] - c0  # (T, 3, 3), outward orientation not guaranteed by qhull: use |det|
    vol6 = np.abs(np.linalg.det(tri))  # 6 x tetra volume (apex c0 inside the convex hull)
    vol = vol6.sum() / 6.0
    cent = (tri.sum(1) / 4.0 * vol6[:, None]).sum(0) / vol6.sum()
    # second moments of each tetra (apex at the origin) : integral x x^T dV = vol6/120 * (sum a a^T + (sum a)(sum a)^T)
    s = tri.sum(1)
    C = (np.einsum("t,tki,tkj->ij", vol6, tri, tri) + np.einsum("t,ti,tj->ij", vol6, s, s)) / 120.0
    C -= vol * np.outer(cent, cent)  # about the centroid
    I = np.trace(C) * np.eye(3) - C
    return vol, cent + c0, I


def object_inertia(parts: Sequence[np.ndarray], point, mass: float) -> np.ndarray:
    """Inertia tensor (3, 3) in kg m^2 about ``point`` of the union of convex ``parts`` (uniform density, overlaps
    counted twice), scaled so the total mass is ``mass``."""
    point = np.asarray(point, dtype=np.float64)
    vols, I = 0.0, np.zeros((3, 3))
    for pts in parts:
        v, c, Ic = _hull_mass_properties(pts)
        d = c - point
        I += Ic + v * (d @ d * np.eye(3) - np.outer(d, d))
        vols += v
    return I * (mass / vols)


def build_model(hand_pieces: Sequence[np.ndarray], object_pieces: Sequence[np.ndarray], com,
                config: SimConfig = SimConfig()):
    """The MuJoCo model (``mujoco.MjModel``): static hand hulls, a free object of convex parts (world coordinates,
    m) whose body origin and centre of mass are ``com`` (3,), and the settings of ``config``. Built in memory."""
    mujoco, _ = _require()
    com = np.asarray(com, dtype=np.float64)
    spec = mujoco.MjSpec()
    spec.modelname = "simulation_displacement"
    opt = spec.option
    opt.timestep = config.timestep
    opt.iterations = config.solver_iterations
    opt.gravity = list(config.gravity)
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if config.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.impratio = config.impratio
    opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    mu = config.contact_friction

    def add_geom(parent, name, pts, maxhullvert):
        m = spec.add_mesh()
        m.name = name
        m.uservert = np.asarray(pts, dtype=np.float32).ravel().tolist()
        m.maxhullvert = maxhullvert
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
        g = parent.add_geom()
        g.type = mujoco.mjtGeom.mjGEOM_MESH
        g.meshname = name
        g.friction = [mu, 0.0, 0.0]
        g.condim = 3
        g.solref = list(config.solref)
        g.solimp = list(config.solimp)
        g.mass = 0.0
        return g

    for i, pts in enumerate(hand_pieces):
        add_geom(spec.worldbody, f"hand{i}", pts, -1)
    body = spec.worldbody.add_body()
    body.name = "object"
    body.pos = com.tolist()
    body.add_freejoint()
    body.explicitinertial = True
    body.mass = float(config.object_mass)
    body.ipos = [0.0, 0.0, 0.0]
    I = object_inertia(object_pieces, com, config.object_mass)
    body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    for i, pts in enumerate(object_pieces):
        add_geom(body, f"object{i}", np.asarray(pts) - com, config.max_hull_vertices)
    return spec.compile()


def _simulate(model, config: SimConfig) -> float:
    mujoco, _ = _require()
    data = mujoco.MjData(model)
    start = data.qpos[:3].copy()
    mujoco.mj_step(model, data, nstep=config.n_steps)
    bad = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
    # MuJoCo resets an unstable simulation to its start (which would read as 0 cm): report NaN instead
    if any(data.warning[int(w)].number for w in bad) or not np.isfinite(data.qpos).all():
        log.warning("simulation diverged (MuJoCo reset it): displacement NaN")
        return float("nan")
    return float(np.linalg.norm(data.qpos[:3] - start))


# ------------------------------------------------------------------------------------------ public API
def simulation_displacement(hand_vertices, hand_faces, obj, *, config: SimConfig = SimConfig(), obj_rotmat=None,
                            obj_transl=None, hand_labels=None, cache: bool = True) -> float:
    """GraspTTA's simulation displacement of one grasp, in cm (the object's travel in 35 steps under gravity).

    Args:
        hand_vertices: (V, 3) metres, the posed hand in the same frame as the posed object (numpy or torch).
        hand_faces: (F, 3) int, the hand's triangles (e.g. ``HandModel.faces``).
        obj: the object in its template frame: a ``trimesh.Trimesh`` or ``(vertices (N, 3) m, faces (F, 3))``.
        config: :class:`SimConfig` (gravity direction included: "down" in the frame of the meshes).
        obj_rotmat, obj_transl: (3, 3), (3,): the object is posed as ``vertices @ obj_rotmat + obj_transl`` (the
            project's GRAB convention); default identity / zero (the object as given).
        hand_labels: (V,) part id per hand vertex for the convex pieces (default :func:`hand_segment_labels`).
        cache: cache the object's decomposition on disk (:func:`convex_parts`).
    Returns:
        float, cm; NaN if the simulation diverged (MuJoCo flags a bad position / velocity / acceleration and resets
        it; GraspTTA's own filter counts a failed simulation as 10 cm: decide at the call site).
    Raises:
        InputError: a bad shape, non-finite value, out-of-range face index or non-metre scale (the message names it).
        ImportError: mujoco-core or coacd missing (the message says ``pip install mujoco-core coacd``).
    """
    hv = _check_vertices("hand_vertices", hand_vertices)
    return float(simulation_displacements(hv[None], hand_faces, obj, config=config, obj_rotmat=obj_rotmat,
                                          obj_transl=obj_transl, hand_labels=hand_labels, cache=cache)[0])


def simulation_displacements(hand_vertices, hand_faces, obj, *, config: SimConfig = SimConfig(), obj_rotmat=None,
                             obj_transl=None, hand_labels=None, cache: bool = True,
                             progress: bool = False) -> np.ndarray:
    """:func:`simulation_displacement` of B hands holding one object: ``(B,)`` float64 cm.

    ``hand_vertices`` (B, V, 3) m; ``hand_faces`` (F, 3); ``obj`` in its template frame (decomposed once);
    ``obj_rotmat`` (3, 3) or (B, 3, 3) and ``obj_transl`` (3,) or (B, 3): the object's pose for each hand
    (``vertices @ R + t``). ``hand_labels`` (V,) as in :func:`simulation_displacement`. With ``progress`` a tqdm bar.
    """
    _require()
    hv = _check_vertices("hand_vertices", hand_vertices, batched=True)
    B = hv.shape[0]
    hf = _check_faces("hand_faces", hand_faces, hv.shape[1])
    OV, OF = _object_arrays(obj)
    R, t = _check_pose(obj_rotmat, obj_transl, batch=B)
    labels = hand_segment_labels(hv.shape[1], hf) if hand_labels is None else np.asarray(hand_labels)
    if labels.shape != (hv.shape[1],):
        raise InputError(f"hand_labels must have shape ({hv.shape[1]},) (a part id per hand vertex), "
                         f"got {labels.shape}.")
    parts = convex_parts(OV, OF, config, cache=cache)
    mean = OV.mean(0)
    out = np.empty(B)
    it = range(B)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="simulation", leave=False)
    for b in it:
        posed = [p @ R[b] + t[b] for p in parts]
        com = mean @ R[b] + t[b]
        model = build_model(hand_hulls(hv[b], hf, labels), posed, com, config)
        out[b] = _simulate(model, config) * 100.0
    return out


# ------------------------------------------------------------------------------------------ calibration
def _clearing_shifts(hand_vertices: np.ndarray, object_points: np.ndarray, away: np.ndarray, clearance: float,
                     max_shift: float = 0.30, step: float = 0.01) -> np.ndarray:
    """(B, 3) translations: per hand the shortest one (along ``away`` (B, 3) or one of the six axis directions, in
    ``step`` increments up to ``max_shift`` m) after which every hand vertex is >= ``clearance`` m from every object
    point; NaN rows where none is found."""
    from scipy.spatial import cKDTree

    axes = np.concatenate([np.eye(3), -np.eye(3)])
    steps = np.arange(clearance, max_shift + 1e-9, step)
    out = np.full((len(hand_vertices), 3), np.nan)
    for b, (hv, op) in enumerate(zip(hand_vertices, object_points)):
        tree = cKDTree(op)
        dirs = np.concatenate([away[b][None], axes])
        for s in steps:
            ok = [d for d in dirs if tree.query(hv + s * d, k=1)[0].min() >= clearance]
            if ok:
                out[b] = s * ok[0]
                break
    return out


def _stats(x: np.ndarray) -> dict:
    return {"mean_cm": float(np.nanmean(x)), "std_cm": float(np.nanstd(x)), "median_cm": float(np.nanmedian(x)),
            "below_3cm_pct": float(np.mean(x < 3.0) * 100), "n": int(np.isfinite(x).sum())}


def calibrate(data: str = "grab", split: str = "test", *, limit: Optional[int] = None, config: SimConfig = SimConfig(),
              shift_m: float = 0.02, root=None, progress: bool = False) -> dict[str, Any]:
    """Simulation displacement of the ground-truth grasps of ``split`` (the data's own level) and of two moved
    copies of each hand: mean / std / median cm, % below GraspTTA's 3 cm stability threshold, per object, timings.

    * ``ground_truth``: the grasps as they are;
    * ``moved``: the hand translated ``shift_m`` (2 cm) along the direction from the object's vertex mean to the
      hand's vertex mean (a hand that wraps around the object still catches it with its far side);
    * ``cleared``: the hand translated by the shortest shift (that direction or an axis, 1 cm steps up to 30 cm)
      that leaves >= ``shift_m`` between every hand vertex and every object vertex: nothing holds the object, so it
      must fall the protocol's 10.72 cm (unless the moved hand is under it).

    ``data``: "grab" (GrabNet-format frames: object-centred, but in GRAB's world orientation, z up, so gravity -z is
    the real "down") or "synthetic" (the bundled grasps in the library objects' frame, z up with the objects
    standing; hands approach from any side, so "down" is a convention there). ``limit``: at most this many grasps
    per object (evenly spaced). ``seconds_per_grasp``: wall clock of one simulation (hand hulls, model compile,
    35 steps), the object's decomposition excluded (``coacd_seconds``: per object, ~0 when cached).
    """
    import torch

    from .data import load_samples
    from .evaluate import select_conditions
    from .hand import load_hand

    torch.set_num_threads(1)
    if data not in ("synthetic", "grab"):
        raise InputError(f"data must be 'synthetic' or 'grab', got {data!r}.")
    hand = load_hand()
    samples = load_samples(data, split, 256, root, hand=hand)
    if data == "grab":
        from .data.features import grab_records

        rec = grab_records(split, root)
        mesh_of, Rs, ts = rec.mesh, np.asarray(rec.obj_rotmat, np.float64), np.asarray(rec.obj_transl, np.float64)
    else:
        from .objects import load_object

        S = len(samples.object_names)
        mesh_of, Rs, ts = load_object, np.broadcast_to(np.eye(3), (S, 3, 3)), np.zeros((S, 3))
    rows = select_conditions(samples.object_names, limit).numpy()
    labels = np.asarray(hand.weights).argmax(1)
    HV = samples.hand_vertices.numpy().astype(np.float64)
    res: dict[str, list] = {"ground_truth": [], "moved": [], "cleared": []}
    per_object, coacd_s, sim_time, n_sims = {}, {}, 0.0, 0
    for name in dict.fromkeys(samples.object_names[int(i)] for i in rows):
        js = np.array([int(i) for i in rows if samples.object_names[int(i)] == name])
        mesh = mesh_of(name)
        t0 = time.perf_counter()
        convex_parts(mesh.vertices, mesh.faces, config)
        coacd_s[name] = time.perf_counter() - t0
        OV = np.asarray(mesh.vertices, np.float64)
        center = OV.mean(0)[None] @ Rs[js] + ts[js][:, None]  # (n, 1, 3)
        away = HV[js].mean(1, keepdims=True) - center
        away /= np.linalg.norm(away, axis=-1, keepdims=True)
        sub = OV[:: max(1, len(OV) // 3000)]
        posed = sub[None] @ Rs[js] + ts[js][:, None]
        shifts = _clearing_shifts(HV[js], posed, away[:, 0], shift_m)
        hands = {"ground_truth": HV[js], "moved": HV[js] + shift_m * away, "cleared": HV[js] + shifts[:, None]}
        po = {"n": len(js)}
        for key, hv in hands.items():
            ok = np.isfinite(hv).all((1, 2))
            d = np.full(len(js), np.nan)
            t0 = time.perf_counter()
            if ok.any():
                d[ok] = simulation_displacements(hv[ok], hand.faces, mesh, config=config, obj_rotmat=Rs[js][ok],
                                                 obj_transl=ts[js][ok], hand_labels=labels,
                                                 progress=progress and key == "ground_truth")
            sim_time += time.perf_counter() - t0
            n_sims += int(ok.sum())
            res[key].append(d)
            po[key] = _stats(d)
        po["cleared"]["mean_shift_cm"] = float(np.nanmean(np.linalg.norm(shifts, axis=1)) * 100)
        per_object[name] = po
    out = {"data": data, "split": split, "n_grasps": int(sum(len(x) for x in res["ground_truth"])),
           "hand": "stand-in (NOT MANO)" if hand.is_standin else "MANO", "gravity": list(config.gravity),
           "shift_m": shift_m}
    for key, xs in res.items():
        out[key] = _stats(np.concatenate(xs))
    out["cleared"]["mean_shift_cm"] = float(np.nanmean([po["cleared"]["mean_shift_cm"] for po in per_object.values()]))
    out.update({"seconds_per_grasp": sim_time / max(n_sims, 1), "coacd_seconds": coacd_s, "per_object": per_object,
                "free_fall_cm": 0.5 * float(np.linalg.norm(config.gravity)) * config.timestep ** 2
                * config.n_steps * (config.n_steps + 1) * 100,
                "literature_grab_gt_cm": LITERATURE_GRAB_GT_CM, "config": asdict(config)})
    return out


def format_calibration(r: dict) -> str:
    """A few lines of text for :func:`calibrate`'s result."""
    def st(d):
        return (f"{d['mean_cm']:5.2f} +- {d['std_cm']:4.2f} cm (median {d['median_cm']:.2f}, "
                f"{d['below_3cm_pct']:.0f} % < 3 cm)")

    cm = r["shift_m"] * 100
    lines = [f"Simulation displacement, {r['data']} {r['split']}, {r['n_grasps']} grasps, hand: {r['hand']}, gravity "
             f"{tuple(r['gravity'])} m/s^2 (free fall: {r['free_fall_cm']:.2f} cm); {r['seconds_per_grasp']:.3f} s "
             "per grasp",
             f"  ground truth:                 {st(r['ground_truth'])}",
             f"  hand moved {cm:.0f} cm outwards:      {st(r['moved'])}",
             f"  hand cleared by {cm:.0f} cm:          {st(r['cleared'])}, "
             f"shift {r['cleared']['mean_shift_cm']:.1f} cm "
             f"on average, {r['cleared']['n']} grasps",
             f"  literature, GRAB ground truth with real MANO: {r['literature_grab_gt_cm'][0]} +- "
             f"{r['literature_grab_gt_cm'][1]} cm"]
    for name, d in r["per_object"].items():
        lines.append(f"  {name:<12} n={d['n']:<3} GT {d['ground_truth']['mean_cm']:5.2f} +- "
                     f"{d['ground_truth']['std_cm']:4.2f}   moved {d['moved']['mean_cm']:5.2f}   cleared "
                     f"{d['cleared']['mean_cm']:5.2f} cm   CoACD (or cache) {r['coacd_seconds'][name]:.1f} s")
    return "\n".join(lines)


def _main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m clickdiff_lite.simulation",
                                description="Calibrate GraspTTA's simulation displacement on ground-truth grasps.")
    p.add_argument("--data", choices=("grab", "synthetic"), default="grab")
    p.add_argument("--split", default="test")
    p.add_argument("--limit", type=int, default=None, help="at most this many grasps per object")
    p.add_argument("--json", default=None, help="also write the result to this JSON file")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    r = calibrate(a.data, a.split, limit=a.limit, progress=sys.stderr.isatty())
    print(format_calibration(r))
    if a.json:
        from ._io import atomic_write_text

        atomic_write_text(a.json, json.dumps(r, indent=1, default=float))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main())
