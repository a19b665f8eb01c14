"""The ARCTIC reader (clickdiff_lite.data.arctic) on fixtures written in ARCTIC's raw layout by this test: the
dict-of-dicts ``.mano.npy``, the (T, 7) ``.object.npy`` in millimetres, a two-part ``mesh.obj`` (mm) with its
``parts.json``. Expected values are computed here independently (scipy rotations, smplx with ARCTIC's own
``flat_hand_mean=False``), not with the reader's helpers."""
from __future__ import annotations

import contextlib
import io
import json
import os

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from clickdiff_lite.data import arctic
from clickdiff_lite.errors import DataError

T = 4


def _write_fixture(root, rng, name="box", seq="s01/box_grab_01"):
    raw = root / "raw_seqs" / seq
    raw.parent.mkdir(parents=True)
    hands = {side: dict(rot=rng.normal(0, 0.5, (T, 3)), pose=rng.normal(0, 0.2, (T, 45)),
                        trans=rng.normal(0, 0.1, (T, 3)), shape=rng.normal(0, 0.5, 10),
                        fitting_err=np.abs(rng.normal(0, 1e-3, T))) for side in ("right", "left")}
    np.save(raw.with_name(raw.name + ".mano.npy"), hands, allow_pickle=True)
    obj = np.zeros((T, 7))
    obj[:, 0] = np.linspace(0.0, 1.2, T)                  # articulation, rad
    obj[:, 1:4] = rng.normal(0, 0.7, (T, 3))              # rotation, axis-angle
    obj[:, 4:7] = rng.normal(0, 300.0, (T, 3))            # translation, mm
    np.save(raw.with_name(raw.name + ".object.npy"), obj)
    # a two-part template in mm: a base (label 1 -> parts_ids 2) and a lid (label 0 -> parts_ids 1, articulated)
    v = np.array([[0, 0, 0], [100, 0, 0], [0, 80, 0], [0, 0, 30], [100, 0, 30], [0, 80, 30]], dtype=float)
    parts = [1, 1, 1, 0, 0, 0]
    tpl = root / "meta" / "object_vtemplates" / name
    tpl.mkdir(parents=True)
    (tpl / "mesh.obj").write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "f 1 2 3\nf 4 5 6\n")
    (tpl / "parts.json").write_text(json.dumps(parts))
    return hands, obj, v, np.array(parts)


def test_units_and_articulation(tmp_path, hand):
    rng = np.random.default_rng(0)
    hands, obj, v_mm, parts = _write_fixture(tmp_path, rng)
    seq = arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean={"right": hand.hands_mean,
                                                                         "left": hand.hands_mean})
    assert seq.object_name == "box" and seq.n_frames == T
    assert np.allclose(seq.obj_trans, obj[:, 4:7] / 1000.0)     # the file holds millimetres
    assert np.allclose(seq.articulation, obj[:, 0]) and np.allclose(seq.obj_rot, obj[:, 1:4])
    v, faces, ids = arctic.object_template(tmp_path, "box")
    assert np.allclose(v, v_mm / 1000.0) and faces.shape == (2, 3) and list(ids) == list(parts + 1)
    posed = arctic.object_vertices(tmp_path, "box", seq.articulation, seq.obj_rot, seq.obj_trans)
    assert posed.shape == (T, 6, 3)
    for t in range(T):  # independently: the lid about -z by the angle, then R, then + t (metres)
        lid = Rotation.from_rotvec(np.array([0, 0, -1.0]) * obj[t, 0]).apply(v_mm[3:] / 1000.0)
        local = np.concatenate([v_mm[:3] / 1000.0, lid])
        want = Rotation.from_rotvec(obj[t, 1:4]).apply(local) + obj[t, 4:7] / 1000.0
        assert np.allclose(posed[t], want, atol=1e-9)
    # at angle 0 the lid sits where the template has it; the base never articulates
    base_only = arctic.object_vertices(tmp_path, "box", np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3)))
    assert np.allclose(base_only[0], v_mm / 1000.0)


def test_hands_mean_conversion_matches_arctics_own_mano(tmp_path, hand):
    """Our hand layer (flat_hand_mean=True) on the converted parameters gives the hand that smplx.MANO with
    ARCTIC's flat_hand_mean=False gives on ARCTIC's raw values."""
    smplx = pytest.importorskip("smplx")
    rng = np.random.default_rng(1)
    hands, _, _, _ = _write_fixture(tmp_path, rng)
    seq = arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean={"right": hand.hands_mean,
                                                                         "left": hand.hands_mean})
    assert np.abs(hand.hands_mean).max() > 0.01  # the conversion is not a no-op for this hand
    with contextlib.redirect_stdout(io.StringIO()):
        theirs = smplx.MANO(model_path=str(hand.model_path.parent), is_rhand=True, use_pca=False,
                            flat_hand_mean=False)
    r = hands["right"]
    f = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        want = theirs(global_orient=f(r["rot"]), hand_pose=f(r["pose"]), transl=f(r["trans"]),
                      betas=f(np.tile(r["shape"], (T, 1)))).vertices
        got = hand(f(seq.right)).vertices
    assert torch.allclose(got, want, atol=1e-5)
    assert np.allclose(seq.right[:, 3:48], r["pose"] + hand.hands_mean)


def test_bad_files_are_clear_errors_and_pickles_cannot_run_code(tmp_path, hand):
    hm = {"right": hand.hands_mean, "left": hand.hands_mean}
    with pytest.raises(DataError, match="raw_seqs"):
        arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean=hm)
    rng = np.random.default_rng(2)
    _write_fixture(tmp_path, rng)
    mano = tmp_path / "raw_seqs" / "s01" / "box_grab_01.mano.npy"
    sentinel = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {sentinel}",))

    arr = np.empty((), dtype=object)
    arr[()] = {"right": Evil()}
    np.save(mano, arr, allow_pickle=True)
    with pytest.raises(DataError, match="box_grab_01.mano.npy"):
        arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean=hm)
    assert not sentinel.exists()
    np.save(mano, {"right": {"rot": np.zeros((T, 3))}}, allow_pickle=True)
    with pytest.raises(DataError, match="left"):
        arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean=hm)
    (tmp_path / "meta" / "object_vtemplates" / "box" / "parts.json").write_text(json.dumps([0, 1]))
    with pytest.raises(DataError, match="parts.json"):
        arctic.object_template(tmp_path, "box")
    with pytest.raises(DataError, match="object_vtemplates"):
        arctic.object_template(tmp_path, "laptop")


# ------------------------------------------------------------------------------------ two-handed samples
def _box_obj_mm(lo, hi):
    """Vertices (mm) and faces of an axis-aligned closed box."""
    import trimesh

    b = trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))
    return np.asarray(b.vertices), np.asarray(b.faces)


#: Per frame of the fixture sequences: which hands touch (R right only, L left only, B both, N none).
MODES = "RLBNRB"


def _write_contact_fixture(root, hand, left, seqs=("s01/box_grab_01", "s02/box_use_02", "s10/box_grab_01")):
    """ARCTIC-layout sequences of a two-part box (mm) where, frame by frame (MODES), the right hand's index tip
    (vertex 320) sits 1 mm above the lid's top centre and/or the left hand's thumb tip (744) 1 mm off the base's
    -x side; a non-touching hand is 1 m away. Returns the raw arrays per sequence and the template (mm)."""
    rng = np.random.default_rng(5)
    vb, fb = _box_obj_mm((0, 0, 0), (100, 80, 30))         # base: label 1 -> parts_ids 2
    vl, fl = _box_obj_mm((0, 0, 31.5), (100, 80, 41.5))    # lid: label 0 -> parts_ids 1 (articulated)
    v = np.concatenate([vl, vb])
    f = np.concatenate([fl, fb + len(vl)])
    parts = [0] * len(vl) + [1] * len(vb)
    tpl = root / "meta" / "object_vtemplates" / "box"
    tpl.mkdir(parents=True)
    (tpl / "mesh.obj").write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v)
                                  + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    (tpl / "parts.json").write_text(json.dumps(parts))
    n = len(MODES)
    out = {}
    for seq in seqs:
        raw = root / "raw_seqs" / seq
        raw.parent.mkdir(parents=True, exist_ok=True)
        obj = np.zeros((n, 7))
        obj[:, 0] = rng.uniform(0.0, 0.4, n)                 # articulation, rad
        obj[:, 1:4] = rng.normal(0, 0.6, (n, 3))             # rotation
        obj[:, 4:7] = rng.normal(0, 400.0, (n, 3))           # translation, mm
        hands = {}
        for side, model, tip, mode_ch, target_mm, normal in (
                ("right", hand, 320, "RB", (50.0, 40.0, 41.5), (0, 0, 1.0)),
                ("left", left, 744, "LB", (0.0, 40.0, 15.0), (-1.0, 0, 0))):
            d = dict(rot=rng.normal(0, 0.5, (n, 3)), pose=rng.normal(0, 0.15, (n, 45)), trans=np.zeros((n, 3)),
                     shape=rng.normal(0, 0.3, 10), fitting_err=np.zeros(n))
            params = arctic.arctic_to_params(d["rot"], d["pose"], d["trans"], d["shape"], model.hands_mean)
            with torch.no_grad():
                tips = model(torch.as_tensor(params, dtype=torch.float32)).vertices[:, tip].double().numpy()
            for t in range(n):
                p = np.asarray(target_mm) / 1000.0 + 0.001 * np.asarray(normal)     # 1 mm off the surface
                if side == "right":  # the lid's point turns with the articulation (about -z through the origin)
                    p = Rotation.from_rotvec(np.array([0, 0, -1.0]) * obj[t, 0]).apply(p)
                world = Rotation.from_rotvec(obj[t, 1:4]).apply(p) + obj[t, 4:7] / 1000.0
                d["trans"][t] = world - tips[t] if MODES[t] in mode_ch else world + np.array([1.0, 0, 0])
            hands[side] = d
        np.save(raw.with_name(raw.name + ".mano.npy"), hands, allow_pickle=True)
        np.save(raw.with_name(raw.name + ".object.npy"), obj)
        out[seq] = (hands, obj)
    return out, v, f, np.array(parts) + 1


@pytest.fixture(scope="module")
def left_hand():
    from clickdiff_lite.hand import load_hand

    return load_hand("left")


@pytest.fixture()
def contact_fixture(tmp_path, hand, left_hand, monkeypatch):
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))
    root = tmp_path / "arctic"
    return (root,) + _write_contact_fixture(root, hand, left_hand)


def _canonical(v_mm, parts_ids, angle):
    """Independent: the template (m) with the lid (parts_ids 1) turned about -z by ``angle`` (scipy)."""
    v = v_mm / 1000.0
    v = np.where((parts_ids == 1)[:, None], Rotation.from_rotvec(np.array([0, 0, -1.0]) * angle).apply(v), v)
    return v


def test_load_samples_arctic_frames_split_frame_and_scm(contact_fixture, hand, left_hand):
    import trimesh

    from clickdiff_lite.data import BimanualSamples, load_samples
    from clickdiff_lite.data.arctic import ArcticSelection

    root, raw, v_mm, faces, parts_ids = contact_fixture
    sel = ArcticSelection(frame_step=1)
    train = load_samples("arctic", "train", n_points=1024, root=root, selection=sel)
    test = load_samples("arctic", "test", n_points=1024, root=root, selection=sel)
    assert isinstance(train, BimanualSamples) and train.scm.shape == (len(train), 1024, 10)
    # the split is by subject: s01 + s02 train, s10 test (s03 absent)
    assert {n.split("/")[0] for n in train.meta["frame_names"]} == {"s01", "s02"}
    assert {n.split("/")[0] for n in test.meta["frame_names"]} == {"s10"}
    # frames where one or both hands touch are kept, the others dropped
    want = [f"{s}/{t}" for s in ("s01/box_grab_01", "s02/box_use_02") for t in range(len(MODES)) if MODES[t] != "N"]
    assert train.meta["frame_names"] == want
    both = load_samples("arctic", "train", n_points=256, root=root, selection=ArcticSelection(frame_step=1, hands="both"))
    assert [n.rsplit("/", 1)[1] for n in both.meta["frame_names"]] == [str(t) for t in range(6) if MODES[t] == "B"] * 2
    for i, name in enumerate(train.meta["frame_names"]):
        seq, t = name.rsplit("/", 1)
        t = int(t)
        hands_raw, obj = raw[seq]
        R, tr = Rotation.from_rotvec(obj[t, 1:4]), obj[t, 4:7] / 1000.0
        canon = _canonical(v_mm, parts_ids, obj[t, 0])
        c = trimesh.Trimesh(canon, faces, process=False).centroid
        # points: metres, on the canonical (articulated) object, centred on its centroid
        pts = train.obj_points[i].double().numpy()
        _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(canon - c, faces, process=False), pts)
        assert dist.max() < 1e-6
        assert np.allclose(pts.max(0) - pts.min(0), canon.max(0) - canon.min(0), atol=0.01)  # ~0.1 m box, not mm
        assert float(train.articulation[i]) == pytest.approx(obj[t, 0], abs=1e-6)
        # both hands, independently: ARCTIC's own MANO (flat_hand_mean=False) in the world, then x -> R^T (x - t) - c
        for h, (side, model) in enumerate((("right", hand), ("left", left_hand))):
            r = hands_raw[side]
            p = torch.as_tensor(arctic.arctic_to_params(r["rot"][t:t + 1], r["pose"][t:t + 1], r["trans"][t:t + 1],
                                                        r["shape"], model.hands_mean), dtype=torch.float32)
            with torch.no_grad():
                world = model(p).vertices[0].double().numpy()
            local = R.inv().apply(world - tr) - c
            assert np.abs(train.hand_vertices[i, h].double().numpy() - local).max() < 2e-5
            with torch.no_grad():  # transl is in the object frame: the hand layer on the sample's params gives it
                again = model(train.mano[i, h][None]).vertices[0].double().numpy()
            assert np.abs(again - local).max() < 2e-5
        # SCM: columns 0-4 from the right hand, 5-9 from the left (naive: 5 mm to each finger's fingertip region)
        from scipy.spatial.distance import cdist

        for h, model in enumerate((hand, left_hand)):
            d = cdist(pts, train.hand_vertices[i, h].double().numpy())
            for f in range(5):
                ids = np.nonzero(np.asarray(model.scm_labels) == f)[0]
                naive = d[:, ids].min(1) < 0.005
                got = train.scm[i, :, 5 * h + f].numpy() > 0.5
                assert (naive != got).sum() <= 1  # float32 rounding at the 5 mm border
        mode = MODES[t]
        touch = train.touching(tau=0.005)[i].tolist()
        assert touch == [mode in "RB", mode in "LB"] == train.meta["hands_touching"][i]
        assert bool(train.scm[i, :, :5].sum() > 0) == (mode in "RB")   # a touching hand has SCM contact
        assert bool(train.scm[i, :, 5:].sum() > 0) == (mode in "LB")
        if mode == "R":
            assert train.scm[i, :, 5:].sum() == 0 and train.contact_distance[i, 1].min() > 0.5
        if mode == "L":
            assert train.scm[i, :, :5].sum() == 0 and train.contact_distance[i, 0].min() > 0.5
    # the per-hand view is single-hand GraspSamples with that hand's 5 SCM columns
    lv = train.one_hand("left")
    assert torch.equal(lv.scm, train.scm[:, :, 5:]) and torch.equal(lv.mano, train.mano[:, 1])
    assert set(train.obj_parts.unique().tolist()) == {1, 2}


def test_arctic_split_errors_and_shape_matches_reader(contact_fixture):
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.errors import InputError

    root, _, v_mm, _, parts_ids = contact_fixture
    with pytest.raises(InputError, match="subjects"):
        load_samples("arctic", "val", n_points=64, root=root)
    with pytest.raises(DataError, match="s07"):
        load_samples("arctic", "train", n_points=64, root=root, subjects=("s07",))
    with pytest.raises(DataError, match="raw_seqs"):
        load_samples("arctic", "train", n_points=64, root=root / "nowhere")
    shape = arctic.arctic_shape(root, "box")
    a, r, t = np.array([0.3, 0.9]), np.zeros((2, 3)), np.zeros((2, 3))
    ref = arctic.object_vertices(root, "box", a, r, t)
    for k in range(2):  # the ArticulatedMesh view of an ARCTIC template turns the same part by the same rotation
        assert np.allclose(shape.vertices(a[k], centered=False), ref[k], atol=1e-12)
    assert np.allclose(shape.vertices(0.0, centered=False), v_mm / 1000.0)
