"""The MCMC densification strategy (Kheradmand et al. 2024), as a hook the trainer calls each step.

Like gsplat's ``MCMCStrategy`` the strategy owns no tensors: ``step_post_backward`` acts on the
trainer's parameters (a dict of ``nn.Parameter`` keyed by ``Splats`` field name) and on the Adam
optimiser that holds them, one parameter group per field. The maths runs in the Warp kernels of
``growsplat.kernels.mcmc``; this module does the bookkeeping: which Gaussians are dead, where copies
go, and the Adam moments of every Gaussian that was moved or created (reset to zero, so that stale
momentum does not fling a relocated Gaussian away).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from growsplat.kernels import mcmc as kernels
from growsplat.recon.config import ReconConfig

_SEED_RANGE = 2**31 - 1


@dataclass(frozen=True)
class RefineReport:
    """What one call of ``step_post_backward`` did."""

    relocated: int = 0
    added: int = 0


def _draw_seed(generator: torch.Generator) -> int:
    return int(torch.randint(0, _SEED_RANGE, (1,), generator=generator))


def _group_of(optimizer: torch.optim.Optimizer, param: torch.nn.Parameter) -> dict:
    for group in optimizer.param_groups:
        if group["params"][0] is param:
            return group
    raise KeyError("parameter not held by the optimiser")


def _reset_moments(optimizer: torch.optim.Optimizer, param: torch.nn.Parameter, index: torch.Tensor) -> None:
    for key, value in optimizer.state.get(param, {}).items():
        if key != "step" and torch.is_tensor(value) and value.shape == param.shape:
            value[index] = 0


def _append_rows(optimizer: torch.optim.Optimizer, params: dict, name: str, rows: torch.Tensor) -> None:
    """Replace ``params[name]`` by its rows followed by ``rows``; Adam moments of the new rows are zero."""
    old = params[name]
    new = torch.nn.Parameter(torch.cat([old.detach(), rows]), requires_grad=old.requires_grad)
    group = _group_of(optimizer, old)
    state = optimizer.state.pop(old, {})
    for key, value in state.items():
        if key != "step" and torch.is_tensor(value) and value.shape == old.shape:
            state[key] = torch.cat([value, torch.zeros_like(rows)])
    group["params"] = [new]
    if state:
        optimizer.state[new] = state
    params[name] = new


class MCMCStrategy:
    """Relocation of dead Gaussians, growth towards ``cap_max`` and SGLD position noise.

    Schedule (gsplat's): at steps ``refine_start < step < refine_stop`` with ``step % refine_every
    == 0`` first relocate, then grow; noise on every step. Random choices draw their Warp seeds
    from ``generator`` (a CPU ``torch.Generator``), so the draws follow the seed alone, whatever the device.
    """

    def __init__(self, config: ReconConfig, generator: torch.Generator):
        if config.cap_max is None:
            raise ValueError("MCMCStrategy needs a Gaussian cap: resolve it with recon.config.with_cap")
        self.config = config
        self.generator = generator

    def is_refine_step(self, step: int) -> bool:
        c = self.config
        return c.refine_start < step < c.refine_stop and step % c.refine_every == 0

    @torch.no_grad()
    def step_post_backward(
        self, params: dict[str, torch.nn.Parameter], optimizer: torch.optim.Optimizer, step: int, means_lr: float
    ) -> RefineReport:
        """Run after ``optimizer.step()`` of ``step``; ``means_lr`` is the means' current learning rate [m]."""
        report = RefineReport()
        if self.is_refine_step(step):
            report = RefineReport(self.relocate(params, optimizer), self.grow(params, optimizer))
        self.perturb(params, means_lr)
        return report

    def _split_sources(
        self, params: dict, optimizer: torch.optim.Optimizer, weights: torch.Tensor, count: int
    ) -> torch.Tensor:
        """Draw ``count`` sources ~ weights, give them their Eq. 9 opacity/scale; returns the sources."""
        c = self.config
        samples = kernels.sample_by_weight(weights, count, _draw_seed(self.generator))
        new_logit, new_log_scales = kernels.relocation_targets(
            params["logit_opacities"], params["log_scales"], samples, c.max_relocation_ratio, c.min_opacity
        )
        sources = samples.long()
        params["logit_opacities"].data[sources] = new_logit
        params["log_scales"].data[sources] = new_log_scales
        for param in params.values():
            _reset_moments(optimizer, param, sources)
        return sources

    @torch.no_grad()
    def relocate(self, params: dict[str, torch.nn.Parameter], optimizer: torch.optim.Optimizer) -> int:
        """Move every dead Gaussian (opacity <= min_opacity) onto a live one drawn ~ opacity."""
        opacities = torch.sigmoid(params["logit_opacities"])
        dead = opacities <= self.config.min_opacity
        n_dead = int(dead.sum())
        if n_dead == 0 or n_dead == len(dead):
            return 0
        sources = self._split_sources(params, optimizer, torch.where(dead, 0.0, opacities), n_dead)
        targets = dead.nonzero()[:, 0]
        for param in params.values():
            param.data[targets] = param.data[sources]
            _reset_moments(optimizer, param, targets)
        return n_dead

    @torch.no_grad()
    def grow(self, params: dict[str, torch.nn.Parameter], optimizer: torch.optim.Optimizer) -> int:
        """Add growth_rate x N Gaussians (capped at cap_max), copies of ones drawn ~ opacity."""
        n = params["means"].shape[0]
        n_new = min(self.config.cap_max, int((1.0 + self.config.growth_rate) * n)) - n
        if n_new <= 0:
            return 0
        sources = self._split_sources(params, optimizer, torch.sigmoid(params["logit_opacities"]), n_new)
        for name in list(params):
            _append_rows(optimizer, params, name, params[name].data[sources])
        return n_new

    @torch.no_grad()
    def perturb(self, params: dict[str, torch.nn.Parameter], means_lr: float) -> None:
        """Gated, covariance-shaped noise on the means, scaled by lr x noise_lr (Eq. 10-11)."""
        kernels.perturb_means(
            params["means"].data,
            params["quats"],
            params["log_scales"],
            params["logit_opacities"],
            scaler=means_lr * self.config.noise_lr,
            opacity_threshold=self.config.min_opacity,
            seed=_draw_seed(self.generator),
        )
