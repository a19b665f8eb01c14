"""The notebook figure check of conftest.py: a figure that prints ``<Figure size ...>`` instead of its picture
fails, a library Figure passes, and a notebook that shows fewer pictures than its header declares fails.

Runs pytest on four small notebooks in real kernels (about 15 s), the way the README's test command runs ours: in
two pytest-xdist workers (``-n 2 --dist loadfile``), each notebook whole in one worker, with one torch thread.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("nbval")
pytest.importorskip("jupytext")

ROOT = Path(__file__).resolve().parents[1]

HEADER = """# ---
# jupyter:
#   jupytext:
#     notebook_metadata_filter: clickdiff
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   clickdiff:
#     images: {images}
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---
"""


def _notebook(path: Path, images: int, body: str) -> None:
    path.write_text(HEADER.format(images=images) + body)


def test_bare_figures_and_missing_pictures_fail(tmp_path):
    (tmp_path / "notebooks").mkdir()
    shutil.copy(ROOT / "conftest.py", tmp_path / "conftest.py")
    # a bare matplotlib Figure (the bug the check is for): prints its repr, no PNG (no pyplot imported)
    _notebook(tmp_path / "notebooks" / "01_bare.py", 1,
              "\n# %%\nfrom matplotlib.figure import Figure\nfig = Figure()\nfig.subplots().plot([0, 1])\nfig\n")
    # the library's Figure: shown as PNG
    _notebook(tmp_path / "notebooks" / "02_shown.py", 1,
              "\n# %%\nfrom clickdiff_lite.viz import Figure\nfig = Figure()\nfig.subplots().plot([0, 1])\nfig\n")
    # declares two pictures, shows one
    _notebook(tmp_path / "notebooks" / "03_short.py", 2,
              "\n# %%\nfrom clickdiff_lite.viz import Figure\nfig = Figure()\nfig.subplots().plot([0, 1])\nfig\n")
    # pyplot: shown only by the kernel's inline backend, i.e. when MPLBACKEND is not forced to Agg
    _notebook(tmp_path / "notebooks" / "04_pyplot.py", 1, "\n# %%\nimport matplotlib.pyplot as plt\nplt.plot([0, 1]);\n")
    env = dict(os.environ, MPLBACKEND="Agg")  # the check must see the user's backend even when this is set
    # the pyplot notebook also checks what its kernel was given: one thread (conftest.py, under pytest -n)
    with open(tmp_path / "notebooks" / "04_pyplot.py", "a") as f:
        f.write("\n# %%\nimport os\nimport torch\nassert os.environ['OMP_NUM_THREADS'] == '1'\n"
                "assert torch.get_num_threads() == 1, torch.get_num_threads()\n")
    for k in [k for k in env if k.startswith("PYTEST_XDIST_") or k == "OMP_NUM_THREADS"]:
        env.pop(k)  # as a user's shell has it, also when this test runs in a worker itself
    r = subprocess.run([sys.executable, "-m", "pytest", "--nbval-lax", "--nbval-current-env", "-n", "2", "--dist",
                        "loadfile", "notebooks", "-p", "no:cacheprovider", "-rA"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    out = r.stdout + r.stderr
    assert "FAILED notebooks/01_bare.py::figures" in out, out
    assert "<Figure size" in out and "figure's text repr" in out
    assert "PASSED notebooks/02_shown.py::figures" in out, out
    assert "FAILED notebooks/03_short.py::figures" in out and "declares 2" in out, out
    assert "PASSED notebooks/04_pyplot.py::figures" in out, out  # MPLBACKEND=Agg did not reach the kernel
    assert "PASSED notebooks/04_pyplot.py::Cell 1" in out, out  # the kernel had one thread
    assert re.search(r"\[gw[01]\] \[notebook\] 02_shown.py: 1 cells in .*1 image \(declared 1\)", out), out


def test_notebook_setup_takes_its_threads_from_omp_num_threads(monkeypatch):
    """The training notebooks' preamble (clickdiff_lite.notebook) uses $OMP_NUM_THREADS when set (what conftest.py
    gives every kernel under pytest -n), else its own default; and picks the preset's sizes."""
    import torch

    from clickdiff_lite.notebook import notebook_setup

    sizes = {"quick": {"n": 1}, "paper": {"n": 2}}
    before = torch.get_num_threads()
    try:
        monkeypatch.setenv("OMP_NUM_THREADS", "1")
        monkeypatch.setenv("CLICKDIFF_PRESET", "paper")
        preset, size, source = notebook_setup(sizes, threads=2)
        assert (preset, size, torch.get_num_threads()) == ("paper", {"n": 2}, 1) and source is not None
        monkeypatch.delenv("OMP_NUM_THREADS")
        monkeypatch.setenv("CLICKDIFF_PRESET", "quick")
        assert notebook_setup(sizes, threads=2)[:2] == ("quick", {"n": 1})
        assert torch.get_num_threads() == min(2, os.cpu_count() or 1)
    finally:
        torch.set_num_threads(before)
