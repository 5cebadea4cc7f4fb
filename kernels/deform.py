"""Embedded deformation in Warp: skinning, the deformed points and the Gauss-Newton normal equations.

An embedded deformation graph (Sumner, Schmid, Pauly 2007, "Embedded deformation for shape
manipulation") carries the non-rigid part of growth. Node j sits at g_j [m] and holds a rotation
R_j, a translation t_j [m] and a log-scale l_j (growth: the neighbourhood of a node may grow or
shrink isotropically). A point p bound to the nodes j_1..j_K with weights w_a (sum 1) moves to

    D(p) = sum_a w_a (exp(l_a) R_a (p - g_a) + g_a + t_a).

The solver's unknowns are 7 per node, x_j = (omega_j, dt_j, dl_j): R_j <- exp([omega_j]x) R_j,
t_j <- t_j + dt_j, l_j <- l_j + dl_j. With v_a = exp(l_a) R_a (p - g_a), a residual r = e . D(p) - c
along a unit direction e has the Jacobian blocks

    dr/d omega_a = w_a (v_a x e),   dr/d t_a = w_a e,   dr/d l_a = w_a (e . v_a).

Normal equations are accumulated into a dense (7J, 7J) matrix, upper triangle only (the host
mirrors it), with atomic adds: the graph has a few hundred nodes, so the matrix stays small while
the points it sums over are many.
"""

from __future__ import annotations

from growsplat.warp_runtime import init

wp = init()

K_NODES = wp.constant(4)
NODE_PARAMS = wp.constant(7)
ROW = 28  # K_NODES * NODE_PARAMS

vec28d = wp.types.vector(length=ROW, dtype=wp.float64)
vecKi = wp.types.vector(length=K_NODES, dtype=wp.int32)
vecKd = wp.types.vector(length=K_NODES, dtype=wp.float64)


@wp.kernel
def skin_kernel(
    points: wp.array(dtype=wp.vec3d),
    owner: wp.array(dtype=wp.int32),
    node_pos: wp.array(dtype=wp.vec3d),
    node_offsets: wp.array(dtype=wp.int32),
    node_neighbours: wp.array(dtype=wp.int32),
    sigma: wp.float64,
    out_nodes: wp.array2d(dtype=wp.int32),
    out_weights: wp.array2d(dtype=wp.float64),
):
    """Bind each point to its K_NODES nearest nodes among its owner node and the owner's graph
    neighbours (so a point never follows a node on another organ that merely lies close by).

    Inputs: points (N,) [m], owner (N,) the nearest node of each point, nodes (J,) [m] with their
    CSR graph, sigma [m] the node spacing. Outputs (N, K): node indices and weights
    w_a = exp(-|p - g_a|^2 / (2 sigma^2)) / sum_b exp(...); unused slots hold the owner with weight 0.
    """
    i = wp.tid()
    p = points[i]
    o = owner[i]
    best = vecKi(o)
    best_d2 = vecKd(wp.float64(1.0e300))
    count = int(0)
    for e in range(node_offsets[o] - 1, node_offsets[o + 1]):
        j = o
        if e >= node_offsets[o]:
            j = node_neighbours[e]
        d2 = wp.length_sq(p - node_pos[j])
        # Insertion into the ascending list of the K best so far.
        if count < K_NODES or d2 < best_d2[K_NODES - 1]:
            slot = wp.min(count, K_NODES - 1)
            best[slot] = j
            best_d2[slot] = d2
            while slot > 0 and best_d2[slot] < best_d2[slot - 1]:
                tmp_j = best[slot - 1]
                tmp_d = best_d2[slot - 1]
                best[slot - 1] = best[slot]
                best_d2[slot - 1] = best_d2[slot]
                best[slot] = tmp_j
                best_d2[slot] = tmp_d
                slot -= 1
            count = wp.min(count + 1, K_NODES)
    total = wp.float64(0.0)
    weights = vecKd()
    # Weights relative to the nearest node, so that a far query still gets a normalisable sum.
    for a in range(K_NODES):
        if a < count:
            weights[a] = wp.exp(-(best_d2[a] - best_d2[0]) / (wp.float64(2.0) * sigma * sigma))
            total += weights[a]
    for a in range(K_NODES):
        out_nodes[i, a] = best[a]
        out_weights[i, a] = weights[a] / total


@wp.func
def node_offset(p: wp.vec3d, g: wp.vec3d, R: wp.mat33d, log_scale: wp.float64) -> wp.vec3d:
    """v = exp(l) R (p - g): the point's offset from its node, turned and grown by the node."""
    return wp.exp(log_scale) * (R @ (p - g))


@wp.kernel
def deform_kernel(
    points: wp.array(dtype=wp.vec3d),
    skin_nodes: wp.array2d(dtype=wp.int32),
    skin_weights: wp.array2d(dtype=wp.float64),
    node_pos: wp.array(dtype=wp.vec3d),
    rotations: wp.array(dtype=wp.mat33d),
    translations: wp.array(dtype=wp.vec3d),
    log_scales: wp.array(dtype=wp.float64),
    out: wp.array(dtype=wp.vec3d),
):
    """out[i] = D(points[i]) = sum_a w_a (exp(l_a) R_a (p - g_a) + g_a + t_a) [m] (module doc)."""
    i = wp.tid()
    p = points[i]
    moved = wp.vec3d()
    for a in range(K_NODES):
        j = skin_nodes[i, a]
        w = skin_weights[i, a]
        moved += w * (node_offset(p, node_pos[j], rotations[j], log_scales[j]) + node_pos[j] + translations[j])
    out[i] = moved


@wp.kernel
def match_kernel(
    grid: wp.uint64,
    target: wp.array(dtype=wp.vec3d),
    target_colors: wp.array(dtype=wp.vec3d),
    queries: wp.array(dtype=wp.vec3d),
    query_colors: wp.array(dtype=wp.vec3d),
    radius: wp.float64,
    color_scale: wp.float64,
    out_index: wp.array(dtype=wp.int32),
):
    """For each query, the target point within ``radius`` [m] of least cost
    |p - q|^2 + color_scale^2 |c_p - c_q|^2 (colours in 0..1, color_scale [m]; 0 = nearest point),
    ties to the lower index; -1 when none is within the radius."""
    i = wp.tid()
    p = queries[i]
    c = query_colors[i]
    best = int(-1)
    best_cost = wp.float64(1.0e300)
    r2 = radius * radius
    idx = int(0)
    query = wp.hash_grid_query(grid, p, radius)
    while wp.hash_grid_query_next(query, idx):
        d2 = wp.length_sq(p - target[idx])
        if d2 < r2:
            cost = d2 + color_scale * color_scale * wp.length_sq(c - target_colors[idx])
            if cost < best_cost or (cost == best_cost and idx < best):
                best_cost = cost
                best = idx
    out_index[i] = best


@wp.func
def add_row(
    JTJ: wp.array2d(dtype=wp.float64),
    JTr: wp.array(dtype=wp.float64),
    J: vec28d,
    nodes: vecKi,
    r: wp.float64,
    w: wp.float64,
):
    """JTJ += w J J^T (upper triangle in the global numbering 7 node + parameter), JTr += w J r."""
    for a in range(ROW):
        if J[a] != wp.float64(0.0):
            ga = NODE_PARAMS * nodes[a // NODE_PARAMS] + a % NODE_PARAMS
            wp.atomic_add(JTr, ga, w * J[a] * r)
            for b in range(ROW):
                if J[b] != wp.float64(0.0):
                    gb = NODE_PARAMS * nodes[b // NODE_PARAMS] + b % NODE_PARAMS
                    if gb >= ga:
                        wp.atomic_add(JTJ, ga, gb, w * J[a] * J[b])


@wp.func
def point_row(
    rest: wp.vec3d,
    nodes: vecKi,
    weights: vecKd,
    node_pos: wp.array(dtype=wp.vec3d),
    rotations: wp.array(dtype=wp.mat33d),
    log_scales: wp.array(dtype=wp.float64),
    e: wp.vec3d,
) -> vec28d:
    """Jacobian of e . D(rest) over the point's K nodes (module doc)."""
    J = vec28d()
    for a in range(K_NODES):
        w = weights[a]
        if w > wp.float64(0.0):
            j = nodes[a]
            v = node_offset(rest, node_pos[j], rotations[j], log_scales[j])
            c = wp.cross(v, e)
            base = NODE_PARAMS * a
            J[base + 0] = w * c[0]
            J[base + 1] = w * c[1]
            J[base + 2] = w * c[2]
            J[base + 3] = w * e[0]
            J[base + 4] = w * e[1]
            J[base + 5] = w * e[2]
            J[base + 6] = w * wp.dot(e, v)
    return J


@wp.kernel
def data_terms_kernel(
    rest: wp.array(dtype=wp.vec3d),
    moved: wp.array(dtype=wp.vec3d),
    skin_nodes: wp.array2d(dtype=wp.int32),
    skin_weights: wp.array2d(dtype=wp.float64),
    node_pos: wp.array(dtype=wp.vec3d),
    rotations: wp.array(dtype=wp.mat33d),
    log_scales: wp.array(dtype=wp.float64),
    pair_source: wp.array(dtype=wp.int32),
    pair_target: wp.array(dtype=wp.int32),
    target: wp.array(dtype=wp.vec3d),
    target_normals: wp.array(dtype=wp.vec3d),
    plane_weight: wp.float64,
    point_weight: wp.float64,
    robust_scale: wp.float64,
    JTJ: wp.array2d(dtype=wp.float64),
    JTr: wp.array(dtype=wp.float64),
):
    """Normal equations of the data term over correspondence pairs (source row i, target row j):

        plane_weight rho(|d|) (n_j . d)^2 + point_weight rho(|d|) |d|^2,   d = D(p_i) - q_j [m],

    with the Geman-McClure IRLS weight rho(s) = (1 + (s / robust_scale)^2)^-2 of the pair's
    distance. ``rest`` are the points D acts on, ``moved`` = D(rest) at the current state.
    """
    m = wp.tid()
    i = pair_source[m]
    j = pair_target[m]
    d = moved[i] - target[j]
    s = wp.length(d) / robust_scale
    rho = wp.float64(1.0) / ((wp.float64(1.0) + s * s) * (wp.float64(1.0) + s * s))
    nodes = vecKi()
    weights = vecKd()
    for a in range(K_NODES):
        nodes[a] = skin_nodes[i, a]
        weights[a] = skin_weights[i, a]
    n = target_normals[j]
    J = point_row(rest[i], nodes, weights, node_pos, rotations, log_scales, n)
    add_row(JTJ, JTr, J, nodes, wp.dot(n, d), plane_weight * rho)
    if point_weight > wp.float64(0.0):
        for axis in range(3):
            e = wp.vec3d()
            e[axis] = wp.float64(1.0)
            J = point_row(rest[i], nodes, weights, node_pos, rotations, log_scales, e)
            add_row(JTJ, JTr, J, nodes, d[axis], point_weight * rho)


@wp.kernel
def edge_terms_kernel(
    edge_from: wp.array(dtype=wp.int32),
    edge_to: wp.array(dtype=wp.int32),
    node_pos: wp.array(dtype=wp.vec3d),
    rotations: wp.array(dtype=wp.mat33d),
    translations: wp.array(dtype=wp.vec3d),
    log_scales: wp.array(dtype=wp.float64),
    rigidity: wp.float64,
    scale_smoothness: wp.float64,
    JTJ: wp.array2d(dtype=wp.float64),
    JTr: wp.array(dtype=wp.float64),
):
    """Normal equations of the graph regulariser over directed edges j -> k:

        rigidity |exp(l_j) R_j (g_k - g_j) + g_j + t_j - (g_k + t_k)|^2 [m^2]
        + scale_smoothness (l_j - l_k)^2 [m^2 per unit log-scale, weighted like the first]

    (Sumner et al.'s E_reg with a node's isotropic growth allowed for free; neighbours' growth
    rates kept alike by the second term.)
    """
    e_id = wp.tid()
    j = edge_from[e_id]
    k = edge_to[e_id]
    v = node_offset(node_pos[k], node_pos[j], rotations[j], log_scales[j])
    res = v + node_pos[j] + translations[j] - node_pos[k] - translations[k]
    nodes = vecKi(j, k, k, k)
    for axis in range(3):
        e = wp.vec3d()
        e[axis] = wp.float64(1.0)
        J = vec28d()
        c = wp.cross(v, e)
        J[0] = c[0]
        J[1] = c[1]
        J[2] = c[2]
        J[3] = e[0]
        J[4] = e[1]
        J[5] = e[2]
        J[6] = wp.dot(e, v)
        J[NODE_PARAMS + 3] = -e[0]
        J[NODE_PARAMS + 4] = -e[1]
        J[NODE_PARAMS + 5] = -e[2]
        add_row(JTJ, JTr, J, nodes, res[axis], rigidity)
    J = vec28d()
    J[6] = wp.float64(1.0)
    J[NODE_PARAMS + 6] = wp.float64(-1.0)
    add_row(JTJ, JTr, J, nodes, log_scales[j] - log_scales[k], scale_smoothness)


@wp.kernel
def node_terms_kernel(
    translations: wp.array(dtype=wp.vec3d),
    log_scales: wp.array(dtype=wp.float64),
    scale_prior: wp.float64,
    bound: wp.float64,
    bound_weight: wp.float64,
    JTJ: wp.array2d(dtype=wp.float64),
    JTr: wp.array(dtype=wp.float64),
):
    """Per-node priors: scale_prior l_j^2 (growth is rarely more than a few tens of percent a day)
    and the growth bound bound_weight (|t_j| - bound)^2 where |t_j| > bound [m] (d^T d <= beta
    with bound = sqrt(beta), as a penalty that is zero inside the bound)."""
    j = wp.tid()
    nodes = vecKi(j, j, j, j)
    J = vec28d()
    J[6] = wp.float64(1.0)
    add_row(JTJ, JTr, J, nodes, log_scales[j], scale_prior)
    t = translations[j]
    length = wp.length(t)
    if length > bound:
        J = vec28d()
        J[3] = t[0] / length
        J[4] = t[1] / length
        J[5] = t[2] / length
        add_row(JTJ, JTr, J, nodes, length - bound, bound_weight)
