"""Neighbour queries, PCA normals and voxel downsampling on numpy clouds, computed by Warp kernels.

Points are converted to float64 once (``as_points``); the device is a torch-style name
("cpu", "cuda", "cuda:0") and the results come back as numpy arrays.
"""

from __future__ import annotations

import numpy as np

from growsplat.cloud import Cloud
from growsplat.kernels import knn as knn_kernels
from growsplat.warp_runtime import init, warp_device

wp = init()


def as_points(points: np.ndarray, device: str = "cpu") -> "wp.array":
    """A (N, 3) array as a Warp vec3d array on ``device``."""
    return wp.array(np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3), dtype=wp.vec3d,
                    device=warp_device(device))


def knn(points: np.ndarray, k: int, queries: np.ndarray | None = None, radius: float | None = None,
        device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """k nearest ``points`` of each query (default: the points themselves, self included).

    Returns (index (Q, k) int, distance (Q, k) float), ascending, ties in index order; with
    ``radius`` only neighbours closer than it (Open3D's hybrid search), the rest -1 / inf.
    """
    pts = as_points(points, device)
    qs = pts if queries is None else as_points(queries, device)
    index, dist2, _ = knn_kernels.knn(pts, qs, k, radius)
    index, dist2 = index.numpy(), dist2.numpy()
    dist = np.where(index >= 0, np.sqrt(np.minimum(dist2, 1e300)), np.inf)
    return index, dist


def radius_neighbors(points: np.ndarray, radius: float, queries: np.ndarray | None = None,
                     device: str = "cpu") -> list[np.ndarray]:
    """For each query, the indices of the points within ``radius`` (inclusive), sorted ascending."""
    pts = as_points(points, device)
    qs = pts if queries is None else as_points(queries, device)
    offsets, index, _ = knn_kernels.radius_search(pts, qs, radius)
    offsets, index = offsets.numpy(), index.numpy()
    return [np.sort(index[offsets[q]:offsets[q + 1]]) for q in range(len(offsets) - 1)]


def neighbour_counts(points: np.ndarray, radius: float, device: str = "cpu") -> np.ndarray:
    """For each point, the number of points within ``radius`` (inclusive, itself included)."""
    pts = as_points(points, device)
    return knn_kernels.radius_count(pts, pts, radius).numpy()[:-1]


def nearest_distance(points: np.ndarray, queries: np.ndarray, device: str = "cpu") -> np.ndarray:
    """Distance from each query to its nearest point (inf when ``points`` is empty)."""
    return knn(points, 1, queries, device=device)[1][:, 0]


def estimate_normals(points: np.ndarray, k: int = 30, radius: float | None = None, device: str = "cpu",
                     toward: np.ndarray | None = None) -> np.ndarray:
    """Unit PCA normals (N, 3) from the k nearest neighbours (within ``radius`` if given).

    ``toward`` (3,): flip each normal to point away from this point (e.g. the cloud's centroid),
    which gives descriptors such as FPFH a consistent side; None leaves the eigen-solver's sign.
    """
    pts = as_points(points, device)
    index, _, count = knn_kernels.knn(pts, pts, k, radius)
    normals = knn_kernels.pca_normals(pts, index, count).numpy()
    if toward is not None:
        flip = np.einsum("ij,ij->i", normals, np.asarray(points) - np.asarray(toward)) < 0
        normals[flip] *= -1.0
    return normals


def voxel_downsample(cloud: Cloud, voxel: float) -> Cloud:
    """One point per occupied voxel of edge ``voxel``: the mean of its points, colours and normals.

    Voxels are indexed from the cloud's minimum corner, as Open3D's VoxelDownSample; mean normals
    are renormalised.
    """
    if voxel <= 0:
        raise ValueError(f"voxel size must be positive, got {voxel}")
    if len(cloud) == 0:
        return cloud
    cells = np.floor((cloud.points - cloud.points.min(axis=0)) / voxel).astype(np.int64)
    # One integer a voxel, in the lexicographic order of its (i, j, k): a 1-D unique is ~10x faster.
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)

    def mean(a):
        sums = [np.bincount(inverse, weights=a[:, c], minlength=len(counts)) for c in range(3)]
        return np.stack(sums, axis=1) / counts[:, None]

    normals = None
    if cloud.normals is not None:
        normals = mean(cloud.normals)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.where(length > 0, normals / np.maximum(length, 1e-300), np.array([0.0, 0.0, 1.0]))
    colors = None if cloud.colors is None else mean(cloud.colors)
    return Cloud(mean(cloud.points), colors, normals)


def isolated(points: np.ndarray, k: int = 8, factor: float = 3.0, device: str = "cpu") -> np.ndarray:
    """(N,) bool: points whose mean distance to their k nearest exceeds ``factor`` times the median
    (none when there are no more than k points)."""
    if len(points) <= k:
        return np.zeros(len(points), dtype=bool)
    _, dist = knn(points, k + 1, device=device)
    spread = dist[:, 1:].mean(axis=1)
    return spread > factor * np.median(spread)


def remove_outliers(cloud: Cloud, k: int = 8, factor: float = 3.0, device: str = "cpu") -> Cloud:
    """Drop isolated points (:func:`isolated`)."""
    return cloud.select(~isolated(cloud.points, k, factor, device))
