"""A stand-alone page that runs the click widget's front end without Jupyter, and a headless Chromium for it.

Used by the browser tests (``tests/test_widget_browser.py``) and by ``tools/widget_screenshot.py``. The page
imports the widget's ES module (:func:`clickdiff_lite.viz.widget.esm_source`) and renders it with a small fake
of anywidget's model (``get`` / ``set`` / ``save_changes`` / ``on`` / ``off``), fed with the widget's synced
state; command bytes arrive as ``DataView`` objects, as ipywidgets delivers binary buffers. Everything is
served from a local folder by a localhost HTTP server; nothing is fetched from the network.
"""
from __future__ import annotations

import base64
import contextlib
import functools
import http.server
import json
import shutil
import tempfile
import threading
from pathlib import Path

_PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>clickdiff widget test page</title>
<style>body {{ margin: 0; background: #fff; font-family: sans-serif; }} #root {{ width: {width}px; }}</style>
</head><body>
<div id="root"></div>
<script id="state" type="application/json">{state}</script>
<script type="module">
import widget from "./widget.js";
const raw = JSON.parse(document.getElementById("state").textContent);
function dataView(b64) {{
  const s = atob(b64), u = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
  return new DataView(u.buffer);
}}
if (raw._scene && raw._scene.cmds) raw._scene.cmds = raw._scene.cmds.map(dataView);
class FakeModel {{
  constructor(state) {{ this.state = state; this.handlers = {{}}; this.sets = []; this.saves = 0; }}
  get(k) {{ return this.state[k]; }}
  set(k, v) {{
    this.state[k] = v;
    this.sets.push([k, JSON.parse(JSON.stringify(v))]);
    (this.handlers["change:" + k] || []).forEach((f) => f());
  }}
  save_changes() {{ this.saves += 1; }}
  on(e, f) {{ (this.handlers[e] = this.handlers[e] || []).push(f); }}
  off(e, f) {{ this.handlers[e] = (this.handlers[e] || []).filter((g) => g !== f); }}
}}
window.model = new FakeModel(raw);
window.widgetModule = widget;
window.FakeModel = FakeModel;
try {{
  window.cleanup = widget.render({{ model: window.model, el: document.getElementById("root") }});
  window.clickdiffReady = true;
}} catch (err) {{
  window.clickdiffError = String(err && err.stack || err);
}}
</script>
</body></html>
"""


def widget_state(view) -> dict:
    """The synced state of a :class:`~clickdiff_lite.viz.widget.MeshcatView` as JSON (bytes as base64)."""
    sc = dict(view._scene)
    if sc:
        sc["cmds"] = [base64.b64encode(bytes(b)).decode("ascii") for b in sc["cmds"]]
    return {"_scene": sc, "pick_path": view.pick_path, "height": view.height,
            "show_controls": bool(getattr(view, "show_controls", False)), "last_click": {}}


def write_page(folder, view, width: int = 640) -> Path:
    """Write ``index.html`` and ``widget.js`` (the widget's ESM) for ``view`` into ``folder``."""
    from .widget import esm_source

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "widget.js").write_text(esm_source(), encoding="utf-8")
    state = json.dumps(widget_state(view)).replace("</", "<\\/")
    (folder / "index.html").write_text(_PAGE.format(state=state, width=int(width)), encoding="utf-8")
    return folder / "index.html"


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep test output clean
        pass


@contextlib.contextmanager
def serve(folder):
    """Serve ``folder`` on 127.0.0.1 (a free port) in a thread; yields the base URL; stops on exit."""
    handler = functools.partial(_Quiet, directory=str(folder))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    t = threading.Thread(target=httpd.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()
        t.join(5)


CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"


def chromium_missing() -> str | None:
    """Why headless Chromium cannot run here (None when it can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install selenium, in the [test] extra)"
    for exe, pkg in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not (Path(exe).exists() or shutil.which(Path(exe).name)):
            return f"{exe} not found (Debian: apt-get install {pkg})"
    return None


@contextlib.contextmanager
def headless_chromium(width: int = 900, height: int = 700):
    """A selenium Chrome driver on Debian's chromium: headless, WebGL on SwiftShader, no network services,
    a fresh profile folder (removed afterwards)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="clickdiff-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
              "--enable-unsafe-swiftshader", "--disable-background-networking", "--no-first-run",
              "--disable-component-update", "--disable-sync", "--disable-default-apps",
              "--disable-extensions", "--hide-scrollbars", f"--user-data-dir={profile}",
              f"--window-size={width},{height}"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    exe = CHROMEDRIVER if Path(CHROMEDRIVER).exists() else shutil.which("chromedriver")
    driver = webdriver.Chrome(service=Service(exe), options=opts)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)
