"""clickdiff_lite.pipeline and the model-side names it relies on: the batch fields each module declares (checked
before the first step; training_loss reads exactly those), the widget adapter, and the renamed or typed config
fields (old checkpoints and old keyword names keep working)."""
from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from _toy_grasps import toy_samples
from clickdiff_lite.errors import CheckpointError, InputError
from clickdiff_lite.grasps import GenerateFn, Grasps
from clickdiff_lite.models.contact_module import ContactModule, ContactModuleConfig
from clickdiff_lite.models.denoisers import FlatSemanticDenoiser
from clickdiff_lite.models.dual import ClickDiff
from clickdiff_lite.models.semantic_module import SemanticModule
from clickdiff_lite.pipeline import KnnBatchSource, build_module, train_module, widget_generate_fn
from clickdiff_lite.train import (TensorBatchSource, TrainConfig, check_batch_fields, resume_differences, train,
                                  upgrade_config_dict)

torch.set_num_threads(1)
N, T = 64, 20


@pytest.fixture(scope="module")
def samples(hand):
    return toy_samples(hand, s=6, n=N, seed=0)


class StrictBatch(dict):
    """A batch that records which fields are read and refuses any field it does not hold."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.read = set()

    def __getitem__(self, k):
        self.read.add(k)
        return super().__getitem__(k)

    def get(self, k, default=None):
        self.read.add(k)
        return super().get(k, default)

    def __contains__(self, k):
        self.read.add(k)
        return super().__contains__(k)


SEMANTIC_VARIANTS = [dict(condition=c) for c in ("scm", "bm", "gm", "none")] + [dict(condition="scm", lambda_beta=0.0)]
CONTACT_VARIANTS = [dict(), dict(use_contact_map=False), dict(lambda_beta=0.0), dict(lambda_theta=0.0),
                    dict(lambda_beta=0.0, lambda_theta=0.0, use_contact_map=False)]


def _modules(hand, samples):
    for kw in SEMANTIC_VARIANTS:
        yield SemanticModule(n_points=N, timesteps=T, **kw)
    for kw in CONTACT_VARIANTS:
        yield ContactModule(n_points=N, timesteps=T, hand=hand, **kw).fit_normalizer(samples.mano)


# ------------------------------------------------------------------------------------------- batch fields
def test_training_loss_reads_exactly_the_declared_fields(hand, samples):
    full = samples.tensors()
    for module in _modules(hand, samples):
        declared = set(module.batch_fields)
        assert declared <= set(full), (type(module).__name__, declared)
        batch = StrictBatch({k: full[k][:3] for k in declared})  # exactly the declared fields
        loss, _ = module.training_loss(batch, torch.Generator().manual_seed(0))
        assert torch.isfinite(loss)
        assert batch.read - set(module.optional_batch_fields) == declared, (module.config, batch.read)


def test_declared_fields_follow_the_config(hand):
    assert SemanticModule(n_points=N).batch_fields == ("obj_points", "contact_heatmap", "binary", "scm")
    assert SemanticModule(n_points=N, condition="gm").batch_fields[-1] == "gaussian"
    assert "binary" not in SemanticModule(n_points=N, condition="none", lambda_beta=0.0).batch_fields
    con = ContactModule(n_points=N, hand=hand)
    assert con.batch_fields == ("obj_points", "mano", "contact_heatmap", "hand_vertices", "scm")
    base = ContactModule(n_points=N, hand=hand, use_contact_map=False, lambda_theta=0.0)
    assert base.batch_fields == ("obj_points", "mano", "hand_vertices")


def test_a_missing_field_fails_at_set_up_naming_it(samples, tmp_path):
    class NoBatches(TensorBatchSource):
        def batch(self, *a, **k):
            raise AssertionError("a batch was drawn: the check came too late")

    tensors = {k: v for k, v in samples.tensors().items() if k in ("obj_points", "contact_heatmap", "scm")}
    cfg = TrainConfig.preset("quick", module="semantic", n_points=N, batch_size=2, steps=2, timesteps=T,
                             out_dir=str(tmp_path / "run"))
    module = build_module(cfg)
    with pytest.raises(InputError, match=r"\['binary'\]") as e:
        train(cfg, module, NoBatches(tensors), progress=False)
    assert "SemanticModule" in str(e.value) and "batch_fields" in str(e.value)
    assert not (tmp_path / "run" / "last.pt").exists()
    with pytest.raises(InputError, match="binary"):  # through the kNN wrapper too
        check_batch_fields(module, KnnBatchSource(TensorBatchSource(tensors), samples.obj_points, 4))


def test_a_source_without_fields_is_checked_on_its_first_batch(samples, tmp_path):
    class Plain:
        def __len__(self):
            return len(samples)

        def batch(self, indices, generator, device):
            return {"obj_points": samples.obj_points[indices], "mano": samples.mano[indices]}

    cfg = TrainConfig.preset("quick", module="semantic", n_points=N, batch_size=2, steps=2, timesteps=T,
                             out_dir=str(tmp_path / "run"))
    with pytest.raises(InputError, match=r"\['contact_heatmap', 'binary', 'scm'\], which the first batch"):
        train(cfg, build_module(cfg), Plain(), progress=False)


def test_train_module_sends_the_declared_fields(samples, hand, tmp_path, monkeypatch):
    import clickdiff_lite.data.dataset as dataset

    seen = []
    orig = dataset.GraspBatchSource.batch

    def spy(self, *a, **k):
        out = orig(self, *a, **k)
        seen.append(set(out))
        return out

    monkeypatch.setattr(dataset.GraspBatchSource, "batch", spy)
    cfg = TrainConfig.preset("quick", module="contact", use_contact_map=False, lambda_theta=0.0, n_points=N,
                             batch_size=2, steps=1, warmup_steps=0, log_every=1, timesteps=T,
                             out_dir=str(tmp_path / "c"))
    res = train_module(cfg, samples, hand=hand, progress=False)
    assert seen and seen[0] == {"obj_points", "mano", "hand_vertices"} == set(res.model.batch_fields)


# ---------------------------------------------------------------------------------------------- the widget
def test_widget_generate_fn_returns_grasps_with_the_hand_mesh_and_label(samples, hand):
    torch.manual_seed(0)
    model = ClickDiff(SemanticModule(n_points=N, timesteps=T).eval(),
                      ContactModule(n_points=N, timesteps=T, hand=hand).fit_normalizer(samples.mano).eval())
    gen = widget_generate_fn(model, steps=2)
    assert gen.label == "ClickDiff (in-memory checkpoint)" and gen.model is model
    pts, scm = samples.obj_points[0].numpy(), samples.scm[0].numpy()
    out = gen(pts, scm, 2, 3)
    assert isinstance(out, Grasps) and isinstance(gen, GenerateFn) and out.label == gen.label
    assert out.faces.shape == (1538, 3) and out.finger_labels.shape == out.scm_labels.shape == (778,)
    assert out.mano.shape == (2, 61) and out.joints.shape == (2, 21, 3) and out.contact_maps.shape == (2, N)
    # the demo's way of choosing (best of 4 refined candidates, strict refinement) unless told otherwise
    from clickdiff_lite.demo import demo_generate_kwargs

    ref = model.generate(pts, scm, 2, seed=3, steps=2, **demo_generate_kwargs())
    assert np.allclose(out.vertices, ref.vertices, atol=1e-6) and out.info["steps"] == 2 and out.seconds > 0
    assert out.info["best_of"] == 4 and out.info["rank"] == "refined"
    one = widget_generate_fn(model, steps=2, best_of=1)(pts, scm, 2, 3)
    assert np.allclose(one.vertices, model.generate(pts, scm, 2, seed=3, steps=2).vertices, atol=1e-6)
    raw = widget_generate_fn(model, steps=2, refine=False)(pts, scm, 2, 3)
    assert not raw.refined and raw.info["best_of"] == 4
    base = ClickDiff(None, ContactModule(n_points=N, timesteps=T, hand=hand, use_contact_map=False)
                     .fit_normalizer(samples.mano).eval())
    out = widget_generate_fn(base, steps=2)(pts, None, 2, 0)
    assert out.contact_maps is None and out.vertices.shape == (2, 778, 3)


def test_widget_generate_fn_from_a_folder(tmp_path, monkeypatch):
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    if (bundled_checkpoint_dir("synthetic") / "semantic_scm.pt").is_file():
        assert widget_generate_fn("synthetic").label == "ClickDiff (synthetic checkpoint)"
    with pytest.raises(CheckpointError, match="semantic_scm.pt"):
        widget_generate_fn(tmp_path / "nowhere")


# ------------------------------------------------------------------------ one name, one meaning; typed fields
def test_typed_train_config_fields_reach_the_modules(hand):
    cfg = TrainConfig.preset("quick", module="semantic", n_points=N, timesteps=T, denoiser="flat",
                             net={"hidden": 32})
    sem = build_module(cfg)
    assert isinstance(sem.net, FlatSemanticDenoiser) and sem.net_config.hidden == 32
    con = build_module(dataclasses.replace(cfg, module="contact", unit=0.001, net={}, use_contact_map=False),
                       hand=hand)
    assert con.config.unit == 0.001 and not con.use_contact_map


def test_old_train_config_layouts_still_load():
    old = TrainConfig().to_dict()
    for k in ("denoiser", "net", "unit", "use_contact_map"):
        old.pop(k)
    old.update(extra={"denoiser": "flat", "net": {"hidden": 16}, "unit": 0.02})
    cfg = TrainConfig.from_dict(old)
    assert (cfg.denoiser, cfg.net, cfg.unit) == ("flat", {"hidden": 16}, 0.02)
    assert resume_differences(old, cfg) == []
    old_contact = dict(old, module="contact", condition="none", extra={})
    cfg = TrainConfig.from_dict(old_contact)
    assert cfg.use_contact_map is False and cfg.condition == "scm"
    assert resume_differences(old_contact, cfg) == []
    assert upgrade_config_dict(dict(old, module="contact", condition="scm"))["use_contact_map"] is True
    with pytest.deprecated_call():
        assert TrainConfig.preset("quick", extra={"unit": 0.05}).unit == 0.05


def test_the_contact_module_has_no_condition_only_use_contact_map():
    with pytest.deprecated_call():
        cfg = TrainConfig.preset("quick", module="contact", condition="none")
    assert cfg.use_contact_map is False and cfg.condition == "scm"
    with pytest.deprecated_call():
        assert TrainConfig.preset("quick", module="contact", condition="map").use_contact_map is True
    with pytest.raises(InputError, match="contact module's condition"):
        TrainConfig.preset("quick", module="contact", condition="gm")
    assert ContactModuleConfig.from_dict({"use_contact": False}).use_contact_map is False  # old checkpoints
    with pytest.deprecated_call():
        con = ContactModule(n_points=N, use_contact=False)
    assert con.use_contact_map is False
    with pytest.deprecated_call():
        assert con.use_contact is False


def test_the_bundled_checkpoints_load_and_contact_file(tmp_path):
    from clickdiff_lite.pipeline import bundled_checkpoint_dir

    folder = bundled_checkpoint_dir("synthetic")
    if not (folder / "contact_none.pt").is_file():
        pytest.skip("the bundled checkpoint is absent")
    base = ClickDiff.from_pretrained(folder, condition="none", contact_file="contact_none.pt")
    assert base.semantic is None and not base.contact.use_contact_map
    with pytest.deprecated_call():
        old = ClickDiff.from_pretrained(folder, condition="none", contact="contact_none.pt")
    assert old.sources == base.sources
    with pytest.raises(TypeError, match="contct"):
        ClickDiff.from_pretrained(folder, contct="contact.pt")


def test_models_import_nothing_above_them():
    """models/ keeps what ClickDiff is: no import of pipeline, data, evaluate, viz, demo or cli (nor private
    names of another model file)."""
    root = Path(__file__).resolve().parents[1] / "clickdiff_lite" / "models"
    banned = ("pipeline", "data", "evaluate", "viz", "demo", "cli", "model_commands")
    for path in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level >= 1:
                mod = (node.module or "").split(".")
                top = mod[0] if node.level == 2 else None
                assert top not in banned, f"{path.name} imports ..{node.module}"
                if node.level == 1:
                    private = [a.name for a in node.names if a.name.startswith("_")]
                    assert not private, f"{path.name} imports private {private} from .{node.module}"


def test_feature_batch_source_precomputes_the_condition_features(toy, hand):
    """The semantic module's proximity features, precomputed once per sample, are the ones it would compute per
    batch (rotation keeps distances; float rounding of the rotated points aside) and give the same loss."""
    import torch

    from clickdiff_lite.data.dataset import GraspBatchSource
    from clickdiff_lite.models.semantic_module import SemanticModule
    from clickdiff_lite.pipeline import FeatureBatchSource

    s = toy(4, 64, 5)
    m = SemanticModule(n_points=64, timesteps=10)
    src = FeatureBatchSource(GraspBatchSource(s, augment=True, hand=hand, fields=list(m.batch_fields)), s, m)
    assert "cond_features" in src.fields
    b = src.batch(torch.arange(3), torch.Generator().manual_seed(0), "cpu")
    direct = m.condition_features(b["obj_points"], m.condition_from_batch(b))
    assert b["cond_features"].shape == (3, 64, 10) and float((direct - b["cond_features"]).abs().max()) < 2e-3
    with_f = m.training_loss(b, torch.Generator().manual_seed(1))[0]
    without = m.training_loss({k: v for k, v in b.items() if k != "cond_features"}, torch.Generator().manual_seed(1))[0]
    assert float(with_f) == pytest.approx(float(without), rel=1e-3)
    raw = SemanticModule(n_points=64, timesteps=10, cond_features="raw")
    assert FeatureBatchSource(src.source, s, raw).features is not None  # "raw" features are the condition itself
