"""Click-to-SCM (ClickSCM): geodesic click areas, undo/clear, errors, and the real-GRAB rebuild check."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.sparse.csgraph import dijkstra

from clickdiff_lite.contact import ClickSCM
from clickdiff_lite.errors import InputError


def _sphere(n=1500, r=0.04, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return r * p, p.copy()


def _thin_plate(thickness=0.002, side=0.04, spacing=0.0012):
    """Top and bottom faces of a thin square plate (2 mm thick), with outward normals, plus the rim."""
    g = np.arange(-side / 2, side / 2 + 1e-9, spacing)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    top = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, thickness / 2)], 1)
    bot = top * np.array([1, 1, -1])
    pts = [top, bot]
    nrm = [np.tile([0, 0, 1.0], (len(top), 1)), np.tile([0, 0, -1.0], (len(bot), 1))]
    zs = np.arange(-thickness / 2, thickness / 2 + 1e-9, spacing / 2)
    for axis, sign in [(0, 1), (0, -1), (1, 1), (1, -1)]:
        a, z = np.meshgrid(g, zs, indexing="ij")
        rim = np.zeros((a.size, 3))
        rim[:, axis] = sign * side / 2
        rim[:, 1 - axis] = a.ravel()
        rim[:, 2] = z.ravel()
        pts.append(rim)
        n = np.zeros((a.size, 3))
        n[:, axis] = sign
        nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm), len(top)


def test_click_marks_geodesic_disc_with_falling_weights():
    pts, nrm = _sphere()
    c = ClickSCM(pts, nrm, max_radius=0.03)
    assert c.scm.shape == (1500, 5) and c.scm.sum() == 0
    rec = c.click(0, "index", radius=0.012)
    assert rec.finger == 1 and rec.index == 0 and rec.snap_distance == 0.0
    w = c.weights.numpy()
    assert w.shape == (1500, 5) and w.min() >= 0 and w.max() <= 1 and w[0, 1] == pytest.approx(1.0)
    assert (w[:, [0, 2, 3, 4]] == 0).all()
    # weights fall with geodesic distance: reference geodesics on the same graph
    g = dijkstra(c.graph, directed=False, indices=0)
    marked = w[:, 1] > 0
    assert np.array_equal(marked, g < 0.012)
    order = np.argsort(g[marked])
    assert np.all(np.diff(w[marked, 1][order]) <= 1e-6)
    # on a 4 cm sphere, geodesic 12 mm ~ chord 11.8 mm: the marked area is a cap, not the whole sphere
    chord = np.linalg.norm(pts - pts[0], axis=1)
    assert chord[marked].max() < 0.012 + 1e-9 and 20 < marked.sum() < 200
    assert torch.equal(c.scm, (c.weights > 0).float())


def test_click_snaps_accepts_names_and_undo_clear():
    pts, nrm = _sphere()
    c = ClickSCM(pts)
    target = pts[10] * 1.05  # 2 mm outside the surface
    rec = c.click(target, 0)
    assert rec.index == 10 and rec.snap_distance == pytest.approx(0.002, abs=1e-6)
    c.click(torch.tensor(pts[20]), "Thumb")
    c.click(30, 4, radius=0.008)
    assert [k.finger_name for k in c.clicks] == ["thumb", "thumb", "pinky"]
    s3 = c.scm.clone()
    assert s3[:, 0].sum() > 0 and s3[:, 4].sum() > 0
    assert c.undo().finger == 4 and c.scm[:, 4].sum() == 0
    assert torch.equal(c.scm[:, 0], s3[:, 0])
    c.clear()
    assert c.clicks == [] and c.scm.sum() == 0 and c.undo() is None
    # one point can carry several fingers
    c.click(5, 1)
    c.click(5, 2)
    assert c.scm[5, 1] == 1 and c.scm[5, 2] == 1


def test_click_errors():
    pts, _ = _sphere()
    c = ClickSCM(pts)
    with pytest.raises(InputError, match="mm from the nearest object point"):
        c.click(pts[0] * 1.5, 1)  # 2 cm away
    with pytest.raises(InputError, match="finger must be in 0..4"):
        c.click(0, 5)
    with pytest.raises(InputError, match="finger must be one of"):
        c.click(0, "palm")
    with pytest.raises(InputError, match="radius"):
        c.click(0, 1, radius=0.5)
    with pytest.raises(InputError, match="out of range"):
        c.click(99999, 1)
    with pytest.raises(InputError, match="empty"):
        ClickSCM(np.zeros((0, 3)))
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        ClickSCM(np.zeros((1, 10, 3)))


def test_one_click_type_its_forms_and_the_one_finger_parser():
    """Click.coerce reads every accepted form; to_dict / from_dict is the JSON form; one finger rule everywhere."""
    import json

    from clickdiff_lite import cli_types
    from clickdiff_lite.contact import CLICK_RADIUS, Click, finger_index

    pts, nrm = _sphere()
    c = ClickSCM(pts, nrm)
    rec = c.click(pts[7] * 1.02, "Middle", radius=0.012)
    assert isinstance(rec, Click) and rec.finger == 2 and rec.snap_distance > 0
    assert Click.coerce(rec) is rec
    back = Click.from_dict(json.loads(json.dumps(rec.to_dict())))
    assert back == rec and rec.to_dict()["finger"] == "middle"
    t = Click.coerce((7, "ring"), pts)
    assert (t.index, t.finger, t.radius) == (7, 3, CLICK_RADIUS) and np.allclose(t.point, pts[7])
    loc = Click.coerce((pts[3], 0, 0.02))
    assert loc.index == -1 and loc.radius == 0.02 and Click.coerce(dict(point=pts[3], finger=0)).index == -1
    for bad, named in [(5, "click 0 must be"), ((7, 1), "needs the object points"), ((pts[0][:2], 1), "3 finite"),
                       ((pts[0], "palm"), "finger must be one of"), ((pts[0], 1, -0.01), "radius"),
                       ({"finger": 1}, "'point'")]:
        with pytest.raises(InputError, match=named):
            Click.coerce(bad)
    # ClickSCM.add: a Click made on these points applies by its index (snap kept), any other form by location
    again = ClickSCM(pts, nrm)
    assert again.add(rec) == rec and again.add(rec.to_dict()) == rec
    assert again.add((pts[9] * 1.01, 4)).index == 9
    assert torch.equal(again.weights[:, 2], c.weights[:, 2])
    # one finger parser: ints (numpy too), digits and names in any case; bools and others refused
    assert [finger_index(f) for f in (0, np.int64(4), "3", " Thumb ", "INDEX")] == [0, 4, 3, 0, 1]
    for bad in (True, 5, "5", "palm", 1.0, None):
        with pytest.raises(InputError, match="finger must be"):
            finger_index(bad)
    assert cli_types.click("3:Pinky") == (3, "pinky") and cli_types.click("3:4") == (3, 4)


def test_thin_wall_click_does_not_mark_other_side():
    pts, nrm, n_top = _thin_plate()
    top_centre = int(np.argmin(np.linalg.norm(pts[:n_top] - [0, 0, 0.001], axis=1)))
    for normals in (nrm, None):
        c = ClickSCM(pts, normals, max_radius=0.012)
        c.click(top_centre, "index", radius=0.01)
        marked = c.scm[:, 1].numpy() > 0
        assert marked[:n_top].sum() > 100  # a ~1 cm disc of the top face
        # Euclidean ball of 1 cm would take ~200 bottom points; the geodesic area takes none
        eucl = np.linalg.norm(pts - pts[top_centre], axis=1) < 0.01
        assert eucl[n_top:2 * n_top].sum() > 100
        assert marked[n_top:2 * n_top].sum() == 0, f"normals={'yes' if normals is not None else 'no'}"


def test_mug_wall_click_stays_on_the_outer_surface():
    """A real thin wall: the library mug (4.5 mm wall, thinner than the ~5 mm spacing of 2048 points)."""
    objects = pytest.importorskip("clickdiff_lite.objects")
    mesh = objects.load_object("mug")
    for seed in range(3):
        c = ClickSCM.from_mesh(mesh, 2048, seed=seed)
        pts, nrm = objects.sample_points(mesh, 2048, seed=seed)
        mid = np.nonzero(np.abs(pts[:, 2] - np.median(pts[:, 2])) < 0.01)[0]
        i = int(mid[np.argmin(pts[mid, 0])])  # outer wall, opposite the handle (normal ~ -x)
        c.click(i, "index", radius=0.015)
        marked = c.scm[:, 1].numpy() > 0
        inner = nrm[:, 0] > 0.5  # the inner face of that wall looks toward +x
        near = np.linalg.norm(pts - pts[i], axis=1) < 0.015
        assert (near & inner).sum() >= 10  # a Euclidean ball would take these
        assert (marked & inner).sum() == 0
        assert marked.sum() >= 0.6 * (near & ~inner).sum()  # the outer patch itself is reached


# ------------------------------------------------------------------------------ real GRAB frames
def test_grab_click_rebuild_iou(grab_subset):
    """Rebuild each GRAB train frame's SCM from one click per touching finger; median per-finger IoU >= 0.5."""
    hand_mod = pytest.importorskip("clickdiff_lite.hand", reason="needs the hand model")
    if not hasattr(hand_mod, "load_hand"):
        pytest.skip("clickdiff_lite.hand.load_hand not built yet")
    pytest.importorskip("clickdiff_lite.data.grab", reason="needs the GRAB reader")
    from clickdiff_lite.evaluate import grab_click_rebuild_iou

    res = grab_click_rebuild_iou(grab_subset, split="train", seed=0, progress=False)
    print(f"GRAB train click-rebuild: median per-finger IoU {res['median_iou']:.3f} (mean {res['mean_iou']:.3f}, "
          f"{res['frac_at_least_half'] * 100:.1f} % of pairs >= 0.5; per finger {np.round(res['per_finger_median'], 3)}) "
          f"over {res['n_pairs']} (frame, finger) pairs of {res['n_frames']} frames; radius rule: {res['radius_rule']}")
    assert res["n_frames"] == 903 and res["n_pairs"] > 2500
    assert res["median_iou"] >= 0.5
    # more than half of the pairs reach 0.5, so the median does not sit on a knife edge
    assert res["frac_at_least_half"] > 0.5


def test_radius_covering_counts_points():
    pts, nrm = _sphere()
    c = ClickSCM(pts, nrm)
    for n in (1, 7, 25):
        c.clear()
        c.click(3, 0, radius=c.radius_covering(3, n))
        assert int(c.scm[:, 0].sum()) == n
