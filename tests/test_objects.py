"""clickdiff_lite.objects: the procedural library, mesh loading, surface sampling, SDF grids.

Numbers that could fail: watertightness, sizes, centroids, split disjointness, area-weighted sampling,
SDF error against trimesh's exact signed distance, SDF gradients against surface normals.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import torch
import trimesh

from clickdiff_lite.errors import DataError, InputError
from clickdiff_lite.objects import (
    FAMILIES, TEST_OBJECTS, TRAIN_OBJECTS, SDFGrid, list_objects, load_object, object_info, render_gallery,
    sample_points, sdf_grid, signed_distance,
)
from clickdiff_lite.objects import library, sdf as sdf_module


def exact_sdf(mesh, points):
    """trimesh's exact signed distance with OUR sign (negative inside)."""
    return -trimesh.proximity.signed_distance(mesh, points)


@pytest.fixture(autouse=True)
def _private_sdf_cache(tmp_path, monkeypatch):
    """Every test builds its own SDF grids: no memory or disk cache from another test or run."""
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(sdf_module, "_MEMORY_CACHE", {})


# --------------------------------------------------------------------------------------------------
# the library
# --------------------------------------------------------------------------------------------------
def test_library_counts_and_split():
    names = list_objects()
    train_fam = {FAMILIES[n] for n in TRAIN_OBJECTS}
    test_fam = {FAMILIES[n] for n in TEST_OBJECTS}
    print(f"\n{len(names)} objects, {len(set(FAMILIES.values()))} families; train {len(TRAIN_OBJECTS)} "
          f"objects / {len(train_fam)} families, test {len(TEST_OBJECTS)} objects / families {sorted(test_fam)}")
    assert len(names) >= 20 and len(set(names)) == len(names)
    assert len(set(FAMILIES.values())) >= 10
    assert len(TRAIN_OBJECTS) >= 16 and len(TEST_OBJECTS) >= 4
    assert not train_fam & test_fam, "a test family also appears in training"
    assert sorted(TRAIN_OBJECTS + TEST_OBJECTS) == sorted(names)
    assert list_objects("train") == list(TRAIN_OBJECTS) and list_objects("test") == list(TEST_OBJECTS)
    for required in ("mug", "bottle", "bowl", "wineglass", "fryingpan", "box", "sphere", "cylinder", "torus",
                     "tube", "camera"):
        assert required in FAMILIES.values(), required
    with pytest.raises(InputError, match="split"):
        list_objects("val")


def test_every_library_object_is_closed_real_sized_and_centred():
    rows = []
    for name in list_objects():
        m = load_object(name)
        info = object_info(name)
        ext = np.sort(m.extents)
        rows.append(f"{name:14s} {info.family:11s} {info.split:5s} "
                    f"{' x '.join(f'{100 * e:5.1f}' for e in m.extents)} cm  {1e6 * m.volume:6.0f} cm^3  "
                    f"{len(m.faces):6d} faces")
        assert m.is_watertight and m.is_winding_consistent, name
        assert m.volume > 0, f"{name}: inward-facing (volume {m.volume})"
        assert np.abs(m.centroid).max() < 1e-9, f"{name}: centroid {m.centroid}"
        assert 0.04 <= ext[-1] <= 0.40, f"{name}: longest side {ext[-1]} m is not hand-object sized"
        assert ext[0] >= 0.005, f"{name}: thinnest side {ext[0]} m"
        assert 1e-5 <= m.volume <= 2e-3, f"{name}: volume {m.volume} m^3"
        assert 500 <= len(m.faces) <= 20000, f"{name}: {len(m.faces)} faces"
        assert np.isclose(info.volume, m.volume) and info.n_faces == len(m.faces)
        assert m.metadata["family"] == info.family and m.metadata["split"] == info.split
    print("\n" + "\n".join(rows))


def test_library_is_deterministic_and_returns_copies():
    for name in ("mug", "camera", "banana"):
        a = library.S.finish(library._CATALOGUE[name][2](), name)   # bypass the per-process cache
        b = library.S.finish(library._CATALOGUE[name][2](), name)
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    m = load_object("mug")
    m.apply_translation((1.0, 0, 0))
    assert np.abs(load_object("mug").centroid).max() < 1e-9, "load_object must hand out copies"


def test_outward_normals_on_every_object():
    """A point 0.5 mm out along the face normal is outside, 0.5 mm in is inside (thinnest wall 2.5 mm)."""
    worst = []
    for name in list_objects():
        m = load_object(name)
        p, n = sample_points(m, 400, seed=1)
        out = signed_distance(m, p + 5e-4 * n, spacing=0.002)
        inn = signed_distance(m, p - 5e-4 * n, spacing=0.002)
        frac = min((out > 0).mean(), (inn < 0).mean())
        worst.append((frac, name))
        assert frac >= 0.99, f"{name}: only {frac:.3f} of offsets are on the expected side"
    print(f"\nworst outward fraction: {min(worst)}")


def test_mug_handle_is_a_real_loop():
    for name in ("mug", "mug_large"):
        m = load_object(name)
        assert m.euler_number == 0, f"{name}: genus-1 surface expected (body + handle loop), got chi={m.euler_number}"
        # the hole of the handle: the middle of the gap between wall and handle is outside the mug
        body_r = object_info(name).extents[1] / 2               # the handle is along +X, the body is round
        xmax = m.bounds[1, 0]
        z_mid = 0.5 * (m.bounds[0, 2] + m.bounds[1, 2])
        wall_x = m.bounds[0, 0] + 2 * body_r
        hole = np.array([[0.5 * (wall_x + xmax), 0.0, z_mid]])
        assert xmax - wall_x > 0.02, f"{name}: handle reaches only {xmax - wall_x:.3f} m out"
        assert signed_distance(m, hole)[0] > 0.003, f"{name}: no free space inside the handle"
        ray = trimesh.ray.ray_triangle.RayMeshIntersector(m)
        hits = ray.intersects_location(hole, np.array([[0.0, 1.0, 0.0]]))[0]
        assert len(hits) == 0, f"{name}: a finger pushed through the handle hole hits the mesh"


def test_unknown_names_and_bad_paths(tmp_path):
    with pytest.raises(InputError) as e:
        load_object("mugg")
    msg = str(e.value)
    assert "'mugg'" in msg and "mug" in msg and "bottle_water" in msg and "path" in msg
    missing = tmp_path / "nope.ply"
    with pytest.raises(DataError, match="nope.ply"):
        load_object(missing)
    with pytest.raises(DataError, match="nope.ply"):
        load_object(str(missing))
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"this is not a mesh\x00\x01")
    with pytest.raises(DataError, match="garbage.ply"):
        load_object(garbage)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(DataError, match="notes.txt"):
        load_object(text)
    with pytest.raises(InputError):
        object_info("not_an_object")


def test_load_mesh_files_roundtrip(tmp_path):
    box = load_object("box_rect")
    for suffix in (".stl", ".obj", ".ply"):
        path = tmp_path / f"box{suffix}"
        box.export(path)
        m = load_object(path)
        assert np.isclose(m.volume, box.volume, rtol=1e-5) and np.allclose(m.extents, box.extents, atol=1e-6)
    moved = box.copy()
    moved.apply_translation((0.1, 0.2, 0.3))
    moved.export(tmp_path / "moved.ply")
    assert np.allclose(load_object(tmp_path / "moved.ply").centroid, (0.1, 0.2, 0.3), atol=1e-6)
    c = load_object(tmp_path / "moved.ply", center=True)
    assert np.abs(c.centroid).max() < 1e-9 and np.allclose(c.metadata["centroid_offset"], (0.1, 0.2, 0.3), atol=1e-6)


def test_load_grab_meshes(grab_subset):
    for name in ("mug", "camera", "wineglass"):
        m = load_object(grab_subset / "obj_meshes" / f"{name}.ply")
        print(f"\nGRAB {name}: {len(m.faces)} faces, extents {np.round(100 * m.extents, 1)} cm, "
              f"watertight {m.is_watertight}")
        assert len(m.faces) > 1000 and 0.05 < m.extents.max() < 0.3   # metres
        raw = trimesh.load(grab_subset / "obj_meshes" / f"{name}.ply", process=False)
        assert np.array_equal(m.vertices, raw.vertices), "file vertices must keep their order (datasets index them)"


# --------------------------------------------------------------------------------------------------
# sampling
# --------------------------------------------------------------------------------------------------
def test_sampling_is_area_weighted_on_an_unequal_box():
    box = load_object("box_rect")                           # 12 x 8 x 4 cm: faces 96, 48, 32 cm^2
    p, n = sample_points(box, 40000, seed=0)
    axis = np.argmax(np.abs(n), axis=1)
    ext = box.extents
    areas = np.array([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]])
    expected = areas / areas.sum()
    got = np.bincount(axis, minlength=3) / len(axis)
    print(f"\nsample fraction per face pair {np.round(got, 4)} vs area fraction {np.round(expected, 4)}")
    assert np.allclose(got, expected, atol=0.01)
    # uniform within a face too: the +Z face's samples fill its quadrants equally
    top = p[(axis == 2) & (n[:, 2] > 0)]
    quad = np.bincount((top[:, 0] > 0) * 2 + (top[:, 1] > 0), minlength=4) / len(top)
    assert np.allclose(quad, 0.25, atol=0.02)


def test_sampling_reproducible_unit_outward_normals():
    m = load_object("sphere_medium")
    p1, n1 = sample_points(m, 1000, seed=3)
    p2, n2 = sample_points(m, 1000, seed=3)
    p3, _ = sample_points(m, 1000, seed=4)
    assert p1.shape == (1000, 3) and n1.shape == (1000, 3) and p1.dtype == np.float32 and n1.dtype == np.float32
    assert np.array_equal(p1, p2) and np.array_equal(n1, n2) and not np.array_equal(p1, p3)
    assert np.allclose(np.linalg.norm(n1, axis=1), 1, atol=1e-5)
    cos = np.sum(n1 * p1, axis=1) / np.linalg.norm(p1, axis=1)   # a sphere's outward normal is radial
    assert cos.min() > 0.99
    assert np.allclose(np.linalg.norm(p1, axis=1), 0.04, atol=3e-4)
    _, _, faces = sample_points(m, 10, seed=0, return_faces=True)
    assert faces.shape == (10,) and faces.dtype == np.int64


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, None])
def test_sampling_rejects_bad_counts(bad):
    with pytest.raises(InputError, match="n must be"):
        sample_points(load_object("box_small"), bad, seed=0)


# --------------------------------------------------------------------------------------------------
# SDF grids
# --------------------------------------------------------------------------------------------------
def _ten_cm_objects():
    mug = load_object("mug")
    mug.apply_scale(0.10 / mug.extents.max())
    return {"box 10 cm": trimesh.creation.box((0.1, 0.1, 0.1)),
            "sphere 10 cm": trimesh.creation.icosphere(4, radius=0.05),
            "mug 10 cm": mug}


def test_sdf_error_within_2cm_of_a_10cm_object():
    rng = np.random.default_rng(0)
    for label, mesh in _ten_cm_objects().items():
        t0, c0 = time.perf_counter(), time.process_time()
        grid = sdf_grid(mesh)                               # default resolution, no cache (fixture)
        build, cpu = time.perf_counter() - t0, time.process_time() - c0
        lo, hi = mesh.bounds
        cand = rng.uniform(lo - 0.02, hi + 0.02, size=(2500, 3))
        exact = exact_sdf(mesh, cand)
        keep = np.abs(exact) <= 0.02
        pts, exact = cand[keep], exact[keep]
        err = np.abs(grid.query(pts) - exact)
        near = np.abs(exact) <= 0.005
        print(f"\n{label}: grid {grid.shape}, pitch {1e3 * grid.pitch:.2f} mm, build {build:.2f} s wall "
              f"({cpu:.2f} s CPU, all threads); "
              f"{len(pts)} points within 2 cm: max error {1e3 * err.max():.3f} mm, mean {1e3 * err.mean():.3f} mm "
              f"(within 5 mm: max {1e3 * err[near].max():.3f} mm)")
        assert len(pts) > 800
        assert err.max() <= 1e-3, f"{label}: SDF error {err.max()} m"
        # CPU time, not wall time: the 2-core machine is shared, wall time there measures the neighbours
        assert cpu < 5.0, f"{label}: build took {cpu:.2f} s of CPU ({build:.2f} s wall)"
        assert grid.meta["n_sign_flipped"] == 0 and grid.meta["n_negative_outside_bbox"] == 0


def test_sdf_sign_and_far_values():
    sphere = trimesh.creation.icosphere(4, radius=0.05)
    grid = sdf_grid(sphere, resolution=64)
    q = grid.query(np.array([[0, 0, 0], [0.02, 0, 0], [0.049, 0, 0], [0.051, 0, 0], [0.07, 0, 0]]))
    # deep inside the value is interpolated across the SDF's kink at the centre (pitch 3 mm here)
    assert q[0] < -0.045 and q[1] < -0.028 and q[2] < 0 < q[3] and q[4] > 0.019
    # outside the grid box: clamped value + distance to the box, an upper bound that grows with distance
    far = np.array([[0.3, 0, 0], [0, -0.5, 0], [0.2, 0.2, 0.2]])
    got = grid.query(far)
    true = np.linalg.norm(far, axis=1) - 0.05
    assert np.all(got >= true - 1e-3) and np.all(got <= true + 0.1) and np.allclose(got[:2], true[:2], atol=1e-3)
    # continuity across the box boundary
    b = grid.bounds[1, 0]
    inside_edge, outside_edge = grid.query(np.array([[b - 1e-6, 0, 0], [b + 1e-6, 0, 0]]))
    assert abs(outside_edge - inside_edge) < 1e-5


def test_sdf_gradient_follows_the_surface_normal():
    for label, mesh in _ten_cm_objects().items():
        if label == "box 10 cm":
            continue                                        # edges/corners: the normal is not unique there
        grid = sdf_grid(mesh)
        p, n = sample_points(mesh, 2000, seed=5)
        offset = np.random.default_rng(5).uniform(-1.5e-3, 3e-3, size=(2000, 1))
        x = torch.tensor(p + offset * n, dtype=torch.float32, requires_grad=True)
        grid.query(x).sum().backward()
        g = x.grad.numpy()
        cos = np.sum(g * n, axis=1) / np.maximum(np.linalg.norm(g, axis=1), 1e-12)
        print(f"\n{label}: gradient-normal cosine median {np.median(cos):.4f}, "
              f"fraction > 0.9: {(cos > 0.9).mean():.4f}, gradient norm median {np.median(np.linalg.norm(g, axis=1)):.3f}")
        assert (cos > 0.9).mean() >= 0.95
        assert abs(np.median(np.linalg.norm(g, axis=1)) - 1) < 0.05     # |grad SDF| = 1


def test_sdf_query_api_dtype_device_and_gradients_outside():
    grid = sdf_grid(load_object("box_small"), resolution=40)
    pts = torch.tensor([[0.0, 0.0, 0.0], [0.3, 0.1, -0.2]], dtype=torch.float64, requires_grad=True)
    out = grid.query(pts)
    assert out.dtype == torch.float64 and out.shape == (2,)
    out.sum().backward()
    assert torch.isfinite(pts.grad).all() and pts.grad[1].norm() > 0.5      # outside: points away from the box
    batched = grid.query(torch.zeros(4, 5, 3))
    assert batched.shape == (4, 5) and torch.allclose(batched, torch.full((4, 5), -0.025), atol=3e-3)  # centre: SDF kink
    assert isinstance(grid.query(np.zeros((3, 3))), np.ndarray)
    moved = grid.to("cpu")
    assert moved.device.type == "cpu" and torch.equal(moved.values, grid.values)
    d = grid.to_dict()
    assert set(d) == {"values", "origin", "pitch", "meta"} and d["values"].shape == grid.shape
    with pytest.raises(InputError, match="points"):
        grid.query(torch.zeros(3, 2))
    if torch.cuda.is_available():
        with pytest.raises(InputError, match="grid.to"):
            grid.query(torch.zeros(1, 3, device="cuda"))
        gpu = grid.to("cuda")
        assert torch.allclose(gpu.query(torch.zeros(1, 3, device="cuda")).cpu(), grid.query(torch.zeros(1, 3)))


def test_sdf_closed_form_gradient_equals_finite_differences_inside_and_outside_the_box():
    """SDFGrid.query's gradient is written out (objects.sdf._GridQuery): it must be the derivative of its values,
    inside the grid box (the trilinear lerps) and outside it (the distance to the box), in float64."""
    grid = sdf_grid(load_object("mug"), resolution=48)
    lo, hi = grid.bounds
    rng = np.random.default_rng(0)
    inside = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), size=(3, 7, 3))
    outside = hi + rng.uniform(0.01, 0.05, size=(5, 3)) * rng.choice([-1, 1], size=(5, 3))
    for pts in (inside, outside):
        x = torch.tensor(pts, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(grid.query, (x,), eps=1e-8, atol=1e-5, rtol=1e-4)
    x = torch.tensor(inside, dtype=torch.float32, requires_grad=True)
    with torch.no_grad():
        plain = grid.query(x)
    assert torch.equal(grid.query(x), plain)                  # the same values with and without the gradient


def test_sdf_save_load_and_cache(tmp_path):
    mesh = load_object("torus_small")
    grid = sdf_grid(mesh, resolution=48)
    assert list((tmp_path / "cache" / "sdf").glob("*.npz")), "the grid is cached on disk"
    t0 = time.perf_counter()
    again = sdf_grid(mesh, resolution=48)
    assert time.perf_counter() - t0 < 0.05 and torch.equal(again.values, grid.values)
    sdf_module._MEMORY_CACHE.clear()
    from_disk = sdf_grid(mesh, resolution=48)
    assert torch.equal(from_disk.values, grid.values) and from_disk.pitch == grid.pitch
    path = grid.save(tmp_path / "torus.npz")
    loaded = SDFGrid.load(path)
    assert torch.equal(loaded.values, grid.values) and torch.equal(loaded.origin, grid.origin)
    assert loaded.meta["resolution"] == 48 and loaded.meta["sign"] == "negative inside"
    with pytest.raises(DataError, match="missing.npz"):
        SDFGrid.load(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not an npz")
    with pytest.raises(DataError, match="bad.npz"):
        SDFGrid.load(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="resolution"):
        sdf_grid(mesh, resolution=4)
    with pytest.raises(InputError, match="padding"):
        sdf_grid(mesh, padding=-0.01)


def test_sdf_on_open_grab_meshes(grab_subset):
    """GRAB's camera and bowl are not watertight: the grid's inside volume still matches the mesh volume."""
    for name in ("camera", "bowl"):
        mesh = load_object(grab_subset / "obj_meshes" / f"{name}.ply")
        t0 = time.perf_counter()
        grid = sdf_grid(mesh)
        build = time.perf_counter() - t0
        inside = (grid.values < 0).sum().item() * grid.pitch ** 3
        p, n = sample_points(mesh, 2000, seed=0)
        wrong_out = (grid.query(p + 3e-3 * n) <= 0).mean()
        print(f"\nGRAB {name}: watertight {mesh.is_watertight}, build {build:.2f} s, inside volume "
              f"{1e6 * inside:.1f} cm^3 vs mesh {1e6 * mesh.volume:.1f} cm^3, signs fixed "
              f"{grid.meta['n_sign_flipped']}, points 3 mm outside read as inside: {wrong_out:.4f}")
        assert abs(inside - mesh.volume) / mesh.volume < 0.05
        assert wrong_out < 0.01
        assert grid.query(grid.bounds[:1])[0] > 0.02           # the grid's corner is far outside
        assert grid.meta["n_negative_outside_bbox"] == 0
        assert grid.meta["n_sign_flipped"] <= 5                 # folds/holes handled locally (camera had 45)


def test_signed_distance_matches_trimesh():
    mesh = load_object("camera")
    pts = np.random.default_rng(2).uniform(mesh.bounds[0] - 0.02, mesh.bounds[1] + 0.02, size=(1500, 3))
    err = np.abs(signed_distance(mesh, pts) - exact_sdf(mesh, pts))
    sign_ok = np.sign(signed_distance(mesh, pts)) == np.sign(exact_sdf(mesh, pts))
    print(f"\nsigned_distance vs trimesh on camera (1500 points within 2 cm of the box): max {err.max():.2e} m")
    assert err.max() < 2e-5 and sign_ok.all()


def test_render_gallery(tmp_path):
    path = render_gallery(["mug", "bottle_water", "fryingpan"], tmp_path / "gallery.png", columns=3)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    with pytest.raises(InputError):
        render_gallery([], tmp_path / "empty.png")
