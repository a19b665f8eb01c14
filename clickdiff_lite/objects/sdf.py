"""Signed distance grids of object meshes, queried differentiably in torch.

Sign convention: **negative inside, positive outside** (metres). Note that trimesh's own
``trimesh.proximity.signed_distance`` uses the opposite sign (positive inside); compare with ``-that``.

How a grid is built (``sdf_grid``), all in numpy/scipy, no per-point ray casting:

1. A deterministic dense surface sample (``max(area / s^2, longest edge / s, 1)`` points per triangle
   from an R2 low-discrepancy sequence, ``s`` = half the grid pitch), each point tagged with its
   triangle; a KD-tree over them.
2. Narrow band: grid points within 2.5 voxels of a voxel holding a sample (a binary dilation of the
   occupied voxels with a ball), i.e. every grid point within ~1.6 pitch of the surface and most within 3. For each, the ``k = 8`` nearest samples give candidate triangles;
   the exact point-triangle closest point over these gives the exact distance and the closest feature
   (face interior, edge or vertex). The sign is that of ``(p - closest) . pseudo_normal(feature)`` with
   angle-weighted pseudo-normals (Baerentzen & Aanaes 2005), exact for closed, consistently oriented
   meshes. Slivers (zero-height triangles, common along boolean seams and in GRAB meshes) get the mean
   normal of their neighbours, so that their noisy normals do not spoil their edges' pseudo-normals.
3. Far field: every other grid point takes the closest surface point and the sign of its nearest band
   point (exact EDT over the grid), i.e. closest-point propagation. Distances there are exact up to a
   small over-estimate (they matter little: the hand lives near the surface).
4. Sign clean-up: grid points farther than 1.75 pitch from the surface that are 6-neighbours cannot be on
   opposite sides (the SDF is 1-Lipschitz), so each connected component of them must have one sign; a
   component with a tiny minority sign (< 0.1 %: mesh defects) takes its majority sign.
   ``meta["n_sign_flipped"]`` counts them (0 for every library object).

Open or defective meshes (GRAB: bowl, camera, headphones, phone, stapler are not watertight; some have
folds where two faces touch back to back): steps 2-3 need only locally consistent orientation and
propagate signs from the nearest band point, so a small hole or fold flips signs only in its immediate
neighbourhood instead of leaking "outside" into the whole interior (as a flood fill or a ray-parity test
would), and step 4 removes the stray ones away from the surface; a fold whose edge pseudo-normal cancels
uses its vertices' pseudo-normals. ``meta["watertight"]`` records whether the mesh was closed. A
self-intersecting or partly inside-out mesh defeats any local sign test: ``meta["n_negative_outside_bbox"]``
counts grid points outside the mesh's bounding box that read as inside (0 for a sound mesh; a warning is
logged otherwise). On the 51 GRAB meshes only scissors (and, mildly, teapot) are like that.

Queries (``SDFGrid.query``) interpolate trilinearly inside the grid box; a point outside the box gets the
value at its clamped position plus its distance to the box (an upper bound of the true distance that is
exact straight out from a box face, continuous, with gradient pointing away from the box).
"""
from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from .._io import atomic_save_npz, cache_dir
from ..errors import DataError, InputError

log = logging.getLogger(__name__)

#: Grid points along the longest side of the (padded) bounding box.
DEFAULT_RESOLUTION = 128
#: Margin (m) added around the mesh's bounding box on every side.
DEFAULT_PADDING = 0.025
#: Bumped whenever the construction changes, so stale disk caches are not reused.
_SDF_VERSION = 1

_MEMORY_CACHE: dict[str, "SDFGrid"] = {}
_MEMORY_CACHE_MAX = 64


# --------------------------------------------------------------------------------------------------
# exact point-triangle closest points with the closest feature
# --------------------------------------------------------------------------------------------------
# feature codes returned by closest_point_triangles
FACE, VERT0, VERT1, VERT2, EDGE01, EDGE12, EDGE20 = range(7)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def closest_point_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, snap: float = 1e-6):
    """Closest point on triangle ``(a, b, c)`` to ``p``, row by row (Ericson, Real-Time Collision
    Detection, 5.1.5), vectorised, with the closest feature.

    Args: ``p, a, b, c`` (M, 3) float64; ``snap``: a barycentric weight below this counts as 0, so that a
        closest point that lies (up to rounding) on a vertex or an edge is reported as that vertex or edge
        (this matters for the pseudo-normal sign test).
    Returns: ``closest`` (M, 3) and ``feature`` (M,) int8: FACE (interior), VERT0/1/2, or
    EDGE01/EDGE12/EDGE20 (the triangle's local edges ``(v0,v1)``, ``(v1,v2)``, ``(v2,v0)``).
    """
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = _dot(ab, ap)
    d2 = _dot(ac, ap)
    bp = p - b
    d3 = _dot(ab, bp)
    d4 = _dot(ac, bp)
    cp = p - c
    d5 = _dot(ab, cp)
    d6 = _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    m = len(p)
    w = np.zeros((m, 3))                                     # barycentric weights of a, b, c
    todo = np.ones(m, dtype=bool)

    def assign(mask, weights):
        sel = todo & mask
        if sel.any():
            w[sel] = weights(sel)
            todo[sel] = False

    def edge(i, j, t):
        out = np.zeros((len(t), 3))
        out[:, i] = 1 - t
        out[:, j] = t
        return out

    unit = np.eye(3)
    with np.errstate(divide="ignore", invalid="ignore"):
        assign((d1 <= 0) & (d2 <= 0), lambda s: np.broadcast_to(unit[0], (s.sum(), 3)))
        assign((d3 >= 0) & (d4 <= d3), lambda s: np.broadcast_to(unit[1], (s.sum(), 3)))
        assign((d6 >= 0) & (d5 <= d6), lambda s: np.broadcast_to(unit[2], (s.sum(), 3)))
        assign((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda s: edge(0, 1, d1[s] / (d1[s] - d3[s])))
        assign((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda s: edge(0, 2, d2[s] / (d2[s] - d6[s])))
        assign((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
               lambda s: edge(1, 2, (d4[s] - d3[s]) / ((d4[s] - d3[s]) + (d5[s] - d6[s]))))
        denom = va + vb + vc

        def face(s):
            v_ = vb[s] / denom[s]
            w_ = vc[s] / denom[s]
            return np.stack([1 - v_ - w_, v_, w_], axis=1)

        assign(np.ones(m, dtype=bool), face)
    # degenerate triangles can give NaN: fall back to the nearest vertex
    bad = ~np.isfinite(w).all(axis=1)
    if bad.any():
        cand = np.stack([a[bad], b[bad], c[bad]], axis=1)
        k = np.argmin(((cand - p[bad][:, None]) ** 2).sum(-1), axis=1)
        w[bad] = unit[k]
    out = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    nz = w > snap
    code = nz[:, 0] * 1 + nz[:, 1] * 2 + nz[:, 2] * 4           # bit mask of the non-zero weights
    # bit mask -> feature: 1 v0, 2 v1, 4 v2, 3 e01, 6 e12, 5 e20, 7 face (0 cannot happen: weights sum to 1)
    table = np.array([FACE, VERT0, VERT1, EDGE01, VERT2, EDGE20, EDGE12, FACE], dtype=np.int8)
    return out, table[code]


def _pseudo_normals(vertices: np.ndarray, faces: np.ndarray, rel_height: float = 1e-4):
    """Angle-weighted vertex pseudo-normals, edge pseudo-normals (sum of the adjacent faces' normals),
    face normals, and the (F, 3) map from a face's local edge to its unique edge id.

    A sliver (a triangle whose height is below ``rel_height`` times its longest edge; seen on GRAB meshes
    and along boolean seams) covers no area and its own normal is rounding noise, which would corrupt the
    pseudo-normals of its edges and vertices. Its normal is replaced by the mean normal of its edge
    neighbours, which is what the surface around it looks like.
    """
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(fn, axis=1)
    longest = np.stack([np.linalg.norm(tri[:, (i + 1) % 3] - tri[:, i], axis=1) for i in range(3)], 1).max(1)
    sliver = ~(area2 > rel_height * longest ** 2)
    fn = np.divide(fn, area2[:, None], out=np.zeros_like(fn), where=area2[:, None] > 0)
    # unique edges: local edge i of a face is (v_i, v_{i+1})
    edges = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)
    _, edge_id = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True)
    edge_id = edge_id.reshape(-1, 3)
    n_edges = edge_id.max() + 1
    if sliver.any():
        fn[sliver] = 0.0
        for _ in range(3):                                   # slivers next to slivers: a few rounds
            es = np.zeros((n_edges, 3))
            np.add.at(es, edge_id.ravel(), np.repeat(fn, 3, axis=0))
            nb = es[edge_id[sliver]].sum(1) - 3 * fn[sliver]    # neighbours' normals, not its own
            norm = np.linalg.norm(nb, axis=1, keepdims=True)
            fn[sliver] = np.divide(nb, norm, out=np.zeros_like(nb), where=norm > 0)
    # interior angles
    angles = np.zeros((len(faces), 3))
    for i in range(3):
        u = tri[:, (i + 1) % 3] - tri[:, i]
        v = tri[:, (i + 2) % 3] - tri[:, i]
        nu = np.linalg.norm(u, axis=1)
        nv = np.linalg.norm(v, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos = np.clip(_dot(u, v) / (nu * nv), -1.0, 1.0)
        angles[:, i] = np.nan_to_num(np.arccos(cos))
    vn = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(vn, faces[:, i], angles[:, i, None] * fn)
    en = np.zeros((n_edges, 3))
    np.add.at(en, edge_id.ravel(), np.repeat(fn, 3, axis=0))
    return vn, en, fn, edge_id


def _surface_samples(tri: np.ndarray, spacing: float):
    """A deterministic, gap-free surface sample: ``max(area / spacing^2, longest edge / spacing, 1)``
    points on every triangle from a per-triangle R2 low-discrepancy sequence (folded into the triangle).

    Args: ``tri`` (F, 3, 3) triangle corners, ``spacing`` (m).
    Returns: ``points (S, 3)`` and ``face (S,)`` (the triangle each point lies on).
    """
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    longest = np.stack([np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1),
                        np.linalg.norm(tri[:, 2] - tri[:, 1], axis=1)], 1).max(1)
    count = np.maximum.reduce([np.ceil(area / spacing ** 2), np.ceil(longest / spacing),
                               np.ones(len(tri))]).astype(np.int64)
    face = np.repeat(np.arange(len(tri)), count)
    start = np.cumsum(count) - count
    k = np.arange(len(face)) - start[face]                        # index of the point within its face
    g = 1.32471795724474602596                                    # plastic number: the R2 sequence
    u = np.mod(0.5 + k / g, 1.0)
    v = np.mod(0.5 + k / g ** 2, 1.0)
    fold = u + v > 1
    u[fold], v[fold] = 1 - u[fold], 1 - v[fold]
    points = tri[face, 0] + u[:, None] * e1[face] + v[:, None] * e2[face]
    return points, face


def _clean(mesh):
    """Vertices (float64) and faces (int64) of ``mesh``: exactly coincident vertices merged (files often
    duplicate them along seams, which would cut the mesh's adjacency), zero-area triangles dropped.
    The caller's mesh is not changed."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    v, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return v, f[area2 > 0]


def signed_distance(mesh, points, spacing: float = 0.001, k: int = 8) -> np.ndarray:
    """Signed distance (m, **negative inside**) from ``points`` (M, 3) to ``mesh``, without a grid.

    The closest point is searched exactly over the triangles of the ``k`` nearest points of a dense
    surface sample (``spacing`` m apart) and their vertex neighbourhoods; the sign comes from
    angle-weighted pseudo-normals. Agrees with ``-trimesh.proximity.signed_distance`` to ~0.01 mm within
    a few centimetres of the surface (it may rarely settle on a triangle a hair farther than the
    closest one), at a fraction of its cost (0.1 s for 1,500 points on a 7k-face mesh).
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points must have shape (M, 3), got {pts.shape}.")
    vertices, faces = _clean(mesh)
    if len(faces) == 0:
        raise InputError("mesh has no triangles with area: signed_distance needs a triangle mesh.")
    samples, sample_face = _surface_samples(vertices[faces], float(spacing))
    _, nn = cKDTree(samples).query(pts, k=min(k, len(samples)), workers=-1)
    nn = nn.reshape(len(pts), -1)
    sdf, _ = _closest_over_candidates(pts, vertices, faces, sample_face[nn], *_pseudo_normals(vertices, faces))
    return sdf


def _vertex_faces(faces: np.ndarray, n_vertices: int):
    """CSR map vertex -> incident faces: ``faces_of[start[v]:start[v + 1]]``."""
    order = np.argsort(faces.ravel(), kind="stable")
    faces_of = order // 3
    start = np.searchsorted(faces.ravel()[order], np.arange(n_vertices + 1))
    return start, faces_of


def _best_pairs(points, rows, flat_f, n_rows, vertices, faces):
    """Closest point of ``points[rows]`` on faces ``flat_f``; the best pair of each row in 0..n_rows-1.

    Every row must appear at least once. Returns ``face, feature, closest (n_rows, 3), d2`` per row.
    """
    tri = vertices[faces[flat_f]]
    flat_p = points[rows]
    cp, feat = closest_point_triangles(flat_p, tri[:, 0], tri[:, 1], tri[:, 2])
    d2 = ((flat_p - cp) ** 2).sum(1)
    order = np.lexsort((d2, rows))                           # by row, then by distance
    first = order[np.concatenate([[0], np.flatnonzero(np.diff(rows[order])) + 1])]
    assert len(first) == n_rows
    return flat_f[first], feat[first], cp[first], d2[first]


_FEATURE_VERTS = {VERT0: (0,), VERT1: (1,), VERT2: (2,), EDGE01: (0, 1), EDGE12: (1, 2), EDGE20: (2, 0)}


def _closest_over_candidates(points, vertices, faces, cand, vn, en, fn, edge_id, ring=None, chunk=400_000):
    """Exact closest point of each of ``points`` (M, 3) over its candidate faces ``cand`` (M, K).

    When the best candidate's closest feature is a vertex or an edge, the faces around that vertex (or
    the edge's two vertices) are tried too, twice over: this finds the closest face in fans of thin
    triangles (cone tips, convex-hull fans), whose corners hold few surface samples.
    Returns ``sdf (M,)`` (sign from the closest feature's pseudo-normal, negative inside) and
    ``closest (M, 3)``.
    """
    if ring is None:
        ring = _vertex_faces(faces, len(vertices))
    start, faces_of = ring
    m, k = cand.shape
    sdf = np.empty(m)
    closest = np.empty((m, 3))
    step = max(1, chunk // k)
    for s in range(0, m, step):
        e = min(m, s + step)
        p = points[s:e]
        c = np.sort(cand[s:e], axis=1)
        keep = np.ones(c.shape, dtype=bool)
        keep[:, 1:] = c[:, 1:] != c[:, :-1]                 # each (point, face) pair once
        rows, cols = np.nonzero(keep)                        # rows ascending
        bf, bfeat, bcp, bd2 = _best_pairs(p, rows, c[rows, cols], e - s, vertices, faces)
        todo = np.flatnonzero(bfeat != FACE)
        for _ in range(2):
            if len(todo) == 0:
                break
            qr, qv = [], []                                  # (row, vertex) pairs to expand
            for code, local in _FEATURE_VERTS.items():
                sel = todo[bfeat[todo] == code]
                for i in local:
                    qr.append(sel)
                    qv.append(faces[bf[sel], i])
            qr = np.concatenate(qr)
            qv = np.concatenate(qv)
            deg = start[qv + 1] - start[qv]
            pr = np.repeat(qr, deg)
            offs = np.arange(deg.sum()) - np.repeat(np.cumsum(deg) - deg, deg)
            pf = faces_of[np.repeat(start[qv], deg) + offs]
            uniq, local_rows = np.unique(pr, return_inverse=True)
            nf, nfeat, ncp, nd2 = _best_pairs(p[uniq], local_rows, pf, len(uniq), vertices, faces)
            better = nd2 < bd2[uniq] * (1 - 1e-12)
            idx = uniq[better]
            bf[idx], bfeat[idx], bcp[idx], bd2[idx] = nf[better], nfeat[better], ncp[better], nd2[better]
            todo = idx[bfeat[idx] != FACE]
        # pseudo-normal of the closest feature
        pn = fn[bf].copy()
        for code, i in ((VERT0, 0), (VERT1, 1), (VERT2, 2)):
            sel = bfeat == code
            pn[sel] = vn[faces[bf[sel], i]]
        for code, i in ((EDGE01, 0), (EDGE12, 1), (EDGE20, 2)):
            sel = np.flatnonzero(bfeat == code)
            epn = en[edge_id[bf[sel], i]]
            # a fold (two faces back to back, seen in GRAB meshes) cancels its edge pseudo-normal: use
            # the angle-weighted normals of the edge's two vertices, which see the faces around the fold
            fold = np.linalg.norm(epn, axis=1) < 0.2
            if fold.any():
                a = vn[faces[bf[sel[fold]], i]]
                b = vn[faces[bf[sel[fold]], (i + 1) % 3]]
                epn[fold] = (a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-30)
                             + b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-30))
            pn[sel] = epn
        dist = np.sqrt(bd2)
        sdf[s:e] = np.where(_dot(p - bcp, pn) < 0, -dist, dist)
        closest[s:e] = bcp
    return sdf, closest


# --------------------------------------------------------------------------------------------------
# the grid query: trilinear interpolation, its gradient in closed form
# --------------------------------------------------------------------------------------------------
def _grid_query(points: torch.Tensor, vals: torch.Tensor, origin: torch.Tensor, pitch: float,
                with_grad: bool) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
    """:meth:`SDFGrid.query`'s arithmetic, with no autograd graph: the values (...,) at points (..., 3) (metres, the
    grid's frame; ``vals`` (X, Y, Z) in the points' dtype, ``origin`` (3,)) and, when ``with_grad``, their gradient
    with respect to the points, (3, ...) (d/dx, d/dy, d/dz; unitless).

    Inside the grid box: trilinear interpolation of the 8 corners around each point, as nested lerps (along z, then
    y, then x); its gradient is the lerps' derivatives, divided by the pitch (the continuous index is
    (p - origin) / pitch). Outside: the value at the point clamped onto the box plus the distance to the box, whose
    gradient is the unit vector from the clamped point; a coordinate that is clamped contributes no interpolation
    gradient. At a point exactly on a cell face the one-sided derivative of the upper cell is used.

    Laid out coordinate-major, (3, n) and (8, n): torch's element-wise operations that broadcast a length-3 vector
    over a (..., 3) tensor, and its sums over a length-3 last axis, are several times slower than the same work
    along a long contiguous axis."""
    shape = points.shape[:-1]
    P = points.movedim(-1, 0).reshape(3, -1).contiguous()                        # (3, n), rows contiguous
    size = torch.tensor(vals.shape, dtype=points.dtype, device=points.device)[:, None]
    g = (P - origin[:, None]) / pitch                                            # continuous index (3, n)
    gc = torch.minimum(g.clamp_min(0.0), size - 1)
    off = g - gc
    norm = ((off * off).sum(0) + 1e-30).sqrt()                                   # (n,) index units
    i0 = torch.minimum(gc.floor(), size - 2)
    t = gc - i0                                                                  # (3, n) in [0, 1]
    i0 = i0.to(torch.int32)                                                      # int32: several times faster
    ny, nz = vals.shape[1], vals.shape[2]
    base = (i0[0] * ny + i0[1]) * nz + i0[2]
    corners = torch.tensor([0, 1, nz, nz + 1, ny * nz, ny * nz + 1, (ny + 1) * nz, (ny + 1) * nz + 1],
                           dtype=torch.int32, device=points.device)
    c = vals.reshape(-1).index_select(0, (corners[:, None] + base[None]).reshape(-1)).reshape(2, 2, 2, -1)
    tx, ty, tz = t[0], t[1], t[2]
    dzc = c[:, :, 1] - c[:, :, 0]                                                # (2, 2, n)
    cz = c[:, :, 0] + tz * dzc                                                   # along z
    dyc = cz[:, 1] - cz[:, 0]                                                    # (2, n)
    cy = cz[:, 0] + ty * dyc                                                     # along y
    dxc = cy[1] - cy[0]
    value = (cy[0] + tx * dxc + norm * pitch).reshape(shape)                     # + the distance to the box
    if not with_grad:
        return value, None
    dz_y = dzc[:, 0] + ty * (dzc[:, 1] - dzc[:, 0])                              # d/dtz, lerped along y: (2, n)
    d = torch.stack([dxc, dyc[0] + tx * (dyc[1] - dyc[0]), dz_y[0] + tx * (dz_y[1] - dz_y[0])])  # d value / d t
    grad = torch.where(off == 0, d * (1.0 / pitch), off / norm)                  # (3, n)
    return value, grad.reshape(3, *shape)


class _GridQuery(torch.autograd.Function):
    """:func:`_grid_query` as a differentiable function of the points: the forward pass computes the gradient with
    the values (a few more element-wise operations), the backward pass only scales it. Autograd through the
    interpolation's ~40 operations (gathers, lerps) cost twice the forward pass; the refinement queries the grid at
    every hand vertex in every step."""

    @staticmethod
    def forward(ctx, points, vals, origin, pitch):
        value, grad = _grid_query(points, vals, origin, pitch, True)
        ctx.save_for_backward(grad)
        return value

    @staticmethod
    def backward(ctx, grad_out):
        (grad,) = ctx.saved_tensors                                              # (3, ...)
        return torch.movedim(grad * grad_out[None], 0, -1), None, None, None


# --------------------------------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------------------------------
@dataclass
class SDFGrid:
    """A signed distance grid (metres, negative inside), queried with trilinear interpolation.

    Attributes:
        values: (X, Y, Z) float32 tensor, ``values[i, j, k]`` = SDF at ``origin + pitch * (i, j, k)``.
        origin: (3,) float32 tensor, position (m) of grid point ``(0, 0, 0)``.
        pitch: grid spacing (m).
        meta: build information (resolution, padding, build time, watertight, ...).
    """

    values: torch.Tensor
    origin: torch.Tensor
    pitch: float
    meta: dict = field(default_factory=dict)

    # ---- basic properties --------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    @property
    def device(self) -> torch.device:
        return self.values.device

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) array: the grid box's min and max corner (m)."""
        lo = self.origin.detach().cpu().double().numpy()
        hi = lo + self.pitch * (np.asarray(self.shape) - 1)
        return np.stack([lo, hi])

    def to(self, device=None, dtype=None) -> "SDFGrid":
        """A copy on ``device`` (and/or with float ``dtype``); ``meta`` is shared."""
        return SDFGrid(self.values.to(device=device, dtype=dtype), self.origin.to(device=device, dtype=dtype),
                       self.pitch, self.meta)

    # ---- queries -----------------------------------------------------------------------------
    def query(self, points):
        """Signed distance (m, negative inside) at ``points``.

        Args:
            points: (..., 3) torch tensor (differentiable: gradients flow to ``points``) or numpy array
                (then a numpy array is returned, no autograd). Metres, in the mesh's frame.
        Returns: (...,) values, same dtype as ``points`` (float), on the grid's device (``points`` must be
        there too: see :meth:`to`).

        Inside the grid box: trilinear interpolation. Outside: value at the clamped point plus the
        distance to the box.
        """
        if isinstance(points, np.ndarray):
            with torch.no_grad():
                return self.query(torch.as_tensor(points, device=self.device)).cpu().numpy()
        if not torch.is_tensor(points) or points.shape[-1:] != (3,):
            raise InputError(f"points must be a (..., 3) tensor, got {type(points).__name__} with shape "
                             f"{tuple(getattr(points, 'shape', ()))}.")
        if not points.is_floating_point():
            points = points.double()
        if points.device != self.values.device:
            raise InputError(f"points are on {points.device} but the SDF grid is on {self.values.device}: "
                             f"move the grid once with grid = grid.to(points.device).")
        vals = self.values if self.values.dtype == points.dtype else self.values.to(points.dtype)
        origin = self.origin.to(device=points.device, dtype=points.dtype)
        if points.requires_grad and torch.is_grad_enabled():
            return _GridQuery.apply(points, vals, origin, self.pitch)
        return _grid_query(points, vals, origin, self.pitch, False)[0]

    __call__ = query

    # ---- persistence -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain CPU tensors and numbers: ``values``, ``origin``, ``pitch``, ``meta``."""
        return {"values": self.values.detach().cpu(), "origin": self.origin.detach().cpu(),
                "pitch": float(self.pitch), "meta": dict(self.meta)}

    def save(self, path) -> Path:
        """Write the grid to ``path`` (npz, atomically)."""
        return atomic_save_npz(path, values=self.values.detach().cpu().numpy().astype(np.float32),
                               origin=self.origin.detach().cpu().numpy().astype(np.float64),
                               pitch=np.float64(self.pitch), meta=np.array(json.dumps(self.meta)))

    @classmethod
    def load(cls, path, device="cpu") -> "SDFGrid":
        """Read a grid written by :meth:`save`. Raises :class:`DataError` naming ``path`` if it is missing
        or not such a file."""
        path = Path(path)
        if not path.is_file():
            raise DataError(f"SDF grid file {path} does not exist. Build one with sdf_grid(mesh) and .save(path).")
        try:
            with np.load(path, allow_pickle=False) as z:
                values = torch.from_numpy(np.ascontiguousarray(z["values"], dtype=np.float32))
                origin = torch.from_numpy(z["origin"].astype(np.float32))
                pitch = float(z["pitch"])
                meta = json.loads(str(z["meta"]))
        except Exception as e:  # noqa: BLE001 - any unreadable file is a data error
            raise DataError(f"SDF grid file {path} is unreadable or not an SDFGrid npz ({e}). "
                            f"Delete it and rebuild with sdf_grid(mesh).save(path).") from e
        if values.ndim != 3 or origin.shape != (3,):
            raise DataError(f"SDF grid file {path} holds values {tuple(values.shape)} / origin "
                            f"{tuple(origin.shape)}; expected (X, Y, Z) and (3,). Rebuild it.")
        return cls(values, origin, pitch, meta).to(device)


def _mesh_key(vertices: np.ndarray, faces: np.ndarray, resolution: int, padding: float) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(f"{resolution}|{padding:.6g}|v{_SDF_VERSION}".encode())
    return h.hexdigest()[:24]


def sdf_grid(mesh, resolution: int = DEFAULT_RESOLUTION, padding: float = DEFAULT_PADDING,
             cache: bool = True, device="cpu") -> SDFGrid:
    """Signed distance grid of ``mesh`` (negative inside, metres).

    Args:
        mesh: a ``trimesh.Trimesh`` (closed and outward-oriented for exact signs; see the module notes for
            open meshes).
        resolution: grid points along the longest side of the padded bounding box (>= 8). The pitch is
            ``(longest extent + 2 * padding) / (resolution - 1)``; other sides get as many points as that
            pitch needs. Default 128: a 10 cm object gets a 1.18 mm pitch, max error ~0.3-0.6 mm within
            2 cm of the surface, built in 1-3 s on 2 cores.
        padding: margin (m) around the bounding box (>= 0).
        cache: reuse a grid built for the same mesh/resolution/padding, in memory and on disk under
            ``cache_dir()/sdf`` (written atomically).
        device: device of the returned grid.
    Returns: :class:`SDFGrid`.
    """
    if not isinstance(resolution, (int, np.integer)) or resolution < 8:
        raise InputError(f"resolution must be an int >= 8 (grid points along the longest side), got {resolution!r}.")
    if not np.isfinite(padding) or padding < 0:
        raise InputError(f"padding must be a finite distance >= 0 in metres, got {padding!r}.")
    if getattr(mesh, "faces", None) is None or len(mesh.faces) == 0:
        raise InputError("mesh has no faces: sdf_grid needs a triangle mesh (trimesh.Trimesh with faces).")
    vertices, faces = _clean(mesh)
    if len(faces) == 0:
        raise InputError("mesh has only zero-area faces: sdf_grid needs a mesh with surface area.")
    key = _mesh_key(vertices, faces, int(resolution), float(padding))
    if cache:
        if key in _MEMORY_CACHE:
            return _MEMORY_CACHE[key].to(device)
        path = cache_dir() / "sdf" / f"{key}.npz"
        if path.is_file():
            try:
                grid = SDFGrid.load(path)
                _remember(key, grid)
                return grid.to(device)
            except DataError:
                log.warning("ignoring unreadable SDF cache file %s", path)
    grid = _build(vertices, faces, int(resolution), float(padding), watertight=bool(mesh.is_watertight))
    if cache:
        _remember(key, grid)
        try:
            grid.save(cache_dir() / "sdf" / f"{key}.npz")
        except OSError as e:  # a read-only cache folder must not break the build
            log.warning("could not write SDF cache: %s", e)
    return grid.to(device)


def _remember(key: str, grid: SDFGrid) -> None:
    if len(_MEMORY_CACHE) >= _MEMORY_CACHE_MAX:
        _MEMORY_CACHE.pop(next(iter(_MEMORY_CACHE)))
    _MEMORY_CACHE[key] = grid


def _regularise_signs(values: np.ndarray, pitch: float, max_minority: float = 1e-3) -> int:
    """Fix isolated sign errors in place; returns how many grid points were flipped.

    Two 6-neighbours that are both farther than ``1.75 * pitch`` from the surface cannot lie on opposite
    sides of it (the SDF is 1-Lipschitz), so each 6-connected component of such points must have one
    sign. A component whose minority sign holds fewer than ``max_minority`` of its points (defects of an
    open or folded mesh: a few dozen points) takes its majority sign. A larger minority means the
    component really spans both sides (a hole wider than the band joins inside and outside): it is
    left as computed.
    """
    from scipy import ndimage

    far = np.abs(values) > 1.75 * pitch
    labels, n = ndimage.label(far)
    if n == 0:
        return 0
    flat = labels.ravel()
    neg = (values.ravel() < 0) & (flat > 0)
    total = np.bincount(flat, minlength=n + 1)
    n_neg = np.bincount(flat, weights=neg, minlength=n + 1)
    minority = np.minimum(n_neg, total - n_neg)
    fix = (minority > 0) & (minority < max_minority * total)
    fix[0] = False
    if not fix.any():
        return 0
    want_neg = n_neg > total / 2
    sel = fix[flat]
    v = values.reshape(-1)
    wrong = sel & ((v < 0) != want_neg[flat])
    v[wrong] = -v[wrong]
    return int(wrong.sum())


def _build(vertices, faces, resolution, padding, watertight, k=8, band_voxels=2.5) -> SDFGrid:
    from scipy import ndimage
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    lo = vertices.min(0) - padding
    hi = vertices.max(0) + padding
    pitch = float((hi - lo).max() / (resolution - 1))
    dims = np.ceil((hi - lo) / pitch - 1e-9).astype(int) + 1
    origin = (lo + hi) / 2 - pitch * (dims - 1) / 2             # centre the grid on the box
    shape = tuple(int(d) for d in dims)

    def coords(flat_idx):
        return origin + pitch * np.stack(np.unravel_index(flat_idx, shape), axis=1)

    tri = vertices[faces]
    samples, sample_face = _surface_samples(tri, pitch / 2)
    # 1. narrow band = grid points within band_voxels of a voxel that holds a surface sample
    occupied = np.zeros(shape, dtype=bool)
    cell = np.clip(np.rint((samples - origin) / pitch).astype(np.int64), 0, dims - 1)
    occupied[cell[:, 0], cell[:, 1], cell[:, 2]] = True
    r = np.arange(-int(band_voxels), int(band_voxels) + 1)
    ball = (r[:, None, None] ** 2 + r[None, :, None] ** 2 + r[None, None, :] ** 2) <= band_voxels ** 2
    band = ndimage.binary_dilation(occupied, structure=ball)
    band_idx = np.flatnonzero(band)
    band_pts = coords(band_idx)
    # 2. exact closest point over the triangles of the k nearest samples; pseudo-normal sign
    tree = cKDTree(samples)
    _, nn = tree.query(band_pts, k=k, workers=-1)
    sdf_band, closest_band = _closest_over_candidates(band_pts, vertices, faces, sample_face[nn],
                                                      *_pseudo_normals(vertices, faces))
    values = np.empty(int(np.prod(dims)))
    values[band_idx] = sdf_band
    # 3. far field: closest point and sign of the nearest band point (exact EDT over the grid)
    if len(band_idx) < values.size:
        ind = ndimage.distance_transform_edt(~band, return_distances=False, return_indices=True)
        far_idx = np.flatnonzero(~band)
        nearest = np.ravel_multi_index(tuple(i.ravel()[far_idx] for i in ind), shape)
        del ind
        lookup = np.full(values.size, -1, dtype=np.int64)
        lookup[band_idx] = np.arange(len(band_idx))
        j = lookup[nearest]
        c = closest_band[j]
        # |grid point - closest point of its nearest band point|, axis by axis (no (N, 3) temporaries)
        iz = far_idx % shape[2]
        rest = far_idx // shape[2]
        iy = rest % shape[1]
        ix = rest // shape[1]
        d2 = (origin[0] + pitch * ix - c[:, 0]) ** 2
        d2 += (origin[1] + pitch * iy - c[:, 1]) ** 2
        d2 += (origin[2] + pitch * iz - c[:, 2]) ** 2
        dist = np.sqrt(d2)
        values[far_idx] = np.where(sdf_band[j] < 0, -dist, dist)
    n_flipped = _regularise_signs(values.reshape(shape), pitch)
    # diagnostic: nothing outside the mesh's bounding box can be inside the mesh
    vol = values.reshape(shape)
    lo_i = np.floor((vertices.min(0) - origin) / pitch).astype(int) - 1
    hi_i = np.ceil((vertices.max(0) - origin) / pitch).astype(int) + 1
    outside_box = np.ones(shape, dtype=bool)
    outside_box[max(lo_i[0], 0):hi_i[0] + 1, max(lo_i[1], 0):hi_i[1] + 1, max(lo_i[2], 0):hi_i[2] + 1] = False
    n_bad = int((vol[outside_box] < 0).sum())
    if n_bad:
        log.warning("SDF grid: %d grid points outside the mesh's bounding box read as inside: the mesh is "
                    "self-intersecting or partly inside out; signs near those places are unreliable", n_bad)
    elapsed = time.perf_counter() - t0
    meta = {"resolution": resolution, "padding": padding, "pitch": pitch, "dims": dims.tolist(),
            "build_seconds": round(elapsed, 3), "watertight": watertight, "n_faces": int(len(faces)),
            "n_band_points": int(len(band_idx)), "n_sign_flipped": n_flipped,
            "n_negative_outside_bbox": n_bad, "n_samples": int(len(samples)), "version": _SDF_VERSION,
            "sign": "negative inside"}
    log.info("built SDF grid %s (pitch %.2f mm) in %.2f s", dims.tolist(), pitch * 1e3, elapsed)
    return SDFGrid(torch.from_numpy(values.reshape(shape).astype(np.float32)),
                   torch.from_numpy(origin.astype(np.float32)), pitch, meta)
