"""Any mesh end to end (issue 16): a GRAB object mesh from ``../shared`` (skipped without it) through the click
widget (size checked, watertightness reported, SDF built and cached; clicks saved) and through
``clickdiff-lite demo --object my.ply --clicks my_clicks.json`` (the bundled checkpoint), and back into the widget."""
from __future__ import annotations

import hashlib
import json
import time

import numpy as np
import pytest
import torch
import trimesh

from clickdiff_lite.cli import main as cli_main
from clickdiff_lite.demo import default_clicks
from clickdiff_lite.errors import InputError
from clickdiff_lite.grasps import Grasps
from clickdiff_lite.io import load_clicks
from clickdiff_lite.objects import sdf_grid

torch.set_num_threads(1)
#: an open (not watertight) GRAB mesh: the report must say so
MESH = "camera.ply"


@pytest.fixture(scope="module")
def user_mesh(grab_subset, tmp_path_factory):
    src = grab_subset / "obj_meshes" / MESH
    if not src.is_file():
        pytest.skip(f"{src} is absent")
    dst = tmp_path_factory.mktemp("user") / "my_camera.ply"
    dst.write_bytes(src.read_bytes())  # "the user's own file", somewhere of their choosing
    return dst


def test_user_mesh_through_the_widget_and_the_demo(user_mesh, tmp_path, capsys):
    from clickdiff_lite.pipeline import bundled_checkpoint_dir
    from clickdiff_lite.viz.widget import ClickWidget, placeholder_generate_fn

    # --- the widget on the user's mesh
    w = ClickWidget(generate_fn=placeholder_generate_fn())
    facts = w.load_mesh(user_mesh)
    assert facts["watertight"] is False and facts["sha256"] == hashlib.sha256(user_mesh.read_bytes()).hexdigest()
    assert 0.1 < facts["diagonal_m"] < 0.2 and np.abs(w.obj.centroid).max() < 1e-6  # metres, centred
    assert w.status_level == "warn" and "NOT watertight" in w.status and "SDF ready" in w.status
    assert w.sdf is not None and w.sdf.meta["watertight"] is False
    t0 = time.perf_counter()
    assert sdf_grid(w.obj) is not None and time.perf_counter() - t0 < 1.0  # built once, then cached
    for p, finger, r in default_clicks(w.obj_points):
        assert w.click(p, finger, r), w.status
    w.file_path = tmp_path / "my_clicks.json"
    assert w.save_clicks() is not None, w.status
    made = w.clicks

    # --- the demo on the same mesh and clicks
    if not (bundled_checkpoint_dir("synthetic") / "contact.pt").is_file():
        pytest.skip("the bundled synthetic checkpoint is absent")
    out = tmp_path / "demo"
    rc = cli_main(["demo", "--object", str(user_mesh), "--clicks", str(tmp_path / "my_clicks.json"), "--out", str(out),
                   "--samples", "1", "--best-of", "1", "--steps", "3", "--no-volume", "--threads", "1"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "NOT watertight" in printed and str(user_mesh) in printed and "from 3 clicks (thumb, index, middle)" in printed
    rep = json.loads((out / "metrics.json").read_text())
    assert rep["object"] == "my_camera" and rep["mesh"]["sha256"] == facts["sha256"] and not rep["mesh"]["watertight"]
    # the demo samples the same 2048 points (seed 0) as the widget: the clicks apply at the same points
    used = load_clicks(out / "clicks.json")
    assert [(c.point, c.finger, c.radius) for c in used.clicks] == [(c.point, c.finger, c.radius) for c in made]
    assert used.sha256 == facts["sha256"]
    g = Grasps.load(out)
    assert g.mano.shape == (1, 61) and (out / "hand_0.obj").is_file() and (out / "object.ply").is_file()
    obj = trimesh.load(out / "object.ply", process=False)
    assert np.allclose(obj.vertices, w.obj.vertices)  # the object exactly as the grasps see it (centred)

    # --- back into the widget: the demo's clicks make the same SCM; the grasp is saved with its metrics
    scm = w.scm.copy()
    w.clear()
    assert w.load_clicks(out / "clicks.json") and np.array_equal(w.scm, scm), w.status
    assert w.generate(n_samples=1, seed=0) is not None
    files = w.save_grasp(tmp_path / "kept")
    assert files is not None and json.loads(files["json"].read_text())["metrics"]["n_grasps"] == 1


def test_a_user_mesh_in_millimetres_is_refused(user_mesh, tmp_path, capsys):
    from clickdiff_lite.viz.widget import ClickWidget

    mm = trimesh.load(user_mesh, process=False)
    mm.apply_scale(1000.0)
    path = tmp_path / "camera_mm.ply"
    mm.export(path)
    w = ClickWidget(n_points=256)
    w.load_mesh("cylinder_can", build_sdf=False)
    with pytest.raises(InputError, match="divide by 1000"):
        w.load_mesh(path)
    assert w.obj.metadata["name"] == "cylinder_can"  # the previous object stays
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    if not (bundled_checkpoint_dir("synthetic") / "contact.pt").is_file():
        pytest.skip("the bundled synthetic checkpoint is absent (the demo loads it before the mesh)")
    assert cli_main(["demo", "--object", str(path), "--samples", "1", "--out", str(tmp_path / "o")]) == 2
    assert "divide by 1000" in capsys.readouterr().err
