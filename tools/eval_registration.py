"""Registration across growth against the synthetic generator's ground truth.

Two sources of day clouds, each day in its own rig placement (random yaw and shift):

- ``sampled`` (default): noisy samples of the true surface (the rig's points.ply kind), ``--points``
  a day with ``--noise-mm``;
- ``trained``: the pipeline's own input, the filtered splat cloud of a day trained on rendered
  images (``growsplat synth`` at ``--res``, then the reconstruction and splats-to-cloud stages of
  ``growsplat run`` with ``--steps`` and ``--cap``, defaults otherwise). Plants and trainings are
  cached under ``--work`` (resumable), so a change of the registration re-runs only that.

Every day is registered to the last good one (growsplat.register.sequence) and the chain composed
back to the first day. Per pair and for the chain: the rotation error [deg] and the error at the
newer plant's centroid (the area-weighted centroid of the true plant surface moved by the estimate
and by the truth) [% of the newer day's true plant height], the result's ``ok`` and confidence. A
pair reported ``ok`` but off by more than ``--wrong-deg`` or ``--wrong-pct`` counts as a wrong
answer passed as right (target: none). On a moving plant (``--realism``) the truth is where the
plant itself stands (GroundTruthDay.T_rig_stance: the pot turned by the day's motion_yaw, the rigid
part of the leaves' and the sway's motion); the errors against the pot alone are reported beside; ``--skip`` drops days (1-based day indices after the first)
so longer gaps are tested. Prints a table; ``--out`` writes the figures as JSON.

    .venv/bin/python tools/eval_registration.py --seeds 0 1 2 --days 10 --points 10000 --noise-mm 1
    .venv/bin/python tools/eval_registration.py --source trained --seeds 11 12 --days 4 --res 320 256 \
        --steps 1500 --cap 20000 --work /tmp/eval_trained
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from growsplat.cloud import Cloud  # noqa: E402
from growsplat.geometry import invert_transform, transform_error, transform_points  # noqa: E402
from growsplat.register.methods import FINE_METHODS, LEVELLING  # noqa: E402
from growsplat.register.pair import PairConfig  # noqa: E402
from growsplat.register.sequence import register_sequence  # noqa: E402
from growsplat.synthetic import (  # noqa: E402
    GrowthParams,
    SyntheticConfig,
    day_point_cloud,
    organ_truth,
    placement,
    plant_height_m,
    plant_mesh,
    stance,
)
from growsplat.synthetic.dataset import realism_record  # noqa: E402
from growsplat.synthetic.realism import REALISM, with_motion  # noqa: E402


def plant_centroid(mesh) -> np.ndarray:
    """Area-weighted centroid (3,) of the plant's surface (no pot, no soil), in the mesh's frame."""
    faces = mesh.faces[mesh.plant_faces]
    areas = mesh.face_areas()[mesh.plant_faces]
    centres = mesh.vertices[faces].mean(axis=1)
    return (areas[:, None] * centres).sum(axis=0) / areas.sum()


def sampled_days(seed: int, days: int, points: int, noise_m: float, outliers: float, motion: str = "none"):
    """(clouds in their rig frames, (T_rig_plant, T_rig_stance, leaf turns) per day, plant height
    [m], centroid in P per day); the plant moves between days as the realism preset ``motion`` says
    (leaf angles, sway). Leaf turns: {leaf id: (azimuth offset [deg], area [m^2])}, empty when still."""
    params = with_motion(GrowthParams(seed=seed), REALISM[motion])
    config = SyntheticConfig(growth=params, points_per_day=points, point_noise_m=noise_m, outlier_fraction=outliers)
    clouds, poses, heights, centroids = [], [], [], []
    for d in range(days):
        mesh = plant_mesh(params, d)
        T = placement(params, d)
        pts, colors = day_point_cloud(mesh.transformed(T), config, np.random.default_rng(1000 * seed + d))
        clouds.append(Cloud(pts.astype(np.float64), colors.astype(np.float64)))
        # The day's record as ground_truth.json holds it, so both sources read the motion alike.
        truth = organ_truth(params, d)
        record = {"leaves": truth["leaves"], "realism": realism_record(params, d, truth, None)}
        yaw = np.radians(record["realism"].get("motion_yaw_deg", 0.0))
        poses.append((T, stance(T, yaw), leaf_turns(record)))
        heights.append(plant_height_m(mesh))
        centroids.append(plant_centroid(mesh))
    return clouds, poses, heights, centroids


def trained_days(seed: int, args: argparse.Namespace):
    """As :func:`sampled_days`, the clouds from splats trained on the synthetic plant's renders."""
    import torch

    from growsplat.config import apply_overrides
    from growsplat.data import load_plant
    from growsplat.io.splat_ply import read_splat_ply
    from growsplat.pipeline import RunConfig, reconstruct_day
    from growsplat.register.filter import splats_to_cloud
    from growsplat.synthetic import generate, read_ground_truth, read_mesh_ply

    width, height = args.res
    plant_dir = args.work / f"seed{seed}_{width}x{height}_{args.days}d_{args.realism}"
    out = args.work / f"{plant_dir.name}_s{args.steps}_c{args.cap}"
    truth_file = plant_dir / "ground_truth.json"
    # The splats are all this needs: a work folder brought from another machine (the GPU's) holds
    # the ground truth and each day's splats.ply, without images. The clouds are made here, with
    # the current filter.
    if not truth_file.is_file() or not all((out / d.date / "splats.ply").is_file() for d in read_ground_truth(plant_dir)):
        if not truth_file.is_file():
            generate(plant_dir, args.days, width, height, seed, device=args.device, overwrite=True,
                     config=SyntheticConfig(realism=REALISM[args.realism]))
        config = apply_overrides(RunConfig(), {"recon": {"iterations": args.steps, "cap_max": args.cap}})
        plant = load_plant(plant_dir)
        for k in range(len(plant.days)):
            reconstruct_day(plant, k, out, config, torch.device(args.device), progress=False)
    truth = read_ground_truth(plant_dir)
    clouds = [splats_to_cloud(read_splat_ply(out / t.date / "splats.ply"), device=args.device)[0] for t in truth]
    meshes = [read_mesh_ply(t.mesh_path) for t in truth]
    records = json.loads(truth_file.read_text())["days"]
    poses = [(t.T_rig_plant, t.T_rig_stance, leaf_turns(r)) for t, r in zip(truth, records)]
    return clouds, poses, [t.plant_height_m for t in truth], [plant_centroid(m) for m in meshes]


def leaf_turns(record: dict) -> dict:
    """{leaf id: (azimuth offset [deg], area [m^2])} of a ground_truth.json day record (empty for a
    still plant's, or one written before the organ truth)."""
    moves = record.get("realism", {}).get("leaves", [])
    return {m["id"]: (m["azimuth_offset_deg"], leaf["area_m2"]) for m, leaf in zip(moves, record.get("leaves", []))}


def leaf_turn_spread(older: dict, newer: dict) -> float:
    """The leaves' disagreement about the plant's turn between two days [deg]: the area-weighted
    standard deviation of each leaf's own turn (its azimuth offset's change) over the leaves of both
    days, weighted by the newer area; 0 for a still plant."""
    common = sorted(set(older) & set(newer))
    if not common:
        return 0.0
    turn = np.array([newer[i][0] - older[i][0] for i in common])
    weight = np.array([newer[i][1] for i in common])
    mean = np.sum(weight * turn) / np.sum(weight)
    return float(np.sqrt(np.sum(weight * (turn - mean) ** 2) / np.sum(weight)))


def errors(T_est: np.ndarray, T_true: np.ndarray, centroid: np.ndarray, height: float) -> tuple[float, float]:
    """(rotation error [deg], error at ``centroid`` (source frame) [% of ``height``])."""
    rot, _ = transform_error(T_est, T_true)
    moved = transform_points(T_est, centroid[None])[0] - transform_points(T_true, centroid[None])[0]
    return rot, 100.0 * float(np.linalg.norm(moved)) / height


def evaluate(seed: int, args: argparse.Namespace) -> dict | None:
    if args.source == "trained":
        clouds, poses, heights, centroids = trained_days(seed, args)
        if args.prepare:
            return None
    else:
        clouds, poses, heights, centroids = sampled_days(seed, args.days, args.points, args.noise_mm / 1000.0,
                                                         args.outliers, args.realism)
    pot, stance, turns = ([p[i] for p in poses] for i in range(3))
    keep = [d for d in range(len(clouds)) if d not in set(args.skip)]
    config = PairConfig(fine=args.fine, level=args.level, color_weight=args.color_weight, **args.pair)
    start = time.perf_counter()
    seq = register_sequence([clouds[d] for d in keep], [f"day{d}" for d in keep], config, device=args.device)
    seconds = time.perf_counter() - start
    pairs, chain = [], []
    for day in seq.days[1:]:
        k, prev = int(day.name.removeprefix("day")), int(day.prev.removeprefix("day"))
        # Centroid of the newer plant in its rig frame k.
        c_k = transform_points(pot[k], centroids[k][None])[0]
        rot, pct = errors(day.T_prev_k, stance[prev] @ invert_transform(stance[k]), c_k, heights[k])
        pot_rot, pot_pct = errors(day.T_prev_k, pot[prev] @ invert_transform(pot[k]), c_k, heights[k])
        wrong = rot > args.wrong_deg or pct > args.wrong_pct
        pairs.append({"day": k, "prev": prev, "ok": day.ok, "confidence": day.confidence, "reason": day.reason,
                      "rot_deg": rot, "centroid_pct": pct, "pot_rot_deg": pot_rot, "pot_centroid_pct": pot_pct,
                      "leaf_turn_spread_deg": leaf_turn_spread(turns[prev], turns[k]),
                      "wrong": wrong, "fitness": day.fitness,
                      "checks": {name: c["value"] for name, c in day.checks.items()}})
        if day.ok:
            T_0k = invert_transform(seq.days[0].T_W_k) @ day.T_W_k
            rot, pct = errors(T_0k, stance[0] @ invert_transform(stance[k]), c_k, heights[k])
            chain.append({"day": k, "rot_deg": rot, "centroid_pct": pct})
    return {"seed": seed, "seconds": seconds, "heights_mm": [1000 * h for h in heights], "pairs": pairs, "chain": chain}


def pair_setting(text: str) -> tuple[str, object]:
    """``FIELD=VALUE`` of ``--pair``: (field, the value as a Python literal)."""
    name, sep, value = text.partition("=")
    if not sep or name not in PairConfig.__dataclass_fields__:
        raise argparse.ArgumentTypeError(f"{text!r}: give FIELD=VALUE with a PairConfig field")
    try:
        return name, ast.literal_eval(value)
    except (ValueError, SyntaxError) as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: the value is not a Python literal ({exc})") from None


def summary(results: list[dict]) -> dict:
    """Worst pair and chain among the right answers passed, and the counts of each outcome."""
    pairs = [p for r in results for p in r["pairs"]]
    passed = [p for p in pairs if p["ok"]]
    chain = [c for r in results for c in r["chain"]]
    return {
        "pairs": len(pairs),
        "passed": len(passed),
        "wrong_passed": sum(p["wrong"] for p in passed),
        "right_refused": sum(not p["ok"] and not p["wrong"] for p in pairs),
        "wrong_refused": sum(not p["ok"] and p["wrong"] for p in pairs),
        "worst_pair_deg": max((p["rot_deg"] for p in passed), default=None),
        "worst_pair_pct": max((p["centroid_pct"] for p in passed), default=None),
        "worst_chain_deg": max((c["rot_deg"] for c in chain), default=None),
        "worst_chain_pct": max((c["centroid_pct"] for c in chain), default=None),
        "median_leaf_turn_spread_deg": float(np.median([p["leaf_turn_spread_deg"] for p in pairs])) if pairs else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--days", type=int, default=10)
    parser.add_argument("--source", choices=("sampled", "trained"), default="sampled")
    parser.add_argument("--points", type=int, default=10000, help="sampled: points per day")
    parser.add_argument("--noise-mm", type=float, default=1.0, help="sampled: Gaussian point noise [mm]")
    parser.add_argument("--outliers", type=float, default=0.01, help="sampled: outlier fraction")
    parser.add_argument("--realism", choices=tuple(REALISM), default="none",
                        help="the generator's realism preset: sampled, the plant moves between days as it says "
                        "(leaf angles, sway); trained, the renders too (exposure, noise, mask errors, drift)")
    parser.add_argument("--res", type=int, nargs=2, default=(320, 256), metavar=("W", "H"),
                        help="trained: image size [px]")
    parser.add_argument("--steps", type=int, default=1500, help="trained: training iterations")
    parser.add_argument("--cap", type=int, default=20000, help="trained: Gaussian cap")
    parser.add_argument("--work", type=Path, default=Path("/tmp/growsplat_eval_trained"),
                        help="trained: folder caching the plants and trainings")
    parser.add_argument("--prepare", action="store_true",
                        help="trained: only build the cached plants and trainings (e.g. on a GPU machine)")
    parser.add_argument("--skip", type=int, nargs="*", default=[], help="day indices left out")
    parser.add_argument("--fine", choices=tuple(FINE_METHODS), default=PairConfig.fine)
    parser.add_argument("--level", choices=tuple(LEVELLING), default=PairConfig.level)
    parser.add_argument("--color-weight", type=float, default=PairConfig.color_weight,
                        help="weight of the photometric term in the growth ICP (0: geometry only)")
    parser.add_argument("--pair", type=pair_setting, action="append", default=[], metavar="FIELD=VALUE",
                        help="a PairConfig field, a Python literal (e.g. sectors=24, 'levels=((0.01, 0.025),)')")
    parser.add_argument("--wrong-deg", type=float, default=2.0, help="a pair off by more is a wrong answer")
    parser.add_argument("--wrong-pct", type=float, default=2.0,
                        help="a pair off by more [%% of the height, at the centroid] is a wrong answer")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    args.pair = dict(args.pair)
    results = []
    for seed in args.seeds:
        r = evaluate(seed, args)
        if r is None:
            print(f"seed {seed}: trained clouds in {args.work}", flush=True)
            continue
        results.append(r)
        print(f"seed {seed}: {r['seconds']:.1f} s, heights {r['heights_mm'][0]:.0f}-{r['heights_mm'][-1]:.0f} mm")
        chain = {c["day"]: c for c in r["chain"]}
        for p in r["pairs"]:
            verdict = "ok" if p["ok"] else "FAILED"
            line = (f"  day {p['day']} -> {p['prev']}: {verdict:6s} conf {p['confidence']:.2f}  "
                    f"pair {p['rot_deg']:.3f} deg {p['centroid_pct']:.2f} %")
            if p["pot_rot_deg"] != p["rot_deg"]:
                line += (f" (pot {p['pot_rot_deg']:.3f} deg {p['pot_centroid_pct']:.2f} %; leaves turn "
                         f"{p['leaf_turn_spread_deg']:.1f} deg apart)")
            if p["day"] in chain:
                line += f"   chain {chain[p['day']]['rot_deg']:.3f} deg {chain[p['day']]['centroid_pct']:.2f} %"
            if p["ok"] and p["wrong"]:
                line += "   WRONG, PASSED"
            if not p["ok"]:
                line += f"   ({p['reason']})"
            print(line)
    if not results:
        return
    s = summary(results)
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    print(f"{s['pairs']} pairs: {s['passed']} passed ({s['wrong_passed']} of them wrong), refused "
          f"{s['right_refused']} right and {s['wrong_refused']} wrong; worst passed pair "
          f"{fmt(s['worst_pair_deg'], '.3f')} deg / {fmt(s['worst_pair_pct'], '.2f')} %, worst chain "
          f"{fmt(s['worst_chain_deg'], '.3f')} deg / {fmt(s['worst_chain_pct'], '.2f')} %")
    if args.out:
        args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "summary": s,
                                        "results": results}, indent=1))


if __name__ == "__main__":
    main()
