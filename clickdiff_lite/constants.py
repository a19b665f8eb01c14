"""Conventions shared by every module (finger order, the 61 MANO parameters, thresholds). Units: metres, radians."""
from __future__ import annotations

#: Finger order everywhere (SCM column order).
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
N_FINGERS = 5


def finger_index(finger) -> int:
    """Finger id 0..4 from an int (numpy ints too, not a bool), its digits ("3", as on the command line) or a name in
    :data:`FINGERS` (case-insensitive, spaces stripped: "Index" is 1). The library's one finger parser (re-exported
    as ``clickdiff_lite.contact.finger_index``; used by ``Click``, ``ClickSCM``, the widget, the demo and
    ``cli_types.click``); anything else is an :class:`~clickdiff_lite.errors.InputError`. Here, in the base layer,
    because the command line's parse-time checks may import nothing heavier."""
    from numbers import Integral

    from .errors import InputError

    if isinstance(finger, str):
        name = finger.strip().lower()
        if name in FINGERS:
            return FINGERS.index(name)
        if not (name.isascii() and name.isdigit()):
            raise InputError(f"finger must be one of {FINGERS} or 0..4, got {finger!r}.")
        finger = int(name)
    if isinstance(finger, bool) or not isinstance(finger, Integral):
        raise InputError(f"finger must be an int 0..4 or a name in {FINGERS}, got {finger!r} ({type(finger).__name__}).")
    if not 0 <= int(finger) < N_FINGERS:
        raise InputError(f"finger must be in 0..4 ({', '.join(f'{i} {n}' for i, n in enumerate(FINGERS))}), got {finger}.")
    return int(finger)

#: One colour per finger (RGB in [0, 1]), used by every plot and the click widget.
FINGER_COLORS = (
    (0.894, 0.102, 0.110),  # thumb  red
    (0.216, 0.494, 0.722),  # index  blue
    (0.302, 0.686, 0.290),  # middle green
    (0.596, 0.306, 0.639),  # ring   purple
    (1.000, 0.498, 0.000),  # pinky  orange
)
FINGER_HEX = tuple("#%02x%02x%02x" % tuple(round(255 * c) for c in rgb) for rgb in FINGER_COLORS)

#: smplx's MANO fingertip vertex ids, thumb..pinky (appended to the 16 MANO joints -> 21).
TIP_VERTEX_IDS = (744, 320, 443, 554, 671)

#: 21-joint order: smplx MANO order followed by the tips.
JOINT_NAMES = (
    "wrist", "index1", "index2", "index3", "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3", "ring1", "ring2", "ring3", "thumb1", "thumb2", "thumb3",
    "thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip",
)
#: Parents of the 16 MANO joints.
MANO_PARENTS = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
#: MANO joint ids (0..15) of each finger's chain, proximal to distal, in FINGERS order.
FINGER_JOINTS = ((13, 14, 15), (1, 2, 3), (4, 5, 6), (10, 11, 12), (7, 8, 9))

N_VERTS = 778
N_FACES = 1538
N_JOINTS = 21

#: Layout of the 61 MANO parameters (official ClickDiff layout).
N_MANO = 61
GLOBAL_ORIENT = slice(0, 3)
HAND_POSE = slice(3, 48)
TRANSL = slice(48, 51)
BETAS = slice(51, 61)

#: SCM threshold: an object point is touched by finger f if it lies within this of f's fingertip region.
TAU_SCM = 0.005
#: Contact threshold of the metrics (CDev pairs, Success Rate sets).
TAU_CONTACT = 0.003
#: Distance at which the contact heatmap reaches 0: heatmap = 1 - clip(d / TAU_HEATMAP, 0, 1).
TAU_HEATMAP = 0.02
#: Binary-map threshold (the paper's tau_threshold in L_C and the BM condition).
TAU_BINARY = 0.005
#: Hard cap of grasps per ``ClickDiff.generate`` call (and of ``--n`` / ``--samples`` on the command line); above
#: ``models.dual.GENERATE_CHUNK`` they are generated in chunks with a progress bar.
MAX_SAMPLES = 1024

#: Mesh file types the workbook reads (what trimesh loads as triangle meshes): objects.load_object, --object.
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")
