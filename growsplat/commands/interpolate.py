"""growsplat interpolate RUN_OUT --at YYYY-MM-DD[THH:MM] --out SPLATS.ply: the plant at any time."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "interpolate",
        help="the splats in W at a time between two registered days of a finished run",
        description="The plant at any time between two registered days of a finished `growsplat run` "
        "(docs/interpolate.md): the older day's Gaussians move along the newer day's growth field "
        "(deformation.npz) by the time fraction, their colours blend towards their partners on the newer "
        "day, newer Gaussians that are no older one's partner (new organs, grown tissue) fade in, carried "
        "back along the field, and older ones without a partner fade out. "
        "Writes an INRIA splat PLY in W and prints JSON {at, older, newer, tau, time_law, extrapolated, "
        "Gaussian counts, seconds}. A time exactly on a registered day gives that day's splats. Exit code 1, "
        "with nothing written, for a malformed time, a time outside the registered days (unless "
        "--extrapolate), a time around a day that failed, or a run without growth fields.",
    )
    p.add_argument("run_out", type=Path, metavar="RUN_OUT", help="the --out folder of a finished `growsplat run`")
    p.add_argument("--at", required=True, metavar="TIME",
                   help="YYYY-MM-DD (midnight, when the captures are dated) or YYYY-MM-DDTHH:MM")
    p.add_argument("--out", type=Path, required=True, metavar="SPLATS.ply", help="the interpolated splats (W)")
    p.add_argument("--law", choices=("linear", "leaf-logistic"), default="linear",
                   help="the time law: linear in time (default), or each leaf along its logistic growth curve "
                        "fitted to leaves.csv (length over the days)")
    p.add_argument("--extrapolate", action="store_true",
                   help="allow a time outside the registered days: the nearest pair's growth carried beyond "
                        "it (an extrapolation, not an observation)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available, else cpu")
    p.set_defaults(func=run)


def run(args) -> int:
    start = time.perf_counter()
    from growsplat.interp import InterpolateConfig, InterpolationError, RunSequence, parse_time
    from growsplat.io.splat_ply import write_splat_ply
    from growsplat.warp_runtime import default_device

    device = args.device or default_device().type
    if args.out.is_dir():
        print(f"interpolate: --out {args.out} is a folder; give the splat file to write (e.g. plant.ply)",
              file=sys.stderr)
        return 1
    try:
        when = parse_time(args.at)
        splats, info = RunSequence(args.run_out).splats_at(when, InterpolateConfig(time_law=args.law), device,
                                                            args.extrapolate)
    except InterpolationError as error:
        print(f"interpolate: {error}", file=sys.stderr)
        return 1
    try:
        write_splat_ply(args.out, splats)
    except OSError as error:
        print(f"interpolate: cannot write {args.out} ({error})", file=sys.stderr)
        return 1
    print(json.dumps(info | {"out": str(args.out), "seconds": time.perf_counter() - start}, indent=2))
    return 0
