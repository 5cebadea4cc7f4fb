"""Register one capture day to the previous one: coarse search, multi-start robust ICP, checks.

``register_pair(newer, older)`` returns T_older_newer (for day k: T_prev_k). Internally the older
cloud is the one that moves: its surfaces should all be found in the newer plant, while the newer
plant's extra leaves have no partner and fall outside the robust kernel.

A result is ``ok`` only when every check of :class:`PairChecks` holds (the coarse winner stands out
or covers enough of the older plant, the fine step found partners for the older plant and did not
run away from the coarse answer, the older stem base lands on the newer one, the older leaf bases
fit the newer ones better than at any other turn about the stem); ``reason`` names the failed
checks with their values, and ``confidence`` says how far the answer stands above the alternatives
the search saw (see :func:`confidence`).

Leaf bases: a plant turned by its divergence angle (about 137 deg) looks like itself one leaf
later, and after a few days of growth the older plant's leaves fit the newer plant's next leaves
(leaf k on leaf k + 1) about as well as their own: coverage and fitness cannot tell the two apart.
Where the leaves leave the stem they do not: leaf k + 1 leaves the stem higher up, and the bases
of existing leaves hardly move between captures. So the answer is compared, on the ring of older
points just outside the stem, with every other turn about the stem (:func:`leaf_base_fit`); a
turn whose bases fit better is refined too, and the better-fitting answer is kept.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import (
    angle_between_deg,
    invert_transform,
    make_transform,
    rot_z,
    transform_error,
    transform_points,
)
from growsplat.register.coarse import (
    CoarseConfig,
    coarse_register,
    coarse_size,
    coverage,
    coverage_needed,
    global_register,
    runner_up_score,
)
from growsplat.register.fine import (
    GrowthModel,
    ICPCriteria,
    ICPLevel,
    PreparedTarget,
    kiss_icp,
    level_clouds,
    multiscale_icp,
    with_normals,
)
from growsplat.register.frame import (
    GOOD_STEM_SCORE,
    PlantFrame,
    across_basis,
    plant_frame,
    principal_axes,
    stem_frame_near,
)
from growsplat.register.knn import remove_outliers, voxel_downsample
from growsplat.register.methods import FINE_METHODS, LEVELLING
from growsplat.register.result import RegistrationResult


LevelClouds = list[tuple[Cloud, PreparedTarget]]  # each fine level's (source, target), fine.level_clouds
MIN_RING_POINTS = 30  # fewer older points about the stem than this: no leaf bases to judge by


@dataclass(frozen=True)
class PairChecks:
    """What a registration must satisfy to be ``ok``; lengths are fractions of the plant size.

    ``min_fitness``: fraction of the older plant with a partner in the newer one within the finest
    level's distance (0 is no registration) on a rig, where the older plant is nearly all inside the
    newer one; ``min_fitness_files`` the same for files from unrelated captures, whose partial views
    share less. ``max_shift`` bounds two distances on a rig (levels
    "conveyor" and "frame", the stem base seen by every camera): how far the fine step may move the
    older stem base from where the coarse answer put it (further, it followed growth instead of the
    plant), and how far across the newer stem the moved older stem base may land (the pot stands
    where it stood). ``max_shift_files`` is the same bound for files from unrelated captures
    (levels "axis", "free", "auto"), whose stem bases and axes are fitted to partial views (the pot
    hides the base) and whose tilt the fine step corrects. ``min_base_ratio``: the older leaf
    bases' fit at the answer over their best fit at any turn about the stem at least
    ``PairConfig.base_rival_deg`` away (:func:`leaf_base_fit`; below 1 another turn fits them
    better: the phyllotaxis alias). ``max_sector_spread_deg``: how far the growth step's answer may
    turn when it is solved again with the growth sectors' edges moved (:func:`sector_spread`):
    where the nuisance's placement decides the pose, the data do not; ``max_sector_shift`` the
    same for how far those answers carry the older plant's centroid [sizes] (a shift the
    nuisance's radial offsets can mimic moves with the sectors' edges while the turn stays).
    BENCHMARKS.md has the values these were set from (right and wrong answers on trained, sampled
    and real clouds).
    """

    min_fitness: float = 0.7
    min_fitness_files: float = 0.3
    max_shift: float = 0.05
    max_shift_files: float = 0.15
    min_base_ratio: float = 1.0
    max_sector_spread_deg: float = 3.0
    max_sector_shift: float = 0.01


@dataclass(frozen=True)
class PairConfig:
    """Coarse search settings, the fine method and its levels, the checks.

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
    the best of every principal axis when it is None), the relative tilt taken from the two fits,
    yaw and a 3D shift solved. "free": no shared frame at all (files from unrelated captures): a
    search over every rotation (coarse.global_register) and robust 6-DoF point-to-plane ICP (no
    stem axis, so no growth nuisance: the answer carries growth's bias, BENCHMARKS.md).
    "auto": "axis" when both clouds have a good stem fit (frame.GOOD_STEM_SCORE) within
    ``auto_max_deg`` of ``coarse.up`` and its answer passes the checks, else "free" (the result's
    ``path`` says which).
    ``levels``: (voxel, correspondence distance) as fractions of the plant size, coarse to fine;
    each level iterates until a step moves the plant by less than ``step_tolerance`` sizes.
    ``fine_starts_deg``: the fine step runs from the coarse answer turned by each of these yaws
    about the stem, and the start that ends with the highest fitness wins (a single start stalls
    in the local minimum of a leaf that grew across the coarse answer).
    ``max_points``: larger clouds are voxel-downsampled to at most this many points first (a
    laser scan of 300k points then registers in seconds; the finest level's voxel is 1/200 of the
    plant, coarser than the downsampling); between files (levels "axis", "free", "auto") the stem
    fits that give the plant frames take at most ``frame_points``.
    ``sector_phases``: on a rig the growth step is solved again from its answer with the sectors'
    edges moved by 1/K, 2/K, ... of a sector (:func:`sector_spread`, checks
    PairChecks.max_sector_spread_deg and max_sector_shift; 1: not checked).
    ``base_ring``: inner and outer radius about the stem [sizes] of the older points whose fit
    tells leaf bases apart (:func:`leaf_base_fit`; inside it the stem, round and the same at every
    turn), scored within ``base_distance`` sizes at every ``base_step_deg`` of turn.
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
    fine_starts_deg: tuple[float, ...] = (0.0, -5.0, 5.0)
    sector_phases: int = 4
    auto_max_deg: float = 40.0
    max_points: int = 40_000
    frame_points: int = 10_000
    base_ring: tuple[float, float] = (1 / 50, 1 / 12)
    base_distance: float = 1 / 60
    base_step_deg: float = 5.0
    base_rival_deg: float = 30.0
    checks: PairChecks = field(default_factory=PairChecks)


def register_pair(newer: Cloud, older: Cloud, config: PairConfig = PairConfig(), device: str = "cpu",
                  rng: np.random.Generator | None = None) -> RegistrationResult:
    """T_older_newer mapping the newer day's cloud into the older day's frame (``ok`` False: failed)."""
    if config.fine not in FINE_METHODS:
        raise ValueError(f"unknown fine method {config.fine!r}; choose one of {tuple(FINE_METHODS)}")
    if config.level not in LEVELLING:
        raise ValueError(f"unknown levelling {config.level!r}; choose one of {tuple(LEVELLING)}")
    if config.level in ("conveyor", "frame") and config.coarse.up is None:
        raise ValueError(f"level {config.level!r} takes the growth axis from coarse.up; give it, or use level 'free'")
    start = time.perf_counter()
    older = remove_outliers(downsampled(older.require_points("older cloud", 50), config.max_points), device=device)
    newer = remove_outliers(downsampled(newer.require_points("newer cloud", 50), config.max_points), device=device)
    # Everything below runs in each plant's own frame (stem base at the origin, axis +z, yaw
    # reference from the points), so the answer does not depend on how either cloud was placed.
    # Between files the stem fits run on fewer points, for speed; on a rig the growth step's sectors
    # turn about the fitted stem, whose precision the full cloud gives (0.39 % -> 0.63 % of the height
    # on the 10-day chain test with 10 000 of its 20 000 points).
    rig = config.level in ("conveyor", "frame")
    fit = (lambda c: c) if rig else (lambda c: downsampled(c, config.frame_points))  # noqa: E731
    path, frames = plant_frames(fit(older), fit(newer), config, device)
    if frames is None:
        return register_free(older, newer, config, device, start)
    result = register_in_frames(older, newer, frames, path, config, device, rng, start)
    if config.level != "auto" or result.ok:
        return result
    # A leaf seen edge-on can pass for a stem near --up: the frame-free search decides then.
    free = register_free(older, newer, config, device, start)
    if not free.ok:
        free.reason = f"path axis: {result.reason}; path free: {free.reason}"
    return free


def register_in_frames(older: Cloud, newer: Cloud, frames: tuple[np.ndarray, np.ndarray], path: str,
                       config: PairConfig, device: str, rng: np.random.Generator | None,
                       start: float) -> RegistrationResult:
    """Coarse search, fine step and checks between the two plant frames ``frames``."""
    keep_height = path == "conveyor"
    upright = CoarseConfig(**{**config.coarse.__dict__, "up": (0.0, 0.0, 1.0), "fixed_height": keep_height})
    C_o, C_n = frames
    older, newer = older.transformed(invert_transform(C_o)), newer.transformed(invert_transform(C_n))
    coarse = coarse_register(older, newer, upright, device, rng)
    size = coarse_size(older)
    # Rig levels know the growth axis. Between files it comes from two stem fits, whose relative
    # tilt is only as good as the stems (a petiole taken for the stem: 13 deg off; a laser scan
    # without growth: up to 4.8 deg), so the fine step solves the tilt too (BENCHMARKS.md).
    rig = path in ("conveyor", "frame")
    dofs = ((2, 3, 4) if keep_height else (2, 3, 4, 5)) if rig else None
    # Every run of the fine step below (its starts, a rival turn's, the moved sectors') shares one
    # set of level clouds.
    levels, _ = fine_levels(older, newer, size, config)
    scaled = None if config.fine == "kiss" else level_clouds(older, newer, levels, device)
    fine = fine_register(older, newer, coarse.T_target_source, size, config, dofs, device, scaled)
    fine, bases = with_leaf_bases(older, newer, fine, size, config, dofs, device, scaled)
    # Between files the step solves all six degrees of freedom and, run again, wanders 5-88 deg on
    # the real maize pairs, right answers too: the spread is judged on a rig only.
    spread = sector_spread(older, newer, fine, size, config, dofs, device, scaled) if rig else None
    checks = pair_checks(coarse, fine.T_target_source, fine.fitness, size, config, rig=rig, bases=bases,
                         spread=spread)
    return finished(fine, coarse, checks, C_o, C_n, path, start, config.coarse.distinct_deg)


@dataclass(frozen=True)
class LeafBaseFit:
    """The older leaf bases' fit (fraction of the ``points`` ring points with a newer partner) at an
    answer and at its best rival turn about the stem (``rival_deg`` from the answer, at least
    ``PairConfig.base_rival_deg``)."""

    score: float
    rival: float
    rival_deg: float
    points: int

    @property
    def ratio(self) -> float:
        """score / rival, each counted one point up (finite, and 1 where no turn fits any point)."""
        one = 1.0 / self.points
        return (self.score + one) / (self.rival + one)


def leaf_base_fit(ring: Cloud, target: PreparedTarget, T: np.ndarray, size: float, config: PairConfig) -> LeafBaseFit:
    """The fit of the older ``ring`` points (plant frame) moved by ``T`` and then turned about the
    newer stem (z through the origin) by every ``base_step_deg``: fraction within ``base_distance``
    sizes of ``target`` at the answer (turn 0) and at the best turn ``base_rival_deg`` or more away."""
    turns = np.arange(0.0, 360.0, config.base_step_deg)
    poses = np.stack([make_transform(rot_z(np.radians(a)), np.zeros(3)) @ T for a in turns])
    scores = coverage(ring, target, poses, config.base_distance * size)
    away = angle_between_deg(turns, 0.0) >= config.base_rival_deg
    best = int(np.argmax(np.where(away, scores, -1.0)))
    return LeafBaseFit(float(scores[0]), float(scores[best]), float(turns[best]), len(ring))


def with_leaf_bases(older: Cloud, newer: Cloud, fine: RegistrationResult, size: float, config: PairConfig,
                    dofs: tuple[int, ...] | None, device: str,
                    scaled: LevelClouds | None = None) -> tuple[RegistrationResult, LeafBaseFit | None]:
    """The fine answer, or the fine step from its best rival turn when that fits the older leaf
    bases better (the phyllotaxis alias, module docstring); with the kept answer's LeafBaseFit
    (None when the ring holds too few points to judge: a plant without leaves yet)."""
    radius = np.hypot(older.points[:, 0], older.points[:, 1])
    inner, outer = config.base_ring
    ring = older.select((radius > inner * size) & (radius < outer * size) & (older.points[:, 2] > 0.0))
    if len(ring) < MIN_RING_POINTS:
        return fine, None
    voxel = config.levels[-1][0] * size
    target = PreparedTarget(with_normals(voxel_downsample(newer, voxel), 2.5 * voxel, device), device)
    fit = leaf_base_fit(ring, target, fine.T_target_source, size, config)
    if fit.ratio < config.checks.min_base_ratio:
        turn = make_transform(rot_z(np.radians(fit.rival_deg)), np.zeros(3))
        other = fine_register(older, newer, turn @ fine.T_target_source, size, config, dofs, device, scaled)
        other_fit = leaf_base_fit(ring, target, other.T_target_source, size, config)
        if other_fit.score > fit.score:
            fine, fit = other, other_fit
    return fine, fit


def register_free(older: Cloud, newer: Cloud, config: PairConfig, device: str, start: float) -> RegistrationResult:
    """Level "free": :func:`coarse.global_register`, then robust 6-DoF ICP, each cloud in its own
    principal frame (centroid, principal axes), so that the voxel grids move with the clouds too
    and the answer does not depend on where either stands."""
    C_o, C_n = principal_frame(older.points), principal_frame(newer.points)
    older, newer = older.transformed(invert_transform(C_o)), newer.transformed(invert_transform(C_n))
    coarse = global_register(older, newer, config.coarse, device=device)
    size = coarse_size(older)
    method = "point_to_plane" if config.fine in ("growth", "upright") else config.fine
    single = dataclasses.replace(config, fine=method, fine_starts_deg=(0.0,))
    fine = fine_register(older, newer, coarse.T_target_source, size, single, None, device)
    checks = pair_checks(coarse, fine.T_target_source, fine.fitness, size, config, rig=False, base=False)
    return finished(fine, coarse, checks, C_o, C_n, "free", start, config.coarse.distinct_deg)


def principal_frame(points: np.ndarray) -> np.ndarray:
    """T_cloud_frame: origin at the centroid, axes the signed principal axes (made right-handed)."""
    axes = principal_axes(points)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return make_transform(axes, points.mean(axis=0))


def finished(fine: RegistrationResult, coarse: RegistrationResult, checks: dict, C_o: np.ndarray, C_n: np.ndarray,
             path: str, start: float, distinct_deg: float) -> RegistrationResult:
    """The result in the clouds' own frames (T_older_newer), judged by ``checks``."""
    failed = [f"{name} {c['value']:.3g} (limit {c['limit']:.3g})" for name, c in checks.items() if not c["ok"]]
    reason = "" if not failed else "failed checks: " + ", ".join(failed)
    T_newer_older = C_n @ fine.T_target_source @ invert_transform(C_o)
    return RegistrationResult(
        invert_transform(T_newer_older), fine.fitness, fine.inlier_rmse, time.perf_counter() - start,
        not failed, reason, fine.iterations, coarse.candidates, confidence(coarse, fine.fitness, distinct_deg), path,
        checks)


def downsampled(cloud: Cloud, max_points: int) -> Cloud:
    """The cloud voxel-downsampled to at most ``max_points`` (voxels from 1/400 of its size up)."""
    if len(cloud) <= max_points:
        return cloud
    voxel = coarse_size(cloud) / 400.0
    out = voxel_downsample(cloud, voxel)
    while len(out) > max_points:
        voxel *= 1.25
        out = voxel_downsample(cloud, voxel)
    return out


def plant_frames(older: Cloud, newer: Cloud, config: PairConfig,
                 device: str) -> tuple[str, tuple[np.ndarray, np.ndarray] | None]:
    """(the levelling taken, (T_older_plant, T_newer_plant) or None for level "free")."""
    level = config.level
    if level == "auto":
        up = np.asarray(config.coarse.up if config.coarse.up is not None else (0.0, 0.0, 1.0), dtype=np.float64)
        up /= np.linalg.norm(up)
        near = [stem_frame_near(c, up, config.auto_max_deg, device) for c in (older, newer)]
        upright = all(f.score >= GOOD_STEM_SCORE and np.degrees(np.arccos(np.clip(f.axis @ up, -1.0, 1.0)))
                      <= config.auto_max_deg for f in near)
        if upright:
            return "axis", (near[0].T_cloud_plant(), near[1].T_cloud_plant())
        level = "free"
    if level == "free":
        return level, None
    C_o, C_n = canonical_frame(older, config, device), canonical_frame(newer, config, device)
    if level == "conveyor":
        # The newer frame's origin at the older base's height: the estimated bases scatter by
        # about a millimetre in height (the lowest stem points), the pot's height does not.
        up = C_o[:3, 2]
        C_n[:3, 3] += ((C_o[:3, 3] - C_n[:3, 3]) @ up) * up
    return level, (C_o, C_n)


def fine_levels(older: Cloud, newer: Cloud, size: float, config: PairConfig) -> tuple[list[ICPLevel], GrowthModel]:
    """The fine step's levels (config.levels in cloud units) and growth nuisance (photometric term
    when both clouds have colours)."""
    criteria = ICPCriteria(config.max_iteration, max_step=config.step_tolerance * size, step_radius=size / 2)
    coloured = older.colors is not None and newer.colors is not None
    return ([ICPLevel(v * size, d * size, criteria) for v, d in config.levels],
            GrowthModel(config.sectors, config.stem_radius * size, config.color_weight if coloured else 0.0))


def fine_register(older: Cloud, newer: Cloud, T_coarse: np.ndarray, size: float, config: PairConfig,
                  upright_dofs: tuple[int, ...] | None, device: str,
                  scaled: LevelClouds | None = None) -> RegistrationResult:
    """The fine step from each start of ``config.fine_starts_deg``; the fittest result (plant frames).

    ``upright_dofs``: the motion entries the "upright" and "growth" steps solve (None: all six);
    ``scaled``: the levels' clouds (fine.level_clouds of these two clouds), made here when None."""
    if config.fine == "kiss":
        voxel, distance = config.levels[-1]
        return kiss_icp(older, newer, T_coarse, distance * size, voxel * size)
    levels, growth = fine_levels(older, newer, size, config)
    method = "point_to_plane" if config.fine == "upright" else config.fine
    dofs = upright_dofs if config.fine in ("upright", "growth") else None
    base = T_coarse[:3, 3]  # where the coarse answer puts the older stem base
    if scaled is None:
        scaled = level_clouds(older, newer, levels, device)
    best = None
    for yaw in config.fine_starts_deg:
        turn = make_transform(rot_z(np.radians(yaw)), base - rot_z(np.radians(yaw)) @ base)
        result = multiscale_icp(older, newer, turn @ T_coarse, levels, method=method, kernel=config.kernel,
                                device=device, dofs=dofs, growth=growth, scaled=scaled)
        if best is None or result.fitness > best.fitness:
            best = result
    return best


@dataclass(frozen=True)
class SectorSpread:
    """How far the growth step's answer moves when solved again with the sectors' edges moved:
    the largest turn [deg] and the largest move of the older plant's centroid [sizes]."""

    turn_deg: float
    shift: float


def sector_spread(older: Cloud, newer: Cloud, fine: RegistrationResult, size: float, config: PairConfig,
                  dofs: tuple[int, ...] | None, device: str, scaled: LevelClouds) -> SectorSpread | None:
    """The growth step run again from its answer ``fine`` with the growth sectors' edges moved by
    1/K, 2/K, ... of a sector (K = ``config.sector_phases``): the largest rotation between ``fine``
    and those answers, and the largest distance between where they and ``fine`` put the older
    cloud's centroid (plant frames, over ``size``); None for other fine methods.
    ``scaled``: the levels' clouds, as :func:`fine_register` takes them."""
    if config.fine != "growth" or config.sector_phases < 2:
        return None
    levels, growth = fine_levels(older, newer, size, config)
    centroid = older.points.mean(axis=0)
    at = transform_points(fine.T_target_source, centroid[None])[0]
    turns, shifts = [], []
    for j in range(1, config.sector_phases):
        T = multiscale_icp(older, newer, fine.T_target_source, levels, method="growth", kernel=config.kernel,
                           device=device, dofs=dofs, scaled=scaled,
                           growth=dataclasses.replace(growth, phase=j / config.sector_phases)).T_target_source
        turns.append(transform_error(T, fine.T_target_source)[0])
        shifts.append(np.linalg.norm(transform_points(T, centroid[None])[0] - at) / size)
    return SectorSpread(float(max(turns)), float(max(shifts)))


def pair_checks(coarse: RegistrationResult, T_fine: np.ndarray, fitness: float, size: float,
                config: PairConfig, rig: bool, base: bool = True, bases: LeafBaseFit | None = None,
                spread: SectorSpread | None = None) -> dict[str, dict]:
    """{check: {value, limit, ok}} of a result in the plant frames (both stem bases at the origin,
    stems along z; ``base`` False: centroids at the origin, no stems, so no "base_offset");
    ``rig``: the clouds come from one rig (PairChecks.max_shift); ``bases``: the answer's leaf-base
    fit ("leaf_bases", PairChecks.min_base_ratio), None: not judged; ``spread``: how far the answer
    moves with the growth sectors moved ("sector_spread", PairChecks.max_sector_spread_deg, and
    "sector_shift", PairChecks.max_sector_shift), None: not judged.

    "coverage": the coarse winner's coverage of the older plant, at least coarse.coverage_needed;
    "temporal_bound": the winner keeps the tilt and the shift within CoarseConfig's bounds.
    """
    checks = config.checks
    score = coarse.candidates[0]["score"]
    needed = coverage_needed(score, runner_up_score(coarse.candidates, config.coarse.distinct_deg), config.coarse)
    limit = checks.max_shift if rig else checks.max_shift_files
    least = checks.min_fitness if rig else checks.min_fitness_files
    values = {
        "coverage": (score, needed, score >= needed),
        "temporal_bound": (float(coarse.candidates[0]["allowed"]), 1.0, coarse.candidates[0]["allowed"]),
        "fitness": (fitness, least, fitness >= least),
        "fine_shift": (np.linalg.norm(T_fine[:3, 3] - coarse.T_target_source[:3, 3]) / size, limit),
    }
    if base:
        values["base_offset"] = (np.linalg.norm(T_fine[:2, 3]) / size, limit)
    if bases is not None:
        values["leaf_bases"] = (bases.ratio, checks.min_base_ratio, bases.ratio >= checks.min_base_ratio)
    if spread is not None:
        values["sector_spread"] = (spread.turn_deg, checks.max_sector_spread_deg)
        values["sector_shift"] = (spread.shift, checks.max_sector_shift)
    out = {}
    for name, (value, bound, *ok) in values.items():
        out[name] = {"value": float(value), "limit": float(bound), "ok": bool(ok[0] if ok else value <= bound)}
    return out


def confidence(coarse: RegistrationResult, fitness: float, distinct_deg: float) -> float:
    """(1 - runner-up's coverage / winner's) x fitness, in [0, 1] (runner-up: coarse.runner_up_score).

    1: the answer covers the older plant and no other pose the search saw comes near it; 0: a
    distinct pose covers as much (a symmetric or featureless plant), or nothing found a partner.
    """
    score = coarse.candidates[0]["score"] if coarse.candidates else 0.0
    if score <= 0:
        return 0.0
    runner_up = runner_up_score(coarse.candidates, distinct_deg)
    return float(np.clip((1.0 - runner_up / score) * fitness, 0.0, 1.0))


def canonical_frame(cloud: Cloud, config: PairConfig, device: str = "cpu") -> np.ndarray:
    """T_cloud_plant of the cloud's plant frame (see PairConfig.level; not "free")."""
    hint = None if config.coarse.up is None else np.asarray(config.coarse.up, dtype=np.float64)
    if config.level == "axis":
        frame = plant_frame(cloud, None, device) if hint is None else stem_frame_near(cloud, hint, device=device)
        return frame.T_cloud_plant()
    # The hint is the axis; the fitted frame gives only the stem base.
    frame = plant_frame(cloud, hint, device)
    return PlantFrame(frame.base, hint / np.linalg.norm(hint), across_basis(cloud.points, hint)[:, 0],
                      frame.size, frame.score).T_cloud_plant()
