"""Non-rigid growth tracking against ground truth: synthetic plants and the real maize plants.

Sources:

- ``sampled`` (default): generator plant folders (``growsplat synth``; written into ``--work`` at
  ``--res`` when absent) for ``--seeds`` over ``--days`` days. Each consecutive pair: the older
  day's ``points.ply`` (SOURCE) tracked onto the newer one's (TARGET), the rigid part from
  ``--rigid register`` (growsplat.register.register_pair, the pipeline's registration) or ``truth``
  (the generator's placements); scored on ``ground_truth/<older>_<newer>_flow.npz``: end-point error
  of the material points [% of the newer plant's height], mean and 95th percentile, against the
  rigid-only error of the same points; leaf identity carried (the moved point's nearest labelled
  newer point has the point's own organ; the same measure on the true positions is the ceiling);
  symmetric Chamfer distance (mean of the two directed mean nearest distances, outliers left out)
  rigid-only and with growth.
- ``trained``: the same, with the clouds of splats trained on the plant's renders (``--trained``:
  folders ``seed<S>_<W>x<H>_<D>d_s<steps>_c<cap>/<date>/cloud.ply``, as tools/eval_registration.py
  --prepare trains them, filtered by growsplat.register.filter) in place of points.ply; the truth
  comes from the generator folder of the same seed and days (the flow does not depend on the image
  size); Chamfer between the whole clouds.
- ``corn``: ../shared/data's real maize captures (corn_plant01's three dates, plants 4 and 12),
  each older capture tracked onto the next after ``register_pair`` with align's defaults (as
  ``growsplat track`` does): Chamfer
  with growth over rigid-only (target <= 0.6).

Targets (the non-rigid issue): mean EPE <= 1 % of the height and <= 0.3 x rigid-only, 95th
percentile <= 3 %, identity >= 98 %, real Chamfer ratio <= 0.6. ``--out`` writes the rows as JSON.

    .venv/bin/python tools/eval_track.py --seeds 3 4 5 --days 5 --work /tmp/w/track
    .venv/bin/python tools/eval_track.py --source corn
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from growsplat.deform import DeformConfig, solve_growth  # noqa: E402
from growsplat.geometry import invert_transform, transform_points  # noqa: E402
from growsplat.io.cloud_io import read_cloud, read_labelled_cloud_ply  # noqa: E402
from growsplat.register.knn import knn, nearest_distance  # noqa: E402
from growsplat.register.pair import PairConfig, register_pair  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def chamfer(a: np.ndarray, b: np.ndarray, device: str = "cpu") -> float:
    """Symmetric Chamfer distance: the mean of the two directed mean nearest distances [cloud units]."""
    return 0.5 * float(nearest_distance(b, a, device).mean() + nearest_distance(a, b, device).mean())


def config_from(text: str | None) -> DeformConfig:
    """DeformConfig with JSON overrides, e.g. '{"color_weight": 20}'."""
    over = json.loads(text) if text else {}
    tupled = {k: tuple(tuple(x) for x in v) if isinstance(v, list) else v for k, v in over.items()}
    return dataclasses.replace(DeformConfig(), **tupled)


def sampled_rows(args, config: DeformConfig) -> list[dict]:
    from growsplat.synthetic.dataset import generate, read_flow, read_ground_truth

    rows = []
    for seed in args.seeds:
        folder = args.work / f"seed{seed}_{args.days}d"
        if not (folder / "ground_truth.json").is_file():
            generate(folder, args.days, args.res[0], args.res[1], seed, device=args.device, overwrite=True)
        days = read_ground_truth(folder)
        trained = None
        if args.source == "trained":
            trained = next(args.trained.glob(f"seed{seed}_*_{args.days}d_s*"), None)
            if trained is None:
                raise SystemExit(f"eval_track: no trained clouds of seed {seed} under {args.trained}")
        for older, newer in zip(days[:-1], days[1:]):
            clouds = folder if trained is None else trained
            name = "points.ply" if trained is None else "cloud.ply"
            source = read_cloud(clouds / older.date / name)
            target = read_cloud(clouds / newer.date / name)
            if args.rigid == "truth":
                T, rigid_ok = newer.T_rig_plant @ invert_transform(older.T_rig_plant), True
            else:
                reg = register_pair(target, source, PairConfig(), args.device, np.random.default_rng(0))
                T, rigid_ok = invert_transform(reg.T_target_source), reg.ok
            t0 = time.perf_counter()
            result = solve_growth(source, target, T, newer.plant_age_days - older.plant_age_days, config,
                                  device=args.device)
            seconds = time.perf_counter() - t0
            points, moved_true, organ = read_flow(newer.flow_from_previous_path)
            points, moved_true = points.astype(np.float64), moved_true.astype(np.float64)
            moved = result.field.apply(points, args.device)
            rigid = transform_points(T, points)
            height = newer.plant_height_m
            epe = np.linalg.norm(moved - moved_true, axis=1)
            epe_rigid = np.linalg.norm(rigid - moved_true, axis=1)
            labelled, labels = read_labelled_cloud_ply(newer.organs_path)
            plant = labels >= 0
            nearest = knn(labelled.points[plant], 1, np.concatenate([moved, moved_true]), device=args.device)[0][:, 0]
            found = labels[plant][nearest]
            if trained is None:
                _, older_labels = read_labelled_cloud_ply(older.organs_path)
                src_plant, tgt_plant = source.points[older_labels >= 0], labelled.points[plant]
            else:
                src_plant, tgt_plant = source.points, target.points
            rows.append({
                "seed": seed, "pair": f"{older.date} -> {newer.date}", "days": newer.plant_age_days - older.plant_age_days,
                "height_m": height, "ok": result.ok, "rigid_ok": rigid_ok, "reason": result.reason,
                "epe_mean_pct": 100 * epe.mean() / height, "epe_p95_pct": 100 * np.percentile(epe, 95) / height,
                "rigid_epe_mean_pct": 100 * epe_rigid.mean() / height,
                "epe_ratio": float(epe.mean() / epe_rigid.mean()),
                "epe_mean_pct_by_organ": {int(o): 100 * float(epe[organ == o].mean()) / height for o in np.unique(organ)},
                "identity": float(np.mean(found[: len(points)] == organ)),
                "identity_ceiling": float(np.mean(found[len(points):] == organ)),
                "chamfer_rigid_mm": 1e3 * chamfer(transform_points(T, src_plant), tgt_plant, args.device),
                "chamfer_mm": 1e3 * chamfer(result.field.apply(src_plant, args.device), tgt_plant, args.device),
                "max_displacement_mm": 1e3 * result.max_displacement_m,
                "true_max_displacement_mm": 1e3 * float(epe_rigid.max()),
                "nodes": len(result.field.graph), "seconds": seconds,
            })
            print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in rows[-1].items()}), flush=True)
    return rows


def corn_rows(args, config: DeformConfig) -> list[dict]:
    files = sorted(f for d in ("corn_plant01", "corn_plants_04_12") for f in (SHARED / d).glob("*.xyzrgb"))
    if not files:
        raise SystemExit(f"eval_track: no real captures under {SHARED}")
    by_plant: dict[str, list[Path]] = {}
    for f in files:
        plant = f.parent.name if f.parent.name == "corn_plant01" else f.stem.split("_")[0]
        by_plant.setdefault(plant, []).append(f)
    rows = []
    for plant, captures in by_plant.items():
        captures.sort(key=lambda f: f.stem[-10:])
        for older, newer in zip(captures[:-1], captures[1:]):
            source, target = read_cloud(older), read_cloud(newer)
            # Files in their own frames: align's defaults (level auto), not the rig's.
            reg = register_pair(target, source, PairConfig(level="auto"), args.device, np.random.default_rng(0))
            T = invert_transform(reg.T_target_source)
            gap = (np.datetime64(newer.stem[-10:]) - np.datetime64(older.stem[-10:])).astype(int)
            result = solve_growth(source, target, T, float(gap), config, device=args.device)
            rigid = chamfer(transform_points(T, source.points), target.points, args.device)
            grown = chamfer(result.field.apply(source.points, args.device), target.points, args.device)
            rows.append({"pair": f"{plant} {older.stem[-10:]} -> {newer.stem[-10:]}", "rigid_ok": reg.ok,
                         "rigid_path": reg.path, "ok": result.ok, "reason": result.reason,
                         "chamfer_rigid_mm": 1e3 * rigid, "chamfer_mm": 1e3 * grown, "chamfer_ratio": grown / rigid,
                         "max_displacement_mm": 1e3 * result.max_displacement_m, "nodes": len(result.field.graph),
                         "seconds": result.seconds})
            print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in rows[-1].items()}), flush=True)
    return rows


def summary(rows: list[dict], source: str) -> str:
    if source == "corn":
        ratios = [r["chamfer_ratio"] for r in rows]
        return (f"{len(rows)} real pairs: Chamfer with growth / rigid-only median {np.median(ratios):.3f}, worst "
                f"{max(ratios):.3f} (target <= 0.6); failed checks {sum(not r['ok'] for r in rows)}")
    med = lambda key: float(np.median([r[key] for r in rows]))  # noqa: E731
    worst = lambda key: float(np.max([r[key] for r in rows]))  # noqa: E731
    return (f"{len(rows)} pairs: EPE mean {med('epe_mean_pct'):.2f} % of the height (median; worst "
            f"{worst('epe_mean_pct'):.2f}; target <= 1), ratio to rigid-only {med('epe_ratio'):.3f} (worst "
            f"{worst('epe_ratio'):.3f}; target <= 0.3), p95 {med('epe_p95_pct'):.2f} % (worst {worst('epe_p95_pct'):.2f}; "
            f"target <= 3), identity {100 * min(r['identity'] for r in rows):.1f} % worst (ceiling "
            f"{100 * min(r['identity_ceiling'] for r in rows):.1f}; target 98), Chamfer "
            f"{med('chamfer_mm'):.2f} mm vs rigid {med('chamfer_rigid_mm'):.2f} mm (median), failed checks "
            f"{sum(not r['ok'] for r in rows)}, {med('seconds'):.1f} s a pair")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", choices=("sampled", "trained", "corn"), default="sampled")
    ap.add_argument("--trained", type=Path, default=None, help="trained: the folder of trained runs")
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5])
    ap.add_argument("--days", type=int, default=5)
    ap.add_argument("--res", type=int, nargs=2, default=(64, 48), help="image size of generated folders [px]")
    ap.add_argument("--rigid", choices=("register", "truth"), default="register")
    ap.add_argument("--work", type=Path, default=Path("/tmp/growsplat_eval_track"))
    ap.add_argument("--config", default=None, help="DeformConfig overrides as JSON")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    config = config_from(args.config)
    rows = corn_rows(args, config) if args.source == "corn" else sampled_rows(args, config)
    text = summary(rows, args.source)
    print(text)
    if args.out is not None:
        from growsplat.io.atomic import write_json

        write_json(args.out, {"args": {k: str(v) for k, v in vars(args).items()}, "summary": text, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
