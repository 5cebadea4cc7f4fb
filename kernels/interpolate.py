"""The plant between two captures in Warp: Gaussians carried part of the way along a growth field.

A growth field (growsplat.deform) moves a point p of the older capture to D(T p), T rigid and D the
embedded deformation of kernels.deform with nodes g_j [m], rotations R_j, translations t_j [m] and
log-scales l_j. Substituting T p = R_T p + c_T gives the same field as an embedded deformation
acting on p itself, with the same skin weights (they depend on distances only):

    g'_j = R_T^T (g_j - c_T),   R'_j = R_j R_T,   t'_j = g_j + t_j - g'_j,   l'_j = l_j,
    D(T p) = sum_a w_a (exp(l_a) R'_a (p - g'_a) + g'_a + t'_a).

At the time fraction tau (0 on the older day, 1 on the newer) each node holds R'_j^tau (the
rotation's angle scaled by tau about its axis: slerp from the identity), tau t'_j and tau l_j, and a
Gaussian at p with rotation q and log-scales s moves to

    p(tau) = sum_a w_a (exp(tau l_a) R'_a^tau (p - g'_a) + g'_a + tau t'_a)
    q(tau) = Q^tau q,   Q = the unit mean of the skin nodes' quaternions sum_a w_a q'_a
    s(tau) = s + tau sum_a w_a l_a                                           (log-scales, per axis)

so tau = 0 leaves every Gaussian exactly as it was and tau = 1 puts its mean where the field puts
the point. A newer Gaussian goes back the same way: each node's map undone (R'^-1, exp(-l), -t')
and redone to tau, so it is exactly in place at tau = 1. Quaternions are w x y z in storage
(growsplat.splats), x y z w inside Warp.

Appearance: an older Gaussian with a partner on the newer day blends its SH coefficients and its
opacity linearly towards the partner's, a = clamp(tau, 0, 1); one without fades out (opacity
(1 - a) alpha); a newer Gaussian that is no older one's partner (a new organ, or tissue the older
day covered with fewer Gaussians) fades in (opacity a alpha). A Gaussian whose opacity factor is 0
is flagged as dropped, so tau = 0 gives exactly the older splats.
Every Gaussian reads its own tau from a table of time fractions (``slot_tau[slot[i]]``): one slot
for a linear time law, one per leaf for its own growth curve.
"""

from __future__ import annotations

from growsplat.warp_runtime import init

wp = init()


@wp.func
def quat_power(q: wp.quatd, tau: wp.float64) -> wp.quatd:
    """q^tau for a unit quaternion with w >= 0: the same axis, tau times the angle."""
    v = wp.vec3d(q[0], q[1], q[2])
    s = wp.length(v)
    if s == wp.float64(0.0):
        return wp.quatd(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
    half = tau * wp.atan2(s, q[3])
    axis = v / s
    return wp.quatd(axis[0] * wp.sin(half), axis[1] * wp.sin(half), axis[2] * wp.sin(half), wp.cos(half))


@wp.func
def logit_of(opacity: wp.float64) -> wp.float64:
    """log(o / (1 - o)) of an opacity in (0, 1)."""
    return wp.log(opacity) - wp.log(wp.float64(1.0) - opacity)


@wp.func
def sigmoid(x: wp.float64) -> wp.float64:
    return wp.float64(1.0) / (wp.float64(1.0) + wp.exp(-x))


@wp.kernel
def source_nodes_kernel(
    node_pos: wp.array(dtype=wp.vec3d),
    rotations: wp.array(dtype=wp.mat33d),
    translations: wp.array(dtype=wp.vec3d),
    T_rotation: wp.mat33d,
    T_shift: wp.vec3d,
    out_pos: wp.array(dtype=wp.vec3d),
    out_quat: wp.array(dtype=wp.quatd),
    out_translation: wp.array(dtype=wp.vec3d),
):
    """The field's nodes re-expressed on the older capture's own points (module doc).

    Inputs: nodes g_j [m, newer frame], R_j, t_j [m]; T = (R_T, c_T) the rigid older -> newer.
    Outputs: g'_j [m, older frame], R'_j = R_j R_T as a unit quaternion with w >= 0 (the short way
    round, so that its powers slerp from the identity), t'_j = g_j + t_j - g'_j [m].
    """
    j = wp.tid()
    g = node_pos[j]
    g_src = wp.transpose(T_rotation) @ (g - T_shift)
    q = wp.quat_from_matrix(rotations[j] @ T_rotation)
    if q[3] < wp.float64(0.0):
        q = wp.quatd(-q[0], -q[1], -q[2], -q[3])
    out_pos[j] = g_src
    out_quat[j] = wp.normalize(q)
    out_translation[j] = g + translations[j] - g_src


@wp.kernel
def move_kernel(
    means: wp.array(dtype=wp.vec3d),
    quats_wxyz: wp.array(dtype=wp.vec4d),
    log_scales: wp.array(dtype=wp.vec3d),
    slot: wp.array(dtype=wp.int32),
    slot_tau: wp.array(dtype=wp.float64),
    start: wp.float64,
    skin_nodes: wp.array2d(dtype=wp.int32),
    skin_weights: wp.array2d(dtype=wp.float64),
    node_pos: wp.array(dtype=wp.vec3d),
    node_quat: wp.array(dtype=wp.quatd),
    node_translation: wp.array(dtype=wp.vec3d),
    node_log_scale: wp.array(dtype=wp.float64),
    out_means: wp.array(dtype=wp.vec3d),
    out_quats_wxyz: wp.array(dtype=wp.vec4d),
    out_log_scales: wp.array(dtype=wp.vec3d),
):
    """Gaussians that sit where the field has carried their tissue at fraction ``start`` (0: the
    older capture's, 1: the newer's), each taken to its own fraction tau = slot_tau[slot[i]]:

        p(tau) = sum_a w_a (exp(d l_a) R'_a^d (p - g'_a - start t'_a) + g'_a + tau t'_a),  d = tau - start
        q(tau) = Q^d q,   s(tau) = s + d sum_a w_a l_a

    (module doc; for start = 1 each node's map is undone and redone to tau, so a newer Gaussian goes
    back along the field: the skin must then be bound to the moved nodes g'_j + t'_j).

    Inputs: means [m], unnormalised quaternions (w x y z), log-scales [log m], the Gaussians' skin
    (K nodes and weights), the nodes of source_nodes_kernel and their log-scales. Outputs: p(tau)
    [m], Q^d q (w x y z, q's norm kept), s(tau) [log m].
    """
    i = wp.tid()
    tau = slot_tau[slot[i]]
    d = tau - start
    p = means[i]
    moved = wp.vec3d()
    blend = wp.quatd(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    first = node_quat[skin_nodes[i, 0]]
    growth = wp.float64(0.0)
    for a in range(4):
        j = skin_nodes[i, a]
        w = skin_weights[i, a]
        q = node_quat[j]
        l = node_log_scale[j]
        t = node_translation[j]
        R = wp.quat_to_matrix(quat_power(q, d))
        moved += w * (wp.exp(d * l) * (R @ (p - node_pos[j] - start * t)) + node_pos[j] + tau * t)
        # q and -q are one rotation: the mean takes each on the side of the first node's.
        side = wp.float64(1.0)
        if wp.dot(q, first) < wp.float64(0.0):
            side = wp.float64(-1.0)
        blend += (w * side) * q
        growth += w * l
    local = quat_power(wp.normalize(blend), d)
    g = quats_wxyz[i]
    turned = local * wp.quatd(g[1], g[2], g[3], g[0])
    out_means[i] = moved
    out_quats_wxyz[i] = wp.vec4d(turned[3], turned[0], turned[1], turned[2])
    out_log_scales[i] = log_scales[i] + d * wp.vec3d(growth, growth, growth)


@wp.kernel
def blend_kernel(
    sh: wp.array2d(dtype=wp.float32),
    logits: wp.array(dtype=wp.float32),
    partner: wp.array(dtype=wp.int32),
    partner_sh: wp.array2d(dtype=wp.float32),
    partner_logits: wp.array(dtype=wp.float32),
    slot: wp.array(dtype=wp.int32),
    slot_tau: wp.array(dtype=wp.float64),
    out_sh: wp.array2d(dtype=wp.float32),
    out_logits: wp.array(dtype=wp.float32),
    out_keep: wp.array(dtype=wp.int32),
):
    """Appearance of each older Gaussian at a = clamp(slot_tau[slot[i]], 0, 1) (module doc).

    Inputs: SH coefficients (N, 3K) and logit opacities (N,) of the older Gaussians, each one's
    partner row on the newer day (-1: none) with the newer SH and logits. With a partner:
    sh = (1 - a) sh + a sh_partner, opacity = (1 - a) alpha + a alpha_partner; without: the SH
    kept, opacity (1 - a) alpha. Outputs: SH, logit opacities, keep = 0 where the opacity factor is 0.
    """
    i = wp.tid()
    a = wp.clamp(slot_tau[slot[i]], wp.float64(0.0), wp.float64(1.0))
    m = partner[i]
    x = wp.float64(logits[i])
    out_keep[i] = 1
    out_logits[i] = logits[i]
    for c in range(sh.shape[1]):
        out_sh[i, c] = sh[i, c]
    if a == wp.float64(0.0):
        return
    if m >= 0:
        af = wp.float32(a)
        for c in range(sh.shape[1]):
            out_sh[i, c] = (wp.float32(1.0) - af) * sh[i, c] + af * partner_sh[m, c]
        if a == wp.float64(1.0):
            out_logits[i] = partner_logits[m]
        else:
            opacity = (wp.float64(1.0) - a) * sigmoid(x) + a * sigmoid(wp.float64(partner_logits[m]))
            out_logits[i] = wp.float32(logit_of(opacity))
    elif a == wp.float64(1.0):
        out_keep[i] = 0
    else:
        out_logits[i] = wp.float32(logit_of((wp.float64(1.0) - a) * sigmoid(x)))


@wp.kernel
def fade_in_kernel(
    logits: wp.array(dtype=wp.float32),
    newcomer: wp.array(dtype=wp.int32),
    slot: wp.array(dtype=wp.int32),
    slot_tau: wp.array(dtype=wp.float64),
    out_logits: wp.array(dtype=wp.float32),
    out_keep: wp.array(dtype=wp.int32),
):
    """Newer Gaussians no older one took as partner (newcomer = 1) fade in: opacity a alpha with
    a = clamp(slot_tau[slot[i]], 0, 1). Outputs: logit opacities; keep = 1 for newcomers with a > 0."""
    i = wp.tid()
    a = wp.clamp(slot_tau[slot[i]], wp.float64(0.0), wp.float64(1.0))
    out_logits[i] = logits[i]
    out_keep[i] = 0
    if newcomer[i] == 1 and a > wp.float64(0.0):
        out_keep[i] = 1
        if a < wp.float64(1.0):
            out_logits[i] = wp.float32(logit_of(a * sigmoid(wp.float64(logits[i]))))
