"""Clicks as a file (clickdiff_lite/io.py save_clicks / load_clicks): exact round trips, the object reference (name,
or mesh path + SHA-256), the SCM npz beside the JSON, the errors, the widget's Save / Load buttons and
``clickdiff-lite sample --clicks FILE``."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch

from clickdiff_lite.contact import ClickSCM
from clickdiff_lite.contact.clicks import Click
from clickdiff_lite.errors import DataError, InputError
from clickdiff_lite.io import load_clicks, save_clicks
from clickdiff_lite.objects import load_object, sample_points

torch.set_num_threads(1)


def some_clicks():
    return [Click(index=3, finger=0, radius=0.01, point=(0.1 / 3, -0.0123456789, 1e-9), snap_distance=0.0007),
            Click(index=-1, finger=4, radius=0.0175, point=(-0.02, 0.03, 0.04), hand="left"),
            Click(index=11, finger=2, radius=0.005, point=(0.3, 0.2, 0.1))]


def test_click_hand_field():
    c = Click(index=0, finger=1, radius=0.01, point=(0.0, 0.0, 0.0))
    assert c.hand == "right" and c.to_dict()["hand"] == "right"
    assert Click.from_dict({"point": [0, 0, 0], "finger": "index"}).hand == "right"  # files without it
    assert Click.from_dict({**c.to_dict(), "hand": "left"}).hand == "left"
    with pytest.raises(InputError, match="click 2: hand must be one of"):
        Click.from_dict({**c.to_dict(), "hand": "both"}, k=2)
    with pytest.raises(InputError, match="hand must be one of"):
        Click(index=0, finger=1, radius=0.01, point=(0.0, 0.0, 0.0), hand="Right")


def test_clicks_round_trip_exactly_with_a_library_object(tmp_path):
    clicks = some_clicks()
    path = save_clicks(tmp_path / "c.json", clicks, "mug")
    doc = json.loads(path.read_text())
    assert doc["format"] == "clickdiff_lite.clicks" and doc["object"] == {"name": "mug", "path": None, "sha256": None}
    assert doc["scm_file"] is None and not (tmp_path / "c.scm.npz").exists()
    back = load_clicks(path)
    assert back.clicks == clicks  # every float bit for bit, the finger, the hand, the radius, the index
    assert back.object == "mug" and back.name == "mug" and back.sha256 is None and back.scm is None
    assert back.object_matches("mug") is None  # a library object has no file to compare


def test_a_mesh_file_is_recorded_with_its_hash_and_the_scm_goes_beside(tmp_path):
    mesh = load_object("box_small")
    f = tmp_path / "my box.ply"
    mesh.export(f)
    user = load_object(f, center=True)
    pts, nrm = sample_points(user, 512, seed=0)
    scm = ClickSCM(pts, normals=nrm)
    scm.click(pts[10], "thumb")
    scm.click(pts[300], "middle", radius=0.015)
    path = save_clicks(tmp_path / "clicks.json", scm.clicks, user, scm=scm.scm, obj_points=pts)
    doc = json.loads(path.read_text())
    assert doc["object"]["path"] == str(f.resolve()) and doc["object"]["name"] == "my box"
    assert doc["object"]["sha256"] == hashlib.sha256(f.read_bytes()).hexdigest()
    assert doc["scm_file"] == "clicks.scm.npz"
    back = load_clicks(path)
    assert back.clicks == scm.clicks and back.object == str(f.resolve())
    assert np.array_equal(back.scm, scm.scm.numpy()) and back.scm.dtype == np.float32
    assert np.array_equal(back.obj_points, pts)
    with np.load(tmp_path / "clicks.scm.npz") as z:
        assert z["scm"].dtype == np.uint8 and "1 = touched" in str(z["layout"])
    assert back.object_matches(user) is True and back.object_matches(f) is True
    f.write_bytes(f.read_bytes() + b"\n")  # another version of the file
    assert back.object_matches(f) is False
    # the same clicks on the same mesh make the same SCM again
    again = ClickSCM(pts, normals=nrm)
    for c in back.clicks:
        again.add(c)
    assert torch.equal(again.scm, scm.scm)


def test_clicks_given_as_tuples_with_indices_need_the_points(tmp_path):
    pts = np.random.default_rng(0).normal(0, 0.03, (64, 3)).astype(np.float32)
    with pytest.raises(InputError, match="needs the object points"):
        save_clicks(tmp_path / "c.json", [(5, "thumb")], "mug")
    back = load_clicks(save_clicks(tmp_path / "c.json", [(5, "thumb"), (pts[7].tolist(), 1, 0.02)], "mug",
                                   obj_points=pts))
    assert back.clicks[0].index == 5 and back.clicks[0].point == tuple(float(x) for x in pts[5])
    assert back.clicks[1].index == -1 and back.clicks[1].radius == 0.02


def test_bad_files_are_errors_that_name_the_file(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_clicks(tmp_path / "nope.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(DataError, match="not readable JSON"):
        load_clicks(p)
    p.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(InputError, match="not a clickdiff_lite clicks file"):
        load_clicks(p)
    good = json.loads(save_clicks(tmp_path / "g.json", some_clicks(), "mug").read_text())
    good["clicks"][1]["finger"] = "wrist"
    p.write_text(json.dumps(good))
    with pytest.raises(InputError, match=r"bad.json: click 1: finger must be one of"):
        load_clicks(p)
    good = json.loads((tmp_path / "g.json").read_text())
    good["version"] = 99
    p.write_text(json.dumps(good))
    with pytest.raises(InputError, match="version 99"):
        load_clicks(p)
    good["version"], good["scm_file"] = 1, "gone.scm.npz"
    p.write_text(json.dumps(good))
    with pytest.raises(DataError, match="gone.scm.npz"):
        load_clicks(p)
    with pytest.raises(InputError, match=r"scm must be \(N, 5\)"):
        save_clicks(tmp_path / "s.json", some_clicks(), "mug", scm=np.full((10, 5), 0.5))


def test_the_widget_saves_and_loads_clicks(tmp_path):
    from clickdiff_lite.viz.widget import ClickWidget

    mesh = load_object("cylinder_can")
    w = ClickWidget(mesh, n_points=512)
    pts = w.obj_points
    assert w.click(pts[0], "thumb") and w.click(pts[200], "index", radius=0.02)
    made, scm = w.clicks, w.scm.copy()
    w.file_path = tmp_path / "mine.json"
    w._save_clicks.click()  # the Save clicks button
    assert w.status_level == "ok" and (tmp_path / "mine.json").is_file() and (tmp_path / "mine.scm.npz").is_file()
    assert load_clicks(tmp_path / "mine.json").clicks == made
    w.clear()
    assert not w.clicks
    w._load_clicks.click()  # the Load clicks button
    assert w.status_level == "ok" and "Loaded 2 of 2 clicks" in w.status
    assert w.clicks == made and np.array_equal(w.scm, scm)
    # clicks made on another object: applied where they touch its surface, and the status says so
    other = ClickWidget(load_object("sphere_small"), n_points=512)
    other.load_clicks(tmp_path / "mine.json")
    assert other.status_level == "warn" and "made on cylinder_can" in other.status
    # nothing to save, a missing file: messages, no exception
    empty = ClickWidget(mesh, n_points=256)
    assert empty.save_clicks(tmp_path / "x.json") is None and "No clicks to save" in empty.status
    assert empty.load_clicks(tmp_path / "missing.json") is False and empty.status_level == "error"


def test_sample_reads_a_clicks_file(tmp_path, capsys):
    from clickdiff_lite.cli import main as cli_main
    from clickdiff_lite.demo import default_clicks
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    if not (bundled_checkpoint_dir("synthetic") / "contact.pt").is_file():
        pytest.skip("the bundled synthetic checkpoint is absent")
    mesh = load_object("mug", center=True)
    pts, _ = sample_points(mesh, 2048, seed=0)
    f = save_clicks(tmp_path / "mug_clicks.json", [Click.coerce(c) for c in default_clicks(pts)], "mug")
    out = tmp_path / "out"
    rc = cli_main(["sample", "--clicks", str(f), "--n", "1", "--steps", "2", "--out", str(out), "--threads", "1"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "1 grasps of mug" in printed
    from clickdiff_lite.grasps import Grasps

    g = Grasps.load(out)
    assert g.mano.shape == (1, 61) and (g.scm[:, :3].sum(0) > 0).all() and g.scm[:, 3:].sum() == 0
    assert (out / "hand_0.obj").is_file() and (out / "grasps.png").is_file()
    metrics = json.loads((out / "grasps.json").read_text())["metrics"]
    assert metrics["contact_ratio_pct"] >= 0 and metrics["penetration_depth_mm"] >= 0
    # a clicks file that is not there: an error naming it, exit code 2
    assert cli_main(["sample", "--clicks", str(tmp_path / "none.json"), "--n", "1"]) == 2
    assert "none.json does not exist" in capsys.readouterr().err
