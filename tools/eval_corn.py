"""Robustness of registration across growth on real data: the maize plants of ../shared/data.

The plants: corn_plant01 (three dates) and corn_plants_04_12 (plants 4 and 12, two dates each),
every capture in its own frame; files named ``[PLANT_]YYYY-MM-DD.xyzrgb`` (one plant per prefix).
For each consecutive pair of a plant (newer -> older) the newer cloud is re-placed at random ``--trials``
times (yaw uniform in +-180 deg, tilt up to ``--tilt-deg`` about a random horizontal axis, a
horizontal shift up to ``--shift`` plant sizes) and registered back with `align`'s defaults (level
"auto", or ``--level``); each answer is mapped to
the original newer frame (T_older_newer = T_est @ T_place). There is no ground truth, so the figure
is consistency: the fraction of trials that agree (within ``--deg`` degrees and ``--pct`` % of the
plant height, at the newer plant's centroid; also at the capture's origin) with the answer most
trials agree with. The same trials go through Open3D's standard
global registration (voxel downsample, FPFH, RANSAC 100k / 0.999, point-to-plane ICP) at each
``--voxels`` (fractions of the plant size). Prints a table and writes JSON and Markdown to ``--out``.

    .venv/bin/python tools/eval_corn.py --out /tmp/eval_corn
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from growsplat.geometry import invert_transform, make_transform, rot_z, rotvec_to_rotmat, transform_error  # noqa: E402
from growsplat.io.atomic import write_json, write_text  # noqa: E402
from growsplat.io.cloud_io import read_cloud  # noqa: E402
from growsplat.register.coarse import CoarseConfig  # noqa: E402
from growsplat.register.frame import plant_frame  # noqa: E402
from growsplat.register.pair import PairConfig, register_pair  # noqa: E402

DATA = REPO.parent / "shared" / "data"


def consecutive_pairs(names: list[str]) -> list[tuple[str, str]]:
    """(older, newer) names of consecutive captures of each plant: names ``DIR/[PLANT_]DATE``, sorted."""
    plant = lambda name: name[: -len("YYYY-MM-DD")]  # noqa: E731
    return [(a, b) for a, b in zip(names[:-1], names[1:]) if plant(a) == plant(b)]


def random_placement(rng, tilt_deg, shift):
    yaw = rng.uniform(-np.pi, np.pi)
    phi = rng.uniform(0, 2 * np.pi)
    tilt = np.radians(rng.uniform(0, tilt_deg))
    R = rotvec_to_rotmat(tilt * np.array([np.cos(phi), np.sin(phi), 0.0])) @ rot_z(yaw)
    r, a = shift * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
    return make_transform(R, [r * np.cos(a), r * np.sin(a), 0.0])


def consistency(answers, deg, dist, at=None):
    """Fraction of answers (None = failure) agreeing with the answer most others agree with.

    Two answers agree within ``deg`` degrees and ``dist`` metres: the distance between their
    images of the point ``at`` (the newer plant's centroid), or with ``at`` None between their
    translations (the images of the newer capture's origin, which may lie far from the plant).
    """
    good = [T for T in answers if T is not None]
    if not good:
        return 0.0, None

    def agree(A, B):
        r, t = transform_error(A, B)
        if at is not None:
            t = float(np.linalg.norm(A[:3, :3] @ at + A[:3, 3] - B[:3, :3] @ at - B[:3, 3]))
        return r <= deg and t <= dist

    votes = [sum(agree(A, B) for B in good) for A in good]
    best = good[int(np.argmax(votes))]
    return max(votes) / len(answers), best


def open3d_standard(source, target, voxel, rng):
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(int(rng.integers(0, 2**31 - 1)))

    def prep(c):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(c.points)).voxel_down_sample(voxel)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        f = reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
        return pc, f

    (ps, fs), (pt, ft) = prep(source), prep(target)
    d = 1.5 * voxel
    ransac = reg.registration_ransac_based_on_feature_matching(
        ps, pt, fs, ft, True, d, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(d)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    icp = reg.registration_icp(ps, pt, 0.4 * voxel, ransac.transformation, reg.TransformationEstimationPointToPlane())
    return np.asarray(icp.transformation)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, nargs="+", default=[DATA / "corn_plant01", DATA / "corn_plants_04_12"])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--tilt-deg", type=float, default=5.0)
    ap.add_argument("--shift", type=float, default=0.2, help="maximum shift [plant sizes]")
    ap.add_argument("--deg", type=float, default=2.0)
    ap.add_argument("--pct", type=float, default=1.0)
    ap.add_argument("--voxels", type=float, nargs="*", default=[1 / 50, 1 / 100])
    ap.add_argument("--fine", default=PairConfig.fine, help="PairConfig.fine")
    ap.add_argument("--level", default="auto", help="PairConfig.level (default: align's)")
    ap.add_argument("--no-up", action="store_true",
                    help="no growth-direction hint (CoarseConfig.up None: each plant stood on its fitted axis)")
    ap.add_argument("--no-open3d", action="store_true")
    ap.add_argument("--features", action="store_true", help="CoarseConfig.use_features (FPFH + RANSAC / FGR hypotheses)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    missing = [d for d in args.data if not d.is_dir()]
    if missing:
        print(f"eval_corn: {missing[0]} not found (../shared/data next to the checkout)", file=sys.stderr)
        return 1
    clouds = {f"{d.name}/{f.stem}": read_cloud(f) for d in args.data for f in sorted(d.glob("*.xyzrgb"))}
    rng = np.random.default_rng(args.seed)
    coarse = CoarseConfig(up=None if args.no_up else (0.0, 0.0, 1.0), use_features=args.features)
    config = PairConfig(coarse=coarse, fine=args.fine, level=args.level)
    rows = []
    for older, newer in consecutive_pairs(sorted(clouds)):
        target, source = clouds[older], clouds[newer]
        frame = plant_frame(target, None if args.no_up else (0.0, 0.0, 1.0))
        lo, hi = np.percentile(target.points[:, 2], [1, 99])
        height = float(hi - lo)
        dist = args.pct / 100 * height
        ours, ours_s, ours_fail, paths = [], [], 0, []
        theirs = {v: [] for v in args.voxels}
        theirs_s = {v: [] for v in args.voxels}
        for trial in range(args.trials):
            T_place = random_placement(rng, args.tilt_deg, args.shift * frame.size)
            placed = source.transformed(T_place)
            t0 = time.perf_counter()
            result = register_pair(placed, target, config, args.device, np.random.default_rng(trial))
            ours_s.append(time.perf_counter() - t0)
            ours.append(result.T_target_source @ T_place if result.ok else None)
            ours_fail += not result.ok
            paths.append(result.path)
            if not args.no_open3d:
                for v in args.voxels:
                    t0 = time.perf_counter()
                    T = open3d_standard(placed, target, v * frame.size, np.random.default_rng(trial))
                    theirs_s[v].append(time.perf_counter() - t0)
                    theirs[v].append(T @ T_place)
            print(f"{newer}->{older} trial {trial}: ok={result.ok} path={result.path} fitness={result.fitness:.3f} "
                  f"confidence={result.confidence:.2f} {result.reason} "
                  f"{result.seconds:.1f}s", flush=True)
        centroid = source.points.mean(axis=0)
        frac, consensus = consistency(ours, args.deg, dist, centroid)
        row = {"pair": f"{newer} -> {older}", "plant_height_m": height, "ours_agree": frac,
               "ours_agree_at_origin": consistency(ours, args.deg, dist)[0],
               "ours_paths": sorted(set(paths)),
               "ours_failed": ours_fail, "ours_seconds": float(np.median(ours_s)),
               "ours_consensus": None if consensus is None else consensus.tolist()}
        for v in theirs:
            if theirs[v]:
                f2, _ = consistency(theirs[v], args.deg, dist, centroid)
                row[f"open3d_voxel_{v:.4f}_agree"] = f2
                row[f"open3d_voxel_{v:.4f}_seconds"] = float(np.median(theirs_s[v]))
                if consensus is not None:
                    row[f"open3d_voxel_{v:.4f}_agree_with_ours"] = float(np.mean(
                        [transform_error(T, consensus)[0] <= args.deg and transform_error(T, consensus)[1] <= dist
                         for T in theirs[v]]))
        rows.append(row)
    lines = ["| pair | ours: agreeing trials | (at the origin) | ours: failed | path | " + " | ".join(
        f"Open3D voxel {v:g} x size: agreeing" for v in args.voxels) + " |",
             "|---|---|---|---|---|" + "---|" * len(args.voxels)]
    for r in rows:
        lines.append(f"| {r['pair']} | {100 * r['ours_agree']:.0f}% | {100 * r['ours_agree_at_origin']:.0f}% | "
                     f"{r['ours_failed']} | {', '.join(r['ours_paths'])} | " + " | ".join(
            f"{100 * r.get(f'open3d_voxel_{v:.4f}_agree', float('nan')):.0f}%" for v in args.voxels) + " |")
    table = "\n".join(lines)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "eval_corn.json", {"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows})
    write_text(args.out / "eval_corn.md", table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
