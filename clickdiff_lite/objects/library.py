"""The procedural object library: real-sized, watertight, hand-graspable objects built with trimesh.

Frame of every object: metres, Z up (revolved objects stand on their base), handles and lenses point
along +X / -Y as noted, origin at the area-weighted surface centroid (``mesh.centroid == 0``).

The split mirrors GRAB's unseen-object split: the TEST objects (mugs, wine glass, frying pan, camera,
toothpaste, binoculars: GRAB's six test objects) belong to families that no TRAIN object belongs to.
"""
from __future__ import annotations

import difflib
import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

from ..errors import InputError
from . import _shapes as S

PI = np.pi


# --------------------------------------------------------------------------------------------------
# builders (sizes in metres; comments give the real object they imitate)
# --------------------------------------------------------------------------------------------------
def _box_small():
    return S.box((0.05, 0.05, 0.05))                       # 5 cm cube (GRAB cubesmall is 4 cm)


def _box_medium():
    return S.box((0.08, 0.08, 0.08))                       # 8 cm cube (GRAB cubemedium)


def _box_rect():
    return S.box((0.12, 0.08, 0.04))                       # small parcel / tea box


def _sphere_small():
    return trimesh.creation.icosphere(subdivisions=4, radius=0.025)    # ball, 5 cm


def _sphere_medium():
    return trimesh.creation.icosphere(subdivisions=4, radius=0.04)     # orange-sized, 8 cm


def _cylinder_can():
    return S.refine(trimesh.creation.cylinder(radius=0.033, height=0.122, sections=S.SECTIONS), 0.012)


def _cylinder_thin():
    return S.refine(trimesh.creation.cylinder(radius=0.015, height=0.16, sections=S.SECTIONS), 0.012)


def _torus_large():
    return trimesh.creation.torus(0.04, 0.014, major_sections=72, minor_sections=32)   # 10.8 cm ring


def _torus_small():
    return trimesh.creation.torus(0.022, 0.007, major_sections=64, minor_sections=24)  # 5.8 cm ring


def _tube():
    return S.refine(trimesh.creation.annulus(r_min=0.02, r_max=0.0235, height=0.10, sections=S.SECTIONS), 0.012)


def _bottle(r_body, z_body, r_neck, z_neck_top, r_cap, z_top, r_bottom_fillet):
    """Closed bottle with cap, revolved about Z."""
    shoulder_z = np.linspace(z_body, z_neck_top - 0.008, 12)
    u = (shoulder_z - z_body) / (shoulder_z[-1] - z_body)
    shoulder = np.stack([r_neck + (r_body - r_neck) * (1 + np.cos(PI * u)) / 2, shoulder_z], 1)
    base = S.rounded_polyline([(0, 0), (r_body, 0), (r_body, z_body)], [0, r_bottom_fillet, 0])
    cap = S.rounded_polyline([(r_neck, z_neck_top), (r_cap, z_neck_top), (r_cap, z_top), (0, z_top)],
                             [0, 0, 0.002, 0])
    prof = np.concatenate([base, shoulder[1:], [(r_neck, z_neck_top - 0.008 + 1e-4)], cap])
    return S.revolve(prof)


def _bottle_water():
    return _bottle(0.033, 0.13, 0.013, 0.185, 0.015, 0.205, 0.006)     # 0.5 l water bottle, 20.5 cm


def _bottle_small():
    return _bottle(0.024, 0.075, 0.010, 0.106, 0.012, 0.122, 0.004)    # sauce / medicine bottle


def _bowl():
    R, H, t = 0.07, 0.06, 0.004                              # 14 cm cereal bowl
    th0 = -np.arccos(0.035 / R)
    foot = S.rounded_polyline([(0, 0), (0.035, 0), (0.035, H + H * np.sin(th0))], [0, 0.002, 0])
    outer = S.ellipse_arc((0, H), R, H, th0, 0, 28)
    rim = S.arc((R - t / 2, H), t / 2, 0, PI, 8)
    inner = S.ellipse_arc((0, H), R - t, H - t, 0, -PI / 2, 32)
    return S.revolve(np.concatenate([foot, outer[1:], rim[1:], inner[1:]]))


def _cup():
    r0, r1, H, t, tb = 0.028, 0.040, 0.10, 0.003, 0.005      # paper / plastic cup without handle
    outer = S.rounded_polyline([(0, 0), (r0, 0), (r1, H - t / 2)], [0, 0.005, 0])
    rim = S.arc((r1 - t / 2, H - t / 2), t / 2, 0, PI, 8)
    inner = S.rounded_polyline([(r1 - t, H - t / 2), (r0 - t, tb), (0, tb)], [0, 0.005, 0])
    return S.revolve(np.concatenate([outer, rim[1:], inner[1:]]))


def _cone():
    return S.refine(trimesh.creation.cone(radius=0.035, height=0.09, sections=S.SECTIONS), 0.012)


def _pyramid():
    b, h = 0.04, 0.075                                       # square pyramid, 8 cm base (GRAB pyramids)
    pts = np.array([[-b, -b, 0], [b, -b, 0], [b, b, 0], [-b, b, 0], [0, 0, h]])
    return S.refine(trimesh.convex.convex_hull(pts), 0.012)


def _capsule():
    return trimesh.creation.capsule(height=0.10, radius=0.02, count=[48, 48])     # 14 cm long


def _flashlight():
    prof = S.rounded_polyline(
        [(0, 0), (0.0145, 0), (0.0145, 0.012), (0.0135, 0.014), (0.0135, 0.105), (0.0195, 0.125),
         (0.0195, 0.150), (0, 0.150)],
        [0, 0.003, 0, 0, 0.004, 0.004, 0.002, 0])
    return S.revolve(prof)                                   # 15 cm torch, head up


def _hammer():
    handle_path = np.array([[0, 0, 0.0], [0, 0, 0.235]])
    handle = S.tube(handle_path, [[0.0135, 0.0095], [0.011, 0.008]], plane_normal=(0, 1, 0),
                    caps=(0.010, 0.003), sections=32)
    head = S.rounded_box((0.115, 0.026, 0.028), 0.003)
    head.apply_translation((0.012, 0, 0.236))
    return S.union(handle, head)                             # 25 cm hammer, head along X


def _banana():
    R, half = 0.11, 0.86                                     # arc length ~19 cm, bent in the XZ plane
    a = np.linspace(-PI / 2 - half, -PI / 2 + half, 60)
    path = np.stack([R * np.cos(a), np.zeros_like(a), R * np.sin(a)], 1)
    u = np.array([0, 0.08, 0.25, 0.5, 0.75, 0.88, 0.93, 1.0])
    r = np.array([0.008, 0.013, 0.0175, 0.018, 0.0165, 0.011, 0.005, 0.0045])
    s = np.linspace(0, 1, len(path))
    hw = np.stack([np.interp(s, u, r), np.interp(s, u, r) * 0.92], 1)
    return S.tube(path, hw, plane_normal=(0, 1, 0), caps=(0.01, 0.002), sections=32)


def _knob():
    ball_c, ball_r, neck_r = 0.054, 0.026, 0.009            # door knob on its rosette
    th = -np.arccos(neck_r / ball_r)
    base = S.rounded_polyline([(0, 0), (0.03, 0), (0.03, 0.008), (neck_r, 0.008),
                               (neck_r, ball_c + ball_r * np.sin(th))], [0, 0.003, 0.003, 0.004, 0])
    ball = S.arc((0, ball_c), ball_r, th, PI / 2, 40)
    return S.revolve(np.concatenate([base, ball[1:]]))


def _phone():
    return S.refine(S.rounded_box((0.146, 0.071, 0.008), 0.0035, 0.009), 0.01)   # smartphone


def _mug(R=0.041, H=0.095, t=0.0045, tb=0.007, reach=0.022):
    """Mug with a C-shaped handle along +X whose ends enter the wall (a real loop, union)."""
    outer = S.rounded_polyline([(0, 0), (R, 0), (R, H - t / 2)], [0, 0.004, 0])
    rim = S.arc((R - t / 2, H - t / 2), t / 2, 0, PI, 8)
    inner = S.rounded_polyline([(R - t, H - t / 2), (R - t, tb), (0, tb)], [0, 0.006, 0])
    body = S.revolve(np.concatenate([outer, rim[1:], inner[1:]]))
    z_top, z_bot = H - 0.2 * H, 0.23 * H
    zc, b = (z_top + z_bot) / 2, (z_top - z_bot) / 2
    x_end, x0 = R - t + 0.001, R + 0.008                     # tube ends inside the wall
    phi = np.linspace(PI / 2, -PI / 2, 40)
    loop = np.stack([x0 + reach * np.cos(phi), np.zeros_like(phi), zc + b * np.sin(phi)], 1)
    path = np.concatenate([[[x_end, 0, z_top]], loop, [[x_end, 0, z_bot]]])
    handle = S.tube(path, (0.0045, 0.0065), plane_normal=(0, 1, 0), caps=(0.002, 0.002), sections=24)
    return S.union(body, handle)


def _mug_large():
    return _mug(R=0.046, H=0.11, t=0.005, tb=0.008, reach=0.025)


def _wineglass():
    foot_r, foot_t, stem_r, z_stem = 0.033, 0.004, 0.004, 0.07
    R, c, t, z_rim = 0.04, 0.06, 0.0025, 0.165               # tulip bowl, 16.7 cm glass
    th0 = -np.arccos(stem_r / R)
    zc = z_stem - c * np.sin(th0)                            # outer bowl meets the stem top
    th_rim = np.arcsin((z_rim - zc) / c)
    foot = S.rounded_polyline([(0, 0), (foot_r, 0), (foot_r, foot_t), (stem_r, foot_t),
                               (stem_r, z_stem)], [0, 0.0015, 0.0015, 0.006, 0])
    outer = S.ellipse_arc((0, zc), R, c, th0, th_rim, 40)
    p_out = outer[-1]
    inner = S.ellipse_arc((0, zc), R - t, c - t, th_rim, -PI / 2, 40)
    p_in = inner[0]
    mid = (p_out + p_in) / 2
    rr = np.linalg.norm(p_out - p_in) / 2
    a0 = np.arctan2(*(p_out - mid)[::-1])
    rim = S.arc(mid, rr, a0, a0 + PI, 8)
    return S.revolve(np.concatenate([foot, outer[1:], rim[1:-1], inner]))


def _fryingpan():
    R0, R1, H, t, tb = 0.085, 0.10, 0.04, 0.004, 0.005       # 20 cm pan, 17 cm handle along +X
    body = S.revolve(S.rounded_polyline([(0, 0), (R0, 0), (R1, H), (0, H)], [0, 0.012, 0, 0]))
    slope = (R1 - R0) / H
    cavity = S.revolve(S.rounded_polyline(
        [(0, tb), (R0 - t, tb), (R1 - t + slope * 0.01, H + 0.01), (0, H + 0.01)], [0, 0.01, 0, 0]))
    ang = np.deg2rad(12)
    start = np.array([R0 - 0.02, 0, 0.024])
    end = start + 0.19 * np.array([np.cos(ang), 0, np.sin(ang)])
    path = np.linspace(start, end, 20)
    hw = np.interp(np.linspace(0, 1, 20), [0, 0.25, 0.6, 1], [0.0070, 0.0060, 0.0075, 0.0080])
    ww = np.interp(np.linspace(0, 1, 20), [0, 0.25, 0.6, 1], [0.0110, 0.0095, 0.0130, 0.0150])
    handle = S.tube(path, np.stack([hw, ww], 1), plane_normal=(0, 1, 0), caps=(0.003, 0.012), sections=32)
    pan = S.difference(S.union(body, handle), cavity)
    bead = trimesh.creation.torus(R1 - t / 2, t / 2 + 0.0004, major_sections=96, minor_sections=12)
    bead.apply_translation((0, 0, H))
    return S.union(pan, bead)


def _camera():
    body = S.rounded_box((0.115, 0.042, 0.070), 0.005, 0.008)     # compact system camera, lens along -Y
    lens = S.revolve(S.rounded_polyline(
        [(0, -0.004), (0.026, -0.004), (0.026, 0.010), (0.029, 0.012), (0.029, 0.032), (0.027, 0.035),
         (0, 0.035)], [0, 0, 0.001, 0, 0.002, 0.001, 0]))
    lens.apply_transform(trimesh.transformations.rotation_matrix(PI / 2, (1, 0, 0)))   # +Z -> -Y
    lens.apply_translation((-0.012, -0.021, -0.004))
    grip = S.rounded_box((0.028, 0.016, 0.064), 0.006)
    grip.apply_translation((0.040, -0.024, -0.002))
    button = trimesh.creation.cylinder(radius=0.006, height=0.008, sections=32)
    button.apply_translation((0.040, -0.004, 0.036))
    hump = S.rounded_box((0.034, 0.034, 0.020), 0.005)
    hump.apply_translation((-0.012, 0.0, 0.032))
    return S.union(body, lens, grip, button, hump)


def _toothpaste():
    zs = np.array([0.0, 0.012, 0.05, 0.10, 0.15, 0.170, 0.185])   # 20 cm tube, cap down, crimp up
    a = np.array([0.012, 0.018, 0.019, 0.022, 0.025, 0.026, 0.026])
    b = np.array([0.012, 0.018, 0.017, 0.013, 0.007, 0.0025, 0.0015])
    body = S.tube(np.stack([np.zeros_like(zs), np.zeros_like(zs), zs], 1), np.stack([a, b], 1),
                  plane_normal=(0, 1, 0), caps=(0.003, 0.0008), sections=40, ds=0.004)
    cap = S.revolve(S.rounded_polyline([(0, -0.018), (0.0125, -0.018), (0.0125, 0.004), (0, 0.004)],
                                       [0, 0.002, 0, 0]))
    return S.union(body, cap)


def _binoculars():
    barrel_prof = S.rounded_polyline(
        [(0, 0), (0.024, 0), (0.024, 0.065), (0.017, 0.08), (0.017, 0.095), (0.019, 0.097),
         (0.019, 0.11), (0, 0.11)], [0, 0.003, 0.01, 0.005, 0, 0, 0.003, 0])
    parts = []
    for x in (-0.032, 0.032):
        barrel = S.revolve(barrel_prof)
        barrel.apply_translation((x, 0, 0))
        parts.append(barrel)
    bridge = S.rounded_box((0.040, 0.018, 0.05), 0.004)
    bridge.apply_translation((0, 0, 0.062))
    hinge = trimesh.creation.cylinder(radius=0.009, height=0.075, sections=48)
    hinge.apply_translation((0, 0, 0.0625))
    wheel = trimesh.creation.cylinder(radius=0.010, height=0.018, sections=48)
    wheel.apply_transform(trimesh.transformations.rotation_matrix(PI / 2, (0, 1, 0)))
    wheel.apply_translation((0, 0.006, 0.098))
    return S.union(*parts, bridge, hinge, wheel)


# --------------------------------------------------------------------------------------------------
# the catalogue
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObjectInfo:
    """Metadata of a library object.

    Attributes:
        name, family, split ("train" | "test"), description.
        extents: (3,) bounding-box size (m), volume (m^3), area (m^2), n_faces: of the built mesh.
    """

    name: str
    family: str
    split: str
    description: str
    extents: tuple
    volume: float
    area: float
    n_faces: int


# name: (family, split, builder, description)
_CATALOGUE: dict[str, tuple[str, str, Callable[[], trimesh.Trimesh], str]] = {
    "box_small": ("box", "train", _box_small, "5 cm cube"),
    "box_medium": ("box", "train", _box_medium, "8 cm cube"),
    "box_rect": ("box", "train", _box_rect, "12 x 8 x 4 cm parcel"),
    "sphere_small": ("sphere", "train", _sphere_small, "5 cm ball"),
    "sphere_medium": ("sphere", "train", _sphere_medium, "8 cm ball (orange-sized)"),
    "cylinder_can": ("cylinder", "train", _cylinder_can, "soda can, 6.6 x 12.2 cm"),
    "cylinder_thin": ("cylinder", "train", _cylinder_thin, "3 x 16 cm rod"),
    "torus_large": ("torus", "train", _torus_large, "ring, 10.8 cm across, 2.8 cm thick"),
    "torus_small": ("torus", "train", _torus_small, "ring, 5.8 cm across, 1.4 cm thick"),
    "tube": ("tube", "train", _tube, "open tube, 4.7 x 10 cm, 3.5 mm wall"),
    "bottle_water": ("bottle", "train", _bottle_water, "0.5 l water bottle with cap, 20.5 cm"),
    "bottle_small": ("bottle", "train", _bottle_small, "small bottle with cap, 12 cm"),
    "bowl": ("bowl", "train", _bowl, "14 cm bowl on a foot ring"),
    "cup": ("cup", "train", _cup, "tapered cup without handle, 10 cm"),
    "cone": ("cone", "train", _cone, "cone, 7 cm base, 9 cm tall"),
    "pyramid": ("pyramid", "train", _pyramid, "square pyramid, 8 cm base, 7.5 cm tall"),
    "capsule": ("capsule", "train", _capsule, "capsule, 4 x 14 cm"),
    "flashlight": ("flashlight", "train", _flashlight, "15 cm torch, head up"),
    "hammer": ("hammer", "train", _hammer, "25 cm hammer, head along X"),
    "banana": ("banana", "train", _banana, "bent capsule, 19 cm along the curve"),
    "knob": ("knob", "train", _knob, "door knob on its rosette, 8 cm"),
    "phone": ("phone", "train", _phone, "smartphone slab, 14.6 x 7.1 x 0.8 cm"),
    "mug": ("mug", "test", _mug, "mug 8.2 x 9.5 cm, handle loop along +X"),
    "mug_large": ("mug", "test", _mug_large, "large mug 9.2 x 11 cm, handle loop along +X"),
    "wineglass": ("wineglass", "test", _wineglass, "tulip wine glass, 16.7 cm"),
    "fryingpan": ("fryingpan", "test", _fryingpan, "20 cm frying pan, handle along +X"),
    "camera": ("camera", "test", _camera, "camera body with lens along -Y"),
    "toothpaste": ("toothpaste", "test", _toothpaste, "toothpaste tube with cap, flattened crimp end"),
    "binoculars": ("binoculars", "test", _binoculars, "two barrels with bridge, 11 cm"),
}

#: Library objects for training (their families never appear among the test objects).
TRAIN_OBJECTS: tuple[str, ...] = tuple(n for n, v in _CATALOGUE.items() if v[1] == "train")
#: Unseen test objects, of families absent from TRAIN_OBJECTS (GRAB's six test objects).
TEST_OBJECTS: tuple[str, ...] = tuple(n for n, v in _CATALOGUE.items() if v[1] == "test")
#: Family of every library object.
FAMILIES: dict[str, str] = {n: v[0] for n, v in _CATALOGUE.items()}


def list_objects(split: str | None = None) -> list[str]:
    """Names of the procedural library objects, optionally only those of ``split`` ("train" | "test")."""
    if split is None:
        return list(_CATALOGUE)
    if split not in ("train", "test"):
        raise InputError(f"split must be None, 'train' or 'test', got {split!r}.")
    return list(TRAIN_OBJECTS if split == "train" else TEST_OBJECTS)


def _unknown(name: str) -> InputError:
    close = difflib.get_close_matches(name, list(_CATALOGUE), n=3)
    hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
    return InputError(f"unknown object {name!r}.{hint} Library objects: {', '.join(_CATALOGUE)}. "
                      "A path to a .ply/.obj/.stl/.off/.glb mesh file (in metres) is accepted too.")


def is_library_name(name: str) -> bool:
    return name in _CATALOGUE


@functools.lru_cache(maxsize=None)
def _built(name: str) -> trimesh.Trimesh:
    family, split, builder, _ = _CATALOGUE[name]
    mesh = S.finish(builder(), name)
    mesh.metadata.update({"name": name, "family": family, "split": split, "source": "clickdiff_lite library"})
    return mesh


def build_object(name: str) -> trimesh.Trimesh:
    """A fresh copy of library object ``name`` (built once per process, then copied)."""
    if name not in _CATALOGUE:
        raise _unknown(name)
    mesh = _built(name).copy()
    mesh.metadata.update(_built(name).metadata)
    return mesh


def object_info(name: str) -> ObjectInfo:
    """Metadata of library object ``name``: family, split, description and the built mesh's size."""
    if name not in _CATALOGUE:
        raise _unknown(name)
    family, split, _, desc = _CATALOGUE[name]
    m = _built(name)
    return ObjectInfo(name, family, split, desc, tuple(float(x) for x in m.extents), float(m.volume),
                      float(m.area), int(len(m.faces)))
