"""Grasps out (clickdiff_lite/grasps.py Grasps.save / Grasps.load): the npz round trip is exact and carries the MANO
layout, the hand meshes (.obj, .ply) are the grasps' vertices in the object frame, the object mesh and a JSON with
the metrics are written, and the click widget saves the grasp it shows."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import trimesh

from clickdiff_lite.errors import DataError, InputError
from clickdiff_lite.grasps import MANO_LAYOUT, Grasps, json_safe
from clickdiff_lite.objects import load_object

torch.set_num_threads(1)


def full_grasps(hand, S: int = 2, N: int = 256, seed: int = 0) -> Grasps:
    g = torch.Generator().manual_seed(seed)
    mano = torch.randn(S, 61, generator=g) * 0.1
    out = hand(mano)
    return Grasps(vertices=out.vertices, joints=out.joints, mano=mano, contact_maps=torch.rand(S, N, generator=g),
                  obj_points=torch.randn(N, 3, generator=g) * 0.03, scm=(torch.rand(N, 5, generator=g) < 0.1).float(),
                  subset=torch.arange(0, N, 2), raw_mano=mano + 0.01, raw_vertices=out.vertices + 0.001,
                  raw_joints=out.joints + 0.001, energy=torch.rand(S, generator=g), faces=hand.faces,
                  finger_labels=hand.finger_labels, scm_labels=hand.scm_labels, label="test grasps",
                  info={"seed": 3, "seconds": 0.25, "sampler": "ddim", "nan": math.nan, "clicks": [{"finger": "thumb"}]})


def test_the_npz_round_trip_is_exact(hand, tmp_path):
    g = full_grasps(hand)
    files = g.save(tmp_path / "out", metrics={"click_deviation_mm": 3.5, "diversity_mm": float("nan")})
    back = Grasps.load(tmp_path / "out")
    for name in ("vertices", "joints", "mano", "contact_maps", "obj_points", "scm", "subset", "raw_mano",
                 "raw_vertices", "raw_joints", "energy"):
        a, b = getattr(g, name), getattr(back, name)
        assert a.dtype == b.dtype and torch.equal(a, b), name
    for name in ("faces", "finger_labels", "scm_labels"):
        assert np.array_equal(getattr(g, name), getattr(back, name)), name
    assert back.label == "test grasps" and back.refined
    assert back.info == {"seed": 3, "seconds": 0.25, "sampler": "ddim", "nan": None, "clicks": [{"finger": "thumb"}]}
    assert Grasps.load(files["npz"]).label == back.label  # the npz itself works too
    with np.load(files["npz"]) as z:
        assert str(z["mano_layout"]) == MANO_LAYOUT and "global_orient [0:3]" in MANO_LAYOUT
        assert "betas [51:61]" in MANO_LAYOUT and "metres" in str(z["units"])


def test_hand_meshes_object_mesh_and_metrics_json(hand, tmp_path):
    g = full_grasps(hand)
    mesh = load_object("mug", center=True)
    files = g.save(tmp_path, mesh=mesh, metrics={"click_deviation_mm": 3.5, "diversity_mm": float("nan")},
                   clicks=[{"point": [0.0, 0.0, 0.0], "finger": "thumb"}])
    for k in range(len(g)):
        for ext in ("obj", "ply"):
            m = trimesh.load(tmp_path / f"hand_{k}.{ext}", process=False, force="mesh")
            assert np.array_equal(np.asarray(m.faces), hand.faces), ext
            assert np.allclose(m.vertices, g.vertices[k].numpy(), atol=1e-6), ext  # object frame, metres
    obj = trimesh.load(tmp_path / "object.ply", process=False)
    assert np.allclose(obj.vertices, mesh.vertices) and len(obj.faces) == len(mesh.faces)
    doc = json.loads(files["json"].read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert doc["metrics"] == {"click_deviation_mm": 3.5, "diversity_mm": None}
    assert doc["n_grasps"] == 2 and doc["mano_layout"] == MANO_LAYOUT and doc["label"] == "test grasps"
    assert doc["clicks"] == [{"point": [0.0, 0.0, 0.0], "finger": "thumb"}]
    assert set(doc["files"]) == {p.name for p in files.values()}
    assert not list(tmp_path.glob(".*.tmp"))  # every file written atomically


def test_what_is_left_out_and_extra_arrays(hand, tmp_path):
    g = Grasps(vertices=torch.zeros(1, 778, 3))  # no faces, no object: only the npz and the JSON
    files = g.save(tmp_path / "bare", extra={"click_points": np.ones((2, 3))})
    assert sorted(p.name for p in files.values()) == ["grasps.json", "grasps.npz"]
    back = Grasps.load(tmp_path / "bare")
    assert back.mano is None and back.faces is None and np.array_equal(back.info["extra"]["click_points"], np.ones((2, 3)))
    pts = full_grasps(hand, S=1)
    pts.save(tmp_path / "cloud", meshes=False)
    assert not (tmp_path / "cloud" / "hand_0.obj").exists()
    cloud = trimesh.load(tmp_path / "cloud" / "object.ply", process=False)  # the object points as a point cloud
    assert np.allclose(cloud.vertices, pts.obj_points.numpy())
    with pytest.raises(InputError, match="'mano' is a field"):
        pts.save(tmp_path / "x", extra={"mano": np.zeros(3)})
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="is a file"):
        pts.save(tmp_path / "file")


def test_load_errors(tmp_path):
    with pytest.raises(DataError, match="no grasps file"):
        Grasps.load(tmp_path)
    np.savez(tmp_path / "grasps.npz", vertices=np.zeros((1, 778, 3)))  # an older or foreign npz
    with pytest.raises(InputError, match="not a Grasps.save file"):
        Grasps.load(tmp_path)


def test_json_safe():
    assert json_safe({"a": np.float32(1.5), "b": [np.nan, np.inf, 2], "c": torch.tensor([1, 2]), 3: np.arange(2),
                      "d": (np.int64(4), None, True)}) == {"a": 1.5, "b": [None, None, 2], "c": [1, 2], "3": [0, 1],
                                                           "d": [4, None, True]}


def test_the_widget_saves_the_shown_grasp(hand, tmp_path):
    from clickdiff_lite.viz.widget import ClickWidget, placeholder_generate_fn

    mesh = load_object("cylinder_can")
    w = ClickWidget(mesh, n_points=512, generate_fn=placeholder_generate_fn(hand))
    assert w.save_grasp(tmp_path / "none") is None and "press Generate first" in w.status
    pts = w.obj_points
    assert w.click(pts[0], "thumb") and w.click(pts[300], "index")
    assert w.generate(n_samples=3, seed=0) is not None
    w.next_grasp()
    w.file_path = tmp_path / "session.json"
    w._save_grasp.click()  # the Save grasp button: the shown grasp (2 of 3) into session_grasp/
    folder = tmp_path / "session_grasp"
    assert w.status_level == "ok" and str(folder) in w.status
    back = Grasps.load(folder)
    assert len(back) == 1 and torch.equal(back.vertices, w.grasps.vertices[1:2])
    doc = json.loads((folder / "grasps.json").read_text())
    m = doc["metrics"]
    assert m["grasp_index"] == 1 and m["n_grasps"] == 1 and len(doc["clicks"]) == 2
    assert np.isclose(m["click_deviation_mm"], w.click_distances(1).mean() * 1000, atol=1e-3)
    assert m["penetration_depth_mm"] >= 0 and (folder / "hand_0.obj").is_file() and (folder / "object.ply").is_file()
    assert (folder / "clicks.json").is_file() and (folder / "clicks.scm.npz").is_file()
