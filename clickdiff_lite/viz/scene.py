"""A meshcat scene kept as the exact command bytes meshcat's viewer accepts.

A :class:`Scene` records meshcat's own command classes (``SetObject``, ``SetTransform``, ``SetProperty``,
``Delete``) as ``umsgpack.packb(cmd.lower())``. The same bytes then drive

* a live ``meshcat.Visualizer`` (:meth:`Scene.send`),
* a static, offline HTML page with meshcat's bundled viewer inlined (:meth:`Scene.to_html`; no CDN),
* the click widget (:mod:`clickdiff_lite.viz.widget`), which replays them in every view.

Coordinate convention (the same in the HTML, the widget and the PNG figures of :mod:`.figures`):
object-frame metres are drawn as they are, with the object frame's **+Z up** (meshcat is Z-up, so no
rotation is applied anywhere), and the default camera looks at the scene's ``target`` (default the object's
centroid, the origin) from the direction given by ``view = (elevation, azimuth)`` in degrees, matplotlib's
convention (azimuth in the XY plane from +X, elevation from the XY plane towards +Z). Meshcat's orbit controls
always turn about meshcat's world origin, so a target other than the origin is brought there by translating the
scene's root by ``-target`` (:meth:`Scene.frame`); everything under the root keeps object-frame coordinates.

Everything the scene draws lives under one root path (default ``/clickdiff``); viewer settings
(camera, background, grid) live at meshcat's own paths.

Scene bookkeeping: a new command supersedes the earlier ones it overrides (``set_object`` / ``set_transform``
on the same path, ``set_property`` with the same path and key, ``delete`` of the path or an ancestor), which are
dropped from :attr:`Scene.commands`. Each command has an increasing id, so a viewer that has applied every
command up to id ``k`` is brought up to date by applying the listed commands with id > ``k`` in order.
"""
from __future__ import annotations

import base64
import math
import uuid
from dataclasses import dataclass
from pathlib import Path

import warnings

import numpy as np
import umsgpack

with warnings.catch_warnings():  # meshcat's package import pulls in its ZMQ server (pyzmq deprecation notice)
    warnings.simplefilter("ignore", DeprecationWarning)
    from meshcat import geometry as g
    from meshcat.commands import Delete, SetObject, SetProperty, SetTransform
    from meshcat.path import Path as MPath

from .._io import atomic_write_text
from ..errors import InputError, check_shape
from . import colors as C

#: Default view (elevation, azimuth) in degrees, shared by the HTML camera and the first PNG view.
DEFAULT_VIEW = (25.0, -60.0)
#: Vertical field of view of the default camera, degrees.
DEFAULT_FOV = 40.0
#: Meshcat's path of the default camera object (its frame is three.js world: Y-up).
CAMERA_PATH = "/Cameras/default/rotated/<object>"
#: Default margin of :func:`fit_distance`; :data:`FRAME_MARGIN` is the tighter one :meth:`Scene.frame` uses.
FIT_MARGIN = 1.25
FRAME_MARGIN = 1.1


def _mpath(path: str) -> MPath:
    return MPath().append(path)


def camera_position(view=DEFAULT_VIEW, distance: float = 0.3) -> np.ndarray:
    """Camera position (3,) in the object frame (Z-up, metres) for ``view = (elev, azim)`` degrees."""
    elev, azim = (math.radians(float(a)) for a in view)
    return distance * np.array([math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim),
                                math.sin(elev)], dtype=np.float64)


def object_to_three(p) -> np.ndarray:
    """Object/meshcat frame (Z-up) -> three.js world frame (Y-up), the frame of meshcat's camera
    properties: meshcat's scene is rotated by -90 degrees about X, so (x, y, z) -> (x, z, -y)."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], -1)


def fit_distance(radius: float, fov: float = DEFAULT_FOV, margin: float = FIT_MARGIN) -> float:
    """Camera distance (m) at which a sphere of ``radius`` (m) around the target fills the view: ``margin *
    radius / sin(fov / 2)`` (``fov`` in degrees; ``margin`` 1 = the sphere touches the view's edges)."""
    return margin * max(float(radius), 1e-3) / math.sin(math.radians(fov) / 2)


def bounding_sphere(points) -> tuple[np.ndarray, float]:
    """A sphere holding every point: ``points`` (N, 3) m -> (centre (3,) m, radius m).

    The centre is the middle of the axis-aligned bounding box and the radius the largest distance from it: not the
    smallest enclosing sphere, but exact for boxes and spheres and close for compact objects (a mug's handle moves
    the centre towards it, unlike the centroid)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise InputError(f"bounding_sphere needs finite points (N, 3), N >= 1, got {p.shape} "
                         f"({'non-finite values' if len(p) else 'no points'}).")
    c = 0.5 * (p.min(0) + p.max(0))
    return c, float(np.linalg.norm(p - c, axis=1).max())


def frame_sphere(center, radius: float, view=DEFAULT_VIEW, fov: float = DEFAULT_FOV, aspect: float = 1.0,
                 margin: float = FRAME_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target that frame a sphere; pure (no scene).

    Args:
        center: (3,) m, the sphere's centre in the object frame (Z-up).
        radius: m.
        view: (elevation, azimuth) degrees of the camera seen from the centre (matplotlib's convention).
        fov: the camera's vertical field of view, degrees.
        aspect: width / height of the view; below 1 the horizontal field of view is the narrower one and decides.
        margin: >= 1; the distance is ``margin`` times the one at which the sphere touches the view's edges.

    Returns:
        (position (3,), target (3,)), metres in the object frame: ``target = center`` and ``position = center +
        d * u(view)`` with ``u`` the unit vector of :func:`camera_position` and ``d = margin * radius /
        sin(half)``, ``half`` the smaller of the vertical and horizontal half fields of view. ``d`` is
        proportional to ``radius``; the sphere's outline subtends ``asin(sin(half) / margin)`` from the camera.
    """
    c = np.asarray(center, dtype=np.float64).reshape(3)
    v_half = math.radians(float(fov)) / 2
    half = min(v_half, math.atan(float(aspect) * math.tan(v_half)))
    d = fit_distance(radius, math.degrees(2 * half), margin)
    return c + camera_position(view, d), c


def display_mesh(vertices, faces, max_edge: float = 0.004, max_faces: int = 60000, near=None,
                 margin: float = 0.01):
    """Refine a mesh for display until no edge is longer than ``max_edge`` (m) or it would exceed ``max_faces``,
    so that per-vertex colours (a painted SCM, a heatmap) stay where they belong: a 1 cm click paints a 1 cm
    patch, not a stripe down the long thin side triangles of a procedural mesh.

    Conforming edge bisection: each round splits every edge longer than ``max_edge`` at its midpoint (the
    longest first when the face budget would be exceeded) and re-triangulates each face by how many of its
    edges were split (1 -> 2 triangles, 2 -> 3, 3 -> 4), keeping the winding. Short edges are never split, so
    a long thin triangle becomes a strip of small ones (growth linear in its length, not quadratic as with
    uniform subdivision). The surface is unchanged (new vertices lie on old edges).

    ``near`` (M, 3): refine only where it matters, the edges that pass within ``margin`` (m) of one of these
    points (e.g. the painted points of an SCM), so that a small face budget goes to the patches.

    Returns (vertices (V, 3) float32, faces (F, 3) int64); the first ``len(vertices)`` vertices are the input's.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    near_tree = None
    if near is not None:
        from scipy.spatial import cKDTree

        near = np.asarray(near, dtype=np.float64).reshape(-1, 3)
        if len(near) == 0:
            return v.astype(np.float32), f
        near_tree = cKDTree(near)
    for _ in range(12):
        pairs = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 3, 2), axis=-1).reshape(-1, 2)
        edges, face_edge = np.unique(pairs, axis=0, return_inverse=True)
        face_edge = face_edge.reshape(-1, 3)
        length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
        long_ = np.flatnonzero(length > max_edge)
        if near_tree is not None and len(long_):
            # the ball around an edge's midpoint with radius length/2 + margin holds every point near the edge
            mids = 0.5 * (v[edges[long_, 0]] + v[edges[long_, 1]])
            hit = near_tree.query(mids, k=1, distance_upper_bound=float(length.max()) / 2 + margin)[0]
            long_ = long_[hit <= length[long_] / 2 + margin]
        budget = (max_faces - len(f)) // 2  # each split edge adds about two faces (one per side)
        if len(long_) == 0 or budget <= 0:
            break
        if len(long_) > budget:
            long_ = long_[np.argsort(-length[long_], kind="stable")[:budget]]
        mid = np.full(len(edges), -1, dtype=np.int64)
        mid[long_] = len(v) + np.arange(len(long_))
        v = np.concatenate([v, 0.5 * (v[edges[long_, 0]] + v[edges[long_, 1]])])
        m = mid[face_edge]  # (F, 3): midpoint of edge j = (f[:, j], f[:, j+1]), or -1
        s = m >= 0
        n = s.sum(1)
        out = [f[n == 0]]
        # one split edge: roll it to position 0, then (v0, m0, v2), (m0, v1, v2)
        k = np.flatnonzero(n == 1)
        if len(k):
            r = np.argmax(s[k], 1)
            g_, mm = _roll(f[k], r), _roll(m[k], r)
            out += [np.stack([g_[:, 0], mm[:, 0], g_[:, 2]], 1), np.stack([mm[:, 0], g_[:, 1], g_[:, 2]], 1)]
        # two split edges: roll the unsplit one to position 2; corner (m0, v1, m1), then the quad
        # (v0, m0, m1, v2) cut along its shorter diagonal
        k = np.flatnonzero(n == 2)
        if len(k):
            r = (np.argmin(s[k], 1) + 1) % 3
            g_, mm = _roll(f[k], r), _roll(m[k], r)
            v0, v1, v2, m0, m1 = g_[:, 0], g_[:, 1], g_[:, 2], mm[:, 0], mm[:, 1]
            a = np.linalg.norm(v[v0] - v[m1], axis=1) <= np.linalg.norm(v[m0] - v[v2], axis=1)
            out.append(np.stack([m0, v1, m1], 1))
            out.append(np.where(a[:, None], np.stack([v0, m0, m1], 1), np.stack([v0, m0, v2], 1)))
            out.append(np.where(a[:, None], np.stack([v0, m1, v2], 1), np.stack([m0, m1, v2], 1)))
        # three: the midpoint triangle and three corners
        k = np.flatnonzero(n == 3)
        if len(k):
            g_, mm = f[k], m[k]
            out += [np.stack([g_[:, 0], mm[:, 0], mm[:, 2]], 1), np.stack([mm[:, 0], g_[:, 1], mm[:, 1]], 1),
                    np.stack([mm[:, 2], mm[:, 1], g_[:, 2]], 1), mm.copy()]
        f = np.concatenate(out)
    return v.astype(np.float32), f.astype(np.int64)


def _roll(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rows of ``a`` (K, 3) cyclically rolled left by ``r`` (K,): row i becomes a[i, (j + r_i) % 3]."""
    idx = (np.arange(3)[None] + r[:, None]) % 3
    return np.take_along_axis(a, idx, 1)


class _PlacedSphere(g.Sphere):
    """A sphere geometry whose object matrix moves it to ``center``: meshcat writes ``intrinsic_transform()``
    flattened row by row into the object's ``matrix``, which three.js reads column by column, hence the transpose."""

    def __init__(self, radius: float, center):
        super().__init__(radius)
        self.center = np.asarray(center, dtype=np.float64).reshape(3)

    def intrinsic_transform(self):
        m = np.eye(4)
        m[:3, 3] = self.center
        return m.T


@dataclass
class _Entry:
    id: int
    type: str
    path: str
    key: str | None
    data: bytes


def _under(path: str, prefix: str) -> bool:
    return path == prefix or path.startswith(prefix.rstrip("/") + "/")


class Scene:
    """Meshcat commands as msgpack bytes; see the module docstring for paths, frames and bookkeeping.

    Helpers take names relative to ``root`` ("object", "hands/0", "clicks/3"); a name starting with "/" is
    an absolute meshcat path. Colours: RGB in [0, 1], '#rrggbb', 0xRRGGBB or a finger id/name.
    """

    def __init__(self, root: str = "clickdiff", view=DEFAULT_VIEW, radius: float = 0.08,
                 background: bool = False, grid: bool = False):
        self.root = "/" + root.strip("/")
        self.uid = uuid.uuid4().hex
        self._live: dict[int, _Entry] = {}  # id -> entry, in id order
        self._by_path: dict[str, set[int]] = {}  # path -> ids of its live entries (so add() is O(1) per command)
        self._next_id = 0
        self.view = tuple(view)
        self.radius = float(radius)
        #: (3,) m, object frame: the point the camera looks at and orbits (see :meth:`frame`)
        self.target = np.zeros(3)
        #: the margin of the camera distance (:func:`fit_distance`)
        self.margin = FIT_MARGIN
        self.set_property("/Grid", "visible", bool(grid))
        self.set_property("/Axes", "visible", False)
        # meshcat's gradient background is a 1x2 RGB texture that some WebGL back ends (SwiftShader) draw
        # black; by default it is hidden and the page behind the transparent canvas shows (white).
        self.set_property("/Background", "visible", bool(background))
        self.set_camera(view, radius=radius)

    # ------------------------------------------------------------------ raw commands
    def path(self, name: str) -> str:
        """Absolute meshcat path of ``name`` (relative to the root unless it starts with '/')."""
        if name.startswith("/"):
            return name
        return self.root + ("/" + name.strip("/") if name.strip("/") else "")

    def add(self, cmd) -> int:
        """Record one meshcat command object; returns its id. Earlier commands it overrides are dropped."""
        low = cmd.lower()
        typ, path = low["type"], low["path"]
        key = low.get("property")
        data = umsgpack.packb(low)
        if typ == "delete":
            paths = [p for p in self._by_path if _under(p, path)]
            drop = lambda e: True  # noqa: E731
        elif typ == "set_object":
            paths = [path, path + "/<object>"]
            drop = lambda e: (e.type == "set_object" and e.path == path) or (  # noqa: E731
                e.type == "set_property" and e.path == path + "/<object>")
        elif typ == "set_transform":
            paths = [path]
            drop = lambda e: e.type == "set_transform" and e.path == path  # noqa: E731
        elif typ == "set_property":
            paths = [path]
            drop = lambda e: e.type == "set_property" and e.path == path and e.key == key  # noqa: E731
        else:
            raise InputError(f"Scene.add takes SetObject/SetTransform/SetProperty/Delete, got {typ!r}.")
        for p in paths:
            ids = self._by_path.get(p)
            for i in [i for i in ids or () if drop(self._live[i])]:
                del self._live[i]
                ids.discard(i)
            if ids is not None and not ids:
                del self._by_path[p]
        e = _Entry(self._next_id, typ, path, key, data)
        self._live[e.id] = e
        self._by_path.setdefault(path, set()).add(e.id)
        self._next_id += 1
        return self._next_id - 1

    @property
    def _entries(self) -> list[_Entry]:
        """The live entries, oldest first."""
        return list(self._live.values())

    def set_object(self, name: str, obj, material=None) -> int:
        """``SetObject`` of a meshcat Object, or a Geometry with an optional Material, at ``name``."""
        return self.add(SetObject(obj, material, _mpath(self.path(name))))

    def set_transform(self, name: str, matrix) -> int:
        """``SetTransform`` with a 4x4 homogeneous matrix (object frame, metres)."""
        m = np.asarray(matrix, dtype=np.float64)
        check_shape("matrix", m, (4, 4))
        return self.add(SetTransform(m, _mpath(self.path(name))))

    def set_property(self, name: str, key: str, value) -> int:
        """``SetProperty`` (e.g. "visible", "position", "opacity" on a material-less node)."""
        return self.add(SetProperty(key, value, _mpath(self.path(name))))

    def delete(self, name: str) -> int:
        """``Delete`` the node at ``name`` and everything below it."""
        return self.add(Delete(_mpath(self.path(name))))

    def set_visible(self, name: str, visible: bool) -> int:
        return self.set_property(name, "visible", bool(visible))

    # ------------------------------------------------------------------ what the viewers read
    @property
    def commands(self) -> list[bytes]:
        """The current commands, oldest first, each ``umsgpack.packb(cmd.lower())``."""
        return [e.data for e in self._live.values()]

    @property
    def ids(self) -> list[int]:
        """Increasing id of each entry of :attr:`commands`."""
        return list(self._live)

    def paths(self, type: str | None = None) -> list[str]:
        return [e.path for e in self._entries if type is None or e.type == type]

    def decoded(self) -> list[dict]:
        """The commands decoded with umsgpack (for tests and debugging)."""
        return [umsgpack.unpackb(b) for b in self.commands]

    def __len__(self) -> int:
        return len(self._live)

    def __repr__(self) -> str:
        n = sum(len(e.data) for e in self._entries)
        return f"<Scene {self.root}: {len(self)} commands, {n / 1024:.0f} KiB>"

    # ------------------------------------------------------------------ camera and helpers
    def set_camera(self, view=None, radius: float | None = None, fov: float = DEFAULT_FOV,
                   distance: float | None = None) -> None:
        """Point meshcat's default camera at :attr:`target` (the origin unless :meth:`frame` moved it) from
        ``view = (elev, azim)`` (degrees).

        ``distance`` (m) defaults to the distance at which a sphere of ``radius`` fills the view
        (:func:`fit_distance` with :attr:`margin`).
        """
        if view is not None:
            self.view = tuple(view)
        if radius is not None:
            self.radius = float(radius)
        d = distance if distance is not None else fit_distance(self.radius, fov, self.margin)
        pos = object_to_three(camera_position(self.view, d))
        self.set_property(CAMERA_PATH, "fov", float(fov))
        self.set_property(CAMERA_PATH, "near", float(max(d / 100, 1e-3)))
        self.set_property(CAMERA_PATH, "far", float(d * 50))
        self.set_property(CAMERA_PATH, "position", [float(x) for x in pos])

    def frame(self, center, radius: float, view=None, fov: float = DEFAULT_FOV, margin: float = FRAME_MARGIN) -> None:
        """Aim the camera at a sphere (``center`` (3,) m in the object frame, ``radius`` m) and fill the view with
        it (:func:`frame_sphere`; e.g. an object's :func:`bounding_sphere`).

        Meshcat's orbit controls look at and turn about meshcat's world origin (even when ``/Cameras/default`` is
        moved), so the target is brought there: the scene's root gets the transform "translate by ``-center``".
        Coordinates under the root (meshes, markers, hands) stay object-frame metres, and the click widget's picked
        points come back in the object frame. Sets :attr:`target`, :attr:`radius`, :attr:`margin`.
        """
        c = np.asarray(center, dtype=np.float64).reshape(3)
        if not np.isfinite(c).all() or not (np.isfinite(radius) and radius > 0):
            raise InputError(f"frame needs a finite centre (3,) m and a radius > 0 m, got {c.tolist()}, {radius}.")
        if view is not None:
            self.view = tuple(view)
        pos, target = frame_sphere(c, radius, self.view, fov, margin=margin)
        self.target = target
        self.margin = float(margin)
        m = np.eye(4)
        m[:3, 3] = -target
        self.set_transform(self.root, m)
        self.set_camera(radius=float(radius), fov=fov, distance=float(np.linalg.norm(pos - target)))

    def add_mesh(self, name: str, vertices, faces, color=C.OBJECT_RGB, vertex_colors=None,
                 opacity: float = 1.0, material: str = "lambert") -> int:
        """A triangle mesh: vertices (V, 3) m, faces (F, 3) int; uniform ``color`` or ``vertex_colors``
        (V, 3) in [0, 1]. ``material``: "lambert" (matte), "phong" (shiny) or "basic" (unlit)."""
        v = np.asarray(vertices, dtype=np.float32)
        f = np.asarray(faces)
        check_shape("vertices", v, (None, 3))
        check_shape("faces", f, (None, 3))
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise InputError(f"faces index vertices 0..{len(v) - 1}, got values {f.min()}..{f.max()}.")
        vc = None
        if vertex_colors is not None:
            vc = np.asarray(vertex_colors, dtype=np.float32)
            check_shape("vertex_colors", vc, (len(v), 3), "Give one RGB in [0, 1] per vertex.")
        mat_cls = {"lambert": g.MeshLambertMaterial, "phong": g.MeshPhongMaterial,
                   "basic": g.MeshBasicMaterial}[material]
        mat = mat_cls(color=0xFFFFFF if vc is not None else C.rgb_to_int(color), opacity=float(opacity),
                      vertexColors=vc is not None, side=2)
        if material == "phong":
            mat.properties["shininess"] = 12
        if opacity < 1:
            mat.properties["depthWrite"] = False
        geom = g.TriangularMeshGeometry(v, f.astype(np.uint32), color=vc)
        return self.set_object(name, geom, mat)

    def add_points(self, name: str, points, colors=None, color=C.OBJECT_RGB, size: float = 0.003) -> int:
        """A point cloud: points (N, 3) m, per-point ``colors`` (N, 3) or one ``color``; ``size`` in m."""
        p = np.asarray(points, dtype=np.float32)
        check_shape("points", p, (None, 3))
        c = np.repeat(C.to_rgb(color)[None], len(p), 0) if colors is None else np.asarray(colors, np.float32)
        check_shape("colors", c, (len(p), 3))
        obj = g.Points(g.PointsGeometry(p.T, c.T), g.PointsMaterial(size=float(size)))
        return self.set_object(name, obj)

    def add_sphere(self, name: str, center, radius: float = 0.003, color=(0.1, 0.1, 0.1),
                   opacity: float = 1.0) -> None:
        """A marker sphere of ``radius`` (m) at ``center`` (3,) m (e.g. a click)."""
        c = np.asarray(center, dtype=np.float64).reshape(3)
        self.set_object(name, g.Sphere(float(radius)),
                        g.MeshLambertMaterial(color=C.rgb_to_int(color), opacity=float(opacity)))
        m = np.eye(4)
        m[:3, 3] = c
        self.set_transform(name, m)

    def add_marker(self, name: str, center, radius: float = 0.003, color=(0.1, 0.1, 0.1)) -> int:
        """A marker sphere of ``radius`` (m) at ``center`` (3,) m in one command (the position is the object's own
        matrix, not a separate ``SetTransform``): the click widget's click markers. Returns the command id."""
        c = np.asarray(center, dtype=np.float64).reshape(3)
        if not np.isfinite(c).all():
            raise InputError(f"marker centre must be 3 finite coordinates in metres, got {c.tolist()}.")
        return self.set_object(name, g.Mesh(_PlacedSphere(float(radius), c), g.MeshLambertMaterial(
            color=C.rgb_to_int(color))))

    def add_object(self, obj, scm=None, weights=None, heat=None, obj_points=None, name: str = "object",
                   color=C.OBJECT_RGB, point_size: float = 0.003, subdivide: bool = True):
        """The object: a trimesh mesh, or points (N, 3). Optionally painted with an SCM (N, 5) (+ ``weights``)
        or a contact heatmap ``heat`` (N,) in [0, 1], given on ``obj_points`` (N, 3) (default: the points
        themselves, or the mesh vertices). A mesh is subdivided (edges <= 4 mm) so the paint looks smooth.
        Returns the (vertices, faces) drawn, or the points."""
        pts_colors = None
        if scm is not None:
            pts_colors = C.scm_colors(scm, weights)
        elif heat is not None:
            pts_colors = C.heat_colors(heat)
        if hasattr(obj, "vertices") and hasattr(obj, "faces"):
            v, f = np.asarray(obj.vertices), np.asarray(obj.faces)
            if subdivide:
                v, f = display_mesh(v, f)
            vc = None
            if pts_colors is not None:
                src = v if obj_points is None else np.asarray(obj_points)
                if len(src) != len(pts_colors):
                    raise InputError(f"the SCM/heatmap has {len(pts_colors)} rows but obj_points has {len(src)}."
                                     " Pass the object points the SCM is defined on as obj_points.")
                vc = C.transfer_colors(src, pts_colors, v)
            self.add_mesh(name, v, f, color=color, vertex_colors=vc, material="phong")
            return v, f
        p = np.asarray(obj, dtype=np.float32)
        check_shape("obj", p, (None, 3), "Give a trimesh.Trimesh or object points (N, 3).")
        if pts_colors is not None and len(pts_colors) != len(p):
            raise InputError(f"the SCM/heatmap has {len(pts_colors)} rows but the object has {len(p)} points.")
        self.add_points(name, p, colors=pts_colors, color=color, size=point_size)
        return p

    def add_hand(self, name: str, vertices, faces, finger_labels=None, color=None, opacity: float = 1.0) -> int:
        """A hand mesh: vertices (778, 3) m, faces (1538, 3); coloured by ``finger_labels`` (778,) in -1..4,
        or one uniform ``color`` (default skin)."""
        v = np.asarray(vertices, dtype=np.float32)
        check_shape("hand vertices", v, (None, 3))
        vc = C.hand_colors(finger_labels, len(v), color)
        return self.add_mesh(name, v, faces, vertex_colors=vc, opacity=opacity, material="phong")

    def add_axes(self, name: str = "axes", size: float = 0.05) -> int:
        """An RGB triad (X red, Y green, Z blue) of ``size`` m at the object frame's origin."""
        return self.set_object(name, g.triad(size))

    # ------------------------------------------------------------------ outputs
    def send(self, vis, clear: bool = True) -> None:
        """Replay the scene on a live ``meshcat.Visualizer``: the same bytes, through meshcat's ZMQ protocol
        (type, path, msgpack data). ``clear`` deletes the scene's root there first.

        Start the viewer with :func:`clickdiff_lite.viz.meshcat_server.local_visualizer` (it listens on 127.0.0.1
        only); a bare ``meshcat.Visualizer()`` starts a server whose web page listens on every interface."""
        window = getattr(vis, "window", vis)
        sock = getattr(window, "zmq_socket", None)
        if sock is None:
            raise InputError("scene.send(vis) needs a meshcat.Visualizer (with a ZMQ connection), got "
                             f"{type(vis).__name__}.")
        entries = list(self._entries)
        if clear:
            low = Delete(_mpath(self.root)).lower()
            entries.insert(0, _Entry(-1, "delete", low["path"], None, umsgpack.packb(low)))
        for e in entries:
            sock.send_multipart([e.type.encode(), e.path.encode(), e.data])
            sock.recv()

    def to_html(self, path=None, title: str = "clickdiff_lite scene", height: str = "100vh",
                caption: str = "") -> str | Path:
        """A standalone HTML page with meshcat's bundled viewer inlined (no CDN, works offline) replaying
        the scene; ``caption`` is shown in its top-left corner (e.g. "stand-in hand, not MANO").
        With ``path`` it is written atomically and the path is returned; else the text is."""
        html = render_html(self.commands, title=title, height=height, caption=caption)
        if path is None:
            return html
        return atomic_write_text(path, html)

    def _repr_html_(self) -> str:
        import html as _html

        doc = self.to_html(height="100vh")
        return ('<iframe style="width:100%;height:420px;border:none" srcdoc="'
                + _html.escape(doc, quote=True) + '"></iframe>')


# ---------------------------------------------------------------------- HTML export
def meshcat_bundle() -> str:
    """The text of meshcat's bundled viewer (``meshcat/viewer/dist/main.min.js``) of the installed package."""
    import meshcat

    p = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    if not p.is_file():
        raise FileNotFoundError(f"meshcat's viewer bundle is missing: {p}. Reinstall meshcat (pip install meshcat).")
    text = p.read_text(encoding="utf-8")
    if "</script" in text.lower():  # would end an inline <script> early
        raise RuntimeError(f"{p} contains '</script' and cannot be inlined as is.")
    return text


_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  html, body {{ margin: 0; height: 100%; background: #fff; font-family: sans-serif; }}
  #caption {{ position: absolute; left: 8px; top: 6px; font-size: 13px; color: #333; z-index: 1; }}
  #meshcat-pane {{ position: relative; width: 100%; height: {height}; overflow: hidden; }}
</style>
</head>
<body>
<div style="position: relative"><div id="caption">{caption}</div><div id="meshcat-pane"></div></div>
<!-- meshcat's bundled viewer (meshcat Python package, viewer/dist/main.min.js), inlined: no network needed -->
<script>
{bundle}
</script>
<script>
(function () {{
  var pane = document.getElementById("meshcat-pane");
  var viewer = new MeshCat.Viewer(pane);
  window.viewer = viewer;
  var commands = {commands};
  for (var i = 0; i < commands.length; i++) {{
    var s = atob(commands[i]), b = new Uint8Array(s.length);
    for (var j = 0; j < s.length; j++) b[j] = s.charCodeAt(j);
    viewer.handle_command_bytearray(b);
  }}
  function resize() {{ viewer.set_3d_pane_size(pane.clientWidth, pane.clientHeight); }}
  window.addEventListener("resize", resize);
  requestAnimationFrame(resize);
  window.clickdiffReady = true;
}})();
</script>
</body>
</html>
"""


def render_html(commands, title: str = "clickdiff_lite scene", height: str = "100vh", caption: str = "") -> str:
    """HTML text for a list of meshcat command bytes (see :meth:`Scene.to_html`)."""
    import html as _html
    import json

    b64 = [base64.b64encode(bytes(c)).decode("ascii") for c in commands]
    return _HTML.format(title=_html.escape(title), height=height, bundle=meshcat_bundle(),
                        caption=_html.escape(caption),
                        commands=json.dumps(b64))


# ---------------------------------------------------------------------- one-call grasp view
def show_grasp(obj, hand_vertices=None, hand_faces=None, scm=None, finger_labels=None, obj_points=None,
               weights=None, heat=None, hand_color=None, opacity: float = 1.0, view=DEFAULT_VIEW,
               click_points=None, click_fingers=None, scene: Scene | None = None) -> Scene:
    """A scene of an object and zero or more hands.

    obj: trimesh mesh or object points (N, 3) (metres, object frame). hand_vertices: (778, 3) or (S, 778, 3);
    hand_faces (1538, 3). scm (N, 5) / weights (N, 5) / heat (N,) paint the object (on ``obj_points`` (N, 3)
    when ``obj`` is a mesh). finger_labels (778,) colour each hand by finger; else ``hand_color`` (default skin).
    Several hands are drawn at ``hands/0 .. hands/S-1``. ``click_points`` (K, 3) with ``click_fingers`` (K,)
    add click markers. The camera looks at the origin from ``view`` and fits the object (and hands).
    """
    scene = scene if scene is not None else Scene(view=view)
    scene.add_object(obj, scm=scm, weights=weights, heat=heat, obj_points=obj_points)
    pts = np.asarray(obj.vertices if hasattr(obj, "vertices") else obj, dtype=np.float64)
    radius = float(np.linalg.norm(pts, axis=1).max()) if len(pts) else 0.05
    if hand_vertices is not None:
        hv = np.asarray(hand_vertices, dtype=np.float32)
        if hv.ndim == 2:
            hv = hv[None]
        check_shape("hand_vertices", hv, (None, None, 3), "Give (778, 3) or (S, 778, 3) vertices in metres.")
        if hand_faces is None:
            raise InputError("hand_faces (1538, 3) is needed to draw hands: pass load_hand().faces.")
        for s, v in enumerate(hv):
            scene.add_hand(f"hands/{s}", v, hand_faces, finger_labels=finger_labels, color=hand_color,
                           opacity=opacity)
        radius = max(radius, float(np.linalg.norm(hv.reshape(-1, 3), axis=1).max()))
    if click_points is not None:
        cp = np.asarray(click_points, dtype=np.float64).reshape(-1, 3)
        cf = np.zeros(len(cp), int) if click_fingers is None else np.asarray(click_fingers).reshape(-1)
        for k, (p, f) in enumerate(zip(cp, cf)):
            scene.add_sphere(f"clicks/{k}", p, 0.003, color=C.marker_rgb(int(f)))
    scene.set_camera(view, radius=radius)
    return scene
