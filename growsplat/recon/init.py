"""Initial Gaussians of a day: from the rig's point cloud, else from the masks' visual hull.

- With ``points.ply`` the Gaussians start on its points.
- Without it, points are drawn uniformly inside the visual hull of the masks: a point belongs to
  the hull when every view that sees it (in front of the camera, inside the image) has it inside
  its mask, and at least two views see it.
- Colours come from the images: the median over the views whose mask holds the point's projection.
- As in 3DGS / gsplat: scale = init_scale x mean distance to the 3 nearest neighbours (isotropic),
  opacity = init_opacity, random unnormalised quaternions, SH beyond DC zero.
"""

from __future__ import annotations

import numpy as np
import torch

from growsplat.camera import PinholeCamera
from growsplat.data import View, masked_pixels
from growsplat.recon.config import ReconConfig, with_cap
from growsplat.splats import Splats, rgb_to_sh_dc

_HULL_BATCH = 200_000
_HULL_MAX_BATCHES = 50
_KNN_BLOCK_ELEMENTS = 2**27


class InitError(ValueError):
    """No initial Gaussians can be made from the given views and points."""


def scene_centre(cameras: list[PinholeCamera]) -> np.ndarray:
    """Least-squares point closest to every camera's optical axis [m] (the point the rig looks at)."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for cam in cameras:
        d = cam.T_cam_world[2, :3]  # optical axis (camera z) in world coordinates
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.centre_world
    return np.linalg.lstsq(A, b, rcond=None)[0]


def scene_extent(cameras: list[PinholeCamera], margin: float) -> float:
    """margin x largest distance of a camera centre from the mean centre [m] (gsplat's scene scale)."""
    centres = np.stack([c.centre_world for c in cameras])
    return float(margin * np.linalg.norm(centres - centres.mean(axis=0), axis=1).max())


def estimate_background(views: list[View]) -> tuple[float, float, float]:
    """Per-channel median colour (0..1) of the pixels outside the masks; black when no view has a mask."""
    outside = [v.image[~v.mask] for v in views if v.mask is not None and not v.mask.all()]
    if not outside:
        return (0.0, 0.0, 0.0)
    return tuple(float(c) for c in np.median(np.concatenate(outside), axis=0))


def photo_backgrounds(views: list[View], band_px: int) -> list[np.ndarray | None]:
    """Per view, what its photo shows behind the plant: (H, W, 3) float32 in 0..1, None for a view
    without a mask. Outside the mask grown by ``band_px`` pixels (its edge may be off by that much)
    the photo itself; inside, the photo filled in from there by Telea's inpainting (OpenCV, radius
    ``band_px`` + 1), on 8-bit values."""
    import cv2

    out = []
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band_px + 1, 2 * band_px + 1))
    for view in views:
        if view.mask is None:
            out.append(None)
            continue
        hole = cv2.dilate(view.mask.astype(np.uint8), kernel)
        photo = np.clip(np.rint(view.image * 255.0), 0, 255).astype(np.uint8)
        filled = cv2.inpaint(np.ascontiguousarray(photo), hole, band_px + 1, cv2.INPAINT_TELEA)
        out.append(filled.astype(np.float32) / 255.0)
    return out


def view_backgrounds(views: list[View], colour: torch.Tensor, band_px: int | None) -> list[torch.Tensor]:
    """What each view's render is composited over: its photo's background behind the plant
    (:func:`photo_backgrounds`, ReconConfig.photo_background_band_px), or ``colour`` (3,) itself
    for a view without a mask or when ``band_px`` is None."""
    if band_px is None:
        return [colour] * len(views)
    fills = photo_backgrounds(views, band_px)
    return [colour if f is None else torch.from_numpy(f).to(colour.device) for f in fills]


def _pixel_index(view: View, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(seen (M,) bool, rows, cols) of the nearest pixel of each point's projection."""
    xy, z = view.camera.project(points)
    col, row = np.rint(xy[:, 0]), np.rint(xy[:, 1])
    seen = (z > 0) & (col >= 0) & (col < view.camera.width) & (row >= 0) & (row < view.camera.height)
    return seen, np.where(seen, row, 0).astype(np.int64), np.where(seen, col, 0).astype(np.int64)


def in_visual_hull(views: list[View], points: np.ndarray) -> np.ndarray:
    """(M,) bool: inside the mask of every view that sees the point, and seen by at least two views."""
    alive = np.arange(len(points))  # candidates not yet rejected: each view tests only these
    seen_count = np.zeros(len(points), dtype=np.int64)
    for view in views:
        seen, rows, cols = _pixel_index(view, points[alive])
        keep = ~seen | view.mask[rows, cols]
        seen_count[alive] += seen
        alive = alive[keep]
    inside = np.zeros(len(points), dtype=bool)
    inside[alive] = True
    return inside & (seen_count >= min(2, len(views)))


def _mask_ray_samples(view: View, count: int, depths_m: tuple[float, float], rng: np.random.Generator):
    """``count`` points on rays through random mask pixels of ``view``, at depths z in ``depths_m``."""
    cam = view.camera
    rows, cols = np.nonzero(view.mask)
    pick = rng.integers(len(rows), size=count)
    x = cols[pick] + rng.uniform(-0.5, 0.5, count)
    y = rows[pick] + rng.uniform(-0.5, 0.5, count)
    z = rng.uniform(depths_m[0], depths_m[1], count)
    p_cam = np.stack([(x - cam.cx) / cam.fx * z, (y - cam.cy) / cam.fy * z, z], axis=1)
    R, t = cam.T_cam_world[:3, :3], cam.T_cam_world[:3, 3]
    return (p_cam - t) @ R


def visual_hull_points(views: list[View], count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points (count, 3) [m] inside the masks' visual hull.

    Candidates lie on rays through random mask pixels of every view, first at depths within a
    camera's field-of-view half-width of the rig's centre, then (once some are found) within the
    depth range of the found ones plus a margin; those inside the hull (:func:`in_visual_hull`) are
    kept. Sampling along mask rays rather than in a box keeps the acceptance rate workable for thin
    plants.
    """
    missing = [v.name for v in views if v.mask is None or not v.mask.any()]
    if missing:
        raise InitError(f"visual-hull initialisation needs a non-empty mask for every view; not so for {', '.join(missing)}")
    cameras = [v.camera for v in views]
    centre = scene_centre(cameras)
    depth_ranges = []
    for c in cameras:
        z = c.to_camera(centre[None])[0, 2]
        half = np.linalg.norm(c.centre_world - centre) * np.hypot(c.width / c.fx, c.height / c.fy) / 2
        depth_ranges.append((max(z - half, 1e-3 * z), z + half))
    per_view = max(1, _HULL_BATCH // len(views))
    accepted: list[np.ndarray] = []
    total = 0
    for batch in range(_HULL_MAX_BATCHES):
        candidates = np.concatenate([_mask_ray_samples(v, per_view, d, rng) for v, d in zip(views, depth_ranges)])
        kept = candidates[in_visual_hull(views, candidates)]
        accepted.append(kept)
        total += len(kept)
        if total >= count:
            points = np.concatenate(accepted)
            return points[rng.permutation(len(points))[:count]]
        if batch == 0 and total >= 50:
            depth_ranges = []
            for c in cameras:
                z = c.to_camera(kept)[:, 2]
                margin = 0.1 * (z.max() - z.min()) + 1e-6
                depth_ranges.append((max(z.min() - margin, 1e-6), z.max() + margin))
    raise InitError(
        f"the masks' visual hull is empty or tiny: {total} of {count} points found in "
        f"{_HULL_MAX_BATCHES * per_view * len(views)} samples; check that the masks and the calibration agree"
    )


def colours_from_views(views: list[View], points: np.ndarray) -> np.ndarray:
    """(M, 3) colours in 0..1: per point the median over the views whose mask holds its projection.

    Views without a mask count wherever the point is in the image; points no view sees are grey.
    """
    samples = np.full((len(views), len(points), 3), np.nan, dtype=np.float32)
    for i, view in enumerate(views):
        seen, rows, cols = _pixel_index(view, points)
        if view.mask is not None:
            seen &= view.mask[rows, cols]
        samples[i, seen] = view.image[rows[seen], cols[seen]]
    counted = np.isfinite(samples[..., 0]).any(axis=0)
    colours = np.full((len(points), 3), 0.5, dtype=np.float32)
    colours[counted] = np.nanmedian(samples[:, counted], axis=0)
    return colours


def mean_neighbour_distance(points: torch.Tensor, k: int = 3) -> torch.Tensor:
    """(N,) mean Euclidean distance [m] of each point to its k nearest other points (exact, blocked)."""
    n = points.shape[0]
    if n < 2:
        return torch.ones(n, device=points.device, dtype=points.dtype)
    k = min(k, n - 1)
    block = max(1, _KNN_BLOCK_ELEMENTS // n)
    out = torch.empty(n, device=points.device, dtype=points.dtype)
    for start in range(0, n, block):
        d2 = torch.cdist(points[start : start + block], points).square()
        nearest = d2.topk(k + 1, dim=1, largest=False).values[:, 1:]
        out[start : start + block] = nearest.clamp_min(0).mean(dim=1).sqrt()
    return out


def splats_from_points(
    points: np.ndarray, colours: np.ndarray, config: ReconConfig, device: torch.device, generator: torch.Generator
) -> Splats:
    """Initial Gaussians on ``points`` (N, 3) [m] with ``colours`` (N, 3) 0..1 (see module doc)."""
    means = torch.as_tensor(np.asarray(points), dtype=torch.float32, device=device)
    n = means.shape[0]
    if n == 0:
        raise InitError("no initial points")
    distance = mean_neighbour_distance(means).clamp_min(1e-7)
    n_rest = (config.sh_degree + 1) ** 2 - 1
    return Splats(
        means=means,
        quats=torch.rand((n, 4), generator=generator).to(device),
        log_scales=torch.log(distance * config.init_scale)[:, None].repeat(1, 3),
        logit_opacities=torch.full((n,), float(np.log(config.init_opacity / (1 - config.init_opacity))), device=device),
        sh_dc=rgb_to_sh_dc(torch.as_tensor(np.asarray(colours), dtype=torch.float32, device=device)),
        sh_rest=torch.zeros((n, n_rest, 3), device=device),
    )


def initial_points(
    views: list[View], points: np.ndarray | None, colours: np.ndarray | None, config: ReconConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3), colours (N, 3)): the given points or the visual hull, at most cap_max of them.

    Missing colours are taken from the images (:func:`colours_from_views`); ``config.cap_max`` None
    is resolved from the views' mask pixels (recon.config.with_cap).
    """
    config = with_cap(config, masked_pixels(views))
    if points is None:
        points = visual_hull_points(views, min(config.init_hull_points, config.cap_max), rng)
        colours = None
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        raise InitError("the initial point cloud is empty")
    if len(points) > config.cap_max:
        keep = np.sort(rng.choice(len(points), config.cap_max, replace=False))
        points = points[keep]
        colours = None if colours is None else np.asarray(colours)[keep]
    if colours is None:
        colours = colours_from_views(views, points)
    return points, np.asarray(colours, dtype=np.float32)
