"""Warp HashGrid neighbour queries against scipy's cKDTree, PCA normals against Open3D."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from growsplat.kernels import knn as knn_kernels
from growsplat.register.knn import as_points, estimate_normals, knn, radius_neighbors, voxel_downsample
from growsplat.cloud import Cloud
from parity import case, cpu_results


def random_cloud(rng, n):
    # A surface-like cloud (a wavy sheet) plus a few scattered outliers, metres.
    u = rng.random((n, 2))
    pts = np.c_[u, 0.1 * np.sin(5 * u[:, 0]) * np.cos(4 * u[:, 1])]
    pts[: n // 50] = rng.uniform(-0.5, 1.5, (n // 50, 3))
    return pts


def test_knn_matches_ckdtree_exactly():
    rng = np.random.default_rng(1)
    pts = random_cloud(rng, 3000)
    queries = np.r_[rng.uniform(-1.0, 2.0, (300, 3)), pts[:200]]  # many far outside the cloud
    index, dist = knn(pts, 8, queries)
    ref_dist, ref_index = cKDTree(pts).query(queries, 8)
    np.testing.assert_allclose(dist, ref_dist, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(index, ref_index)


def test_knn_ties_come_in_index_order():
    # Integer lattice: many exactly equal distances.
    g = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    index, dist = knn(g, 7)
    ref_dist, _ = cKDTree(g).query(g, 7)
    np.testing.assert_array_equal(dist, ref_dist)
    true = np.linalg.norm(g[index] - g[:, None, :], axis=2)
    np.testing.assert_array_equal(true, dist)
    for row_d, row_i in zip(dist, index):
        keys = list(zip(row_d, row_i))
        assert keys == sorted(keys)
    # a point's 6 lattice neighbours at distance 1 all come before any diagonal one
    centre = 2 * 25 + 2 * 5 + 2
    assert index[centre, 0] == centre
    assert list(index[centre, 1:]) == sorted([centre - 25, centre + 25, centre - 5, centre + 5, centre - 1, centre + 1])


@pytest.mark.parametrize("k", [1, 7, 16, 40])
def test_knn_kernels_agree_with_brute_force_on_duplicates(monkeypatch, k):
    # Exact ties from duplicated points, queries = points (grid order) and other queries (outside
    # the cloud too, so some rows are re-run at a doubled radius); the per-k register kernel and
    # the generic kernel give identical rows and in-ball counts.
    rng = np.random.default_rng(6)
    pts = random_cloud(rng, 1200)
    pts[600:800] = pts[:200]
    pts[900:950] = pts[:50]
    queries = np.r_[rng.uniform(-1.0, 2.0, (100, 3)), pts[::7]]
    for qs, radius in [(None, None), (queries, None), (None, 0.05), (queries, 0.05)]:
        ref_pts = pts if qs is None else qs
        d2 = ((ref_pts[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2)
        ref_index = np.argsort(d2, axis=1, kind="stable")[:, :k]  # ties in index order
        ref_dist = np.sqrt(np.take_along_axis(d2, ref_index, axis=1))
        rows = []
        for max_register_k in (0, 64):
            monkeypatch.setattr(knn_kernels, "MAX_REGISTER_K", max_register_k)
            wp_pts = as_points(pts)
            wp_qs = wp_pts if qs is None else as_points(qs)
            rows.append([a.numpy() for a in knn_kernels.knn(wp_pts, wp_qs, k, radius)])
        for generic, register in zip(*rows):
            np.testing.assert_array_equal(generic, register)
        index, dist2, in_ball = rows[0]
        if radius is None:
            np.testing.assert_array_equal(index, ref_index)
            assert (in_ball >= k).all()
        else:
            found = ref_dist < radius
            np.testing.assert_array_equal(index, np.where(found, ref_index, -1))
            np.testing.assert_array_equal(in_ball, (d2 < radius**2).sum(axis=1))
            ref_dist = np.where(found, ref_dist, 1e150)
        np.testing.assert_allclose(np.sqrt(dist2), ref_dist, rtol=0, atol=1e-12)
        if radius is None:
            ckd_dist, _ = cKDTree(pts).query(ref_pts, k)
            np.testing.assert_allclose(np.sqrt(dist2), ckd_dist.reshape(len(ref_pts), k), rtol=0, atol=1e-12)


def test_hybrid_radius_and_k_larger_than_cloud():
    rng = np.random.default_rng(2)
    pts = random_cloud(rng, 2000)
    r = 0.04
    index, dist = knn(pts, 10, radius=r)
    ref_dist, ref_index = cKDTree(pts).query(pts, 10, distance_upper_bound=r)
    found = np.isfinite(ref_dist)
    np.testing.assert_array_equal(index >= 0, found)
    np.testing.assert_array_equal(index[found], ref_index[found])
    np.testing.assert_allclose(dist[found], ref_dist[found], atol=1e-12)
    small = pts[:5]
    index, dist = knn(small, 8)
    assert (index[:, 5:] == -1).all() and np.isinf(dist[:, 5:]).all()
    np.testing.assert_array_equal(np.sort(index[:, :5], axis=1), np.tile(np.arange(5), (5, 1)))


def test_radius_search_matches_ball_point():
    rng = np.random.default_rng(3)
    pts = random_cloud(rng, 2000)
    queries = pts[rng.choice(len(pts), 150)] + rng.normal(0, 0.03, (150, 3))
    got = radius_neighbors(pts, 0.07, queries)
    ref = cKDTree(pts).query_ball_point(queries, 0.07)
    assert sum(len(a) for a in got) > 500
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, np.sort(b))


def test_pca_normals_match_open3d():
    import open3d as o3d
    rng = np.random.default_rng(4)
    u = rng.random((2000, 2))
    pts = np.c_[u, 0.1 * np.sin(5 * u[:, 0]) * np.cos(4 * u[:, 1])]
    normals = estimate_normals(pts, 20, 0.1)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.1, max_nn=20))
    dots = np.abs(np.einsum("ij,ij->i", normals, np.asarray(pc.normals)))
    assert dots.min() > 1 - 1e-6
    outward = estimate_normals(pts, 20, 0.1, toward=np.array([0.5, 0.5, -1.0]))
    assert (outward[:, 2] > 0).all()


def test_voxel_downsample_means():
    pts = np.array([[0.01, 0.01, 0.01], [0.03, 0.01, 0.01], [0.51, 0.0, 0.0]])
    colors = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    out = voxel_downsample(Cloud(pts, colors), 0.1)
    order = np.argsort(out.points[:, 0])
    np.testing.assert_allclose(out.points[order], [[0.02, 0.01, 0.01], [0.51, 0.0, 0.0]])
    np.testing.assert_allclose(out.colors[order], [[0.5, 0.5, 0], [0, 0, 1.0]])


def test_voxel_downsample_matches_a_per_voxel_loop():
    rng = np.random.default_rng(6)
    pts = random_cloud(rng, 5000)
    normals = rng.normal(size=pts.shape)
    out = voxel_downsample(Cloud(pts, rng.random(pts.shape), normals), 0.05)
    cells = {}
    for i, key in enumerate(map(tuple, np.floor((pts - pts.min(axis=0)) / 0.05).astype(int))):
        cells.setdefault(key, []).append(i)
    keys = sorted(cells)  # Open3D's and the old code's order: voxels in (i, j, k) order
    assert len(out) == len(keys)
    np.testing.assert_allclose(out.points, [pts[cells[k]].mean(axis=0) for k in keys], rtol=0, atol=1e-15)
    mean_normals = np.array([normals[cells[k]].mean(axis=0) for k in keys])
    np.testing.assert_allclose(out.normals, mean_normals / np.linalg.norm(mean_normals, axis=1, keepdims=True),
                               atol=1e-12)


def test_searches_split_over_cpu_cores_give_the_one_launch_answer(monkeypatch):
    # kernels/threads.py cuts a launch over its queries; forced here to one chunk and to many.
    from growsplat.kernels import threads

    rng = np.random.default_rng(7)
    pts = random_cloud(rng, 20000)
    queries = pts[rng.choice(len(pts), 9000)] + rng.normal(0, 0.01, (9000, 3))
    answers = {}
    for cores in (1, 3):
        monkeypatch.setattr(threads, "cpu_cores", lambda cores=cores: cores)
        index, dist = knn(pts, 16, queries)
        answers[cores] = index, dist, radius_neighbors(pts, 0.02, queries)
    assert len(threads.chunks(9000, 3 * threads.CHUNKS_PER_CORE, knn_kernels.MIN_CHUNK)) == 4
    np.testing.assert_array_equal(answers[1][0], answers[3][0])
    np.testing.assert_array_equal(answers[1][1], answers[3][1])
    ref = cKDTree(pts).query_ball_point(queries, 0.02)
    for a, b, c in zip(answers[1][2], answers[3][2], ref):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, np.sort(c))


def knn_inputs() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    return random_cloud(rng, 20000), rng.uniform(-0.5, 1.5, (5000, 3))


@case
def knn_parity(device: str) -> dict[str, np.ndarray]:
    pts, queries = knn_inputs()
    out = {}
    for k in (16, 40):  # the per-k register kernel and the generic one
        out[f"index_{k}"], out[f"dist_{k}"] = knn(pts, k, queries, device=device)
    out["self_index"], out["self_dist"] = knn(pts, 16, device=device)
    return out


@pytest.mark.cuda
def test_knn_cuda_matches_cpu():
    cpu, gpu = cpu_results("knn_parity"), knn_parity("cuda")
    for key in ("index_16", "index_40", "self_index"):
        np.testing.assert_array_equal(gpu[key], cpu[key])
    for key in ("dist_16", "dist_40", "self_dist"):
        print(f"cpu vs cuda knn {key}: max abs diff {np.abs(gpu[key] - cpu[key]).max():.2e}")
        np.testing.assert_allclose(gpu[key], cpu[key], atol=1e-12)
    pts, queries = knn_inputs()
    got = radius_neighbors(pts, 0.03, queries[:500], device="cuda")
    ref = cKDTree(pts).query_ball_point(queries[:500], 0.03)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, np.sort(b))
