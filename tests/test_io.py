"""The official ClickDiff packed frame (clickdiff_lite/io.py): exact round trips both ways on vectors built here,
the SCM / binary-map inversion (the release stores 0 = touched), the point-major order, and the errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from clickdiff_lite.data import GraspSamples
from clickdiff_lite.errors import DataError, InputError
from clickdiff_lite.io import (OFFICIAL_LAYOUT, OFFICIAL_LENGTH, OFFICIAL_N, from_official, read_official, to_official,
                               write_official)

torch.set_num_threads(1)


def official_vectors(s: int = 2, seed: int = 0) -> np.ndarray:
    """(s, 22589) float32 frames in the release's layout, values like a real frame's (0/1 SCM and binary map)."""
    rng = np.random.default_rng(seed)
    v = np.zeros((s, OFFICIAL_LENGTH), np.float32)
    v[:, 0:61] = rng.normal(0.0, 0.3, (s, 61))
    v[:, 61:6205] = rng.normal(0.0, 0.04, (s, 6144))
    v[:, 6205:8253] = rng.random((s, 2048)) * 0.15
    v[:, 8253:18493] = rng.random((s, 10240)) > 0.05  # mostly 1: 0 = touched
    v[:, 18493:20541] = rng.random((s, 2048)) > 0.1
    v[:, 20541:22589] = rng.random((s, 2048))
    return v


def test_the_layout_adds_up_to_the_release_length():
    assert OFFICIAL_LENGTH == 22589 and OFFICIAL_N == 2048
    spans = sorted(OFFICIAL_LAYOUT.values())
    assert spans[0][0] == 0 and spans[-1][1] == 22589
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))  # contiguous, no gap, no overlap
    assert OFFICIAL_LAYOUT["scm_inverted"] == (8253, 18493) and OFFICIAL_LAYOUT["binary_inverted"] == (18493, 20541)


def test_official_vectors_round_trip_bit_for_bit(hand):
    v = official_vectors(3)
    s = from_official(v, hand=hand)
    assert len(s) == 3 and s.n_points == 2048 and s.obj_points.dtype == torch.float32
    back = to_official(s)
    assert back.dtype == np.float32 and back.shape == v.shape
    assert np.array_equal(back, v)  # exact, every block


def test_point_order_and_inversion(hand):
    v = official_vectors(1, seed=3)
    s = from_official(v[0], hand=hand)  # one (22589,) vector
    i, f = 1234, 3
    # points: x y z interleaved per point, point i at 61 + 3i
    assert s.obj_points[0, i].tolist() == v[0, 61 + 3 * i: 64 + 3 * i].tolist()
    assert s.contact_distance[0, i] == v[0, 6205 + i]
    # SCM point-major (row = point, column = finger), inverted: ours 1 = touched where the release has 0
    assert s.scm[0, i, f] == 1.0 - v[0, 8253 + 5 * i + f]
    assert torch.equal(s.scm[0], torch.from_numpy(1.0 - v[0, 8253:18493].reshape(2048, 5)))
    assert set(torch.unique(s.scm).tolist()) == {0.0, 1.0} and s.scm.mean() < 0.5  # touched points are few
    assert torch.equal(s.binary[0], torch.from_numpy(1.0 - v[0, 18493:20541]))
    assert torch.equal(s.gaussian[0], torch.from_numpy(v[0, 20541:22589]))  # the last map: as stored
    assert torch.equal(s.mano[0], torch.from_numpy(v[0, :61]))


def test_what_the_frame_lacks_is_rebuilt(hand):
    from clickdiff_lite.contact import contact_heatmap

    v = official_vectors(2, seed=1)
    s = from_official(v, hand=hand, names=["mug", "camera"])
    out = hand(s.mano)
    assert torch.allclose(s.hand_vertices, out.vertices.float()) and s.hand_joints.shape == (2, 21, 3)
    assert torch.equal(s.contact_heatmap, contact_heatmap(s.contact_distance).float())
    n = s.obj_normals
    assert n.shape == (2, 2048, 3) and torch.allclose(n.norm(dim=-1), torch.ones(2, 2048), atol=1e-5)
    assert s.object_names == ["mug", "camera"] and "official" in s.meta


def test_samples_round_trip_through_the_official_layout(hand):
    rng = np.random.default_rng(5)
    S, N = 2, OFFICIAL_N
    t = lambda *shape: torch.from_numpy(rng.normal(0, 0.05, shape).astype(np.float32))  # noqa: E731
    scm = torch.from_numpy((rng.random((S, N, 5)) < 0.03).astype(np.float32))
    binary = torch.from_numpy((rng.random((S, N)) < 0.1).astype(np.float32))
    ours = GraspSamples(obj_points=t(S, N, 3), obj_normals=t(S, N, 3), mano=t(S, 61), hand_vertices=t(S, 778, 3),
                        hand_joints=t(S, 21, 3), contact_distance=t(S, N).abs(), contact_heatmap=t(S, N),
                        binary=binary, gaussian=torch.rand(S, N), scm=scm, object_names=["a", "b"])
    v = to_official(ours)
    assert v[0, 8253 + 5 * 7 + 2] == 1.0 - scm[0, 7, 2]  # written inverted
    back = from_official(v, hand=hand)
    for name in ("mano", "obj_points", "contact_distance", "scm", "binary", "gaussian"):
        assert torch.equal(getattr(back, name), getattr(ours, name)), name


def test_write_and_read_a_file(hand, tmp_path):
    v = official_vectors(2, seed=2)
    s = from_official(v, hand=hand)
    path = write_official(s, tmp_path / "frames.npy")
    assert np.array_equal(np.load(path), v)
    again = read_official(path, hand=hand)
    assert np.array_equal(to_official(again), v) and again.source == str(path)
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, no leftovers


def test_the_release_dict_needs_allow_pickle_and_names_the_objects(hand, tmp_path):
    v = official_vectors(2, seed=4)
    path = tmp_path / "grab_demo.npy"
    np.save(path, {"data_dict": v, "frame_names": ["test/data/s4/mug_drink_2/228.npz",
                                                   "test/data/s1/camera_takepicture_1/40.npz"]}, allow_pickle=True)
    with pytest.raises(InputError, match="allow_pickle=True"):
        read_official(path, hand=hand)
    s = read_official(path, hand=hand, allow_pickle=True)
    assert s.object_names == ["mug", "camera"] and np.array_equal(to_official(s), v)


@pytest.mark.parametrize("length", [22588, 22590, 61 + 2048 * 3])
def test_a_vector_of_the_wrong_length_is_refused(length, hand):
    with pytest.raises(InputError) as e:
        from_official(np.zeros(length, np.float32), hand=hand)
    assert "22589" in str(e.value) and str(length) in str(e.value)


def test_other_errors_name_the_problem(hand, tmp_path):
    v = official_vectors(1)
    bad = v.copy()
    bad[0, 8253 + 10] = 0.5  # not a 0/1 SCM value
    with pytest.raises(InputError, match="scm_inverted.*0 / 1"):
        from_official(bad, hand=hand)
    nan = v.copy()
    nan[0, 100] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        from_official(nan, hand=hand)
    with pytest.raises(InputError, match="one object name per frame"):
        from_official(v, hand=hand, names=["a", "b"])
    with pytest.raises(DataError, match="does not exist"):
        read_official(tmp_path / "missing.npy", hand=hand)
    small = from_official(v, hand=hand).subset([0])
    small = GraspSamples(**{k: getattr(small, k)[:, :100] if getattr(small, k).dim() > 1 and
                            getattr(small, k).shape[1] == 2048 else getattr(small, k) for k in
                            ("obj_points", "obj_normals", "contact_distance", "contact_heatmap", "binary", "gaussian",
                             "scm")}, mano=small.mano, hand_vertices=small.hand_vertices,
                         hand_joints=small.hand_joints, object_names=small.object_names)
    with pytest.raises(InputError, match="2048 object points.*N = 100"):
        write_official(small, tmp_path / "x.npy")
    assert not (tmp_path / "x.npy").exists()
