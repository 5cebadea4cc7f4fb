"""Coarse registration that survives growth: upright prior, multi-hypothesis yaw search, coverage score.

Between two capture days the plant grows: leaves appear, lengthen and bend, so descriptor matching
(FPFH + RANSAC) on the two clouds finds few true matches. What does not change is that the plant
stands upright on the conveyor (tilt between days is small, yaw and shift are free) and that the
older plant is, roughly, part of the newer one. So:

1. per cloud, a plant frame (:mod:`growsplat.register.frame`): the growth axis, the stem base and
   a size (robust extent);
2. hypotheses: a yaw every ``yaw_step_deg`` about the axis with the stem bases on each other, plus
   optional FPFH + RANSAC (and FGR) answers from Open3D, which are kept only if they pass the
   temporal bound (tilt between days <= ``max_tilt_deg``, shift <= ``max_shift`` sizes);
3. all hypotheses refined at once by batched, robust point-to-plane ICP that moves the OLDER cloud
   onto the NEWER one (each old point should find its surface in the new cloud; the new leaves
   simply have no partner);
4. scored by coverage: the fraction of older-day points within ``score_radius`` of the newer day.
   The best distinct candidates go on to a finer ICP and a re-score. A winner passes when it
   covers ``min_score`` of the older cloud, or, where fast growth has moved much of the older
   plant beyond the score radius, when it stands out: at least ``min_margin`` times the runner-up's
   score and ``min_score / min_margin ** 2`` (measured on trained 3-day-gap seedlings: right
   answers 0.16-0.49 against runners-up 0.05-0.14). Otherwise the registration fails instead of
   returning a wrong transform.

All radii and voxel sizes are fractions of the plant size, so millimetre and metre data behave
the same.

:func:`global_register` is the search for clouds that share no frame at all: the same two stages
and score over rotations of every direction and yaw (a grid in the clouds' principal bases) with
the centroids on each other, refined in all six degrees of freedom.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from growsplat.cloud import Cloud, plant_size
from growsplat.geometry import invert_transform, make_transform, rot_z, rotation_angle_deg, rotation_to_z
from growsplat.register.fine import ICPCriteria, PreparedTarget, icp_batch, with_normals
from growsplat.register.frame import PlantFrame, plant_frame, principal_axes
from growsplat.register.knn import voxel_downsample
from growsplat.register.result import RegistrationResult


@dataclass(frozen=True)
class CoarseConfig:
    """Knobs of the coarse search; lengths are fractions of the plant size.

    ``use_features``: add Open3D's FPFH + RANSAC and FGR answers to the yaw hypotheses. Off by
    default: on the synthetic plants they never won (identical answers with and without), on the
    real maize pairs they made the answer depend on the RANSAC seed (65 % against 100 % of 20
    re-placements agreeing, BENCHMARKS.md), and without them the answer does not depend on whether
    Open3D is installed (the GPU machine has none).
    ``fixed_height``: the motion keeps heights along ``up`` (both clouds' frames put the pot at the
    same height), so only yaw and the shift across ``up`` are searched and refined.
    """

    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_step_deg: float = 10.0
    max_tilt_deg: float = 10.0
    max_shift: float = 0.5
    coarse_voxel: float = 1.0 / 50.0
    coarse_distance: float = 1.0 / 8.0
    mid_voxel: float = 1.0 / 100.0
    mid_distance: float = 1.0 / 25.0
    score_radius: float = 1.0 / 50.0
    min_score: float = 0.5
    min_margin: float = 2.5
    keep: int = 4
    distinct_deg: float = 15.0
    use_features: bool = False
    ransac_iterations: int = 100000
    fixed_height: bool = False


def tilt_deg(T: np.ndarray, up=(0.0, 0.0, 1.0)) -> float:
    """Angle [deg] between ``up`` and its image under T's rotation (the tilt part; yaw is free)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    return float(np.degrees(np.arccos(np.clip(up @ (T[:3, :3] @ up), -1.0, 1.0))))


def within_temporal_bound(T: np.ndarray, moving: PlantFrame, fixed: PlantFrame, config: CoarseConfig) -> bool:
    """The paper's ||T_k T_{k-1}^-1||_Sigma <= alpha with Sigma free in yaw and shift of the pot.

    Tilt between the days at most ``max_tilt_deg``, and the moved stem base within
    ``max_shift`` plant sizes of the other day's stem base (frame-independent).
    """
    moved_base = T[:3, :3] @ moving.base + T[:3, 3]
    return (tilt_deg(T, config.up) <= config.max_tilt_deg
            and np.linalg.norm(moved_base - fixed.base) <= config.max_shift * moving.size)


def yaw_hypotheses(moving: PlantFrame, fixed: PlantFrame, step_deg: float) -> np.ndarray:
    """T_fixed_moving candidates (z up): the moving plant turned about z, stem bases coinciding."""
    yaws = np.radians(np.arange(0.0, 360.0, step_deg))
    return np.stack([make_transform(rot_z(y), fixed.base - rot_z(y) @ moving.base) for y in yaws])


def upright_part(T: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """The yaw-and-shift transform (z up) closest to T: its yaw, moving ``pivot`` where T does."""
    R = rot_z(np.arctan2(T[1, 0] - T[0, 1], T[0, 0] + T[1, 1]))
    return make_transform(R, T[:3, :3] @ pivot + T[:3, 3] - R @ pivot)


def feature_hypotheses(moving: Cloud, fixed: Cloud, voxel: float, iterations: int,
                       rng: np.random.Generator) -> list[np.ndarray]:
    """FPFH + RANSAC and FGR answers (T_fixed_moving) from Open3D on ``voxel``-downsampled clouds.

    Open3D's standard settings in units of the voxel: normals within 2 voxels, FPFH within 5,
    RANSAC on mutual matches, inlier distance 1.5 voxels, edge-length check 0.9, confidence 0.999.
    Returns [] when Open3D is not installed (the GPU machine).
    """
    try:
        import open3d as o3d
    except ImportError:
        return []
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(int(rng.integers(0, 2**31 - 1)))

    def prepare(cloud):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        feature = reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
        return pc, feature

    (pm, fm), (pf, ff) = prepare(moving), prepare(fixed)
    distance = 1.5 * voxel
    ransac = reg.registration_ransac_based_on_feature_matching(
        pm, pf, fm, ff, True, distance, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
        reg.RANSACConvergenceCriteria(iterations, 0.999))
    fgr = reg.registration_fgr_based_on_feature_matching(
        pm, pf, fm, ff, reg.FastGlobalRegistrationOption(maximum_correspondence_distance=distance))
    return [np.asarray(ransac.transformation), np.asarray(fgr.transformation)]


def coverage(moving: Cloud, fixed: PreparedTarget, poses: np.ndarray, radius: float) -> np.ndarray:
    """Growth-tolerant score per pose: fraction of ``moving`` points within ``radius`` of ``fixed``
    (on ``fixed``'s device)."""
    return np.array([r.fitness for r in icp_batch(moving, fixed, poses, radius, criteria=ICPCriteria(max_iteration=0))])


def distinct_best(poses: np.ndarray, scores: np.ndarray, keep: int, distinct_deg: float) -> list[int]:
    """Indices of up to ``keep`` best-scoring poses, each at least ``distinct_deg`` from the others."""
    chosen: list[int] = []
    for i in np.argsort(-scores, kind="stable"):
        if all(rotation_angle_deg(poses[i][:3, :3].T @ poses[j][:3, :3]) >= distinct_deg for j in chosen):
            chosen.append(int(i))
        if len(chosen) == keep:
            break
    return chosen


def runner_up_score(candidates: list[dict], distinct_deg: float) -> float:
    """The best score among the candidates (best first) that ended ``distinct_deg`` or more from the
    winner: hypotheses distinct at the start can converge onto the winner, and are not a rival."""
    if not candidates:
        return 0.0
    R = np.asarray(candidates[0]["T"])[:3, :3]
    rivals = [c["score"] for c in candidates[1:]
              if rotation_angle_deg(R.T @ np.asarray(c["T"])[:3, :3]) >= distinct_deg]
    return float(max(rivals, default=0.0))


def coverage_needed(score: float, runner_up: float, config: CoarseConfig) -> float:
    """The coverage a winner needs: ``min_score``, or ``min_score / min_margin ** 2`` when it is at
    least ``min_margin`` times the runner-up's (it stands out where fast growth moved much of the
    older plant beyond the score radius)."""
    stands_out = score >= config.min_margin * runner_up
    return config.min_score / config.min_margin**2 if stands_out else config.min_score


def coarse_size(cloud: Cloud) -> float:
    """The plant size that scales every length (cloud.plant_size of its points)."""
    return plant_size(cloud.points)


def refine_coarsely(moving: Cloud, target: PreparedTarget, poses: np.ndarray, size: float, config: CoarseConfig,
                    device: str, dofs: tuple[int, ...] | None) -> tuple[np.ndarray, np.ndarray]:
    """The search's first stage: 20 robust ICP steps of every hypothesis at the coarse distance.

    Returns (poses (H, 4, 4), coverage at twice ``score_radius`` per pose)."""
    distance = config.coarse_distance * size
    refined = icp_batch(moving, target, poses, distance, kernel="tukey", kernel_k=distance,
                        criteria=ICPCriteria(max_iteration=20), device=device, dofs=dofs)
    poses = np.stack([r.T_target_source for r in refined])
    return poses, coverage(moving, target, poses, 2 * config.score_radius * size)


def refine_to_convergence(moving: Cloud, fixed: Cloud, poses: np.ndarray, size: float, config: CoarseConfig,
                          device: str, dofs: tuple[int, ...] | None):
    """The search's second stage: ``poses`` refined to convergence at the mid voxel and distance.

    Returns (poses (H, 4, 4), coverage at ``score_radius`` per pose, the ICP results)."""
    mid_voxel = config.mid_voxel * size
    m_mid = voxel_downsample(moving, mid_voxel)
    f_mid = PreparedTarget(with_normals(voxel_downsample(fixed, mid_voxel), 2.5 * mid_voxel, device), device)
    distance = config.mid_distance * size
    converged = ICPCriteria(max_iteration=60, max_step=1e-5 * size, step_radius=size / 2)
    refined = icp_batch(m_mid, f_mid, poses, distance, kernel="tukey", kernel_k=distance,
                        criteria=converged, device=device, dofs=dofs)
    final = np.stack([r.T_target_source for r in refined])
    return final, coverage(m_mid, f_mid, final, config.score_radius * size), refined


def coarse_register(moving: Cloud, fixed: Cloud, config: CoarseConfig = CoarseConfig(), device: str = "cpu",
                    rng: np.random.Generator | None = None) -> RegistrationResult:
    """T_fixed_moving of the older day (``moving``) onto the newer day (``fixed``), not yet fine-tuned.

    Both clouds should be free of isolated outliers (:func:`remove_outliers`).

    The result's ``ok`` is False (with the reason) when the best candidate covers less than
    ``min_score`` of the moving cloud; ``candidates`` lists the distinct candidates' scores.
    """
    start = time.perf_counter()
    rng = rng if rng is not None else np.random.default_rng(0)
    # Work with the growth direction on +z: the search is then over yaw (about z) and shift.
    R_up = make_transform(rotation_to_z(config.up), np.zeros(3))
    moving, fixed = moving.transformed(R_up), fixed.transformed(R_up)
    upright = CoarseConfig(**{**config.__dict__, "up": (0.0, 0.0, 1.0)})
    frame_m, frame_f = plant_frame(moving, (0.0, 0.0, 1.0), device), plant_frame(fixed, (0.0, 0.0, 1.0), device)
    size = frame_m.size
    poses = [yaw_hypotheses(frame_m, frame_f, config.yaw_step_deg)]
    sources = ["yaw"] * len(poses[0])
    coarse_voxel = config.coarse_voxel * size
    m_coarse = voxel_downsample(moving, coarse_voxel)
    f_coarse = with_normals(voxel_downsample(fixed, coarse_voxel), 2.5 * coarse_voxel, device)
    if config.use_features:
        found = [upright_part(T, frame_m.base)
                 for T in feature_hypotheses(m_coarse, f_coarse, coarse_voxel, config.ransac_iterations, rng)]
        poses.append(np.asarray(found).reshape(-1, 4, 4))
        sources += ["features"] * len(found)
    poses = np.concatenate(poses)
    if config.fixed_height:
        poses[:, 2, 3] = 0.0
    yaw_and_shift = (2, 3, 4) if config.fixed_height else (2, 3, 4, 5)
    poses, scores = refine_coarsely(m_coarse, PreparedTarget(f_coarse, device), poses, size, config, device,
                                    yaw_and_shift)
    allowed = np.array([within_temporal_bound(T, frame_m, frame_f, upright) for T in poses])
    scores = np.where(allowed, scores, -1.0)
    best = distinct_best(poses, scores, config.keep, config.distinct_deg)

    final, final_scores, refined = refine_to_convergence(moving, fixed, poses[best], size, config, device,
                                                         yaw_and_shift)
    order = np.argsort(-final_scores, kind="stable")
    back = lambda T: invert_transform(R_up) @ T @ R_up  # noqa: E731
    candidates = [
        {"source": sources[best[i]], "coarse_score": float(scores[best[i]]), "score": float(final_scores[i]),
         "allowed": bool(allowed[best[i]]), "T": back(final[i]).tolist()}
        for i in order
    ]
    winner = order[0]
    score = float(final_scores[winner])
    runner_up = runner_up_score(candidates, config.distinct_deg)
    needed = coverage_needed(score, runner_up, config)
    ok = bool(score >= needed and allowed[best[winner]])
    reason = "" if ok else (
        f"best candidate covers {score:.2f} of the older cloud (needs {needed:.2f}: {config.min_score:.2f}, or "
        f"{config.min_score / config.min_margin**2:.2f} at {config.min_margin:g}x the runner-up's {runner_up:.2f}) "
        "or moves the stem base beyond the temporal bound")
    return RegistrationResult(back(final[winner]), float(final_scores[winner]), float(refined[winner].inlier_rmse),
                              time.perf_counter() - start, ok, reason, candidates=candidates)


def rotation_grid(directions: int, yaws: int) -> np.ndarray:
    """(directions * yaws, 3, 3) rotations: +z turned to each of ``directions`` Fibonacci-sphere
    directions after a turn about z by each of ``yaws`` equal steps (a near-uniform SO(3) grid)."""
    i = np.arange(directions) + 0.5
    cos_t, phi = 1.0 - 2.0 * i / directions, np.pi * (1.0 + 5.0**0.5) * i
    sin_t = np.sqrt(1.0 - cos_t**2)
    dirs = np.stack([np.cos(phi) * sin_t, np.sin(phi) * sin_t, cos_t], axis=1)
    return np.stack([rotation_to_z(d).T @ rot_z(y) for d in dirs
                     for y in np.linspace(0.0, 2.0 * np.pi, yaws, endpoint=False)])


@dataclass(frozen=True)
class GlobalConfig:
    """The grid of :func:`global_register`: ``directions`` x ``yaws`` rotations (60 x 12: no
    rotation is more than ~21 deg from one, inside the coarse ICP's reach at 1/8 of the size)."""

    directions: int = 60
    yaws: int = 12


def global_register(moving: Cloud, fixed: Cloud, config: CoarseConfig = CoarseConfig(),
                    grid: GlobalConfig = GlobalConfig(), device: str = "cpu") -> RegistrationResult:
    """T_fixed_moving of the older day (``moving``) onto the newer (``fixed``) in unrelated frames.

    Hypotheses B_f S B_m^T for each grid rotation S (B: the signed principal axes, so the set moves
    with either cloud) with the centroids on each other; then :func:`coarse_register`'s two ICP
    stages and coverage score in six degrees of freedom. The result's ``ok`` is always True (no
    temporal bound applies between files; register.pair judges the coverage).
    """
    start = time.perf_counter()
    size = coarse_size(moving)
    c_m, c_f = moving.points.mean(axis=0), fixed.points.mean(axis=0)
    B_m, B_f = principal_axes(moving.points), principal_axes(fixed.points)
    rotations = B_f @ rotation_grid(grid.directions, grid.yaws) @ B_m.T
    poses = np.stack([make_transform(R, c_f - R @ c_m) for R in rotations])
    coarse_voxel = config.coarse_voxel * size
    m_coarse = voxel_downsample(moving, coarse_voxel)
    target = PreparedTarget(with_normals(voxel_downsample(fixed, coarse_voxel), 2.5 * coarse_voxel, device), device)
    poses, scores = refine_coarsely(m_coarse, target, poses, size, config, device, None)
    best = distinct_best(poses, scores, config.keep, config.distinct_deg)
    final, final_scores, refined = refine_to_convergence(moving, fixed, poses[best], size, config, device, None)
    order = np.argsort(-final_scores, kind="stable")
    candidates = [{"source": "grid", "coarse_score": float(scores[best[i]]), "score": float(final_scores[i]),
                   "allowed": True, "T": final[i].tolist()} for i in order]
    winner = order[0]
    return RegistrationResult(final[winner], float(final_scores[winner]), float(refined[winner].inlier_rmse),
                              time.perf_counter() - start, True, "", candidates=candidates)
