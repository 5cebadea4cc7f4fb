"""What a real rig gets wrong, added to a synthetic capture: a rig as hard as a real one (issue 16).

A plain synthetic capture is ideal: every camera is exposed alike, the images are noise-free, the
masks are the exact silhouettes, the images are rendered through the very calibration that is
written, and the plant stands still between days. A ``Realism`` preset (``REALISM``: none, real,
hard) spoils each of these, per camera and day, in the order a capture meets them:

1. the plant moves beyond its growth (leaf angles, sway): a change of the true plant, drawn in
   growsplat.synthetic.plant (``plant_motion``); a preset only sets its amplitudes (``with_motion``);
2. calibration drift: the rig that renders is the written one with each camera slightly turned and
   shifted, scaled to a drawn RMS reprojection difference on the plant's points [px];
3. (hard) a neighbouring plant's leaf intrudes from an image border, behind the plant, and a colour
   segmentation puts it in the mask;
4. optics and sensor in linear light (the renderer's images are taken as sRGB-coded): Gaussian
   defocus blur, exposure x white balance x radial vignetting, shot + read noise, then the sRGB
   curve and 8 bits; (hard) one camera a day is strongly mis-exposed;
5. mask errors: edges eroded or dilated, an occasional thin part (petiole, leaf tip) lost, small
   holes, a spurious blob off the plant.

The ground truth stays exact: meshes, organs, flows and points.ply describe the true (moved) plant in
the written rig's frame, and ``realistic_day`` returns a record of every drawn value.

Every draw comes from a stream of its own (plant.STREAM_*, keyed by day, camera and effect) and is
made whatever the amplitudes, so the ``none`` preset leaves a seed's files byte-identical and one
effect's amplitude changes no other effect's draws.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from growsplat.camera import DivisionCamera
from growsplat.geometry import make_transform, rotvec_to_rotmat
from growsplat.rig import Rig
from growsplat.synthetic.mesh import Mesh
from growsplat.synthetic.plant import (
    STREAM_CAMERA,
    STREAM_DRIFT,
    STREAM_EXPOSURE,
    STREAM_INTRUDER,
    STREAM_MASK,
    STREAM_SENSOR,
    GrowthParams,
    stream_rng,
)

if TYPE_CHECKING:  # Warp and torch load with the renderer only, so that the CLI reads the presets fast.
    import torch

    from growsplat.synthetic.render import Shading


@dataclass(frozen=True)
class Realism:
    """Amplitudes of every effect, per camera and day unless said otherwise; zero turns an effect off,
    so the defaults are the ideal capture (preset ``none``).

    Exposure and white balance are gains on linear light. ``shot_noise`` and ``read_noise`` are
    standard deviations in linear light (0..1 = black..white): a pixel of linear value L gets noise of
    variance shot_noise^2 L + read_noise^2. Ranges (lo, hi) are drawn uniformly.
    """

    exposure_spread: float = 0.0  # each camera's base exposure uniform in 1 +- this
    dark_cameras: int = 0  # this many cameras get a base exposure in dark_exposure instead
    dark_exposure: tuple[float, float] = (0.5, 0.7)
    exposure_day_spread: float = 0.0  # each day multiplies a camera's exposure by uniform 1 +- this
    exposure_errors: tuple[float, ...] = ()  # one camera a day is exposed at one of these instead
    white_balance_spread: float = 0.0  # red and blue gains uniform in 1 +- this, green 1
    vignetting: tuple[float, float] = (0.0, 0.0)  # per camera: fraction of light lost at the image corner
    blur_sigma_px: tuple[float, float] = (0.0, 0.0)  # Gaussian defocus [px]
    shot_noise: tuple[float, float] = (0.0, 0.0)  # per camera [linear]
    read_noise: tuple[float, float] = (0.0, 0.0)  # per camera [linear]
    mask_edge_px: int = 0  # mask edges eroded or dilated by 1 .. this [px]
    mask_holes: int = 0  # up to this many holes of radius 1-2 px inside the mask
    mask_blob_probability: float = 0.0  # chance of a spurious blob (radius 1.5-3 px) off the plant
    mask_thin_loss_probability: float = 0.0  # chance that one thin part of the mask is lost
    drift_px: tuple[float, float] = (0.0, 0.0)  # RMS reprojection, render rig vs written rig [px]
    intruder_probability: float = 0.0  # chance of a neighbouring plant's leaf at an image border
    leaf_motion_deg: float = 0.0  # per leaf and day: std of the elevation and azimuth offsets [deg]
    sway_deg: float = 0.0  # per day: std of the plant's tilt about its stem base, per axis [deg]

    @property
    def touches_pixels(self) -> bool:
        """Whether the optics and sensor step (4.) changes the rendered images at all."""
        return any(
            (self.exposure_spread, self.dark_cameras, self.exposure_day_spread, self.exposure_errors,
             self.white_balance_spread, max(self.vignetting), max(self.blur_sigma_px), max(self.shot_noise),
             max(self.read_noise))
        )  # fmt: skip


_REAL = Realism(
    exposure_spread=0.10,
    dark_cameras=3,
    dark_exposure=(0.5, 0.7),
    exposure_day_spread=0.06,
    white_balance_spread=0.06,
    vignetting=(0.15, 0.30),
    blur_sigma_px=(0.3, 1.0),
    shot_noise=(0.012, 0.020),
    read_noise=(0.001, 0.003),
    mask_edge_px=2,
    mask_holes=3,
    mask_blob_probability=0.3,
    mask_thin_loss_probability=0.2,
    drift_px=(0.2, 1.0),
    leaf_motion_deg=3.0,
    sway_deg=1.0,
)
REALISM = {
    "none": Realism(),
    "real": _REAL,
    "hard": dataclasses.replace(_REAL, intruder_probability=0.3, exposure_errors=(0.3, 2.5)),
}
DEFAULT_REALISM = "real"


def preset_name(realism: Realism) -> str:
    """The name of a preset in ``REALISM``, or "custom"."""
    return next((name for name, preset in REALISM.items() if preset == realism), "custom")


def with_motion(growth: GrowthParams, realism: Realism) -> GrowthParams:
    """``growth`` moving as ``realism`` says (its leaf_motion_deg and sway_deg). A preset without
    motion keeps the plant's own; both setting different motion is an error, so that one place says
    how the plant moves."""
    preset, own = (realism.leaf_motion_deg, realism.sway_deg), (growth.leaf_motion_deg, growth.sway_deg)
    if preset == (0.0, 0.0):
        return growth
    if own not in ((0.0, 0.0), preset):
        raise ValueError(
            f"with_motion: the realism preset moves the plant by {preset} deg and GrowthParams by {own}; "
            "set leaf_motion_deg and sway_deg in one of them"
        )
    return dataclasses.replace(growth, leaf_motion_deg=preset[0], sway_deg=preset[1])


# ------------------------------------------------------------------------------ per-camera draws
@dataclass(frozen=True, eq=False)
class CameraLook:
    """How one camera photographs one day: exposure (gain on linear light), whether it is a strong
    exposure error, white balance (3,) RGB gains, vignetting (fraction lost at the corner), blur
    sigma [px], shot and read noise [linear] and the mask's edge error [px, + dilated, - eroded]."""

    exposure: float
    exposure_error: bool
    white_balance: np.ndarray
    vignetting: float
    blur_sigma_px: float
    shot_noise: float
    read_noise: float
    mask_edge_px: int


def _between(bounds: tuple[float, float], u: float) -> float:
    return float(bounds[0] + (bounds[1] - bounds[0]) * u)


def _spread(amplitude: float, u: float) -> float:
    """A factor uniform in 1 +- amplitude from u uniform in [0, 1)."""
    return 1.0 + amplitude * (2.0 * u - 1.0)


def _signed_step(largest: int, u: float) -> int:
    """An integer uniform over -largest .. -1, 1 .. largest from u uniform in [0, 1); 0 if largest is 0."""
    if largest == 0:
        return 0
    step = int(u * 2 * largest)
    return (step % largest + 1) * (1 if step >= largest else -1)


def draw_looks(realism: Realism, params: GrowthParams, day_index: int, cameras: int) -> list[CameraLook]:
    """Each camera's look on capture ``day_index``: base exposure, vignetting and noise are the
    camera's own (the same every day), the rest changes from day to day."""
    dark = stream_rng(params, STREAM_CAMERA).permutation(cameras)[: realism.dark_cameras]
    error_rng = stream_rng(params, STREAM_EXPOSURE, day_index)
    error_camera, error_pick = int(error_rng.integers(cameras)), float(error_rng.random())
    looks = []
    for c in range(cameras):
        own = stream_rng(params, STREAM_CAMERA, c).random(5)
        daily = stream_rng(params, STREAM_EXPOSURE, day_index, c).random(5)
        base = _between(realism.dark_exposure, own[1]) if c in dark else _spread(realism.exposure_spread, own[0])
        exposure, error = base * _spread(realism.exposure_day_spread, daily[0]), False
        if realism.exposure_errors and c == error_camera:
            exposure, error = realism.exposure_errors[int(error_pick * len(realism.exposure_errors))], True
        looks.append(
            CameraLook(
                exposure=float(exposure),
                exposure_error=error,
                white_balance=np.array([_spread(realism.white_balance_spread, daily[1]), 1.0,
                                        _spread(realism.white_balance_spread, daily[2])]),  # fmt: skip
                vignetting=_between(realism.vignetting, own[2]),
                blur_sigma_px=_between(realism.blur_sigma_px, daily[3]),
                shot_noise=_between(realism.shot_noise, own[3]),
                read_noise=_between(realism.read_noise, own[4]),
                mask_edge_px=_signed_step(realism.mask_edge_px, daily[4]),
            )
        )
    return looks


# ----------------------------------------------------------------------------------- calibration drift
@dataclass(frozen=True, eq=False)
class Drift:
    """A camera as it really stood: ``camera`` (the one that renders) is the written one turned by
    ``rotation`` (3,) [rad, rotation vector in the camera frame] and with its centre shifted by
    ``centre_shift_m`` (3,) [m, rig frame]; ``rms_px`` the RMS reprojection difference on the plant."""

    camera: DivisionCamera
    rotation: np.ndarray
    centre_shift_m: np.ndarray
    rms_px: float


def drifted_camera(camera: DivisionCamera, rotation: np.ndarray, centre_shift_m: np.ndarray) -> DivisionCamera:
    """``camera`` with the pose R' = rotvec_to_rotmat(rotation) R and the centre c' = c + centre_shift_m,
    so T_cam_world' = [R' | -R' c'] (intrinsics unchanged)."""
    R = rotvec_to_rotmat(rotation) @ camera.T_cam_world[:3, :3]
    centre = camera.pinhole().centre_world + centre_shift_m
    return dataclasses.replace(camera, T_cam_world=make_transform(R, -R @ centre))


def reprojection_rms_px(a: DivisionCamera, b: DivisionCamera, points: np.ndarray) -> float:
    """RMS distance [px] between the images of ``points`` (N, 3) [m] through cameras ``a`` and ``b``."""
    return float(np.sqrt(np.mean(np.sum((a.project(points)[0] - b.project(points)[0]) ** 2, axis=1))))


def draw_drift(camera: DivisionCamera, drift_px: tuple[float, float], rng: np.random.Generator,
               points: np.ndarray) -> Drift:  # fmt: skip
    """A random drift of ``camera`` whose RMS reprojection difference on ``points`` (N, 3) [m, rig
    frame] is a draw in ``drift_px`` [px]: a random direction of rotation and centre shift, each
    moving the image by about a pixel, then scaled to the target."""
    target, direction = _between(drift_px, rng.random()), rng.standard_normal(6)
    if target == 0.0:
        return Drift(camera, np.zeros(3), np.zeros(3), 0.0)
    pixel_angle = camera.sx_m / camera.focus_m  # [rad] that moves the image centre by a pixel
    depth = float(np.median(camera.pinhole().to_camera(points)[:, 2]))
    rotation, shift = direction[:3] * pixel_angle, direction[3:] * pixel_angle * depth
    scale = 1.0
    # Nearly linear in the scale, but a direction whose turn and shift almost cancel needs a large
    # scale, where the second order shows: a few steps of the ratio land on the target.
    for _ in range(4):
        scale *= target / reprojection_rms_px(camera, drifted_camera(camera, scale * rotation, scale * shift), points)
    moved = drifted_camera(camera, scale * rotation, scale * shift)
    return Drift(moved, scale * rotation, scale * shift, reprojection_rms_px(camera, moved, points))


# ------------------------------------------------------------------------------------ optics and sensor
def _srgb_decode(c: np.ndarray) -> np.ndarray:
    """sRGB values in 0..1 -> linear light in 0..1, IEC 61966-2-1."""
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


# Every 8-bit code decoded once, so that an image decodes by a lookup.
_LINEAR_OF_CODE = _srgb_decode(np.arange(256) / 255.0)


def srgb_to_linear(image: np.ndarray) -> np.ndarray:
    """uint8 sRGB codes -> linear light in 0..1 (float64)."""
    return _LINEAR_OF_CODE[np.asarray(image, dtype=np.uint8)]


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear light (clipped to 0..1) -> 8-bit sRGB codes (uint8), the inverse of :func:`srgb_to_linear`."""
    x = np.clip(linear, 0.0, 1.0)
    c = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1.0 / 2.4) - 0.055)
    return np.clip(np.round(c * 255.0), 0, 255).astype(np.uint8)


def vignetting_gain(width: int, height: int, cx_px: float, cy_px: float, falloff: float) -> np.ndarray:
    """(H, W) gain 1 - falloff (r / r_corner)^2, r the distance [px] of a pixel centre from the principal
    point and r_corner that of the farthest image corner (where the gain is 1 - falloff)."""
    ys, xs = np.mgrid[0:height, 0:width]
    r2 = (xs - cx_px) ** 2 + (ys - cy_px) ** 2
    corner2 = max((x - cx_px) ** 2 + (y - cy_px) ** 2 for x in (-0.5, width - 0.5) for y in (-0.5, height - 0.5))
    return 1.0 - falloff * r2 / corner2


def develop(image: np.ndarray, look: CameraLook, camera: DivisionCamera, rng: np.random.Generator) -> np.ndarray:
    """The (H, W, 3) uint8 image that ``camera`` records of the ideal render ``image``: in linear light,
    defocus blur, then exposure x white balance x vignetting, then shot + read noise (normal, variance
    shot^2 L + read^2 for the noise-free value L), clipped at full scale and sRGB-coded."""
    import cv2

    linear = srgb_to_linear(image)
    if look.blur_sigma_px > 0.0:
        # Blur first: defocus spreads the light before the sensor sees it.
        linear = cv2.GaussianBlur(linear, (0, 0), look.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    falloff = vignetting_gain(camera.width, camera.height, camera.cx_px, camera.cy_px, look.vignetting)
    linear = linear * (look.exposure * look.white_balance) * falloff[..., None]
    sigma = np.sqrt(look.shot_noise**2 * np.maximum(linear, 0.0) + look.read_noise**2)
    return linear_to_srgb(linear + sigma * rng.standard_normal(linear.shape))


# ---------------------------------------------------------------------------------- neighbouring leaf
_INTRUDER_SRGB = ((0.14, 0.34, 0.07), (0.30, 0.52, 0.18))  # darkest and brightest leaf colour drawn


def intruding_leaf(height: int, width: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A neighbouring plant's leaf reaching into the image from a random border: (H, W) bool pixels and
    their (H, W, 3) float sRGB colours in 0..1 (darker towards the leaf's base, outside the image).

    Sizes scale with the image width: the leaf reaches 15-30 % of it inside, up to 2.5-4.5 % wide
    each side of its curved midrib, entering within 35 deg of the border's normal.
    """
    import cv2

    border, along, turn, length, half_width, bend, tone = rng.random(7)
    # Left, right, top or bottom border: where the leaf crosses it and the inward normal.
    b, t = int(border * 4), 0.1 + 0.8 * along
    entry = np.array([(-0.5, t * height), (width - 0.5, t * height), (t * width, -0.5), (t * width, height - 0.5)][b])
    normal = np.array([(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)][b])
    angle = np.radians(35.0) * (2.0 * turn - 1.0)
    direction = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]) @ normal
    side = np.array([-direction[1], direction[0]])
    reach = (0.15 + 0.15 * length) * width
    # The leaf starts a third of its reach outside the image, so its base is never seen.
    s = np.linspace(0.0, 1.0, 33)[:, None]
    midrib = entry + (s * 1.33 - 0.33) * reach * direction + (0.3 * (2.0 * bend - 1.0)) * reach * s**2 * side
    half = (0.025 + 0.02 * half_width) * width * np.sin(np.pi * s) ** 0.7
    outline = np.concatenate([midrib + half * side, (midrib - half * side)[::-1]])
    canvas = np.zeros((height, width), dtype=np.uint8)
    # Sub-pixel vertices (4 fraction bits), pixel centres at integer coordinates.
    cv2.fillPoly(canvas, [np.round(outline * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    ys, xs = np.mgrid[0:height, 0:width]
    along_leaf = np.clip(((np.stack([xs, ys], -1) - entry) @ direction) / reach + 0.33, 0.0, 1.33) / 1.33
    dark, bright = (np.asarray(c) for c in _INTRUDER_SRGB)
    colour = (dark + (bright - dark) * tone) * (0.7 + 0.3 * along_leaf)[..., None]
    return canvas.astype(bool), colour


# ------------------------------------------------------------------------------------------ mask errors
def _disc(radius_px: float) -> np.ndarray:
    import cv2

    size = 2 * int(np.ceil(radius_px)) + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def edge_error(mask: np.ndarray, edge_px: int) -> np.ndarray:
    """``mask`` dilated (edge_px > 0) or eroded (edge_px < 0) by a disc of radius |edge_px| [px]."""
    import cv2

    if edge_px == 0:
        return mask
    grow = cv2.dilate if edge_px > 0 else cv2.erode
    return grow(mask.astype(np.uint8), _disc(abs(edge_px))).astype(bool)


def bounded_edge_px(mask: np.ndarray, edge_px: int) -> int:
    """``edge_px`` shrunk towards 0 until :func:`edge_error` keeps the mask's area within a factor 2
    of its own: an edge error, not a lost plant (a young plant in a small image is a few pixels wide)."""
    area = np.count_nonzero(mask)
    for radius in range(abs(edge_px), 0, -1):
        step = radius if edge_px > 0 else -radius
        if area / 2 <= np.count_nonzero(edge_error(mask, step)) <= 2 * area:
            return step
    return 0


def lose_thin_part(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``mask`` without one of its thin parts (a petiole, a leaf tip): a random connected piece of what
    an opening with a 3 x 3 square removes (parts under 3 px wide), of at least 3 px and at most a
    tenth of the mask (in a small image a young plant is thin all over, and it is not a part)."""
    import cv2

    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    count, labels, stats, _ = cv2.connectedComponentsWithStats((mask & ~opened).astype(np.uint8), connectivity=8)
    largest = np.count_nonzero(mask) / 10
    pieces = [i for i in range(1, count) if 3 <= stats[i, cv2.CC_STAT_AREA] <= largest]
    pick = rng.random()
    if not pieces:
        return mask
    return mask & (labels != pieces[int(pick * len(pieces))])


def punch_holes(mask: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``mask`` with ``count`` round holes of radius 1 or 2 px, each centred where the mask reaches a
    pixel further than its radius (inside a leaf, not biting its edge)."""
    import cv2

    out = mask.copy()
    for radius, pick in zip(rng.integers(1, 3, count), rng.random(count)):
        inside = np.argwhere(cv2.erode(mask.astype(np.uint8), _disc(radius + 1)).astype(bool))
        if len(inside):
            y, x = inside[int(pick * len(inside))]
            out &= ~cv2.circle(np.zeros(mask.shape, np.uint8), (int(x), int(y)), int(radius), 1, -1).astype(bool)
    return out


def add_blob(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``mask`` with a spurious elliptic blob (semi-axes 1.5-3 px) at least 3 px off the mask and
    inside the image (a speck of dirt, a reflection the segmentation took for plant)."""
    import cv2

    radius, ratio, angle, pick = rng.uniform(1.5, 3.0), rng.uniform(0.6, 1.0), rng.uniform(0, np.pi), rng.random()
    height, width = mask.shape
    clear = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)
    ys, xs = np.mgrid[0:height, 0:width]
    margin = int(np.ceil(radius)) + 1
    free = np.argwhere((clear >= radius + 3.0) & (xs >= margin) & (xs < width - margin) & (ys >= margin)
                       & (ys < height - margin))  # fmt: skip
    if not len(free):
        return mask
    cy, cx = free[int(pick * len(free))]
    u = (xs - cx) * np.cos(angle) + (ys - cy) * np.sin(angle)
    v = -(xs - cx) * np.sin(angle) + (ys - cy) * np.cos(angle)
    return mask | ((u / radius) ** 2 + (v / (ratio * radius)) ** 2 <= 1.0)


def segmentation_errors(mask: np.ndarray, look: CameraLook, realism: Realism, rngs: Sequence[np.random.Generator]
                        ) -> tuple[np.ndarray, dict]:  # fmt: skip
    """The mask a segmentation gives for the silhouette ``mask`` (H, W) bool: edges moved by
    ``look.mask_edge_px`` (:func:`bounded_edge_px`), then maybe a thin part lost, holes, maybe a blob;
    ``rngs`` one generator per error (thin part, holes, blob), so that each draws alone. Returns the
    mask and a record: mask_edge_px (as applied), and the pixels [px] each error took or added:
    mask_lost_px, mask_holes (the number drawn), mask_hole_px, mask_blob_px."""
    thin_rng, hole_rng, blob_rng = rngs
    edge_px = bounded_edge_px(mask, look.mask_edge_px)
    edged = edge_error(mask, edge_px)
    thinned = lose_thin_part(edged, thin_rng) if thin_rng.random() < realism.mask_thin_loss_probability else edged
    holes = int(hole_rng.integers(0, realism.mask_holes + 1))
    holed = punch_holes(thinned, holes, hole_rng)
    out = add_blob(holed, blob_rng) if blob_rng.random() < realism.mask_blob_probability else holed
    count = lambda a, b: int(np.count_nonzero(a & ~b))  # noqa: E731
    return out, {"mask_edge_px": edge_px, "mask_lost_px": count(edged, thinned), "mask_holes": holes,
                 "mask_hole_px": count(thinned, holed), "mask_blob_px": count(out, holed)}  # fmt: skip


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 for two empty masks)."""
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 1.0


# ------------------------------------------------------------------------------------------- one day
def realistic_day(
    rig: Rig,
    mesh_in_rig_frame: Mesh,
    params: GrowthParams,
    day_index: int,
    realism: Realism,
    device: torch.device | str | None = None,
    shading: Shading | None = None,
) -> tuple[np.ndarray, np.ndarray, list[dict] | None]:
    """Images (C, H, W, 3) uint8 and masks (C, H, W) bool of capture ``day_index`` of the (already
    moved) plant ``mesh_in_rig_frame`` through the written ``rig``, as a rig with ``realism`` takes
    them, and one record per camera of what was drawn (None for the ideal capture, which is
    ``render_day`` itself).

    A record: ``camera``; ``exposure``, ``exposure_error``, ``white_balance`` [r, g, b],
    ``vignetting``, ``blur_sigma_px``, ``shot_noise``, ``read_noise`` (CameraLook);
    ``drift_rotation_deg`` (3,) and ``drift_centre_m`` (3,) (Drift, degrees and metres) and
    ``drift_rms_px``; ``intruder_px`` (pixels of a neighbour's leaf, in image and mask);
    those of :func:`segmentation_errors` (mask_*); ``mask_iou`` (of the mask written and the plant's
    true silhouette through the drifted camera). ``shading`` defaults to ``Shading()``.
    """
    from growsplat.synthetic.render import Shading, render_day

    shading = Shading() if shading is None else shading
    if realism == REALISM["none"]:
        images, masks = render_day(rig, mesh_in_rig_frame, device, shading)
        return images, masks, None
    looks = draw_looks(realism, params, day_index, len(rig))
    plant_points = mesh_in_rig_frame.plant_only().vertices
    drifts = [draw_drift(cam, realism.drift_px, stream_rng(params, STREAM_DRIFT, day_index, c), plant_points)
              for c, cam in enumerate(rig.cameras)]  # fmt: skip
    images, silhouettes = render_day(Rig(tuple(d.camera for d in drifts)), mesh_in_rig_frame, device, shading)
    images, masks, records = images.copy(), silhouettes.copy(), []
    for c, (cam, look, drift) in enumerate(zip(rig.cameras, looks, drifts)):
        intruder_rng = stream_rng(params, STREAM_INTRUDER, day_index, c)
        intruder = np.zeros(silhouettes[c].shape, dtype=bool)
        if intruder_rng.random() < realism.intruder_probability:
            leaf, colour = intruding_leaf(cam.height, cam.width, intruder_rng)
            # Behind the plant: the neighbour stands further from this camera than the plant's leaves.
            intruder = leaf & ~silhouettes[c]
            images[c][intruder] = np.round(colour[intruder] * 255.0).astype(np.uint8)
        if realism.touches_pixels:
            images[c] = develop(images[c], look, cam, stream_rng(params, STREAM_SENSOR, day_index, c))
        mask_rngs = [stream_rng(params, STREAM_MASK, day_index, c, error) for error in range(3)]
        mask, mask_errors = segmentation_errors(silhouettes[c], look, realism, mask_rngs)
        # The neighbour's leaf joins after the plant's errors, so that their bounds follow the plant.
        masks[c] = mask | intruder
        records.append({
            "camera": cam.name,
            "exposure": look.exposure,
            "exposure_error": look.exposure_error,
            "white_balance": look.white_balance.tolist(),
            "vignetting": look.vignetting,
            "blur_sigma_px": look.blur_sigma_px,
            "shot_noise": look.shot_noise,
            "read_noise": look.read_noise,
            "drift_rotation_deg": np.degrees(drift.rotation).tolist(),
            "drift_centre_m": drift.centre_shift_m.tolist(),
            "drift_rms_px": drift.rms_px,
            "intruder_px": int(np.count_nonzero(intruder)),
            **mask_errors,
            "mask_iou": iou(masks[c], silhouettes[c]),
        })  # fmt: skip
    return images, masks, records
