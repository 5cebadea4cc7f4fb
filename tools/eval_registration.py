"""Registration across growth against the synthetic generator's ground truth.

For a synthetic plant (seed, days, points per day, noise) sampled in each day's rig frame, register
every day to the previous one (growsplat.register.sequence) and report, per consecutive pair and
for the chain composed back to the first day, the rotation error [deg] and the translation error
[% of the plant height of the later day] against the truth T_prev_k = T_rig_plant(k-1)
T_rig_plant(k)^-1. Prints a table; ``--out`` writes the figures as JSON.

    .venv/bin/python tools/eval_registration.py --seeds 0 1 2 --days 10 --points 10000 --noise-mm 1
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform, transform_error
from growsplat.register.methods import FINE_METHODS, LEVELLING
from growsplat.register.pair import PairConfig
from growsplat.register.sequence import register_sequence
from growsplat.synthetic import GrowthParams, SyntheticConfig, day_point_cloud, placement, plant_height_m, plant_mesh


def synthetic_days(seed: int, days: int, points: int, noise_m: float, outliers: float):
    """(clouds in their rig frames, T_rig_plant per day, plant height [m] per day)."""
    params = GrowthParams(seed=seed)
    config = SyntheticConfig(growth=params, points_per_day=points, point_noise_m=noise_m, outlier_fraction=outliers)
    clouds, poses, heights = [], [], []
    for d in range(days):
        mesh = plant_mesh(params, d)
        T = placement(params, d)
        pts, colors = day_point_cloud(mesh.transformed(T), config, np.random.default_rng(1000 * seed + d))
        clouds.append(Cloud(pts.astype(np.float64), colors.astype(np.float64)))
        poses.append(T)
        heights.append(plant_height_m(mesh))
    return clouds, poses, heights


def evaluate(seed: int, args: argparse.Namespace) -> dict:
    clouds, poses, heights = synthetic_days(seed, args.days, args.points, args.noise_mm / 1000.0, args.outliers)
    config = PairConfig(fine=args.fine, level=args.level, color_weight=args.color_weight)
    start = time.perf_counter()
    seq = register_sequence(clouds, [f"day{d}" for d in range(args.days)], config, device=args.device)
    seconds = time.perf_counter() - start
    pairs, chain = [], []
    for k in range(1, args.days):
        day = seq.days[k]
        if not day.ok:
            pairs.append({"day": k, "ok": False, "reason": day.reason})
            continue
        prev = int(day.prev.removeprefix("day"))
        rot, t = transform_error(day.T_prev_k, poses[prev] @ invert_transform(poses[k]))
        pairs.append({"day": k, "prev": prev, "ok": True, "rot_deg": rot, "trans_pct": 100 * t / heights[k]})
        T_0k = invert_transform(seq.days[0].T_W_k) @ day.T_W_k
        rot, t = transform_error(T_0k, poses[0] @ invert_transform(poses[k]))
        chain.append({"day": k, "rot_deg": rot, "trans_pct": 100 * t / heights[k]})
    return {"seed": seed, "seconds": seconds, "heights_mm": [1000 * h for h in heights], "pairs": pairs, "chain": chain}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--days", type=int, default=10)
    parser.add_argument("--points", type=int, default=10000, help="points per day")
    parser.add_argument("--noise-mm", type=float, default=1.0, help="Gaussian point noise [mm]")
    parser.add_argument("--outliers", type=float, default=0.01, help="outlier fraction")
    parser.add_argument("--fine", choices=tuple(FINE_METHODS), default=PairConfig.fine)
    parser.add_argument("--level", choices=tuple(LEVELLING), default=PairConfig.level)
    parser.add_argument("--color-weight", type=float, default=PairConfig.color_weight,
                        help="weight of the photometric term in the growth ICP (0: geometry only)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    results = []
    for seed in args.seeds:
        r = evaluate(seed, args)
        results.append(r)
        print(f"seed {seed}: {r['seconds']:.1f} s, heights {r['heights_mm'][0]:.0f}-{r['heights_mm'][-1]:.0f} mm")
        for p, c in zip(r["pairs"], r["chain"] + [None] * (len(r["pairs"]) - len(r["chain"]))):
            if not p["ok"]:
                print(f"  day {p['day']}: FAILED ({p['reason']})")
                continue
            print(f"  day {p['day']} -> {p['prev']}: pair {p['rot_deg']:.3f} deg {p['trans_pct']:.2f} %   "
                  f"chain {c['rot_deg']:.3f} deg {c['trans_pct']:.2f} %")
    ok = [p for r in results for p in r["pairs"] if p["ok"]]
    chain = [c for r in results for c in r["chain"]]
    failed = sum(not p["ok"] for r in results for p in r["pairs"])
    if ok:
        print(f"worst pair {max(p['rot_deg'] for p in ok):.3f} deg / {max(p['trans_pct'] for p in ok):.2f} %, "
              f"worst chain {max(c['rot_deg'] for c in chain):.3f} deg / {max(c['trans_pct'] for c in chain):.2f} %, "
              f"{failed} failed")
    if args.out:
        args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "results": results}, indent=1))


if __name__ == "__main__":
    main()
