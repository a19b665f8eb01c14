"""Articulated two-part procedural objects shaped like ARCTIC's (box, laptop, notebook, phone, scissors, ketchup),
for two-handed training data without ARCTIC (issue 14, item 2).

Every object is two closed (watertight, outward-oriented) parts built with :mod:`._shapes`: a **base** and a
**moving part** that turns about a hinge axis (a point ``p`` and a unit direction ``u``, metres, in the object's
build frame). At articulation angle ``a`` (radians) a moving-part vertex ``v`` goes to ``R(u, a) (v - p) + p``
(``R(u, a)``: the right-handed rotation by ``a`` about ``u``, Rodrigues); base vertices never move. ARCTIC's own
objects follow the same rule with ``p = 0``, ``u = (0, 0, -1)`` (``common/object_tensors.py``; see
:mod:`clickdiff_lite.data.arctic`), so an ARCTIC template is an :class:`ArticulatedMesh` too.

Part labels per vertex follow ARCTIC's ``parts_ids`` (``parts.json + 1``): **1 = the moving part, 2 = the base**.
The two parts are separate bodies with a small gap (1.5 mm) everywhere and never intersect over the object's
angle range (each hinge sits on the edge the moving part turns about; checked in ``tests/test_articulated.py``),
so the union of the two is still a closed surface whose SDF sign is sound.

Frame (the library's convention, :mod:`.library`): metres, Z up, the object at angle ``a`` centred on the
area-weighted surface centroid of its mesh *at that angle* (``centered=True``); the shift is returned so hinge
points can be expressed in the same frame. Angle 0 is the closed state (lid shut, laptop closed, blades together).

API::

    list_articulated(split=None) -> list[str]
    articulated_object(name) -> ArticulatedMesh
    ArticulatedMesh.vertices(angle, centered=True) -> (V, 3)      ArticulatedMesh.mesh(angle) -> trimesh.Trimesh
    ArticulatedMesh.centroid(angle) -> (3,)                        .parts (V,) in {1, 2}, .faces (F, 3)
"""
from __future__ import annotations

import difflib
import functools
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..errors import InputError
from . import _shapes as S

#: Clearance between the two parts (m): they are separate closed bodies.
GAP = 0.0015
#: ARCTIC-style part ids: 1 = the moving (articulated) part, 2 = the base.
MOVING, BASE = 1, 2


def rotation_about(axis, angle: float) -> np.ndarray:
    """(3, 3) right-handed rotation by ``angle`` rad about the unit vector ``axis`` (Rodrigues)."""
    u = np.asarray(axis, dtype=np.float64)
    u = u / np.linalg.norm(u)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def _area_centroid(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted surface centroid (``trimesh.Trimesh.centroid``) of a triangle soup, (3,)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return (tri.mean(1) * area[:, None]).sum(0) / area.sum()


@dataclass
class ArticulatedMesh:
    """A two-part mesh whose moving part turns about a hinge (module docstring).

    Attributes:
        name: object name.  description: what it imitates, with its size.
        base_vertices: (V, 3) float64 vertices at angle 0 in the build frame (metres).
        faces: (F, 3) int64; every face lies in one part.
        parts: (V,) int64, 1 = moving part, 2 = base (ARCTIC's ``parts_ids``).
        hinge_point: (3,) a point on the hinge axis (build frame, m).  hinge_axis: (3,) unit direction.
        angle_range: (lo, hi) radians the object may take (0 = closed).
        split: "train" | "test" of the bimanual synthetic data (test objects are out of domain).
    """

    name: str
    base_vertices: np.ndarray
    faces: np.ndarray
    parts: np.ndarray
    hinge_point: np.ndarray
    hinge_axis: np.ndarray
    angle_range: tuple = (0.0, np.pi / 2)
    description: str = ""
    split: str = "train"
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.base_vertices = np.asarray(self.base_vertices, dtype=np.float64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.parts = np.asarray(self.parts, dtype=np.int64).reshape(-1)
        self.hinge_point = np.asarray(self.hinge_point, dtype=np.float64).reshape(3)
        axis = np.asarray(self.hinge_axis, dtype=np.float64).reshape(3)
        if not np.linalg.norm(axis) > 0:
            raise InputError(f"{self.name}: hinge_axis must be a non-zero 3-vector, got {axis}.")
        self.hinge_axis = axis / np.linalg.norm(axis)
        if self.parts.shape != (len(self.base_vertices),) or not np.isin(self.parts, (MOVING, BASE)).all():
            raise InputError(f"{self.name}: parts must hold one label in {{1, 2}} per vertex "
                             f"({len(self.base_vertices)}), got shape {self.parts.shape}.")

    @property
    def moving(self) -> np.ndarray:
        """(V,) bool, the vertices of the moving part."""
        return self.parts == MOVING

    def check_angle(self, angle) -> float:
        """``angle`` as a float, or an InputError naming the object's range."""
        a = float(angle)
        lo, hi = self.angle_range
        if not (lo - 1e-9 <= a <= hi + 1e-9):
            raise InputError(f"{self.name}: articulation angle {a:.4g} rad is outside its range [{lo:.3g}, {hi:.3g}] "
                             f"rad ({np.degrees(lo):.0f}..{np.degrees(hi):.0f} deg); pass an angle inside it.")
        return a

    def vertices(self, angle: float = 0.0, centered: bool = True, check: bool = True) -> np.ndarray:
        """(V, 3) vertices at articulation ``angle`` (rad): moving part ``R(u, a)(v - p) + p``, base unchanged;
        ``centered``: minus the area-weighted surface centroid at that angle (the object frame)."""
        a = self.check_angle(angle) if check else float(angle)
        v = self.base_vertices.copy()
        m = self.moving
        R = rotation_about(self.hinge_axis, a)
        v[m] = (v[m] - self.hinge_point) @ R.T + self.hinge_point
        return v - _area_centroid(v, self.faces) if centered else v

    def centroid(self, angle: float = 0.0) -> np.ndarray:
        """(3,) area-weighted surface centroid at ``angle`` in the build frame (what ``centered`` subtracts)."""
        return _area_centroid(self.vertices(angle, centered=False), self.faces)

    def mesh(self, angle: float = 0.0, centered: bool = True) -> trimesh.Trimesh:
        """The object at ``angle`` as a ``trimesh.Trimesh`` (vertex order kept); ``metadata`` holds ``name``,
        ``parts`` (V,), ``articulation`` (rad), ``centroid_offset`` (the build-frame centroid subtracted, m) and
        ``hinge_point`` / ``hinge_axis`` in the returned frame."""
        v = self.vertices(angle, centered=False)
        c = _area_centroid(v, self.faces) if centered else np.zeros(3)
        mesh = trimesh.Trimesh(v - c, self.faces, process=False)
        mesh.metadata.update({"name": self.name, "parts": self.parts.copy(), "articulation": float(angle),
                              "centroid_offset": c.tolist(), "hinge_point": (self.hinge_point - c).tolist(),
                              "hinge_axis": self.hinge_axis.tolist(), "source": "clickdiff_lite articulated library",
                              "split": self.split})
        return mesh


# --------------------------------------------------------------------------------------------------
# part builders (metres; z up; each part closed and outward-oriented)
# --------------------------------------------------------------------------------------------------
def _closed(mesh: trimesh.Trimesh, what: str) -> trimesh.Trimesh:
    """``_shapes.finish`` (merge, watertight / winding / volume check) without its centring."""
    c = np.asarray(mesh.centroid, dtype=np.float64)
    out = S.finish(mesh, what)
    out.apply_translation(c - out.centroid)
    return out


def _slab(extents, z0: float, edge: float, corner: float | None = None, y0: float | None = None) -> trimesh.Trimesh:
    """A rounded box of ``extents`` whose bottom is at ``z0`` (and back at ``y0`` if given), centred in x (and y)."""
    m = S.refine(S.rounded_box(extents, edge, corner), 0.012) if edge > 0 else S.box(extents)
    m.apply_translation((0.0, 0.0 if y0 is None else y0 + extents[1] / 2, z0 + extents[2] / 2))
    return m


def _two_part(name, base, moving, hinge_point, hinge_axis, angle_range, description, split) -> ArticulatedMesh:
    base, moving = _closed(base, f"{name} base"), _closed(moving, f"{name} moving part")
    v = np.concatenate([np.asarray(moving.vertices), np.asarray(base.vertices)])
    f = np.concatenate([np.asarray(moving.faces), np.asarray(base.faces) + len(moving.vertices)])
    parts = np.concatenate([np.full(len(moving.vertices), MOVING), np.full(len(base.vertices), BASE)])
    return ArticulatedMesh(name, v, f, parts, hinge_point, hinge_axis, angle_range, description, split)


def _hinged_lid(name, size_xy, h_base, h_lid, angle_range, description, split, edge=0.002, corner=None):
    """Base slab + lid slab on top of it, hinged along the back top edge (axis +x: positive angles lift the
    front). The lid's points stay outside the base for any angle in [0, pi] (it turns behind the hinge line)."""
    X, Y = size_xy
    base = _slab((X, Y, h_base), 0.0, edge, corner, y0=-Y / 2)
    lid = _slab((X, Y, h_lid), h_base + GAP, edge, corner, y0=-Y / 2)
    return _two_part(name, base, lid, (0.0, -Y / 2, h_base + GAP), (1.0, 0.0, 0.0), angle_range, description, split)


def _box_lid():
    return _hinged_lid("box_lid", (0.16, 0.12), 0.07, 0.012, (0.0, 1.9), "cardboard box 16 x 12 x 8.4 cm, lid "
                       "hinged on the back edge (ARCTIC box)", "train", edge=0.0)


def _laptop():
    return _hinged_lid("laptop", (0.32, 0.22), 0.016, 0.006, (0.0, 2.1), "laptop 32 x 22 cm, 1.6 cm base, screen "
                       "hinged on the back edge, opens to 120 deg (ARCTIC laptop)", "train", edge=0.002, corner=0.008)


def _flipphone():
    return _hinged_lid("flipphone", (0.05, 0.095), 0.011, 0.009, (0.0, 2.8), "flip phone 5 x 9.5 cm, top hinged "
                       "on the short back edge, opens to 160 deg (ARCTIC phone)", "test", edge=0.002, corner=0.006)


def _spine_notebook(name, size, h_pages, h_cover, edge_cover, description):
    """Pages block + cover of ``size`` (x, y) m, the spine along y at the left edge x = -X/2; the axis -y lifts the
    cover's free (+x) edge, and at pi it lies flat beside the pages."""
    X, Y = size
    base = _slab((X, Y, h_pages), 0.0, 0.0015)
    cover = _slab((X, Y, h_cover), h_pages + GAP, edge_cover)
    return _two_part(name, base, cover, (-X / 2, 0.0, h_pages + GAP), (0.0, -1.0, 0.0), (0.0, np.pi), description,
                     "train")


def _notebook():
    return _spine_notebook("notebook", (0.148, 0.21), 0.012, 0.003, 0.001,
                           "A5 notebook 14.8 x 21 cm, cover hinged at the spine, opens flat (ARCTIC notebook)")


def _ketchup():
    r_body, r_neck, z_shoulder, z_top, h_cap = 0.03, 0.016, 0.15, 0.175, 0.016
    prof = S.rounded_polyline([(0, 0), (r_body, 0), (r_body, z_shoulder), (r_neck, z_shoulder + 0.012),
                               (r_neck, z_top), (0, z_top)], [0, 0.006, 0.01, 0.004, 0.002, 0])
    body = S.revolve(prof)
    cap = S.refine(trimesh.creation.cylinder(radius=r_neck, height=h_cap, sections=S.SECTIONS), 0.008)
    cap.apply_translation((0, 0, z_top + GAP + h_cap / 2))
    # flip-top cap hinged at its back rim (y = -r_neck); up to 100 deg it stays behind the hinge, off the neck
    return _two_part("ketchup", body, cap, (0.0, -r_neck, z_top + GAP), (1.0, 0.0, 0.0), (0.0, 1.75),
                     "squeeze bottle 6 x 19 cm with a flip-top cap hinged at its rim (ARCTIC ketchup)", "train")


def _scissor_half(sign: float, z0: float, t: float) -> trimesh.Trimesh:
    """One blade + finger ring of a pair of scissors in the layer z0 .. z0 + t; the ring on the side ``sign``."""
    blade = S.box((0.095, 0.014, t), 0.006)
    blade.apply_translation((0.0375, -sign * 0.002, z0 + t / 2))            # from the pivot -1 cm to +8.5 cm
    ring = S.refine(trimesh.creation.annulus(r_min=0.011, r_max=0.017, height=t, sections=48), 0.006)
    ring.apply_translation((-0.07, sign * 0.022, z0 + t / 2))
    arm_dir = np.array([-0.07 + 0.011, sign * 0.022]) / np.linalg.norm([-0.07 + 0.011, sign * 0.022])
    length = float(np.linalg.norm([-0.059, 0.022])) + 0.006
    arm = S.box((length, 0.008, t), 0.006)
    arm.apply_transform(trimesh.transformations.rotation_matrix(np.arctan2(arm_dir[1], arm_dir[0]), (0, 0, 1)))
    arm.apply_translation((arm_dir[0] * length / 2, arm_dir[1] * length / 2, z0 + t / 2))
    return S.union(blade, arm, ring)


def _scissors():
    t = 0.003
    fixed = _scissor_half(-1.0, 0.0, t)
    moving = _scissor_half(+1.0, t + GAP, t)
    # separate layers, so the halves never meet; about -z, positive angles swing the moving ring away from the
    # fixed one (+y) and its blade toward -y: the scissors open
    return _two_part("scissors", fixed, moving, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0),
                     "scissors 17 cm, two blade-and-ring halves turning about the pivot (ARCTIC scissors)", "test")


def _jewel_box():
    return _hinged_lid("jewel_box", (0.09, 0.07), 0.035, 0.01, (0.0, 1.9), "jewellery box 9 x 7 x 4.7 cm, lid "
                       "hinged on the back edge (a small ARCTIC box)", "train", edge=0.002, corner=0.004)


def _pocket_notebook():
    return _spine_notebook("pocket_notebook", (0.074, 0.105), 0.010, 0.002, 0.0008, "A7 pocket notebook 7.4 x "
                           "10.5 cm, cover hinged at the spine, opens flat (a small ARCTIC notebook)")


def _pliers_half(sign: float, z0: float, t: float) -> trimesh.Trimesh:
    """One jaw + handle of a pair of pliers in the layer z0 .. z0 + t; the handle bends to the side ``sign``."""
    jaw = S.box((0.045, 0.016, t), 0.006)
    jaw.apply_translation((0.0175, -sign * 0.003, z0 + t / 2))                # from the pivot -0.5 cm to +4 cm
    direction = np.array([-np.cos(0.12), sign * np.sin(0.12)])
    length = 0.12
    handle = S.box((length, 0.014, t), 0.006)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.arctan2(direction[1], direction[0]),
                                                                   (0, 0, 1)))
    handle.apply_translation((direction[0] * length / 2, direction[1] * length / 2, z0 + t / 2))
    return S.refine(S.union(jaw, handle), 0.006)


def _pliers():
    t = 0.005
    fixed = _pliers_half(-1.0, 0.0, t)
    moving = _pliers_half(+1.0, t + GAP, t)
    # as the scissors: separate layers about a pivot at the origin, axis -z opens the handles
    return _two_part("pliers", fixed, moving, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.6),
                     "pliers 16 cm, two jaw-and-handle halves turning about the pivot (beside ARCTIC's scissors)",
                     "train")


# name: builder (the object's split and description travel with the mesh)
_CATALOGUE = {
    "box_lid": _box_lid,
    "laptop": _laptop,
    "notebook": _notebook,
    "ketchup": _ketchup,
    "jewel_box": _jewel_box,
    "pocket_notebook": _pocket_notebook,
    "pliers": _pliers,
    "flipphone": _flipphone,
    "scissors": _scissors,
}


def list_articulated(split: str | None = None) -> list[str]:
    """Names of the articulated objects, optionally only those of ``split`` ("train" | "test": out of domain)."""
    if split is None:
        return list(_CATALOGUE)
    if split not in ("train", "test"):
        raise InputError(f"split must be None, 'train' or 'test', got {split!r}.")
    return [n for n in _CATALOGUE if _built(n).split == split]


@functools.lru_cache(maxsize=None)
def _built(name: str) -> ArticulatedMesh:
    return _CATALOGUE[name]()


def articulated_object(name: str) -> ArticulatedMesh:
    """The articulated object ``name`` (built once per process; a copy is returned)."""
    if name not in _CATALOGUE:
        close = difflib.get_close_matches(str(name), list(_CATALOGUE), n=3)
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise InputError(f"unknown articulated object {name!r}.{hint} Articulated objects: {', '.join(_CATALOGUE)}.")
    a = _built(name)
    return ArticulatedMesh(a.name, a.base_vertices.copy(), a.faces.copy(), a.parts.copy(), a.hinge_point.copy(),
                           a.hinge_axis.copy(), a.angle_range, a.description, a.split, dict(a.meta))
