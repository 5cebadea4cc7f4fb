"""The Warp rasterizer against the dense torch reference, finite differences and invariances.

Every test runs on cpu; the cuda parameter (``pytest -m cuda``) repeats it on the GPU. Image
tolerance 1e-4 absolute; gradient tolerance 1e-3 relative to the largest reference gradient of the
same field (max |g - g_ref| / max |g_ref|).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from parity import case, cpu_results
from reference_renderer import degenerate_splats, look_at_camera, random_splats, render_reference

from growsplat.raster import rasterize
from growsplat.splats import Splats

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.cuda)]
IMAGE_TOL = 1e-4
GRAD_RTOL = 1e-3
FIELDS = ("means", "quats", "log_scales", "logit_opacities", "sh_dc", "sh_rest")
BACKGROUND = (0.2, 0.5, 0.9)


def _on(splats: Splats, device: str) -> Splats:
    return splats.map(lambda t: t.detach().to(device).requires_grad_(True))


def _loss_weights(camera, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shape = (camera.height, camera.width)
    return {
        "rgb": torch.randn(*shape, 3, generator=g, dtype=torch.float64),
        "alpha": torch.randn(*shape, generator=g, dtype=torch.float64),
        "depth": torch.randn(*shape, generator=g, dtype=torch.float64),
    }


def _ours(splats, camera, weights, device, background=BACKGROUND, sh_degree=None):
    """Images and gradients of sum(weights * images) from growsplat.raster on ``device`` (float64 copies on cpu)."""
    s = _on(splats, device)
    out = rasterize(s, camera, background, sh_degree)
    loss = sum((getattr(out, k) * w.to(device, torch.float32)).sum() for k, w in weights.items())
    loss.backward()
    result = {k: getattr(out, k).detach().double().cpu() for k in ("rgb", "alpha", "depth")}
    result.update({f"grad_{k}": t.grad.double().cpu() for k, t in s.tensors().items()})
    result["grad_means2d"] = out.means2d.grad.double().cpu()
    result["radii"] = out.radii.cpu()
    return result


def _reference(splats, camera, weights, background=BACKGROUND, sh_degree=None):
    s = splats.map(lambda t: t.detach().double().requires_grad_(True))
    out = render_reference(s, camera, background, sh_degree)
    sum((out[k] * w).sum() for k, w in weights.items()).backward()
    result = {k: out[k].detach() for k in ("rgb", "alpha", "depth")}
    result.update({f"grad_{k}": t.grad for k, t in s.tensors().items()})
    result["grad_means2d"] = out["means2d"].grad
    return result


def _assert_matches(ours, ref, label):
    for k in ("rgb", "alpha", "depth"):
        err = (ours[k] - ref[k]).abs().max().item()
        print(f"{label} {k}: max abs diff {err:.2e}")
        assert err < IMAGE_TOL, f"{label}: {k} differs from the reference by {err}"
    for k in (*FIELDS, "means2d"):
        a, b = ours[f"grad_{k}"], ref[f"grad_{k}"]
        if b.numel() == 0:
            continue
        scale = b.abs().max().item()
        err = (a - b).abs().max().item() / max(scale, 1e-12)
        print(f"{label} d/d{k}: max rel diff {err:.2e} (max |g| {scale:.3g})")
        assert err < GRAD_RTOL, f"{label}: gradient of {k} differs from the reference by {err} (relative)"


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("n", [20, 300])
def test_random_scene_matches_reference(device, n):
    camera = look_at_camera()
    splats = random_splats(n, torch.Generator().manual_seed(n))
    weights = _loss_weights(camera, seed=1)
    ours = _ours(splats, camera, weights, device)
    ref = _reference(splats, camera, weights)
    assert ref["alpha"].max() > 0.5, "scene too sparse to test anything"
    _assert_matches(ours, ref, f"random n={n} {device}")


def test_tiles_split_over_cpu_cores_render_the_one_launch_image(monkeypatch):
    # kernels/threads.py: on the CPU the forward composite runs as runs of tiles on the cores; each
    # pixel is one thread's, so the images may not depend on the cut (one run, or runs of one tile).
    from growsplat.kernels import raster as raster_kernels
    from growsplat.kernels import threads

    camera = look_at_camera()
    splats = random_splats(300, torch.Generator().manual_seed(3))
    weights = _loss_weights(camera, seed=3)
    images = {}
    for cores, min_tiles in ((1, 8), (3, 1)):
        monkeypatch.setattr(threads, "cpu_cores", lambda cores=cores: cores)
        monkeypatch.setattr(raster_kernels, "MIN_CHUNK_TILES", min_tiles)
        images[cores] = _ours(splats, camera, weights, "cpu")
    tiles = -(-camera.width // 16) * -(-camera.height // 16)
    assert len(threads.chunks(tiles, 3 * threads.CHUNKS_PER_CORE, 1)) > 1
    for k in ("rgb", "alpha", "depth", *(f"grad_{f}" for f in FIELDS)):
        assert torch.equal(images[1][k], images[3][k]), k
    _assert_matches(images[3], _reference(splats, camera, weights), "split tiles")


@pytest.mark.parametrize("device", DEVICES)
def test_degenerate_scene_matches_reference_and_culled_get_no_gradient(device):
    camera = look_at_camera()
    splats, culled = degenerate_splats(camera, torch.Generator().manual_seed(7))
    weights = _loss_weights(camera, seed=2)
    ours = _ours(splats, camera, weights, device)
    _assert_matches(ours, _reference(splats, camera, weights), f"degenerate {device}")
    assert torch.all(ours["radii"][culled] == 0)
    assert torch.all(ours["radii"][~culled] > 0)
    for k in (*FIELDS, "means2d"):
        assert torch.all(ours[f"grad_{k}"][culled] == 0), f"culled Gaussians got a gradient for {k}"
        assert ours[f"grad_{k}"][~culled].abs().max() > 0


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("stored,used", [(0, None), (1, None), (2, None), (3, None), (3, 0), (3, 1), (3, 2)])
def test_sh_degrees(device, stored, used):
    camera = look_at_camera()
    splats = random_splats(60, torch.Generator().manual_seed(10 + stored), sh_degree=stored)
    splats.sh_rest.mul_(5.0)  # make the view-dependent part matter
    weights = _loss_weights(camera, seed=3)
    ours = _ours(splats, camera, weights, device, sh_degree=used)
    ref = _reference(splats, camera, weights, sh_degree=used)
    _assert_matches(ours, ref, f"sh {stored}->{used} {device}")
    if used is not None:
        k = (used + 1) ** 2 - 1
        assert torch.all(ours["grad_sh_rest"][:, k:] == 0)


def _smooth_splats(camera, generator: torch.Generator) -> Splats:
    """Six large, faint Gaussians 6 cm apart in depth in front of ``camera``: every pixel is within
    about 2 sigma of each, alpha stays far from the 1/255 and 0.99 thresholds, the transmittance far
    above 1e-4 and the depth order fixed, so the images are smooth functions of the parameters."""
    n = 6
    xy = (torch.rand(n, 2, generator=generator, dtype=torch.float64) - 0.5) * 0.05
    cam_points = torch.cat([xy, 0.85 + 0.06 * torch.arange(n, dtype=torch.float64)[:, None]], dim=1)
    T_world_cam = torch.as_tensor(np.linalg.inv(camera.T_cam_world))
    return Splats(
        means=(cam_points @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]).float(),
        quats=torch.randn(n, 4, generator=generator),
        log_scales=torch.log(0.3 + 0.2 * torch.rand(n, 3, generator=generator)),
        logit_opacities=torch.logit(0.15 + 0.3 * torch.rand(n, generator=generator)),
        sh_dc=torch.randn(n, 3, generator=generator) * 0.3,
        sh_rest=torch.randn(n, 15, 3, generator=generator) * 0.3,
    )


@pytest.mark.parametrize("device", DEVICES)
def test_finite_differences(device):
    """Central differences of our float32 renderer on three parameters of every field.

    The model is discontinuous where a pixel crosses a Gaussian's 3-sigma cut or its alpha crosses
    1/255 (those regimes are covered by the reference comparisons); this scene stays clear of both.
    """
    camera = look_at_camera()
    splats = _smooth_splats(camera, torch.Generator().manual_seed(3))
    weights = _loss_weights(camera, seed=4)
    grads = _ours(splats, camera, weights, device)

    def loss(s):
        with torch.no_grad():
            out = rasterize(s.map(lambda t: t.to(device)), camera, BACKGROUND)
            assert out.alpha.min() > 0.1 and out.alpha.max() < 0.99
            return sum((getattr(out, k).double().cpu() * w).sum() for k, w in weights.items()).item()

    eps = 1e-3
    rng = np.random.default_rng(0)
    worst = 0.0
    for field in FIELDS:
        base = getattr(splats, field)
        scale = grads[f"grad_{field}"].abs().max().item()
        for flat in rng.choice(base.numel(), size=3, replace=False):
            analytic = grads[f"grad_{field}"].reshape(-1)[flat].item()
            values = []
            for sign in (1.0, -1.0):
                t = base.clone()
                t.view(-1)[flat] += sign * eps
                values.append(loss(Splats(**{**splats.tensors(), field: t})))
            numeric = (values[0] - values[1]) / (2 * eps)
            rel = abs(numeric - analytic) / scale
            worst = max(worst, rel)
            assert rel < 5e-3, (field, int(flat), numeric, analytic)
    print(f"finite differences {device}: worst error {worst:.2e} of the field's largest gradient")


@pytest.mark.parametrize("device", DEVICES)
def test_permutation_invariance(device):
    camera = look_at_camera()
    splats = random_splats(200, torch.Generator().manual_seed(5))
    perm = torch.randperm(200, generator=torch.Generator().manual_seed(6))
    weights = _loss_weights(camera, seed=5)
    a = _ours(splats, camera, weights, device)
    b = _ours(splats.select(perm), camera, weights, device)
    for k in ("rgb", "alpha", "depth"):
        assert (a[k] - b[k]).abs().max() < 1e-6
    for k in (*FIELDS, "means2d"):
        ga = a[f"grad_{k}"][perm]
        assert (ga - b[f"grad_{k}"]).abs().max() <= 1e-5 * ga.abs().max()


@pytest.mark.parametrize("device", DEVICES)
def test_background_and_empty_scene(device):
    camera = look_at_camera()
    splats = random_splats(100, torch.Generator().manual_seed(8))
    s = splats.map(lambda t: t.to(device))
    black = rasterize(s, camera)
    bg = torch.tensor([0.3, 0.6, 0.1], device=device)
    coloured = rasterize(s, camera, background=bg)
    expected = black.rgb + (1.0 - black.alpha)[..., None] * bg
    assert (coloured.rgb - expected).abs().max() < 1e-6
    assert (1.0 - black.alpha).max() > 0.5 and black.alpha.max() > 0.5

    empty = rasterize(splats.select(torch.zeros(100, dtype=torch.bool)).map(lambda t: t.to(device)), camera, bg)
    assert torch.equal(empty.rgb, bg.expand(camera.height, camera.width, 3))
    assert torch.all(empty.alpha == 0) and torch.all(empty.depth == 0)


@pytest.mark.parametrize("device", DEVICES)
def test_pixel_centre_convention(device):
    """An isotropic Gaussian whose mean projects to pixel (column 21, row 13) peaks there, symmetrically."""
    camera = look_at_camera()
    ray = np.linalg.inv(camera.T_cam_world) @ np.array([(21 - camera.cx) / camera.fx, (13 - camera.cy) / camera.fy, 1, 1])
    splats = Splats(
        means=torch.tensor(ray[None, :3], dtype=torch.float32),
        quats=torch.tensor([[1.0, 0.0, 0.0, 0.0]]),
        log_scales=torch.full((1, 3), float(np.log(0.02))),
        logit_opacities=torch.tensor([0.0]),
        sh_dc=torch.zeros(1, 3),
        sh_rest=torch.zeros(1, 0, 3),
    ).map(lambda t: t.to(device))
    out = rasterize(splats, camera)
    a = out.alpha.cpu()
    assert divmod(int(a.argmax()), camera.width) == (13, 21)
    assert torch.allclose(out.means2d.detach().cpu(), torch.tensor([[21.0, 13.0]]), atol=1e-4)


def test_rejects_bad_inputs():
    camera = look_at_camera()
    splats = random_splats(5, torch.Generator().manual_seed(0), sh_degree=1)
    with pytest.raises(ValueError, match="sh_degree"):
        rasterize(splats, camera, sh_degree=2)
    with pytest.raises(ValueError, match="float32"):
        rasterize(splats.map(lambda t: t.double()), camera)
    with pytest.raises(ValueError, match="background"):
        rasterize(splats, camera, background=(1.0, 0.0))


@case
def raster_parity(device: str) -> dict[str, np.ndarray]:
    camera = look_at_camera(width=80, height=56)
    splats = random_splats(300, torch.Generator().manual_seed(11))
    return {k: v.cpu().numpy() for k, v in _ours(splats, camera, _loss_weights(camera, seed=6), device).items()}


@pytest.mark.cuda
def test_cpu_cuda_parity():
    cpu = {k: torch.from_numpy(v) for k, v in cpu_results("raster_parity").items()}
    gpu = {k: torch.from_numpy(v) for k, v in raster_parity("cuda").items()}
    for k in ("rgb", "alpha", "depth"):
        err = (cpu[k] - gpu[k]).abs().max().item()
        print(f"cpu vs cuda {k}: max abs diff {err:.2e}")
        assert err < 1e-5
    for k in (*FIELDS, "means2d"):
        a, b = cpu[f"grad_{k}"], gpu[f"grad_{k}"]
        err = (a - b).abs().max().item() / a.abs().max().item()
        print(f"cpu vs cuda d/d{k}: max rel diff {err:.2e}")
        assert err < 1e-4
    # radii are ceil()s of float expressions: a last-bit difference may move one by a pixel
    assert (cpu["radii"] - gpu["radii"]).abs().max() <= 1
    assert torch.equal(cpu["radii"] > 0, gpu["radii"] > 0)


def test_reference_sh_matches_scipy():
    """The reference's SH polynomials are sqrt(2) Im / Y_l^0 / sqrt(2) Re of scipy's complex SH."""
    from scipy import special
    from reference_renderer import sh_basis

    g = torch.Generator().manual_seed(0)
    dirs = torch.randn(50, 3, generator=g, dtype=torch.float64)
    dirs /= dirs.norm(dim=1, keepdim=True)
    polar = np.arccos(dirs[:, 2].numpy())
    azimuth = np.arctan2(dirs[:, 1].numpy(), dirs[:, 0].numpy())
    expected = []
    for degree in range(4):
        for m in range(-degree, degree + 1):
            y = special.sph_harm_y(degree, abs(m), polar, azimuth)
            expected.append(np.sqrt(2) * y.imag if m < 0 else (y.real if m == 0 else np.sqrt(2) * y.real))
    assert np.allclose(sh_basis(dirs, 3).numpy(), np.stack(expected, axis=1), atol=1e-12)
