"""The README's Python example runs as printed and writes the picture it promises."""
from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _example() -> str:
    text = README.read_text()
    part = text.split("## Ten lines of Python", 1)[1]
    m = re.search(r"```python\n(.*?)```", part, re.S)
    assert m, "README: no python block under 'Ten lines of Python'"
    return m.group(1)


def test_the_readme_example_is_about_ten_lines():
    code = [ln for ln in _example().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert len(code) <= 14  # ten statements, a few of them wrapped


def test_the_readme_example_runs_and_draws_the_grasp(tmp_path, monkeypatch):
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    if not (bundled_checkpoint_dir("synthetic") / "contact.pt").is_file():
        pytest.skip("the bundled checkpoint is absent")
    monkeypatch.chdir(tmp_path)
    script = tmp_path / "example.py"
    script.write_text(_example())
    ns = runpy.run_path(str(script))
    g = ns["grasps"]
    assert tuple(g.mano.shape) == (4, 61) and tuple(g.vertices.shape) == (4, 778, 3)
    assert g.scm[:, 0].sum() > 0 and g.scm[:, 1].sum() > 0  # thumb and index were clicked
    png = tmp_path / "grasp.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 20000
