"""Two-handed synthetic grasps on the articulated objects (clickdiff_lite.data.synthetic_bimanual), the bimanual
sample format (clickdiff_lite.data.bimanual) and ``make-data --bimanual``: both hands touch the object, neither
penetrates it deeply, the hands keep apart, the left hand goes through the left hand model, the SCM's columns 0-4
come from the right hand and 5-9 from the left, and the bundled dataset is what its datasheet says."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from clickdiff_lite.data import synthetic_bimanual as sb
from clickdiff_lite.objects import articulated_object, signed_distance

SMALL = dict(angles_per_object=1, pairs_per_angle=4, attempts_per_hand=24, objects_train=("flipphone",),
             objects_test=("scissors",))


@pytest.fixture(scope="module")
def hands():
    from clickdiff_lite.hand import load_hand

    return load_hand("right"), load_hand("left")


@pytest.fixture(scope="module")
def small_bundle(tmp_path_factory, hands):
    """A tiny two-object dataset made through the CLI (its part files cached in a private cache folder)."""
    import os

    from clickdiff_lite.cli import main

    base = tmp_path_factory.mktemp("bimanual")
    old = os.environ.get("CLICKDIFF_CACHE_DIR")
    os.environ["CLICKDIFF_CACHE_DIR"] = str(base / "cache")
    try:
        out = base / "data"
        rc = main(["make-data", "--bimanual", "--out", str(out), "--angles-per-object", "1", "--pairs-per-angle", "4",
                   "--attempts-per-hand", "24", "--objects-train", "flipphone", "--objects-test", "scissors"])
        assert rc == 0
        yield out
    finally:
        if old is None:
            os.environ.pop("CLICKDIFF_CACHE_DIR", None)
        else:
            os.environ["CLICKDIFF_CACHE_DIR"] = old


def test_pairing_rules():
    gap = np.array([[0.02, 0.005, 0.03], [0.001, 0.002, 0.04], [0.05, 0.05, 0.05]])
    part_r, part_l = np.array([1, 2, 2]), np.array([2, 1, 2])
    pairs = sb.pair_hands(gap, part_r, part_l, 3, np.random.default_rng(0), 0.01, prefer_split=1.0)
    assert all(gap[i, j] >= 0.01 for i, j in pairs)                       # no hand-hand collision
    assert len({j for _, j in pairs}) == len(pairs)                       # each left grasp used once
    assert dict(pairs)[0] == 0 and dict(pairs)[1] == 2                    # right 1 has only left 2 far enough
    assert all(part_r[i] != part_l[j] for i, j in pairs if i == 0)        # split parts preferred when possible


def test_two_handed_grasps_touch_do_not_penetrate_and_keep_apart(hands):
    spec = sb.BimanualSpec(attempts_per_hand=24, pairs_per_angle=4)
    res = sb.synthesize_bimanual("scissors", 0.5, 4, seed=3, hands=hands, spec=spec)
    assert 1 <= len(res["params"]) <= 4 and res["params"].shape[1:] == (2, 61)
    mesh = articulated_object("scissors").mesh(0.5)
    with torch.no_grad():
        verts = [h(torch.as_tensor(res["params"][:, k])).vertices.double().numpy() for k, h in enumerate(hands)]
    for k in range(2):  # exact signed distances: each hand touches (a vertex within 2 mm) and is at most 5 mm in
        d = np.stack([signed_distance(mesh, v) for v in verts[k]])
        assert (d.min(1) <= 0.002).all()
        assert (-d.min(1) <= 0.005 + 1e-6).all()
    for i in range(len(res["params"])):
        gap = cdist(verts[0][i], verts[1][i]).min()
        assert gap >= 0.01 and gap * 1000 == pytest.approx(float(res["hand_gap_mm"][i]), abs=1e-2)
    again = sb.synthesize_bimanual("scissors", 0.5, 4, seed=3, hands=hands, spec=spec)
    assert np.array_equal(again["params"], res["params"])                  # seeded


def test_make_data_bimanual_and_the_samples(small_bundle, hands):
    from clickdiff_lite.contact import semantic_contact_map
    from clickdiff_lite.data import load_samples

    b = sb.read_bimanual_bundle(small_bundle / sb.FILE_NAME)
    assert set(b["object"]) == {"flipphone", "scissors"} and b["params"].shape[1:] == (2, 61)
    assert set(b["split"][b["object"] == "scissors"]) == {"test"} and set(b["domain"][b["object"] == "scissors"]) == {"out"}
    assert set(b["domain"][b["object"] == "flipphone"]) == {"in"}
    readme = (small_bundle / "README.md").read_text()
    assert hashlib.sha256((small_bundle / sb.FILE_NAME).read_bytes()).hexdigest() in readme
    assert "--objects-train flipphone" in readme and "stand-in hand (not MANO)" in readme
    assert (small_bundle / "gallery.png").stat().st_size > 10_000 and "](gallery.png)" in readme
    s = load_samples("synthetic-bimanual", "test", n_points=512, root=small_bundle, domain="out")
    assert len(s) == int(((b["split"] == "test") & (b["domain"] == "out")).sum())
    assert set(s.object_names) == {"scissors"} and s.scm.shape == (len(s), 512, 10)
    right, left = hands
    with torch.no_grad():
        vr, vl = right(s.mano[:, 0]).vertices, left(s.mano[:, 1]).vertices
        wrong = right(s.mano[:, 1]).vertices
    assert torch.allclose(s.hand_vertices[:, 0], vr, atol=1e-6) and torch.allclose(s.hand_vertices[:, 1], vl, atol=1e-6)
    assert (s.hand_vertices[:, 1] - wrong).abs().amax() > 0.01            # the left hand is the left model's
    assert torch.equal(s.scm[..., :5], semantic_contact_map(s.obj_points, vr, torch.as_tensor(right.scm_labels)))
    assert torch.equal(s.scm[..., 5:], semantic_contact_map(s.obj_points, vl, torch.as_tensor(left.scm_labels)))
    assert s.touching(tau=0.01).all()                                      # both hands touch the object
    # the points lie on the object at the sample's articulation, in metres, centred on its centroid
    shape = articulated_object("scissors")
    for i in range(len(s)):
        mesh = shape.mesh(float(s.articulation[i]))
        assert np.abs(signed_distance(mesh, s.obj_points[i].double().numpy())).max() < 1e-5
        assert s.obj_points[i].abs().max() < 0.2
    assert set(s.obj_parts.unique().tolist()) == {1, 2}


def test_single_hand_sources_take_no_bimanual_options():
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.errors import InputError

    with pytest.raises(InputError, match="two-handed"):
        load_samples("synthetic", "train", n_points=8, subjects=("s01",))


def test_make_data_bimanual_refuses_the_bundled_folder_without_force(capsys):
    from clickdiff_lite.cli import main

    assert main(["make-data", "--bimanual", "--out", str(sb.default_dir())]) == 2
    assert "--force" in capsys.readouterr().err


def test_the_bundled_dataset_matches_its_datasheet():
    path = sb.default_dir() / sb.FILE_NAME
    assert path.is_file() and path.stat().st_size < 2e6
    b = sb.read_bimanual_bundle(path)
    names = set(b["object"].tolist())
    assert len(names) >= 5 and {"flipphone", "scissors"} <= names
    assert {"train", "val", "test"} == set(b["split"].tolist())
    assert set(b["domain"][np.isin(b["object"], ["flipphone", "scissors"])]) == {"out"}
    assert (b["penetration_mm"] <= 5.0 + 1e-3).all() and (b["hand_gap_mm"] >= 10.0 - 1e-3).all()
    assert (np.asarray(b["scm_touching"]).sum(-1) >= 3).all()             # each hand touches with >= 3 fingers
    readme = (path.parent / "README.md").read_text()
    assert hashlib.sha256(path.read_bytes()).hexdigest() in readme       # the sheet describes this very file
    assert "clickdiff-lite make-data --bimanual --force" in readme and (path.parent / "gallery.png").is_file()
    total = sum(p.stat().st_size for p in path.parent.iterdir())
    assert total < 2e6, f"data_samples/synthetic_bimanual holds {total / 1e6:.2f} MB; keep it under 2 MB"
    assert json.loads(json.dumps(b["meta"]["spec"]))["pairs_per_angle"] > 0
