"""The click widget's front end in headless Chromium (Debian chromium + chromedriver, WebGL on SwiftShader).

A local page (served from a temp folder by a localhost server started and stopped here; no network) renders
the widget's ES module with a fake anywidget model fed with a real widget's state. Checked: the scene renders
(screenshot not blank, object pixels where the object is), a real pointer click on the object yields the
surface point a raycast gives (computed here in Python with trimesh, within 2 mm), the message for Python is
well formed and drives ClickWidget, an orbit drag is not a click, a miss says so, the camera frames the object
(looks at its bounding sphere's centre), meshcat's "Open Controls" panel is hidden unless asked, and the static
HTML export renders too. Skips (with the reason) only where chromium / chromedriver / selenium are not installed.
"""
from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest
import trimesh

from clickdiff_lite.viz import testpage

why = testpage.chromium_missing()
pytestmark = pytest.mark.skipif(why is not None, reason=f"browser tests need headless Chromium: {why}")

from test_widget import FakeClickSCM  # noqa: E402  (same folder; the fake ClickSCM contract)

W, H = 640, 420  # page width, viewer height (px)
#: the box is moved off the origin, so the camera's target (its centre) is not the object frame's origin
OFFSET = np.array([0.01, -0.005, 0.004])


@pytest.fixture(scope="module")
def obj():
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.05))
    box.apply_translation(OFFSET)
    return box


@pytest.fixture(scope="module")
def widget(obj):
    from clickdiff_lite.viz.widget import ClickWidget

    pts = trimesh.sample.sample_surface(obj, 1500, seed=0)[0].astype(np.float32)
    w = ClickWidget(obj, obj_points=pts, scm_factory=lambda p, n: FakeClickSCM(p), height=H)
    w.click(OFFSET + [0.04, 0.0, 0.0], "thumb")  # paint something (the +x face)
    assert np.allclose(w.scene.target, OFFSET, atol=1e-6)
    return w


@pytest.fixture(scope="module")
def browser():
    with testpage.headless_chromium(W + 60, H + 200) as d:
        yield d


@pytest.fixture(scope="module")
def page(tmp_path_factory, widget, browser):
    folder = tmp_path_factory.mktemp("page")
    testpage.write_page(folder, widget.view, width=W)
    with testpage.serve(folder) as url:
        browser.get(url + "/index.html")
        t0 = time.time()
        while time.time() - t0 < 30:
            st = browser.execute_script("return [window.clickdiffReady === true, window.clickdiffError || null]")
            if st[0] or st[1]:
                break
            time.sleep(0.1)
        assert st[1] is None, f"the widget's front end failed: {st[1]}"
        assert st[0], "the widget's front end did not start within 30 s"
        _wait_rendered(browser)
        yield browser


def _wait_rendered(d, timeout=10.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if d.execute_script("const v = globalThis.__clickdiffViews; return v && v.length > 0 && "
                            "v[0].viewer.needs_render === false && v[0].viewer.renderer.domElement.width > 0"):
            time.sleep(0.2)
            return
        time.sleep(0.05)
    raise AssertionError("the viewer never rendered a frame")


def _canvas(d):
    from selenium.webdriver.common.by import By

    return d.find_element(By.CSS_SELECTOR, "#root canvas")


def _screenshot(el):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(el.screenshot_as_png)).convert("RGB")).astype(np.float32) / 255


def _camera(d, target=(0.0, 0.0, 0.0)):
    """Camera position in the object frame (m), vertical fov (deg), canvas size (CSS px), from the page.
    ``target``: the scene's target (the object-frame point at meshcat's world origin: ``Scene.frame``)."""
    c = d.execute_script("""
        const v = globalThis.__clickdiffViews[0].viewer, cam = v.camera;
        v.scene.updateMatrixWorld(true);
        const p = new v.camera.position.constructor();
        cam.getWorldPosition(p);
        const r = v.renderer.domElement.getBoundingClientRect();
        return {p: [p.x, p.y, p.z], fov: cam.fov, aspect: cam.aspect, w: r.width, h: r.height};""")
    pw = np.asarray(c["p"])  # three.js world (Y-up) -> object frame (Z-up): (x, y, z) -> (x, -z, y)
    return np.array([pw[0], -pw[2], pw[1]]) + np.asarray(target), c["fov"], c["aspect"], c["w"], c["h"]


def _expected_hit(mesh, cam, fov, aspect, w, h, px, py, target=(0.0, 0.0, 0.0)):
    """Ray through pixel (px, py) of a perspective camera at ``cam`` looking at ``target`` with +Z up
    (the viewer's convention), intersected with ``mesh`` by trimesh: the nearest surface point (3,) or None."""
    f = (np.asarray(target) - cam) / np.linalg.norm(np.asarray(target) - cam)
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = math.tan(math.radians(fov) / 2)
    nx, ny = 2 * px / w - 1, 1 - 2 * py / h
    d = f + nx * t * aspect * r + ny * t * u
    d /= np.linalg.norm(d)
    loc, _, _ = mesh.ray.intersects_location([cam], [d])
    if len(loc) == 0:
        return None
    return loc[np.argmin(np.linalg.norm(loc - cam, axis=1))]


def _clicks(d):
    return d.execute_script("return window.model.sets.filter(s => s[0] === 'last_click').map(s => s[1])")


def _pointer(d, el, ox, oy, drag=0):
    """A real pointer press/release (selenium actions) at offset (ox, oy) px from the element's centre;
    with ``drag`` px of movement in between (an orbit)."""
    from selenium.webdriver.common.action_chains import ActionChains

    a = ActionChains(d).move_to_element_with_offset(el, int(ox), int(oy)).click_and_hold()
    if drag:
        for k in range(1, 6):
            a = a.move_by_offset(drag // 5, drag // 10)
    a.release().perform()
    time.sleep(0.15)


def test_scene_renders(page, widget):
    img = _screenshot(_canvas(page))
    assert img.shape[0] == pytest.approx(H, abs=2) and img.shape[1] == pytest.approx(W, abs=2)
    nonwhite = img.min(-1) < 0.95
    assert 0.03 < nonwhite.mean() < 0.9, f"screenshot looks blank or solid ({nonwhite.mean():.3f} non-white)"
    # the object is where the camera looks: the centre pixels are the object's (grey or painted), not background
    centre = img[H // 2 - 10:H // 2 + 10, W // 2 - 10:W // 2 + 10]
    assert (centre.min(-1) < 0.95).mean() > 0.9
    # the thumb-red SCM patch painted by the Python click is visible
    red = np.array([0.894, 0.102, 0.110])
    assert (np.abs(img - red).max(-1) < 0.25).sum() > 30
    # the camera the page uses is the one the Python scene commands set
    from clickdiff_lite.viz.scene import frame_sphere

    sc = widget.scene
    cam, fov, _, _, _ = _camera(page, sc.target)
    want, _ = frame_sphere(sc.target, sc.radius, sc.view, 40.0, margin=sc.margin)
    assert np.allclose(cam, want, atol=1e-6) and fov == pytest.approx(40)


def test_camera_frames_the_object(page, widget):
    """The object fills the view (framed by its bounding sphere): it spans most of the canvas height, centred."""
    img = _screenshot(_canvas(page))
    ys, xs = np.nonzero(img.min(-1) < 0.95)
    height = (ys.max() - ys.min() + 1) / img.shape[0]
    print(f"object spans {height:.0%} of the canvas height, {(xs.max() - xs.min() + 1) / img.shape[1]:.0%} of its width")
    assert 0.55 < height < 0.98  # before the fit (a looser sphere, margin 1.25): about 45 %
    assert abs((ys.max() + ys.min()) / 2 - img.shape[0] / 2) < 0.1 * img.shape[0]
    assert abs((xs.max() + xs.min()) / 2 - img.shape[1] / 2) < 0.1 * img.shape[1]
    # the camera looks at the target: its world direction points at meshcat's world origin
    look = page.execute_script("""
        const v = globalThis.__clickdiffViews[0].viewer, cam = v.camera;
        v.scene.updateMatrixWorld(true);
        const p = new cam.position.constructor(), d = new cam.position.constructor();
        cam.getWorldPosition(p); cam.getWorldDirection(d);
        return [p.x, p.y, p.z, d.x, d.y, d.z];""")
    p, d = np.asarray(look[:3]), np.asarray(look[3:])
    assert np.allclose(d, -p / np.linalg.norm(p), atol=1e-6)


def test_meshcat_controls_panel_is_hidden_unless_asked(page):
    """Meshcat's dat.GUI panel ("Open Controls") would cover the top-right corner: hidden by default, shown when
    the model's show_controls turns True, hidden again when it turns False."""
    js = """const g = globalThis.__clickdiffViews[0].viewer.gui.domElement;
            const b = g.querySelector('.close-button') || g;  // the "Open Controls" bar
            return [getComputedStyle(g).display, b.getBoundingClientRect().height];"""
    disp, h = page.execute_script(js)
    assert disp == "none" and h == 0
    page.execute_script("window.model.set('show_controls', true)")
    disp, h = page.execute_script(js)
    assert disp != "none" and h > 0
    page.execute_script("window.model.set('show_controls', false)")
    assert page.execute_script(js)[0] == "none"


def test_click_picks_the_raycast_surface_point(page, widget, obj):
    canvas = _canvas(page)
    n0 = len(_clicks(page))
    checked = 0
    for ox, oy in ((0, 0), (35, -25), (-60, 40)):
        _pointer(page, canvas, ox, oy)
        msgs = _clicks(page)
        assert len(msgs) == n0 + 1, "one click, one message"
        n0 += 1
        m = msgs[-1]
        # well formed: what MeshcatView.last_click promises
        assert set(m) >= {"seq", "hit", "point", "face", "distance", "pixel", "size", "shift"}
        assert m["seq"] == n0 and m["hit"] is True and m["shift"] is False
        assert len(m["point"]) == 3 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in m["point"])
        assert isinstance(m["face"], int) and 0 <= m["face"] < len(widget._display_f) and m["distance"] > 0
        assert m["size"] == pytest.approx([W, H], abs=2)
        assert m["pixel"] == pytest.approx([W / 2 + ox, H / 2 + oy], abs=1.5)
        # the same ray, cast in Python
        tgt = widget.scene.target
        cam, fov, aspect, w, h = _camera(page, tgt)
        want = _expected_hit(obj, cam, fov, aspect, w, h, *m["pixel"], target=tgt)
        assert want is not None
        err = np.linalg.norm(np.asarray(m["point"]) - want)
        print(f"pixel {m['pixel']}: picked {np.round(m['point'], 5).tolist()}, Python raycast "
              f"{np.round(want, 5).tolist()}, error {err * 1000:.3f} mm")
        assert err < 0.002, f"picked {m['point']} vs raycast {want.tolist()}: {err * 1000:.2f} mm"
        # the reported face is the displayed face the point lies on
        tri = widget._display_v[widget._display_f[m["face"]]].astype(np.float64)
        nrm = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        assert abs(np.dot(np.asarray(m["point"]) - tri[0], nrm / np.linalg.norm(nrm))) < 1e-4
        checked += 1
    assert checked == 3
    # the message drives the Python widget exactly as widget.click would
    before = len(widget.clicks)
    widget.view.last_click = msgs[-1]
    assert len(widget.clicks) == before + 1 and widget.status_level == "ok"
    assert np.linalg.norm(np.asarray(widget.clicks[-1].point) - np.asarray(msgs[-1]["point"])) < 0.01


def test_click_marker_sits_at_the_clicked_point(page, widget):
    """A click marker is one command (Scene.add_marker: the position is the object's own matrix); meshcat's viewer
    places it at the clicked point (object frame Z-up -> three.js world Y-up)."""
    from clickdiff_lite.viz.scene import object_to_three

    pos = page.execute_script("""
        const v = globalThis.__clickdiffViews[0];
        const node = v.viewer.scene_tree.find(['clickdiff', 'clicks', '0']);
        let mesh = null;
        node.object.traverse(o => { if (o.isMesh) mesh = o; });
        mesh.updateMatrixWorld(true);
        return Array.from(mesh.matrixWorld.elements.slice(12, 15));""")
    want = object_to_three(np.asarray(widget.clicks[0].point) - widget.scene.target)  # the root is moved by -target
    assert np.allclose(pos, want, atol=1e-6), (pos, want)


def test_drag_orbits_and_is_not_a_click(page, obj, widget):
    canvas = _canvas(page)
    tgt = widget.scene.target
    cam0 = _camera(page, tgt)[0]
    n0 = len(_clicks(page))
    _pointer(page, canvas, -20, 0, drag=60)
    assert len(_clicks(page)) == n0, "an orbit drag must not report a click"
    _wait_rendered(page)
    cam1, fov, aspect, w, h = _camera(page, tgt)
    assert np.linalg.norm(cam1 - cam0) > 0.01, "the drag should have orbited the camera"
    # after orbiting, picking is still right (the frame conversion does not depend on the view)
    _pointer(page, canvas, 10, 10)
    m = _clicks(page)[-1]
    assert m["hit"] is True
    want = _expected_hit(obj, cam1, fov, aspect, w, h, *m["pixel"], target=tgt)
    assert np.linalg.norm(np.asarray(m["point"]) - want) < 0.002


def test_click_off_the_object_reports_a_miss(page):
    canvas = _canvas(page)
    _pointer(page, canvas, -W // 2 + 8, H // 2 - 8)  # bottom-left corner: background
    m = _clicks(page)[-1]
    assert m["hit"] is False and m["point"] is None and m["reason"] == "missed"


def test_scene_updates_replay_in_the_page(page, widget):
    """A Python-side change (a new click: repainted object + marker) reaches an open view as new commands."""
    import json

    from clickdiff_lite.viz.testpage import widget_state

    widget.click(OFFSET + [0.0, 0.0, 0.025], "middle")
    st = widget_state(widget.view)
    page.execute_script("""
        const st = JSON.parse(arguments[0]);
        st._scene.cmds = st._scene.cmds.map(b => { const s = atob(b), u = new Uint8Array(s.length);
            for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i); return new DataView(u.buffer); });
        window.model.set('_scene', st._scene);""", json.dumps(st))
    n = page.execute_script("""
        const v = globalThis.__clickdiffViews[0];
        const clicks = v.viewer.scene_tree.find(['clickdiff', 'clicks']);
        return [v.state.lastId, Object.keys(clicks.children).length];""")
    assert n[0] == max(widget.scene.ids) and n[1] == len(widget.clicks)


def test_bundle_is_evaluated_once_per_page(page):
    """A second view (another output of the same widget) reuses the cached viewer bundle and shows the scene."""
    n = page.execute_script("""
        const el = document.createElement('div'); el.id = 'second'; el.style.width = '300px';
        document.body.appendChild(el);
        const m2 = new window.FakeModel(Object.assign({}, window.model.state));
        const cleanup = window.widgetModule.render({model: m2, el});
        const views = globalThis.__clickdiffViews.length;
        const styles = [...document.querySelectorAll('style')].filter(
            s => (s.sheet ? [...s.sheet.cssRules].map(r => r.cssText).join(' ') : '').includes('meshcat-visibility-checkbox')).length;
        const keys = Object.keys(globalThis).filter(k => k.startsWith('__clickdiff_meshcat_')).length;
        const second = globalThis.__clickdiffViews[1].state.lastId;
        cleanup();
        return [views, styles, keys, second, globalThis.__clickdiffViews.length];""")
    assert n[0] == 2 and n[1] == 1 and n[2] == 1  # two views, one evaluation of meshcat's bundle
    assert n[3] == page.execute_script("return globalThis.__clickdiffViews[0].state.lastId")  # same scene
    assert n[4] == 1  # the cleanup anywidget calls removes the view


def test_static_html_export_renders(tmp_path, browser, widget):
    p = widget.to_html(tmp_path / "scene.html", caption="test export")
    browser.get(p.as_uri())
    t0 = time.time()
    while not browser.execute_script("return window.clickdiffReady === true") and time.time() - t0 < 20:
        time.sleep(0.1)
    time.sleep(0.8)
    from selenium.webdriver.common.by import By

    img = _screenshot(browser.find_element(By.TAG_NAME, "canvas"))
    assert 0.02 < (img.min(-1) < 0.95).mean() < 0.9
