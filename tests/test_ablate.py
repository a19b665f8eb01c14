"""clickdiff_lite.ablate (issue 15): ``clickdiff-lite ablate --table condition --data synthetic`` at the tiny size
trains every variant once (a rerun trains nothing and gives the same numbers), prints Table 3 in the paper's layout
with the paper's figures and the seed spread, and writes the JSON; the verdicts compare a difference with the
seed noise."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import torch

import clickdiff_lite.ablate as A
from clickdiff_lite.cli import main
from clickdiff_lite.errors import InputError

torch.set_num_threads(1)


def _table_rows(text: str, title: str) -> tuple[str, list[str]]:
    """(header line, row lines) of the table whose title starts with ``title``."""
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith(title))
    rows = []
    for ln in lines[i + 3:]:
        if not ln.strip():
            break
        rows.append(ln)
    return lines[i + 1], rows


def test_condition_table_tiny_runs_caches_and_keeps_the_layout(tmp_path, capsys, monkeypatch):
    runs, js = tmp_path / "runs", tmp_path / "ablate.json"
    argv = ["ablate", "--data", "synthetic", "--table", "condition", "--size", "tiny", "--seeds", "2",
            "--out", str(runs), "--json", str(js), "--no-progress", "--threads", "1"]
    assert main(argv) == 0
    text = capsys.readouterr().out

    # the paper's layout: the three check-mark columns, then the metrics with the paper's figure beside ours
    head, rows = _table_rows(text, "Table 3")
    assert head.split()[1:4] == ["BM", "GM", "SCM"]
    assert head.count("paper") == 3 and "MPJPE" in head and "CDev" in head and "SR" in head
    assert [r.split()[0] for r in rows] == ["no", "BM", "GM", "SCM"]
    marks = ["".join(c for c in r if c in "✓✗") for r in rows]
    assert marks == ["✗✗✗", "✓✗✗", "✗✓✗", "✗✗✓"]
    for row, paper_cdev in zip(rows, ("70.92", "68.71", "62.77", "52.05")):
        assert paper_cdev in row and row.count("±") >= 4  # ours as mean ± std over the 2 seeds
    assert rows[-1].rstrip().endswith("(reference)")
    assert "not comparable one to one" in text and "Claims" in text
    assert "trained 10 module(s), 0 from the cache" in text  # 4 semantic + 1 contact module, 2 seeds

    # the JSON: every row, per-seed values, the paper's figures, the verdicts
    d = json.loads(js.read_text())
    table = d["tables"]["condition"]
    assert [r["key"] for r in table] == ["none", "bm", "gm", "scm"]
    assert all(len(r["values"]["cdev_mm"]) == 2 for r in table)
    assert table[-1]["paper"] == {"mpjpe_mm": 40.57, "cdev_mm": 52.05, "sr_precision_pct": 72.85}
    assert {c["verdict"] for c in d["claims"]} <= {"holds", "does not hold", "within noise"}
    assert len(list((runs / "synthetic").glob("*-*/last.pt"))) == 10

    # a rerun trains nothing: the modules come from their cached checkpoints (the scores cache is removed, so the
    # grasps are generated again) and the numbers are the same
    shutil.rmtree(runs / "synthetic" / "scores")
    monkeypatch.setattr(A._Trainer, "_train", lambda *a, **k: pytest.fail("a cached variant was trained again"))
    res = A.run_ablation(["condition"], A.AblateConfig.sized("tiny", out=str(runs), progress=False))
    assert res.trained == [] and len(res.cached) == 10
    for old, new in zip(table, res.tables["condition"]):
        np.testing.assert_allclose(new["values"]["cdev_mm"], old["values"]["cdev_mm"], rtol=1e-4)


def _result(rows_by_table):
    tables = {}
    for t, rows in rows_by_table.items():
        tables[t] = [dict(key=k, label=k, flags={}, values={}, mean=dict.fromkeys(A.COLUMNS, m),
                          std=dict.fromkeys(A.COLUMNS, s), paper=None) for k, (m, s) in rows.items()]
    return A.AblationResult(config={"data": "synthetic", "seeds": 2, "sample_steps": None}, tables=tables,
                            trained=[], cached=[], seconds=0.0)


def test_verdicts_compare_the_difference_with_the_seed_noise():
    # SCM 10 mm below "none" with std 1 each: holds; 1 mm below BM with std 1: within noise; 10 mm above GM: not
    res = _result({"condition": {"scm": (50.0, 1.0), "none": (60.0, 1.0), "bm": (51.0, 1.0), "gm": (40.0, 1.0)}})
    got = {c["claim"].split("(")[0].strip(): c for c in A.claim_verdicts(res) if c["metric"] == "cdev_mm"}
    assert got["SCM lowers CDev against no condition"]["verdict"] == "holds"
    assert got["SCM lowers CDev against BM"]["verdict"] == "within noise"
    assert got["SCM lowers CDev against GM"]["verdict"] == "does not hold"
    assert math.isclose(got["SCM lowers CDev against BM"]["noise"], math.sqrt(2.0))
    one = _result({"condition": {"scm": (50.0, float("nan")), "none": (60.0, float("nan"))}})
    assert {c["verdict"] for c in A.claim_verdicts(one)} == {"one seed"}


def test_tables_hold_the_papers_rows():
    cfg = A.AblateConfig.sized("tiny")
    assert [v.key for v in A.variants_of("dual", cfg)] == list(A.PAPER["dual"])
    assert [v.key for v in A.variants_of("losses", cfg)] == list(A.PAPER["losses"])
    losses = {v.key: v for v in A.variants_of("losses", cfg)}
    assert losses["none"].contact == dict(lambda_theta=0.0, lambda_beta=0.0) and losses["none"].semantic[
        "lambda_beta"] == 0.0
    scm = next(v for v in A.variants_of("dual", cfg) if v.key == "single-scm")
    assert scm.semantic is None and scm.single_input == "scm" and scm.contact == {}
    sampling = [v.key for v in A.variants_of("sampling", cfg)]
    assert "ddim5" in sampling and "refine" in sampling  # the reference row at the config's DDIM steps
    with pytest.raises(InputError, match="table must be one of"):
        A.variants_of("nope", cfg)
    with pytest.raises(InputError, match="seeds"):
        A.AblateConfig(seeds=0)


def test_the_single_stage_scm_module_reads_five_finger_channels(hand, toy, tmp_path):
    from clickdiff_lite.train import TrainConfig, save_checkpoint

    s = toy(4, 64, 5)
    module = A.FingerContactModule(n_points=64, hand=hand).fit_normalizer(s.mano)
    assert module.net_config.contact_channels == 5
    batch = {k: getattr(s, k) for k in module.batch_fields if k != "contact_heatmap"}
    batch["contact_heatmap"] = s.scm  # (B, N, 5): what _InputAsContactMap puts there
    loss, _ = module.training_loss(batch, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss)
    path = save_checkpoint(tmp_path / "last.pt", module, TrainConfig(module="contact", n_points=64))
    again = A.FingerContactModule.from_checkpoint(path, hand=hand)
    torch.testing.assert_close(again.state_dict(), module.state_dict())
    model = A.SingleStage(again, "scm")
    heat, params = model.sample_batch(s.obj_points, None, steps=3, generator=torch.Generator().manual_seed(0),
                                      contact_map=s.scm)
    assert heat is None and params.shape == (4, 61)


def test_clicked_scm_rebuilds_the_touched_patches_and_moves_with_the_jitter(toy):
    from clickdiff_lite.contact import per_finger_iou

    s = toy(1, 512, 2)
    pts, nrm, scm = s.obj_points[0], s.obj_normals[0], s.scm[0]
    same = A.clicked_scm(pts, nrm, scm)
    moved = A.clicked_scm(pts, nrm, scm, jitter=0.02, seed=1)
    fingers = [f for f in range(5) if scm[:, f].any()]
    assert same.shape == scm.shape and all(same[:, f].any() for f in fingers)
    iou_same = np.nanmean(per_finger_iou(same, scm)[fingers])
    iou_moved = np.nanmean(per_finger_iou(moved, scm)[fingers])
    assert iou_same > 0.3 and iou_moved < iou_same, (iou_same, iou_moved)
    torch.testing.assert_close(A.clicked_scm(pts, nrm, scm, jitter=0.02, seed=1), moved)  # seeded


def test_refined_scores_are_keyed_by_the_refinement_config(monkeypatch):
    """A change of the refinement's defaults must re-score the variants that refine or rank candidates (their
    cached scores would otherwise be read back silently), and only those."""
    import dataclasses

    from clickdiff_lite import ablate
    from clickdiff_lite.refine import RefineConfig

    plain = ablate.score_spec(["m"], {"steps": 40}, {}, 0)
    refined = ablate.score_spec(["m"], {"steps": 40}, {"refine": True}, 0)
    ranked = ablate.score_spec(["m"], {"steps": 40}, {"best_of": 4}, 0)
    assert "refine" not in plain and refined["refine"] == dataclasses.asdict(RefineConfig()) and "refine" in ranked
    before = ablate._digest(refined), ablate._digest(plain)
    monkeypatch.setattr(ablate, "RefineConfig", lambda: RefineConfig(steps=7))
    after = (ablate._digest(ablate.score_spec(["m"], {"steps": 40}, {"refine": True}, 0)),
             ablate._digest(ablate.score_spec(["m"], {"steps": 40}, {}, 0)))
    assert after[0] != before[0] and after[1] == before[1]
