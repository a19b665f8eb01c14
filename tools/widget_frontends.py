"""Check the click widget in real Jupyter front ends (JupyterLab 4, Notebook 7) and take the README screenshot.

Not part of the tests or CI (it needs a Jupyter server, which is not a runtime dependency). Recipe::

    python3 -m venv /tmp/jlab && /tmp/jlab/bin/pip install "jupyterlab>=4,<5" "notebook>=7,<8" \\
        anywidget==<the kernel's version> ipywidgets==<the kernel's version>
    .venv/bin/python tools/widget_frontends.py --jupyter /tmp/jlab/bin/jupyter --screenshot /tmp/click_widget.png

An existing screenshot file is never replaced unless ``--overwrite`` is given (so the README's
``docs/img/click_widget.png`` changes only on purpose: ``--screenshot docs/img/click_widget.png --overwrite``).

For each front end it starts a server (localhost, a token, a temp notebook folder, the kernel = this Python),
opens a notebook that shows a ClickWidget (three programmatic clicks: the demo's tripod on the mug) in headless
Chromium, runs it, then: clicks the object in the viewer (a real pointer event) and waits for the status line to
report the click (front end -> Python -> front end), presses Undo (back to the three clicks), presses Generate and
waits for the grasps, presses "next grasp" / "previous grasp", and saves a screenshot of the whole widget.
Generate runs the bundled ClickDiff checkpoint (``clickdiff_lite.pipeline.widget_generate_fn``); without one it falls
back to the labelled placeholder, and ``--screenshot`` then refuses to write the README picture (it must show a real
grasp).
Prints one line per check; exits non-zero on a failure.
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CELL = r'''
import torch
torch.set_num_threads(1)
from clickdiff_lite.demo import default_clicks
from clickdiff_lite.errors import CheckpointError
from clickdiff_lite.objects import load_object
from clickdiff_lite.pipeline import widget_generate_fn
from clickdiff_lite.viz.widget import ClickWidget, placeholder_generate_fn
mesh = load_object("mug")
try:
    gen = widget_generate_fn()
except CheckpointError as e:
    print("no trained checkpoint, Generate uses the PLACEHOLDER:", e)
    gen = placeholder_generate_fn()
w = ClickWidget(mesh, generate_fn=gen, height=420, n_samples=3, seed=SEED)
for p, finger, _ in default_clicks(w.obj_points):
    w.click(p, finger, radius=0.012)
w
'''


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_notebook(folder: Path, seed: int = 0) -> Path:
    nb = {"cells": [{"cell_type": "code", "metadata": {}, "source": CELL.strip().replace("SEED", str(int(seed))),
                     "outputs": [],
                     "execution_count": None}],
          "metadata": {"kernelspec": {"name": "clickdiff-check", "display_name": "clickdiff (check)",
                                      "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}
    p = folder / "check.ipynb"
    p.write_text(json.dumps(nb), encoding="utf-8")
    return p


def kernelspec(share: Path) -> None:
    k = share / "kernels" / "clickdiff-check"
    k.mkdir(parents=True, exist_ok=True)
    (k / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "clickdiff (check)", "language": "python",
        "env": {"PYTHONPATH": str(REPO)}}), encoding="utf-8")


def wait(cond, timeout, what):
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            v = cond()
        except Exception:  # noqa: BLE001
            v = None
        if v:
            return v
        time.sleep(0.25)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


def check(frontend: str, jupyter: str, screenshot: Path | None, seed: int = 0) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    from clickdiff_lite.viz.testpage import headless_chromium

    work = Path(tempfile.mkdtemp(prefix=f"clickdiff-{frontend}-"))
    share = work / "share"
    kernelspec(share)
    write_notebook(work, seed)
    port, token = free_port(), secrets.token_hex(16)
    env = dict(os.environ, JUPYTER_PATH=str(share), JUPYTER_CONFIG_DIR=str(work / "config"),
               JUPYTER_RUNTIME_DIR=str(work / "runtime"), JUPYTER_DATA_DIR=str(work / "data"))
    app = "lab" if frontend == "lab" else "notebook"
    server = subprocess.Popen(
        [jupyter, app, "--no-browser", f"--port={port}", "--ip=127.0.0.1", f"--IdentityProvider.token={token}",
         f"--ServerApp.root_dir={work}"] + (["--allow-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else []),
        env=env, stdout=open(work / "server.log", "wb"), stderr=subprocess.STDOUT)
    try:
        base = f"http://127.0.0.1:{port}"
        wait(lambda: socket.create_connection(("127.0.0.1", port), 1), 60, "the Jupyter server")
        path = "lab/tree/check.ipynb" if frontend == "lab" else "notebooks/check.ipynb"
        with headless_chromium(1280, 1100) as d:
            d.get(f"{base}/{path}?token={token}")
            wait(lambda: d.find_elements(By.CSS_SELECTOR, ".jp-Notebook .jp-Cell"), 90, "the notebook")
            wait(lambda: "Idle" in d.page_source or d.find_elements(By.CSS_SELECTOR, ".jp-Notebook-ExecutionIndicator"),
                 60, "the kernel")
            time.sleep(3)
            menu = wait(lambda: [e for e in d.find_elements(By.CSS_SELECTOR, ".lm-MenuBar-itemLabel")
                                 if e.text == "Run"], 30, "the Run menu")[0]
            menu.click()
            item = wait(lambda: [e for e in d.find_elements(By.CSS_SELECTOR, ".lm-Menu-itemLabel")
                                 if e.text == "Run All Cells"], 10, "Run All Cells")[0]
            item.click()
            canvas = wait(lambda: d.find_elements(By.CSS_SELECTOR, ".clickdiff-view canvas"), 120,
                          "the widget's viewer canvas")[0]
            status = lambda: d.find_element(By.CSS_SELECTOR, ".clickdiff-status").text  # noqa: E731
            wait(lambda: "3 clicks" in status(), 60, "the programmatic clicks in the status line")
            print(f"[{frontend}] widget rendered; status: {status()}")
            time.sleep(2)
            ActionChains(d).move_to_element_with_offset(canvas, 0, 0).click().perform()
            wait(lambda: "thumb click" in status() and "4 clicks" in status(), 30,
                 "the browser click to reach Python and come back")
            print(f"[{frontend}] real click on the viewer -> Python -> status: {status()}")
            buttons = {b.text.strip(): b for b in d.find_elements(By.CSS_SELECTOR, ".widget-button")}
            press = lambda el: d.execute_script("arguments[0].click()", el)  # noqa: E731  (toasts may cover it)
            press(buttons["Undo"])
            wait(lambda: "undone" in status() and "3 clicks" in status(), 30, "Undo")
            print(f"[{frontend}] Undo -> status: {status()}")
            press(buttons["Generate"])
            wait(lambda: "grasps generated" in status() or "No model" in status() or "failed" in status(), 300,
                 "Generate")
            print(f"[{frontend}] Generate -> status: {status()}")
            real = "grasps generated" in status() and "ClickDiff" in status()
            if screenshot is not None and not real:
                raise RuntimeError("the README screenshot must show a grasp generated by a trained ClickDiff, but "
                                   f"the status says: {status()!r} (train it: bash tools/train_bundled.sh synthetic)")
            if "grasps generated" in status():
                nxt = [b for b in d.find_elements(By.CSS_SELECTOR, ".widget-button")
                       if "chevron-right" in (b.get_attribute("innerHTML") or "")][0]
                press(nxt)
                wait(lambda: "Grasp 2 / 3" in status(), 30, "next grasp")
                print(f"[{frontend}] next grasp -> status: {status()}")
                press([b for b in d.find_elements(By.CSS_SELECTOR, ".widget-button")
                       if "chevron-left" in (b.get_attribute("innerHTML") or "")][0])
                wait(lambda: "Grasp 1 / 3" in status(), 30, "previous grasp")
            time.sleep(2.5)
            if screenshot is not None:
                box = d.find_element(By.CSS_SELECTOR, ".clickdiff-view").find_element(
                    By.XPATH, "ancestor::div[contains(@class, 'widget-vbox')][1]")
                d.execute_script("arguments[0].scrollIntoView()", box)
                time.sleep(1.0)
                from clickdiff_lite._io import atomic_write_bytes

                atomic_write_bytes(screenshot, box.screenshot_as_png)
                print(f"[{frontend}] screenshot: {screenshot}")
            errors = [e["message"] for e in d.get_log("browser") if e["level"] == "SEVERE"
                      and "favicon" not in e["message"]]
            if errors:
                print(f"[{frontend}] browser console errors:\n  " + "\n  ".join(errors[:10]))
        print(f"[{frontend}] OK")
    except Exception:
        log = (work / "server.log").read_text(errors="replace").splitlines()[-15:]
        print(f"[{frontend}] server log (last lines):\n  " + "\n  ".join(log))
        raise
    finally:
        server.terminate()
        try:
            server.wait(15)
        except subprocess.TimeoutExpired:
            server.kill()
        shutil.rmtree(work, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jupyter", default=shutil.which("jupyter") or "jupyter",
                    help="the jupyter executable of an environment with jupyterlab + notebook + anywidget")
    ap.add_argument("--frontends", default="lab,notebook", help="comma list: lab, notebook")
    ap.add_argument("--screenshot", type=Path, default=None, help="PNG of the widget (taken in JupyterLab)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --screenshot file")
    ap.add_argument("--seed", type=int, default=0, help="the widget's generation seed (default 0)")
    a = ap.parse_args()
    if a.screenshot is not None and a.screenshot.exists() and not a.overwrite:
        ap.error(f"--screenshot {a.screenshot} exists; pass --overwrite to replace it, or name a new file")
    failed = False
    for fe in a.frontends.split(","):
        try:
            check(fe, a.jupyter, a.screenshot if fe == "lab" else None, a.seed)
        except Exception as e:  # noqa: BLE001
            failed = True
            print(f"[{fe}] FAILED: {type(e).__name__}: {e}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
