"""Contact distances, maps and the SCM against brute-force references (scipy cKDTree / explicit loops)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from clickdiff_lite import contact
from clickdiff_lite.constants import TAU_SCM
from clickdiff_lite.contact.distance import finger_distance_naive as _ref_finger_distance
from clickdiff_lite.errors import InputError

TOL = 1e-6  # metres

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _grasp_like(B=3, N=700, V=778, seed=0, dtype=torch.float32):
    """Object points on a 4 cm sphere and a 'hand' whose five labelled clusters sit on/near that surface.

    Returns (obj (B,N,3), hand (B,V,3), labels (V,)) with realistic contact: a share of the object points
    lies within a few mm of some cluster, the rest far away.
    """
    rng = np.random.default_rng(seed)
    obj = rng.normal(size=(B, N, 3))
    obj = 0.04 * obj / np.linalg.norm(obj, axis=-1, keepdims=True)
    hand = 0.06 * rng.normal(size=(B, V, 3)) + np.array([0.0, 0.0, 0.09])  # palm-ish cloud away from the object
    labels = -np.ones(V, dtype=np.int64)
    per = max(2, min(40, V // 10))
    start = min(100, V - 5 * per)
    for f in range(5):
        ids = np.arange(start + f * per, start + (f + 1) * per)
        labels[ids] = f
        for b in range(B):
            c = rng.normal(size=3)
            c = 0.043 * c / np.linalg.norm(c)  # cluster centre 3 mm off the surface
            hand[b, ids] = c + 0.006 * rng.normal(size=(per, 3))
    return torch.tensor(obj, dtype=dtype), torch.tensor(hand, dtype=dtype), torch.tensor(labels)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("chunk", [contact.DEFAULT_CHUNK_ELEMENTS, 5000])
def test_contact_distance_equals_ckdtree(device, chunk):
    obj, hand, _ = _grasp_like()
    d, idx = contact.contact_distance(obj.to(device), hand.to(device), return_index=True, chunk_elements=chunk)
    assert d.shape == (3, 700) and idx.shape == (3, 700)
    for b in range(3):
        ref, ref_i = cKDTree(hand[b].double().numpy()).query(obj[b].double().numpy())
        assert np.abs(d[b].cpu().double().numpy() - ref).max() < TOL
        # the returned index is a nearest vertex (ties aside): its distance equals the minimum
        di = np.linalg.norm(obj[b].double().numpy() - hand[b].double().numpy()[idx[b].cpu().numpy()], axis=1)
        assert np.abs(di - ref).max() < TOL


def test_contact_distance_broadcast_float64_and_grad():
    obj, hand, _ = _grasp_like(B=2, N=50, V=60, dtype=torch.float64)
    d1 = contact.contact_distance(obj[:1], hand)  # one object, two hands
    ref = [cKDTree(hand[b].numpy()).query(obj[0].numpy())[0] for b in range(2)]
    assert d1.dtype == torch.float64 and np.abs(d1.numpy() - np.stack(ref)).max() < 1e-12
    x = obj[:1].clone().requires_grad_(True)
    y = hand[:1].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: contact.contact_distance(a, b), (x, y))


@pytest.mark.parametrize("device", DEVICES)
def test_finger_distance_and_scm_equal_reference(device):
    obj, hand, labels = _grasp_like(seed=1)
    ref = _ref_finger_distance(obj, hand, labels)
    full = contact.finger_distance(obj.to(device), hand.to(device), labels).cpu().double().numpy()
    assert np.abs(full - ref).max() < TOL
    pruned = contact.finger_distance(obj.to(device), hand.to(device), labels, cutoff=0.01).cpu().double().numpy()
    near = ref < 0.01
    assert np.abs(pruned[near] - ref[near]).max() < TOL
    assert (pruned[~near] >= 0.01 - TOL).all()
    scm = contact.semantic_contact_map(obj.to(device), hand.to(device), labels, chunk_elements=3000).cpu().numpy()
    assert scm.shape == (3, 700, 5) and set(np.unique(scm)) <= {0.0, 1.0}
    clear = np.abs(ref - TAU_SCM) > TOL  # away from the threshold float rounding cannot flip a decision
    assert (scm[clear] == (ref[clear] < TAU_SCM)).all()
    # the test data really exercise the map: many touched (point, finger) pairs
    assert scm.sum() > 50 and (scm.sum(1) > 0).sum() >= 10


def test_scm_explicit_loop_and_multi_finger():
    """Tiny case by hand: one point touched by two fingers, one by none, one by the thumb only."""
    obj = torch.tensor([[[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.02, 0]]])
    hand = torch.tensor([[[0.004, 0, 0], [0.0, -0.003, 0], [0.0, 0.0235, 0], [0.5, 0.5, 0.5]]])
    labels = torch.tensor([1, 2, 0, 3])
    scm = contact.semantic_contact_map(obj, hand, labels)
    expect = torch.tensor([[[0, 1, 1, 0, 0], [0, 0, 0, 0, 0], [1, 0, 0, 0, 0]]], dtype=torch.float32)
    assert torch.equal(scm, expect)
    # explicit python loop reference on random data
    obj, hand, labels = _grasp_like(B=1, N=120, V=300, seed=3)
    o, h, lab = obj[0].double().numpy(), hand[0].double().numpy(), labels[:300].numpy()
    loop = np.zeros((120, 5))
    for i in range(120):
        for v in range(300):
            if lab[v] >= 0 and np.linalg.norm(o[i] - h[v]) < TAU_SCM:
                loop[i, lab[v]] = 1
    assert (contact.semantic_contact_map(obj, hand[:, :300], labels[:300])[0].numpy() == loop).all()


def test_maps_formulas():
    d = torch.tensor([[0.0, 0.001, 0.005, 0.01, 0.03]])
    assert torch.allclose(contact.contact_heatmap(d, tau=0.02), torch.tensor([[1.0, 0.95, 0.75, 0.5, 0.0]]))
    assert torch.equal(contact.binary_map(d, tau=0.005), torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.0]]))
    with pytest.raises(InputError):
        contact.contact_heatmap(d, tau=0)


def test_gaussian_map_explicit_loop():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(2, 60, 3)) * 0.02
    b = (rng.random((2, 60)) < 0.3).astype(np.float64)
    sigma = 0.006
    ref = np.zeros((2, 60))
    for k in range(2):
        for i in range(60):
            w = np.exp(-np.sum((p[k, i] - p[k]) ** 2, axis=1) / (2 * sigma ** 2))
            ref[k, i] = (w * b[k]).sum() / w.sum()
    gm = contact.gaussian_map(torch.tensor(p, dtype=torch.float32), torch.tensor(b), sigma=sigma, chunk_elements=2000)
    assert gm.shape == (2, 60) and np.abs(gm.double().numpy() - ref).max() < 1e-6
    assert float(gm.min()) >= 0 and float(gm.max()) <= 1


def test_official_scm_converter_roundtrip():
    ours = torch.tensor([[1.0, 0, 0, 0, 1], [0, 0, 0, 0, 0]])
    official = contact.scm_to_official(ours)
    assert torch.equal(official, 1 - ours)
    assert torch.equal(contact.scm_from_official(official.numpy()), ours)
    with pytest.raises(InputError, match="5 finger columns"):
        contact.scm_from_official(np.zeros(10240))


def test_input_errors_name_the_input():
    obj, hand, labels = _grasp_like(B=2, N=10, V=778)
    with pytest.raises(InputError, match="obj_points must have shape"):
        contact.contact_distance(obj[0], hand)
    with pytest.raises(InputError, match="same batch size"):
        contact.contact_distance(torch.zeros(3, 10, 3), hand)
    with pytest.raises(InputError, match="labels must have shape"):
        contact.semantic_contact_map(obj, hand, labels[:100])
    with pytest.raises(InputError, match="-1..4"):
        contact.semantic_contact_map(obj, hand, torch.full((778,), 7))


def test_memory_stays_bounded_for_paper_batch():
    """B=256, N=2048, V=778 runs with a small chunk budget (never the (B,N,V) tensor, 1.6 G elements)."""
    obj, hand, labels = _grasp_like(B=256, N=2048, V=778, seed=5)
    scm = contact.semantic_contact_map(obj, hand, labels, chunk_elements=1 << 20)
    assert scm.shape == (256, 2048, 5)
    d = contact.contact_distance(obj[:8], hand[:8], chunk_elements=1 << 20)
    assert d.shape == (8, 2048)


def test_scm_edge_cases_far_object_missing_finger_and_large_coordinates():
    """No contact -> all zeros; a finger without labelled vertices -> its column is 0 and its distance +inf;
    the same grasp 3 m from the origin gives the same SCM (the pruning's rounding is coordinate-independent)."""
    obj, hand, labels = _grasp_like(B=2, N=300, seed=7)
    far = contact.semantic_contact_map(obj + 1.0, hand, labels)
    assert far.shape == (2, 300, 5) and far.sum() == 0
    lab = labels.clone()
    lab[lab == 2] = -1
    scm = contact.semantic_contact_map(obj, hand, lab)
    assert scm[..., 2].sum() == 0 and scm.sum() > 0
    assert torch.isinf(contact.finger_distance(obj, hand, lab, cutoff=0.01)[..., 2]).all()
    assert contact.semantic_contact_map(obj, hand, torch.full_like(labels, -1)).sum() == 0
    ref = contact.semantic_contact_map(obj.double(), hand.double(), labels)
    shift = torch.tensor([3.0, -2.0, 1.5], dtype=torch.float64)
    moved = contact.semantic_contact_map(obj.double() + shift, hand.double() + shift, labels)
    d = _ref_finger_distance(obj, hand, labels)
    clear = np.abs(d - TAU_SCM) > TOL
    assert (moved.numpy()[clear] == ref.numpy()[clear]).all() and (ref.numpy()[clear] == (d[clear] < TAU_SCM)).all()
    # a small scene near the origin (|coordinates| < 0.1 m) takes the uncentred path of the pruning: same answer
    small = contact.semantic_contact_map(0.3 * obj, 0.3 * hand, labels, tau=0.3 * TAU_SCM)
    assert float((0.3 * hand).abs().max()) < 0.1
    clear4 = np.abs(0.3 * d - 0.3 * TAU_SCM) > TOL
    assert (small.numpy()[clear4] == (0.3 * d[clear4] < 0.3 * TAU_SCM)).all() and small.sum() > 20


def test_finger_distance_pruned_gradcheck():
    """The pruned path (used by the SCM) keeps exact, differentiable distances where finite."""
    obj, hand, labels = _grasp_like(B=2, N=40, V=120, seed=2, dtype=torch.float64)
    x, y = obj.clone().requires_grad_(True), hand.clone().requires_grad_(True)

    def finite(a, b):
        d = contact.finger_distance(a, b, labels, cutoff=0.02)
        return torch.where(torch.isfinite(d), d, torch.zeros_like(d))

    assert torch.isfinite(contact.finger_distance(obj, hand, labels, cutoff=0.02)).sum() > 20
    assert torch.autograd.gradcheck(finite, (x, y))


def test_proximity_field_and_the_scm_heatmap():
    from clickdiff_lite.contact import proximity_field, scm_heatmap

    p = torch.tensor([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.05, 0, 0]])
    m = torch.tensor([[1.0, 0], [0, 0], [0, 0], [0, 0]])
    f = proximity_field(p, m, scale=0.03)
    assert torch.allclose(f[:, 0], torch.tensor([1.0, 2 / 3, 1 / 3, 0.0]), atol=1e-6)
    assert torch.equal(f[:, 1], torch.zeros(4))  # a finger with no touched point: 0 everywhere
    batched = proximity_field(p[None].repeat(2, 1, 1), m[None].repeat(2, 1, 1), scale=0.03)
    assert torch.allclose(batched[1], f)
    scm = torch.zeros(4, 5)
    scm[3, 2] = 1.0
    assert torch.allclose(scm_heatmap(p, scm), torch.tensor([0.0, 0.0, 0.0, 1.0]))  # 5 mm reach
    with pytest.raises(InputError):
        proximity_field(p, m[:3])
