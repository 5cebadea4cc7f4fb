import numpy as np
import pytest
import torch

from growsplat.camera import PinholeCamera
from growsplat.geometry import invert_transform, look_at, make_transform, rotvec_to_rotmat
from growsplat.raster import rasterize
from growsplat.splats import Splats, rgb_to_sh_dc, sh_basis, sh_dc_to_rgb, sh_rotation, transform_splats

from reference_renderer import sh_basis as reference_sh_basis


def random_splats(n, degree, seed=0):
    g = torch.Generator().manual_seed(seed)
    k = (degree + 1) ** 2
    return Splats(
        means=(torch.rand(n, 3, generator=g) - 0.5) * 0.2,
        quats=torch.randn(n, 4, generator=g),
        log_scales=torch.log(torch.rand(n, 3, generator=g) * 0.02 + 0.004),
        logit_opacities=torch.randn(n, generator=g),
        sh_dc=torch.randn(n, 3, generator=g) * 0.5,
        sh_rest=torch.randn(n, k - 1, 3, generator=g) * 0.3,
    )


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_sh_rotation_rotates_the_colour_function(degree):
    rng = np.random.default_rng(degree)
    R = rotvec_to_rotmat(rng.normal(size=3))
    dirs = rng.normal(size=(50, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    c = rng.normal(size=(degree + 1) ** 2)

    def basis(d):  # the reference's polynomials (checked against scipy), not the package's
        return reference_sh_basis(torch.from_numpy(d), degree).numpy()

    assert np.allclose(sh_basis(dirs, degree), basis(dirs), atol=1e-12)
    # the rotated coefficients, seen from R d, give what the original gives from d
    assert np.allclose(basis(dirs @ R.T) @ (sh_rotation(R, degree) @ c), basis(dirs) @ c, atol=1e-12)


def test_transformed_splats_render_like_the_originals_from_the_moved_camera():
    splats = random_splats(200, 3)
    T = make_transform(rotvec_to_rotmat(np.array([0.4, -1.0, 2.2])), [0.3, -0.1, 0.05])
    camera = PinholeCamera(64, 48, 60.0, 60.0, 31.5, 23.5, look_at([0.6, 0.2, 0.3], [0.0, 0.0, 0.0]))
    moved_camera = PinholeCamera(64, 48, 60.0, 60.0, 31.5, 23.5, camera.T_cam_world @ invert_transform(T))
    before = rasterize(splats, camera).rgb
    after = rasterize(transform_splats(splats, T), moved_camera).rgb
    assert before.abs().max() > 0.1  # the scene is in view
    assert torch.allclose(before, after, atol=2e-5)


def test_dc_colour_conversion_round_trips():
    rgb = torch.rand(10, 3)
    assert torch.allclose(sh_dc_to_rgb(rgb_to_sh_dc(rgb)), rgb, atol=1e-7)
    # 3DGS's convention: rgb = 0.5 + Y_0^0 dc, Y_0^0 = 1 / (2 sqrt(pi))
    assert torch.allclose(rgb_to_sh_dc(rgb), (rgb - 0.5) * 2 * np.sqrt(np.pi), atol=1e-6)
