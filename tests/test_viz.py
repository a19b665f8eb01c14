"""clickdiff_lite.viz: meshcat command bytes, static HTML export, matplotlib PNGs (no browser needed)."""
from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh
import umsgpack

from _net import listening_addresses as _listening_addresses
from clickdiff_lite.constants import FINGER_COLORS
from clickdiff_lite.errors import InputError
from clickdiff_lite.viz import colors as C
from clickdiff_lite.viz.figures import grasp_figure, plot_grasp, save_png, view_basis
from clickdiff_lite.viz.scene import (CAMERA_PATH, Scene, camera_position, meshcat_bundle, object_to_three,
                                      show_grasp)


def _array(packed):
    """Decode one of meshcat's packed arrays (itemSize, type, Ext data) -> (count, itemSize) numpy."""
    dtype = {"Float32Array": np.float32, "Uint32Array": np.uint32, "Uint8Array": np.uint8}[packed["type"]]
    a = np.frombuffer(packed["array"].data, dtype=dtype)
    return a.reshape(-1, packed["itemSize"])


@pytest.fixture(scope="module")
def box():
    return trimesh.creation.box(extents=(0.08, 0.06, 0.04))


@pytest.fixture(scope="module")
def fake_hand():
    """A 778-vertex stand-in for a hand: a sphere-ish blob beside the box, labels cycling -1..4."""
    rng = np.random.default_rng(0)
    sph = trimesh.creation.icosphere(subdivisions=3, radius=0.02)  # 642 vertices
    v = np.concatenate([sph.vertices, rng.normal(0, 0.005, (136, 3)) + [0, 0, 0.02]]) + [0.07, 0, 0]
    return v.astype(np.float32), np.asarray(sph.faces), (np.arange(778) % 6) - 1


def test_commands_decode_to_meshcat_commands(box, fake_hand):
    hv, hf, lab = fake_hand
    pts = trimesh.sample.sample_surface(box, 500, seed=0)[0]
    scm = np.zeros((500, 5))
    scm[pts[:, 0] > 0.03, 1] = 1  # index finger on the +x face
    s = show_grasp(box, np.stack([hv, hv + 0.01]), hf, scm=scm, obj_points=pts, finger_labels=lab,
                   click_points=[[0.04, 0, 0]], click_fingers=[1])
    cmds = [umsgpack.unpackb(b) for b in s.commands]
    assert cmds == s.decoded()
    for c in cmds:
        assert c["type"] in {"set_object", "set_transform", "set_property", "delete"}
        assert c["path"].startswith("/")
    objs = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    assert set(objs) == {"/clickdiff/object", "/clickdiff/hands/0", "/clickdiff/hands/1", "/clickdiff/clicks/0"}

    # the object: a BufferGeometry with positions, per-vertex colours and an index, vertexColors on
    o = objs["/clickdiff/object"]["object"]
    assert o["object"]["type"] == "Mesh"
    geo = o["geometries"][0]["data"]
    pos, col, idx = _array(geo["attributes"]["position"]), _array(geo["attributes"]["color"]), _array(geo["index"])
    assert pos.shape[1] == 3 and col.shape == pos.shape and idx.shape[1] == 3
    assert idx.max() == len(pos) - 1
    assert np.abs(pos).max(0) == pytest.approx([0.04, 0.03, 0.02], abs=1e-6)  # metres, object frame as given
    assert o["materials"][0]["vertexColors"] and o["materials"][0]["color"] == 0xFFFFFF
    # the painted SCM: +x face vertices are index-finger blue, the -x face untouched grey
    blue = np.asarray(FINGER_COLORS[1])
    assert np.abs(col[pos[:, 0] > 0.0399] - blue).max() < 0.02
    assert np.abs(col[pos[:, 0] < -0.0399] - np.asarray(C.OBJECT_RGB)).max() < 0.02

    # each hand: all 778 vertices with finger colours
    h = objs["/clickdiff/hands/1"]["object"]["geometries"][0]["data"]
    hpos = _array(h["attributes"]["position"])
    assert hpos.shape == (778, 3) and np.allclose(hpos, hv + 0.01, atol=1e-6)
    hcol = _array(h["attributes"]["color"])
    assert np.allclose(hcol, C.hand_colors(lab, 778), atol=1e-6)
    # the click marker: a sphere moved to the click
    tr = [c for c in cmds if c["type"] == "set_transform" and c["path"] == "/clickdiff/clicks/0"]
    assert len(tr) == 1 and np.allclose(np.asarray(tr[0]["matrix"]).reshape(4, 4).T[:3, 3], [0.04, 0, 0])
    assert objs["/clickdiff/clicks/0"]["object"]["geometries"][0]["type"] == "SphereGeometry"


def test_camera_follows_the_documented_view_convention():
    s = Scene(view=(30, 45), radius=0.1)
    props = {(c["path"], c["property"]): c["value"] for c in s.decoded() if c["type"] == "set_property"}
    pos = np.asarray(props[(CAMERA_PATH, "position")])
    # meshcat's camera lives in three.js' Y-up world: object (x, y, z) -> (x, z, -y)
    want = object_to_three(camera_position((30, 45), 1.0))
    assert np.allclose(pos / np.linalg.norm(pos), want, atol=1e-6)
    assert np.allclose(object_to_three([1, 2, 3]), [1, 3, -2])
    elev = np.degrees(np.arcsin(pos[1] / np.linalg.norm(pos)))  # height above the ground = object +Z
    assert elev == pytest.approx(30, abs=1e-4)
    assert props[("/Grid", "visible")] is False and props[("/Background", "visible")] is False
    # the PNG's view of the same name looks from the same direction
    _, _, d = view_basis((30, 45))
    assert np.allclose(d, camera_position((30, 45), 1.0), atol=1e-9)


def test_superseded_commands_are_dropped_and_ids_increase(box):
    s = Scene()
    n0 = len(s)
    s.add_mesh("object", box.vertices, box.faces)
    s.add_mesh("object", box.vertices, box.faces, color=(1, 0, 0))  # replaces the first
    s.add_sphere("clicks/0", [0, 0, 0.02])
    s.add_sphere("clicks/1", [0, 0, -0.02])
    s.set_visible("clicks/1", False)
    s.set_visible("clicks/1", True)
    assert len(s) == n0 + 1 + 2 * 2 + 1
    assert s.ids == sorted(s.ids) and len(set(s.ids)) == len(s.ids)
    s.delete("clicks")
    paths = s.paths()
    assert not any(p.startswith("/clickdiff/clicks/") for p in paths)
    assert "/clickdiff/clicks" in s.paths("delete")  # kept, so a viewer that drew them deletes them too
    mats = [c["object"]["materials"][0]["color"] for c in s.decoded() if c["type"] == "set_object"]
    assert mats == [0xFF0000]
    with pytest.raises(InputError, match="faces index vertices"):
        s.add_mesh("bad", box.vertices, np.asarray(box.faces) + 100)
    with pytest.raises(InputError, match=r"shape \(\*, 3\)"):
        s.add_points("bad", np.zeros((4, 2)))


def test_send_replays_the_same_bytes_on_a_visualizer():
    sent = []

    class Socket:
        def send_multipart(self, frames):
            sent.append(frames)

        def recv(self):
            return b"ok"

    class Window:
        zmq_socket = Socket()

    class Vis:
        window = Window()

    s = Scene()
    s.add_points("pts", np.random.default_rng(0).normal(size=(10, 3)) * 0.01)
    s.send(Vis())
    assert sent[0][:2] == [b"delete", b"/clickdiff"]
    assert [f[2] for f in sent[1:]] == s.commands
    assert [f[0].decode() for f in sent[1:]] == [c["type"] for c in s.decoded()]
    assert [f[1].decode() for f in sent[1:]] == [c["path"] for c in s.decoded()]
    with pytest.raises(InputError, match="meshcat.Visualizer"):
        s.send(object())


def test_html_export_inlines_the_viewer_and_loads_nothing_from_the_network(tmp_path, box):
    s = show_grasp(box)
    out = s.to_html(tmp_path / "sub" / "scene.html", caption="stand-in hand (not MANO)")
    text = out.read_text(encoding="utf-8")
    bundle = meshcat_bundle()
    assert len(bundle) > 500_000 and bundle in text  # meshcat's viewer, inlined verbatim
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)  # no external script at all
    assert not re.search(r"""src\s*=\s*["']https?://""", text, re.I)
    assert not re.search(r"""<link[^>]+href\s*=\s*["']https?://""", text, re.I)
    assert "stand-in hand (not MANO)" in text
    # the commands are embedded as base64 of exactly the scene's bytes
    import base64
    import json

    blob = re.search(r"var commands = (\[.*?\]);", text, re.S).group(1)
    assert [base64.b64decode(c) for c in json.loads(blob)] == s.commands
    assert not list(tmp_path.joinpath("sub").glob(".*.tmp"))  # atomic write left no temp file


def _nonwhite_fraction(path):
    from matplotlib.image import imread

    img = imread(str(path))[..., :3]
    return float((img.min(-1) < 0.9).mean()), img


def test_png_is_written_and_shows_the_scene(tmp_path, box, fake_hand):
    hv, hf, lab = fake_hand
    pts = trimesh.sample.sample_surface(box, 400, seed=1)[0]
    scm = np.zeros((400, 5))
    scm[pts[:, 0] > 0.03, 0] = 1
    fig = grasp_figure(box, hv, hf, scm=scm, obj_points=pts, finger_labels=lab, title="test scene",
                       views=("front", "side", (10, 200)))
    assert len(fig.axes) == 3
    p = save_png(fig, tmp_path / "g.png")
    frac, img = _nonwhite_fraction(p)
    assert img.shape[1] > img.shape[0] > 200
    assert 0.05 < frac < 0.9  # not blank, not a solid block
    # thumb red is visible (the painted SCM) and so is untouched grey
    red = np.asarray(FINGER_COLORS[0])
    assert (np.abs(img - red).max(-1) < 0.12).sum() > 200
    # points instead of a mesh, one view, on a caller's axes
    from matplotlib.figure import Figure

    f2 = Figure()
    ax = f2.subplots()
    plot_grasp(ax, pts, scm=scm, view=(0, 0))
    assert len(ax.collections) == 1 and len(ax.collections[0].get_paths()) == 400
    with pytest.raises(InputError, match="10 rows but obj_points has 400"):
        plot_grasp(ax, box, scm=scm[:10], obj_points=pts)


def test_scm_colors():
    scm = np.zeros((4, 5))
    scm[1, 2] = 1
    scm[2, [0, 4]] = 1
    w = scm * np.array([[0], [1], [0.2], [0]])
    w[2, 4] = 0.9
    c = C.scm_colors(scm, w)
    assert np.allclose(c[0], C.OBJECT_RGB) and np.allclose(c[3], C.OBJECT_RGB)
    assert np.allclose(c[1], FINGER_COLORS[2], atol=1e-6)  # weight 1: full finger colour
    assert np.abs(c[2] - np.asarray(FINGER_COLORS[4])).max() < np.abs(c[2] - np.asarray(FINGER_COLORS[0])).max()
    with pytest.raises(InputError):
        C.scm_colors(np.zeros((3, 4)))
    assert np.allclose(C.to_rgb("#ff0000"), [1, 0, 0]) and np.allclose(C.to_rgb("index"), FINGER_COLORS[1])




def test_send_to_a_live_meshcat_server():
    """A real meshcat server (its own subprocess) stores exactly our bytes: its static page has them. It listens on
    127.0.0.1 only (meshcat's own ``Visualizer()`` server listens on every interface: 0.0.0.0 and [::])."""
    import base64
    import sys

    from clickdiff_lite.viz.meshcat_server import local_visualizer

    try:
        vis = local_visualizer()
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"could not start a local meshcat server: {e}")
    proc = getattr(vis.window, "server_proc", None)
    try:
        if sys.platform.startswith("linux") and proc is not None:
            addrs = _listening_addresses(proc.pid)
            assert len(addrs) == 2 and all(a.startswith("127.0.0.1:") for a in addrs), addrs  # ZMQ and web
        s = Scene()
        s.add_points("pts", np.random.default_rng(0).normal(size=(10, 3)) * 0.01, color="index")
        s.add_sphere("clicks/0", [0.01, 0, 0])
        s.send(vis)
        page = vis.static_html()
        assert all(base64.b64encode(c).decode() in page for c in s.commands)
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()


# ------------------------------------------------------------------ pictures a learner can read (issue 9)
def _thin_cylinder():
    """A procedural-style cylinder: 32 segments, one ring per cap, so each side triangle is 8 cm tall."""
    return trimesh.creation.cylinder(radius=0.04, height=0.08, sections=32)


def test_display_mesh_refines_long_thin_triangles_without_changing_the_surface():
    from clickdiff_lite.viz.scene import display_mesh

    m = _thin_cylinder()
    v, f = display_mesh(m.vertices, m.faces, max_edge=0.004, max_faces=200000)
    r = trimesh.Trimesh(v, f, process=False)
    edges = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=-1)
    assert edges.max() <= 0.004 + 1e-7  # every edge split down to the bound
    assert r.is_watertight and r.is_winding_consistent  # conforming: no T-junctions, winding kept
    assert r.area == pytest.approx(m.area, rel=1e-6) and r.volume == pytest.approx(m.volume, rel=1e-6)
    assert np.allclose(v[: len(m.vertices)], m.vertices)  # the input's vertices come first, unchanged
    # edge bisection grows linearly along a thin triangle; uniform 4-way subdivision would need 4^5 per face
    assert len(f) < 0.25 * len(m.faces) * 4 ** 5
    # the budget holds, the longest edges go first
    v2, f2 = display_mesh(m.vertices, m.faces, max_edge=0.004, max_faces=3000)
    assert len(f2) <= 3000 * 1.05
    e2 = np.linalg.norm(v2[f2[:, [1, 2, 0]]] - v2[f2], axis=-1)
    assert e2.max() < 0.5 * np.linalg.norm(m.vertices[m.edges_unique[:, 0]] - m.vertices[m.edges_unique[:, 1]], axis=1).max()


def test_display_mesh_near_refines_only_around_the_given_points():
    from clickdiff_lite.viz.scene import display_mesh

    m = _thin_cylinder()
    spot = np.array([[0.04, 0.0, 0.0]])  # one point on the side, at mid-height
    v, f = display_mesh(m.vertices, m.faces, max_edge=0.003, max_faces=100000, near=spot, margin=0.01)
    c = v[f].mean(1)
    small = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=-1).max(1) <= 0.003 + 1e-7
    d = np.linalg.norm(c - spot, axis=1)
    assert small[d < 0.008].all()  # small faces at the spot ...
    assert not small[d > 0.05].any() or small[d > 0.05].mean() < 0.05  # ... and not far from it
    assert trimesh.Trimesh(v, f, process=False).is_watertight
    v0, f0 = display_mesh(m.vertices, m.faces, near=np.zeros((0, 3)))
    assert len(f0) == len(m.faces)  # nothing painted: nothing refined


def test_a_click_paints_a_patch_not_a_stripe(tmp_path):
    """A 1 cm patch on the side of a cylinder made of 8 cm tall triangles shows about 1-2 cm tall, not 8 cm."""
    m = _thin_cylinder()
    pts = trimesh.sample.sample_surface_even(m, 3000, seed=0)[0]
    click = np.array([0.04, 0.0, 0.0])
    scm = np.zeros((len(pts), 5))
    scm[np.linalg.norm(pts - click, axis=1) < 0.01, 1] = 1  # index finger, 1 cm radius
    fig = grasp_figure(m, scm=scm, obj_points=pts, views=[(0.0, 0.0)], legend=False, triad=False, title="")
    p = save_png(fig, tmp_path / "patch.png", dpi=100)
    import matplotlib.image

    img = matplotlib.image.imread(str(p))[..., :3]
    blue = np.abs(img - np.asarray(FINGER_COLORS[1])).max(-1) < 0.2
    rows = np.flatnonzero(blue.any(1))
    obj_rows = np.flatnonzero((img.min(-1) < 0.95).any(1))
    assert len(rows) > 0
    # the painted rows span at most ~30 % of the object's 8 cm height (a stripe would span all of it)
    assert (rows.max() - rows.min()) < 0.3 * (obj_rows.max() - obj_rows.min())


def test_library_figures_show_themselves_in_jupyter(box):
    from matplotlib.figure import Figure as MplFigure

    from clickdiff_lite.viz import Figure

    fig = grasp_figure(box, title="t")
    assert isinstance(fig, Figure) and isinstance(fig, MplFigure)
    png = fig._repr_png_()  # what IPython shows when no inline backend is active
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000
    from IPython.core.formatters import PNGFormatter

    assert PNGFormatter()(fig)[:8] == b"\x89PNG\r\n\x1a\n"  # IPython's own formatter finds it
    g = Figure(figsize=(2, 2))
    g.subplots().plot([0, 1], [1, 0])
    assert g._repr_png_()[:4] == b"\x89PNG"


def test_heatmaps_get_a_colour_bar_and_point_clouds_their_surface(box):
    from clickdiff_lite.viz.figures import auto_point_size

    pts = trimesh.sample.sample_surface_even(box, 256, seed=0)[0]
    heat = np.clip(1 - np.linalg.norm(pts - pts[0], axis=1) / 0.03, 0, 1)
    fig = grasp_figure(pts, heat=heat, views=("front", "side"), surface=box)
    assert len(fig.axes) == 3  # two views + the colour bar
    bar = fig.axes[-1]
    assert "heatmap" in bar.get_ylabel()
    assert grasp_figure(pts, heat=heat, views=("front",), colorbar=False).axes.__len__() == 1
    # sparse points are drawn bigger than dense ones, within 1.2-5 mm
    dense = trimesh.sample.sample_surface_even(box, 4000, seed=0)[0]
    assert 0.0012 <= auto_point_size(dense) < auto_point_size(pts) <= 0.005
    # with a surface, the points on the far side are hidden: fewer discs than points, the near ones all drawn
    ax = fig.axes[0]
    discs = [c for c in ax.collections if c.get_zorder() == 3][0]
    assert 0.2 * len(pts) < len(discs.get_paths()) < 0.8 * len(pts)
