"""Every knob of the per-day reconstruction, in one dataclass with splatfacto / gsplat defaults.

Defaults follow gsplat's MCMC recipe (``simple_trainer.py mcmc``: ``MCMCStrategy`` with
``init_opa=0.5``, ``init_scale=0.1``, ``opacity_reg=0.01``, ``scale_reg=0.01``) and the 3DGS
learning rates; the schedule constants are those of Kheradmand et al. 2024 (3DGS as MCMC, Sec. 4):
relocate and grow every 100 steps strictly between steps 500 and 25k, noise every step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class ReconConfig:
    """Per-day reconstruction settings (units in the names; learning rates are Adam step sizes)."""

    # Training steps; None: the device's profile (STEPS_BY_DEVICE, resolved by for_device).
    iterations: int | None = None
    seed: int = 0

    # MCMC densification (gsplat MCMCStrategy defaults, except the cap). cap_max: the most Gaussians;
    # None follows the data: cap_per_masked_pixel x the training views' plant (mask) pixels, within
    # [cap_min, cap_limit]. A seedling seen at 96 x 80 px covers ~270 mask pixels over 15 views,
    # where 300 000 Gaussians made a CPU run of minutes one of hours; a 1024 x 768 day of a grown
    # plant reaches the 300 000 that fit a 15-camera day on a GPU.
    cap_max: int | None = None
    cap_per_masked_pixel: float = 1.0
    cap_min: int = 1_000
    cap_limit: int = 300_000
    refine_start: int = 500
    refine_stop: int = 25_000
    refine_every: int = 100
    growth_rate: float = 0.05
    min_opacity: float = 0.005
    noise_lr: float = 5e5
    # Largest relocation multiplicity N in Eq. 9 (gsplat's binomial table holds n < 51).
    max_relocation_ratio: int = 51

    # Regularisers added to the photometric loss.
    opacity_reg: float = 0.01
    scale_reg: float = 0.01
    # Rendered alpha outside the masks -> 0 (mean alpha over the pixels outside the mask).
    mask_alpha_weight: float = 1.0
    ssim_lambda: float = 0.2

    # Per-image RGB gain and bias applied to the render; squared distance to identity is penalised.
    lighting: bool = True
    lighting_lr: float = 1e-3
    lighting_reg: float = 1.0

    # Adam learning rates. Means: lr * scene extent [m], decayed exponentially to means_lr_final.
    means_lr: float = 1.6e-4
    means_lr_final: float = 1.6e-6
    quats_lr: float = 1e-3
    scales_lr: float = 5e-3
    opacities_lr: float = 5e-2
    sh_dc_lr: float = 2.5e-3
    sh_rest_lr: float = 2.5e-3 / 20
    adam_eps: float = 1e-15

    # Spherical harmonics: one degree more every sh_degree_interval steps, up to sh_degree.
    sh_degree: int = 3
    sh_degree_interval: int = 1000

    # Initialisation: opacity and scale (x mean distance to the 3 nearest neighbours), and the
    # number of random points drawn inside the masks' visual hull when the day has no points.ply.
    init_opacity: float = 0.5
    init_scale: float = 0.1
    init_hull_points: int = 20_000
    # Colour the initial Gaussians from the images even when the point cloud has colours (a rig's
    # cloud colours need not match the photos' exposure); False keeps the cloud's (e.g. COLMAP's).
    init_colours_from_images: bool = True

    # Scene extent [m] = extent_margin x largest camera distance from the cameras' mean centre.
    extent_margin: float = 1.1
    # Render background (r, g, b in 0..1). None: the median colour outside the masks (black
    # without masks), so that anti-aliased plant edges blend towards the colour they were shot on.
    background: tuple[float, float, float] | None = None
    # Train and score each masked view over its photo's own background behind the plant
    # (recon.init.photo_backgrounds) instead of that one colour: a mask drawn a pixel or two too
    # wide then asks for background there, which the splats need not paint as fringes (a real rig's
    # exposure, white balance and vignetting make it differ from any one colour). The value [px]:
    # how far past the mask's edge the photo is not trusted as background; None (default): the
    # colour. Off by default: with exact masks it costs held-out PSNR (BENCHMARKS.md, issue 16).
    photo_background_band_px: int | None = None

    # Host synchronisation (progress bar, logging hook, NaN check) every this many steps.
    sync_every: int = 25
    # Renders handed to the logging hook every this many steps (0: never).
    log_images_every: int = 500

    def __post_init__(self):
        if self.iterations is not None and self.iterations < 1:
            raise ValueError(f"iterations must be >= 1 (or null: the device's profile), got {self.iterations}")
        if self.cap_max is not None and self.cap_max < 1:
            raise ValueError(f"cap_max must be >= 1 (or null: from the mask pixels), got {self.cap_max}")
        if not 1 <= self.cap_min <= self.cap_limit:
            raise ValueError(f"need 1 <= cap_min <= cap_limit, got {self.cap_min} and {self.cap_limit}")
        if not 0 <= self.sh_degree <= 3:
            raise ValueError(f"sh_degree must be in 0..3, got {self.sh_degree}")
        if self.max_relocation_ratio < 1:
            raise ValueError(f"max_relocation_ratio must be >= 1, got {self.max_relocation_ratio}")
        if self.sync_every < 1:
            raise ValueError(f"sync_every must be >= 1, got {self.sync_every}")


# Training steps per device kind when ``ReconConfig.iterations`` is None. The GPU's are
# splatfacto's 7000. A CPU step costs ~50-100x a GPU step. On synthetic days at 96 x 80 and
# 320 x 256 px the held-out masked PSNR does not rise past 1000 steps, while on the real fern it
# gains 1.6 dB from 1000 to 2000; 2000 also gives MCMC 15 relocations and is above the 1500 steps
# of the registration figures on trained clouds (BENCHMARKS.md, "CPU profile").
STEPS_BY_DEVICE = {"cuda": 7000, "cpu": 2000}


def for_device(config: ReconConfig, device_type: str) -> ReconConfig:
    """``config`` with its training steps resolved for a ``cpu`` or ``cuda`` device."""
    if config.iterations is not None:
        return config
    return replace(config, iterations=STEPS_BY_DEVICE[device_type])


def profile_note(config: ReconConfig, device_type: str, option: str = "--set recon.iterations=N") -> str | None:
    """The line a command prints when the CPU profile sets the training steps (None otherwise);
    ``option`` is how that command's user changes them."""
    if config.iterations is not None or device_type != "cpu":
        return None
    return (f"training on the CPU: {STEPS_BY_DEVICE['cpu']} steps per day (the GPU profile's "
            f"{STEPS_BY_DEVICE['cuda']}); {option} changes it")


def with_cap(config: ReconConfig, masked_pixels: int) -> ReconConfig:
    """``config`` with its Gaussian cap resolved for views holding ``masked_pixels`` plant pixels."""
    if config.cap_max is not None:
        return config
    cap = int(round(config.cap_per_masked_pixel * masked_pixels))
    return replace(config, cap_max=min(max(cap, config.cap_min), config.cap_limit))
