"""Fine registration: point-to-plane and coloured ICP on Warp kernels, multi-scale; KISS-ICP alternative.

The iteration is Open3D's RegistrationICP: evaluate correspondences at the current pose, solve the
6x6 normal equations for an update (alpha, beta, gamma, t) -> Rz(gamma) Ry(beta) Rx(alpha), apply
it on the left, re-evaluate, and stop when both |delta fitness| < relative_fitness and
|delta inlier_rmse| < relative_rmse, or after max_iteration updates. The objective and the
correspondence rule (nearest target point closer than max_distance) are Open3D's, so results agree
with ``o3d.pipelines.registration.registration_icp`` / ``registration_colored_icp`` given the same
clouds, normals and initial pose. Several initial poses run as one batch (one launch per iteration).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import make_transform, rot_x, rot_y, rot_z, transform_points
from growsplat.kernels import icp as icp_kernels
from growsplat.kernels import knn as knn_kernels
from growsplat.register.knn import as_points, estimate_normals, voxel_downsample
from growsplat.register.result import RegistrationResult

METHODS = ("point_to_plane", "colored")
MULTISCALE_METHODS = (*METHODS, "growth")
# Open3D's defaults: TransformationEstimationForColoredICP(lambda_geometric=0.968) and the colour
# gradient neighbourhood KDTreeSearchParamHybrid(2 * max_distance, 30).
COLORED_LAMBDA = 0.968
GRADIENT_NEIGHBOURS = 30
# Nearest neighbours are looked for within this fraction of max_distance first, the rest within
# max_distance (PreparedTarget.search_grids).
NEAR_FRACTION = 1.0 / 3.0


@dataclass(frozen=True)
class ICPCriteria:
    """Open3D's ICPConvergenceCriteria (same defaults), plus an optional step tolerance.

    Open3D's RMSE test is absolute (cloud units) and the RMSE of noisy clouds hardly changes while
    the pose still creeps, so it can stop a metre-unit plant after one step. ``max_step`` (cloud
    units) additionally requires the last update to move every point of a ball of radius
    ``step_radius`` by less than it (|t| + |angle| step_radius < max_step); None is Open3D's rule.
    """

    max_iteration: int = 30
    relative_fitness: float = 1e-6
    relative_rmse: float = 1e-6
    max_step: float | None = None
    step_radius: float = 0.0


@dataclass(frozen=True)
class ICPLevel:
    """One scale of multi-scale ICP: voxel edge (0: no downsampling), correspondence distance, criteria."""

    voxel: float
    max_distance: float
    criteria: ICPCriteria = ICPCriteria()


def vector6_to_transform(x: np.ndarray) -> np.ndarray:
    """Open3D's TransformVector6dToMatrix4d: R = Rz(x2) Ry(x1) Rx(x0), t = x[3:6]."""
    return make_transform(rot_z(x[2]) @ rot_y(x[1]) @ rot_x(x[0]), x[3:6])


def as_intensity(colors: np.ndarray, device) -> "icp_kernels.wp.array":
    """Grey value (r + g + b) / 3 of colours (N, 3), the intensity coloured ICP uses, as a float64
    Warp array on the Warp ``device``."""
    wp = icp_kernels.wp
    return wp.array(np.asarray(colors, dtype=np.float64).mean(axis=1), dtype=wp.float64, device=device)


class PreparedTarget:
    """A target cloud on the device: points, normals, hash grids per distance, colour gradients."""

    def __init__(self, cloud: Cloud, device: str = "cpu"):
        if cloud.normals is None:
            raise ValueError("ICP target needs normals: estimate them first (growsplat.register.knn.estimate_normals)")
        cloud.require_points("ICP target", 1)
        self.cloud = cloud
        self.device = device
        self.points = as_points(cloud.points, device)
        self.normals = as_points(cloud.normals, device)
        lo, hi = cloud.points.min(axis=0), cloud.points.max(axis=0)
        self.extent = hi - lo
        self._grids: dict[float, knn_kernels.PointGrid] = {}
        self._gradients: dict[float, object] = {}
        self.intensity = None
        if cloud.colors is not None:
            self.intensity = as_intensity(cloud.colors, self.points.device)

    def grid(self, cell: float) -> "knn_kernels.PointGrid":
        """The target's hash grid with cells ``cell`` wide (built once per width)."""
        if cell not in self._grids:
            self._grids[cell] = knn_kernels.build_grid(self.points, cell, self.extent)
        return self._grids[cell]

    def grid_id(self, cell: float) -> int:
        return self.grid(cell).grid.id

    def search_grids(self, max_distance: float) -> tuple[float, tuple[int, int]]:
        """(near distance, (near grid id, wide grid id)) of the nearest-target search within
        ``max_distance`` (kernels/icp.py nearest_target): ``NEAR_FRACTION`` of it first, each pass
        on a grid of cells as wide as its radius."""
        near = NEAR_FRACTION * max_distance
        return near, (self.grid_id(near), self.grid_id(max_distance))

    def gradient(self, max_distance: float):
        """Tangent-plane intensity gradients from the 30 nearest within 2 * max_distance (as Open3D)."""
        if self.intensity is None:
            raise ValueError("coloured ICP needs target colours")
        if max_distance not in self._gradients:
            index, _, count = knn_kernels.knn(self.points, self.points, GRADIENT_NEIGHBOURS, 2.0 * max_distance)
            self._gradients[max_distance] = icp_kernels.color_gradients(
                self.points, self.normals, self.intensity, index, count)
        return self._gradients[max_distance]


def icp_batch(
    source: Cloud,
    target: Cloud | PreparedTarget,
    inits: np.ndarray,
    max_distance: float,
    method: str = "point_to_plane",
    lambda_geometric: float = COLORED_LAMBDA,
    kernel: str = "l2",
    kernel_k: float = 1.0,
    criteria: ICPCriteria | None = None,
    device: str = "cpu",
    dofs: tuple[int, ...] | None = None,
) -> list[RegistrationResult]:
    """ICP of ``source`` onto ``target`` from each initial pose in ``inits`` (H, 4, 4), batched.

    ``dofs``: solve only these entries of the update (alpha, beta, gamma, tx, ty, tz), the others
    held at 0: e.g. (2,) turns about the frame's z axis only (centre both clouds on an anchor first).
    ``method``: "point_to_plane" or "colored" (Park et al. 2017 with Open3D's lambda_geometric);
    ``kernel``: robust kernel name (l2, huber, tukey, cauchy, gm) with parameter ``kernel_k`` in
    residual units. Returns one RegistrationResult per initial pose (fitness and inlier_rmse are
    Open3D's, evaluated at the returned pose).
    """
    if method not in METHODS:
        raise ValueError(f"unknown ICP method {method!r}; choose one of {METHODS}")
    if max_distance <= 0:
        raise ValueError(f"max_distance must be positive, got {max_distance}")
    criteria = criteria or ICPCriteria()
    start = time.perf_counter()
    source.require_points("ICP source", 1)
    prepared = target if isinstance(target, PreparedTarget) else PreparedTarget(target, device)
    src = as_points(source.points, prepared.device)
    extra = {}
    lam = 1.0
    if method == "colored":
        if source.colors is None:
            raise ValueError("coloured ICP needs source colours")
        lam = lambda_geometric
        extra = dict(
            source_intensity=as_intensity(source.colors, src.device),
            target_intensity=prepared.intensity,
            target_gradient=prepared.gradient(max_distance),
        )
    near, grid_ids = prepared.search_grids(max_distance)
    n_source = len(source)
    # Sources visited in cell order: a thread block then reads the same few target cells. The
    # source moves little between iterations, so its first order stays good.
    order = knn_kernels.query_order(prepared.grid(near), src)

    def evaluate(poses):
        rows = icp_kernels.icp_terms(*grid_ids, near, src, prepared.points, prepared.normals, poses, max_distance,
                                     lam, kernel, kernel_k, source_order=order, **extra)
        count = rows[:, icp_kernels.COUNT_SLOT]
        fitness = count / n_source
        rmse = np.where(count > 0, np.sqrt(rows[:, icp_kernels.ERROR2_SLOT] / np.maximum(count, 1)), 0.0)
        return rows, fitness, rmse

    poses = np.array(np.asarray(inits, dtype=np.float64).reshape(-1, 4, 4))
    rows, fitness, rmse = evaluate(poses)
    iterations = np.zeros(len(poses), dtype=int)
    steps = np.zeros(len(poses))
    active = np.arange(len(poses))
    free = np.asarray(dofs if dofs is not None else range(6), dtype=int)
    for _ in range(criteria.max_iteration):
        if len(active) == 0:
            break
        JTJ, JTr, count, _ = icp_kernels.unpack_normal_equations(rows[active])
        x = np.zeros((len(active), 6))
        found = count > 0
        A, b = JTJ[np.ix_(found, free, free)], -JTr[np.ix_(found, free)]
        try:
            x[np.ix_(found, free)] = np.linalg.solve(A, b[..., None])[..., 0]
        except np.linalg.LinAlgError:  # one singular system: each on its own, lstsq where singular
            x[np.ix_(found, free)] = [solve_or_lstsq(a, v) for a, v in zip(A, b)]
        for h, xh, ok in zip(active, x, found):
            if ok:
                poses[h] = vector6_to_transform(xh) @ poses[h]
        steps[active] = np.linalg.norm(x[:, 3:], axis=1) + np.linalg.norm(x[:, :3], axis=1) * criteria.step_radius
        new_rows, new_fitness, new_rmse = evaluate(poses[active])
        iterations[active] += 1
        done = (np.abs(new_fitness - fitness[active]) < criteria.relative_fitness) & (
            np.abs(new_rmse - rmse[active]) < criteria.relative_rmse)
        if criteria.max_step is not None:
            done &= steps[active] < criteria.max_step
        rows[active], fitness[active], rmse[active] = new_rows, new_fitness, new_rmse
        active = active[~done]
    seconds = time.perf_counter() - start
    return [
        RegistrationResult(poses[h].copy(), float(fitness[h]), float(rmse[h]), seconds, iterations=int(iterations[h]))
        for h in range(len(poses))
    ]


def solve_or_lstsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b; the least-squares x where A is singular."""
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]


def icp(source: Cloud, target: Cloud | PreparedTarget, init: np.ndarray, max_distance: float,
        **kwargs) -> RegistrationResult:
    """Single-pose :func:`icp_batch`."""
    return icp_batch(source, target, np.asarray(init)[None], max_distance, **kwargs)[0]


@dataclass(frozen=True)
class GrowthModel:
    """Nuisance of :func:`growth_icp`: ``sectors`` azimuth bins about the stem (z axis);
    points within ``axis_radius`` (cloud units) of the axis are the stem and get none;
    ``color_weight``: weight of the photometric term (0: geometry only)."""

    sectors: int = 12
    axis_radius: float = 0.0
    color_weight: float = 0.0
    phase: float = 0.0


# Tukey's parameter in units of the residuals' robust standard deviation (1.4826 MAD).
TUKEY_SIGMAS = 3.0


def robust_sigma(residuals: np.ndarray) -> float | None:
    """1.4826 MAD of the finite residuals (1e300 marks a point without a correspondence), or None."""
    found = residuals[np.abs(residuals) < 1e299]
    if not len(found):
        return None
    return float(1.4826 * np.median(np.abs(found - np.median(found))))


def growth_icp(source: Cloud, target: Cloud | PreparedTarget, init: np.ndarray, max_distance: float,
               model: GrowthModel, criteria: ICPCriteria | None = None, min_scale: float = 0.0,
               device: str = "cpu", dofs: tuple[int, ...] | None = None) -> RegistrationResult:
    """Rigid motion of an older plant (``source``) onto a newer one (``target``, stem on its z axis)
    with per-sector in-plane growth as nuisance (kernels/icp.py ``growth_terms_kernel``).

    Each iteration solves the global 6-vector and the sectors' similarities together (Tikhonov
    1e-9 of the mean diagonal keeps empty sectors at zero), moves the source points rigidly and
    deforms them by their sector's similarity; only the rigid part is returned. The residuals are
    weighted by Tukey's biweight with k = 3 robust standard deviations of the previous iteration's
    residuals (at least ``min_scale``, at most ``max_distance``), so the kernel shrinks to the noise.
    ``dofs``: the rigid entries solved (as in :func:`icp_batch`; e.g. (2,): yaw about the z axis
    only), the others held at 0; the sectors' similarities are always solved.
    ``model.color_weight`` > 0 adds the photometric term (both clouds need colours), its Tukey
    parameter 3 robust standard deviations of the previous photometric residuals, weighted against
    the geometric term in noise units (see the kernel).
    """
    criteria = criteria or ICPCriteria()
    start = time.perf_counter()
    source.require_points("ICP source", 1)
    prepared = target if isinstance(target, PreparedTarget) else PreparedTarget(target, device)
    near, grid_ids = prepared.search_grids(max_distance)
    T = np.asarray(init, dtype=np.float64).copy()
    points = transform_points(T, source.points)
    z0 = np.zeros(model.sectors)
    scale = max_distance
    n_source = len(source)
    color = {}
    color_scale = 1.0
    if model.color_weight > 0.0:
        if source.colors is None or prepared.intensity is None:
            raise ValueError("the photometric growth term needs colours in both clouds (or color_weight 0)")
        color = dict(source_intensity=as_intensity(source.colors, prepared.points.device),
                     target_intensity=prepared.intensity, target_gradient=prepared.gradient(max_distance),
                     color_weight=model.color_weight)

    def evaluate(pts, z0, scale, color_scale):
        extra = dict(color, color_k=color_scale) if color else {}
        return icp_kernels.growth_terms(*grid_ids, near, as_points(pts, prepared.device), prepared.points,
                                        prepared.normals, z0, model.axis_radius, max_distance, "tukey", scale,
                                        sector_phase=model.phase, **extra)

    rows, residual, color_residual, sector = evaluate(points, z0, scale, color_scale)
    # Each sector's similarity pivots at the median height of its points (conditioning only).
    z0 = np.array([np.median(points[sector == s, 2]) if np.any(sector == s) else 0.0 for s in range(model.sectors)])
    if color:
        color_scale = TUKEY_SIGMAS * (robust_sigma(color_residual) or 1.0)
    rows, residual, color_residual, sector = evaluate(points, z0, scale, color_scale)
    m = int(icp_kernels.SECTOR_DOFS)
    free = np.r_[np.asarray(dofs if dofs is not None else range(6), dtype=int), 6:6 + m * model.sectors]
    iterations = 0
    for _ in range(criteria.max_iteration):
        A, b, count, _ = icp_kernels.growth_normal_equations(rows)
        if count == 0:
            break
        A = A + np.eye(len(A)) * 1e-9 * max(np.trace(A) / len(A), 1e-300)
        x = np.zeros(len(A))
        x[free] = np.linalg.solve(A[np.ix_(free, free)], -b[free])
        G = vector6_to_transform(x[:6])
        growth = x[6:].reshape(model.sectors, m)
        in_sector = sector < model.sectors
        own = np.where(in_sector, sector, 0)
        rho = np.hypot(points[:, 0], points[:, 1])
        a, turn, c, d = growth[own].T
        dz_local = points[:, 2] - z0[own]
        d_rho = np.where(in_sector, a * rho - turn * dz_local + c, 0.0)
        d_z = np.where(in_sector, turn * rho + a * dz_local + d, 0.0)
        radial = points[:, :2] / np.maximum(rho, 1e-300)[:, None]
        points = transform_points(G, points) + np.c_[radial * d_rho[:, None], d_z]
        T = G @ T
        iterations += 1
        sigma = robust_sigma(residual)
        if sigma is not None:
            scale = float(np.clip(TUKEY_SIGMAS * sigma, min_scale, max_distance))
        color_sigma = robust_sigma(color_residual) if color else None
        if color_sigma:
            color_scale = TUKEY_SIGMAS * color_sigma
        rows, residual, color_residual, sector = evaluate(points, z0, scale, color_scale)
        step = np.linalg.norm(x[3:6]) + np.linalg.norm(x[:3]) * criteria.step_radius
        if criteria.max_step is not None and step < criteria.max_step:
            break
    _, _, count, error2 = icp_kernels.growth_normal_equations(rows)
    rmse = float(np.sqrt(error2 / count)) if count else 0.0
    return RegistrationResult(T, count / n_source, rmse, time.perf_counter() - start, iterations=iterations)


def with_normals(cloud: Cloud, radius: float, device: str = "cpu") -> Cloud:
    """The cloud with PCA normals from its 30 nearest within ``radius``, oriented away from the centroid."""
    normals = estimate_normals(cloud.points, 30, radius, device, toward=cloud.points.mean(axis=0))
    return Cloud(cloud.points, cloud.colors, normals)


def level_clouds(source: Cloud, target: Cloud, levels: list[ICPLevel],
                 device: str = "cpu") -> list[tuple[Cloud, PreparedTarget]]:
    """Each level's (source, target) of :func:`multiscale_icp`: both voxel-downsampled (voxel 0:
    as given), the target with normals from the 30 nearest within max(2 voxels, max_distance) and
    prepared on ``device``; built once for every start of a fine step."""
    out = []
    for level in levels:
        src = voxel_downsample(source, level.voxel) if level.voxel > 0 else source
        tgt = voxel_downsample(target, level.voxel) if level.voxel > 0 else target
        out.append((src, PreparedTarget(with_normals(tgt, max(2.0 * level.voxel, level.max_distance), device), device)))
    return out


def multiscale_icp(
    source: Cloud,
    target: Cloud,
    init: np.ndarray,
    levels: list[ICPLevel],
    method: str = "point_to_plane",
    kernel: str = "l2",
    kernel_k_factor: float = 1.0,
    device: str = "cpu",
    dofs: tuple[int, ...] | None = None,
    growth: GrowthModel | None = None,
    scaled: list[tuple[Cloud, PreparedTarget]] | None = None,
) -> RegistrationResult:
    """ICP level by level on :func:`level_clouds` (or ``scaled``, its result for these clouds).

    ``method`` "growth" runs :func:`growth_icp` with ``growth`` (its Tukey scale adapts to the
    residuals, floored at a quarter voxel; its photometric term only at the last level); otherwise
    the robust kernel parameter is ``kernel_k_factor * max_distance`` of each level. ``dofs`` is
    as in :func:`icp_batch`.
    """
    if method not in MULTISCALE_METHODS:
        raise ValueError(f"unknown ICP method {method!r}; choose one of {MULTISCALE_METHODS}")
    if method == "growth" and growth is None:
        raise ValueError("method 'growth' needs a GrowthModel (sectors and stem radius)")
    start = time.perf_counter()
    T = np.asarray(init, dtype=np.float64)
    result = None
    total_iterations = 0
    for level, (src, tgt) in zip(levels, scaled or level_clouds(source, target, levels, device), strict=True):
        if method == "growth":
            # Texture is only informative at the finest scale (coarser voxels average it away and
            # their gradients, over many centimetres, pull the pose off).
            model = growth if level is levels[-1] else dataclasses.replace(growth, color_weight=0.0)
            result = growth_icp(src, tgt, T, level.max_distance, model, level.criteria, level.voxel / 4.0, device,
                                dofs)
        else:
            use = method if (src.colors is not None and tgt.intensity is not None) else "point_to_plane"
            result = icp(src, tgt, T, level.max_distance, method=use, kernel=kernel,
                         kernel_k=kernel_k_factor * level.max_distance,
                         criteria=level.criteria, device=device, dofs=dofs)
        T = result.T_target_source
        total_iterations += result.iterations
    result.seconds = time.perf_counter() - start
    result.iterations = total_iterations
    return result


def kiss_icp(source: Cloud, target: Cloud, init: np.ndarray, max_distance: float, voxel: float,
             max_iteration: int = 500, convergence: float = 1e-4) -> RegistrationResult:
    """KISS-ICP's point-to-point registration (voxel hash map, Geman-McClure kernel) for comparison.

    The kernel scale is max_distance / 3 as KISS-ICP's adaptive threshold uses. Fitness and RMSE
    are evaluated like Open3D's at max_distance on the device-independent numpy clouds.
    """
    from kiss_icp.mapping import VoxelHashMap
    from kiss_icp.registration import Registration

    from growsplat.register.knn import nearest_distance

    start = time.perf_counter()
    voxel_map = VoxelHashMap(voxel_size=voxel, max_distance=1e30, max_points_per_voxel=20)
    voxel_map.add_points(np.asarray(target.points, dtype=np.float64))
    registration = Registration(max_num_iterations=max_iteration, convergence_criterion=convergence)
    T = registration.align_points_to_map(np.asarray(source.points, dtype=np.float64), voxel_map,
                                         np.asarray(init, dtype=np.float64), max_distance, max_distance / 3.0)
    seconds = time.perf_counter() - start
    moved = source.transformed(T).points
    d = nearest_distance(target.points, moved)
    inl = d < max_distance
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else 0.0
    return RegistrationResult(np.asarray(T), float(inl.mean()), rmse, seconds)
