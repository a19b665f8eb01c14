"""load_samples: the sample format's fields agree with the library functions, the cache is reused, the z-rotation
augmentation keeps the SCM valid, and the real GRAB subset loads with its published frame counts."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from clickdiff_lite.contact import contact_distance, finger_distance, gaussian_map, semantic_contact_map
from clickdiff_lite.data import features
from clickdiff_lite.data.bundle import BUNDLE_FORMAT
from clickdiff_lite.data.dataset import GraspBatchSource
from clickdiff_lite.data.features import FeatureConfig, load_samples
from clickdiff_lite.errors import DataError, InputError
from clickdiff_lite.objects import load_object, sample_points

N = 256


def _touching_params(hand, name: str, k: int, seed: int) -> np.ndarray:
    """k hand poses whose fingertips rest on object ``name`` (a flat-ish hand translated onto surface points)."""
    rng = np.random.default_rng(seed)
    pts, nrm = sample_points(load_object(name), 64, seed=seed)
    p = np.zeros((k, 61), np.float32)
    p[:, 3:48] = rng.normal(0, 0.1, (k, 45))
    for i in range(k):
        with torch.no_grad():
            v = hand(torch.as_tensor(p[i:i + 1])).vertices[0].numpy()
        tip = v[hand.tip_ids[1 + i % 4]]
        p[i, 48:51] = pts[i] + 0.002 * nrm[i] - tip
    return p


def write_fake_bundle(path, hand, layout=(("sphere_small", "train", 3), ("sphere_small", "val", 1),
                                          ("box_small", "train", 2), ("box_small", "test", 2))):
    """A grasps.npz in the bundle format (read_bundle's keys), grasps placed by hand instead of synthesised."""
    params, objs, splits = [], [], []
    for j, (name, split, k) in enumerate(layout):
        params.append(_touching_params(hand, name, k, seed=j))
        objs += [name] * k
        splits += [split] * k
    S = len(objs)
    meta = {"format": BUNDLE_FORMAT, "seed": 0, "key": "fake", "reports": [], "spec": {}}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, params=np.concatenate(params), object=np.asarray(objs), split=np.asarray(splits),
             chosen=np.ones((S, 5), bool), touching=np.ones((S, 5), bool), finger_distance_mm=np.zeros((S, 5), np.float32),
             penetration_mm=np.zeros(S, np.float32), self_overlap_mm=np.zeros(S, np.float32), attempt=np.arange(S),
             meta=np.asarray(json.dumps(meta)))
    return path


@pytest.fixture()
def bundle(tmp_path, monkeypatch, hand):
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))
    return write_fake_bundle(tmp_path / "data" / "synthetic" / "grasps.npz", hand)


def test_samples_match_the_library_functions(bundle, hand):
    s = load_samples("synthetic", "train", n_points=N, root=bundle.parent, hand=hand, progress=False)
    assert len(s) == 5 and s.split == "train" and s.source == "synthetic" and s.n_points == N
    assert s.object_names == ["sphere_small"] * 3 + ["box_small"] * 2
    for name, x in s.tensors().items():
        assert x.dtype == torch.float32, name
    pts, nrm = sample_points(load_object("sphere_small"), N, seed=0)
    assert torch.equal(s.obj_points[0], torch.as_tensor(pts)) and torch.equal(s.obj_normals[2], torch.as_tensor(nrm))
    assert torch.allclose(s.obj_normals.norm(dim=-1), torch.ones(1), atol=1e-5)
    with torch.no_grad():
        out = hand(s.mano)
    assert (out.vertices - s.hand_vertices).abs().max() < 1e-6 and (out.joints - s.hand_joints).abs().max() < 1e-6
    d = contact_distance(s.obj_points, s.hand_vertices)
    assert (d - s.contact_distance).abs().max() < 1e-6
    assert torch.allclose(s.contact_heatmap, 1 - (d / 0.02).clamp(0, 1), atol=1e-6)
    assert torch.equal(s.binary, (s.contact_distance < 0.005).float())
    assert (gaussian_map(s.obj_points, s.binary, 0.005) - s.gaussian).abs().max() < 1e-5
    assert torch.equal(semantic_contact_map(s.obj_points, s.hand_vertices, hand.scm_labels), s.scm)
    assert (s.scm.sum((1, 2)) > 0).all(), "every placed hand rests a fingertip on the object"
    # other splits of the same file; root may be the data folder holding synthetic/
    assert len(load_samples("synthetic", "val", n_points=N, root=bundle.parent.parent, hand=hand)) == 1
    test = load_samples("synthetic", "test", n_points=N, root=bundle, hand=hand)
    assert test.objects == ["box_small"] and test.meta["index_in_file"] == [6, 7]


def test_cache_is_reused_and_keyed(bundle, hand, monkeypatch):
    calls = []
    real = features.compute_features

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(features, "compute_features", counting)
    a = load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand)
    b = load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand)
    assert len(calls) == 1, "the second call reads the cache"
    for k, x in a.tensors().items():
        assert torch.equal(x, b.tensors()[k]), k
    assert a.object_names == b.object_names
    path = a.meta["cache_path"]
    assert path.endswith(".npz") and "synthetic_train_N256" in path
    load_samples("synthetic", "train", n_points=128, root=bundle, hand=hand)
    assert len(calls) == 2, "another N is another entry"
    load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand, config=FeatureConfig(tau_scm=0.004))
    assert len(calls) == 3, "another threshold is another entry"
    write_fake_bundle(bundle, hand, layout=(("sphere_small", "train", 2),))
    c = load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand)
    assert len(calls) == 4 and len(c) == 2, "a changed data file is recomputed"
    with open(c.meta["cache_path"], "wb") as f:
        f.write(b"not an npz")
    d = load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand)
    assert len(calls) == 5 and torch.equal(d.scm, c.scm), "a damaged cache file is recomputed"


def test_errors_name_the_problem(tmp_path, bundle, hand):
    with pytest.raises(InputError, match="source must be one of"):
        load_samples("kinect", "train")  # "arctic" is a source now (tests/test_arctic.py)
    with pytest.raises(InputError, match="split must be one of"):
        load_samples("synthetic", "training", root=bundle)
    with pytest.raises(DataError, match=r"no synthetic grasp file under .*nowhere.*make-data"):
        load_samples("synthetic", "train", root=tmp_path / "nowhere", hand=hand)
    write_fake_bundle(bundle, hand, layout=(("sphere_small", "train", 2),))
    with pytest.raises(DataError, match=r"has no 'test' grasps"):
        load_samples("synthetic", "test", root=bundle, hand=hand)
    with pytest.raises(InputError, match="n_points must be a positive int"):
        load_samples("synthetic", "train", n_points=0, root=bundle, hand=hand)


def test_augmentation_keeps_the_scm_valid(bundle, hand):
    """Rotating hand and object together about z: the SCM recomputed from the rotated sample (object points and the
    hand layer's output for the rotated MANO parameters) equals the sample's SCM."""
    s = load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand)
    src = GraspBatchSource(s, augment=True, hand=hand)
    idx = torch.arange(len(s))
    b = src.batch(idx, torch.Generator().manual_seed(3), "cpu")
    assert not torch.allclose(b["obj_points"], s.obj_points)
    with torch.no_grad():
        verts = hand(b["mano"]).vertices
    assert (verts - b["hand_vertices"]).abs().max() < 1e-5
    scm = semantic_contact_map(b["obj_points"], verts, hand.scm_labels)
    diff = scm != b["scm"]
    if diff.any():  # only float rounding at the threshold may flip an entry
        fd = finger_distance(b["obj_points"], verts, hand.scm_labels)
        assert ((fd[diff] - 0.005).abs() < 1e-5).all()
    assert diff.float().mean() < 1e-3
    assert torch.allclose(contact_distance(b["obj_points"], verts), s.contact_distance, atol=1e-5)


def test_grab_subset_loads_with_its_frame_counts(grab_subset, hand):
    """The real GRAB subset: 903 / 85 / 178 samples, the SCM non-empty for >= 90 % of the frames."""
    for split, count in (("train", 903), ("val", 85), ("test", 178)):
        s = load_samples("grab", split, n_points=2048, root=grab_subset, hand=hand)
        nonempty = (s.scm.sum((1, 2)) > 0).float().mean().item()
        print(f"GRAB {split}: {len(s)} samples, non-empty SCM {nonempty:.1%}, "
              f"mean touched fingers {s.scm.amax(1).sum(1).mean():.2f}")
        assert len(s) == count and s.n_points == 2048 and len(s.meta["frame_names"]) == count
        assert nonempty >= 0.9
    assert set(s.objects) == {"binoculars", "camera", "fryingpan", "mug", "toothpaste", "wineglass"}


def test_torch_dataset_rotates_consistently(bundle, hand):
    from clickdiff_lite.data.dataset import GraspDataset

    s = load_samples("synthetic", "train", n_points=N, root=bundle, hand=hand)
    ds = GraspDataset(s, augment=True, hand=hand, fields=["obj_points", "mano", "hand_vertices", "scm"], seed=1)
    a, b = ds[2], ds[2]
    assert set(a) == {"obj_points", "mano", "hand_vertices", "scm"} and a["obj_points"].shape == (N, 3)
    assert torch.equal(a["obj_points"], b["obj_points"]) and torch.equal(a["scm"], s.scm[2])
    ds.set_epoch(1)
    assert not torch.allclose(ds[2]["obj_points"], a["obj_points"])
    with torch.no_grad():
        assert (hand(a["mano"][None]).vertices[0] - a["hand_vertices"]).abs().max() < 1e-5
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=3)))
    assert batch["obj_points"].shape == (3, N, 3)
    with pytest.raises(IndexError):
        ds[len(ds)]


def _distance_to_surface(mesh, points):
    import trimesh

    return trimesh.proximity.closest_point(mesh, np.asarray(points, np.float64))[1]


def test_object_surface_lies_under_the_sample_points(bundle, hand):
    from clickdiff_lite.data import object_surface

    s = load_samples("synthetic", "test", N, root=bundle.parent, hand=hand)
    m = object_surface(s, 0)
    assert m is not None and m.is_watertight
    assert _distance_to_surface(m, s.obj_points[0].numpy()).max() < 1e-6
    # a sample whose points were moved no longer matches its mesh: no wrong surface is drawn
    moved = s.subset([0])
    moved.obj_points[0, :5] += 0.01
    assert object_surface(moved, 0) is None


def test_object_surface_of_a_posed_grab_frame(grab_subset, hand):
    from clickdiff_lite.data import object_surface

    s = load_samples("grab", "test", N, root=grab_subset, hand=hand)
    for i in (0, len(s) - 1):
        m = object_surface(s, i)
        assert m is not None and _distance_to_surface(m, s.obj_points[i].numpy()).max() < 1e-5
