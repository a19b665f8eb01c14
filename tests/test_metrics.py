"""Metrics against hand-computed examples (every expected number below is worked out in the comment)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from clickdiff_lite import metrics
from clickdiff_lite.errors import InputError


def _joints(B=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return 0.05 * torch.randn(B, 21, 3, generator=g, dtype=torch.float64)


def test_mpjpe_translation_invariant_and_hand_computed():
    j = _joints()
    t = torch.tensor([0.03, -0.02, 0.05], dtype=torch.float64)
    assert metrics.mpjpe(j + t, j) == pytest.approx(0.0, abs=1e-9)
    # one non-root joint moved by 3 mm: error 3 mm on 1 of 21 joints -> 3/21 mm
    p = j.clone()
    p[:, 5, 0] += 0.003
    assert metrics.mpjpe(p, j) == pytest.approx(3.0 / 21, rel=1e-9)
    # only the root moved by 4 mm: the 20 other joints are 4 mm off relative to it -> 80/21 mm
    p = j.clone()
    p[:, 0, 1] += 0.004
    per = metrics.mpjpe(p, j, reduction="none")
    assert per.shape == (2,) and torch.allclose(per, torch.full((2,), 80.0 / 21, dtype=per.dtype))
    with pytest.raises(InputError, match="21"):
        metrics.mpjpe(j[:, :16], j[:, :16])


def test_mrrpe_equals_translation():
    j = _joints()
    obj = 0.03 * torch.randn(2, 100, 3, dtype=torch.float64)
    t = torch.tensor([0.003, 0.004, 0.0], dtype=torch.float64)  # |t| = 5 mm
    ho = metrics.mrrpe(metrics.hand_root(j + t), metrics.object_root(obj), metrics.hand_root(j), metrics.object_root(obj))
    assert ho == pytest.approx(5.0, rel=1e-9)
    # right and left hands translated together: their relative root does not change -> 0
    left = _joints(seed=1)
    rl = metrics.mrrpe(metrics.hand_root(j + t), metrics.hand_root(left + t), metrics.hand_root(j), metrics.hand_root(left))
    assert rl == pytest.approx(0.0, abs=1e-9)


def test_cdev_hand_computed():
    obj = torch.tensor([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]], dtype=torch.float64)
    gt = torch.tensor([[[0.0, 0.001, 0], [0.02, 0, 0.002], [0.0, 0.05, 0]]], dtype=torch.float64)  # 2 GT pairs (<3 mm)
    pred = gt + torch.tensor([0.0, 0.0, 0.01], dtype=torch.float64)
    # pair 1: pred (0, 1mm, 10mm) vs o=(0,0,0) -> sqrt(1 + 100) mm; pair 2: (20mm, 0, 12mm) vs (20mm,0,0) -> 12 mm
    expected = (math.sqrt(101.0) + 12.0) / 2
    assert metrics.cdev(pred, gt, obj) == pytest.approx(expected, rel=1e-9)
    # translated by t with GT vertices exactly on object points -> CDev = |t|
    gt2 = obj[None, :3].clone()
    assert metrics.cdev(gt2 + torch.tensor([0.006, 0.008, 0.0], dtype=torch.float64), gt2, obj) == pytest.approx(10.0)
    # a grasp without GT contact is NaN and skipped by the mean
    far = gt.clone() + 1.0
    per = metrics.cdev(torch.cat([pred, far]), torch.cat([gt, far]), obj, reduction="none")
    assert per[0] == pytest.approx(expected) and torch.isnan(per[1])
    assert metrics.cdev(torch.cat([pred, far]), torch.cat([gt, far]), obj) == pytest.approx(expected)


def _sphere_sdf(r=0.05):
    return lambda p: p.norm(dim=-1) - r  # negative inside


def test_success_rate_precision_and_iou():
    sdf = _sphere_sdf()
    V = 20
    on = torch.tensor([0.0, 0.0, 0.051], dtype=torch.float64)  # 1 mm outside -> contact
    off = torch.tensor([0.0, 0.0, 0.08], dtype=torch.float64)  # 3 cm outside -> no contact
    gt = off.repeat(1, V, 1)
    pred = off.repeat(1, V, 1)
    gt[0, 0:10] = on  # B = {0..9}
    pred[0, 5:15] = on  # A = {5..14}
    pred[0, 14] = torch.tensor([0.0, 0.0, 0.03], dtype=torch.float64)  # deep inside still counts as contact
    # |A∩B| = 5, |A| = 10, |A∪B| = 15
    assert metrics.success_rate(pred, gt, sdf) == pytest.approx(50.0)
    assert metrics.success_rate(pred, gt, sdf, mode="iou") == pytest.approx(100.0 / 3)
    none = off.repeat(1, V, 1)
    assert metrics.success_rate(none, gt, sdf) == 0.0  # no generated contact: not a success
    assert torch.isnan(metrics.success_rate(none, none, sdf, mode="iou", reduction="none"))[0]
    with pytest.raises(InputError, match="mode"):
        metrics.success_rate(pred, gt, sdf, mode="union")


def test_contact_sets_from_points_and_mesh():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    h = torch.tensor([[[0.0, 0, 0.0515], [0, 0, 0.06], [0, 0, 0.0]]], dtype=torch.float64)
    assert metrics.contact_vertices(h, mesh).tolist() == [[True, False, True]]  # inside counts with a mesh
    pts = torch.as_tensor(mesh.vertices)
    near = metrics.contact_vertices(h, pts)  # points only: no inside test
    assert near[0, 1].item() is False and near[0, 2].item() is False


def test_penetration_depth_and_contact_ratio():
    sdf = _sphere_sdf()
    h = torch.tensor([[[0.0, 0, 0.048], [0, 0, 0.1]], [[0.0, 0, 0.06], [0, 0, 0.1]]], dtype=torch.float64)
    per = metrics.penetration_depth(h, sdf, reduction="none")
    assert per[0] == pytest.approx(2.0) and per[1] == 0.0  # 2 mm inside; outside -> 0
    # grasp 0 penetrates, grasp 1 is 1 cm away (> 5 mm): 50 %
    assert metrics.contact_ratio(h, sdf) == pytest.approx(50.0)
    assert metrics.contact_ratio(h, sdf, tol=0.02) == pytest.approx(100.0)
    # HALO / ContactGen count only the hands that penetrate: grasp 0 (2 mm in) -> 50 %; a hand 3 mm *outside*
    # counts for GraspTTA (within 5 mm) but not for them
    near = torch.tensor([[[0.0, 0, 0.053], [0, 0, 0.1]]], dtype=torch.float64)
    assert metrics.contact_ratio(h, sdf, mode="penetration") == pytest.approx(50.0)
    assert metrics.contact_ratio(near, sdf) == 100.0 and metrics.contact_ratio(near, sdf, mode="penetration") == 0.0
    with pytest.raises(InputError, match="grasptta"):
        metrics.contact_ratio(h, sdf, mode="halo")


def _box_mesh(lo, hi):
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.box(extents=np.subtract(hi, lo))
    m.apply_translation(np.add(lo, hi) / 2)
    return m


def test_winding_number_and_intersection_volume():
    box = _box_mesh([0, 0, 0], [0.02, 0.02, 0.02])
    v, f = torch.as_tensor(box.vertices), box.faces
    w = metrics.winding_number(torch.tensor([[0.01, 0.01, 0.01], [0.03, 0.01, 0.01]]), v, f)
    assert abs(abs(float(w[0])) - 1) < 1e-9 and abs(float(w[1])) < 1e-9
    # 'hand' = a 2 cm cube, object = half-space x < 1 cm: intersection 1 x 2 x 2 cm = 4 cm^3
    # (1 mm voxel centres at 0.5, 1.5, .. 19.5 mm: 10 x 20 x 20 = 4000 voxels of 1e-3 cm^3)
    halfspace = lambda p: p[..., 0] - 0.01  # noqa: E731
    vol = metrics.intersection_volume(v[None].float(), f, halfspace, pitch=0.001)
    assert vol == pytest.approx(4.0, rel=1e-6)
    out = metrics.penetration(v[None].float(), halfspace, f, pitch=0.002)
    assert out["volume_cm3"] == pytest.approx(4.0, rel=1e-6) and out["depth_mm"] == pytest.approx(10.0, abs=1e-4)


def test_intersection_volume_box_pushed_into_box_is_exact():
    # object: a 4 cm cube centred at 0; "hand": a 2 x 3 x 1.5 cm box pushed 7 mm into its +x face, so the
    # overlap is 7 x 30 x 15 mm = 3.150 cm^3 exactly; voxel centres (not HALO's nodes) count it exactly
    obj = _box_mesh([-0.02, -0.02, -0.02], [0.02, 0.02, 0.02])
    box = _box_mesh([0.013, -0.011, -0.004], [0.033, 0.019, 0.011])
    vol = metrics.intersection_volume(torch.as_tensor(box.vertices), box.faces, obj, pitch=0.001)
    assert vol == pytest.approx(3.150, rel=1e-9)
    # the mesh path and the SDF path agree; far apart: 0
    sdf = lambda p: (p.abs() - 0.02).amax(-1)  # noqa: E731  the cube's SDF inside, its sign outside
    assert metrics.intersection_volume(torch.as_tensor(box.vertices), box.faces, sdf) == pytest.approx(3.150, rel=1e-9)
    away = torch.as_tensor(box.vertices) + torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
    assert metrics.intersection_volume(away, box.faces, obj) == 0.0


def test_intersection_volume_sphere_into_slab_within_one_percent():
    trimesh = pytest.importorskip("trimesh")
    # a 2 cm sphere (fine icosphere, off the voxel grid) pushed 1 cm into a slab whose top is at z = -1 cm:
    # the spherical cap pi h^2 (3 r - h) / 3 with r = 2, h = 1 cm: 5.236 cm^3
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.02)
    sphere.apply_translation((0.00013, 0.00031, 0.0))
    slab = _box_mesh([-0.1, -0.1, -0.03], [0.1, 0.1, -0.01])
    exact = math.pi * 1.0 ** 2 * (3 * 2.0 - 1.0) / 3
    vol = metrics.intersection_volume(torch.as_tensor(sphere.vertices), sphere.faces, slab, pitch=0.001)
    assert vol == pytest.approx(exact, rel=0.01)


def test_intersection_volume_of_posed_hands_converges(hand):
    from clickdiff_lite.objects import load_object

    mug = load_object("mug")
    rest = torch.as_tensor(hand.rest_vertices)
    centre = torch.as_tensor(mug.vertices.mean(0))
    coarse, fine = [], []
    # the hand at rest moved so that its palm centre sits 12 / 16 / 20 mm inside the mug's side wall
    for depth, direction in ((0.012, (1.0, 0.0, 0.0)), (0.016, (0.0, 1.0, 0.0)), (0.02, (-0.7, 0.7, 0.0))):
        u = torch.tensor(direction, dtype=torch.float64)
        u = u / u.norm()
        reach = float(((torch.as_tensor(mug.vertices) - centre) @ u).max())
        v = rest - rest.mean(0) + centre + u * (reach + 0.01 - depth)
        coarse.append(metrics.intersection_volume(v, hand.faces_closed, mug, pitch=0.001))
        fine.append(metrics.intersection_volume(v, hand.faces_closed, mug, pitch=0.0004))
    print('posed hands: 1 mm', coarse, '0.4 mm', fine)
    assert min(fine) > 1.0  # cm^3: a small overlap is a few voxels, whose count no grid gets within 1 %
    for c, f in zip(coarse, fine):  # 1 mm voxels against 0.4 mm ones (the exact volume to ~0.3 %)
        assert c == pytest.approx(f, rel=0.015)
    assert sum(coarse) == pytest.approx(sum(fine), rel=0.01)


def test_voxel_inside_mesh_parity_and_errors():
    box = _box_mesh([0.0, 0.0, 0.0], [0.004, 0.003, 0.002])
    inside = metrics.voxel_inside_mesh(box.vertices, box.faces, [0.0, 0.0, 0.0], (6, 5, 4), 0.001)
    assert inside.shape == (6, 5, 4) and inside.sum() == 4 * 3 * 2
    assert inside[:4, :3, :2].all() and not inside[4:].any()
    with pytest.raises(InputError, match="pitch"):
        metrics.voxel_inside_mesh(box.vertices, box.faces, [0, 0, 0], (2, 2, 2), 0.0)
    with pytest.raises(InputError, match="faces_closed"):
        metrics.intersection_volume(torch.as_tensor(box.vertices), np.array([[0, 1, 99]]), box)


def test_diversity_hand_computed():
    j = _joints(B=1)
    t = torch.tensor([0.0, 0.006, 0.008], dtype=torch.float64)  # 10 mm apart
    assert metrics.diversity(torch.cat([j, j + t])) == pytest.approx(10.0)
    # three grasps at 0, 10 mm, 20 mm along one axis: pairwise 10, 10, 20 -> mean 40/3 mm
    assert metrics.diversity(torch.cat([j, j + t, j + 2 * t])) == pytest.approx(40.0 / 3)
    # HALO's entropy / cluster size live in the canonical hand frame: two hand *shapes* (the tip of joint 20
    # moved 3 cm) x 4 grasps each, every grasp at its own random pose -> two equal clusters: ln 2 nats
    from clickdiff_lite.hand.rotations import axis_angle_to_matrix

    g = torch.Generator().manual_seed(1)
    base = _joints(B=1)
    other = base.clone()
    other[:, 20] += torch.tensor([0.03, 0.0, 0.0], dtype=torch.float64)
    # within a cluster one joint sits 1 mm / 3 mm from the others' mean: its cluster size is hand-computable
    shapes = []
    for b in (base, other):
        for dz in (-0.002, 0.0, 0.0, 0.002):
            x = b.clone()
            x[:, 16, 2] += dz
            shapes.append(x)
    shapes = torch.cat(shapes)
    R = axis_angle_to_matrix(torch.randn(8, 3, generator=g, dtype=torch.float64))
    posed = shapes @ R.transpose(1, 2) + 0.1 * torch.randn(8, 1, 3, generator=g, dtype=torch.float64)
    assert metrics.diversity(posed, mode="entropy", k=2) == pytest.approx(math.log(2), abs=1e-9)
    # distances to the cluster centre (cm): 0.2, 0, 0, 0.2 in each cluster -> mean 0.1 cm
    assert metrics.diversity(posed, mode="cluster_size", k=2) == pytest.approx(0.1, abs=1e-6)
    assert metrics.canonical_joints(posed[:1]).numpy() == pytest.approx(metrics.canonical_joints(shapes[:1]).numpy(),
                                                                         abs=1e-9)
    assert metrics.diversity(j.repeat(5, 1, 1), mode="entropy", k=3) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(InputError, match="cluster_size"):
        metrics.diversity(posed, mode="bits")
    with pytest.raises(InputError, match="at least 2"):
        metrics.diversity(j)


def test_evaluate_grasps_names_sr_mode():
    sdf = _sphere_sdf()
    j = _joints()
    verts = torch.tensor([[[0.0, 0, 0.0505], [0, 0, 0.09]]], dtype=torch.float64).repeat(2, 1, 1)
    obj = 0.05 * torch.nn.functional.normalize(torch.randn(500, 3, dtype=torch.float64), dim=-1)
    m = metrics.evaluate_grasps(j, j, verts, verts, obj, sdf=sdf, sr_mode="iou")
    assert "sr_iou_pct" in m and "sr_precision_pct" not in m
    assert m["mpjpe_mm"] == pytest.approx(0.0) and m["sr_iou_pct"] == pytest.approx(100.0)
    table = metrics.format_metrics(m)
    assert "IoU |A∩B|/|A∪B|" in table and "MPJPE (mm)" in table
