"""growsplat track SOURCE TARGET --out DIR [--query POINTS]: the rigid pose and the growth between two captures."""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from growsplat.commands.registration_options import add_registration_arguments, pair_config
from growsplat.commands.traits import MAX_PLANT_SIZE_M, UNIT_SCALE

MIN_POINTS = 50  # what the registration and the growth solve need of each cloud
# Consecutive captures of one plant differ in size by growth (real maize: 2.8x in 8 days); a larger
# ratio is two units, or two plants.
MAX_SIZE_RATIO = 10.0
TRACK_JSON, SOURCE_MOVED, QUERY_MOVED, FIELD_FILE = ("track.json", "source_moved.ply", "query_moved.xyz",
                                                     "deformation.npz")
UNITS_NOTE = ("transform (SOURCE -> TARGET, row-major) and the written source_moved.ply and query_moved.xyz are in "
              "the files' unit (--unit); beta [m^2], the *_m keys, inlier_rmse, rigid_inlier_rmse and the "
              "registration's inlier_rmse are in metres; deformation.npz is in metres (its apply takes and "
              "returns SOURCE points in metres: multiply file coordinates by the unit's metres first)")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "track",
        help="the rigid pose and the non-rigid growth from an older capture to a newer one "
             "(PLY or x y z [r g b] text)",
        description="Carry SOURCE (the older capture of a plant) onto TARGET (the newer one, in any frame): "
        "the rigid transform T as `growsplat align` finds it, then the growth d bounded by d^T d <= beta "
        "(growsplat.deform: an embedded deformation graph). Writes into DIR: track.json {transform (4 x 4 "
        "row-major, SOURCE -> TARGET, the files' unit), beta [m^2], max_displacement_m, mean_displacement_m, "
        "fitness, inlier_rmse [m], ..., registration {path, confidence, checks, ...}, seconds (the whole "
        "command), units}; source_moved.ply (SOURCE's points moved by T and d, in SOURCE's order, colours "
        "kept, normals not written); deformation.npz (the field, in metres); with --query, query_moved.xyz "
        "(the query points moved, one x y z line each, in order). track.json is written last and the JSON "
        "is also printed. Exit code 1 for bad input (nothing is written); exit code 2 when the "
        "registration or the growth solve fails its checks or the clouds do not overlap: one line with "
        "the reason, and DIR then holds only track.json with \"ok\": false and the reason (the other "
        "files of an earlier run there are removed).",
    )
    p.add_argument("source", type=Path, help="the older capture (.ply, or .xyz/.xyzrgb/.txt text)")
    p.add_argument("target", type=Path, help="the newer capture (.ply, or .xyz/.xyzrgb/.txt text), any frame")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--query", type=Path, default=None, metavar="POINTS",
                   help="a text file of 'x y z' lines (SOURCE's frame and unit; '#' comments and blank lines "
                        "skipped) to move into TARGET: written to DIR/query_moved.xyz")
    p.add_argument("--unit", choices=tuple(UNIT_SCALE), default="m", help="length unit of the files (default m)")
    p.add_argument("--days", type=float, default=1.0,
                   help="days between the captures (default 1): the growth bound sqrt(beta) grows with it")
    p.add_argument("--beta", type=float, default=None,
                   help="bound on the non-rigid displacement d^T d of every point [m^2, whatever --unit]; "
                        "overrides the bound from --days (growth per day x plant size x days, squared)")
    add_registration_arguments(p, "growth direction in both clouds' frames, for --level conveyor, frame, axis "
                               "and auto (default 0 0 1)", default_level="auto")
    p.set_defaults(func=run)


class InputError(ValueError):
    """An input the command refuses (exit code 1); the message names the file or option."""


def read_query(path: Path) -> np.ndarray:
    """(N, 3) points of a query file: one 'x y z' a line (spaces, tabs or commas; '#' comments)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (expected a text file of x y z lines)") from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"{path}: cannot read the query points ({error})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split("#", 1)[0].replace(",", " ").split()
        if not fields:
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            values = []
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise InputError(f"{path}: line {number}: expected three numbers 'x y z', got {line.strip()!r}")
        rows.append(values)
    if not rows:
        raise InputError(f"{path}: holds no query points (expected x y z lines)")
    return np.array(rows, dtype=np.float64)


def check_options(args) -> None:
    if np.linalg.norm(args.up) == 0 or not np.all(np.isfinite(args.up)):
        raise InputError("--up must be a non-zero direction")
    if not (math.isfinite(args.days) and args.days > 0):
        raise InputError(f"--days must be a positive number of days, got {args.days:g}")
    if args.beta is not None and not (math.isfinite(args.beta) and args.beta > 0):
        raise InputError(f"--beta must be a positive bound on d^T d [m^2], got {args.beta:g}")
    if args.out.exists() and not args.out.is_dir():
        raise InputError(f"--out {args.out}: exists and is not a folder")


def read_clouds(args):
    """SOURCE and TARGET as read, and scaled to metres; InputError for what the solve cannot take."""
    from growsplat.cloud import Cloud, plant_size
    from growsplat.io.cloud_io import CloudFileError, read_cloud

    scale = UNIT_SCALE[args.unit]
    read, metres = [], []
    for path in (args.source, args.target):
        try:
            cloud = read_cloud(path)
        except CloudFileError as error:
            raise InputError(str(error)) from None
        if len(cloud) < MIN_POINTS:
            raise InputError(f"{path}: {len(cloud)} points, needs at least {MIN_POINTS}")
        points = cloud.points * scale
        size = plant_size(points)
        if size > MAX_PLANT_SIZE_M:
            hint = ("more than a plant in metres; if the files are in millimetres, pass --unit mm"
                    if args.unit == "m" else f"more than {MAX_PLANT_SIZE_M:g} m, too large for a plant")
            raise InputError(f"{path} spans {size / scale:.3g} {args.unit}, {hint}")
        read.append(cloud)
        metres.append(Cloud(points, cloud.colors))
    sizes = [plant_size(c.points) for c in metres]
    if max(sizes) > MAX_SIZE_RATIO * min(sizes):
        raise InputError(f"{args.source} spans {sizes[0] / scale:.3g} {args.unit} and {args.target} "
                         f"{sizes[1] / scale:.3g} {args.unit}, {max(sizes) / min(sizes):.0f}x apart: give both "
                         "captures of the plant in the same unit")
    return read, metres


def in_file_unit(T: np.ndarray, scale: float) -> list:
    """The rigid 4x4 of metres as a row-major list in the files' unit (the translation scaled back)."""
    T = np.array(T, dtype=np.float64)
    T[:3, 3] /= scale
    return T.tolist()


def registration_json(result) -> dict:
    out = result.to_json()
    return {k: out[k] for k in ("path", "confidence", "fitness", "inlier_rmse", "seconds", "ok", "reason", "checks")}


def write_failure(out_dir: Path, record: dict) -> str:
    """DIR holding only track.json with ok false (the other outputs of an earlier run removed);
    returns a note for the one line printed."""
    from growsplat.io.atomic import write_json

    try:
        for name in (SOURCE_MOVED, QUERY_MOVED, FIELD_FILE):
            (out_dir / name).unlink(missing_ok=True)
        write_json(out_dir / TRACK_JSON, record)
    except OSError as error:
        return f"; {out_dir / TRACK_JSON} could not be written ({error})"
    return f"; see {out_dir / TRACK_JSON}"


def write_outputs(out_dir: Path, source, moved: np.ndarray, moved_query: np.ndarray | None, field,
                  record: dict) -> None:
    """The outputs of a good solve (points in the files' unit); track.json last, so that a folder
    without it is not complete."""
    from growsplat.cloud import Cloud
    from growsplat.io.atomic import write_json, write_text
    from growsplat.io.cloud_io import write_cloud_ply

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / TRACK_JSON).unlink(missing_ok=True)
    write_cloud_ply(out_dir / SOURCE_MOVED, Cloud(moved, source.colors))
    if moved_query is not None:
        write_text(out_dir / QUERY_MOVED, "".join(f"{x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in moved_query))
    else:
        (out_dir / QUERY_MOVED).unlink(missing_ok=True)
    field.save(out_dir / FIELD_FILE)
    write_json(out_dir / TRACK_JSON, record)


def run(args) -> int:
    start = time.perf_counter()
    from growsplat.cloud import EmptyCloudError
    from growsplat.deform import DeformationError, solve_growth
    from growsplat.geometry import invert_transform
    from growsplat.register.pair import register_pair
    from growsplat.warp_runtime import default_device

    device = args.device or default_device().type
    scale = UNIT_SCALE[args.unit]
    try:
        check_options(args)
        (source, _), (source_m, target_m) = read_clouds(args)
        query = read_query(args.query) if args.query is not None else None
    except InputError as error:
        print(f"track: {error}", file=sys.stderr)
        return 1

    config = pair_config(args)
    record = {"ok": False, "reason": "", "stage": "registration", "unit": args.unit, "days": float(args.days),
              "units": UNITS_NOTE}
    try:
        registration = register_pair(target_m, source_m, config, device, np.random.default_rng(args.seed))
    except EmptyCloudError as error:
        print(f"track: {error}", file=sys.stderr)
        return 1
    record["registration"] = registration_json(registration)
    if not registration.ok:
        hint = "that both files show the same plant" if config.level in ("free", "auto") else \
            "--up (the growth direction in the files' frames), --level free, and that both files show the same plant"
        record["reason"] = f"the registration failed its checks ({registration.reason})"
        record["seconds"] = time.perf_counter() - start
        note = write_failure(args.out, record)
        print(f"track: {record['reason']}. Check {hint}{note}", file=sys.stderr)
        return 2

    # register_pair maps the newer cloud into the older's frame; the growth runs SOURCE -> TARGET.
    T = invert_transform(registration.T_target_source)
    record |= {"stage": "growth", "transform": in_file_unit(T, scale)}
    try:
        growth = solve_growth(source_m, target_m, T, days=args.days, device=device, beta=args.beta)
    except DeformationError as error:
        record["reason"] = str(error)
        record["seconds"] = time.perf_counter() - start
        note = write_failure(args.out, record)
        print(f"track: {error}{note}", file=sys.stderr)
        return 2
    record = {**growth.to_json(), "transform": in_file_unit(T, scale), "seconds": time.perf_counter() - start,
              "growth_seconds": float(growth.seconds), "unit": args.unit, "days": float(args.days),
              "registration": record["registration"], "units": UNITS_NOTE}
    if not growth.ok:
        record["stage"] = "growth"
        record["reason"] = f"the growth solve failed its checks ({growth.reason})"
        note = write_failure(args.out, record)
        print(f"track: {record['reason']}{note}", file=sys.stderr)
        return 2
    moved = growth.field.apply(source_m.points, device) / scale
    moved_query = None if query is None else growth.field.apply(query * scale, device) / scale
    record["seconds"] = time.perf_counter() - start
    try:
        write_outputs(args.out, source, moved, moved_query, growth.field, record)
    except OSError as error:
        with contextlib.suppress(OSError):  # no half set of outputs (track.json is already gone)
            for name in (SOURCE_MOVED, QUERY_MOVED, FIELD_FILE):
                (args.out / name).unlink(missing_ok=True)
        print(f"track: cannot write the results into {args.out} ({error})", file=sys.stderr)
        return 1
    print(json.dumps(record, indent=2))
    return 0
