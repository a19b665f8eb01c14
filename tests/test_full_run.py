"""tools/full_run.sh, the paper-size GRAB run, at a tiny size on the CPU (SMOKE=1): the same commands (train the
three modules resumably, export, evaluate), so the script a GPU user launches is the one CI runs. A second run
(EVAL=0: train and export only) trains nothing (it resumes at the last step) and re-exports; an ARCTIC run says what
is missing."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_full_run_smoke(tmp_path, grab_subset):
    env = dict(os.environ, SMOKE="1", OUT=str(tmp_path / "ck"), RUNS=str(tmp_path / "runs"), PY=sys.executable,
               CLICKDIFF_GRAB_DIR=str(grab_subset))
    r = subprocess.run(["bash", "tools/full_run.sh", "grab"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for name in ("semantic_scm", "contact", "contact_none"):
        assert (tmp_path / "ck" / f"{name}.pt").stat().st_size > 10_000
    rep = json.loads((tmp_path / "ck" / "eval_test.json").read_text())
    assert "ClickDiff (SCM, dual)" in rep["methods"] and "penetration_cm" in rep["methods"]["ClickDiff (SCM, dual)"]
    (tmp_path / "ck" / "eval_test.json").unlink()
    again = subprocess.run(["bash", "tools/full_run.sh", "grab"], cwd=ROOT, env=dict(env, EVAL="0"),
                           capture_output=True, text=True, timeout=900)
    assert again.returncode == 0 and again.stdout.count("nothing to train:") == 3, again.stdout[-2000:]
    assert "EVAL=0: not evaluated" in again.stdout and not (tmp_path / "ck" / "eval_test.json").exists()


def test_full_run_arctic_says_what_is_missing(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "CLICKDIFF_ARCTIC_DIR"}
    for where in (None, tmp_path):  # unset, and a folder without raw_seqs/
        if where is not None:
            env["CLICKDIFF_ARCTIC_DIR"] = str(where)
        r = subprocess.run(["bash", "tools/full_run.sh", "arctic"], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and "CLICKDIFF_ARCTIC_DIR" in r.stderr and "raw_seqs" in r.stderr, r.stderr


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_full_run_arctic_smoke(tmp_path):
    """The ARCTIC run on frames written in ARCTIC's raw layout (the fixture of tests/test_arctic.py): the two-handed
    modules train, export, and the Table 2 evaluation runs, all from the script a GPU user launches."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_arctic import _write_contact_fixture

    from clickdiff_lite.hand import load_hand

    root = tmp_path / "arctic"
    _write_contact_fixture(root, load_hand("right"), load_hand("left"))
    env = dict(os.environ, SMOKE="1", OUT=str(tmp_path / "ck"), RUNS=str(tmp_path / "runs"), PY=sys.executable,
               CLICKDIFF_ARCTIC_DIR=str(root), CLICKDIFF_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run(["bash", "tools/full_run.sh", "arctic"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert {p.name for p in (tmp_path / "ck").glob("*.pt")} == {"semantic_scm.pt", "contact.pt"}
    rep = json.loads((tmp_path / "ck" / "eval_test.json").read_text())
    assert "MRRPE" in r.stdout or "mrrpe" in json.dumps(rep).lower()
