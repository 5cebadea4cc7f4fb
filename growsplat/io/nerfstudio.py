"""nerfstudio ``transforms.json`` export and import.

nerfstudio wants camera-to-world matrices in OpenGL axes (x right, y up, z back) and pixel
coordinates whose origin is the top-left *corner* of the image, so cx, cy here are HALCON's Cx, Cy
+ 0.5 (see camera.py for our pixel convention). Two export modes:

- ``"kappa"`` (the seed paper's mapping): the original, distorted images with an OPENCV camera whose
  radial coefficients come from the single HALCON kappa: K1 = -kappa / sqrt(w^2 + h^2), K2 = K1^2,
  P1 = P2 = K3 = K4 = 0. It is an approximation; :func:`mapping_error_px` measures it.
- ``"series"``: the original images with the division model's own power series. Distorting is
  u~ = u (1 + k r^2 + 2 k^2 r^4 + 5 k^3 r^6 + 14 k^4 r^8 + ...) (Catalan numbers) with r in metres on
  the image plane, i.e. in normalised coordinates K1 = k f^2, K2 = 2 k^2 f^4, K3 = 5 k^3 f^6,
  K4 = 14 k^4 f^8 (nerfstudio's K3, K4 multiply r^6, r^8). Note that the seed mapping above has the
  opposite sign of K1 for the same kappa.
- ``"exact"``: exactly undistorted images and masks (written beside transforms.json) with pinhole
  intrinsics and zero distortion.

Every frame also carries ``growsplat_camera`` (the full HALCON camera, ignored by nerfstudio), so an
import gives back exactly the cameras that were exported.

Import (:func:`import_camera`, used for nerfstudio frames and COLMAP cameras alike; docs/import.md):
a frame's ``growsplat_camera`` is taken exactly (with kappa 0 where the frame's coefficients are all
0: an "exact" export's undistorted images); an OPENCV camera without distortion becomes a
division camera with kappa 0; one with the seed paper's coefficients (K1 != 0, K2 = K1^2, nothing
else) gets the kappa they came from, kappa = -K1 sqrt(w^2 + h^2), with the same mapping's corner error
reported; any other distortion is removed from the images by undistorting them onto the pinhole
camera of the same fx, fy, cx, cy (exact up to resampling), since no single kappa reproduces it.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from growsplat.camera import DivisionCamera, PinholeCamera
from growsplat.data import Day
from growsplat.geometry import opencv_w2c_to_opengl_c2w, opengl_c2w_to_opencv_w2c
from growsplat.io.atomic import write_json
from growsplat.io.images import read_image, read_mask, write_image, write_mask
from growsplat.io.rig_files import rig_from_dict, rig_to_dict
from growsplat.rig import Rig

MODES = ("kappa", "series", "exact")
DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
# nerfstudio's perspective camera models: all of them are OPENCV's radial-tangential model with some
# coefficients zero, so one reader serves them (fisheye and panoramic models are other projections).
PERSPECTIVE_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")
# A division camera needs a cell size, which OPENCV files do not hold: a 2/3" sensor (8.8 mm wide,
# the synthetic Maxi-Marvin rig's). Only the seed mapping's kappa depends on it (see import_camera).
DEFAULT_SENSOR_WIDTH_M = 8.8e-3


@dataclass(frozen=True, eq=False)
class Frame:
    """One imported frame: file paths (absolute), pinhole intrinsics + OPENCV distortion, HALCON camera."""

    image_path: Path
    mask_path: Path | None
    camera: PinholeCamera
    distortion: dict[str, float]
    halcon: DivisionCamera | None
    camera_model: str = "OPENCV"


def kappa_to_opencv(camera: DivisionCamera) -> dict[str, float]:
    """The seed paper's OPENCV coefficients for a division-model camera (see module doc)."""
    k1 = -camera.kappa_per_m2 / float(np.hypot(camera.width, camera.height))
    return {"k1": k1, "k2": k1 * k1, "k3": 0.0, "k4": 0.0, "p1": 0.0, "p2": 0.0}


def series_to_opencv(camera: DivisionCamera) -> dict[str, float]:
    """Radial coefficients of the division model's power series (see module doc)."""
    a = camera.kappa_per_m2 * camera.focus_m**2
    return {"k1": a, "k2": 2 * a**2, "k3": 5 * a**3, "k4": 14 * a**4, "p1": 0.0, "p2": 0.0}


def opencv_distort(x: np.ndarray, y: np.ndarray, d: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """nerfstudio's OPENCV distortion of normalised camera coordinates (x, y) = (X/Z, Y/Z).

    Radial 1 + k1 r^2 + k2 r^4 + k3 r^6 + k4 r^8, tangential p1, p2, as nerfstudio evaluates it.
    """
    r2 = x * x + y * y
    radial = 1.0 + d["k1"] * r2 + d["k2"] * r2**2 + d["k3"] * r2**3 + d["k4"] * r2**4
    xd = x * radial + 2.0 * d["p1"] * x * y + d["p2"] * (r2 + 2.0 * x * x)
    yd = y * radial + d["p1"] * (r2 + 2.0 * y * y) + 2.0 * d["p2"] * x * y
    return xd, yd


def mapping_error_px(camera: DivisionCamera, mode: str = "kappa") -> float:
    """Largest pixel error of an OPENCV mapping ("kappa" or "series") at the four image corners.

    Each corner pixel's exact ray (division model) is projected through the OPENCV camera of the
    mapping; the result's distance to the corner is the error in pixels.
    """
    w, h = camera.width, camera.height
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    rays = camera.pixel_rays(corners)
    xd, yd = opencv_distort(rays[:, 0] / rays[:, 2], rays[:, 1] / rays[:, 2], _DISTORTION[mode](camera))
    mapped = np.stack([camera.fx * xd + camera.cx_px, camera.fy * yd + camera.cy_px], axis=1)
    return float(np.max(np.linalg.norm(mapped - corners, axis=1)))


_DISTORTION = {"kappa": kappa_to_opencv, "series": series_to_opencv}


def _rel(path: Path, start: Path) -> str:
    return Path(os.path.relpath(path, start)).as_posix()


def export_transforms(day: Day, rig: Rig, out_dir: Path, mode: str = "exact") -> Path:
    """Write ``out_dir/transforms.json`` for one capture day; returns its path.

    In "exact" mode the undistorted images and masks are written to ``out_dir/images`` and
    ``out_dir/masks``; in "kappa" and "series" modes the frames point at the day's original files.
    """
    if mode not in MODES:
        raise ValueError(f"unknown export mode {mode!r}; choose one of {MODES}")
    out_dir = Path(out_dir)
    frames = []
    for cam, source_image, source_mask in zip(rig.cameras, day.image_paths, day.mask_paths):
        image_path, mask_path = source_image, source_mask
        if mode == "exact":
            image_path, mask_path = out_dir / "images" / f"{cam.name}.png", out_dir / "masks" / f"{cam.name}.png"
            write_image(image_path, cam.undistort_image(read_image(source_image)))
            write_mask(mask_path, cam.undistort_image(read_mask(source_mask).astype(np.uint8), nearest=True))
            distortion = dict.fromkeys(("k1", "k2", "k3", "k4", "p1", "p2"), 0.0)
        else:
            distortion = _DISTORTION[mode](cam)
        frames.append({
            "file_path": _rel(image_path, out_dir),
            "mask_path": _rel(mask_path, out_dir),
            "transform_matrix": opencv_w2c_to_opengl_c2w(cam.T_cam_world).tolist(),
            "fl_x": cam.fx, "fl_y": cam.fy, "cx": cam.cx_px + 0.5, "cy": cam.cy_px + 0.5,
            "w": cam.width, "h": cam.height, **distortion,
            "growsplat_camera": rig_to_dict(Rig((cam,)))["cameras"][0],
        })  # fmt: skip
    data = {"camera_model": "OPENCV", "growsplat_export_mode": mode, "frames": frames}
    if day.points_path is not None:
        data["ply_file_path"] = _rel(day.points_path, out_dir)
    path = out_dir / "transforms.json"
    write_json(path, data)
    return path


_FRAME_KEYS = ("file_path", "transform_matrix", "fl_x", "fl_y", "cx", "cy", "w", "h")


def read_transforms(path: Path) -> tuple[list[Frame], Path | None]:
    """Frames of a nerfstudio ``transforms.json`` (ours or any OPENCV/PINHOLE one) and its ply path."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        frames_in = data["frames"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a readable nerfstudio transforms.json ({e})") from e
    if not isinstance(frames_in, list) or not all(isinstance(f, dict) for f in frames_in):
        raise ValueError(f"{path}: 'frames' must be a list of objects")
    base = path.parent
    frames = []
    for i, f in enumerate(frames_in):
        get = lambda key: f.get(key, data.get(key))  # noqa: E731 - per-frame values override shared ones
        missing = [k for k in _FRAME_KEYS if get(k) is None]
        if missing:
            raise ValueError(f"{path}: frame #{i} lacks {', '.join(missing)}; a frame needs "
                             f"{', '.join(_FRAME_KEYS)} (the intrinsics per frame or at the top level)")  # fmt: skip
        try:
            T_cam_world = opengl_c2w_to_opencv_w2c(np.asarray(f["transform_matrix"], dtype=np.float64))
            camera = PinholeCamera(int(get("w")), int(get("h")), float(get("fl_x")), float(get("fl_y")),
                                   float(get("cx")) - 0.5, float(get("cy")) - 0.5, T_cam_world)  # fmt: skip
            distortion = {k: float(get(k) or 0.0) for k in DISTORTION_KEYS}
            image_path = base / f["file_path"]
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: frame #{i} has missing or bad camera fields ({e})") from e
        halcon = f.get("growsplat_camera")
        halcon = rig_from_dict({"cameras": [halcon]}, f"{path} frame #{i}").cameras[0] if halcon else None
        mask = f.get("mask_path")
        model = str(get("camera_model") or "OPENCV")  # nerfstudio's default
        frames.append(Frame(image_path, base / mask if mask else None, camera, distortion, halcon, model))
    ply = data.get("ply_file_path")
    return frames, (base / ply if ply else None)


# ---------------------------------------------------------------------------------------- import
def is_seed_mapping(distortion: dict[str, float]) -> bool:
    """Whether OPENCV coefficients have the seed paper's form: K1 != 0, K2 = K1^2 (to 1e-6), the rest 0."""
    k1 = distortion["k1"]
    return (k1 != 0.0 and abs(distortion["k2"] - k1 * k1) <= 1e-6 * k1 * k1
            and all(distortion[k] == 0.0 for k in ("k3", "k4", "p1", "p2")))  # fmt: skip


@dataclass(frozen=True, eq=False)
class ImportedCamera:
    """A camera of another tool as growsplat takes it (see the module doc).

    ``camera`` is the rig camera written to the calibration. ``undistort`` None: the source images
    are used as they are; otherwise the OPENCV coefficients (normalised coordinates) the source
    images are undistorted from onto ``camera``, which then has kappa 0. ``how`` names the rule:
    "growsplat_camera", "pinhole", "seed kappa" or "undistorted"; ``mapping_error_px`` is the seed
    mapping's corner error (:func:`mapping_error_px`), 0 for the other rules.
    """

    camera: DivisionCamera
    undistort: dict[str, float] | None
    how: str
    mapping_error_px: float = 0.0

    def source_pixels(self, points_world: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of world points [m] in the source image (before any undistortion)."""
        if self.undistort is None:
            return self.camera.project(points_world)[0]
        cam = self.camera
        p = cam.pinhole().to_camera(points_world)
        with np.errstate(divide="ignore", invalid="ignore"):
            xd, yd = opencv_distort(p[:, 0] / p[:, 2], p[:, 1] / p[:, 2], self.undistort)
        return np.stack([cam.fx * xd + cam.cx_px, cam.fy * yd + cam.cy_px], axis=1)

    def image(self, source: np.ndarray, nearest: bool = False) -> np.ndarray:
        """The source image (or mask, ``nearest``) as ``camera`` sees it: itself, or undistorted."""
        if self.undistort is None:
            return source
        import cv2

        map_x, map_y = _opencv_undistortion_maps(self.camera, self.undistort)
        interpolation = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(source, map_x, map_y, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _opencv_undistortion_maps(camera: DivisionCamera, d: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps (H, W) float32: for each pixel of the pinhole image, its source pixel.

    Beyond the radius where the radial polynomial r (1 + k1 r^2 + ... + k4 r^8) stops increasing the
    OPENCV model folds back onto pixels nearer the centre; those pixels get no source (-1: black).
    """
    ys, xs = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    x, y = (xs - camera.cx_px) / camera.fx, (ys - camera.cy_px) / camera.fy
    r = np.sqrt(x * x + y * y)
    radii = np.linspace(0.0, float(r.max()) * 1.01, 4096)
    r2 = radii**2
    slope = 1 + 3 * d["k1"] * r2 + 5 * d["k2"] * r2**2 + 7 * d["k3"] * r2**3 + 9 * d["k4"] * r2**4
    folds = np.flatnonzero(slope <= 0.0)
    xd, yd = opencv_distort(x, y, d)
    src_x, src_y = camera.fx * xd + camera.cx_px, camera.fy * yd + camera.cy_px
    if folds.size:
        outside = r >= radii[folds[0]]
        src_x, src_y = np.where(outside, -1.0, src_x), np.where(outside, -1.0, src_y)
    return src_x.astype(np.float32), src_y.astype(np.float32)


def import_camera(
    name: str,
    pinhole: PinholeCamera,
    distortion: dict[str, float],
    halcon: DivisionCamera | None = None,
    sensor_width_m: float = DEFAULT_SENSOR_WIDTH_M,
) -> ImportedCamera:
    """The rig camera of a source camera: pinhole intrinsics [px, pixel-centre convention], OPENCV
    ``distortion`` (normalised coordinates) and, when the file has it, the exact HALCON camera.

    ``halcon`` is taken as it is, or with kappa 0 where ``distortion`` is all 0 (the images of an
    "exact" export are undistorted). Without HALCON parameters the cell size is Sx =
    ``sensor_width_m`` / width, Focus = fx Sx and Sy = Focus / fy, which reproduce fx, fy exactly.
    Only the seed mapping's kappa depends on that choice: its K1 = -kappa / sqrt(w^2 + h^2) has no
    cell size in it, yet kappa acts on metres on the sensor (kappa Sx^2 per squared pixel). Raises
    CameraError (a ValueError) for unusable values.
    """
    if halcon is not None:
        if halcon.kappa_per_m2 != 0.0 and all(distortion[k] == 0.0 for k in DISTORTION_KEYS):
            # An "exact" export: the images are undistorted onto the camera's pinhole (kappa 0).
            halcon = dataclasses.replace(halcon, kappa_per_m2=0.0)
        return ImportedCamera(dataclasses.replace(halcon, name=name), None, "growsplat_camera")
    w, h = pinhole.width, pinhole.height
    sx = sensor_width_m / w
    focus = pinhole.fx * sx
    seed = is_seed_mapping(distortion)
    kappa = -distortion["k1"] * float(np.hypot(w, h)) if seed else 0.0
    sy = focus / pinhole.fy
    camera = DivisionCamera(name, w, h, focus, kappa, sx, sy, pinhole.cx, pinhole.cy, pinhole.T_cam_world)
    if seed:
        return ImportedCamera(camera, None, "seed kappa", mapping_error_px(camera, "kappa"))
    if all(distortion[k] == 0.0 for k in DISTORTION_KEYS):
        return ImportedCamera(camera, None, "pinhole")
    return ImportedCamera(camera, {k: float(distortion[k]) for k in DISTORTION_KEYS}, "undistorted")
