"""growsplat traits CLOUD [--up X Y Z] [--unit m|mm] [--json OUT] [--labels OUT.ply]: organs and traits."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

# A plant cloud whose extent (1..99 % diagonal) exceeds this many metres is in another unit.
MAX_PLANT_SIZE_M = 5.0
UNIT_SCALE = {"m": 1.0, "mm": 1e-3}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "traits",
        help="segment a plant cloud into stem and leaves and measure them (PLY, or x y z [r g b] text)",
        description="Segment a plant-only cloud into the stem and each leaf (geodesic level sets along the "
        "plant's surface) and measure the traits of growsplat/organs.py: plant height, leaf count and "
        "areas (the curved surface), stem length and base diameter, internodes, per-leaf length, width, "
        "inclination, azimuth and insertion height. Heights are along the stem axis fitted to the cloud "
        "(its plant frame is in the JSON). Prints JSON with the units in its names (metres, degrees); "
        "exit code 2 when no stem is found.",
    )
    p.add_argument("cloud", type=Path, help="plant-only cloud (.ply, or .xyz/.xyzrgb/.txt text)")
    p.add_argument("--up", type=float, nargs=3, default=(0.0, 0.0, 1.0), metavar=("X", "Y", "Z"),
                   help="the growth direction in the cloud's frame, roughly: the stem fitted nearest it is the "
                        "plant's axis (default 0 0 1)")
    p.add_argument("--unit", choices=tuple(UNIT_SCALE), default="m", help="length unit of the file (default m)")
    p.add_argument("--json", type=Path, default=None, help="also write the traits JSON here")
    p.add_argument("--labels", type=Path, default=None,
                   help="write the input points, in input order, with an int property 'organ' "
                        "(0 stem, 1..n leaves, -1 unassigned) to this PLY")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available, else cpu")
    p.set_defaults(func=run)


def plant_frame_of(cloud, up, device: str = "cpu") -> np.ndarray:
    """T_cloud_plant (4 x 4): the plant frame (origin at the stem base, z along the stem) of a cloud;
    with ``up`` the stem near that direction, without it the best stem along any principal axis
    (which a leaf hanging straight down can win: the real maize plant's does).

    With ``up``, when no fit near it tracks a real stem (frame.GOOD_STEM_SCORE), the one pass along
    ``up`` itself competes: a sparse seedling's fits drift onto a leaf (real maize plant12
    2023-02-15, 634 points: 0.21 for a fit 16 deg off that put the base on a leaf 5 cm up, 0.22 for
    the pass at the stem). Registration keeps stem_frame_near's answer, which moves with the cloud;
    a measurement of one file needs no such equivariance.
    """
    from growsplat.register.frame import GOOD_STEM_SCORE, plant_frame, stem_frame_near
    from growsplat.register.pair import PairConfig, downsampled

    # The stem fit as registration does it: on at most PairConfig.max_points (a laser scan's
    # 340 000 points took minutes, and the fit needs no more).
    cloud = downsampled(cloud, PairConfig().max_points)
    if up is None:
        return plant_frame(cloud, None, device).T_cloud_plant()
    frame = stem_frame_near(cloud, up, device=device)
    if frame.score < GOOD_STEM_SCORE:
        frame = max(frame, plant_frame(cloud, up, device), key=lambda f: f.score)
    return frame.T_cloud_plant()


def run(args) -> int:
    from growsplat.cloud import Cloud, EmptyCloudError, plant_size
    from growsplat.geometry import invert_transform, make_transform, transform_points
    from growsplat.io.atomic import write_json
    from growsplat.io.cloud_io import CloudFileError, read_cloud, write_labelled_cloud_ply
    from growsplat.traits import NotAPlantError, TraitsConfig, measure_plant
    from growsplat.warp_runtime import default_device

    device = args.device or default_device().type
    if np.linalg.norm(args.up) == 0:
        print("traits: --up must be a non-zero direction", file=sys.stderr)
        return 1
    try:
        cloud = read_cloud(args.cloud)
    except CloudFileError as error:
        print(error, file=sys.stderr)
        return 1
    if len(cloud) < TraitsConfig().min_points:
        print(f"traits: {args.cloud}: {len(cloud)} points, needs at least {TraitsConfig().min_points}",
              file=sys.stderr)
        return 1
    points = cloud.points * UNIT_SCALE[args.unit]
    size = plant_size(points)
    if size > MAX_PLANT_SIZE_M:
        print(f"traits: {args.cloud} spans {size:.3g} {args.unit}, more than a plant in metres; if the file "
              f"is in millimetres, pass --unit mm", file=sys.stderr)
        return 1
    try:
        T_cloud_plant = plant_frame_of(Cloud(points), args.up, device)
        result = measure_plant(transform_points(invert_transform(T_cloud_plant), points), TraitsConfig(), device)
    except (EmptyCloudError, NotAPlantError) as error:
        print(f"{error} ({args.cloud})", file=sys.stderr)
        return 2
    T_cloud_plant = T_cloud_plant @ make_transform(np.eye(3), [0.0, 0.0, result.foot_z_m])
    out = result.traits.to_json() | {"plant_frame": {
        "T_cloud_plant": T_cloud_plant.tolist(),
        "note": "maps the plant frame (metres; origin at the stem base, z along the stem) into the file's "
                "frame (metres, whatever --unit the file was in)"}}
    if args.labels is not None:
        write_labelled_cloud_ply(args.labels, cloud, result.organ)
    if args.json is not None:
        write_json(args.json, out)
    print(json.dumps(out, indent=2))
    return 0
