"""An implicit (distance-like) field of the stand-in hand, used to relax the structured mesh onto a smooth surface.

``field(p) < 0`` inside, ``> 0`` outside, zero on the skin; near the surface it grows roughly like a distance in
metres. It is the smooth union of the palm (superellipse sections swept along x, ended at the web line), a thenar
ellipsoid around the thumb metacarpal, and the five finger tubes (the same cross-sections as the mesh rings).
Fingers are blended into the palm but never into each other.
"""
from __future__ import annotations

import numpy as np


def smin(a, b, k):
    """Polynomial smooth minimum with blend radius ``k`` (metres)."""
    h = np.clip(k - np.abs(a - b), 0.0, None) / k
    return np.minimum(a, b) - h * h * k * 0.25


def smax(a, b, k):
    return -smin(-a, -b, k)


def _snorm(x, y, a, b, n):
    """Superellipse norm of (x, y) with semi-axes (a, b) and exponent n (1 on the curve)."""
    return ((np.abs(x) / a) ** n + (np.abs(y) / b) ** n) ** (1.0 / n)


def finger_field(fr, p):
    """Distance-like field of one finger tube (a ``_geometry.FingerFrame``) at points ``p`` (N, 3)."""
    best_s, _ = fr.chain_coords(p, proximal=0.02)
    s_c = fr.knots[3] - fr.cap_length
    s = np.minimum(best_s, s_c)
    c = fr.centre(s)
    t, u, l = fr.frame(s)
    w = p - c
    x, y, z = (w * l).sum(1), (w * u).sum(1), (w * t).sum(1)
    a, bd, bp = fr.radii(s)
    b = np.where(y > 0, bd, bp)
    rho = _snorm(x, y, a, b, fr.n)
    cap = best_s > s_c
    zc = np.clip(z, 0.0, None) / fr.cap_length
    rho = np.where(cap, np.sqrt(rho**2 + zc**2), rho)
    return (rho - 1.0) * np.minimum(a, b)


def palm_field(props, frames, p):
    """Palm: superellipse sections swept along x (``Proportions.palm_sections``), ended at the web line."""
    sec = np.asarray(props.palm_sections, dtype=np.float64)[::-1]
    x = np.clip(p[:, 0], sec[0, 0], sec[-1, 0])
    zc, yc, A, Bd, Bp, n = (np.interp(x, sec[:, 0], sec[:, i]) for i in range(1, 7))
    dy = p[:, 1] - yc
    B = np.where(dy > 0, Bd, Bp)
    d_sec = (_snorm(p[:, 2] - zc, dy, A, B, n) - 1.0) * np.minimum(A, B)
    # the distal end: between neighbouring fingers at the web crotch, at the MCPs beyond index and pinky
    zs, xs = [], []
    for f in (4, 3, 2, 1):  # increasing z
        fr = frames[f]
        zs.append(fr.P[0][2])
        xs.append(fr.P[0][0] - props.palm_end * fr.L[0])
    zs, xs = np.array(zs), np.array(xs)
    x_end = np.interp(p[:, 2], zs, xs)
    d_end = x_end - p[:, 0]
    return smax(d_sec, d_end, props.palm_end_round)


def thenar_field(props, thumb, p):
    """Ellipsoid around the thumb metacarpal (CMC -> MCP), bulging toward the palm side."""
    a0 = props.thenar_at
    s = a0 * thumb.L[0]
    c = thumb.centre(s)
    t, u, l = thumb.frame(s)
    c = c + props.thenar_offset[0] * u + props.thenar_offset[1] * l
    w = p - c
    r = np.asarray(props.thenar_radii)
    q = np.stack([(w @ t) / r[0], (w @ u) / r[1], (w @ l) / r[2]], axis=1)
    return (np.linalg.norm(q, axis=1) - 1.0) * r.min()


def hand_field(props, frames, p):
    """The whole hand's field at ``p`` (N, 3)."""
    p = np.atleast_2d(np.asarray(p, dtype=np.float64))
    palm = smin(palm_field(props, frames, p), thenar_field(props, frames[0], p), props.thenar_blend)
    out = None
    for f, fr in enumerate(frames):
        k = props.thumb_blend if f == 0 else props.finger_blend
        d = smin(palm, finger_field(fr, p), k)
        out = d if out is None else np.minimum(out, d)
    return out


def gradient(field, p, h: float = 1e-4):
    """Central-difference gradient (N, 3) of ``field`` at ``p`` (N, 3)."""
    g = np.empty_like(p)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[:, i] = (field(p + e) - field(p - e)) / (2 * h)
    return g


def project(field, p, steps: int = 3):
    """Move points onto the zero level set along the gradient (Newton steps)."""
    p = p.copy()
    for _ in range(steps):
        d = field(p)
        g = gradient(field, p)
        p -= (d / np.maximum((g * g).sum(1), 1e-12))[:, None] * g
    return p


def project_along(field, p, direction, steps: int = 4, max_step: float = 0.004):
    """Move points along fixed unit ``direction``s (N, 3) onto the zero level set (damped Newton steps)."""
    p = p.copy()
    for _ in range(steps):
        d = field(p)
        g = gradient(field, p)
        slope = (g * direction).sum(1)
        step = np.where(slope > 0.2, -d / np.maximum(slope, 0.2), -d)
        p += np.clip(step, -max_step, max_step)[:, None] * direction
    return p


def relax(V, neighbours, field, smooth_w, fixed, anchor, radial, n_iter: int = 30):
    """Alternate tangential Laplacian smoothing (per-vertex weight ``smooth_w`` in [0, 1]) and projection onto the
    field's zero set. ``radial`` vertices (tube rings) move only along the ray from their ``anchor`` (the tube axis),
    which keeps the rings planar; ``fixed`` vertices do not move."""
    V = np.asarray(V, dtype=np.float64).copy()
    nb_idx = np.concatenate(neighbours)
    nb_ptr = np.repeat(np.arange(len(neighbours)), [len(n) for n in neighbours])
    deg = np.bincount(nb_ptr, minlength=len(V)).astype(np.float64)
    fixed = np.asarray(fixed, dtype=bool)
    radial = np.asarray(radial, dtype=bool) & ~fixed
    move = ~fixed & ~radial
    w = np.asarray(smooth_w, dtype=np.float64)[:, None]
    ray = V[radial] - anchor[radial]
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    V[radial] = project_along(field, V[radial], ray, steps=8)
    for _ in range(n_iter):
        avg = np.zeros_like(V)
        np.add.at(avg, nb_ptr, V[nb_idx])
        avg /= deg[:, None]
        g = gradient(field, V)
        n = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
        lap = avg - V
        lap -= (lap * n).sum(1, keepdims=True) * n
        V[move] += (w * lap)[move]
        V[move] = project(field, V[move])
    return V
