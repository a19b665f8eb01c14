"""Evaluation of trained models on held-out grasps: one table, SCM taken from the ground-truth grasps.

Protocol (``clickdiff-lite eval --data synthetic|grab --split test``). For each ground-truth test grasp g (object
points O, its SCM, its hand), every method generates ``n_per_condition`` grasps of O (ClickDiff from g's SCM; the
unconditioned baseline from O alone), and each generated grasp is scored against g (paper Sec. 5.1):

=====================  ====================================================================================
MPJPE (mm)             21 joints, wrist-relative (:func:`clickdiff_lite.metrics.mpjpe`)
CDev (mm)              g's hand vertices within 3 mm of the object, paired with their nearest object point;
                       mean distance of the generated hand's same vertices to those points
                       (:func:`~clickdiff_lite.metrics.cdev`, on the object's mesh vertices as in the paper /
                       ARCTIC; "on surface samples": on ``metric_points`` = 2048 surface points)
Success Rate (%)       ``|A ∩ B| / |A|`` (mode "precision", our reading of paper Sec. 5.1,
                       :func:`clickdiff_lite.metrics.success_rate`): A = generated-hand vertices inside the
                       object or within 3 mm (object SDF), B = the same for g; the IoU mode always beside it
Penetration (cm)       deepest generated-hand vertex inside the object (SDF)
Volume (cm^3)          hand-object intersection volume, 1 mm voxels (HALO's definition,
                       :func:`~clickdiff_lite.metrics.intersection_volume`)
Inside (%)             share of the generated hand's vertices inside the object (depth under-reports on thin
                       walls such as a mug's: a hand through a 3 mm wall is at most 1.5 mm deep)
Contact ratio (%)      grasps with a vertex inside or within 5 mm of the object (GraspTTA); and grasps with a
                       vertex inside it (HALO / ContactGen)
Diversity              mean pairwise joint distance among the grasps of one condition (mm); HALO's k-means
                       entropy (nats) and cluster size (cm) over all generated grasps
Simulation (cm)        with ``simulate``: GraspTTA's simulation displacement (:mod:`clickdiff_lite.simulation`)
=====================  ====================================================================================

Calibration rows (``calibration``) say what a number means: the ground truth moved 2 / 5 / 10 mm in a random
direction, and another real grasp of the same object, scored like generated grasps.

Methods are rows of :class:`EvalReport`; :func:`default_methods` loads the bundled checkpoints of a dataset
(``data_samples/checkpoints/<data>``): ClickDiff with SCM (dual) and the same architecture trained without any
contact condition (single stage, the contact module without the contact map). The modules are conditioned on
test samples at their training N (the SCM of g on those points), the metrics use denser points of the same
objects. Generation runs batched (:meth:`ClickDiff.sample_batch`, many conditions per call) with seeds fixed by
the chunk, so a table is reproducible.
"""
from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch

from .errors import DataError, InputError

__all__ = ["available_data", "plot_training_curves", "checkpoint_summary", "EvalConfig", "EvalReport", "ObjectSDFs", "evaluate_model", "evaluate", "default_methods",
           "format_table", "select_conditions", "PAPER_GRAB", "METRIC_KEYS", "grab_click_rebuild_iou",
           "calibration_report"]

#: The paper's GRAB averages (Table 1, "Dual" with SCM): MPJPE, CDev (mm), Success Rate (%).
PAPER_GRAB = {"mpjpe_mm": 40.57, "cdev_mm": 52.05, "sr_precision_pct": 72.85}
PAPER_NOTE = "not comparable one to one (stand-in hand, 903-frame GRAB subset)"

#: Table rows: key -> label (the SR mode is in the label).
METRIC_KEYS = {
    "mpjpe_mm": "MPJPE (mm)",
    "cdev_mm": "CDev (mm)",
    "cdev_samples_mm": "CDev on surface samples (mm)",
    "sr_precision_pct": "Success Rate, |A∩B|/|A| (%)",
    "sr_iou_pct": "Success Rate, IoU |A∩B|/|A∪B| (%)",
    "penetration_cm": "Penetration depth (cm)",
    "volume_cm3": "Intersection volume (cm^3)",
    "inside_pct": "Hand vertices inside the object (%)",
    "contact_ratio_pct": "Contact ratio, within 5 mm (GraspTTA) (%)",
    "contact_ratio_pen_pct": "Contact ratio, penetrating (HALO) (%)",
    "diversity_mm": "Diversity, mean pairwise joint dist. (mm)",
    "diversity_entropy_nats": "Diversity, k-means entropy (HALO) (nats)",
    "diversity_cluster_cm": "Diversity, cluster size (HALO) (cm)",
    "sim_displacement_cm": "Simulation displacement (GraspTTA) (cm)",
}


@dataclass(frozen=True)
class EvalConfig:
    """n_per_condition: grasps generated per ground-truth grasp (>= 2 for diversity). max_per_object: at most this
    many ground-truth grasps per object (evenly spaced; None = all). sampler / steps: "ddim" (default steps of
    :data:`~clickdiff_lite.models.dual.DEFAULT_DDIM_STEPS`) or "ddpm". batch: rows per sampling call.
    metric_points: object points of the metrics. seed: the generation seed (chunk k uses seed + k).
    refine: also score each ClickDiff refined (:mod:`clickdiff_lite.refine`, beyond the paper) beside its raw
    samples. diagnostics: the rows that say where the error comes from (the contact module given the
    ground-truth map; given the SCM-derived map) and the contact-map table (the semantic module's map vs the
    SCM-derived one, against the ground truth). calibration: what a number means (the ground truth moved 2 / 5 /
    10 mm in a random direction; another real grasp of the same object). volume: the intersection volume
    (1 mm voxels, ~40 ms a grasp). simulate: the simulation displacement (:mod:`clickdiff_lite.simulation`,
    GraspTTA's protocol; seconds a grasp, so off unless asked for: ``clickdiff-lite eval --full``). mode: the dual
    loop's mode (None: :data:`~clickdiff_lite.models.dual.DEFAULT_MODE`, "mean-map"); paper_sampler: also score the
    SCM-conditioned model with the paper's interleaved loop (Eq. 4), raw, when ``mode`` is not already that."""

    n_per_condition: int = 4
    max_per_object: Optional[int] = 30
    sampler: str = "ddim"
    steps: Optional[int] = None
    batch: int = 64
    metric_points: int = 2048
    seed: int = 0
    refine: bool = True
    diagnostics: bool = True
    calibration: bool = True
    volume: bool = True
    simulate: bool = False
    mode: Optional[str] = None
    paper_sampler: bool = True

    def __post_init__(self):
        if self.n_per_condition < 1 or self.batch < 1:
            raise InputError(f"n_per_condition and batch must be >= 1, got {self.n_per_condition}, {self.batch}.")
        if self.max_per_object is not None and self.max_per_object < 1:
            raise InputError(f"max_per_object must be >= 1 or None (all), got {self.max_per_object}.")


@dataclass
class EvalReport:
    """What :func:`evaluate` returns: ``methods`` name -> metrics dict (the keys of :data:`METRIC_KEYS`, plus
    ``seconds``, ``n_conditions``, ``n_grasps``, ``per_object``), and how it was measured; ``maps``: the
    contact-map table (:func:`map_quality` of the semantic module's maps and of the SCM-derived map)."""

    data: str
    split: str
    methods: dict[str, dict[str, Any]]
    config: dict[str, Any]
    notes: list[str] = field(default_factory=list)
    reference: dict[str, float] = field(default_factory=dict)
    maps: dict[str, dict[str, float]] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(_jsonable(asdict(self)), indent=2)

    def write_json(self, path) -> Path:
        from ._io import atomic_write_text

        return atomic_write_text(Path(path), self.to_json())


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (np.floating, np.integer)):
        return _jsonable(x.item())
    return x


# ------------------------------------------------------------------------------------------ objects
class ObjectSDFs:
    """Signed distance of points to the objects of a batch of samples (negative inside, metres).

    ``sdf_of(name)`` -> the object's SDF in its template frame (anything with ``.query(points (..., 3))``, e.g.
    ``objects.sdf_grid(mesh)``, built once per name); a sample's object is posed as ``p @ R + t`` (``rotmat``
    (S, 3, 3), ``transl`` (S, 3); identity for synthetic data), so points are mapped back with ``(p - t) @ R^T``
    before the query. ``for_rows(rows)`` gives an object with the ``.query(points (B, V, 3))`` that
    :mod:`clickdiff_lite.metrics` accepts, for samples of one object. :meth:`from_meshes` wraps ``mesh_of``.
    """

    def __init__(self, names: list[str], sdf_of, rotmat: Optional[np.ndarray] = None,
                 transl: Optional[np.ndarray] = None, mesh_of=None):
        self.names = list(names)
        self._mesh_of = mesh_of
        self._meshes: dict[str, Any] = {}
        S = len(self.names)
        self.rotmat = torch.as_tensor(np.array(rotmat if rotmat is not None else np.broadcast_to(np.eye(3), (S, 3, 3))),
                                      dtype=torch.float32)
        self.transl = torch.as_tensor(np.array(transl if transl is not None else np.zeros((S, 3))), dtype=torch.float32)
        self._sdf_of = sdf_of
        self._grids: dict[str, Any] = {}

    @classmethod
    def from_meshes(cls, names: list[str], mesh_of, rotmat=None, transl=None) -> "ObjectSDFs":
        """SDF grids (``objects.sdf_grid``, cached on disk) of the meshes ``mesh_of(name)``."""
        from .objects import sdf_grid

        return cls(names, lambda n: sdf_grid(mesh_of(n)), rotmat, transl, mesh_of=mesh_of)

    def mesh(self, name: str):
        """The object's mesh in its template frame (None when built from SDFs alone)."""
        if self._mesh_of is None:
            return None
        if name not in self._meshes:
            self._meshes[name] = self._mesh_of(name)
        return self._meshes[name]

    def to_local(self, rows: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Points (B, P, 3) of the samples ``rows`` (B,) from the posed frame into the template frame of their
        object (``(p - t) @ R^T``)."""
        return (points.double() - self.transl[rows].double()[:, None]) @ self.rotmat[rows].double().transpose(1, 2)

    def posed_vertices(self, rows: torch.Tensor) -> Optional[torch.Tensor]:
        """The object's mesh vertices posed per sample (B, V, 3) for samples ``rows`` of one object, or None."""
        names = {self.names[int(i)] for i in rows}
        mesh = self.mesh(names.pop()) if len(names) == 1 else None
        if mesh is None:
            return None
        v = torch.as_tensor(np.asarray(mesh.vertices), dtype=torch.float32)
        return v[None] @ self.rotmat[rows] + self.transl[rows][:, None]

    def grid(self, name: str):
        if name not in self._grids:
            self._grids[name] = self._sdf_of(name)
        return self._grids[name]

    def for_row(self, row: int) -> Callable[[torch.Tensor], torch.Tensor]:
        """The signed distance (m, negative inside) of sample ``row``'s object as a differentiable callable
        ``points (..., 3) -> (...)`` in the sample's (posed) frame: what the refinement's penetration term reads
        (:func:`refine_for_conditions`)."""
        grid = self.grid(self.names[int(row)])
        R, t = self.rotmat[int(row)], self.transl[int(row)]
        return lambda x: grid.query((x - t.to(x.dtype)) @ R.T.to(x.dtype))

    def for_rows(self, rows: torch.Tensor) -> "_RowsSDF":
        names = {self.names[int(i)] for i in rows}
        if len(names) != 1:
            raise InputError(f"for_rows expects samples of one object, got {sorted(names)}.")
        return _RowsSDF(self.grid(names.pop()), self.rotmat[rows], self.transl[rows])

    @classmethod
    def for_samples(cls, data: str, split: str, samples, root=None) -> "ObjectSDFs":
        """The SDFs of ``load_samples(data, split, ...)``'s objects (library meshes for synthetic data, GRAB meshes
        posed per frame for GRAB)."""
        if data == "synthetic":
            from .objects import load_object

            return cls.from_meshes(samples.object_names, load_object)
        if data == "grab":
            from .data.features import grab_records

            rec = grab_records(split, root)
            if list(rec.object_names) != list(samples.object_names):
                raise DataError("the GRAB records and the samples are not in the same order; clear the features cache.")
            return cls.from_meshes(rec.object_names, rec.mesh, rec.obj_rotmat, rec.obj_transl)
        raise InputError(f"data must be 'synthetic' or 'grab', got {data!r}.")


class _RowsSDF:
    def __init__(self, grid, R: torch.Tensor, t: torch.Tensor):
        self.grid, self.R, self.t = grid, R, t

    def query(self, points: torch.Tensor) -> torch.Tensor:
        p = points.float()
        if p.shape[0] != self.R.shape[0]:
            raise InputError(f"expected {self.R.shape[0]} point sets, got {p.shape[0]}.")
        local = (p - self.t[:, None, :]) @ self.R.transpose(1, 2)
        return self.grid.query(local)


# ------------------------------------------------------------------------------------------ selection
def select_conditions(object_names: list[str], max_per_object: Optional[int]) -> torch.Tensor:
    """Indices of at most ``max_per_object`` samples per object, evenly spaced through each object's samples."""
    idx: list[int] = []
    by: dict[str, list[int]] = {}
    for i, n in enumerate(object_names):
        by.setdefault(n, []).append(i)
    for rows in by.values():
        if max_per_object is None or len(rows) <= max_per_object:
            idx += rows
        else:
            pick = np.linspace(0, len(rows) - 1, max_per_object).round().astype(int)
            idx += [rows[j] for j in pick]
    return torch.tensor(sorted(idx), dtype=torch.long)


# ------------------------------------------------------------------------------------------ one method
@torch.no_grad()
def generate_for_conditions(model, cond_samples, rows: torch.Tensor, cfg: EvalConfig, progress: bool = False,
                            contact_maps: Optional[torch.Tensor] = None, return_maps: bool = False):
    """Generate ``cfg.n_per_condition`` grasps for each sample in ``rows`` of ``cond_samples`` (at the model's N):
    returns (mano (R, K, 61), vertices (R, K, 778, 3), joints (R, K, 21, 3), seconds), plus the sampled contact
    maps (R, K, n) (None for the unconditioned baseline) with ``return_maps``. ``contact_maps`` (S, n): condition
    the contact module on these maps of the samples instead of the semantic module's (``sample_batch``'s
    ``contact_map``)."""
    from tqdm.auto import tqdm

    K = cfg.n_per_condition
    per_call = max(1, cfg.batch // K)
    manos, heats = [], []
    t0 = time.perf_counter()
    chunks = [rows[i:i + per_call] for i in range(0, len(rows), per_call)]
    for k, r in enumerate(tqdm(chunks, desc="generating", disable=not progress, leave=False)):
        rep = r.repeat_interleave(K)
        pts = cond_samples.obj_points[rep]
        cond = None  # given maps: the semantic chain does not run, but a contact module with scm_condition reads it
        if model.semantic is not None and (contact_maps is None or getattr(model.contact, "scm_condition", False)):
            cond = model.semantic.condition_from_batch({f: getattr(cond_samples, f)[rep]
                                                        for f in ("scm", "binary", "gaussian")})
        g = torch.Generator().manual_seed(cfg.seed + k)
        mode = {} if cfg.mode is None else {"mode": cfg.mode}
        heat, params = model.sample_batch(pts, cond, sampler=cfg.sampler, steps=cfg.steps, generator=g,
                                          contact_map=None if contact_maps is None else contact_maps[rep], **mode)
        manos.append(params.cpu().reshape(len(r), K, -1))
        heats.append(None if heat is None else heat.cpu().reshape(len(r), K, -1))
    seconds = time.perf_counter() - t0
    mano = torch.cat(manos)
    out = model.hand()(mano.reshape(-1, mano.shape[-1]).to(model.device))
    R = len(rows)
    res = (mano, out.vertices.cpu().reshape(R, K, -1, 3), out.joints.cpu().reshape(R, K, -1, 3), seconds)
    if return_maps:
        return (*res, None if heats[0] is None else torch.cat(heats))
    return res


def refine_for_conditions(model, mano: torch.Tensor, metric_samples, rows: torch.Tensor, config=None,
                          progress: bool = False, sdfs: Optional["ObjectSDFs"] = None):
    """Refine generated grasps (R, K, 61) (:func:`clickdiff_lite.refine.refine_grasps`, beyond the paper) on each
    condition's object: the ground truth's SCM and the object points at the metrics' N. The penetration term reads
    the object's mesh through ``sdfs`` (:meth:`ObjectSDFs.for_row`: its SDF grid, what :meth:`ClickDiff.
    generate_from_clicks` uses given a mesh; the object is the method's input, not the ground truth), or without
    ``sdfs`` the points with their normals (:class:`~clickdiff_lite.refine.PointPlaneSDF`: what
    :meth:`ClickDiff.generate` uses given points and normals only). Returns (mano, vertices (R, K, 778, 3),
    joints (R, K, 21, 3), seconds)."""
    from tqdm.auto import tqdm

    from .refine import GraspEnergy, PointPlaneSDF, RefineConfig, refine_grasps
    from .tgc import compute_pads

    cfg = config if config is not None else RefineConfig()
    hand = model.hand()
    contact = getattr(model, "contact", None)  # the hand's TGC pads, once (a ClickDiff keeps them; the CVAE not)
    pads = contact.pads() if hasattr(contact, "pads") else compute_pads(hand)
    t0 = time.perf_counter()
    out = []
    for j, r in enumerate(tqdm(rows.tolist(), desc="refining", disable=not progress, leave=False)):
        pts, nrm = metric_samples.obj_points[r], metric_samples.obj_normals[r]
        sdf = sdfs.for_row(r) if sdfs is not None else PointPlaneSDF(pts, nrm)
        energy = GraspEnergy(hand, pts, metric_samples.scm[r], sdf=sdf, config=cfg, pads=pads)
        with torch.enable_grad():
            out.append(refine_grasps(mano[j].to(model.device), energy).params.cpu())
    seconds = time.perf_counter() - t0
    refined = torch.stack(out)
    with torch.no_grad():
        h = hand(refined.reshape(-1, refined.shape[-1]).to(model.device))
    R, K = refined.shape[:2]
    return refined, h.vertices.cpu().reshape(R, K, -1, 3), h.joints.cpu().reshape(R, K, -1, 3), seconds


@functools.lru_cache(maxsize=1)
def _hand_topology() -> tuple[np.ndarray, np.ndarray]:
    """(faces, faces_closed) of the hand the samples were posed with (``load_hand()``, read once): the simulation
    splits the open surface by its skinning segments, the intersection volume needs the sealed one."""
    from .hand import load_hand

    hand = load_hand()
    return np.asarray(hand.faces), np.asarray(hand.faces_closed)


def score(vertices: torch.Tensor, joints: torch.Tensor, metric_samples, rows: torch.Tensor, sdfs: ObjectSDFs,
          *, volume: bool = True, faces_closed=None, simulate: bool = False) -> dict[str, Any]:
    """Metrics of generated grasps (R, K, ...) against the ground truth of ``metric_samples[rows]``: means over all
    R*K grasps, plus ``per_object``. Units as in the literature (:data:`METRIC_KEYS`): MPJPE / CDev in mm,
    penetration depth in cm, intersection volume in cm^3 (``volume``; 1 mm voxels, :func:`~clickdiff_lite.metrics.
    intersection_volume` on the object's mesh when ``sdfs`` has meshes, else its SDF); CDev on the object's mesh
    vertices when it has meshes (the paper's / ARCTIC's setting) and on the ``metric_points`` surface samples
    (``cdev_samples_mm``); both contact ratios; diversity three ways (:func:`~clickdiff_lite.metrics.diversity`:
    the pairwise distance per condition; HALO's entropy and cluster size over all R*K grasps pooled); with
    ``simulate`` (needs meshes) the simulation displacement in cm (:func:`clickdiff_lite.simulation.
    simulation_displacements`, GraspTTA's protocol; NaN for a run MuJoCo flags as unstable, skipped by the mean)."""
    from .metrics import CONTACT_RATIO_TOL, cdev, diversity, intersection_volume, mpjpe, success_rate

    R, K = vertices.shape[:2]
    keys = ("mpjpe_mm", "cdev_mm", "cdev_samples_mm", "sr_precision_pct", "sr_iou_pct", "penetration_cm",
            "volume_cm3", "inside_pct", "contact", "contact_pen", "sim_displacement_cm")
    per: dict[str, list] = {k: [] for k in keys}
    names = [metric_samples.object_names[int(i)] for i in rows]
    by_obj: dict[str, list[int]] = {}
    for j, n in enumerate(names):
        by_obj.setdefault(n, []).append(j)
    per_object = {}
    fc = _hand_topology()[1] if faces_closed is None and volume else faces_closed
    for name, js in by_obj.items():
        js_t = torch.tensor(js)
        r = rows[js_t].repeat_interleave(K)
        pv = vertices[js_t].reshape(-1, *vertices.shape[2:])
        pj = joints[js_t].reshape(-1, *joints.shape[2:])
        gv, gj = metric_samples.hand_vertices[r], metric_samples.hand_joints[r]
        obj = sdfs.for_rows(r)
        sample_cdev = cdev(pv, gv, metric_samples.obj_points[r], reduction="none")
        mesh_pts = sdfs.posed_vertices(r)
        with torch.no_grad():
            sd = obj.query(pv).double()  # (B, V) signed distance, m: depth, inside share, contact ratios
        depth = (-sd).amax(1).clamp_min(0.0) * 1000.0  # mm, as metrics.penetration_depth
        m = {
            "mpjpe_mm": mpjpe(pj, gj, reduction="none"),
            "cdev_mm": sample_cdev if mesh_pts is None else cdev(pv, gv, mesh_pts, reduction="none"),
            "cdev_samples_mm": sample_cdev,
            "sr_precision_pct": success_rate(pv, gv, obj, mode="precision", reduction="none"),
            "sr_iou_pct": success_rate(pv, gv, obj, mode="iou", reduction="none"),
            "penetration_cm": torch.as_tensor(depth, dtype=torch.float64) / 10.0,
            "inside_pct": (sd < 0).double().mean(1) * 100.0,
        }
        if volume:
            mesh = sdfs.mesh(name)
            if mesh is not None:
                m["volume_cm3"] = intersection_volume(sdfs.to_local(r, pv), fc, mesh, reduction="none")
            else:
                m["volume_cm3"] = torch.stack([intersection_volume(pv[b:b + 1], fc, _RowsSDF(
                    obj.grid, obj.R[b:b + 1], obj.t[b:b + 1]), reduction="none")[0] for b in range(len(pv))])
        else:
            m["volume_cm3"] = torch.full((len(pv),), float("nan"), dtype=torch.float64)
        m["sim_displacement_cm"] = torch.full((len(pv),), float("nan"), dtype=torch.float64)
        if simulate:
            from .simulation import simulation_displacements

            mesh = sdfs.mesh(name)
            if mesh is None:
                raise InputError("simulate=True needs the objects' meshes (ObjectSDFs.from_meshes / for_samples).")
            m["sim_displacement_cm"] = torch.as_tensor(simulation_displacements(
                pv.double().numpy(), _hand_topology()[0], mesh, obj_rotmat=sdfs.rotmat[r].double().numpy(),
                obj_transl=sdfs.transl[r].double().numpy()), dtype=torch.float64)
        # contact ratio (metrics.contact_ratio) per grasp, for the per-object means: GraspTTA's (a vertex inside
        # or within 5 mm) and HALO / ContactGen's (a vertex inside: the hands that penetrate)
        m["contact"] = (sd < CONTACT_RATIO_TOL).any(1).double() * 100.0  # metrics.contact_ratio, per grasp
        m["contact_pen"] = (sd < 0).any(1).double() * 100.0
        for k, v in m.items():
            per[k].append(torch.as_tensor(v, dtype=torch.float64).reshape(-1))
        per_object[name] = {k: float(torch.nanmean(torch.as_tensor(v, dtype=torch.float64))) for k, v in m.items()}
        per_object[name]["n_conditions"] = len(js)
    out = {k: float(torch.nanmean(torch.cat(v))) for k, v in per.items()}
    for d in [out, *per_object.values()]:
        d["contact_ratio_pct"] = d.pop("contact")
        d["contact_ratio_pen_pct"] = d.pop("contact_pen")
    out["diversity_mm"] = (float(np.mean([diversity(joints[j]) for j in range(R)])) if K >= 2 else float("nan"))
    pooled = joints.reshape(-1, *joints.shape[2:])
    many = pooled.shape[0] > 20  # HALO's k = 20 clusters need more grasps than clusters
    out["diversity_entropy_nats"] = diversity(pooled, mode="entropy") if many else float("nan")
    out["diversity_cluster_cm"] = diversity(pooled, mode="cluster_size") if many else float("nan")
    out["n_conditions"], out["n_grasps"] = int(R), int(R * K)
    out["per_object"] = per_object
    return out


def evaluate_model(model, cond_samples, metric_samples, sdfs: ObjectSDFs, cfg: EvalConfig = EvalConfig(), *,
                   rows: Optional[torch.Tensor] = None, progress: bool = False) -> dict[str, Any]:
    """Generate for and score the test conditions ``rows`` (default :func:`select_conditions`) with one model."""
    if cond_samples.n_points != model.n_points:
        raise InputError(f"the conditioning samples have N={cond_samples.n_points} points but the model samples at "
                         f"N={model.n_points}: load them with load_samples(..., n_points={model.n_points}).")
    if rows is None:
        rows = select_conditions(cond_samples.object_names, cfg.max_per_object)
    _, v, j, seconds = generate_for_conditions(model, cond_samples, rows, cfg, progress)
    out = score(v, j, metric_samples, rows, sdfs)
    out["seconds"] = seconds
    return out


def ground_truth_row(metric_samples, rows: torch.Tensor, sdfs: ObjectSDFs) -> dict[str, Any]:
    """Penetration and contact ratio of the ground-truth grasps themselves (the data's own level)."""
    v = metric_samples.hand_vertices[rows][:, None]
    j = metric_samples.hand_joints[rows][:, None]
    out = score(v, j, metric_samples, rows, sdfs)
    return {k: out[k] for k in ("penetration_cm", "volume_cm3", "inside_pct", "contact_ratio_pct",
                                "contact_ratio_pen_pct", "n_conditions")}


#: The ground-truth displacements of the calibration rows (m).
CALIBRATION_SHIFTS = (0.002, 0.005, 0.010)


def calibration_rows(metric_samples, rows: torch.Tensor, sdfs: ObjectSDFs, seed: int = 0, *,
                     volume: bool = True, simulate: bool = False) -> dict[str, dict]:
    """What the numbers mean: the ground-truth grasps moved by 2 / 5 / 10 mm in a random direction (one direction
    per grasp, seeded), and another real grasp of the same object (the next grasp of that object in the split,
    cyclic, moved into this grasp's object frame; the grasp itself only for an object with one grasp), each
    scored like a generated grasp."""
    g = torch.Generator().manual_seed(int(seed))
    v = metric_samples.hand_vertices[rows]
    j = metric_samples.hand_joints[rows]
    out = {}
    d = torch.randn(len(rows), 1, 3, generator=g)
    d = d / d.norm(dim=-1, keepdim=True)
    for shift in CALIBRATION_SHIFTS:
        r = score((v + shift * d)[:, None], (j + shift * d)[:, None], metric_samples, rows, sdfs, volume=volume,
                  simulate=simulate)
        out[f"Ground truth moved {shift * 1000:.0f} mm (calibration)"] = r
    # the other grasp: the next test grasp of the same object in the whole split (cyclic), so that it is another
    # grasp even when only one grasp per object is scored
    all_names = list(metric_samples.object_names)
    by_name: dict[str, list[int]] = {}
    for k, n in enumerate(all_names):
        by_name.setdefault(n, []).append(k)
    other = torch.empty(len(rows), dtype=torch.long)
    for a, r in enumerate(rows.tolist()):
        same = by_name[all_names[r]]
        other[a] = same[(same.index(r) + 1) % len(same)]
    R, t = sdfs.rotmat, sdfs.transl

    def to_this(x, src, dst):  # posed = local @ R + t: from src's object frame into dst's
        local = (x - t[src][:, None]) @ R[src].transpose(1, 2)
        return local @ R[dst] + t[dst][:, None]

    ov = to_this(metric_samples.hand_vertices[other], other, rows)
    oj = to_this(metric_samples.hand_joints[other], other, rows)
    out["Another real grasp of the same object (calibration)"] = score(ov[:, None], oj[:, None], metric_samples,
                                                                       rows, sdfs, volume=volume,
                                                                       simulate=simulate)
    return out


def map_quality(pred: torch.Tensor, gt: torch.Tensor, threshold: float = 0.75) -> dict[str, float]:
    """A contact map against the ground truth: IoU of the points above ``threshold`` (heat 0.75 = within 5 mm of
    the hand), Pearson correlation, and the share of points above the threshold (mean over maps).
    pred (..., n), gt (n, ...) broadcastable (e.g. pred (R, K, n) and gt (R, 1, n))."""
    p, q = pred > threshold, gt > threshold
    inter = (p & q).sum(-1).double()
    union = (p | q).sum(-1).double()
    iou = torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(inter))
    a = pred.double() - pred.double().mean(-1, keepdim=True)
    b = gt.double() - gt.double().mean(-1, keepdim=True)
    corr = (a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1)).clamp_min(1e-12)
    return {"iou": float(iou.mean()), "correlation": float(corr.mean()), "contact_share_pct":
            float(p.double().mean() * 100.0)}


# ------------------------------------------------------------------------------------------ methods
def default_methods(data: str = "synthetic", folder=None, device="cpu") -> dict[str, Any]:
    """The methods of the table, loaded from ``folder`` (default ``data_samples/checkpoints/<data>``):
    "ClickDiff (SCM, dual)" and "No contact condition (single stage)"; also :data:`MAP_ONLY_LABEL` (the paper's
    contact module, which reads the contact map only) when ``contact.pt`` reads the SCM too and the folder holds the
    map-only module as :data:`MAP_ONLY_FILE`; "Dual, unconditioned semantic module" when ``semantic_none.pt`` is
    there, and :data:`CVAE_LABEL` (the GrabNet-style baseline,
    :mod:`clickdiff_lite.models.cvae`) when ``cvae.pt`` is: its "+ refinement" row is the GraspTTA-style baseline
    (the CVAE's grasp fitted at test time to the contacts, here the SCM, as GraspTTA fits to its predicted map)."""
    from .models.checkpoint import bundled_checkpoint_dir
    from .models.dual import ClickDiff

    folder = Path(folder) if folder is not None else bundled_checkpoint_dir(data)
    methods = {"ClickDiff (SCM, dual)": ClickDiff.from_pretrained(folder, condition="scm", device=device)}
    map_only = MAP_ONLY_FILE if (folder / MAP_ONLY_FILE).is_file() else None
    if map_only:
        methods[MAP_ONLY_LABEL] = ClickDiff.from_pretrained(folder, condition="scm", contact_file=map_only,
                                                            device=device)
    if (folder / "semantic_none.pt").is_file():  # with the map-only contact module when there is one (no SCM here)
        methods["Dual, no SCM (unconditioned semantic)"] = ClickDiff.from_pretrained(folder, condition="none",
                                                                                      contact_file=map_only,
                                                                                      device=device)
    methods["No contact condition (single stage)"] = ClickDiff.from_pretrained(
        folder, condition="none", contact_file="contact_none.pt", device=device)
    if (folder / "cvae.pt").is_file():
        from .models.cvae import GraspCVAE

        methods[CVAE_LABEL] = GraspCVAE.from_checkpoint(folder / "cvae.pt", map_location=device).eval()
    return methods


#: The contact module of paper Eq. 3 (the contact map and the object only) in a folder whose ``contact.pt`` also
#: reads the SCM (``ContactModuleConfig.scm_condition``, beyond the paper), and the name of its rows.
MAP_ONLY_FILE = "contact_map_only.pt"
MAP_ONLY_LABEL = "ClickDiff (SCM, dual), the paper's contact module (map only)"
MAP_ONLY_GT_LABEL = "The paper's contact module (map only) given the GT map (diagnostic)"

#: The name of the GrabNet-style CVAE baseline's rows (paper Table 1's "GN"; + refinement: "GA", GraspTTA-style).
CVAE_LABEL = "GrabNet-style CVAE (baseline, object only)"


def evaluate(data: str = "synthetic", split: str = "test", *, methods: Optional[dict] = None, folder=None,
             cfg: EvalConfig = EvalConfig(), root=None, progress: bool = True, reference: bool = True) -> EvalReport:
    """Evaluate ``methods`` (default :func:`default_methods`) on ``split`` of ``data`` and return the report."""
    from .data import load_samples
    from .models.dual import DEFAULT_DDIM_STEPS, DEFAULT_MODE

    if data not in ("synthetic", "grab"):
        raise InputError(f"data must be 'synthetic' or 'grab', got {data!r}.")
    methods = methods if methods is not None else default_methods(data, folder)
    metric = load_samples(data, split, cfg.metric_points, root)
    sdfs = ObjectSDFs.for_samples(data, split, metric, root)
    rows = select_conditions(metric.object_names, cfg.max_per_object)
    by_n: dict[int, Any] = {}
    results: dict[str, dict] = {}
    hand_kind = "stand-in" if bool(metric.meta.get("hand_is_standin", True)) else "MANO"
    maps: dict[str, dict[str, float]] = {}
    diagnosed = False
    for name, model in methods.items():
        n = model.n_points
        if n not in by_n:
            by_n[n] = metric if n == cfg.metric_points else load_samples(data, split, n, root)
            if by_n[n].object_names != metric.object_names or not torch.equal(by_n[n].mano, metric.mano):
                raise DataError(f"the {data} {split} samples at N={n} and N={cfg.metric_points} are not the same "
                                "grasps in the same order; clear the features cache (cache_dir()/features).")
        cond = by_n[n]
        mano, v, j, seconds, heats = generate_for_conditions(model, cond, rows, cfg, progress, return_maps=True)
        results[name] = {**score(v, j, metric, rows, sdfs, volume=cfg.volume, simulate=cfg.simulate),
                         "seconds": seconds,
                         "condition": model.condition}
        if cfg.refine:
            _, rv, rj, rs = refine_for_conditions(model, mano, metric, rows, progress=progress, sdfs=sdfs)
            results[f"{name} + refinement (beyond the paper)"] = {**score(rv, rj, metric, rows, sdfs,
                                                                         volume=cfg.volume,
                                                                         simulate=cfg.simulate),
                                                                   "seconds": seconds + rs,
                                                                   "condition": model.condition}
        paper_mode = "interleaved"
        if cfg.paper_sampler and model.semantic is not None and (cfg.mode or DEFAULT_MODE) != paper_mode:
            pcfg = replace(cfg, mode=paper_mode)
            _, pv, pj, ps, pheats = generate_for_conditions(model, cond, rows, pcfg, progress, return_maps=True)
            results[f"{name}, the paper's sampler (Eq. 4 interleaved)"] = {
                **score(pv, pj, metric, rows, sdfs, volume=cfg.volume, simulate=cfg.simulate), "seconds": ps,
                "condition": model.condition}
            maps[f"{name}, the paper's sampler: semantic module's map"] = map_quality(
                pheats, cond.contact_heatmap[rows][:, None])
        if cfg.diagnostics and model.semantic is not None and not diagnosed:
            diagnosed = True
            from .contact import scm_heatmap

            gt_maps = cond.contact_heatmap
            scm_maps = scm_heatmap(cond.obj_points, cond.scm)
            for label, given in (("Contact module given the GT map (diagnostic)", gt_maps),
                                 ("Contact module given the SCM-derived map (diagnostic)", scm_maps)):
                _, dv, dj, ds = generate_for_conditions(model, cond, rows, cfg, progress, contact_maps=given)
                results[label] = {**score(dv, dj, metric, rows, sdfs, volume=cfg.volume, simulate=cfg.simulate),
                                  "seconds": ds,
                                  "condition": "given map"}
            gt_rows = gt_maps[rows][:, None]
            maps[f"{name}: semantic module's map ({cfg.mode or DEFAULT_MODE})"] = map_quality(heats, gt_rows)
            maps["SCM-derived map (distance to the touched points, 5 mm)"] = map_quality(scm_maps[rows][:, None],
                                                                                       gt_rows)
            maps["Ground-truth map"] = map_quality(gt_rows, gt_rows)
        elif cfg.diagnostics and name == MAP_ONLY_LABEL:  # the paper's contact module on the same GT maps
            _, dv, dj, ds = generate_for_conditions(model, cond, rows, cfg, progress,
                                                    contact_maps=cond.contact_heatmap)
            results[MAP_ONLY_GT_LABEL] = {**score(dv, dj, metric, rows, sdfs, volume=cfg.volume,
                                                  simulate=cfg.simulate), "seconds": ds, "condition": "given map"}
    if cfg.calibration:
        results.update(calibration_rows(metric, rows, sdfs, cfg.seed, volume=cfg.volume, simulate=cfg.simulate))

    steps = cfg.steps or (DEFAULT_DDIM_STEPS if cfg.sampler == "ddim" else "T")
    notes = [f"SCM from the ground-truth test grasps; {cfg.n_per_condition} grasps generated per condition, "
             f"{len(rows)} conditions on {len(set(metric.object_names[int(i)] for i in rows))} objects; "
             f"sampler {cfg.sampler.upper()} with {steps} steps, dual loop mode '{cfg.mode or DEFAULT_MODE}' (the paper's "
             "is 'interleaved', Eq. 4; 'mean-map': the semantic module's one-step mean map conditions the contact "
             f"chain, clickdiff_lite.models.dual); hand: {hand_kind}.",
             "Success Rate = |A∩B|/|A| (precision mode, our reading of paper Sec. 5.1); IoU mode also shown.",
             ("CDev on the objects' mesh vertices (the paper's / ARCTIC's setting); 'on surface samples': on "
              f"{cfg.metric_points} points sampled on the surface." if sdfs.mesh(metric.object_names[0]) is not None
              else f"CDev on {cfg.metric_points} surface samples (no meshes given)."),
             "Units as in the literature: penetration depth cm, intersection volume cm^3 (1 mm voxels, HALO), "
             "MPJPE / CDev mm; contact ratio two ways (GraspTTA: a vertex within 5 mm; HALO / ContactGen: a vertex "
             "inside); diversity three ways (metrics.diversity)."]
    ref = {}
    if data == "grab":
        ref = dict(PAPER_GRAB)
        notes.append(f"Paper (GRAB, Table 1): MPJPE 40.57 mm, CDev 52.05 mm, SR 72.85 % - {PAPER_NOTE}.")
    if cfg.refine:
        notes.append("'+ refinement' rows: the same samples refined (clickdiff_lite.refine, beyond the paper: TGC + "
                     "touch + cover + penetration + depth + pose prior, Adam; the penetration terms read the object "
                     "mesh's SDF grid); the rows without it are the raw diffusion samples (the paper's interleaved "
                     "loop: the row so named).")
    first = next(iter(methods.values()), None)
    if getattr(getattr(first, "contact", None), "scm_condition", False):
        notes.append("The default contact module reads the SCM beside the contact map (ContactModuleConfig."
                     "scm_condition, beyond the paper's Eq. 3): its 'given the GT map' row gets the ground truth's "
                     f"SCM too; '{MAP_ONLY_LABEL}' rows: the module of Eq. 3, the map only (docs/headroom.md).")
    if CVAE_LABEL in results:
        notes.append(f"'{CVAE_LABEL}': GrabNet's CoarseNet re-made (clickdiff_lite.models.cvae: object -> grasp, no "
                     "contact condition); its '+ refinement' row is the GraspTTA-style baseline (the grasp fitted to the "
                     "contacts at test time). Paper Table 1 (GRAB; MPJPE / CDev / SR): GrabNet 80.35 / 93.95 / 55.90, "
                     f"GraspTTA 61.36 / 81.90 / 66.78 - {PAPER_NOTE}.")
    if maps:
        notes.append("Contact maps: IoU of the points with heat > 0.75 (within 5 mm of the hand) and correlation "
                     "with the ground-truth map, at the modules' N.")
    return EvalReport(data=data, split=split, methods=results, config=asdict(cfg), notes=notes, reference=ref,
                      maps=maps)


def format_table(report: EvalReport) -> str:
    """One plain-text table: a column per method (and the paper's GRAB figures for GRAB)."""
    cols = list(report.methods)
    heads = cols + (["Paper, GRAB (not comparable 1:1)"] if report.reference else [])
    label_w = max(len(v) for v in METRIC_KEYS.values())
    col_w = [max(12, len(h)) for h in heads]

    def cell(v, w):
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return f"{'-':>{w}}"
        return f"{v:>{w}.2f}"

    lines = [f"{report.data} / {report.split}".ljust(label_w) + "  " + "  ".join(h.rjust(w) for h, w in zip(heads, col_w))]
    lines.append("-" * len(lines[0]))
    for key, label in METRIC_KEYS.items():
        vals = [report.methods[c].get(key) for c in cols] + ([report.reference.get(key)] if report.reference else [])
        lines.append(label.ljust(label_w) + "  " + "  ".join(cell(v, w) for v, w in zip(vals, col_w)))
    secs = [report.methods[c].get("seconds") for c in cols] + ([None] if report.reference else [])
    lines.append("Generation time (s)".ljust(label_w) + "  " + "  ".join(cell(v, w) for v, w in zip(secs, col_w)))
    if report.maps:
        w = max(len(k) for k in report.maps)
        lines += ["", "Contact maps vs the ground truth".ljust(w) + "  " + "  ".join(
            h.rjust(12) for h in ("IoU", "correlation", "contact (%)"))]
        for k, m in report.maps.items():
            lines.append(k.ljust(w) + "  " + "  ".join(cell(m[x], 12) for x in ("iou", "correlation",
                                                                               "contact_share_pct")))
    return "\n".join(lines + [""] + [f"* {n}" for n in report.notes])


def available_data(root=None) -> Optional[str]:
    """The data source the notebooks train on: "synthetic" when the bundled ``data_samples/synthetic/grasps.npz``
    exists, else "grab" when the GRAB subset (``../shared`` or ``$CLICKDIFF_GRAB_DIR``) is there, else None."""
    from .data.bundle import FILE_NAME, default_dir
    from .paths import grab_dir

    if (default_dir() / FILE_NAME).is_file():
        return "synthetic"
    g = grab_dir()
    return "grab" if g is not None and Path(g).exists() else None


# ------------------------------------------------------------------------------------------ training report
def plot_training_curves(checkpoints: dict, path, title: str = "") -> Path:
    """PNG of the logged training loss (and its terms) of each checkpoint in ``checkpoints`` (name -> .pt path),
    one panel per checkpoint, log-scale loss against the step. Returns the path (written atomically)."""
    from .train import load_checkpoint
    from ._figure import Figure, save_png

    items = list(checkpoints.items())
    fig = Figure(figsize=(4.2 * len(items), 3.4))
    axes = fig.subplots(1, len(items), squeeze=False)[0]
    for ax, (name, p) in zip(axes, items):
        hist = load_checkpoint(p)["history"]
        steps = [r["step"] for r in hist]
        ax.plot(steps, [r["loss"] for r in hist], color="k", lw=1.5, label="total")
        for key in ("L_R", "L_C", "L_V", "L_TGC"):
            if hist and key in hist[0]:
                ax.plot(steps, [r[key] for r in hist], lw=1, label=key)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_png(fig, path)


def checkpoint_summary(folder) -> str:
    """Markdown lines describing every ``*.pt`` in ``folder``: size, steps, final loss, training time, command."""
    from .train import load_checkpoint

    lines = ["| file | size (MB) | steps | final loss | train time (s) | command |", "|---|---|---|---|---|---|"]
    for p in sorted(Path(folder).glob("*.pt")):
        st = load_checkpoint(p)
        meta = (st.get("extra") or {}).get("meta", {})
        hist = st.get("history") or [{}]
        lines.append(f"| {p.name} | {p.stat().st_size / 1e6:.2f} | {st.get('step')} | {hist[-1].get('loss', float('nan')):.4f} "
                     f"| {meta.get('seconds', float('nan')):.0f} | `{meta.get('command', '?')}` |")
    return "\n".join(lines)


# ---------------------------------------------------------------- click-to-SCM on real grasps (GRAB)
def grab_click_rebuild_iou(root=None, split: str = "train", *, n_points: int = 2048, seed: int = 0,
                           radius="count", k: int = 16, max_frames: int | None = None, progress: bool | None = None,
                           hand=None) -> dict:
    """Real-grasp check of click-to-SCM (paper section 4.1, last paragraph): rebuild each GRAB frame's SCM from one
    click per touching finger.

    For every frame: pose the default hand with the frame's MANO parameters; sample the frame's GRAB object
    mesh (``n_points``, seeded, template frame, with normals) and pose the points like the object
    (``v @ R + t``); the target is ``semantic_contact_map(points, hand vertices, hand.scm_labels)``. Then for each
    touching finger one click at the centroid of its touched points (snapped to the nearest object point) on a
    ``ClickSCM`` of the object (kNN graph with ``k`` neighbours, built once per object on the template-frame
    points: geodesics do not change with the pose), and the per-finger IoU of the click SCM against the target.

    ``radius``, the click size rule:
      * ``"count"`` (default): the click covers as many points as the finger touched, i.e. the geodesic radius
        holding the n_f nearest points (``ClickSCM.radius_covering``): a user sizes the brush to the fingertip's
        contact patch, the location still comes from one click;
      * ``"area"``: the radius of a flat disc with the finger's contact area, ``sqrt(n_f * A / (N pi))``;
      * a float: one fixed radius (m) for every click; 5 floats: a fixed radius per finger.

    One disc per finger cannot fit an elongated fingertip footprint: a perfectly centred disc of the same area
    reaches IoU 0.68 on an ellipse with the fingers' measured axis ratio (1.85) and 0.57 at the thumb's (2.4), before
    the quantisation of ~15-30 sampled points per patch.

    Returns a dict: ``median_iou``, ``mean_iou``, ``frac_at_least_half``, ``per_finger_median`` (5,), ``ious``
    (pairs,), ``fingers`` (pairs,), ``n_frames``, ``n_pairs``, ``radius_rule``.
    """
    from tqdm.auto import tqdm

    from .constants import FINGERS, N_FINGERS
    from .contact import ClickSCM, click_radius_from_area, clicks_from_scm, per_finger_iou, semantic_contact_map
    from .data import grab
    from .objects import sample_points

    if hand is None:
        from .hand import load_hand

        hand = load_hand()
    frames = grab.load_grab_split(root, split)
    S = len(frames) if max_frames is None else min(len(frames), int(max_frames))
    labels = torch.as_tensor(np.asarray(hand.scm_labels))
    if isinstance(radius, str):
        if radius not in ("count", "area"):
            raise InputError(f"radius must be 'count', 'area', a float or 5 floats, got {radius!r}.")
        rule = ("count: the click covers the finger's number of touched points (geodesic radius of the n_f nearest)"
                if radius == "count" else "area: r = sqrt(n_f * mesh_area / (N pi)) (flat disc of the contact area)")
    elif np.ndim(radius) == 0:
        rule = f"fixed {float(radius) * 1000:.1f} mm"
    else:
        if len(radius) != N_FINGERS:
            raise InputError(f"per-finger radius needs 5 values, got {len(radius)}.")
        rule = "per finger " + ", ".join(f"{FINGERS[f]} {r * 1000:.1f} mm" for f, r in enumerate(radius))
    rule += f"; kNN graph k={k}, N={n_points}, seed={seed}"
    params = torch.as_tensor(frames.params[:S])
    with torch.no_grad():
        verts = torch.cat([hand(params[i:i + 256]).vertices for i in range(0, S, 256)])
    objects: dict[str, tuple] = {}
    ious, fingers = [], []
    for i in tqdm(range(S), desc=f"GRAB {split} click rebuild", disable=None if progress is None else not progress):
        name = frames.obj_names[i]
        if name not in objects:
            mesh = grab.load_object_mesh(frames.root, name)
            pts, nrm = sample_points(mesh, n_points, seed=seed)
            objects[name] = (pts, ClickSCM(pts, nrm, k=k, max_radius=0.05, precompute_max=0), float(mesh.area) / n_points)
        pts, clicker, apt = objects[name]
        posed = np.asarray(grab.pose_object(pts, frames.obj_rotmat[i], frames.obj_transl[i]), dtype=np.float32)
        target = semantic_contact_map(torch.from_numpy(posed)[None], verts[i:i + 1], labels)[0]
        clicker.clear()
        for loc, f in clicks_from_scm(target, posed):
            # snap in the posed frame; the index is the same point in the template frame
            j = int(np.argmin(np.linalg.norm(posed - loc, axis=1)))
            n_f = int(target[:, f].sum())
            if radius == "count":
                r = clicker.radius_covering(j, n_f)
            elif radius == "area":
                r = click_radius_from_area(n_f, apt)
            elif np.ndim(radius) == 0:
                r = float(radius)
            else:
                r = float(radius[f])
            clicker.click(j, f, radius=min(max(r, 1e-6), clicker.max_radius))
        iou = per_finger_iou(clicker.scm, target)
        for f in range(N_FINGERS):
            if target[:, f].sum() > 0:
                ious.append(iou[f])
                fingers.append(f)
    ious_a, fingers_a = np.asarray(ious), np.asarray(fingers)
    per = np.array([np.median(ious_a[fingers_a == f]) if (fingers_a == f).any() else np.nan for f in range(N_FINGERS)])
    return {
        "median_iou": float(np.median(ious_a)) if len(ious_a) else float("nan"),
        "mean_iou": float(np.mean(ious_a)) if len(ious_a) else float("nan"),
        "frac_at_least_half": float((ious_a >= 0.5).mean()) if len(ious_a) else float("nan"),
        "per_finger_median": per,
        "ious": ious_a,
        "fingers": fingers_a,
        "n_frames": S,
        "n_pairs": int(len(ious_a)),
        "radius_rule": rule,
    }


def calibration_report(data: str = "synthetic", split: str = "test", *, cfg: EvalConfig = EvalConfig(), root=None
                       ) -> EvalReport:
    """The reference rows alone, no model: the ground-truth grasps themselves and the calibration rows
    (:func:`calibration_rows`), scored like generated grasps, so that a reader can place any number of a table."""
    from .data import load_samples

    metric = load_samples(data, split, cfg.metric_points, root)
    sdfs = ObjectSDFs.for_samples(data, split, metric, root)
    rows = select_conditions(metric.object_names, cfg.max_per_object)
    gt = score(metric.hand_vertices[rows][:, None], metric.hand_joints[rows][:, None], metric, rows, sdfs,
               volume=cfg.volume, simulate=cfg.simulate)
    methods = {"Ground truth": gt, **calibration_rows(metric, rows, sdfs, cfg.seed, volume=cfg.volume,
                                                      simulate=cfg.simulate)}
    notes = [f"{len(rows)} ground-truth test grasps on {len(set(metric.object_names[int(i)] for i in rows))} "
             f"objects; each row scores these hands against the ground truth like a generated grasp."]
    return EvalReport(data=data, split=split, methods=methods, config=asdict(cfg), notes=notes)


def _main(argv=None) -> int:
    """``python -m clickdiff_lite.evaluate curves DIR``: write DIR/training_curves.png and print the summary;
    ``python -m clickdiff_lite.evaluate calibration [--data grab]``: print the calibration table."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m clickdiff_lite.evaluate")
    ap.add_argument("what", choices=["curves", "calibration"])
    ap.add_argument("folder", nargs="?", help="curves: the checkpoint folder")
    ap.add_argument("--data", default="synthetic", choices=["synthetic", "grab"])
    ap.add_argument("--split", default="test", choices=["train", "val", "test"])
    ap.add_argument("--simulate", action="store_true", help="calibration: with the simulation displacement")
    a = ap.parse_args(argv)
    if a.what == "calibration":
        print(format_table(calibration_report(a.data, a.split, cfg=EvalConfig(simulate=a.simulate))))
        return 0
    if a.folder is None:
        raise SystemExit("curves needs the checkpoint folder: python -m clickdiff_lite.evaluate curves DIR")
    folder = Path(a.folder)
    cks = {p.stem: p for p in sorted(folder.glob("*.pt"))}
    if not cks:
        raise SystemExit(f"no .pt checkpoints in {folder}")
    print(f"wrote {plot_training_curves(cks, folder / 'training_curves.png', title=f'training loss, {folder.name}')}")
    print(checkpoint_summary(folder))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
