"""The click widget, driven from Python (no browser): clicks, SCM painting, undo/clear, messages, Generate."""
from __future__ import annotations

import numpy as np
import torch
import pytest
import trimesh
import umsgpack

from clickdiff_lite.constants import FINGER_COLORS, FINGERS
from clickdiff_lite.errors import InputError
from clickdiff_lite.grasps import Grasps
from clickdiff_lite.viz import colors as C
from clickdiff_lite.viz.widget import ClickWidget, MeshcatView, esm_source


class FakeClickSCM:
    """The contract of contact.ClickSCM, small: Euclidean disc of ``radius``, linear fall-off, 1 cm snap."""

    def __init__(self, points, normals=None):
        self.points = np.asarray(points, np.float64)
        self._clicks = []

    def click(self, point_or_index, finger, radius=0.01):
        if not (isinstance(finger, (int, np.integer)) and 0 <= finger < 5) and finger not in FINGERS:
            raise InputError(f"finger must be 0..4 or a name, got {finger!r}")
        f = FINGERS.index(finger) if isinstance(finger, str) else int(finger)
        if np.ndim(point_or_index) == 0:
            i = int(point_or_index)
        else:
            d = np.linalg.norm(self.points - np.asarray(point_or_index)[None], axis=1)
            i = int(d.argmin())
            if d[i] > 0.01:
                raise InputError(f"click at {np.round(point_or_index, 3).tolist()} is {d[i] * 1000:.1f} mm from the "
                                 "object, more than 10 mm")
        self._clicks.append({"index": i, "finger": f, "radius": radius, "point": self.points[i].copy()})

    def undo(self):
        return self._clicks.pop() if self._clicks else None

    def clear(self):
        self._clicks.clear()

    @property
    def clicks(self):
        return list(self._clicks)

    @property
    def weights(self):
        w = np.zeros((len(self.points), 5), np.float32)
        for c in self._clicks:
            d = np.linalg.norm(self.points - c["point"][None], axis=1)
            w[:, c["finger"]] = np.maximum(w[:, c["finger"]], np.clip(1 - d / c["radius"], 0, 1))
        return w

    @property
    def scm(self):
        return (self.weights > 0).astype(np.float32)


@pytest.fixture
def box():
    return trimesh.creation.box(extents=(0.08, 0.06, 0.04))


@pytest.fixture
def pts(box):
    return trimesh.sample.sample_surface(box, 800, seed=0)[0].astype(np.float32)


def fake_generate(calls):
    tri = trimesh.creation.icosphere(subdivisions=1, radius=0.01)

    def gen(obj_points, scm, n_samples, seed):
        calls.append((obj_points.shape, scm.shape, n_samples, seed, scm.sum()))
        v = np.stack([np.asarray(tri.vertices) + [0.05 + 0.01 * s, 0, 0] for s in range(n_samples)])
        return Grasps(vertices=v, faces=np.asarray(tri.faces), finger_labels=np.arange(len(tri.vertices)) % 5,
                      label="fake generator")

    return gen


def make(box, pts, **kw):
    return ClickWidget(box, obj_points=pts, scm_factory=lambda p, n: FakeClickSCM(p), **kw)


def object_colors(w):
    """Vertex colours of the object mesh as the front end receives them (decoded from the synced bytes)."""
    state = w.view._scene
    cmds = [umsgpack.unpackb(b) for b in state["cmds"]]
    obj = [c for c in cmds if c["type"] == "set_object" and c["path"] == "/clickdiff/object"]
    assert len(obj) == 1
    attrs = obj[0]["object"]["geometries"][0]["data"]["attributes"]
    pos = np.frombuffer(attrs["position"]["array"].data, np.float32).reshape(-1, 3)
    col = np.frombuffer(attrs["color"]["array"].data, np.float32).reshape(-1, 3)
    return pos, col


def test_clicks_update_scm_and_paint(box, pts):
    w = make(box, pts)
    assert w.scm.shape == (800, 5) and w.scm.sum() == 0
    _, col0 = object_colors(w)
    assert np.allclose(col0, C.OBJECT_RGB, atol=1e-6)

    assert w.click([0.04, 0.0, 0.0], "index") is True  # centre of the +x face
    scm = w.scm
    snapped = np.asarray(w.clicks[0].point)
    assert np.linalg.norm(snapped - [0.04, 0, 0]) < 0.005
    near = np.linalg.norm(pts - snapped, axis=1) < 0.01
    assert scm[:, 1].astype(bool).tolist() == near.tolist() and scm[:, [0, 2, 3, 4]].sum() == 0
    assert w.status_level == "ok" and "index" in w.status
    pos, col = object_colors(w)
    painted = np.abs(col - np.asarray(C.OBJECT_RGB)).max(1) > 0.05
    # paint sits around the click (radius 10 mm + about one point spacing), on the +x face only, in index blue
    assert painted.any() and np.linalg.norm(pos[painted] - snapped, axis=1).max() < 0.017
    assert pos[painted, 0].min() > 0.039
    closest = np.linalg.norm(pos - snapped, axis=1).argmin()
    to_fingers = np.linalg.norm(np.asarray(FINGER_COLORS) - col[closest], axis=1)
    assert to_fingers.argmin() == 1 and to_fingers[1] < 0.2  # index blue, a little smoothed
    assert np.linalg.norm(col[closest] - np.asarray(C.OBJECT_RGB)) > 0.3
    assert np.allclose(w.vertex_colors(), col, atol=1e-6)

    w.finger = "pinky"
    w.radius = 0.015
    assert w.click(int(np.argmax(pts[:, 2])))  # a point index works too, with the selected finger
    assert w.scm[:, 4].sum() > 0 and w.clicks[-1].radius == pytest.approx(0.015)
    markers = [c for c in w.scene.decoded() if c["type"] == "set_object" and "/clicks/" in c["path"]]
    assert len(markers) == 2


def test_undo_and_clear(box, pts):
    w = make(box, pts)
    w.click([0.04, 0, 0], 0)
    s1 = w.scm.copy()
    w.click([-0.04, 0, 0], 2)
    assert w.scm[:, 2].sum() > 0
    assert w.undo() is True
    assert np.array_equal(w.scm, s1)
    assert len([p for p in w.scene.paths("set_object") if "/clicks/" in p]) == 1
    w.clear()
    assert w.scm.sum() == 0 and w.clicks == []
    _, col = object_colors(w)
    assert np.allclose(col, C.OBJECT_RGB, atol=1e-6)
    assert w.undo() is False and "Nothing to undo" in w.status


def test_error_cases_give_messages_not_exceptions(box, pts):
    # 1. a click before any object is shown
    w = ClickWidget(scm_factory=lambda p, n: FakeClickSCM(p), generate_fn=fake_generate([]))
    assert w.click([0, 0, 0], 0) is False
    assert w.status_level == "warn" and "No object is shown" in w.status
    assert w.generate() is None and "No object is shown" in w.status
    w.view.last_click = {"seq": 1, "hit": False, "reason": "no object", "pixel": [3, 4]}
    assert "No object is shown" in w.status
    # 2. a click off the object (the SCM's InputError becomes a message)
    w.set_object(box, obj_points=pts)
    assert w.click([0.2, 0.2, 0.2], 0) is False
    assert w.status_level == "warn" and "mm from the object" in w.status and w.scm.sum() == 0
    w.view.last_click = {"seq": 2, "hit": False, "reason": "missed", "pixel": [3, 4]}
    assert "missed the object" in w.status
    w.view.last_click = {"seq": 3, "hit": True, "point": None}  # a malformed message: a message, no exception
    assert w.status_level == "warn" and w.scm.sum() == 0
    assert w.click([0.04, 0, 0], "wrist") is False and "finger must be" in w.status
    # 3. Generate with no clicks
    assert w.generate() is None
    assert w.status_level == "warn" and "No clicks yet" in w.status
    # and no model at all
    w2 = make(box, pts)
    w2.click([0.04, 0, 0], 0)
    assert w2.generate() is None and "No model loaded" in w2.status
    # a generator that fails is reported, not raised
    w2.generate_fn = lambda *a: (_ for _ in ()).throw(RuntimeError("boom"))
    assert w2.generate() is None and w2.status_level == "error" and "boom" in w2.status
    # the message is in the widget's status line (what the user sees)
    assert "boom" in w2._status_html.value and 'data-level="error"' in w2._status_html.value


def test_click_from_the_front_end_goes_through_click(box, pts):
    w = make(box, pts)
    w.finger = 3
    w.view.last_click = {"seq": 1, "hit": True, "point": [0.0, 0.03, 0.0], "face": 5, "distance": 0.3,
                         "pixel": [100, 120], "size": [640, 480]}
    assert len(w.clicks) == 1 and w.clicks[0].finger == 3 and w.scm[:, 3].sum() > 0


def test_generate_draws_hands_and_browser_steps(box, pts):
    calls = []
    w = make(box, pts, generate_fn=fake_generate(calls), n_samples=3, seed=7)
    w.click([0.04, 0, 0], 1)
    out = w.generate()
    assert out is not None and calls[-1][:4] == ((800, 3), (800, 5), 3, 7) and calls[-1][4] > 0
    assert w.n_grasps == 3 and "fake generator" in w.status
    hands = [c for c in w.scene.decoded() if c["type"] == "set_object" and "/hands/" in c["path"]]
    assert sorted(c["path"] for c in hands) == [f"/clickdiff/hands/{i}" for i in range(3)]

    def visible():
        props = {c["path"]: c["value"] for c in w.scene.decoded()
                 if c["type"] == "set_property" and c["property"] == "visible" and "/hands/" in c["path"]}
        return [props[f"/clickdiff/hands/{i}"] for i in range(3)]

    assert visible() == [True, False, False] and "1 / 3" in w._which.value
    w.next_grasp()
    assert w.current == 1 and visible() == [False, True, False] and "2 / 3" in w._which.value
    w.next_grasp()
    w.next_grasp()
    assert w.current == 0  # wraps
    w.prev_grasp()
    assert w.current == 2 and visible() == [False, False, True]
    w._all.value = True
    assert visible() == [True, True, True]
    d = w.click_distances(0)
    assert d.shape == (1,) and d[0] == pytest.approx(0.0, abs=0.02)
    # a new seed each press; an explicit one wins
    w.generate()
    assert calls[-1][3] == 8
    w.generate(n_samples=2, seed=3)
    assert calls[-1][2:4] == (2, 3) and w.n_grasps == 2
    # a new click makes the grasps stale: they are removed
    w.click([-0.04, 0, 0], 0)
    assert w.n_grasps == 0 and not [p for p in w.scene.paths("set_object") if "/hands/" in p]


def test_the_widget_reads_one_grasps_type_and_keeps_click_objects(box, pts):
    """Every generator returns Grasps (the placeholder too); anything else is a reported failure; clicks are Clicks."""
    import torch

    from clickdiff_lite.contact import Click
    from clickdiff_lite.grasps import GenerateFn
    from clickdiff_lite.hand import load_hand
    from clickdiff_lite.metrics import click_deviation
    from clickdiff_lite.viz.widget import PLACEHOLDER_LABEL, placeholder_generate_fn

    hand = load_hand()
    gen = placeholder_generate_fn(hand)
    assert isinstance(gen, GenerateFn)
    w = ClickWidget(box, obj_points=pts, generate_fn=gen, n_samples=2)
    assert w.click([0.04, 0.0, 0.0], "thumb") and w.click([-0.04, 0.0, 0.0], 1)
    assert all(isinstance(c, Click) for c in w.clicks) and [c.finger for c in w.clicks] == [0, 1]
    g = w.generate(seed=2)
    assert isinstance(g, Grasps) and g is w.grasps and g.label == PLACEHOLDER_LABEL and len(g) == 2
    assert g.faces.shape == (1538, 3) and g.scm_labels.shape == (778,) and g.info["seed"] == 2
    assert g.info["n_nonfinite"] == 0 and g.mano is None and g.obj_points.shape == (800, 3)
    dev = click_deviation(g.vertices, w.clicks, g.scm_labels)
    assert dev.shape == (2, 2) and np.allclose(dev[1] / 1000, w.click_distances(1), atol=1e-9)
    # a generator returning a dict (the old contract) is a failure in the status line, nothing drawn
    w.generate_fn = lambda p, s, n, seed: {"vertices": np.zeros((n, 778, 3))}
    assert w.generate() is None and w.status_level == "error" and "not clickdiff_lite.grasps.Grasps" in w.status
    assert w.grasps is not None and w.n_grasps == 2  # the previous grasps stay
    # Grasps: one row per grasp checked, select keeps rows, finite() flags NaN grasps
    v = torch.zeros(3, 5, 3)
    v[1, 0, 0] = float("nan")
    gg = Grasps(vertices=v, mano=np.zeros((3, 61)), label="x")
    assert gg.finite().tolist() == [True, False, True] and len(gg.select(gg.finite())) == 2
    assert gg.select([2]).mano.shape == (1, 61) and np.isnan(gg.seconds)
    with pytest.raises(InputError, match="one row per grasp"):
        Grasps(vertices=v, mano=np.zeros((2, 61)))
    with pytest.raises(InputError, match=r"\(S, V, 3\)"):
        Grasps(vertices=np.zeros((5, 3)))


def test_views_replay_incrementally(box, pts):
    """What the front end relies on: a view that applied ids <= k needs only the listed ids > k."""
    w = make(box, pts)
    st0 = dict(w.view._scene)
    w.click([0.04, 0, 0], 1)
    st1 = w.view._scene
    assert st1["uid"] == st0["uid"] and st1["root"] == "/clickdiff"
    new = [i for i in st1["ids"] if i > max(st0["ids"])]
    types = [umsgpack.unpackb(b)["type"] for i, b in zip(st1["ids"], st1["cmds"]) if i in new]
    assert "set_object" in types  # the repainted object (and the marker) are new commands
    w.set_object(box, obj_points=pts)
    assert w.view._scene["uid"] != st0["uid"]  # a new scene: views start over


def test_esm_inlines_the_bundle_once_per_page():
    src = esm_source()
    assert "loadMeshCat" in src and "globalThis[key]" in src and "export default" in src
    assert "http://" not in src.split("function loadMeshCat")[0] and "import " not in src.split("\n")[0]
    assert MeshcatView()._esm == src


def test_with_the_real_click_scm(box, pts):
    """The same flow on contact.ClickSCM (geodesic kNN areas), the widget's default SCM builder."""
    contact = pytest.importorskip("clickdiff_lite.contact")
    w = ClickWidget(box, obj_points=pts)
    assert isinstance(w.clicker, contact.ClickSCM)
    assert w.click([0.04, 0.0, 0.0], "thumb", radius=0.012)
    assert w.click([-0.04, 0.0, 0.0], "index")
    scm = w.scm
    assert scm.dtype == np.float32 and set(np.unique(scm)) <= {0.0, 1.0}
    touched0 = pts[scm[:, 0] > 0]
    assert len(touched0) > 3 and touched0[:, 0].min() > 0.02  # the thumb area stays on the +x side
    assert np.linalg.norm(touched0 - w.clicks[0].point, axis=1).max() <= 0.012 + 1e-6
    assert w.click([0.2, 0, 0], "thumb") is False and "mm from the nearest object point" in w.status
    assert w.undo() and len(w.clicks) == 1 and w.scm[:, 1].sum() == 0


def test_placeholder_generate_fn_is_labelled_and_fits_the_tips():
    from clickdiff_lite.viz.widget import PLACEHOLDER_LABEL, placeholder_generate_fn

    rng = np.random.default_rng(0)

    class Hand:  # the HandModel attributes the placeholder reads
        rest_vertices = rng.normal(0, 0.03, (778, 3))
        tip_ids = np.array([744, 320, 443, 554, 671])
        faces = rng.integers(0, 778, (1538, 3))
        finger_labels = np.arange(778) % 5
        scm_labels = np.where(np.arange(778) % 2 == 0, np.arange(778) % 5, -1)

    pts = rng.normal(0, 0.03, (300, 3))
    scm = np.zeros((300, 5), np.float32)
    scm[:20, 0] = 1
    scm[50:70, 1] = 1
    gen = placeholder_generate_fn(Hand())
    out = gen(pts, scm, 3, 5)
    assert out.label == PLACEHOLDER_LABEL == gen.label and "PLACEHOLDER" in PLACEHOLDER_LABEL
    assert out.vertices.shape == (3, 778, 3) and out.vertices.numpy().dtype == np.float32
    cent = np.stack([pts[:20].mean(0), pts[50:70].mean(0)])
    tips = out.vertices.numpy()[:, Hand.tip_ids[:2]]
    res = np.linalg.norm(tips - cent[None], axis=-1).mean(1)
    assert np.allclose(res, out.info["tip_residual_m"], atol=1e-5) and np.all(np.diff(res) >= -1e-9)
    # rigid: every sample keeps the rest shape's pairwise distances
    d0 = np.linalg.norm(Hand.rest_vertices[:50, None] - Hand.rest_vertices[None, :50], axis=-1)
    d1 = np.linalg.norm(out.vertices.numpy()[1, :50, None] - out.vertices.numpy()[1, None, :50], axis=-1)
    assert np.allclose(d0, d1, atol=1e-5)
    assert np.array_equal(gen(pts, scm, 3, 5).vertices, out.vertices)  # seeded
    with pytest.raises(InputError, match="touches no point"):
        gen(pts, np.zeros_like(scm), 2, 0)


def test_widget_generate_fn_runs_the_model_behind_generate():
    """Generate with a (tiny, untrained) ClickDiff: the widget draws the model's grasps and names the model."""
    import sys
    from pathlib import Path

    import torch

    sys.path.insert(0, str(Path(__file__).parent))
    from _toy_grasps import toy_samples

    from clickdiff_lite.hand import load_hand
    from clickdiff_lite.models.contact_module import ContactModule
    from clickdiff_lite.models.dual import ClickDiff
    from clickdiff_lite.models.semantic_module import SemanticModule
    from clickdiff_lite.pipeline import widget_generate_fn
    from clickdiff_lite.viz.widget import PLACEHOLDER_LABEL

    torch.set_num_threads(1)
    torch.manual_seed(0)
    hand = load_hand()
    samples = toy_samples(hand, s=4, n=64, seed=1)
    model = ClickDiff(SemanticModule(n_points=64, timesteps=20).eval(),
                      ContactModule(n_points=64, timesteps=20, hand=hand).fit_normalizer(samples.mano).eval())
    gen = widget_generate_fn(model, steps=2)
    assert gen.label == "ClickDiff (in-memory checkpoint)" and gen.label != PLACEHOLDER_LABEL
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    w = ClickWidget(mesh, generate_fn=gen, n_points=256)
    w.click(w.obj_points[0], "thumb", radius=0.015)
    w.click(w.obj_points[int(np.argmin(w.obj_points @ w.obj_points[0]))], "index", radius=0.015)
    out = w.generate(n_samples=2, seed=3)
    assert out is not None and w.status_level == "ok" and "ClickDiff (in-memory checkpoint)" in w.status
    assert out.vertices.shape == (2, 778, 3) and out.mano.shape == (2, 61)
    assert out.contact_maps.shape == (2, 256) and out.info["steps"] == 2
    # exactly the model's output, chosen as the demo does (best of 4 refined candidates), refined against the
    # widget's mesh (its SDF grid), not the point-plane SDF of its points
    from clickdiff_lite.demo import demo_generate_kwargs
    from clickdiff_lite.objects import sdf_grid

    ref = model.generate(w.obj_points, w.scm, 2, seed=3, steps=2, sdf=sdf_grid(mesh), **demo_generate_kwargs())
    assert np.allclose(out.vertices, ref.vertices.numpy(), atol=1e-6) and out.info["refine_sdf"] == "given sdf"
    pp = model.generate(w.obj_points, w.scm, 2, seed=3, steps=2, normals=w.obj_normals, **demo_generate_kwargs())
    assert not np.allclose(out.vertices, pp.vertices.numpy(), atol=1e-6)
    assert "hands/0" in " ".join(w.scene.paths("set_object"))
    # the "raw sample" box shows the diffusion samples the refinement started from, and back
    assert out.refined and w.shown_grasps is out
    refined_dist = w.click_distances(0)
    w._raw.value = True
    assert torch.equal(w.shown_grasps.vertices, out.raw_vertices) and "raw diffusion samples" in w.status
    assert not np.allclose(w.click_distances(0), refined_dist)
    w._raw.value = False
    assert np.allclose(w.click_distances(0), refined_dist)


def test_widget_generate_fn_without_checkpoint_names_the_file(tmp_path, monkeypatch):
    from clickdiff_lite.errors import CheckpointError
    from clickdiff_lite.pipeline import widget_generate_fn

    monkeypatch.setenv("CLICKDIFF_DATA_SAMPLES", str(tmp_path))
    with pytest.raises(CheckpointError, match="semantic_scm.pt"):
        widget_generate_fn()


def test_frame_sphere_looks_at_the_centre_from_a_distance_proportional_to_the_radius():
    """The camera math, pure: a sphere of radius r at c -> target c, camera at c + d(r) * u(view), d ~ r."""
    import math

    from clickdiff_lite.viz.scene import DEFAULT_FOV, DEFAULT_VIEW, camera_position, frame_sphere

    c = np.array([0.03, -0.02, 0.05])
    pos, target = frame_sphere(c, 0.04, view=(30.0, 45.0), fov=40.0, margin=1.1)
    assert np.allclose(target, c)
    d = np.linalg.norm(pos - c)
    assert d == pytest.approx(1.1 * 0.04 / math.sin(math.radians(20.0)))
    assert np.allclose((pos - c) / d, camera_position((30.0, 45.0), 1.0))  # seen from (elev 30, azim 45)
    assert math.asin(0.04 / d) < math.radians(20.0)  # the outline fits inside the vertical field of view
    pos2, _ = frame_sphere(c, 0.08, view=(30.0, 45.0), fov=40.0, margin=1.1)
    assert np.linalg.norm(pos2 - c) == pytest.approx(2 * d)  # twice the radius, twice the distance
    # a tall narrow view: the horizontal field of view decides, so the camera backs off
    narrow, _ = frame_sphere(c, 0.04, view=(30.0, 45.0), fov=40.0, aspect=0.5, margin=1.1)
    h_half = math.atan(0.5 * math.tan(math.radians(20.0)))
    assert np.linalg.norm(narrow - c) == pytest.approx(1.1 * 0.04 / math.sin(h_half))
    # defaults: the scene's default view and field of view
    p0, t0 = frame_sphere(np.zeros(3), 0.05)
    assert np.allclose(t0, 0) and np.allclose(p0 / np.linalg.norm(p0), camera_position(DEFAULT_VIEW, 1.0))
    assert np.linalg.norm(p0) == pytest.approx(1.1 * 0.05 / math.sin(math.radians(DEFAULT_FOV / 2)))


def test_bounding_sphere_of_a_known_object():
    from clickdiff_lite.viz.scene import bounding_sphere

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    c, r = bounding_sphere(np.asarray(ball.vertices) + [0.01, 0.02, -0.03])
    assert np.allclose(c, [0.01, 0.02, -0.03], atol=1e-9) and r == pytest.approx(0.04, rel=1e-6)
    c, r = bounding_sphere(trimesh.creation.box(extents=(0.08, 0.06, 0.04)).vertices)
    assert np.allclose(c, 0) and r == pytest.approx(np.sqrt(0.04 ** 2 + 0.03 ** 2 + 0.02 ** 2))
    with pytest.raises(InputError):
        bounding_sphere(np.zeros((0, 3)))


def test_the_widget_frames_the_object():
    """set_object aims the camera at the object's bounding sphere: the root is moved by -centre (meshcat orbits
    its world origin), the camera sits at the frame_sphere distance, and clicks still use object coordinates."""
    from clickdiff_lite.viz.scene import CAMERA_PATH, FRAME_MARGIN, frame_sphere, object_to_three

    c = np.array([0.01, -0.005, 0.008])
    for r in (0.03, 0.06):
        ball = trimesh.creation.icosphere(subdivisions=3, radius=r)
        ball.apply_translation(c)
        w = ClickWidget(ball, scm_factory=lambda p, n: FakeClickSCM(p))
        sc = w.scene
        assert np.allclose(sc.target, c, atol=1e-4) and sc.radius == pytest.approx(r, rel=1e-3)
        cmds = sc.decoded()
        root = [x for x in cmds if x["type"] == "set_transform" and x["path"] == "/clickdiff"]
        assert len(root) == 1
        m = np.asarray(root[0]["matrix"], dtype=np.float64).reshape(4, 4).T  # meshcat: column-major
        assert np.allclose(m[:3, 3], -sc.target) and np.allclose(m[:3, :3], np.eye(3))
        cam = {x["property"]: x["value"] for x in cmds if x["type"] == "set_property" and x["path"] == CAMERA_PATH}
        pos, target = frame_sphere(sc.target, sc.radius, sc.view, cam["fov"], margin=FRAME_MARGIN)
        # the camera property is relative to the orbit centre (= the target), in three.js axes (Y-up)
        assert np.allclose(cam["position"], object_to_three(pos - target), atol=1e-9)
        assert np.linalg.norm(cam["position"]) == pytest.approx(FRAME_MARGIN * r / np.sin(np.radians(20)), rel=1e-3)
        assert cam["near"] < np.linalg.norm(cam["position"]) - r and cam["far"] > np.linalg.norm(cam["position"]) + r
        # the widget's clicks are in the object frame, untouched by the framing
        top = c + [0, 0, r]
        assert w.click(top, "thumb") and np.allclose(w.clicks[0].point, top, atol=0.01)


def test_meshcat_controls_are_hidden_by_default():
    """Meshcat's own dat.GUI panel ("Open Controls") covers the view's top-right corner: hidden unless asked."""
    assert MeshcatView().show_controls is False
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.04))
    w = ClickWidget(box, scm_factory=lambda p, n: FakeClickSCM(p))
    assert w.view.show_controls is False
    assert ClickWidget(box, scm_factory=lambda p, n: FakeClickSCM(p), show_controls=True).view.show_controls is True
    assert "show_controls" in w.view.keys  # a synced trait: the front end reads and watches it
    src = esm_source()
    assert 'model.get("show_controls")' in src and '"change:show_controls"' in src
    assert 'style.display = show ? "" : "none"' in src
    from clickdiff_lite.viz.testpage import widget_state

    assert widget_state(w.view)["show_controls"] is False
