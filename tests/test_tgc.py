"""Tactile-Guided Constraint: centroids, L_TGC values, gradients, and pads built from the hand model."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from clickdiff_lite import tgc
from clickdiff_lite.errors import InputError


def _toy_pads(V=50, seed=0):
    rng = np.random.default_rng(seed)
    sets = [np.arange(5 * f, 5 * f + 4) for f in range(5)]
    weights = [rng.random(4) + 0.1 for _ in range(5)]
    return tgc.FingerPads.from_sets(sets, weights)


def test_centroids_are_weighted_means():
    pads = _toy_pads()
    v = torch.randn(3, 50, 3, dtype=torch.float64)
    c = tgc.finger_centroids(v, pads)
    assert c.shape == (3, 5, 3)
    for f in range(5):
        ids = pads.sets[f]
        w = pads.weights[f, : len(ids)].double()
        assert torch.allclose(c[:, f], (v[:, ids] * w[None, :, None]).sum(1), atol=1e-7)
    assert torch.allclose(pads.weights.sum(1), torch.ones(5))


def test_tgc_loss_hand_computed_and_zero_at_target():
    pads = _toy_pads()
    v = torch.randn(2, 50, 3, dtype=torch.float64)
    H = tgc.finger_centroids(v, pads)
    N = 6
    obj = torch.randn(2, N, 3, dtype=torch.float64)
    scm = torch.zeros(2, N, 5, dtype=torch.float64)
    # sample 0: pairs (0, thumb), (3, thumb), (4, ring); sample 1: one pair (2, index)
    for b, i, f in [(0, 0, 0), (0, 3, 0), (0, 4, 3), (1, 2, 1)]:
        scm[b, i, f] = 1
    per0 = ((obj[0, 0] - H[0, 0]).norm() + (obj[0, 3] - H[0, 0]).norm() + (obj[0, 4] - H[0, 3]).norm()) / 3
    per1 = (obj[1, 2] - H[1, 1]).norm()
    assert torch.allclose(tgc.tgc_loss(v, obj, scm, pads), (per0 + per1) / 2)
    assert torch.allclose(tgc.tgc_loss(v, obj, scm, pads, reduction="none"), torch.stack([per0, per1]))
    assert torch.allclose(tgc.tgc_loss(v, obj, scm, pads, reduction="sum"), (3 * per0 + per1) / 2)
    # zero when each centroid sits on its touched points' location
    obj2 = obj.clone()
    obj2[0, 0] = obj2[0, 3] = H[0, 0]
    obj2[0, 4] = H[0, 3]
    obj2[1, 2] = H[1, 1]
    vv = v.clone().requires_grad_(True)
    loss = tgc.tgc_loss(vv, obj2, scm, pads)
    assert float(loss.detach()) == pytest.approx(0.0, abs=1e-12)
    loss.backward()
    assert torch.isfinite(vv.grad).all()


def test_tgc_gradcheck_float64():
    pads = _toy_pads()
    g = torch.Generator().manual_seed(1)
    v = torch.randn(2, 50, 3, dtype=torch.float64, generator=g).requires_grad_(True)
    obj = torch.randn(2, 8, 3, dtype=torch.float64, generator=g).requires_grad_(True)
    scm = (torch.rand(2, 8, 5, generator=g) < 0.3).double()
    scm[0, 0, 0] = 1
    assert torch.autograd.gradcheck(lambda a, b: tgc.tgc_loss(a, b, scm, pads), (v, obj))
    assert torch.autograd.gradcheck(lambda a, b: tgc.tgc_loss(a, b, scm, pads, reduction="sum"), (v, obj))


def test_tgc_empty_scm_returns_zero_with_gradient():
    pads = _toy_pads()
    v = torch.randn(2, 50, 3).requires_grad_(True)
    obj = torch.randn(1, 8, 3)
    loss = tgc.tgc_loss(v, obj, torch.zeros(1, 8, 5), pads)
    assert float(loss.detach()) == 0.0 and loss.requires_grad
    loss.backward()
    assert torch.isfinite(v.grad).all() and float(v.grad.abs().sum()) == 0.0


def test_tgc_input_errors():
    pads = _toy_pads()
    v = torch.randn(2, 50, 3)
    with pytest.raises(InputError, match="scm"):
        tgc.tgc_loss(v, torch.randn(2, 8, 3), torch.zeros(2, 7, 5), pads)
    with pytest.raises(InputError, match="reduction"):
        tgc.tgc_loss(v, torch.randn(2, 8, 3), torch.zeros(2, 8, 5), pads, reduction="max")
    with pytest.raises(InputError, match="vertices"):
        tgc.finger_centroids(torch.randn(2, 10, 3), pads)
    with pytest.raises(InputError, match="empty"):
        tgc.FingerPads.from_sets([[1], [], [2], [3], [4]], [[1.0], [], [1.0], [1.0], [1.0]])


# ----------------------------------------------------------------------------- pads of the hand model
def _hand():
    mod = pytest.importorskip("clickdiff_lite.hand", reason="clickdiff_lite.hand not built yet")
    if not hasattr(mod, "load_hand"):
        pytest.skip("clickdiff_lite.hand.load_hand not built yet")
    return mod.load_hand()


def test_pads_lie_on_the_palmar_side_of_middle_and_distal_segments():
    hand = _hand()
    pads = tgc.compute_pads(hand)
    fl, sl = np.asarray(hand.finger_labels), np.asarray(hand.segment_labels)
    rest = torch.as_tensor(np.asarray(hand.rest_vertices), dtype=torch.float32)
    normals = tgc.vertex_normals(rest, hand.faces)
    for f in range(5):
        ids = pads.sets[f]
        assert len(ids) >= 10
        assert (fl[ids] == f).all() and np.isin(sl[ids], [1, 2]).all()
        # the pad is one side of the finger: far fewer vertices than its middle+distal segments
        seg = np.nonzero((fl == f) & np.isin(sl, [1, 2]))[0]
        assert len(ids) < 0.7 * len(seg)
        # weights fall with distance to the pad centre
        w = pads.weights[f, : len(ids)].numpy()
        d = np.linalg.norm(rest.numpy()[ids] - rest.numpy()[ids][np.argmax(w)], axis=1)
        assert np.corrcoef(w, d)[0, 1] < -0.5
        # pad normals all face one way (palmar), the opposite side (nail, dorsal) is excluded
        mean_n = normals[ids].mean(0)
        assert float(mean_n.norm()) > 0.6
        other = np.setdiff1d(seg, ids)
        assert float((normals[other] @ (mean_n / mean_n.norm())).mean()) < 0
    # palmar side of the four fingers = the side the palm faces (they point the same way at rest)
    dirs = torch.stack([tgc.vertex_normals(rest, hand.faces)[pads.sets[f]].mean(0) for f in range(1, 5)])
    dirs = torch.nn.functional.normalize(dirs, dim=-1)
    assert float((dirs @ dirs.T).min()) > 0.5


def test_centroids_of_posed_hand_and_default_cache():
    hand = _hand()
    pads = tgc.default_pads()
    assert tgc.default_pads() is pads  # argument-keyed cache
    out = hand(torch.zeros(2, 61))
    c = tgc.finger_centroids(out.vertices, pads)
    assert c.shape == (2, 5, 3)
    # each centroid is close to its finger's tip (within the distal + middle segment, < 3 cm)
    tips = out.joints[:, 16:21]
    assert float((c - tips).norm(dim=-1).max()) < 0.03
    assert torch.allclose(tgc.finger_centroids(out.vertices), c)


def test_pads_face_the_same_way_as_the_skeleton_pad_directions():
    """Independent cross-check: the hand package's skeleton-only pad directions (palm normal signed by the thumb)."""
    hand = _hand()
    from clickdiff_lite.hand.parts import pad_directions

    pads = tgc.compute_pads(hand)
    rest = torch.as_tensor(np.asarray(hand.rest_vertices), dtype=torch.float32)
    normals = tgc.vertex_normals(rest, hand.faces)
    dirs = pad_directions(hand.rest_joints)
    for f in range(5):
        w = pads.weights[f, : len(pads.sets[f])]
        mean_n = torch.nn.functional.normalize((normals[pads.sets[f]] * w[:, None]).sum(0), dim=0)
        assert float(mean_n @ torch.as_tensor(dirs[f], dtype=torch.float32)) > 0.5, f


def test_pads_face_where_real_hands_touch(grab_subset):
    """GRAB train frames on the hand model: the pads face the side of each finger that touches real objects,
    and the ground-truth hands' own L_TGC is small."""
    hand = _hand()
    from clickdiff_lite import contact
    from clickdiff_lite.data import grab
    from clickdiff_lite.hand import load_grasp_prior
    from clickdiff_lite.objects import sample_points

    frames = grab.load_grab_split(grab_subset, "train")
    idx = np.arange(0, len(frames), 3)
    with torch.no_grad():
        verts = hand(torch.as_tensor(frames.params[idx])).vertices
    cache, objs = {}, []
    for i in idx:
        name = frames.obj_names[i]
        if name not in cache:
            cache[name] = sample_points(grab.load_object_mesh(frames.root, name), 2048, seed=0)[0]
        objs.append(grab.pose_object(cache[name], frames.obj_rotmat[i], frames.obj_transl[i]))
    obj = torch.as_tensor(np.stack(objs), dtype=torch.float32)
    touching = (contact.contact_distance(verts, obj) < 0.005).float()  # (B, 778) hand vertices on the object
    params = torch.zeros(1, 61)
    params[0, 3:48] = torch.as_tensor(load_grasp_prior().mean, dtype=torch.float32)
    with torch.no_grad():
        normals = tgc.vertex_normals(hand(params).vertices[0], hand.faces)  # the pads' reference pose
    pads = tgc.compute_pads(hand)
    fl, sl = np.asarray(hand.finger_labels), np.asarray(hand.segment_labels)
    cosines = []
    for f in range(5):
        seg = torch.as_tensor((fl == f) & np.isin(sl, [1, 2]))
        touched_dir = torch.nn.functional.normalize((normals[seg] * touching[:, seg].sum(0)[:, None]).sum(0), dim=0)
        pad_dir = torch.nn.functional.normalize(normals[pads.sets[f]].mean(0), dim=0)
        cosines.append(float(touched_dir @ pad_dir))
    scm = contact.semantic_contact_map(obj, verts, hand.scm_labels)
    loss = float(tgc.tgc_loss(verts, obj, scm, pads))
    print(f"GRAB train ({len(idx)} frames): cos(pad normal, touching normal) per finger {np.round(cosines, 2).tolist()}; "
          f"GT-hand L_TGC {loss * 1000:.1f} mm")
    assert min(cosines) > 0.7
    assert loss < 0.015


def test_pads_without_a_pose_prior_match():
    """The fallback reference pose (a generic 0.6 rad flexion, for hands without a grasp prior) finds the same pads."""
    hand = _hand()
    a = tgc.compute_pads(hand)
    b = tgc.compute_pads(hand, flex_pose=tgc._flexion_pose(hand, 0.6))
    jaccard = [len(np.intersect1d(x, y)) / len(np.union1d(x, y)) for x, y in zip(a.sets, b.sets)]
    assert min(jaccard) > 0.5, jaccard
