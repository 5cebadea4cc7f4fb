"""Per-day reconstruction end to end on a tiny synthetic day (Warp CPU backend): training, held-out
metrics, determinism, and the ``growsplat reconstruct`` verb's outputs and errors."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from growsplat.cli import main
from growsplat.data import load_plant, day_views
from growsplat.io.images import write_mask
from growsplat.io.splat_ply import read_splat_ply
from growsplat.recon.config import ReconConfig
from growsplat.recon.evaluate import evaluate
from growsplat.recon.init import estimate_background, initial_points, splats_from_points
from growsplat.recon.trainer import train
from growsplat.synthetic.dataset import SyntheticConfig, generate
from growsplat.synthetic.plant import GrowthParams

HOLDOUT = ("cam_03", "cam_11")
# A 40-day-old plant fills ~2.5% of a 96 x 80 px image (~200 plant pixels per view).
PLANT = SyntheticConfig(growth=GrowthParams(first_capture_age_days=40.0))
# The MCMC schedule compressed into a few hundred steps (refine from step 100 on, every 50).
FAST = dict(refine_start=100, refine_every=50, sh_degree_interval=100, cap_max=2600, init_hull_points=2000)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """The tensors here are tiny: one thread is as fast, and several times faster than two when
    other jobs share the cores (OpenMP threads spin waiting for each other)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def plant_dir(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("synthetic") / "plant", days=1, width=96, height=80, seed=3, config=PLANT)


@pytest.fixture(scope="module")
def views(plant_dir):
    plant = load_plant(plant_dir)
    all_views = day_views(plant.days[0], plant.rig)
    return [v for v in all_views if v.name not in HOLDOUT], [v for v in all_views if v.name in HOLDOUT]


def test_training_raises_held_out_psnr_from_the_visual_hull(views):
    train_views, test_views = views
    config = ReconConfig(iterations=300, seed=0, **FAST)
    background = estimate_background(train_views)
    points, colours = initial_points(train_views, None, None, config, np.random.default_rng(config.seed))
    initial = splats_from_points(points, colours, config, torch.device("cpu"), torch.Generator().manual_seed(0))
    before = evaluate(initial, test_views, background).mean()

    result = train(train_views, None, config, "cpu", progress=False)
    after = evaluate(result.splats, test_views, result.background).mean()

    assert result.background == pytest.approx(background)
    assert result.metrics["gaussians"] == 2315  # 2000 grown by 5% at steps 150, 200 and 250
    # Measured: held-out 14.8 -> 16.6 dB in the masks, 25.8 -> 27.8 dB full, SSIM (mask) 0.69 -> 0.80;
    # thin leaves 1-2 px wide at 96 x 80 px keep the masked figure low.
    assert result.metrics["train_psnr_masked"] > 17.0
    assert after["psnr_masked"] > before["psnr_masked"] + 1.0 and after["psnr_masked"] > 16.0, (before, after)
    assert after["psnr_full"] > before["psnr_full"] + 1.0 and after["psnr_full"] > 27.0, (before, after)
    assert after["ssim_masked"] > before["ssim_masked"] and after["ssim_masked"] > 0.75, (before, after)


def test_training_is_deterministic_for_a_seed_on_cpu(views):
    train_views, _ = views
    config = ReconConfig(iterations=70, seed=5, refine_start=20, refine_every=20, cap_max=900, init_hull_points=800)
    a = train(train_views, None, config, "cpu", progress=False)
    b = train(train_views, None, config, "cpu", progress=False)
    assert len(a.splats) == 882  # 800 grown by 5% at steps 40 and 60
    for name, t in a.splats.tensors().items():
        assert torch.equal(t, b.splats.tensors()[name]), name
    other = train(train_views, None, dataclasses.replace(config, seed=6), "cpu", progress=False)
    assert not torch.equal(other.splats.means, a.splats.means[: len(other.splats)])


def test_log_hook_gets_every_step_and_some_renders(views):
    train_views, _ = views
    seen, renders = [], []

    def log(step, scalars, render=None):
        if scalars:
            seen.append((step, scalars["loss"], scalars["psnr"], scalars["gaussians"]))
        if render is not None:
            renders.append((step, render.shape))

    config = ReconConfig(iterations=30, sync_every=8, log_images_every=10, init_hull_points=300, cap_max=300)
    train(train_views, None, config, "cpu", progress=False, log=log)
    assert [s for s, *_ in seen] == list(range(30))
    assert all(np.isfinite(l) and np.isfinite(p) and g == 300 for _, l, p, g in seen)
    assert renders == [(0, (80, 96, 3)), (10, (80, 96, 3)), (20, (80, 96, 3))]


def _reconstruct(day_dir, out, *extra):
    return main(["reconstruct", str(day_dir), "--out", str(out), "--iterations", "20", "--cap-max", "1500",
                 "--quiet", "--device", "cpu", *extra])  # fmt: skip


def test_reconstruct_verb_writes_splats_and_metrics(plant_dir, tmp_path, capsys):
    day_dir = next(p for p in plant_dir.iterdir() if p.name[:2] == "20")
    assert _reconstruct(day_dir, tmp_path / "out", "--holdout", ",".join(HOLDOUT), "--seed", "1") == 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["init"].endswith("points.ply")
    assert metrics["holdout_cameras"] == list(HOLDOUT) and metrics["iterations"] == 20
    assert metrics["gaussians"] == 1500  # points.ply's 20k points subsampled to --cap-max
    assert {v["name"] for v in metrics["heldout"]["views"]} == set(HOLDOUT)
    for key in ("psnr_masked", "ssim_masked", "psnr_full", "ssim_full"):
        assert np.isfinite(metrics["heldout"][key])
    for key in ("final_loss", "train_psnr_masked", "seconds"):
        assert np.isfinite(metrics[key])
    splats = read_splat_ply(tmp_path / "out" / "splats.ply")
    assert len(splats) == 1500 and splats.sh_degree == 3
    assert "held-out PSNR" in capsys.readouterr().out


def test_reconstruct_without_points_falls_back_to_the_visual_hull(plant_dir, tmp_path, capsys):
    copy = shutil.copytree(plant_dir, tmp_path / "plant")
    day_dir = next(p for p in copy.iterdir() if p.name[:2] == "20")
    (day_dir / "points.ply").unlink()
    assert _reconstruct(day_dir, tmp_path / "out") == 0
    assert "visual hull" in capsys.readouterr().err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["init"] == "visual_hull" and metrics["heldout"] is None
    assert metrics["initial_gaussians"] == 1500


def test_reconstruct_rejects_an_empty_mask_naming_its_file(plant_dir, tmp_path, capsys):
    copy = shutil.copytree(plant_dir, tmp_path / "plant")
    day_dir = next(p for p in copy.iterdir() if p.name[:2] == "20")
    write_mask(day_dir / "masks" / "cam_07.png", np.zeros((80, 96), dtype=bool))
    assert _reconstruct(day_dir, tmp_path / "out") == 1
    err = capsys.readouterr().err
    assert str(day_dir / "masks" / "cam_07.png") in err and "empty" in err
    assert not (tmp_path / "out").exists()


def test_reconstruct_rejects_unknown_holdout_cameras(plant_dir, tmp_path, capsys):
    day_dir = next(p for p in plant_dir.iterdir() if p.name[:2] == "20")
    assert _reconstruct(day_dir, tmp_path / "out", "--holdout", "cam_03,cam_99") == 1
    assert "cam_99" in capsys.readouterr().err


@pytest.mark.cuda
def test_training_on_cuda_reaches_the_cpu_thresholds(views):
    train_views, test_views = views
    config = ReconConfig(iterations=300, seed=0, **FAST)
    result = train(train_views, None, config, "cuda", progress=False)
    after = evaluate(result.splats, test_views, result.background).mean()
    assert result.splats.device.type == "cuda" and result.metrics["gaussians"] == 2315
    assert after["psnr_masked"] > 16.0 and after["psnr_full"] > 27.0 and after["ssim_masked"] > 0.75, after


def test_cpu_profile_sets_the_steps_and_says_so(plant_dir, tmp_path, capsys, monkeypatch):
    import growsplat.recon.config as recon_config

    # The profile's step counts are read where they are resolved: a tiny CPU profile keeps this fast.
    monkeypatch.setitem(recon_config.STEPS_BY_DEVICE, "cpu", 12)
    assert recon_config.for_device(ReconConfig(), "cuda").iterations == recon_config.STEPS_BY_DEVICE["cuda"]
    assert recon_config.for_device(ReconConfig(iterations=5), "cpu").iterations == 5
    assert recon_config.profile_note(ReconConfig(iterations=5), "cpu") is None
    assert recon_config.profile_note(ReconConfig(), "cuda") is None
    day_dir = next(p for p in plant_dir.iterdir() if p.name[:2] == "20")
    assert main(["reconstruct", str(day_dir), "--out", str(tmp_path / "out"), "--cap-max", "1500", "--quiet",
                 "--device", "cpu"]) == 0  # fmt: skip
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["iterations"] == 12
    err = capsys.readouterr().err
    assert "training on the CPU: 12 steps per day" in err and "--iterations N changes it" in err
    assert _reconstruct(day_dir, tmp_path / "explicit") == 0
    assert "training on the CPU" not in capsys.readouterr().err
