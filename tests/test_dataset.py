"""GraspSamples container and the z-rotation augmentation of GraspBatchSource."""
from __future__ import annotations

import math

import pytest
import torch

from clickdiff_lite.contact import contact_distance, semantic_contact_map
from clickdiff_lite.data.dataset import GraspBatchSource, GraspSamples, rotate_grasp_z
from clickdiff_lite.hand.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from clickdiff_lite.errors import InputError


def _fake_samples(hand, s=6, n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    mano = torch.zeros(s, 61)
    mano[:, 0:3] = 1.5 * (torch.rand(s, 3, generator=g) - 0.5)
    mano[:, 3:48] = 0.3 * torch.randn(s, 45, generator=g)
    mano[:, 48:51] = 0.05 * torch.randn(s, 3, generator=g)
    mano[:, 51:61] = 0.5 * torch.randn(s, 10, generator=g)
    out = hand(mano)
    pts = 0.05 * torch.randn(s, n, 3, generator=g)
    d = contact_distance(pts, out.vertices)
    scm = semantic_contact_map(pts, out.vertices, hand.scm_labels, tau=0.03)
    return GraspSamples(obj_points=pts, obj_normals=torch.nn.functional.normalize(pts, dim=-1), mano=mano,
                        hand_vertices=out.vertices.detach(), hand_joints=out.joints.detach(), contact_distance=d,
                        contact_heatmap=(1 - d / 0.02).clamp(0, 1), binary=(d < 0.005).float(),
                        gaussian=(d < 0.005).float(), scm=scm, object_names=[f"o{i % 2}" for i in range(s)])


def test_axis_angle_round_trip():
    g = torch.Generator().manual_seed(0)
    aa = torch.randn(500, 3, generator=g)
    aa = aa / aa.norm(dim=-1, keepdim=True) * torch.rand(500, 1, generator=g) * (math.pi - 1e-3)
    aa = torch.cat([aa, torch.tensor([[0.0, 0, 0], [math.pi - 1e-6, 0, 0], [0, 1e-9, 0]])])
    R = axis_angle_to_matrix(aa.double())
    R2 = axis_angle_to_matrix(matrix_to_axis_angle(R))
    assert (R - R2).abs().max() < 1e-9


def test_rotation_augmentation_matches_the_hand_layer(hand):
    """Rotating the MANO params reproduces the rotated hand to 1e-5 m; the SCM stays valid."""
    s = _fake_samples(hand)
    batch = {k: v for k, v in s.tensors().items()}
    angle = torch.linspace(0.3, 5.9, len(s))
    from clickdiff_lite.data.dataset import wrist_rest_joint

    rot = rotate_grasp_z(batch, angle, wrist_rest_joint(hand, s.mano[:, 51:61]))
    again = hand(rot["mano"])
    err_v = (again.vertices - rot["hand_vertices"]).abs().max().item()
    err_j = (again.joints - rot["hand_joints"]).abs().max().item()
    print(f"augmentation: max vertex error {err_v:.2e} m, joint error {err_j:.2e} m")
    assert err_v < 1e-5 and err_j < 1e-5
    scm_rot = semantic_contact_map(rot["obj_points"], rot["hand_vertices"], hand.scm_labels, tau=0.03)
    assert torch.equal(scm_rot, s.scm)
    assert (rot["obj_points"][..., 2] - s.obj_points[..., 2]).abs().max() < 1e-6  # about z: heights unchanged


def test_batch_source_seeded(hand):
    s = _fake_samples(hand)
    src = GraspBatchSource(s, augment=True, hand=hand)
    idx = torch.tensor([0, 3, 5])
    a = src.batch(idx, torch.Generator().manual_seed(1), "cpu")
    b = src.batch(idx, torch.Generator().manual_seed(1), "cpu")
    c = src.batch(idx, torch.Generator().manual_seed(2), "cpu")
    assert torch.equal(a["obj_points"], b["obj_points"]) and not torch.equal(a["obj_points"], c["obj_points"])
    assert torch.equal(a["scm"], s.scm[idx])
    plain = GraspBatchSource(s, augment=False, fields=["obj_points", "scm"]).batch(idx, torch.Generator(), "cpu")
    assert set(plain) == {"obj_points", "scm"} and torch.equal(plain["obj_points"], s.obj_points[idx])
    with pytest.raises(InputError, match="needs the hand model"):
        GraspBatchSource(s, augment=True)


def test_samples_validation_and_subsets(hand):
    s = _fake_samples(hand)
    assert len(s.subset([0, 2])) == 2 and s.subset(slice(0, 3)).object_names == ["o0", "o1", "o0"]
    assert len(s.of_object("o1")) == 3 and len(GraspSamples.concat([s, s])) == 12
    with pytest.raises(InputError, match="no sample grasps"):
        s.of_object("mug")
    t = s.tensors()
    t["scm"] = t["scm"][:, :, :4]
    with pytest.raises(InputError, match="scm must have shape"):
        GraspSamples(**t, object_names=s.object_names)
