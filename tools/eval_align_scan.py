"""`growsplat align`'s defaults on a real laser scan: time per call and error against a known answer.

The Pheno4D maize scan (../shared/data/pheno4d_maize, 338 874 points, millimetres) is split into
two random halves, the way two scans of one plant sample its surface differently; the second half
is re-placed ``--trials`` times at random (yaw uniform, a tilt up to ``--tilt-deg`` about a random
horizontal axis, a shift up to ``--shift`` plant sizes; ``--any-rotation``: a uniformly random
rotation, no shared up direction) and registered back onto the first with the default PairConfig
of ``align`` (level auto). No growth, so the truth is the placement itself: the error is the median
displacement of the scan's points [mm] and the rotation error [deg]. With ``--crop`` the re-placed
half keeps only the points on one side of a vertical plane through its centroid (a partial view:
the newer capture smaller than the older). Prints a table; ``--out`` writes JSON.

    .venv/bin/python tools/eval_align_scan.py --trials 5
    .venv/bin/python tools/eval_align_scan.py --trials 5 --any-rotation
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

from growsplat.cloud import Cloud  # noqa: E402
from growsplat.geometry import (  # noqa: E402
    invert_transform,
    make_transform,
    quat_to_rotmat,
    rot_z,
    rotvec_to_rotmat,
    transform_error,
    transform_points,
)
from growsplat.io.cloud_io import read_cloud  # noqa: E402
from growsplat.register.pair import PairConfig, register_pair  # noqa: E402

SCAN = REPO.parent / "shared" / "data" / "pheno4d_maize" / "maize_03-13.ply"


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation: the unit quaternion of four Gaussian components."""
    q = rng.normal(size=4)
    return quat_to_rotmat((q / np.linalg.norm(q))[None])[0]


def placement(rng: np.random.Generator, args, size: float) -> np.ndarray:
    if args.any_rotation:
        R = random_rotation(rng)
    else:
        phi, tilt = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(0, args.tilt_deg))
        R = rotvec_to_rotmat(tilt * np.array([np.cos(phi), np.sin(phi), 0.0])) @ rot_z(rng.uniform(-np.pi, np.pi))
    r, a = args.shift * size * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
    return make_transform(R, [r * np.cos(a), r * np.sin(a), 0.0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", type=Path, default=SCAN)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--tilt-deg", type=float, default=5.0)
    ap.add_argument("--shift", type=float, default=0.2, help="maximum shift [plant sizes]")
    ap.add_argument("--any-rotation", action="store_true")
    ap.add_argument("--crop", action="store_true", help="keep one side of the re-placed half only")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    if not args.scan.is_file():
        print(f"eval_align_scan: {args.scan} not found (../shared/data next to the checkout)", file=sys.stderr)
        return 1
    points = read_cloud(args.scan).points
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(points))
    first, second = points[order[: len(points) // 2]], points[order[len(points) // 2:]]
    if args.crop:
        centre = second.mean(axis=0)
        second = second[(second - centre) @ np.array([1.0, 0.0, 0.0]) < 0.3 * np.ptp(second[:, 0])]
    size = float(np.linalg.norm(np.ptp(points, axis=0)))
    rows = []
    for trial in range(args.trials):
        T_place = placement(rng, args, size)
        start = time.perf_counter()
        result = register_pair(Cloud(transform_points(T_place, second)), Cloud(first), PairConfig(level="auto"),
                               args.device)
        seconds = time.perf_counter() - start
        moved = transform_points(result.T_target_source @ T_place, points)
        rot, _ = transform_error(result.T_target_source, invert_transform(T_place))
        rows.append({"trial": trial, "ok": result.ok, "path": result.path, "confidence": result.confidence,
                     "seconds": seconds, "rot_deg": rot,
                     "median_displacement": float(np.median(np.linalg.norm(moved - points, axis=1))),
                     "reason": result.reason})
        r = rows[-1]
        print(f"trial {trial}: {len(first)} + {len(second)} points, {'ok' if r['ok'] else 'FAILED'} "
              f"path {r['path']} conf {r['confidence']:.2f}, {r['seconds']:.1f} s, {r['rot_deg']:.3f} deg, "
              f"median displacement {r['median_displacement']:.3f} (scan units) {r['reason']}", flush=True)
    print(f"worst: {max(r['seconds'] for r in rows):.1f} s, {max(r['rot_deg'] for r in rows):.3f} deg, "
          f"{max(r['median_displacement'] for r in rows):.3f} scan units; {sum(not r['ok'] for r in rows)} failed")
    if args.out:
        args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
