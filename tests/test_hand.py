"""The hand model: stand-in geometry and skeleton, skinning, shape, mirror, labels, MANO loading path, GRAB fit.

Every test prints the numbers it checks (run with ``-s`` to see them).
"""
from __future__ import annotations

import json
import logging
import pickle

import numpy as np
import pytest
import torch

from clickdiff_lite.constants import FINGER_JOINTS, FINGERS, N_MANO, TIP_VERTEX_IDS
from clickdiff_lite.errors import InputError, ModelFileError
from clickdiff_lite.hand import load_hand
from clickdiff_lite.hand import meshtools as mt
from clickdiff_lite.hand.parts import finger_volumes, labels_from_weights, pad_weights
from clickdiff_lite.hand.standin import SHAPE_DIRECTIONS, flexion_axes

SKELETON = "clickdiff_lite/hand/assets/mano_rest_skeleton.json"


@pytest.fixture(scope="module")
def left():
    return load_hand("left")


def _reference():
    from clickdiff_lite.paths import REPO_ROOT

    with open(REPO_ROOT / SKELETON) as fh:
        return np.asarray(json.load(fh)["rest_positions_m"])


def _forward(h, params):
    with torch.no_grad():
        out = h(torch.as_tensor(params, dtype=torch.float32))
    return out.vertices.double().numpy(), out.joints.double().numpy()


# --- sizes, skeleton, surface -----------------------------------------------------------------------------------

def test_sizes_and_tip_ids(hand):
    v, j = _forward(hand, np.zeros((2, N_MANO)))
    print(f"\nstand-in={hand.is_standin} vertices {v.shape} joints {j.shape} faces {hand.faces.shape} "
          f"closed {hand.faces_closed.shape} tips {hand.tip_ids.tolist()}")
    assert hand.is_standin and hand.side == "right" and hand.model_path.name == "MANO_RIGHT.pkl"
    assert v.shape == (2, 778, 3) and j.shape == (2, 21, 3)
    assert hand.faces.shape == (1538, 3) and hand.faces_closed.shape == (1552, 3)
    assert tuple(hand.tip_ids) == TIP_VERTEX_IDS == (744, 320, 443, 554, 671)
    np.testing.assert_allclose(j[0, 16:], v[0, list(TIP_VERTEX_IDS)])
    assert hand.parents.tolist() == [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]


def test_rest_skeleton_matches_reference(hand):
    ref = _reference()
    err = np.linalg.norm(hand.rest_joints - ref, axis=1) * 1000
    print(f"\njoint errors (mm) max {err[:16].max():.4f}; tip errors (mm) "
          + ", ".join(f"{n} {e:.3f}" for n, e in zip(FINGERS, err[16:])))
    assert err[:16].max() <= 2.0
    assert err[16:].max() <= 5.0
    # the tips are the smplx tip vertices, and fingers point toward -x, the thumb to +z
    tips = hand.rest_vertices[hand.tip_ids]
    assert np.all(tips[1:, 0] < hand.rest_joints[[1, 4, 10, 7], 0])
    assert tips[0, 2] > 0.08


def test_committed_skeleton_is_the_shared_reference():
    from clickdiff_lite.paths import shared_dir

    s = shared_dir()
    if s is None:
        pytest.skip("../shared is absent")
    with open(s / "reference" / "mano_rest_skeleton.json") as fh:
        shared = np.asarray(json.load(fh)["rest_positions_m"])
    np.testing.assert_array_equal(_reference(), shared)


def test_surface_is_a_disk_with_the_wrist_ring_as_its_boundary(hand):
    F = hand.faces
    counts = mt.edge_counts(F)
    V, E = 778, len(counts)
    loops = mt.boundary_loops(F)
    uses = np.bincount(list(counts.values()))
    print(f"\nV-E+F = {V - E + len(F)}; boundary loops {[len(x) for x in loops]}; edges used once {uses[1]}, "
          f"twice {uses[2]}, more {uses[3:].sum() if len(uses) > 3 else 0}")
    assert V - E + len(F) == 1
    assert len(loops) == 1 and len(loops[0]) == 16
    assert sorted(loops[0]) == sorted(hand.wrist_ring.tolist())
    assert uses[1] == 16 and len(uses) == 3
    assert mt.is_consistently_oriented(F)
    assert len(np.unique(F)) == 778
    closed = hand.faces_closed
    cc = mt.edge_counts(closed)
    assert set(cc.values()) == {2} and V - len(cc) + len(closed) == 2 and mt.is_consistently_oriented(closed)
    vol = mt.signed_volume(hand.rest_vertices, closed)
    print(f"closed volume {vol * 1e6:.1f} cm^3 (positive = outward winding)")
    assert 200e-6 < vol < 600e-6


def test_no_self_intersection_at_rest(hand):
    pairs = mt.self_intersections(hand.rest_vertices, hand.faces_closed)
    # the detector is not vacuous: a fist (every finger joint at 90 degrees) drives fingers into the palm
    ax = flexion_axes(hand.rest_joints)
    pose = np.zeros((1, N_MANO))
    for j in range(1, 16):
        pose[0, 3 * j:3 * j + 3] = ax[j] * np.pi / 2
    fist, _ = _forward(hand, pose)
    fist_pairs = mt.self_intersections(fist[0], hand.faces_closed)
    print(f"\nself-intersecting face pairs: rest {len(pairs)}, fist {len(fist_pairs)}")
    assert len(pairs) == 0
    assert len(fist_pairs) > 0


def test_self_intersection_detector_on_crossing_triangles():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [1.0, 1.0, 0.0],
                  [5, 5, 5], [6, 5, 5], [5, 6, 5]], float)
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    assert mt.self_intersections(V, F).tolist() == [[0, 1]]


# --- skinning -----------------------------------------------------------------------------------------------------

def test_weights_rows_sum_to_one_and_are_smooth(hand):
    W = hand.weights
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-9)
    assert W.min() >= 0
    # smooth: the share of a vertex that moves with joint j (j and the joints after it on its finger) changes
    # little across any mesh edge, i.e. every joint's blend spans several rings
    e = np.array(list(mt.edge_counts(hand.faces)))
    worst = {}
    for chain in FINGER_JOINTS:
        for k, j in enumerate(chain):
            share = W[:, list(chain[k:])].sum(1)
            worst[j] = np.abs(share[e[:, 0]] - share[e[:, 1]]).max()
    print("\nlargest change across an edge of the weight share moving with each joint: "
          + ", ".join(f"j{j} {v:.2f}" for j, v in sorted(worst.items())))
    assert max(worst.values()) <= 0.6


def test_finger_volume_is_kept_at_90_degrees(hand):
    ax = flexion_axes(hand.rest_joints)
    pose = np.zeros((1, N_MANO))
    for j in range(1, 16):
        pose[0, 3 * j:3 * j + 3] = ax[j] * np.pi / 2
    v0, _ = _forward(hand, np.zeros((1, N_MANO)))
    v1, _ = _forward(hand, pose)
    vol0 = finger_volumes(v0[0], hand.faces, hand.finger_labels)
    vol1 = finger_volumes(v1[0], hand.faces, hand.finger_labels)
    ratio = vol1 / vol0
    print("\nfinger volume at rest (cm^3) / ratio with every finger joint flexed 90 deg: "
          + ", ".join(f"{n} {a * 1e6:.1f}/{r:.3f}" for n, a, r in zip(FINGERS, vol0, ratio)))
    assert np.all(np.abs(ratio - 1) <= 0.15)
    # the pose really bends: each fingertip moves a lot
    moved = np.linalg.norm(v1[0, hand.tip_ids] - v0[0, hand.tip_ids], axis=1)
    assert moved.min() > 0.03


def test_joint_rotation_pivots_about_the_joint(hand):
    """Rotating only the index PIP keeps the PIP in place and moves the index tip, not the other fingers."""
    ax = flexion_axes(hand.rest_joints)
    pose = np.zeros((1, N_MANO))
    pose[0, 6:9] = ax[2] * np.pi / 2
    v, j = _forward(hand, pose)
    assert np.linalg.norm(j[0, 2] - hand.rest_joints[2]) < 1e-6
    assert np.linalg.norm(j[0, 17] - hand.rest_joints[17]) > 0.02
    others = np.isin(hand.finger_labels, [2, 3, 4])
    assert np.abs(v[0, others] - hand.rest_vertices[others]).max() < 1e-6
    # flexion moves the tip toward the palm (-y)
    assert j[0, 17, 1] < hand.rest_joints[17, 1] - 0.015


# --- shape --------------------------------------------------------------------------------------------------------

def _length(joints):
    return np.linalg.norm(joints[:, 18] - joints[:, 0], axis=1)  # wrist to middle tip


def test_betas_change_size_plausibly(hand):
    rows = []
    base_v, base_j = _forward(hand, np.zeros((1, N_MANO)))
    L0 = _length(base_j)[0]
    for b in range(10):
        p = np.zeros((2, N_MANO))
        p[0, 51 + b], p[1, 51 + b] = 2.0, -2.0
        v, j = _forward(hand, p)
        dL = _length(j) / L0 - 1
        width = np.ptp(v[:, [i for i in range(778) if hand.finger_labels[i] == -1], 2], axis=1) / np.ptp(
            base_v[0, hand.finger_labels == -1, 2]) - 1
        rows.append((b, dL, width, np.abs(v - base_v).max(axis=(1, 2))))
    print("\nbeta +-2: hand length change, palm width change, largest vertex displacement (mm)")
    for b, dL, w, d in rows:
        print(f"  beta{b} ({SHAPE_DIRECTIONS[b]}): length {dL[0]:+.1%}/{dL[1]:+.1%}, width {w[0]:+.1%}/{w[1]:+.1%}, "
              f"max move {d[0] * 1000:.1f}/{d[1] * 1000:.1f} mm")
    dL0 = rows[0][1]
    assert 0.05 <= dL0[0] <= 0.15 and -0.15 <= dL0[1] <= -0.05
    assert 0.03 <= rows[1][1][0] <= 0.15  # finger length
    assert 0.03 <= rows[2][2][0] <= 0.2 and abs(rows[2][1][0]) < 0.02  # palm width, not length
    for b in range(10):
        assert rows[b][3].max() > 0.001, f"beta{b} does nothing"
        assert rows[b][3].max() < 0.02, f"beta{b} moves vertices by more than 2 cm at +-2"


def test_betas_keep_the_surface_valid(hand):
    p = np.zeros((4, N_MANO))
    p[:, 51:61] = np.random.default_rng(0).normal(0, 1.5, (4, 10))
    v, _ = _forward(hand, p)
    for i in range(4):
        assert len(mt.self_intersections(v[i], hand.faces_closed)) == 0


# --- mirror -------------------------------------------------------------------------------------------------------

def test_left_hand_mirrors_the_right(hand, left):
    from clickdiff_lite.hand.rotations import mirror_axis_angle

    rng = np.random.default_rng(1)
    pr = np.zeros((3, N_MANO))
    pr[:, :48] = rng.normal(0, 0.4, (3, 48))
    pr[:, 48:51] = rng.normal(0, 0.05, (3, 3))
    pr[:, 51:] = rng.normal(0, 1.0, (3, 10))
    pl = pr.copy()
    pl[:, :48] = mirror_axis_angle(pr[:, :48])
    pl[:, 48] *= -1
    vr, jr = _forward(hand, pr)
    vl, jl = _forward(left, pl)
    M = np.array([-1.0, 1.0, 1.0])
    err = max(np.abs(vl - vr * M).max(), np.abs(jl - jr * M).max())
    print(f"\nleft vs mirrored right: max vertex/joint difference {err:.2e} m")
    assert err < 1e-6
    assert left.side == "left" and left.model_path.name == "MANO_LEFT.pkl"
    assert mt.signed_volume(left.rest_vertices, left.faces_closed) > 0  # winding flipped: still outward
    np.testing.assert_array_equal(left.finger_labels, hand.finger_labels)


# --- labels -------------------------------------------------------------------------------------------------------

def test_labels_come_from_the_weights(hand):
    f, s, scm = labels_from_weights(hand.weights)
    np.testing.assert_array_equal(f, hand.finger_labels)
    np.testing.assert_array_equal(s, hand.segment_labels)
    np.testing.assert_array_equal(scm, hand.scm_labels)
    counts = {n: [int(((hand.finger_labels == i) & (hand.segment_labels == k)).sum()) for k in range(3)]
              for i, n in enumerate(FINGERS)}
    print(f"\npalm vertices {(hand.finger_labels == -1).sum()}; per finger (proximal, middle, distal): {counts}")
    for i in range(5):
        assert counts[FINGERS[i]][2] >= 10
        tip = hand.tip_ids[i]
        assert hand.finger_labels[tip] == i and hand.segment_labels[tip] == 2 and hand.scm_labels[tip] == i
    assert np.all((hand.scm_labels == -1) == (hand.segment_labels != 2))
    assert set(np.unique(hand.finger_labels)) == {-1, 0, 1, 2, 3, 4}
    # the distal segment is beyond the DIP (thumb: IP) along the finger
    for i, chain in enumerate(FINGER_JOINTS):
        d = hand.rest_joints[16 + i] - hand.rest_joints[chain[2]]
        proj = (hand.rest_vertices[hand.scm_labels == i] - hand.rest_joints[chain[2]]) @ d
        assert np.median(proj) > 0


def test_tgc_pads_are_on_the_palmar_side(hand):
    N = mt.vertex_normals(hand.rest_vertices, hand.faces)
    pads = pad_weights(hand.rest_vertices, hand.rest_joints, hand.scm_labels, N)
    for i, (ids, w) in enumerate(pads):
        assert len(ids) >= 4 and np.isclose(w.sum(), 1.0)
        assert np.all(hand.scm_labels[ids] == i)
    # the four fingers' pads face the palm side (-y)
    assert all(N[ids, 1].mean() < -0.5 for ids, _ in pads[1:])


# --- the torch layer ----------------------------------------------------------------------------------------------

def test_forward_is_differentiable(hand):
    p = torch.zeros(2, N_MANO)
    p[:, 3:48] = 0.3
    p.requires_grad_(True)
    out = hand(p)
    loss = out.vertices.square().sum() + out.joints[:, :, 0].sum()
    loss.backward()
    g = p.grad.abs()
    blocks = {"global_orient": g[:, 0:3], "hand_pose": g[:, 3:48], "transl": g[:, 48:51], "betas": g[:, 51:61]}
    print("\ngradient norm per block: " + ", ".join(f"{k} {v.norm():.3g}" for k, v in blocks.items()))
    assert all(v.sum() > 0 for v in blocks.values())
    assert torch.isfinite(p.grad).all()


def test_params_layout(hand):
    """transl translates everything; global_orient rotates about the wrist joint."""
    p = np.zeros((2, N_MANO))
    p[0, 48:51] = [0.1, -0.2, 0.3]
    p[1, 0:3] = [0.0, 0.0, np.pi / 2]
    v, j = _forward(hand, p)
    np.testing.assert_allclose(v[0] - hand.rest_vertices, np.broadcast_to([0.1, -0.2, 0.3], (778, 3)), atol=1e-6)
    np.testing.assert_allclose(j[1, 0], hand.rest_joints[0], atol=1e-6)
    Rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(j[1] - j[1, 0], (hand.rest_joints - hand.rest_joints[0]) @ Rz.T, atol=1e-6)


def test_bad_params_raise_input_error(hand):
    with pytest.raises(InputError, match=r"\(B, 61\).*params\[None\]"):
        hand(torch.zeros(61))
    with pytest.raises(InputError, match="got \\(2, 48\\)"):
        hand(torch.zeros(2, 48))
    with pytest.raises(InputError, match="floating"):
        hand(torch.zeros(2, 61, dtype=torch.long))
    with pytest.raises(InputError):
        hand(np.zeros((2, 61)))


def test_to_device_and_dtype(hand):
    h = load_hand("right", device="cpu")
    out = h(torch.zeros(1, N_MANO, dtype=torch.float64))
    assert out.vertices.dtype == torch.float32 and out.vertices.device.type == "cpu"
    if torch.cuda.is_available():
        hc = h.to("cuda")
        oc = hc(torch.zeros(1, N_MANO, device="cuda"))
        np.testing.assert_allclose(oc.vertices.cpu().numpy(), out.vertices.numpy(), atol=1e-6)
    assert len(list(h.parameters())) == 0  # a layer: no stray trainable tensors


# --- the stand-in file and its cache ------------------------------------------------------------------------------

def test_standin_file_has_manos_layout(hand):
    with open(hand.model_path, "rb") as fh:
        d = pickle.load(fh, encoding="latin1")
    shapes = {k: d[k].shape for k in ("v_template", "f", "J_regressor", "weights", "kintree_table", "shapedirs",
                                       "posedirs", "hands_components", "hands_mean")}
    print(f"\n{hand.model_path}: {shapes}")
    assert shapes == {"v_template": (778, 3), "f": (1538, 3), "J_regressor": (16, 778), "weights": (778, 16),
                      "kintree_table": (2, 16), "shapedirs": (778, 3, 10), "posedirs": (778, 3, 135),
                      "hands_components": (45, 45), "hands_mean": (45,)}
    assert all(isinstance(d[k], np.ndarray) for k in shapes)
    assert d["kintree_table"][0, 0] == 4294967295
    assert d["J_regressor"].min() >= 0 and np.allclose(d["J_regressor"].sum(1), 1)
    from clickdiff_lite.hand.prior import load_grasp_prior

    prior = load_grasp_prior("right")
    np.testing.assert_allclose(d["hands_components"], prior.components)
    np.testing.assert_allclose(d["hands_mean"], prior.mean)
    with open(hand.model_path.parent / "MANO_LEFT.pkl", "rb") as fh:
        dl = pickle.load(fh)
    np.testing.assert_allclose(dl["hands_mean"], load_grasp_prior("left").mean)


def test_standin_cache_is_versioned_and_deterministic(hand, tmp_path, monkeypatch):
    import time

    from clickdiff_lite.hand import standin

    folder = hand.model_path.parent
    assert folder.name.startswith(f"v{standin.GENERATOR_VERSION}-") and len(folder.name.split("-")[1]) == 12
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path))
    t = time.perf_counter()
    fresh = standin.ensure_standin()
    dt = time.perf_counter() - t
    print(f"\nbuilt a fresh stand-in in {dt:.2f} s at {fresh}")
    assert fresh.parent == tmp_path / "standin_hand" and fresh.name == folder.name
    for name in ("MANO_RIGHT.pkl", "MANO_LEFT.pkl"):
        assert (fresh / name).read_bytes() == (folder / name).read_bytes()
    assert not list(fresh.glob(".*.tmp"))
    assert dt < 20


def test_load_logs_which_model(caplog):
    with caplog.at_level(logging.INFO, logger="clickdiff_lite.hand"):
        load_hand()
    assert any("stand-in" in r.getMessage() and "NOT MANO" in r.getMessage() for r in caplog.records)


# --- the real-MANO path (a tiny fake file, not MANO) ----------------------------------------------------------------

def _fake_mano(folder, seed=0):
    """Arbitrary arrays with MANO's shapes (NOT MANO): random template, random faces, normalised random weights."""
    rng = np.random.default_rng(seed)
    W = rng.random((778, 16))
    Jr = rng.random((16, 778))
    d = {
        "v_template": rng.normal(0, 0.05, (778, 3)),
        "f": rng.integers(0, 778, (1538, 3)).astype(np.uint32),
        "J_regressor": Jr / Jr.sum(1, keepdims=True),
        "weights": W / W.sum(1, keepdims=True),
        "kintree_table": np.array([[4294967295, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], list(range(16))]),
        "shapedirs": rng.normal(0, 0.001, (778, 3, 10)),
        "posedirs": rng.normal(0, 0.001, (778, 3, 135)),
        "hands_components": np.eye(45),
        "hands_mean": np.zeros(45),
    }
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("MANO_RIGHT.pkl", "MANO_LEFT.pkl"):
        with open(folder / name, "wb") as fh:
            pickle.dump(d, fh, protocol=2)
    return d


def test_real_mano_path_with_a_tiny_fake_file(tmp_path, monkeypatch, caplog):
    d = _fake_mano(tmp_path / "mano")
    with caplog.at_level(logging.INFO, logger="clickdiff_lite.hand"):
        h = load_hand("right", model_dir=tmp_path / "mano")
    assert not h.is_standin and h.model_path == tmp_path / "mano" / "MANO_RIGHT.pkl"
    assert any("real MANO" in r.getMessage() for r in caplog.records)
    np.testing.assert_allclose(h.rest_vertices, d["v_template"], atol=1e-6)
    p = np.zeros((1, N_MANO))
    p[0, 51:61] = 1.0
    v, j = _forward(h, p)
    np.testing.assert_allclose(v[0], d["v_template"] + d["shapedirs"].sum(2), atol=1e-5)
    np.testing.assert_allclose(j[0, :16], d["J_regressor"] @ v[0], atol=1e-5)
    # the environment variable selects the same path
    monkeypatch.setenv("CLICKDIFF_MANO_DIR", str(tmp_path / "mano"))
    h2 = load_hand("left")
    assert not h2.is_standin and h2.model_path.name == "MANO_LEFT.pkl"


def test_bad_model_dir_raises_model_file_error(tmp_path):
    missing = tmp_path / "nowhere"
    with pytest.raises(ModelFileError, match=f"{missing}.*does not exist.*MANO_RIGHT.pkl"):
        load_hand(model_dir=missing)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("x")
    with pytest.raises(ModelFileError, match=f"{empty}.*no MANO_RIGHT.pkl"):
        load_hand(model_dir=empty)
    bad = tmp_path / "bad"
    d = _fake_mano(bad)
    d.pop("weights")
    with open(bad / "MANO_RIGHT.pkl", "wb") as fh:
        pickle.dump(d, fh)
    with pytest.raises(ModelFileError, match=f"{bad}.*lacks keys \\['weights'\\]"):
        load_hand(model_dir=bad)
    d = _fake_mano(bad)
    d["v_template"] = d["v_template"][:700]
    with open(bad / "MANO_LEFT.pkl", "wb") as fh:
        pickle.dump(d, fh)
    with pytest.raises(ModelFileError, match=f"{bad}.*'v_template' has shape \\(700, 3\\), expected \\(778, 3\\)"):
        load_hand("left", model_dir=bad)
    (bad / "MANO_RIGHT.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ModelFileError, match=f"{bad}.*not a readable MANO pickle"):
        load_hand(model_dir=bad)
    with pytest.raises(InputError):
        load_hand("middle")


# --- the GRAB check -----------------------------------------------------------------------------------------------

def test_surface_distance_is_exact():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    box = trimesh.creation.box((0.05, 0.03, 0.08))
    rng = np.random.default_rng(0)
    for m in (mesh, box):
        q = m.sample(300, seed=0) + rng.normal(0, 0.006, (300, 3))
        sd, _ = mt.SurfaceDistance(m.vertices, m.faces)(q)
        _, dist, _ = trimesh.proximity.closest_point(m, q)
        inside = m.contains(q)
        assert np.abs(np.abs(sd) - dist).max() < 1e-6
        assert np.all((sd < 0) == inside)


def test_standin_sits_on_real_grab_grasps(hand, grab_subset):
    from clickdiff_lite.data.grab_check import grab_contact_check

    st = grab_contact_check(hand, grab_subset, "train")
    print(f"\n{st.summary()}; penetration quartiles "
          f"{np.percentile(st.penetration_mm, 25):.2f}/{np.percentile(st.penetration_mm, 75):.2f} mm; "
          f"frames with a finger within 1 mm {np.mean(st.contact_mm < 1):.0%}")
    assert len(st.contact_mm) == 903
    assert st.median_contact_mm <= 3.0
    assert st.median_penetration_mm <= 10.0
