"""Warp ICP against Open3D's ICP on the same input, and coloured ICP where geometry slides."""

import numpy as np
import pytest

from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform, make_transform, rot_z, rotvec_to_rotmat, transform_error
from growsplat.register.fine import ICPCriteria, icp, icp_batch, kiss_icp, with_normals
from parity import case, cpu_results


@pytest.fixture(scope="module")
def reg():
    import open3d as o3d

    return o3d.pipelines.registration


def to_o3d(cloud):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    if cloud.colors is not None:
        pc.colors = o3d.utility.Vector3dVector(cloud.colors)
    if cloud.normals is not None:
        pc.normals = o3d.utility.Vector3dVector(cloud.normals)
    return pc


def textured_sheet(rng, n=3000, device="cpu"):
    """A wavy, colour-textured sheet (metres) and a displaced, noisy half-density copy of it
    (target normals computed on ``device``)."""
    u = rng.random((n, 2))
    pts = np.c_[u, 0.1 * np.sin(6 * u[:, 0]) * np.cos(5 * u[:, 1])]
    colors = np.stack([0.5 + 0.5 * np.sin(20 * u[:, 0]), 0.5 + 0.5 * np.cos(17 * u[:, 1]),
                       0.5 + 0.3 * np.sin(9 * (u[:, 0] + u[:, 1]))], 1)
    target = with_normals(Cloud(pts, colors), 0.06, device)
    T_true = make_transform(rotvec_to_rotmat([0.03, -0.02, 0.05]), [0.02, -0.01, 0.015])
    src = (pts[::2] - T_true[:3, 3]) @ T_true[:3, :3]
    source = Cloud(src + rng.normal(0, 0.001, src.shape), colors[::2])
    return source, target, T_true


def test_point_to_plane_matches_open3d(reg):
    source, target, T_true = textured_sheet(np.random.default_rng(0))
    init = make_transform(rot_z(0.02), [0.005, 0.0, 0.0])
    ours = icp(source, target, init, 0.05)
    ref = reg.registration_icp(to_o3d(source), to_o3d(target), 0.05, init,
                               reg.TransformationEstimationPointToPlane())
    np.testing.assert_allclose(ours.T_target_source, ref.transformation, atol=1e-5)
    assert abs(ours.fitness - ref.fitness) < 1e-12
    assert abs(ours.inlier_rmse - ref.inlier_rmse) < 1e-9
    assert transform_error(ours.T_target_source, T_true)[0] < 0.05


def test_robust_point_to_plane_matches_open3d(reg):
    source, target, _ = textured_sheet(np.random.default_rng(1))
    outliers = np.random.default_rng(2).uniform(-0.1, 1.1, (300, 3))
    source = Cloud(np.r_[source.points, outliers])
    ours = icp(source, target, np.eye(4), 0.08, kernel="tukey", kernel_k=0.01)
    ref = reg.registration_icp(to_o3d(source), to_o3d(target), 0.08, np.eye(4),
                               reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.01)))
    np.testing.assert_allclose(ours.T_target_source, ref.transformation, atol=1e-5)


def test_colored_icp_matches_open3d(reg):
    source, target, _ = textured_sheet(np.random.default_rng(3))
    init = make_transform(rot_z(-0.02), [0.0, 0.004, 0.0])
    ours = icp(source, target, init, 0.04, method="colored")
    ref = reg.registration_colored_icp(to_o3d(source), to_o3d(target), 0.04, init)
    np.testing.assert_allclose(ours.T_target_source, ref.transformation, atol=1e-4)
    assert abs(ours.fitness - ref.fitness) < 1e-12
    assert ours.iterations >= 2


def textured_cylinder(rng, n):
    """A cylinder (radius 5 cm, 30 cm tall) with a colour pattern in angle and height."""
    theta = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 0.3, n)
    pts = np.c_[0.05 * np.cos(theta), 0.05 * np.sin(theta), z]
    grey = 0.5 + 0.25 * np.sin(6 * theta) + 0.2 * np.cos(2 * np.pi * z / 0.1)
    return Cloud(pts, np.repeat(grey[:, None], 3, axis=1))


def test_colored_beats_geometric_on_sliding_cylinder():
    rng = np.random.default_rng(4)
    target = with_normals(textured_cylinder(rng, 6000), 0.02)
    # The source: the same textured surface, turned by 8 deg about and slid 1.5 cm along the axis.
    T_true = make_transform(rot_z(np.radians(8.0)), [0.0, 0.0, 0.015])
    source = textured_cylinder(rng, 3000).transformed(invert_transform(T_true))
    geo = icp(source, target, np.eye(4), 0.02)
    col = icp(source, target, np.eye(4), 0.02, method="colored")
    geo_rot, geo_t = transform_error(geo.T_target_source, T_true)
    col_rot, col_t = transform_error(col.T_target_source, T_true)
    # Geometry alone cannot see the turn (only the rim pulls at the slide); colour pins both.
    assert geo_rot > 5.0 and geo_t > 0.003
    assert col_rot < 0.1 and col_t < 0.0005


def test_batch_equals_single_runs():
    source, target, _ = textured_sheet(np.random.default_rng(5))
    inits = np.stack([np.eye(4), make_transform(rot_z(0.05), [0.01, 0, 0]), make_transform(rot_z(-0.04), [0, 0.01, 0])])
    batch = icp_batch(source, target, inits, 0.05)
    for init, b in zip(inits, batch):
        single = icp(source, target, init, 0.05)
        np.testing.assert_allclose(b.T_target_source, single.T_target_source, atol=1e-12)
        assert b.iterations == single.iterations


def test_poses_split_over_cpu_cores_give_the_one_launch_sums(monkeypatch):
    # kernels/threads.py: each pose's row is summed by its own threads, so the rows may not depend on
    # how the poses are cut into chunks (on a 2-core machine: 8 chunks; forced to 1 and to 20 here).
    from growsplat.kernels import threads

    source, target, _ = textured_sheet(np.random.default_rng(8))
    rng = np.random.default_rng(9)
    inits = np.stack([make_transform(rotvec_to_rotmat(rng.normal(0, 0.05, 3)), rng.normal(0, 0.01, 3))
                      for _ in range(40)])
    rows = {}
    for cores in (1, 5):
        monkeypatch.setattr(threads, "cpu_cores", lambda cores=cores: cores)
        rows[cores] = [(r.T_target_source, r.fitness, r.inlier_rmse)
                       for r in icp_batch(source, target, inits, 0.05, criteria=ICPCriteria(max_iteration=5))]
    assert len(threads.chunks(40, 5 * threads.CHUNKS_PER_CORE, 1)) == 20
    for (T1, f1, e1), (T5, f5, e5) in zip(rows[1], rows[5]):
        np.testing.assert_array_equal(T1, T5)
        assert (f1, e1) == (f5, e5)
    assert min(f for _, f, _ in rows[1]) > 0.5


def test_kiss_icp_alternative_converges():
    source, target, T_true = textured_sheet(np.random.default_rng(6))
    result = kiss_icp(source, target, np.eye(4), max_distance=0.05, voxel=0.01)
    rot, t = transform_error(result.T_target_source, T_true)
    assert rot < 0.3 and t < 0.003 and result.fitness > 0.9


@case
def icp_parity(device: str) -> dict[str, np.ndarray]:
    source, target, _ = textured_sheet(np.random.default_rng(7), n=20000, device=device)
    out = {}
    for method in ("point_to_plane", "colored"):
        result = icp(source, target, np.eye(4), 0.04, method=method, device=device)
        out[f"{method}_T"], out[f"{method}_fitness"] = result.T_target_source, np.array(result.fitness)
    return out


@pytest.mark.cuda
def test_cuda_icp_matches_cpu():
    cpu, gpu = cpu_results("icp_parity"), icp_parity("cuda")
    for method in ("point_to_plane", "colored"):
        err = np.abs(gpu[f"{method}_T"] - cpu[f"{method}_T"]).max()
        print(f"cpu vs cuda {method} ICP: max abs transform difference {err:.2e}")
        assert err < 1e-9
        assert abs(gpu[f"{method}_fitness"] - cpu[f"{method}_fitness"]) < 1e-12


def test_growth_terms_match_a_dense_reference_and_recover_a_rigid_motion():
    from scipy.spatial import cKDTree

    from growsplat.kernels import icp as icp_kernels
    from growsplat.register.fine import GrowthModel, PreparedTarget, growth_icp
    from growsplat.register.knn import as_points

    source, target, T_true = textured_sheet(np.random.default_rng(5))
    shift = np.array([-0.5, -0.5, 0.0])  # stem (z axis) through the middle of the sheet
    source, target = Cloud(source.points + shift @ T_true[:3, :3]), Cloud(target.points + shift, None, target.normals)
    prepared = PreparedTarget(target)
    p = source.points @ T_true[:3, :3].T + T_true[:3, 3] + [0.003, -0.002, 0.001]
    z0 = np.linspace(-0.05, 0.05, 6)
    d, j = cKDTree(target.points).query(p, distance_upper_bound=0.06)
    ok = np.isfinite(d)
    q, n, pp = target.points[j[ok]], target.normals[j[ok]], p[ok]
    r = np.einsum("ij,ij->i", pp - q, n)
    rho = np.hypot(pp[:, 0], pp[:, 1])
    n_rho = np.einsum("ij,ij->i", n[:, :2], pp[:, :2]) / rho
    for phase in (0.0, 0.37):  # the sectors' edges where they start, and moved by 0.37 of a sector
        rows, residual, _, sector = icp_kernels.growth_terms(prepared.grid_id(0.02), prepared.grid_id(0.06), 0.02,
                                                          as_points(p), prepared.points, prepared.normals, z0,
                                                          0.1, 0.06, "l2", sector_phase=phase)
        A, b, count, _ = icp_kernels.growth_normal_equations(rows)
        sec = np.floor(np.mod(np.degrees(np.arctan2(pp[:, 1], pp[:, 0])) + 180.0 - 60.0 * phase, 360.0) / 60.0)
        sec = np.clip(sec.astype(int), 0, 5)
        sec[rho < 0.1] = 6
        zz = pp[:, 2] - z0[np.minimum(sec, 5)]
        J = np.zeros((len(pp), 30))
        J[:, :6] = np.c_[np.cross(pp, n), n]
        for s in range(6):
            m = sec == s
            J[m, 6 + 4 * s:10 + 4 * s] = np.c_[n_rho * rho + n[:, 2] * zz, n[:, 2] * rho - n_rho * zz, n_rho,
                                               n[:, 2]][m]
        assert count == ok.sum()
        np.testing.assert_array_equal(sector[ok], sec)
        np.testing.assert_allclose(residual[ok], r, atol=1e-15)
        np.testing.assert_allclose(A, J.T @ J, atol=1e-12)
        np.testing.assert_allclose(b, J.T @ r, atol=1e-12)
    # No growth: the rigid motion comes back up to what the sectors' in-plane freedom leaves
    # unobserved on a single wavy sheet (the displacement starts at 0.6 deg / 3.7 mm).
    init = make_transform(rot_z(0.01), [0.003, -0.002, 0.001]) @ T_true
    result = growth_icp(source, prepared, init, 0.03, GrowthModel(6, 0.1),
                        ICPCriteria(40, max_step=1e-9, step_radius=0.5))
    rot, t = transform_error(result.T_target_source, T_true)
    assert rot < 0.3 and t < 1.5e-3, (rot, t)
