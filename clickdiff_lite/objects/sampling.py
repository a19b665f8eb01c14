"""Area-weighted surface sampling."""
from __future__ import annotations

import numpy as np

from ..errors import InputError


def sample_points(mesh, n: int, seed: int = 0, return_faces: bool = False):
    """``n`` points uniformly distributed over the surface of ``mesh`` (area-weighted), reproducibly.

    Args:
        mesh: ``trimesh.Trimesh`` (metres).
        n: number of points, > 0.
        seed: seed of the ``numpy.random.default_rng`` used; the same seed gives the same points.
        return_faces: also return the face index of every point.
    Returns:
        ``points (n, 3) float32`` (m), ``normals (n, 3) float32``: the unit normal of the face each point
        lies on (outward for an outward-oriented mesh such as the library's), and ``faces (n,) int64``
        if ``return_faces``.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise InputError(f"n must be a positive int (number of points), got {n!r}.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an int, got {seed!r}.")
    faces = getattr(mesh, "faces", None)
    if faces is None or len(faces) == 0:
        raise InputError("mesh has no faces: sample_points needs a triangle mesh (trimesh.Trimesh).")
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    cross = np.cross(e1, e2)
    area2 = np.linalg.norm(cross, axis=1)
    total = area2.sum()
    if not np.isfinite(total) or total <= 0:
        raise InputError("mesh has zero surface area: nothing to sample.")
    rng = np.random.default_rng(int(seed))
    cdf = np.cumsum(area2) / total
    face = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(tri) - 1)
    u, v = rng.random(n), rng.random(n)
    fold = u + v > 1                               # reflect into the triangle: uniform on its area
    u[fold], v[fold] = 1 - u[fold], 1 - v[fold]
    points = tri[face, 0] + u[:, None] * e1[face] + v[:, None] * e2[face]
    normals = cross[face] / area2[face, None]
    out = (points.astype(np.float32), normals.astype(np.float32))
    return out + (face.astype(np.int64),) if return_faces else out
