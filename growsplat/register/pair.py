"""Register one capture day to the previous one: coarse search, then multi-scale robust ICP.

``register_pair(newer, older)`` returns T_older_newer (for day k: T_prev_k). Internally the older
cloud is the one that moves: its surfaces should all be found in the newer plant, while the newer
plant's extra leaves have no partner and fall outside the robust kernel.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform
from growsplat.register.coarse import CoarseConfig, coarse_register
from growsplat.register.fine import GrowthModel, ICPCriteria, ICPLevel, kiss_icp, multiscale_icp
from growsplat.register.frame import PlantFrame, across_basis, plant_frame, stem_frame_near
from growsplat.register.knn import remove_outliers
from growsplat.register.methods import FINE_METHODS, LEVELLING
from growsplat.register.result import RegistrationResult


@dataclass(frozen=True)
class PairConfig:
    """Coarse search settings, the fine method and its levels.

    ``fine``: "growth" (default) solves the upright motion (below) with each azimuth sector's
    in-plane growth as nuisance (``sectors``, stem within ``stem_radius`` sizes of the axis) and,
    at the finest level, coloured ICP's photometric term weighted by ``color_weight`` (0: geometry
    only; see fine.growth_icp); "upright" solves the upright motion with robust point-to-plane ICP;
    "point_to_plane" and "colored" solve all six degrees of freedom; "kiss" runs KISS-ICP.
    BENCHMARKS.md has the measured errors of each.
    ``level``: where the growth axis and the upright motion come from. "conveyor" (default): the
    growth axis is ``coarse.up`` and the pot stands on the same conveyor every day, so the stem
    base keeps its height: the upright motion is yaw about the axis and a shift across it. "frame":
    the axis is ``coarse.up``, the height free (yaw and a 3D shift). "axis": each plant's stem axis
    is fitted (the fit nearest ``coarse.up`` among those the points give, frame.stem_frame_near; or
    the best of every principal axis when it is None: clouds in arbitrary frames), the relative
    tilt taken from the two fits, yaw and a 3D shift solved.
    ``levels``: (voxel, correspondence distance) as fractions of the plant size, coarse to fine;
    each level iterates until a step moves the plant by less than ``step_tolerance`` sizes.
    """

    coarse: CoarseConfig = field(default_factory=CoarseConfig)
    fine: str = next(iter(FINE_METHODS))
    level: str = next(iter(LEVELLING))
    levels: tuple[tuple[float, float], ...] = ((1 / 100, 1 / 40), (1 / 200, 1 / 60))
    kernel: str = "tukey"
    max_iteration: int = 60
    step_tolerance: float = 1e-5
    sectors: int = 12
    stem_radius: float = 1.0 / 25.0
    color_weight: float = 3.0


def register_pair(newer: Cloud, older: Cloud, config: PairConfig = PairConfig(), device: str = "cpu",
                  rng: np.random.Generator | None = None) -> RegistrationResult:
    """T_older_newer mapping the newer day's cloud into the older day's frame (``ok`` False: failed)."""
    if config.fine not in FINE_METHODS:
        raise ValueError(f"unknown fine method {config.fine!r}; choose one of {tuple(FINE_METHODS)}")
    if config.level not in LEVELLING:
        raise ValueError(f"unknown levelling {config.level!r}; choose one of {tuple(LEVELLING)}")
    if config.level != "axis" and config.coarse.up is None:
        raise ValueError(f"level {config.level!r} takes the growth axis from coarse.up; give it, or use level 'axis'")
    start = time.perf_counter()
    older = remove_outliers(older.require_points("older cloud", 50), device=device)
    newer = remove_outliers(newer.require_points("newer cloud", 50), device=device)
    # Everything below runs in each plant's own frame (stem base at the origin, axis +z, yaw
    # reference from the points), so the answer does not depend on how either cloud was placed.
    C_o, C_n = canonical_frame(older, config, device), canonical_frame(newer, config, device)
    keep_height = config.level == "conveyor"
    if keep_height:
        # The newer frame's origin at the older base's height: the estimated bases scatter by
        # about a millimetre in height (the lowest stem points), the pot's height does not.
        up = C_o[:3, 2]
        C_n[:3, 3] += ((C_o[:3, 3] - C_n[:3, 3]) @ up) * up
    older, newer = older.transformed(invert_transform(C_o)), newer.transformed(invert_transform(C_n))
    upright = CoarseConfig(**{**config.coarse.__dict__, "up": (0.0, 0.0, 1.0), "fixed_height": keep_height})
    coarse = coarse_register(older, newer, upright, device, rng)
    size = coarse_size(older)
    if config.fine == "kiss":
        voxel, distance = config.levels[-1]
        fine = kiss_icp(older, newer, coarse.T_target_source, distance * size, voxel * size)
    else:
        criteria = ICPCriteria(config.max_iteration, max_step=config.step_tolerance * size, step_radius=size / 2)
        levels = [ICPLevel(v * size, d * size, criteria) for v, d in config.levels]
        method = "point_to_plane" if config.fine == "upright" else config.fine
        upright_dofs = (2, 3, 4) if keep_height else (2, 3, 4, 5)
        dofs = upright_dofs if config.fine in ("upright", "growth") else None
        coloured = older.colors is not None and newer.colors is not None
        growth = GrowthModel(config.sectors, config.stem_radius * size, config.color_weight if coloured else 0.0)
        fine = multiscale_icp(older, newer, coarse.T_target_source, levels, method=method,
                              kernel=config.kernel, device=device, dofs=dofs, growth=growth)
    T_newer_older = C_n @ fine.T_target_source @ invert_transform(C_o)
    return RegistrationResult(
        invert_transform(T_newer_older), fine.fitness, fine.inlier_rmse, time.perf_counter() - start,
        coarse.ok, coarse.reason, fine.iterations, coarse.candidates)


def canonical_frame(cloud: Cloud, config: PairConfig, device: str = "cpu") -> np.ndarray:
    """T_cloud_plant of the cloud's plant frame (see PairConfig.level)."""
    hint = None if config.coarse.up is None else np.asarray(config.coarse.up, dtype=np.float64)
    if config.level == "axis":
        frame = plant_frame(cloud, None, device) if hint is None else stem_frame_near(cloud, hint, device=device)
        return frame.T_cloud_plant()
    # The hint is the axis; the fitted frame gives only the stem base.
    frame = plant_frame(cloud, hint, device)
    return PlantFrame(frame.base, hint / np.linalg.norm(hint), across_basis(cloud.points, hint)[:, 0],
                      frame.size, frame.score).T_cloud_plant()


def coarse_size(cloud: Cloud) -> float:
    """The plant size that scales every length (1..99 % extent diagonal, canonical frame)."""
    lo, hi = np.percentile(cloud.points, 1, axis=0), np.percentile(cloud.points, 99, axis=0)
    return float(np.linalg.norm(hi - lo))
