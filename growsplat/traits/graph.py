"""The neighbour graph of a plant cloud and what the segmentation asks of it (Warp kernels).

Nodes are the points; an edge joins each point to its k nearest neighbours closer than a length
cap (the graph is made symmetric, so an edge exists when either end lists the other). Geodesic
distance along this graph follows the plant's surface: a leaf is reached through its petiole or
sheath, not through the air.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from growsplat.kernels import graph as graph_kernels
from growsplat.register.knn import knn
from growsplat.warp_runtime import init, warp_device

wp = init()

# The local sampling scale of a point: the distance to its this-many-th nearest other point.
LOCAL_SCALE_K = 8


@dataclass(frozen=True, eq=False)
class NeighbourGraph:
    """Undirected graph in CSR on one device: offsets (N + 1,), neighbours (E,), weights (E,) [m]."""

    offsets: "wp.array"
    neighbours: "wp.array"
    weights: "wp.array"

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(source, target) node indices of every directed half-edge, on the host."""
        offsets = self.offsets.numpy()
        return np.repeat(np.arange(len(self), dtype=np.int64), np.diff(offsets)), self.neighbours.numpy().astype(np.int64)


def neighbour_graph(points: np.ndarray, k: int, edge_factor: float, max_edge: float,
                    device: str = "cpu") -> NeighbourGraph:  # fmt: skip
    """Symmetric k-nearest-neighbour graph of ``points`` (N, 3) [m] with edges that fit the local
    sampling: an edge (i, j) is kept when shorter than ``edge_factor`` x the larger of its ends'
    local scales (the distance to their LOCAL_SCALE_K-th nearest point) and than ``max_edge``. A thin stem seen
    by fewer splats than the leaves stays connected, without joining the leaves' dense sheets to
    whatever lies a few of their spacings away.
    """
    index, dist = knn(points, max(k, LOCAL_SCALE_K) + 1, radius=max_edge, device=device)
    local = np.where(np.isfinite(dist[:, LOCAL_SCALE_K]), dist[:, LOCAL_SCALE_K], max_edge)
    rows = np.repeat(np.arange(len(points)), k)
    cols, length = index[:, 1:].ravel(), dist[:, 1:].ravel()
    keep = cols >= 0
    rows, cols, length = rows[keep], cols[keep], length[keep]
    keep = length <= edge_factor * np.maximum(local[rows], local[cols])
    rows, cols, length = rows[keep], cols[keep], length[keep]
    # Both directions, each undirected edge once per end (np.unique keeps the first of duplicates).
    src = np.concatenate([rows, cols])
    dst = np.concatenate([cols, rows])
    weight = np.concatenate([length, length])
    key = src.astype(np.int64) * len(points) + dst
    key, first = np.unique(key, return_index=True)
    src, dst, weight = src[first], dst[first], weight[first]
    offsets = np.zeros(len(points) + 1, dtype=np.int32)
    np.cumsum(np.bincount(src, minlength=len(points)), out=offsets[1:])
    wd = warp_device(device)
    return NeighbourGraph(
        wp.array(offsets, dtype=wp.int32, device=wd),
        wp.array(dst.astype(np.int32), dtype=wp.int32, device=wd),
        wp.array(weight.astype(np.float64), dtype=wp.float64, device=wd),
    )


def geodesic_distance(graph: NeighbourGraph, sources: np.ndarray | None = None,
                      start: np.ndarray | None = None) -> np.ndarray:
    """(N,) shortest-path length [m] along the graph from the nearest of ``sources`` (node indices),
    or from every node j with a finite ``start[j]`` (its distance to begin with); inf where no
    path reaches."""
    if start is None:
        start = np.full(len(graph), np.inf)
        start[np.asarray(sources, dtype=np.int64)] = 0.0
    start = np.where(np.isfinite(start), start, 1e300)
    dist = graph_kernels.geodesic_distance(graph.offsets, graph.neighbours, graph.weights, start).numpy()
    return np.where(dist < 1e299, dist, np.inf)


def components(graph: NeighbourGraph, group: np.ndarray | None = None) -> np.ndarray:
    """(N,) component id per node, 0..C-1 in order of each component's smallest node index.

    With ``group`` (N,) int, only edges between nodes of the same group join (group < 0: alone).
    """
    group = np.zeros(len(graph), dtype=np.int32) if group is None else group
    labels = graph_kernels.component_labels(graph.offsets, graph.neighbours, group).numpy()
    return np.unique(labels, return_inverse=True)[1].reshape(-1)
