"""Building blocks of the procedural object library: revolved profiles, swept tubes, rounded boxes,
boolean unions (manifold3d through trimesh) and the final clean-up. Metres; Z is up.

Every builder returns a ``trimesh.Trimesh``; :func:`finish` checks that the result is watertight and
outward-oriented and centres it on its area-weighted surface centroid.
"""
from __future__ import annotations

import numpy as np
import trimesh

#: Angular sections of revolved and swept surfaces.
SECTIONS = 64


# --------------------------------------------------------------------------------------------------
# 2-D profile pieces, (r, z) pairs for revolve
# --------------------------------------------------------------------------------------------------
def arc(center, radius: float, a0: float, a1: float, n: int = 8) -> np.ndarray:
    """(n, 2) points of a circular arc around ``center`` from angle ``a0`` to ``a1`` (radians)."""
    t = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)], axis=1)


def ellipse_arc(center, ra: float, rb: float, a0: float, a1: float, n: int = 24) -> np.ndarray:
    """(n, 2) points of an elliptical arc (semi-axes ``ra`` along r, ``rb`` along z)."""
    t = np.linspace(a0, a1, n)
    return np.stack([center[0] + ra * np.cos(t), center[1] + rb * np.sin(t)], axis=1)


def fillet(p_prev, corner, p_next, radius: float, n: int = 6) -> np.ndarray:
    """(n, 2) arc of ``radius`` rounding the polyline corner ``p_prev -> corner -> p_next``."""
    corner = np.asarray(corner, float)
    u = np.asarray(p_prev, float) - corner
    v = np.asarray(p_next, float) - corner
    u /= np.linalg.norm(u)
    v /= np.linalg.norm(v)
    half = np.arccos(np.clip(u @ v, -1.0, 1.0)) / 2
    t = radius / np.tan(half)                                  # corner -> tangent points
    bis = (u + v) / np.linalg.norm(u + v)
    centre = corner + bis * radius / np.sin(half)
    a = corner + u * t - centre
    b = corner + v * t - centre
    a0, a1 = np.arctan2(a[1], a[0]), np.arctan2(b[1], b[0])
    d = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi                 # the short way round
    return arc(centre, radius, a0, a0 + d, n)


def rounded_polyline(points, radii, n: int = 6) -> np.ndarray:
    """Polyline ``points`` (P, 2) with interior corner i rounded by ``radii[i]`` (0 = keep sharp)."""
    points = np.asarray(points, float)
    out = [points[:1]]
    for i in range(1, len(points) - 1):
        r = radii[i] if np.ndim(radii) else radii
        if r > 0:
            out.append(fillet(points[i - 1], points[i], points[i + 1], r, n))
        else:
            out.append(points[i:i + 1])
    out.append(points[-1:])
    return np.concatenate(out)


def _dedupe(profile: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    keep = np.ones(len(profile), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(profile, axis=0), axis=1) > tol
    return profile[keep]


def densify(points: np.ndarray, max_segment: float) -> np.ndarray:
    """Insert points so that no segment of the polyline ``points`` (P, D) is longer than ``max_segment``."""
    out = [points[:1]]
    for p, q in zip(points[:-1], points[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(q - p) / max_segment)))
        t = np.linspace(0, 1, k + 1)[1:, None]
        out.append(p + t * (q - p))
    return np.concatenate(out)


def revolve(profile, sections: int = SECTIONS, max_segment: float = 0.005) -> trimesh.Trimesh:
    """Solid of revolution about Z of a closed (r, z) profile.

    ``profile`` (P, 2) starts and ends on the axis (r = 0) and runs counter-clockwise in the (r, z)
    half-plane (outer surface upwards, inner surface back down), so the result encloses positive volume.
    Long profile segments are split to ``max_segment`` (m) so that triangles stay well shaped.
    """
    p = _dedupe(np.asarray(profile, dtype=np.float64))
    p[:, 0] = np.where(p[:, 0] < 1e-9, 0.0, p[:, 0])
    p = densify(p, max_segment)
    if p[0, 0] != 0 or p[-1, 0] != 0:
        raise ValueError("a revolve profile must start and end on the axis (r = 0)")
    mesh = trimesh.creation.revolve(p, sections=sections)
    return _orient(mesh)


# --------------------------------------------------------------------------------------------------
# swept tubes
# --------------------------------------------------------------------------------------------------
def _resample_path(path: np.ndarray, caps, ds: float, n_cap: int = 8):
    """Arclength samples along a polyline: uniform (``ds``) in the middle, cosine-spaced in the caps."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = cum[-1]
    c0, c1 = caps
    parts = []
    if c0 > 0:
        parts.append(c0 * (1 - np.cos(np.linspace(0, np.pi / 2, n_cap))))
    mid_n = max(2, int(np.ceil((length - c0 - c1) / ds)) + 1)
    parts.append(np.linspace(c0, length - c1, mid_n))
    if c1 > 0:
        parts.append(length - c1 * (1 - np.cos(np.linspace(0, np.pi / 2, n_cap)))[::-1])
    s = np.unique(np.concatenate(parts))
    s = s[np.concatenate([[True], np.diff(s) > 1e-3 * ds])]      # drop near-duplicates at the joins
    pts = np.stack([np.interp(s, cum, path[:, k]) for k in range(3)], axis=1)
    return s, pts, length


def tube(path, half_widths, plane_normal=(0.0, 1.0, 0.0), caps=(0.0, 0.0), closed: bool = False,
         sections: int = 32, ds: float = 0.003) -> trimesh.Trimesh:
    """A tube swept along a planar path, elliptical cross-sections, watertight.

    Args:
        path: (M, 3) polyline (metres) lying in a plane with normal ``plane_normal``.
        half_widths: (2,) or (M, 2): the section's half-width along the in-plane normal and along
            ``plane_normal``, per path point (interpolated along the arclength).
        caps: (start, end) lengths (m) of ellipsoidal end caps for an open tube; the tube ends in a
            single pole vertex at each end of the path (the cap shrinks the section to zero within it).
        closed: the path is a loop (its last point joins its first); no caps.
    """
    path = np.asarray(path, dtype=np.float64)
    b = np.asarray(plane_normal, dtype=np.float64)
    b = b / np.linalg.norm(b)
    hw = np.broadcast_to(np.asarray(half_widths, dtype=np.float64), (len(path), 2))
    if closed:
        loop = np.concatenate([path, path[:1]])
        seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(8, int(np.ceil(cum[-1] / ds)))
        s = np.linspace(0, cum[-1], n, endpoint=False)
        pts = np.stack([np.interp(s, cum, loop[:, k]) for k in range(3)], axis=1)
        hwc = np.concatenate([hw, hw[:1]])
        w = np.stack([np.interp(s, cum, hwc[:, k]) for k in range(2)], axis=1)
        tangent = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    else:
        s, pts, length = _resample_path(path, caps, ds)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        w = np.stack([np.interp(s, cum, hw[:, k]) for k in range(2)], axis=1)
        f = np.ones_like(s)
        c0, c1 = caps
        if c0 > 0:
            m = s < c0
            f[m] = np.sqrt(np.clip(1 - (1 - s[m] / c0) ** 2, 0, 1))
        if c1 > 0:
            m = s > length - c1
            f[m] = np.sqrt(np.clip(1 - (1 - (length - s[m]) / c1) ** 2, 0, 1))
        f[0] = f[-1] = 0.0
        w = w * f[:, None]
        tangent = np.gradient(pts, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(b, tangent)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    phi = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = (pts[:, None] + w[:, None, :1] * np.cos(phi)[None, :, None] * normal[:, None]
             + w[:, None, 1:] * np.sin(phi)[None, :, None] * b[None, None])
    n = sections
    j = np.arange(n)
    jn = (j + 1) % n
    faces = []
    if closed:
        rows = len(pts)
        verts = rings.reshape(-1, 3)
        for i in range(rows):
            a0, b0 = i * n, ((i + 1) % rows) * n
            faces += [np.stack([a0 + j, b0 + j, b0 + jn], 1), np.stack([a0 + j, b0 + jn, a0 + jn], 1)]
    else:
        inner = rings[1:-1]                                     # ring 0 and the last are poles
        rows = len(inner)
        verts = np.concatenate([pts[:1], inner.reshape(-1, 3), pts[-1:]])
        p0, p1 = 0, len(verts) - 1
        for i in range(rows - 1):
            a0, b0 = 1 + i * n, 1 + (i + 1) * n
            faces += [np.stack([a0 + j, b0 + j, b0 + jn], 1), np.stack([a0 + j, b0 + jn, a0 + jn], 1)]
        first, last = 1, 1 + (rows - 1) * n
        faces.append(np.stack([np.full(n, p0), first + j, first + jn], 1))
        faces.append(np.stack([np.full(n, p1), last + jn, last + j], 1))
    mesh = trimesh.Trimesh(verts, np.concatenate(faces), process=True)
    return _orient(mesh)


# --------------------------------------------------------------------------------------------------
# boxes
# --------------------------------------------------------------------------------------------------
def rounded_box(extents, edge_radius: float, corner_radius: float | None = None,
                sections: int = 16) -> trimesh.Trimesh:
    """A box of ``extents`` (x, y, z) centred at the origin with rounded edges (convex hull of tori).

    ``edge_radius`` rounds every edge; ``corner_radius`` (>= edge_radius) rounds the four vertical
    edges more, like a phone's outline.
    """
    ext = np.asarray(extents, dtype=np.float64) / 2
    rho = float(edge_radius)
    rc = float(corner_radius if corner_radius is not None else rho)
    if not (0 < rho <= rc and 2 * rc <= 2 * ext[:2].min() + 1e-12 and rho <= ext[2]):
        raise ValueError(f"rounded_box: radii {rho}, {rc} do not fit extents {tuple(2 * ext)}")
    u = np.linspace(0, 2 * np.pi, sections * 4, endpoint=False)      # around the vertical corner
    v = np.linspace(0, 2 * np.pi, sections, endpoint=False)          # around the torus tube
    uu, vv = np.meshgrid(u, v)
    rr = (rc - rho) + rho * np.cos(vv)
    torus = np.stack([rr * np.cos(uu), rr * np.sin(uu), rho * np.sin(vv)], -1).reshape(-1, 3)
    pts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                c = np.array([sx * (ext[0] - rc), sy * (ext[1] - rc), sz * (ext[2] - rho)])
                pts.append(torus + c)
    hull = trimesh.convex.convex_hull(np.concatenate(pts))
    return _orient(hull)


def box(extents, max_edge: float = 0.012) -> trimesh.Trimesh:
    """A sharp box centred at the origin, uniformly subdivided until no edge is longer than ``max_edge``."""
    return refine(trimesh.creation.box(extents=extents), max_edge)


# --------------------------------------------------------------------------------------------------
# booleans and clean-up
# --------------------------------------------------------------------------------------------------
def _require_manifold() -> None:
    try:
        import manifold3d  # noqa: F401
    except ImportError as e:
        raise ImportError("the object library's boolean unions need the 'manifold3d' package "
                          "(pip install manifold3d); it is a dependency of clickdiff_lite") from e


def union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    """Boolean union with the manifold3d engine (exact, watertight output)."""
    _require_manifold()
    return _orient(trimesh.boolean.union(list(meshes), engine="manifold"))


def difference(a: trimesh.Trimesh, *b: trimesh.Trimesh) -> trimesh.Trimesh:
    """Boolean difference ``a - b...`` with the manifold3d engine."""
    _require_manifold()
    return _orient(trimesh.boolean.difference([a, *b], engine="manifold"))


def refine(mesh: trimesh.Trimesh, max_edge: float, max_faces: int = 20000) -> trimesh.Trimesh:
    """Uniform 1-to-4 subdivision (keeps the mesh watertight) until edges are <= ``max_edge`` or one
    more round would exceed ``max_faces``."""
    while mesh.edges_unique_length.max() > max_edge and 4 * len(mesh.faces) <= max_faces:
        mesh = mesh.subdivide()
    return mesh


def _orient(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def finish(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Merge, check watertight / consistent winding / positive volume, centre on ``mesh.centroid``."""
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
    mesh = _orient(mesh)
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError(f"internal error: procedural object {name!r} is not a closed, outward-oriented mesh "
                           f"(watertight={mesh.is_watertight}, winding={mesh.is_winding_consistent}, "
                           f"volume={mesh.volume:.3g}); please report it")
    mesh.apply_translation(-mesh.centroid)
    return mesh
