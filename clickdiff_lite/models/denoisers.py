"""The x0-predicting networks of ClickDiff's two modules (paper Sec. 4.2), and the MANO parameter normaliser.

=========================  =====================================================================================
:class:`SemanticDenoiser`  Semantic Conditional Module, ``C~0 = CGM(C~n | SCM, O)`` (Eq. 2): per-point network
                           (PointNet segmentation layout: each point's feature + a global feature), any N,
                           permutation-equivariant. Condition (B, N, K): K = 5 SCM, K = 1 binary / Gaussian map
                           (ablations), K = 0 none (unconditioned baseline).
:class:`FlatSemanticDenoiser`  the same task laid out like the official release: the contact map as one N-vector
                           through MLPs with a global object feature and the flattened condition; fixed N.
:class:`ContactDenoiser`   Contact Conditional Module, ``M~0 = CGM(M~n | C~0, O)`` (Eq. 3): PointNet over
                           [xyz, contact] -> global feature, with the time embedding and the noisy params ->
                           residual MLP -> 61 MANO params. ``use_contact_map=False``: the unconditioned baseline.
:class:`ParamNormalizer`   per-dimension mean / std of the 61 MANO params (axis-angles in rad, transl in m and
                           betas have different scales), so the diffusion runs on standardised params.
=========================  =====================================================================================

Every denoiser is called as ``net(x_t, t, obj_points, cond_or_contact, normals=None)`` and returns its x0
estimate with the shape of ``x_t``; wrap it for the samplers as ``lambda x, t: net(x, t, pts, scm)``.
Sizes come from small config dataclasses with ``.preset("quick" | "paper", **overrides)``: "quick" trains on a
laptop CPU in minutes, "paper" is the GPU size (the official PointNet's 1024-d global feature); the same code.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import torch
from torch import Tensor, nn

from ..constants import N_MANO
from ..errors import InputError
from .config import DictConfig, resolve_config
from .pointnet import PointNetEncoder, TimestepEmbedding, PointLayer

__all__ = [
    "SemanticDenoiserConfig", "FlatSemanticDenoiserConfig", "ContactDenoiserConfig",
    "SemanticDenoiser", "FlatSemanticDenoiser", "ContactDenoiser", "ParamNormalizer", "ResBlock",
    "CONTACT_POOLS", "N_MOMENTS", "contact_moments",
]

_ACTIVATIONS = (None, "sigmoid", "tanh")


# ----------------------------------------------------------------------------------------------------- configs
class _PresetConfig(DictConfig):
    """Mixin: :class:`DictConfig` plus ``preset(name, **overrides)``."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}

    @classmethod
    def preset(cls, name: str = "quick", **overrides):
        if name not in cls.PRESETS:
            raise InputError(f"{cls.__name__} preset must be one of {sorted(cls.PRESETS)}, got {name!r}.")
        return cls.from_dict({**cls.PRESETS[name], **overrides})


def _check_activation(name: Optional[str]) -> None:
    if name not in _ACTIVATIONS:
        raise InputError(f"out_activation must be one of {_ACTIVATIONS}, got {name!r}.")


@dataclass(frozen=True)
class SemanticDenoiserConfig(_PresetConfig):
    """Sizes of :class:`SemanticDenoiser`.

    cond_channels: K of the condition (5 SCM; 1 binary / Gaussian map; 0 none). use_normals: add the object's
    normals as 3 more per-point input channels. xyz_scale: object points (metres, centred; objects are ~10 cm)
    are multiplied by this before the first layer so that coordinates are O(1) like the other channels (the
    official PointNet gets the same effect from BatchNorm, which this package avoids: it couples the samples of a
    batch). local_k: neighbours of the local max-pool after the first layer (PointNet++-style local context, see
    :mod:`.pointnet`; 0 = plain PointNet). out_activation: None (default; clamp in the sampler with ``clip_x0``),
    "sigmoid" (output in (0, 1): when the diffusion runs directly on the [0, 1] heatmap) or "tanh" (output in
    (-1, 1): when it runs on ``2 C - 1``). map_channels: contact maps denoised together (1: one hand, ``x_t``
    (B, N); 2: the bimanual model's right | left maps, ``x_t`` (B, 2, N), :mod:`.bimanual`).
    """

    cond_channels: int = 5
    use_normals: bool = False
    xyz_scale: float = 10.0
    local_k: int = 8
    point_widths: tuple[int, ...] = (32, 64)
    global_dim: int = 128
    time_dim: int = 64
    head_widths: tuple[int, ...] = (64,)
    out_activation: Optional[str] = None
    norm: bool = True
    map_channels: int = 1

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # The local max-pool's reach ~ sqrt(k / N) of the object: 8 neighbours of 512 points ~ 32 of 2048.
        "quick": dict(point_widths=(32, 64), global_dim=128, time_dim=64, head_widths=(64,), local_k=8),
        "paper": dict(point_widths=(64, 128, 256), global_dim=1024, time_dim=128, head_widths=(512, 256, 128),
                      local_k=32),
    }

    def __post_init__(self):
        _check_activation(self.out_activation)
        if self.cond_channels < 0:
            raise InputError(f"cond_channels must be >= 0 (5 SCM, 1 BM/GM, 0 none), got {self.cond_channels}.")
        if self.map_channels < 1:
            raise InputError(f"map_channels must be >= 1 (1 one hand, 2 both hands), got {self.map_channels}.")


@dataclass(frozen=True)
class FlatSemanticDenoiserConfig(_PresetConfig):
    """Sizes of :class:`FlatSemanticDenoiser` (fixed ``n_points``; official: 2048 GRAB, 600 ARCTIC); the other
    fields as in :class:`SemanticDenoiserConfig`."""

    n_points: int = 512
    cond_channels: int = 5
    use_normals: bool = False
    xyz_scale: float = 10.0
    point_widths: tuple[int, ...] = (32, 64)
    global_dim: int = 128
    map_dim: int = 128       # embedding of the noisy N-vector
    cond_dim: int = 128      # embedding of the flattened (N * K) condition
    time_dim: int = 64
    hidden: int = 256
    n_blocks: int = 2
    out_activation: Optional[str] = None

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "quick": dict(n_points=512, point_widths=(32, 64), global_dim=128, map_dim=128, cond_dim=128,
                      time_dim=64, hidden=256, n_blocks=2),
        "paper": dict(n_points=2048, point_widths=(64, 64), global_dim=1024, map_dim=512, cond_dim=512,
                      time_dim=128, hidden=1024, n_blocks=4),
    }

    def __post_init__(self):
        _check_activation(self.out_activation)
        if self.n_points < 1 or self.cond_channels < 0:
            raise InputError(f"n_points must be >= 1 and cond_channels >= 0, got {self.n_points}, "
                             f"{self.cond_channels}.")


@dataclass(frozen=True)
class ContactDenoiserConfig(_PresetConfig):
    """Sizes of :class:`ContactDenoiser`.

    contact_channels: per-point channels of the contact condition (1: the contact map). use_contact_map: False
    gives the unconditioned baseline (same architecture, the contact channels are fed zeros; ``use_contact`` is its
    old name). xyz_scale: as in :class:`SemanticDenoiserConfig`. contact_pool: how the object and its contact map
    become the global feature g: "max" (the PointNet's max-pool over the points, as the paper's encoder) or
    "moments" (beyond the paper: also, per contact channel, what :func:`contact_moments` computes - where the
    contact region is, how it spreads, how large it is, and the contact-weighted mean of the per-point features;
    the max-pool alone has to find the contact region through its one maximum per feature).
    """

    n_params: int = N_MANO
    contact_channels: int = 1
    use_contact_map: bool = True
    contact_pool: str = "max"
    use_normals: bool = False
    xyz_scale: float = 10.0
    point_widths: tuple[int, ...] = (32, 64)
    global_dim: int = 128
    time_dim: int = 64
    hidden: int = 128
    n_blocks: int = 2
    norm: bool = True

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "quick": dict(point_widths=(32, 64), global_dim=128, time_dim=64, hidden=128, n_blocks=2),
        "paper": dict(point_widths=(64, 128, 256), global_dim=1024, time_dim=128, hidden=512, n_blocks=4),
    }
    RENAMED: ClassVar[dict[str, str]] = {"use_contact": "use_contact_map"}

    def __post_init__(self):
        if self.n_params < 1 or self.contact_channels < 1:
            raise InputError(f"n_params and contact_channels must be >= 1, got {self.n_params}, "
                             f"{self.contact_channels}.")
        if self.contact_pool not in CONTACT_POOLS:
            raise InputError(f"contact_pool must be one of {CONTACT_POOLS} ('max': the paper's max-pool; "
                             f"'moments': also the contact region's moments), got {self.contact_pool!r}.")


#: :attr:`ContactDenoiserConfig.contact_pool` values.
CONTACT_POOLS = ("max", "moments")
#: Features :func:`contact_moments` adds per contact channel besides the pooled per-point features: mass (1),
#: centroid (3), covariance (6 distinct entries).
N_MOMENTS = 10


def contact_moments(points: Tensor, contact: Tensor, per_point: Tensor, xyz_scale: float) -> Tensor:
    """The contact region's moments, per contact channel (beyond the paper; ``contact_pool="moments"``).

    points (B, N, 3) metres (object frame); contact (B, N, K) heat in [0, 1] (paper Sec. 4.1: 1 at contact, 0 at
    2 cm); per_point (B, N, F) the encoder's per-point features. The weights ``w = clip(2 heat - 1, 0, 1)`` keep
    the points within 1 cm of the hand. Per channel: the mass ``mean(w)``; the w-weighted centroid times
    ``xyz_scale``; the w-weighted covariance (xx, yy, zz, xy, xz, yz) times ``(5 xyz_scale)^2`` (a 2 cm region ->
    O(1)); the w-weighted mean of the per-point features. A channel without contact gives zeros but its mass.
    Returns (B, K * (N_MOMENTS + F)).
    """
    w = (2.0 * contact.clamp(0.0, 1.0) - 1.0).clamp_min(0.0)                  # (B, N, K)
    total = w.sum(1)                                                           # (B, K)
    wn = w / total[:, None].clamp_min(1e-6)                                   # sums to 1 (or 0) over N
    mean = torch.einsum("bnk,bnc->bkc", wn, points)                           # (B, K, 3)
    d = points[:, :, None] - mean[:, None]                                    # (B, N, K, 3)
    cov = torch.einsum("bnk,bnki,bnkj->bkij", wn, d, d)                        # (B, K, 3, 3)
    iu = torch.tensor([[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]], device=points.device)
    feats = torch.einsum("bnk,bnf->bkf", wn, per_point)                       # (B, K, F)
    out = torch.cat([(total / points.shape[1])[..., None], mean * xyz_scale,
                     cov[..., iu[0], iu[1]] * (5.0 * xyz_scale) ** 2, feats], dim=-1)
    return out.flatten(1)


# ------------------------------------------------------------------------------------------------ input checks
def _batch_t(t, B: int, device) -> Tensor:
    """t as a (B,) tensor on ``device``: accepts an int / 0-d tensor (broadcast) or a (B,) tensor."""
    t = torch.as_tensor(t, device=device)
    if t.dim() == 0:
        t = t.expand(B)
    if t.shape != (B,):
        raise InputError(f"t must be an int or have shape (B,) = ({B},), got {tuple(t.shape)}.")
    return t


def _check_points(obj_points: Tensor, normals: Optional[Tensor], use_normals: bool) -> tuple[int, int]:
    if not isinstance(obj_points, Tensor) or obj_points.dim() != 3 or obj_points.shape[-1] != 3:
        shape = tuple(getattr(obj_points, "shape", ()))
        hint = " Add a batch dimension: obj_points[None]." if len(shape) == 2 else ""
        raise InputError(f"obj_points must have shape (B, N, 3), got {shape}.{hint}")
    B, N = obj_points.shape[:2]
    if use_normals:
        if normals is None or tuple(normals.shape) != (B, N, 3):
            got = None if normals is None else tuple(normals.shape)
            raise InputError(f"this denoiser was configured with use_normals=True: pass normals of shape "
                             f"({B}, {N}, 3) (like obj_points), got {got}.")
    return B, N


def _per_point(name: str, x: Optional[Tensor], B: int, N: int, K: int, like: Tensor) -> Tensor:
    """A per-point condition as (B, N, K) in like's dtype; (B, N) is accepted when K = 1."""
    if x is None:
        raise InputError(f"{name} is required: shape ({B}, {N}, {K})" + (f" or ({B}, {N})" if K == 1 else "") +
                         ". For an unconditioned model build the config with cond_channels=0 / use_contact_map=False.")
    if K == 1 and x.dim() == 2:
        x = x[..., None]
    if tuple(x.shape) != (B, N, K):
        raise InputError(f"{name} must have shape ({B}, {N}, {K}) to match obj_points (B, N, 3) and the config's "
                         f"{K} channel(s), got {tuple(x.shape)}.")
    return x.to(like.dtype)


def _activate(y: Tensor, name: Optional[str]) -> Tensor:
    if name == "sigmoid":
        return torch.sigmoid(y)
    if name == "tanh":
        return torch.tanh(y)
    return y


# ------------------------------------------------------------------------------------------------- blocks
class ResBlock(nn.Module):
    """Pre-norm residual MLP block with FiLM conditioning: ``h + fc2(SiLU(FiLM_c(LN(fc1(SiLU(LN(h)))))))``.
    fc2 starts at zero, so every block starts as the identity. h (B, D), c (B, context_dim) -> (B, D)."""

    def __init__(self, dim: int, context_dim: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.fc1 = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        self.film = nn.Linear(context_dim, 2 * dim)
        self.fc2 = nn.Linear(dim, dim)
        self.act = nn.SiLU()
        nn.init.zeros_(self.fc2.weight)
        nn.init.zeros_(self.fc2.bias)

    def forward(self, h: Tensor, c: Tensor) -> Tensor:
        y = self.fc1(self.act(self.norm1(h)))
        scale, shift = self.film(c).chunk(2, dim=-1)
        y = self.norm2(y) * (1 + scale) + shift
        return h + self.fc2(self.act(y))


# ------------------------------------------------------------------------------------------- semantic module
class SemanticDenoiser(nn.Module):
    """x0-prediction network of the Semantic Conditional Module (Eq. 2): ``C~0 = CGM(C~n | SCM, O)``.

    Per-point input ``[xyz, normals?, condition (K), c_t]`` -> PointNet (every layer FiLM-modulated by the
    timestep embedding; a local max-pool over the k nearest neighbours after the first layer) -> per-point
    feature f_i (C) and global feature g (G) -> per-point head on
    ``[f_i, g]`` (again FiLM by t) -> one value per point. Works for any N, is equivariant to permuting the
    points, and sees geometry only through local coordinates plus a pooled summary, which is what lets it
    generalise to unseen objects.

    forward(x_t (B, N), t (B,) | int, obj_points (B, N, 3), cond (B, N, K) | None, normals (B, N, 3) | None,
            knn (B, N, k) | None) -> x0_hat (B, N); with ``map_channels = C > 1`` x_t and x0_hat are (B, C, N)
        (C maps of the same points, e.g. right | left hand, read and predicted together per point). ``cond`` is required when K > 0 and ignored when K = 0
        (unconditioned baseline); ``normals`` are used only with ``use_normals=True``; ``knn`` =
        :func:`~.pointnet.knn_indices` (obj_points, local_k) can be computed once per sampling run and passed in.
    """

    def __init__(self, config: Optional[SemanticDenoiserConfig] = None, **overrides):
        super().__init__()
        self.config = c = resolve_config(SemanticDenoiserConfig, config, overrides, "SemanticDenoiser")
        in_ch = 3 + (3 if c.use_normals else 0) + c.cond_channels + c.map_channels
        self.time_embed = TimestepEmbedding(c.time_dim)
        self.encoder = PointNetEncoder(in_ch, c.point_widths, c.global_dim, context_dim=c.time_dim, norm=c.norm,
                                       local_k=c.local_k)
        dims = [self.encoder.point_dim + self.encoder.global_dim, *c.head_widths]
        self.head = nn.ModuleList(PointLayer(a, b, c.time_dim, c.norm) for a, b in zip(dims[:-1], dims[1:]))
        self.out = nn.Linear(dims[-1], c.map_channels)

    def forward(self, x_t: Tensor, t, obj_points: Tensor, cond: Optional[Tensor] = None,
                normals: Optional[Tensor] = None, knn: Optional[Tensor] = None) -> Tensor:
        c = self.config
        B, N = _check_points(obj_points, normals, c.use_normals)
        C = c.map_channels
        if tuple(x_t.shape) != ((B, N) if C == 1 else (B, C, N)):
            raise InputError("x_t (the noisy contact map) must have shape " + (f"(B, N) = ({B}, {N})" if C == 1 else
                             f"(B, C, N) = ({B}, {C}, {N})") + f" to match obj_points, got {tuple(x_t.shape)}.")
        parts = [obj_points * c.xyz_scale]
        if c.use_normals:
            parts.append(normals.to(obj_points.dtype))
        if c.cond_channels > 0:
            parts.append(_per_point("cond", cond, B, N, c.cond_channels, obj_points))
        parts.append(x_t.to(obj_points.dtype)[..., None] if C == 1 else x_t.to(obj_points.dtype).transpose(1, 2))
        temb = self.time_embed(_batch_t(t, B, obj_points.device))
        f, g = self.encoder(torch.cat(parts, dim=-1), context=temb, pos=obj_points, knn=knn)
        h = torch.cat([f, g[:, None, :].expand(B, N, g.shape[-1])], dim=-1)
        for layer in self.head:
            h = layer(h, temb)
        y = self.out(h)  # (B, N, C)
        return _activate(y[..., 0] if C == 1 else y.transpose(1, 2), c.out_activation)


class FlatSemanticDenoiser(nn.Module):
    """The Semantic Conditional Module's denoiser laid out like the official release (ablation baseline).

    The noisy contact map is one N-vector: ``[Linear(c_t) (map_dim), PointNet global of the object (G),
    Linear(flattened condition (N*K)) (cond_dim), t-embedding]`` -> Linear -> residual blocks (FiLM by t) ->
    Linear -> N values. The official code feeds [contact map (2048), PointNet global (1024), flattened SCM
    (10240)] to a transformer. Fixed N (``config.n_points``) and not permutation-equivariant: point i of one
    object has nothing to do with point i of another, which is why the per-point :class:`SemanticDenoiser` is
    this package's default.

    forward(x_t (B, N), t, obj_points (B, N, 3), cond (B, N, K) | None, normals=None) -> x0_hat (B, N).
    """

    def __init__(self, config: Optional[FlatSemanticDenoiserConfig] = None, **overrides):
        super().__init__()
        self.config = c = resolve_config(FlatSemanticDenoiserConfig, config, overrides, "FlatSemanticDenoiser")
        self.time_embed = TimestepEmbedding(c.time_dim)
        self.encoder = PointNetEncoder(3 + (3 if c.use_normals else 0), c.point_widths, c.global_dim)
        self.map_in = nn.Linear(c.n_points, c.map_dim)
        self.cond_in = nn.Linear(c.n_points * c.cond_channels, c.cond_dim) if c.cond_channels > 0 else None
        width = c.map_dim + self.encoder.global_dim + (c.cond_dim if self.cond_in is not None else 0) + c.time_dim
        self.proj = nn.Linear(width, c.hidden)
        self.blocks = nn.ModuleList(ResBlock(c.hidden, c.time_dim) for _ in range(c.n_blocks))
        self.out = nn.Sequential(nn.LayerNorm(c.hidden), nn.SiLU(), nn.Linear(c.hidden, c.n_points))

    def forward(self, x_t: Tensor, t, obj_points: Tensor, cond: Optional[Tensor] = None,
                normals: Optional[Tensor] = None) -> Tensor:
        c = self.config
        B, N = _check_points(obj_points, normals, c.use_normals)
        if N != c.n_points:
            raise InputError(f"FlatSemanticDenoiser was built for n_points={c.n_points}, got obj_points with "
                             f"N={N}. Sample the object with {c.n_points} points, or use SemanticDenoiser, "
                             "which accepts any N.")
        if tuple(x_t.shape) != (B, N):
            raise InputError(f"x_t (the noisy contact map) must have shape (B, N) = ({B}, {N}), "
                             f"got {tuple(x_t.shape)}.")
        geo = obj_points * c.xyz_scale
        if c.use_normals:
            geo = torch.cat([geo, normals.to(obj_points.dtype)], dim=-1)
        _, g = self.encoder(geo)
        temb = self.time_embed(_batch_t(t, B, obj_points.device))
        parts = [self.map_in(x_t.to(obj_points.dtype)), g]
        if self.cond_in is not None:
            parts.append(self.cond_in(_per_point("cond", cond, B, N, c.cond_channels, obj_points).reshape(B, -1)))
        parts.append(temb)
        h = self.proj(torch.cat(parts, dim=-1))
        for block in self.blocks:
            h = block(h, temb)
        return _activate(self.out(h), c.out_activation)


# -------------------------------------------------------------------------------------------- contact module
class ContactDenoiser(nn.Module):
    """x0-prediction network of the Contact Conditional Module (Eq. 3): ``M~0 = CGM(M~n | C~0, O)``.

    PointNet over ``[xyz, normals?, contact (contact_channels)]`` -> global object/contact feature g;
    ``[m_t, g, t-embedding]`` -> Linear -> residual blocks (FiLM by ``[t-embedding, g]``) -> n_params values.
    With ``use_contact_map=False`` (the unconditioned baseline) the contact channels are zeros and ``contact`` is
    ignored; the object geometry is still seen.

    forward(x_t (B, 61), t (B,) | int, obj_points (B, N, 3), contact (B, N) or (B, N, K) | None,
            normals (B, N, 3) | None) -> x0_hat (B, 61), in the space of x_t (standardised params when the
    module uses a :class:`ParamNormalizer`).
    """

    def __init__(self, config: Optional[ContactDenoiserConfig] = None, **overrides):
        super().__init__()
        self.config = c = resolve_config(ContactDenoiserConfig, config, overrides, "ContactDenoiser")
        in_ch = 3 + (3 if c.use_normals else 0) + c.contact_channels
        self.time_embed = TimestepEmbedding(c.time_dim)
        self.encoder = PointNetEncoder(in_ch, c.point_widths, c.global_dim, norm=c.norm)
        self.moments = c.contact_pool == "moments" and c.use_contact_map
        extra = c.contact_channels * (N_MOMENTS + self.encoder.point_dim) if self.moments else 0
        ctx = c.time_dim + self.encoder.global_dim + extra
        self.proj = nn.Linear(c.n_params + ctx, c.hidden)
        self.blocks = nn.ModuleList(ResBlock(c.hidden, ctx) for _ in range(c.n_blocks))
        self.out = nn.Sequential(nn.LayerNorm(c.hidden), nn.SiLU(), nn.Linear(c.hidden, c.n_params))

    def encode(self, obj_points: Tensor, contact: Optional[Tensor] = None,
               normals: Optional[Tensor] = None) -> Tensor:
        """The global object / contact feature g (B, G) that :meth:`forward` reads (inputs as there). It sees
        neither x_t nor t, so a sampler whose contact map stays fixed computes it once and passes it to every step
        as ``forward(..., encoded=g)``."""
        c = self.config
        B, N = _check_points(obj_points, normals, c.use_normals)
        parts = [obj_points * c.xyz_scale]
        if c.use_normals:
            parts.append(normals.to(obj_points.dtype))
        if c.use_contact_map:
            parts.append(_per_point("contact", contact, B, N, c.contact_channels, obj_points))
        else:
            parts.append(obj_points.new_zeros(B, N, c.contact_channels))
        per_point, g = self.encoder(torch.cat(parts, dim=-1))
        if self.moments:
            g = torch.cat([g, contact_moments(obj_points, parts[-1], per_point, c.xyz_scale)], dim=-1)
        return g

    def forward(self, x_t: Tensor, t, obj_points: Tensor, contact: Optional[Tensor] = None,
                normals: Optional[Tensor] = None, encoded: Optional[Tensor] = None) -> Tensor:
        c = self.config
        B, _ = _check_points(obj_points, normals, c.use_normals)
        if tuple(x_t.shape) != (B, c.n_params):
            raise InputError(f"x_t (the noisy MANO params) must have shape (B, {c.n_params}) = ({B}, {c.n_params}) "
                             f"with B matching obj_points, got {tuple(x_t.shape)}.")
        g = self.encode(obj_points, contact, normals) if encoded is None else encoded
        temb = self.time_embed(_batch_t(t, B, obj_points.device))
        ctx = torch.cat([temb, g], dim=-1)
        h = self.proj(torch.cat([x_t.to(obj_points.dtype), ctx], dim=-1))
        for block in self.blocks:
            h = block(h, ctx)
        return self.out(h)


# ------------------------------------------------------------------------------------------------- normaliser
class ParamNormalizer(nn.Module):
    """Per-dimension standardisation ``z = (x - mean) / std`` of parameter vectors (e.g. the 61 MANO params).

    ``mean``, ``std`` (D,) and ``fitted`` are persistent buffers, so they travel with the module's checkpoint and
    ``.to(device)``. A fresh normaliser is the identity (mean 0, std 1) until :meth:`fit` is called.
    ``std`` is floored at ``min_std`` (in the parameter's own units: rad, m, shape units) so a (nearly) constant
    dimension, e.g. betas that are all zero in synthetic data, is not blown up.

    Fit it before creating an EMA copy of a module that holds it (the EMA averages floating buffers too).
    """

    def __init__(self, dim: int = N_MANO):
        super().__init__()
        self.dim = int(dim)
        self.register_buffer("mean", torch.zeros(self.dim))
        self.register_buffer("std", torch.ones(self.dim))
        self.register_buffer("fitted", torch.tensor(False))

    @torch.no_grad()
    def fit(self, data: Tensor, min_std: float = 1e-2) -> "ParamNormalizer":
        """Set mean / std from ``data`` (M, D) (M >= 2 samples, e.g. the training split's params), in place;
        returns self."""
        if data.dim() != 2 or data.shape[1] != self.dim or data.shape[0] < 2:
            raise InputError(f"data must have shape (M, {self.dim}) with M >= 2 samples, got {tuple(data.shape)}.")
        if not bool(torch.isfinite(data).all()):
            raise InputError("data holds NaN or inf values; clean the training params before fitting.")
        data = data.to(device=self.mean.device, dtype=torch.float64)
        self.mean.copy_(data.mean(0).to(self.mean.dtype))
        self.std.copy_(data.std(0).clamp(min=min_std).to(self.std.dtype))
        self.fitted.fill_(True)
        return self

    @classmethod
    def from_data(cls, data: Tensor, min_std: float = 1e-2) -> "ParamNormalizer":
        """A new normaliser fitted on ``data`` (M, D)."""
        return cls(data.shape[-1]).to(data.device).fit(data, min_std)

    def _check(self, x: Tensor) -> None:
        if x.shape[-1] != self.dim:
            raise InputError(f"ParamNormalizer expects (..., {self.dim}) params, got {tuple(x.shape)}.")

    def normalize(self, x: Tensor) -> Tensor:
        """x (..., D) in parameter units -> standardised (..., D)."""
        self._check(x)
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)

    def denormalize(self, z: Tensor) -> Tensor:
        """standardised z (..., D) -> parameter units (..., D)."""
        self._check(z)
        return z * self.std.to(z.dtype) + self.mean.to(z.dtype)

    forward = normalize

    def extra_repr(self) -> str:
        return f"dim={self.dim}, fitted={bool(self.fitted)}"
