"""The two-handed evaluation (clickdiff_lite.evaluate_bimanual): the paper's Table 2 layout (left / right / both;
in- / out-of-domain; MPJPE, MRRPE l->r / l->o / r->o, CDev, SR), the ground truth scoring zero error, the
independent-hands baseline's mirrored left hand, and ARCTIC's clear error without CLICKDIFF_ARCTIC_DIR."""
from __future__ import annotations

import pytest
import torch

from clickdiff_lite.evaluate import EvalConfig
from clickdiff_lite.evaluate_bimanual import (BIMANUAL_METHODS, DOMAINS, HAND_ROWS, PAPER_TABLE2, TABLE2_KEYS,
                                              BimanualReport, bimanual_sdfs, evaluate_bimanual, format_table2,
                                              independent_hands_for_conditions, score_bimanual)

N = 64


@pytest.fixture(scope="module")
def test_samples():
    from clickdiff_lite.data import load_samples

    return load_samples("synthetic-bimanual", "test", n_points=N)


@pytest.fixture(scope="module")
def sdfs(test_samples):
    from clickdiff_lite.objects.articulated import articulated_object

    return bimanual_sdfs(test_samples, articulated_object)


@pytest.fixture(scope="module")
def tiny_models():
    """An untrained bimanual ClickDiff and an untrained one-hand ClickDiff, both at N = 64, T = 20."""
    from clickdiff_lite.data import load_samples
    from clickdiff_lite.models.bimanual import BimanualClickDiff, BimanualContactModule, BimanualSemanticModule
    from clickdiff_lite.models.contact_module import ContactModule
    from clickdiff_lite.models.dual import ClickDiff
    from clickdiff_lite.models.semantic_module import SemanticModule

    train = load_samples("synthetic-bimanual", "train", n_points=N)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        two = BimanualClickDiff(BimanualSemanticModule(n_points=N, timesteps=20),
                                BimanualContactModule(n_points=N, timesteps=20).fit_normalizer(train.mano)).eval()
        one = ClickDiff(SemanticModule(n_points=N, timesteps=20),
                        ContactModule(n_points=N, timesteps=20).fit_normalizer(train.mano[:, 0])).eval()
    return two, one


def _domain_rows(samples, k: int = 2):
    dom = samples.meta["domain"]
    return {d: torch.tensor([i for i in range(len(samples)) if dom[i] == d][:k]) for d in DOMAINS}


def test_ground_truth_scores_zero_error(test_samples, sdfs):
    rows = _domain_rows(test_samples)["in"]
    v = test_samples.hand_vertices[rows][:, None]  # (R, 1, 2, 778, 3): the ground truth as the "generated" grasps
    j = test_samples.hand_joints[rows][:, None]
    out = score_bimanual(v, j, test_samples, rows, sdfs)
    assert set(out) == set(HAND_ROWS)
    for hand in HAND_ROWS:
        assert out[hand]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-3), hand
        assert 0.0 <= out[hand]["cdev_mm"] < 3.0, hand  # the ground truth's own contact pairs: all closer than 3 mm
    assert out["left"]["mrrpe_lo_mm"] == pytest.approx(0.0, abs=1e-3)
    assert out["right"]["mrrpe_ro_mm"] == pytest.approx(0.0, abs=1e-3)
    for k in ("mrrpe_lr_mm", "mrrpe_lo_mm", "mrrpe_ro_mm"):
        assert out["both"][k] == pytest.approx(0.0, abs=1e-3)
    assert out["both"]["sr_precision_pct"] == pytest.approx(100.0)


def test_mrrpe_left_to_right_sees_a_shifted_left_hand(test_samples, sdfs):
    rows = _domain_rows(test_samples)["in"]
    v = test_samples.hand_vertices[rows][:, None].clone()
    j = test_samples.hand_joints[rows][:, None].clone()
    v[:, :, 1] += torch.tensor([0.03, 0.0, 0.0])  # the left hand 3 cm off, the right hand exact
    j[:, :, 1] += torch.tensor([0.03, 0.0, 0.0])
    out = score_bimanual(v, j, test_samples, rows, sdfs)
    assert out["both"]["mrrpe_lr_mm"] == pytest.approx(30.0, abs=1e-2)
    assert out["left"]["mrrpe_lo_mm"] == pytest.approx(30.0, abs=1e-2)
    assert out["right"]["mrrpe_ro_mm"] == pytest.approx(0.0, abs=1e-3)
    assert out["left"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-3)  # root-relative: a shift is no joint error
    assert out["left"]["cdev_mm"] > 20.0 and out["right"]["cdev_mm"] < 3.0


def test_independent_left_hand_is_generated_on_the_mirrored_object(tiny_models, test_samples):
    _, one = tiny_models
    rows = torch.tensor([0])
    cfg = EvalConfig(n_per_condition=2, steps=2)
    v, j, _ = independent_hands_for_conditions(one, test_samples, rows, cfg)
    assert v.shape == (1, 2, 2, 778, 3) and j.shape == (1, 2, 2, 21, 3)
    from clickdiff_lite.evaluate import generate_for_conditions

    mirrored = test_samples.one_hand("left")
    flip = torch.tensor([-1.0, 1.0, 1.0])
    mirrored = type(mirrored)(**{**mirrored.__dict__, "obj_points": mirrored.obj_points * flip,
                                 "obj_normals": mirrored.obj_normals * flip})
    _, vl, _, _ = generate_for_conditions(one, mirrored, rows, cfg)
    assert torch.allclose(v[:, :, 1], vl * flip)


def test_table2_layout_rows_columns_and_paper_figures(tiny_models):
    two, one = tiny_models
    cfg = EvalConfig(n_per_condition=2, max_per_object=1, steps=2, metric_points=N, batch=16)
    report = evaluate_bimanual("synthetic-bimanual", "test", cfg=cfg, model=two, one_hand=one)
    assert set(report.methods) == set(BIMANUAL_METHODS)
    for m in BIMANUAL_METHODS:
        assert set(report.methods[m]) == set(DOMAINS)
        for d in DOMAINS:
            assert set(report.methods[m][d]) == set(HAND_ROWS)
            assert set(TABLE2_KEYS) <= set(report.methods[m][d]["both"])
    text = format_table2(report)
    for label in TABLE2_KEYS.values():
        assert label in text
    for d in DOMAINS:
        for h in HAND_ROWS:
            assert any(line.startswith(f"{d:<7}{h:<7}") for line in text.splitlines()), (d, h)
    assert f"{PAPER_TABLE2['ClickDiff (SCM)'][('in', 'both')][0]:.2f}" in text  # 38.53, the paper's MPJPE
    assert "not comparable one to one" in text and "stand-in hand" in text
    assert "Single-hand table metrics" in text
    back = BimanualReport.from_json(report.write_json(_tmp_json()))
    assert back.methods.keys() == report.methods.keys()


def _tmp_json():
    import tempfile
    from pathlib import Path

    return Path(tempfile.mkdtemp()) / "table2.json"


def test_arctic_without_its_folder_names_the_variable(monkeypatch, capsys):
    from clickdiff_lite.cli import main
    from clickdiff_lite.errors import DataError

    monkeypatch.delenv("CLICKDIFF_ARCTIC_DIR", raising=False)
    with pytest.raises(DataError, match="CLICKDIFF_ARCTIC_DIR"):
        evaluate_bimanual("arctic")
    assert main(["eval", "--data", "arctic", "--n-per-condition", "1", "--max-per-object", "1"]) == 2
    assert "CLICKDIFF_ARCTIC_DIR" in capsys.readouterr().err


def test_arctic_frames_in_the_table2_layout(tmp_path, monkeypatch, tiny_models):
    """ARCTIC's raw layout (the fixture of tests/test_arctic.py: a two-part box, mm units): the same evaluation, with
    only in-domain rows (the subject split keeps every object in training)."""
    from test_arctic import _write_contact_fixture

    from clickdiff_lite.data.arctic import ArcticSelection
    from clickdiff_lite.hand import load_hand

    monkeypatch.setenv("CLICKDIFF_CACHE_DIR", str(tmp_path / "cache"))
    root = tmp_path / "arctic"
    _write_contact_fixture(root, load_hand("right"), load_hand("left"))
    two, one = tiny_models
    cfg = EvalConfig(n_per_condition=2, max_per_object=None, steps=2, metric_points=N, batch=16)
    report = evaluate_bimanual("arctic", "test", cfg=cfg, model=two, one_hand=one, root=root,
                               selection=ArcticSelection(frame_step=1))
    for m in BIMANUAL_METHODS:
        assert list(report.methods[m]) == ["in"] and set(report.methods[m]["in"]) == set(HAND_ROWS)
        assert report.methods[m]["in"]["both"]["n_conditions"] > 0
    text = format_table2(report)
    assert "only in-domain rows" in text and not any(line.startswith("out ") for line in text.splitlines())
