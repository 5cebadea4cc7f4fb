"""Per-day training loop: Adam on the splat parameters, masked photometric loss, MCMC densification.

One step: pick the next training image (a fresh random order every epoch), render it, apply its
lighting factor, compute

    L = (1 - l) L1_mask + l (1 - SSIM_mask)                          photometric, inside the mask
      + w_alpha mean(alpha outside the mask) + opacity_reg mean(o)   opacity loss
      + scale_reg mean(s) + lighting_reg |factor - identity|^2      regularisers

step Adam (means' learning rate decays exponentially), then let the MCMC strategy relocate, grow
and perturb. The host synchronises only every ``sync_every`` steps (progress bar, logging hook,
divergence check), so a GPU run is not throttled by per-step read-backs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch

from growsplat.cloud import Cloud
from growsplat.data import View, masked_pixels
from growsplat.raster import rasterize
from growsplat.recon.config import ReconConfig, for_device, with_cap
from growsplat.recon.evaluate import composite_reference, over_background, psnr, view_scores
from growsplat.recon.init import (
    estimate_background,
    initial_points,
    scene_extent,
    splats_from_points,
    view_backgrounds,
)
from growsplat.recon.lighting import LightingFactors
from growsplat.recon.losses import opacity_loss, photometric_loss, scale_loss
from growsplat.recon.mcmc import MCMCStrategy
from growsplat.splats import Splats

# log(step, scalars, render): scalars (loss, psnr, gaussians) for every step; a render (H, W, 3)
# float32 numpy in 0..1, under the image's lighting factor, every config.log_images_every steps.
# growsplat.viz.Logger.training_hook makes one that writes to Rerun.
LogHook = Callable[[int, dict, "np.ndarray | None"], None]


class ReconstructionDiverged(RuntimeError):
    """The loss became NaN or infinite."""


@dataclass
class TrainResult:
    """Trained splats (detached, on the training device), the run's figures, the render background."""

    splats: Splats
    metrics: dict
    lighting: LightingFactors | None
    background: tuple[float, float, float]


def _check_views(views: list[View]) -> None:
    if not views:
        raise ValueError("train: no training views")
    for view in views:
        if view.mask is not None and not view.mask.any():
            raise ValueError(f"view {view.name}: the mask has no plant pixel; fix the segmentation or drop the view")


def _learning_rates(config: ReconConfig, extent_m: float) -> dict[str, float]:
    return {
        "means": config.means_lr * extent_m,
        "quats": config.quats_lr,
        "log_scales": config.scales_lr,
        "logit_opacities": config.opacities_lr,
        "sh_dc": config.sh_dc_lr,
        "sh_rest": config.sh_rest_lr,
    }


def _means_lr(config: ReconConfig, extent_m: float, step: int) -> float:
    """Exponential decay from means_lr to means_lr_final (both x extent) over the run."""
    t = min(step / config.iterations, 1.0)
    return config.means_lr * extent_m * (config.means_lr_final / config.means_lr) ** t


def _progress_bar(total: int):
    # tqdm is imported only when a bar is wanted: the GPU machine may not have it.
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="reconstruct", dynamic_ncols=True)


def train(
    views: list[View],
    init_points: Cloud | None,
    config: ReconConfig,
    device: torch.device | str,
    progress: bool = True,
    log: LogHook | None = None,
) -> TrainResult:
    """Train splats on ``views`` from ``init_points`` (None: the masks' visual hull).

    The initial colours come from the images unless ``config.init_colours_from_images`` is False
    and ``init_points.colors`` is given.
    Deterministic for ``config.seed`` on CPU. Raises ReconstructionDiverged on a NaN/inf loss.
    """
    _check_views(views)
    device = torch.device(device)
    config = with_cap(for_device(config, device.type), masked_pixels(views))
    start = time.perf_counter()
    generator = torch.Generator().manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)

    points, colours = initial_points(
        views,
        None if init_points is None else init_points.points,
        None if init_points is None or config.init_colours_from_images else init_points.colors,
        config,
        rng,
    )
    initial = splats_from_points(points, colours, config, device, generator)
    params = {name: torch.nn.Parameter(t.contiguous()) for name, t in initial.tensors().items()}
    extent = scene_extent([v.camera for v in views], config.extent_margin)
    lrs = _learning_rates(config, extent)
    optimizer = torch.optim.Adam(
        [{"params": [p], "lr": lrs[name], "name": name} for name, p in params.items()],
        eps=config.adam_eps,
        fused=device.type == "cuda",
    )
    means_group = next(g for g in optimizer.param_groups if g["name"] == "means")
    lighting = LightingFactors(len(views), device) if config.lighting else None
    lighting_opt = (
        torch.optim.Adam(lighting.parameters(), lr=config.lighting_lr, fused=device.type == "cuda") if lighting else None
    )
    strategy = MCMCStrategy(config, generator)

    bg_rgb = estimate_background(views) if config.background is None else tuple(config.background)
    background = torch.tensor(bg_rgb, dtype=torch.float32, device=device)
    images = [torch.from_numpy(v.image).to(device) for v in views]
    masks = [None if v.mask is None else torch.from_numpy(v.mask).to(device) for v in views]
    behind = view_backgrounds(views, background, config.photo_background_band_px)
    targets = [composite_reference(im, m, b) for im, m, b in zip(images, masks, behind)]

    bar = _progress_bar(config.iterations) if progress else None
    pending: list[tuple[int, torch.Tensor, torch.Tensor]] = []
    order: list[int] = []
    recent_losses: list[float] = []
    curve: dict[str, list] = {"step": [], "loss": [], "psnr": [], "gaussians": []}
    for step in range(config.iterations):
        if not order:
            order = torch.randperm(len(views), generator=generator).tolist()
        i = order.pop()
        sh_degree = min(step // config.sh_degree_interval, config.sh_degree)
        out = rasterize(Splats(**params), views[i].camera, background=background, sh_degree=sh_degree)
        rgb = over_background(out, background, behind[i])
        rgb = lighting.shade(rgb, out.alpha, i, behind[i]) if lighting else rgb
        loss = (
            photometric_loss(rgb, targets[i], masks[i], config.ssim_lambda)
            + opacity_loss(out.alpha, masks[i], params["logit_opacities"], config)
            + scale_loss(params["log_scales"], config)
        )
        if lighting:
            loss = loss + config.lighting_reg * lighting.regulariser(i)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        if lighting_opt:
            lighting_opt.step()
            lighting_opt.zero_grad(set_to_none=True)
        means_lr = _means_lr(config, extent, step + 1)
        means_group["lr"] = means_lr
        strategy.step_post_backward(params, optimizer, step, means_lr)

        pending.append((step, loss.detach(), psnr(rgb.detach(), targets[i], masks[i])))
        if log and config.log_images_every and step % config.log_images_every == 0:
            log(step, {}, rgb.detach().cpu().numpy())
        if len(pending) == config.sync_every or step == config.iterations - 1:
            values = torch.stack([torch.stack([l, p]) for _, l, p in pending]).cpu().numpy()
            if not np.all(np.isfinite(values[:, 0])):
                bad = pending[int(np.argmin(np.isfinite(values[:, 0])))][0]
                raise ReconstructionDiverged(
                    f"loss became NaN/inf at step {bad}; lower the learning rates or check the views' images"
                )
            n_gaussians = params["means"].shape[0]
            if log:
                for (s, _, _), (l, p) in zip(pending, values):
                    log(s, {"loss": float(l), "psnr": float(p), "gaussians": float(n_gaussians)}, None)
            recent_losses = values[:, 0].tolist()
            curve["step"].append(step)
            curve["loss"].append(float(values[:, 0].mean()))
            curve["psnr"].append(float(values[:, 1].mean()))
            curve["gaussians"].append(n_gaussians)
            if bar:
                bar.set_postfix(loss=f"{values[:, 0].mean():.4f}", psnr=f"{values[:, 1].mean():.2f}", gaussians=n_gaussians)
                bar.update(len(pending))
            pending = []
    if bar:
        bar.close()

    splats = Splats(**{k: v.detach() for k, v in params.items()})
    train_psnr = _train_psnr(splats, views, images, masks, background, behind, lighting)
    seconds = time.perf_counter() - start
    metrics = {
        "iterations": config.iterations,
        "final_loss": float(np.mean(recent_losses)),
        "train_psnr_masked": train_psnr,
        "gaussians": len(splats),
        "initial_gaussians": len(initial),
        "scene_extent_m": extent,
        "background": list(bg_rgb),
        "seconds": seconds,
        "seconds_per_iteration": seconds / config.iterations,
        "curve": curve,
        "config": asdict(config),
    }
    return TrainResult(splats, metrics, lighting, bg_rgb)


@torch.no_grad()
def _train_psnr(splats, views, images, masks, background, behind, lighting) -> float:
    """Mean masked PSNR [dB] over the training views, each over what it was trained over and under
    its lighting factor."""
    values = []
    for i, view in enumerate(views):
        out = rasterize(splats, view.camera, background=background)
        rgb = over_background(out, background, behind[i])
        rgb = lighting.shade(rgb, out.alpha, i, behind[i]) if lighting else rgb
        values.append(view_scores(view.name, rgb, images[i], masks[i], behind[i]).psnr_masked)
    return float(np.mean(values))
