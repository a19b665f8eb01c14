"""Gaussian diffusion for x0-predicting networks, independent of any network.

References (equation numbers are the papers'):

- DDPM: Ho, Jain, Abbeel, "Denoising Diffusion Probabilistic Models", NeurIPS 2020 (arXiv:2006.11239).
- DDIM: Song, Meng, Ermon, "Denoising Diffusion Implicit Models", ICLR 2021 (arXiv:2010.02502).
- Cosine schedule: Nichol, Dhariwal, "Improved Denoising Diffusion Probabilistic Models", ICML 2021
  (arXiv:2102.09672), Eq. 17.
- ClickDiff (the paper this package reproduces), Sec. 4.2: both modules predict the clean sample directly,
  ``C~0 = CGM(C~n | SCM, O)`` (Eq. 2) and ``M~0 = CGM(M~n | C~0, O)`` (Eq. 3), trained with
  ``L_R = ||x~ - x||^2`` (Eqs. 6-7) on that prediction, T = 1000.

Indexing: timesteps are 0-based, ``t in {0, ..., T-1}``; our ``t`` is DDPM's ``t + 1``. ``alphas_cumprod[t]``
is DDPM's ``abar_{t+1} = prod_{s<=t} (1 - beta_s)``, and ``t_prev = -1`` means "clean", with ``abar_{-1} = 1``.

One code path: :meth:`NoiseSchedule.step` is the generalised DDIM update (DDIM Eq. 12 with sigma from Eq. 16).
With ``eta = 1`` on consecutive timesteps it *is* the DDPM ancestral step (posterior mean DDPM Eq. 7, variance
``beta~_t``); with ``eta = 0`` it is the deterministic DDIM step. :func:`sample` (and :func:`ddpm_sample`,
:func:`ddim_sample`) are loops over :meth:`NoiseSchedule.sampling_timesteps` and :meth:`NoiseSchedule.step`, and
the Dual Generation Framework (ClickDiff Eq. 4) interleaves two such loops step by step::

    for t, t_prev in sched.sampling_timesteps("ddim", steps=50):
        c0 = semantic(c_t, t)                         # C~0 = CGM_seman(C~n | SCM, O)
        c_t = sched.step(c_t, c0, t, t_prev, eta=0.0, generator=g)
        m0 = contact(m_t, t, c0)                      # M~0 = CGM_cont(M~n | C~0, O)
        m_t = sched.step(m_t, m0, t, t_prev, eta=0.0, generator=g)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import torch
from torch import Tensor, nn

from ..errors import InputError

__all__ = [
    "NoiseSchedule",
    "linear_betas",
    "cosine_betas",
    "randn",
    "sample_timesteps_and_noise",
    "X0Prediction",
    "x0_prediction_loss",
    "sample",
    "ddpm_sample",
    "ddim_sample",
]

#: A model that predicts the clean sample: ``model_fn(x_t (B, ...), t (B,) int64) -> x0_hat (B, ...)``.
ModelFn = Callable[[Tensor, Tensor], Tensor]


# ----------------------------------------------------------------------------------------------------------------
# Randomness: every draw takes a torch.Generator (draws happen on the generator's device, then move to the target
# device, so a CPU generator gives the same numbers whatever device the model runs on).
# ----------------------------------------------------------------------------------------------------------------
def randn(shape: Sequence[int], generator: Optional[torch.Generator] = None, *, device=None,
          dtype: torch.dtype = torch.float32) -> Tensor:
    """Standard normal tensor of ``shape`` drawn from ``generator`` (or torch's global RNG when None).

    The numbers are drawn on the generator's device and moved to ``device``, so a seeded CPU generator is
    reproducible across CPU and CUDA models.
    """
    gen_device = generator.device if generator is not None else torch.device("cpu")
    z = torch.randn(tuple(shape), generator=generator, device=gen_device, dtype=torch.float32)
    return z.to(device=device if device is not None else gen_device, dtype=dtype)


def _randint(high: int, n: int, generator: Optional[torch.Generator], device) -> Tensor:
    gen_device = generator.device if generator is not None else torch.device("cpu")
    return torch.randint(0, high, (n,), generator=generator, device=gen_device).to(device)


# ----------------------------------------------------------------------------------------------------------------
# Schedules
# ----------------------------------------------------------------------------------------------------------------
def linear_betas(T: int, beta_start: float = 1e-4, beta_end: float = 0.02) -> Tensor:
    """DDPM's linear schedule (Ho et al. Sec. 4: beta from 1e-4 to 0.02 over T = 1000), rescaled by 1000/T so that
    any T covers the same total noise. Returns (T,) float64."""
    scale = 1000.0 / T
    if scale * beta_end >= 1.0:
        raise InputError(f"the linear schedule rescaled to T={T} steps has beta_end = {scale * beta_end:.3g} >= 1 "
                         f"(betas are scaled by 1000/T). Use T >= {math.floor(1000 * beta_end) + 1} or the cosine "
                         "schedule, which works for any T.")
    return torch.linspace(scale * beta_start, scale * beta_end, T, dtype=torch.float64)


def cosine_betas(T: int, s: float = 0.008, max_beta: float = 0.999) -> Tensor:
    """Nichol & Dhariwal's cosine schedule (Improved DDPM Eq. 17): ``abar(t) = f(t)/f(0)``,
    ``f(t) = cos(((t/T + s)/(1 + s)) * pi/2)^2``, ``beta_t = 1 - abar(t)/abar(t-1)`` clipped to ``max_beta``.
    Returns (T,) float64."""
    steps = torch.arange(T + 1, dtype=torch.float64) / T
    f = torch.cos((steps + s) / (1 + s) * math.pi / 2) ** 2
    abar = f / f[0]
    betas = 1 - abar[1:] / abar[:-1]
    return betas.clamp(0.0, max_beta)


def _broadcast(coef: Tensor, x: Tensor) -> Tensor:
    """(B,) coefficients -> (B, 1, ..., 1) so they broadcast against ``x`` (B, ...)."""
    return coef.to(device=x.device, dtype=x.dtype).reshape(-1, *([1] * (x.dim() - 1)))


class NoiseSchedule(nn.Module):
    """The forward process ``q(x_t | x_0)`` of a discrete Gaussian diffusion and its generalised reverse step.

    Build with :meth:`linear`, :meth:`cosine` or :meth:`make`. The tables are non-persistent buffers (they are
    derived from ``kind`` and ``T``, so checkpoints store those two instead), moved by ``.to(device)``:

    ============================  =========================================  ==============================
    ``betas`` (T,)                beta_t                                      DDPM Eq. 2
    ``alphas`` (T,)               alpha_t = 1 - beta_t                        DDPM Sec. 2
    ``alphas_cumprod`` (T,)       abar_t = prod_{s<=t} alpha_s                DDPM Eq. 4
    ``alphas_cumprod_prev`` (T,)  abar_{t-1} (1 at t = 0)
    ``sqrt_alphas_cumprod``       sqrt(abar_t)                                mean of q(x_t | x_0)
    ``sqrt_one_minus_alphas_cumprod``  sqrt(1 - abar_t)                       std of q(x_t | x_0)
    ``posterior_variance`` (T,)   beta~_t = (1 - abar_{t-1})/(1 - abar_t) beta_t   DDPM Eq. 7
    ============================  =========================================  ==============================
    """

    def __init__(self, betas: Tensor, kind: str = "custom"):
        super().__init__()
        betas = torch.as_tensor(betas, dtype=torch.float64).flatten()
        if betas.numel() < 1 or not bool(((betas > 0) & (betas < 1)).all()):
            raise InputError(f"betas must be a non-empty 1-D tensor with every value in (0, 1), got "
                             f"{betas.numel()} values in [{betas.min().item() if betas.numel() else 'nan'}, "
                             f"{betas.max().item() if betas.numel() else 'nan'}]. Use NoiseSchedule.linear(T) "
                             "or NoiseSchedule.cosine(T).")
        self.kind = kind
        self.T = int(betas.numel())
        alphas = 1.0 - betas
        abar = torch.cumprod(alphas, dim=0)
        abar_prev = torch.cat([torch.ones(1, dtype=torch.float64), abar[:-1]])
        # float64 master copy on the CPU for the step coefficients of integer timesteps (exact to ~1e-16).
        self._abar64 = abar.clone()
        tables = {
            "betas": betas,
            "alphas": alphas,
            "alphas_cumprod": abar,
            "alphas_cumprod_prev": abar_prev,
            "sqrt_alphas_cumprod": abar.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1 - abar).sqrt(),
            "posterior_variance": betas * (1 - abar_prev) / (1 - abar),
        }
        for name, value in tables.items():
            self.register_buffer(name, value.to(torch.float32), persistent=False)

    # -- constructors ------------------------------------------------------------------------------------------
    @classmethod
    def linear(cls, T: int = 1000, beta_start: float = 1e-4, beta_end: float = 0.02) -> "NoiseSchedule":
        """DDPM's linear schedule, see :func:`linear_betas`."""
        return cls(linear_betas(_check_T(T), beta_start, beta_end), kind="linear")

    @classmethod
    def cosine(cls, T: int = 1000, s: float = 0.008) -> "NoiseSchedule":
        """Nichol & Dhariwal's cosine schedule, see :func:`cosine_betas`."""
        return cls(cosine_betas(_check_T(T), s), kind="cosine")

    @classmethod
    def make(cls, kind: str = "linear", T: int = 1000) -> "NoiseSchedule":
        """``kind`` = "linear" | "cosine" (the names stored in checkpoints)."""
        if kind == "linear":
            return cls.linear(T)
        if kind == "cosine":
            return cls.cosine(T)
        raise InputError(f"schedule kind must be 'linear' or 'cosine', got {kind!r}.")

    def extra_repr(self) -> str:
        return f"kind={self.kind!r}, T={self.T}"

    # -- forward process ---------------------------------------------------------------------------------------
    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        """Sample ``x_t ~ q(x_t | x_0) = N(sqrt(abar_t) x_0, (1 - abar_t) I)`` (DDPM Eq. 4) by reparametrisation:
        ``x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise``.

        x0 (B, ...), t (B,) int64 in [0, T), noise like x0 -> x_t like x0.
        """
        t = self._check_t(t, x0)
        if noise.shape != x0.shape:
            raise InputError(f"noise must have the shape of x0 {tuple(x0.shape)}, got {tuple(noise.shape)}. "
                             "Draw it with diffusion.randn(x0.shape, generator).")
        return (_broadcast(self.sqrt_alphas_cumprod[t], x0) * x0
                + _broadcast(self.sqrt_one_minus_alphas_cumprod[t], x0) * noise)

    def eps_from_x0(self, x_t: Tensor, x0: Tensor, t) -> Tensor:
        """The noise implied by a clean estimate (DDPM Eq. 4 solved for eps):
        ``eps = (x_t - sqrt(abar_t) x0) / sqrt(1 - abar_t)``. ``t`` an int or (B,) int64."""
        abar_t = self._abar(t, x_t)
        return (x_t - abar_t.sqrt() * x0) / (1 - abar_t).sqrt()

    # -- reverse process ---------------------------------------------------------------------------------------
    def sampling_timesteps(self, kind: str = "ddim", steps: Optional[int] = None,
                           spacing: str = "trailing") -> list[tuple[int, int]]:
        """The (t, t_prev) pairs of a reverse run, from ``t = T-1`` (pure noise) down to ``t_prev = -1`` (clean);
        one model call per pair.

        ``kind="ddpm"``: every timestep by default (``steps = T``: the paper-faithful T-step ancestral sampler);
        ``kind="ddim"``: ``steps`` (default 50) timesteps. The kinds differ only in their default eta
        (:meth:`default_eta`); with ``steps = T`` both give ``(T-1, T-2), ..., (0, -1)``.

        ``spacing``: "trailing" (default; ``steps + 1`` points evenly spaced over [-1, T-1], as in Lin et al. 2024
        Table 2 and lucidrains' sampler: the last call is at t ~ T/steps and jumps straight to the clean sample),
        or "endpoints" (``steps`` points evenly spaced over [0, T-1], then -1: the last call is at t = 0, which
        costs one call but avoids the final jump's shrinkage toward the posterior mean; on the 2-D mixture test
        it reproduces the modes' width better at 20-100 steps and slightly worse at 10).
        """
        if kind not in ("ddpm", "ddim"):
            raise InputError(f"kind must be 'ddpm' or 'ddim', got {kind!r}.")
        if steps is None:
            steps = self.T if kind == "ddpm" else min(50, self.T)
        if not isinstance(steps, int) or not 1 <= steps <= self.T:
            raise InputError(f"steps must be an int in [1, T={self.T}], got {steps!r}. "
                             f"Use at most T steps (T = {self.T} for this schedule).")
        # Rounding keeps the points distinct because their spacing is >= 1.
        if spacing == "trailing":
            ts = torch.linspace(self.T - 1, -1, steps + 1, dtype=torch.float64).round().long().tolist()
        elif spacing == "endpoints":
            ts = torch.linspace(self.T - 1, 0, steps, dtype=torch.float64).round().long().tolist() + [-1]
        else:
            raise InputError(f"spacing must be 'trailing' or 'endpoints', got {spacing!r}.")
        return list(zip(ts[:-1], ts[1:]))

    def default_eta(self, kind: str) -> float:
        """1.0 for "ddpm" (ancestral), 0.0 for "ddim" (deterministic)."""
        return 1.0 if kind == "ddpm" else 0.0

    def step_sigma(self, t, t_prev, eta: float, like: Tensor) -> Tensor:
        """DDIM Eq. 16: ``sigma = eta * sqrt((1 - abar_prev)/(1 - abar_t)) * sqrt(1 - abar_t/abar_prev)``.
        With eta = 1 and t_prev = t - 1 this is sqrt(beta~_t), DDPM's posterior std (DDPM Eq. 7)."""
        abar_t, abar_prev = self._abar(t, like), self._abar(t_prev, like)
        var = (1 - abar_prev) / (1 - abar_t) * (1 - abar_t / abar_prev)
        return eta * var.clamp(min=0).sqrt()

    def step(self, x_t: Tensor, x0_hat: Tensor, t, t_prev, eta: float = 0.0,
             generator: Optional[torch.Generator] = None, noise: Optional[Tensor] = None) -> Tensor:
        """One reverse step x_t -> x_{t_prev} given the network's clean estimate x0_hat (DDIM Eq. 12):

        ``x_prev = sqrt(abar_prev) x0_hat + sqrt(1 - abar_prev - sigma^2) eps_hat + sigma z``,
        with ``eps_hat = (x_t - sqrt(abar_t) x0_hat)/sqrt(1 - abar_t)`` (:meth:`eps_from_x0`), sigma from
        :meth:`step_sigma` and ``z ~ N(0, I)`` (drawn from ``generator`` unless ``noise`` is given).

        eta = 1 with t_prev = t - 1: DDPM's ancestral step (mean = DDPM Eq. 7's posterior mean, var = beta~_t);
        eta = 0: deterministic DDIM. ``t_prev = -1`` returns x0_hat (abar_{-1} = 1, sigma = 0).

        x_t, x0_hat (B, ...); t, t_prev ints (the whole batch at one timestep, as in sampling) or (B,) int64;
        returns x_prev like x_t. Noise is only drawn when sigma > 0, so eta = 0 consumes no random numbers.
        """
        if x0_hat.shape != x_t.shape:
            raise InputError(f"x0_hat must have the shape of x_t {tuple(x_t.shape)}, got {tuple(x0_hat.shape)}. "
                             "The model must predict the clean sample with the shape of its input.")
        if not 0.0 <= float(eta) <= 1.0:
            raise InputError(f"eta must lie in [0, 1] (0 = DDIM, 1 = DDPM), got {eta}.")
        abar_prev = self._abar(t_prev, x_t)
        eps_hat = self.eps_from_x0(x_t, x0_hat, t)
        sigma = self.step_sigma(t, t_prev, eta, x_t)
        dir_coef = (1 - abar_prev - sigma ** 2).clamp(min=0).sqrt()
        x_prev = abar_prev.sqrt() * x0_hat + dir_coef * eps_hat
        if float(eta) > 0 and bool((sigma > 0).any()):
            if noise is None:
                noise = randn(x_t.shape, generator, device=x_t.device, dtype=x_t.dtype)
            elif noise.shape != x_t.shape:
                raise InputError(f"noise must have the shape of x_t {tuple(x_t.shape)}, got {tuple(noise.shape)}.")
            x_prev = x_prev + sigma * noise
        return x_prev

    # -- helpers -----------------------------------------------------------------------------------------------
    def _abar(self, t, like: Tensor) -> Tensor:
        """abar at an int timestep (a 0-d tensor, from the float64 table) or at (B,) timesteps ((B, 1, ...)),
        with abar_{-1} = 1; in like's dtype and device."""
        if isinstance(t, int) or (isinstance(t, Tensor) and t.dim() == 0):
            ti = int(t)
            if not -1 <= ti < self.T:
                raise InputError(f"timestep must lie in [-1, T-1 = {self.T - 1}], got {ti}.")
            value = 1.0 if ti < 0 else float(self._abar64[ti])
            return torch.tensor(value, dtype=like.dtype, device=like.device)
        t = torch.as_tensor(t, device=self.alphas_cumprod.device).long()
        if t.dim() != 1 or t.shape[0] != like.shape[0]:
            raise InputError(f"t must be an int or a (B,) tensor with B = {like.shape[0]}, got shape {tuple(t.shape)}.")
        if bool(((t < -1) | (t >= self.T)).any()):
            raise InputError(f"timesteps must lie in [-1, T-1 = {self.T - 1}], got range "
                             f"[{int(t.min())}, {int(t.max())}].")
        ones = torch.ones_like(self.alphas_cumprod[:1])
        table = torch.cat([ones, self.alphas_cumprod])  # index 0 = abar_{-1} = 1
        return _broadcast(table[t + 1], like)

    def _check_t(self, t: Tensor, x: Tensor) -> Tensor:
        t = torch.as_tensor(t, device=self.alphas_cumprod.device)
        if t.dim() != 1 or t.shape[0] != x.shape[0]:
            raise InputError(f"t must have shape (B,) = ({x.shape[0]},), got {tuple(t.shape)}. "
                             "Pass one timestep per batch element, e.g. torch.full((B,), t).")
        if t.dtype.is_floating_point or t.dtype == torch.bool:
            raise InputError(f"t must be an integer tensor (timestep indices), got {t.dtype}. Use t.long().")
        if bool(((t < 0) | (t >= self.T)).any()):
            raise InputError(f"t must lie in [0, T-1 = {self.T - 1}], got range [{int(t.min())}, {int(t.max())}].")
        return t.long()


def _check_T(T) -> int:
    if not isinstance(T, int) or T < 1:
        raise InputError(f"T (number of diffusion steps) must be a positive int, got {T!r}. The paper uses T = 1000.")
    return T


# ----------------------------------------------------------------------------------------------------------------
# Training objective
# ----------------------------------------------------------------------------------------------------------------
def sample_timesteps_and_noise(schedule: NoiseSchedule, x0: Tensor,
                               generator: Optional[torch.Generator] = None) -> tuple[Tensor, Tensor]:
    """Draw ``t ~ Uniform{0, ..., T-1}`` (B,) int64 and ``noise ~ N(0, I)`` like x0 (DDPM Algorithm 1, lines 3-4),
    both from ``generator``, on x0's device."""
    t = _randint(schedule.T, x0.shape[0], generator, x0.device)
    noise = randn(x0.shape, generator, device=x0.device, dtype=x0.dtype)
    return t, noise


@dataclass
class X0Prediction:
    """What :func:`x0_prediction_loss` returns. ``loss`` is the batch mean of ``per_sample``; ``x0_hat`` carries
    gradients, so callers add losses on it (L_C, or L_V / L_TGC through the hand layer)."""

    loss: Tensor        # () mean squared error, L_R (ClickDiff Eqs. 6-7, mean instead of sum)
    per_sample: Tensor  # (B,) mean over the non-batch dims of (x0_hat - x0)^2 (times mask/weight)
    x0_hat: Tensor      # (B, ...) the network's clean estimate
    x_t: Tensor         # (B, ...) the noisy input it saw
    t: Tensor           # (B,) int64 timesteps
    noise: Tensor       # (B, ...) the noise used


def x0_prediction_loss(schedule: NoiseSchedule, model_fn: ModelFn, x0: Tensor, *, t: Optional[Tensor] = None,
                       noise: Optional[Tensor] = None, generator: Optional[torch.Generator] = None,
                       weight: Optional[Tensor] = None) -> X0Prediction:
    """The x0-prediction objective: ``x_t = q_sample(x0, t, noise)``, ``x0_hat = model_fn(x_t, t)``,
    ``L_R = mean (x0_hat - x0)^2`` (ClickDiff Eqs. 6-7; the official code also regresses x0 with an MSE).

    x0 (B, ...); t (B,) and noise (like x0) are drawn from ``generator`` when not given
    (:func:`sample_timesteps_and_noise`). ``weight`` (broadcastable to x0) multiplies the squared error before
    the mean, e.g. a mask of valid points. Returns an :class:`X0Prediction`.
    """
    if t is None or noise is None:
        t_draw, noise_draw = sample_timesteps_and_noise(schedule, x0, generator)
        t = t_draw if t is None else t
        noise = noise_draw if noise is None else noise
    x_t = schedule.q_sample(x0, t, noise)
    x0_hat = model_fn(x_t, t)
    if x0_hat.shape != x0.shape:
        raise InputError(f"model_fn must return x0_hat with the shape of x0 {tuple(x0.shape)}, got "
                         f"{tuple(x0_hat.shape)}.")
    err = (x0_hat - x0) ** 2
    if weight is not None:
        err = err * weight
    per_sample = err.reshape(err.shape[0], -1).mean(dim=1)
    return X0Prediction(per_sample.mean(), per_sample, x0_hat, x_t, t, noise)


# ----------------------------------------------------------------------------------------------------------------
# Samplers: loops over NoiseSchedule.step
# ----------------------------------------------------------------------------------------------------------------
def sample(schedule: NoiseSchedule, model_fn: ModelFn, shape: Sequence[int], *, kind: str = "ddim",
           steps: Optional[int] = None, eta: Optional[float] = None, spacing: str = "trailing",
           clip_x0: Optional[tuple[float, float]] = None, generator: Optional[torch.Generator] = None,
           device=None, x_T: Optional[Tensor] = None, progress: bool = False,
           callback: Optional[Callable[[int, int, Tensor, Tensor], None]] = None) -> Tensor:
    """Reverse diffusion from ``x_T ~ N(0, I)`` of ``shape`` (B, ...) to a clean sample, for an x0-predicting
    ``model_fn(x_t, t (B,) int64) -> x0_hat``.

    kind "ddpm": ancestral sampling over all T steps by default (DDPM Algorithm 2 in x0 form, eta = 1);
    kind "ddim": ``steps`` (default 50) strided steps, eta = 0 by default (deterministic given x_T).
    ``spacing``: see :meth:`NoiseSchedule.sampling_timesteps`.
    ``clip_x0=(lo, hi)`` clamps each x0_hat before the step (e.g. (0, 1) for a contact heatmap).
    ``callback(i, t, x_t, x0_hat)`` is called at every step (for pictures of the trajectory).
    Runs under ``torch.no_grad()``; returns the final x0 estimate (B, ...).
    """
    if eta is None:
        eta = schedule.default_eta(kind)
    pairs = schedule.sampling_timesteps(kind, steps, spacing)
    if x_T is None:
        if device is None:
            device = schedule.alphas_cumprod.device
        x = randn(shape, generator, device=device)
    else:
        if tuple(x_T.shape) != tuple(shape):
            raise InputError(f"x_T must have shape {tuple(shape)}, got {tuple(x_T.shape)}.")
        x = x_T
    try:
        from tqdm.auto import tqdm
        it = tqdm(pairs, desc=f"{kind} sampling", disable=not progress, leave=False)
    except ImportError:  # pragma: no cover
        it = pairs
    with torch.no_grad():
        for i, (t, t_prev) in enumerate(it):
            t_batch = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)
            x0_hat = model_fn(x, t_batch)
            if clip_x0 is not None:
                x0_hat = x0_hat.clamp(clip_x0[0], clip_x0[1])
            if callback is not None:
                callback(i, t, x, x0_hat)
            x = schedule.step(x, x0_hat, t, t_prev, eta=eta, generator=generator)
    return x


def ddpm_sample(schedule: NoiseSchedule, model_fn: ModelFn, shape: Sequence[int], **kwargs) -> Tensor:
    """DDPM ancestral sampler (T steps, eta = 1): :func:`sample` with ``kind="ddpm"``."""
    return sample(schedule, model_fn, shape, kind="ddpm", **kwargs)


def ddim_sample(schedule: NoiseSchedule, model_fn: ModelFn, shape: Sequence[int], steps: int = 50,
                eta: float = 0.0, **kwargs) -> Tensor:
    """DDIM sampler (``steps`` strided steps; eta = 0 deterministic): :func:`sample` with ``kind="ddim"``."""
    return sample(schedule, model_fn, shape, kind="ddim", steps=steps, eta=eta, **kwargs)
