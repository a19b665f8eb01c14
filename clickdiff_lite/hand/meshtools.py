"""Small triangle-mesh utilities used by the hand model, the stand-in generator and their tests (numpy).

Faces are ``(F, 3)`` integer arrays, vertices ``(V, 3)`` float arrays (metres).
"""
from __future__ import annotations

from collections import defaultdict, deque

import numpy as np

from ..errors import InputError


def edge_counts(faces) -> dict:
    """Undirected edge ``(min, max)`` -> number of faces using it."""
    F = np.asarray(faces, dtype=np.int64)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, cnt = np.unique(e, axis=0, return_counts=True)
    return {tuple(map(int, k)): int(c) for k, c in zip(uniq, cnt)}


def boundary_loops(faces) -> list:
    """Closed boundary loops (lists of vertex ids, in the faces' winding order) of a triangle mesh.

    Raises :class:`InputError` if the boundary is not a union of simple loops.
    """
    F = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    counts = edge_counts(F)
    nxt = {}
    for a, b in directed:
        if counts[(min(a, b), max(a, b))] == 1:
            if a in nxt:
                raise InputError(f"boundary vertex {a} has two outgoing boundary edges: not a simple boundary.")
            nxt[int(a)] = int(b)
    loops, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            if v not in nxt:
                raise InputError(f"boundary is open at vertex {v}.")
            v = nxt[v]
        if v != start:
            raise InputError("boundary loops are not simple.")
        loops.append(loop)
    return loops


def fan_close(faces, loop) -> np.ndarray:
    """Close a boundary ``loop`` (in winding order) with a fan from its first vertex: ``len(loop) - 2`` faces whose
    winding continues the surface's (outward stays outward). Returns ``(F + len(loop) - 2, 3)``."""
    F = np.asarray(faces, dtype=np.int64)
    L = list(loop)
    cap = [(L[0], L[i + 1], L[i]) for i in range(1, len(L) - 1)]
    return np.concatenate([F, np.asarray(cap, dtype=np.int64)])


def orient_faces(faces) -> np.ndarray:
    """Make the winding of a connected manifold mesh consistent (flood fill from face 0)."""
    F = np.asarray(faces, dtype=np.int64).copy()
    edge_faces = defaultdict(list)
    for i, (a, b, c) in enumerate(F):
        for u, v in ((a, b), (b, c), (c, a)):
            edge_faces[(min(u, v), max(u, v))].append(i)
    done = np.zeros(len(F), dtype=bool)
    for seed in range(len(F)):
        if done[seed]:
            continue
        done[seed] = True
        queue = deque([seed])
        while queue:
            i = queue.popleft()
            a, b, c = F[i]
            for u, v in ((a, b), (b, c), (c, a)):
                for j in edge_faces[(min(u, v), max(u, v))]:
                    if done[j]:
                        continue
                    x, y, z = F[j]
                    # a consistent neighbour traverses the shared edge as v -> u
                    if (u, v) in ((x, y), (y, z), (z, x)):
                        F[j] = (x, z, y)
                    done[j] = True
                    queue.append(j)
    return F


def is_consistently_oriented(faces) -> bool:
    """Every directed edge appears at most once (neighbouring faces traverse shared edges oppositely)."""
    F = np.asarray(faces, dtype=np.int64)
    d = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return len(np.unique(d, axis=0)) == len(d)


def signed_volume(vertices, faces, origin=None):
    """Signed volume (m^3) enclosed by a closed surface (positive for outward winding). Works on batches
    ``(..., V, 3)`` (numpy or torch). With ``origin`` ``(..., 3)`` the cone volumes are taken from that point,
    which makes the result exact for a surface closed by a fan from ``origin`` (see :func:`patch_volume`)."""
    F = faces
    a, b, c = vertices[..., F[:, 0], :], vertices[..., F[:, 1], :], vertices[..., F[:, 2], :]
    if origin is not None:
        o = origin[..., None, :]
        a, b, c = a - o, b - o, c - o
    if isinstance(a, np.ndarray):
        return (a * np.cross(b, c)).sum((-1, -2)) / 6.0
    import torch

    return (a * torch.cross(b, c, dim=-1)).sum((-1, -2)) / 6.0


def patch_volume(vertices, faces, boundary):
    """Volume of an open surface patch closed by a fan to the centroid of its ``boundary`` vertices.

    Because the cone apex is that centroid, the fan's triangles contribute nothing, so this is the signed volume of
    the patch's faces as seen from the centroid. Batches ``(..., V, 3)`` are fine.
    """
    origin = vertices[..., list(boundary), :].mean(-2)
    return signed_volume(vertices, faces, origin=origin)


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals ``(V, 3)``."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n = np.zeros_like(V)
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)


def adjacency(faces, n_verts: int):
    """Vertex neighbour lists (list of sorted int arrays)."""
    nb = [set() for _ in range(n_verts)]
    for a, b, c in np.asarray(faces, dtype=np.int64):
        nb[a].update((b, c))
        nb[b].update((a, c))
        nb[c].update((a, b))
    return [np.array(sorted(s), dtype=np.int64) for s in nb]


def _seg_tri_hits(p0, p1, a, b, c, eps):
    """Segments p0-p1 strictly crossing triangles abc (Moller-Trumbore), vectorised over rows."""
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = (e1 * h).sum(1)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p0 - a
    u = (s * h).sum(1) * inv
    q = np.cross(s, e1)
    v = (d * q).sum(1) * inv
    t = (e2 * q).sum(1) * inv
    return ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)


def self_intersections(vertices, faces, eps: float = 1e-9) -> np.ndarray:
    """Pairs of faces ``(P, 2)`` that intersect each other, excluding contact through shared vertices.

    Broad phase: axis-aligned boxes of all faces, overlapping pairs found with a KD-tree on box centres. Narrow phase:
    two non-coplanar triangles intersect iff an edge of one crosses the other; edges through a shared vertex are
    skipped (they touch there by construction), which keeps folds between neighbours detectable through their other
    edges.
    """
    from scipy.spatial import cKDTree

    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    T = V[F]  # (F, 3, 3)
    lo, hi = T.min(1), T.max(1)
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    r = np.linalg.norm(half, axis=1).max()
    pairs = cKDTree(centre).query_pairs(2 * r, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    overlap = np.all(np.abs(centre[i] - centre[j]) <= half[i] + half[j] + eps, axis=1)
    i, j = i[overlap], j[overlap]
    hit = np.zeros(len(i), dtype=bool)
    for A, B in ((i, j), (j, i)):
        fa, fb = F[A], F[B]
        for e0, e1 in ((0, 1), (1, 2), (2, 0)):
            va, vb = fa[:, e0], fa[:, e1]
            # skip edges that touch triangle B at a shared vertex
            shared = (va[:, None] == fb).any(1) | (vb[:, None] == fb).any(1)
            h = _seg_tri_hits(V[va], V[vb], V[fb[:, 0]], V[fb[:, 1]], V[fb[:, 2]], eps)
            hit |= h & ~shared
    return np.stack([i[hit], j[hit]], axis=1)


def closest_point_on_triangles(p, a, b, c):
    """Closest points (N, 3) on triangles (a, b, c) (each (N, 3)) to points p (N, 3) (Ericson's region tests)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    denom = np.where(np.abs(denom) < 1e-30, 1e-30, denom)
    v = vb / denom
    w = vc / denom
    out = a + ab * v[:, None] + ac * w[:, None]  # interior
    # edges
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    m_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(m_bc[:, None], b + (c - b) * np.nan_to_num(t_bc)[:, None], out)
    out = np.where(m_ac[:, None], a + ac * np.nan_to_num(t_ac)[:, None], out)
    out = np.where(m_ab[:, None], a + ab * np.nan_to_num(t_ab)[:, None], out)
    # vertices
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    return out


class SurfaceDistance:
    """Fast signed distance to a closed triangle mesh (numpy + a KD-tree).

    Candidate triangles are the ``k`` whose centroids are nearest to the point; the exact
    point-triangle distance is taken over them, and the sign comes from the angle-weighted pseudo-normal of the
    closest feature (face, edge or vertex; Baerentzen & Aanaes 2005), positive outside: the opposite of trimesh's
    convention. Exact whenever the true closest triangle is among the candidates (the tests compare it with
    ``trimesh.proximity.closest_point``).
    """

    def __init__(self, vertices, faces, k: int = 8):
        from scipy.spatial import cKDTree

        self.V = np.asarray(vertices, dtype=np.float64)
        self.F = np.asarray(faces, dtype=np.int64)
        T = self.V[self.F]
        n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        self.normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
        # vertex pseudo-normals: face normals weighted by the incident angle
        vn = np.zeros_like(self.V)
        for i in range(3):
            e1 = T[:, (i + 1) % 3] - T[:, i]
            e2 = T[:, (i + 2) % 3] - T[:, i]
            cosang = (e1 * e2).sum(1) / np.maximum(np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-30)
            np.add.at(vn, self.F[:, i], self.normals * np.arccos(np.clip(cosang, -1, 1))[:, None])
        self.vertex_normals = vn
        # edge pseudo-normals: the sum of the two incident face normals; edge i of a face joins corners i, i+1
        e = np.sort(np.stack([self.F, np.roll(self.F, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
        _, inv = np.unique(e[:, 0] * len(self.V) + e[:, 1], return_inverse=True)
        en = np.zeros((inv.max() + 1, 3))
        np.add.at(en, inv, np.repeat(self.normals, 3, axis=0))
        self.face_edges = inv.reshape(-1, 3)
        self.edge_normals = en
        self.sample_face = np.arange(len(self.F))
        self.tree = cKDTree(T.mean(1))
        self.k = k

    def __call__(self, points):
        """Signed distances (N,) in metres (positive outside) and closest surface points (N, 3)."""
        p = np.asarray(points, dtype=np.float64)
        if len(p) == 0:
            return np.zeros(0), np.zeros((0, 3))
        _, idx = self.tree.query(p, k=min(self.k, self.tree.n))
        faces = self.sample_face[idx.reshape(len(p), -1)]  # (N, k)
        N, k = faces.shape
        T = self.V[self.F[faces.ravel()]]
        pp = np.repeat(p, k, axis=0)
        cp = closest_point_on_triangles(pp, T[:, 0], T[:, 1], T[:, 2]).reshape(N, k, 3)
        d = np.linalg.norm(cp - p[:, None], axis=2)
        j = d.argmin(1)
        rows = np.arange(N)
        best, face, dist = cp[rows, j], faces[rows, j], d[rows, j]
        # which feature of the face is closest: barycentric coordinates of the closest point
        tri = self.V[self.F[face]]
        bary = _barycentric(best, tri[:, 0], tri[:, 1], tri[:, 2])
        eps = 1e-7
        normal = self.normals[face].copy()
        zero = bary < eps  # (N, 3): coordinate i ~ 0 means the point lies on the edge opposite corner i
        nz = zero.sum(1)
        on_edge = nz == 1
        # edge opposite corner i joins corners i+1, i+2, i.e. edge slot (i+1) % 3
        slot = (np.argmax(zero, axis=1) + 1) % 3
        normal[on_edge] = self.edge_normals[self.face_edges[face[on_edge], slot[on_edge]]]
        on_vertex = nz >= 2
        corner = np.argmax(bary, axis=1)
        normal[on_vertex] = self.vertex_normals[self.F[face[on_vertex], corner[on_vertex]]]
        sign = np.where(((p - best) * normal).sum(1) >= 0, 1.0, -1.0)
        return sign * dist, best


def _barycentric(p, a, b, c):
    """Barycentric coordinates (N, 3) of points p in triangles abc (all (N, 3))."""
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-40)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - v - w, v, w], axis=1)
