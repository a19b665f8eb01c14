"""Simulation displacement (GraspTTA's protocol on MuJoCo + CoACD): free fall, resting, clamping, the cache, errors."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("coacd")
trimesh = pytest.importorskip("trimesh")

from clickdiff_lite import simulation as sim  # noqa: E402
from clickdiff_lite.errors import InputError  # noqa: E402

#: 35 semi-implicit Euler steps of 1/240 s under 9.8 m/s^2 (PyBullet and MuJoCo both): g dt^2 n (n + 1) / 2, cm
FREE_FALL_CM = 9.8 * (1 / 240) ** 2 * 35 * 36 / 2 * 100


def _box(extents, centre=(0.0, 0.0, 0.0)):
    m = trimesh.creation.box(extents)
    m.apply_translation(centre)
    return m


@pytest.fixture()
def cube():
    return _box((0.04, 0.04, 0.04))


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))


def test_free_fall_matches_the_protocol(cube):
    far = _box((0.01, 0.01, 0.01), (1.0, 1.0, 1.0))  # a "hand" nowhere near the object
    d = sim.simulation_displacement(far.vertices, far.faces, cube)
    assert d == pytest.approx(FREE_FALL_CM, abs=0.01)  # 10.72 cm
    assert abs(d - 0.5 * 9.8 * (35 / 240) ** 2 * 100) < 0.3  # the continuous-time 10.42 cm
    # gravity is a parameter: along +y (GraspTTA's frame) the object falls the same distance along +y
    d_y = sim.simulation_displacement(far.vertices, far.faces, cube, config=sim.SimConfig(gravity=(0, 9.8, 0)))
    assert d_y == pytest.approx(d, abs=1e-6)


def test_object_resting_on_a_static_box_barely_moves(cube):
    slab = _box((0.2, 0.2, 0.02), (0, 0, -0.0305))  # top face 0.5 mm below the cube
    assert sim.simulation_displacement(slab.vertices, slab.faces, cube) < 0.5


def _slabs(gap):
    """Two static slabs at the cube's +-x faces (0.5 mm into it), moved ``gap`` metres outwards each."""
    a = _box((0.02, 0.2, 0.2), (-0.0295 - gap, 0, 0))
    b = _box((0.02, 0.2, 0.2), (0.0295 + gap, 0, 0))
    return trimesh.util.concatenate([a, b])  # two connected components = two convex pieces


def test_friction_holds_a_clamped_box_and_a_loose_one_falls(cube):
    held = _slabs(0.0)
    loose = _slabs(0.02)
    d = sim.simulation_displacements(np.stack([held.vertices, loose.vertices]), held.faces, cube)
    assert d[0] < 1.0
    assert d[1] == pytest.approx(FREE_FALL_CM, abs=0.05)


def test_pose_of_the_object_is_applied(cube):
    slab = _box((0.2, 0.2, 0.02), (0.3, 0, -0.0305))
    c, s = np.cos(0.5), np.sin(0.5)
    R = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # about z: the cube's bottom stays at z = -0.02
    held = sim.simulation_displacement(slab.vertices, slab.faces, cube, obj_rotmat=R, obj_transl=(0.3, 0, 0))
    fallen = sim.simulation_displacement(slab.vertices, slab.faces, cube)
    assert held < 0.5 and fallen == pytest.approx(FREE_FALL_CM, abs=0.05)


def test_decomposition_is_cached_and_a_corrupt_cache_is_rebuilt(cube, monkeypatch):
    calls = []
    real = sim._run_coacd
    monkeypatch.setattr(sim, "_run_coacd", lambda *a: calls.append(1) or real(*a))
    cfg = sim.SimConfig()
    p1 = sim.convex_parts(cube.vertices, cube.faces, cfg)
    p2 = sim.convex_parts(cube.vertices, cube.faces, cfg)
    assert len(calls) == 1 and all(np.allclose(a, b) for a, b in zip(p1, p2))
    path = sim.decomposition_cache_path(cube.vertices, cube.faces, cfg)
    assert path.is_file() and not list(path.parent.glob("*.tmp"))
    path.write_bytes(b"not an npz file")
    p3 = sim.convex_parts(cube.vertices, cube.faces, cfg)
    assert len(calls) == 2 and all(np.allclose(a, b) for a, b in zip(p1, p3))
    assert sim._read_parts(path) is not None  # rewritten
    sim.convex_parts(cube.vertices, cube.faces, sim.SimConfig(coacd_threshold=0.1))
    assert len(calls) == 3  # other settings, other key


def test_hand_pieces_follow_the_skinning_segments(hand):
    pieces = sim.hand_hulls(hand.rest_vertices, hand.faces, hand.weights.argmax(1))
    assert len(pieces) == 16
    allp = np.concatenate(pieces)
    assert np.allclose(allp.min(0), hand.rest_vertices.min(0), atol=1e-9)
    assert np.allclose(allp.max(0), hand.rest_vertices.max(0), atol=1e-9)


@pytest.mark.parametrize("kwargs, words", [
    (dict(hand_vertices=np.zeros((10, 2))), "hand_vertices must have shape (V, 3)"),
    (dict(hand_vertices=np.full((8, 3), np.nan)), "hand_vertices holds NaN"),
    (dict(hand_vertices=np.random.default_rng(0).random((8, 3)) * 100), "divide millimetres by 1000"),
    (dict(hand_faces=np.array([[0, 1, 99]])), "hand_faces indexes vertices"),
    (dict(obj="mug"), "obj must be a trimesh.Trimesh"),
    (dict(obj_rotmat=np.ones((3, 3))), "obj_rotmat must be a rotation matrix"),
    (dict(hand_labels=np.zeros(3)), "hand_labels must have shape (8,)"),
])
def test_bad_inputs_name_the_value(cube, kwargs, words):
    slab = _box((0.2, 0.2, 0.02), (0, 0, -0.0305))
    args = dict(hand_vertices=slab.vertices, hand_faces=slab.faces, obj=cube)
    args.update(kwargs)
    with pytest.raises(InputError) as e:
        sim.simulation_displacement(args.pop("hand_vertices"), args.pop("hand_faces"), args.pop("obj"), **args)
    assert words in str(e.value)


@pytest.mark.parametrize("kwargs, words", [
    (dict(timestep=-1.0), "SimConfig.timestep"),
    (dict(n_steps=0), "SimConfig.n_steps"),
    (dict(gravity=(0, -9.8)), "SimConfig.gravity"),
    (dict(friction_mix="mean"), "SimConfig.friction_mix"),
    (dict(cone="round"), "SimConfig.cone"),
])
def test_bad_config_names_the_field(kwargs, words):
    with pytest.raises(InputError, match=words):
        sim.SimConfig(**kwargs)


def test_clearing_shift_leaves_the_asked_gap(cube):
    hand = _box((0.02, 0.02, 0.02), (0.03, 0, 0)).vertices  # touching the cube's +x face
    obj = cube.vertices
    s = sim._clearing_shifts(hand[None], obj[None], np.array([[1.0, 0, 0]]), 0.02)
    assert np.allclose(s, [[0.02, 0, 0]])
    gap = np.linalg.norm((hand + s[0])[:, None] - obj[None], axis=-1).min()
    assert gap >= 0.02 - 1e-9


def test_empty_batch_is_an_error(cube):
    with pytest.raises(InputError, match="B = 0"):
        sim.simulation_displacements(np.zeros((0, 8, 3)), cube.faces, cube)
