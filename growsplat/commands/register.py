"""growsplat register PLANT_OUT: chain a reconstructed sequence into one world frame (registration_chain.json)."""

from __future__ import annotations

import sys
from pathlib import Path

from growsplat.commands.registration_options import add_registration_arguments, pair_config

# Not transforms.json: `run` writes that one, in its own schema and with its own filter settings.
CHAIN_FILE = "registration_chain.json"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "register",
        help="register every day of a reconstructed plant to the previous one; write registration_chain.json",
        description="For PLANT_OUT/<YYYY-MM-DD>/splats.ply (INRIA splat PLY; or cloud.ply, a plain point cloud) "
        "filter the splats into a cloud, register each day to the last good earlier day and compose the "
        "world poses (W: stem base of the first day, +z up). Writes PLANT_OUT/registration_chain.json with per "
        "day T_prev_k, T_W_k (4 x 4 row-major), fitness, inlier_rmse, confidence, checks and ok (the "
        "transforms.json of `growsplat run` is left as run wrote it); a failed day is flagged and the "
        "chain continues from the last good day. Exit code 2 if any day failed.",
    )
    p.add_argument("plant_out", type=Path, help="folder with one <YYYY-MM-DD> sub-folder per day")
    add_registration_arguments(p, "growth direction in the rig frame (default 0 0 1)")
    p.set_defaults(func=run)


def day_clouds(plant_out: Path, device: str):
    """[(date, cloud, filter counts or None)] in date order; raises ValueError naming what is missing."""
    from growsplat.data import is_date
    from growsplat.io.cloud_io import read_cloud
    from growsplat.io.splat_ply import read_splat_ply
    from growsplat.register.filter import splats_to_cloud

    if not plant_out.is_dir():
        raise ValueError(f"{plant_out}: not a folder")
    days = sorted(d for d in plant_out.iterdir() if d.is_dir() and is_date(d.name))
    if not days:
        raise ValueError(f"{plant_out}: no <YYYY-MM-DD> day folders")
    out = []
    for d in days:
        if (d / "splats.ply").is_file():
            cloud, counts = splats_to_cloud(read_splat_ply(d / "splats.ply"), device=device)
        elif (d / "cloud.ply").is_file():
            cloud, counts = read_cloud(d / "cloud.ply"), None
        else:
            raise ValueError(f"{d}: neither splats.ply nor cloud.ply; reconstruct the day first")
        out.append((d.name, cloud, counts))
    return out


def run(args) -> int:
    import numpy as np

    from growsplat.io.cloud_io import CloudFileError
    from growsplat.io.splat_ply import SplatPlyError
    from growsplat.register.sequence import register_sequence, write_transforms
    from growsplat.warp_runtime import default_device

    device = args.device or default_device().type
    try:
        days = day_clouds(args.plant_out, device)
    except (ValueError, CloudFileError, SplatPlyError) as error:
        print(f"register: {error}", file=sys.stderr)
        return 1
    for name, cloud, counts in days:
        if counts is not None:
            print(f"{name}: splat filter {counts}")
    config = pair_config(args)
    seq = register_sequence([c for _, c, _ in days], [n for n, _, _ in days], config, device,
                            np.random.default_rng(args.seed), log=print)
    write_transforms(args.plant_out / CHAIN_FILE, seq)
    print(f"wrote {args.plant_out / CHAIN_FILE}")
    return 0 if all(d.ok for d in seq.days) else 2
