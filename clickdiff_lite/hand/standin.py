"""The built-in stand-in hand: our own MANO-format model file, loadable by unchanged ``smplx.MANO``.

NOT MANO. The geometry is built by ``_geometry.py`` from anthropometric proportions around a MANO-like rest
skeleton (``assets/mano_rest_skeleton.json``); the pose space is MANO's (16 joints, same parents, axis-angle) and
the PCA pose basis comes from real GRAB grasps (``assets/grasp_prior.npz``). Results obtained with it are not
MANO results.

The generator writes MANO's pickle layout with plain numpy arrays (``MANO_RIGHT.pkl``, ``MANO_LEFT.pkl``):

============================  ================  ==========================================================
key                           shape             content
============================  ================  ==========================================================
``v_template``                (778, 3) float64  rest vertices, metres; tips at smplx's ids 744/320/443/554/671
``f``                         (1538, 3) uint32  faces, outward winding, open only at the 16-vertex wrist ring
``J_regressor``               (16, 778)         non-negative rows summing to 1; reproduces the rest skeleton
``weights``                   (778, 16)         smooth linear-blend-skinning weights, rows sum to 1
``kintree_table``             (2, 16) int64     parents (root 4294967295) / joint ids
``shapedirs``                 (778, 3, 10)      shape directions (see :data:`SHAPE_DIRECTIONS`)
``posedirs``                  (778, 3, 135)     zeros (no pose correctives)
``hands_components``          (45, 45)          PCA of real GRAB train+val finger poses (rows)
``hands_mean``                (45,)             their mean
============================  ================  ==========================================================

The left hand is the exact mirror (x -> -x, faces flipped, shape directions mirrored, pose basis mirrored).
"""
from __future__ import annotations

import hashlib
import json
import logging
import pickle
from pathlib import Path

import numpy as np

from .._io import atomic_write_bytes, atomic_write_text, cache_dir
from ..constants import FINGER_JOINTS, MANO_PARENTS, N_FACES, N_VERTS, TIP_VERTEX_IDS
from . import _geometry as G
from .meshtools import boundary_loops, fan_close, orient_faces, signed_volume
from .prior import PRIOR_PATH, load_grasp_prior

log = logging.getLogger(__name__)

#: Bump when the generator's output changes (the cache folder name also hashes the generator's sources).
GENERATOR_VERSION = 1

#: What each of the 10 betas does at +1 (roughly one population standard deviation).
SHAPE_DIRECTIONS = (
    "overall size +4 %",
    "finger length +5 % (all five)",
    "palm width +5 %",
    "thickness +6 % (fingers and palm)",
    "palm length +5 % (fingers move with their knuckles)",
    "thumb length +6 %",
    "finger thickness +6 % (fingers only)",
    "palm thickness +6 % (palm only)",
    "index-to-pinky length gradient (index +4 %, pinky -4 %)",
    "wrist girth +6 %",
)

# blend half-widths (metres) of the skinning ramps at joints 1, 2, 3 of each finger (thumb: CMC, MCP, IP)
_BLEND = ((0.016, 0.008, 0.007), (0.010, 0.0065, 0.006), (0.010, 0.0065, 0.006), (0.010, 0.0065, 0.006),
          (0.009, 0.006, 0.0055))
_BLEND_CENTRE = (0.0, 0.0, 0.0)
_WEIGHT_SMOOTHING = 6  # Laplacian smoothing passes over palm/junction weights
_MAX_CORRECTIVE = 0.0025  # deepest pose-corrective inflation at 90 degrees (metres)


def _ramp(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _chain_weights(s, f: int, knots) -> np.ndarray:
    """Skinning weights (N, 4) = (wrist, joint1, joint2, joint3) of finger ``f`` at arc length(s) ``s``."""
    s = np.asarray(s, dtype=np.float64)
    R = [_ramp((s - knots[k] + _BLEND[f][k]) / (2 * _BLEND[f][k])) for k in range(3)]
    return np.stack([1 - R[0], R[0] - R[1], R[1] - R[2], R[2]], axis=-1)


def _chain_coords(fr: "G.FingerFrame", p):
    """Arc length along the finger chain (extended proximally without limit) and distance to it, for points (N, 3)."""
    return fr.chain_coords(p)


def skinning_weights(V, finger, s, faces, frames, tube_fixed) -> np.ndarray:
    """LBS weights (V, 16).

    Tube vertices of a finger get the chain ramps at their ring's arc length. Palm vertices get each finger's ramp at
    their projection on that finger's chain, shared among fingers by a Gaussian partition on the distance to each
    chain (sigma 12 mm), so that the knuckles and the thenar follow their fingers. Then the palm and junction weights
    are smoothed over the mesh (``tube_fixed`` vertices are kept) and rows normalised.
    """
    from .meshtools import adjacency

    V = np.asarray(V)
    n = len(V)
    W = np.zeros((n, 16))
    finger = np.asarray(finger)
    s = np.asarray(s)
    coords = [_chain_coords(fr, V) for fr in frames]
    d_all = np.stack([c[1] for c in coords])  # (5, V)
    part = np.exp(-((d_all - d_all.min(0)) / 0.012) ** 2)
    part /= part.sum(0)
    for f, fr in enumerate(frames):
        jid = (0,) + tuple(FINGER_JOINTS[f])
        on = finger == f
        cw = _chain_weights(s[on], f, fr.knots)
        for c, j in enumerate(jid):
            W[on, j] += cw[:, c]
        pal = finger < 0
        cw = _chain_weights(coords[f][0][pal], f, fr.knots) * part[f, pal][:, None]
        for c, j in enumerate(jid):
            W[pal, j] += cw[:, c]
    W /= W.sum(1, keepdims=True)
    nb = adjacency(faces, n)
    idx = np.concatenate(nb)
    ptr = np.repeat(np.arange(n), [len(x) for x in nb])
    deg = np.bincount(ptr, minlength=n)[:, None].astype(np.float64)
    keep = np.asarray(tube_fixed, dtype=bool)
    for _ in range(_WEIGHT_SMOOTHING):
        avg = np.zeros_like(W)
        np.add.at(avg, ptr, W[idx])
        W = np.where(keep[:, None], W, 0.5 * W + 0.5 * avg / deg)
    W[W < 1e-6] = 0.0
    return W / W.sum(1, keepdims=True)


def joint_regressor(V, joints, k: int = 20) -> np.ndarray:
    """Rows (16, V) of non-negative weights on each joint's ``k`` nearest vertices, summing to 1, that reproduce
    ``joints`` (16, 3) exactly (as evenly spread as possible: a bounded least-squares problem)."""
    from scipy.optimize import lsq_linear

    V = np.asarray(V, dtype=np.float64)
    out = np.zeros((len(joints), len(V)))
    big = 1e3
    for j, p in enumerate(joints):
        idx = np.argsort(np.linalg.norm(V - p, axis=1))[:k]
        A = np.vstack([np.eye(k) * 1e-2, big * V[idx].T, big * np.ones((1, k))])
        b = np.concatenate([np.full(k, 1e-2 / k), big * p, [big]])
        w = lsq_linear(A, b, bounds=(0.0, np.inf), method="bvls").x
        out[j, idx] = w / w.sum()
    return out


def flexion_axes(rest_joints) -> np.ndarray:
    """Rest-frame flexion axes (16, 3) of the 15 finger joints (row 0, the wrist, is zero).

    A joint flexes its bone toward the pad: for the four fingers the pad faces the palm (-y), for the thumb the index
    finger's PIP; the axis is ``bone x pad`` so that a positive rotation flexes. For joints whose parent is at rest
    these are also the local axes MANO's axis-angle uses.
    """
    J = np.asarray(rest_joints, dtype=np.float64)
    axes = np.zeros((16, 3))
    for f, chain in enumerate(FINGER_JOINTS):
        pts = [J[j] for j in chain] + [J[16 + f]]
        for k, j in enumerate(chain):
            t = pts[k + 1] - pts[k]
            t /= np.linalg.norm(t)
            pad = np.array([0.0, -1.0, 0.0]) if f else J[2] - pts[k]
            pad = pad - (pad @ t) * t
            a = np.cross(t, pad / np.linalg.norm(pad))
            axes[j] = a / np.linalg.norm(a)
    return axes


def _bend_one(V, W, J, j, angle, parents=MANO_PARENTS):
    """Vertices (V, 3) after linear blend skinning with only joint ``j`` rotated by ``angle`` about its flexion axis."""
    from .rotations import axis_angle_to_rotmat

    desc = {j}
    for k in range(16):
        if parents[k] in desc:
            desc.add(k)
    R = axis_angle_to_rotmat(flexion_axes(J)[j] * angle)
    J = J[:16]
    moved = (V - J[j]) @ R.T + J[j]
    w = W[:, sorted(desc)].sum(1, keepdims=True)
    return V + w * (moved - V)


def pose_correctives(V, F, W, J) -> np.ndarray:
    """Pose blend shapes (V, 3, 135) that keep each finger's volume when a joint bends.

    Linear blend skinning loses volume at a bent joint. For every finger joint j we add an inflation along the rest
    normals over the joint's blend zone (``4 a (1 - a)``, with ``a`` the share of a vertex's weight that moves with the
    joint), driven by the pose feature ``1 - cos(theta_j) = (3 - trace R_j) / 2`` (MANO's features are the entries of
    ``R_j - I``; we use the diagonal ones), and calibrate its depth (at most ``_MAX_CORRECTIVE``) so that bending that
    joint alone by 90 degrees keeps its finger's volume. ``J`` is (21, 3): joints and tips. The diagonal features are
    unchanged by the left-right mirror, so the left hand only mirrors the displacements.
    """
    from .meshtools import patch_volume, vertex_normals
    from .parts import finger_patches, labels_from_weights

    N = vertex_normals(V, F)
    labels = labels_from_weights(W)[0]
    patches = finger_patches(F, labels)
    P = np.zeros((len(V), 3, 135))
    for f, chain in enumerate(FINGER_JOINTS):
        Ff, bnd = patches[f]
        vol0 = patch_volume(V, Ff, bnd)
        for k, j in enumerate(chain):
            a = W[:, [j] + [c for c in chain if c > j]].sum(1)  # the share of each vertex that moves with j
            d = (4.0 * a * (1.0 - a))[:, None] * N  # the blend zone of joint j, metres per metre of depth
            bent0 = patch_volume(_bend_one(V, W, J, j, np.pi / 2), Ff, bnd)
            bent1 = patch_volume(_bend_one(V + 1e-3 * d, W, J, j, np.pi / 2), Ff, bnd)
            depth = np.clip((vol0 - bent0) / max((bent1 - bent0) / 1e-3, 1e-12), 0.0, _MAX_CORRECTIVE)
            log.debug("pose corrective joint %d: depth %.2f mm", j, depth * 1e3)
            for i in range(3):
                P[:, :, 9 * (j - 1) + 4 * i] = -0.5 * depth * d
    return P


def _axial(fr, p):
    """Per-point arc length and centre-line point of finger ``fr`` (uses the closest chain point)."""
    s, _ = _chain_coords(fr, p)
    return s, fr.centre(np.clip(s, 0.0, fr.knots[3]))


def shape_directions(V, W, J, frames, props) -> np.ndarray:
    """Ten shape directions (V, 3, 10) in metres per unit beta (see :data:`SHAPE_DIRECTIONS`).

    Each direction is built from simple fields (scale about the origin, lengthen a finger chain about its first
    joint, widen/thicken about the palm's mid-surface or a finger's axis) blended by the skinning weights, so joints
    (regressed from the vertices) and surface move together and the result stays smooth.
    """
    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    D = np.zeros((n, 3, 10))
    wrist_w = W[:, 0]
    sec = np.asarray(props.palm_sections)[::-1]
    yc = np.interp(V[:, 0], sec[:, 0], sec[:, 2])
    zc_mid = float(np.mean([J[j][2] for j in (1, 4, 7, 10)]))
    x_wrist = J[0][0]

    def finger_w(f):
        return W[:, list(FINGER_JOINTS[f])].sum(1)

    def lengthen(f, k):
        """Scale finger f's chain by (1 + k) about its first joint, along each segment."""
        fr = frames[f]
        d = np.zeros((n, 3))
        for c, j in enumerate(FINGER_JOINTS[f]):
            Jj = J[j]
            t = fr.dirs[c]
            axial = ((V - Jj) @ t)[:, None] * t
            d += W[:, j][:, None] * k * ((Jj - fr.P[0]) + axial)
        return d

    def thicken(f, k):
        fr = frames[f]
        _, c = _axial(fr, V)
        return finger_w(f)[:, None] * k * (V - c)

    def anchor_shift(axis, k, centre):
        """Move palm vertices by k (coordinate - centre) along ``axis``; fingers move rigidly with their base."""
        d = np.zeros((n, 3))
        d[:, axis] = wrist_w * k * (V[:, axis] - centre)
        for f in range(5):
            base = J[FINGER_JOINTS[f][0]]
            d[:, axis] += finger_w(f) * k * (base[axis] - centre)
        return d

    D[:, :, 0] = 0.04 * V
    D[:, :, 1] = sum(lengthen(f, 0.05) for f in range(5))
    D[:, :, 2] = anchor_shift(2, 0.05, zc_mid)
    palm_thick = np.zeros((n, 3))
    palm_thick[:, 1] = wrist_w * (V[:, 1] - yc)
    D[:, :, 3] = sum(thicken(f, 0.06) for f in range(5)) + 0.06 * palm_thick
    D[:, :, 4] = anchor_shift(0, 0.05, x_wrist)
    D[:, :, 5] = lengthen(0, 0.06)
    D[:, :, 6] = sum(thicken(f, 0.06) for f in range(5))
    D[:, :, 7] = 0.06 * palm_thick
    D[:, :, 8] = sum(lengthen(f, k) for f, k in ((1, 0.04), (2, 0.015), (3, -0.015), (4, -0.04)))
    girth = _ramp((V[:, 0] - 0.080) / 0.025)[:, None]
    radial = V - np.array([0.0, J[0][1], J[0][2]])
    radial[:, 0] = 0.0
    D[:, :, 9] = 0.06 * girth * radial
    return D


def _cache_key() -> str:
    h = hashlib.sha256()
    h.update(str(GENERATOR_VERSION).encode())
    here = Path(__file__).resolve().parent
    for name in ("standin.py", "_geometry.py", "meshtools.py", "rotations.py"):  # the code the files come from
        h.update((here / name).read_bytes())
    h.update(G.SKELETON_PATH.read_bytes())
    h.update(PRIOR_PATH.read_bytes())
    return h.hexdigest()[:12]


def build_standin(props: "G.Proportions" = None, layout: "G.Layout" = None) -> dict:
    """Build the right-hand stand-in model as a dict in MANO's pickle layout (plain numpy arrays)."""
    props = props or G.Proportions()
    layout = layout or G.Layout()
    m = G.build_mesh(props, layout)
    V = np.asarray(m.vertices, dtype=np.float64)
    F = orient_faces(np.asarray(m.faces, dtype=np.int64))
    loop = boundary_loops(F)
    if len(loop) != 1 or len(loop[0]) != 16:
        raise RuntimeError(f"stand-in generator: expected one 16-vertex wrist loop, got {[len(x) for x in loop]}")
    if signed_volume(V, fan_close(F, loop[0])) < 0:
        F = F[:, ::-1].copy()
    if len(V) != N_VERTS or len(F) != N_FACES:
        raise RuntimeError(f"stand-in generator produced {len(V)} vertices / {len(F)} faces, "
                           f"expected {N_VERTS} / {N_FACES}")
    # final permutation: fingertip apexes to smplx's tip ids, the rest in construction order
    perm = np.full(N_VERTS, -1, dtype=np.int64)  # perm[new] = old
    tips_old = [m.tips[f] for f in range(5)]
    for f, new in enumerate(TIP_VERTEX_IDS):
        perm[new] = tips_old[f]
    rest = [i for i in range(N_VERTS) if i not in set(tips_old)]
    perm[perm < 0] = rest
    inv = np.empty_like(perm)
    inv[perm] = np.arange(N_VERTS)
    V = V[perm]
    F = inv[F]
    finger = np.asarray(m.finger)[perm]
    s = np.asarray(m.s)[perm]
    frames = G.finger_frames(props, layout)
    # tube vertices away from the palm keep their exact chain weights
    tube_fixed = np.zeros(N_VERTS, dtype=bool)
    for f in range(5):
        on = finger == f
        start = frames[f].knots[1] * (0.5 if f else 0.0) + (0.0245 if f == 0 else 0.0)
        tube_fixed |= on & (s >= start)
    W = skinning_weights(V, finger, s, F, frames, tube_fixed)
    J16 = G.rest_skeleton()[:16]
    Jreg = joint_regressor(V, J16)
    D = shape_directions(V, W, Jreg @ V, frames, props)
    J21 = np.concatenate([Jreg @ V, V[list(TIP_VERTEX_IDS)]])
    P = pose_correctives(V, F, W, J21)
    prior = load_grasp_prior("right")
    kintree = np.array([[4294967295] + list(MANO_PARENTS[1:]), list(range(16))], dtype=np.int64)
    return {
        "v_template": V,
        "f": F.astype(np.uint32),
        "J_regressor": Jreg,
        "J": Jreg @ V,
        "weights": W,
        "kintree_table": kintree,
        "shapedirs": D,
        "posedirs": P,
        "hands_components": prior.components.copy(),
        "hands_mean": prior.mean.copy(),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
        "standin": f"clickdiff_lite stand-in hand v{GENERATOR_VERSION} (NOT MANO)",
    }


def mirror_model(model: dict) -> dict:
    """The left hand of a right-hand model dict: x -> -x, faces flipped, shape directions and pose basis mirrored."""
    from .rotations import mirror_axis_angle

    out = dict(model)
    M = np.array([-1.0, 1.0, 1.0])
    out["v_template"] = model["v_template"] * M
    out["J"] = model["J"] * M
    out["f"] = model["f"][:, ::-1].copy()
    out["shapedirs"] = model["shapedirs"] * M[None, :, None]
    # pose correctives: the mirrored hand's features are the entries of M R M - I; the diagonal ones (the only ones
    # the stand-in uses) are unchanged, so only the displacements mirror
    diag = np.zeros(135, dtype=bool)
    for j in range(15):
        diag[9 * j + np.array([0, 4, 8])] = True
    if np.any(model["posedirs"][:, :, ~diag]):
        raise NotImplementedError("mirroring off-diagonal pose correctives is not implemented")
    out["posedirs"] = model["posedirs"] * M[None, :, None]
    out["hands_components"] = mirror_axis_angle(model["hands_components"])
    out["hands_mean"] = mirror_axis_angle(model["hands_mean"])
    return out


def standin_dir() -> Path:
    """The cache folder of the current generator: ``cache_dir()/standin_hand/v<version>-<hash>/``."""
    return cache_dir() / "standin_hand" / f"v{GENERATOR_VERSION}-{_cache_key()}"


_STANDIN_FILES = ("MANO_RIGHT.pkl", "MANO_LEFT.pkl")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _standin_problem(folder: Path) -> str | None:
    """Why the cached stand-in in ``folder`` cannot be used (None if it can): a file missing, or a file whose
    SHA-256 differs from the one the generator recorded in ``manifest.json`` (truncated, damaged or replaced).
    Nothing is unpickled before this check passes."""
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return None if not folder.exists() else f"{manifest} is missing"
    try:
        digests = json.loads(manifest.read_text()).get("sha256", {})
    except (ValueError, OSError) as e:
        return f"{manifest} is unreadable ({e})"
    for name in _STANDIN_FILES:
        p = folder / name
        if not p.is_file():
            return f"{p} is missing"
        if name not in digests:
            return f"{manifest} records no SHA-256 for {name} (written by an older version)"
        if _sha256(p) != digests[name]:
            return f"{p} does not match its recorded SHA-256 (truncated, damaged or replaced)"
    return None


def ensure_standin() -> Path:
    """Build the stand-in model files once (atomically) and return their folder.

    The folder's ``manifest.json`` records each file's SHA-256; a cached file that no longer matches (a truncated
    or damaged pickle, a file someone replaced) is never unpickled: it is rebuilt, with one warning naming it.
    """
    folder = standin_dir()
    manifest = folder / "manifest.json"
    if manifest.is_file():
        problem = _standin_problem(folder)
        if problem is None:
            return folder
        log.warning("stand-in hand cache: %s; rebuilding it in %s (a few seconds)", problem, folder)
    log.info("building the stand-in hand model in %s", folder)
    right = build_standin()
    left = mirror_model(right)
    folder.mkdir(parents=True, exist_ok=True)
    blobs = {"MANO_RIGHT.pkl": pickle.dumps(right, protocol=4), "MANO_LEFT.pkl": pickle.dumps(left, protocol=4)}
    for name, blob in blobs.items():
        atomic_write_bytes(folder / name, blob)
    atomic_write_text(manifest, json.dumps({
        "what": "clickdiff_lite stand-in hand in MANO's pickle layout. NOT MANO.",
        "generator_version": GENERATOR_VERSION, "key": _cache_key(),
        "shape_directions": list(SHAPE_DIRECTIONS),
        "sha256": {name: hashlib.sha256(blob).hexdigest() for name, blob in blobs.items()},
    }, indent=1))
    return folder
