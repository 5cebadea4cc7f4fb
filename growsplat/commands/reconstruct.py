"""growsplat reconstruct DAY_DIR --rig RIG --out OUT: train the splats of one capture day."""

from __future__ import annotations

import sys
from pathlib import Path

from growsplat.recon.config import STEPS_BY_DEVICE, profile_note


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "reconstruct",
        help="train Gaussian splats (MCMC densification) on one capture day; writes splats.ply + metrics.json",
        description="Train 3D Gaussian splats on one day folder (images/, masks/, optional points.ply): "
        "masked L1 + D-SSIM, opacity loss outside the masks, per-image lighting factor, MCMC relocation "
        "and growth. Initialises from points.ply when the day has one, else from random points inside "
        "the masks' visual hull. Writes OUT/splats.ply (INRIA 3DGS layout, opens in standard splat "
        "viewers) and OUT/metrics.json (training figures; PSNR/SSIM of --holdout cameras, inside the "
        "mask and on the full image).",
    )
    p.add_argument("day_dir", type=Path, help="capture-day folder (YYYY-MM-DD with images/, masks/, points.ply)")
    p.add_argument("--rig", type=Path, default=None,
                   help="calibration folder or rig JSON/YAML (default: the one in the day's plant folder)")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help="output folder for splats.ply and metrics.json")
    p.add_argument("--holdout", default="", help="comma-separated cameras left out of training and scored, "
                   "e.g. cam_03,cam_11")  # fmt: skip
    p.add_argument("--iterations", type=int, default=None, help="training steps (default: the device's profile, "
                   + ", ".join(f"{n} on {kind}" for kind, n in STEPS_BY_DEVICE.items()) + ")")  # fmt: skip
    p.add_argument("--cap-max", type=int, default=None, help="largest number of Gaussians (default: one per plant pixel of the training views, 1000 to 300000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (runs are deterministic per seed on CPU)")
    p.add_argument("--scale", type=float, default=1.0, help="image scale factor, e.g. 0.5 trains on half-size images")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available, else cpu")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _fail(message: str) -> int:
    print(f"reconstruct: {message}", file=sys.stderr)
    return 1


def run(args) -> int:
    import dataclasses

    import torch

    from growsplat.data import DatasetError, day_views, find_rig_path, load_day
    from growsplat.io.atomic import write_json
    from growsplat.io.cloud_io import CloudFileError, read_cloud
    from growsplat.io.halcon import CalibrationError
    from growsplat.io.rig_files import read_rig
    from growsplat.io.splat_ply import write_splat_ply
    from growsplat.recon.config import ReconConfig
    from growsplat.recon.evaluate import evaluate
    from growsplat.recon.init import InitError
    from growsplat.recon.trainer import ReconstructionDiverged, train
    from growsplat.warp_runtime import default_device

    device = torch.device(args.device) if args.device else default_device()
    if not 0.0 < args.scale <= 1.0:
        return _fail(f"--scale must be in (0, 1], got {args.scale}")
    overrides = {"seed": args.seed}
    if args.iterations is not None:
        overrides["iterations"] = args.iterations
    if args.cap_max is not None:
        overrides["cap_max"] = args.cap_max
    try:
        config = dataclasses.replace(ReconConfig(), **overrides)
        rig = read_rig(args.rig or find_rig_path(args.day_dir.resolve().parent))
        day = load_day(args.day_dir, rig)
    except (ValueError, CalibrationError, DatasetError) as error:
        return _fail(str(error))

    holdout = [name for name in args.holdout.split(",") if name]
    unknown = sorted(set(holdout) - set(rig.names))
    if unknown:
        return _fail(f"--holdout names cameras not in the rig: {', '.join(unknown)} (rig: {', '.join(rig.names)})")
    views = day_views(day, rig, args.scale)
    mask_files = dict(zip(rig.names, day.mask_paths))
    for view in views:
        if not view.mask.any():
            return _fail(f"{mask_files[view.name]}: no plant pixel left after undistortion at scale {args.scale}")
    train_views = [v for v in views if v.name not in holdout]
    test_views = [v for v in views if v.name in holdout]
    if not train_views:
        return _fail("--holdout leaves no camera to train on")

    if day.points_path is not None:
        try:
            init = read_cloud(day.points_path)
        except CloudFileError as error:
            return _fail(str(error))
        init_source = str(day.points_path)
    else:
        init, init_source = None, "visual_hull"
        print(f"reconstruct: {day.folder} has no points.ply; initialising from the masks' visual hull", file=sys.stderr)
    if note := profile_note(config, device.type, "--iterations N"):
        print(f"reconstruct: {note}", file=sys.stderr)
    try:
        result = train(train_views, init, config, device, progress=not args.quiet)
    except (ReconstructionDiverged, InitError, ValueError) as error:
        return _fail(f"{day.folder}: {error}")
    heldout = evaluate(result.splats, test_views, result.background).to_dict() if test_views else None

    write_splat_ply(args.out / "splats.ply", result.splats)
    metrics = {
        "day": day.date,
        "day_dir": str(day.folder),
        "device": device.type,
        "init": init_source,
        "holdout_cameras": holdout,
        "image_scale": args.scale,
        **result.metrics,
        "heldout": heldout,
    }
    write_json(args.out / "metrics.json", metrics)
    summary = f"{args.out / 'splats.ply'}: {result.metrics['gaussians']} Gaussians, train PSNR (mask) " \
              f"{result.metrics['train_psnr_masked']:.2f} dB"  # fmt: skip
    if heldout:
        summary += f", held-out PSNR (mask) {heldout['psnr_masked']:.2f} dB, SSIM (mask) {heldout['ssim_masked']:.3f}"
    print(summary + f", {result.metrics['seconds']:.1f} s")
    return 0
