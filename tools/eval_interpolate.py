"""Leave-one-day-out evaluation of the interpolation (growsplat.interp) on generated plants.

For each seed: a generated plant of ``--days`` days at ``--res`` (written into ``--work`` when
absent) goes through ``growsplat run`` once on all days; then for every inner day k the same run
without day k (a plant folder of symlinks to the other days; its output folder starts from copies of
the full run's day folders, so the reconstructions are reused through their stage keys while the
registration, growth and traits are redone), and the plant at day k's date is predicted from its two
neighbours and scored against day k:

- photometric: renders at day k's 15 rig cameras (undistorted and cut to the masks as training does)
  against its images, masked PSNR and SSIM (growsplat.recon.evaluate, the training's background);
  the run's W is placed in day k's rig frame through the generator's true placement,
  T_rig_W = T_rig_plant[k] inv(T_W_P) with T_W_P = T_W_0 T_rig_plant[0] (the run's own first day);
- 3D: the symmetric Chamfer distance [mm] between the plant's filtered cloud
  (growsplat.register.filter.splats_to_cloud) and day k's true surface (the generator's mesh,
  20 000 area-uniform samples, moved into W).

Methods in one table: ``interpolate`` (linear time law), ``interpolate-leaf`` (each leaf's logistic
curve), ``nearest`` (the nearer neighbour's splats), ``cross-fade`` (both neighbours, opacities
scaled by 1 - tau and tau) and ``observed`` (day k's own reconstruction from the full run, the
ceiling). Targets (issue 15): Chamfer <= 0.5 x nearest's, masked PSNR >= nearest's + 3 dB.

    .venv/bin/python tools/eval_interpolate.py --seeds 3 4 --days 4 --work /tmp/w/interp --out rows.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from growsplat.config import apply_overrides  # noqa: E402
from growsplat.geometry import invert_transform, transform_points  # noqa: E402
from growsplat.interp import InterpolateConfig, RunSequence, day_time, days_between  # noqa: E402
from growsplat.pipeline import RunConfig, run, training_views  # noqa: E402
from growsplat.register.knn import nearest_distance  # noqa: E402

METHODS = ("interpolate", "interpolate-leaf", "nearest", "cross-fade", "observed")


def chamfer_mm(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance [mm]: the mean of the two directed mean nearest distances."""
    return 1e3 * 0.5 * float(nearest_distance(b, a).mean() + nearest_distance(a, b).mean())


def scaled_opacity(splats, factor: float):
    """The splats with every opacity times ``factor`` (in 0..1)."""
    alpha = (splats.opacities.double() * factor).clamp(1e-12, 1 - 1e-12)
    out = splats.map(lambda t: t.clone())
    out.logit_opacities = torch.log(alpha / (1 - alpha)).float()
    return out


def without_day(source: Path, dest: Path, date: str, copy: bool) -> Path:
    """``dest`` holding every entry of ``source`` but day ``date``: copies of its folders (``copy``,
    a run's day folders) or symlinks to everything (a plant folder)."""
    if not dest.exists():
        dest.mkdir(parents=True)
        for entry in source.iterdir():
            if entry.name == date:
                continue
            if not copy:
                (dest / entry.name).symlink_to(entry.resolve())
            elif entry.is_dir():
                shutil.copytree(entry, dest / entry.name)
    return dest


def score(splats, views, truth_W: np.ndarray, T_rig_W: np.ndarray) -> dict:
    from growsplat.recon.evaluate import evaluate
    from growsplat.register.filter import splats_to_cloud
    from growsplat.splats import transform_splats

    photometric = evaluate(transform_splats(splats, T_rig_W), views).mean()
    cloud, _ = splats_to_cloud(splats)
    return {"psnr_masked_db": photometric["psnr_masked"], "ssim_masked": photometric["ssim_masked"],
            "chamfer_mm": chamfer_mm(cloud.points, truth_W), "gaussians": len(splats)}  # fmt: skip


def evaluate_seed(seed: int, args, config: RunConfig) -> list[dict]:
    from growsplat.data import load_plant
    from growsplat.interp import concatenate
    from growsplat.synthetic import generate, read_ground_truth, read_mesh_ply, sample_surface

    plant = args.work / f"seed{seed}_{args.res[0]}x{args.res[1]}_{args.days}d"
    if not (plant / "ground_truth.json").is_file():
        generate(plant, args.days, args.res[0], args.res[1], seed, device="cpu", overwrite=True)
    truth = read_ground_truth(plant)
    full = args.work / f"seed{seed}_run"
    start = time.perf_counter()
    run(plant, full, config, "cpu", progress=False)
    print(f"seed {seed}: full run {time.perf_counter() - start:.0f} s", flush=True)
    loaded = load_plant(plant, strict=False)
    rows = []
    for k in range(1, args.days - 1):
        date = truth[k].date
        start = time.perf_counter()
        drops = args.work / f"seed{seed}_drops"
        out = without_day(full, drops / f"run_without_{date}", date, copy=True)
        records = run(without_day(plant, drops / f"plant_without_{date}", date, copy=False), out, config, "cpu",
                      progress=False)  # fmt: skip
        seconds = time.perf_counter() - start
        sequence = RunSequence(out)
        span = sequence.span(day_time(date))
        T_W_P = np.asarray(records[0].T_W_k) @ truth[0].T_rig_plant
        T_rig_W = truth[k].T_rig_plant @ invert_transform(T_W_P)
        views = training_views(loaded, k, config)
        mesh = read_mesh_ply(truth[k].mesh_path)
        truth_W = transform_points(T_W_P, sample_surface(mesh, 20_000, np.random.default_rng(seed))[0])
        older, newer = sequence.splats(span.older), sequence.splats(span.newer)
        candidates = {
            "interpolate": lambda: sequence.pair(span.older, span.newer, InterpolateConfig()).at(span.tau),
            "interpolate-leaf": lambda: sequence.pair(span.older, span.newer,
                                                      InterpolateConfig(time_law="leaf-logistic")).at(span.tau),
            "nearest": lambda: older if span.tau <= 0.5 else newer,
            "cross-fade": lambda: concatenate(scaled_opacity(older, 1 - span.tau), scaled_opacity(newer, span.tau)),
            "observed": lambda: RunSequence(full).splats(date),
        }  # fmt: skip
        gap = days_between(day_time(span.older), day_time(span.newer))
        for method in METHODS:
            t0 = time.perf_counter()
            splats = candidates[method]()
            seconds_method = time.perf_counter() - t0
            row = {"seed": seed, "day": date, "older": span.older, "newer": span.newer, "gap_days": gap,
                   "tau": span.tau, "method": method, **score(splats, views, truth_W, T_rig_W),
                   "seconds": seconds_method, "run_seconds": seconds}  # fmt: skip
            rows.append(row)
            print(json.dumps({k_: round(v, 4) if isinstance(v, float) else v for k_, v in row.items()}), flush=True)
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| seed | left-out day (neighbours, tau) | method | masked PSNR [dB] | masked SSIM | Chamfer [mm] | "
             "Chamfer / nearest | PSNR - nearest [dB] |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        near = next(n for n in rows if n["seed"] == r["seed"] and n["day"] == r["day"] and n["method"] == "nearest")
        lines.append(f"| {r['seed']} | {r['day']} ({r['older']} .. {r['newer']}, {r['tau']:.2f}) | {r['method']} | "
                     f"{r['psnr_masked_db']:.2f} | {r['ssim_masked']:.3f} | {r['chamfer_mm']:.2f} | "
                     f"{r['chamfer_mm'] / near['chamfer_mm']:.2f} | "
                     f"{r['psnr_masked_db'] - near['psnr_masked_db']:+.2f} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[3, 4])
    parser.add_argument("--days", type=int, default=4)
    parser.add_argument("--res", type=int, nargs=2, default=[640, 512], metavar=("W", "H"))
    parser.add_argument("--iterations", type=int, default=600, help="training steps per day (the CPU demo's)")
    parser.add_argument("--cap", type=int, default=5000, help="Gaussian cap per day (the CPU demo's)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/eval_interpolate"))
    parser.add_argument("--out", type=Path, default=None, help="write the rows as JSON")
    args = parser.parse_args()
    torch.set_num_threads(1)
    # Small videos: the evaluation needs the splats and fields, not the renders of the run.
    config = apply_overrides(RunConfig(), {"recon": {"iterations": args.iterations, "cap_max": args.cap},
                                           "orbit": {"frames": 8, "width_px": 96, "height_px": 64}})  # fmt: skip
    rows = [row for seed in args.seeds for row in evaluate_seed(seed, args, config)]
    print(table(rows))
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
