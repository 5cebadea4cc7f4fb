"""growsplat demo [--out DIR]: a synthetic growing plant through the whole pipeline."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from growsplat.commands.run import add_run_arguments, config_from_args, execute


@dataclass(frozen=True)
class DemoSize:
    """Image size [px], days, training iterations and Gaussian cap of the demo on one device kind."""

    width_px: int
    height_px: int
    days: int
    iterations: int
    cap_max: int
    orbit_px: tuple[int, int]
    orbit_frames: int


# The CPU size keeps the whole demo within a few minutes on two cores (BENCHMARKS.md); at 320 x 256
# a pixel is ~2 mm on the seedling and the trained clouds register only to ~1.7 % of its height
# (0.2-0.5 % at 640 x 512). A GPU affords real training.
SIZES = {
    "cpu": DemoSize(640, 512, 4, 600, 5_000, (320, 240), 72),
    "cuda": DemoSize(640, 512, 5, 7000, 300_000, (640, 480), 120),
}
SEED = 7


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="generate a synthetic growing plant and run the whole pipeline on it",
        description="Writes a synthetic plant (15-camera rig, HALCON calibration, images, masks, "
        "points.ply, ground truth) to OUT/plant and runs `growsplat run` on it into OUT/run, with a "
        "Rerun recording OUT/run/run.rrd; then compares the registration, the growth fields, the plant "
        "interpolated between the days and the traits with the ground truth. "
        "Sizes suit the device: small on CPU (under ten minutes on two cores), larger on CUDA.",
    )
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder (default: demo_out)")
    add_run_arguments(p)
    p.set_defaults(func=run)


def ensure_plant(folder: Path, size: DemoSize, device) -> Path:
    """The demo plant in ``folder`` (captured as realism.DEFAULT_REALISM says: exposure, noise, mask
    errors, calibration drift, leaf motion), generated unless a matching one is already there."""
    from growsplat.synthetic import SyntheticConfig, generate
    from growsplat.synthetic.realism import DEFAULT_REALISM, REALISM

    truth = folder / "ground_truth.json"
    if truth.is_file():
        meta = json.loads(truth.read_text())
        if meta.get("seed") == SEED and meta.get("image_size") == [size.width_px, size.height_px] \
                and len(meta.get("days", [])) == size.days \
                and meta.get("realism", {}).get("preset", "none") == DEFAULT_REALISM:  # fmt: skip
            return folder
    # A demo killed while generating leaves the generator's folders without ground_truth.json (it is
    # written last): the plant is regenerated over them, as over an earlier demo's of another size.
    from growsplat.data import is_date

    ours = folder.is_dir() and all(p.name == "calibration" or is_date(p.name) or p.name.startswith((".", "ground_truth"))
                                   for p in folder.iterdir())  # fmt: skip
    print(f"generating the synthetic plant in {folder} ({size.days} days, {size.width_px}x{size.height_px} px, "
          f"realism {DEFAULT_REALISM})")
    return generate(folder, size.days, size.width_px, size.height_px, SEED, device,
                    SyntheticConfig(realism=REALISM[DEFAULT_REALISM]), overwrite=truth.is_file() or ours,
                    progress=True)  # fmt: skip


def compare_with_truth(plant: Path, run_dir: Path, records, interpolation: bool = True) -> dict:
    """Print each registered pair's error, each growth field's end-point error, the interpolation
    check and each day's leaf count and leaf area against the generator's ground truth; returns the
    figures ({"registration", "growth", "traits"}: lists of per-pair and per-day dicts)."""
    import numpy as np

    from growsplat.deform import DeformationField
    from growsplat.geometry import invert_transform, transform_error, transform_points
    from growsplat.synthetic import GrowthParams
    from growsplat.synthetic.dataset import read_flow, read_ground_truth

    truth = {d.date: d for d in read_ground_truth(plant)}
    figures = {"registration": [], "growth": [], "traits": []}
    # A moving plant's leaves turn it against its pot, which is not in the clouds: the truth of a
    # registration is where the plant stands (GroundTruthDay.T_rig_stance), the pot for a still one.
    print("\nregistration vs the synthetic ground truth (where the plant stands):")
    for r in records:
        if r.T_prev_k is None or r.registered_to is None:
            continue
        T_true = truth[r.registered_to].T_rig_stance @ invert_transform(truth[r.date].T_rig_stance)
        rot_deg, trans_m = transform_error(np.asarray(r.T_prev_k), T_true)
        height = truth[r.date].plant_height_m
        figures["registration"].append({"date": r.date, "to": r.registered_to, "ok": r.status == "ok",
                                        "rotation_deg": rot_deg, "translation_pct": 100 * trans_m / height})
        print(f"  {r.date} -> {r.registered_to}: rotation {rot_deg:.2f} deg, translation {trans_m * 1e3:.2f} mm "
              f"({100 * trans_m / height:.2f}% of the plant height)")  # fmt: skip
    print("\ngrowth vs the synthetic ground truth (the older day's material points carried to the newer):")
    by_date, dates = {r.date: r for r in records}, [r.date for r in records]
    for r in records:
        # The generator's flow runs between consecutive captures only.
        if not r.growth_ok or dates.index(r.date) - dates.index(r.growth_from) != 1:
            continue
        points, moved, _ = read_flow(truth[r.date].flow_from_previous_path)
        start = transform_points(np.asarray(by_date[r.growth_from].T_W_k), points.astype(np.float64))
        goal = transform_points(np.asarray(r.T_W_k), moved.astype(np.float64))
        field = DeformationField.load(run_dir / r.date / "deformation.npz")
        grown, rigid = (float(np.linalg.norm(p - goal, axis=1).mean()) for p in (field.apply(start), start))
        height = truth[r.date].plant_height_m
        figures["growth"].append({"date": r.date, "from": r.growth_from, "epe_pct": 100 * grown / height,
                                  "rigid_pct": 100 * rigid / height})
        print(f"  {r.growth_from} -> {r.date}: mean end-point error {grown * 1e3:.2f} mm "
              f"({100 * grown / height:.2f}% of the plant height; the rigid pose alone {rigid * 1e3:.2f} mm)")
    if not figures["growth"]:
        print("  none to score: the generator's flows join consecutive captures, and no two consecutive days "
              "were both registered")
    if interpolation:
        interpolation_check(run_dir, records, truth, GrowthParams(seed=SEED))
    print("\ntraits vs the synthetic ground truth:")
    for r in records:
        if r.leaf_count is not None:
            true = truth[r.date]
            figures["traits"].append({"date": r.date, "leaf_count": r.leaf_count, "true_leaf_count": true.leaf_count,
                                      "leaf_area_cm2": r.total_leaf_area_m2 * 1e4,
                                      "true_leaf_area_cm2": true.leaf_area_m2 * 1e4})
            print(f"  {r.date}: {r.leaf_count} leaves (truth {true.leaf_count}), leaf area "
                  f"{r.total_leaf_area_m2 * 1e4:.1f} cm2 (truth {true.leaf_area_m2 * 1e4:.1f})")  # fmt: skip
        elif r.traits_error:
            print(f"  {r.date}: no traits: {r.traits_error}")
    return figures


def interpolation_check(run_dir: Path, records, truth: dict, params) -> None:
    """Print, for each pair of registered days, how far the plant interpolated at the middle of the
    gap (growsplat.interp) lies from the generator's plant (``params``) at that age, and how far
    each of the two captured days does: the symmetric Chamfer distance of the filtered clouds to the
    true surface. The plant between captures is the generator's still plant (plant_mesh_at_age): the
    captured days' leaf motion (a few degrees) is part of what the check measures."""
    import numpy as np

    from growsplat.geometry import transform_points
    from growsplat.interp import InterpolationError, RunSequence, day_time
    from growsplat.register.filter import splats_to_cloud
    from growsplat.register.knn import nearest_distance
    from growsplat.synthetic import sample_surface
    from growsplat.synthetic.plant import plant_mesh_at_age

    try:
        sequence = RunSequence(run_dir)
    except InterpolationError:
        return
    good = [r for r in records if r.T_W_k is not None]
    T_W_P = np.asarray(good[0].T_W_k) @ truth[good[0].date].T_rig_plant
    chamfer = lambda a, b: 0.5 * float(nearest_distance(b, a).mean() + nearest_distance(a, b).mean())  # noqa: E731
    print("\ninterpolation vs the synthetic ground truth (the plant at the middle of each gap):")
    for older, newer in zip(good[:-1], good[1:]):
        a, b = truth[older.date].plant_age_days, truth[newer.date].plant_age_days
        mesh = plant_mesh_at_age(params, 0.5 * (a + b))
        surface = transform_points(T_W_P, sample_surface(mesh, 20_000, np.random.default_rng(SEED))[0])
        when = day_time(older.date) + (day_time(newer.date) - day_time(older.date)) / 2
        try:
            middle, _ = sequence.splats_at(when)
        except InterpolationError as e:
            print(f"  {older.date} -> {newer.date}: {e}")
            continue
        error = chamfer(splats_to_cloud(middle)[0].points, surface)
        before, after = (chamfer(splats_to_cloud(sequence.splats(r.date))[0].points, surface) for r in (older, newer))
        print(f"  {when:%Y-%m-%d %H:%M}: interpolated {error * 1e3:.2f} mm from the true plant (Chamfer); the captured "
              f"{older.date} {before * 1e3:.2f} mm, {newer.date} {after * 1e3:.2f} mm")  # fmt: skip


def run(args) -> int:
    from growsplat.warp_runtime import default_device

    device = args.device or default_device().type
    size = SIZES["cuda" if str(device).startswith("cuda") else "cpu"]
    overrides = ["recon.iterations=%d" % size.iterations, "recon.cap_max=%d" % size.cap_max,
                 "orbit.width_px=%d" % size.orbit_px[0], "orbit.height_px=%d" % size.orbit_px[1],
                 "orbit.frames=%d" % size.orbit_frames]  # fmt: skip
    args.set = overrides + args.set
    args.device = device
    args.rerun = args.rerun or f"save:{args.out / 'run' / 'run.rrd'}"
    try:
        config = config_from_args(args)
        plant = ensure_plant(args.out / "plant", size, device)
    except (ValueError, OSError) as e:
        print(f"growsplat demo: {e}", file=sys.stderr)
        return 1
    code, records = execute(plant, args.out / "run", config, args)
    if not records:
        return code
    compare_with_truth(plant, args.out / "run", records)
    failed = [r.date for r in records if r.status != "ok"]
    if failed:
        # The demo's capture is as hard as a real rig's (leaf motion, mask errors): a day can fail
        # there as it would on real data, and the demo shows it rather than ending in an error.
        print(f"\n{len(failed)} of {len(records)} days failed ({', '.join(failed)}; why: above and in "
              f"{args.out / 'run' / 'summary.json'}); the run went on from the last good day")  # fmt: skip
    print(f"\nlook at: {args.out / 'run' / 'growth.mp4'} (the plant growing), "
          f"{args.out / 'run' / 'metrics.png'}, {args.out / 'run' / 'traits.png'}, "
          f"{args.out / 'run' / '<date>' / 'orbit.mp4'}, "
          f"and the recording: rerun {args.out / 'run' / 'run.rrd'}")  # fmt: skip
    return 0
