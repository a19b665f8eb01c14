"""Finger labels of a posed hand mesh from its skeleton (``clickdiff_lite.hand.labels``), against the model's own
skinning-weight labels; moved here from ``test_contact.py`` with the code."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.hand import labels as hand_labels


def test_finger_labels_from_joints_toy_skeleton():
    """A straight toy finger: vertices along bones get the bone's finger and segment."""
    joints = torch.zeros(21, 3)
    from clickdiff_lite.constants import FINGER_JOINTS

    for f, (j1, j2, j3) in enumerate(FINGER_JOINTS):
        y = 0.02 * (f - 2)
        joints[j1] = torch.tensor([0.08, y, 0])
        joints[j2] = torch.tensor([0.12, y, 0])
        joints[j3] = torch.tensor([0.15, y, 0])
        joints[16 + f] = torch.tensor([0.175, y, 0])
    verts = torch.tensor([[0.165, 0.0, 0.004], [0.13, 0.02, -0.004], [0.04, 0.0, 0.0], [0.10, -0.04, 0.003]])
    assert hand_labels.finger_labels_from_joints(verts, joints, "distal").tolist() == [2, -1, -1, -1]
    assert hand_labels.finger_labels_from_joints(verts, joints, "finger").tolist() == [2, 3, -1, 0]
    with pytest.raises(InputError):
        hand_labels.finger_labels_from_joints(verts, joints, "palm")


def _standin_hand():
    hand_mod = pytest.importorskip("clickdiff_lite.hand", reason="clickdiff_lite.hand not built yet")
    if not hasattr(hand_mod, "load_hand"):
        pytest.skip("clickdiff_lite.hand.load_hand not built yet")
    return hand_mod.load_hand()


def _label_agreement(hand, params, faces):
    with torch.no_grad():
        out = hand(params)
    rows = []
    for v, j in zip(out.vertices, out.joints):
        distal = hand_labels.finger_labels_from_joints(v, j, "distal", faces=faces).numpy()
        finger = hand_labels.finger_labels_from_joints(v, j, "finger", faces=faces).numpy()
        rows.append(((distal == np.asarray(hand.scm_labels)).mean(), (finger == np.asarray(hand.finger_labels)).mean()))
    return np.asarray(rows)  # (B, 2): distal vs scm_labels, finger vs finger_labels


def test_finger_labels_from_joints_agree_at_rest():
    hand = _standin_hand()
    for faces in (None, hand.faces):
        agree = _label_agreement(hand, torch.zeros(1, 61), faces)[0]
        print(f"rest pose, faces={'yes' if faces is not None else 'no'}: distal {agree[0]:.4f}, finger {agree[1]:.4f}")
        assert (agree >= 0.95).all()


def test_finger_labels_from_joints_agree_posed():
    """32 realistic grasp poses (the GRAB pose prior's Gaussian, seeded) under random global rotations/shifts."""
    hand = _standin_hand()
    from clickdiff_lite.hand import load_grasp_prior

    prior = load_grasp_prior()
    rng = np.random.default_rng(0)
    params = torch.zeros(32, 61)
    params[:, 3:48] = torch.tensor(prior.from_coeffs(rng.normal(size=(32, 45)) * prior.stddev), dtype=torch.float32)
    params[:, 0:3] = torch.tensor(rng.normal(size=(32, 3)), dtype=torch.float32)
    params[:, 48:51] = torch.tensor(0.1 * rng.normal(size=(32, 3)), dtype=torch.float32)
    agree = _label_agreement(hand, params, hand.faces)
    print(f"posed (32 prior poses), with faces: distal min {agree[:, 0].min():.4f} mean {agree[:, 0].mean():.4f}; "
          f"finger min {agree[:, 1].min():.4f} mean {agree[:, 1].mean():.4f}")
    # every pose's mean over both labellings, and each labelling on most poses, reach 95 %; sampled tails
    # (fingers pressed into each other) stay above 90 %
    assert (agree.mean(0) >= 0.95).all() and (np.median(agree, 0) >= 0.95).all()
    assert ((agree >= 0.95).mean(0) >= 0.85).all() and agree.min() >= 0.90
    # without faces (no normal test, no smoothing) fingers pressed together cost a few per cent
    plain = _label_agreement(hand, params[:8], None)
    print(f"posed, without faces: mean distal {plain[:, 0].mean():.4f}, finger {plain[:, 1].mean():.4f}")
    assert (plain.mean(0) >= 0.93).all()


def test_finger_labels_from_joints_on_grab_poses(grab_subset):
    """Real GRAB train poses (every 9th frame) on the stand-in: mean agreement >= 95 %, almost every frame >= 95 %."""
    hand = _standin_hand()
    from clickdiff_lite.data import grab

    frames = grab.load_grab_split(grab_subset, "train")
    agree = _label_agreement(hand, torch.as_tensor(frames.params[::9]), hand.faces)
    print(f"GRAB train poses ({len(agree)} frames), with faces: mean distal {agree[:, 0].mean():.4f}, finger "
          f"{agree[:, 1].mean():.4f}; frames below 95 %: {(agree < 0.95).any(1).mean() * 100:.1f} %; "
          f"min {agree.min():.4f}")
    assert (agree.mean(0) >= 0.95).all()
    assert (agree < 0.95).any(1).mean() <= 0.02
