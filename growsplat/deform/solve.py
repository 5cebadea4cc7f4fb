"""Solving for growth: the embedded deformation graph that carries the older plant onto the newer.

Given the rigid registration T (SOURCE = older capture -> TARGET = newer), the graph's nodes are
sampled on the rigidly moved older plant and its edges join nodes whose surface patches touch
(geodesic neighbours, so leaves that merely pass close do not drag each other). The energy

    E = sum_pairs rho (w_plane (n_q . d)^2 + w_point |d|^2)             d = D(p) - q
      + rigidity sum_edges |exp(l_j) R_j (g_k - g_j) + g_j + t_j - (g_k + t_k)|^2
      + scale_smoothness sum_edges (l_j - l_k)^2 + scale_prior sum_j l_j^2
      + bound_weight sum_j max(0, |t_j| - sqrt(beta))^2

is minimised by Gauss-Newton (Levenberg-Marquardt damping) with correspondences both ways: every
older point to its best newer partner and every newer point to its best older one (a leaf that grew
must stretch to the newer leaf's tip, not only lie on its base), each chosen within a radius by
position and colour (the leaf's texture moves with its material). The rigidity anneals from stiff to
supple and the radius shrinks (Amberg et al. 2007's stiffness schedule for non-rigid ICP), so the
large motion is found while the graph is still nearly rigid. The sums of each term are normalised by
their counts, so the weights do not depend on how many points or nodes there are.

beta bounds the non-rigid displacement d^T d of every point: sqrt(beta) = growth_per_day x plant
size x days between the captures; the solve penalises nodes beyond it and the result fails its
checks when a point still moves further.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from growsplat.cloud import Cloud
from growsplat.deform.field import DeformationField, NodeGraph, NodeState, bind, deform
from growsplat.geometry import rotvec_to_rotmat
from growsplat.kernels import deform as deform_kernels
from growsplat.kernels import knn as knn_kernels
from growsplat.organs import STEM
from growsplat.register.coarse import coarse_size
from growsplat.register.knn import (
    as_points,
    estimate_normals,
    isolated,
    knn,
    nearest_distance,
    remove_outliers,
    voxel_downsample,
)
from growsplat.register.pair import downsampled
from growsplat.traits.graph import neighbour_graph
from growsplat.warp_runtime import init, warp_device

wp = init()


# The wide first stages find the coarse motion; every this-many-th point of each cloud per node
# spacing of match radius serves them (the matching's cost grows with the points inside a radius).
MATCH_STRIDE_PER_RADIUS = 1.0 / 2.5


class DeformationError(ValueError):
    """Inputs the growth solve cannot work on (empty, no overlap); the message says which and why."""


@dataclass(frozen=True)
class DeformConfig:
    """Settings of the growth solve. Lengths are fractions of the plant size (the 1..99 % extent
    diagonal of the newer cloud) or multiples of the node spacing, as named.

    ``stages``: (rigidity, match radius [node spacings], Gauss-Newton iterations) from stiff to
    supple. ``color_weight``: node spacings of distance one unit of colour difference (0..1 RGB)
    is worth when picking a partner. ``growth_per_day``: sqrt(beta) per plant size and day.
    ``fitness_distance``: a moved older point has a partner when a newer point is this close
    [node spacings]; ``min_fitness``: the least fraction of older points with one.
    ``on_plant_distance``: the displacement statistics and the beta check count the older points
    within this many node spacings of a node (isolated points and outliers, which the field only
    extrapolates to, are left out).

    The defaults were chosen on generator seeds 3-5 and shared/'s real maize and held on seeds
    6-8 (BENCHMARKS.md, "Non-rigid growth"). growth_per_day: the generator's fastest tissue moves
    up to 0.1 plant sizes a day and real maize 0.06, so 0.25 leaves a margin of 2.5.
    """

    node_spacing: float = 1.0 / 20.0
    max_nodes: int = 400
    max_points: int = 6_000
    growth_per_day: float = 0.25
    stages: tuple[tuple[float, float, int], ...] = (
        (10.0, 8.0, 5), (2.0, 5.0, 5), (0.5, 3.0, 5), (0.1, 1.5, 5), (0.02, 1.0, 5))
    plane_weight: float = 1.0
    point_weight: float = 0.2
    color_weight: float = 20.0
    scale_prior: float = 1.0e-4
    scale_smoothness: float = 1.0e-4
    bound_weight: float = 100.0
    damping: float = 1.0e-3
    fitness_distance: float = 0.5
    min_fitness: float = 0.3
    on_plant_distance: float = 2.0


@dataclass
class GrowthResult:
    """The field and how well it fits: fitness and inlier_rmse [m] of the moved older points
    against the newer cloud (rigid only and with growth), displacement statistics [m] of the
    non-rigid part over the older points, and whether the checks passed (``reason`` if not)."""

    field: DeformationField
    fitness: float
    inlier_rmse: float
    rigid_fitness: float
    rigid_rmse: float
    max_displacement_m: float
    mean_displacement_m: float
    seconds: float
    ok: bool = True
    reason: str = ""

    def to_json(self) -> dict:
        return {
            "transform": np.asarray(self.field.T, dtype=float).tolist(),
            "beta": float(self.field.beta),
            "max_displacement_m": float(self.max_displacement_m),
            "mean_displacement_m": float(self.mean_displacement_m),
            "fitness": float(self.fitness),
            "inlier_rmse": float(self.inlier_rmse),
            "rigid_fitness": float(self.rigid_fitness),
            "rigid_inlier_rmse": float(self.rigid_rmse),
            "nodes": len(self.field.graph),
            "seconds": float(self.seconds),
            "ok": bool(self.ok),
            "reason": self.reason,
        }


def sample_nodes(points: np.ndarray, spacing: float, max_nodes: int, device: str = "cpu") -> tuple[np.ndarray, float]:
    """Graph nodes on the cloud: one per occupied voxel of edge ``spacing`` [m] (grown until at most
    ``max_nodes``), snapped to the cloud point nearest the voxel's mean so that nodes lie on the
    surface. Returns (node rows into ``points``, the spacing used)."""
    while True:
        means = voxel_downsample(Cloud(points), spacing).points
        if len(means) <= max_nodes:
            break
        spacing *= 1.2
    rows = np.unique(knn(points, 1, means, device=device)[0][:, 0])
    return rows, spacing


def node_graph(points: np.ndarray, node_rows: np.ndarray, spacing: float, organ: np.ndarray | None = None,
               device: str = "cpu") -> tuple[NodeGraph, np.ndarray]:
    """Nodes joined when the surface patches they own touch: an edge of the points' neighbour graph
    (traits.graph.neighbour_graph) between points owned by two nodes joins those nodes. With
    ``organ`` (per point ids of growsplat.organs), nodes of two different leaves are never joined.
    Returns the graph and each point's owner node."""
    nodes = points[node_rows]
    owner = knn(nodes, 1, points, device=device)[0][:, 0].astype(np.int64)
    source, target = neighbour_graph(points, 8, 2.0, 2.0 * spacing, device).edges()
    a, b = owner[source], owner[target]
    keep = a != b
    if organ is not None:
        node_organ = organ[node_rows]
        oa, ob = node_organ[a], node_organ[b]
        keep &= (oa == ob) | (oa <= STEM) | (ob <= STEM)
    key = np.unique(a[keep] * len(nodes) + b[keep])
    a, b = key // len(nodes), key % len(nodes)
    offsets = np.zeros(len(nodes) + 1, dtype=np.int32)
    np.cumsum(np.bincount(a, minlength=len(nodes)), out=offsets[1:])
    return NodeGraph(nodes, offsets, b.astype(np.int32), float(spacing)), owner


def _matches(grid_points: "wp.array", grid_colors: "wp.array", queries: "wp.array", query_colors: "wp.array",
             radius: float, color_scale: float, device: str) -> np.ndarray:
    """kernels.deform.match_kernel: each query's best partner among grid_points within ``radius``."""
    out = wp.empty(len(queries), dtype=wp.int32, device=warp_device(device))
    grid = knn_kernels.build_grid(grid_points, radius)
    wp.launch(deform_kernels.match_kernel, dim=len(queries),
              inputs=[grid.grid.id, grid_points, grid_colors, queries, query_colors, radius, color_scale],
              outputs=[out], device=warp_device(device))
    return out.numpy()


def _colors(cloud: Cloud, device: str) -> "wp.array":
    colors = np.zeros((len(cloud), 3)) if cloud.colors is None else cloud.colors
    return as_points(colors, device)


def _step(A: np.ndarray, b: np.ndarray, damping: float, device: str) -> np.ndarray:
    """Solve (A + damping (diag A + mean diag)) x = -b for the upper-triangular accumulated A."""
    dev = torch.device(device)
    A = torch.from_numpy(A).to(dev)
    A = A + A.T - torch.diag(torch.diagonal(A))
    diag = torch.diagonal(A)
    A = A + torch.diag(damping * (diag + diag.mean() + 1e-12))
    L, info = torch.linalg.cholesky_ex(A)
    rhs = -torch.from_numpy(b).to(dev)[:, None]
    x = torch.cholesky_solve(rhs, L) if int(info) == 0 else torch.linalg.lstsq(A, rhs).solution
    return x[:, 0].cpu().numpy()


def _updated(state: NodeState, x: np.ndarray) -> NodeState:
    x = x.reshape(-1, deform_kernels.NODE_PARAMS)
    rotations = np.stack([rotvec_to_rotmat(w) @ R for w, R in zip(x[:, :3], state.rotations)])
    return NodeState(rotations, state.translations + x[:, 3:6], state.log_scales + x[:, 6])


def _fit(moved: np.ndarray, target: Cloud, distance: float, device: str) -> tuple[float, float]:
    """Fraction of ``moved`` points with a target point within ``distance`` and their RMS distance."""
    d = nearest_distance(target.points, moved, device)
    inliers = d <= distance
    rmse = float(np.sqrt(np.mean(d[inliers] ** 2))) if inliers.any() else 0.0
    return float(inliers.mean()), rmse


def solve_growth(source: Cloud, target: Cloud, T: np.ndarray, days: float = 1.0,
                 config: DeformConfig = DeformConfig(), source_organ: np.ndarray | None = None,
                 device: str = "cpu", beta: float | None = None) -> GrowthResult:
    """The deformation field from ``source`` (older capture) to ``target`` (newer) after the rigid
    ``T`` (SOURCE -> TARGET, 4x4), ``days`` [d] apart (module doc). ``source_organ`` (per source
    point, growsplat.organs ids) keeps graph edges within organs; ``beta`` [m^2] replaces the
    bound from ``config.growth_per_day``. Clouds in metres (any unit works if beta is given)."""
    start = time.perf_counter()
    if len(source) < 50 or len(target) < 50:
        raise DeformationError(f"growth solve: the older cloud has {len(source)} points and the newer "
                               f"{len(target)}; each needs at least 50")
    size = coarse_size(target)
    bound = math.sqrt(beta) if beta is not None else config.growth_per_day * size * max(days, 1e-3)
    moved_source = source.transformed(T)
    keep = np.flatnonzero(~isolated(moved_source.points, device=device))
    if len(keep) > config.max_points:
        keep = np.sort(np.random.default_rng(0).choice(keep, config.max_points, replace=False))
    src = moved_source.select(keep)
    organ = None if source_organ is None else np.asarray(source_organ)[keep]
    tgt = downsampled(remove_outliers(target, device=device), config.max_points)
    tgt = Cloud(tgt.points, tgt.colors, estimate_normals(tgt.points, 16, device=device))

    spacing = config.node_spacing * size
    rows, spacing = sample_nodes(src.points, spacing, config.max_nodes, device)
    graph, _ = node_graph(src.points, rows, spacing, organ, device)
    skin = bind(graph, src.points, device)
    state = NodeState.identity(len(graph))

    rigid_fitness, rigid_rmse = _fit(src.points, tgt, config.fitness_distance * spacing, device)
    if rigid_fitness < 0.05:
        raise DeformationError(
            f"growth solve: after the rigid alignment only {rigid_fitness:.1%} of the older points lie near "
            "the newer cloud; the clouds do not overlap (check the registration or the files)")

    wd = warp_device(device)
    rest = as_points(src.points, device)
    tgt_points = as_points(tgt.points, device)
    tgt_normals = as_points(tgt.normals, device)
    node_pos = as_points(graph.positions, device)
    edge_from, edge_to = (wp.array(e.astype(np.int32), dtype=wp.int32, device=wd) for e in graph.edges())
    n_params = deform_kernels.NODE_PARAMS * len(graph)
    use_color = src.colors is not None and tgt.colors is not None
    color_scale = config.color_weight * spacing if use_color else 0.0
    for rigidity, radius_factor, iterations in config.stages:
        radius = radius_factor * spacing
        stride = max(1, int(round(radius_factor * MATCH_STRIDE_PER_RADIUS)))
        src_rows, tgt_rows = np.arange(0, len(src), stride), np.arange(0, len(tgt), stride)
        some_src_colors = _colors(src.select(src_rows), device)
        some_tgt_points = as_points(tgt.points[tgt_rows], device)
        some_tgt_colors = _colors(tgt.select(tgt_rows), device)
        for _ in range(iterations):
            moved = deform(graph, state, skin, rest, device)
            some_moved = as_points(moved.numpy()[src_rows], device)
            forward = _matches(some_tgt_points, some_tgt_colors, some_moved, some_src_colors, radius, color_scale,
                               device)
            backward = _matches(some_moved, some_src_colors, some_tgt_points, some_tgt_colors, radius, color_scale,
                                device)
            fwd_rows, bwd_rows = np.flatnonzero(forward >= 0), np.flatnonzero(backward >= 0)
            pair_source = np.concatenate([src_rows[fwd_rows], src_rows[backward[bwd_rows]]]).astype(np.int32)
            pair_target = np.concatenate([tgt_rows[forward[fwd_rows]], tgt_rows[bwd_rows]]).astype(np.int32)
            if len(pair_source) == 0:
                break
            JTJ = wp.zeros((n_params, n_params), dtype=wp.float64, device=wd)
            JTr = wp.zeros(n_params, dtype=wp.float64, device=wd)
            rotations, translations, log_scales = state.on_device(device)
            per_pair = 1.0 / len(pair_source)
            wp.launch(deform_kernels.data_terms_kernel, dim=len(pair_source),
                      inputs=[rest, moved, skin.nodes, skin.weights, node_pos, rotations, log_scales,
                              wp.array(pair_source, dtype=wp.int32, device=wd),
                              wp.array(pair_target, dtype=wp.int32, device=wd), tgt_points, tgt_normals,
                              config.plane_weight * per_pair, config.point_weight * per_pair, radius],
                      outputs=[JTJ, JTr], device=wd)
            if len(edge_from):
                per_edge = 1.0 / len(edge_from)
                wp.launch(deform_kernels.edge_terms_kernel, dim=len(edge_from),
                          inputs=[edge_from, edge_to, node_pos, rotations, translations, log_scales,
                                  rigidity * per_edge, config.scale_smoothness * per_edge],
                          outputs=[JTJ, JTr], device=wd)
            per_node = 1.0 / len(graph)
            wp.launch(deform_kernels.node_terms_kernel, dim=len(graph),
                      inputs=[translations, log_scales, config.scale_prior * per_node, bound,
                              config.bound_weight * per_node],
                      outputs=[JTJ, JTr], device=wd)
            x = _step(JTJ.numpy(), JTr.numpy(), config.damping, "cpu" if wd == "cpu" else wd)
            state = _updated(state, x)

    field = DeformationField(np.asarray(T, dtype=np.float64), graph, state, bound**2)
    moved = deform(graph, state, skin, rest, device).numpy()
    fitness, rmse = _fit(moved, tgt, config.fitness_distance * spacing, device)
    on_plant = nearest_distance(graph.positions, moved_source.points, device) <= config.on_plant_distance * spacing
    displacement = np.linalg.norm(field.apply(source.points[on_plant], device) - moved_source.points[on_plant], axis=1)
    result = GrowthResult(field, fitness, rmse, rigid_fitness, rigid_rmse, float(displacement.max()),
                          float(displacement.mean()), time.perf_counter() - start)
    if fitness < config.min_fitness:
        result.ok, result.reason = False, (
            f"only {fitness:.1%} of the older points have a newer partner within "
            f"{config.fitness_distance * spacing:.4g} after the growth step (needs {config.min_fitness:.0%})")
    elif result.max_displacement_m > 1.05 * bound:
        result.ok, result.reason = False, (
            f"a point moves {result.max_displacement_m:.4g} beyond the rigid pose, more than the growth bound "
            f"sqrt(beta) = {bound:.4g}: beta is too small for the growth seen (raise it) or the rigid pose is wrong")
    return result
