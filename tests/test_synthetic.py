"""Synthetic growing plant: growth, structure, placements, sampling, rig, renderer and dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from parity import case, cpu_results

from growsplat.camera import DivisionCamera
from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform, is_rotation, rotation_angle_deg, transform_points
from growsplat.io.cloud_io import (
    CloudFileError,
    read_cloud,
    read_labelled_cloud_ply,
    write_cloud_ply,
    write_labelled_cloud_ply,
)
from growsplat.kernels.raycast import DivisionIntrinsics, division_ray
from growsplat.organs import STEM, UNASSIGNED, leaf_organ_id
from growsplat.synthetic import (
    PART_LEAF,
    PART_PETIOLE,
    PART_POT,
    PART_STEM,
    GrowthParams,
    Mesh,
    Shading,
    SyntheticConfig,
    capture_ages_days,
    capture_dates,
    day_labelled_point_cloud,
    day_point_cloud,
    generate,
    leaf_area_m2,
    leaf_count,
    make_rig,
    organ_truth,
    placement,
    plant_height_m,
    plant_mesh,
    read_ground_truth,
    read_mesh_ply,
    render_day,
    sample_surface,
    sample_surface_with_faces,
    write_mesh_ply,
)
from growsplat.synthetic.dataset import read_flow, write_flow
from growsplat.synthetic.plant import STREAM_FLOW, _Plant, _same_material_faces, material_flow, stream_rng
from growsplat.warp_runtime import init

wp = init()
DAYS = 45


def test_growth_is_monotone_over_a_season():
    params = GrowthParams(seed=1)
    meshes = [plant_mesh(params, d) for d in range(DAYS)]
    heights = np.array([plant_height_m(m) for m in meshes])
    areas = np.array([leaf_area_m2(m) for m in meshes])
    counts = np.array([leaf_count(params, d) for d in range(DAYS)])
    assert np.all(np.diff(heights) > 0) and np.all(np.diff(areas) > 0) and np.all(np.diff(counts) >= 0)
    assert 0.02 < heights[0] < 0.10 and 0.30 < heights[-1] < 0.50
    assert counts[0] >= 2 and counts[-1] > counts[0] + 8
    gaps = np.diff(capture_ages_days(params, DAYS))
    assert set(gaps) <= {1.0, 2.0, 3.0} and len(set(gaps)) == 3
    dates = capture_dates(params, DAYS)
    assert [(b - a).days for a, b in zip(dates, dates[1:])] == list(gaps.astype(int))


def test_leaf_keeps_its_texture_and_grows():
    params = GrowthParams(seed=2)
    early, late = plant_mesh(params, 5), plant_mesh(params, 9)

    def blade(mesh: Mesh, k: int) -> Mesh:
        return mesh.select_faces((mesh.face_part == PART_LEAF) & (mesh.face_leaf == k))

    for k in range(leaf_count(params, 5)):
        a, b = blade(early, k), blade(late, k)
        assert np.array_equal(a.faces, b.faces)
        np.testing.assert_array_equal(a.colors, b.colors)
        assert b.face_areas().sum() > a.face_areas().sum()
    assert leaf_count(params, 9) > leaf_count(params, 5)
    spread = early.colors[np.unique(early.faces[early.face_part == PART_LEAF])].std(axis=0)
    assert np.all(spread > 0.02), "leaves need colour variation for coloured ICP"


def test_same_seed_same_plant_other_seed_other_plant():
    a, b = plant_mesh(GrowthParams(seed=4), 6), plant_mesh(GrowthParams(seed=4), 6)
    c = plant_mesh(GrowthParams(seed=5), 6)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert a.vertices.shape != c.vertices.shape or not np.allclose(a.vertices, c.vertices)


def test_placements_are_rigid_random_yaw_and_shift_tilt_only_on_request():
    params = GrowthParams(seed=7)
    Ts = np.stack([placement(params, d) for d in range(DAYS)])
    tilted = GrowthParams(seed=7, placement_tilt_deg=1.0)
    yaws = []
    for d, T in enumerate(Ts):
        assert is_rotation(T[:3, :3]) and np.allclose(T[3], [0, 0, 0, 1])
        np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, 1.0], atol=1e-15)
        T_tilted = placement(tilted, d)
        tilt = np.degrees(np.arccos(np.clip(T_tilted[2, 2], -1.0, 1.0)))
        assert 0.0 < tilt < 1.0
        np.testing.assert_array_equal(T_tilted[:3, 3], T[:3, 3])
        assert np.linalg.norm(T[:2, 3]) <= params.placement_shift_m and T[2, 3] == 0.0
        yaws.append(np.degrees(np.arctan2(T[1, 0], T[0, 0])))
    yaws = np.array(yaws)
    assert yaws.min() < -120 and yaws.max() > 120, "yaw must cover the whole circle"
    assert min(rotation_angle_deg(Ts[i, :3, :3].T @ Ts[i + 1, :3, :3]) for i in range(DAYS - 1)) > 0.1
    np.testing.assert_array_equal(placement(params, 3), placement(GrowthParams(seed=7), 3))
    assert not np.allclose(placement(params, 3), placement(GrowthParams(seed=8), 3))


def test_sample_surface_is_area_weighted_and_on_the_faces():
    # Two triangles in z = 0 and z = 1 with areas 1 : 3, both labelled leaf.
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 1], [3, 0, 1], [0, 2, 1]], dtype=np.float64)
    mesh = Mesh(
        vertices,
        np.array([[0, 1, 2], [3, 4, 5]], dtype=np.int32),
        np.array([[1, 0, 0]] * 3 + [[0, 0, 1]] * 3, dtype=np.float32),
        np.full(2, PART_LEAF, dtype=np.uint8),
        np.zeros(2, dtype=np.int32),
    )
    n = 20000
    points, colors, normals = sample_surface(mesh, n, np.random.default_rng(0))
    upper = np.isclose(points[:, 2], 1.0, atol=1e-12)
    assert np.all(upper | np.isclose(points[:, 2], 0.0, atol=1e-12))
    assert abs(upper.mean() - 0.75) < 4 * np.sqrt(0.75 * 0.25 / n)
    x_scale = np.where(upper, 3.0, 1.0)
    assert np.all(points[:, 0] >= 0) and np.all(points[:, 1] >= 0)
    assert np.all(points[:, 0] / x_scale + points[:, 1] / 2.0 <= 1.0 + 1e-12)
    # Uniform inside a triangle: the mean is the centroid.
    np.testing.assert_allclose(points[upper, :2].mean(0), [1.0, 2 / 3], atol=0.02)
    np.testing.assert_array_equal(colors[upper], np.tile([0, 0, 1], (upper.sum(), 1)))
    np.testing.assert_allclose(np.abs(normals[:, 2]), 1.0)


def test_plant_only_sampling_excludes_pot_and_soil():
    mesh = plant_mesh(GrowthParams(seed=3), 4)
    plant, _, _ = sample_surface(mesh, 5000, np.random.default_rng(1))
    everything, _, _ = sample_surface(mesh, 5000, np.random.default_rng(1), plant_only=False)
    assert plant[:, 2].min() >= 0.0
    assert (everything[:, 2] < -0.01).mean() > 0.1
    assert np.isin(PART_POT, mesh.face_part)


def test_mesh_ply_round_trip(tmp_path):
    mesh = plant_mesh(GrowthParams(seed=3), 2)
    write_mesh_ply(tmp_path / "m.ply", mesh)
    back = read_mesh_ply(tmp_path / "m.ply")
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.face_part, mesh.face_part)
    np.testing.assert_array_equal(back.face_leaf, mesh.face_leaf)
    np.testing.assert_allclose(back.colors, mesh.colors, atol=0.5 / 255 + 1e-6)


# --------------------------------------------------------------------------------- organ ground truth
def _leaf_faces(mesh: Mesh, k: int, parts=(PART_LEAF,)) -> np.ndarray:
    return np.isin(mesh.face_part, parts) & (mesh.face_leaf == k)


@pytest.mark.parametrize("day", [0, 20])
def test_organ_truth_measures_the_mesh_and_the_analytic_leaves(day):
    params = GrowthParams(seed=3)
    mesh, truth = plant_mesh(params, day), organ_truth(params, day)
    plant = _Plant(params, capture_ages_days(params, day + 1)[-1])
    lengths, traits = plant.leaf_lengths(), plant.traits
    n = leaf_count(params, day)
    assert truth["leaf_count"] == n and [leaf["id"] for leaf in truth["leaves"]] == [leaf_organ_id(k) for k in range(n)]
    assert truth["plant_height_m"] == plant_height_m(mesh)
    assert truth["total_leaf_area_m2"] == pytest.approx(leaf_area_m2(mesh), rel=1e-12)
    assert sum(leaf["area_m2"] for leaf in truth["leaves"]) == pytest.approx(leaf_area_m2(mesh), rel=1e-12)

    # Stem: the axis x = c z^2 has the arc length (u sqrt(1 + u^2) + asinh u) / 4c, u = 2 c H; the
    # 24-segment polyline is shorter by far less than 1e-6. Base diameter: the tube's first ring.
    H, c = float(plant.height_at(plant.t)), params.stem_lean_per_m
    u = 2.0 * c * H
    assert truth["stem"]["length_m"] == pytest.approx((u * np.sqrt(1 + u * u) + np.arcsinh(u)) / (4 * c), rel=1e-6)
    stem = mesh.select_faces(mesh.face_part == PART_STEM)
    base_ring = np.linalg.norm(stem.vertices[:12], axis=1)
    np.testing.assert_allclose(2 * base_ring, truth["stem"]["base_diameter_m"], rtol=1e-12)

    ns, nw = params.leaf_quads
    # The midrib is a circular arc of angle bend <= 95 deg; a chord of each of its ns steps is shorter
    # than the arc by at most (bend / ns)^2 / 24 (relative).
    chord_tolerance = np.radians(params.leaf_bend_deg[1]) ** 2 / ns**2 / 24
    heights = []
    for k, leaf in enumerate(truth["leaves"]):
        blade = mesh.select_faces(_leaf_faces(mesh, k))
        assert leaf["area_m2"] == pytest.approx(blade.face_areas().sum(), rel=1e-12)
        grid = blade.vertices.reshape(ns + 1, nw + 1, 3)
        midrib = np.linalg.norm(np.diff(grid[:, nw // 2], axis=0), axis=1).sum()
        blade_length = leaf["length_m"] - traits.petiole_fraction[k] * lengths[k]
        assert blade_length == pytest.approx(midrib, rel=1e-12)
        assert lengths[k] * (1 - chord_tolerance) <= blade_length <= lengths[k]
        # The width profile peaks at 1 at s = 0.5^(1 / 0.65); the nearest of the 48 rows is 4e-4 below.
        widths = np.linalg.norm(grid[:, -1] - grid[:, 0], axis=1)
        assert leaf["max_width_m"] == pytest.approx(widths.max(), rel=1e-12)
        width = traits.aspect[k] * lengths[k]
        assert width * (1 - 1e-3) <= leaf["max_width_m"] <= width * (1 + 1e-12)
        # Orientation from the mesh alone: the petiole tube's first ring is centred on the insertion.
        petiole = mesh.select_faces(_leaf_faces(mesh, k, (PART_PETIOLE,)))
        insertion = petiole.vertices[:6].mean(0)
        assert leaf["insertion_height_m"] == pytest.approx(insertion[2], abs=1e-12)
        whole = mesh.select_faces(_leaf_faces(mesh, k, (PART_PETIOLE, PART_LEAF)))
        areas = whole.face_areas()
        d = (whole.vertices[whole.faces].mean(1) * areas[:, None]).sum(0) / areas.sum() - insertion
        assert leaf["inclination_deg"] == pytest.approx(np.degrees(np.arcsin(d[2] / np.linalg.norm(d))), abs=1e-9)
        assert leaf["azimuth_deg"] == pytest.approx(np.degrees(np.arctan2(d[1], d[0])), abs=1e-9)
        assert 0.0 < leaf["inclination_deg"] < 90.0
        # A leaf points out along its phyllotaxis azimuth.
        assert abs((leaf["azimuth_deg"] - np.degrees(traits.azimuth[k]) + 180) % 360 - 180) < 1.0
        heights.append(leaf["insertion_height_m"])
    assert np.all(np.diff(heights) >= 0) and 0.0 < heights[0] and heights[-1] <= H
    np.testing.assert_allclose(truth["internode_lengths_m"], np.diff(heights), atol=1e-15)
    assert len(truth["internode_lengths_m"]) == n - 1


def test_samples_carry_their_face_and_organ():
    params = GrowthParams(seed=3)
    mesh = plant_mesh(params, 8)
    n = 40000
    points, colors, normals, faces = sample_surface_with_faces(mesh, n, np.random.default_rng(4))
    plain = sample_surface(mesh, n, np.random.default_rng(4))
    for a, b in zip((points, colors, normals), plain):
        np.testing.assert_array_equal(a, b)
    # Each (noiseless) sample lies on its face: within 1e-9 m of its plane, and the three triangles it
    # makes with the face's edges have non-negative signed areas summing to the face's area.
    a, b, c = (mesh.vertices[mesh.faces[faces, i]] for i in range(3))
    unit = mesh.face_normals()[faces]
    assert np.all(np.abs(np.einsum("nd,nd->n", points - a, unit)) < 1e-9)
    signed = [np.einsum("nd,nd->n", np.cross(q - p, points - p), unit) for p, q in ((a, b), (b, c), (c, a))]
    assert np.all(np.stack(signed) >= -1e-15)
    np.testing.assert_allclose(sum(signed), 2 * mesh.face_areas()[faces], rtol=1e-9)
    organ = mesh.face_organ()[faces]
    part, leaf = mesh.face_part[faces], mesh.face_leaf[faces]
    assert np.array_equal(organ == STEM, part == PART_STEM)
    leafy = np.isin(part, (PART_PETIOLE, PART_LEAF))
    assert np.array_equal(organ[leafy], [leaf_organ_id(k) for k in leaf[leafy]]) and np.all(organ[~leafy] == STEM)
    # Counts per organ follow the organs' areas (binomial, 4 sigma).
    areas = mesh.face_areas()
    plant_area = areas[mesh.plant_faces].sum()
    ids, counts = np.unique(organ, return_counts=True)
    assert list(ids) == [STEM] + [leaf_organ_id(k) for k in range(leaf_count(params, 8))]
    for i, count in zip(ids, counts):
        share = areas[mesh.face_organ() == i].sum() / plant_area
        assert abs(count / n - share) < 4 * np.sqrt(share * (1 - share) / n)
    _, _, _, everything = sample_surface_with_faces(mesh, 2000, np.random.default_rng(5), plant_only=False)
    outside = ~mesh.plant_faces[everything]
    assert outside.any() and np.all(mesh.face_organ()[everything][outside] == UNASSIGNED)


def test_day_cloud_labels_points_with_their_organ():
    params = GrowthParams(seed=3)
    config = SyntheticConfig(growth=params, points_per_day=10000)
    in_rig = plant_mesh(params, 8).transformed(placement(params, 8))
    points, colors, organ = day_labelled_point_cloud(in_rig, config, np.random.default_rng(6))
    plain = day_point_cloud(in_rig, config, np.random.default_rng(6))
    np.testing.assert_array_equal(points, plain[0])
    np.testing.assert_array_equal(colors, plain[1])
    assert organ.dtype == np.int32
    assert (organ == UNASSIGNED).sum() == round(config.points_per_day * config.outlier_fraction)
    # A labelled point lies within the sensor noise of its own organ's surface (6 sigma: a 3-D normal
    # exceeds it with probability 1e-7 per point).
    for i in np.unique(organ[organ != UNASSIGNED]):
        distance = _distance_to_surface(in_rig.select_faces(in_rig.face_organ() == i), points[organ == i])
        assert distance.max() < 6 * config.point_noise_m, f"organ {i}: {distance.max():.4f} m off its surface"


def _barycentric(triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(n, 3) barycentric weights of points (n, 3) in the planes of triangles (n, 3 corners, 3)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2, d = b - a, c - a, points - a
    d11, d12, d22 = (np.einsum("nd,nd->n", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    d1, d2 = np.einsum("nd,nd->n", d, e1), np.einsum("nd,nd->n", d, e2)
    det = d11 * d22 - d12 * d12
    u, v = (d22 * d1 - d12 * d2) / det, (d11 * d2 - d12 * d1) / det
    return np.stack([1.0 - u - v, u, v], axis=1)


def test_material_flow_keeps_each_point_on_its_organ_with_its_colour():
    import open3d as o3d

    params = GrowthParams(seed=3)
    older_day, newer_day, n = 7, 8, 20000
    older, newer = plant_mesh(params, older_day), plant_mesh(params, newer_day)
    flow = material_flow(params, older_day, newer_day, n, np.random.default_rng(0))
    points, moved, organ = flow["points"], flow["moved"], flow["organ"]
    assert points.shape == moved.shape == (n, 3) and points.dtype == moved.dtype == np.float64
    assert organ.shape == (n,) and organ.dtype == np.int32
    # The same draws as surface sampling of the older plant: the same points, on known faces.
    same, older_colors, _, faces = sample_surface_with_faces(older, n, np.random.default_rng(0))
    np.testing.assert_array_equal(points, same)
    np.testing.assert_array_equal(organ, older.face_organ()[faces])
    assert np.all(older.plant_faces[faces])
    for i in np.unique(organ):
        # Open3D's closest points on the organ's own sub-meshes, the newer face's weights in float64.
        on_older = _distance_to_surface(older.select_faces(older.face_organ() == i), points[organ == i])
        assert on_older.max() < 1e-6, f"organ {i}: {on_older.max():.2e} m off the older surface"
        organ_newer, there = newer.select_faces(newer.face_organ() == i), moved[organ == i]
        closest = _open3d_scene(organ_newer).compute_closest_points(o3d.core.Tensor(there.astype(np.float32)))
        distance = np.linalg.norm(closest["points"].numpy() - there, axis=1)
        assert distance.max() < 1e-6, f"organ {i}: {distance.max():.2e} m off the newer surface"
        # Colours live on the parametric coordinates, so the same material keeps its colour.
        corners = organ_newer.faces[closest["primitive_ids"].numpy().astype(np.int64)]
        weights = _barycentric(organ_newer.vertices[corners], there)
        newer_colors = np.einsum("nk,nkd->nd", weights, organ_newer.colors[corners].astype(np.float64))
        np.testing.assert_allclose(newer_colors, older_colors[organ == i], atol=1e-6, err_msg=f"organ {i}")
    # A growing blade stretches from its base: its tip (s near 1) moves further than its base.
    ns, nw = params.leaf_quads
    travelled = np.linalg.norm(moved - points, axis=1)
    # (The newest leaf is left out: a few millimetres long, it holds too few samples.)
    for k in range(leaf_count(params, older_day) - 1):
        blade = older.select_faces(_leaf_faces(older, k))
        on_blade = _leaf_faces(older, k)[faces]
        nearest = np.argmin(((points[on_blade, None] - blade.vertices[None]) ** 2).sum(-1), axis=1)
        s = nearest // (nw + 1) / ns
        base, tip = travelled[on_blade][s < 0.2], travelled[on_blade][s > 0.8]
        assert len(base) > 10 and len(tip) > 10 and tip.mean() > base.mean(), f"leaf {k}"
    with pytest.raises(ValueError, match="older_day_index <= newer_day_index"):
        material_flow(params, newer_day, older_day, 10, np.random.default_rng(0))
    lost_face = newer.select_faces(np.arange(len(newer.faces)) != np.flatnonzero(_leaf_faces(newer, 2))[0])
    with pytest.raises(ValueError, match="leaf 2 has 1152 leaf faces on the older day and 1151 on the newer"):
        _same_material_faces(older, lost_face)


def test_labelled_cloud_ply_round_trip_and_foreign_files(tmp_path):
    from plyfile import PlyData, PlyElement

    rng = np.random.default_rng(0)
    points = rng.normal(0.0, 0.1, (50, 3))
    organ = rng.integers(-1, 5, 50).astype(np.int32)
    cloud = Cloud(points, rng.random((50, 3)).astype(np.float32))
    write_labelled_cloud_ply(tmp_path / "l.ply", cloud, organ)
    back, back_organ = read_labelled_cloud_ply(tmp_path / "l.ply")
    np.testing.assert_array_equal(back.points, points.astype(np.float32))
    np.testing.assert_allclose(back.colors, cloud.colors, atol=0.5 / 255 + 1e-6)
    assert back_organ.dtype == np.int32 and np.array_equal(back_organ, organ)
    np.testing.assert_array_equal(read_cloud(tmp_path / "l.ply").points, back.points)
    # Any PLY with x y z and an integer organ: no colours, double coordinates, a short int.
    foreign = np.empty(3, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("organ", "i2")])
    foreign["x"], foreign["y"], foreign["z"], foreign["organ"] = [1.0, 2.0, 3.0], 0.5, 0.25, [-1, 0, 7]
    PlyData([PlyElement.describe(foreign, "vertex")], text=True).write(str(tmp_path / "f.ply"))
    back, back_organ = read_labelled_cloud_ply(tmp_path / "f.ply")
    assert back.colors is None and list(back_organ) == [-1, 0, 7] and back.points[2, 0] == 3.0
    foreign = np.empty(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("organ", "f4")])
    PlyData([PlyElement.describe(foreign, "vertex")]).write(str(tmp_path / "float.ply"))
    for name in ("float.ply", "missing.ply"):
        with pytest.raises(CloudFileError, match=name):
            read_labelled_cloud_ply(tmp_path / name)
    write_cloud_ply(tmp_path / "plain.ply", cloud)
    with pytest.raises(CloudFileError, match="no integer organ"):
        read_labelled_cloud_ply(tmp_path / "plain.ply")
    with pytest.raises(ValueError, match="organ must be"):
        write_labelled_cloud_ply(tmp_path / "bad.ply", cloud, organ[:-1])


def test_ground_truth_without_organs_reads_as_none(tmp_path):
    day = {"date": "2024-03-04", "day_index": 0, "plant_age_days": 12.0, "T_rig_plant": np.eye(4).tolist(),
           "plant_height_m": 0.05, "leaf_area_m2": 0.001, "leaf_count": 2, "mesh": "ground_truth/2024-03-04_mesh.ply"}
    (tmp_path / "ground_truth.json").write_text(json.dumps({"days": [day]}))
    (truth,) = read_ground_truth(tmp_path)
    assert truth.stem is truth.leaves is truth.internode_lengths_m is truth.organs_path is None
    assert truth.flow_from_previous_path is None


def test_flow_file_round_trip_and_foreign_files(tmp_path):
    rng = np.random.default_rng(0)
    points, moved, organ = rng.normal(0.0, 0.1, (5, 3)), rng.normal(0.0, 0.1, (5, 3)), np.arange(5, dtype=np.int32)
    write_flow(tmp_path / "f.npz", points, moved, organ)
    assert [p.name for p in tmp_path.iterdir()] == ["f.npz"], "no temporary file left behind"
    back = read_flow(tmp_path / "f.npz")
    for stored, original in zip(back, (points.astype(np.float32), moved.astype(np.float32), organ)):
        assert stored.dtype == original.dtype and np.array_equal(stored, original)
    with pytest.raises(ValueError, match="must be"):
        write_flow(tmp_path / "g.npz", points, moved[:-1], organ)
    np.savez(tmp_path / "other.npz", points=points)
    with pytest.raises(ValueError, match="other.npz: not a material flow file"):
        read_flow(tmp_path / "other.npz")


# ----------------------------------------------------------------------------------- rig and renderer
W, H = 96, 80


@pytest.fixture(scope="module")
def rig():
    return make_rig(W, H)


def _scene(params: GrowthParams, day: int) -> Mesh:
    return plant_mesh(params, day).transformed(placement(params, day))


def _open3d_scene(mesh: Mesh):
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    vertices, faces = mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32)
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))
    return scene


def _reference_cast(rig, mesh: Mesh):
    """Open3D's ray caster on rays from DivisionCamera.pixel_rays: an independent renderer reference.

    Returns per camera (face index or -1, barycentrics (u, v) for (1-u-v) v0 + u v1 + v v2, unit
    world ray directions), each over the H x W pixel centres.
    """
    import open3d as o3d
    scene = _open3d_scene(mesh)
    ys, xs = np.mgrid[0:H, 0:W]
    pixels = np.stack([xs, ys], -1).reshape(-1, 2).astype(np.float64)
    out = []
    for cam in rig.cameras:
        directions = cam.pixel_rays(pixels) @ cam.T_cam_world[:3, :3]
        origin = np.broadcast_to(cam.pinhole().centre_world, directions.shape)
        hit = scene.cast_rays(o3d.core.Tensor(np.concatenate([origin, directions], 1).astype(np.float32)))
        ids = hit["primitive_ids"].numpy().astype(np.int64)
        ids[ids == 4294967295] = -1
        out.append((ids.reshape(H, W), hit["primitive_uvs"].numpy().reshape(H, W, 2), directions.reshape(H, W, 3)))
    return out


def test_rig_is_maxi_marvin_like_with_resolution_independent_field_of_view(rig):
    assert len(rig) == 15 and rig.names[0] == "cam_00" and rig.names[-1] == "cam_14"
    centres = rig.centres()
    heights = np.unique(np.round(centres[:, 2], 2))
    assert len(heights) == 3 and all(np.sum(np.round(centres[:, 2], 2) == h) == 5 for h in heights)
    radii = np.linalg.norm(centres[:, :2], axis=1)
    assert np.all((radii > 0.8) & (radii < 1.2))
    azimuths = np.sort(np.degrees(np.arctan2(centres[:, 1], centres[:, 0])) % 360)
    assert np.diff(azimuths).min() > 15, "the three layers' azimuths must interleave"
    for cam in rig.cameras:
        assert 0.012 <= cam.focus_m <= 0.016 * 1.01 and cam.kappa_per_m2 < -100
        assert cam.sx_m == cam.sy_m == pytest.approx(8.8e-3 / W)
        assert abs(cam.cx_px - (W - 1) / 2) < 2 and abs(cam.cy_px - (H - 1) / 2) < 2
    # Twice the resolution: the same world point lands on the same spot of the image.
    big = make_rig(2 * W, 2 * H)
    points = _scene(GrowthParams(seed=0), 20).plant_only().vertices
    for small_cam, big_cam in zip(rig.cameras, big.cameras):
        doubled = (small_cam.project(points)[0] + 0.5) * 2 - 0.5
        np.testing.assert_allclose(doubled, big_cam.project(points)[0], atol=1e-9)


def test_every_plant_point_of_every_day_is_in_front_of_and_inside_every_camera(rig):
    for seed in (0, 1):
        params = GrowthParams(seed=seed)
        for day in range(0, DAYS, 4):
            points = _scene(params, day).plant_only().vertices
            assert rig.points_in_front(points, min_depth_m=0.5).all()
            for cam in rig.cameras:
                px, _ = cam.project(points)
                inside = (px[:, 0] > -0.5) & (px[:, 0] < W - 0.5) & (px[:, 1] > -0.5) & (px[:, 1] < H - 0.5)
                assert inside.all(), f"seed {seed} day {day}: plant leaves {cam.name}'s image"


@wp.kernel
def _division_rays_kernel(cam: DivisionIntrinsics, out: wp.array2d(dtype=wp.vec3)):
    i, j = wp.tid()
    out[i, j] = division_ray(cam, wp.float32(j), wp.float32(i))


def test_kernel_rays_are_the_division_model_rays():
    cam = DivisionCamera("strong", W, H, 0.0125, -4000.0, 1.1e-4, 1.0e-4, 50.3, 37.8, np.eye(4))
    k = DivisionIntrinsics()
    k.focus, k.kappa, k.sx, k.sy, k.cx, k.cy = cam.focus_m, cam.kappa_per_m2, cam.sx_m, cam.sy_m, cam.cx_px, cam.cy_px
    out = wp.empty((H, W), dtype=wp.vec3, device="cpu")
    wp.launch(_division_rays_kernel, dim=(H, W), inputs=[k], outputs=[out], device="cpu")
    ys, xs = np.mgrid[0:H, 0:W]
    reference = cam.pixel_rays(np.stack([xs, ys], -1).reshape(-1, 2).astype(np.float64)).reshape(H, W, 3)
    np.testing.assert_allclose(out.numpy(), reference, atol=2e-7)
    # The distortion matters here: a pinhole ray would be off by far more than the tolerance.
    pinhole = np.stack([(xs - cam.cx_px) * cam.sx_m, (ys - cam.cy_px) * cam.sy_m, np.full(xs.shape, cam.focus_m)], -1)
    pinhole /= np.linalg.norm(pinhole, axis=-1, keepdims=True)
    assert np.abs(pinhole - reference).max() > 1e-3


def test_render_matches_open3d_reference_and_masks_exclude_the_pot(rig):
    params = GrowthParams(seed=5)
    scene = _scene(params, 12)
    shading = Shading(samples_per_axis=1)
    images, masks = render_day(rig, scene, "cpu", shading)
    assert images.shape == (15, H, W, 3) and images.dtype == np.uint8 and masks.shape == (15, H, W)
    light = np.asarray(shading.light_dir) / np.linalg.norm(shading.light_dir)
    normals = scene.face_normals()
    plant = scene.plant_faces
    for c, (ids, uv, directions) in enumerate(_reference_cast(rig, scene)):
        hit = ids >= 0
        reference_mask = hit & plant[np.maximum(ids, 0)]
        disagree = (masks[c] != reference_mask).sum()
        assert disagree <= 2, f"camera {c}: {disagree} of {reference_mask.sum()} mask pixels differ"
        pot_pixels = hit & ~plant[np.maximum(ids, 0)]
        assert pot_pixels.sum() > 20 and masks[c][pot_pixels].mean() < 0.01, f"camera {c}: pot in the mask"
        # Reference shading: barycentric vertex colour, two-sided Lambert + ambient, background on a miss.
        f = scene.faces[np.maximum(ids, 0)]
        w = np.stack([1 - uv[..., 0] - uv[..., 1], uv[..., 0], uv[..., 1]], -1)
        albedo = np.einsum("hwk,hwkc->hwc", w, scene.colors[f].astype(np.float64))
        n = normals[np.maximum(ids, 0)]
        n = np.where((np.sum(n * directions, -1) > 0)[..., None], -n, n)
        shade = shading.ambient + (1 - shading.ambient) * np.maximum(n @ light, 0.0)
        colour = np.where(hit[..., None], albedo * shade[..., None], shading.background_rgb)
        expected = np.round(np.clip(colour, 0, 1) * 255)
        close = np.abs(images[c].astype(np.float64) - expected).max(-1) <= 2
        assert close.mean() > 0.999, f"camera {c}: only {close.mean():.3f} of the pixels match the reference"


# ------------------------------------------------------------------------------------------- dataset
def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_generate_writes_a_valid_deterministic_dataset(tmp_path):
    import cv2
    from plyfile import PlyData

    from growsplat.data import load_plant
    from growsplat.io.halcon import read_halcon_rig

    a = generate(tmp_path / "a", 3, W, H, seed=11, device="cpu")
    b = generate(tmp_path / "b", 3, W, H, seed=11, device="cpu")
    c = generate(tmp_path / "c", 3, W, H, seed=12, device="cpu")
    files_a, files_b, files_c = _files(a), _files(b), _files(c)
    assert files_a == files_b, "same seed and size must give byte-identical files"
    flows = sorted(name for name in files_a if name.endswith("_flow.npz"))
    assert len(flows) == 2 and all(files_a[name] == files_b[name] for name in flows)
    pngs = [name for name in files_a if name.endswith(".png")]
    assert len(pngs) == 3 * 15 * 2
    day0 = sorted(name for name in files_a if name.endswith("images/cam_00.png"))[0].split("/")[0]
    day0_c = sorted(name for name in files_c if name.endswith("images/cam_00.png"))[0].split("/")[0]
    assert all(files_a[f"{day0}/images/{n}.png"] != files_c[f"{day0_c}/images/{n}.png"] for n in make_rig(W, H).names)

    plant = load_plant(a)
    assert len(plant.days) == 3 and len(plant.rig) == 15 and all(d.points_path is not None for d in plant.days)
    written = read_halcon_rig(a / "calibration")
    for cam_file, cam in zip(written.cameras, make_rig(W, H).cameras):
        np.testing.assert_allclose(cam_file.T_cam_world, cam.T_cam_world, atol=1e-12)
        intrinsics = lambda c: (c.focus_m, c.kappa_per_m2, c.sx_m, c.cx_px, c.cy_px)  # noqa: E731
        assert intrinsics(cam_file) == pytest.approx(intrinsics(cam), rel=1e-12)

    truth = read_ground_truth(a)
    assert [d.date for d in truth] == [d.date for d in plant.days]
    records = json.loads((a / "ground_truth.json").read_text())["days"]
    assert "flow_from_previous" not in records[0] and truth[0].flow_from_previous_path is None
    growth, n = GrowthParams(seed=11), SyntheticConfig().points_per_day
    for older, newer in zip(truth, truth[1:]):
        assert newer.flow_from_previous_path == a / f"ground_truth/{older.date}_{newer.date}_flow.npz"
        assert str(newer.flow_from_previous_path.relative_to(a)) in flows
        with np.load(newer.flow_from_previous_path) as data:
            assert sorted(data.files) == ["moved", "organ", "points"]
        points, moved, organ = read_flow(newer.flow_from_previous_path)
        assert points.shape == moved.shape == (n, 3) and organ.shape == (n,)
        assert points.dtype == moved.dtype == np.float32 and organ.dtype == np.int32
        # Each file in its own day's rig frame: back in P, they are material_flow's points.
        rng = stream_rng(growth, STREAM_FLOW, older.day_index)
        expected = material_flow(growth, older.day_index, newer.day_index, n, rng)
        back = transform_points(invert_transform(older.T_rig_plant), points.astype(np.float64))
        np.testing.assert_allclose(back, expected["points"], atol=1e-6)
        back = transform_points(invert_transform(newer.T_rig_plant), moved.astype(np.float64))
        np.testing.assert_allclose(back, expected["moved"], atol=1e-6)
        np.testing.assert_array_equal(organ, expected["organ"])
    for earlier, later in zip(truth, truth[1:]):
        assert earlier.plant_height_m < later.plant_height_m and earlier.leaf_area_m2 < later.leaf_area_m2
    for day in truth:
        mask = cv2.imread(str(a / day.date / "masks" / "cam_00.png"), cv2.IMREAD_UNCHANGED)
        assert mask.ndim == 2 and set(np.unique(mask)) == {0, 255}
        mesh = read_mesh_ply(day.mesh_path)
        assert plant_height_m(mesh) == pytest.approx(day.plant_height_m, abs=1e-12)
        assert leaf_area_m2(mesh) == pytest.approx(day.leaf_area_m2, rel=1e-12)
        in_rig = transform_points(day.T_rig_plant, mesh.vertices)
        assert written.points_in_front(in_rig, min_depth_m=0.5).all()
        # points.ply: noisy samples of the plant surface in the rig frame, with ~1% outliers.
        vertex = PlyData.read(str(a / day.date / "points.ply"))["vertex"]
        cloud = np.stack([vertex[k] for k in "xyz"], 1).astype(np.float64)
        in_plant_frame = transform_points(invert_transform(day.T_rig_plant), cloud)
        distance = _distance_to_surface(mesh.plant_only(), in_plant_frame)
        near = (distance < 0.004).mean()
        assert 0.97 < near < 0.998, f"{day.date}: {near:.4f} of points.ply within 4 mm of the plant"
        # The organs file: points.ply's points in the same order, each with its organ id.
        labelled, organ = read_labelled_cloud_ply(day.organs_path)
        plain = read_cloud(a / day.date / "points.ply")
        np.testing.assert_array_equal(labelled.points, plain.points)
        np.testing.assert_array_equal(labelled.colors, plain.colors)
        expected = organ_truth(GrowthParams(seed=11), day.day_index)
        assert set(np.unique(organ)) == {UNASSIGNED, STEM} | {leaf["id"] for leaf in expected["leaves"]}
        assert day.stem == expected["stem"] and day.leaves == expected["leaves"]
        np.testing.assert_array_equal(day.internode_lengths_m, expected["internode_lengths_m"])
        assert sum(leaf["area_m2"] for leaf in day.leaves) == pytest.approx(day.leaf_area_m2, rel=1e-12)
        assert len(day.leaves) == day.leaf_count


def _distance_to_surface(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    import open3d as o3d
    return _open3d_scene(mesh).compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def test_ground_truth_puts_the_plant_where_its_masks_are(tmp_path):
    """Read back from disk (HALCON rig, mesh PLY, T_rig_plant, mask PNG): plant points that a camera
    sees first, projected by DivisionCamera.project to within 0.05 px of a pixel centre, lie on mask
    pixels (but for silhouette slivers); with another day's placement most do not; pot points never do."""
    import open3d as o3d
    from growsplat.io.halcon import read_halcon_rig
    from growsplat.io.images import read_mask

    width, height = 4 * W, 4 * H
    growth = GrowthParams(seed=6, first_capture_age_days=25.0)
    config = SyntheticConfig(growth=growth, shading=Shading(samples_per_axis=1))
    out = generate(tmp_path / "p", 1, width, height, seed=6, device="cpu", config=config)
    rig = read_halcon_rig(out / "calibration")
    (day,) = read_ground_truth(out)
    mesh = read_mesh_ply(day.mesh_path).transformed(day.T_rig_plant)
    scene = _open3d_scene(mesh)
    points, _, _ = sample_surface(mesh, 300000, np.random.default_rng(0), plant_only=False)
    moved = transform_points(placement(growth, 1) @ invert_transform(day.T_rig_plant), points)
    hits, misplaced = [], []
    for cam in rig.cameras:
        mask = read_mask(out / day.date / "masks" / f"{cam.name}.png")
        px = cam.project(points)[0]
        pixel = np.rint(px).astype(int)
        inside = (pixel[:, 0] >= 0) & (pixel[:, 0] < width) & (pixel[:, 1] >= 0) & (pixel[:, 1] < height)
        near = inside & np.all(np.abs(px - pixel) < 0.05, axis=1)
        q, pixel, q_moved = points[near], pixel[near], moved[near]
        centre = cam.pinhole().centre_world
        distance = np.linalg.norm(q - centre, axis=1)
        rays = np.concatenate([np.broadcast_to(centre, q.shape), (q - centre) / distance[:, None]], 1)
        hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
        visible = np.abs(hit["t_hit"].numpy() - distance) < 1e-4
        face = np.where(visible, hit["primitive_ids"].numpy().astype(np.int64), 0)
        plant, pot = visible & mesh.plant_faces[face], visible & ~mesh.plant_faces[face]
        assert plant.sum() > 300 and pot.sum() > 300
        in_mask = mask[pixel[:, 1], pixel[:, 0]]
        moved_px = np.clip(np.rint(cam.project(q_moved[plant])[0]).astype(int), 0, [width - 1, height - 1])
        hits.append(in_mask[plant].mean())
        misplaced.append(mask[moved_px[:, 1], moved_px[:, 0]].mean())
        assert in_mask[pot].mean() < 0.01, f"{cam.name}: pot in the mask"
    assert min(hits) > 0.93 and np.mean(hits) > 0.97, f"plant points on mask pixels per camera: {np.round(hits, 3)}"
    assert max(misplaced) < 0.8 and np.mean(misplaced) < 0.6, f"with a wrong placement: {np.round(misplaced, 3)}"


def test_synth_command(tmp_path):
    from growsplat.cli import main

    out = tmp_path / "plant"
    small = ["--res", "32", "24", "--device", "cpu"]
    assert main(["synth", str(out), "--days", "2", "--seed", "3", *small]) == 0
    assert len(list(out.glob("*/images/cam_*.png"))) == 30 and (out / "ground_truth.json").is_file()
    assert main(["synth", str(out), "--days", "2", "--seed", "3", *small]) == 1, "refuses a non-empty folder"
    assert main(["synth", str(out), "--days", "2", "--seed", "3", *small, "--overwrite"]) == 0
    assert main(["synth", str(out), "--days", "1", "--seed", "3", *small, "--overwrite"]) == 1, "stale day kept"


@case
def synthetic_parity(device: str) -> dict[str, np.ndarray]:
    images, masks = render_day(make_rig(W, H), _scene(GrowthParams(seed=9), 15), device)
    return {"images": images, "masks": masks}


@pytest.mark.cuda
def test_cuda_render_matches_cpu():
    cpu, gpu = cpu_results("synthetic_parity"), synthetic_parity("cuda")
    assert (cpu["masks"] != gpu["masks"]).sum() <= 0.001 * cpu["masks"].size
    assert np.abs(cpu["images"].astype(int) - gpu["images"].astype(int)).mean() < 0.5
