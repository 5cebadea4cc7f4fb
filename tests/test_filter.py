"""Splats to cloud: each filter removes exactly the artefacts planted for it."""

import numpy as np
import torch
from reference_renderer import rotation_from_quaternion

from growsplat.register.filter import splats_to_cloud
from growsplat.splats import Splats, rgb_to_sh_dc


def make_splats(n, rng):
    """Flat, opaque surface splats on a 20 cm square (metres), smallest axis along local z."""
    means = np.c_[rng.random((n, 2)) * 0.2, np.zeros(n)]
    quats = rng.normal(size=(n, 4))
    log_scales = np.log(np.tile([0.002, 0.0015, 0.0002], (n, 1)))
    return dict(means=means, quats=quats, log_scales=log_scales, logit_opacities=np.full(n, 3.0),
                sh_dc=rgb_to_sh_dc(np.full((n, 3), 0.4)), sh_rest=np.zeros((n, 0, 3)))


def test_each_filter_counts_its_artefacts():
    rng = np.random.default_rng(0)
    d = make_splats(2000, rng)
    d["log_scales"][0:5] = np.log([0.05, 0.05, 0.05])  # floaters: too large
    d["log_scales"][5:9] = np.log([0.01, 0.0005, 0.0004])  # needles
    d["logit_opacities"][9:16] = -5.0  # near-transparent
    d["quats"][16:18] = 0.0  # degenerate rotation
    d["means"][18:21] = [[1.0, 1.0, 0.1], [0.9, 1.1, 0.1], [1.2, 0.9, 0.1]]  # isolated, far away
    splats = Splats(**{k: torch.tensor(v, dtype=torch.float32) for k, v in d.items()})
    cloud, counts = splats_to_cloud(splats)
    assert counts["too_large"] == 5 and counts["needle"] == 4 and counts["transparent"] == 7
    assert counts["degenerate_rotation"] == 2 and counts["isolated"] == 3
    assert counts["kept"] == len(cloud) == 2000 - 21
    np.testing.assert_allclose(cloud.colors, 0.4, atol=1e-6)
    # normals: the splat's smallest axis (local z rotated into the world)
    R = rotation_from_quaternion(d["quats"][21:])
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", cloud.normals, R[:, :, 2])), 1.0, atol=1e-5)


def test_faint_splats_of_a_short_training_are_kept():
    # A short or low-resolution training leaves thin parts (a stem) as many faint splats
    # (opacity 0.01-0.05 on a 1500-step 320 x 256 px day): they are surface, not artefacts.
    # Only those below twice MCMC's dead threshold (0.005) go.
    d = make_splats(200, np.random.default_rng(1))
    opacity = np.r_[np.full(100, 0.03), np.full(60, 0.012), np.full(40, 0.006)]
    d["logit_opacities"] = np.log(opacity / (1.0 - opacity))
    splats = Splats(**{k: torch.tensor(v, dtype=torch.float32) for k, v in d.items()})
    _, counts = splats_to_cloud(splats)
    assert counts["transparent"] == 40 and counts["kept"] == 160
