"""The training loop: exact resume, DDP on 2 CPU processes (gloo), atomic checkpoints, presets."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
import torch
from torch import nn

from clickdiff_lite.errors import CheckpointError, InputError
from clickdiff_lite.train import (TensorBatchSource, TrainConfig, batch_indices, load_checkpoint, save_checkpoint,
                                  train)

TOY = '''
import torch
from torch import nn

class Toy(nn.Module):
    """y = w.x + noise, with the noise drawn from the step generator (like diffusion noise)."""
    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.net = nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 1))

    def training_loss(self, batch, generator):
        noise = 0.01 * torch.randn(batch["x"].shape[0], 1, generator=generator).to(batch["x"].device)
        loss = ((self.net(batch["x"]) - batch["y"] - noise) ** 2).mean()
        return loss, {"mse": loss.detach()}

def toy_data(n=96):
    g = torch.Generator().manual_seed(1)
    x = torch.randn(n, 4, generator=g)
    return {"x": x, "y": x @ torch.tensor([[1.0], [-2.0], [0.5], [3.0]])}
'''
exec(TOY)  # defines Toy and toy_data here; the DDP test writes the same text to a file


def _cfg(tmp_path, name, **kw):
    base = dict(steps=30, batch_size=16, lr=1e-2, warmup_steps=0, ckpt_every=10, log_every=5, seed=3,
                out_dir=str(tmp_path / name), device="cpu")
    base.update(kw)
    return TrainConfig.preset("quick", **base)


def _params(model):
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def test_training_reduces_loss(tmp_path):
    res = train(_cfg(tmp_path, "a", steps=200, lr=3e-2), Toy(), TensorBatchSource(toy_data()), progress=False)
    first, last = res.history[0]["loss"], res.history[-1]["loss"]
    print(f"toy loss {first:.4f} -> {last:.4f}")
    assert last < 0.1 * first


def test_resume_is_exact(tmp_path):
    data = TensorBatchSource(toy_data())
    full = train(_cfg(tmp_path, "full"), Toy(), data, progress=False)
    # stop after 20 steps (checkpoint at 20), then resume the same run to 30
    train(_cfg(tmp_path, "split"), Toy(), data, progress=False, stop_after=17)  # interrupted; last checkpoint: 17
    resumed = train(_cfg(tmp_path, "split"), Toy(), data, progress=False)
    a, b = _params(full.model), _params(resumed.model)
    for k in a:
        assert torch.equal(a[k], b[k]), f"parameter {k} differs after resume"
    assert [r["step"] for r in resumed.history] == [r["step"] for r in full.history]
    state = load_checkpoint(tmp_path / "split" / "last.pt")
    assert state["step"] == 30 and state["config"]["steps"] == 30


def test_batch_indices_cover_each_epoch():
    n, b = 10, 4
    seen = torch.cat([batch_indices(0, s, n, b) for s in range(5)])  # 20 draws = 2 epochs
    assert sorted(seen[:10].tolist()) == list(range(10)) and sorted(seen[10:].tolist()) == list(range(10))
    assert torch.equal(batch_indices(0, 3, n, b), batch_indices(0, 3, n, b))
    assert not torch.equal(batch_indices(0, 0, n, b), batch_indices(1, 0, n, b))


def test_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="could not be read"):
        load_checkpoint(bad)
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a clickdiff_lite checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    p = save_checkpoint(tmp_path / "ok.pt", Toy(), TrainConfig())
    assert load_checkpoint(p)["module"] == "semantic"
    assert not list(tmp_path.glob(".*.tmp")), "atomic write left a temporary file"


def test_presets():
    paper = TrainConfig.preset("paper")
    assert (paper.lr, paper.betas, paper.batch_size, paper.steps, paper.n_points) == (1e-5, (0.9, 0.999), 256, 600_000, 2048)
    assert (paper.lambda_alpha, paper.lambda_beta, paper.lambda_theta, paper.timesteps) == (2.0, 0.5, 1.0, 1000)
    with pytest.raises(InputError, match="preset"):
        TrainConfig.preset("huge")
    with pytest.raises(InputError, match="unknown TrainConfig field"):
        TrainConfig.preset("quick", stepz=3)


def test_ddp_two_cpu_processes_match_single_process(tmp_path):
    """torchrun with 2 gloo processes, each on half of the global batch, follows the 1-process run."""
    script = tmp_path / "ddp_toy.py"
    script.write_text(TOY + textwrap.dedent(f'''
        import sys, torch
        from clickdiff_lite.train import TensorBatchSource, TrainConfig, train
        cfg = TrainConfig.preset("quick", steps=12, batch_size=16, lr=1e-2, warmup_steps=0, ckpt_every=6,
                                 log_every=3, seed=3, device="cpu", out_dir=sys.argv[1])
        res = train(cfg, Toy(), TensorBatchSource(toy_data()), progress=False)
        if res.checkpoint is not None:
            torch.save(res.model.state_dict(), sys.argv[1] + "/final.pt")
    '''))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.getcwd()}
    single, multi = tmp_path / "single", tmp_path / "multi"
    subprocess.run([sys.executable, str(script), str(single)], check=True, env=env, timeout=120)
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29517",
                        str(script), str(multi)], env=env, timeout=180, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    a, b = torch.load(single / "final.pt"), torch.load(multi / "final.pt")
    worst = max(float((a[k] - b[k]).abs().max()) for k in a)
    print(f"DDP(2 procs) vs 1 proc: max parameter difference {worst:.2e}")
    assert worst < 1e-5
