"""Image-quality metrics of splats on views: PSNR and SSIM inside the mask and on the full image.

- Masked: over the mask's pixels only (the plant).
- Full: over the whole image, the reference being the photo with everything outside the mask
  replaced by the render background, so that stray opacity outside the plant (floaters) costs.
  Views without a mask (e.g. LLFF) compare the raw photo, and both figures coincide.
- Exposure-matched (``psnr_masked_exposure``): the masked PSNR after the per-channel gain and
  bias that best map the render onto the photo (least squares over the mask). A held-out camera's
  exposure and white balance are unknown to the splats (the lighting factor is learned per training
  image), so a darker held-out camera costs the plain figure however good the splats are; this one
  scores what the splats can know.
PSNR = -10 log10(MSE) for images in 0..1 (MSE over pixels and channels). SSIM uses the 11 x 11
Gaussian window on the windows fully inside the image (as torchmetrics / skimage evaluate), averaged
over the mask's pixels for the masked figure.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from growsplat.data import View
from growsplat.raster import rasterize
from growsplat.recon.init import estimate_background, view_backgrounds
from growsplat.recon.losses import crop_valid, masked_mean, ssim_map
from growsplat.splats import Splats


@dataclass(frozen=True)
class ViewScores:
    """Metrics of one view (PSNR in dB, SSIM in [-1, 1])."""

    name: str
    psnr_masked: float
    ssim_masked: float
    psnr_full: float
    ssim_full: float
    psnr_masked_exposure: float


def psnr(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """PSNR [dB] of (H, W, 3) images in 0..1 over the pixels of ``mask`` (all when None)."""
    mse = masked_mean((render - reference).square(), mask)
    return -10.0 * torch.log10(mse.clamp_min(1e-10))


def ssim(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean SSIM of (H, W, 3) images over the windows fully inside the image (and centred in ``mask``)."""
    values = ssim_map(render, reference, valid=True)
    return masked_mean(values, None if mask is None else crop_valid(mask))


def exposure_matched(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """``render`` (H, W, 3) under the per-channel gain g and bias b minimising the squared error
    to ``reference`` over ``mask`` (all pixels when None): per channel, g = cov(r, p) / var(r),
    b = mean(p) - g mean(r)."""
    pick = (lambda x: x.reshape(-1, 3)) if mask is None else (lambda x: x[mask])  # noqa: E731
    r, p = pick(render), pick(reference)
    if len(r) == 0:
        return render
    r_mean, p_mean = r.mean(0), p.mean(0)
    variance = (r - r_mean).square().mean(0)
    gain = torch.where(variance > 1e-12, ((r - r_mean) * (p - p_mean)).mean(0) / variance.clamp_min(1e-12),
                       torch.ones_like(variance))
    return gain * render + (p_mean - gain * r_mean)


def composite_reference(image: torch.Tensor, mask: torch.Tensor | None, background: torch.Tensor) -> torch.Tensor:
    """The photo with the pixels outside ``mask`` set to ``background`` (what a perfect render shows)."""
    if mask is None:
        return image
    return torch.where(mask[..., None], image, background)


def view_scores(name: str, render: torch.Tensor, image: torch.Tensor, mask: torch.Tensor | None,
                background: torch.Tensor) -> ViewScores:  # fmt: skip
    """Masked and full-image PSNR / SSIM of one render against its photo, and the exposure-matched
    masked PSNR."""
    reference = composite_reference(image, mask, background)
    return ViewScores(
        name=name,
        psnr_masked=float(psnr(render, reference, mask)),
        ssim_masked=float(ssim(render, reference, mask)),
        psnr_full=float(psnr(render, reference)),
        ssim_full=float(ssim(render, reference)),
        psnr_masked_exposure=float(psnr(exposure_matched(render, reference, mask), reference, mask)),
    )


@dataclass(frozen=True)
class Evaluation:
    """Per-view scores and their means."""

    views: tuple[ViewScores, ...]

    def mean(self) -> dict[str, float]:
        """Mean of each metric over the views (NaN when there are none)."""
        keys = ("psnr_masked", "ssim_masked", "psnr_full", "ssim_full", "psnr_masked_exposure")
        if not self.views:
            return {k: math.nan for k in keys}
        return {k: sum(getattr(v, k) for v in self.views) / len(self.views) for k in keys}

    def to_dict(self) -> dict:
        """JSON-able: the means and every view's scores."""
        return {**self.mean(), "views": [asdict(v) for v in self.views]}


@torch.no_grad()
def over_background(out, colour: torch.Tensor, behind: torch.Tensor) -> torch.Tensor:
    """The render ``out`` (rasterised over ``colour`` (3,)) over ``behind`` (3,) or (H, W, 3)
    instead: rgb + (1 - alpha) (behind - colour)."""
    if behind is colour:
        return out.rgb
    return out.rgb + (1.0 - out.alpha)[..., None] * (behind - colour)


def evaluate(splats: Splats, views: list[View], background=None, sh_degree: int | None = None,
             band_px: int | None = None) -> Evaluation:  # fmt: skip
    """Render ``splats`` into each view and score it (no lighting factor: held-out views have none).

    ``background``: the training's (``TrainResult.background``); None estimates it from ``views``
    as training does (median colour outside the masks). ``band_px``: as the training's
    ReconConfig.photo_background_band_px, each masked view is scored over its own photo's
    background behind the plant (recon.init.view_backgrounds); None: over ``background``.
    """
    if background is None:
        background = estimate_background(views)
    bg = torch.tensor(background, dtype=torch.float32, device=splats.device)
    scores = []
    for view, behind in zip(views, view_backgrounds(views, bg, band_px)):
        out = rasterize(splats, view.camera, background=bg, sh_degree=sh_degree)
        image = torch.from_numpy(view.image).to(splats.device)
        mask = None if view.mask is None else torch.from_numpy(view.mask).to(splats.device)
        scores.append(view_scores(view.name, over_background(out, bg, behind), image, mask, behind))
    return Evaluation(tuple(scores))
