"""ICP in Warp: correspondences, robust weights and the 6x6 normal equations, reduced on the device.

One launch evaluates a batch of H poses of the source against one target: for every source point
p (moved by the pose T_h) it finds the nearest target point q with |Tp - q|^2 < d_max^2 (Open3D's
SearchHybrid with max_nn = 1), and accumulates, per pose,

    geometric residual  r_G = sqrt(lambda) * (Tp - q) . n_q,
                        J_G = sqrt(lambda) * [Tp x n_q, n_q]                 (point-to-plane)
    photometric residual (Park, Zhou, Koltun 2017, "Colored Point Cloud Registration Revisited",
    eqs. 7-10, in Open3D's linearisation): with p' = Tp - ((Tp - q) . n_q) n_q the projection of
    Tp on q's tangent plane and d_q the target's intensity gradient in that plane,
                        r_C = sqrt(1 - lambda) * (I_p - (I_q + d_q . (p' - q))),
                        J_C = sqrt(1 - lambda) * [Tp x g, g],  g = -(I - n_q n_q^T) d_q

into JTJ = sum w J J^T (21 upper-triangular entries), JTr = sum w J r, the correspondence count
and sum |Tp - q|^2, where w = rho'(r)/r is the robust kernel's IRLS weight. lambda = 1 gives plain
point-to-plane ICP. The 6-vector (alpha, beta, gamma, tx, ty, tz) of the update solves
JTJ x = -JTr on the host (6x6).

Sums are reduced per thread block with tiles on CUDA (one tile per block, a block never spans two
poses; on the CPU a block is one thread and its terms go straight in) and added atomically into the
output rows, so the host reads back only H x 29 doubles.
"""

from __future__ import annotations

import functools

import numpy as np

from growsplat.kernels.threads import over_chunks
from growsplat.warp_runtime import init

wp = init()

# Layout of one reduced row: JTJ upper triangle (21), JTr (6), correspondence count, sum of d^2.
N_TERMS = wp.constant(29)
JTR_OFFSET = wp.constant(21)
COUNT_SLOT = wp.constant(27)
ERROR2_SLOT = wp.constant(28)
CUDA_BLOCK = 128
# Fewer (pose, point) queries than this a chunk cost more in thread start than they save.
MIN_CHUNK_QUERIES = 4096

vec6d = wp.types.vector(length=6, dtype=wp.float64)
vec29d = wp.types.vector(length=N_TERMS, dtype=wp.float64)

# Robust kernels (Open3D's RobustKernel names); the parameter k is in residual units.
ROBUST_KERNELS = {"l2": 0, "huber": 1, "tukey": 2, "cauchy": 3, "gm": 4}


@wp.func
def robust_weight(r: wp.float64, kind: wp.int32, k: wp.float64) -> wp.float64:
    """IRLS weight w(r) = rho'(r) / r: L2 1; Huber k / max(k, |r|); Tukey (1 - min(1, |r|/k)^2)^2;
    Cauchy 1 / (1 + (r/k)^2); Geman-McClure k / (k + r^2)^2 (Open3D RobustKernel.cpp)."""
    a = wp.abs(r)
    if kind == 1:
        return k / wp.max(k, a)
    if kind == 2:
        e = wp.min(wp.float64(1.0), a / k)
        return (wp.float64(1.0) - e * e) * (wp.float64(1.0) - e * e)
    if kind == 3:
        return wp.float64(1.0) / (wp.float64(1.0) + (r / k) * (r / k))
    if kind == 4:
        return k / ((k + r * r) * (k + r * r))
    return wp.float64(1.0)


@wp.func
def add_normal_terms(acc: vec29d, J: vec6d, r: wp.float64, w: wp.float64) -> vec29d:
    """acc + (upper triangle of w J J^T, w J r)."""
    out = acc
    s = int(0)
    for a in range(6):
        for b in range(a, 6):
            out[s] = out[s] + w * J[a] * J[b]
            s += 1
    for a in range(6):
        out[JTR_OFFSET + a] = out[JTR_OFFSET + a] + w * J[a] * r
    return out


@wp.func
def nearest_target(grid: wp.uint64, wide_grid: wp.uint64, target: wp.array(dtype=wp.vec3d), p: wp.vec3d,
                   near_distance: wp.float64, max_distance: wp.float64) -> int:
    """Index of the target point nearest to p with d^2 < max_distance^2 (ties: lowest index), or -1.

    Searched within ``near_distance`` on ``grid`` (cells that wide) first, exact when one is found
    there (every closer point was visited), and within ``max_distance`` on ``wide_grid`` (cells
    that wide) only for the rest: a query visits the few cells its radius overlaps either way."""
    best = int(-1)
    best_d2 = near_distance * near_distance
    idx = int(0)
    query = wp.hash_grid_query(grid, p, near_distance)
    while wp.hash_grid_query_next(query, idx):
        d2 = wp.length_sq(p - target[idx])
        if d2 < best_d2 or (d2 == best_d2 and best >= 0 and idx < best):
            best_d2 = d2
            best = idx
    if best < 0 and near_distance < max_distance:
        best_d2 = max_distance * max_distance
        wide = wp.hash_grid_query(wide_grid, p, max_distance)
        while wp.hash_grid_query_next(wide, idx):
            d2 = wp.length_sq(p - target[idx])
            if d2 < best_d2 or (d2 == best_d2 and best >= 0 and idx < best):
                best_d2 = d2
                best = idx
    return best


@functools.cache
def icp_terms_kernel(tiled: bool) -> "wp.Kernel":
    """The kernel of :func:`icp_terms`, its block's sums reduced with tiles (``tiled``, for CUDA
    blocks of CUDA_BLOCK threads) or each thread's terms added atomically (the CPU's blocks of one
    thread, the same sums: the CPU's tile arena is one per module, so tiled launches could not run
    side by side on the cores)."""

    @wp.kernel(name=f"icp_terms_{'tiled' if tiled else 'atomic'}_kernel", module="unique", enable_backward=False)
    def kernel(
        grid: wp.uint64,
        wide_grid: wp.uint64,
        source: wp.array(dtype=wp.vec3d),
        target: wp.array(dtype=wp.vec3d),
        target_normals: wp.array(dtype=wp.vec3d),
        source_intensity: wp.array(dtype=wp.float64),
        target_intensity: wp.array(dtype=wp.float64),
        target_gradient: wp.array(dtype=wp.vec3d),
        poses: wp.array(dtype=wp.mat44d),
        source_order: wp.array(dtype=wp.int32),
        n_source: wp.int32,
        n_padded: wp.int32,
        near_distance: wp.float64,
        max_distance: wp.float64,
        lambda_geometric: wp.float64,
        kernel_kind: wp.int32,
        kernel_k: wp.float64,
        out: wp.array(dtype=wp.float64),
    ):
        """Per-pose normal equations of point-to-plane (lambda = 1) or coloured ICP (module doc).

        The nearest target point is searched within ``near_distance`` first (exact when one is found
        there: every closer point was visited) and within ``max_distance`` only for the rest
        (:func:`nearest_target`), so most queries visit few points.

        Inputs: hash grids over ``target`` with cells ``near_distance`` (``grid``) and ``max_distance``
        (``wide_grid``) wide; poses (H,) mapping source into the target frame; intensity
        and gradient arrays may be empty when lambda = 1; ``source_order`` (N,) a permutation of the
        source rows, best in cell order (a warp's threads then visit the same target cells). Thread t
        handles pose t // n_padded and the source row source_order[t % n_padded] (padding threads
        contribute zero). Output: ``out`` (H * 29,)
        accumulated (zero it before the launch).
        """
        t = wp.tid()
        h = t // n_padded
        slot = t - h * n_padded
        acc = vec29d()
        if slot < n_source:
            i = source_order[slot]
            T = poses[h]
            s = source[i]
            p = wp.vec3d(
                T[0, 0] * s[0] + T[0, 1] * s[1] + T[0, 2] * s[2] + T[0, 3],
                T[1, 0] * s[0] + T[1, 1] * s[1] + T[1, 2] * s[2] + T[1, 3],
                T[2, 0] * s[0] + T[2, 1] * s[1] + T[2, 2] * s[2] + T[2, 3],
            )
            best = nearest_target(grid, wide_grid, target, p, near_distance, max_distance)
            best_d2 = wp.float64(0.0)
            if best >= 0:
                best_d2 = wp.length_sq(p - target[best])
            if best >= 0:
                q = target[best]
                n = target_normals[best]
                acc[COUNT_SLOT] = wp.float64(1.0)
                acc[ERROR2_SLOT] = best_d2
                sg = wp.sqrt(lambda_geometric)
                c = wp.cross(p, n)
                Jg = vec6d(sg * c[0], sg * c[1], sg * c[2], sg * n[0], sg * n[1], sg * n[2])
                rg = sg * wp.dot(p - q, n)
                acc = add_normal_terms(acc, Jg, rg, robust_weight(rg, kernel_kind, kernel_k))
                if lambda_geometric < wp.float64(1.0):
                    sc = wp.sqrt(wp.float64(1.0) - lambda_geometric)
                    grad = target_gradient[best]
                    p_proj = p - wp.dot(p - q, n) * n
                    predicted = wp.dot(grad, p_proj - q) + target_intensity[best]
                    g = -(grad - wp.dot(grad, n) * n)
                    gc = wp.cross(p, g)
                    Jc = vec6d(sc * gc[0], sc * gc[1], sc * gc[2], sc * g[0], sc * g[1], sc * g[2])
                    rc = sc * (source_intensity[i] - predicted)
                    acc = add_normal_terms(acc, Jc, rc, robust_weight(rc, kernel_kind, kernel_k))
        if wp.static(tiled):
            tile = wp.tile(acc)
            total = wp.tile_sum(tile, axis=1)
            wp.tile_atomic_add(out, total, offset=h * N_TERMS)
        else:
            for j in range(N_TERMS):
                wp.atomic_add(out, h * N_TERMS + j, acc[j])

    return kernel


@wp.kernel
def color_gradient_kernel(
    points: wp.array(dtype=wp.vec3d),
    normals: wp.array(dtype=wp.vec3d),
    intensity: wp.array(dtype=wp.float64),
    nbr_index: wp.array2d(dtype=wp.int32),
    nbr_count: wp.array(dtype=wp.int32),
    out_gradient: wp.array(dtype=wp.vec3d),
):
    """Intensity gradient d_p in each point's tangent plane (Park et al. 2017, eq. 10; Open3D's form).

    With the m = min(count, K) nearest neighbours (the first being the point itself) and m >= 4:
    least squares over the rows a_j = proj(p_j) - p, b_j = I_j - I_p (j = 1..m-1, proj onto the
    tangent plane of p) plus the row (m - 1) n_p with b = 0 that keeps d_p in the plane:
    (sum a_j a_j^T + (m - 1)^2 n n^T) d = sum a_j b_j. Otherwise (or if singular) d = 0.
    """
    i = wp.tid()
    m = wp.min(nbr_count[i], nbr_index.shape[1])
    out_gradient[i] = wp.vec3d()
    if m < 4:
        return
    p = points[i]
    n = normals[i]
    A = wp.mat33d()
    b = wp.vec3d()
    for j in range(1, m):
        idx = nbr_index[i, j]
        v = points[idx]
        a = (v - wp.dot(v - p, n) * n) - p
        A += wp.outer(a, a)
        b += a * (intensity[idx] - intensity[i])
    c = wp.float64(m - 1)
    A += wp.outer(c * n, c * n)
    det = wp.determinant(A)
    scale = A[0, 0] + A[1, 1] + A[2, 2]
    if wp.abs(det) > wp.float64(1.0e-30) * scale * scale * scale:
        out_gradient[i] = wp.inverse(A) * b


# Layout of one sector row of the growth-tolerant objective: global-global JTJ upper triangle (21),
# global-sector block (6 x 4, row-major), sector-sector upper triangle (10), JTr global (6), JTr
# sector (4), correspondence count, sum of d^2.
SECTOR_DOFS = wp.constant(4)
GROWTH_ROW = wp.constant(67)
GS_OFFSET = wp.constant(21)
SS_OFFSET = wp.constant(45)
JTRG_OFFSET = wp.constant(55)
JTRS_OFFSET = wp.constant(61)
GROWTH_COUNT = wp.constant(65)
GROWTH_ERROR2 = wp.constant(66)

vec4d = wp.types.vector(length=4, dtype=wp.float64)


@wp.func
def sector_of(p: wp.vec3d, n_sectors: wp.int32, rho_min: wp.float64, phase: wp.float64) -> wp.int32:
    """Azimuth sector of p about the z axis (0..n_sectors-1; sector s starts at azimuth -pi + (s +
    phase) 2 pi / n_sectors, ``phase`` in [0, 1)), or n_sectors within rho_min of the axis."""
    rho = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    if rho < rho_min:
        return n_sectors
    a = (wp.atan2(p[1], p[0]) + wp.float64(wp.pi)) / wp.float64(2.0 * wp.pi) * wp.float64(n_sectors) - phase
    if a < wp.float64(0.0):
        a += wp.float64(n_sectors)
    s = wp.int32(wp.floor(a))
    return wp.clamp(s, 0, n_sectors - 1)


@wp.func
def sector_jacobian(v: wp.vec3d, p: wp.vec3d, rho: wp.float64, zz: wp.float64) -> vec4d:
    """v . dp/d(a, b, c, d) of a sector similarity at p (see :func:`growth_terms_kernel`)."""
    v_rho = (v[0] * p[0] + v[1] * p[1]) / rho
    return vec4d(v_rho * rho + v[2] * zz, v[2] * rho - v_rho * zz, v_rho, v[2])


@wp.func
def add_growth_terms(out: wp.array(dtype=wp.float64), base: int, Jg: vec6d, Js: vec4d, in_sector: bool,
                     r: wp.float64, w: wp.float64):
    """Accumulate w [Jg, Js]^T [Jg, Js] and w [Jg, Js]^T r into one sector row (layout GROWTH_ROW)."""
    k = int(0)
    for a in range(6):
        for b in range(a, 6):
            wp.atomic_add(out, base + k, w * Jg[a] * Jg[b])
            k += 1
        wp.atomic_add(out, base + JTRG_OFFSET + a, w * Jg[a] * r)
    if in_sector:
        for a in range(6):
            for b in range(4):
                wp.atomic_add(out, base + GS_OFFSET + a * 4 + b, w * Jg[a] * Js[b])
        k = int(0)
        for a in range(4):
            for b in range(a, 4):
                wp.atomic_add(out, base + SS_OFFSET + k, w * Js[a] * Js[b])
                k += 1
            wp.atomic_add(out, base + JTRS_OFFSET + a, w * Js[a] * r)


@wp.kernel
def growth_terms_kernel(
    grid: wp.uint64,
    wide_grid: wp.uint64,
    source: wp.array(dtype=wp.vec3d),
    target: wp.array(dtype=wp.vec3d),
    target_normals: wp.array(dtype=wp.vec3d),
    source_intensity: wp.array(dtype=wp.float64),
    target_intensity: wp.array(dtype=wp.float64),
    target_gradient: wp.array(dtype=wp.vec3d),
    sector_z0: wp.array(dtype=wp.float64),
    n_sectors: wp.int32,
    sector_phase: wp.float64,
    rho_min: wp.float64,
    near_distance: wp.float64,
    max_distance: wp.float64,
    kernel_kind: wp.int32,
    kernel_k: wp.float64,
    color_weight: wp.float64,
    color_k: wp.float64,
    out: wp.array(dtype=wp.float64),
    out_residual: wp.array(dtype=wp.float64),
    out_color_residual: wp.array(dtype=wp.float64),
    out_sector: wp.array(dtype=wp.int32),
):
    """Normal equations of point-to-plane (optionally coloured) ICP with a growth nuisance per azimuth sector.

    Frame: the target plant's stem on the z axis. Source points ``p`` are already in the target
    frame. Besides the global update x_G = (alpha, beta, gamma, t) (module doc, r = (p - q) . n,
    J_G = [p x n, n]) every point at rho = |p_xy| >= rho_min moves in its own vertical half-plane
    (rho, z) by a similarity of its sector s (``n_sectors`` azimuth bins about z, the first starting
    ``sector_phase`` bins past azimuth -pi):
        d rho = a rho - b (z - z0_s) + c,   d z = b rho + a (z - z0_s) + d,
    so J_S = [n_rho rho + n_z (z - z0_s), n_z rho - n_rho (z - z0_s), n_rho, n_z] with n_rho the
    normal's radial component. A leaf grows, unbends and droops inside the vertical plane through
    the stem (its azimuth stays: phyllotaxis), which this nuisance absorbs; the rigid motion keeps
    what in-plane growth cannot mimic (yaw, tilt about each leaf's own axis, horizontal shift).

    With ``color_weight`` > 0 each correspondence adds the photometric residual of coloured ICP
    (Park, Zhou, Koltun 2017, eqs. 7-10, as in :func:`icp_terms_kernel`), r_C = I_p - (I_q +
    d_q . (p' - q)), with the same chain rule through the sector similarity (J with g = -(I - n n^T)
    d_q in place of n). The texture pins what point-to-plane leaves sliding along the leaf (yaw
    mostly). Each term is weighted by its robust weight over its kernel parameter squared
    (geometric: ``kernel_k`` [cloud units], photometric: ``color_k`` [intensity]), times
    ``color_weight`` for the photometric one, so the two residuals count in their own noise units.

    Outputs: ``out`` ((n_sectors + 1) * 67,) accumulated per sector row (layout GROWTH_ROW; the
    last row holds the points near the axis, with no sector terms), zero it first;
    ``out_residual`` (N,) the point-to-plane residual r, or 1e300 without a correspondence;
    ``out_color_residual`` (N,) r_C (1e300 without a correspondence or without colours; may be
    empty when ``color_weight`` is 0); ``out_sector`` (N,) each point's sector (n_sectors: near the axis).
    """
    i = wp.tid()
    p = source[i]
    s = sector_of(p, n_sectors, rho_min, sector_phase)
    out_sector[i] = s
    use_color = color_weight > wp.float64(0.0)
    if use_color:
        out_color_residual[i] = wp.float64(1.0e300)
    best = nearest_target(grid, wide_grid, target, p, near_distance, max_distance)
    if best < 0:
        out_residual[i] = wp.float64(1.0e300)
        return
    q = target[best]
    best_d2 = wp.length_sq(p - q)
    n = target_normals[best]
    r = wp.dot(p - q, n)
    out_residual[i] = r
    base = s * GROWTH_ROW
    wp.atomic_add(out, base + GROWTH_COUNT, wp.float64(1.0))
    wp.atomic_add(out, base + GROWTH_ERROR2, best_d2)
    in_sector = s < n_sectors
    rho = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    zz = wp.float64(0.0)
    if in_sector:
        zz = p[2] - sector_z0[s]
    c = wp.cross(p, n)
    Jg = vec6d(c[0], c[1], c[2], n[0], n[1], n[2])
    Js = vec4d()
    if in_sector:
        Js = sector_jacobian(n, p, rho, zz)
    w = robust_weight(r, kernel_kind, kernel_k) / (kernel_k * kernel_k)
    add_growth_terms(out, base, Jg, Js, in_sector, r, w)
    if use_color:
        grad = target_gradient[best]
        p_proj = p - wp.dot(p - q, n) * n
        rc = source_intensity[i] - (target_intensity[best] + wp.dot(grad, p_proj - q))
        out_color_residual[i] = rc
        g = -(grad - wp.dot(grad, n) * n)
        gc = wp.cross(p, g)
        Jc = vec6d(gc[0], gc[1], gc[2], g[0], g[1], g[2])
        Jcs = vec4d()
        if in_sector:
            Jcs = sector_jacobian(g, p, rho, zz)
        wc = color_weight * robust_weight(rc, kernel_kind, color_k) / (color_k * color_k)
        add_growth_terms(out, base, Jc, Jcs, in_sector, rc, wc)


def icp_terms(
    grid_id: int,
    wide_grid_id: int,
    near_distance: float,
    source: "wp.array",
    target: "wp.array",
    target_normals: "wp.array",
    poses: np.ndarray,
    max_distance: float,
    lambda_geometric: float = 1.0,
    kernel: str = "l2",
    kernel_k: float = 1.0,
    source_intensity: "wp.array | None" = None,
    target_intensity: "wp.array | None" = None,
    target_gradient: "wp.array | None" = None,
    *,
    source_order: "wp.array",
) -> np.ndarray:
    """Reduced normal-equation rows (H, 29) float64 for poses (H, 4, 4); see :func:`icp_terms_kernel`.

    ``grid_id``, ``wide_grid_id``: hash grids over ``target`` with cells ``near_distance`` and
    ``max_distance`` wide (:func:`nearest_target`); ``source_order``:
    the order the source rows are visited in (int32, a permutation; :func:`knn.query_order`)."""
    device = source.device
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    n_poses = len(poses)
    block = CUDA_BLOCK if device.is_cuda else 1
    n = len(source)
    n_padded = max(block, -(-n // block) * block)
    empty_f = wp.empty(0, dtype=wp.float64, device=device)
    empty_v = wp.empty(0, dtype=wp.vec3d, device=device)
    if lambda_geometric < 1.0 and (source_intensity is None or target_intensity is None or target_gradient is None):
        raise ValueError("coloured ICP (lambda_geometric < 1) needs source/target intensities and target gradients")
    out = wp.zeros(n_poses * N_TERMS, dtype=wp.float64, device=device)
    pose_array = wp.array(poses, dtype=wp.mat44d, device=device)

    def launch(lo: int, hi: int) -> None:
        wp.launch(
            icp_terms_kernel(device.is_cuda),
            dim=(hi - lo) * n_padded,
            inputs=[
                grid_id, wide_grid_id, source, target, target_normals,
                source_intensity if source_intensity is not None else empty_f,
                target_intensity if target_intensity is not None else empty_f,
                target_gradient if target_gradient is not None else empty_v,
                pose_array[lo:hi], source_order,
                n, n_padded, float(min(near_distance, max_distance)), float(max_distance), float(lambda_geometric),
                ROBUST_KERNELS[kernel], float(kernel_k),
            ],
            outputs=[out[lo * N_TERMS:hi * N_TERMS]],
            block_dim=block,
            device=device,
        )

    # Each pose's row is summed by its own threads, so poses split across the CPU's cores.
    over_chunks(n_poses, device.is_cuda, launch, min_chunk=max(1, MIN_CHUNK_QUERIES // max(n, 1)))
    return out.numpy().reshape(n_poses, N_TERMS)


def color_gradients(points, normals, intensity, nbr_index, nbr_count) -> "wp.array":
    """Tangent-plane intensity gradients (vec3d) of every point (see :func:`color_gradient_kernel`)."""
    out = wp.empty(len(points), dtype=wp.vec3d, device=points.device)
    if len(points):
        wp.launch(color_gradient_kernel, dim=len(points), inputs=[points, normals, intensity, nbr_index, nbr_count],
                  outputs=[out], device=points.device)
    return out


def symmetric(upper: np.ndarray, n: int) -> np.ndarray:
    """(K, n, n) symmetric matrices from their upper triangles (K, n (n + 1) / 2), row by row."""
    iu = np.triu_indices(n)
    M = np.zeros((len(upper), n, n))
    M[:, iu[0], iu[1]] = upper
    return M + np.triu(M, 1).transpose(0, 2, 1)


def unpack_normal_equations(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(JTJ (H, 6, 6), JTr (H, 6), correspondence counts (H,) int, sums of squared distances (H,))
    from reduced rows (H, 29)."""
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, N_TERMS)
    JTJ = symmetric(rows[:, :JTR_OFFSET], 6)
    counts = np.rint(rows[:, COUNT_SLOT]).astype(int)
    return JTJ, rows[:, JTR_OFFSET:COUNT_SLOT].copy(), counts, rows[:, ERROR2_SLOT].copy()


def growth_terms(grid_id: int, wide_grid_id: int, near_distance: float, source: "wp.array", target: "wp.array",
                 target_normals: "wp.array", sector_z0: np.ndarray, rho_min: float, max_distance: float,
                 kernel: str = "l2", kernel_k: float = 1.0, source_intensity: "wp.array | None" = None,
                 target_intensity: "wp.array | None" = None, target_gradient: "wp.array | None" = None,
                 color_weight: float = 0.0, color_k: float = 1.0, sector_phase: float = 0.0,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Per-sector rows ((S + 1, 67) float64), per-point geometric residuals (N,), photometric
    residuals (N,) or None when ``color_weight`` is 0, and sectors (N,) of :func:`growth_terms_kernel`."""
    device = source.device
    n_sectors = len(sector_z0)
    use_color = color_weight > 0.0
    if use_color and (source_intensity is None or target_intensity is None or target_gradient is None):
        raise ValueError("the photometric growth term (color_weight > 0) needs source/target intensities and "
                         "target gradients")
    empty_f = wp.empty(0, dtype=wp.float64, device=device)
    empty_v = wp.empty(0, dtype=wp.vec3d, device=device)
    out = wp.zeros((n_sectors + 1) * int(GROWTH_ROW), dtype=wp.float64, device=device)
    residual = wp.empty(len(source), dtype=wp.float64, device=device)
    color_residual = wp.empty(len(source) if use_color else 0, dtype=wp.float64, device=device)
    sector = wp.empty(len(source), dtype=wp.int32, device=device)
    if len(source):
        wp.launch(
            growth_terms_kernel,
            dim=len(source),
            inputs=[grid_id, wide_grid_id, source, target, target_normals,
                    source_intensity if use_color else empty_f, target_intensity if use_color else empty_f,
                    target_gradient if use_color else empty_v,
                    wp.array(np.asarray(sector_z0, dtype=np.float64), dtype=wp.float64, device=device),
                    n_sectors, float(sector_phase), float(rho_min), float(min(near_distance, max_distance)),
                    float(max_distance),
                    ROBUST_KERNELS[kernel], float(kernel_k), float(color_weight), float(color_k)],
            outputs=[out, residual, color_residual, sector],
            device=device,
        )
    return (out.numpy().reshape(n_sectors + 1, int(GROWTH_ROW)), residual.numpy(),
            color_residual.numpy() if use_color else None, sector.numpy())


def growth_normal_equations(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, float]:
    """The full system (A, b) over x = (x_G (6), x_S0 (4), ..., x_S(S-1) (4)) with A x = -b, plus the
    correspondence count and sum of squared distances, from the rows of :func:`growth_terms`."""
    n_sectors = len(rows) - 1
    m = int(SECTOR_DOFS)
    size = 6 + m * n_sectors
    A = np.zeros((size, size))
    b = np.zeros(size)
    # The global 6 x 6 block and JTr: every row's share (each sector's, then the stem's), in row order.
    A[:6, :6] = symmetric(rows[:, :int(GS_OFFSET)], 6).sum(axis=0)
    b[:6] = rows[:, int(JTRG_OFFSET):int(JTRG_OFFSET) + 6].sum(axis=0)
    sectors = rows[:n_sectors]
    GS = sectors[:, int(GS_OFFSET):int(SS_OFFSET)].reshape(n_sectors, 6, m)
    A[:6, 6:] = GS.transpose(1, 0, 2).reshape(6, m * n_sectors)
    A[6:, :6] = A[:6, 6:].T
    S = symmetric(sectors[:, int(SS_OFFSET):int(JTRG_OFFSET)], m)
    for s in range(n_sectors):
        o = 6 + m * s
        A[o:o + m, o:o + m] = S[s]
    b[6:] = sectors[:, int(JTRS_OFFSET):int(GROWTH_COUNT)].reshape(-1)
    return A, b, int(round(rows[:, int(GROWTH_COUNT)].sum())), float(rows[:, int(GROWTH_ERROR2)].sum())
