"""Trustworthy files and inputs, row by row of the robustness sweep (issue 10's table).

Each case asserts the exact outcome: the error type and that its message names the bad value and the fix, or the
repaired state, and that no file outside the intended folder changed.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from _net import listening_addresses
from clickdiff_lite.cli import main as cli_main
from clickdiff_lite.errors import CacheError, CheckpointError, InputError
from clickdiff_lite.manifest import MANIFEST_NAME, read_manifest, sha256_file, verify_manifest
from clickdiff_lite.models.dual import ClickDiff
from clickdiff_lite.pipeline import bundled_checkpoint_dir, build_module, export_checkpoint
from clickdiff_lite.models.semantic_module import SemanticModule
from clickdiff_lite.objects import check_object_size, load_object, sample_points
from clickdiff_lite.train import (CKPT_FORMAT, RunLock, TensorBatchSource, TrainConfig, load_checkpoint,
                                  save_checkpoint, train)


REPO = Path(__file__).resolve().parents[1]
BUNDLE = REPO / "data_samples" / "synthetic" / "grasps.npz"


def _digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` (relative path -> digest)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- row 2: make-data never replaces data
@pytest.fixture()
def fake_bundled(tmp_path, monkeypatch):
    """A copy of the bundled data folder, made the 'bundled' one through CLICKDIFF_DATA_SAMPLES."""
    if not BUNDLE.is_file():
        pytest.skip("the bundled grasps.npz is absent")
    root = tmp_path / "data_samples"
    (root / "synthetic").mkdir(parents=True)
    shutil.copy(BUNDLE, root / "synthetic" / "grasps.npz")
    (root / "README.md").write_text("datasheet\n")
    monkeypatch.setenv("CLICKDIFF_DATA_SAMPLES", str(root))
    monkeypatch.chdir(tmp_path)
    return root


SMALL = ["--per-train-object", "1", "--per-test-object", "1", "--objects-train", "sphere_small",
         "--objects-test", "box_small", "--workers", "1"]


@pytest.mark.parametrize("argv", [
    ["make-data", *SMALL, "--out", "data_samples/synthetic"],       # the bundled folder named explicitly
    ["make-data", "--datasheet-only", "--out", "data_samples/synthetic"],
], ids=["out-bundled", "datasheet-bundled"])
def test_row2_make_data_refuses_the_bundled_folder_without_force(fake_bundled, capsys, argv):
    real_before = _digests(BUNDLE.parent)
    before = _digests(fake_bundled)
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--force" in err and "bundled dataset" in err and "3415 grasps" in err
    assert _digests(fake_bundled) == before and _digests(BUNDLE.parent) == real_before


def test_row2_make_data_writes_elsewhere_by_default(fake_bundled, monkeypatch, capsys):
    import clickdiff_lite.data.bundle as bundle

    calls = []

    def fake_make_bundle(spec, out, workers=1):  # the synthesis itself is tested in test_synthetic.py
        calls.append(Path(out))
        Path(out).mkdir(parents=True, exist_ok=True)
        shutil.copy(BUNDLE, Path(out) / "grasps.npz")
        return Path(out) / "grasps.npz"

    monkeypatch.setattr(bundle, "make_bundle", fake_make_bundle)
    monkeypatch.setattr("clickdiff_lite.viz.datasheet.write_datasheet", lambda p: Path(p).parent / "README.md")
    before = _digests(fake_bundled)
    assert cli_main(["make-data", *SMALL]) == 0
    assert calls == [Path("runs/synthetic_data")]  # ./runs/synthetic_data, not data_samples/synthetic
    assert _digests(fake_bundled) == before
    assert "runs/synthetic_data/grasps.npz" in capsys.readouterr().out


def test_row2_make_data_refuses_to_replace_another_dataset(fake_bundled, capsys):
    out = fake_bundled.parent / "mine"
    out.mkdir()
    shutil.copy(BUNDLE, out / "grasps.npz")  # a dataset of another spec (the bundle's)
    before = _digests(out)
    assert cli_main(["make-data", *SMALL, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds another dataset" in err and "3415 grasps" in err and "--force" in err and str(out) in err
    assert _digests(out) == before
    (fake_bundled.parent / "afile").write_text("x")
    with pytest.raises(SystemExit) as e:  # refused at parse time
        cli_main(["make-data", *SMALL, "--out", str(fake_bundled.parent / "afile")])
    assert e.value.code == 2 and "is a file" in capsys.readouterr().err
    assert (fake_bundled.parent / "afile").read_text() == "x"


def test_row2_datasheet_names_the_file_it_describes(tmp_path):
    from clickdiff_lite.data.datasheet import render_markdown, datasheet_stats

    if not BUNDLE.is_file():
        pytest.skip("the bundled grasps.npz is absent")
    p = tmp_path / "synthetic" / "grasps.npz"
    p.parent.mkdir()
    shutil.copy(BUNDLE, p)
    st = datasheet_stats(p)
    text = render_markdown(st, None)
    assert hashlib.sha256(p.read_bytes()).hexdigest() in text and f"{p.stat().st_size:,} bytes" in text
    assert not st["command"].endswith("--force")  # only the bundled file is remade with --force


def test_row2_damaged_make_data_part_is_made_again(tmp_path, monkeypatch, caplog):
    import clickdiff_lite.data.bundle as bundle

    part = tmp_path / "sphere_small.npz"
    part.write_bytes(b"PK\x03\x04 not a whole npz")
    made = []

    class Res:
        def __init__(self):
            self.params = np.zeros((1, 61), np.float32)
            for k in ("chosen", "touching", "scm_touching"):
                setattr(self, k, np.ones((1, 5), bool))
            self.finger_distance_mm = np.zeros((1, 5), np.float32)
            self.penetration_mm = self.self_overlap_mm = np.zeros(1, np.float32)
            self.attempt = np.zeros(1, np.int64)
            self.report = type("R", (), {"as_dict": lambda s: {"object": "sphere_small"}, "attempted": 1})()

        def __len__(self):
            return 1

    monkeypatch.setattr(bundle, "synthesize_grasps", lambda *a, **k: made.append(a) or Res())
    with caplog.at_level(logging.WARNING):
        out = bundle._make_part(("sphere_small", 1, bundle.BundleSpec(), part))
    assert out == part and len(made) == 1 and bundle._part_ok(part)
    assert sum(str(part) in r.getMessage() for r in caplog.records) == 1  # one warning naming the file
    assert bundle._make_part(("sphere_small", 1, bundle.BundleSpec(), part)) == part and len(made) == 1  # reused


# ------------------------------------------------------------------ row 3: a damaged stand-in hand is rebuilt
def test_row3_truncated_standin_pickle_is_rebuilt_with_one_warning(tmp_path, monkeypatch, caplog):
    import torch

    from clickdiff_lite.hand import load_hand
    from clickdiff_lite.hand.standin import standin_dir

    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))
    rest = load_hand().rest_vertices
    pkl = standin_dir() / "MANO_RIGHT.pkl"
    good = pkl.read_bytes()
    for damage in (good[:1000], good[:-10] + b"0123456789"):  # truncated; same length, other bytes
        pkl.write_bytes(damage)
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            hand = load_hand()
        warns = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warns) == 1 and str(pkl) in warns[0] and "SHA-256" in warns[0] and "rebuilding" in warns[0]
        assert pkl.read_bytes() == good  # rebuilt exactly
        assert np.allclose(hand.rest_vertices, rest)
        assert tuple(hand(torch.zeros(1, 61)).vertices.shape) == (1, 778, 3)


# ------------------------------------------------------------------------- row 4: an unusable cache folder
def test_row4_read_only_cache_folder_is_a_clear_error(tmp_path, monkeypatch, capsys):
    import clickdiff_lite._io as io_mod

    ro = tmp_path / "ro"
    ro.mkdir()
    real = tempfile.mkstemp

    def refuse(*a, dir=None, **k):  # what the OS says for a read-only folder (root ignores permission bits)
        if dir is not None and Path(dir) == ro:
            raise PermissionError(13, "Permission denied")
        return real(*a, dir=dir, **k)

    monkeypatch.setattr(io_mod.tempfile, "mkstemp", refuse)
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(ro))
    with pytest.raises(CacheError, match=r"CLICKDIFF_CACHE_DIR=.*ro is not writable \(Permission denied\).*export "
                                         r"CLICKDIFF_CACHE_DIR="):
        io_mod.cache_dir()
    assert cli_main(["sample", "--object", "mug", "--click", "0:thumb", "--n", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "CLICKDIFF_CACHE_DIR" in err and "not writable" in err
    assert list(ro.iterdir()) == []


def test_row4_cache_path_that_is_a_file(tmp_path, monkeypatch):
    from clickdiff_lite._io import cache_dir

    f = tmp_path / "cachefile"
    f.write_text("x")
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(f))
    with pytest.raises(CacheError, match=r"CLICKDIFF_CACHE_DIR=.*cachefile is a file, not a folder"):
        cache_dir()
    assert f.read_text() == "x"


# ----------------------------------------------------------------------------------- row 5: units are checked
@pytest.fixture(scope="module")
def box_cm():
    return trimesh.creation.box(extents=(0.04, 0.03, 0.02))  # a 4 cm box, metres


@pytest.mark.parametrize("scale, unit", [(1000.0, "millimetres"), (100.0, "centimetres")])
def test_row5_mesh_files_not_in_metres_are_refused(tmp_path, box_cm, scale, unit):
    p = tmp_path / "box.ply"
    box_cm.copy().apply_scale(scale).export(p)
    with pytest.raises(InputError, match=rf"mesh file .*box.ply is [\d.]+ units across.*in {unit} \(divide by "
                                         rf"{int(scale)}.*check_size=False"):
        load_object(p)
    m = load_object(p, check_size=False)  # the explicit override
    assert m.extents.max() == pytest.approx(0.04 * scale)


def test_row5_sample_command_refuses_a_mesh_in_mm(tmp_path, box_cm, capsys):
    p = tmp_path / "box_mm.ply"
    box_cm.copy().apply_scale(1000.0).export(p)
    assert cli_main(["sample", "--object", str(p), "--click", "0:thumb", "--n", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "box_mm.ply" in err and "divide by 1000" in err and "--any-size" in err
    assert not (tmp_path / "o").exists()


def test_row5_generate_refuses_points_not_in_metres():
    from clickdiff_lite import ClickDiff
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    if not (bundled_checkpoint_dir("synthetic") / "contact.pt").is_file():
        pytest.skip("the bundled checkpoint is absent")
    model = ClickDiff.from_pretrained()
    pts, _ = sample_points(load_object("mug"), 256, seed=0)
    scm = np.zeros((256, 5), np.float32)
    scm[:10, 0] = 1
    with pytest.raises(InputError, match=r"obj_points is 1[67]\d.\d units across.*millimetres \(divide by 1000"):
        model.generate(pts * 1000, scm, 1)
    with pytest.raises(InputError, match=r"obj_points .*centimetres \(divide by 100"):
        model.generate_from_clicks(pts * 100, [(0, "thumb")], 1)
    g = model.generate(pts, scm, 1, steps=2)  # metres: fine
    assert tuple(g.vertices.shape) == (1, 778, 3)


def test_row5_widget_refuses_a_mesh_in_mm():
    pytest.importorskip("anywidget")
    from clickdiff_lite.viz.widget import ClickWidget

    w = ClickWidget(load_object("mug"), n_points=512)
    before = w.obj_points.copy()
    big = load_object("mug")
    big.apply_scale(1000.0)
    with pytest.raises(InputError, match=r"the mesh \(set_object\) is .* units across.*divide by 1000"):
        w.set_object(big)
    assert np.array_equal(w.obj_points, before)  # all or nothing: the old object stays
    w.set_object(big, check_size=False)  # the explicit override
    assert np.abs(w.obj_points).max() > 10


def test_row5_size_check_bounds():
    assert check_object_size(np.array([[0, 0, 0], [0.1, 0, 0]])) == pytest.approx(0.1)
    with pytest.raises(InputError, match=r"a bead is 0.002 units across .*outside the 0.01 - 1.5 m"):
        check_object_size(np.array([[0, 0, 0], [0.002, 0, 0]]), "a bead")
    assert check_object_size(np.array([[0, 0, 0], [3.0, 0, 0]]), check=False) == pytest.approx(3.0)
    with pytest.raises(InputError, match="not finite"):
        check_object_size(np.array([[0, 0, np.nan], [1, 0, 0]]))


# ====================================================================================================
# rows 1, 6, 9, 10: checkpoints, resumes, run folders, killed writers
# Issue 10, rows 1, 6, 9 and 10: checkpoints that run code, damaged or non-finite checkpoints, resumes with another
# config or into a busy folder, killed writers, ``--steps 0`` and ``eval --json DIR``.
# 
# Self-contained (module-level helpers are prefixed ``_ckpt_``) so it can be merged into tests/test_robustness.py.
# Every case asserts the exact outcome (error type, the file / value the message names, or the repaired state) and
# that no file outside the intended folder changed. Tiny models on random tensors: about 20 s on one core.


torch.set_num_threads(1)
_CKPT_N = 32                       # object points of the tiny semantic module
_CKPT_BUNDLED = [bundled_checkpoint_dir(n) for n in ("synthetic", "grab")]


# ------------------------------------------------------------------------------------------------------ helpers
class _ckpt_Evil:
    """Pickles as a call of ``os.system(command)``: a checkpoint holding it runs the command when unpickled."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


def _ckpt_evil_file(path: Path, sentinel: Path) -> Path:
    """A file that looks like a clickdiff_lite checkpoint but whose pickle runs ``touch sentinel``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": CKPT_FORMAT, "module": "semantic", "payload": _ckpt_Evil(f"touch {sentinel}")}, path)
    return path


def _ckpt_snapshot(*roots: Path, exclude: tuple[Path, ...] = ()) -> dict[str, tuple[int, int]]:
    """``{path: (size, mtime_ns)}`` of every file under ``roots``, except under ``exclude``."""
    out = {}
    for root in roots:
        for p in sorted(Path(root).rglob("*")):
            if p.is_file() and not any(p == e or e in p.parents for e in exclude):
                st = p.stat()
                out[str(p)] = (st.st_size, st.st_mtime_ns)
    return out


def _ckpt_bundled_snapshot() -> dict[str, tuple[int, int]]:
    return _ckpt_snapshot(*[d for d in _CKPT_BUNDLED if d.is_dir()])


def _ckpt_flip(path: Path, n: int = 2000, offset: int | None = None) -> None:
    """Invert ``n`` bytes of ``path`` in place (default: in the middle of the file, i.e. in the tensor data)."""
    b = bytearray(path.read_bytes())
    at = len(b) // 2 if offset is None else offset
    b[at:at + n] = bytes(x ^ 0xFF for x in b[at:at + n])
    path.write_bytes(bytes(b))


def _ckpt_data(s: int = 8, seed: int = 0) -> TensorBatchSource:
    """Random batches for a semantic module (obj_points (s, N, 3) m, heatmap / binary (s, N), scm (s, N, 5))."""
    g = torch.Generator().manual_seed(seed)
    return TensorBatchSource({
        "obj_points": 0.03 * torch.randn(s, _CKPT_N, 3, generator=g),
        "contact_heatmap": torch.rand(s, _CKPT_N, generator=g),
        "binary": (torch.rand(s, _CKPT_N, generator=g) > 0.5).float(),
        "scm": (torch.rand(s, _CKPT_N, 5, generator=g) > 0.8).float(),
    })


def _ckpt_cfg(out: Path, **kw) -> TrainConfig:
    base = dict(module="semantic", condition="scm", n_points=_CKPT_N, batch_size=4, steps=2, warmup_steps=0,
                timesteps=20, log_every=1, ckpt_every=1, device="cpu", out_dir=str(out))
    return TrainConfig.preset("quick", **{**base, **kw})


def _ckpt_train(cfg: TrainConfig, data=None, **kw):
    return train(cfg, build_module(cfg), data if data is not None else _ckpt_data(), progress=False, **kw)


def _ckpt_cli(argv, capsys) -> tuple[int, str, str]:
    """Run ``clickdiff-lite ARGV``; exit code (an argparse error's SystemExit counts), stdout, stderr."""
    try:
        rc = cli_main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _ckpt_dead_pid() -> int:
    """The pid of a process that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# ------------------------------------------------------------------------------- row 1: a pickle that runs code
@pytest.mark.parametrize("entry", ["load_checkpoint", "from_pretrained", "demo_cli", "train_resume"])
def test_row1_code_running_pickle_is_refused(entry, tmp_path, capsys):
    sentinel = tmp_path / "SENTINEL"
    folder = tmp_path / "ckpt"
    bad = _ckpt_evil_file(folder / ("last.pt" if entry == "train_resume" else "contact.pt"), sentinel)
    if entry == "from_pretrained" or entry == "demo_cli":
        _ckpt_evil_file(folder / "semantic_scm.pt", sentinel)
    before, bundled = _ckpt_snapshot(tmp_path), _ckpt_bundled_snapshot()
    if entry == "load_checkpoint":
        with pytest.raises(CheckpointError) as e:
            load_checkpoint(bad)
        msg = str(e.value)
    elif entry == "from_pretrained":
        with pytest.raises(CheckpointError) as e:
            ClickDiff.from_pretrained(folder)
        msg = str(e.value)
    elif entry == "train_resume":
        with pytest.raises(CheckpointError) as e:
            _ckpt_train(_ckpt_cfg(folder))
        msg = str(e.value)
    else:
        rc, out, msg = _ckpt_cli(["demo", "--checkpoint", folder, "--out", tmp_path / "demo_out"], capsys)
        assert rc == 2 and msg.startswith("error: ") and "Traceback" not in msg
    assert str(bad) in msg and "not a plain-tensor checkpoint" in msg and "system" in msg
    assert not sentinel.exists(), f"the pickle's code ran through {entry}"
    assert _ckpt_snapshot(tmp_path) == before and _ckpt_bundled_snapshot() == bundled
    assert not (folder / ".lock").exists() and not (tmp_path / "demo_out").exists()
    if entry == "load_checkpoint":  # control: the file really is an exploit when loaded the old way
        torch.load(bad, weights_only=False)
        assert sentinel.exists()


# --------------------------------------------------------------------- row 6: damaged and non-finite checkpoints
def _ckpt_copy_bundled(tmp_path: Path, manifest: bool) -> Path:
    src = bundled_checkpoint_dir("synthetic")
    if not (src / "contact.pt").is_file():
        pytest.skip(f"no bundled checkpoint at {src}")
    dst = tmp_path / "ckpt"
    dst.mkdir()
    for name in ("semantic_scm.pt", "contact.pt") + ((MANIFEST_NAME,) if manifest else ()):
        shutil.copy2(src / name, dst / name)
    return dst


@pytest.mark.parametrize("case", ["flipped_with_manifest", "flipped_without_manifest", "nan_model", "inf_ema"])
def test_row6_damaged_or_non_finite_checkpoint_is_refused(case, tmp_path):
    bundled = _ckpt_bundled_snapshot()
    if case.startswith("flipped"):
        folder = _ckpt_copy_bundled(tmp_path, manifest=case == "flipped_with_manifest")
        bad = folder / "contact.pt"
        _ckpt_flip(bad)
        before = _ckpt_snapshot(tmp_path)
        with pytest.raises(CheckpointError) as e:
            ClickDiff.from_pretrained(folder)
        msg = str(e.value)
        assert str(bad) in msg
        if case == "flipped_with_manifest":
            want = read_manifest(bundled_checkpoint_dir("synthetic"))["contact.pt"]["sha256"]
            assert want in msg and sha256_file(bad) in msg and "restore" in msg and "re-export" in msg
        else:
            assert "CRC-32" in msg and "archive/data/" in msg
        with pytest.raises(CheckpointError, match="contact.pt"):
            load_checkpoint(bad)
    elif case == "nan_model":
        src = bundled_checkpoint_dir("synthetic") / "semantic_scm.pt"
        if not src.is_file():
            pytest.skip(f"no bundled checkpoint at {src}")
        state = torch.load(src, weights_only=True)
        key = next(k for k, v in state["model"].items() if v.is_floating_point())
        state["model"][key][0] = float("nan")
        bad = tmp_path / "ckpt" / "semantic_scm.pt"
        bad.parent.mkdir()
        torch.save(state, bad)
        before = _ckpt_snapshot(tmp_path)
        with pytest.raises(CheckpointError) as e:
            SemanticModule.from_checkpoint(bad)
        msg = str(e.value)
        assert str(bad) in msg and f"model[{key!r}]" in msg and "NaN" in msg
    else:
        model = build_module(_ckpt_cfg(tmp_path / "unused"))
        from clickdiff_lite.train import EMA

        ema = EMA(model, 0.9)
        key = next(k for k, v in ema.shadow.items() if v.is_floating_point())
        ema.shadow[key].view(-1)[0] = float("inf")
        bad = save_checkpoint(tmp_path / "run" / "last.pt", model, _ckpt_cfg(tmp_path / "run"), ema=ema, step=1)
        before = _ckpt_snapshot(tmp_path)
        with pytest.raises(CheckpointError) as e:
            load_checkpoint(bad)
        msg = str(e.value)
        assert str(bad) in msg and f"ema[{key!r}]" in msg and "inf" in msg
    assert _ckpt_snapshot(tmp_path) == before and _ckpt_bundled_snapshot() == bundled


def test_row6_bundled_manifests_and_export_record_digests(tmp_path):
    """The repaired state: every bundled .pt is listed in its folder's manifest and matches it; export_checkpoint
    records what it writes; a tampered export is refused, and re-recording it (the documented fix) makes it load."""
    for d in _CKPT_BUNDLED:
        pts = sorted(d.glob("*.pt"))
        if not pts:
            continue
        listed = read_manifest(d)
        assert listed is not None and set(listed) == {p.name for p in pts}, f"{d / MANIFEST_NAME} is incomplete"
        for p in pts:
            assert verify_manifest(p) and listed[p.name]["size"] == p.stat().st_size
    bundled = _ckpt_bundled_snapshot()
    run = _ckpt_train(_ckpt_cfg(tmp_path / "run"))
    out = export_checkpoint(run.checkpoint, tmp_path / "ckpt" / "semantic_scm.pt", extra_meta={"seconds": 1.5})
    entry = read_manifest(out.parent)[out.name]
    assert entry == {"sha256": hashlib.sha256(out.read_bytes()).hexdigest(), "size": out.stat().st_size}
    SemanticModule.from_checkpoint(out)
    _ckpt_flip(out, n=16)
    with pytest.raises(CheckpointError, match="does not match its manifest"):
        SemanticModule.from_checkpoint(out)
    from clickdiff_lite.manifest import _main as manifest_main

    _ckpt_flip(out, n=16)  # flipped back: the file is intact again
    assert manifest_main([str(out.parent)]) == 0 and verify_manifest(out)
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == [MANIFEST_NAME, "semantic_scm.pt"]
    assert _ckpt_bundled_snapshot() == bundled


# -------------------------------------------------------------------- row 9: resume with another config, two runs
@pytest.mark.parametrize("case", ["batch_size", "width_paper", "two_runs", "stale_lock"])
def test_row9_resume_config_and_run_folder_lock(case, tmp_path, caplog):
    out = tmp_path / "run"
    first = _ckpt_train(_ckpt_cfg(out, steps=2))
    assert first.end_step == 2 and not (out / ".lock").exists()
    last = out / "last.pt"
    digest = sha256_file(last)
    before = _ckpt_snapshot(tmp_path, exclude=(out,))
    if case in ("batch_size", "width_paper"):
        kw = dict(batch_size=8) if case == "batch_size" else dict(width="paper")
        with pytest.raises(CheckpointError) as e:
            _ckpt_train(_ckpt_cfg(out, steps=4, **kw))
        msg = str(e.value)
        field, a, b = ("batch_size", 4, 8) if case == "batch_size" else ("width", "'quick'", "'paper'")
        assert str(last) in msg and f"{field}: saved {a}, requested {b}" in msg and "--resume-anyway" in msg
        assert "size mismatch" not in msg and msg.count(": saved ") == 1  # only the field that differs
        assert sha256_file(last) == digest and not (out / ".lock").exists()
        if case == "batch_size":  # the explicit override continues the run with the new value
            with caplog.at_level(logging.WARNING, logger="clickdiff_lite.train"):
                res = _ckpt_train(_ckpt_cfg(out, steps=4, **kw), resume_anyway=True)
            assert (res.start_step, res.end_step) == (2, 4) and load_checkpoint(last)["config"]["batch_size"] == 8
            assert any("batch_size: saved 4, requested 8" in r.getMessage() for r in caplog.records)
            from clickdiff_lite.cli import build_parser

            assert build_parser().parse_args(["train", "--module", "semantic", "--resume-anyway"]).resume_anyway
        else:
            with pytest.raises(CheckpointError, match="does not fit this module") as e2:
                _ckpt_train(_ckpt_cfg(out, steps=4, **kw), resume_anyway=True)
            assert str(last) in str(e2.value) and sha256_file(last) == digest
    elif case == "two_runs":
        errors = []

        def second_run(row):  # a second train into the same folder while the first one runs
            if row["step"] == 3:
                try:
                    _ckpt_train(_ckpt_cfg(out, steps=4))
                except CheckpointError as e:
                    errors.append(str(e))

        res = _ckpt_train(_ckpt_cfg(out, steps=4), on_log=second_run)
        assert len(errors) == 1 and str(out) in errors[0] and f"pid {os.getpid()}" in errors[0]
        assert (res.start_step, res.end_step) == (2, 4) and load_checkpoint(last)["step"] == 4
        assert not (out / ".lock").exists()
    else:
        child = subprocess.Popen(
            [sys.executable, "-c", "import sys, time; from clickdiff_lite.train import RunLock; "
                                   "RunLock(sys.argv[1]).acquire(); print('locked', flush=True); time.sleep(120)",
             str(out)], stdout=subprocess.PIPE, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        try:
            assert child.stdout.readline().strip() == "locked"
            with pytest.raises(CheckpointError) as e:  # the owner runs: refused
                _ckpt_train(_ckpt_cfg(out, steps=3))
            assert str(out) in str(e.value) and f"pid {child.pid}" in str(e.value)
        finally:
            child.send_signal(signal.SIGKILL)
            child.wait()
        assert json.loads((out / ".lock").read_text())["pid"] == child.pid  # the killed owner left its lock
        with caplog.at_level(logging.WARNING, logger="clickdiff_lite.train"):
            res = _ckpt_train(_ckpt_cfg(out, steps=3))
        stale = [r for r in caplog.records if "stale lock" in r.getMessage()]
        assert len(stale) == 1 and f"pid {child.pid}" in stale[0].getMessage()
        assert res.end_step == 3 and not (out / ".lock").exists()
        with pytest.raises(CheckpointError, match=f"pid {os.getpid()}"), RunLock(out):
            RunLock(out).acquire()  # a live owner in this very process is not taken over either
    assert _ckpt_snapshot(tmp_path, exclude=(out,)) == before


# ----------------------------------------------------- row 10: killed writer, --steps 0, finished run, eval --json
@pytest.mark.parametrize("case", ["killed_writer", "steps_zero", "finished_run", "eval_json_dir",
                                  "eval_json_parent_is_file"])
def test_row10_leftovers_steps_zero_and_json_target(case, tmp_path, capsys):
    bundled = _ckpt_bundled_snapshot()
    intended: tuple[Path, ...] = ()  # the folder the case may write
    if case == "killed_writer":
        folder = tmp_path / "run"
        intended = (folder,)
        folder.mkdir()
        target = folder / "last.pt"
        target.write_bytes(b"previous checkpoint")
        code = ("import sys, time\nfrom clickdiff_lite._io import atomic_write\n"
                "def w(f):\n    f.write(b'x' * 1000); f.flush(); print('writing', flush=True); time.sleep(120)\n"
                "atomic_write(sys.argv[1], w)\n")
        child = subprocess.Popen([sys.executable, "-c", code, str(target)], stdout=subprocess.PIPE, text=True)
        try:
            assert child.stdout.readline().strip() == "writing"
        finally:
            child.send_signal(signal.SIGKILL)
            child.wait()
        orphans = list(folder.glob(f".last.pt.{child.pid}.*.tmp"))
        assert len(orphans) == 1 and target.read_bytes() == b"previous checkpoint"
        legacy = folder / ".last.pt.abcd1234.tmp"            # the naming before issue 10, 2 minutes old
        legacy.write_bytes(b"x")
        os.utime(legacy, (time.time() - 120, time.time() - 120))
        dead = folder / f".config.json.{_ckpt_dead_pid()}.qwer5678.tmp"
        dead.write_bytes(b"x")
        live = folder / f".last.pt.{os.getpid()}.live0000.tmp"  # a writer of this (running) process: kept
        keep = [live, folder / ".notes.tmp", folder / "keep.tmp", folder / ".last.pt.fresh123.tmp"]
        for p in keep:
            p.write_bytes(b"y")
        before = _ckpt_snapshot(tmp_path, exclude=intended)
        save_checkpoint(target, build_module(_ckpt_cfg(folder)), _ckpt_cfg(folder), step=1)
        assert not orphans[0].exists() and not legacy.exists() and not dead.exists()
        assert all(p.exists() for p in keep) and load_checkpoint(target)["step"] == 1
        assert sorted(p.name for p in folder.iterdir()) == sorted([target.name] + [p.name for p in keep])
    elif case == "steps_zero":
        out = tmp_path / "run"
        intended = (out,)
        before = _ckpt_snapshot(tmp_path)
        for make in (lambda: TrainConfig(steps=0, out_dir=str(out)), lambda: _ckpt_cfg(out, steps=0)):
            with pytest.raises(InputError, match=r"steps .*must be an integer >= 1.*got 0"):
                make()
        rc, stdout, err = _ckpt_cli(["train", "--module", "semantic", "--steps", "0", "--out", out], capsys)
        assert rc == 2 and "steps" in err and "0" in err and "done" not in stdout and not out.exists()
        _ckpt_train(_ckpt_cfg(out, steps=2))
        written = _ckpt_snapshot(out)
        with pytest.raises(InputError, match="already exists: to continue that run"):
            _ckpt_cfg(out, steps=0)
        assert _ckpt_snapshot(out) == written
    elif case == "finished_run":
        out = tmp_path / "run"
        first = _ckpt_train(_ckpt_cfg(out, steps=2))
        before = _ckpt_snapshot(tmp_path)
        again = _ckpt_train(_ckpt_cfg(out, steps=2))
        assert (again.start_step, again.end_step) == (2, 2) and again.history == first.history
        assert again.checkpoint == out / "last.pt" and again.checkpoint.is_file()
    else:
        if case == "eval_json_dir":
            target = tmp_path / "results"
            target.mkdir()
            want = "is a folder"
        else:
            (tmp_path / "notes.txt").write_text("a file")
            target = tmp_path / "notes.txt" / "eval.json"
            want = "is a file"
        before = _ckpt_snapshot(tmp_path)
        t0 = time.perf_counter()
        rc, stdout, err = _ckpt_cli(["eval", "--data", "synthetic", "--json", target], capsys)
        assert rc == 2 and str(target) in err and want in err and time.perf_counter() - t0 < 20
        assert "MPJPE" not in stdout  # refused before the evaluation ran
    assert _ckpt_snapshot(tmp_path, exclude=intended) == before and _ckpt_bundled_snapshot() == bundled


# ====================================================================================================
# rows 7, 8, 11, 12, 13: the widget, CLI and API inputs, sample counts, servers
# Issue 10, rows 7, 8, 11, 12 and 13: the widget's set_object and click cost, CLI/API input checks, generate's
# sample cap and chunks, servers on 127.0.0.1 only. One parametrised test per row; each case asserts the exact outcome
# (the error type and that its message names the bad value, or the repaired state).
# 
# Self-contained (module-level helpers are prefixed ``_wc_``) so it can be merged into tests/test_robustness.py.


_WC_N, _WC_T = 64, 20  # toy model: object points, diffusion steps


# ------------------------------------------------------------------------------------------------- helpers
def _wc_box(extents=(0.08, 0.06, 0.04)):
    return trimesh.creation.box(extents=extents)


def _wc_points(mesh, n=400, seed=0):
    from clickdiff_lite.objects import sample_points

    p, nrm = sample_points(mesh, n, seed=seed)
    return np.asarray(p, np.float32), np.asarray(nrm, np.float32)


def _wc_widget_state(w) -> dict:
    """Everything set_object may change: object, points, clicks, SCM, weights, grasps, scene."""
    return {"obj": w.obj, "obj_points": None if w.obj_points is None else w.obj_points.copy(),
            "clicker": w.clicker, "clicks": [(c.index, c.finger, c.radius) for c in w.clicks],
            "scm": w.scm.copy(), "weights": w.weights.copy(), "grasps": w.grasps, "scene": w.scene,
            "uid": w.scene.uid, "ids": list(w.scene.ids), "view_uid": w.view._scene.get("uid")}


def _wc_same_state(a: dict, b: dict) -> bool:
    return (a["obj"] is b["obj"] and a["clicker"] is b["clicker"] and np.array_equal(a["obj_points"], b["obj_points"])
            and a["clicks"] == b["clicks"] and np.array_equal(a["scm"], b["scm"])
            and np.array_equal(a["weights"], b["weights"]) and a["grasps"] is b["grasps"]
            and a["scene"] is b["scene"] and a["uid"] == b["uid"] and a["ids"] == b["ids"]
            and a["view_uid"] == b["view_uid"])


def _wc_fake_hands(vertices_fn):
    """A generate_fn returning ``vertices_fn(n)`` (n, V, 3) with a tiny hand topology."""
    tri = trimesh.creation.icosphere(subdivisions=1, radius=0.01)

    def gen(obj_points, scm, n_samples, seed):
        from clickdiff_lite.grasps import Grasps

        return Grasps(vertices=vertices_fn(n_samples, np.asarray(tri.vertices)), faces=np.asarray(tri.faces),
                      finger_labels=np.arange(len(tri.vertices)) % 5, label="fake generator",
                      mano=np.zeros((n_samples, 61), np.float32))

    return gen


def _wc_cli(argv, capsys) -> tuple[int, str]:
    """Run ``clickdiff-lite argv`` in-process: (exit code, stderr)."""
    from clickdiff_lite import cli

    try:
        code = cli.main(list(argv))
    except SystemExit as e:  # argparse: exit code 2 after printing "error: argument ...: <message>"
        code = e.code
    return code, capsys.readouterr().err


def _wc_listening(pid: int) -> list[str]:
    """The local addresses ("ip:port") the TCP sockets of process ``pid`` listen on (tests/_net.py)."""
    return listening_addresses(pid)


@pytest.fixture(scope="module")
def _wc_hand():
    from clickdiff_lite.hand import load_hand

    return load_hand()


@pytest.fixture(scope="module")
def _wc_model(_wc_hand):
    sys.path.insert(0, str(Path(__file__).parent))
    from _toy_grasps import toy_samples
    from clickdiff_lite.models.contact_module import ContactModule
    from clickdiff_lite.models.dual import ClickDiff
    from clickdiff_lite.models.semantic_module import SemanticModule

    samples = toy_samples(_wc_hand, s=4, n=_WC_N, seed=1)
    torch.manual_seed(0)
    sem = SemanticModule(n_points=_WC_N, timesteps=_WC_T).eval()
    con = ContactModule(n_points=_WC_N, timesteps=_WC_T, hand=_wc_hand).fit_normalizer(samples.mano).eval()
    return ClickDiff(sem, con), samples


# ------------------------------------------------------------------------ row 7: set_object is all or nothing
def _wc_nan_points(box, pts, nrm):
    bad = pts.copy()
    bad[5] = np.nan
    return (box, bad, nrm), "obj_points"


def _wc_inf_normals(box, pts, nrm):
    bad = nrm.copy()
    bad[7, 1] = np.inf
    return (box, pts, bad), "normals"


def _wc_nan_mesh(box, pts, nrm):
    m = box.copy()
    v = np.asarray(m.vertices).copy()
    v[0] = np.nan
    return (trimesh.Trimesh(v, m.faces, process=False), None, None), "vertices"


def _wc_flat_points(box, pts, nrm):
    return (box, pts[:, :2], None), "(N, 3)"


def _wc_bad_faces(box, pts, nrm):
    return (trimesh.Trimesh(np.asarray(box.vertices), np.asarray(box.faces) + 100, process=False, validate=False),
            pts, nrm), "faces"


def _wc_not_a_mesh(box, pts, nrm):
    return ("mug", None, None), "str"


def _wc_wrong_normals_shape(box, pts, nrm):
    return (box, pts, nrm[:10]), "normals"


@pytest.mark.parametrize("case", [_wc_nan_points, _wc_inf_normals, _wc_nan_mesh, _wc_flat_points, _wc_bad_faces,
                                  _wc_not_a_mesh, _wc_wrong_normals_shape], ids=lambda f: f.__name__[4:])
def test_row7_set_object_is_all_or_nothing(case):
    from clickdiff_lite.viz.widget import ClickWidget

    box = _wc_box()
    pts, nrm = _wc_points(box)
    w = ClickWidget(box, obj_points=pts, normals=nrm, generate_fn=_wc_fake_hands(
        lambda n, v: np.stack([v + [0.05, 0, 0]] * n)), n_samples=2)
    assert w.click([0.04, 0.0, 0.0], "thumb") and w.click([-0.04, 0.0, 0.0], "index")
    assert w.generate() is not None
    before = _wc_widget_state(w)
    args, named = case(box, pts, nrm)
    with pytest.raises(InputError) as e:
        w.set_object(*args)
    assert named in str(e.value)
    after = _wc_widget_state(w)
    assert _wc_same_state(before, after)  # the previous object, clicks, grasps and scene, exactly
    # later clicks are checked against the *old* object: a point on it works, the same SCM builder answers
    assert w.click([0.0, 0.03, 0.0], "middle") and len(w.clicks) == 3
    assert np.array_equal(w.weights, w.clicker.weights.numpy())


def test_row7_set_object_success_replaces_everything_at_once():
    from clickdiff_lite.viz.widget import ClickWidget

    box = _wc_box()
    pts, nrm = _wc_points(box)
    w = ClickWidget(box, obj_points=pts, normals=nrm)
    assert w.click([0.04, 0.0, 0.0], "thumb")
    big = _wc_box((0.1, 0.1, 0.1))
    p2, n2 = _wc_points(big, 300)
    w.set_object(big, p2, n2)
    assert w.obj is big and w.obj_points.shape == (300, 3) and w.clicks == [] and w.scm.sum() == 0
    assert w.click([0.05, 0.0, 0.0], "thumb")  # on the new object (off the old one: 1 cm outside the 8 cm box)


# ------------------------------------------------------------------------ row 8: click weights cached per click
@pytest.fixture(scope="module")
def _wc_mug():
    from clickdiff_lite.objects import load_object

    mesh = load_object("mug")
    return mesh, _wc_points(mesh, 2048)


class _WcCounting:
    """Wraps a ClickSCM and counts click_weights calls."""

    def __init__(self, inner):
        self.inner, self.calls = inner, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def click_weights(self, c):
        self.calls += 1
        return self.inner.click_weights(c)


def test_row8_1000_clicks_each_computed_once_and_drawn_once(_wc_mug):
    """1000 clicks: each adds one scene command and computes its weights once (the O(1) structure). The issue's bar,
    1000 clicks in under 10 s, is a timing: ``benchmarks/bench_widget_clicks.py`` measures it and prints the verdict
    (8.4-9.8 s on the project's 2-core machine, 2026-12-17; 2.3 s on a faster one). Here only a regression guard at 3x
    the bar, since CI machines differ by 4x in speed and this test runs beside another worker."""
    from clickdiff_lite.contact import ClickSCM
    from clickdiff_lite.viz.widget import ClickWidget

    mesh, (pts, nrm) = _wc_mug
    box = {}
    w = ClickWidget(mesh, obj_points=pts, normals=nrm,
                    scm_factory=lambda p, n: box.setdefault("c", _WcCounting(ClickSCM(p, normals=n))))
    idx = np.random.default_rng(0).integers(0, len(pts), 1000)
    times, added = [], []
    for k in range(1000):
        before = len(w.scene)
        t = time.perf_counter()
        assert w.click(pts[idx[k]], int(k % 5), radius=0.01), w.status
        times.append(time.perf_counter() - t)
        added.append(len(w.scene) - before)
    times = np.asarray(times)
    print(f"1000 clicks: {times.sum():.2f} s; click 1 {times[0] * 1e3:.1f} ms, click 999 {times[998] * 1e3:.1f} ms; "
          f"first 100 {times[:100].sum():.2f} s, last 100 {times[-100:].sum():.2f} s "
          "(timing ratios: benchmarks/bench_widget_clicks.py)")
    assert times.sum() < 30.0  # a regression guard (docstring), not the bar
    assert set(added) == {1}  # click k adds one command (its marker) at any k: no redraw of earlier clicks
    assert box["c"].calls == 1000  # each click's weights computed once, never recomputed
    assert np.array_equal(w.weights, box["c"].inner.weights.numpy())
    assert len([p for p in w.scene.paths("set_object") if "/clicks/" in p]) == 1000  # one marker per click


@pytest.mark.parametrize("ops", [
    ["c", "c", "c", "u", "c"],
    ["c", "c", "u", "u", "u", "c"],
    ["c", "c", "c", "x", "c", "c"],
    ["c", "c", "behind", "c"],
], ids=["undo-then-click", "undo-past-empty", "clear", "click-behind-the-widgets-back"])
def test_row8_cached_weights_equal_a_recomputation(ops):
    from clickdiff_lite.contact import ClickSCM
    from clickdiff_lite.viz.widget import ClickWidget

    box = _wc_box()
    pts, nrm = _wc_points(box)
    w = ClickWidget(box, obj_points=pts, normals=nrm)
    rng = np.random.default_rng(1)
    for op in ops:
        if op == "c":
            assert w.click(int(rng.integers(len(pts))), int(rng.integers(5)), radius=0.012)
        elif op == "u":
            w.undo()
        elif op == "x":
            w.clear()
        else:  # a click on the builder directly: the cache notices the changed click list
            w.clicker.click(int(rng.integers(len(pts))), 2, radius=0.01)
        ref = ClickSCM(pts, normals=nrm)  # from scratch, same clicks
        for c in w.clicker.clicks:
            ref.click(c.index, c.finger, radius=c.radius)
        assert np.array_equal(w.weights, ref.weights.numpy()) and np.array_equal(w.scm, ref.scm.numpy())
        assert np.array_equal(w.weights, w.clicker.weights.numpy())
        markers = sorted(p for p in w.scene.paths("set_object") if "/clicks/" in p)
        if op != "behind":
            assert markers == sorted(f"/clickdiff/clicks/{k}" for k in range(len(w.clicks)))


@pytest.mark.parametrize("bad", ["all-nan", "one-nan", "one-inf"])
def test_row8_nonfinite_grasps_are_a_failure_not_drawn(bad):
    """Deliver item 6: a generator returning NaN/inf vertices is reported as a failure in the status line."""
    from clickdiff_lite.viz.widget import ClickWidget

    def verts(n, v):
        out = np.stack([v + [0.05 + 0.01 * s, 0, 0] for s in range(n)])
        if bad == "all-nan":
            out[:] = np.nan
        else:
            out[1, 3] = np.nan if bad == "one-nan" else np.inf
        return out

    box = _wc_box()
    pts, nrm = _wc_points(box)
    w = ClickWidget(box, obj_points=pts, normals=nrm, generate_fn=_wc_fake_hands(verts), n_samples=3)
    assert w.click([0.04, 0, 0], "thumb")
    out = w.generate()
    assert w.status_level == "error" and "nan mm" not in w.status.lower()
    hands = sorted(p for p in w.scene.paths("set_object") if "/hands/" in p)
    if bad == "all-nan":
        assert out is None and "non-finite" in w.status and "3 grasps" in w.status
        assert w.n_grasps == 0 and hands == []
    else:
        assert out is not None and "1 of 3 grasps FAILED" in w.status
        assert w.n_grasps == 2 and np.isfinite(w.grasps.vertices.numpy()).all() and w.grasps.mano.shape == (2, 61)
        assert hands == ["/clickdiff/hands/0", "/clickdiff/hands/1"]


# ------------------------------------------------------------------------ row 11: inputs checked, one-line errors
@pytest.mark.parametrize("argv,option,named", [
    (["train", "--module", "semantic", "--batch-size", "0"], "--batch-size", "0 is out of range"),
    (["train", "--module", "semantic", "--steps", "0"], "--steps", "0 is out of range"),
    (["train", "--module", "semantic", "--lr", "nan"], "--lr", "'nan' is not finite"),
    (["train", "--module", "semantic", "--lr", "1e9"], "--lr", "(0, 1]"),
    (["train", "--module", "semantic", "--lr", "-0.1"], "--lr", "-0.1 is out of range"),
    (["train", "--module", "semantic", "--ema-decay", "1"], "--ema-decay", "1 is out of range"),
    (["train", "--module", "semantic", "--device", "gpu"], "--device", "'gpu' is not a device"),
    (["train", "--module", "semantic", "--out", "@FILE"], "--out", "is a file"),
    (["train", "--module", "semantic", "--out", "@FILE/sub"], "--out", "is a file"),
    (["train", "--module", "semantic", "--export", "@DIR"], "--export", "is a folder"),
    (["train", "--module", "semantic", "--root", "@MISSING"], "--root", "does not exist"),
    (["sample", "--object", "mug", "--click", "0:0:abc"], "--click", "the radius 'abc' is not a number"),
    (["sample", "--object", "mug", "--click", "x:0"], "--click", "the point index 'x'"),
    (["sample", "--object", "mug", "--click", "0,0:0"], "--click", "has 2 coordinates"),
    (["sample", "--object", "mug", "--click", "0:wrist"], "--click", "the finger 'wrist'"),
    (["sample", "--object", "mug", "--click", "0:0:0.5"], "--click", "the radius '0.5' is not in (0, 0.03]"),
    (["sample", "--object", "mug", "--click", "0"], "--click", "has 1 ':'-separated parts"),
    (["sample", "--object", "@MISSING.ply", "--click", "0:0"], "--object", "does not exist"),
    (["sample", "--n", "0"], "--n", "0 is out of range"),
    (["sample", "--n", "5000"], "--n", "1024"),
    (["sample", "--checkpoint", "@FILE"], "--checkpoint", "is a file"),
    (["sample", "--seed", "-1"], "--seed", "-1 is out of range"),
    (["sample", "--n-points", "2"], "--n-points", "2 is out of range"),
    (["demo", "--samples", "0"], "--samples", "0 is out of range"),
    (["demo", "--samples", "True"], "--samples", "'True' is not an integer"),
    (["demo", "--out", "@FILE"], "--out", "is a file"),
    (["demo", "--threads", "0"], "--threads", "0 is out of range"),
    (["eval", "--batch", "0"], "--batch", "0 is out of range"),
    (["eval", "--n-per-condition", "-3"], "--n-per-condition", "-3 is out of range"),
    (["eval", "--max-per-object", "many"], "--max-per-object", "'many' is not an integer"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_row11_cli_options_checked_at_parse_time(argv, option, named, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    subs = {"@FILE": str(tmp_path / "afile"), "@DIR": str(tmp_path), "@MISSING": str(tmp_path / "missing")}
    argv = [next((a.replace(k, v) for k, v in subs.items() if k in a), a) for a in argv]
    code, err = _wc_cli(argv, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2
    assert "Traceback" not in err and "error: argument" in lines[-1] and named in lines[-1], err
    assert f"argument {option}: " in lines[-1]  # one line naming the option, the value and what is expected


def test_row11_cli_cache_dir_is_a_file(tmp_path, monkeypatch, capsys):
    f = tmp_path / "cachefile"
    f.write_text("not a folder")
    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(f))
    code, err = _wc_cli(["sample", "--object", "mug", "--click", "0:0"], capsys)
    line = err.strip().splitlines()[-1]
    assert code == 2 and line.startswith("error: ") and "Traceback" not in err
    assert "CLICKDIFF_CACHE_DIR" in line and str(f) in line and "folder" in line
    assert f.read_text() == "not a folder"  # untouched


def test_row11_cli_click_values_reach_the_command_parsed():
    from clickdiff_lite import cli_types as T
    from clickdiff_lite.model_commands import _parse_click

    assert T.click("12:thumb") == (12, "thumb") and T.click("0.04,0,0.01:1:0.012") == ([0.04, 0.0, 0.01], 1, 0.012)
    assert _parse_click((3, 1)) == (3, 1)
    with pytest.raises(InputError, match="'abc'"):
        _parse_click("0:0:abc")  # the library path of the same check: an InputError naming the bad part
    with pytest.raises(argparse.ArgumentTypeError):
        T.click("0:0:nan")


def _wc_call_generate(model, samples, kind, tmp_path):
    pts, scm = samples.obj_points[0], samples.scm[0]
    if kind == "n_samples=True":
        return model.generate(pts, scm, n_samples=True, steps=2)
    if kind == "n_samples=2.0":
        return model.generate(pts, scm, n_samples=2.0, steps=2)
    if kind == "n_samples=0":
        return model.generate(pts, scm, n_samples=0, steps=2)
    if kind == "generate('mug')":
        return model.generate("mug", scm, 2, steps=2)
    if kind == "generate(Path)":
        return model.generate(Path("mug.ply"), scm, 2, steps=2)
    if kind == "generate([['a', 'b', 'c']])":
        return model.generate([["a", "b", "c"]] * 10, None, 2, steps=2)
    if kind == "generate_from_clicks('x.ply')":
        return model.generate_from_clicks(str(tmp_path / "x.ply"), [(0, 0)], 2, steps=2)
    if kind == "generate_from_clicks(n_samples=True)":
        return model.generate_from_clicks(pts, [(0, 0)], True, steps=2)
    raise AssertionError(kind)


@pytest.mark.parametrize("kind,named", [
    ("n_samples=True", "True"), ("n_samples=2.0", "2.0"), ("n_samples=0", "got 0"),
    ("generate('mug')", "'mug'"), ("generate(Path)", "mug.ply"), ("generate([['a', 'b', 'c']])", "list"),
    ("generate_from_clicks('x.ply')", "x.ply"), ("generate_from_clicks(n_samples=True)", "True"),
])
def test_row11_api_inputs_are_input_errors(_wc_model, kind, named, tmp_path):
    model, samples = _wc_model
    with pytest.raises(InputError) as e:
        _wc_call_generate(model, samples, kind, tmp_path)
    msg = str(e.value)
    assert named in msg
    arg = "n_samples" if "n_samples" in kind else ("mesh_or_points" if "from_clicks" in kind else "obj_points")
    assert arg in msg
    if "mug" in kind or "x.ply" in kind:
        assert "load_object" in msg  # the fix: how to get a mesh / points


def test_row11_generate_from_clicks_loads_an_existing_mesh_file(_wc_model, tmp_path):
    model, _ = _wc_model
    path = tmp_path / "box.ply"
    _wc_box().export(path)
    g = model.generate_from_clicks(str(path), [(0, "thumb")], 2, n_points=_WC_N, steps=2)
    assert g.vertices.shape == (2, 778, 3) and g.obj_points.shape == (_WC_N, 3)


@pytest.mark.parametrize("i", ["a", 1.5, None, True])
def test_row11_show_grasp_needs_an_int(i):
    from clickdiff_lite.viz.widget import ClickWidget

    box = _wc_box()
    pts, nrm = _wc_points(box)
    w = ClickWidget(box, obj_points=pts, normals=nrm, generate_fn=_wc_fake_hands(
        lambda n, v: np.stack([v + [0.05, 0, 0]] * n)), n_samples=2)
    w.click([0.04, 0, 0], 0)
    w.generate()
    with pytest.raises(InputError) as e:
        w.show_grasp(i)
    assert "show_grasp" in str(e.value) and repr(i) in str(e.value)
    assert w.current == 0 and w.n_grasps == 2  # nothing changed
    w.show_grasp(np.int64(1))
    assert w.current == 1


# ------------------------------------------------------------------------ row 12: sample cap and chunks
@pytest.mark.parametrize("n,outcome", [(10000, "refused"), (1025, "refused"), (5, "chunked"), (2, "one batch")])
def test_row12_n_samples_capped_and_chunked(_wc_model, monkeypatch, capsys, n, outcome):
    import clickdiff_lite.models.dual as dual

    model, samples = _wc_model
    pts, scm = samples.obj_points[0], samples.scm[0]
    if outcome == "refused":
        with pytest.raises(InputError) as e:
            model.generate(pts, scm, n_samples=n, steps=2)
        assert str(n) in str(e.value) and "1024" in str(e.value) and "MAX_SAMPLES" in str(e.value)
        return
    monkeypatch.setattr(dual, "GENERATE_CHUNK", 2)
    sizes = []
    orig = type(model).sample_batch

    def spy(self, obj_points, *a, **k):
        sizes.append(obj_points.shape[0])
        return orig(self, obj_points, *a, **k)

    monkeypatch.setattr(type(model), "sample_batch", spy)
    g = model.generate(pts, scm, n_samples=n, steps=2, seed=3)
    err = capsys.readouterr().err
    assert g.vertices.shape == (n, 778, 3) and g.mano.shape == (n, 61) and g.contact_maps.shape == (n, _WC_N)
    assert torch.isfinite(g.vertices).all()
    if outcome == "chunked":
        assert sizes == [2, 2, 1] and "ClickDiff generate" in err  # bounded batches, with a progress bar
        first = model.generate(pts, scm, n_samples=2, steps=2, seed=3)  # the first chunk = a 2-sample call
        assert torch.equal(first.mano, g.mano[:2])
        sizes.clear()
        model.generate(pts, scm, n_samples=n, steps=2, seed=3, progress=False)
        assert "ClickDiff generate" not in capsys.readouterr().err
    else:
        assert sizes == [2] and "ClickDiff generate" not in err


# ------------------------------------------------------------------------ row 13: servers on 127.0.0.1 only
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net/tcp")
@pytest.mark.parametrize("server", ["meshcat", "testpage", "self-check"])
def test_row13_servers_listen_on_localhost_only(server, tmp_path):
    if server == "self-check":  # the /proc reader sees a socket this process binds
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen()
        try:
            assert f"127.0.0.1:{s.getsockname()[1]}" in _wc_listening(os.getpid())
        finally:
            s.close()
        return
    if server == "testpage":
        from clickdiff_lite.viz.testpage import serve

        before = set(_wc_listening(os.getpid()))
        with serve(tmp_path) as url:
            new = set(_wc_listening(os.getpid())) - before
            assert url.startswith("http://127.0.0.1:") and new == {url[len("http://"):]}
        return
    from clickdiff_lite.viz.meshcat_server import local_visualizer
    from clickdiff_lite.viz.scene import Scene

    vis = local_visualizer()
    proc = vis.window.server_proc
    try:
        addrs = _wc_listening(proc.pid)
        assert len(addrs) == 2 and all(a.startswith("127.0.0.1:") for a in addrs), addrs  # ZMQ + web, no 0.0.0.0/::
        assert vis.url().startswith("http://127.0.0.1:")
        s = Scene()
        s.add_marker("clicks/0", [0.01, 0.0, 0.0])
        s.send(vis)  # the server works
    finally:
        proc.kill()
        proc.wait()


def test_row13_no_code_starts_meshcat_on_every_interface():
    """``meshcat.Visualizer()`` without a zmq_url starts meshcat's own server (web page on 0.0.0.0 / [::]): the
    project (library, tests, tools, notebooks) starts its viewers with viz.meshcat_server.local_visualizer()."""
    import re

    root = Path(__file__).resolve().parents[1]
    offenders = []
    for folder in ("clickdiff_lite", "tests", "tools", "notebooks", "benchmarks"):
        for f in (root / folder).rglob("*.py"):
            text = f.read_text(encoding="utf-8", errors="replace")
            if re.search(r"Visualizer\(\s*\)(?!`)", text) and f.name != Path(__file__).name:  # a call, not ``docs``
                offenders.append(str(f.relative_to(root)))
            if re.search(r"""["']0\.0\.0\.0["']|--ip=0|host=["']["']""", text) and f.name != Path(__file__).name:
                offenders.append(str(f.relative_to(root)))
    assert offenders == []
    tools = (root / "tools" / "widget_frontends.py").read_text()
    assert '"--ip=127.0.0.1"' in tools and 'bind(("127.0.0.1", 0))' in tools
