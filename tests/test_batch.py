"""`growsplat batch` on Dask distributed: same outputs as sequential runs, a killed worker, bad manifests,
and the GPU-to-worker assignment (with fake GPU lists, on CPU)."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import numpy as np
import pytest

from growsplat import batch
from growsplat.batch import ManifestError, load_manifest, start_local_cluster, task_resources, worker_specs
from growsplat.cli import main
from growsplat.synthetic import generate

# The tiny CPU settings of tests/test_pipeline.py (FAST): 320x256 renders cropped to the plant.
SETTINGS = """\
plants = ["plants/P*"]
[recon]
iterations = 60
cap_max = 3000
[orbit]
frames = 3
width_px = 32
height_px = 24
"""
SEEDS = (3, 4)  # each registers (seed 5's pair comes out 4 deg off at 60 steps and is refused)
DAY_FILES = ("splats.ply", "cloud.ply", "splats_world.ply", "organs.ply", "traits.json")


@pytest.fixture(scope="module")
def plants(tmp_path_factory) -> Path:
    """2 synthetic plants x 2 days and the manifest naming them by a glob: the manifest's path."""
    root = tmp_path_factory.mktemp("batch")
    for i, seed in enumerate(SEEDS):
        generate(root / "plants" / f"P{i}", 2, 320, 256, seed=seed, device="cpu")
    (root / "plants.toml").write_text(SETTINGS)
    return root / "plants.toml"


@pytest.fixture(scope="module")
def references(plants, tmp_path_factory) -> dict[str, Path]:
    """Sequential `growsplat run` of each plant (one torch thread, as the batch workers): {name: out}."""
    import torch

    settings = ["--set", "recon.iterations=60", "--set", "recon.cap_max=3000", "--set", "orbit.frames=3",
                "--set", "orbit.width_px=32", "--set", "orbit.height_px=24"]  # fmt: skip
    root, outs = tmp_path_factory.mktemp("sequential"), {}
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for plant in sorted((plants.parent / "plants").iterdir()):
            outs[plant.name] = root / plant.name
            assert main(["run", str(plant), "--out", str(outs[plant.name]), "--device", "cpu", "--quiet", *settings]) == 0
    finally:
        torch.set_num_threads(before)
    return outs


@pytest.fixture(scope="module")
def cluster():
    """A running 2-worker CPU cluster, as `dask scheduler` + `dask worker` would give."""
    with start_local_cluster(worker_specs([], cpus=2, workers=2), dashboard_address=":0") as c:
        yield c


def _without_timing(registration: dict) -> dict:
    return {k: v for k, v in registration.items() if k != "seconds"}


def assert_same_outputs(out: Path, reference: Path) -> None:
    """The batch's plant folder holds what sequential `growsplat run` wrote (timings aside)."""
    for name in ("transforms.json", "summary.json", "traits.csv", "leaves.csv"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), (out, name)
    days = sorted(p.name for p in reference.iterdir() if p.is_dir())
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == days
    for day in days:
        for name in DAY_FILES:
            assert (out / day / name).read_bytes() == (reference / day / name).read_bytes(), (out, day, name)
        reg = [json.loads((folder / day / "registration.json").read_text()) for folder in (out, reference)]
        assert _without_timing(reg[0]) == _without_timing(reg[1])
        assert_same_video(out / day / "orbit.mp4", reference / day / "orbit.mp4", frames=3)
    assert_same_video(out / "growth.mp4", reference / "growth.mp4", frames=None)


def video_frames(path: Path) -> np.ndarray:
    """Every decoded frame of a video, (N, H, W, 3) uint8."""
    import cv2

    capture, frames = cv2.VideoCapture(str(path)), []
    ok, frame = capture.read()
    while ok:
        frames.append(frame)
        ok, frame = capture.read()
    return np.array(frames)


def assert_same_video(path: Path, reference: Path, frames: int | None) -> None:
    """The video decodes to the reference's frames (``frames`` of the orbit's 32 x 24 px, when given)."""
    got, want = video_frames(path), video_frames(reference)
    assert got.shape == want.shape and got.shape[1:] == (24, 32, 3), (path, got.shape)
    assert frames is None or len(got) == frames, (path, len(got))
    assert np.abs(got.astype(int) - want.astype(int)).max() <= 2, path
    assert got.max() > got.min(), path  # something was rendered


# ------------------------------------------------------------------------------ the batch itself
def test_batch_on_a_local_cluster_matches_sequential_runs_and_a_rerun_skips_everything(
        plants, references, cluster, tmp_path, capsys):  # fmt: skip
    out = tmp_path / "out"
    code = main(["batch", str(plants), "--out", str(out), "--workers", "2", "--dashboard-address", ":0", "--device",
                 "cpu"])  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "2 workers (cpu-0, cpu-1)" in printed and "dashboard: http://" in printed
    assert "[6/6]" in printed and "P0 done 2/2 ok · P1 done 2/2 ok" in printed
    for name, reference in references.items():
        assert_same_outputs(out / name, reference)
    summary = json.loads((out / "batch_summary.json").read_text())
    assert [(r["plant"], r["status"], r["ok"], r["failed"]) for r in summary["plants"]] == [
        (name, "done", 2, []) for name in ("P0", "P1")]  # fmt: skip
    for row in summary["plants"]:
        recorded = json.loads((out / row["plant"] / "summary.json").read_text())["days"]
        assert row["psnr_heldout_mean_db"] == pytest.approx(sum(d["psnr_heldout_db"] for d in recorded) / 2)
        assert row["leaf_count_last"] == recorded[-1]["leaf_count"] >= 1
    # one trait table of all plants: each plant's traits.csv rows, as written, after its name
    with open(out / "batch_traits.csv", newline="") as f:
        table = list(csv.reader(f))
    header, rows = table[0], table[1:]
    expected = []
    for name in ("P0", "P1"):
        with open(out / name / "traits.csv", newline="") as f:
            plant_table = list(csv.reader(f))
        assert header == ["plant", *plant_table[0]]
        expected += [[name, *row] for row in plant_table[1:]]
    assert rows == expected and len(rows) == 4

    # a rerun (here on an already running cluster, through its address) finds every stage finished
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.suffix in (".ply", ".mp4")}
    assert main(["batch", str(plants), "--out", str(out), "--scheduler", cluster.scheduler_address, "--quiet",
                 "--device", "cpu"]) == 0  # fmt: skip
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_a_killed_worker_is_replaced_and_the_batch_gives_the_same_outputs(plants, references, cluster, tmp_path):
    out = tmp_path / "out"
    manifest = tmp_path / "one.toml"  # one plant: its two days are still two reconstruction tasks
    manifest.write_text(SETTINGS.replace('["plants/P*"]', f'["{plants.parent / "plants" / "P0"}"]'))
    cmd = [sys.executable, "-m", "growsplat.cli", "batch", str(manifest), "--out", str(out), "--scheduler",
           cluster.scheduler_address, "--device", "cpu"]  # fmt: skip
    proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    with distributed.Client(cluster) as client:
        victim = _worker_mid_reconstruction(client, out, proc)
        assert victim is not None, "no reconstruction task was seen running"
        address, key, splats = victim
        pid = client.run(os.getpid, workers=[address])[address]
        os.kill(pid, signal.SIGKILL)
        assert not splats.exists(), f"killed too late: {key} had finished"
        log, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, log
    assert "[3/3]" in log, log
    assert_same_outputs(out / "P0", references["P0"])


def _worker_mid_reconstruction(client, out: Path, proc, seconds: float = 1.0):
    """(worker address, task key, its splats.ply) of a reconstruction running for ``seconds``."""
    seen: dict[str, float] = {}
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        executing = client.run(lambda dask_worker: [ts.key for ts in dask_worker.state.executing])
        for address, keys in executing.items():
            for key in keys:
                if not key.startswith("reconstruct-"):
                    continue
                _, plant, y, m, d, _tag = key.split("-")
                splats = out / plant / f"{y}-{m}-{d}" / "splats.ply"
                first = seen.setdefault(key, time.time())
                if time.time() - first >= seconds and not splats.exists():
                    return address, key, splats
        time.sleep(0.1)
    return None


def test_a_batch_on_an_output_folder_in_use_is_refused_before_any_work(plants, tmp_path):
    # No client: the refusal must come before the batch touches the cluster or writes a plant folder.
    from growsplat.io.atomic import folder_lock
    from growsplat.pipeline import OUT_LOCK, OutputError

    out = tmp_path / "out"
    with folder_lock(out, OUT_LOCK):  # as a running `growsplat run` or `batch` holds it
        with pytest.raises(OutputError, match="in use by growsplat pid .*choose another --out"):
            batch.run_batch(load_manifest(plants), out, client=None, device="cpu", report=None)
    assert sorted(p.name for p in out.iterdir()) == [OUT_LOCK]


# ------------------------------------------------------------------------------ manifests
def test_a_missing_plant_folder_fails_before_any_work_naming_the_folder(plants, tmp_path, capsys, monkeypatch):
    manifest = tmp_path / "m.yaml"
    manifest.write_text(f"plants:\n  - {plants.parent / 'plants' / 'P0'}\n  - plants/P9\n")
    monkeypatch.setattr(batch, "connect", lambda *a: pytest.fail("a cluster was started for a bad manifest"))
    assert main(["batch", str(manifest), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert f"plant folder {tmp_path / 'plants' / 'P9'} does not exist" in err, err
    assert not (tmp_path / "out").exists()


def test_every_manifest_problem_is_listed_at_once(plants, tmp_path):
    broken = tmp_path / "more" / "P0"
    shutil.copytree(plants.parent / "plants" / "P0", broken)
    day = sorted(p for p in broken.iterdir() if p.name[:1].isdigit())[1]
    day.rename(broken / "2024-13-45")  # a bad view would only be left out; a bad day name stops the plant
    manifest = tmp_path / "m.toml"
    manifest.write_text(f'plants = ["{plants.parent}/plants/*", "more/P0", "none/*"]\n'
                        "holdout_every = 4\n[recon]\nitertions = 5\n")  # fmt: skip
    with pytest.raises(ManifestError) as e:
        load_manifest(manifest)
    problems = "\n".join(e.value.problems)
    assert "is not a calendar date" in problems and "plant P0:" in problems
    assert "matches no folder" in problems and str(tmp_path / "none" / "*") in problems
    assert "unknown setting 'itertions'" in problems
    assert f"share the name 'P0'" in problems
    assert len(e.value.problems) == 4, problems


def test_toml_and_yaml_manifests_give_the_same_plants_and_settings(plants, tmp_path):
    root = plants.parent
    (tmp_path / "m.toml").write_text(f'plants = ["{root}/plants/P1", "{root}/plants/P[01]", "{root}/plants/P1"]\n'
                                     "image_scale = 0.5\n[recon]\niterations = 123\n")  # fmt: skip
    (tmp_path / "m.yaml").write_text(f"plants: ['{root}/plants/P1', '{root}/plants/P[01]']\n"
                                     "image_scale: 0.5\nrecon: {iterations: 123}\n")  # fmt: skip
    toml, yaml = load_manifest(tmp_path / "m.toml"), load_manifest(tmp_path / "m.yaml")
    assert [p.name for p in toml.plants] == ["P1", "P0"]  # manifest order, globs sorted, each once
    assert [(p.name, p.folder) for p in toml.plants] == [(p.name, p.folder) for p in yaml.plants]
    assert toml.config == yaml.config
    assert toml.config.recon.iterations == 123 and toml.config.image_scale == 0.5
    assert all(p.folder.is_absolute() and len(p.plant.days) == 2 for p in toml.plants)


# ------------------------------------------------------------------------------ GPUs and workers
def test_workers_per_gpu_each_seeing_only_its_gpu():
    eight = [str(i) for i in range(8)]
    # enough cores: two workers per GPU, round robin over the GPUs
    specs = worker_specs(eight, cpus=128)
    assert [s.env["CUDA_VISIBLE_DEVICES"] for s in specs] == eight + eight
    assert len({s.name for s in specs}) == 16 and specs[0].name == "gpu-0-0" and specs[8].name == "gpu-0-1"
    assert all(s.resources == {"GPU": 1} and s.env["OMP_NUM_THREADS"] == "8" for s in specs)
    # fewer than 8 cores per GPU: one worker per GPU
    specs = worker_specs(eight, cpus=32)
    assert [s.env["CUDA_VISIBLE_DEVICES"] for s in specs] == eight
    assert [s.name for s in specs] == [f"gpu-{i}" for i in range(8)]
    assert all(s.resources == {"GPU": 1} and s.env["OMP_NUM_THREADS"] == "4" for s in specs)
    assert len(worker_specs(["0"], cpus=16)) == 2 and len(worker_specs(["0"], cpus=7)) == 1
    # the scaling runs: the first 1 or 2 GPUs
    assert [s.env["CUDA_VISIBLE_DEVICES"] for s in worker_specs(eight, 128, workers=2)] == ["0", "1"]
    # more workers than GPUs: round robin, each still one GPU task at a time
    shared = worker_specs(["5", "GPU-1a2b"], cpus=16, workers=5)
    assert [s.env["CUDA_VISIBLE_DEVICES"] for s in shared] == ["5", "GPU-1a2b", "5", "GPU-1a2b", "5"]
    assert len({s.name for s in shared}) == 5 and shared[0].env["OMP_NUM_THREADS"] == "3"
    cpu = worker_specs([], cpus=2)
    assert [(s.name, s.resources, "CUDA_VISIBLE_DEVICES" in s.env) for s in cpu] == [("cpu-0", {}, False),
                                                                                   ("cpu-1", {}, False)]  # fmt: skip
    with pytest.raises(ValueError, match="at least 1"):
        worker_specs(eight, 128, workers=0)


def test_visible_gpus_follow_cuda_visible_devices():
    assert batch.visible_gpus({}, 4) == ["0", "1", "2", "3"]
    assert batch.visible_gpus({"CUDA_VISIBLE_DEVICES": "6,2"}, 2) == ["6", "2"]
    assert batch.visible_gpus({"CUDA_VISIBLE_DEVICES": "GPU-aa, GPU-bb"}, 2) == ["GPU-aa", "GPU-bb"]
    assert batch.visible_gpus({"CUDA_VISIBLE_DEVICES": "3,-1,4"}, 2) == ["3"]  # CUDA stops at -1
    assert batch.visible_gpus({"CUDA_VISIBLE_DEVICES": ""}, 0) == []
    assert batch.visible_gpus({"CUDA_VISIBLE_DEVICES": "0,1,2"}, 2) == ["0", "1"]
    assert batch.visible_gpus({}, 0) == []


def test_gpu_assignment_reaches_the_worker_processes(cluster):
    """Fake GPU ids on a CPU machine: each worker process starts with its own CUDA_VISIBLE_DEVICES and
    a GPU resource, and GPU tasks run only where that resource is."""
    with start_local_cluster(worker_specs(["3", "7"], cpus=2), dashboard_address=":0") as gpu_cluster:
        with distributed.Client(gpu_cluster) as client:
            seen = client.run(lambda dask_worker: (dask_worker.name, os.environ.get("CUDA_VISIBLE_DEVICES")))
            assert sorted(seen.values()) == [("gpu-3", "3"), ("gpu-7", "7")]
            resources = task_resources(client)
            assert resources == {"GPU": 1}
            futures = [client.submit(lambda: os.environ.get("CUDA_VISIBLE_DEVICES"), key=f"probe-{i}", resources=resources)
                       for i in range(4)]  # fmt: skip
            assert set(client.gather(futures)) <= {"3", "7"}
    with distributed.Client(cluster) as client:
        assert task_resources(client) is None


def test_a_diverged_day_is_reported_as_the_sequential_run_reports_it(plants, tmp_path, monkeypatch):
    """Workers in this process (threads), so that the injected divergence reaches them: the day task's
    divergence becomes the plant's reconstruction_failed day, exactly as `growsplat run` records it."""
    import growsplat.pipeline as pipeline
    from growsplat.recon.trainer import ReconstructionDiverged

    folder = plants.parent / "plants" / "P1"
    target_day = sorted(p.name for p in folder.iterdir() if p.name[:1].isdigit())[1]
    real_reconstruct = pipeline.reconstruct_day

    def reconstruct_day(plant_, k, *args, **kwargs):
        if plant_.days[k].date == target_day:
            raise ReconstructionDiverged(f"injected: loss is nan at step 0 of {target_day}")
        return real_reconstruct(plant_, k, *args, **kwargs)

    monkeypatch.setattr(pipeline, "reconstruct_day", reconstruct_day)
    manifest = tmp_path / "m.toml"
    manifest.write_text(SETTINGS.replace('["plants/P*"]', f'["{folder}"]'))
    loaded = load_manifest(manifest)
    sequential = pipeline.run(folder, tmp_path / "sequential", loaded.config, "cpu", progress=False)
    assert [r.status for r in sequential] == ["ok", "reconstruction_failed"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as c:
        with distributed.Client(c) as client:
            lines = []
            summary = batch.run_batch(loaded, tmp_path / "batch", client, device="cpu", report=lines.append)
    assert any(f"P1 {target_day} reconstruction_failed" in line for line in lines), lines
    assert summary["plants"][0]["failed"] == [target_day] and batch.exit_code(summary) == 3
    for name in ("summary.json", "transforms.json"):
        assert (tmp_path / "batch" / "P1" / name).read_bytes() == (tmp_path / "sequential" / name).read_bytes()


def test_device_choice_for_a_local_batch():
    import torch

    assert batch.local_gpus("cpu") == []
    with pytest.raises(ValueError, match="give cuda or cpu"):
        batch.local_gpus("cuda:1")
    if not torch.cuda.is_available():
        assert batch.local_gpus(None) == []
        with pytest.raises(ValueError, match="no CUDA device"):
            batch.local_gpus("cuda")
