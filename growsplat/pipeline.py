"""The GrowSplat method: from a plant folder to a registered 4D sequence of splats.

For every capture day k of a plant (rig calibration + images I_k, masks M_k, optional points P0_k):

1. **Reconstruction.** Gaussian splats S_k are trained on the day's exactly undistorted images
   inside the masks (views whose files are broken, whose mask is empty or whose exposure failed
   are left out; a day with fewer than ``min_views`` usable ones fails alone), initialised from the rig's point cloud (or the masks' visual hull), with an
   opacity loss outside the masks, a per-image lighting factor and MCMC densification
   (growsplat.recon). Held-out cameras give PSNR/SSIM.
2. **Splats to cloud.** S_k is filtered (scale range, needles, degenerate rotations, transparency)
   into a coloured point cloud C_k with normals (growsplat.register.filter).
3. **Registration.** C_k is aligned to the cloud of the last successfully registered day with a
   growth-tolerant coarse search and robust ICP, giving T_prev_k (growsplat.register).
4. **World frame.** The first day defines W: origin at the stem base, +z along the growth
   direction (T_W_0). Later days compose T_W_k = T_W_prev T_prev_k.
5. **Rendering.** S_k moved into W is rendered along one orbit at rig height, the same every day.
6. **Growth.** The non-rigid part of the paper's T_k P_k + d_k: an embedded deformation graph d_k
   carries the last registered day's cloud, in W, onto C_k in W (growsplat.deform), its edges kept
   within the older day's organs and every point's |d_k|^2 bounded by beta (a growth rate per plant
   size and day). It follows each bit of tissue from day to day; a solve that fails its checks is
   recorded and the day keeps its rigid registration.
7. **Organs and traits.** C_k moved into W (W is the plant frame: origin at the stem base, z up the
   stem) is segmented into the stem and each leaf and measured (growsplat.traits: height, leaf
   count and areas, stem, internodes, per-leaf length, width, inclination, azimuth, insertion).
   Each leaf takes the id of the leaf it overlaps on the last day with traits (that day's organs
   moved by d_k when the field starts there), or the next unused
   id when it is new (growsplat.traits.track), so a leaf keeps its id as it grows. A day whose
   cloud shows no plant records why; the next day tracks against the last good one.

8. **Interpolation.** Between two registered days the older day's Gaussians follow d_k by the time
   fraction, colours blending towards their partners on the newer day, new organs fading in
   (growsplat.interp): the plant at uniform time steps in one daily growth video.

Then the 4D sequence: all days in W in one growth video, per-day transforms, a summary and a plot,
and the trait series of every leaf and of the plant (tables and a plot, growsplat.traits.series).
Every stage writes atomically and records a content key (growsplat.stages): a rerun skips finished
work, and a changed setting redoes only the stages it reaches.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from growsplat import organs
from growsplat.cloud import EmptyCloudError
from growsplat.data import Plant, crop_to_mask, day_views, load_plant
from growsplat.deform import DeformConfig
from growsplat.geometry import transform_points
from growsplat.interp import InterpolateConfig
from growsplat.io.atomic import FolderBusy, folder_lock, remove_stale_temporaries, write_json
from growsplat.io.rig_files import rig_to_dict
from growsplat.recon.config import ReconConfig
from growsplat.register.filter import SplatFilter
from growsplat.register.pair import PairConfig
from growsplat.stages import fingerprint, is_done, mark_done, stage_info
from growsplat.traits import PlantOrgans, TraitsConfig
from growsplat.warp_runtime import default_device, warp_device


@dataclass(frozen=True)
class OrbitConfig:
    """The orbit every video is rendered along: frame size [px], frame count, rate, field of view."""

    width_px: int = 640
    height_px: int = 480
    frames: int = 120
    fps: float = 30.0
    hfov_deg: float = 40.0


@dataclass(frozen=True)
class RunConfig:
    """Every setting of a run; each stage's key includes only the sections it depends on."""

    recon: ReconConfig = field(default_factory=ReconConfig)
    filter: SplatFilter = field(default_factory=SplatFilter)
    register: PairConfig = field(default_factory=PairConfig)
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    traits: TraitsConfig = field(default_factory=TraitsConfig)
    deform: DeformConfig = field(default_factory=DeformConfig)
    interpolate: InterpolateConfig = field(default_factory=InterpolateConfig)
    image_scale: float = 1.0  # images are resized by this factor for training and evaluation
    crop_margin: float | None = 0.1  # views are cut to the mask box grown by this fraction; None: whole images
    holdout_every: int = 8  # cameras 0, 8, ... (rig order) are held out for evaluation; 0: none
    min_views: int = 4  # a day with fewer usable training views fails (its other views are not enough)


@dataclass
class DayRecord:
    """What the run found for one day: a row of summary.json."""

    date: str
    status: str = "pending"  # ok | input_failed | reconstruction_failed | registration_failed
    message: str = ""
    skipped_views: list = field(default_factory=list)  # "camera: why" of each view left out
    psnr_heldout_db: float | None = None
    ssim_heldout: float | None = None
    num_gaussians: int | None = None
    cloud_points: int | None = None
    registered_to: str | None = None
    registration_ok: bool | None = None
    registration_fitness: float | None = None
    registration_rmse_m: float | None = None
    registration_confidence: float | None = None
    # The 99.5 % quantile of the world cloud's z [m]: no segmentation needed, robust to floaters.
    # traits.json's plant_height_m (the highest point of the segmented plant) is the organ-level one.
    plant_height_m: float | None = None
    leaf_count: int | None = None  # from traits.json: set only for days with traits
    total_leaf_area_m2: float | None = None
    traits_error: str | None = None  # why a registered day has no traits (its cloud shows no plant)
    growth_from: str | None = None  # the day the deformation field starts from
    growth_ok: bool | None = None
    growth_fitness: float | None = None
    growth_max_displacement_m: float | None = None
    growth_mean_displacement_m: float | None = None
    growth_error: str | None = None  # why the growth solve failed its checks
    T_prev_k: list | None = None
    T_W_k: list | None = None


class OutputError(OSError):
    """The output folder cannot be written."""


class UnusableDay(ValueError):
    """A day's inputs cannot give a reconstruction (its folder, or too few usable views); the
    message says why, naming the files."""


# The lock file of an output folder in use (pipeline.output_in_use).
OUT_LOCK = ".growsplat.lock"
# Days that have no splats, so no cloud, registration or renders.
UNRECONSTRUCTED = ("input_failed", "reconstruction_failed")


def holdout_cameras(plant: Plant, config: RunConfig) -> list[str]:
    """Names of the held-out cameras: every ``holdout_every``-th camera in rig order."""
    return list(plant.rig.names[:: config.holdout_every]) if config.holdout_every > 0 else []


def prepare_output(out: Path) -> Path:
    """Create ``out`` and check that files can be written there, before any work starts."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".growsplat-write-test-{os.getpid()}"
        probe.write_bytes(b"ok")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"{out}: output folder is not writable ({e.strerror or e}); choose another --out") from e
    return out


# ------------------------------------------------------------------------------ per-day stages
def training_views(plant: Plant, k: int, config: RunConfig) -> list:
    """Day k's usable views as training and evaluation see them: scaled, cut to their masks."""
    views = day_views(plant.days[k], plant.rig, config.image_scale)
    return views if config.crop_margin is None else [crop_to_mask(v, config.crop_margin) for v in views]


def reconstruct_day(plant: Plant, k: int, out: Path, config: RunConfig, device, log=None, progress=True) -> str:
    """Stages 1-2 for day k: S_k (splats.ply, metrics.json) and C_k (cloud.ply).

    Independent of the other days. Returns the cloud's stage key, which downstream keys build on.
    Raises UnusableDay when the day has fewer than ``config.min_views`` usable training views and
    ReconstructionDiverged when training diverges; nothing of the day is written then.
    """
    from growsplat.io.cloud_io import read_cloud, write_cloud_ply
    from growsplat.io.splat_ply import read_splat_ply, write_splat_ply
    from growsplat.recon.evaluate import evaluate
    from growsplat.recon.trainer import train
    from growsplat.register.filter import splats_to_cloud

    day = plant.days[k]
    folder = Path(out) / day.date
    holdout = holdout_cameras(plant, config)
    if day.problem:
        raise UnusableDay(day.problem)
    usable = [c for c in plant.rig.names if c not in day.skipped_cameras() and c not in holdout]
    if len(usable) < config.min_views:
        raise UnusableDay(f"{day.folder}: {len(usable)} usable training views, fewer than min_views "
                          f"{config.min_views}; left out: " + "; ".join(why for _, why in day.skipped))  # fmt: skip
    recon_key = fingerprint("reconstruct", list(day.image_paths), list(day.mask_paths), day.points_path,
                            rig_to_dict(plant.rig), config.recon, config.image_scale, config.crop_margin,
                            holdout, sorted(day.skipped_cameras()))  # fmt: skip
    if not is_done(folder, "reconstruct", recon_key):
        views = training_views(plant, k, config)
        train_views = [v for v in views if v.name not in holdout]
        init = read_cloud(day.points_path) if day.points_path is not None else None
        if log:
            log.log_views(k, views)
            log.log_points_init(k, init) if init is not None else None
        result = train(train_views, init, config.recon, device, progress=progress,
                       log=log.training_hook(k) if log else None)  # fmt: skip
        metrics = {"date": day.date, "holdout_cameras": holdout, "train": result.metrics,
                   "skipped_views": [{"camera": c, "reason": why} for c, why in day.skipped]}
        test_views = [v for v in views if v.name in holdout]
        if test_views:
            metrics["heldout"] = evaluate(result.splats, test_views, result.background,
                                          band_px=config.recon.photo_background_band_px).to_dict()
        write_splat_ply(folder / "splats.ply", result.splats)
        write_json(folder / "metrics.json", metrics)
        mark_done(folder, "reconstruct", recon_key, ["splats.ply", "metrics.json"])
    elif log:
        # A resumed run's recording holds the finished days too, from their stored outputs (the
        # training curve as metrics.json keeps it: the mean of every sync_every steps).
        log.log_views(k, training_views(plant, k, config))
        if day.points_path is not None:
            log.log_points_init(k, read_cloud(day.points_path))
        hook = log.training_hook(k)
        for step, scalars in stored_curve(json.loads((folder / "metrics.json").read_text())["train"]):
            hook(step, scalars)
    cloud_key = fingerprint("cloud", recon_key, config.filter)
    cloud_done = is_done(folder, "cloud", cloud_key)
    splats = read_splat_ply(folder / "splats.ply") if log or not cloud_done else None
    if log:
        log.log_splats(k, splats)
    if not cloud_done:
        cloud, report = splats_to_cloud(splats, config.filter, warp_device(device))
        write_cloud_ply(folder / "cloud.ply", cloud)
        mark_done(folder, "cloud", cloud_key, ["cloud.ply"], report)
    return cloud_key


def stored_curve(trained: dict) -> list[tuple[int, dict]]:
    """(step, {loss, psnr, gaussians}) of a day's stored training curve (metrics.json's "train");
    runs written before the curve was stored give their final values alone."""
    curve = trained.get("curve")
    if not curve:
        return [(trained["iterations"] - 1, {"loss": trained["final_loss"], "psnr": trained["train_psnr_masked"],
                                             "gaussians": float(trained["gaussians"])})]  # fmt: skip
    return [(int(s), {"loss": l, "psnr": q, "gaussians": float(g)})
            for s, l, q, g in zip(curve["step"], curve["loss"], curve["psnr"], curve["gaussians"])]


def register_day(plant: Plant, k: int, reference: int | None, out: Path, keys: dict, config: RunConfig,
                 device, log=None) -> dict:  # fmt: skip
    """Stage 3-4 for day k: T_prev_k against day ``reference`` (None: day k defines W, T_W_0).

    Writes and returns registration.json's content; ``ok`` is False when the checks failed.
    """
    from growsplat.io.cloud_io import read_cloud
    from growsplat.register.pair import register_pair
    from growsplat.register.sequence import world_from_first

    day = plant.days[k]
    folder = Path(out) / day.date
    if reference is None:
        key = fingerprint("world_frame", keys[day.date], config.register.coarse.up)
    else:
        key = fingerprint("register", keys[day.date], keys[plant.days[reference].date], config.register)
    if is_done(folder, "register", key):
        info = stage_info(folder, "register")
        if log and info.get("reference") and info.get("T_prev_k") is not None:
            older = read_cloud(Path(out) / info["reference"] / "cloud.ply")
            log.log_registration(k, read_cloud(folder / "cloud.ply"), older, np.asarray(info["T_prev_k"]),
                                 0.01 * _extent_m(older))  # fmt: skip
        return info
    cloud = read_cloud(folder / "cloud.ply")
    reference_date = None if reference is None else plant.days[reference].date
    try:
        if reference is None:
            T_W_0 = world_from_first(cloud, config.register.coarse.up, warp_device(device))
            info = {"ok": True, "reference": None, "T_W_0": T_W_0.tolist()}
        else:
            older = read_cloud(Path(out) / reference_date / "cloud.ply")
            result = register_pair(cloud, older, config.register, device=warp_device(device),
                                   rng=np.random.default_rng(config.recon.seed))  # fmt: skip
            info = {"reference": reference_date, **result.to_json()}
            info["T_prev_k"] = info.pop("transform")
            if log:
                log.log_registration(k, cloud, older, result.T_target_source, 0.01 * _extent_m(older))
    except EmptyCloudError as e:
        info = {"ok": False, "reference": reference_date, "reason": str(e)}
    write_json(folder / "registration.json", info)
    mark_done(folder, "register", key, ["registration.json"], info)
    return info


def render_day(plant: Plant, k: int, out: Path, keys: dict, T_W_k: np.ndarray, orbit: list, config: RunConfig,
               device, log=None) -> None:  # fmt: skip
    """Stage 5 for day k: splats_world.ply (S_k in W) and orbit.mp4 along the plant's orbit."""
    from growsplat.io.cloud_io import read_cloud
    from growsplat.io.splat_ply import read_splat_ply, write_splat_ply
    from growsplat.render import orbit_video
    from growsplat.splats import transform_splats

    folder = Path(out) / plant.days[k].date
    world_key = fingerprint("world", keys[plant.days[k].date], T_W_k)
    if not is_done(folder, "world", world_key):
        write_splat_ply(folder / "splats_world.ply", transform_splats(read_splat_ply(folder / "splats.ply"), T_W_k))
        mark_done(folder, "world", world_key, ["splats_world.ply"])
    orbit_key = fingerprint("orbit", world_key, config.orbit, [c.T_cam_world for c in orbit])
    if not is_done(folder, "orbit", orbit_key):
        splats = read_splat_ply(folder / "splats_world.ply")
        orbit_video(splats, folder / "orbit.mp4", orbit, config.orbit.fps, device=device)
        mark_done(folder, "orbit", orbit_key, ["orbit.mp4"])
    if log:
        log.log_world_plant(k, read_cloud(folder / "cloud.ply").transformed(T_W_k))
    keys[f"world:{plant.days[k].date}"] = world_key


def growth_day(plant: Plant, k: int, reference: int, out: Path, keys: dict, T_W: dict, config: RunConfig,
               device, log=None) -> dict:  # fmt: skip
    """Stage 6 for day k: the deformation field from day ``reference`` (the last registered day) to
    day k, both clouds in W (growsplat.deform.solve_growth; graph edges within the reference day's
    organs when it has them).

    Writes growth.json (the solve's figures: beta [m^2], displacements [m], fitness, ``from``, the
    day gap ``days``) and, when the solve passed its checks, deformation.npz (the field, in W).
    Returns growth.json's content.
    """
    from growsplat.deform import DeformationError, DeformationField, solve_growth
    from growsplat.io.cloud_io import read_cloud, read_labelled_cloud_ply

    date, older_date = plant.days[k].date, plant.days[reference].date
    folder, older_folder = Path(out) / date, Path(out) / older_date
    organs_key = keys.get(f"traits:{older_date}")
    key = fingerprint("deform", keys[f"world:{date}"], keys[f"world:{older_date}"], organs_key, config.deform)
    done = is_done(folder, "deform", key)
    # The older cloud serves the solve and the growth arrows only: a finished, unlogged stage skips it.
    older = read_cloud(older_folder / "cloud.ply").transformed(T_W[reference]) if log or not done else None
    if not done:
        # organs.ply holds cloud.ply's points in the same order, with their organ ids.
        organ = read_labelled_cloud_ply(older_folder / "organs.ply")[1] if organs_key else None
        newer = read_cloud(folder / "cloud.ply").transformed(T_W[k])
        days = float((np.datetime64(date) - np.datetime64(older_date)) / np.timedelta64(1, "D"))
        (folder / "deformation.npz").unlink(missing_ok=True)
        try:
            result = solve_growth(older, newer, np.eye(4), days, config.deform, organ, warp_device(device))
            info = {"from": older_date, "days": days, **result.to_json()}
            if result.ok:
                result.field.save(folder / "deformation.npz")
        except DeformationError as e:
            info = {"from": older_date, "days": days, "ok": False, "reason": str(e)}
        write_json(folder / "growth.json", info)
        mark_done(folder, "deform", key, ["growth.json"] + (["deformation.npz"] if info["ok"] else []), info)
    info = json.loads((folder / "growth.json").read_text())
    if info["ok"]:
        keys[f"deform:{date}"] = key
        if log:
            field = DeformationField.load(folder / "deformation.npz")
            log.log_growth(k, older.points, field.apply(older.points, warp_device(device)))
    return info


def traits_day(plant: Plant, k: int, out: Path, keys: dict, T_W_k: np.ndarray, previous: int | None,
               config: RunConfig, device, log=None) -> dict:  # fmt: skip
    """Stage 6 for day k: organs and traits of C_k in W, leaf ids tracked from day ``previous``
    (the last day with traits; None: the ids start at 1).

    Writes traits.json (the traits [m, m^2, m^3, deg] with tracked leaf ids, leaves in id order,
    ``next_leaf_id`` for the days after, ``frame`` "W") and organs.ply (the cloud in W, colours
    kept, with each point's tracked organ id). Returns the stage's info: ``ok``, and ``reason``
    when the cloud shows no plant; nothing is written then and an earlier run's outputs go.
    """
    from growsplat.io.cloud_io import read_cloud, read_labelled_cloud_ply, write_labelled_cloud_ply
    from growsplat.traits import NotAPlantError, for_splats, measure_plant, pixel_footprint_m

    date = plant.days[k].date
    folder = Path(out) / date
    before = None if previous is None else Path(out) / plant.days[previous].date
    # C_k is a splat cloud: its centres stop about a training pixel's footprint short of every edge
    # (a rig pixel's over image_scale).
    measuring = for_splats(config.traits, pixel_footprint_m(plant.rig, rig_aim_point(plant)) / config.image_scale)
    # The older day's organs are carried onto this day by the growth field when it starts there.
    field_path = folder / "deformation.npz"
    carried = before is not None and f"deform:{date}" in keys and \
        json.loads((folder / "growth.json").read_text())["from"] == before.name  # fmt: skip
    key = fingerprint("traits", keys[f"world:{date}"], None if before is None else keys[f"traits:{before.name}"],
                      measuring, keys[f"deform:{date}"] if carried else None)  # fmt: skip
    if not is_done(folder, "traits", key):
        cloud = read_cloud(folder / "cloud.ply").transformed(T_W_k)
        try:
            found = measure_plant(cloud.points, measuring, warp_device(device))
        except (EmptyCloudError, NotAPlantError) as e:
            for name in ("traits.json", "organs.ply"):  # an earlier run's, of other inputs, would pass for this day's
                (folder / name).unlink(missing_ok=True)
            mark_done(folder, "traits", key, [], {"ok": False, "reason": str(e)})
        else:
            traits, organ = tracked_leaves(found, cloud.points, before, warp_device(device),
                                           field_path if carried else None)  # fmt: skip
            write_labelled_cloud_ply(folder / "organs.ply", cloud, organ)
            write_json(folder / "traits.json", traits)
            mark_done(folder, "traits", key, ["traits.json", "organs.ply"],
                      {"ok": True, "tracked_from": None if before is None else before.name})  # fmt: skip
    info = stage_info(folder, "traits")
    if info["ok"]:
        keys[f"traits:{date}"] = key
        if log:
            log.log_organs(k, *read_labelled_cloud_ply(folder / "organs.ply"))
            log.log_traits(k, json.loads((folder / "traits.json").read_text()))
    return info


def tracked_leaves(found: PlantOrgans, points_W: np.ndarray, before: Path | None, device: str,
                   field_path: Path | None = None) -> tuple[dict, np.ndarray]:  # fmt: skip
    """(traits.json content, (N,) organ ids) of a measured day with its leaves renumbered by the
    leaves they continue in ``before`` (the folder of the last day with traits: its organs.ply and
    next_leaf_id), new leaves numbered on from there. With ``field_path`` (a deformation.npz from
    ``before`` to this day, in W) the older organs are first moved to where they grew."""
    from growsplat.deform import DeformationField
    from growsplat.io.cloud_io import read_labelled_cloud_ply
    from growsplat.traits.track import relabel, track_leaves, tracking_radius

    if before is None:
        older, older_organ, next_id = np.zeros((0, 3)), np.zeros(0, dtype=np.int32), organs.FIRST_LEAF
    else:
        cloud, older_organ = read_labelled_cloud_ply(before / "organs.ply")
        older, next_id = cloud.points, json.loads((before / "traits.json").read_text())["next_leaf_id"]
        if field_path is not None:
            older = DeformationField.load(field_path).apply(older, device)
    ids = track_leaves(older, older_organ, points_W, found.organ, tracking_radius(points_W), next_id, device=device)
    traits = found.traits.to_json()
    traits["leaves"] = sorted(({**leaf, "id": ids[leaf["id"]]} for leaf in traits["leaves"]),
                              key=lambda leaf: leaf["id"])  # fmt: skip
    # A leaf lost from view keeps its id unused: the numbering only moves on.
    traits |= {"next_leaf_id": max([next_id, *(i + 1 for i in ids.values())]), "frame": "W"}
    return traits, relabel(found.organ, ids)


# ------------------------------------------------------------------------------ whole sequence
def _extent_m(cloud) -> float:
    return float(np.ptp(cloud.points, axis=0).max())


def rig_aim_point(plant: Plant) -> np.ndarray:
    """The point [m, rig frame] closest to every camera's optical axis: where the rig looks."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for cam in plant.rig.cameras:
        pin = cam.pinhole()
        axis = pin.T_cam_world[2, :3]  # the camera's +z axis in the rig frame
        P = np.eye(3) - np.outer(axis, axis)
        A += P
        b += P @ pin.centre_world
    return np.linalg.solve(A, b)


def plant_orbit(plant: Plant, T_W_0: np.ndarray, config: OrbitConfig) -> list:
    """The orbit in W: around the stem axis, at the rig's median camera distance and height."""
    from growsplat.render import orbit_cameras, orbit_from_cameras

    aim = transform_points(T_W_0, rig_aim_point(plant)[None])[0]
    centre = np.array([0.0, 0.0, aim[2]])
    radius, height = orbit_from_cameras(transform_points(T_W_0, plant.rig.centres()), centre)
    return orbit_cameras(centre, radius, height, config.frames, config.width_px, config.height_px, config.hfov_deg)


def _fill_day_record(record: DayRecord, folder: Path, registration: dict | None, T_W_k: np.ndarray | None,
                     traits: dict | None, growth: dict | None) -> None:  # fmt: skip
    metrics = json.loads((folder / "metrics.json").read_text())
    heldout = metrics.get("heldout", {})
    record.psnr_heldout_db = heldout.get("psnr_masked")
    record.ssim_heldout = heldout.get("ssim_masked")
    record.num_gaussians = metrics["train"]["gaussians"]
    record.cloud_points = stage_info(folder, "cloud").get("kept")
    if registration is not None and registration.get("reference"):
        record.registered_to = registration["reference"]
        record.registration_ok = registration["ok"]
        record.registration_fitness = registration.get("fitness")
        record.registration_rmse_m = registration.get("inlier_rmse")
        record.registration_confidence = registration.get("confidence")
        record.T_prev_k = registration.get("T_prev_k")
    if T_W_k is not None:
        from growsplat.io.cloud_io import read_cloud

        z = transform_points(T_W_k, read_cloud(folder / "cloud.ply").points)[:, 2]
        record.plant_height_m = float(np.percentile(z, 99.5))
        record.T_W_k = T_W_k.tolist()
    if traits is not None and traits["ok"]:
        measured = json.loads((folder / "traits.json").read_text())
        record.leaf_count, record.total_leaf_area_m2 = measured["leaf_count"], measured["total_leaf_area_m2"]
    elif traits is not None:
        record.traits_error = traits["reason"]
    if growth is not None:
        record.growth_from, record.growth_ok = growth["from"], growth["ok"]
        record.growth_fitness = growth.get("fitness")
        record.growth_max_displacement_m = growth.get("max_displacement_m")
        record.growth_mean_displacement_m = growth.get("mean_displacement_m")
        record.growth_error = growth["reason"] or None


def write_sequence(out: Path, records: list[DayRecord], plots: bool = True) -> None:
    """transforms.json (per-day T_prev_k, T_W_k), summary.json and metrics.png of the sequence;
    traits.csv, leaves.csv and traits.png once a day has traits. ``plots`` False leaves the two
    PNGs as they are: run draws them once, after its last day (a second or two each, every day)."""
    from growsplat.render import plot_metrics
    from growsplat.traits.series import write_traits_tables

    rows = [asdict(r) for r in records]
    write_json(out / "transforms.json", {
        "convention": "T_a_b maps points of frame b into frame a; day k's rig frame is 'k', W is the world frame "
                      "(origin at the stem base, +z up the stem); T_W_k is null for days that failed",
        "days": [{k: r[k] for k in ("date", "status", "registered_to", "registration_ok", "registration_fitness",
                                    "registration_rmse_m", "registration_confidence", "T_prev_k", "T_W_k")}
                 for r in rows],
    })  # fmt: skip
    write_json(out / "summary.json", {"days": rows, "failed": [r["date"] for r in rows if r["status"] != "ok"]})
    if plots:
        plot_metrics([r for r in rows if r["status"] not in UNRECONSTRUCTED], out / "metrics.png")
    # This run's days with traits, not every traits.json on disk: a day that lost its registration
    # since an earlier run keeps that run's file.
    measured = [(r.date, json.loads((out / r.date / "traits.json").read_text()))
                for r in records if r.leaf_count is not None]  # fmt: skip
    if measured:
        write_traits_tables(out, measured, plot=plots)


def growth(plant: Plant, out: Path, keys: dict, records: list[DayRecord], orbit: list, config: RunConfig,
           device) -> None:  # fmt: skip
    """The growth video: every registered day in W along the one orbit, dates burned in."""
    from growsplat.io.splat_ply import read_splat_ply
    from growsplat.render import growth_video

    good = [r.date for r in records if r.T_W_k is not None]
    key = fingerprint("growth", [keys[f"world:{d}"] for d in good], config.orbit, [c.T_cam_world for c in orbit])
    if good and not is_done(out, "growth", key):
        splats = [read_splat_ply(out / d / "splats_world.ply") for d in good]
        growth_video(splats, out / "growth.mp4", orbit, good, config.orbit.fps, device=device)
        mark_done(out, "growth", key, ["growth.mp4"])


def growth_daily(out: Path, keys: dict, records: list[DayRecord], orbit: list, config: RunConfig, device,
                 log=None) -> None:  # fmt: skip
    """The daily growth video growth_daily.mp4: the plant at ``config.interpolate.frames_per_day``
    time steps a day from the first registered day to the last (growsplat.interp), along the
    one orbit, each frame's date and time burned in; in Rerun each step on the ``time`` timeline.
    Needs two registered days."""
    from growsplat.interp import RunSequence, daily_plants, daily_times, label
    from growsplat.render import timed_video

    good = [r.date for r in records if r.T_W_k is not None]
    if len(good) < 2:
        return
    law = config.interpolate
    traits = [keys.get(f"traits:{d}") for d in good] if law.time_law != "linear" else None
    key = fingerprint("growth_daily", [keys[f"world:{d}"] for d in good], [keys.get(f"deform:{d}") for d in good[1:]],
                      traits, config.orbit, law, [c.T_cam_world for c in orbit])  # fmt: skip
    done = is_done(out, "growth_daily", key)
    if done and not log:
        return
    sequence, held = RunSequence(out), {}

    def plants():
        for when, splats, note in daily_plants(sequence, law, warp_device(device)):
            if note:
                held[note] = None
            if log:
                log.log_interpolated(when, splats)
            yield label(when), splats

    if done:
        for _ in plants():  # the recording only: the video is there
            pass
        return
    count = len(daily_times(sequence, law.frames_per_day))
    timed_video(plants(), count, out / "growth_daily.mp4", orbit, law.fps, device=device)
    mark_done(out, "growth_daily", key, ["growth_daily.mp4"], {"frames": count, "held": list(held)})


def run(plant_dir: Path, out: Path, config: RunConfig = RunConfig(), device=None, sink: str | None = None,
        progress: bool = True) -> list[DayRecord]:  # fmt: skip
    """The whole method on one plant folder; returns the per-day records (also in summary.json).

    A day whose reconstruction diverges or whose registration fails its checks is reported and the
    chain continues from the last good day; a registered day without traits (no plant found in its
    cloud) keeps status ok with ``traits_error`` set, and leaf ids carry on from the last day with
    traits. Rerunning resumes: finished stages are skipped.
    """
    from tqdm.auto import tqdm

    from growsplat.recon.config import profile_note
    from growsplat.recon.trainer import ReconstructionDiverged
    from growsplat.viz import open_logger

    plant = load_plant(plant_dir, strict=False)
    out = prepare_output(out)
    device = torch.device(device) if device is not None else default_device()
    if note := profile_note(config.recon, device.type):
        tqdm.write(note, file=sys.stderr)
    records = [DayRecord(d.date, skipped_views=[f"{c}: {why}" for c, why in d.skipped]) for d in plant.days]
    for day in plant.days:
        for _, why in day.skipped:
            tqdm.write(f"warning: {day.date}: view left out: {why}", file=sys.stderr)
    keys: dict[str, str] = {}
    reference, T_W, orbit, traits_reference = None, {}, None, None
    with output_in_use(out), open_logger(sink, recording_name=plant.folder.name) as log:
        for k, day in enumerate(tqdm(plant.days, desc="days", unit="day", disable=not progress)):
            record, folder = records[k], out / day.date
            try:
                keys[day.date] = reconstruct_day(plant, k, out, config, device, log, progress)
            except (UnusableDay, ReconstructionDiverged) as e:
                record.status = "input_failed" if isinstance(e, UnusableDay) else "reconstruction_failed"
                record.message = f"{day.date}: {e}"
                write_sequence(out, records, plots=False)
                continue
            registration, traits, grown = register_day(plant, k, reference, out, keys, config, device, log), None, None
            if registration["ok"]:
                T_W[k] = np.asarray(registration["T_W_0"]) if reference is None else \
                    T_W[reference] @ np.asarray(registration["T_prev_k"])  # fmt: skip
                orbit = orbit or plant_orbit(plant, T_W[k], config.orbit)
                render_day(plant, k, out, keys, T_W[k], orbit, config, device, log)
                if reference is not None:
                    grown = growth_day(plant, k, reference, out, keys, T_W, config, device, log)
                traits = traits_day(plant, k, out, keys, T_W[k], traits_reference, config, device, log)
                traits_reference = k if traits["ok"] else traits_reference
                reference = k
                record.status = "ok"
            else:
                target = "the world frame" if reference is None else plant.days[reference].date
                record.status = "registration_failed"
                record.message = f"{day.date}: registration to {target} failed: {registration['reason']}"
            _fill_day_record(record, folder, registration, T_W.get(k), traits, grown)
            write_sequence(out, records, plots=False)
        write_sequence(out, records)
        if orbit is not None:
            growth(plant, out, keys, records, orbit, config, device)
            growth_daily(out, keys, records, orbit, config, device, log)
    return records


@contextlib.contextmanager
def output_in_use(out: Path):
    """Hold ``out`` for one process (OUT_LOCK) for the block, after removing the temporary files a
    killed run left there. Raises OutputError when another growsplat process holds it: two runs on
    one folder would train and record the same days at once."""
    try:
        with folder_lock(out, OUT_LOCK, wait=False):
            remove_stale_temporaries(out)
            yield
    except FolderBusy as e:
        raise OutputError(f"{e}; wait for it to finish or choose another --out") from None
