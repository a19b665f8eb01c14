"""Clicks and the click-to-SCM builder (paper section 4.1, last paragraph), and the one finger parser.

=============================  =====================================================================================
``finger_index``               finger id 0..4 from an int or a name (case-insensitive): the library's finger parser
                               (defined in ``constants``, the base layer, so the command line's checks can use it)
``Click``                      one click: the snapped object point, the finger, the radius (m), the snap distance,
                               the hand; ``Click.coerce`` (tuples, dicts), ``to_dict`` / ``from_dict`` (the JSON
                               form; files of clicks: ``clickdiff_lite.io.save_clicks`` / ``load_clicks``)
``ClickSCM``                   an SCM from clicks: geodesic areas on a kNN graph of the object's points
``clicks_from_scm``            one click per touching finger of an SCM (the centroid of its touched points)
``per_finger_iou``             (5,) IoU of two SCMs' finger columns
``click_radius_from_area``     radius of a flat disc holding n points of a given area each
``point_normals``              normals estimated from points alone (kNN PCA, turned away from the centroid)
=============================  =====================================================================================

A real-grasp check of the round trip SCM -> clicks -> SCM on GRAB frames is
:func:`clickdiff_lite.evaluate.grab_click_rebuild_iou`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import torch

from ..constants import FINGERS, N_FINGERS, finger_index
from ..errors import InputError

__all__ = ["finger_index", "Click", "CLICK_RADIUS", "HANDS", "ClickSCM", "clicks_from_scm", "per_finger_iou",
           "click_radius_from_area", "point_normals"]


def _pca_normals(pts: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """(N, 3) unoriented normals: the least-variance direction of each point's kNN neighbourhood."""
    nb = pts[nbr]  # (N, k, 3)
    nb = nb - nb.mean(1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vec = np.linalg.eigh(cov)
    return vec[:, :, 0]


def point_normals(points, k: int = 30) -> np.ndarray:
    """(N, 3) float32 unit normals estimated from points alone (no mesh): the least-variance direction of each
    point's ``k`` nearest neighbours, turned away from the points' centroid (outward on a convex-ish object; a
    concave patch may point inward). For point sets that come without normals (the official packed frames)."""
    from scipy.spatial import cKDTree

    p = np.asarray(points.detach().cpu() if isinstance(points, torch.Tensor) else points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise InputError(f"point_normals needs (N, 3) points with N >= 3, got shape {p.shape}.")
    nbr = np.asarray(cKDTree(p).query(p, k=min(int(k), len(p)))[1]).reshape(len(p), -1)
    n = _pca_normals(p, nbr)
    n *= np.where(((p - p.mean(0)) * n).sum(1, keepdims=True) < 0, -1.0, 1.0)
    return n.astype(np.float32)


@dataclass(frozen=True)
class Click:
    """One click, the library's one click type (the widget, ``ClickDiff.generate_from_clicks``, the demo, files).

    ``index``: the object point it snapped to, in the points it was made on (-1: given by location only, not
    snapped yet); ``finger`` 0..4; ``radius`` m (the geodesic radius of the touched area); ``point`` (x, y, z) m, its
    location in the object frame; ``snap_distance`` m, how far the clicked location was from that point; ``hand``
    "right" (default) or "left", the hand whose finger it is (bimanual SCM columns: right thumb..pinky, then left).

    Other forms convert with :meth:`coerce` (a tuple ``(point_or_index, finger[, radius])``, a dict); the JSON form is
    :meth:`to_dict` / :meth:`from_dict`; a file of clicks is :func:`clickdiff_lite.io.save_clicks`.
    """

    index: int
    finger: int
    radius: float
    point: tuple[float, float, float]
    snap_distance: float = 0.0
    hand: str = "right"

    def __post_init__(self):
        if self.hand not in HANDS:
            raise InputError(f"a click's hand must be one of {HANDS}, got {self.hand!r}.")

    @property
    def finger_name(self) -> str:
        return FINGERS[self.finger]

    def to_dict(self) -> dict:
        """The JSON form: ``{"point": [x, y, z], "finger": "thumb", "radius": r, "index": i, "snap_distance": d,
        "hand": "right"}`` (plain floats, ints and names); :meth:`from_dict` reads it back exactly (JSON writes a
        float's shortest repr, which reads back to the same float)."""
        return {"point": [float(v) for v in self.point], "finger": self.finger_name, "radius": float(self.radius),
                "index": int(self.index), "snap_distance": float(self.snap_distance), "hand": self.hand}

    @classmethod
    def from_dict(cls, d, *, k: int = 0) -> "Click":
        """A click from its :meth:`to_dict` form: ``point`` (3 floats, m) and ``finger`` (a name or 0..4,
        :func:`finger_index`) required; ``radius`` (default :data:`CLICK_RADIUS`), ``index`` (default -1) and
        ``snap_distance`` (default 0) and ``hand`` (default "right") optional. ``k`` numbers the click in error
        messages."""
        try:
            point, finger = d["point"], d["finger"]
        except (KeyError, TypeError):
            raise InputError(f"click {k} must have 'point' (3 floats, m) and 'finger' (0..4 or a name), got "
                             f"{_short(d)}.") from None
        return cls(index=_index(d.get("index", -1), k), finger=_finger(finger, k),
                   radius=_radius(d.get("radius", CLICK_RADIUS), k), point=_point(point, k),
                   snap_distance=float(d.get("snap_distance", 0.0)), hand=_hand(d.get("hand", "right"), k))

    @classmethod
    def coerce(cls, c, points=None, *, k: int = 0) -> "Click":
        """Any accepted form of a click as a :class:`Click`: a Click (returned as it is); a dict
        (:meth:`from_dict`); a tuple or list ``(point_or_index, finger[, radius])`` with ``point_or_index`` 3 floats
        (m; index -1: not snapped) or an index into ``points`` (N, 3) (then needed: the location is
        ``points[index]``), ``finger`` 0..4 or a name, ``radius`` m (default :data:`CLICK_RADIUS`). ``k`` numbers the
        click in error messages (:class:`~clickdiff_lite.errors.InputError`)."""
        if isinstance(c, Click):
            return c
        if isinstance(c, Mapping):
            return cls.from_dict(c, k=k)
        if not isinstance(c, (tuple, list)) or len(c) not in (2, 3):
            raise InputError(f"click {k} must be (point_or_index, finger) or (point_or_index, finger, radius), a Click "
                             f"or its to_dict() form, got {_short(c)}.")
        where, finger = c[0], c[1]
        radius = _radius(c[2] if len(c) == 3 else CLICK_RADIUS, k)
        if isinstance(where, (int, np.integer)) and not isinstance(where, (bool, np.bool_)):
            if points is None:
                raise InputError(f"click {k} gives the point index {int(where)}, which needs the object points: pass "
                                 "its location (3 floats, m) or a Click instead.")
            pts = np.asarray(points.detach().cpu() if isinstance(points, torch.Tensor) else points, dtype=np.float64)
            if not 0 <= int(where) < len(pts):
                raise InputError(f"click {k}: point index {int(where)} is out of range 0..{len(pts) - 1}.")
            return cls(index=int(where), finger=_finger(finger, k), radius=radius, point=_point(pts[int(where)], k))
        return cls(index=-1, finger=_finger(finger, k), radius=radius, point=_point(where, k))


#: Default click radius (m): about a finger pad.
CLICK_RADIUS = 0.01
#: The hands a click may belong to (bimanual order: right, then left).
HANDS = ("right", "left")


def _hand(h, k: int) -> str:
    if h not in HANDS:
        raise InputError(f"click {k}: hand must be one of {HANDS}, got {_short(h)}.")
    return h


def _short(x, n: int = 80) -> str:
    r = repr(x)
    return r if len(r) <= n else r[: n - 3] + "..."


def _finger(finger, k: int) -> int:
    try:
        return finger_index(finger)
    except InputError as e:
        raise InputError(f"click {k}: {e}") from None


def _index(i, k: int) -> int:
    if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or int(i) < -1:
        raise InputError(f"click {k}: index must be an object point index (or -1: not snapped), got {_short(i)}.")
    return int(i)


def _radius(r, k: int) -> float:
    try:
        v = float(r)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(r, (bool, np.bool_)) or not (math.isfinite(v) and v > 0):
        raise InputError(f"click {k}: radius must be a positive number of metres (e.g. 0.01), got {_short(r)}.")
    return v


def _point(p, k: int) -> tuple[float, float, float]:
    try:
        a = np.asarray(p.detach().cpu() if isinstance(p, torch.Tensor) else p, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise InputError(f"click {k}: the point must be 3 finite coordinates in metres, got {_short(p)}.")
    return (float(a[0]), float(a[1]), float(a[2]))


class ClickSCM:
    """Build a Semantic Contact Map from clicks (paper section 4.1, last paragraph: "customized by the user by
    clicking and traversing the precalculated weights of the area around the clicked points").

    The object point cloud gets a symmetric k-nearest-neighbour graph (edge length = Euclidean distance).
    Edges that do not follow the surface are cut, so the two faces of a thin wall are not connected:
    an edge more than 53 degrees off the tangent plane at both ends (normals from ``normals`` or, without
    them, from a PCA of each neighbourhood), and with ``normals`` also an edge whose end normals differ
    by more than ``max_normal_angle``. Pass the sampled normals for real objects: without them a wall thinner
    than the point spacing (a mug's wall at 2048 points) cannot be told apart from a surface. Geodesic distances on that graph
    (``scipy.sparse.csgraph.dijkstra``) are precomputed up to ``max_radius`` for every point.

    A click ``(point_or_index, finger, radius)`` marks the points whose geodesic distance g to the clicked
    point is below ``radius`` with a weight that falls with g (``w = (1 - (g/r)^2)^2``: 1 at the click,
    0 at the radius, smooth); several clicks of one finger combine by maximum. ``scm`` is ``weights > 0``.

    Args:
        obj_points: (N, 3) object points, metres (e.g. ``objects.sample_points``).
        normals: optional (N, 3) outward normals (recommended for thin objects).
        k: neighbours per point in the graph.
        max_radius: largest click radius, metres (geodesic distances are precomputed up to it).
        max_normal_angle: degrees; graph edges with a larger normal angle are cut (only with normals).
        snap_tolerance: a 3D click farther than this (m) from every object point is an error (1 cm).
        precompute_max: all-pairs geodesics are precomputed up to this N (N^2 float32); above it, per click.
    """

    def __init__(self, obj_points, normals=None, *, k: int = 10, max_radius: float = 0.03,
                 max_normal_angle: float = 100.0, snap_tolerance: float = 0.01, precompute_max: int = 4096):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra
        from scipy.spatial import cKDTree

        pts = np.asarray(obj_points.detach().cpu() if isinstance(obj_points, torch.Tensor) else obj_points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[-1] != 3:
            raise InputError(f"obj_points must have shape (N, 3), got {pts.shape}. Pass one object's points, e.g. points[0].")
        if pts.shape[0] == 0:
            raise InputError("obj_points is empty (N = 0): sample the object's surface first, e.g. objects.sample_points(mesh, 2048, seed=0).")
        if not np.isfinite(pts).all():
            raise InputError("obj_points contains NaN or inf values.")
        if not max_radius > 0 or not snap_tolerance > 0 or k < 1:
            raise InputError(f"need k >= 1, max_radius > 0 and snap_tolerance > 0, got k={k}, max_radius={max_radius}, "
                             f"snap_tolerance={snap_tolerance}.")
        n = pts.shape[0]
        self.points = pts
        self.max_radius = float(max_radius)
        self.snap_tolerance = float(snap_tolerance)
        self._tree = cKDTree(pts)
        # candidates: 3k nearest; after cutting the edges that do not follow the surface, keep the k nearest left
        kk = min(3 * k + 1, n)
        dist, nbr = self._tree.query(pts, k=kk)
        dist, nbr = np.asarray(dist).reshape(n, kk), np.asarray(nbr).reshape(n, kk)
        rows = np.repeat(np.arange(n), kk)
        cols, w = nbr.ravel(), dist.ravel()
        keep = cols != rows
        if normals is not None:
            nrm = np.asarray(normals.detach().cpu() if isinstance(normals, torch.Tensor) else normals, dtype=np.float64)
            if nrm.shape != pts.shape:
                raise InputError(f"normals must have the points' shape {pts.shape}, got {nrm.shape}.")
            nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True).clip(1e-12)
            keep &= (nrm[rows] * nrm[cols]).sum(1) >= math.cos(math.radians(max_normal_angle))
        else:  # the 3k-neighbourhood (wider than the graph's) keeps PCA normals stable where two faces are close
            nrm = _pca_normals(pts, nbr if kk >= 30 else np.asarray(self._tree.query(pts, k=min(n, 30))[1]).reshape(n, -1))
        # an edge that leaves the surface along the normal at both ends (|cos| > 0.8, i.e. more than 53 degrees
        # off the tangent plane) crosses a thin wall or a small gap rather than following the surface: cut it
        e = pts[cols] - pts[rows]
        e /= np.linalg.norm(e, axis=1, keepdims=True).clip(1e-12)
        keep &= ~((np.abs((e * nrm[rows]).sum(1)) > 0.8) & (np.abs((e * nrm[cols]).sum(1)) > 0.8))
        keep = keep.reshape(n, kk)
        keep &= np.cumsum(keep, axis=1) <= k  # the k nearest surviving neighbours of each point
        keep = keep.ravel()
        rows, cols, w = rows[keep], cols[keep], np.maximum(w[keep], 1e-12)  # zero-length edges stay edges
        g = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
        g = g.maximum(g.T)  # symmetric kNN graph
        self.graph = g
        self._rows: dict[int, np.ndarray] = {}
        #: (N, N) float32 geodesic distances, +inf beyond ``max_radius`` (precomputed when N <= precompute_max,
        #: else None and each clicked point's row is computed on its first click and cached)
        self.geodesic = (dijkstra(g, directed=False, limit=self.max_radius).astype(np.float32)
                         if n <= precompute_max else None)
        self._clicks: list[Click] = []

    @classmethod
    def from_mesh(cls, mesh, n: int = 2048, seed: int = 0, **kwargs) -> "ClickSCM":
        """Sample ``n`` surface points with their normals (``objects.sample_points``, seeded) and build on them."""
        from ..objects import sample_points

        pts, nrm = sample_points(mesh, n, seed=seed)
        return cls(pts, nrm, **kwargs)

    def geodesic_from(self, index: int) -> np.ndarray:
        """(N,) float32 geodesic distances (m) from object point ``index``, +inf beyond ``max_radius``."""
        if self.geodesic is not None:
            return self.geodesic[index]
        if index not in self._rows:
            from scipy.sparse.csgraph import dijkstra

            self._rows[index] = dijkstra(self.graph, directed=False, indices=index, limit=self.max_radius).astype(np.float32)
        return self._rows[index]

    def radius_covering(self, index: int, n: int) -> float:
        """Geodesic radius (m) around point ``index`` whose click covers its ``n`` geodesically nearest points
        (midway between the n-th and (n+1)-th distance; capped at ``max_radius``)."""
        g = np.sort(self.geodesic_from(int(index)).astype(np.float64))
        g = g[np.isfinite(g)]
        n = int(max(1, n))
        if n >= len(g):
            return self.max_radius
        return float(min(self.max_radius, 0.5 * (g[n - 1] + g[n]) if g[n] > g[n - 1] else g[n - 1] * (1 + 1e-6) + 1e-9))

    # -- clicks
    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def clicks(self) -> list[Click]:
        """The clicks so far, oldest first (a copy)."""
        return list(self._clicks)

    def snap(self, point) -> tuple[int, float]:
        """Index of the object point nearest a 3D location, and its distance (m); error beyond ``snap_tolerance``."""
        p = np.asarray(point.detach().cpu() if isinstance(point, torch.Tensor) else point, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InputError(f"a 3D click must be 3 finite coordinates in metres, got {point!r}.")
        d, i = self._tree.query(p)
        if d > self.snap_tolerance:
            raise InputError(
                f"click at {np.round(p, 4).tolist()} is {d * 1000:.1f} mm from the nearest object point, more than "
                f"{self.snap_tolerance * 1000:.0f} mm: click on the object's surface (coordinates in metres, object frame)."
            )
        return int(i), float(d)

    def click(self, point_or_index, finger, radius: float = CLICK_RADIUS) -> Click:
        """Mark the area around a clicked point as touched by ``finger``.

        Args:
            point_or_index: an object point index (int) or a 3D location (3 floats, m), snapped to the nearest point.
            finger: 0..4 or a name in ``constants.FINGERS``.
            radius: geodesic radius of the touched area in metres (0 < radius <= ``max_radius``; ~1 cm = a finger pad).
        Returns:
            the recorded :class:`Click`.
        """
        f = finger_index(finger)
        r = float(radius)
        if not 0 < r <= self.max_radius:
            raise InputError(f"radius must be in (0, {self.max_radius}] m (max_radius of this ClickSCM), got {radius}. "
                             "Build ClickSCM(..., max_radius=...) for larger areas.")
        if isinstance(point_or_index, (int, np.integer)) and not isinstance(point_or_index, (bool, np.bool_)):
            i = int(point_or_index)
            if not 0 <= i < self.n_points:
                raise InputError(f"point index {i} is out of range 0..{self.n_points - 1}.")
            snap = 0.0
        else:
            i, snap = self.snap(point_or_index)
        c = Click(index=i, finger=f, radius=r, point=tuple(float(v) for v in self.points[i]), snap_distance=snap)
        self._clicks.append(c)
        return c

    def add(self, click, *, k: int = 0) -> Click:
        """Apply a click given in any form :meth:`Click.coerce` takes (a :class:`Click`, its dict, a tuple
        ``(point_or_index, finger[, radius])``): by its index when that names a point of this builder at the
        click's location (a click made on these points; its snap distance is kept), else by its location (snapped,
        so a click made on another sampling of the object applies too). ``k`` numbers it in error messages.
        Returns the recorded :class:`Click`."""
        c = Click.coerce(click, self.points, k=k)
        if 0 <= c.index < self.n_points and np.allclose(self.points[c.index], c.point, rtol=0.0, atol=1e-9):
            rec = self.click(c.index, c.finger, c.radius)
            if c.snap_distance:
                rec = self._clicks[-1] = replace(rec, snap_distance=c.snap_distance)
            return rec
        return self.click(c.point, c.finger, c.radius)

    def undo(self) -> Click | None:
        """Remove and return the last click (None if there is none)."""
        return self._clicks.pop() if self._clicks else None

    def clear(self) -> None:
        """Remove every click."""
        self._clicks.clear()

    # -- maps
    def click_weights(self, c: Click) -> np.ndarray:
        """(N,) weights of one click: ``(1 - (g/r)^2)^2`` for geodesic distance g < r, else 0."""
        g = self.geodesic_from(c.index).astype(np.float64)
        w = np.clip(1.0 - (g / c.radius) ** 2, 0.0, None) ** 2
        w[~np.isfinite(g)] = 0.0
        return w

    @property
    def weights(self) -> torch.Tensor:
        """(N, 5) float32 in [0, 1]: per finger, the maximum click weight at each point."""
        w = np.zeros((self.n_points, N_FINGERS))
        for c in self._clicks:
            w[:, c.finger] = np.maximum(w[:, c.finger], self.click_weights(c))
        return torch.from_numpy(w.astype(np.float32))

    @property
    def scm(self) -> torch.Tensor:
        """(N, 5) float32 in {0, 1}: 1 where a click of that finger covers the point (1 = touched)."""
        return (self.weights > 0).float()

    def __repr__(self) -> str:
        per = {FINGERS[f]: int(s) for f, s in enumerate(self.scm.sum(0).tolist()) if s}
        return f"ClickSCM(N={self.n_points}, clicks={len(self._clicks)}, touched points per finger={per})"


# ---------------------------------------------------------------------------------- SCM <-> clicks
def clicks_from_scm(scm, obj_points) -> list[tuple[np.ndarray, int]]:
    """One click per touching finger: ``(location (3,), finger)`` at the centroid of the finger's touched points.

    The centroid can lie off the surface (curved patches); ``ClickSCM.click`` snaps it to the nearest point.
    Args: scm (N, 5) in {0,1}; obj_points (N, 3). Fingers without touched points give no click.
    """
    s = np.asarray(scm.detach().cpu() if isinstance(scm, torch.Tensor) else scm)
    p = np.asarray(obj_points.detach().cpu() if isinstance(obj_points, torch.Tensor) else obj_points, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != N_FINGERS or p.shape != (s.shape[0], 3):
        raise InputError(f"need scm (N, 5) and obj_points (N, 3) for one object, got {s.shape} and {p.shape}.")
    return [(p[s[:, f] > 0].mean(0), f) for f in range(N_FINGERS) if (s[:, f] > 0).any()]


def per_finger_iou(scm_a, scm_b) -> np.ndarray:
    """(5,) IoU of the touched sets of each finger column; NaN where both columns are empty."""
    a = np.asarray(scm_a.detach().cpu() if isinstance(scm_a, torch.Tensor) else scm_a) > 0
    b = np.asarray(scm_b.detach().cpu() if isinstance(scm_b, torch.Tensor) else scm_b) > 0
    if a.shape != b.shape or a.shape[-1] != N_FINGERS:
        raise InputError(f"both SCMs must be (N, 5) with the same N, got {a.shape} and {b.shape}.")
    inter, union = (a & b).sum(0), (a | b).sum(0)
    return np.where(union > 0, inter / np.maximum(union, 1), np.nan)


def click_radius_from_area(n_touched: int, area_per_point: float, scale: float = 1.0) -> float:
    """Radius (m) of a disc holding ``n_touched`` points at ``area_per_point`` m^2 each: ``sqrt(n a / pi)``."""
    return scale * math.sqrt(max(n_touched, 1) * area_per_point / math.pi)
