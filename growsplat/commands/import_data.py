"""growsplat import SRC [SRC ...] --out PLANT_DIR: capture days in nerfstudio's or COLMAP's format as a plant folder.

Each SRC is one capture day: a nerfstudio folder (transforms.json) or a COLMAP model (SRC itself,
SRC/sparse/0 or SRC/sparse holding cameras + images .bin/.txt, with an images/ folder beside it).
The rig is static, so every day must show the same cameras: the earliest day's become the
calibration and a later day whose camera moved by more than MAX_RIG_CHANGE_PX is refused. Every
input is checked and the plant is written into a hidden sibling folder that is renamed onto
PLANT_DIR at the end, so a refused import leaves nothing behind. docs/import.md has the rules.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from growsplat.camera import DivisionCamera, PinholeCamera
    from growsplat.cloud import Cloud
    from growsplat.io.nerfstudio import ImportedCamera

FORMATS = ("auto", "nerfstudio", "colmap")
# Camera names become file names (calibration/<name>_campar.dat, images/<name>.png).
VALID_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
DATE_IN_NAME = re.compile(r"(?<!\d)\d{4}-\d{2}-\d{2}(?!\d)")
# A rig camera that moved by less than this on the test grid is the same camera (calibrations of
# one rig agree to a few hundredths of a pixel; a bumped camera moves by pixels).
MAX_RIG_CHANGE_PX = 0.5


class ImportFailed(ValueError):
    """An input cannot be imported as it is; the message names the file and the fix."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "import",
        help="turn capture days in nerfstudio or COLMAP format into a plant folder",
        description="Write PLANT_DIR (calibration/ with one HALCON camera per rig camera, and per day "
        "images/<cam>.png, masks/<cam>.png (0/255), points.ply when the source has points) from capture "
        "days in nerfstudio's format (a folder with transforms.json) or as COLMAP models (binary or text; "
        "the model in SRC, SRC/sparse/0 or SRC/sparse, images/ beside it; masks from masks/ beside "
        "images/ or nerfstudio's mask_path). A frame's growsplat_camera is imported exactly; OPENCV "
        "coefficients of the seed paper's form (K2 = K1^2) map back to kappa = -K1 sqrt(w^2+h^2), with "
        "the mapping's corner error reported; any other distortion is undistorted into a pinhole "
        "camera. All days must share one rig. Bad input: one line naming the file, exit code 1, "
        "nothing written. See docs/import.md.",
    )
    p.add_argument("sources", type=Path, nargs="+", metavar="SRC", help="one folder per capture day")
    p.add_argument("--out", type=Path, required=True, metavar="PLANT_DIR",
                   help="plant folder to write (must be empty unless --overwrite)")  # fmt: skip
    p.add_argument("--date", action="extend", nargs="+", default=[], metavar="YYYY-MM-DD",
                   help="capture date of each SRC, in order (default: the YYYY-MM-DD in the SRC folder's "
                        "name)")  # fmt: skip
    p.add_argument("--format", choices=FORMATS, default="auto",
                   help="input format (default auto: nerfstudio where SRC holds transforms.json, else "
                        "COLMAP)")  # fmt: skip
    p.add_argument("--sensor-width-mm", type=float, default=8.8,
                   help="sensor width [mm] of cameras without HALCON parameters (Sx = width / image width); "
                        "only the seed paper's kappa mapping depends on it (default 8.8, a 2/3\" sensor)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true",
                   help="replace the calibration and the days of an earlier import in PLANT_DIR")  # fmt: skip
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        lines = import_plant(args.sources, args.out, args.date, args.format, args.overwrite,
                             args.sensor_width_mm * 1e-3)  # fmt: skip
    except (ValueError, OSError) as e:
        print(f"growsplat import: {e}", file=sys.stderr)
        return 1
    print("\n".join(lines))
    return 0


@dataclass(frozen=True, eq=False)
class SourceView:
    """One image of a source day: ``key`` names its camera across days; absolute file paths."""

    key: str
    image: Path
    mask: Path
    camera: ImportedCamera


@dataclass(frozen=True, eq=False)
class SourceDay:
    """One capture day read from SRC ("nerfstudio" or "colmap" ``kind``): its views, and its points
    as a PLY to copy (``points_file``) or a cloud to write (``points``)."""

    date: str
    source: Path
    kind: str
    views: tuple[SourceView, ...]
    points_file: Path | None = None
    points: Cloud | None = None


def import_plant(
    sources: list[Path], out: Path, dates: list[str], fmt: str, overwrite: bool, sensor_width_m: float
) -> list[str]:
    """Write the plant folder ``out`` from one source folder per capture day; returns report lines.

    ``dates`` empty: each day's date comes from its folder's name. Raises ImportFailed (or another
    ValueError naming the file) before anything is kept in ``out``.
    """
    from growsplat.data import is_date

    out = Path(out)
    if dates and len(dates) != len(sources):
        raise ImportFailed(f"{len(sources)} SRC folders but {len(dates)} --date values; give one date per SRC, "
                           "in order")  # fmt: skip
    for date in dates:
        if not is_date(date):
            raise ImportFailed(f"--date {date}: not a calendar date written YYYY-MM-DD")
    if not sensor_width_m > 0:
        raise ImportFailed("--sensor-width-mm must be positive")
    days = [_read_day(Path(src), dates[i] if dates else None, fmt, sensor_width_m) for i, src in enumerate(sources)]
    seen: dict[str, Path] = {}
    for day in days:
        if day.date in seen:
            raise ImportFailed(f"{day.source}: date {day.date} is also that of {seen[day.date]}; one SRC per capture "
                               "day (set the dates with --date)")  # fmt: skip
        seen[day.date] = day.source
    days.sort(key=lambda d: d.date)
    names = _camera_names(days)
    _check_rig(days, names)
    _check_output(out, [d.date for d in days], overwrite)
    _write_plant(days, names, out)
    return [_day_report(day) for day in days] + [
        f"{out}: {len(names)} cameras, {len(days)} days ({days[0].date} .. {days[-1].date}); "
        f"check it with `growsplat validate {out}`"
    ]


# -------------------------------------------------------------------------------------- reading
def _read_day(src: Path, date: str | None, fmt: str, sensor_width_m: float) -> SourceDay:
    from growsplat.io.colmap import find_model

    if not src.is_dir():
        raise ImportFailed(f"{src}: folder not found; each SRC is one capture day's folder")
    if fmt == "auto":
        if (src / "transforms.json").is_file():
            fmt = "nerfstudio"
        elif find_model(src) is not None:
            fmt = "colmap"
        else:
            raise ImportFailed(f"{src}: neither a nerfstudio folder (transforms.json) nor a COLMAP model "
                               "(cameras and images .bin/.txt in it, in sparse/0 or in sparse)")  # fmt: skip
    reader = _read_nerfstudio if fmt == "nerfstudio" else _read_colmap
    return reader(src, date, sensor_width_m)


def _date_of(src: Path, root: Path, date: str | None) -> str:
    """The --date given, else the one YYYY-MM-DD in the SRC folder's name (or, for a model folder
    such as day/sparse/0, in the name of the day folder that holds its images)."""
    from growsplat.data import is_date

    if date is not None:
        return date
    for folder in dict.fromkeys((src.resolve(), root.resolve())):
        found = sorted({d for d in DATE_IN_NAME.findall(folder.name) if is_date(d)})
        if len(found) > 1:
            raise ImportFailed(f"{src}: folder name {folder.name!r} holds several dates ({', '.join(found)}); "
                               "give the capture date with --date")  # fmt: skip
        if found:
            return found[0]
    raise ImportFailed(f"{src}: no capture date (YYYY-MM-DD) in the folder name; give it with --date YYYY-MM-DD "
                       "(one per SRC) or rename the folder")  # fmt: skip


def _keys(stems: list[str], paths: list[str]) -> list[str]:
    """Camera keys of a day's images: the file stems, or, where two images share a stem (images in
    sub-folders), the relative paths without suffix."""
    return stems if len(set(stems)) == len(stems) else [str(Path(p).with_suffix("")) for p in paths]


def _find_mask(images_root: Path, relative: Path) -> Path | None:
    """The mask of image ``images_root/relative`` in the masks/ folder beside images_root: the same
    name, the same stem as .png, or the name + .png (COLMAP's convention)."""
    masks = images_root.parent / "masks"
    for candidate in (relative, relative.with_suffix(".png"), relative.with_name(relative.name + ".png")):
        if (masks / candidate).is_file():
            return masks / candidate
    return None


def _imported(
    key: str,
    pinhole: PinholeCamera,
    distortion: dict[str, float],
    halcon: DivisionCamera | None,
    sensor_width_m: float,
    where: str,
) -> ImportedCamera:
    """:func:`growsplat.io.nerfstudio.import_camera`, its errors prefixed with ``where``."""
    from growsplat.io.nerfstudio import import_camera

    try:
        return import_camera(key, pinhole, distortion, halcon, sensor_width_m)
    except ValueError as e:
        raise ImportFailed(f"{where}: {e}") from e


def _read_nerfstudio(src: Path, date: str | None, sensor_width_m: float) -> SourceDay:
    from growsplat.io.cloud_io import read_cloud
    from growsplat.io.nerfstudio import PERSPECTIVE_MODELS, read_transforms

    path = src / "transforms.json"
    if not path.is_file():
        raise ImportFailed(f"{path}: not found; a nerfstudio day folder holds transforms.json (a COLMAP model: "
                           "--format colmap)")  # fmt: skip
    frames, ply = read_transforms(path)
    if not frames:
        raise ImportFailed(f"{path}: has no frames")
    date = _date_of(src, src, date)
    stems = [f.halcon.name if f.halcon else f.image_path.stem for f in frames]
    keys = _keys(stems, [os.path.relpath(f.image_path, src) for f in frames])
    views = []
    for i, (frame, key) in enumerate(zip(frames, keys)):
        where = f"{path} frame #{i}"
        if frame.camera_model not in PERSPECTIVE_MODELS:
            raise ImportFailed(f"{where}: camera_model {frame.camera_model} is not imported (supported: "
                               f"{', '.join(PERSPECTIVE_MODELS)}); undistort the images to a pinhole camera "
                               "first")  # fmt: skip
        if not frame.image_path.is_file():
            raise ImportFailed(f"{where}: image {frame.image_path} not found; fix the frame's file_path or add "
                               "the file")  # fmt: skip
        mask = _find_mask(frame.image_path.parent, Path(frame.image_path.name))
        if mask is None and frame.mask_path is not None:
            if not frame.mask_path.is_file():
                raise ImportFailed(f"{where}: mask {frame.mask_path} not found; fix the frame's mask_path or add "
                                   "the file")  # fmt: skip
            mask = frame.mask_path
        if mask is None:
            raise ImportFailed(f"{where}: no plant mask for {frame.image_path.name}; put masks/"
                               f"{frame.image_path.stem}.png beside the images folder or set the frame's "
                               "mask_path")  # fmt: skip
        camera = _imported(key, frame.camera, frame.distortion, frame.halcon, sensor_width_m, where)
        views.append(SourceView(key, frame.image_path, mask, camera))
    if ply is not None:
        if ply.suffix.lower() != ".ply":
            raise ImportFailed(f"{path}: ply_file_path {ply.name} is not a .ply file; convert the points to PLY")
        if len(read_cloud(ply)) == 0:
            raise ImportFailed(f"{ply}: the point cloud (ply_file_path of {path}) holds no points; fix it or drop "
                               "ply_file_path")  # fmt: skip
    return SourceDay(date, src, "nerfstudio", tuple(views), points_file=ply)


def _read_colmap(src: Path, date: str | None, sensor_width_m: float) -> SourceDay:
    from growsplat.camera import CameraError, PinholeCamera
    from growsplat.io.colmap import find_model, opencv_intrinsics, read_model

    model_dir = find_model(src)
    if model_dir is None:
        raise ImportFailed(f"{src}: no COLMAP model (cameras and images .bin/.txt in it, in sparse/0 or in sparse)")
    model = read_model(model_dir)
    images_root = next((d / "images" for d in (model_dir, model_dir.parent, model_dir.parent.parent)
                        if (d / "images").is_dir()), None)  # fmt: skip
    if images_root is None:
        raise ImportFailed(f"{model_dir}: no images/ folder beside the COLMAP model; put the images in "
                           f"{model_dir.parent / 'images'} (named as in the model)")  # fmt: skip
    if not model.images:
        raise ImportFailed(f"{model_dir}: the COLMAP model has no registered images")
    date = _date_of(src, images_root.parent, date)
    keys = _keys([Path(im.name).stem for im in model.images], [im.name for im in model.images])
    views = []
    for image, key in zip(model.images, keys):
        where = f"{model_dir} image {image.image_id} ({image.name})"
        if image.camera_id not in model.cameras:
            raise ImportFailed(f"{where}: camera {image.camera_id} is not in the model's cameras file")
        cam = model.cameras[image.camera_id]
        fx, fy, cx, cy, distortion = opencv_intrinsics(cam, where)
        try:
            pinhole = PinholeCamera(cam.width, cam.height, fx, fy, cx, cy, image.T_cam_world)
        except CameraError as e:
            raise ImportFailed(f"{where}: {e}") from e
        path = images_root / image.name
        if not path.is_file():
            raise ImportFailed(f"{where}: image {path} not found; put it there or fix the name in the model")
        mask = _find_mask(images_root, Path(image.name))
        if mask is None:
            raise ImportFailed(f"{where}: no plant mask for {image.name}; put masks/"
                               f"{Path(image.name).with_suffix('.png')} in {images_root.parent}")  # fmt: skip
        views.append(SourceView(key, path, mask, _imported(key, pinhole, distortion, None, sensor_width_m, where)))
    points = model.points if model.points is not None and len(model.points) else None
    return SourceDay(date, src, "colmap", tuple(views), points=points)


# ------------------------------------------------------------------------------------------ rig
def _camera_names(days: list[SourceDay]) -> dict[str, str]:
    """Rig camera name of each camera key: the keys themselves where every one is a valid name, else
    cam_00, cam_01, ... in key order. Every day must hold exactly the first day's cameras."""
    for day in days:
        keys = [v.key for v in day.views]
        doubled = sorted({k for k in keys if keys.count(k) > 1})
        if doubled:
            raise ImportFailed(f"{day.source}: several images of camera {doubled[0]}; a capture day holds one image "
                               "per rig camera")  # fmt: skip
    first = sorted(v.key for v in days[0].views)
    if all(VALID_NAME.match(k) for k in first):
        names = {k: k for k in first}
    else:
        width = max(2, len(str(len(first) - 1)))
        names = {k: f"cam_{i:0{width}d}" for i, k in enumerate(first)}
    for day in days[1:]:
        keys = {v.key for v in day.views}
        if keys - set(names):
            raise ImportFailed(f"{day.source}: camera {sorted(keys - set(names))[0]} of day {day.date} is not in the "
                               f"first day ({days[0].date}, {days[0].source}); growsplat needs one calibrated rig "
                               "for a plant, the same cameras (and image names) every day")  # fmt: skip
        if set(names) - keys:
            raise ImportFailed(f"{day.source}: day {day.date} has no image of camera {sorted(set(names) - keys)[0]} "
                               f"(the first day, {days[0].date}, has); every day needs one image per rig "
                               "camera")  # fmt: skip
    return names


def _camera_change_px(a: ImportedCamera, b: ImportedCamera, depth: float) -> float:
    """Largest pixel distance between the source-image projections of two cameras, over a 7 x 7
    grid of ``a``'s pixels placed at 0.5, 1 and 2 x ``depth`` [m, model units] along ``a``'s rays;
    inf for different image sizes or distortion handling."""
    from growsplat.geometry import invert_transform, transform_points

    ca, cb = a.camera, b.camera
    if (ca.width, ca.height) != (cb.width, cb.height) or (a.undistort is None) != (b.undistort is None):
        return float("inf")
    xs, ys = np.meshgrid(np.linspace(-0.5, ca.width - 0.5, 7), np.linspace(-0.5, ca.height - 0.5, 7))
    rays = ca.pixel_rays(np.stack([xs.ravel(), ys.ravel()], axis=1))
    in_camera = np.concatenate([rays * s * depth for s in (0.5, 1.0, 2.0)])
    points = transform_points(invert_transform(ca.T_cam_world), in_camera)
    error = np.linalg.norm(a.source_pixels(points) - b.source_pixels(points), axis=1).max()
    return float(error) if np.isfinite(error) else float("inf")


def _check_rig(days: list[SourceDay], names: dict[str, str]) -> None:
    first = {v.key: v.camera for v in days[0].views}
    centres = np.stack([c.camera.pinhole().centre_world for c in first.values()])
    middle = centres.mean(axis=0)
    for day in days[1:]:
        for view in day.views:
            a = first[view.key]
            # The plant stands at the middle of the rig: test there, in the model's own units.
            depth = float(np.linalg.norm(a.camera.pinhole().centre_world - middle)) or 1.0
            change = _camera_change_px(a, view.camera, depth)
            if change > MAX_RIG_CHANGE_PX:
                what = (f"by {change:.2f} px on a test grid (limit {MAX_RIG_CHANGE_PX} px)" if np.isfinite(change) else
                        "in image size or distortion model")  # fmt: skip
                raise ImportFailed(f"{day.source}: camera {names[view.key]} of day {day.date} differs from the first "
                                   f"day's ({days[0].date}) {what}; growsplat needs one calibrated rig for a plant: "
                                   "give every day the same camera poses and intrinsics")  # fmt: skip


# ------------------------------------------------------------------------------------------ writing
def _check_output(out: Path, dates: list[str], overwrite: bool) -> None:
    from growsplat.data import is_date

    if out.exists() and not out.is_dir():
        raise ImportFailed(f"{out}: exists and is not a folder; choose a new PLANT_DIR")
    if not out.exists() or not any(out.iterdir()):
        return
    if not overwrite:
        raise ImportFailed(f"{out}: output folder is not empty; choose a new folder or overwrite it (--overwrite)")
    stale = sorted(p.name for p in out.iterdir() if p.is_dir() and is_date(p.name) and p.name not in dates)
    if stale:
        raise ImportFailed(f"{out}: holds capture days this import would not write ({', '.join(stale)}); they would "
                           "mix with the imported plant, so use a new folder or delete them")  # fmt: skip


def _write_view(day: SourceDay, view: SourceView, name: str, folder: Path) -> None:
    from growsplat.io.atomic import write_bytes
    from growsplat.io.images import read_image, read_mask, write_image, write_mask

    image, mask = read_image(view.image), read_mask(view.mask)
    cam = view.camera.camera
    if image.shape[:2] != (cam.height, cam.width):
        raise ImportFailed(f"{view.image}: image is {image.shape[1]}x{image.shape[0]} px but its camera in "
                           f"{day.source} says {cam.width}x{cam.height}; fix the size there or use the images it "
                           "was calibrated on")  # fmt: skip
    if mask.shape != image.shape[:2]:
        raise ImportFailed(f"{view.mask}: mask is {mask.shape[1]}x{mask.shape[0]} px, its image {view.image.name} "
                           f"{image.shape[1]}x{image.shape[0]}; masks must have their image's size")  # fmt: skip
    mask = view.camera.image(mask.astype(np.uint8), nearest=True) > 0
    if not mask.any():
        raise ImportFailed(f"{view.mask}: mask is empty (no plant pixel); fix the segmentation or leave the image out")
    if view.camera.undistort is None and view.image.suffix.lower() == ".png":
        write_bytes(folder / "images" / f"{name}.png", view.image.read_bytes())  # the very file: no re-encoding
    else:
        write_image(folder / "images" / f"{name}.png", view.camera.image(image))
    write_mask(folder / "masks" / f"{name}.png", mask)


def _write_plant(days: list[SourceDay], names: dict[str, str], out: Path) -> None:
    """Write calibration and days into a hidden sibling of ``out``, then move them into ``out``."""
    from growsplat.io.atomic import write_bytes
    from growsplat.io.cloud_io import write_cloud_ply
    from growsplat.io.halcon import write_halcon_rig
    from growsplat.rig import Rig

    cameras = [dataclasses.replace(v.camera.camera, name=names[v.key]) for v in days[0].views]
    rig = Rig(tuple(sorted(cameras, key=lambda c: c.name)))
    out = out.absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.import-tmp-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    try:
        write_halcon_rig(rig, staging / "calibration")
        for day in days:
            folder = staging / day.date
            for view in day.views:
                _write_view(day, view, names[view.key], folder)
            if day.points_file is not None:
                write_bytes(folder / "points.ply", day.points_file.read_bytes())
            elif day.points is not None:
                write_cloud_ply(folder / "points.ply", day.points)
        _move_into(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _move_into(staging: Path, out: Path) -> None:
    """Rename ``staging`` onto ``out`` (absent or empty), or swap each of its entries into ``out``."""
    if not out.exists() or not any(out.iterdir()):
        os.replace(staging, out)  # rename(2) replaces an empty folder
        return
    for entry in sorted(staging.iterdir()):
        target = out / entry.name
        old = out / f".{entry.name}.import-old-{os.getpid()}"
        if target.exists():
            os.replace(target, old)
        os.replace(entry, target)
        shutil.rmtree(old, ignore_errors=True)


def _day_report(day: SourceDay) -> str:
    by_how: dict[str, list] = {}
    for view in day.views:
        by_how.setdefault(view.camera.how, []).append(view.camera)
    parts = []
    for how, cams in by_how.items():
        if how == "seed kappa":
            errors = [c.mapping_error_px for c in cams]
            sensor_mm = cams[0].camera.sx_m * cams[0].camera.width * 1e3
            parts.append(f"{len(cams)} from the seed paper's OPENCV mapping (kappa = -K1 sqrt(w^2+h^2), Sx = "
                         f"{sensor_mm:g} mm / W): an approximation, off the file's OPENCV cameras by "
                         f"{min(errors):.3g} .. {max(errors):.3g} px at the image corners")  # fmt: skip
        else:
            parts.append({"growsplat_camera": f"{len(cams)} exact (growsplat_camera)",
                          "pinhole": f"{len(cams)} pinhole",
                          "undistorted": f"{len(cams)} undistorted from OPENCV distortion to pinhole (images "
                                         "resampled)"}[how])  # fmt: skip
    points = " + points.ply" if day.points_file is not None or day.points is not None else ""
    return f"{day.date}: {len(day.views)} cameras{points} from {day.source} ({day.kind}): {'; '.join(parts)}"
