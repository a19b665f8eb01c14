"""Collect the jupytext percent notebooks under notebooks/ for nbval, and check that their pictures show.

With ``--nbval`` or ``--nbval-lax`` every ``notebooks/NN_*.py`` file is read through jupytext and run cell by
cell in a real kernel of the current environment, with ``notebooks/`` as the kernel's working directory, the way
a user runs it: ``MPLBACKEND`` is removed from the kernel's environment, so matplotlib uses the kernel's own
inline backend as in JupyterLab. Failures are reported as ``notebooks/NAME.py::Cell N``.

After the last cell one more item, ``notebooks/NAME.py::figures``, checks what a learner sees:

* no cell printed a figure's text repr (``<Figure size ...>``) instead of its picture;
* the notebook produced at least as many ``image/png`` outputs as its header declares,
  ``jupyter: clickdiff: {images: N, images_need_grab: M}`` (the ``M`` pictures that need ``../shared`` or
  ``CLICKDIFF_GRAB_DIR`` are not expected without it).

A line per notebook (start, then cells, seconds and images) goes to the terminal, so a slow machine is never
silent for minutes (under ``pytest -n``, pytest-xdist, each worker writes its lines to stderr, prefixed ``[gwN]``).
With ``CLICKDIFF_NOTEBOOK_IMAGES=DIR`` every picture is also written to ``DIR/NAME_cellN_K.png``, to look at them
without a browser. Relies on nbval 0.11's ``IPyNbFile`` / ``IPyNbCell`` (pinned in pyproject.toml).
Without those flags the notebooks are plain files and nothing here runs.
"""
from __future__ import annotations

import os
import re
import time

import pytest

_NOTEBOOK = re.compile(r"^\d\d_.*\.py$")
_FIGURE_REPR = re.compile(r"<(matplotlib\.figure\.)?Figure size [\d.]+x[\d.]+ with \d+ Axes>")


def pytest_configure(config):
    """A worker of ``pytest -n`` (pytest-xdist) runs beside the others: one torch / OpenMP thread in it and in every
    kernel or process it starts (two threads per process on a busy 2-core machine spin-wait and run 8x slower)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = "1"
        import torch

        torch.set_num_threads(1)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config):
    """``pytest -n auto``: one worker per CPU this process may use, at most 4 (the suite has about 20 heavy files;
    each worker holds a few GB)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(4, n))


def pytest_collect_file(file_path, parent):
    opt = parent.config.option
    if not (getattr(opt, "nbval", False) or getattr(opt, "nbval_lax", False)):
        return None
    if file_path.parent.name != "notebooks" or not _NOTEBOOK.match(file_path.name):
        return None
    return JupytextNotebook.from_parent(parent, path=file_path)


def _say(config, line: str) -> None:
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:  # a worker of pytest -n: its stderr is the controller's (its stdout carries the workers' protocol)
        import sys

        def write():
            print(f"[{worker}] {line}", file=sys.__stderr__, flush=True)
    else:
        tr = config.pluginmanager.get_plugin("terminalreporter")
        if tr is None:
            return

        def write():
            tr.write_line(line)
    capman = config.pluginmanager.get_plugin("capturemanager")
    if capman is None:
        write()
        return
    with capman.global_and_fixture_disabled():  # past pytest's output capture, straight to the terminal
        write()


def expected_images(metadata: dict, have_grab: bool) -> int:
    """The number of ``image/png`` outputs a notebook declares in its header (see the module docstring)."""
    decl = metadata.get("clickdiff", {}) or {}
    n = int(decl.get("images", 0))
    return n if have_grab else n - int(decl.get("images_need_grab", 0))


def count_images(outputs) -> int:
    """``image/png`` outputs in one cell's outputs (nbformat output dicts)."""
    return sum(1 for o in outputs if "image/png" in (o.get("data") or {}))


def figure_reprs(outputs) -> list[str]:
    """Figure text reprs printed where a picture was meant (an output with ``<Figure size ...>`` and no PNG)."""
    found = []
    for o in outputs:
        data = o.get("data") or {}
        text = data.get("text/plain", "") if data else o.get("text", "")
        if "image/png" not in data and _FIGURE_REPR.search(str(text)):
            found.append(_FIGURE_REPR.search(str(text)).group(0))
    return found


def _write_images(folder, stem: str, per_cell: dict) -> None:
    import base64
    from pathlib import Path

    Path(folder).mkdir(parents=True, exist_ok=True)
    for n, outs in per_cell.items():
        pngs = [o["data"]["image/png"] for o in outs if "image/png" in (o.get("data") or {})]
        for k, b64 in enumerate(pngs):
            (Path(folder) / f"{stem}_cell{n}_{k}.png").write_bytes(base64.b64decode(b64))


try:  # nbval and jupytext are test extras; without them the notebooks are simply not collected.
    import jupytext
    import nbformat
    from nbval.plugin import IPyNbCell, IPyNbFile
except ImportError:  # pragma: no cover
    JupytextNotebook = None  # type: ignore[assignment]

    def pytest_collect_file(file_path, parent):  # noqa: F811
        return None

else:

    class JupytextNotebook(IPyNbFile):
        """nbval's notebook file, read from a jupytext percent ``.py`` file instead of ``.ipynb``."""

        def collect(self):
            real_read = nbformat.read

            def read(fp, as_version=4, **kwargs):
                return jupytext.read(str(fp), as_version=as_version)

            nbformat.read = read
            try:
                cells = list(super().collect())
            finally:
                nbformat.read = real_read
            yield from cells
            yield NotebookFigures.from_parent(self, name="figures", cells=cells)

        def setup(self):
            saved = os.environ.pop("MPLBACKEND", None)  # the user's kernel: ipykernel's inline backend
            try:
                super().setup()
            finally:
                if saved is not None:
                    os.environ["MPLBACKEND"] = saved
            self.started = time.perf_counter()
            n = sum(1 for c in self.nb.cells if c.cell_type == "code")
            _say(self.config, f"[notebook] {self.path.name}: running {n} cells ...")

    class NotebookFigures(pytest.Item):
        """The pictures of one notebook: every figure shown as PNG, at least as many as the header declares."""

        def __init__(self, *, cells, **kwargs):
            super().__init__(**kwargs)
            self.cells: list[IPyNbCell] = cells

        def runtest(self):
            from clickdiff_lite.paths import grab_dir

            nb = self.parent
            per_cell = {c.cell_num: c.test_outputs for c in self.cells if c.test_outputs is not None}
            ran = len(per_cell)
            images = sum(count_images(o) for o in per_cell.values())
            have_grab = grab_dir() is not None
            want = expected_images(nb.nb.metadata, have_grab)
            secs = time.perf_counter() - getattr(nb, "started", time.perf_counter())
            _say(self.config, f"[notebook] {nb.path.name}: {ran} cells in {secs:.0f} s, {images} "
                              f"image{'' if images == 1 else 's'} "
                              f"(declared {want}{'' if have_grab else ' without GRAB'})")
            if ran < len(self.cells):
                pytest.skip(f"only {ran} of {len(self.cells)} cells ran (an earlier cell failed or was deselected)")
            out_dir = os.environ.get("CLICKDIFF_NOTEBOOK_IMAGES")
            if out_dir:
                _write_images(out_dir, nb.path.stem, per_cell)
            bad = {n: figure_reprs(o) for n, o in per_cell.items() if figure_reprs(o)}
            assert not bad, ("cells printed a figure's text repr instead of showing it (return a "
                             f"clickdiff_lite.viz.Figure or display() it): {bad}")
            assert images >= want, (f"{nb.path.name} showed {images} images, its header declares {want}: "
                                    "a figure did not render")

        def reportinfo(self):
            return self.path, None, f"{self.path.name}::figures"
