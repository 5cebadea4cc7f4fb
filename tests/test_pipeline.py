"""End to end: a tiny synthetic plant through `growsplat run`, resume after a kill, and every fault."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from growsplat.config import apply_overrides
from growsplat.data import DatasetError
from growsplat.geometry import invert_transform, transform_error, transform_points
from growsplat.pipeline import OutputError, RunConfig, run
from growsplat.synthetic import generate
from growsplat.synthetic.dataset import read_ground_truth

# Small enough for two CPU cores: the plant fills a ~40 px crop of 320x256 renders (~80 px at 640x512).
SETTINGS = {"recon": {"iterations": 300, "cap_max": 3000}, "orbit": {"frames": 8, "width_px": 96, "height_px": 64}}
CONFIG = apply_overrides(RunConfig(), SETTINGS)
# The fault tests check what a run records and keeps, not how well it measures: half-size images
# and a small deformation graph (about a quarter less time per run than full-size images).
FAST_SETTINGS = {"recon": {"iterations": 60}, "orbit": {"frames": 3, "width_px": 32, "height_px": 24},
                 "deform": {"max_points": 1500, "max_nodes": 100}}  # fmt: skip
FAST = apply_overrides(CONFIG, {**FAST_SETTINGS, "image_scale": 0.5})
FAST_ARGS = ["--set", "recon.iterations=60", "--set", "recon.cap_max=3000", "--set", "orbit.frames=3",
             "--set", "orbit.width_px=32", "--set", "orbit.height_px=24", "--set", "deform.max_points=1500",
             "--set", "deform.max_nodes=100"]  # fmt: skip


def make_plant(folder: Path, days: int, width_px: int = 320, height_px: int = 256) -> Path:
    return generate(folder, days, width_px, height_px, seed=3, device="cpu")


@pytest.fixture(scope="module")
def plant(tmp_path_factory) -> Path:
    # 640 x 512: at 320 x 256 a pixel is ~2 mm on the plant and the trained clouds register to
    # 0.6 % of the height, above the registration target; here to 0.14-0.27 %.
    return make_plant(tmp_path_factory.mktemp("plant"), 3, 640, 512)


@pytest.fixture(scope="module")
def finished(plant, tmp_path_factory):
    """One uninterrupted run of the 3-day plant with a Rerun recording: (out folder, records)."""
    out = tmp_path_factory.mktemp("run")
    records = run(plant, out, CONFIG, "cpu", f"save:{out / 'run.rrd'}", progress=False)
    return out, records


def test_every_output_exists_and_opens(plant, finished):
    from growsplat.io.cloud_io import read_cloud
    from growsplat.io.splat_ply import read_splat_ply

    out, records = finished
    assert [r.status for r in records] == ["ok", "ok", "ok"], [r.message for r in records]
    for r in records:
        day = out / r.date
        assert len(read_splat_ply(day / "splats.ply")) == r.num_gaussians > 0
        assert len(read_splat_ply(day / "splats_world.ply")) == r.num_gaussians
        assert len(read_cloud(day / "cloud.ply")) == r.cloud_points > 100
        metrics = json.loads((day / "metrics.json").read_text())
        assert metrics["holdout_cameras"] == ["cam_00", "cam_08"] and np.isfinite(metrics["heldout"]["psnr_masked"])
        video = cv2.VideoCapture(str(day / "orbit.mp4"))
        assert video.get(cv2.CAP_PROP_FRAME_COUNT) == 8 and video.get(cv2.CAP_PROP_FRAME_WIDTH) == 96
        assert (day / "traits.json").is_file() and (day / "organs.ply").is_file()
    growth = cv2.VideoCapture(str(out / "growth.mp4"))
    assert growth.get(cv2.CAP_PROP_FRAME_COUNT) == 8
    # The daily video: 4 time steps a day from the first day to the last, both included.
    from datetime import date

    daily = cv2.VideoCapture(str(out / "growth_daily.mp4"))
    span_days = (date.fromisoformat(records[-1].date) - date.fromisoformat(records[0].date)).days
    assert daily.get(cv2.CAP_PROP_FRAME_COUNT) == 4 * span_days + 1 and daily.get(cv2.CAP_PROP_FRAME_WIDTH) == 96
    assert cv2.imread(str(out / "metrics.png")) is not None
    assert cv2.imread(str(out / "traits.png")) is not None
    for table in ("traits.csv", "leaves.csv"):
        assert (out / table).read_text().startswith("date,")
    summary = json.loads((out / "summary.json").read_text())
    assert [d["date"] for d in summary["days"]] == [r.date for r in records] and summary["failed"] == []
    transforms = json.loads((out / "transforms.json").read_text())["days"]
    assert transforms[0]["T_prev_k"] is None and transforms[0]["T_W_k"] is not None
    assert [d["registered_to"] for d in transforms[1:]] == [records[0].date, records[1].date]
    # no temporary file is left behind by the atomic writes
    assert not [p for p in out.rglob(".*") if p.is_file() and p.name != ".growsplat.lock"]


def test_register_verb_leaves_runs_transforms_json_alone(finished):
    from growsplat.cli import main

    out, records = finished
    before = (out / "transforms.json").read_bytes()
    assert main(["register", str(out), "--device", "cpu"]) in (0, 2)
    assert (out / "transforms.json").read_bytes() == before
    chain = json.loads((out / "registration_chain.json").read_text())
    assert [d["date"] for d in chain["days"]] == [r.date for r in records]


def test_registration_and_world_frame_against_ground_truth(plant, finished):
    """Registration of the trained (640 x 512 px renders, 300 steps, 3000 Gaussians) clouds within
    the registration target, 0.5 deg and 0.5 % of the plant height (measured 0.22 / 0.26 deg and
    0.27 / 0.14 %)."""
    out, records = finished
    truth = {d.date: d for d in read_ground_truth(plant)}
    for r in records[1:]:
        T_true = truth[r.registered_to].T_rig_plant @ invert_transform(truth[r.date].T_rig_plant)
        rot_deg, trans_m = transform_error(np.asarray(r.T_prev_k), T_true)
        assert rot_deg < 0.5 and trans_m < 0.005 * truth[r.date].plant_height_m, (r.date, rot_deg, trans_m)
    first = truth[records[0].date]
    T_W_0 = np.asarray(records[0].T_W_k)
    # W: origin at the stem base, +z up the stem (the plant frame P of the generator, up to yaw)
    stem_base_rig, up_rig = first.T_rig_plant[:3, 3], first.T_rig_plant[:3, 2]
    W_origin_rig, W_up_rig = invert_transform(T_W_0)[:3, 3], invert_transform(T_W_0)[:3, 2]
    # Measured: the origin 0.33 % of the height from the stem base, +z 0.86 deg from the stem,
    # heights 2.3-2.6 % short (the 99.5 % quantile of the trained cloud); bounds at 2-3x those.
    assert np.linalg.norm(W_origin_rig - stem_base_rig) < 0.01 * first.plant_height_m
    assert np.degrees(np.arccos(np.clip(W_up_rig @ up_rig, -1, 1))) < 2.0
    for r in records:
        assert abs(r.plant_height_m - truth[r.date].plant_height_m) < 0.05 * truth[r.date].plant_height_m


def test_growth_fields_follow_the_generators_material_flow(plant, finished):
    """Each day's deformation field (from the day before, in W) carries the older day's material
    points towards where the generator grew them: measured on these trained clouds, mean end-point
    error 0.14 and 0.11 x the rigid-only error (1.08 % and 1.32 % of the height); the bound is the
    issue's target 0.3."""
    from growsplat.deform import DeformationField
    from growsplat.synthetic.dataset import read_flow

    out, records = finished
    truth = {d.date: d for d in read_ground_truth(plant)}
    summary = json.loads((out / "summary.json").read_text())["days"]
    assert summary[0]["growth_from"] is None
    for older, newer, row in zip(records[:-1], records[1:], summary[1:]):
        growth = json.loads((out / newer.date / "growth.json").read_text())
        assert growth["ok"] and growth["from"] == older.date and row["growth_ok"] and row["growth_from"] == older.date
        assert row["growth_max_displacement_m"] == growth["max_displacement_m"] <= np.sqrt(growth["beta"])
        field = DeformationField.load(out / newer.date / "deformation.npz")
        points, moved, _ = read_flow(truth[newer.date].flow_from_previous_path)
        start = transform_points(np.asarray(older.T_W_k), points.astype(np.float64))
        goal = transform_points(np.asarray(newer.T_W_k), moved.astype(np.float64))
        rigid = np.linalg.norm(start - goal, axis=1).mean()
        grown = np.linalg.norm(field.apply(start) - goal, axis=1).mean()
        assert grown < 0.3 * rigid, (newer.date, grown, rigid)


def test_traits_per_day_in_W_with_leaf_ids_that_follow_the_generators_leaves(plant, finished):
    import csv

    from growsplat import organs
    from growsplat.io.cloud_io import read_cloud, read_labelled_cloud_ply
    from growsplat.register.knn import knn

    out, records = finished
    truth = {d.date: d for d in read_ground_truth(plant)}
    true_leaf_of, main_id = {}, {}  # tracked id -> the generator's leaf it lies on, and back
    for r in records:
        day = out / r.date
        traits = json.loads((day / "traits.json").read_text())
        ids = [leaf["id"] for leaf in traits["leaves"]]
        assert traits["frame"] == "W" and r.traits_error is None
        assert r.leaf_count == traits["leaf_count"] == len(ids) >= 2
        assert r.total_leaf_area_m2 == traits["total_leaf_area_m2"]
        assert ids == sorted(ids) and traits["next_leaf_id"] > max(ids)
        labelled, organ = read_labelled_cloud_ply(day / "organs.ply")
        world = read_cloud(day / "cloud.ply").transformed(np.asarray(r.T_W_k))
        assert np.abs(labelled.points - world.points).max() < 1e-6  # float32 in the file
        assert np.array_equal(labelled.colors, world.colors)
        assert sorted(set(organ[organ >= organs.FIRST_LEAF].tolist())) == ids
        # The generator's labelled points of the day (points.ply, the day's rig frame like cloud.ply) in
        # W: each tracked leaf lies on one true leaf, the same every day, and the tracked leaf holding
        # most of a true leaf keeps its id (a fragment the segmentation cuts off may come and go).
        true_cloud, true_organ = read_labelled_cloud_ply(truth[r.date].organs_path)
        index, dist = knn(true_cloud.transformed(np.asarray(r.T_W_k)).points, 1, queries=labelled.points)
        on_truth = np.where(dist[:, 0] < 0.003, true_organ[index[:, 0]], organs.UNASSIGNED)
        largest = {}  # true leaf -> (points, tracked id) of the tracked leaf with most of it
        for i in ids:
            under = on_truth[(organ == i) & (on_truth >= organs.FIRST_LEAF)]
            assert len(under), (r.date, i)
            true_leaf = int(np.bincount(under).argmax())
            assert true_leaf_of.setdefault(i, true_leaf) == true_leaf, (r.date, i, true_leaf_of)
            largest[true_leaf] = max(largest.get(true_leaf, (0, 0)), (int(np.count_nonzero(under == true_leaf)), i))
        for true_leaf, (_, i) in largest.items():
            assert main_id.setdefault(true_leaf, i) == i, (r.date, true_leaf, main_id)
    with open(out / "traits.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [row["date"] for row in table] == [r.date for r in records]
    assert [int(row["leaf_count"]) for row in table] == [r.leaf_count for r in records]


def test_a_day_without_traits_is_reported_and_the_next_tracks_against_the_last_good_one(plant, finished, tmp_path,
                                                                                        monkeypatch):  # fmt: skip
    import shutil

    import growsplat.traits as traits
    from growsplat.stages import stage_info

    out, records = finished
    copy = shutil.copytree(out, tmp_path / "copy")
    real, calls = traits.measure_plant, []

    def no_plant_on_the_second_day(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise traits.NotAPlantError("traits: no stem found (injected)")
        return real(*args, **kwargs)

    monkeypatch.setattr(traits, "measure_plant", no_plant_on_the_second_day)
    # Another traits setting: only the traits stages run again (nothing is trained).
    again = run(plant, copy, apply_overrides(CONFIG, {"traits": {"min_points": 60}}), "cpu", progress=False)
    assert len(calls) == 3 and [r.status for r in again] == ["ok", "ok", "ok"]
    assert again[1].traits_error == "traits: no stem found (injected)" and again[1].leaf_count is None
    assert not (copy / again[1].date / "traits.json").exists() and not (copy / again[1].date / "organs.ply").exists()
    assert stage_info(copy / again[2].date, "traits")["tracked_from"] == again[0].date
    first, third = (json.loads((copy / r.date / "traits.json").read_text()) for r in (again[0], again[2]))
    assert {leaf["id"] for leaf in first["leaves"]} <= {leaf["id"] for leaf in third["leaves"]}
    assert (copy / "traits.csv").read_text().count("\n") == 3  # the header and two days
    summary = json.loads((copy / "summary.json").read_text())
    assert summary["failed"] == [] and summary["days"][1]["traits_error"] == again[1].traits_error


@pytest.mark.parametrize("resumed", [False, True])
def test_rerun_recording_holds_the_entity_tree(plant, finished, tmp_path, resumed):
    # Resumed: every stage is finished, so the recording is made from the stored outputs alone.
    from rerun.chunk import RrdReader

    out, _ = finished
    recording = out / "run.rrd"
    if resumed:
        recording = tmp_path / "resumed.rrd"
        run(plant, out, CONFIG, "cpu", f"save:{recording}", progress=False)
    schema = RrdReader(recording).store().schema()
    paths = set(schema.entity_paths())
    for expected in ("/rig/cam_03", "/rig/cam_03/image", "/rig/cam_03/mask", "/day/points_init", "/train/loss",
                     "/day/splats", "/register/source", "/register/target", "/register/correspondences",
                     "/world/plant", "/world/organs", "/world/growth", "/traits/height_cm", "/traits/leaf_count",
                     "/traits/total_leaf_area_cm2", "/traits/leaf_area_cm2/1", "/world/interpolated"):  # fmt: skip
        assert expected in paths, (expected, sorted(paths))
    assert {"day", "iteration", "time"} <= {c.name for c in schema.index_columns()}
    # the training curves: every step live, every stored sync_every-step mean when resumed
    chunks = RrdReader(recording).store().stream().to_chunks()
    rows = sum(c.num_rows for c in chunks if c.entity_path == "/train/loss")
    trained = [json.loads((out / r.date / "metrics.json").read_text())["train"] for r in finished[1]]
    expected = sum(len(m["curve"]["step"]) if resumed else m["iterations"] for m in trained)
    assert rows == expected and all(len(m["curve"]["step"]) > 1 for m in trained), (rows, expected)


def test_rerun_resumes_without_redoing_finished_stages(plant, finished, monkeypatch):
    import growsplat.traits as traits

    out, records = finished
    written = lambda: [*out.rglob("*.ply"), *out.rglob("traits.json")]  # noqa: E731
    stamps = {p: p.stat().st_mtime_ns for p in written()}
    stage_keys = lambda: [json.loads((out / r.date / "stages.json").read_text())["traits"] for r in records]  # noqa: E731
    keys = stage_keys()
    monkeypatch.setattr(traits, "measure_plant", lambda *a, **k: pytest.fail("a finished traits stage ran again"))
    import growsplat.io.cloud_io as cloud_io

    real_read, read = cloud_io.read_cloud, []
    monkeypatch.setattr(cloud_io, "read_cloud", lambda path: read.append(Path(path)) or real_read(path))
    again = run(plant, out, CONFIG, "cpu", progress=False)
    # Without a recording only the summary's heights read the clouds: each day's own, once.
    assert sorted(read) == sorted(out / r.date / "cloud.ply" for r in records)
    assert [r.T_W_k for r in again] == [r.T_W_k for r in records]
    measured = lambda rs: [(r.leaf_count, r.total_leaf_area_m2) for r in rs]  # noqa: E731
    assert measured(again) == measured(records)
    assert {p: p.stat().st_mtime_ns for p in written()} == stamps and stage_keys() == keys


def test_a_changed_setting_redoes_only_what_it_affects(plant, finished, tmp_path):
    import shutil

    out, _ = finished
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    kept = lambda: {p: p.stat().st_mtime_ns for name in ("splats.ply", "traits.json") for p in copy.rglob(name)}  # noqa: E731
    before = kept()
    changed = apply_overrides(CONFIG, {"orbit": {"frames": 6}})
    run(plant, copy, changed, "cpu", progress=False)
    assert kept() == before
    assert cv2.VideoCapture(str(copy / "growth.mp4")).get(cv2.CAP_PROP_FRAME_COUNT) == 6


def _run_cli(plant: Path, out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "growsplat.cli", "run", str(plant), "--out", str(out), "--device", "cpu", "--quiet",
           *FAST_ARGS]  # fmt: skip
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_kill_and_resume_gives_the_same_outputs(tmp_path):
    plant = make_plant(tmp_path / "plant", 2)
    reference, resumed = tmp_path / "reference", tmp_path / "resumed"
    assert _run_cli(plant, reference).wait() == 0
    days = sorted(p.name for p in plant.iterdir() if p.name[:1].isdigit())
    proc = _run_cli(plant, resumed)
    deadline = time.time() + 600
    # kill once the first day is finished: the second day's training has just started
    while not (resumed / days[0] / "orbit.mp4").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (resumed / days[1] / "splats.ply").exists(), "killed too late: the second day had finished"
    assert _run_cli(plant, resumed).wait() == 0
    for name in ("splats.ply", "splats_world.ply", "cloud.ply", "organs.ply", "traits.json"):
        for day in days:
            assert (resumed / day / name).read_bytes() == (reference / day / name).read_bytes(), (day, name)
    assert json.loads((resumed / "transforms.json").read_text()) == json.loads((reference / "transforms.json").read_text())
    # what the killed run was writing is gone: the resumed run removed its dead writer's temporaries
    assert not [p for p in resumed.rglob(".*") if p.is_file() and p.name != ".growsplat.lock"]


# ------------------------------------------------------------------------------------- faults


def test_bad_input_fails_before_any_output(plant, tmp_path):
    import shutil

    # What stops the whole plant (a bad view only leaves that view out: the test below).
    broken = tmp_path / "plant"
    shutil.copytree(plant, broken)
    day = sorted(p for p in broken.iterdir() if p.name[:1].isdigit())[1]
    day.rename(broken / "2024-13-45")
    with pytest.raises(DatasetError, match="2024-13-45'? is not a calendar date"):
        run(broken, tmp_path / "out", FAST, "cpu", progress=False)
    assert not (tmp_path / "out").exists()


def test_a_second_run_on_a_folder_in_use_is_refused_and_changes_nothing(plant, tmp_path):
    from growsplat.io.atomic import folder_lock
    from growsplat.pipeline import OUT_LOCK

    out = tmp_path / "out"
    with folder_lock(out, OUT_LOCK):  # as a first run holds it (the lock is per open file)
        with pytest.raises(OutputError, match="in use by growsplat pid .*choose another --out"):
            run(plant, out, FAST, "cpu", progress=False)
    assert sorted(p.name for p in out.iterdir()) == [OUT_LOCK]


def test_unwritable_output_folder_is_reported_before_work(plant, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the output folder should go")
    with pytest.raises(OutputError, match="not writable"):
        run(plant, blocker / "out", FAST, "cpu", progress=False)


def test_bad_views_are_left_out_and_a_day_without_enough_fails_alone(plant, tmp_path):
    import shutil

    from growsplat.data import load_plant

    damaged = shutil.copytree(plant, tmp_path / "plant")
    dates = sorted(p.name for p in damaged.iterdir() if p.name[:1].isdigit())
    (damaged / dates[1] / "images" / "cam_03.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    mask = damaged / dates[1] / "masks" / "cam_05.png"
    cv2.imwrite(str(mask), np.zeros_like(cv2.imread(str(mask), cv2.IMREAD_GRAYSCALE)))
    for image in sorted((damaged / dates[2] / "images").iterdir())[3:]:
        image.write_bytes(b"not an image")
    with pytest.raises(DatasetError):  # validate's view: every problem listed
        load_plant(damaged)
    records = run(damaged, tmp_path / "out", FAST, "cpu", progress=False)
    assert [r.status for r in records] == ["ok", "ok", "input_failed"], [r.message for r in records]
    assert [v.split(":")[0] for v in records[1].skipped_views] == ["cam_03", "cam_05"]
    metrics = json.loads((tmp_path / "out" / dates[1] / "metrics.json").read_text())
    assert [v["camera"] for v in metrics["skipped_views"]] == ["cam_03", "cam_05"]
    assert "cam_03.png: cannot decode image" in metrics["skipped_views"][0]["reason"]
    assert "mask is empty" in metrics["skipped_views"][1]["reason"]
    assert "fewer than min_views 4" in records[2].message
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["failed"] == [dates[2]] and len(summary["days"][2]["skipped_views"]) == 12
    assert not (tmp_path / "out" / dates[2] / "splats.ply").exists()


def test_diverged_day_is_reported_and_the_chain_continues(plant, tmp_path, monkeypatch):
    import growsplat.pipeline as pipeline
    import growsplat.recon.trainer as trainer

    target_day = sorted(p.name for p in plant.iterdir() if p.name[:1].isdigit())[1]
    poison = {"on": False}
    real_loss, real_reconstruct = trainer.photometric_loss, pipeline.reconstruct_day

    def poisoned(*args, **kwargs):
        loss = real_loss(*args, **kwargs)
        return loss * float("nan") if poison["on"] else loss

    def reconstruct_day(plant_, k, *args, **kwargs):
        poison["on"] = plant_.days[k].date == target_day
        return real_reconstruct(plant_, k, *args, **kwargs)

    monkeypatch.setattr(trainer, "photometric_loss", poisoned)
    monkeypatch.setattr(pipeline, "reconstruct_day", reconstruct_day)
    records = run(plant, tmp_path / "out", FAST, "cpu", progress=False)
    assert [r.status for r in records[:2]] == ["ok", "reconstruction_failed"]
    assert "nan" in records[1].message.lower()
    assert not (tmp_path / "out" / target_day / "splats.ply").exists()
    assert records[2].registered_to == records[0].date
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["failed"] == [target_day]


def test_failed_registration_is_flagged_and_the_chain_continues_from_the_last_good_day(plant, tmp_path, monkeypatch):
    import growsplat.register.pair as pair

    real = pair.register_pair
    state = {"n": 0}

    def failing_second(newer, older, *args, **kwargs):
        result = real(newer, older, *args, **kwargs)
        state["n"] += 1
        if state["n"] == 1:
            result.ok, result.reason = False, "injected failure"
        return result

    monkeypatch.setattr(pair, "register_pair", failing_second)
    records = run(plant, tmp_path / "out", FAST, "cpu", progress=False)
    assert [r.status for r in records[:2]] == ["ok", "registration_failed"]
    assert records[1].T_W_k is None and "injected failure" in records[1].message
    assert (tmp_path / "out" / records[1].date / "splats.ply").exists()  # its splats are kept
    assert records[2].registered_to == records[0].date
    days = json.loads((tmp_path / "out" / "transforms.json").read_text())["days"]
    assert days[1]["T_W_k"] is None and days[1]["status"] == "registration_failed"


def test_disk_full_leaves_no_partial_file_and_a_rerun_finishes(plant, tmp_path, monkeypatch):
    out = tmp_path / "out"
    first, second = sorted(p.name for p in plant.iterdir() if p.name[:1].isdigit())[:2]
    real_replace = os.replace

    def full(src, dst):
        if Path(dst).parent.name == second and Path(dst).name == "splats.ply":
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OSError, match="No space left"):
        run(plant, out, FAST, "cpu", progress=False)
    monkeypatch.setattr(os, "replace", real_replace)
    assert not [p for p in out.rglob(".*") if p.is_file() and p.name != ".growsplat.lock"], "a temporary file was left behind"
    assert not (out / second / "splats.ply").exists() and (out / first / "splats.ply").exists()
    records = run(plant, out, FAST, "cpu", progress=False)
    assert all((out / r.date / "splats.ply").exists() for r in records) and (out / "summary.json").exists()


def test_empty_cloud_fails_that_days_registration_only(plant, tmp_path, monkeypatch):
    import growsplat.register.filter as splat_filter
    from growsplat.cloud import Cloud

    second = sorted(p.name for p in plant.iterdir() if p.name[:1].isdigit())[1]
    real = splat_filter.splats_to_cloud
    calls = {"n": 0}

    def empty_second(*args, **kwargs):
        cloud, report = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 2:
            return Cloud(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))), {**report, "kept": 0}
        return cloud, report

    monkeypatch.setattr(splat_filter, "splats_to_cloud", empty_second)
    records = run(plant, tmp_path / "out", FAST, "cpu", progress=False)
    assert records[1].date == second and records[1].status == "registration_failed"
    assert "0 points" in records[1].message and records[1].cloud_points == 0
    assert records[2].registered_to == records[0].date
