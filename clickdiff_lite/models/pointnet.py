"""PointNet encoder and the sinusoidal timestep embedding.

PointNet (Qi et al., CVPR 2017, Sec. 4.2 and Fig. 2): a shared per-point MLP ``h`` followed by a symmetric
function (max pooling) gives a permutation-invariant global feature ``g = max_i h(p_i)``; the segmentation
network concatenates each point's feature with ``g``. ClickDiff (Sec. 5.1) "extract[s] object features using
PointNet"; the official code uses a PointNet with widths 64, 64, 1024 and a 1024-d global feature.

Shared per-point layers are ``nn.Linear`` on the last axis (identical to ``Conv1d(kernel_size=1)``), so inputs
are (B, N, C) and any N works. Normalisation is per point (LayerNorm over channels), never over the batch or
the points, so every output of one sample depends only on that sample and the network is exactly
permutation-equivariant (per-point features) / invariant (global feature).

Optional local context (``local_k > 0``): plain PointNet features know only their own point plus the global
max-pool, while a contact heatmap is mostly a *local* function of the SCM (high near touched points, decaying
over ~2 cm). :class:`LocalMaxPool` adds, after the first layer, a max over each point's k nearest neighbours
(PointNet++'s set abstraction, Qi et al. NeurIPS 2017, Sec. 3.2, with every point as its own centre and one
linear layer). On a toy SCM -> heatmap task (3 touched blobs on random spheres, N = 512, 1000 Adam steps) it cut
the x0 error at t = 500 from 0.039 to 0.011 (the SCM-as-map baseline: 0.053).
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import torch
from torch import Tensor, nn

from ..errors import InputError

__all__ = ["timestep_embedding", "TimestepEmbedding", "PointLayer", "knn_indices", "LocalMaxPool", "PointNetEncoder"]


def timestep_embedding(t: Tensor, dim: int, max_period: float = 10000.0) -> Tensor:
    """Sinusoidal embedding of diffusion timesteps (Vaswani et al. 2017, Sec. 3.5; as in DDPM's U-Net):
    ``[cos(t w_0), ..., cos(t w_{h-1}), sin(t w_0), ..., sin(t w_{h-1})]`` with ``w_j = max_period^(-j/h)``,
    ``h = dim // 2`` (a zero column is appended when dim is odd).

    t (B,) int or float timesteps -> (B, dim) float32 (computed in float32 even under autocast).
    """
    if t.dim() != 1:
        raise InputError(f"t must have shape (B,), got {tuple(t.shape)}. Use t.reshape(-1).")
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.to(torch.float32)[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, torch.zeros_like(emb[:, :1])], dim=-1)
    return emb


class TimestepEmbedding(nn.Module):
    """Sinusoidal embedding followed by a 2-layer MLP (Linear, SiLU, Linear): t (B,) -> (B, dim)."""

    def __init__(self, dim: int, sinusoid_dim: Optional[int] = None):
        super().__init__()
        self.sinusoid_dim = sinusoid_dim or dim
        self.mlp = nn.Sequential(nn.Linear(self.sinusoid_dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, t: Tensor) -> Tensor:
        emb = timestep_embedding(t, self.sinusoid_dim)
        return self.mlp(emb.to(self.mlp[0].weight.dtype))  # float32 sinusoids, then the module's dtype


class PointLayer(nn.Module):
    """Linear -> (FiLM by a context vector) -> LayerNorm -> SiLU, applied to every point alike."""

    def __init__(self, c_in: int, c_out: int, context_dim: int, norm: bool):
        super().__init__()
        self.linear = nn.Linear(c_in, c_out)
        self.norm = nn.LayerNorm(c_out) if norm else nn.Identity()
        self.act = nn.SiLU()
        self.film = nn.Linear(context_dim, 2 * c_out) if context_dim > 0 else None
        if self.film is not None:  # start as the identity modulation
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)

    def forward(self, h: Tensor, context: Optional[Tensor]) -> Tensor:
        h = self.norm(self.linear(h))
        if self.film is not None:
            scale, shift = self.film(context)[:, None, :].chunk(2, dim=-1)  # (B, 1, C) each
            h = h * (1 + scale) + shift
        return self.act(h)


def knn_indices(pos: Tensor, k: int, max_elems: int = 1 << 24) -> Tensor:
    """Indices (B, N, min(k, N)) int64 of each point's k nearest neighbours in ``pos`` (B, N, D), itself
    included, in no particular order. No gradient. Rigid motions keep it, so a data pipeline can compute it
    once per object sample (before rotation augmentation) and pass it as ``knn``. The (N, N) distance blocks are computed a few samples at a time so
    that at most ``max_elems`` distances are held at once (N = 2048: 4 samples per block)."""
    B, N, _ = pos.shape
    k = min(int(k), N)
    per = max(1, max_elems // max(1, N * N))
    out = []
    with torch.no_grad():
        for start in range(0, B, per):
            p = pos[start:start + per].float()
            d = torch.cdist(p, p)
            out.append(d.topk(k, dim=-1, largest=False, sorted=False).indices)
    return torch.cat(out, dim=0)


class LocalMaxPool(nn.Module):
    """``h_i + SiLU(LN(max_{j in kNN(i)} (W h_j + R p_j) - R p_i))``: a max over each point's neighbourhood of a
    linear function of the neighbour's feature and its position relative to point i (PointNet++ set abstraction,
    one layer; ``R p_i`` is the same for every j, so it is subtracted after the max). h (B, N, C), pos (B, N, D),
    idx (B, N, k) from :func:`knn_indices` -> (B, N, C)."""

    def __init__(self, channels: int, pos_dim: int = 3, norm: bool = True):
        super().__init__()
        self.feat = nn.Linear(channels, channels)
        self.pos = nn.Linear(pos_dim, channels, bias=False)
        self.norm = nn.LayerNorm(channels) if norm else nn.Identity()
        self.act = nn.SiLU()

    def forward(self, h: Tensor, pos: Tensor, idx: Tensor) -> Tensor:
        B, N, C = h.shape
        k = idx.shape[-1]
        rp = self.pos(pos.to(h.dtype))
        u = self.feat(h) + rp                                                   # (B, N, C)
        # gather the neighbours as rows of the flattened (B*N, C) table; amax is much faster than max on CPU
        rows = (idx + torch.arange(B, device=idx.device)[:, None, None] * N).reshape(-1)
        nb = u.reshape(B * N, C).index_select(0, rows).reshape(B, N, k, C)
        return h + self.act(self.norm(nb.amax(dim=2) - rp))


class PointNetEncoder(nn.Module):
    """Shared per-point MLP + max pooling (PointNet, Qi et al. 2017).

    ``in_channels``: per-point input channels (xyz = 3, plus normals, contact values, SCM columns, ...).
    ``widths``: the per-point layers' widths; the last one is the per-point feature size C.
    ``global_dim``: size G of the global feature: max over points of one more per-point layer of width G
    (PointNet's 1024-wide last layer); None uses max pooling of the per-point features directly (G = C).
    ``context_dim``: optional per-sample context vector (e.g. a timestep embedding) that modulates every
    per-point layer (FiLM: ``h * (1 + scale) + shift``; the same for all points, so equivariance is kept).
    ``local_k``: if > 0, a :class:`LocalMaxPool` over each point's ``local_k`` nearest neighbours (in ``pos``)
    follows the first layer. Its reach is k points, so it shrinks as the sampling gets denser: train and sample
    at the same N.

    forward(x (B, N, in_channels), context (B, context_dim) | None, pos (B, N, 3) | None (needed when
    local_k > 0), knn (B, N, k) | None (precomputed :func:`knn_indices`, e.g. once per sampling run)) ->
        (per_point (B, N, C), global (B, G)).
    """

    def __init__(self, in_channels: int, widths: Sequence[int] = (64, 128), global_dim: Optional[int] = 256,
                 context_dim: int = 0, norm: bool = True, local_k: int = 0):
        super().__init__()
        if in_channels < 1 or not widths:
            raise InputError(f"PointNetEncoder needs in_channels >= 1 and at least one width, got "
                             f"in_channels={in_channels}, widths={tuple(widths)}.")
        self.in_channels = in_channels
        self.context_dim = context_dim
        dims = [in_channels, *widths]
        self.layers = nn.ModuleList(PointLayer(a, b, context_dim, norm) for a, b in zip(dims[:-1], dims[1:]))
        self.point_dim = int(widths[-1])
        self.global_layer = (PointLayer(self.point_dim, global_dim, context_dim, norm)
                             if global_dim is not None else None)
        self.global_dim = int(global_dim) if global_dim is not None else self.point_dim
        self.local_k = int(local_k)
        self.local = LocalMaxPool(int(widths[0]), 3, norm) if self.local_k > 0 else None

    def forward(self, x: Tensor, context: Optional[Tensor] = None, pos: Optional[Tensor] = None,
                knn: Optional[Tensor] = None) -> tuple[Tensor, Tensor]:
        if x.dim() != 3 or x.shape[-1] != self.in_channels:
            raise InputError(f"PointNetEncoder input must have shape (B, N, {self.in_channels}), got "
                             f"{tuple(x.shape)}. Concatenate the per-point channels on the last axis.")
        if x.shape[1] < 1:
            raise InputError("PointNetEncoder needs at least one point (N >= 1), got N = 0.")
        if self.context_dim > 0:
            if context is None or context.shape != (x.shape[0], self.context_dim):
                got = None if context is None else tuple(context.shape)
                raise InputError(f"context must have shape ({x.shape[0]}, {self.context_dim}), got {got}.")
        if self.local is not None:
            if pos is None or pos.shape[:2] != x.shape[:2]:
                got = None if pos is None else tuple(pos.shape)
                raise InputError(f"this encoder has local_k={self.local_k}: pass pos (the points, shape "
                                 f"({x.shape[0]}, {x.shape[1]}, 3)), got {got}.")
            if knn is None:
                knn = knn_indices(pos, self.local_k)
        h = x
        for i, layer in enumerate(self.layers):
            h = layer(h, context)
            if i == 0 and self.local is not None:
                h = self.local(h, pos, knn)
        per_point = h
        g = self.global_layer(h, context) if self.global_layer is not None else h
        return per_point, g.amax(dim=1)
