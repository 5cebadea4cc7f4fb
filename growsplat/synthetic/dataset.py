"""Write a synthetic plant folder: calibration, per-day images, masks and point clouds, ground truth.

Layout (the dataset format of growsplat.data, plus ground truth)::

    OUT/calibration/cam_XX_campar.dat, cam_XX_pose.dat   HALCON files of the 15-camera rig
    OUT/<YYYY-MM-DD>/images/cam_XX.png                   RGB renders
    OUT/<YYYY-MM-DD>/masks/cam_XX.png                    0/255 plant masks (no pot, no soil)
    OUT/<YYYY-MM-DD>/points.ply                          noisy plant surface samples, rig frame
    OUT/ground_truth/<YYYY-MM-DD>_mesh.ply               the day's mesh in the plant frame P
    OUT/ground_truth/<YYYY-MM-DD>_organs.ply             points.ply's points with their organ ids
    OUT/ground_truth/<OLDER>_<NEWER>_flow.npz            material points of one day and where they are
                                                         on the next capture day (rig frames)
    OUT/ground_truth.json                                per-day T_rig_plant, height, leaf area, leaves,
                                                         stem, internodes and per-leaf traits (and what
                                                         a realism preset drew, growsplat.synthetic.realism)

Every file is written atomically; the same seed and size give byte-identical files (on one device).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from growsplat.cloud import Cloud
from growsplat.data import is_date
from growsplat.geometry import transform_points
from growsplat.io.atomic import atomic_path, write_json
from growsplat.io.cloud_io import write_labelled_cloud_ply
from growsplat.io.halcon import write_halcon_rig
from growsplat.synthetic.cameras import make_rig
from growsplat.organs import UNASSIGNED
from growsplat.synthetic.mesh import sample_surface_with_faces, write_mesh_ply, write_points_ply
from growsplat.synthetic.plant import (
    MOTION_FIELDS,
    STREAM_FLOW,
    STREAM_POINTS,
    GrowthParams,
    capture_ages_days,
    capture_dates,
    leaf_area_m2,
    leaf_count,
    material_flow,
    motion_yaw,
    organ_truth,
    placement,
    plant_height_m,
    plant_mesh,
    plant_motion,
    stance,
    stream_rng,
)
from growsplat.synthetic.realism import REALISM, Realism, preset_name, realistic_day, with_motion
from growsplat.synthetic.render import Shading

GROUND_TRUTH_FILE = "ground_truth.json"
FRAMES_NOTE = (
    "T_rig_plant maps points from the plant frame P (metres; origin at the stem base on the soil "
    "surface, +z up; the meshes are stored in P) into the rig frame of that day's capture (the frame "
    "of the calibration, points.ply and the images). The pipeline's world frame W is P, so "
    "T_W_k = inverse(T_rig_plant[k]) and the registration target T_prev_k = T_rig_plant[prev] @ "
    "inverse(T_rig_plant[k])."
)


@dataclass(frozen=True)
class SyntheticConfig:
    """Everything of a synthetic plant folder apart from its size, day count and seed.

    ``realism`` (growsplat.synthetic.realism) is what the rig gets wrong; the library's default is the
    ideal capture (``REALISM["none"]``), the command line's ``DEFAULT_REALISM``.
    """

    growth: GrowthParams = GrowthParams()
    shading: Shading = Shading()
    points_per_day: int = 20000
    point_noise_m: float = 0.001
    color_noise: float = 0.02
    outlier_fraction: float = 0.01
    outlier_margin_m: float = 0.05
    realism: Realism = REALISM["none"]


@dataclass(frozen=True, eq=False)
class GroundTruthDay:
    """Ground truth of one capture day, as stored in ground_truth.json.

    The organ-level fields (``stem``, ``leaves``, ``internode_lengths_m`` [m], ``organs_path``; see
    ``plant.organ_truth`` and growsplat.organs) are None for folders written before they existed.
    ``flow_from_previous_path`` is the material flow from the previous capture to this one
    (:func:`read_flow`); None on the first day and in folders written before it existed.
    ``motion_yaw_deg``: the turn of a moving plant's rigid part about its stem that day
    (plant.motion_yaw), 0 for a still plant.
    """

    date: str
    day_index: int
    plant_age_days: float
    T_rig_plant: np.ndarray
    plant_height_m: float
    leaf_area_m2: float
    leaf_count: int
    mesh_path: Path
    stem: dict | None = None
    leaves: list[dict] | None = None
    internode_lengths_m: np.ndarray | None = None
    organs_path: Path | None = None
    flow_from_previous_path: Path | None = None
    motion_yaw_deg: float = 0.0

    @property
    def T_rig_stance(self) -> np.ndarray:
        """Where the plant itself stands (4x4, T_rig_plant turned by ``motion_yaw_deg`` about the
        stem, plant.stance)."""
        return stance(self.T_rig_plant, np.radians(self.motion_yaw_deg))


def day_point_cloud(
    mesh_in_rig_frame, config: SyntheticConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A rig's initial point cloud of the plant: noisy area-weighted samples plus a few outliers.

    Returns points (N, 3) [m, rig frame] and colours (N, 3) in 0..1, in a shuffled order.
    Outliers are uniform in the plant's bounding box grown by ``outlier_margin_m``.
    """
    points, colors, _ = day_labelled_point_cloud(mesh_in_rig_frame, config, rng)
    return points, colors


def day_labelled_point_cloud(
    mesh_in_rig_frame, config: SyntheticConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`day_point_cloud` (the same draws, so the same points) plus each point's (N,) int32
    organ id: that of the face it was sampled on (``Mesh.face_organ``), UNASSIGNED for outliers."""
    n_outliers = int(round(config.points_per_day * config.outlier_fraction))
    n_surface = config.points_per_day - n_outliers
    points, colors, _, faces = sample_surface_with_faces(mesh_in_rig_frame, n_surface, rng, plant_only=True)
    points = points + rng.normal(0.0, config.point_noise_m, points.shape)
    colors = np.clip(colors + rng.normal(0.0, config.color_noise, colors.shape), 0.0, 1.0)
    lo, hi = points.min(0) - config.outlier_margin_m, points.max(0) + config.outlier_margin_m
    outliers = rng.uniform(lo, hi, (n_outliers, 3))
    order = rng.permutation(config.points_per_day)
    all_points = np.concatenate([points, outliers])[order]
    all_colors = np.concatenate([colors, rng.random((n_outliers, 3))])[order]
    organ = mesh_in_rig_frame.face_organ()[faces]
    all_organ = np.concatenate([organ, np.full(n_outliers, UNASSIGNED, dtype=np.int32)])[order]
    return all_points, all_colors.astype(np.float32), all_organ


def _check_output_folder(out_dir: Path, dates: list[str], overwrite: bool) -> None:
    if not out_dir.exists() or not any(out_dir.iterdir()):
        return
    if not overwrite:
        raise FileExistsError(
            f"{out_dir}: output folder is not empty; choose a new folder or overwrite it (--overwrite, overwrite=True)"
        )
    stale = sorted(
        p.name for p in out_dir.iterdir() if p.is_dir() and p.name not in dates and is_date(p.name)
    )
    if stale:
        raise FileExistsError(
            f"{out_dir}: holds capture days this run would not write ({', '.join(stale)}); "
            "they would mix with the new plant, so use a new folder or delete them"
        )


def generate(
    out_dir: str | Path,
    days: int,
    width: int,
    height: int,
    seed: int,
    device: torch.device | str | None = None,
    config: SyntheticConfig = SyntheticConfig(),
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Write a synthetic plant folder of ``days`` captures at ``width`` x ``height`` pixels; returns it.

    ``seed`` replaces ``config.growth.seed``; ``device`` runs the renderer (default: cuda if present).
    The plant moves as ``config.realism`` says (realism.with_motion).
    """
    if days < 1:
        raise ValueError(f"generate: days must be >= 1, got {days}")
    out_dir = Path(out_dir)
    growth = with_motion(dataclasses.replace(config.growth, seed=seed), config.realism)
    dates = [d.isoformat() for d in capture_dates(growth, days)]
    _check_output_folder(out_dir, dates, overwrite)
    # OpenCV (PNG writing) and tqdm are imported here: the GPU machine renders without them.
    from tqdm import tqdm

    from growsplat.io.images import write_image, write_mask

    ages = capture_ages_days(growth, days)
    rig = make_rig(width, height)
    write_halcon_rig(rig, out_dir / "calibration")
    records = []
    for day_index in tqdm(range(days), desc="synth days", unit="day", disable=not progress):
        date = dates[day_index]
        mesh = plant_mesh(growth, day_index)
        T_rig_plant = placement(growth, day_index)
        in_rig = mesh.transformed(T_rig_plant)
        images, masks, cameras = realistic_day(rig, in_rig, growth, day_index, config.realism, device, config.shading)
        day_dir = out_dir / date
        for cam, image, mask in zip(rig.cameras, images, masks):
            write_image(day_dir / "images" / f"{cam.name}.png", image)
            write_mask(day_dir / "masks" / f"{cam.name}.png", mask)
        points, colors, organ = day_labelled_point_cloud(in_rig, config, stream_rng(growth, STREAM_POINTS, day_index))
        write_points_ply(day_dir / "points.ply", points, colors)
        organs_rel = f"ground_truth/{date}_organs.ply"
        write_labelled_cloud_ply(out_dir / organs_rel, Cloud(points, colors), organ)
        mesh_rel = f"ground_truth/{date}_mesh.ply"
        write_mesh_ply(out_dir / mesh_rel, mesh)
        truth = organ_truth(growth, day_index)
        record = {
            "date": date,
            "day_index": day_index,
            "plant_age_days": float(ages[day_index]),
            "T_rig_plant": T_rig_plant.tolist(),
            "plant_height_m": plant_height_m(mesh),
            "leaf_area_m2": leaf_area_m2(mesh),
            "leaf_count": leaf_count(growth, day_index),
            "mesh": mesh_rel,
            **{key: truth[key] for key in ("total_leaf_area_m2", "stem", "internode_lengths_m", "leaves")},
            "organs": organs_rel,
        }
        if cameras is not None or plant_motion(growth, day_index) is not None:
            record["realism"] = realism_record(growth, day_index, truth, cameras)
        if day_index > 0:
            older = day_index - 1
            flow_rng = stream_rng(growth, STREAM_FLOW, older)
            flow = material_flow(growth, older, day_index, config.points_per_day, flow_rng)
            record["flow_from_previous"] = f"ground_truth/{dates[older]}_{date}_flow.npz"
            write_flow(
                out_dir / record["flow_from_previous"],
                transform_points(placement(growth, older), flow["points"]),
                transform_points(T_rig_plant, flow["moved"]),
                flow["organ"],
            )
        records.append(record)
    # A still plant's record leaves the motion fields out, so that its files are those of a
    # generator without them.
    growth_json = {
        k: (v.isoformat() if isinstance(v, datetime.date) else v)
        for k, v in dataclasses.asdict(growth).items()
        if not (k in MOTION_FIELDS and v == 0.0)
    }
    realism = {} if config.realism == REALISM["none"] else {
        "realism": {"preset": preset_name(config.realism), **dataclasses.asdict(config.realism)}
    }  # fmt: skip
    write_json(
        out_dir / GROUND_TRUTH_FILE,
        {
            "generator": "growsplat.synthetic",
            "seed": seed,
            "image_size": [width, height],
            "frames": FRAMES_NOTE,
            "growth": growth_json,
            **realism,
            "days": records,
        },
    )
    return out_dir


def realism_record(growth: GrowthParams, day_index: int, truth: dict, cameras: list[dict] | None) -> dict:
    """A day's ``realism`` record (docs/dataset.md): the plant's motion that day, in degrees (each
    emerged leaf's offsets by organ id, the sway's rotation vector in frame P), and the per-camera
    records of realism.realistic_day (none for an ideal capture of a moving plant)."""
    record = {}
    motion = plant_motion(growth, day_index)
    if motion is not None:
        record["sway_deg"] = np.degrees(motion.sway).tolist()
        record["motion_yaw_deg"] = float(np.degrees(motion_yaw(growth, day_index)))
        record["leaves"] = [
            {"id": leaf["id"], "elevation_offset_deg": float(np.degrees(motion.leaf_elevation[k])),
             "azimuth_offset_deg": float(np.degrees(motion.leaf_azimuth[k]))}
            # Leaves emerge in index order, so the k-th record is leaf k.
            for k, leaf in enumerate(truth["leaves"])
        ]  # fmt: skip
    if cameras is not None:
        record["cameras"] = cameras
    return record


def read_ground_truth(plant_folder: str | Path) -> list[GroundTruthDay]:
    """The per-day ground truth of a synthetic plant folder, in capture order."""
    path = Path(plant_folder) / GROUND_TRUTH_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no ground truth (only folders written by `growsplat synth` have one)")
    data = json.loads(path.read_text())
    optional = lambda d, key, convert: convert(d[key]) if key in d else None  # noqa: E731
    return [
        GroundTruthDay(
            date=d["date"],
            day_index=int(d["day_index"]),
            plant_age_days=float(d["plant_age_days"]),
            T_rig_plant=np.asarray(d["T_rig_plant"], dtype=np.float64),
            plant_height_m=float(d["plant_height_m"]),
            leaf_area_m2=float(d["leaf_area_m2"]),
            leaf_count=int(d["leaf_count"]),
            mesh_path=path.parent / d["mesh"],
            stem=optional(d, "stem", dict),
            leaves=optional(d, "leaves", list),
            internode_lengths_m=optional(d, "internode_lengths_m", lambda v: np.asarray(v, dtype=np.float64)),
            organs_path=optional(d, "organs", lambda rel: path.parent / rel),
            flow_from_previous_path=optional(d, "flow_from_previous", lambda rel: path.parent / rel),
            motion_yaw_deg=float(d.get("realism", {}).get("motion_yaw_deg", 0.0)),
        )
        for d in data["days"]
    ]


def write_flow(path: str | Path, points: np.ndarray, moved: np.ndarray, organ: np.ndarray) -> None:
    """Atomically write a material flow file (docs/dataset.md): ``points`` (N, 3) [m] in the older
    day's rig frame, ``moved`` (N, 3) [m] the same material points in the newer day's rig frame
    (both stored float32) and ``organ`` (N,) int32 organ ids (growsplat.organs)."""
    n = len(points)
    if points.shape != (n, 3) or moved.shape != (n, 3) or organ.shape != (n,):
        raise ValueError(
            f"write_flow: points {points.shape} and moved {moved.shape} must be (N, 3), organ {organ.shape} (N,)"
        )
    # Through a file object: given a name, np.savez would write to that name plus ".npz" whenever
    # it lacks the suffix, and the atomic rename would then miss the file.
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, points=points.astype(np.float32), moved=moved.astype(np.float32), organ=organ.astype(np.int32))


def read_flow(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A material flow file (``GroundTruthDay.flow_from_previous_path``): points (N, 3) float32 [m,
    older day's rig frame], moved (N, 3) float32 [m, newer day's rig frame], organ (N,) int32."""
    with np.load(path) as data:
        missing = {"points", "moved", "organ"} - set(data.files)
        if missing:
            raise ValueError(f"{path}: not a material flow file (no {', '.join(sorted(missing))})")
        return data["points"], data["moved"], data["organ"]
