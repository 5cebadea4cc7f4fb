"""Plant datasets on disk: loading and up-front validation.

Layout of a plant folder (see docs/dataset.md)::

    PLANT/
      calibration/            HALCON files: <cam>_campar.dat + <cam>_pose.dat per camera
      (or rig.json / rig.yaml instead of calibration/)
      2026-03-01/             one folder per capture day, ISO date
        images/cam_00.png     one RGB image per rig camera, named after the camera
        masks/cam_00.png      plant mask per image (non-zero = plant), same size
        points.ply            optional: the rig's initial point cloud (rig frame, metres)
      2026-03-03/ ...

``load_plant`` checks everything before any work starts and raises one ``DatasetError`` listing
every problem, each naming its file; nothing is written. With ``strict=False`` (what ``run`` and
``batch`` use) one bad view does not sink the plant: a view whose image or mask is missing,
unreadable, of the wrong size, empty or far darker than the day's others is left out
(``Day.skipped`` says why), and a day whose folder cannot be used at all keeps its ``problem`` and
fails alone.
"""

from __future__ import annotations

import datetime
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from growsplat.camera import PinholeCamera
from growsplat.io.halcon import CalibrationError
from growsplat.io.images import ImageError, read_image, read_mask
from growsplat.io.rig_files import read_rig
from growsplat.rig import Rig

DAY_NAME = re.compile(r"^\d{4}-\d{2}-\d{2}$")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
RIG_FILES = ("calibration", "rig.json", "rig.yaml", "rig.yml")
# A view whose plant is darker than this fraction of the day's median view (mean grey level inside
# the mask) had an exposure failure: the per-image lighting factor corrects the few-tens-of-percent
# differences between cameras, not a near-black frame.
DARK_FRACTION = 0.25


class DatasetError(ValueError):
    """The dataset cannot be used as it is; ``problems`` lists each issue with its file."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("dataset problems:\n  - " + "\n  - ".join(self.problems))


@dataclass(frozen=True)
class Day:
    """One capture day: file paths in rig camera order (validated by load_day)."""

    date: str
    folder: Path
    image_paths: tuple[Path | None, ...]
    mask_paths: tuple[Path | None, ...]
    points_path: Path | None
    skipped: tuple[tuple[str, str], ...] = ()  # (camera, why) of the views left out
    problem: str = ""  # not empty: the day cannot be used at all (why, naming the file)

    def skipped_cameras(self) -> set[str]:
        return {camera for camera, _ in self.skipped}


@dataclass(frozen=True)
class Plant:
    """A plant folder: its rig and its capture days in date order."""

    folder: Path
    rig: Rig
    days: tuple[Day, ...]


@dataclass(frozen=True, eq=False)
class View:
    """One training/evaluation image: undistorted RGB (H, W, 3) float32 in 0..1, mask (H, W) bool."""

    name: str
    image: np.ndarray
    mask: np.ndarray | None
    camera: PinholeCamera


def is_date(name: str) -> bool:
    """Whether ``name`` is a calendar date written YYYY-MM-DD."""
    try:
        return bool(DAY_NAME.match(name)) and datetime.date.fromisoformat(name).isoformat() == name
    except ValueError:
        return False


def masked_pixels(views: list[View]) -> int:
    """The plant (mask) pixels of the views; every pixel of a view without a mask."""
    return sum(v.image.shape[0] * v.image.shape[1] if v.mask is None else int(v.mask.sum()) for v in views)


def find_rig_path(folder: Path) -> Path:
    """The calibration inside a plant folder: ``calibration/`` or ``rig.json``/``rig.yaml``."""
    for name in RIG_FILES:
        if (Path(folder) / name).exists():
            return Path(folder) / name
    raise DatasetError([f"{folder}: no rig calibration (expected one of {', '.join(RIG_FILES)})"])


def _find_image(folder: Path, name: str) -> Path | None:
    for suffix in IMAGE_SUFFIXES:
        if (folder / f"{name}{suffix}").is_file():
            return folder / f"{name}{suffix}"
    return None


def _check_points(path: Path, problems: list[str]) -> None:
    from plyfile import PlyData

    try:
        vertex = PlyData.read(str(path))["vertex"]
        xyz = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    except Exception as e:  # noqa: BLE001 - report any parse failure with its file
        problems.append(f"{path}: cannot read the initial point cloud ({e}); fix or delete the file")
        return
    if len(xyz) == 0:
        problems.append(f"{path}: initial point cloud is empty; delete the file to initialise from the masks")
    elif not np.all(np.isfinite(xyz)):
        problems.append(f"{path}: initial point cloud holds NaN/inf coordinates")


def _day_problems(folder: Path, rig: Rig) -> tuple[list[str], list[tuple[str, str]], Day | None]:
    """(problems of the whole day, (camera, problem) of single views, the day or None)."""
    images_dir, masks_dir = folder / "images", folder / "masks"
    missing_dirs = [f"{d}: folder missing (each day needs images/ and masks/)" for d in (images_dir, masks_dir)
                    if not d.is_dir()]  # fmt: skip
    if missing_dirs:
        return missing_dirs, [], None
    problems: list[str] = []
    views: list[tuple[str, str]] = []
    for name in sorted({p.stem for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES} - set(rig.names)):
        views.append((name, f"{_find_image(images_dir, name)}: image of a camera not in the rig ({name})"))
    image_paths, mask_paths, brightness = [], [], {}
    for cam in rig.cameras:
        image_path, mask_path = _find_image(images_dir, cam.name), _find_image(masks_dir, cam.name)
        image_paths.append(image_path)
        mask_paths.append(mask_path)
        if image_path is None:
            views.append((cam.name, f"{images_dir / (cam.name + '.png')}: image missing for camera {cam.name}"))
            continue
        if mask_path is None:
            views.append((cam.name, f"{masks_dir / (cam.name + '.png')}: mask missing for image {image_path.name}"))
            continue
        try:
            image, mask = read_image(image_path), read_mask(mask_path)
        except ImageError as e:
            views.append((cam.name, str(e)))
            continue
        if image.shape[:2] != (cam.height, cam.width):
            views.append((cam.name, f"{image_path}: image is {image.shape[1]}x{image.shape[0]} px but the calibration "
                                    f"of {cam.name} says {cam.width}x{cam.height}"))  # fmt: skip
        elif mask.shape != image.shape[:2]:
            views.append((cam.name, f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]} px, its image is "
                                    f"{image.shape[1]}x{image.shape[0]}"))  # fmt: skip
        elif not mask.any():
            views.append((cam.name, f"{mask_path}: mask is empty (no plant pixel); fix the segmentation or remove "
                                    "the image"))  # fmt: skip
        else:
            brightness[cam.name] = (image_path, float(image[mask].mean()))
    if len(brightness) >= 3:
        median = float(np.median([b for _, b in brightness.values()]))
        for name, (path, b) in brightness.items():
            if b < DARK_FRACTION * median:
                views.append((name, f"{path}: the plant is far darker than in the day's other images (mean grey "
                                    f"{b:.0f} against a median of {median:.0f}); an exposure failure"))  # fmt: skip
    points_path = folder / "points.ply"
    if points_path.exists():
        _check_points(points_path, problems)
    day = Day(folder.name, folder, tuple(image_paths), tuple(mask_paths), points_path if points_path.exists() else None,
              tuple(views))  # fmt: skip
    return problems, views, day


def load_day(folder: Path, rig: Rig) -> Day:
    """A validated capture day; DatasetError lists every problem."""
    problems, views, day = _day_problems(Path(folder), rig)
    if problems or views:
        raise DatasetError(problems + [p for _, p in views])
    return day


def load_plant(folder: Path, rig_path: Path | None = None, strict: bool = True) -> Plant:
    """A validated plant folder (rig + every ISO-dated day folder); DatasetError lists every problem.

    ``strict`` False: only what stops the whole plant raises (no folder, no calibration, no day);
    a bad view is left out of its day (``Day.skipped``) and a day that cannot be read keeps its
    ``problem`` (see the module doc).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError([f"{folder}: plant folder not found"])
    try:
        rig = read_rig(rig_path or find_rig_path(folder))
    except CalibrationError as e:
        raise DatasetError([str(e)]) from e
    day_folders = sorted(p for p in folder.iterdir() if p.is_dir() and DAY_NAME.match(p.name))
    if not day_folders:
        raise DatasetError([f"{folder}: no capture-day folders (named YYYY-MM-DD)"])
    # Dates order the days and space the growth in time: a folder named like a date that is none
    # (a typo such as 2024-13-45) is refused, in every mode, rather than guessed at.
    not_dates = [f"{p}: {p.name!r} is not a calendar date; rename the day folder to its capture date (YYYY-MM-DD)"
                 for p in day_folders if not is_date(p.name)]  # fmt: skip
    if not_dates:
        raise DatasetError(not_dates)
    problems, days = [], []
    for day_folder in day_folders:
        day_problems, views, day = _day_problems(day_folder, rig)
        problems += day_problems + [p for _, p in views]
        if day is None or day_problems:
            none = tuple(None for _ in rig.cameras)
            day = Day(day_folder.name, day_folder, none, none, None, (), "; ".join(day_problems))
        days.append(day)
    if problems and strict:
        raise DatasetError(problems)
    return Plant(folder, rig, tuple(days))


def crop_to_mask(view: View, margin: float, min_size_px: int = 32) -> View:
    """The view cut down to its mask's bounding box grown by ``margin`` x its size on each side, and
    to at least ``min_size_px`` a side where the image has it.

    Pixels far from the plant carry no signal for training, so cropping keeps the detail and saves
    rendering; the camera's principal point moves with the window. The minimum keeps a stem seen
    from far (a box a few pixels wide) larger than the SSIM window.
    """
    rows, cols = np.flatnonzero(view.mask.any(axis=1)), np.flatnonzero(view.mask.any(axis=0))
    h, w = view.mask.shape
    y0, y1 = _window(rows[0], rows[-1] + 1, margin, min_size_px, h)
    x0, x1 = _window(cols[0], cols[-1] + 1, margin, min_size_px, w)
    return View(view.name, view.image[y0:y1, x0:x1], view.mask[y0:y1, x0:x1], view.camera.cropped(x0, y0, x1 - x0, y1 - y0))


def _window(lo: int, hi: int, margin: float, min_size: int, size: int) -> tuple[int, int]:
    """[lo, hi) grown by ``margin`` x its length on each side, then to ``min_size`` (centred, kept
    inside [0, size))."""
    pad = int(np.ceil(margin * (hi - lo)))
    lo, hi = max(lo - pad, 0), min(hi + pad, size)
    target = min(min_size, size)
    if hi - lo < target:
        lo = min(max(lo - (target - (hi - lo)) // 2, 0), size - target)
        hi = lo + target
    return int(lo), int(hi)


def day_views(day: Day, rig: Rig, scale: float = 1.0, cameras: list[str] | None = None) -> list[View]:
    """Exactly undistorted images and masks of a day with their pinhole cameras, optionally resized;
    the day's skipped views left out.

    ``scale`` < 1 downsizes (area averaging for images, nearest for masks) and scales the cameras to
    match; ``cameras`` restricts to the named cameras.
    """
    views, skipped = [], day.skipped_cameras()
    for cam, image_path, mask_path in zip(rig.cameras, day.image_paths, day.mask_paths):
        if cameras is not None and cam.name not in cameras or cam.name in skipped:
            continue
        image = cam.undistort_image(read_image(image_path))
        mask = cam.undistort_image(read_mask(mask_path).astype(np.uint8), nearest=True)
        pinhole = cam.pinhole()
        if scale != 1.0:
            pinhole = pinhole.scaled(scale)
            size = (pinhole.width, pinhole.height)
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
        views.append(View(cam.name, image.astype(np.float32) / 255.0, mask > 0, pinhole))
    return views
