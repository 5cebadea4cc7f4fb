"""Reconstruction pieces: SSIM and the losses, the lighting factor, initialisation, splat PLY round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from growsplat.camera import PinholeCamera
from growsplat.data import View
from growsplat.geometry import look_at
from growsplat.io.splat_ply import read_splat_ply, write_splat_ply
from growsplat.raster import rasterize
from growsplat.recon.config import ReconConfig
from growsplat.recon.evaluate import psnr, ssim, view_scores
from growsplat.recon.init import (
    InitError,
    colours_from_views,
    estimate_background,
    mean_neighbour_distance,
    photo_backgrounds,
    splats_from_points,
    visual_hull_points,
)
from growsplat.recon.lighting import LightingFactors
from growsplat.recon.evaluate import over_background
from growsplat.recon.losses import alpha_outside_mask, photometric_loss, ssim_map


def _images(seed=0, h=24, w=30):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(h, w, 3, generator=g)
    b = (a + 0.2 * torch.rand(h, w, 3, generator=g)).clamp(0, 1)
    return a, b


def reference_ssim_at(a: np.ndarray, b: np.ndarray, row: int, col: int) -> float:
    """Wang et al. 2004 SSIM of one 11 x 11 window, written out directly (float64), channel mean."""
    x = np.arange(11) - 5
    g = np.exp(-(x**2) / (2 * 1.5**2))
    w = np.outer(g, g) / np.outer(g, g).sum()
    values = []
    for c in range(3):
        pa, pb = a[row - 5 : row + 6, col - 5 : col + 6, c], b[row - 5 : row + 6, col - 5 : col + 6, c]
        ma, mb = (w * pa).sum(), (w * pb).sum()
        va, vb = (w * pa * pa).sum() - ma**2, (w * pb * pb).sum() - mb**2
        cov = (w * pa * pb).sum() - ma * mb
        c1, c2 = 0.01**2, 0.03**2
        values.append((2 * ma * mb + c1) * (2 * cov + c2) / ((ma**2 + mb**2 + c1) * (va + vb + c2)))
    return float(np.mean(values))


def test_ssim_map_matches_a_direct_window_computation():
    a, b = _images()
    valid = ssim_map(a, b, valid=True)
    same = ssim_map(a, b)
    assert valid.shape == (14, 20) and same.shape == (24, 30)
    for row, col in [(5, 5), (10, 17), (18, 24)]:
        expected = reference_ssim_at(a.double().numpy(), b.double().numpy(), row, col)
        assert float(valid[row - 5, col - 5]) == pytest.approx(expected, abs=1e-5)
        assert float(same[row, col]) == pytest.approx(expected, abs=1e-5)  # interior: padding unseen
    assert float(ssim(a, a)) == pytest.approx(1.0, abs=1e-6)
    assert float(ssim(a, b)) < 0.99


def test_exposure_matched_psnr_scores_a_darker_camera_as_its_render():
    # A held-out photo 0.6x as bright with a colour cast: the plain masked PSNR pays for the
    # exposure, the matched one only for the noise; the gain and bias written out per channel.
    rng = np.random.default_rng(0)
    render = rng.uniform(0.2, 0.9, (24, 32, 3))
    mask = np.zeros((24, 32), bool)
    mask[4:20, 6:26] = True
    gain, bias = np.array([0.6, 0.55, 0.65]), np.array([0.02, 0.0, 0.04])
    photo = np.clip(gain * render + bias + rng.normal(0, 0.01, render.shape), 0, 1)
    t = lambda a: torch.from_numpy(a.astype(np.float32))  # noqa: E731
    scores = view_scores("cam", t(render), t(photo), torch.from_numpy(mask), torch.zeros(3))
    r, q = render[mask], photo[mask]
    fitted = np.stack([np.polyval(np.polyfit(r[:, c], q[:, c], 1), r[:, c]) for c in range(3)], axis=1)
    expected = -10 * np.log10(np.mean((fitted - q) ** 2))
    assert abs(scores.psnr_masked_exposure - expected) < 0.01, (scores.psnr_masked_exposure, expected)
    assert scores.psnr_masked < 15.0 < 35.0 < scores.psnr_masked_exposure, scores


def test_masked_losses_ignore_pixels_outside_the_mask():
    a, b = _images()
    mask = torch.zeros(24, 30, dtype=torch.bool)
    mask[6:18, 8:22] = True
    changed = b.clone()
    changed[~mask] = 1.0 - changed[~mask]
    # L1 is blind to outside pixels; SSIM windows near the mask edge see them, so compare L1 alone
    assert float(photometric_loss(a, b, mask, 0.0)) == pytest.approx(float(photometric_loss(a, changed, mask, 0.0)))
    assert float(psnr(a, b, mask)) == pytest.approx(float(psnr(a, changed, mask)))
    assert float(psnr(a, b, mask)) != pytest.approx(float(psnr(a, changed)))
    alpha = torch.zeros(24, 30)
    alpha[mask] = 1.0
    assert float(alpha_outside_mask(alpha, mask)) == 0.0
    alpha[0, 0] = 0.5
    assert float(alpha_outside_mask(alpha, mask)) == pytest.approx(0.5 / (~mask).sum().item())


def test_lighting_factor_starts_at_identity_and_leaves_the_background_alone():
    a, _ = _images()
    alpha = torch.rand(24, 30, generator=torch.Generator().manual_seed(1))
    bg = torch.tensor([0.2, 0.4, 0.6])
    lighting = LightingFactors(3, torch.device("cpu"))
    torch.testing.assert_close(lighting.shade(a, alpha, 1, bg), a)
    assert float(lighting.regulariser(1).detach()) == 0.0
    with torch.no_grad():
        lighting.gain[1] = torch.tensor([0.5, 1.0, 2.0])
        lighting.bias[1] = torch.tensor([0.1, 0.0, -0.1])
    zero_alpha = torch.zeros(24, 30)
    torch.testing.assert_close(lighting.shade(bg.expand(24, 30, 3), zero_alpha, 1, bg), bg.expand(24, 30, 3))
    foreground = a * alpha[..., None]
    rgb = foreground + (1 - alpha[..., None]) * bg
    expected = foreground * lighting.gain[1] + alpha[..., None] * lighting.bias[1] + (1 - alpha[..., None]) * bg
    torch.testing.assert_close(lighting.shade(rgb, alpha, 1, bg), expected)
    torch.testing.assert_close(lighting.shade(rgb, alpha, 0, bg), rgb)
    assert float(lighting.regulariser(1).detach()) == pytest.approx((0.25 + 1.0 + 0.01 + 0.01) / 6)


def test_mean_neighbour_distance_on_a_grid():
    g = torch.stack(torch.meshgrid(*[torch.arange(6.0)] * 3, indexing="ij"), dim=-1).reshape(-1, 3) * 0.01
    d = mean_neighbour_distance(g)
    # every point has at least three neighbours 1 cm away
    torch.testing.assert_close(d, torch.full_like(d, 0.01))


def _sphere_views(n_cams=8, size=48, radius=0.1):
    """Views of a sphere of ``radius`` m at the origin, masks and a red-to-green colour by height."""
    views = []
    for i in range(n_cams):
        a = 2 * np.pi * i / n_cams
        T = look_at([np.cos(a), np.sin(a), 0.3 * (-1) ** i], [0.0, 0.0, 0.0])
        cam = PinholeCamera(size, size, 60.0, 60.0, (size - 1) / 2, (size - 1) / 2, T, f"cam_{i:02d}")
        ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
        rays = np.stack([(xs - cam.cx) / cam.fx, (ys - cam.cy) / cam.fy, np.ones_like(xs)], -1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        R, c = T[:3, :3], cam.centre_world
        d = rays @ R  # world directions
        b = d @ c
        disc = b**2 - (c @ c - radius**2)
        mask = disc > 0
        t = -b - np.sqrt(np.where(mask, disc, 0))
        z = c[2] + t * d[..., 2]
        image = np.stack([0.5 + z / (2 * radius), 0.5 - z / (2 * radius), np.full_like(z, 0.2)], -1)
        image = np.where(mask[..., None], image, 0.9).astype(np.float32)
        views.append(View(cam.name, image, mask, cam))
    return views


def test_visual_hull_points_lie_on_and_inside_the_object():
    views = _sphere_views()
    points = visual_hull_points(views, 3000, np.random.default_rng(0))
    r = np.linalg.norm(points, axis=1)
    # a hull of 8 views is a bit larger than the sphere, never smaller
    assert len(points) == 3000 and np.percentile(r, 95) < 0.13 and r.max() < 0.16
    assert np.mean(r < 0.1) > 0.5
    colours = colours_from_views(views, points[r < 0.1])
    z = points[r < 0.1, 2]
    # colour by height: red channel 0.5 + z / 0.2 on the visible surface: at least it increases with z
    assert np.corrcoef(z, colours[:, 0])[0, 1] > 0.8
    assert estimate_background(views) == pytest.approx((0.9, 0.9, 0.9))


def test_visual_hull_needs_masks_that_agree():
    views = _sphere_views(4)
    no_mask = [View(v.name, v.image, None, v.camera) for v in views]
    with pytest.raises(InitError, match="mask"):
        visual_hull_points(no_mask, 100, np.random.default_rng(0))


def test_splat_ply_round_trip_renders_the_same(tmp_path):
    views = _sphere_views(2)
    g = torch.Generator().manual_seed(0)
    points = visual_hull_points(_sphere_views(), 400, np.random.default_rng(1))
    splats = splats_from_points(points, np.random.default_rng(2).random((400, 3)), ReconConfig(), torch.device("cpu"), g)
    splats.sh_rest.normal_(0.0, 0.2, generator=g)
    write_splat_ply(tmp_path / "s.ply", splats)
    back = read_splat_ply(tmp_path / "s.ply")
    for view in views:
        a = rasterize(splats, view.camera, background=(0.1, 0.2, 0.3))
        b = rasterize(back, view.camera, background=(0.1, 0.2, 0.3))
        assert float(a.alpha.max()) > 0.5
        torch.testing.assert_close(b.rgb, a.rgb, rtol=0, atol=1e-6)
        torch.testing.assert_close(b.alpha, a.alpha, rtol=0, atol=1e-6)


def test_the_photo_background_behind_a_too_wide_mask_is_its_surroundings():
    # A vignetted, white-balanced backdrop (smooth) and a green disc drawn with a mask 2 px too wide.
    h, w = 60, 80
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    falloff = 1.0 - 0.4 * (((xs - w / 2) / w) ** 2 + ((ys - h / 2) / h) ** 2)
    backdrop = (falloff[..., None] * np.array([0.8, 0.7, 0.6])).astype(np.float32)
    r = np.hypot(xs - 40, ys - 30)
    image = np.where((r < 10)[..., None], np.float32([0.1, 0.6, 0.1]), backdrop)
    cam = PinholeCamera(w, h, 60.0, 60.0, (w - 1) / 2, (h - 1) / 2, np.eye(4), "cam")
    behind, none = photo_backgrounds([View("cam", image, r < 12, cam), View("no mask", image, None, cam)], 3)
    assert none is None and behind.shape == (h, w, 3) and behind.dtype == np.float32
    far = r > 15.5
    np.testing.assert_allclose(behind[far], image[far], atol=0.5 / 255 + 1e-6)
    # Behind the disc: the backdrop, not the disc's green (0.5 away).
    assert np.abs(behind[r < 12] - backdrop[r < 12]).max() < 0.03


def test_a_render_over_the_photo_background_is_the_rasteriser_over_it():
    # over_background recomposites a render made over one colour onto another background; against the
    # rasteriser's own compositing over a second colour.
    view = _sphere_views(1)[0]
    g = torch.Generator().manual_seed(0)
    points = visual_hull_points(_sphere_views(), 300, np.random.default_rng(1))
    splats = splats_from_points(points, np.random.default_rng(2).random((300, 3)), ReconConfig(), torch.device("cpu"), g)
    a, b = torch.tensor([0.1, 0.2, 0.3]), torch.tensor([0.7, 0.5, 0.9])
    over_a, over_b = (rasterize(splats, view.camera, background=c) for c in (a, b))
    assert float(over_a.alpha.max()) > 0.5 and float(over_a.alpha.mean()) > 0.01
    torch.testing.assert_close(over_background(over_a, a, b.expand(48, 48, 3).clone()), over_b.rgb, rtol=0, atol=1e-5)
    assert over_background(over_a, a, a) is over_a.rgb
