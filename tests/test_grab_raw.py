"""Raw GRAB sequences (grab/sN/*.npz + tools/object_meshes) read into the GrabNet reader's format.

The fixtures are written here in GRAB's raw layout with made-up numbers and procedural meshes (no licensed
content): every top-level entry is a 0-d object array holding a dict, as GRAB's own files are.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from clickdiff_lite.data import grab
from clickdiff_lite.data.grab import RawSelection, load_grab, load_grab_raw, select_frames
from clickdiff_lite.errors import DataError, InputError

T = 40


def _sequence(obj: str, sbj: str, n_obj_verts: int, seed: int, left_at=None, lift_from=10, touch=(15, 36)):
    """A fake GRAB sequence dict: object lifted from frame ``lift_from``, thumb + index touching in ``touch``."""
    rng = np.random.default_rng(seed)
    contact = np.zeros((T, n_obj_verts), np.int32)
    a, b = touch
    contact[a:b, :60] = 53        # right thumb tip region (ids 53-55)
    contact[a:b, 60:120] = 41     # right index (ids 41-43)
    contact[a:b, 120:130] = 22    # right palm
    if left_at is not None:
        contact[left_at, 200:210] = 26  # a left-hand finger: the frame is not a right-hand-only grasp
    z = np.where(np.arange(T) >= lift_from, 0.01 * (np.arange(T) - lift_from + 1), 0.0)
    obj_t = np.stack([0.3 + 0.001 * np.arange(T), -0.1 + np.zeros(T), 0.8 + z], 1)
    params_r = {
        "global_orient": rng.normal(0, 0.5, (T, 3)), "hand_pose": rng.normal(0, 0.5, (T, 24)),
        "transl": obj_t + rng.normal(0, 0.05, (T, 3)), "fullpose": rng.normal(0, 0.2, (T, 45)),
    }
    return {
        "gender": np.array("male", dtype=object), "sbj_id": np.array(sbj, dtype=object),
        "obj_name": np.array(obj, dtype=object), "motion_intent": np.array("lift", dtype=object),
        "framerate": np.array(120.0), "n_frames": np.array(T), "n_comps": np.array(24),
        "rhand": np.array({"params": params_r, "vtemp": f"tools/subject_meshes/male/{sbj}_rhand.ply"}, dtype=object),
        "lhand": np.array({"params": params_r, "vtemp": f"tools/subject_meshes/male/{sbj}_lhand.ply"}, dtype=object),
        "object": np.array({"params": {"global_orient": rng.normal(0, 1.0, (T, 3)), "transl": obj_t},
                            "object_mesh": f"tools/object_meshes/contact_meshes/{obj}.ply"}, dtype=object),
        "contact": np.array({"object": contact, "body": np.zeros((T, 4), np.int32)}, dtype=object),
    }


@pytest.fixture()
def raw_root(tmp_path):
    """A raw GRAB folder: 'cubesmall' (train, 2 subjects), 'mug' (test), procedural meshes."""
    root = tmp_path / "GRAB"
    mesh_dir = root / "tools" / "object_meshes" / "contact_meshes"
    mesh_dir.mkdir(parents=True)
    meshes = {"cubesmall": trimesh.creation.box((0.05, 0.05, 0.05)),
              "mug": trimesh.creation.cylinder(radius=0.04, height=0.1, sections=48)}
    for name, m in meshes.items():
        m = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(m.vertices, m.faces, 0.01))
        m.export(mesh_dir / f"{name}.ply")
    nv = {k: len(trimesh.load(mesh_dir / f"{k}.ply", process=False).vertices) for k in meshes}
    for sbj, seq, obj, seed, left in (("s1", "cubesmall_lift", "cubesmall", 0, 30), ("s2", "cubesmall_pass_1", "cubesmall", 1, None),
                                      ("s1", "mug_drink_2", "mug", 2, None)):
        (root / "grab" / sbj).mkdir(parents=True, exist_ok=True)
        np.savez(root / "grab" / sbj / f"{seq}.npz", **_sequence(obj, sbj, nv[obj], seed, left_at=left))
    return root


def test_frame_selection_rules(raw_root):
    seq = grab._read_sequence(raw_root / "grab" / "s1" / "cubesmall_lift.npz")
    keep = select_frames(seq, RawSelection(frame_step=5))
    # every 5th frame; touching in 15..35, lifted from 10 on; left hand at 30 -> excluded
    assert keep.tolist() == [15, 20, 25, 35]
    assert select_frames(seq, RawSelection(frame_step=5, right_only=False)).tolist() == [15, 20, 25, 30, 35]
    assert select_frames(seq, RawSelection(frame_step=1, min_finger_vertices=61)).tolist() == []  # 60 < 61
    assert select_frames(seq, RawSelection(frame_step=5, max_per_sequence=2)).tolist() == [15, 35]


def test_raw_reader_matches_the_grabnet_format(raw_root):
    frames = load_grab_raw(raw_root, "train", RawSelection(frame_step=5))
    assert frames.layout == "raw" and set(frames.obj_names) == {"cubesmall"}
    assert len(frames) == 4 + 5  # s1 (left hand at 30) + s2
    assert frames.frame_names[0] == "train/data/s1/cubesmall_lift/15.npz"
    assert grab.object_name_from_frame(frames.frame_names[0], ["cubesmall"]) == "cubesmall"
    assert frames.params.shape == (9, 61) and frames.params.dtype == np.float32
    seq = grab._read_sequence(raw_root / "grab" / "s1" / "cubesmall_lift.npz")
    hp, op = seq["rhand"]["params"], seq["object"]["params"]
    np.testing.assert_allclose(frames.params[0, 0:3], hp["global_orient"][15], atol=1e-6)
    np.testing.assert_allclose(frames.params[0, 3:48], hp["fullpose"][15], atol=1e-6)
    np.testing.assert_allclose(frames.params[0, 48:51], hp["transl"][15] - op["transl"][15], atol=1e-6)
    assert (frames.params[:, 51:] == 0).all()
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(frames.obj_rotmat[0], Rotation.from_rotvec(op["global_orient"][15]).as_matrix(), atol=1e-6)
    assert (frames.obj_transl == 0).all()
    assert frames.mesh_path("cubesmall").name == "cubesmall.ply"
    test = load_grab(raw_root, "test", selection=RawSelection(frame_step=5))
    assert set(test.obj_names) == {"mug"} and len(test) == 5
    with pytest.raises(DataError, match="no raw GRAB frame of split 'val'"):
        load_grab(raw_root, "val")


def test_raw_samples_equal_the_world_frame_grasp(raw_root, tmp_path, monkeypatch):
    """Centring on the object changes nothing: distances/SCM equal those of the world-frame hand and object."""
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))
    from clickdiff_lite.contact import contact_distance
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.hand import load_hand
    from clickdiff_lite.objects import sample_points

    hand = load_hand()
    s = load_samples("grab", "test", n_points=128, root=raw_root, hand=hand, progress=False)
    assert len(s) == 2 and s.objects == ["mug"] and s.meta["layout"] == "raw"  # default stride 10: frames 20, 30
    seq = grab._read_sequence(raw_root / "grab" / "s1" / "mug_drink_2.npz")
    t_idx = [int(n.rsplit("/", 1)[1].split(".")[0]) for n in s.meta["frame_names"]]
    hp, op = seq["rhand"]["params"], seq["object"]["params"]
    world = torch.zeros(len(t_idx), 61)
    world[:, 0:3] = torch.as_tensor(hp["global_orient"][t_idx])
    world[:, 3:48] = torch.as_tensor(hp["fullpose"][t_idx])
    world[:, 48:51] = torch.as_tensor(hp["transl"][t_idx])
    with torch.no_grad():
        hv = hand(world.float()).vertices
    tpl, _ = sample_points(trimesh.load(raw_root / "tools/object_meshes/contact_meshes/mug.ply", process=False), 128, seed=0)
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(op["global_orient"][t_idx]).as_matrix()
    pts = torch.as_tensor(np.einsum("nj,sjk->snk", tpl, R) + op["transl"][t_idx][:, None], dtype=torch.float32)
    d = contact_distance(pts, hv)
    assert (d - s.contact_distance).abs().max() < 1e-5


def test_raw_layout_errors(tmp_path, raw_root):
    with pytest.raises(DataError, match="does not exist"):
        load_grab(tmp_path / "nowhere", "train")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="neither GRAB layout.*grabnet_<split>.npz.*grab/s1..s10"):
        load_grab(tmp_path / "empty", "train")
    bad = tmp_path / "nomesh"
    (bad / "grab" / "s1").mkdir(parents=True)
    with pytest.raises(DataError, match=r"contact_meshes.*expected raw GRAB's layout"):
        load_grab(bad, "train")
    # a sequence file without the hand parameters GRAB stores
    seq = _sequence("cubesmall", "s3", 300, 3)
    r = seq["rhand"].item()
    del r["params"]["fullpose"]
    seq["rhand"] = np.array(r, dtype=object)
    (raw_root / "grab" / "s3").mkdir()
    np.savez(raw_root / "grab" / "s3" / "cubesmall_lift.npz", **seq)
    with pytest.raises(DataError, match=r"s3/cubesmall_lift.npz: 'rhand' params lack \['fullpose'\]"):
        load_grab_raw(raw_root, "train")
    with pytest.raises(InputError, match="split must be one of"):
        load_grab(raw_root, "training")


def test_grabnet_layout_errors_name_the_path(tmp_path):
    root = tmp_path / "gn"
    (root / "train").mkdir(parents=True)
    np.savez(root / "train" / "grabnet_train.npz", trans_rhand=np.zeros((2, 3), np.float32))
    with pytest.raises(DataError, match=r"frame_names.npz does not exist; expected GrabNet's layout"):
        load_grab(root, "train")
    np.savez(root / "train" / "frame_names.npz", frame_names=np.array(["train/data/s1/cup_lift/1.npz"] * 2))
    with pytest.raises(DataError, match=r"grabnet_train.npz lacks arrays"):
        load_grab(root, "train")
    with pytest.raises(DataError, match=r"'val' split folder .*gn/val does not exist"):
        load_grab(root, "val")
