"""growsplat synth OUT --days N --res W H --seed S [--realism none|real|hard]: a synthetic growing plant
with ground truth."""

from __future__ import annotations

import sys
from pathlib import Path

from growsplat.synthetic.realism import DEFAULT_REALISM, REALISM


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "synth",
        help="write a synthetic growing plant (15-camera renders, masks, points.ply, ground truth)",
        description="Render a procedural plant in a pot on N capture days (1-3 days apart) through a "
        "Maxi-Marvin-like rig of 15 HALCON division cameras. Writes OUT/calibration/, one folder per "
        "day (images/, masks/, points.ply) and OUT/ground_truth.json with each day's placement "
        "T_rig_plant, plant height, leaf area, leaf count and mesh. Same seed and size: same bytes.",
    )
    p.add_argument("out", type=Path, help="output plant folder (must be empty unless --overwrite)")
    p.add_argument("--days", type=int, default=3, help="number of capture days (default: 3)")
    p.add_argument("--res", type=int, nargs=2, metavar=("W", "H"), default=(96, 80),
                   help="image width and height [pixels] (default: 96 80)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="random seed of plant, schedule and placements (default: 0)")
    p.add_argument("--samples", type=int, default=2, help="anti-aliasing rays per pixel and axis (default: 2)")
    p.add_argument("--realism", choices=tuple(REALISM), default=DEFAULT_REALISM,
                   help="what the rig gets wrong: none (ideal images, exact masks and calibration, a still "
                   "plant), real (per-camera exposure, white balance, vignetting, noise, blur, mask errors, "
                   "calibration drift, leaf motion and sway) or hard (real plus a neighbour's leaf at some "
                   f"image borders and one badly exposed camera a day); default: {DEFAULT_REALISM}")  # fmt: skip
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    p.add_argument("--overwrite", action="store_true", help="replace the files of an earlier run in OUT")
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    from growsplat.synthetic import Shading, SyntheticConfig, generate

    width, height = args.res
    if args.days < 1 or width < 1 or height < 1 or args.samples < 1:
        print("synth: --days, --res and --samples must be positive", file=sys.stderr)
        return 1
    config = SyntheticConfig(
        shading=dataclasses.replace(Shading(), samples_per_axis=args.samples), realism=REALISM[args.realism]
    )
    try:
        out = generate(
            args.out, args.days, width, height, args.seed, args.device, config, args.overwrite, progress=True
        )
    except FileExistsError as e:
        print(e, file=sys.stderr)
        return 1
    print(f"{out}: {args.days} days of a synthetic plant at {width}x{height} px (seed {args.seed}, "
          f"realism {args.realism})")  # fmt: skip
    return 0
