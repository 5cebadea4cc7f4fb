"""MCMC densification: Warp kernels against independent formulas, and the strategy's bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import integrate

from growsplat.camera import PinholeCamera
from growsplat.kernels import mcmc as kernels
from growsplat.raster import rasterize
from growsplat.recon.config import ReconConfig
from growsplat.recon.mcmc import MCMCStrategy
from growsplat.splats import Splats, rgb_to_sh_dc
from parity import case, cpu_results
from reference_renderer import rotation_from_quaternion


def paper_scale_factor(opacity: float, n: int) -> tuple[float, float]:
    """(o', s'/s) of Eq. 9 computed through its integral form, independently of the kernel's sum.

    The N stacked copies' opacity along the central ray is 1 - (1 - o' g(u))^N with the profile
    g(u) = exp(-u^2); Eq. 9 matches its integral to the source's o * integral of g(u / (s'/s)):
        o (s'/s) sqrt(pi) / 2 = integral_0^inf [1 - (1 - o' exp(-u^2))^N] du.
    """
    o_new = 1.0 - (1.0 - opacity) ** (1.0 / n)
    area, _ = integrate.quad(lambda u: 1.0 - (1.0 - o_new * math.exp(-u * u)) ** n, 0.0, math.inf, epsabs=1e-13)
    return o_new, opacity / (2.0 / math.sqrt(math.pi) * area)


def test_relocation_with_one_copy_is_identity():
    opacities = torch.tensor([0.01, 0.3, 0.77, 0.999])
    log_scales = torch.log(torch.tensor([[0.1, 0.2, 0.3], [1.0, 1.0, 1.0], [0.01, 0.5, 2.0], [3.0, 0.2, 0.02]]))
    samples = torch.arange(4, dtype=torch.int32)
    new_logit, new_log_scales = kernels.split_gaussians(
        torch.logit(opacities), log_scales, samples, torch.ones(4, dtype=torch.int32), min_opacity=0.005
    )
    torch.testing.assert_close(torch.sigmoid(new_logit), opacities, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(new_log_scales, log_scales, rtol=0, atol=1e-5)


@pytest.mark.parametrize("n", [2, 3, 7, 20, 51])
def test_relocation_matches_the_papers_formula(n):
    opacities = np.array([0.02, 0.3, 0.6, 0.95, 0.999])
    log_scales = torch.log(torch.tensor([[0.05, 0.1, 0.2]] * len(opacities)))
    new_logit, new_log_scales = kernels.split_gaussians(
        torch.logit(torch.tensor(opacities, dtype=torch.float32)),
        log_scales,
        torch.arange(len(opacities), dtype=torch.int32),
        torch.full((len(opacities),), n, dtype=torch.int32),
        min_opacity=0.0,
    )
    for i, o in enumerate(opacities):
        o_new, factor = paper_scale_factor(float(o), n)
        assert float(torch.sigmoid(new_logit[i])) == pytest.approx(o_new, rel=1e-4)
        got = torch.exp(new_log_scales[i] - log_scales[i])
        torch.testing.assert_close(got, torch.full((3,), factor), rtol=1e-4, atol=0)


def test_relocation_ratio_counts_every_draw_of_a_source():
    logit = torch.logit(torch.tensor([0.3, 0.9, 0.5]))
    log_scales = torch.zeros(3, 3)
    # source 1 drawn three times: it and its three copies are 4 Gaussians, o' = 1 - 0.1^(1/4).
    new_logit, _ = kernels.relocation_targets(logit, log_scales, torch.tensor([0, 1, 1, 1]), 51, 0.005)
    expected = torch.tensor([1 - 0.7**0.5, 1 - 0.1**0.25, 1 - 0.1**0.25, 1 - 0.1**0.25])
    torch.testing.assert_close(torch.sigmoid(new_logit), expected, rtol=1e-5, atol=1e-6)


def test_sampling_follows_the_weights_and_skips_zero_weights():
    weights = torch.tensor([0.0, 1.0, 0.0, 3.0, 0.5, 0.0])
    count = 40_000
    samples = kernels.sample_by_weight(weights, count, seed=11)
    freq = torch.bincount(samples.long(), minlength=len(weights)).double() / count
    p = weights.double() / weights.sum()
    assert torch.all(freq[weights == 0] == 0)
    sigma = torch.sqrt(p * (1 - p) / count)
    assert torch.all((freq - p).abs() <= 5 * sigma + 1e-12), (freq, p)
    assert torch.equal(samples, kernels.sample_by_weight(weights, count, seed=11))
    assert not torch.equal(samples, kernels.sample_by_weight(weights, count, seed=12))


def _params(opacities, n_rest=15, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = len(opacities)
    tensors = {
        "means": torch.randn(n, 3, generator=g),
        "quats": torch.randn(n, 4, generator=g),
        "log_scales": torch.randn(n, 3, generator=g) - 3,
        "logit_opacities": torch.logit(torch.as_tensor(opacities, dtype=torch.float32)),
        "sh_dc": torch.randn(n, 3, generator=g),
        "sh_rest": torch.randn(n, n_rest, 3, generator=g),
    }
    params = {k: torch.nn.Parameter(v.contiguous()) for k, v in tensors.items()}
    optimizer = torch.optim.Adam([{"params": [p], "lr": 1e-3, "name": k} for k, p in params.items()])
    loss = sum((p**2).sum() for p in params.values())
    loss.backward()
    optimizer.step()
    optimizer.zero_grad()
    return params, optimizer


def test_relocate_moves_dead_gaussians_onto_live_ones_and_resets_their_moments():
    opacities = [0.9, 0.001, 0.5, 0.002, 0.7, 0.004, 0.3, 0.8]
    params, optimizer = _params(opacities)
    before = {k: v.detach().clone() for k, v in params.items()}
    strategy = MCMCStrategy(ReconConfig(cap_max=300_000), torch.Generator().manual_seed(3))
    assert strategy.relocate(params, optimizer) == 3
    dead = [1, 3, 5]
    alive = [0, 2, 4, 6, 7]
    new_o = torch.sigmoid(params["logit_opacities"].detach())
    assert torch.all(new_o > 0.005)
    for d in dead:
        # A relocated Gaussian is an exact copy (position, colour, rotation) of a live source.
        matches = [a for a in alive if torch.equal(params["means"][d], before["means"][a])]
        assert len(matches) == 1
        src = matches[0]
        for name in ("means", "quats", "sh_dc", "sh_rest", "logit_opacities", "log_scales"):
            assert torch.equal(params[name][d], params[name][src])
        assert new_o[d] < opacities[src]
        for name, p in params.items():
            for key in ("exp_avg", "exp_avg_sq"):
                assert torch.all(optimizer.state[p][key][[d, src]] == 0)
    untouched = [a for a in alive if torch.equal(params["logit_opacities"][a], before["logit_opacities"][a])]
    for a in untouched:
        assert torch.all(optimizer.state[params["means"]]["exp_avg_sq"][a] > 0)


def test_growth_adds_five_percent_and_respects_cap_max():
    params, optimizer = _params(np.linspace(0.1, 0.9, 100))
    strategy = MCMCStrategy(ReconConfig(cap_max=108), torch.Generator().manual_seed(0))
    assert strategy.grow(params, optimizer) == 5
    assert all(p.shape[0] == 105 for p in params.values())
    # the optimiser holds the new tensors, with zero moments for the new rows
    held = {id(g["params"][0]) for g in optimizer.param_groups}
    assert held == {id(p) for p in params.values()}
    for p in params.values():
        assert torch.all(optimizer.state[p]["exp_avg"][100:] == 0)
    assert strategy.grow(params, optimizer) == 3
    assert strategy.grow(params, optimizer) == 0
    assert params["means"].shape[0] == 108
    # each new Gaussian sits exactly on an older one
    old = params["means"].detach()[:100]
    for m in params["means"].detach()[100:]:
        assert torch.any(torch.all(old == m, dim=1))


def test_refine_schedule_is_gsplats():
    strategy = MCMCStrategy(ReconConfig(cap_max=300_000), torch.Generator())
    steps = [s for s in range(30_000) if strategy.is_refine_step(s)]
    assert steps[0] == 600 and steps[-1] == 24_900 and len(steps) == 244


def test_noise_is_gated_by_opacity_and_shaped_by_the_covariance():
    n = 20_000
    quat = torch.tensor([0.9, 0.2, -0.3, 0.1])
    log_scale = torch.log(torch.tensor([0.3, 0.1, 0.05]))
    R = rotation_from_quaternion(quat.double())
    sigma = R @ torch.diag(torch.exp(2 * log_scale.double())) @ R.T
    spread = {}
    for opacity in (0.9, 0.05, 0.001):
        means = torch.zeros(n, 3)
        logit = torch.full((n,), math.log(opacity / (1 - opacity)))
        kernels.perturb_means(
            means, quat.expand(n, 4).contiguous(), log_scale.expand(n, 3).contiguous(), logit,
            scaler=2.0, opacity_threshold=0.005, seed=5,
        )  # fmt: skip
        gate = 1.0 / (1.0 + math.exp(100.0 * (opacity - 0.005)))
        expected_cov = (2.0 * gate) ** 2 * sigma @ sigma.T
        d = means.double()
        empirical = d.T @ d / n
        torch.testing.assert_close(empirical, expected_cov, rtol=0, atol=0.05 * float(expected_cov.abs().max()) + 1e-30)
        spread[opacity] = float(d.abs().max())
    assert spread[0.9] < 1e-20  # opaque: gate ~ 1e-39, does not move
    assert spread[0.05] < 0.05 * spread[0.001]  # gate 0.011 against 0.6


def _stack(opacity: float, scale_m: float, n: int) -> Splats:
    """n identical Gaussians 2 m in front of the camera (an elongated ellipse, orange)."""
    return Splats(
        means=torch.tensor([[0.01, -0.02, 2.0]] * n),
        quats=torch.tensor([[0.9, 0.1, 0.2, 0.3]] * n),
        log_scales=torch.log(torch.tensor([[scale_m, 0.6 * scale_m, scale_m]] * n)),
        logit_opacities=torch.logit(torch.tensor([opacity] * n)),
        sh_dc=rgb_to_sh_dc(torch.tensor([[0.9, 0.5, 0.2]] * n)),
        sh_rest=torch.zeros(n, 0, 3),
    )


@pytest.mark.parametrize("opacity,n", [(0.3, 2), (0.3, 4), (0.8, 2), (0.8, 4)])
def test_relocation_approximately_preserves_the_rendered_footprint(opacity, n):
    """N copies with Eq. 9's (o', s') render close to the source; uncorrected copies do not."""
    cam = PinholeCamera(64, 64, 100.0, 100.0, 31.5, 31.5, np.eye(4), "c")
    o_new, factor = paper_scale_factor(opacity, n)
    new_logit, new_log_scales = kernels.split_gaussians(
        torch.logit(torch.tensor([opacity])), torch.log(torch.tensor([[0.1, 0.06, 0.1]])),
        torch.tensor([0]), torch.tensor([n]), min_opacity=0.0,
    )  # fmt: skip
    assert float(torch.sigmoid(new_logit[0])) == pytest.approx(o_new, rel=1e-4)
    assert float(torch.exp(new_log_scales[0, 0])) == pytest.approx(0.1 * factor, rel=1e-4)

    source = rasterize(_stack(opacity, 0.1, 1), cam)
    relocated = rasterize(_stack(o_new, 0.1 * factor, n), cam)
    opacity_only = rasterize(_stack(o_new, 0.1, n), cam)
    naive = rasterize(_stack(opacity, 0.1, n), cam)

    def footprint_error(out):
        return float((out.alpha - source.alpha).abs().sum() / source.alpha.sum())

    assert footprint_error(relocated) < 0.12
    assert footprint_error(relocated) < 0.7 * footprint_error(opacity_only)
    assert footprint_error(relocated) < 0.2 * footprint_error(naive)
    assert float((relocated.rgb - source.rgb).abs().max()) < 0.05


@case
def mcmc_parity(device: str) -> dict[str, np.ndarray]:
    g = torch.Generator().manual_seed(0)
    n = 5000
    weights = torch.rand(n, generator=g) * (torch.rand(n, generator=g) > 0.3)
    logit = torch.logit(weights.clamp(0.001, 0.999))
    log_scales = torch.randn(n, 3, generator=g) - 3
    quats = torch.randn(n, 4, generator=g)
    samples = kernels.sample_by_weight(weights.to(device), 20_000, seed=9)
    new_logit, new_log_scales = kernels.relocation_targets(logit.to(device), log_scales.to(device), samples, 51, 0.005)
    means = torch.zeros(n, 3, device=device)
    kernels.perturb_means(means, quats.to(device), log_scales.to(device), logit.to(device), 3.0, 0.005, seed=4)
    names = ("samples", "logit", "log_scales", "means")
    return {k: t.cpu().numpy() for k, t in zip(names, (samples, new_logit, new_log_scales, means))}


@pytest.mark.cuda
def test_kernels_agree_between_cpu_and_cuda():
    cpu, gpu = cpu_results("mcmc_parity"), mcmc_parity("cuda")
    np.testing.assert_array_equal(gpu["samples"], cpu["samples"])  # same counter-based random stream
    for k in ("logit", "log_scales", "means"):
        print(f"cpu vs cuda MCMC {k}: max abs diff {np.abs(gpu[k] - cpu[k]).max():.2e}")
        torch.testing.assert_close(torch.from_numpy(gpu[k]), torch.from_numpy(cpu[k]), rtol=1e-4, atol=1e-6)
