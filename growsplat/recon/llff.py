"""LLFF scenes (the NeRF forward-facing benchmark): ``poses_bounds.npy`` + images + COLMAP points.

``poses_bounds.npy`` holds per image 17 float64: a 3 x 5 matrix, row-major, whose first four
columns are the camera-to-world pose with the camera axes in LLFF order [down, right, backwards]
and whose last column is [H, W, focal] at the full resolution, then near and far bounds. The
OpenCV camera-to-world is therefore [col1, col0, -col2 | col3]. The downsampled images
(``images_8``: factor 8) keep the focal length in proportion and have the principal point at the
image centre (x = (W - 1) / 2 in the pixel-centre convention of growsplat.camera).

The standard protocol holds out every 8th image (indices 0, 8, 16, ...) for testing.

COLMAP's units are arbitrary, while the MCMC noise and scale regulariser are not scale invariant;
like gsplat's COLMAP parser, ``load_llff`` therefore normalises the scene by a similarity: the
median SfM point moves to the origin and the median camera distance from it becomes 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from growsplat.camera import PinholeCamera
from growsplat.cloud import Cloud
from growsplat.data import View
from growsplat.geometry import invert_transform
from growsplat.io.colmap import read_points3d_bin
from growsplat.io.images import read_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".JPG", ".PNG")


class LLFFError(ValueError):
    """An LLFF folder cannot be read as expected; the message names the file."""


@dataclass(frozen=True)
class LLFFScene:
    """Training and test views (every ``holdout_every``-th image is a test view) and the SfM points."""

    train: list[View]
    test: list[View]
    points: Cloud


def read_poses_bounds(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(camera-to-world 4x4 in OpenCV axes (N, 4, 4), [H, W, focal] at full resolution (N, 3), bounds (N, 2))."""
    path = Path(path)
    try:
        data = np.load(path)
    except (OSError, ValueError) as e:
        raise LLFFError(f"{path}: cannot read poses ({e})") from e
    if data.ndim != 2 or data.shape[1] != 17:
        raise LLFFError(f"{path}: expected an (N, 17) array, got {data.shape}")
    m = data[:, :15].reshape(-1, 3, 5)
    c2w = np.tile(np.eye(4), (len(data), 1, 1))
    c2w[:, :3, 0] = m[:, :, 1]
    c2w[:, :3, 1] = m[:, :, 0]
    c2w[:, :3, 2] = -m[:, :, 2]
    c2w[:, :3, 3] = m[:, :, 3]
    return c2w, m[:, :, 4], data[:, 15:17]


def llff_cameras(
    folder: Path, image_dir: str = "images_8", similarity: tuple[np.ndarray, float] | None = None
) -> tuple[list[Path], list[PinholeCamera]]:
    """Image paths (sorted by name) and their pinhole cameras for one LLFF resolution folder.

    ``similarity`` (centre, scale) maps world points x to (x - centre) * scale.
    """
    folder = Path(folder)
    c2w, hwf, _ = read_poses_bounds(folder / "poses_bounds.npy")
    if similarity is not None:
        centre, scale = similarity
        c2w[:, :3, 3] = (c2w[:, :3, 3] - centre) * scale
    paths = sorted(p for p in (folder / image_dir).iterdir() if p.suffix in IMAGE_SUFFIXES)
    if len(paths) != len(c2w):
        raise LLFFError(f"{folder / image_dir}: {len(paths)} images for {len(c2w)} poses in poses_bounds.npy")
    cameras = []
    for path, pose, (h_full, w_full, focal_full) in zip(paths, c2w, hwf):
        h, w = read_image(path).shape[:2]
        if abs(w / w_full - h / h_full) > 0.01 * w / w_full:
            raise LLFFError(f"{path}: {w}x{h} px does not match the aspect of {w_full:.0f}x{h_full:.0f} in the poses")
        focal = focal_full * w / w_full
        cameras.append(PinholeCamera(w, h, focal, focal, (w - 1) / 2, (h - 1) / 2, invert_transform(pose), path.stem))
    return paths, cameras


def load_llff(folder: Path, image_dir: str = "images_8", holdout_every: int = 8, normalise: bool = True) -> LLFFScene:
    """Views (no masks) split train/test by the every-``holdout_every``-th protocol, and the SfM points.

    ``normalise``: apply the similarity of the module doc to cameras and points.
    """
    folder = Path(folder)
    points = read_points3d_bin(folder / "sparse" / "0" / "points3D.bin")
    similarity = None
    if normalise:
        c2w, _, _ = read_poses_bounds(folder / "poses_bounds.npy")
        centre = np.median(points.points, axis=0)
        similarity = (centre, 1.0 / float(np.median(np.linalg.norm(c2w[:, :3, 3] - centre, axis=1))))
        points = Cloud((points.points - centre) * similarity[1], points.colors)
    paths, cameras = llff_cameras(folder, image_dir, similarity)
    views = [View(c.name, read_image(p).astype(np.float32) / 255.0, None, c) for p, c in zip(paths, cameras)]
    test = [v for i, v in enumerate(views) if i % holdout_every == 0]
    train = [v for i, v in enumerate(views) if i % holdout_every != 0]
    return LLFFScene(train, test, points)
