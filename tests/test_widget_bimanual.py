"""The click widget with two hands (issue 14, item 3), driven from Python (no browser): the hand selector, clicks
that carry their hand (``Click.hand``), left-hand markers, a two-handed Generate drawing both hands (the left with the
left hand model's faces) and browsing them together, and a one-hand model refusing left-hand clicks with a message."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from clickdiff_lite.errors import InputError
from clickdiff_lite.grasps import Grasps
from clickdiff_lite.viz.widget import ClickWidget


from test_widget import FakeClickSCM as _OneHandFake, box, pts  # noqa: F401 - the one-hand tests' fixtures


class FakeClickSCM(_OneHandFake):
    """tests/test_widget.py's small ClickSCM contract, plus the per-click weights the two-hand SCM is built from."""

    def click_weights(self, c):
        d = np.linalg.norm(self.points - np.asarray(c["point"])[None], axis=1)
        return np.clip(1 - d / c["radius"], 0, 1)


TRI = trimesh.creation.icosphere(subdivisions=1, radius=0.01)
RIGHT_FACES = np.asarray(TRI.faces)
LEFT_FACES = RIGHT_FACES[:, ::-1].copy()  # mirrored winding, as a left hand model's


def fake_one_hand(calls):
    def gen(obj_points, scm, n_samples, seed):
        calls.append(scm.shape)
        v = np.stack([np.asarray(TRI.vertices) + [0.05 + 0.01 * s, 0, 0] for s in range(n_samples)])
        return Grasps(vertices=v, faces=RIGHT_FACES, finger_labels=np.arange(len(TRI.vertices)) % 5,
                      label="fake one-hand")

    gen.label = "fake one-hand"
    return gen


def fake_two_hands(calls, nan_left=None):
    labels = np.arange(len(TRI.vertices)) % 5

    def gen(obj_points, scm, n_samples, seed):
        calls.append((scm.shape, np.asarray(scm).sum(0)))
        right = np.stack([np.asarray(TRI.vertices) + [0.05 + 0.01 * s, 0, 0] for s in range(n_samples)])
        left = np.stack([np.asarray(TRI.vertices) + [-0.05 - 0.01 * s, 0, 0] for s in range(n_samples)])
        if nan_left is not None:
            left[nan_left, 0, 0] = np.nan
        return {"right": Grasps(vertices=right, faces=RIGHT_FACES, finger_labels=labels, scm_labels=labels,
                                label="fake two-handed"),
                "left": Grasps(vertices=left, faces=LEFT_FACES, finger_labels=labels, scm_labels=labels,
                               label="fake two-handed")}

    gen.label = "fake two-handed"
    gen.hands = ("right", "left")
    return gen


def make(box, pts, **kw):
    return ClickWidget(box, obj_points=pts, scm_factory=lambda p, n: FakeClickSCM(p), **kw)


def set_objects(w):
    return {c["path"]: c for c in w.scene.decoded() if c["type"] == "set_object"}


def faces_of(cmd) -> np.ndarray:
    arr = cmd["object"]["geometries"][0]["data"]["index"]["array"]
    return np.frombuffer(arr.data, np.uint32).reshape(-1, 3)


def visible(w, prefix, n):
    props = {c["path"]: c["value"] for c in w.scene.decoded()
             if c["type"] == "set_property" and c["property"] == "visible"}
    return [props[f"/clickdiff/{prefix}/{i}"] for i in range(n)]


def test_the_hand_selector_is_shown_for_a_two_handed_generator_only(box, pts):
    one = make(box, pts, generate_fn=fake_one_hand([]))
    assert [v for _, v in one._hand_sel.options] == ["right", "left"] and one._hand_sel in one._top.children
    assert one._hand_sel.layout.display == "none" and one.hands == ("right",) and not one.two_handed
    assert make(box, pts)._hand_sel.layout.display == "none"  # no model: one hand
    two = make(box, pts, generate_fn=fake_two_hands([]))
    assert two._hand_sel.layout.display is None and two.two_handed and two.hand == "right"
    two._hand_sel.value = "left"  # what pressing "left hand" does
    assert two.hand == "left"
    # a one-hand generator set later hides the selector and selects the right hand again
    two.generate_fn = fake_one_hand([])
    assert two._hand_sel.layout.display == "none" and two.hand == "right" and two._hand_sel.value == "right"
    with pytest.raises(InputError, match="hand must be one of"):
        two.hand = "middle"


def test_clicks_carry_the_selected_hand_and_left_markers_are_ringed(box, pts, tmp_path):
    w = make(box, pts, generate_fn=fake_two_hands([]))
    assert w.click([0.04, 0, 0], "thumb")
    w._hand_sel.value = "left"
    assert w.click([-0.04, 0, 0], "index") and "left-hand index" in w.status and "1 of the left hand" in w.status
    w.finger = "index"
    w.view.last_click = {"seq": 1, "hit": True, "point": [0.0, 0.03, 0.0]}  # a front-end click: the selected hand
    assert [(c.hand, c.finger) for c in w.clicks] == [("right", 0), ("left", 1), ("left", 1)]
    assert w.click([0.0, -0.03, 0.0], "pinky", hand="right") and w.clicks[-1].hand == "right"
    b = w.bimanual_scm
    assert b.shape == (800, 10) and b.dtype == np.float32
    assert b[:, 0].sum() > 0 and b[:, 6].sum() > 0 and b[:, 4].sum() > 0
    assert b[:, [1, 2, 3, 5, 7, 8, 9]].sum() == 0
    assert np.array_equal(w.scm, np.maximum(b[:, :5], b[:, 5:]))  # the painted SCM: both hands together
    objs = set_objects(w)
    assert [p for p in objs if p.endswith("/left")] == ["/clickdiff/clicks/1/left", "/clickdiff/clicks/2/left"]
    ring = np.frombuffer(objs["/clickdiff/clicks/1/left"]["object"]["geometries"][0]["data"]["attributes"]
                         ["position"]["array"].data, np.float32).reshape(-1, 3)
    r = np.linalg.norm(ring - np.asarray(w.clicks[1].point), axis=1)
    assert 0.003 < r.min() and r.max() < 0.006  # a ring around the left click's point
    # undo drops the last click and its hand; the ring of a removed left click goes with its marker
    assert w.undo() and w.undo()
    assert [c.hand for c in w.clicks] == ["right", "left"]
    assert [p for p in set_objects(w) if p.endswith("/left")] == ["/clickdiff/clicks/1/left"]
    # the clicks file keeps the hands, and loading it restores them
    assert w.save_clicks(tmp_path / "c.json") is not None
    w.clear()
    assert w.load_clicks(tmp_path / "c.json") and [c.hand for c in w.clicks] == ["right", "left"]
    assert w.bimanual_scm[:, 6].sum() > 0


def test_a_two_handed_generate_draws_both_hands_and_browses_them_together(box, pts):
    calls = []
    w = make(box, pts, generate_fn=fake_two_hands(calls), n_samples=3, seed=5)
    w.click([0.04, 0, 0], "thumb")
    w.click([-0.04, 0, 0], "index", hand="left")
    out = w.generate()
    assert set(out) == {"right", "left"} and all(isinstance(g, Grasps) for g in out.values())
    assert calls[-1][0] == (800, 10) and calls[-1][1][0] > 0 and calls[-1][1][6] > 0
    assert w.grasps is w.grasps_by_hand["right"] and w.n_grasps == 3 and w.status_level == "ok"
    assert "3 two-handed grasps generated" in w.status and "fake two-handed" in w.status
    objs = set_objects(w)
    assert sorted(p for p in objs if "/hands" in p) == (
        [f"/clickdiff/hands/{i}" for i in range(3)] + [f"/clickdiff/hands_left/{i}" for i in range(3)])
    assert np.array_equal(faces_of(objs["/clickdiff/hands_left/0"]), LEFT_FACES)  # the left hand's own faces
    assert np.array_equal(faces_of(objs["/clickdiff/hands/0"]), RIGHT_FACES)
    assert visible(w, "hands", 3) == visible(w, "hands_left", 3) == [True, False, False]
    w.next_grasp()
    assert w.current == 1 and visible(w, "hands", 3) == visible(w, "hands_left", 3) == [False, True, False]
    w._all.value = True
    assert visible(w, "hands_left", 3) == [True, True, True]
    # each click is measured against its own hand: the left click against the left hand at x = -0.05
    d = w.click_distances(0)
    left_tip = np.asarray(TRI.vertices)[np.arange(len(TRI.vertices)) % 5 == 1] + [-0.05, 0, 0]
    expect = np.linalg.norm(left_tip - np.asarray(w.clicks[1].point), axis=1).min()
    assert d.shape == (2,) and d[1] == pytest.approx(expect, abs=1e-6)
    # a new click makes both hands stale
    w.click([0, 0.03, 0], "middle")
    assert w.n_grasps == 0 and w.grasps_by_hand == {}
    assert not [p for p in w.scene.paths("set_object") if "/hands" in p]


def test_a_two_handed_grasp_with_a_broken_hand_is_dropped_and_bad_returns_are_messages(box, pts):
    w = make(box, pts, generate_fn=fake_two_hands([], nan_left=1), n_samples=3)
    w.click([0.04, 0, 0], 0)
    out = w.generate()
    assert len(out["right"]) == len(out["left"]) == 2
    assert w.status_level == "error" and "1 of 3 grasps FAILED" in w.status
    one_hand = fake_one_hand([])

    def wrong(p, s, n, seed):  # a "two-handed" function returning one hand's Grasps
        return one_hand(p, s, n, seed)

    wrong.hands = ("right", "left")
    w.generate_fn = wrong
    assert w.generate() is None and w.status_level == "error" and "{'right': Grasps, 'left': Grasps}" in w.status


def test_a_left_click_with_a_one_hand_model_is_a_status_message(box, pts, tmp_path):
    w = make(box, pts, generate_fn=fake_one_hand([]))
    assert w.click([-0.04, 0, 0], "index", hand="left") is False
    assert w.status_level == "warn" and "Left-hand click refused" in w.status and "fake one-hand" in w.status
    assert "widget_generate_fn_bimanual" in w.status and w.clicks == []
    w.hand = "left"  # selecting the left hand: refused with the same message, no exception
    assert w.hand == "right" and "Left-hand click refused" in w.status
    assert w.click([0.04, 0, 0], "thumb") and w.clicks[0].hand == "right"
    # left-hand clicks made with a two-handed model, then a one-hand model: Generate says why it does not run
    w2 = make(box, pts, generate_fn=fake_two_hands([]))
    w2.click([-0.04, 0, 0], "index", hand="left")
    w2.save_clicks(tmp_path / "left.json")
    w2.generate_fn = fake_one_hand([])
    assert w2.generate() is None and w2.status_level == "warn" and "left-hand clicks" in w2.status
    # and a clicks file with left-hand clicks loads its right-hand clicks only, saying so
    w.clear()
    assert w.load_clicks(tmp_path / "left.json") is False
    assert w.status_level == "warn" and "1 left-hand clicks were not applied" in w.status and w.clicks == []
    # the one-hand widget's generate is unchanged: the (N, 5) SCM
    calls = []
    w3 = make(box, pts, generate_fn=fake_one_hand(calls))
    w3.click([0.04, 0, 0], 0)
    assert isinstance(w3.generate(), Grasps) and calls == [(800, 5)] and w3.grasps_by_hand == {"right": w3.grasps}


def test_the_bundled_bimanual_checkpoint_in_the_widget(tmp_path):
    """Generate with the bundled bimanual ClickDiff: both hands drawn, the left through the left hand model."""
    from clickdiff_lite.hand import load_hand
    from clickdiff_lite.pipeline_bimanual import widget_generate_fn_bimanual

    torch.set_num_threads(1)
    gen = widget_generate_fn_bimanual(steps=2)
    assert gen.hands == ("right", "left") and gen.label == "Bimanual ClickDiff (synthetic_bimanual checkpoint)"
    mesh = trimesh.creation.box(extents=(0.2, 0.12, 0.06))
    w = ClickWidget(mesh, generate_fn=gen, n_points=600, n_samples=2)
    assert w._hand_sel.layout.display is None
    assert w.click([0.1, 0.0, 0.0], "thumb", radius=0.015)
    w.hand = "left"
    assert w.click([-0.1, 0.0, 0.0], "index", radius=0.015)
    out = w.generate(seed=3)
    assert out is not None and w.status_level == "ok" and "Bimanual ClickDiff (synthetic_bimanual" in w.status
    assert out["right"].vertices.shape == out["left"].vertices.shape == (2, 778, 3)
    # exactly the model's grasps, each hand with its own side's faces
    ref = gen.model.generate(w.obj_points, w.bimanual_scm, 2, seed=3, steps=2)
    assert torch.allclose(out["left"].vertices, ref.vertices[:, 1]) and torch.allclose(out["right"].mano,
                                                                                      ref.mano[:, 0])
    objs = set_objects(w)
    left = load_hand("left")
    assert np.array_equal(faces_of(objs["/clickdiff/hands_left/0"]), np.asarray(left.faces))
    assert np.array_equal(faces_of(objs["/clickdiff/hands/0"]), np.asarray(load_hand("right").faces))
    w.next_grasp()
    assert w.current == 1 and visible(w, "hands_left", 2) == [False, True] and "Grasp 2 / 2" in w.status
    # a wrong SCM given to the adapter directly is a clear error
    with pytest.raises(InputError, match=r"\(N, 10\)"):
        gen(w.obj_points, w.scm, 1, 0)
    # Save grasp writes both hands
    files = w.save_grasp(tmp_path / "g")
    assert files is not None and (tmp_path / "g" / "left_hand" / "grasps.json").is_file()
    assert (tmp_path / "g" / "right_hand" / "grasps.json").is_file() and (tmp_path / "g" / "clicks.json").is_file()
