"""Trained splats to a registration cloud: drop the splats that are not plant surface.

Trained Gaussian splats carry artefacts that would mislead registration: floaters (large, or
isolated, blobs in empty space), needles (long thin splats along view rays), degenerate rotations
and near-transparent splats. Each filter below removes one kind and is counted; the survivors
become points (means) with colour (SH DC) and normals (the axis of each splat's smallest scale,
the surface normal of a flat splat).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from growsplat.cloud import Cloud, plant_size
from growsplat.geometry import quat_to_rotmat
from growsplat.register.knn import remove_outliers
from growsplat.splats import Splats, sh_dc_to_rgb


@dataclass(frozen=True)
class SplatFilter:
    """Thresholds; lengths are fractions of the scene size (1..99 % extent diagonal of the means).

    max_scale / min_scale bound every standard deviation; max_needle is the largest over the
    middle scale (a needle is long in one axis only; the largest over the smallest would also
    remove the flat discs that make up a surface); min_opacity drops near-transparent splats,
    at twice the opacity under which MCMC relocates a Gaussian as dead (ReconConfig.min_opacity):
    a short or low-resolution training leaves thin parts (the stem) as many faint splats, and a
    threshold of 0.1 removed 93 % of a 1500-step 320 x 256 px day, the stem below 5 cm with it
    (registration right on 2 of 21 pairs of 7 such plants at 0.1, on 43 of 45 of 15 at 0.01;
    BENCHMARKS.md);
    isolation drops splats whose mean distance to their 8 nearest splats exceeds that many times
    the median (floaters far from the surface).
    """

    max_scale: float = 0.05
    min_scale: float = 1e-6
    max_needle: float = 10.0
    min_opacity: float = 0.01
    min_quat_norm: float = 1e-6
    isolation: float = 3.0


def splats_to_cloud(splats: Splats, config: SplatFilter = SplatFilter(), device: str = "cpu") -> tuple[Cloud, dict]:
    """The filtered cloud and {filter name: splats it removed} (each counted once, in order)."""
    s = splats.map(lambda t: t.detach().to("cpu", torch.float64))
    n = len(s)
    means = s.means.numpy()
    finite = np.isfinite(means).all(axis=1) & np.isfinite(s.log_scales.numpy()).all(axis=1)
    size = plant_size(means[finite]) if finite.any() else 0.0
    qnorm = s.quats.norm(dim=1).numpy()
    scales = np.exp(np.clip(s.log_scales.numpy(), -80.0, 80.0))
    ordered = np.sort(scales, axis=1)
    opacity = s.opacities.numpy()
    tests = [
        ("non_finite", finite),
        ("degenerate_rotation", np.isfinite(qnorm) & (qnorm > config.min_quat_norm)),
        ("too_large", ordered[:, 2] <= config.max_scale * size),
        ("too_small", ordered[:, 0] >= config.min_scale * size),
        ("needle", ordered[:, 2] <= config.max_needle * np.maximum(ordered[:, 1], 1e-300)),
        ("transparent", opacity >= config.min_opacity),
    ]
    keep = np.ones(n, dtype=bool)
    removed = {}
    for name, ok in tests:
        removed[name] = int((keep & ~ok).sum())
        keep &= ok
    index = np.flatnonzero(keep)
    R = quat_to_rotmat(s.quats.numpy()[index])
    smallest = np.argmin(scales[index], axis=1)
    normals = R[np.arange(len(index)), :, smallest]
    colors = np.clip(sh_dc_to_rgb(s.sh_dc.numpy()[index]), 0.0, 1.0)
    cloud = Cloud(means[index], colors, normals)
    before = len(cloud)
    if before > 8:
        cloud = remove_outliers(cloud, 8, config.isolation, device)
    removed["isolated"] = before - len(cloud)
    removed["kept"] = len(cloud)
    return cloud, removed
