"""The notebook figure check of conftest.py: a figure that prints ``<Figure size ...>`` instead of its picture
fails, a library Figure passes, and a notebook that shows fewer pictures than its header declares fails.

Runs pytest on two small notebooks in a real kernel (about 10 s), the way the README's test command runs ours.
"""
from __future__ import annotations

import os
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
    r = subprocess.run([sys.executable, "-m", "pytest", "--nbval-lax", "--nbval-current-env", "notebooks",
                        "-p", "no:cacheprovider", "-rA"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=300)
    out = r.stdout + r.stderr
    assert "FAILED notebooks/01_bare.py::figures" in out, out
    assert "<Figure size" in out and "figure's text repr" in out
    assert "PASSED notebooks/02_shown.py::figures" in out, out
    assert "FAILED notebooks/03_short.py::figures" in out and "declares 2" in out, out
    assert "PASSED notebooks/04_pyplot.py::figures" in out, out  # MPLBACKEND=Agg did not reach the kernel
    assert "[notebook] 02_shown.py: 1 cells in" in out and "1 image (declared 1)" in out
