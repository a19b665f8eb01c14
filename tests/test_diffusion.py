"""Tests of clickdiff_lite.models.diffusion: the forward process in closed form, the schedules, the DDIM/DDPM step
against DDPM's posterior (Eq. 7), and both samplers on a 2-D Gaussian mixture whose exact x0-posterior-mean
denoiser is known in closed form (no training), with broken samplers that must fail the same check."""
from __future__ import annotations

import math

import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.models.diffusion import (
    NoiseSchedule, ddim_sample, ddpm_sample, randn, sample, sample_timesteps_and_noise, x0_prediction_loss,
)

torch.set_num_threads(1)

# ---------------------------------------------------------------------------------------------------------------
# A 2-D mixture of K isotropic Gaussians (modes on a circle) and its exact denoiser E[x0 | x_t].
# ---------------------------------------------------------------------------------------------------------------
K_MODES = 8
MODE_STD = 0.05
RADIUS = 1.0
MODES = torch.stack([torch.tensor([math.cos(a), math.sin(a)]) * RADIUS
                     for a in torch.arange(K_MODES) * 2 * math.pi / K_MODES])  # (K, 2)


def exact_denoiser(schedule: NoiseSchedule):
    """E[x0 | x_t] for x0 ~ (1/K) sum_k N(mu_k, s^2 I), x_t = sqrt(abar) x0 + sqrt(1-abar) eps.

    x_t | k ~ N(sqrt(abar) mu_k, v I) with v = abar s^2 + 1 - abar; responsibilities w_k = softmax(-|x_t -
    sqrt(abar) mu_k|^2 / 2v); E[x0 | x_t, k] = mu_k + sqrt(abar) s^2 / v (x_t - sqrt(abar) mu_k).
    """
    s2 = MODE_STD ** 2

    def model_fn(x_t, t):
        abar = schedule.alphas_cumprod[t].double()[:, None, None]           # (B,1,1)
        x = x_t.double()[:, None, :]                                         # (B,1,2)
        mu = MODES.double()[None]                                            # (1,K,2)
        v = abar * s2 + 1 - abar
        diff = x - abar.sqrt() * mu                                          # (B,K,2)
        logw = -(diff ** 2).sum(-1) / (2 * v[..., 0])                        # (B,K)
        w = torch.softmax(logw, dim=1)[..., None]
        post = mu + abar.sqrt() * s2 / v * diff
        return (w * post).sum(1).to(x_t.dtype)

    return model_fn


def mode_stats(x: torch.Tensor, radius: float = 4 * MODE_STD):
    """(fraction of samples within ``radius`` of their nearest mode, per-mode fractions (K,), std of the
    samples around their nearest mode, per coordinate)."""
    d = torch.cdist(x.double(), MODES.double())  # (M,K)
    dmin, k = d.min(dim=1)
    near = dmin < radius
    counts = torch.bincount(k[near], minlength=K_MODES).double() / x.shape[0]
    resid = (x.double() - MODES.double()[k])[near]
    return near.double().mean().item(), counts, resid.std().item() if near.sum() > 1 else float("nan")


class BrokenSignSchedule(NoiseSchedule):
    """eps_hat = (x_t + sqrt(abar) x0_hat)/sqrt(1 - abar): the wrong sign inside DDPM Eq. 4 solved for eps.

    (Flipping the sign of the whole eps term would *not* be caught by any distribution check: x_t's noise is
    symmetric, so sqrt(abar) x0 - sqrt(1 - abar) eps has the same law. Such a bug only shows in trajectories.)
    """

    def eps_from_x0(self, x_t, x0, t):
        abar = self._abar(t, x_t)
        return (x_t + abar.sqrt() * x0) / (1 - abar).sqrt()


class BrokenAlphaSchedule(NoiseSchedule):
    """Uses alpha_t instead of alpha-bar_t when recovering eps (a typical DDPM bug)."""

    def eps_from_x0(self, x_t, x0, t):
        if isinstance(t, int):
            a = self.alphas[t].to(x_t)
        else:
            a = self.alphas[t].to(x_t).reshape(-1, *([1] * (x_t.dim() - 1)))
        return (x_t - a.sqrt() * x0) / (1 - a).sqrt()


class NoNoiseSchedule(NoiseSchedule):
    """Forgets the sigma z term of the ancestral step: DDPM collapses onto the modes' centres."""

    def step(self, x_t, x0_hat, t, t_prev, eta=0.0, generator=None, noise=None):
        return super().step(x_t, x0_hat, t, t_prev, eta=eta, generator=generator,
                            noise=torch.zeros_like(x_t))


N_SAMPLES = 2000
RESULTS: dict = {}


def _run(schedule, kind, steps=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = sample(schedule, exact_denoiser(schedule), (N_SAMPLES, 2), kind=kind, steps=steps, generator=g)
    return mode_stats(x)


# ---------------------------------------------------------------------------------------------------------------
# Forward process and schedules
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["linear", "cosine"])
def test_q_sample_moments_match_closed_form(kind):
    sched = NoiseSchedule.make(kind, 1000)
    g = torch.Generator().manual_seed(1)
    M = 100_000
    ts = [0, 10, 250, 500, 999]
    x0_row = torch.tensor([1.5, -0.7, 0.0])
    for t_val in ts:
        x0 = x0_row.expand(M, 3)
        t = torch.full((M,), t_val, dtype=torch.long)
        x_t = sched.q_sample(x0, t, randn(x0.shape, g))
        abar = float(sched.alphas_cumprod[t_val])
        mean_err = (x_t.mean(0) - math.sqrt(abar) * x0_row).abs().max().item()
        var = x_t.var(0)
        # standard errors: mean sqrt((1-abar)/M), variance (1-abar) sqrt(2/M); allow 5 of them.
        assert mean_err < 5 * math.sqrt((1 - abar) / M) + 1e-6, (kind, t_val, mean_err)
        assert (var - (1 - abar)).abs().max().item() < 5 * (1 - abar) * math.sqrt(2 / M) + 1e-7, (kind, t_val, var)


@pytest.mark.parametrize("kind", ["linear", "cosine"])
@pytest.mark.parametrize("T", [1000, 100, 25])
def test_schedules_are_monotone(kind, T):
    s = NoiseSchedule.make(kind, T)
    abar = s.alphas_cumprod.double()
    assert s.betas.shape == (T,)
    assert bool(((s.betas > 0) & (s.betas < 1)).all())
    assert bool((abar > 0).all()) and bool((abar <= 1).all())
    assert bool((abar[1:] < abar[:-1]).all()), "abar must decrease strictly"
    assert abar[-1] < 0.05, "the last step must be (nearly) pure noise"
    b = s.betas.double()
    ab = torch.cumprod(1 - b, 0)
    assert torch.allclose(abar, ab, rtol=1e-6)
    beta_tilde = b[1:] * (1 - ab[:-1]) / (1 - ab[1:])  # DDPM Eq. 7
    assert torch.allclose(s.posterior_variance[1:].double(), beta_tilde, rtol=1e-5)
    if kind == "linear" and T == 1000:
        assert abs(float(s.betas[0]) - 1e-4) < 1e-9 and abs(float(s.betas[-1]) - 0.02) < 1e-9


def test_schedule_validation_and_device_move():
    with pytest.raises(InputError, match="T"):
        NoiseSchedule.linear(0)
    with pytest.raises(InputError, match="cosine"):
        NoiseSchedule.linear(10)  # rescaled betas would exceed 1
    assert NoiseSchedule.cosine(10).T == 10
    with pytest.raises(InputError, match="kind"):
        NoiseSchedule.make("quadratic")
    with pytest.raises(InputError, match="steps"):
        NoiseSchedule.cosine(10).sampling_timesteps("ddim", steps=11)
    s = NoiseSchedule.cosine(10)
    with pytest.raises(InputError, match=r"t must"):
        s.q_sample(torch.zeros(2, 3), torch.tensor([0.5, 1.0]), torch.zeros(2, 3))
    with pytest.raises(InputError, match=r"\[0, T-1"):
        s.q_sample(torch.zeros(2, 3), torch.tensor([0, 10]), torch.zeros(2, 3))
    assert s.to("meta").alphas_cumprod.device.type == "meta"  # buffers move with the module
    assert "alphas_cumprod" not in s.state_dict()                # derived tables are not checkpointed


# ---------------------------------------------------------------------------------------------------------------
# The step
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["linear", "cosine"])
def test_eta1_step_is_the_ddpm_posterior(kind):
    """eta = 1 on consecutive steps == DDPM Eq. 7: mean = c1 x0 + c2 x_t, variance = beta~_t."""
    s = NoiseSchedule.make(kind, 1000)
    g = torch.Generator().manual_seed(0)
    x_t, x0 = randn((4, 7), g, dtype=torch.float64), randn((4, 7), g, dtype=torch.float64)
    for t in [1, 2, 50, 500, 998, 999]:
        b = s.betas.double()[t]
        abar = torch.cumprod(1 - s.betas.double(), 0)
        c1 = abar[t - 1].sqrt() * b / (1 - abar[t])
        c2 = (1 - b).sqrt() * (1 - abar[t - 1]) / (1 - abar[t])
        mean = s.step(x_t, x0, t, t - 1, eta=1.0, noise=torch.zeros_like(x_t))
        assert torch.allclose(mean, c1 * x0 + c2 * x_t, atol=1e-5, rtol=1e-5), t
        sigma = s.step_sigma(t, t - 1, 1.0, x_t)
        assert torch.allclose(sigma ** 2, b * (1 - abar[t - 1]) / (1 - abar[t]), rtol=1e-6), t
    # t_prev = -1 is the clean sample, for any eta
    assert torch.equal(s.step(x_t, x0, 0, -1, eta=1.0, generator=g), x0)
    assert torch.allclose(s.step(x_t, x0, 99, -1, eta=0.0), x0)


def test_step_tensor_timesteps_match_int_timesteps():
    s = NoiseSchedule.cosine(100)
    g = torch.Generator().manual_seed(3)
    x_t, x0, z = randn((3, 5), g), randn((3, 5), g), randn((3, 5), g)
    a = s.step(x_t, x0, 40, 30, eta=0.5, noise=z)
    b = s.step(x_t, x0, torch.full((3,), 40), torch.full((3,), 30), eta=0.5, noise=z)
    assert torch.allclose(a, b, atol=1e-6)


def test_ddim_eta0_is_deterministic_and_seeded_runs_reproduce():
    s = NoiseSchedule.linear(1000)
    fn = exact_denoiser(s)
    x_T = randn((64, 2), torch.Generator().manual_seed(5))
    a = ddim_sample(s, fn, (64, 2), steps=20, x_T=x_T, generator=torch.Generator().manual_seed(1))
    b = ddim_sample(s, fn, (64, 2), steps=20, x_T=x_T, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b)
    c = ddpm_sample(s, fn, (64, 2), steps=100, generator=torch.Generator().manual_seed(7))
    d = ddpm_sample(s, fn, (64, 2), steps=100, generator=torch.Generator().manual_seed(7))
    e = ddpm_sample(s, fn, (64, 2), steps=100, generator=torch.Generator().manual_seed(8))
    assert torch.equal(c, d) and not torch.allclose(c, e)


def test_ddpm_and_ddim_share_one_code_path():
    """DDIM with eta = 1 over all T steps is the DDPM sampler, number for number."""
    s = NoiseSchedule.cosine(200)
    fn = exact_denoiser(s)
    a = ddpm_sample(s, fn, (32, 2), generator=torch.Generator().manual_seed(3))
    b = ddim_sample(s, fn, (32, 2), steps=200, eta=1.0, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b)
    assert s.sampling_timesteps("ddpm") == s.sampling_timesteps("ddim", 200)
    assert s.sampling_timesteps("ddim", 4) == [(199, 149), (149, 99), (99, 49), (49, -1)]
    assert s.sampling_timesteps("ddim", 4, spacing="endpoints") == [(199, 133), (133, 66), (66, 0), (0, -1)]


@pytest.mark.parametrize("kind", ["ddim", "ddpm"])
def test_interleaved_step_loop_reproduces_the_samplers(kind):
    """The Dual Generation Framework's pattern (ClickDiff Eq. 4): two processes stepped in one loop over
    sampling_timesteps / step. When the second model ignores the first's x0 estimate, each chain is exactly
    what the stand-alone sampler gives with the same generator."""
    s = NoiseSchedule.cosine(200)
    fn = exact_denoiser(s)
    steps = 20 if kind == "ddim" else None
    eta = s.default_eta(kind)
    ga, gb = torch.Generator().manual_seed(1), torch.Generator().manual_seed(2)
    a, b = randn((16, 2), ga), randn((16, 2), gb)
    seen_c0 = []
    for t, t_prev in s.sampling_timesteps(kind, steps):
        tb = torch.full((16,), t)
        a0 = fn(a, tb)                                  # "semantic" module: C~0
        a = s.step(a, a0, t, t_prev, eta=eta, generator=ga)
        seen_c0.append(a0)                              # the condition the second module would get
        b0 = fn(b, tb)                                  # "contact" module: M~0 (given C~0, ignored here)
        b = s.step(b, b0, t, t_prev, eta=eta, generator=gb)
    ref_a = sample(s, fn, (16, 2), kind=kind, steps=steps, generator=torch.Generator().manual_seed(1))
    ref_b = sample(s, fn, (16, 2), kind=kind, steps=steps, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, ref_a) and torch.equal(b, ref_b)
    assert len(seen_c0) == (20 if kind == "ddim" else 200)


def test_sampler_passes_batch_timesteps_and_clips():
    s = NoiseSchedule.linear(50)
    seen = []

    def fn(x_t, t):
        seen.append((t.dtype, tuple(t.shape), int(t[0])))
        return torch.full_like(x_t, 5.0)

    out = ddim_sample(s, fn, (3, 4), steps=5, clip_x0=(0.0, 1.0), generator=torch.Generator().manual_seed(0))
    assert seen[0] == (torch.long, (3,), 49) and len(seen) == 5
    assert torch.allclose(out, torch.ones(3, 4))  # last step returns the clipped x0_hat


# ---------------------------------------------------------------------------------------------------------------
# Mode recovery on the 2-D mixture
# ---------------------------------------------------------------------------------------------------------------
MIN_FRACTION = 0.9         # of samples within 4 mode-stds of a mode
MIN_MODE_SHARE = 0.5 / K_MODES  # every mode gets at least half its fair share


@pytest.mark.parametrize("schedule_kind", ["linear", "cosine"])
@pytest.mark.parametrize("kind,steps", [("ddpm", None), ("ddim", 50), ("ddim", 100)])
def test_samplers_recover_the_mixture_modes(schedule_kind, kind, steps):
    s = NoiseSchedule.make(schedule_kind, 1000)
    frac, counts, spread = _run(s, kind, steps)
    RESULTS[(schedule_kind, kind, steps)] = (frac, counts.min().item(), spread)
    assert frac > MIN_FRACTION, (frac, counts)
    assert counts.min() > MIN_MODE_SHARE, counts
    if kind == "ddpm":
        # the ancestral sampler reproduces the modes' width, not just their centres
        assert 0.8 * MODE_STD < spread < 1.2 * MODE_STD, spread


@pytest.mark.parametrize("broken,kind,steps", [
    (BrokenSignSchedule, "ddim", 50),
    (BrokenSignSchedule, "ddpm", None),
    (BrokenAlphaSchedule, "ddim", 50),
    (BrokenAlphaSchedule, "ddpm", None),
])
def test_broken_samplers_fail_the_mode_check(broken, kind, steps):
    s = broken(NoiseSchedule.linear(1000).betas.double(), kind="linear")
    frac, counts, spread = _run(s, kind, steps)
    RESULTS[(broken.__name__, kind, steps)] = (frac, counts.min().item(), spread)
    passes = frac > MIN_FRACTION and counts.min() > MIN_MODE_SHARE
    if kind == "ddpm" and passes:
        passes = 0.8 * MODE_STD < spread < 1.2 * MODE_STD
    assert not passes, (broken.__name__, kind, frac, counts, spread)


def test_ddpm_without_noise_fails_the_width_check():
    s = NoNoiseSchedule(NoiseSchedule.linear(1000).betas.double(), kind="linear")
    frac, counts, spread = _run(s, "ddpm")
    RESULTS[("NoNoiseSchedule", "ddpm", None)] = (frac, counts.min().item(), spread)
    assert not (0.8 * MODE_STD < spread < 1.2 * MODE_STD), spread


# ---------------------------------------------------------------------------------------------------------------
# Training objective
# ---------------------------------------------------------------------------------------------------------------
def test_x0_prediction_loss_and_timestep_draws():
    s = NoiseSchedule.linear(1000)
    g = torch.Generator().manual_seed(0)
    x0 = randn((4096, 2), g) * 0.1
    t, noise = sample_timesteps_and_noise(s, x0, torch.Generator().manual_seed(4))
    t2, noise2 = sample_timesteps_and_noise(s, x0, torch.Generator().manual_seed(4))
    assert torch.equal(t, t2) and torch.equal(noise, noise2)
    assert t.dtype == torch.long and int(t.min()) >= 0 and int(t.max()) <= 999
    assert abs(t.double().mean().item() - 499.5) < 15  # uniform: sd of the mean is 289/64 = 4.5

    out = x0_prediction_loss(s, lambda x_t, tt: x_t * 0.0, x0, t=t, noise=noise)
    assert torch.allclose(out.loss, (x0 ** 2).mean()) and out.per_sample.shape == (4096,)
    assert torch.equal(out.x_t, s.q_sample(x0, t, noise))
    # The exact denoiser of x0 ~ N(0, s^2 I), E[x0|x_t] = sqrt(abar) s^2/v x_t with v = abar s^2 + 1 - abar, has
    # the closed-form loss E_t[s^2 (1 - abar)/v]; x0_hat keeps its graph so callers can add losses on it.
    w = torch.zeros((), requires_grad=True)
    s2 = 0.01

    def shrink(x_t, tt):
        abar = s.alphas_cumprod[tt][:, None]
        return (abar.sqrt() * s2 / (abar * s2 + 1 - abar)) * x_t * (1 + w)

    exact = x0_prediction_loss(s, shrink, x0, t=t, noise=noise)
    abar = s.alphas_cumprod[t].double()
    expected = (s2 * (1 - abar) / (abar * s2 + 1 - abar)).mean().item()
    assert abs(exact.loss.item() - expected) < 0.03 * expected, (exact.loss.item(), expected)
    assert abs(out.loss.item() - s2) < 0.05 * s2
    exact.x0_hat.sum().backward()
    assert w.grad is not None


def test_report_numbers():
    """Print the mode-recovery numbers collected above (shown with ``pytest -s``)."""
    for key, (frac, min_share, spread) in RESULTS.items():
        print(f"\n  {key}: within-4sd fraction {frac:.3f}, smallest mode share {min_share:.3f}, "
              f"spread {spread / MODE_STD:.2f} x mode std", end="")
    print()
