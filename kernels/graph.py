"""Shortest paths and connected components on a neighbour graph (CSR), by Jacobi relaxation.

The graph is undirected and stored as CSR: the neighbours of node i are
``neighbours[offsets[i]:offsets[i + 1]]`` with edge lengths ``weights`` (same unit as the points).
Both solvers are fixed-point iterations that read one buffer and write the other, so the answer
does not depend on thread order (the same on CPU and CUDA): each sweep extends every shortest path
(or label flood) by one edge, and the host stops when a sweep changes nothing.
"""

from __future__ import annotations

import numpy as np

from growsplat.warp_runtime import init

wp = init()

# Sweeps between two reads of the "changed" flag: a read synchronises the device, a sweep is cheap.
SWEEPS_PER_CHECK = 16


@wp.kernel
def relax_distance_kernel(
    offsets: wp.array(dtype=wp.int32),
    neighbours: wp.array(dtype=wp.int32),
    weights: wp.array(dtype=wp.float64),
    dist_in: wp.array(dtype=wp.float64),
    dist_out: wp.array(dtype=wp.float64),
    changed: wp.array(dtype=wp.int32),
):
    """One Bellman-Ford sweep: dist_out[i] = min(dist_in[i], min_j dist_in[j] + w_ij) over i's edges.

    ``changed[0]`` is set to 1 when any node's distance dropped.
    """
    i = wp.tid()
    best = dist_in[i]
    for e in range(offsets[i], offsets[i + 1]):
        candidate = dist_in[neighbours[e]] + weights[e]
        if candidate < best:
            best = candidate
    dist_out[i] = best
    if best < dist_in[i]:
        changed[0] = 1


@wp.kernel
def flood_label_kernel(
    offsets: wp.array(dtype=wp.int32),
    neighbours: wp.array(dtype=wp.int32),
    group: wp.array(dtype=wp.int32),
    label_in: wp.array(dtype=wp.int32),
    label_out: wp.array(dtype=wp.int32),
    changed: wp.array(dtype=wp.int32),
):
    """One min-label sweep within groups: label_out[i] = min(label_in[i], label_in[j]) over the edges
    (i, j) with group[j] == group[i]; nodes of group < 0 keep their label.

    Started from label = own index, the fixed point labels each connected component of the
    subgraph of same-group edges by its smallest node index. ``changed[0]`` = 1 when any dropped.
    """
    i = wp.tid()
    g = group[i]
    best = label_in[i]
    if g >= 0:
        for e in range(offsets[i], offsets[i + 1]):
            j = neighbours[e]
            if group[j] == g and label_in[j] < best:
                best = label_in[j]
    label_out[i] = best
    if best < label_in[i]:
        changed[0] = 1


def _iterate(kernel, fixed_inputs: list, state: "wp.array", max_sweeps: int) -> "wp.array":
    """Run ``kernel`` (inputs ``fixed_inputs`` + [in, out, changed]) until a sweep changes nothing."""
    device = state.device
    other = wp.empty_like(state)
    changed = wp.zeros(1, dtype=wp.int32, device=device)
    sweeps = 0
    while sweeps < max_sweeps:
        changed.zero_()
        for _ in range(SWEEPS_PER_CHECK):
            wp.launch(kernel, dim=len(state), inputs=[*fixed_inputs, state], outputs=[other, changed], device=device)
            state, other = other, state
            sweeps += 1
        if not int(changed.numpy()[0]):
            break
    return state


def geodesic_distance(offsets: "wp.array", neighbours: "wp.array", weights: "wp.array", start: np.ndarray,
                      max_sweeps: int | None = None) -> "wp.array":
    """Graph shortest-path distance (float64, same unit as ``weights``) of every node: the least
    ``start[j]`` + path length from j over all nodes j (``start`` (N,): 0 at sources, 1e300 where a
    node starts unreached); nodes no path reaches stay at 1e300."""
    n = len(offsets) - 1
    state = wp.array(np.asarray(start, dtype=np.float64), dtype=wp.float64, device=offsets.device)
    return _iterate(relax_distance_kernel, [offsets, neighbours, weights], state, max_sweeps or n + SWEEPS_PER_CHECK)


def component_labels(offsets: "wp.array", neighbours: "wp.array", group: np.ndarray,
                     max_sweeps: int | None = None) -> "wp.array":
    """For each node, the smallest node index of its connected component among the edges joining
    nodes of the same ``group`` (int, one per node; group < 0: the node is a component alone)."""
    n = len(offsets) - 1
    state = wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=offsets.device)
    groups = wp.array(np.asarray(group, dtype=np.int32), dtype=wp.int32, device=offsets.device)
    return _iterate(flood_label_kernel, [offsets, neighbours, groups], state, max_sweeps or n + SWEEPS_PER_CHECK)
