"""clickdiff_lite.models.cvae: the GrabNet-style CVAE baseline (issue 15, Deliver 2) overfits one batch through
the project's training loop, round-trips through its checkpoint, samples with ClickDiff's interface from a seed,
and reads only the batch fields it declares."""
from __future__ import annotations

import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.models.cvae import CVAEConfig, GraspCVAE
from clickdiff_lite.train import TensorBatchSource, TrainConfig, train

torch.set_num_threads(1)
N = 64


@pytest.fixture(scope="module")
def batch(toy):
    s = toy(4, N, 3)
    return {k: getattr(s, k) for k in ("obj_points", "mano", "hand_vertices")}


def _cvae(hand, batch, **kw):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return GraspCVAE(n_points=N, hand=hand, **kw).fit_normalizer(batch["mano"])


def test_the_cvae_overfits_one_batch(hand, batch, tmp_path):
    model = _cvae(hand, batch, lambda_kl=1e-4)
    cfg = TrainConfig.preset("quick", module="cvae", n_points=N, batch_size=4, steps=300, lr=3e-3, warmup_steps=10,
                             ema_decay=0.0, log_every=10, ckpt_every=1000, augment=False, out_dir=str(tmp_path / "r"))
    res = train(cfg, model, TensorBatchSource(batch), progress=False)
    first, last = res.history[0], res.history[-1]
    assert last["L_R"] < 0.1 * first["L_R"] and last["L_V"] < 0.2 * first["L_V"], (first, last)
    # the posterior mean decodes each training grasp back: vertices within a few mm of the ground truth
    with torch.no_grad():
        mu, _ = model.encode(batch["obj_points"], batch["mano"])
        verts = hand(model.decode(batch["obj_points"], mu)).vertices
    assert (verts - batch["hand_vertices"]).norm(dim=-1).mean() < 0.006

    # the checkpoint rebuilds the same model (EMA decay 0: the EMA weights are the trained ones)
    again = GraspCVAE.from_checkpoint(res.checkpoint, hand=hand)
    g = lambda: torch.Generator().manual_seed(7)  # noqa: E731
    torch.testing.assert_close(again.sample(batch["obj_points"], g()), model.eval().sample(batch["obj_points"], g()))


def test_sampling_has_clickdiffs_interface_and_is_seeded(hand, batch):
    model = _cvae(hand, batch).eval()
    heat, a = model.sample_batch(batch["obj_points"], None, generator=torch.Generator().manual_seed(1))
    _, b = model.sample_batch(batch["obj_points"], None, generator=torch.Generator().manual_seed(1))
    _, c = model.sample_batch(batch["obj_points"], None, generator=torch.Generator().manual_seed(2))
    assert heat is None and a.shape == (4, 61) and torch.equal(a, b) and not torch.equal(a, c)
    assert model.semantic is None and model.n_points == N and model.hand() is hand


def test_declared_fields_and_bad_inputs(hand, batch):
    assert GraspCVAE(n_points=N, hand=hand).batch_fields == ("obj_points", "mano", "hand_vertices")
    no_v = _cvae(hand, batch, lambda_v=0.0)
    assert no_v.batch_fields == ("obj_points", "mano")
    loss, logs = no_v.training_loss({k: batch[k] for k in no_v.batch_fields}, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss) and set(logs) == {"L_R", "KL"}
    with pytest.raises(InputError, match="not fitted"):
        GraspCVAE(n_points=N, hand=hand).training_loss(batch, torch.Generator().manual_seed(0))
    with pytest.raises(InputError, match="latent_dim"):
        CVAEConfig(latent_dim=0)
    with pytest.raises(InputError, match="obj_points"):
        no_v.sample(batch["obj_points"][0])
