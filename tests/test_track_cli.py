"""growsplat track on the synthetic plant: the rigid pose and the growth from day 3 to day 4.

SOURCE is day 3's plant sampled at material points (growsplat.synthetic.plant.material_flow, whose
``moved`` is where the same tissue is on day 4), TARGET day 4's plant re-placed by a known yaw and
shift; 3000 points each, so that a run takes about 20 s on two busy cores.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from growsplat.cli import main
from growsplat.cloud import Cloud
from growsplat.deform import DeformationField
from growsplat.geometry import invert_transform, make_transform, rot_z, transform_error, transform_points
from growsplat.io.cloud_io import read_cloud, write_cloud_ply
from growsplat.synthetic.mesh import barycentric_colors, barycentric_points, sample_surface, sample_surface_barycentric
from growsplat.synthetic.plant import GrowthParams, material_flow, plant_height_m, plant_mesh

N_POINTS, N_QUERY = 3000, 300
OLDER_DAY, NEWER_DAY = 3, 4
T_PLACE = make_transform(rot_z(np.radians(40.0)), [0.05, -0.03, 0.01])  # TARGET's placement [m]
OUTPUTS = ("track.json", "source_moved.ply", "deformation.npz", "query_moved.xyz")


def run_main(*argv) -> tuple[int, str, str]:
    """growsplat.cli.main on ``argv`` (str'd): exit code, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def write_points(path, points: np.ndarray) -> None:
    path.write_text("".join(f"{x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in points))


def read_points(path) -> np.ndarray:
    return np.loadtxt(path, ndmin=2)


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """The input files in metres and in millimetres, and the truth."""
    folder = tmp_path_factory.mktemp("track_inputs")
    params = GrowthParams(seed=3)
    older, newer = plant_mesh(params, OLDER_DAY), plant_mesh(params, NEWER_DAY)
    n = N_POINTS + N_QUERY
    flow = material_flow(params, OLDER_DAY, NEWER_DAY, n, np.random.default_rng(1))
    # material_flow's draws are sample_surface_barycentric's: the same generator state gives the
    # same samples, so the faces and weights give each material point its (moving) colour.
    faces, weights = sample_surface_barycentric(older, n, np.random.default_rng(1), plant_only=True)
    assert np.allclose(barycentric_points(older, faces, weights), flow["points"])
    colors = barycentric_colors(older, faces, weights).astype(np.float64)
    source = Cloud(flow["points"][:N_POINTS], colors[:N_POINTS])
    target_points, target_colors, _ = sample_surface(newer, N_POINTS, np.random.default_rng(2))
    target = Cloud(transform_points(T_PLACE, target_points), target_colors.astype(np.float64))
    query = flow["points"][N_POINTS:]
    files = {}
    for unit, scale in (("m", 1.0), ("mm", 1000.0)):
        files[unit] = {"source": folder / f"source_{unit}.ply", "target": folder / f"target_{unit}.ply",
                       "query": folder / f"query_{unit}.xyz"}
        write_cloud_ply(files[unit]["source"], Cloud(source.points * scale, source.colors))
        write_cloud_ply(files[unit]["target"], Cloud(target.points * scale, target.colors))
        write_points(files[unit]["query"], query * scale)
    return {"files": files, "source": source, "query": query, "height": plant_height_m(newer),
            "query_truth": transform_points(T_PLACE, flow["moved"][N_POINTS:])}


@pytest.fixture(scope="module")
def tracked(plant, tmp_path_factory):
    """One run in metres: (exit code, stdout, stderr, output folder)."""
    out = tmp_path_factory.mktemp("track_m") / "out"
    f = plant["files"]["m"]
    return (*run_main("track", f["source"], f["target"], "--out", out, "--query", f["query"], "--device", "cpu"), out)


def test_track_writes_the_pose_the_field_and_the_moved_points(plant, tracked):
    code, stdout, stderr, out = tracked
    assert code == 0, stderr
    assert all((out / name).is_file() for name in OUTPUTS)
    result = json.loads((out / "track.json").read_text())
    assert json.loads(stdout) == result
    assert {"transform", "beta", "max_displacement_m", "mean_displacement_m", "fitness", "inlier_rmse",
            "rigid_fitness", "rigid_inlier_rmse", "nodes", "seconds", "ok", "reason", "units",
            "registration"} <= set(result)
    assert result["ok"] and result["reason"] == ""
    assert {"path", "confidence", "checks"} <= set(result["registration"])
    assert result["seconds"] >= result["growth_seconds"] + result["registration"]["seconds"] - 1e-6
    # The rigid pose: SOURCE -> TARGET is TARGET's placement (measured 0.4 deg, 0.7 mm).
    T = np.array(result["transform"])
    rot, t = transform_error(T, T_PLACE)
    assert rot < 3.0 and t < 0.03 * plant["height"], (rot, t)
    assert 0 < result["mean_displacement_m"] <= result["max_displacement_m"] <= 1.05 * np.sqrt(result["beta"])

    # source_moved.ply: every SOURCE point, in order, colours kept.
    moved = read_cloud(out / "source_moved.ply")
    source = plant["source"]
    assert len(moved) == len(source)
    assert np.array_equal(np.round(moved.colors * 255), np.round(source.colors * 255))
    field = DeformationField.load(out / "deformation.npz")
    assert np.allclose(field.T, T)
    assert np.allclose(moved.points, field.apply(source.points), atol=1e-9)

    # query_moved.xyz: the query's points in order, nearer the true day-4 tissue than T alone
    # (measured 3.1 mm against 6.8 mm mean error).
    query_moved = read_points(out / "query_moved.xyz")
    assert query_moved.shape == (N_QUERY, 3)
    assert np.allclose(query_moved, field.apply(plant["query"]), rtol=0, atol=1e-7)
    rigid_error = np.linalg.norm(transform_points(T, plant["query"]) - plant["query_truth"], axis=1).mean()
    field_error = np.linalg.norm(query_moved - plant["query_truth"], axis=1).mean()
    assert field_error < 0.8 * rigid_error, (field_error, rigid_error)


def test_millimetre_files_give_the_same_answer_and_without_unit_are_refused(plant, tracked, tmp_path):
    code_m, _, _, out_m = tracked
    assert code_m == 0
    f = plant["files"]["mm"]
    refused = tmp_path / "refused"
    code, stdout, stderr = run_main("track", f["source"], f["target"], "--out", refused, "--device", "cpu")
    assert code == 1 and stdout == "" and "--unit mm" in stderr and len(stderr.strip().splitlines()) == 1
    assert not refused.exists()

    out = tmp_path / "mm"
    code, _, stderr = run_main("track", f["source"], f["target"], "--out", out, "--query", f["query"],
                               "--unit", "mm", "--device", "cpu")
    assert code == 0, stderr
    metres, millimetres = (json.loads((o / "track.json").read_text()) for o in (out_m, out))
    assert millimetres["unit"] == "mm"
    T_m, T_mm = np.array(metres["transform"]), np.array(millimetres["transform"])
    assert np.allclose(T_mm[:3, :3], T_m[:3, :3], atol=1e-4)
    assert np.allclose(T_mm[:3, 3], 1000.0 * T_m[:3, 3], atol=0.05)  # 0.05 mm
    for key in ("beta", "max_displacement_m", "mean_displacement_m", "inlier_rmse"):
        assert millimetres[key] == pytest.approx(metres[key], rel=0.02, abs=1e-5), key
    assert millimetres["fitness"] == pytest.approx(metres["fitness"], abs=0.01)
    query_m, query_mm = (read_points(o / "query_moved.xyz") for o in (out_m, out))
    assert np.abs(query_mm - 1000.0 * query_m).mean() < 0.05
    assert np.allclose(read_cloud(out / "source_moved.ply").points,
                       1000.0 * read_cloud(out_m / "source_moved.ply").points, atol=0.5)


def bad_inputs(plant, tmp_path):
    f = plant["files"]["m"]
    (tmp_path / "empty.xyz").write_text("")
    write_points(tmp_path / "few.xyz", plant["source"].points[:10])
    (tmp_path / "bad_query.xyz").write_text("0.01 0.02 0.03\n# a comment\n\n0.01 0.02\n")
    (tmp_path / "word_query.xyz").write_text("0.01 0.02 zero\n")
    # The newer capture in millimetres beside the older in metres.
    write_points(tmp_path / "target_mm.xyz", read_cloud(f["target"]).points * 1000.0)
    return {
        "empty file": ([tmp_path / "empty.xyz", f["target"]], [], "empty.xyz: holds no points"),
        "missing file": ([tmp_path / "nope.ply", f["target"]], [], "nope.ply: no such file"),
        "too few points": ([f["source"], tmp_path / "few.xyz"], [], "10 points, needs at least 50"),
        "short query line": ([f["source"], f["target"]], ["--query", tmp_path / "bad_query.xyz"],
                             "bad_query.xyz: line 4"),
        "bad query number": ([f["source"], f["target"]], ["--query", tmp_path / "word_query.xyz"],
                             "word_query.xyz: line 1"),
        "missing query": ([f["source"], f["target"]], ["--query", tmp_path / "none.xyz"], "none.xyz: no such file"),
        "days zero": ([f["source"], f["target"]], ["--days", "0"], "--days must be a positive"),
        "beta negative": ([f["source"], f["target"]], ["--beta=-1e-4"], "--beta must be a positive"),
        "up zero": ([f["source"], f["target"]], ["--up", "0", "0", "0"], "--up must be a non-zero"),
        "units differ": ([f["source"], tmp_path / "target_mm.xyz"], ["--unit", "mm"], "the same unit"),
    }


CASES = ("empty file", "missing file", "too few points", "short query line", "bad query number", "missing query",
         "days zero", "beta negative", "up zero", "units differ")


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_exit_1_and_writes_nothing(plant, tmp_path, case):
    clouds, options, message = bad_inputs(plant, tmp_path)[case]
    out = tmp_path / "out"
    code, stdout, stderr = run_main("track", *clouds, "--out", out, *options, "--device", "cpu")
    assert code == 1 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("track: "), stderr
    assert not out.exists()


def assert_failed_cleanly(out, code, stdout, stderr, expect: str) -> dict:
    assert code == 2 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in stderr, stderr
    assert sorted(p.name for p in out.iterdir()) == ["track.json"]
    result = json.loads((out / "track.json").read_text())
    assert result["ok"] is False and expect in result["reason"]
    return result


def test_a_cloud_of_no_plant_fails_registration_with_exit_2_and_only_track_json(plant, tmp_path):
    blob = Cloud(np.random.default_rng(1).normal(0, 0.05, (2000, 3)) * [1, 0.2, 0.02])
    write_cloud_ply(tmp_path / "blob.ply", blob)
    out = tmp_path / "out"
    out.mkdir()
    for name in ("source_moved.ply", "deformation.npz", "query_moved.xyz"):  # an earlier run's
        (out / name).write_text("stale")
    f = plant["files"]["m"]
    code, stdout, stderr = run_main("track", f["source"], tmp_path / "blob.ply", "--out", out, "--query", f["query"],
                                    "--level", "frame", "--device", "cpu")
    result = assert_failed_cleanly(out, code, stdout, stderr, "the registration failed its checks")
    assert result["stage"] == "registration" and result["registration"]["ok"] is False


def test_clouds_that_do_not_overlap_after_the_pose_fail_the_growth_solve_with_exit_2(plant, tmp_path, monkeypatch):
    # A registration that "passes" with a pose 1 m off: the growth solve refuses (DeformationError).
    import growsplat.register.pair
    from growsplat.register.result import RegistrationResult

    def far_pose(newer, older, config, device="cpu", rng=None):
        return RegistrationResult(make_transform(np.eye(3), [1.0, 0.0, 0.0]), 1.0, 0.0, path="frame")

    monkeypatch.setattr(growsplat.register.pair, "register_pair", far_pose)
    f = plant["files"]["m"]
    out = tmp_path / "out"
    code, stdout, stderr = run_main("track", f["source"], f["target"], "--out", out, "--device", "cpu")
    result = assert_failed_cleanly(out, code, stdout, stderr, "do not overlap")
    assert result["stage"] == "growth"
    # The transform reported is SOURCE -> TARGET: the inverse of the registration's newer -> older.
    assert np.allclose(result["transform"], invert_transform(make_transform(np.eye(3), [1.0, 0.0, 0.0])))
