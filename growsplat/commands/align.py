"""growsplat align SOURCE TARGET [--json OUT]: the rigid transform mapping SOURCE into TARGET's frame."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from growsplat.commands.registration_options import add_registration_arguments, pair_config


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "align",
        help="register two point clouds of a plant (PLY or x y z [r g b] text, any unit)",
        description="Find the rigid transform mapping SOURCE into TARGET's frame, for two captures of a "
        "(possibly grown) plant in any frames. By default (--level auto) each file is stood on its stem "
        "fit nearest --up (path \"axis\"): a yaw and shift search about the stems scored by how much of "
        "TARGET (taken as the older capture) SOURCE covers, then robust multi-scale ICP. Where a file has "
        "no stem near --up, or that answer fails its checks, a search over every rotation and a 6-DoF "
        "ICP decide (path \"free\"). Rig clouds that share an upright frame can say so with --level "
        "conveyor or frame. All lengths scale with the plant, so millimetre and metre data both work; "
        "clouds over 40 000 points are voxel-downsampled first. Prints JSON {transform (4 x 4 "
        "row-major), fitness, inlier_rmse, confidence, path (the levelling taken), checks, seconds, "
        "reason}; exit code 2 when the result fails a check (no transform is printed then).",
    )
    p.add_argument("source", type=Path, help="cloud to move (.ply, or .xyz/.xyzrgb/.txt text)")
    p.add_argument("target", type=Path, help="reference cloud (the older capture)")
    p.add_argument("--json", type=Path, default=None, help="also write the result JSON here")
    add_registration_arguments(p, "growth direction in both clouds' frames, for --level conveyor, frame, axis "
                               "and auto (default 0 0 1)", default_level="auto")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from growsplat.cloud import EmptyCloudError
    from growsplat.io.atomic import write_json
    from growsplat.io.cloud_io import CloudFileError, read_cloud
    from growsplat.register.pair import register_pair
    from growsplat.warp_runtime import default_device

    device = args.device or default_device().type
    if np.linalg.norm(args.up) == 0:
        print("align: --up must be a non-zero direction", file=sys.stderr)
        return 1
    try:
        source, target = read_cloud(args.source), read_cloud(args.target)
    except CloudFileError as error:
        print(error, file=sys.stderr)
        return 1
    config = pair_config(args)
    try:
        result = register_pair(source, target, config, device, np.random.default_rng(args.seed))
    except EmptyCloudError as error:
        print(f"align: {error}", file=sys.stderr)
        return 1
    if not result.ok:
        hint = "that both files show the same plant" if config.level in ("free", "auto") else \
            "--up (the growth direction in the files' frames), --level free, and that both files show the same plant"
        print(f"align: the registration failed its checks ({result.reason}). Check {hint}.", file=sys.stderr)
        return 2
    out = {k: v for k, v in result.to_json().items() if k != "ok"}
    print(json.dumps(out, indent=2))
    if args.json is not None:
        write_json(args.json, out)
    return 0
