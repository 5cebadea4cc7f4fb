"""Organ segmentation and traits against ground truth: synthetic plants and the real maize plant.

Sources:

- ``sampled`` (default): the generator's labelled day clouds (points.ply's kind: ``--points``
  noisy surface samples with ``--noise-mm`` and 1 % outliers, each point's organ known), given in
  the plant frame P, for ``--seeds`` and ``--days``;
- ``trained``: the filtered splat clouds of trained days (``--runs`` folders of ``<date>/splats.ply``
  beside their plant folders ``--plants``, in the same order), moved into P by the true placement;
  a splat's organ is that of the nearest true surface point (none beyond 5 mm); measured as the
  pipeline does, knowing the cameras' pixel footprint (traits.for_splats; ``--plain``: without);
- ``corn``: ../shared/data/corn_plant01 on 2023-02-28, its Label3DMaize organ labels (the stem is
  the label whose points lie nearest the fitted stem axis) and the leaf areas measured by hand;
  the frame comes from the cloud, as ``growsplat traits`` finds it with its default --up.

Per day: leaf count (found / true), organ mIoU (each true organ matched to a distinct predicted one
by the largest IoU, greedily), per-leaf errors of area, length and max width [%], of inclination and
azimuth [deg] and insertion height [mm] for matched leaves, plant height [%], total leaf area [%].
Summary: the issue's targets (leaf count exact on >= 95 % of days, median per-leaf area error <= 5 %,
height <= 1 %, mIoU >= 0.9, leaf ids consistent over the sequence for >= 95 % of leaf-days: each
plant's days tracked in P as ``run`` tracks them in W, without the growth field; see
leaf_id_consistency). ``--out`` writes every figure as JSON.

    .venv/bin/python tools/eval_traits.py --seeds 0 1 2 3 4 --days 0 3 6 10 15
    .venv/bin/python tools/eval_traits.py --source trained --runs /tmp/w/evt/seed101_320x256_4d_s1500_c20000 \
        --plants /tmp/w/evt/seed101_320x256_4d
    .venv/bin/python tools/eval_traits.py --source corn
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from growsplat import organs  # noqa: E402
from growsplat.traits import NotAPlantError, TraitsConfig, measure_plant  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def match_organs(pred: np.ndarray, truth: np.ndarray) -> dict[int, tuple[int, float]]:
    """{true organ: (predicted organ, IoU)}: greedy one-to-one matching by IoU (unmatched: (-1, 0))."""
    true_ids = [int(t) for t in np.unique(truth) if t >= 0]
    pred_ids = [int(p) for p in np.unique(pred) if p >= 0]
    pairs = []
    for t in true_ids:
        in_t = truth == t
        for p in pred_ids:
            inter = np.count_nonzero(in_t & (pred == p))
            if inter:
                pairs.append((inter / np.count_nonzero(in_t | (pred == p)), t, p))
    out, used = {t: (-1, 0.0) for t in true_ids}, set()
    for iou, t, p in sorted(pairs, reverse=True):
        if out[t][0] < 0 and p not in used:
            out[t] = (p, iou)
            used.add(p)
    return out


def day_figures(points: np.ndarray, truth_organ: np.ndarray, truth: dict, device: str,
                config: TraitsConfig = TraitsConfig()) -> tuple[dict, np.ndarray | None]:
    """(every figure of one day (module doc), the measured organ of each point or None) from its
    cloud in P [m], its per-point truth and traits (a day where no stem is found counts as all
    wrong)."""
    t0 = time.perf_counter()
    try:
        result = measure_plant(points, config, device)
    except NotAPlantError as error:
        return {"leaf_count": 0, "true_leaf_count": truth["leaf_count"], "miou": 0.0, "stem_iou": 0.0,
                "height_pct": float("nan"), "total_area_pct": -100.0, "stem_length_pct": -100.0,
                "stem_diameter_pct": -100.0, "leaves": [], "seconds": time.perf_counter() - t0,
                "error": str(error)}, None
    seconds = time.perf_counter() - t0
    traits = result.traits
    matched = match_organs(result.organ, truth_organ)
    by_id = {leaf.id: leaf for leaf in traits.leaves}
    rows = []
    for true_leaf in truth["leaves"]:
        p, iou = matched.get(true_leaf["id"], (-1, 0.0))
        if p not in by_id:
            continue
        got = by_id[p]
        rows.append({
            "id": true_leaf["id"], "iou": iou,
            "area_pct": 100 * (got.area_m2 / true_leaf["area_m2"] - 1),
            "length_pct": 100 * (got.length_m / true_leaf["length_m"] - 1),
            "width_pct": 100 * (got.max_width_m / true_leaf["max_width_m"] - 1),
            "inclination_deg": got.inclination_deg - true_leaf["inclination_deg"],
            "azimuth_deg": (got.azimuth_deg - true_leaf["azimuth_deg"] + 180) % 360 - 180,
            "insertion_mm": 1000 * (got.insertion_height_m - true_leaf["insertion_height_m"]),
        })
    ious = [iou for _, iou in matched.values()]
    return {
        "leaf_count": traits.leaf_count, "true_leaf_count": truth["leaf_count"],
        "miou": float(np.mean(ious)) if ious else 0.0,
        "stem_iou": matched.get(organs.STEM, (-1, 0.0))[1],
        "height_pct": 100 * (traits.plant_height_m / truth["plant_height_m"] - 1),
        "total_area_pct": 100 * (traits.total_leaf_area_m2 / truth["total_leaf_area_m2"] - 1),
        "stem_length_pct": 100 * (traits.stem.length_m / truth["stem"]["length_m"] - 1),
        "stem_diameter_pct": 100 * (traits.stem.base_diameter_m / truth["stem"]["base_diameter_m"] - 1),
        "leaves": rows, "seconds": seconds,
    }, result.organ


def leaf_id_consistency(days: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]], device: str) -> dict:
    """Leaf ids over one plant's days (in order, one frame), as `run` gives them (traits.track):
    each day's leaves take the ids of the leaves they continue on the last day with leaves.

    ``days``: (points (N, 3) [m], true organ (N,), measured organ (N,) or None). Each true leaf found
    on a day (matched as match_organs does) is a leaf-day with the tracked id of its match; the
    leaf's id is its most frequent tracked id, and a leaf-day is consistent when it carries its
    leaf's id and no other true leaf has that id. Returns {"leaf_days", "consistent", "ids": {true
    leaf: [tracked id a day, -1 where not found]}}.
    """
    from growsplat.traits.track import relabel, track_leaves, tracking_radius

    ids: dict[int, list[int]] = {}
    before, before_organ, next_id = np.zeros((0, 3)), np.zeros(0, dtype=np.int32), organs.FIRST_LEAF
    for day, (points, truth, organ) in enumerate(days):
        if organ is None:
            continue
        mapping = track_leaves(before, before_organ, points, organ, tracking_radius(points), next_id, device=device)
        tracked = relabel(organ, mapping)
        next_id = max([next_id, *(i + 1 for i in mapping.values())])
        before, before_organ = points, tracked
        for leaf, (got, _) in match_organs(tracked, truth).items():
            if leaf >= organs.FIRST_LEAF:
                ids.setdefault(leaf, [-1] * len(days))[day] = got if got >= organs.FIRST_LEAF else -1
    mode = {leaf: np.bincount([i for i in seq if i >= 0]).argmax() for leaf, seq in ids.items()
            if any(i >= 0 for i in seq)}
    owners = np.bincount(list(mode.values())) if mode else np.zeros(0, dtype=int)
    leaf_days = sum(i >= 0 for seq in ids.values() for i in seq)
    consistent = sum(i == mode[leaf] and owners[i] == 1 for leaf, seq in ids.items() for i in seq if i >= 0)
    return {"leaf_days": int(leaf_days), "consistent": int(consistent),
            "ids": {str(leaf): [int(i) for i in seq] for leaf, seq in ids.items()}}


def sampled_days(args):
    from growsplat.synthetic import GrowthParams, SyntheticConfig, plant_mesh
    from growsplat.synthetic.dataset import day_labelled_point_cloud
    from growsplat.synthetic.plant import organ_truth

    config = SyntheticConfig(points_per_day=args.points, point_noise_m=args.noise_mm / 1000)
    for seed in args.seeds:
        params = GrowthParams(seed=seed)
        for day in args.days:
            mesh = plant_mesh(params, day)
            points, _, organ = day_labelled_point_cloud(mesh, config, np.random.default_rng(1000 * seed + day))
            yield f"seed {seed}", f"seed {seed} day {day}", points, organ, organ_truth(params, day), TraitsConfig()


def trained_days(args):
    from growsplat.io.splat_ply import read_splat_ply
    from growsplat.register.filter import splats_to_cloud
    from growsplat.register.knn import knn
    from growsplat.synthetic import make_rig, read_ground_truth, read_mesh_ply, sample_surface_with_faces
    from growsplat.traits import for_splats, pixel_footprint_m
    from growsplat.geometry import invert_transform
    from growsplat.synthetic.plant import GrowthParams, organ_truth

    for run, plant in zip(args.runs, args.plants):
        meta = json.loads((Path(plant) / "ground_truth.json").read_text())
        growth = dict(meta["growth"], start_date=datetime.date.fromisoformat(meta["growth"]["start_date"]))
        params = GrowthParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in growth.items()})
        for day in read_ground_truth(plant):
            splats = Path(run) / day.date / "splats.ply"
            if not splats.is_file():
                continue
            cloud, _ = splats_to_cloud(read_splat_ply(splats))
            cloud = cloud.transformed(invert_transform(day.T_rig_plant))
            mesh = read_mesh_ply(day.mesh_path)
            surface, _, _, faces = sample_surface_with_faces(mesh, 400000, np.random.default_rng(0))
            index, dist = knn(surface, 1, queries=cloud.points)
            organ = np.where(dist[:, 0] < 0.005, mesh.face_organ()[faces][index[:, 0]], organs.UNASSIGNED)
            footprint = pixel_footprint_m(make_rig(*meta["image_size"]), day.T_rig_plant[:3, 3])
            config = for_splats(TraitsConfig(), footprint) if args.splat_aware else TraitsConfig()
            yield (Path(run).name, f"{Path(run).name} {day.date}", cloud.points, organ,
                   organ_truth(params, day.day_index), config)


def corn(args) -> None:
    """The real maize plant: leaf count and areas against the hand measurements (module doc)."""
    import csv

    from growsplat.cloud import Cloud
    from growsplat.commands.traits import plant_frame_of
    from growsplat.geometry import invert_transform, transform_points

    folder = SHARED / "corn_plant01"
    data = np.loadtxt(folder / "2023-02-28_organs.xyzl")
    points, labels = data[:, :3], data[:, 3].astype(int)
    T = plant_frame_of(Cloud(points), up=(0.0, 0.0, 1.0), device=args.device)
    local = transform_points(invert_transform(T), points)
    result = measure_plant(local, TraitsConfig(), args.device)
    hand: dict[int, list[float]] = {}
    with open(folder / "2023-02-28_leaf_area_manual.csv") as f:
        for row in csv.DictReader(f):
            hand.setdefault(int(row["leaf_num"]), []).append(float(row["area_cm2"]))
    hand_total = sum(np.mean(v) for v in hand.values())
    # Label3DMaize does not say which label is the stem: the one nearest the stem axis (x = y = 0 in P).
    radial = {lab: np.median(np.hypot(*local[labels == lab, :2].T)) for lab in np.unique(labels)}
    stem_label = min(radial, key=radial.get)
    truth = np.where(labels == stem_label, organs.STEM, labels + 100)
    matched = match_organs(result.organ, truth)
    traits = result.traits
    print(f"corn_plant01 2023-02-28: {len(points)} points, leaves found {traits.leaf_count} "
          f"(hand-labelled {len(hand)}), total leaf area {1e4 * traits.total_leaf_area_m2:.1f} cm^2 against "
          f"{hand_total:.1f} by hand ({100 * (1e4 * traits.total_leaf_area_m2 / hand_total - 1):+.1f} %), "
          f"mIoU {np.mean([iou for _, iou in matched.values()]):.3f}")
    for leaf in traits.leaves:
        print(f"  leaf {leaf.id}: {1e4 * leaf.area_m2:6.1f} cm^2, length {100 * leaf.length_m:5.1f} cm, "
              f"width {100 * leaf.max_width_m:4.1f} cm, insertion {100 * leaf.insertion_height_m:5.1f} cm")
    print("  hand: " + ", ".join(f"leaf {k} {np.mean(v):.1f}" for k, v in sorted(hand.items())))
    if args.out:
        args.out.write_text(json.dumps({
            "leaf_count": traits.leaf_count, "hand_leaf_count": len(hand),
            "total_leaf_area_cm2": 1e4 * traits.total_leaf_area_m2, "hand_total_leaf_area_cm2": hand_total,
            "traits": traits.to_json(), "iou": {str(k): v for k, v in matched.items()},
        }, indent=2))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--source", choices=("sampled", "trained", "corn"), default="sampled")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--days", type=int, nargs="+", default=[0, 3, 6, 10, 15])
    p.add_argument("--points", type=int, default=20000)
    p.add_argument("--noise-mm", type=float, default=1.0)
    p.add_argument("--runs", nargs="*", default=[])
    p.add_argument("--plants", nargs="*", default=[])
    p.add_argument("--plain", dest="splat_aware", action="store_false",
                   help="trained: measure splat clouds as any cloud (without traits.for_splats)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    if args.source == "corn":
        corn(args)
        return 0
    days = sampled_days(args) if args.source == "sampled" else trained_days(args)
    figures, sequences = {}, {}
    for plant, name, points, organ, truth, config in days:
        f, measured = day_figures(points, organ, truth, args.device, config)
        figures[name] = f
        sequences.setdefault(plant, []).append((points, organ, measured))
        area = [r["area_pct"] for r in f["leaves"]]
        print(f"{name:>28}: leaves {f['leaf_count']}/{f['true_leaf_count']}  mIoU {f['miou']:.3f} "
              f"(stem {f['stem_iou']:.2f})  leaf area |err| median {np.median(np.abs(area)) if area else np.nan:5.1f} %  "
              f"total {f['total_area_pct']:+5.1f} %  height {f['height_pct']:+5.2f} %  "
              f"stem {f['stem_length_pct']:+5.1f} % / diam {f['stem_diameter_pct']:+5.0f} %  {f['seconds']:.1f} s",
              flush=True)
    days = list(figures.values())
    leaves = [r for f in days for r in f["leaves"]]
    tracks = {plant: leaf_id_consistency(seq, args.device) for plant, seq in sequences.items()}
    summary = {
        "days": len(days),
        "leaf_count_exact_pct": 100 * np.mean([f["leaf_count"] == f["true_leaf_count"] for f in days]),
        "median_leaf_area_err_pct": float(np.median([abs(r["area_pct"]) for r in leaves])),
        "median_leaf_length_err_pct": float(np.median([abs(r["length_pct"]) for r in leaves])),
        "median_leaf_width_err_pct": float(np.median([abs(r["width_pct"]) for r in leaves])),
        "median_inclination_err_deg": float(np.median([abs(r["inclination_deg"]) for r in leaves])),
        "median_azimuth_err_deg": float(np.median([abs(r["azimuth_deg"]) for r in leaves])),
        "median_insertion_err_mm": float(np.median([abs(r["insertion_mm"]) for r in leaves])),
        "height_within_1pct": 100 * np.mean([abs(f["height_pct"]) <= 1.0 for f in days]),
        "median_height_err_pct": float(np.median([abs(f["height_pct"]) for f in days])),
        "mean_miou": float(np.mean([f["miou"] for f in days])),
        "median_stem_length_err_pct": float(np.median([abs(f["stem_length_pct"]) for f in days])),
        "median_stem_diameter_err_pct": float(np.median([abs(f["stem_diameter_pct"]) for f in days])),
        "leaf_ids_consistent_pct": 100 * sum(t["consistent"] for t in tracks.values())
        / max(sum(t["leaf_days"] for t in tracks.values()), 1),
    }
    print(json.dumps(summary, indent=2))
    if args.out:
        args.out.write_text(json.dumps({"summary": summary, "days": figures, "leaf_ids": tracks}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
