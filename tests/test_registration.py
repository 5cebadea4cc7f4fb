"""Registration across growth on the synthetic plant (ground truth from the generator), CLI and chain.

``test_ten_day_chain_within_half_a_degree_and_half_a_percent`` checks the accuracy target (every
pair and the composed chain within 0.5 deg and 0.5 % of the plant height) where BENCHMARKS.md
says it is met: 20 000 points a day, 0.5 mm noise, on two seeds (at 10 000 points / 1 mm it is not,
and nothing here claims it). The other bounds sit at about twice what each test measured (stated
beside it), on sparse 3000-point clouds.
"""

import dataclasses
import functools
import json
import subprocess
import sys

import numpy as np
import pytest

from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform, make_transform, rot_z, rotvec_to_rotmat, transform_error
from growsplat.io.cloud_io import read_cloud, write_cloud_ply
from growsplat.register.coarse import CoarseConfig
from growsplat.register.frame import plant_frame, stem_frame_near
from growsplat.register.pair import PairChecks, PairConfig, pair_checks, register_pair
from growsplat.register.result import RegistrationResult
from growsplat.register.sequence import register_sequence, write_transforms
from growsplat.synthetic import (
    REALISM,
    GrowthParams,
    SyntheticConfig,
    day_point_cloud,
    motion_yaw,
    placement,
    plant_height_m,
    plant_mesh,
    stance,
)
from growsplat.synthetic.realism import with_motion

CONFIG = PairConfig()


@functools.cache
def synthetic_days(seed: int) -> list:
    """Four synthetic capture days in their rig frames: (cloud, T_rig_plant, plant height); one
    sampling per seed for the whole module (the registrations do not change their clouds)."""
    params = GrowthParams(seed=seed)
    config = SyntheticConfig(growth=params, points_per_day=3000, point_noise_m=0.0005)
    out = []
    for d in range(4):
        mesh = plant_mesh(params, d)
        T = placement(params, d)
        pts, colors = day_point_cloud(mesh.transformed(T), config, np.random.default_rng(10 + d))
        out.append((Cloud(pts.astype(np.float64), colors.astype(np.float64)), T, plant_height_m(mesh)))
    return out


@pytest.fixture(scope="module")
def days():
    return synthetic_days(3)


@pytest.mark.parametrize("seed", [3, 4])
def test_consecutive_days_register_despite_growth_and_random_yaw_into_a_world_frame_at_the_stem_base(seed):
    # Sparse clouds (3000 points): each pair measured on seeds 3-5 at most 0.24 deg and 0.39 % of
    # the height (the rig frame's origin is at the pot), so the bounds leave a 2x margin. W measured
    # on seeds 3 / 4: its origin 0.80 / 0.51 mm from the true stem base, its +z 2.32 / 1.64 deg from
    # the stem (the first day's stem fit on 3000 points), the chain to each day at most 0.14 / 0.26
    # deg and 0.38 / 0.34 % of the height: the chain's bounds are the pairs'.
    days = synthetic_days(seed)
    seq = register_sequence([d[0] for d in days], [f"day{i}" for i in range(len(days))], CONFIG)
    T_W_rig0 = seq.days[0].T_W_k
    D = T_W_rig0 @ days[0][1]  # plant frame of day 0 into W: a pure yaw if W is right
    assert np.linalg.norm(D[:3, 3]) < 0.002
    assert np.degrees(np.arccos(np.clip(D[2, 2], -1, 1))) < 3.0
    for k in range(1, len(days)):
        (_, T_o, _), (_, T_n, height) = days[k - 1], days[k]
        day = seq.days[k]
        assert day.ok and day.prev == f"day{k - 1}", day.reason
        rot, t = transform_error(day.T_prev_k, T_o @ invert_transform(T_n))
        assert rot < 0.5 and t < 0.008 * days[k - 1][2], (rot, t / days[k - 1][2])
        assert day.checks["coverage"]["value"] > 0.8  # the coarse winner's coverage of the older plant
        T_0k = invert_transform(T_W_rig0) @ day.T_W_k
        rot, t = transform_error(T_0k, days[0][1] @ invert_transform(T_n))
        assert rot < 0.5 and t < 0.008 * height, (rot, t / height)


def test_the_phyllotaxis_alias_is_told_apart_by_the_leaf_bases():
    # Seed 101, days 0 and 3 (5 days apart, 3 -> 4 leaves): turned by about the divergence angle the
    # older leaves lie on the newer plant's next leaves, and the search and the fine step ended
    # there, 130.4 deg off, passed with fitness 0.79. The leaf bases (where the leaves leave the
    # stem) fit only at the right turn: measured 0.61 deg / 0.66 % of the height, fitness 0.97,
    # leaf-base ratio 1.32; the bounds leave a 2x margin.
    clouds = synthetic_days(101)
    (older, T_o, height), (newer, T_n, _) = clouds[0], clouds[3]
    result = register_pair(newer, older, CONFIG)
    rot, t = transform_error(result.T_target_source, T_o @ invert_transform(T_n))
    assert result.ok, result.reason
    assert rot < 1.2 and t < 0.015 * height, (rot, t / height)
    assert result.checks["leaf_bases"]["value"] > 1.0


def test_a_moving_plant_registers_where_the_plant_stands():
    # Seed 101 with realism real's motion (each leaf turned by its own few degrees a day, a sway),
    # days 1 -> 2: the leaves' mean turn moves the plant 2.2 deg about its stem against its pot, and
    # the pot is not in the clouds, so the answer is the plant's turn (GroundTruthDay.T_rig_stance):
    # measured 0.39 deg / 0.27 % of the height from it (2.57 deg from the pot's); 2x margin.
    params = with_motion(GrowthParams(seed=101), REALISM["real"])
    config = SyntheticConfig(growth=params, points_per_day=3000, point_noise_m=0.0005)
    days = []
    for d in (1, 2):
        mesh, T = plant_mesh(params, d), placement(params, d)
        pts, colors = day_point_cloud(mesh.transformed(T), config, np.random.default_rng(10 + d))
        days.append((Cloud(pts.astype(np.float64), colors.astype(np.float64)), stance(T, motion_yaw(params, d)),
                     plant_height_m(mesh)))
    (older, S_o, _), (newer, S_n, height) = days
    assert abs(np.degrees(motion_yaw(params, 2) - motion_yaw(params, 1))) > 2.0
    result = register_pair(newer, older, CONFIG)
    rot, t = transform_error(result.T_target_source, S_o @ invert_transform(S_n))
    assert result.ok, result.reason
    assert rot < 0.8 and t < 0.006 * height, (rot, t / height)


@pytest.mark.parametrize("seed", [0, 2])
def test_ten_day_chain_within_half_a_degree_and_half_a_percent(seed):
    # 20 000 points a day with 0.5 mm noise (a rig cloud of a 7-15 cm seedling); the chain composes
    # nine registrations, so its error is what a breeder's growth curve sees on day 10. The bound is
    # the target itself; measured (2026-12-17) worst pair 0.15 / 0.22 deg and 0.22 / 0.23 %, chain
    # 0.17 / 0.25 deg and 0.39 / 0.36 % on seeds 0 / 2.
    params = GrowthParams(seed=seed)
    config = SyntheticConfig(growth=params, points_per_day=20000, point_noise_m=0.0005)
    clouds, poses, heights = [], [], []
    for d in range(10):
        mesh = plant_mesh(params, d)
        poses.append(placement(params, d))
        pts, colors = day_point_cloud(mesh.transformed(poses[-1]), config, np.random.default_rng(1000 * seed + d))
        clouds.append(Cloud(pts.astype(np.float64), colors.astype(np.float64)))
        heights.append(plant_height_m(mesh))
    seq = register_sequence(clouds, [f"day{d}" for d in range(10)])
    errors = []
    for k in range(1, 10):
        assert seq.days[k].ok and seq.days[k].prev == f"day{k - 1}", seq.days[k].reason
        pair = transform_error(seq.days[k].T_prev_k, poses[k - 1] @ invert_transform(poses[k]))
        chain = transform_error(invert_transform(seq.days[0].T_W_k) @ seq.days[k].T_W_k,
                                poses[0] @ invert_transform(poses[k]))
        errors.append((pair[0], pair[1] / heights[k], chain[0], chain[1] / heights[k]))
    errors = np.array(errors)
    assert errors[:, [0, 2]].max() < 0.5 and errors[:, [1, 3]].max() < 0.005, errors


def test_unrelated_cloud_fails_and_chain_continues(days, tmp_path):
    rng = np.random.default_rng(0)
    blob = Cloud(rng.normal(0, 0.05, (3000, 3)) * [1.0, 0.2, 0.02] + [0.3, 0, 0.0])
    clouds = [days[0][0], blob, days[1][0]]
    seq = register_sequence(clouds, ["a", "b", "c"], CONFIG)
    assert not seq.days[1].ok and seq.days[1].T_W_k is None and seq.days[1].reason
    assert seq.days[2].ok and seq.days[2].prev == "a"
    write_transforms(tmp_path / "transforms.json", seq)
    data = json.loads((tmp_path / "transforms.json").read_text())
    assert [d["ok"] for d in data["days"]] == [True, False, True]
    assert data["days"][1]["T_W_k"] is None and len(data["days"][2]["T_W_k"]) == 4


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "growsplat.cli", *map(str, args)], capture_output=True, text=True)


def test_align_cli_millimetres_text_and_exit_code_2(days, tmp_path):
    (older, T_o, height), (newer, T_n, _) = days[1], days[2]
    # Millimetre text files with 0..255 colours: the same answer, scaled.
    for path, cloud in ((tmp_path / "new.xyzrgb", newer), (tmp_path / "old.xyzrgb", older)):
        np.savetxt(path, np.c_[cloud.points * 1000.0, np.round(cloud.colors * 255)], fmt="%.4f")
    out = run_cli("align", tmp_path / "new.xyzrgb", tmp_path / "old.xyzrgb", "--json", tmp_path / "r.json")
    assert out.returncode == 0, out.stderr
    T = np.array(json.loads((tmp_path / "r.json").read_text())["transform"])
    T_m = T.copy()
    T_m[:3, 3] /= 1000.0
    rot, t = transform_error(T_m, T_o @ invert_transform(T_n))
    # Level auto between files takes the axis path and solves the tilt from the two stem fits
    # and the fine step: measured 1.49 deg / 1.11 % (the rig levels reach 0.24 deg / 0.31 % here).
    assert rot < 2.5 and t < 0.02 * height, (rot, t / height)
    write_cloud_ply(tmp_path / "blob.ply", Cloud(np.random.default_rng(1).normal(0, 0.05, (2000, 3)) * [1, 0.2, 0.02]))
    bad = run_cli("align", tmp_path / "blob.ply", tmp_path / "old.xyzrgb")
    assert bad.returncode == 2 and "failed its checks" in bad.stderr and bad.stdout == ""


def test_align_json_says_path_confidence_and_checks(days, tmp_path):
    (older, _, _), (newer, _, _) = days[1], days[2]
    write_cloud_ply(tmp_path / "new.ply", newer)
    write_cloud_ply(tmp_path / "old.ply", older)
    out = run_cli("align", tmp_path / "new.ply", tmp_path / "old.ply")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["path"] == "axis"  # upright rig clouds: both stems near +z
    assert 0.0 < result["confidence"] <= 1.0
    assert set(result["checks"]) == {"coverage", "temporal_bound", "fitness", "fine_shift", "base_offset",
                                     "leaf_bases"}
    assert all(c["ok"] for c in result["checks"].values())


def test_a_pose_off_the_stem_base_is_refused_with_its_reason(days):
    # The newer plant lifted by half its height on a conveyor that keeps the pot's height: no pose
    # that keeps the base covers the older plant, so every answer is wrong and must be refused.
    (older, _, height), (newer, _, _) = days[1], days[2]
    lifted = newer.transformed(make_transform(np.eye(3), [0.0, 0.0, 0.5 * height]))
    result = register_pair(lifted, older, CONFIG)
    assert not result.ok and "failed checks" in result.reason
    failed = {name for name, c in result.checks.items() if not c["ok"]}
    assert failed & {"coverage", "fitness", "base_offset", "fine_shift"}, result.checks


def test_free_path_registers_clouds_in_unrelated_frames(days):
    # The newer cloud turned 70 deg off the vertical (no shared up direction): "auto" finds no stem
    # near +z that passes the checks and takes the frame-free path. Its 6-DoF ICP has no growth
    # nuisance, so its bound is growth's bias on a seedling (1.8 deg / 2.1 % measured), not 0.5 %.
    (older, T_o, height), (newer, T_n, _) = days[2], days[3]
    T_place = make_transform(rotvec_to_rotmat(np.radians(70.0) * np.array([0.8, -0.6, 0.0])) @ rot_z(2.0),
                             [0.3, -0.1, 0.2])
    result = register_pair(newer.transformed(T_place), older, PairConfig(level="auto"))
    assert result.ok and result.path == "free", result.reason
    centroid = newer.points.mean(axis=0)
    T_true = T_o @ invert_transform(T_n)
    rot, _ = transform_error(result.T_target_source @ T_place, T_true)
    moved = np.linalg.norm((result.T_target_source @ T_place)[:3, :3] @ centroid + (result.T_target_source @ T_place)[:3, 3]
                           - (T_true[:3, :3] @ centroid + T_true[:3, 3]))
    assert rot < 3.0 and moved < 0.03 * height, (rot, moved / height)


def test_large_clouds_are_downsampled_to_the_same_answer(days):
    (older, _, height), (newer, _, _) = days[1], days[2]
    full = register_pair(newer, older, CONFIG)
    small = register_pair(newer, older, PairConfig(max_points=1500))
    rot, t = transform_error(small.T_target_source, full.T_target_source)
    # measured 0.24 deg / 0.60 % (seed 3), 0.08 deg / 0.29 % (seed 4): two answers within each's error
    assert small.ok and rot < 1.0 and t < 0.01 * height, (rot, t / height)


def test_plant_frame_finds_stem_base(days):
    for cloud, T, height in days:
        frame = plant_frame(cloud)
        assert np.linalg.norm(frame.base - T[:3, 3]) < 0.03 * height + 0.001


def test_feature_hypotheses_join_the_search(days):
    import open3d  # noqa: F401 - a hard dependency: a broken install fails here, it is not skipped
    from growsplat.register.coarse import feature_hypotheses

    (older, T_o, height), (newer, T_n, _) = days[1], days[2]
    found = feature_hypotheses(older, newer, 0.004, 1000, np.random.default_rng(0))
    assert len(found) == 2 and all(np.isfinite(T).all() and abs(np.linalg.det(T[:3, :3]) - 1) < 1e-6 for T in found)
    config = PairConfig(coarse=CoarseConfig(use_features=True))
    result = register_pair(newer, older, config, rng=np.random.default_rng(0))
    rot, t = transform_error(result.T_target_source, T_o @ invert_transform(T_n))
    assert result.ok and rot < 0.5 and t < 0.008 * height, (rot, t / height)  # measured 0.24 deg / 0.31 %


def test_stem_frame_near_the_hint_moves_with_the_cloud(days):
    """A tilted placement moves the hinted frame with the cloud (the single-pass frame would keep
    the hint's direction, 4 deg off), and the stem base is found. The axis is the stem's to 0.3-2.8
    deg on days 0, 1 and 3 and follows a petiole on day 2 (11.6 deg): why level "axis" is
    not the default where the hint is right."""
    T_move = make_transform(rotvec_to_rotmat([0.05, -0.04, 0.0]) @ rot_z(1.1), [0.02, -0.03, 0.004])
    for cloud, T, height in days:
        frame = stem_frame_near(cloud, (0.0, 0.0, 1.0))
        moved = stem_frame_near(cloud.transformed(T_move), (0.0, 0.0, 1.0))
        np.testing.assert_allclose(moved.T_cloud_plant(), T_move @ frame.T_cloud_plant(), atol=1e-9)
        assert np.linalg.norm(frame.base - T[:3, 3]) < 0.03 * height + 0.001
        assert np.degrees(np.arccos(frame.axis @ T[:3, 2])) < 15.0


def test_cloud_io_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    n = rng.normal(size=(50, 3))
    cloud = Cloud(rng.random((50, 3)), rng.random((50, 3)), n / np.linalg.norm(n, axis=1, keepdims=True))
    write_cloud_ply(tmp_path / "c.ply", cloud)
    back = read_cloud(tmp_path / "c.ply")
    np.testing.assert_array_equal(back.points, cloud.points)
    np.testing.assert_allclose(back.colors, np.round(cloud.colors * 255) / 255)
    np.testing.assert_allclose(back.normals, cloud.normals, atol=1e-6)
    (tmp_path / "c.xyz").write_text("# x y z\n1 2 3\n4,5,6\n")
    np.testing.assert_array_equal(read_cloud(tmp_path / "c.xyz").points, [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "bad.xyz").write_text("1 2\n")
    with pytest.raises(ValueError, match="bad.xyz"):
        read_cloud(tmp_path / "bad.xyz")


def test_yaw_search_is_exhaustive_about_the_axis(days):
    # A pure re-placement of the same day (no growth) at a large yaw: the search must find it.
    cloud = days[2][0]
    T = make_transform(rot_z(np.radians(137.0)), [0.02, -0.03, 0.0])
    result = register_pair(cloud.transformed(T), cloud, CONFIG)
    rot, t = transform_error(result.T_target_source, invert_transform(T))
    assert result.ok and rot < 0.5 and t < 0.001


def test_a_rig_needs_more_of_the_older_plant_matched_than_files_do():
    # On a rig the older plant lies nearly all inside the newer one (right answers' fitness 0.75 and
    # up, BENCHMARKS.md); between files partial views share less (right real maize pairs 0.44-0.80).
    coarse = RegistrationResult(np.eye(4), 1.0, 0.0, candidates=[{"score": 0.9, "allowed": True, "T": np.eye(4).tolist()}])
    for fitness, rig, ok in ((0.5, True, False), (0.75, True, True), (0.5, False, True), (0.25, False, False)):
        fit = pair_checks(coarse, np.eye(4), fitness, 0.1, CONFIG, rig=rig)["fitness"]
        assert fit["ok"] is ok and fit["value"] == fitness, (fitness, rig, fit)
        assert fit["limit"] == (CONFIG.checks.min_fitness if rig else CONFIG.checks.min_fitness_files)


def test_an_answer_the_growth_sectors_edges_decide_is_refused(days):
    # Run again from its answer with the growth sectors' edges moved by 1/4, 1/2 and 3/4 of a
    # sector, the growth step turns this right answer by 0.15 deg and carries the older centroid
    # by a few thousandths of the plant (still sampled plants: at most 0.46 deg and 0.0029 sizes;
    # the wrong trained answers the checks are for: 7.2 deg, and 0.013-0.014 sizes at turns of
    # 1.6-2.5 deg, under the turn's limit, BENCHMARKS.md). Below that spread the limits refuse the
    # same answer, by the checks' names.
    (older, _, _), (newer, _, _) = days[1], days[2]
    result = register_pair(newer, older, CONFIG)
    turn, shift = result.checks["sector_spread"], result.checks["sector_shift"]
    assert result.ok and 0.0 < turn["value"] < 0.5 * turn["limit"], turn
    assert 0.0 < shift["value"] < 0.5 * shift["limit"], shift
    strict = dataclasses.replace(CONFIG, checks=PairChecks(max_sector_spread_deg=0.5 * turn["value"],
                                                           max_sector_shift=0.5 * shift["value"]))
    refused = register_pair(newer, older, strict)
    assert not refused.ok and "sector_spread" in refused.reason and "sector_shift" in refused.reason, refused.reason
    np.testing.assert_array_equal(refused.T_target_source, result.T_target_source)


@pytest.mark.parametrize("tilt_deg, lift_m, config", [
    (0.0, 0.0, CONFIG),
    (0.0, 0.004, PairConfig(level="frame")),
    (0.0, 0.004, PairConfig(level="frame", fine="upright")),
    (4.0, 0.004, PairConfig(coarse=CoarseConfig(up=None), level="axis", fine="upright")),
])
def test_answer_does_not_depend_on_where_the_source_stands(days, tilt_deg, lift_m, config):
    # Every step before the optimisation runs in the plants' own frames, so re-placing the source
    # by a motion its levelling leaves free (yaw and a shift across the axis on the conveyor; a
    # lift too when the height is free; a tilt too when no up hint is used) gives the same answer;
    # the others' to rounding, the growth ICP's to how its path runs: its fittest start ends at
    # max_iteration as correspondences switch, and a rounding-level difference in the start steers
    # where (0.0125 deg seen with one install's numpy; 0.079 deg / 0.19 % of the height with numpy
    # 2.4.6, the same start winning in both placements, 117 and 93 iterations).
    # Without an up hint days 1 -> 2 are refused (the stem fit takes a petiole: 169 deg off, fitness
    # 0.17), and a refusal's invariance says little: days 0 -> 1 register (1.95 deg / 1.98 %).
    pair = (days[0], days[1]) if config.coarse.up is None else (days[1], days[2])
    (older, _, height), (newer, _, _) = pair
    tilt = rotvec_to_rotmat(np.radians(tilt_deg) * np.array([0.6, 0.8, 0.0]))
    T_place = make_transform(tilt @ rot_z(np.radians(-118.0)), [0.031, -0.017, lift_m])
    first = register_pair(newer, older, config)
    moved = register_pair(newer.transformed(T_place), older, config)
    assert first.ok and moved.ok, (first.reason, moved.reason)
    rot, t = transform_error(moved.T_target_source @ T_place, first.T_target_source)
    rot_tol_deg, t_tol = (0.15, 3e-3) if config.fine == "growth" else (1e-5, 1e-5)
    assert rot < rot_tol_deg and t < t_tol * height, (rot, t / height)


def test_real_maize_registers_the_same_under_re_placement(shared_data):
    # A real growth pair (8 days, phone captures, each in its own frame): its stem fits from
    # different starts oscillate within a degree, and before their mean was taken a 2 deg tilt
    # flipped which one was nearest the hint, and the answer by 7 deg (the first placement here).
    folder = shared_data / "corn_plants_04_12"
    older, newer = (read_cloud(folder / f"plant04_2023-02-{d}.xyzrgb") for d in (15, 23))
    config = PairConfig(level="auto")
    reference = register_pair(newer, older, config)
    assert reference.ok and reference.path == "axis", reference.reason
    centroid = newer.points.mean(axis=0)
    height = np.ptp(np.percentile(older.points[:, 2], [1, 99]))
    for rotvec, yaw, shift in (([0.0748, 0.0013, 0.0], 1.985, [-0.002, -0.015, 0.0]),
                                 ([0.0308, -0.0358, 0.0], -2.038, [-0.041, 0.022, 0.01])):
        T_place = make_transform(rotvec_to_rotmat(rotvec) @ rot_z(yaw), shift)
        frame, moved_frame = (stem_frame_near(c, (0.0, 0.0, 1.0)) for c in (newer, newer.transformed(T_place)))
        np.testing.assert_allclose(moved_frame.T_cloud_plant(), T_place @ frame.T_cloud_plant(), atol=1e-9)
        result = register_pair(newer.transformed(T_place), older, config)
        T = result.T_target_source @ T_place
        rot, _ = transform_error(T, reference.T_target_source)
        offset = np.linalg.norm(T[:3, :3] @ centroid + T[:3, 3] - reference.T_target_source[:3, :3] @ centroid
                                - reference.T_target_source[:3, 3])
        assert result.ok and rot < 0.1 and offset < 0.001 * height, (rot, offset / height)
