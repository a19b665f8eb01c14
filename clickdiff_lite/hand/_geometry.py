"""Geometry of the stand-in hand: a structured mesh of generalized cylinders around a MANO-like skeleton.

Our own construction (no MANO data): a palm tube grows from the 16-vertex wrist ring to the knuckles, where it
splits into the four finger tubes (the webs between fingers are short strips of quads); the thumb tube grows out of
a hole in the palm's radial side (the thenar). Every tube is a stack of K = 10-vertex elliptical rings around its
bone chain, denser near the joints, closed by a rounded cap whose apex is the fingertip vertex. Everything is a
pure function of :class:`Proportions` and the rest skeleton (``assets/mano_rest_skeleton.json``).

Frame (MANO canonical, right hand): fingers extend toward -x, the palm faces -y (dorsal = +y), the thumb is at +z.
Units: metres.
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..constants import FINGER_JOINTS, TIP_VERTEX_IDS

SKELETON_PATH = Path(__file__).resolve().parent / "assets" / "mano_rest_skeleton.json"
K = 10  # vertices per finger ring
THETA = np.deg2rad(18.0 + 36.0 * np.arange(K))  # ring angles: 0 = lateral axis l, 90 deg = dorsal u
# joint ids (in the 21-joint order) of each finger's chain: MCP, PIP, DIP, tip (thumb: CMC, MCP, IP, tip)
CHAINS = tuple(tuple(j) + (16 + f,) for f, j in enumerate(FINGER_JOINTS))


@functools.lru_cache(maxsize=1)
def rest_skeleton() -> np.ndarray:
    """The 21 rest joints (smplx order + tips), metres, from the committed reference skeleton."""
    with open(SKELETON_PATH) as fh:
        return np.asarray(json.load(fh)["rest_positions_m"], dtype=np.float64)


#: Finger cross-sections (m), thumb..pinky: (half-width, dorsal, palmar) at (base, joint 2, joint 3, distal pad).
_PROFILE = (
    ((0.0125, 0.0102, 0.0095, 0.009), (0.01, 0.008, 0.0068, 0.0058), (0.012, 0.009, 0.0075, 0.0068)),  # thumb
    ((0.01, 0.0091, 0.0083, 0.008), (0.0085, 0.007, 0.0062, 0.0055), (0.011, 0.0082, 0.0074, 0.0072)),  # index
    ((0.0102, 0.0093, 0.0084, 0.0081), (0.0087, 0.0071, 0.0063, 0.0056), (0.0112, 0.0084, 0.0075, 0.0073)),  # middle
    ((0.0096, 0.0088, 0.008, 0.0077), (0.0083, 0.0068, 0.006, 0.0054), (0.0107, 0.008, 0.0072, 0.007)),  # ring
    ((0.0087, 0.0079, 0.0073, 0.0071), (0.0077, 0.0063, 0.0056, 0.0051), (0.0098, 0.0074, 0.0067, 0.0065)),  # pinky
)


@dataclass(frozen=True)
class Proportions:
    """Tunable shape of the stand-in (metres). Per-finger tuples are in FINGERS order (thumb..pinky).

    ``half_width``: lateral half-width at (base, joint 2, joint 3, distal pad); ``dorsal``/``palmar``: distance of
    the skin from the joint line toward the nail / the pad side at the same stations.
    """

    half_width: tuple = tuple(row[0] for row in _PROFILE)
    dorsal: tuple = tuple(row[1] for row in _PROFILE)
    palmar: tuple = tuple(row[2] for row in _PROFILE)
    thumb_roll_deg: float = 90.0  # rotation of the thumb's nail direction from +y toward +z (GRAB-tuned)
    # (cap latitude, ring angle) in degrees of the thumb vertex placed on the reference thumb tip; None = the apex
    thumb_tip_on_pad: tuple = (40.0, 270.0)
    web: float = 0.42  # how far past the MCP the webs between fingers reach (fraction of the proximal bone)
    palmar_crease: float = 0.34  # where the finger's palmar skin leaves the palm (fraction of the proximal bone)
    cap_length: float = 0.0075  # length of the rounded fingertip cap
    wrist_x: float = 0.117  # x of the wrist opening
    # palm cross-sections: x, z-centre, y-centre, half-width, dorsal, palmar half-heights, superellipse exponent
    palm_sections: tuple = (
        (0.117, 0.007, 0.006, 0.0265, 0.0155, 0.0155, 2.2),
        (0.104, 0.006, 0.006, 0.0300, 0.0155, 0.0160, 2.4),
        (0.090, 0.002, 0.005, 0.0360, 0.0145, 0.0165, 2.7),
        (0.070, -0.003, 0.004, 0.0410, 0.0130, 0.0160, 3.0),
        (0.045, -0.005, 0.003, 0.0435, 0.0120, 0.0150, 3.0),
        (0.000, -0.006, 0.002, 0.0440, 0.0110, 0.0140, 3.0),
    )
    exponent: float = 2.4  # superellipse exponent of finger cross-sections
    # implicit-surface relaxation (see _implicit.py)
    palm_end: float = 0.30  # the palm's distal end between fingers, past the MCPs (fraction of the proximal bone)
    palm_end_round: float = 0.008
    finger_blend: float = 0.006
    thumb_blend: float = 0.010
    thenar_at: float = 0.35  # thenar centre along the thumb metacarpal (fraction)
    thenar_offset: tuple = (-0.004, 0.004)  # (toward the nail u, toward the palm l) of the thenar centre
    thenar_radii: tuple = (0.020, 0.014, 0.016)  # along the bone, nail-pad, lateral
    thenar_blend: float = 0.012
    relax_iterations: int = 10
    palm_smooth: float = 0.2
    # palm pads: (x, z, sigma_x, sigma_z, depth) Gaussian bumps toward -y on the palm side
    pads: tuple = (
        (0.068, 0.030, 0.020, 0.016, 0.008),  # thenar
        (0.070, -0.035, 0.025, 0.012, 0.004),  # hypothenar
        (0.018, -0.005, 0.012, 0.035, 0.003),  # pads under the knuckles
    )


@dataclass
class MeshParts:
    """The raw structured mesh before the final vertex permutation.

    ``finger`` (V,) 0..4 or -1 (palm); ``s`` (V,) arc length along the finger's bone chain from its first joint
    (palm vertices: along the nearest finger); ``ring`` list of vertex-id arrays per finger ring.
    """

    vertices: list = field(default_factory=list)
    faces: list = field(default_factory=list)
    finger: list = field(default_factory=list)
    s: list = field(default_factory=list)
    tips: dict = field(default_factory=dict)
    wrist_ring: list = field(default_factory=list)
    free: set = field(default_factory=set)  # vertices relaxed by smoothing (junctions)
    finger_rings: dict = field(default_factory=dict)
    anchor: list = field(default_factory=list)

    def add(self, points, finger=-1, s=0.0, anchor=None) -> np.ndarray:
        """Append vertices; ``anchor`` (n, 3) or (3,) is the tube axis point each one is projected away from."""
        points = np.atleast_2d(np.asarray(points, dtype=np.float64))
        start = len(self.vertices)
        self.vertices.extend(points)
        n = len(points)
        anc = np.full((n, 3), np.nan) if anchor is None else np.broadcast_to(np.asarray(anchor, float), (n, 3))
        self.anchor.extend(anc)
        self.finger.extend([finger] * n)
        self.s.extend(np.broadcast_to(np.asarray(s, dtype=np.float64), (n,)).tolist())
        return np.arange(start, start + n)

    def quads(self, a, b) -> None:
        """Join two closed rings of equal length vertex by vertex (each quad split along its shorter diagonal)."""
        V = np.asarray(self.vertices)
        n = len(a)
        for i in range(n):
            j = (i + 1) % n
            self.quad(a[i], a[j], b[j], b[i], V)

    def quad(self, p, q, r, t, V=None) -> None:
        V = np.asarray(self.vertices) if V is None else V
        if np.linalg.norm(V[p] - V[r]) <= np.linalg.norm(V[q] - V[t]):
            self.faces += [(p, q, r), (p, r, t)]
        else:
            self.faces += [(p, q, t), (q, r, t)]

    def zipper(self, a, b, phi_a, phi_b) -> None:
        """Triangulate the band between closed rings ``a`` and ``b`` (any lengths), both ordered by increasing angle
        ``phi`` (radians, any start)."""
        pa, pb = np.mod(phi_a, 2 * np.pi), np.mod(phi_b, 2 * np.pi)
        ia, ib = int(np.argmin(pa)), int(np.argmin(pb))
        a, pa = np.roll(a, -ia), np.roll(pa, -ia)
        b, pb = np.roll(b, -ib), np.roll(pb, -ib)
        pa = np.append(pa, pa[0] + 2 * np.pi)
        pb = np.append(pb, pb[0] + 2 * np.pi)
        na, nb = len(a), len(b)
        i = j = 0
        while i < na or j < nb:
            if j >= nb or (i < na and (pa[i] + pa[i + 1]) <= (pb[j] + pb[j + 1])):
                self.faces.append((a[i % na], a[(i + 1) % na], b[j % nb]))
                i += 1
            else:
                self.faces.append((a[i % na], b[(j + 1) % nb], b[j % nb]))
                j += 1

    def fan(self, ring, apex) -> None:
        n = len(ring)
        for i in range(n):
            self.faces.append((ring[i], ring[(i + 1) % n], apex))


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _spow(c, n):
    return np.sign(c) * np.abs(c) ** (2.0 / n)


class FingerFrame:
    """Bone chain of one finger: arc length s, centre line, orthonormal frame and cross-section radii along it."""

    def __init__(self, f: int, props: Proportions, joints: np.ndarray, apex=None):
        ids = CHAINS[f]
        self.f = f
        self.P = joints[list(ids)].copy()  # (4, 3): three joints and the tip (the chain's end)
        if apex is not None:
            self.P[3] = apex
        seg = np.diff(self.P, axis=0)
        self.L = np.linalg.norm(seg, axis=1)
        self.knots = np.concatenate([[0.0], np.cumsum(self.L)])  # s of joints 1..3 and the tip
        self.dirs = seg / self.L[:, None]
        if f == 0:
            r = np.deg2rad(props.thumb_roll_deg)
            self.u_ref = np.array([0.0, np.cos(r), np.sin(r)])
        else:
            self.u_ref = np.array([0.0, 1.0, 0.0])
        st = [0.0, self.knots[1], self.knots[2], self.knots[3] - props.cap_length]
        self.st = np.array(st)
        self.hw = np.asarray(props.half_width[f])
        self.bd = np.asarray(props.dorsal[f])
        self.bp = np.asarray(props.palmar[f])
        self.n = props.exponent
        self.cap_length = props.cap_length

    def chain_coords(self, p, proximal: float = np.inf):
        """Arc length ``s`` along the bone chain and distance ``d`` to it, ``(N,)`` each, for points ``p`` (N, 3):
        the nearest of the three bone segments, the first one extended ``proximal`` metres past the base joint."""
        best_d = best_s = None
        for k in range(3):
            lo = -proximal if k == 0 else 0.0
            t = np.clip((p - self.P[k]) @ self.dirs[k], lo, self.L[k])
            d = np.linalg.norm(p - self.P[k] - t[:, None] * self.dirs[k], axis=1)
            s = self.knots[k] + t
            if best_d is None:
                best_d, best_s = d, s
            else:
                better = d < best_d
                best_d, best_s = np.where(better, d, best_d), np.where(better, s, best_s)
        return best_s, best_d

    def centre(self, s):
        s = np.asarray(s, dtype=np.float64)
        k = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, 2)
        return self.P[k] + (s - self.knots[k])[..., None] * self.dirs[k]

    def tangent(self, s, blend=0.004):
        """Bone direction smoothly blended across each joint over +-``blend``."""
        s = np.asarray(s, dtype=np.float64)
        t = np.broadcast_to(self.dirs[0], s.shape + (3,)).copy()
        for j in (1, 2):
            w = np.clip((s - self.knots[j] + blend) / (2 * blend), 0, 1)[..., None]
            w = w * w * (3 - 2 * w)
            t = t * (1 - w) + self.dirs[j] * w
        return _unit(t)

    def frame(self, s):
        t = self.tangent(s)
        u = _unit(self.u_ref - (t @ self.u_ref)[..., None] * t)
        l = np.cross(t, u)
        return t, u, l

    def radii(self, s):
        s = np.asarray(s, dtype=np.float64)
        return (np.interp(s, self.st, self.hw), np.interp(s, self.st, self.bd), np.interp(s, self.st, self.bp))

    def cap_point(self, lat_deg: float, theta_deg: float) -> np.ndarray:
        """The point of the rounded cap at latitude ``lat_deg`` (0 = cap base, 90 = apex) and ring angle."""
        s_c = self.knots[3] - self.cap_length
        c = self.centre(s_c)
        p = self.ring(s_c, theta=np.deg2rad(np.array([theta_deg])))[0]
        lat = np.deg2rad(lat_deg)
        return c + np.cos(lat) * (p - c) + self.cap_length * np.sin(lat) * self.dirs[2]

    def ring(self, s, theta=THETA, scale=1.0):
        """Points (len(theta), 3) of the cross-section at arc length ``s`` (``s`` may be per-point)."""
        s = np.broadcast_to(np.asarray(s, dtype=np.float64), theta.shape)
        c = self.centre(s)
        t, u, l = self.frame(s)
        a, bd, bp = self.radii(s)
        ct, sn = np.cos(theta), np.sin(theta)
        b = np.where(sn > 0, bd, bp)
        x = scale * a * _spow(ct, self.n)
        y = scale * b * _spow(sn, self.n)
        return c + x[:, None] * l + y[:, None] * u


def _palm_profile(props: Proportions, x, phi):
    """Palm surface point(s) at abscissa ``x`` and angle ``phi`` (0 = ulnar (-z), pi/2 = dorsal)."""
    sec = np.asarray(props.palm_sections, dtype=np.float64)[::-1]  # increasing x
    x = np.asarray(x, dtype=np.float64)
    zc, yc, A, Bd, Bp, n = (np.interp(x, sec[:, 0], sec[:, i]) for i in range(1, 7))
    c, s = np.cos(phi), np.sin(phi)
    B = np.where(s > 0, Bd, Bp)
    return np.stack([x, yc + B * _spow(s, n), zc - A * _spow(c, n)], axis=-1)


def _palm_by_arclength(props: Proportions, x, phi0, sigma):
    """Palm profile points at abscissae ``x`` (per point) whose normalised arc length from angle ``phi0`` is
    ``sigma`` in [0, 1) (increasing angle)."""
    x = np.asarray(x, dtype=np.float64)
    dense = phi0 + np.linspace(0.0, 2 * np.pi, 721)
    out = np.empty(x.shape + (3,))
    for i, (xi, si) in enumerate(zip(x.ravel(), np.ravel(sigma))):
        pts = _palm_profile(props, np.full(dense.shape, xi), dense)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        ph = np.interp(si * arc[-1], arc, dense)
        out.reshape(-1, 3)[i] = _palm_profile(props, xi, ph)
    return out


def _arclength_param(points):
    """Normalised cumulative arc length (n,) of a closed polygon, starting at 0."""
    d = np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(d)[:-1]]) / d.sum()


def _palm_angle(props: Proportions, p):
    """Inverse of :func:`_palm_profile` in the (y, z) plane (approximate, for ordering and blending)."""
    p = np.atleast_2d(p)
    sec = np.asarray(props.palm_sections, dtype=np.float64)[::-1]
    zc, yc, A, Bd, Bp = (np.interp(p[:, 0], sec[:, 0], sec[:, i]) for i in range(1, 6))
    dy = p[:, 1] - yc
    B = np.where(dy > 0, Bd, Bp)
    return np.mod(np.arctan2(dy / B, (zc - p[:, 2]) / A), 2 * np.pi)


# the finger (index into FINGERS) of each of the 28 slots of the palm's last ring, and the ring index k in it,
# in increasing palm angle: pinky ulnar side, the dorsal arcs pinky..index, index radial side, palmar index..pinky
LAST_RING = (
    [(4, 0), (4, 1), (4, 2), (4, 3), (3, 1), (3, 2), (3, 3), (2, 1), (2, 2), (2, 3), (1, 1), (1, 2), (1, 3)]
    + [(1, 4), (1, 5)]
    + [(1, 6), (1, 7), (1, 8), (2, 6), (2, 7), (2, 8), (3, 6), (3, 7), (3, 8), (4, 6), (4, 7), (4, 8), (4, 9)]
)
#: finger pairs joined by a web, and the ring indices of their facing sides ((upper, lower) of each)
WEBS = ((4, 3), (3, 2), (2, 1))  # pinky-ring, ring-middle, middle-index
THUMB_HOLE_SLOTS = (13, 14, 15, 16)  # columns of the palm rings cut out for the thumb
THUMB_HOLE_ROWS = (0, 2)  # first and last palm ring of the hole (rows of the 28-vertex rings)


@dataclass(frozen=True)
class Layout:
    """Ring placement (arc lengths, metres) and vertex budget knobs."""

    finger_s: tuple = (  # finger rings after the base loop: (station, offset in metres, or a fraction for "prox")
        ("prox", 0.33), ("prox", 0.67), ("j2", -0.0045), ("j2", 0.0), ("j2", 0.0045), ("mid2", 0.0),
        ("j3", -0.004), ("j3", 0.0), ("j3", 0.004), ("mid3", 0.0),
    )
    first_ring_lean: float = 0.45  # the first finger ring: this fraction of the way from the base loop to ring 2
    thumb_interp: tuple = (0.3, 0.62)
    thumb_flare: tuple = (0.6, 0.8)  # Hermite tangent lengths (palm side, thumb side), fractions of the chord  # transition rings between the palm's thumb hole and the first thumb ring
    thumb_s: tuple = (0.0255, 0.0305, 0.0355, 0.044, 0.0527, 0.0572, 0.0617, 0.069)
    cap_lat_deg: tuple = (40.0, 72.0)
    palm_tau: tuple = (0.0, 0.30, 0.58, 0.82)  # fractions of the way from palm_x0 to the knuckles
    palm_x0: float = 0.093
    proximal_rings: tuple = ((0.1045, 32),)  # (x, vertex count) of rings between the wrist ring and palm_x0


def _station(fr: FingerFrame, name: str, off: float, props: Proportions) -> float:
    k = fr.knots
    if name == "prox":  # a fraction of the way from the web to the first ring of the PIP
        web = props.web * k[1]
        return web + off * (k[1] - 0.0045 - web)
    return {"j2": k[1], "j3": k[2], "mid2": 0.5 * (k[1] + k[2]),
            "mid3": 0.5 * (k[2] + k[3] - props.cap_length)}[name] + off


#: ring index (angle 270 deg = the pad) and cap ring of the thumb's tip vertex: smplx's thumb tip (744) lies on the
#: pad (on real GRAB grasps it sits right at the object surface), unlike the other four tips, which are at the apex
THUMB_TIP_K = 7


def finger_frames(props: Proportions, layout: "Layout" = None) -> list:
    """The five finger frames. The thumb's chain is extended so that its pad vertex (cap ring 1, angle 270 deg) lands
    on the reference thumb tip; the other chains end at their reference tips (the cap apex)."""
    layout = layout or Layout()
    J = rest_skeleton()
    frames = [FingerFrame(f, props, J) for f in range(5)]
    T = J[16]
    apex = T.copy()
    if props.thumb_tip_on_pad is None:
        return frames
    lat, theta = props.thumb_tip_on_pad
    for _ in range(30):
        fr = FingerFrame(0, props, J, apex=apex)
        err = T - fr.cap_point(lat, theta)
        apex = apex + err
        if np.linalg.norm(err) < 1e-9:
            break
    frames[0] = FingerFrame(0, props, J, apex=apex)
    return frames


def build_mesh(props: Proportions = Proportions(), layout: Layout = Layout()) -> MeshParts:
    """Assemble the structured hand mesh (topology + initial positions)."""
    frames = finger_frames(props, layout)
    m = MeshParts()

    # --- finger base loops (fingers 1..4): dorsal at the knuckle, sides at the webs, palmar at the crease
    base = {}
    for f in range(1, 5):
        fr = frames[f]
        s_k = np.empty(K)
        s_k[[1, 2, 3]] = -0.001
        s_k[[0, 9, 4, 5]] = props.web * fr.L[0]
        s_k[[6, 7, 8]] = props.palmar_crease * fr.L[0]
        if f == 1:
            s_k[[4, 5]] = 0.004  # index radial side: the palm's radial edge
        if f == 4:
            s_k[[0, 9]] = 0.002  # pinky ulnar side: the palm's ulnar edge
        pts = fr.ring(s_k)
        base[f] = np.empty(K, dtype=np.int64)
        for k in range(K):
            base[f][k] = m.add(pts[k], finger=f, s=s_k[k], anchor=fr.centre(s_k[k]))[0]
    last = np.array([base[f][k] for f, k in LAST_RING])
    # webs: the facing side vertices of neighbouring fingers are interior to the distal face
    for fa, fb in WEBS:  # fa is ulnar of fb: fa's radial side (k=4 upper, 5 lower) faces fb's ulnar side (0, 9)
        A, B = base[fa], base[fb]
        m.quad(A[3], B[1], B[0], A[4])
        m.quad(A[4], B[0], B[9], A[5])
        m.quad(A[5], B[9], B[8], A[6])
        m.free.update([A[4], A[5], B[0], B[9]])

    # --- finger tubes
    for f in range(1, 5):
        fr = frames[f]
        prev = base[f]
        rings = [base[f]]
        s_base = np.asarray(m.s)[base[f]]
        for i, (name, off) in enumerate(layout.finger_s):
            s = _station(fr, name, off, props)
            if i == 0:  # the first ring leans back like the base loop: a row of vertices over the knuckle
                s_next = _station(fr, *layout.finger_s[1], props)
                s = s_base + layout.first_ring_lean * (s_next - s_base)
            ids = m.add(fr.ring(s), finger=f, s=s, anchor=fr.centre(s))
            m.quads(prev, ids)
            prev = ids
            rings.append(ids)
        _cap(m, fr, prev, layout, f, props)
        m.finger_rings[f] = rings

    # --- palm rings from palm_x0 to the knuckles (28 slots each)
    V = np.asarray(m.vertices)
    phi = _palm_angle(props, V[last])
    sigma = _arclength_param(V[last][:, 1:])
    xL = V[last, 0]
    x0 = layout.palm_x0
    onL = _palm_by_arclength(props, xL, phi[0], sigma)
    rows = []
    for tau in layout.palm_tau:
        xq = x0 + tau * (xL - x0)
        g = tau**2 * (3 - 2 * tau) if tau > 0 else 0.0
        g = g**1.5
        pts = _palm_by_arclength(props, xq, phi[0], sigma) + g * (V[last] - onL)
        rows.append(pts)
    # the thumb hole: drop the interior vertices of the cut block
    r0, r1 = THUMB_HOLE_ROWS
    c0, c1 = THUMB_HOLE_SLOTS[0], THUMB_HOLE_SLOTS[-1]
    ring_ids = []
    for i, pts in enumerate(rows):
        ids = np.full(len(last), -1, dtype=np.int64)
        for q in range(len(last)):
            if r0 < i < r1 and c0 < q < c1:
                continue
            ids[q] = m.add(pts[q], finger=-1, s=0.0)[0]
        ring_ids.append(ids)
    ring_ids.append(last)
    Vn = None
    for i in range(len(ring_ids) - 1):
        a, b = ring_ids[i], ring_ids[i + 1]
        n = len(a)
        for q in range(n):
            q2 = (q + 1) % n
            if r0 <= i < r1 and c0 <= q < c1:
                continue
            Vn = np.asarray(m.vertices)
            m.quad(a[q], a[q2], b[q2], b[q], Vn)
    hole = (
        [ring_ids[r0][q] for q in range(c0, c1 + 1)]
        + [ring_ids[i][c1] for i in range(r0 + 1, r1)]
        + [ring_ids[r1][q] for q in range(c1, c0 - 1, -1)]
        + [ring_ids[i][c0] for i in range(r1 - 1, r0, -1)]
    )
    m.free.update(hole)

    # --- proximal palm and the wrist ring
    prev, prev_phi = ring_ids[0], phi
    for x, n in layout.proximal_rings:
        ph = 2 * np.pi * np.arange(n) / n
        ids = m.add(_palm_profile(props, np.full(n, x), ph), finger=-1, s=0.0)
        m.zipper(prev, ids, prev_phi, ph)
        prev, prev_phi = ids, ph
    ph = 2 * np.pi * np.arange(16) / 16
    wrist = m.add(_palm_profile(props, np.full(16, props.wrist_x), ph), finger=-1, s=0.0)
    m.zipper(prev, wrist, prev_phi, ph)
    m.wrist_ring = list(wrist)

    # --- thumb tube out of the hole: transition rings interpolated between the hole and the first clean ring
    fr = frames[0]
    hole = np.asarray(hole)
    V = np.asarray(m.vertices)
    first = fr.ring(layout.thumb_s[0])
    first_ids = _align_loop(V[hole], first)
    first = first[first_ids]
    rings = []
    prev = hole
    # Hermite curves per vertex: leave the palm along its surface toward the thumb, arrive along the thumb axis
    n_palm = _loop_normal_outward(V[hole], V[hole].mean(0) - first.mean(0))
    chord = first - V[hole]
    length = np.linalg.norm(chord, axis=1, keepdims=True)
    t0 = chord - (chord @ n_palm)[:, None] * n_palm
    t0 = _unit(t0) * length * layout.thumb_flare[0]
    t1 = np.broadcast_to(fr.dirs[0], first.shape) * length * layout.thumb_flare[1]
    for tau in layout.thumb_interp:
        h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
        h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
        pts = h00 * V[hole] + h10 * t0 + h01 * first + h11 * t1
        ids = m.add(pts, finger=0, s=tau * layout.thumb_s[0])
        m.quads(prev, ids)
        m.free.update(ids)
        prev = ids
        rings.append(ids)
    for i, s in enumerate(layout.thumb_s):
        ring_pts = fr.ring(s)
        ids = m.add(ring_pts[first_ids], finger=0, s=s, anchor=fr.centre(s))
        m.quads(prev, ids)
        prev = ids
        rings.append(ids)
    _cap(m, fr, rings[-1][np.argsort(first_ids)], layout, 0, props)
    m.finger_rings[0] = [hole] + rings
    _relax(m, props, frames)
    return m


def _bumps(props: Proportions, V, mask) -> np.ndarray:
    """Padding of the palm side: thenar, hypothenar and the pads under the knuckles, as displacements toward -y
    (Gaussian bumps in (x, z), applied to palmar-side vertices only)."""
    V = np.asarray(V)
    sec = np.asarray(props.palm_sections, dtype=np.float64)[::-1]
    yc = np.interp(V[:, 0], sec[:, 0], sec[:, 2])
    Bp = np.interp(V[:, 0], sec[:, 0], sec[:, 5])
    g = np.clip((yc - V[:, 1]) / Bp, 0.0, 1.0)
    gate = g * g * (3 - 2 * g)
    dy = np.zeros(len(V))
    for x0, z0, sx, sz, amp in props.pads:
        dy += amp * np.exp(-(((V[:, 0] - x0) / sx) ** 2) - ((V[:, 2] - z0) / sz) ** 2)
    out = V.copy()
    out[mask, 1] -= (dy * gate)[mask]
    return out


def _relax(m: MeshParts, props: Proportions, frames) -> None:
    """Pad the palm and smooth the junctions (webs, the thumb's transition, the palm's last rings)."""
    from .meshtools import adjacency

    V = np.asarray(m.vertices)
    fin = np.asarray(m.finger)
    free = np.zeros(len(V), dtype=bool)
    free[list(m.free)] = True
    V = _bumps(props, V, (fin < 0) | free)
    w = np.where(free, 0.5, 0.0)
    w[fin < 0] = np.maximum(w[fin < 0], props.palm_smooth)
    for f, rings in m.finger_rings.items():
        if f > 0:
            w[rings[1]] = np.maximum(w[rings[1]], 0.25)
    w[list(m.tips.values())] = 0.0
    w[m.wrist_ring] = 0.0
    nb = adjacency(np.asarray(m.faces), len(V))
    idx = np.concatenate(nb)
    ptr = np.repeat(np.arange(len(nb)), [len(n) for n in nb])
    deg = np.bincount(ptr, minlength=len(V))[:, None].astype(np.float64)
    for it in range(props.relax_iterations):
        avg = np.zeros_like(V)
        np.add.at(avg, ptr, V[idx])
        lam = 1.0 if it % 2 == 0 else -1.04  # Taubin: a shrinking then an inflating step
        V = V + lam * w[:, None] * (avg / deg - V)
    m.vertices = list(V)


def _loop_normal_outward(loop_pts, toward) -> np.ndarray:
    """Unit normal of a (roughly planar) loop's best-fit plane, oriented against ``toward``."""
    c = loop_pts - loop_pts.mean(0)
    n = np.linalg.svd(c)[2][2]
    return -n if n @ toward > 0 else n


def _align_loop(loop_pts, ring_pts) -> np.ndarray:
    """Index array ``r`` such that ``ring_pts[r]`` runs along ``loop_pts`` (same direction, closest start)."""
    n = len(loop_pts)
    best = None
    for direction in (1, -1):
        order = np.arange(n)[::direction]
        for shift in range(n):
            r = np.roll(order, -shift)
            cost = np.linalg.norm(loop_pts - ring_pts[r], axis=1).sum()
            if best is None or cost < best[0]:
                best = (cost, r)
    return best[1]


def _cap(m: MeshParts, fr: FingerFrame, last_ring, layout: Layout, f: int, props: Proportions) -> None:
    """Rounded fingertip: rings on a half ellipsoid and the apex (the fingertip vertex) at the tip joint."""
    s_c = fr.knots[3] - fr.cap_length
    base_pts = fr.ring(s_c)
    c = fr.centre(s_c)
    t = fr.dirs[2]
    prev = last_ring
    n_prev = K
    for i, lat in enumerate(np.deg2rad(layout.cap_lat_deg)):
        n = K if i == 0 else K // 2
        theta = THETA if n == K else THETA[::2] + np.deg2rad(18.0)
        pts = fr.ring(s_c, theta=theta)
        pts = c + np.cos(lat) * (pts - c) + fr.cap_length * np.sin(lat) * t
        ids = m.add(pts, finger=f, s=s_c + fr.cap_length * np.sin(lat), anchor=c)
        if f == 0 and props.thumb_tip_on_pad is not None and abs(lat - np.deg2rad(props.thumb_tip_on_pad[0])) < 1e-9:
            k = int(np.argmin(np.abs((np.rad2deg(theta) - props.thumb_tip_on_pad[1] + 180) % 360 - 180)))
            m.tips[0] = ids[k]
        if n == n_prev:
            m.quads(prev, ids)
        else:
            m.zipper(prev, ids, THETA, theta)
        prev, n_prev = ids, n
    apex = m.add(fr.P[3], finger=f, s=fr.knots[3])[0]
    m.fan(prev, apex)
    if f != 0 or props.thumb_tip_on_pad is None:
        m.tips[f] = apex
    del base_pts
