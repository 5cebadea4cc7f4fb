"""Reconstruction side by side with gsplat 1.5.3 (MCMCStrategy + gsplat.rasterization) on the GPU.

    python3 tools/bench_recon.py --device cuda --out $OUT                    # fern + synthetic day, 7k steps
    python3 tools/bench_recon.py --device cuda --scenes fern --iterations 2000 --out $OUT
    python3 tools/bench_recon.py --device cpu --iterations 60 --synthetic-size 96 80 --fern-scale 0.25 \\
        --cap-max 3000 --no-gsplat --out /tmp/bench                         # CPU smoke run, ours only

Scenes:
- ``fern``: LLFF fern at 504 x 378 (images_8), 17 training views, test images 0, 8, 16, initial
  Gaussians on COLMAP's points3D.bin with their colours (the README's gsplat recipe);
- ``synthetic``: one day of the synthetic plant at 1024 x 768 px, 15 rig cameras of which cam_03 and
  cam_11 are held out, masks, initial Gaussians on the day's points.ply (colours from the images).

Both trainers start from the same initial Gaussians (growsplat.recon.init), take the same learning
rates, schedule, cap, background, SH schedule and loss (masked L1 + D-SSIM, opacity loss, scale
regulariser); gsplat's side has no lighting factor (pass --no-lighting to drop ours too). Each
trainer's held-out figures come from its own rasterizer. Time per iteration is the training loop
between the first host sync after step 100 and the last step (syncs every 25 steps on both sides),
so start-up, Warp / gsplat kernel compilation and initialisation are excluded; a 30-step warm-up run
of each precedes the timed runs. Writes OUT/bench_recon.json and OUT/bench_recon.md.

Needs torch, Warp, OpenCV and plyfile (the synthetic day is written through it); not Open3D or Rerun.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from eval_fern import DEFAULT_DATA, resize_view  # noqa: E402

from growsplat.cloud import Cloud  # noqa: E402
from growsplat.io.atomic import write_json, write_text  # noqa: E402
from growsplat.io.splat_ply import write_splat_ply  # noqa: E402
from growsplat.recon.config import ReconConfig  # noqa: E402
from growsplat.recon.evaluate import Evaluation, composite_reference, view_scores  # noqa: E402
from growsplat.recon.init import estimate_background, initial_points, scene_extent, splats_from_points  # noqa: E402
from growsplat.recon.losses import opacity_loss, photometric_loss, scale_loss  # noqa: E402
from growsplat.recon.trainer import train  # noqa: E402

HOLDOUT = ("cam_03", "cam_11")
SYNC_EVERY = 25
TIMING_START_STEP = 100


@dataclasses.dataclass
class Scene:
    name: str
    train: list
    test: list
    init: Cloud
    config: ReconConfig


def fern_scene(config: ReconConfig, scale: float) -> Scene:
    from growsplat.recon.llff import load_llff

    scene = load_llff(DEFAULT_DATA)
    return Scene(
        "fern",
        [resize_view(v, scale) for v in scene.train],
        [resize_view(v, scale) for v in scene.test],
        scene.points,
        dataclasses.replace(config, init_colours_from_images=False),
    )


def synthetic_scene(config: ReconConfig, width: int, height: int, device: torch.device, folder: Path) -> Scene:
    from growsplat.data import day_views, load_plant
    from growsplat.io.cloud_io import read_cloud
    from growsplat.synthetic.dataset import SyntheticConfig, generate
    from growsplat.synthetic.plant import GrowthParams

    # A 40-day-old plant: leaves, stem and petioles of every size class.
    plant_dir = generate(folder / "plant", days=1, width=width, height=height, seed=0, device=device,
                         config=SyntheticConfig(growth=GrowthParams(first_capture_age_days=40.0)))  # fmt: skip
    plant = load_plant(plant_dir)
    views = day_views(plant.days[0], plant.rig)
    return Scene(
        f"synthetic {width}x{height}",
        [v for v in views if v.name not in HOLDOUT],
        [v for v in views if v.name in HOLDOUT],
        read_cloud(plant.days[0].points_path),
        config,
    )


def loop_seconds_per_iteration(times: list[tuple[int, float]]) -> float:
    """Seconds per step between the first sync at or after TIMING_START_STEP (or half-way) and the last one."""
    first = min(TIMING_START_STEP, times[-1][0] // 2)
    start = next((s, t) for s, t in times if s >= first)
    end = times[-1]
    return (end[1] - start[1]) / max(end[0] - start[0], 1)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def run_ours(scene: Scene, device: torch.device, save: Path | None = None) -> dict:
    """Train with growsplat.recon.train; figures of the held-out views (our rasterizer).

    ``save``: write the trained splats there (INRIA PLY), e.g. for tools/bench_rasterizer.py --splats.
    """
    from growsplat.recon.evaluate import evaluate

    times: list[tuple[int, float]] = []

    def log(step, scalars, render=None):
        if scalars and (step % SYNC_EVERY == SYNC_EVERY - 1 or step == scene.config.iterations - 1):
            times.append((step, time.perf_counter()))

    config = dataclasses.replace(scene.config, sync_every=SYNC_EVERY, log_images_every=0)
    _sync(device)
    start = time.perf_counter()
    result = train(scene.train, scene.init, config, device, progress=False, log=log)
    _sync(device)
    total = time.perf_counter() - start
    scores = evaluate(result.splats, scene.test, result.background)
    if save is not None:
        write_splat_ply(save, result.splats)
    return {
        "impl": "ours",
        "gaussians": len(result.splats),
        "train_psnr": result.metrics["train_psnr_masked"],
        **scores.mean(),
        "seconds_total": total,
        "ms_per_iteration": 1e3 * loop_seconds_per_iteration(times),
    }


def run_gsplat(scene: Scene, device: torch.device) -> dict:
    """The same recipe on gsplat 1.5.3: rasterization + MCMCStrategy, per-parameter Adam."""
    from gsplat import rasterization
    from gsplat.strategy import MCMCStrategy as GsplatMCMC

    config = scene.config
    generator = torch.Generator().manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    _sync(device)
    start = time.perf_counter()
    colours = None if config.init_colours_from_images else scene.init.colors
    points, colours = initial_points(scene.train, scene.init.points, colours, config, rng)
    init = splats_from_points(points, colours, config, device, generator)
    params = torch.nn.ParameterDict({
        "means": init.means, "quats": init.quats, "scales": init.log_scales, "opacities": init.logit_opacities,
        "sh0": init.sh_dc[:, None, :].contiguous(), "shN": init.sh_rest,
    })  # fmt: skip
    extent = scene_extent([v.camera for v in scene.train], config.extent_margin)
    lrs = {"means": config.means_lr * extent, "quats": config.quats_lr, "scales": config.scales_lr,
           "opacities": config.opacities_lr, "sh0": config.sh_dc_lr, "shN": config.sh_rest_lr}  # fmt: skip
    optimizers = {k: torch.optim.Adam([{"params": p, "lr": lrs[k], "name": k}], eps=config.adam_eps) for k, p in params.items()}
    gamma = (config.means_lr_final / config.means_lr) ** (1.0 / config.iterations)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizers["means"], gamma=gamma)
    strategy = GsplatMCMC(
        cap_max=config.cap_max, noise_lr=config.noise_lr, refine_start_iter=config.refine_start,
        refine_stop_iter=config.refine_stop, refine_every=config.refine_every, min_opacity=config.min_opacity,
    )  # fmt: skip
    strategy.check_sanity(params, optimizers)
    state = strategy.initialize_state()

    bg_rgb = estimate_background(scene.train) if config.background is None else config.background
    background = torch.tensor(bg_rgb, dtype=torch.float32, device=device)
    cams = [_gsplat_camera(v.camera, device) for v in scene.train]
    images = [torch.from_numpy(v.image).to(device) for v in scene.train]
    masks = [None if v.mask is None else torch.from_numpy(v.mask).to(device) for v in scene.train]
    targets = [composite_reference(im, m, background) for im, m in zip(images, masks)]

    def render(i_cam, degree):
        viewmat, K, w, h = i_cam
        colors = torch.cat([params["sh0"], params["shN"]], dim=1)
        rgb, alpha, info = rasterization(
            params["means"], params["quats"], torch.exp(params["scales"]), torch.sigmoid(params["opacities"]),
            colors, viewmat[None], K[None], w, h, sh_degree=degree, backgrounds=background[None],
            near_plane=0.01, packed=False,
        )  # fmt: skip
        return rgb[0], alpha[0, ..., 0], info

    times: list[tuple[int, float]] = []
    pending: list[torch.Tensor] = []
    order: list[int] = []
    for step in range(config.iterations):
        if not order:
            order = torch.randperm(len(scene.train), generator=generator).tolist()
        i = order.pop()
        degree = min(step // config.sh_degree_interval, config.sh_degree)
        rgb, alpha, info = render(cams[i], degree)
        loss = (
            photometric_loss(rgb, targets[i], masks[i], config.ssim_lambda)
            + opacity_loss(alpha, masks[i], params["opacities"], config)
            + scale_loss(params["scales"], config)
        )
        loss.backward()
        for opt in optimizers.values():
            opt.step()
            opt.zero_grad(set_to_none=True)
        scheduler.step()
        strategy.step_post_backward(params, optimizers, state, step, info, lr=scheduler.get_last_lr()[0])
        pending.append(loss.detach())
        if len(pending) == SYNC_EVERY or step == config.iterations - 1:
            if not torch.isfinite(torch.stack(pending)).all():
                raise RuntimeError(f"gsplat run diverged before step {step}")
            pending = []
            times.append((step, time.perf_counter()))
    _sync(device)
    total = time.perf_counter() - start

    with torch.no_grad():
        scores, train_psnr = [], []
        for view in scene.test:
            rgb, _, _ = render(_gsplat_camera(view.camera, device), config.sh_degree)
            image = torch.from_numpy(view.image).to(device)
            mask = None if view.mask is None else torch.from_numpy(view.mask).to(device)
            scores.append(view_scores(view.name, rgb, image, mask, background))
        for i, view in enumerate(scene.train):
            rgb, _, _ = render(cams[i], config.sh_degree)
            train_psnr.append(view_scores(view.name, rgb, images[i], masks[i], background).psnr_masked)
    return {
        "impl": "gsplat 1.5.3",
        "gaussians": int(params["means"].shape[0]),
        "train_psnr": float(np.mean(train_psnr)),
        **Evaluation(tuple(scores)).mean(),
        "seconds_total": total,
        "ms_per_iteration": 1e3 * loop_seconds_per_iteration(times),
    }


def _gsplat_camera(camera, device):
    """(world-to-camera, K with gsplat's pixel centres at +0.5, width, height)."""
    K = camera.K.copy()
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return (
        torch.tensor(camera.T_cam_world, dtype=torch.float32, device=device),
        torch.tensor(K, dtype=torch.float32, device=device),
        camera.width,
        camera.height,
    )


def markdown(report: dict) -> str:
    lines = [
        f"Command: `{report['command']}`",
        "",
        f"Device: {report['device']}; {report['date']}; iterations {report['iterations']}, cap {report['cap_max']}, "
        f"lighting factor {'on' if report['lighting'] else 'off'} (ours).",
        "",
        "| scene | impl | Gaussians | held-out PSNR mask | SSIM mask | PSNR full | SSIM full | train PSNR | ms / it | total s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in report["runs"]:
        lines.append(
            f"| {r['scene']} | {r['impl']} | {r['gaussians']} | {r['psnr_masked']:.2f} | {r['ssim_masked']:.3f} | "
            f"{r['psnr_full']:.2f} | {r['ssim_full']:.3f} | {r['train_psnr']:.2f} | {r['ms_per_iteration']:.1f} | "
            f"{r['seconds_total']:.0f} |"
        )
    for scene, diff in report.get("ours_minus_gsplat", {}).items():
        lines.append("")
        lines.append(f"- {scene}: ours - gsplat = {diff['psnr_masked']:+.2f} dB (mask), {diff['psnr_full']:+.2f} dB (full), "
                     f"time per iteration x{diff['time_ratio']:.2f}")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cuda")
    parser.add_argument("--scenes", nargs="+", choices=("fern", "synthetic"), default=["fern", "synthetic"])
    parser.add_argument("--iterations", type=int, default=7000)
    parser.add_argument("--cap-max", type=int, default=300_000)
    parser.add_argument("--synthetic-size", type=int, nargs=2, default=(1024, 768), metavar=("W", "H"))
    parser.add_argument("--fern-scale", type=float, default=1.0, help="further downscale of fern's images_8")
    parser.add_argument("--no-lighting", action="store_true", help="train ours without the lighting factor")
    parser.add_argument("--no-gsplat", action="store_true", help="ours only (e.g. on CPU)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save-splats", type=Path, default=None, metavar="DIR",
                        help="write our trained splats per scene as DIR/<fern|synthetic>.ply")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)

    device = torch.device(args.device)
    config = ReconConfig(iterations=args.iterations, cap_max=args.cap_max, seed=args.seed, lighting=not args.no_lighting)
    with tempfile.TemporaryDirectory() as tmp:
        scenes = []
        for name in args.scenes:
            if name == "fern":
                scenes.append(fern_scene(config, args.fern_scale))
            else:
                scenes.append(synthetic_scene(config, *args.synthetic_size, device, Path(tmp)))
        warm = dataclasses.replace(scenes[0], config=dataclasses.replace(scenes[0].config, iterations=30))
        runners = [run_ours] + ([] if args.no_gsplat else [run_gsplat])
        for runner in runners:
            runner(warm, device)
        runs = []
        for scene in scenes:
            for runner in runners:
                extra = {}
                if runner is run_ours and args.save_splats is not None:
                    extra["save"] = args.save_splats / f"{scene.name.split()[0]}.ply"
                result = {"scene": scene.name, **runner(scene, device, **extra)}
                print(json.dumps(result), flush=True)
                runs.append(result)
    report = {
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else f"cpu ({platform.processor() or platform.machine()})",
        "date": datetime.date.today().isoformat(),
        "command": " ".join(["python3", "tools/bench_recon.py", *(argv if argv is not None else sys.argv[1:])]),
        "iterations": args.iterations,
        "cap_max": args.cap_max,
        "lighting": not args.no_lighting,
        "runs": runs,
    }
    if not args.no_gsplat:
        report["ours_minus_gsplat"] = {}
        for scene in scenes:
            ours, theirs = (next(r for r in runs if r["scene"] == scene.name and r["impl"].startswith(k)) for k in ("ours", "gsplat"))
            report["ours_minus_gsplat"][scene.name] = {
                "psnr_masked": ours["psnr_masked"] - theirs["psnr_masked"],
                "psnr_full": ours["psnr_full"] - theirs["psnr_full"],
                "time_ratio": ours["ms_per_iteration"] / theirs["ms_per_iteration"],
            }
    write_json(args.out / "bench_recon.json", report)
    write_text(args.out / "bench_recon.md", markdown(report))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
