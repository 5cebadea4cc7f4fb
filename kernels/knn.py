"""Nearest-neighbour queries on Warp's HashGrid: radius search and exact k-nearest (float64).

A HashGrid buckets points into cubic cells of width ``cell``; a query visits every cell overlapping
the query ball, so any radius works with any cell width (a cell near the radius is fastest).

k-nearest is exact: a query ball of radius r holding at least k points contains the k nearest, so
queries whose ball holds fewer are re-run with a doubled radius until every query is resolved or the
ball covers all points. Neighbours are ordered by (squared distance, index): equal distances come
out in increasing index order, which makes ties deterministic.

Speed on CUDA: for k <= MAX_REGISTER_K the running k-best list lives in registers (a kernel
specialised per k) and each row is written once; threads take the queries in the grid's cell
order, so a warp's threads visit the same cells and read the same candidates.

Arrays are Warp arrays of ``wp.vec3d`` on one device (CPU or CUDA); results stay on that device.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from growsplat.kernels.threads import over_chunks
from growsplat.warp_runtime import init

wp = init()

# A hash grid never needs more cells per axis than this: queries wrap around, which stays correct.
MAX_CELLS_PER_AXIS = 128

# Up to this k the k-best list stays in registers (3k 32-bit ones: a float64 takes two; sm_90 ptxas:
# 98 registers at k = 16, 174 at k = 32, no spills); larger k keep it in the output row
# (``knn_kernel``), slower but with no per-k kernel to compile.
MAX_REGISTER_K = 32

# Queries a CPU chunk takes at least (kernels/threads.py): fewer cost more in thread start than they save.
MIN_CHUNK = 2048

# Threads of the bounds reduction: each folds a strided slice, then one atomic per thread.
BOUNDS_THREADS = 4096


@wp.kernel
def knn_kernel(
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3d),
    queries: wp.array(dtype=wp.vec3d),
    active: wp.array(dtype=wp.int32),
    radius: wp.float64,
    k: wp.int32,
    out_index: wp.array2d(dtype=wp.int32),
    out_dist2: wp.array2d(dtype=wp.float64),
    out_in_ball: wp.array(dtype=wp.int32),
):
    """The k nearest of ``points`` to ``queries[active[t]]`` with squared distance < radius^2.

    Inputs: hash grid over ``points``; ``active`` lists the query rows to (re)compute.
    Outputs per query row q: ``out_index[q, :]`` and ``out_dist2[q, :]`` ascending in
    (d^2, index), padded with -1 / +inf; ``out_in_ball[q]`` = number of points with d^2 < r^2
    (when >= k the k found are the exact k nearest overall).
    """
    t = wp.tid()
    q = active[t]
    p = queries[q]
    r2 = radius * radius
    for j in range(k):
        out_index[q, j] = -1
        out_dist2[q, j] = wp.float64(1.0e300)
    n_in = int(0)
    query = wp.hash_grid_query(grid, p, radius)
    idx = int(0)
    while wp.hash_grid_query_next(query, idx):
        d = points[idx] - p
        d2 = wp.dot(d, d)
        if d2 < r2:
            n_in += 1
            # insertion into the sorted row; the last slot is the current k-th best
            last = k - 1
            if d2 < out_dist2[q, last] or (d2 == out_dist2[q, last] and idx < out_index[q, last]):
                j = last
                while j > 0 and (
                    out_dist2[q, j - 1] > d2 or (out_dist2[q, j - 1] == d2 and out_index[q, j - 1] > idx)
                ):
                    out_dist2[q, j] = out_dist2[q, j - 1]
                    out_index[q, j] = out_index[q, j - 1]
                    j -= 1
                out_dist2[q, j] = d2
                out_index[q, j] = idx
    out_in_ball[q] = n_in


@wp.func
def precedes(d2_a: wp.float64, index_a: wp.int32, d2_b: wp.float64, index_b: wp.int32):
    """Whether (d2_a, index_a) < (d2_b, index_b) in (squared distance, index) order, without branches."""
    return wp.where(d2_a == d2_b, index_a < index_b, d2_a < d2_b)


@functools.cache
def knn_register_kernel(k: int) -> "wp.Kernel":
    """:func:`knn_kernel` for one k (same inputs and outputs, less ``k``), the k-best list in registers.

    The list is a pair of length-k vectors sorted by (d^2, index). A candidate that beats the last
    entry goes in by one branch-free shift: every entry after it moves up one slot and it takes the
    freed one. The loops over the list are unrolled (``max_unroll``), so every vector index is a
    compile-time constant and the vectors stay in registers, not local memory; the row is written
    once at the end. Cached per k: each k is its own module, compiled on first use.
    """
    dist_vec = wp.types.vector(length=k, dtype=wp.float64)
    index_vec = wp.types.vector(length=k, dtype=wp.int32)
    last = k - 1

    @wp.kernel(name=f"knn_k{k}_kernel", module="unique", module_options={"max_unroll": k}, enable_backward=False)
    def kernel(
        grid: wp.uint64,
        points: wp.array(dtype=wp.vec3d),
        queries: wp.array(dtype=wp.vec3d),
        active: wp.array(dtype=wp.int32),
        radius: wp.float64,
        out_index: wp.array2d(dtype=wp.int32),
        out_dist2: wp.array2d(dtype=wp.float64),
        out_in_ball: wp.array(dtype=wp.int32),
    ):
        t = wp.tid()
        q = active[t]
        p = queries[q]
        r2 = radius * radius
        best_d = dist_vec(wp.float64(1.0e300))
        best_i = index_vec(-1)
        n_in = int(0)
        query = wp.hash_grid_query(grid, p, radius)
        idx = int(0)
        while wp.hash_grid_query_next(query, idx):
            d = points[idx] - p
            d2 = wp.dot(d, d)
            if d2 < r2:
                n_in += 1
                if precedes(d2, idx, best_d[last], best_i[last]):
                    # below: the candidate sorts before entry j; true at j = last, and once false it
                    # stays false for smaller j (the list is sorted), so those entries stay put
                    below = True
                    for j in range(last, 0, -1):
                        below_prev = precedes(d2, idx, best_d[j - 1], best_i[j - 1])
                        best_d[j] = wp.where(below, wp.where(below_prev, best_d[j - 1], d2), best_d[j])
                        best_i[j] = wp.where(below, wp.where(below_prev, best_i[j - 1], idx), best_i[j])
                        below = below_prev
                    best_d[0] = wp.where(below, d2, best_d[0])
                    best_i[0] = wp.where(below, idx, best_i[0])
        for j in range(k):
            out_index[q, j] = best_i[j]
            out_dist2[q, j] = best_d[j]
        out_in_ball[q] = n_in

    return kernel


@wp.kernel
def radius_count_kernel(
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3d),
    queries: wp.array(dtype=wp.vec3d),
    radius: wp.float64,
    out_count: wp.array(dtype=wp.int32),
):
    """Number of ``points`` with squared distance <= radius^2 from each query (first pass of a CSR fill)."""
    q = wp.tid()
    p = queries[q]
    r2 = radius * radius
    n = int(0)
    query = wp.hash_grid_query(grid, p, radius)
    idx = int(0)
    while wp.hash_grid_query_next(query, idx):
        d = points[idx] - p
        if wp.dot(d, d) <= r2:
            n += 1
    out_count[q] = n


@wp.kernel
def radius_fill_kernel(
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3d),
    queries: wp.array(dtype=wp.vec3d),
    radius: wp.float64,
    offsets: wp.array(dtype=wp.int32),
    out_index: wp.array(dtype=wp.int32),
    out_dist2: wp.array(dtype=wp.float64),
):
    """Indices and squared distances of the points with d^2 <= radius^2, written from ``offsets[q]`` (CSR)."""
    q = wp.tid()
    p = queries[q]
    r2 = radius * radius
    o = offsets[q]
    query = wp.hash_grid_query(grid, p, radius)
    idx = int(0)
    while wp.hash_grid_query_next(query, idx):
        d = points[idx] - p
        d2 = wp.dot(d, d)
        if d2 <= r2:
            out_index[o] = idx
            out_dist2[o] = d2
            o += 1


@wp.kernel
def grid_order_kernel(grid: wp.uint64, out_order: wp.array(dtype=wp.int32)):
    """The grid's points in cell order: ``out_order[t]`` = index of the t-th point once sorted by cell."""
    t = wp.tid()
    out_order[t] = wp.hash_grid_point_id(grid, t)


@wp.kernel
def unresolved_kernel(
    active: wp.array(dtype=wp.int32),
    in_ball: wp.array(dtype=wp.int32),
    need: wp.int32,
    out_flag: wp.array(dtype=wp.int32),
):
    """``out_flag[t]`` = 1 where query row ``active[t]`` has fewer than ``need`` points in its ball, else 0."""
    t = wp.tid()
    out_flag[t] = wp.where(in_ball[active[t]] < need, 1, 0)


@wp.kernel
def compact_kernel(
    active: wp.array(dtype=wp.int32),
    flag: wp.array(dtype=wp.int32),
    slot: wp.array(dtype=wp.int32),
    out_active: wp.array(dtype=wp.int32),
):
    """The flagged entries of ``active`` in their order: entry t goes to ``out_active[slot[t] - 1]``.

    ``slot`` is the inclusive prefix sum of ``flag``.
    """
    t = wp.tid()
    if flag[t] != 0:
        out_active[slot[t] - 1] = active[t]


@wp.kernel
def bounds_kernel(points: wp.array(dtype=wp.vec3d), stride: wp.int32, out_bounds: wp.array(dtype=wp.vec3d)):
    """Per-axis min / max of ``points`` into ``out_bounds[0]`` / ``out_bounds[1]`` (which start at +inf / -inf).

    Thread t (< stride <= number of points) folds points t, t + stride, ...; one atomic per thread
    and axis keeps contention low. Min and max are exact, so the bounds do not depend on the order.
    """
    t = wp.tid()
    lo = points[t]
    hi = points[t]
    for i in range(t + stride, points.shape[0], stride):
        lo = wp.min(lo, points[i])
        hi = wp.max(hi, points[i])
    wp.atomic_min(out_bounds, 0, lo)
    wp.atomic_max(out_bounds, 1, hi)


@dataclass
class PointGrid:
    """A HashGrid over ``points`` (vec3d array) with cell width ``cell`` [same unit as the points]."""

    points: "wp.array"
    grid: "wp.HashGrid"
    cell: float


def bounds_of(points: "wp.array") -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (lo, hi) of a vec3d array, reduced on its device (48 bytes read back)."""
    if len(points) == 0:
        return np.zeros(3), np.zeros(3)
    bounds = wp.array(np.array([[np.inf] * 3, [-np.inf] * 3]), dtype=wp.vec3d, device=points.device)
    threads = min(BOUNDS_THREADS, len(points))
    wp.launch(bounds_kernel, dim=threads, inputs=[points, threads], outputs=[bounds], device=points.device)
    lo, hi = bounds.numpy()
    return lo, hi


def build_grid(points: "wp.array", cell: float, extent: np.ndarray | None = None) -> PointGrid:
    """Bucket ``points`` into a HashGrid of cubic cells of width ``cell``.

    ``extent`` (3,) sizes the grid so that the cloud's box needs no wrap-around (capped per axis).
    """
    if cell <= 0 or not math.isfinite(cell):
        raise ValueError(f"hash grid cell width must be positive and finite, got {cell}")
    if extent is None:
        lo, hi = bounds_of(points)
        extent = hi - lo
    dims = [int(min(MAX_CELLS_PER_AXIS, max(1, math.ceil(e / cell) + 1))) for e in extent]
    grid = wp.HashGrid(*dims, device=points.device, dtype=wp.float64)
    grid.build(points, float(cell))
    return PointGrid(points, grid, float(cell))


def query_order(grid: PointGrid, queries: "wp.array") -> "wp.array":
    """All query rows (int32) in a grid's cell order, so that consecutive threads query nearby points.

    Queries that are the grid's own points take its order; other queries are bucketed into a grid
    of the same cell width first.
    """
    if queries is not grid.points:
        grid = build_grid(queries, grid.cell)
    order = wp.empty(len(queries), dtype=wp.int32, device=queries.device)
    wp.launch(grid_order_kernel, dim=len(queries), inputs=[grid.grid.id], outputs=[order], device=queries.device)
    return order


def unresolved(active: "wp.array", in_ball: "wp.array", need: int) -> "wp.array":
    """The rows of ``active`` whose ball holds fewer than ``need`` points, in order (compacted on the device)."""
    device = active.device
    n = len(active)
    flag = wp.empty(n, dtype=wp.int32, device=device)
    slot = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(unresolved_kernel, dim=n, inputs=[active, in_ball, need], outputs=[flag], device=device)
    wp.utils.array_scan(flag, slot, inclusive=True)
    count = int(slot[n - 1:].numpy()[0])
    rows = wp.empty(count, dtype=wp.int32, device=device)
    if count:
        wp.launch(compact_kernel, dim=n, inputs=[active, flag, slot], outputs=[rows], device=device)
    return rows


def knn_pass(grid: PointGrid, queries: "wp.array", active: "wp.array", radius: float, k: int, out_index: "wp.array",
             out_dist2: "wp.array", in_ball: "wp.array") -> None:
    """One k-nearest launch over the query rows ``active`` (see :func:`knn_kernel`)."""
    kernel, k_input = (knn_register_kernel(k), []) if k <= MAX_REGISTER_K else (knn_kernel, [k])

    def launch(lo: int, hi: int) -> None:
        wp.launch(kernel, dim=hi - lo, inputs=[grid.grid.id, grid.points, queries, active[lo:hi], radius, *k_input],
                  outputs=[out_index, out_dist2, in_ball], device=queries.device)

    over_chunks(len(active), queries.device.is_cuda, launch, MIN_CHUNK)


def knn(points: "wp.array", queries: "wp.array", k: int, radius: float | None = None):
    """Exact k nearest neighbours of each query among ``points``.

    ``radius`` given: the hybrid search (at most k neighbours with d^2 < radius^2, as Open3D's
    SearchHybrid). ``radius`` None: unbounded k-nearest, starting from a radius estimated from
    the point density and doubling it for the queries that have not yet found k neighbours.
    Returns (index (Q, k) int32, dist2 (Q, k) float64, in_ball (Q,) int32) Warp arrays; missing
    neighbours are -1 / 1e300. Passing the same array as ``points`` and ``queries`` saves a grid.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    device = queries.device
    nq = len(queries)
    out_index = wp.empty((nq, k), dtype=wp.int32, device=device)
    out_dist2 = wp.empty((nq, k), dtype=wp.float64, device=device)
    in_ball = wp.zeros(nq, dtype=wp.int32, device=device)
    if nq == 0:
        return out_index, out_dist2, in_ball
    if len(points) == 0:
        out_index.fill_(-1)
        out_dist2.fill_(1.0e300)
        return out_index, out_dist2, in_ball
    lo, hi = bounds_of(points)
    extent = hi - lo
    if radius is not None:
        grid = build_grid(points, radius, extent)
        knn_pass(grid, queries, query_order(grid, queries), float(radius), k, out_index, out_dist2, in_ball)
        return out_index, out_dist2, in_ball
    diag = float(np.linalg.norm(extent))
    qlo, qhi = (lo, hi) if queries is points else bounds_of(queries)
    reach = float(np.linalg.norm(np.maximum(qhi, hi) - np.minimum(qlo, lo)))
    # Surface-like clouds: N points over an area ~ diag^2 hold k points in a disc of this radius.
    r = max(diag, 1e-12) * math.sqrt(k / (math.pi * len(points))) * 1.5
    grid = build_grid(points, r, extent)
    active = query_order(grid, queries)
    while True:
        knn_pass(grid, queries, active, r, k, out_index, out_dist2, in_ball)
        if r > 2.0 * reach:
            return out_index, out_dist2, in_ball
        active = unresolved(active, in_ball, min(k, len(points)))
        if len(active) == 0:
            return out_index, out_dist2, in_ball
        r *= 2.0
        grid = build_grid(points, r, extent)


def radius_count(points: "wp.array", queries: "wp.array", radius: float, grid: PointGrid | None = None):
    """Number of points with d^2 <= radius^2 of each query: (Q + 1,) int32 Warp array, the last entry 0
    (room for the exclusive scan of :func:`radius_search`). ``grid``: a grid of ``points`` with
    cell ``radius``, built when not given."""
    device = queries.device
    nq = len(queries)
    counts = wp.zeros(nq + 1, dtype=wp.int32, device=device)
    if nq and len(points):
        grid = grid or build_grid(points, radius)
        over_chunks(nq, device.is_cuda, lambda lo, hi: wp.launch(
            radius_count_kernel, dim=hi - lo, inputs=[grid.grid.id, points, queries[lo:hi], float(radius)],
            outputs=[counts[lo:hi]], device=device), MIN_CHUNK)
    return counts


def radius_search(points: "wp.array", queries: "wp.array", radius: float):
    """All points with d^2 <= radius^2 of each query, in CSR form.

    Returns (offsets (Q + 1,) int32, index (M,) int32, dist2 (M,) float64) Warp arrays; the
    neighbours of query q are ``index[offsets[q]:offsets[q + 1]]`` (in no particular order).
    """
    device = queries.device
    nq = len(queries)
    grid = build_grid(points, radius) if nq and len(points) else None
    counts = radius_count(points, queries, radius, grid)
    offsets = wp.zeros(nq + 1, dtype=wp.int32, device=device)
    wp.utils.array_scan(counts, offsets, inclusive=False)
    total = int(offsets.numpy()[-1]) if nq else 0
    index = wp.empty(total, dtype=wp.int32, device=device)
    dist2 = wp.empty(total, dtype=wp.float64, device=device)
    if total:
        over_chunks(nq, device.is_cuda, lambda lo, hi: wp.launch(
            radius_fill_kernel, dim=hi - lo, inputs=[grid.grid.id, points, queries[lo:hi], float(radius),
                                                     offsets[lo:hi]],
            outputs=[index, dist2], device=device), MIN_CHUNK)
    return offsets, index, dist2


@wp.kernel
def pca_normals_kernel(
    points: wp.array(dtype=wp.vec3d),
    nbr_index: wp.array2d(dtype=wp.int32),
    nbr_count: wp.array(dtype=wp.int32),
    out_normals: wp.array(dtype=wp.vec3d),
):
    """Unit normal of each point: the eigenvector of least eigenvalue of its neighbourhood covariance.

    C = (1/m) sum_j (p_j - mean)(p_j - mean)^T over the m = min(count, K) neighbours in
    ``nbr_index`` (the point itself included, as Open3D's EstimateNormals); fewer than 3
    neighbours give (0, 0, 1). The eigenvector comes from svd3 (C is symmetric PSD, so its SVD
    is its eigen-decomposition); the sign is left to the caller's orientation rule.
    """
    i = wp.tid()
    m = wp.min(nbr_count[i], nbr_index.shape[1])
    if m < 3:
        out_normals[i] = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
        return
    mean = wp.vec3d()
    for j in range(m):
        mean += points[nbr_index[i, j]]
    mean = mean / wp.float64(m)
    C = wp.mat33d()
    for j in range(m):
        d = points[nbr_index[i, j]] - mean
        C += wp.outer(d, d)
    C = C / wp.float64(m)
    U = wp.mat33d()
    sigma = wp.vec3d()
    V = wp.mat33d()
    wp.svd3(C, U, sigma, V)
    best = int(0)
    if sigma[1] < sigma[best]:
        best = 1
    if sigma[2] < sigma[best]:
        best = 2
    n = wp.vec3d(U[0, best], U[1, best], U[2, best])
    length = wp.length(n)
    if length > wp.float64(0.0):
        out_normals[i] = n / length
    else:
        out_normals[i] = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))


def pca_normals(points: "wp.array", nbr_index: "wp.array", nbr_count: "wp.array") -> "wp.array":
    """PCA normals (vec3d) from a k-nearest neighbourhood (see :func:`pca_normals_kernel`)."""
    out = wp.empty(len(points), dtype=wp.vec3d, device=points.device)
    if len(points):
        wp.launch(pca_normals_kernel, dim=len(points), inputs=[points, nbr_index, nbr_count], outputs=[out],
                  device=points.device)
    return out
