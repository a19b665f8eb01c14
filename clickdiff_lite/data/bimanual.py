"""Two-handed samples (paper Sec. 5, the ARCTIC experiments): object points, both hands, per-hand contact maps and
the 10-column SCM, on articulated objects.

The single-hand format (:class:`~clickdiff_lite.data.dataset.GraspSamples`) is left as it is; a bimanual sample is
its own type, :class:`BimanualSamples`, with hand order **right then left** everywhere (design.md, section 5):

==================  ================  ======================================================================
field               shape             meaning
==================  ================  ======================================================================
obj_points          (S, N, 3)         object surface points, metres, object frame (below)
obj_normals         (S, N, 3)         their unit outward normals
obj_parts           (S, N)            part of each point: 1 = the articulated part, 2 = the base (ARCTIC parts_ids)
articulation        (S,)              the object's articulation angle, radians
mano                (S, 2, 61)        right | left MANO parameters, our layout, transl in the object frame
hand_vertices       (S, 2, 778, 3)    each hand through its own side's hand model (``load_hand(side)``)
hand_joints         (S, 2, 21, 3)     16 MANO joints + 5 tips per hand
contact_distance    (S, 2, N)         metres from each object point to the nearest vertex of that hand
contact_heatmap     (S, 2, N)         1 - clip(d / TAU_HEATMAP, 0, 1), per hand
binary              (S, 2, N)         {0,1}, d < TAU_BINARY, per hand (BM)
gaussian            (S, 2, N)         BM smoothed over the sample's points (GM), per hand
scm                 (S, N, 10)        {0,1}: columns 0-4 right thumb..pinky, 5-9 left thumb..pinky; 1 = the point
                                      lies within tau_scm = 5 mm of that finger's fingertip region
object_names        S strings
==================  ================  ======================================================================

**Object frame.** The object's own (canonical) axes with its articulated part at the sample's angle, origin at
the area-weighted surface centroid of the mesh at that angle (:meth:`~clickdiff_lite.objects.articulated.
ArticulatedMesh.vertices` with ``centered=True``). Each hand's parameters are re-expressed in it
(:func:`transform_params`): a rigid motion ``x' = Q x + s`` of a MANO hand is ``global_orient' = Q R``,
``transl' = Q (J0 + transl) + s - J0`` (MANO rotates about its shaped rest wrist joint ``J0(betas)``).

**Points.** ``N`` points are sampled once per object on its template (area-weighted, seeded: ``point_seed``), kept
as (face, barycentric coordinates), and moved with the mesh: at any angle a point stays on the same spot of the same
part. Normals are the posed faces' normals.

:func:`load_bimanual_samples` (called by ``load_samples("arctic" | "synthetic-bimanual", ...)``) computes the fields
once and caches them like the single-hand features (``cache_dir()/features/``).
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np
import torch

from ..constants import BETAS, GLOBAL_ORIENT, N_FINGERS, N_MANO, TRANSL
from ..errors import DataError, InputError
from .dataset import GraspSamples, _BatchSource, _SampleSet

log = logging.getLogger(__name__)

#: Hand order of every bimanual array.
SIDES = ("right", "left")
#: Bump when the computed bimanual features change for the same inputs.
BIMANUAL_FEATURES_VERSION = 1

#: Tensor fields with their trailing shapes (``None`` = N).
BIMANUAL_FIELDS: dict[str, tuple] = {
    "obj_points": (None, 3),
    "obj_normals": (None, 3),
    "obj_parts": (None,),
    "articulation": (),
    "mano": (2, N_MANO),
    "hand_vertices": (2, 778, 3),
    "hand_joints": (2, 21, 3),
    "contact_distance": (2, None),
    "contact_heatmap": (2, None),
    "binary": (2, None),
    "gaussian": (2, None),
    "scm": (None, 2 * N_FINGERS),
}


@dataclass
class BimanualSamples(_SampleSet):
    """``S`` two-handed samples (module docstring); float32 CPU tensors (``obj_parts`` int64). Shape checks,
    ``len``, ``n_points``, ``objects``, ``tensors``, ``subset``, ``of_object`` and ``concat`` work as in
    :class:`~clickdiff_lite.data.dataset.GraspSamples`."""

    _FIELDS = BIMANUAL_FIELDS
    _NO_OBJECT_VERB = "holds"

    obj_points: torch.Tensor
    obj_normals: torch.Tensor
    obj_parts: torch.Tensor
    articulation: torch.Tensor
    mano: torch.Tensor
    hand_vertices: torch.Tensor
    hand_joints: torch.Tensor
    contact_distance: torch.Tensor
    contact_heatmap: torch.Tensor
    binary: torch.Tensor
    gaussian: torch.Tensor
    scm: torch.Tensor
    object_names: list[str]
    split: str = "train"
    source: str = "synthetic-bimanual"
    meta: dict[str, Any] = field(default_factory=dict)

    def one_hand(self, side: str) -> GraspSamples:
        """One hand's view as single-hand :class:`GraspSamples` (its 61 params, its maps, its 5 SCM columns), e.g.
        for an "independent hands" baseline. The left view's parameters belong to ``load_hand("left")``."""
        if side not in SIDES:
            raise InputError(f"side must be 'right' or 'left', got {side!r}.")
        h = SIDES.index(side)
        return GraspSamples(
            obj_points=self.obj_points, obj_normals=self.obj_normals, mano=self.mano[:, h],
            hand_vertices=self.hand_vertices[:, h], hand_joints=self.hand_joints[:, h],
            contact_distance=self.contact_distance[:, h], contact_heatmap=self.contact_heatmap[:, h],
            binary=self.binary[:, h], gaussian=self.gaussian[:, h],
            scm=self.scm[:, :, h * N_FINGERS:(h + 1) * N_FINGERS], object_names=list(self.object_names),
            split=self.split, source=f"{self.source}:{side}", meta={**self.meta, "side": side})

    def touching(self, tau: float | None = None) -> torch.Tensor:
        """(S, 2) bool: whether each hand touches the object (a point with a non-empty SCM column of that hand, or
        with ``tau``: a hand vertex within ``tau`` metres of a point)."""
        if tau is not None:
            return (self.contact_distance < tau).any(-1)
        return self.scm.reshape(len(self), self.n_points, 2, N_FINGERS).amax((1, 3)) > 0


# ------------------------------------------------------------------------------------------- hand frames
def transform_params(params: torch.Tensor, Q: torch.Tensor, shift: torch.Tensor, wrist_rest: torch.Tensor) -> torch.Tensor:
    """MANO parameters of hands moved rigidly by ``x' = Q x + shift``.

    params (B, 61); Q (B, 3, 3) rotations; shift (B, 3) metres; wrist_rest (B, 3) the shaped rest wrist joint
    ``J0(betas)`` (:func:`~clickdiff_lite.data.dataset.wrist_rest_joint`). Returns (B, 61):
    ``global_orient' = Q R``, ``transl' = Q (J0 + transl) + shift - J0``, pose and betas unchanged.
    """
    from ..hand.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    p = params.clone()
    Q = Q.to(p)
    p[:, GLOBAL_ORIENT] = matrix_to_axis_angle(Q @ axis_angle_to_matrix(p[:, GLOBAL_ORIENT]))
    j0 = wrist_rest.to(p)
    p[:, TRANSL] = (Q @ (j0 + p[:, TRANSL])[:, :, None])[:, :, 0] + shift.to(p) - j0
    return p


# ------------------------------------------------------------------------------------------- records
@dataclass
class BimanualRecords:
    """Two-handed frames before featurisation (what a data source hands to :func:`compute_bimanual_features`).

    Attributes:
        source, split: stored with the samples.
        object_names: (S,).  articulation: (S,) radians.
        params: (S, 2, 61) right | left MANO parameters in each sample's object frame (module docstring).
        shape: ``name -> ArticulatedMesh`` (:mod:`clickdiff_lite.objects.articulated`); ``shape(name).vertices(a)``
            gives the object frame of a sample at angle ``a``.
        data_key: changes whenever the data changes.  meta: extra facts (frame names, per-sample ids).
    """

    source: str
    split: str
    object_names: list
    articulation: np.ndarray
    params: np.ndarray
    shape: Callable[[str], Any]
    data_key: str
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.object_names)


def surface_barycentric(mesh_faces: np.ndarray, vertices: np.ndarray, n: int, seed: int):
    """``n`` area-weighted surface points of a mesh as (face (n,), barycentric (n, 3)), seeded
    (:func:`clickdiff_lite.objects.sample_points` with ``return_faces``)."""
    import trimesh

    from ..objects import sample_points

    mesh = trimesh.Trimesh(vertices, mesh_faces, process=False)
    pts, _, face = sample_points(mesh, n, seed=seed, return_faces=True)
    tri = vertices[mesh_faces[face]]                                   # (n, 3, 3)
    T = np.stack([tri[:, 0] - tri[:, 2], tri[:, 1] - tri[:, 2]], -1)   # (n, 3, 2)
    rhs = pts.astype(np.float64) - tri[:, 2]
    # least squares in the triangle's plane (exact for a point on it): p - c = a (A - C) + b (B - C)
    TtT = np.einsum("nij,nik->njk", T, T)
    Ttb = np.einsum("nij,ni->nj", T, rhs)
    ab = np.linalg.solve(TtT, Ttb[..., None])[..., 0]
    bary = np.concatenate([ab, 1 - ab.sum(1, keepdims=True)], 1)
    return face.astype(np.int64), bary


def posed_points(vertices: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray):
    """Points (n, 3) and unit face normals (n, 3) of (face, barycentric) samples on a posed mesh ``vertices``."""
    tri = vertices[faces[face]]
    p = np.einsum("nk,nkd->nd", bary, tri)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return p, nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-18)


def compute_bimanual_features(records: BimanualRecords, hands, config, *, progress: bool | None = None,
                              chunk: int = 32) -> dict:
    """The arrays of :class:`BimanualSamples` (numpy, compact: SCM as 10-bit masks) for ``records``.

    ``hands`` = (right, left) :class:`~clickdiff_lite.hand.HandModel`; ``config`` a
    :class:`~clickdiff_lite.data.features.FeatureConfig` (N, thresholds, point seed).
    """
    from tqdm.auto import tqdm

    from ..contact import binary_map, contact_distance, gaussian_map, semantic_contact_map
    from ..objects import check_object_size

    S, N = len(records), config.n_points
    if S == 0:
        raise DataError(f"no {records.source} frames in split '{records.split}'.")
    right, left = hands
    if getattr(right, "side", "right") != "right" or getattr(left, "side", "left") != "left":
        raise InputError(f"hands must be (right, left) hand models, got sides {getattr(right, 'side', '?')}, "
                         f"{getattr(left, 'side', '?')}; load them with load_hand('right'), load_hand('left').")
    objects = list(dict.fromkeys(records.object_names))
    index = np.array([objects.index(n) for n in records.object_names], dtype=np.int64)
    params = torch.as_tensor(np.asarray(records.params, np.float32))
    if tuple(params.shape) != (S, 2, N_MANO):
        raise InputError(f"records.params must be (S, 2, 61) = ({S}, 2, 61), got {tuple(params.shape)}.")
    out = {"points": np.zeros((S, N, 3), np.float32), "normals": np.zeros((S, N, 3), np.float32),
           "parts": np.zeros((S, N), np.int64), "verts": np.zeros((S, 2, 778, 3), np.float32),
           "joints": np.zeros((S, 2, 21, 3), np.float32), "dist": np.zeros((S, 2, N), np.float32),
           "gm": np.zeros((S, 2, N), np.float32), "scm_bits": np.zeros((S, N), np.uint16)}
    bits = torch.tensor([1 << f for f in range(2 * N_FINGERS)], dtype=torch.int32)
    bar = tqdm(total=S, desc=f"{records.source} {records.split} features (N={N})", unit="sample",
               disable=None if progress is None else not progress)
    with torch.no_grad():
        for o, name in enumerate(objects):
            shape = records.shape(name)
            face, bary = surface_barycentric(shape.faces, shape.vertices(0.0, check=False), N, config.point_seed)
            part = shape.parts[shape.faces[face, 0]]
            rows = np.nonzero(index == o)[0]
            for r in rows:
                v = shape.vertices(float(records.articulation[r]), check=False)
                p, nrm = posed_points(v, shape.faces, face, bary)
                out["points"][r], out["normals"][r], out["parts"][r] = p, nrm, part
            check_object_size(out["points"][rows[0]], f"{records.source} object {name!r}")
            for c0 in range(0, len(rows), chunk):
                r = rows[c0:c0 + chunk]
                pts = torch.from_numpy(out["points"][r])
                scm = []
                for h, hand in enumerate((right, left)):
                    ho = hand(params[r, h].to(hand.device))
                    vv, jj = ho.vertices.float().cpu(), ho.joints.float().cpu()
                    d = contact_distance(pts, vv)
                    out["verts"][r, h], out["joints"][r, h], out["dist"][r, h] = vv.numpy(), jj.numpy(), d.numpy()
                    out["gm"][r, h] = gaussian_map(pts, binary_map(d, config.tau_binary), config.sigma_gaussian).numpy()
                    scm.append(semantic_contact_map(pts, vv, torch.as_tensor(np.asarray(hand.scm_labels)),
                                                    tau=config.tau_scm))
                scm = torch.cat(scm, -1)  # (b, N, 10): right thumb..pinky | left thumb..pinky
                out["scm_bits"][r] = (scm.to(torch.int32) * bits).sum(-1).numpy().astype(np.uint16)
                bar.update(len(r))
    bar.close()
    out.update(objects=np.asarray(objects, dtype=str), obj_index=index, mano=params.numpy(),
               articulation=np.asarray(records.articulation, np.float32))
    return out


def expand_bimanual(arrays: dict, config, *, split: str, source: str, meta: dict | None = None) -> BimanualSamples:
    """:class:`BimanualSamples` from the arrays of :func:`compute_bimanual_features`."""
    from ..contact import binary_map, contact_heatmap

    d = torch.as_tensor(arrays["dist"])
    b = torch.as_tensor(arrays["scm_bits"].astype(np.int32))[..., None]
    scm = ((b & torch.tensor([1 << f for f in range(2 * N_FINGERS)], dtype=torch.int32)) > 0).float()
    names = [str(x) for x in arrays["objects"]]
    return BimanualSamples(
        obj_points=torch.as_tensor(arrays["points"]), obj_normals=torch.as_tensor(arrays["normals"]),
        obj_parts=torch.as_tensor(arrays["parts"]), articulation=torch.as_tensor(arrays["articulation"]),
        mano=torch.as_tensor(arrays["mano"]).float(), hand_vertices=torch.as_tensor(arrays["verts"]),
        hand_joints=torch.as_tensor(arrays["joints"]), contact_distance=d,
        contact_heatmap=contact_heatmap(d, config.tau_heatmap).float(), binary=binary_map(d, config.tau_binary).float(),
        gaussian=torch.as_tensor(arrays["gm"]), scm=scm,
        object_names=[names[i] for i in np.asarray(arrays["obj_index"]).tolist()], split=split, source=source,
        meta=dict(meta or {}))


# ------------------------------------------------------------------------------------------- entry
#: The bimanual data sources of ``load_samples``.
BIMANUAL_SOURCES = ("arctic", "synthetic-bimanual")


def bimanual_records(source: str, split: str, root=None, **kwargs) -> BimanualRecords:
    """The records of a bimanual source: ARCTIC raw sequences or the bundled synthetic two-handed grasps."""
    if source == "arctic":
        from .arctic import arctic_records

        return arctic_records(split, root, **kwargs)
    if source == "synthetic-bimanual":
        from .synthetic_bimanual import synthetic_bimanual_records

        return synthetic_bimanual_records(split, root, **kwargs)
    raise InputError(f"bimanual source must be one of {BIMANUAL_SOURCES}, got {source!r}.")


def load_bimanual_samples(source: str, split: str = "train", n_points: int = 600, root=None, *, hands=None,
                          config=None, progress: bool | None = None, cache: bool = True, **kwargs) -> BimanualSamples:
    """Two-handed samples of ``source`` ("arctic" | "synthetic-bimanual"), computed once and cached.

    ``hands``: (right, left) hand models (default ``load_hand("right"), load_hand("left")``); ``config`` a
    ``FeatureConfig``; ``kwargs`` go to the source's records (ARCTIC: ``selection``, ``subjects``).
    ARCTIC's paper setting is N = 600 object points.
    """
    from dataclasses import replace

    from .features import SPLITS, FeatureConfig, _cache_file, _cached_arrays, hand_key

    if split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {split!r}.")
    config = replace(config or FeatureConfig(), n_points=n_points) if n_points is not None else (config or FeatureConfig())
    if hands is None:
        from ..hand import load_hand

        hands = (load_hand("right"), load_hand("left"))
    records = bimanual_records(source, split, root, **kwargs)
    path = _cache_file(source, split, config.n_points,
                       {"v": BIMANUAL_FEATURES_VERSION, "source": source, "split": split, "config": asdict(config),
                        "data": records.data_key, "hands": [hand_key(h) for h in hands]})
    meta = {**records.meta, "source": source, "split": split, "n_points": config.n_points, "config": asdict(config),
            "hand_is_standin": bool(all(getattr(h, "is_standin", True) for h in hands)), "cache_path": str(path),
            "hand_order": list(SIDES)}
    arrays = _cached_arrays(path, lambda: compute_bimanual_features(records, hands, config, progress=progress),
                            cache=cache, logger=log, label="bimanual features", what=(source, split, config.n_points),
                            log_read=False)
    return expand_bimanual(arrays, config, split=split, source=source, meta=meta)


class BimanualBatchSource(_BatchSource):
    """Batches of :class:`BimanualSamples` for :func:`clickdiff_lite.train.train` (the bimanual modules of
    :mod:`clickdiff_lite.models.bimanual`), with the z-rotation augmentation of the one-hand source
    (:func:`~clickdiff_lite.data.dataset.rotate_grasp_z`): the object and *both* hands rotate by one angle per sample
    about the object frame's vertical axis, each hand about its own shaped rest wrist, so maps and SCM stay valid.

    ``hands`` = (right, left) hand models (needed for augmentation). ``fields`` limits the tensors of a batch
    (default: all of :data:`BIMANUAL_FIELDS`); ``mano`` (B, 2, 61), ``hand_vertices`` (B, 2, 778, 3),
    ``contact_heatmap`` (B, 2, N), ``scm`` (B, N, 10), as in the samples.
    """

    def __init__(self, samples: BimanualSamples, *, augment: bool = True, hands=None, fields: list[str] | None = None):
        from .dataset import wrist_rest_joint

        if augment and hands is None:
            raise InputError("augment=True needs the (right, left) hand models (hands=(load_hand('right'), "
                             "load_hand('left'))) to rotate both hands' MANO parameters.")
        self._init_fields(samples, augment, fields, BIMANUAL_FIELDS, "bimanual sample")
        if hands is not None:
            with torch.no_grad():  # (S, 2, 3): each hand's rest wrist J0(betas) through its own side's model
                self._wrist = torch.stack([wrist_rest_joint(h, samples.mano[:, i, BETAS])
                                           for i, h in enumerate(hands)], 1)

    def _rotate(self, b, angle, indices):
        from .dataset import rotate_grasp_z

        obj = {k: b[k] for k in ("obj_points", "obj_normals") if k in b}
        hand_keys = [k for k in ("mano", "hand_vertices", "hand_joints") if k in b]
        rotated = [rotate_grasp_z({**(obj if h == 0 else {}), **{k: b[k][:, h] for k in hand_keys}}, angle,
                                  self._wrist[indices, h]) for h in range(2)]  # one angle, each hand's wrist
        b.update({k: rotated[0][k] for k in obj})
        b.update({k: torch.stack([r[k] for r in rotated], 1) for k in hand_keys})
        return b


def wrist_rest(hand, betas) -> torch.Tensor:
    """(B, 3) shaped rest wrist joint of ``hand`` for ``betas`` (B, 10) (:func:`dataset.wrist_rest_joint`)."""
    from .dataset import wrist_rest_joint

    return wrist_rest_joint(hand, torch.as_tensor(np.asarray(betas), dtype=torch.float32).reshape(-1, 10))


__all__ = ["BimanualSamples", "BimanualRecords", "BIMANUAL_FIELDS", "BIMANUAL_SOURCES", "SIDES", "transform_params",
           "compute_bimanual_features", "expand_bimanual", "load_bimanual_samples", "bimanual_records",
           "surface_barycentric", "posed_points", "wrist_rest", "BimanualBatchSource"]
