"""Tests of the networks: PointNet encoder, timestep embedding, the three denoisers and ParamNormalizer.

Shapes for several B and N, exact permutation equivariance of the per-point SemanticDenoiser, the flat
variant's fixed N, that each denoiser can overfit one fixed batch through the x0-prediction loss, that the
condition is used (and ignored by the unconditioned variants), device/dtype agnosticism (meta device, float64),
and the normaliser's round trip.
"""
from __future__ import annotations

import pytest
import torch

from clickdiff_lite.errors import InputError
from clickdiff_lite.models.denoisers import (
    N_MOMENTS, ContactDenoiser, ContactDenoiserConfig, FlatSemanticDenoiser, FlatSemanticDenoiserConfig,
    ParamNormalizer, SemanticDenoiser, SemanticDenoiserConfig, contact_moments,
)
from clickdiff_lite.models.diffusion import NoiseSchedule, ddim_sample, randn, x0_prediction_loss
from clickdiff_lite.models.pointnet import PointNetEncoder, knn_indices, timestep_embedding

torch.set_num_threads(1)
RESULTS: dict = {}


def make_inputs(B, N, K=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    pts = randn((B, N, 3), g) * 0.05                       # metres, centred
    normals = torch.nn.functional.normalize(randn((B, N, 3), g), dim=-1)
    scm = (torch.rand(B, N, K, generator=g) < 0.1).float() if K else None
    c_t = randn((B, N), g)
    m_t = randn((B, 61), g)
    contact = torch.rand(B, N, generator=g)
    t = torch.randint(0, 1000, (B,), generator=g)
    return dict(pts=pts, normals=normals, scm=scm, c_t=c_t, m_t=m_t, contact=contact, t=t, g=g)


def seeded(cls, *args, seed=0, **kw):
    torch.manual_seed(seed)
    return cls(*args, **kw)


# ------------------------------------------------------------------------------------------------ building blocks
def test_timestep_embedding():
    t = torch.tensor([0, 1, 999])
    e = timestep_embedding(t, 16)
    assert e.shape == (3, 16) and e.dtype == torch.float32
    assert torch.allclose(e[0], torch.cat([torch.ones(8), torch.zeros(8)]))  # cos 0 = 1, sin 0 = 0
    one = torch.tensor(1.0)
    assert torch.allclose(e[1, 0], torch.cos(one)) and torch.allclose(e[1, 8], torch.sin(one))
    assert timestep_embedding(t, 7).shape == (3, 7)
    assert (e[1] - e[2]).abs().max() > 0.1  # different timesteps, different embeddings
    with pytest.raises(InputError):
        timestep_embedding(t[:, None], 16)


@pytest.mark.parametrize("N", [1, 17, 300])
@pytest.mark.parametrize("local_k", [0, 8])
def test_pointnet_shapes_and_invariance(N, local_k):
    enc = seeded(PointNetEncoder, 4, (16, 32), global_dim=48, context_dim=8, local_k=local_k)
    x, ctx, pos = torch.randn(3, N, 4), torch.randn(3, 8), torch.randn(3, N, 3)
    f, g = enc(x, ctx, pos=pos)
    assert f.shape == (3, N, 32) and g.shape == (3, 48)
    perm = torch.randperm(N)
    f2, g2 = enc(x[:, perm], ctx, pos=pos[:, perm])
    assert torch.allclose(f2, f[:, perm], atol=1e-5) and torch.allclose(g2, g, atol=1e-5)
    # every sample only depends on itself (no batch statistics)
    f1, g1 = enc(x[1:2], ctx[1:2], pos=pos[1:2])
    assert torch.allclose(g1, g[1:2], atol=1e-5)
    if local_k:
        with pytest.raises(InputError, match="pos"):
            enc(x, ctx)
    assert seeded(PointNetEncoder, 3, (8,), global_dim=None)(torch.randn(2, N, 3))[1].shape == (2, 8)
    with pytest.raises(InputError, match=r"\(B, N, 4\)"):
        enc(torch.randn(3, N, 3), ctx)
    with pytest.raises(InputError, match="context"):
        enc(x)


def test_knn_indices():
    g = torch.Generator().manual_seed(0)
    pos = randn((3, 100, 3), g)
    idx = knn_indices(pos, 6, max_elems=100 * 100)  # one sample per distance block
    assert idx.shape == (3, 100, 6) and idx.dtype == torch.long
    brute = torch.cdist(pos.double(), pos.double()).argsort(-1)[..., :6]
    assert torch.equal(idx.sort(-1).values, brute.sort(-1).values)
    assert bool((idx == torch.arange(100)[None, :, None]).any(-1).all())  # each point is its own neighbour
    assert knn_indices(pos[:, :4], 6).shape == (3, 4, 4)  # k is capped at N


def test_local_context_reaches_neighbours():
    """With local_k > 0 a change of the condition at one point changes the output at its neighbours by more
    than at far points (without it, every other point only feels the change through the global max-pool)."""
    d = make_inputs(1, 300)
    pts = d["pts"]
    i = 0
    dist = (pts[0] - pts[0, i]).norm(dim=-1)
    near = (dist > 0) & (dist <= dist.sort().values[8])
    far = dist > dist.sort().values[150]
    scm2 = d["scm"].clone()
    scm2[0, i] = 1 - scm2[0, i]
    effects = {}
    for k in (0, 16):
        net = seeded(SemanticDenoiser, local_k=k)
        delta = (net(d["c_t"], d["t"], pts, d["scm"]) - net(d["c_t"], d["t"], pts, scm2)).abs()[0]
        effects[k] = (delta[near].mean() / delta[far].mean()).item()
    RESULTS["near/far effect of one SCM change (k=0, k=16)"] = effects
    assert effects[16] > 3 and effects[16] > 3 * effects[0], effects


# ------------------------------------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("B,N", [(1, 1), (2, 64), (5, 257)])
@pytest.mark.parametrize("K", [5, 1, 0])
def test_semantic_denoiser_shapes(B, N, K):
    d = make_inputs(B, N, K)
    net = seeded(SemanticDenoiser, SemanticDenoiserConfig.preset("quick", cond_channels=K))
    y = net(d["c_t"], d["t"], d["pts"], d["scm"])
    assert y.shape == (B, N) and torch.isfinite(y).all()
    # an int timestep is broadcast to the batch
    assert torch.allclose(net(d["c_t"], 7, d["pts"], d["scm"]),
                          net(d["c_t"], torch.full((B,), 7), d["pts"], d["scm"]))
    if K == 1:  # a (B, N) binary / Gaussian map is accepted for K = 1
        assert torch.allclose(net(d["c_t"], d["t"], d["pts"], d["scm"][..., 0]), y)
    # precomputed neighbours give the same result
    knn = knn_indices(d["pts"], net.config.local_k)
    assert torch.allclose(net(d["c_t"], d["t"], d["pts"], d["scm"], knn=knn), y)


def test_semantic_denoiser_with_normals_and_activation():
    d = make_inputs(2, 40)
    net = seeded(SemanticDenoiser, use_normals=True, out_activation="sigmoid")
    y = net(d["c_t"], d["t"], d["pts"], d["scm"], normals=d["normals"])
    assert y.shape == (2, 40) and bool(((y > 0) & (y < 1)).all())
    with pytest.raises(InputError, match="use_normals"):
        net(d["c_t"], d["t"], d["pts"], d["scm"])
    with pytest.raises(InputError, match="out_activation"):
        SemanticDenoiserConfig(out_activation="relu")


@pytest.mark.parametrize("B", [1, 3])
def test_flat_and_contact_shapes(B):
    N = 96
    d = make_inputs(B, N)
    flat = seeded(FlatSemanticDenoiser, n_points=N)
    assert flat(d["c_t"], d["t"], d["pts"], d["scm"]).shape == (B, N)
    for N2 in (1, 50, 700):
        d2 = make_inputs(B, N2)
        con = seeded(ContactDenoiser)
        y = con(d2["m_t"], d2["t"], d2["pts"], d2["contact"])
        assert y.shape == (B, 61) and torch.isfinite(y).all()


def test_flat_variant_rejects_wrong_N():
    net = seeded(FlatSemanticDenoiser, n_points=128)
    d = make_inputs(2, 100)
    with pytest.raises(InputError, match=r"n_points=128.*N=100.*SemanticDenoiser"):
        net(d["c_t"], d["t"], d["pts"], d["scm"])


def test_input_errors_name_the_input():
    d = make_inputs(2, 30)
    sem = seeded(SemanticDenoiser)
    with pytest.raises(InputError, match=r"obj_points.*obj_points\[None\]"):
        sem(d["c_t"], d["t"], d["pts"][0], d["scm"])
    with pytest.raises(InputError, match="cond is required"):
        sem(d["c_t"], d["t"], d["pts"], None)
    with pytest.raises(InputError, match=r"cond must have shape \(2, 30, 5\)"):
        sem(d["c_t"], d["t"], d["pts"], d["scm"][..., :4])
    with pytest.raises(InputError, match="x_t"):
        sem(d["c_t"][:, :10], d["t"], d["pts"], d["scm"])
    with pytest.raises(InputError, match=r"t must"):
        sem(d["c_t"], d["t"][:1], d["pts"], d["scm"])
    con = seeded(ContactDenoiser)
    with pytest.raises(InputError, match="contact is required"):
        con(d["m_t"], d["t"], d["pts"], None)
    with pytest.raises(InputError, match=r"\(B, 61\)"):
        con(d["m_t"][:, :48], d["t"], d["pts"], d["contact"])


# ------------------------------------------------------------------------------------------- permutations
@pytest.mark.parametrize("K,use_normals,local_k", [(5, False, 16), (1, True, 16), (0, False, 16), (5, False, 0)])
def test_semantic_denoiser_is_permutation_equivariant(K, use_normals, local_k):
    B, N = 3, 200
    d = make_inputs(B, N, K)
    net = seeded(SemanticDenoiser, cond_channels=K, use_normals=use_normals, local_k=local_k).eval()
    perm = torch.randperm(N, generator=torch.Generator().manual_seed(1))
    nrm = d["normals"] if use_normals else None
    y = net(d["c_t"], d["t"], d["pts"], d["scm"], normals=nrm)
    yp = net(d["c_t"][:, perm], d["t"], d["pts"][:, perm], None if d["scm"] is None else d["scm"][:, perm],
             normals=None if nrm is None else nrm[:, perm])
    err = (yp - y[:, perm]).abs().max().item()
    RESULTS[f"equivariance K={K} local_k={local_k}"] = err
    assert err < 1e-5, err


def test_contact_denoiser_is_permutation_invariant():
    d = make_inputs(2, 150)
    net = seeded(ContactDenoiser).eval()
    perm = torch.randperm(150)
    y = net(d["m_t"], d["t"], d["pts"], d["contact"])
    yp = net(d["m_t"], d["t"], d["pts"][:, perm], d["contact"][:, perm])
    assert (y - yp).abs().max() < 1e-5


# ----------------------------------------------------------------------------------------- condition is used
def test_condition_is_used_and_ignored_when_unconditioned():
    d = make_inputs(2, 64)
    other = make_inputs(2, 64, seed=9)
    sem = seeded(SemanticDenoiser)
    a = sem(d["c_t"], d["t"], d["pts"], d["scm"])
    b = sem(d["c_t"], d["t"], d["pts"], other["scm"])
    RESULTS["semantic cond effect"] = (a - b).abs().max().item()
    assert (a - b).abs().max() > 1e-3
    # the gradient reaches the condition
    scm = d["scm"].clone().requires_grad_(True)
    sem(d["c_t"], d["t"], d["pts"], scm).sum().backward()
    assert scm.grad.abs().sum() > 0

    flat = seeded(FlatSemanticDenoiser, n_points=64)
    f1, f2 = flat(d["c_t"], d["t"], d["pts"], d["scm"]), flat(d["c_t"], d["t"], d["pts"], other["scm"])
    assert (f1 - f2).abs().max() > 1e-3

    sem0 = seeded(SemanticDenoiser, cond_channels=0)
    a0 = sem0(d["c_t"], d["t"], d["pts"], None)
    assert torch.equal(a0, sem0(d["c_t"], d["t"], d["pts"], other["scm"]))
    assert torch.equal(a0, sem0(d["c_t"], d["t"], d["pts"], d["scm"]))

    con = seeded(ContactDenoiser)
    c1 = con(d["m_t"], d["t"], d["pts"], d["contact"])
    c2 = con(d["m_t"], d["t"], d["pts"], other["contact"])
    RESULTS["contact cond effect"] = (c1 - c2).abs().max().item()
    assert (c1 - c2).abs().max() > 1e-3

    con0 = seeded(ContactDenoiser, use_contact=False)
    u = con0(d["m_t"], d["t"], d["pts"], None)
    assert torch.equal(u, con0(d["m_t"], d["t"], d["pts"], other["contact"]))
    # ... but the object still matters to it
    assert (u - con0(d["m_t"], d["t"], other["pts"])).abs().max() > 1e-3
    # same architecture: the unconditioned model loads the conditioned one's weights
    con0.load_state_dict(con.state_dict())


# ------------------------------------------------------------------------------------- contact_pool="moments"
def test_contact_moments_of_a_known_region():
    # 4 points; points 0 and 1 in contact (heat 1 -> weight 1), point 2 at heat 0.75 (weight 0.5), point 3 none.
    pts = torch.tensor([[[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.05]]],
                       dtype=torch.float64)
    heat = torch.tensor([[[1.0], [1.0], [0.75], [0.0]]], dtype=torch.float64)
    feats = torch.tensor([[[1.0, 0.0], [3.0, 0.0], [0.0, 5.0], [100.0, 100.0]]], dtype=torch.float64)
    out = contact_moments(pts, heat, feats, xyz_scale=10.0)
    assert out.shape == (1, N_MOMENTS + 2)
    w = torch.tensor([1.0, 1.0, 0.5, 0.0], dtype=torch.float64) / 2.5
    mean = (w[:, None] * pts[0]).sum(0)                           # (0, 0.004, 0)
    assert out[0, 0] == pytest.approx(2.5 / 4)                     # mass: mean weight
    assert torch.allclose(out[0, 1:4], mean * 10.0)
    d = pts[0] - mean
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0)
    want = torch.stack([cov[0, 0], cov[1, 1], cov[2, 2], cov[0, 1], cov[0, 2], cov[1, 2]]) * 50.0 ** 2
    assert torch.allclose(out[0, 4:10], want)
    assert cov[0, 0] * 2500 == pytest.approx((2 * 0.01 ** 2 / 2.5) * 2500)   # x spread of the two contacts
    assert torch.allclose(out[0, 10:], torch.tensor([(1 + 3) / 2.5, 0.5 * 5 / 2.5], dtype=torch.float64))
    # no contact at all: zeros but the mass (0), no NaN
    assert torch.equal(contact_moments(pts, torch.zeros_like(heat), feats, 10.0), torch.zeros(1, N_MOMENTS + 2,
                                                                                               dtype=torch.float64))


def test_moments_pool_sees_where_the_contact_is_and_stays_permutation_invariant():
    d = make_inputs(2, 150)
    net = seeded(ContactDenoiser, contact_pool="moments").eval()
    perm = torch.randperm(150)
    y = net(d["m_t"], d["t"], d["pts"], d["contact"])
    assert (y - net(d["m_t"], d["t"], d["pts"][:, perm], d["contact"][:, perm])).abs().max() < 1e-5
    assert net.proj.in_features == seeded(ContactDenoiser).proj.in_features + N_MOMENTS + 64  # quick: 64 point feats
    # the unconditioned baseline has no contact region: the option changes nothing there
    assert seeded(ContactDenoiser, contact_pool="moments", use_contact_map=False).moments is False
    with pytest.raises(InputError, match="contact_pool must be one of"):
        ContactDenoiserConfig(contact_pool="mean")


# --------------------------------------------------------------------------------------------------- overfitting
def _overfit(net, call, x0, t, noise, steps=300, lr=3e-3):
    sched = NoiseSchedule.cosine(1000)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    first = last = None
    for _ in range(steps):
        out = x0_prediction_loss(sched, lambda x, tt: call(net, x, tt), x0, t=t, noise=noise)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        first = out.loss.item() if first is None else first
        last = out.loss.item()
    return first, last


@pytest.mark.parametrize("name,min_ratio",
                         [("semantic", 50.0), ("flat", 1e3), ("contact", 1e3), ("contact-moments", 1e3),
                          ("contact-uncond", 1e3)])
def test_each_denoiser_overfits_one_batch(name, min_ratio):
    """x0-prediction on one fixed batch (fixed t and noise): the loss drops by a large factor in 300 Adam steps.
    Semantic: random per-point targets, the hardest case for a per-point network."""
    B, N = 4, 128
    d = make_inputs(B, N)
    g = d["g"]
    target_map = torch.rand(B, N, generator=g)
    target_mano = randn((B, 61), g)
    if name == "semantic":
        net, x0 = seeded(SemanticDenoiser), target_map
        call = lambda n, x, t: n(x, t, d["pts"], d["scm"])  # noqa: E731
    elif name == "flat":
        net, x0 = seeded(FlatSemanticDenoiser, n_points=N), target_map
        call = lambda n, x, t: n(x, t, d["pts"], d["scm"])  # noqa: E731
    elif name in ("contact", "contact-moments"):
        net = seeded(ContactDenoiser, contact_pool="moments" if name == "contact-moments" else "max")
        x0 = target_mano
        call = lambda n, x, t: n(x, t, d["pts"], d["contact"])  # noqa: E731
    else:
        net, x0 = seeded(ContactDenoiser, use_contact=False), target_mano
        call = lambda n, x, t: n(x, t, d["pts"])  # noqa: E731
    first, last = _overfit(net, call, x0, d["t"], randn(x0.shape, g))
    RESULTS[f"overfit {name}"] = (first, last, first / last)
    assert first / last > min_ratio, (first, last)


# ---------------------------------------------------------------------------------------------- devices, dtypes
def test_device_and_dtype_agnostic():
    """No tensor is created on a hard-coded device or dtype: the models run on the meta device and in float64."""
    d = make_inputs(2, 32)
    for net, args in [
        (seeded(SemanticDenoiser), ("c_t", "t", "pts", "scm")),
        (seeded(FlatSemanticDenoiser, n_points=32), ("c_t", "t", "pts", "scm")),
        (seeded(ContactDenoiser), ("m_t", "t", "pts", "contact")),
        (seeded(ContactDenoiser, use_contact=False), ("m_t", "t", "pts", "contact")),
    ]:
        y64 = net.double()(*[d[a].double() if d[a].is_floating_point() else d[a] for a in args])
        assert y64.dtype == torch.float64
        meta = net.to("meta")
        y = meta(*[d[a].to("meta") for a in args])
        assert y.device.type == "meta" and y.shape == y64.shape


def test_denoiser_runs_inside_the_sampler():
    d = make_inputs(2, 50)
    net = seeded(SemanticDenoiser, out_activation="sigmoid").eval()
    sched = NoiseSchedule.cosine(100)
    out = ddim_sample(sched, lambda x, t: net(x, t, d["pts"], d["scm"]), (2, 50), steps=5, clip_x0=(0, 1),
                      generator=torch.Generator().manual_seed(0))
    assert out.shape == (2, 50) and bool(((out >= 0) & (out <= 1)).all())


# ---------------------------------------------------------------------------------------------------- configs
def test_presets_and_config_round_trip():
    for cfg_cls, net_cls, kw in [(SemanticDenoiserConfig, SemanticDenoiser, {}),
                                 (FlatSemanticDenoiserConfig, FlatSemanticDenoiser, {}),
                                 (ContactDenoiserConfig, ContactDenoiser, {})]:
        quick, paper = cfg_cls.preset("quick"), cfg_cls.preset("paper")
        assert cfg_cls.from_dict(paper.to_dict()) == paper
        n_quick = sum(p.numel() for p in net_cls(quick).parameters())
        n_paper = sum(p.numel() for p in net_cls(paper).parameters())
        assert n_paper > 5 * n_quick
        with pytest.raises(InputError, match="preset"):
            cfg_cls.preset("huge")
        with pytest.raises(InputError, match="unknown"):
            cfg_cls.from_dict({"widht": 3})
    assert SemanticDenoiserConfig.preset("quick", cond_channels=1).cond_channels == 1
    # the paper-size per-point network runs on a small input too
    d = make_inputs(1, 16)
    paper_net = seeded(SemanticDenoiser, SemanticDenoiserConfig.preset("paper"))
    assert paper_net(d["c_t"], d["t"], d["pts"], d["scm"]).shape == (1, 16)


# ------------------------------------------------------------------------------------------------- normaliser
def test_param_normalizer_round_trip():
    g = torch.Generator().manual_seed(0)
    scales = torch.cat([torch.full((48,), 0.5), torch.full((3,), 0.05), torch.zeros(10)])  # rad | m | betas = 0
    data = randn((500, 61), g) * scales + torch.linspace(-1, 1, 61)
    norm = ParamNormalizer.from_data(data)
    assert bool(norm.fitted)
    z = norm.normalize(data)
    assert torch.allclose(z[:, :51].mean(0), torch.zeros(51), atol=1e-5)
    assert torch.allclose(z[:, :51].std(0), torch.ones(51), atol=1e-4)
    assert torch.allclose(norm.std[51:], torch.full((10,), 1e-2))  # constant betas: std floored, not blown up
    assert torch.allclose(norm.denormalize(z), data, atol=1e-5)
    x = randn((4, 7, 61), g)
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x, atol=1e-5)
    fresh = ParamNormalizer()
    assert torch.equal(fresh.normalize(x), x) and not bool(fresh.fitted)
    fresh.load_state_dict(norm.state_dict())
    assert torch.equal(fresh.normalize(x), norm.normalize(x)) and bool(fresh.fitted)
    with pytest.raises(InputError, match=r"\(\.\.\., 61\)"):
        norm.normalize(torch.zeros(3, 60))
    with pytest.raises(InputError, match="M >= 2"):
        ParamNormalizer().fit(torch.zeros(1, 61))


def test_report_numbers():
    """Print the numbers collected above (shown with ``pytest -s``)."""
    for k, v in RESULTS.items():
        print(f"\n  {k}: {v}", end="")
    print()
