"""The plant's own frame, estimated from its cloud alone: stem base, growth axis, a yaw reference.

Registration works between these frames. Every step here is equivariant to rigid motions of the
input: it uses only the points' centroid, their principal axes (signs fixed by third moments),
percentiles and neighbourhoods measured in that canonical basis, never the cloud's own x, y, z.
So a cloud moved by any rigid T gives the frame moved by T (to floating-point precision), and the
registration built on it returns the same answer however the cloud was placed.

1. Growth axis candidates: the six signed principal axes (or, with an ``up`` hint, the hint).
2. For a candidate, look from above: the stem column is the densest spot of the points projected
   along it, the stem is tracked upwards slice by slice from the column's lowest point, and a
   line through the slice centres gives the axis (see :func:`stem_axis`). Its score is the
   tracked stem length over the plant height times the fraction of points not below the stem
   base (a plant upside down has its leaves below the "base").
3. Without a hint, the best candidate's axis is refined by re-running step 2 along it until it
   settles; a hint's axis is taken from one pass (re-running drifts on short stems), and the hint
   itself when that pass strays more than 5 deg from it.
4. The yaw reference x is the major principal axis of the points across the growth axis.

:func:`stem_frame_near` is the variant for clouds whose hint is only roughly right (a few degrees of
tilt, stems that lean): its candidates come from the points alone, the hint only picks one.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import make_transform
from growsplat.register.knn import neighbour_counts

REFINE_STEPS = 4
# stem_frame_near: the 26 directions of a cube's faces, edges and corners, in the principal basis.
CUBE_DIRECTIONS = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])
CUBE_DIRECTIONS /= np.linalg.norm(CUBE_DIRECTIONS, axis=1, keepdims=True)
NEAR_HINT_REFINE_STEPS = 12
# stem_frame_near starts fits only from the cube directions this close to the hint [deg].
NEAR_HINT_START_DEG = 60.0
# Fits from different starts that end this close [deg] are one stem: stem_axis's slices make the
# re-run oscillate by up to ~1 deg instead of settling (real maize), so they are averaged.
SAME_STEM_DEG = 3.0
# A stem tracked over at least half the plant's lower 60 % (stem_axis's score): a real stem.
GOOD_STEM_SCORE = 0.5
# A stem axis fitted further than this from the hint has followed a petiole or a leaf seen edge-on
# (measured on the synthetic seedlings: 13-18 deg); the hint's direction is kept then.
MAX_HINT_DEVIATION_DEG = 5.0


@dataclass(frozen=True)
class PlantFrame:
    """Stem base (3,), unit growth axis (3,), unit yaw reference x (3,, across the axis), size.

    size: the diagonal of the 1..99 % extent of the points along and across the axis.
    """

    base: np.ndarray
    axis: np.ndarray
    x: np.ndarray
    size: float
    score: float = 0.0

    def T_cloud_plant(self) -> np.ndarray:
        """The plant frame into the cloud's frame: origin at the stem base, +z along the axis."""
        z = self.axis / np.linalg.norm(self.axis)
        return make_transform(np.stack([self.x, np.cross(z, self.x), z], axis=1), self.base)


def principal_axes(points: np.ndarray) -> np.ndarray:
    """(3, 3) columns: principal axes of the points, largest variance first, each signed so that the
    third moment of the centred points along it is positive (equivariant to rotations)."""
    centred = points - points.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)
    axes = vectors[:, ::-1].copy()
    for i in range(3):
        if np.sum((centred @ axes[:, i]) ** 3) < 0:
            axes[:, i] *= -1.0
    return axes


def across_basis(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(3, 3) columns e1, e2, up: e1 the major principal direction of the points across ``up``
    (third-moment sign), e2 = up x e1."""
    up = up / np.linalg.norm(up)
    centred = points - points.mean(axis=0)
    flat = centred - np.outer(centred @ up, up)
    _, vectors = np.linalg.eigh(flat.T @ flat)
    e1 = vectors[:, -1] - (vectors[:, -1] @ up) * up
    e1 /= np.linalg.norm(e1)
    if np.sum((flat @ e1) ** 3) < 0:
        e1 = -e1
    return np.stack([e1, np.cross(up, e1), up], axis=1)


def stem_axis(points: np.ndarray, up: np.ndarray, fit_slope: bool = True,
              device: str = "cpu") -> tuple[np.ndarray, np.ndarray, float, float]:
    """(base (3,), axis (3,), size, score) of the stem of a plant whose growth direction is near ``up``.

    The stem column is the densest spot of the points projected along ``up`` (the projected point
    with the most projected points within 1.5 size/40: no grid, so no dependence on its axes); the stem is tracked upwards from the column's lowest point in slices of
    size/50, each slice's centre the mean of its points within 2 stem radii of the previous centre
    (the radius from the lowest slice); the axis is a least-squares line x(z), y(z) through the
    centres (trimmed at 3 median deviations, so leaf bases at nodes do not pull it) and the base is
    that line at the stem's lowest point (0.5 % quantile of the column). ``fit_slope`` False keeps
    the axis along ``up`` through the lowest slice's centre.
    """
    basis = across_basis(points, up)
    local = points @ basis
    lo, hi = np.percentile(local, 1, axis=0), np.percentile(local, 99, axis=0)
    size = float(np.linalg.norm(hi - lo))
    cell = size / 40.0
    flat = np.c_[local[:, :2], np.zeros(len(local))]
    density = neighbour_counts(flat, 1.5 * cell, device)
    centre = local[int(np.argmax(density)), :2]
    column = local[np.linalg.norm(local[:, :2] - centre, axis=1) < 1.5 * cell]
    z0 = np.quantile(column[:, 2], 0.005)
    slab = size / 50.0
    bottom = column[column[:, 2] < z0 + slab]
    centre = bottom[:, :2].mean(axis=0)
    radius = max(float(np.median(np.linalg.norm(bottom[:, :2] - centre, axis=1))), size / 500.0)
    centres, heights = [centre], [z0 + slab / 2]
    z = z0 + slab
    top = z0 + 0.6 * (hi[2] - z0)
    while z < top:
        in_slab = local[(local[:, 2] >= z) & (local[:, 2] < z + slab)]
        near = in_slab[np.linalg.norm(in_slab[:, :2] - centres[-1], axis=1) < 2.0 * radius]
        if len(near) < 3:
            break
        centres.append(near[:, :2].mean(axis=0))
        heights.append(z + slab / 2)
        z += slab
    centres, heights = np.array(centres), np.array(heights)
    slope, offset = np.zeros(2), centres[0]
    if fit_slope and len(centres) >= 4:
        A = np.c_[heights - z0, np.ones(len(heights))]
        keep = np.ones(len(heights), dtype=bool)
        for _ in range(2):
            coef = np.linalg.lstsq(A[keep], centres[keep], rcond=None)[0]
            dev = np.linalg.norm(A @ coef - centres, axis=1)
            keep = dev <= 3.0 * max(np.median(dev), 1e-12)
        slope, offset = coef[0], coef[1]
    axis_local = np.array([slope[0], slope[1], 1.0])
    axis_local /= np.linalg.norm(axis_local)
    stem_length = (len(centres) * slab) / max(top - z0, slab)
    above = float(np.mean(local[:, 2] >= z0 - slab))
    return basis @ np.array([offset[0], offset[1], z0]), basis @ axis_local, size, stem_length * above


def plant_frame(cloud: Cloud, up=(0.0, 0.0, 1.0), device: str = "cpu") -> PlantFrame:
    """The plant frame of a cloud (module doc); ``up``: growth-direction hint (3,) or None.

    With a hint (a rig whose conveyor keeps pots upright) the search starts from it, and the frame
    is equivariant to the motions that keep the hint (yaw about it, any shift). Without one every
    signed principal axis is tried and the best-scoring stem wins, which is equivariant to any
    rigid motion; on the synthetic seedlings that choice is often wrong (a leaf seen edge-on also
    makes a dense column), so the hint is the default.
    """
    pts = cloud.require_points("plant frame", 10).points
    if up is not None:
        up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
        base, axis, size, score = stem_axis(pts, up, device=device)
        if np.degrees(np.arccos(np.clip(axis @ up, -1.0, 1.0))) > MAX_HINT_DEVIATION_DEG:
            base, axis, size, score = stem_axis(pts, up, fit_slope=False, device=device)
        return PlantFrame(base, axis, across_basis(pts, axis)[:, 0], size, score)
    axes = principal_axes(pts)
    candidates = [s * axes[:, i] for i in range(3) for s in (1.0, -1.0)]
    axis = candidates[int(np.argmax([stem_axis(pts, u, device=device)[3] for u in candidates]))]
    return settled_stem(pts, axis, REFINE_STEPS, device)


def settled_stem(points: np.ndarray, axis: np.ndarray, steps: int, device: str = "cpu") -> PlantFrame:
    """The frame of :func:`stem_axis` re-run along its own axis, from ``axis``, until it settles
    (a fixed point) or ``steps`` runs."""
    for _ in range(steps):
        base, new_axis, size, score = stem_axis(points, axis, device=device)
        settled = np.linalg.norm(new_axis - axis) < 1e-9
        axis = new_axis
        if settled:
            break
    return PlantFrame(base, axis, across_basis(points, axis)[:, 0], size, score)


def stem_frame_near(cloud: Cloud, up, max_deg: float = 40.0, device: str = "cpu") -> PlantFrame:
    """The plant frame of the best stem near the hint ``up``, from candidates the points alone give.

    Each of the 26 cube directions in the signed principal basis (within NEAR_HINT_START_DEG of
    ``up``) starts a stem fit that is re-run along its own result until it settles (a fixed point of
    :func:`stem_axis`) or NEAR_HINT_REFINE_STEPS runs. Of the axes within ``max_deg`` of ``up``, the
    one nearest ``up`` among those scoring at least ``GOOD_STEM_SCORE`` wins, averaged with the
    good fits within SAME_STEM_DEG of it; without a good one, the best-scoring one (nearest-angle
    ties between poor fits would flip with the hint). The candidates move with the cloud, so a few
    degrees of tilt or a wrong hint change the answer only when they change that choice: on the
    real maize captures (stems leaning 4-28 deg from the hint) the frame is the same to
    floating-point precision under re-placements with up to 5 deg of tilt, where the single pass of
    :func:`plant_frame` inherits the tilt. None within ``max_deg``: plant_frame's answer.
    """
    pts = cloud.require_points("plant frame", 10).points
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    basis = principal_axes(pts)
    candidates = []
    for direction in CUBE_DIRECTIONS:
        start = basis @ direction
        if start @ up < np.cos(np.radians(NEAR_HINT_START_DEG)):
            continue
        frame = settled_stem(pts, start, NEAR_HINT_REFINE_STEPS, device)
        angle = float(np.degrees(np.arccos(np.clip(frame.axis @ up, -1.0, 1.0))))
        if angle <= max_deg:
            candidates.append((angle, frame))
    if not candidates:
        return plant_frame(cloud, up, device)
    good = [c for c in candidates if c[1].score >= GOOD_STEM_SCORE]
    if not good:
        return max(candidates, key=lambda c: c[1].score)[1]
    nearest = min(good, key=lambda c: c[0])[1]
    # Which of one stem's oscillating fits is nearest the hint flips with a degree of tilt; their
    # mean does not (the same fits start from the cube directions near the stem whatever the tilt).
    same = [f for _, f in good if np.degrees(np.arccos(np.clip(f.axis @ nearest.axis, -1.0, 1.0))) <= SAME_STEM_DEG]
    axis = np.mean([f.axis for f in same], axis=0)
    axis /= np.linalg.norm(axis)
    return PlantFrame(np.mean([f.base for f in same], axis=0), axis, across_basis(pts, axis)[:, 0],
                      float(np.mean([f.size for f in same])), float(np.mean([f.score for f in same])))
