"""growsplat run PLANT_DIR --out OUT: the whole pipeline on one plant (resumable)."""

from __future__ import annotations

import sys
from pathlib import Path

RERUN_HELP = "Rerun sink: save:FILE.rrd | spawn | connect[:URL] | serve (default: no logging)"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "run",
        help="reconstruct, register and render every day of a plant (resumes when rerun)",
        description="For each capture day: train Gaussian splats, filter them into a point cloud, "
        "register it to the previous day, move it into the world frame W, render an orbit video, segment "
        "the stem and each leaf and measure their traits (leaf ids follow each leaf from day to day); then "
        "the growth video, the daily growth video (the plant interpolated between the days), transforms.json, summary.json, metrics.png and the trait tables traits.csv, "
        "leaves.csv and traits.png. Finished stages are "
        "skipped on a rerun; a changed setting redoes only the stages it affects.",
    )
    p.add_argument("plant_dir", type=Path, help="plant folder (calibration + YYYY-MM-DD day folders)")
    p.add_argument("--out", type=Path, required=True, help="output folder (created; reused to resume)")
    add_run_arguments(p)
    p.set_defaults(func=run)


def add_run_arguments(p) -> None:
    """Arguments shared by ``run`` and ``demo``."""
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    p.add_argument("--rerun", default=None, metavar="SINK", help=RERUN_HELP)
    p.add_argument("--config", type=Path, default=None, help="JSON/YAML file of settings (sections recon, filter, "
                   "register, orbit, traits, deform, interpolate; top-level image_scale, holdout_every)")  # fmt: skip
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one setting, e.g. --set recon.iterations=3000 (repeatable)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def config_from_args(args, base=None):
    from growsplat.config import apply_overrides, load_overrides
    from growsplat.pipeline import RunConfig

    return apply_overrides(base or RunConfig(), load_overrides(args.config, args.set), "settings")


def print_table(records) -> None:
    """The final per-day table."""
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    print(f"{'date':<10}  {'status':<22} {'PSNR dB':>7} {'gauss':>7} {'fitness':>7} {'conf.':>5} {'RMSE mm':>7} "
          f"{'height cm':>9} {'leaves':>6} {'leaf cm2':>8}")
    scaled = lambda v, factor: None if v is None else v * factor  # noqa: E731
    for r in records:
        print(f"{r.date:<10}  {r.status:<22} {fmt(r.psnr_heldout_db, '7.2f')} {fmt(r.num_gaussians, '7d')} "
              f"{fmt(r.registration_fitness, '7.3f')} {fmt(r.registration_confidence, '5.2f')} "
              f"{fmt(scaled(r.registration_rmse_m, 1e3), '7.2f')} {fmt(scaled(r.plant_height_m, 100), '9.1f')} "
              f"{fmt(r.leaf_count, '6d')} {fmt(scaled(r.total_leaf_area_m2, 1e4), '8.1f')}")  # fmt: skip
    for r in records:
        if r.message:
            print(f"  {r.message}")
        if r.traits_error:
            print(f"  {r.date}: no traits: {r.traits_error}")
        if r.skipped_views and r.status != "input_failed":
            print(f"  {r.date}: trained without {len(r.skipped_views)} view(s): "
                  + ", ".join(v.split(":", 1)[0] for v in r.skipped_views) + " (summary.json says why)")


def execute(plant_dir: Path, out: Path, config, args) -> tuple[int, list]:
    """Run the pipeline and report: (exit code: 0 all days ok, 3 some failed, 1 error; day records)."""
    from growsplat.data import DatasetError
    from growsplat.pipeline import run as run_pipeline

    try:
        records = run_pipeline(plant_dir, out, config, args.device, args.rerun, progress=not args.quiet)
    except DatasetError as e:
        print(e, file=sys.stderr)
        return 1, []
    except OSError as e:
        print(f"growsplat run: {e}\n  finished days are kept in {out}; fix the cause and rerun to resume", file=sys.stderr)
        return 1, []
    print_table(records)
    print(f"\nresults in {out}: growth.mp4, growth_daily.mp4, transforms.json, summary.json, metrics.png, traits.csv, leaves.csv, "
          "traits.png, <date>/orbit.mp4, <date>/traits.json, <date>/organs.ply")
    return (0 if all(r.status == "ok" for r in records) else 3), records


def run(args) -> int:
    try:
        config = config_from_args(args)
    except (ValueError, OSError) as e:
        print(f"growsplat run: {e}", file=sys.stderr)
        return 1
    return execute(args.plant_dir, args.out, config, args)[0]
