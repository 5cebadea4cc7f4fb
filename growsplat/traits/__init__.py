"""Organs and traits of a plant cloud: segmentation (stem, each leaf) and the measurements of
growsplat.organs, for one day's cloud in its plant frame (z along the stem, origin at its base).

``measure_plant`` is the whole step: isolated points (outliers, floaters) are set aside as
unassigned, the rest is evened out (voxel means) and segmented (segment.py) and measured
(measure.py); every input point takes the organ of its nearest sample.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from growsplat import organs
from growsplat.cloud import Cloud, EmptyCloudError, plant_size
from growsplat.register.knn import isolated, knn, voxel_downsample
from growsplat.traits.measure import LeafTraits, PlantTraits, StemTraits, plant_traits
from growsplat.traits.segment import SegmentConfig, Segmentation, point_scale, segment_organs


# A trained splat cloud's centres stop this many pixels' footprints short of every silhouette edge:
# measured 1.27-1.36 on one synthetic plant trained at 320 x 256, 480 x 384 and 640 x 512 px (600 to
# 1500 steps, 5k to 20k Gaussians; BENCHMARKS.md), so the shortfall follows the pixel, not the plant.
EDGE_PX = 1.3


def pixel_footprint_m(rig, centre: np.ndarray) -> float:
    """The median over ``rig``'s cameras of the length one pixel spans at ``centre`` (3,) [m, rig
    frame]: the camera's distance over its focal length [m]."""
    return float(np.median([np.linalg.norm(c.centre_world - centre) / c.fx for c in rig.pinholes()]))


def for_splats(config: "TraitsConfig", footprint_m: float) -> "TraitsConfig":
    """``config`` for a splat cloud trained on images of ``footprint_m`` [m] per pixel (EDGE_PX)."""
    return dataclasses.replace(config, edge_extension_m=EDGE_PX * footprint_m)


class NotAPlantError(ValueError):
    """A cloud in which no stem with leaves can be found; the message says what was found."""


@dataclass(frozen=True)
class TraitsConfig:
    """Isolated points: mean distance to their ``isolation_k`` nearest above ``isolation`` x the
    median; samples: voxel means at ``voxel_factor`` x the point scale, at most ``max_samples``."""

    segment: SegmentConfig = field(default_factory=SegmentConfig)
    isolation_k: int = 8
    isolation: float = 3.0
    min_points: int = 50
    voxel_factor: float = 0.35
    max_samples: int = 60000
    # How far the surface runs on past the outermost points [m] (measure.plant_traits): 0 for
    # surface samples; the pipeline sets it for splat clouds from the cameras' pixel footprint.
    edge_extension_m: float = 0.0
    # A stem wider than this fraction of its length is not one (a leaf or a blob found from below);
    # the synthetic seedlings' stems are at most 0.25, a maize stem under 0.15.
    max_stem_aspect: float = 0.4
    # Heights are measured from the stem's foot (the 1st percentile of the stem samples' z) when it
    # lies farther than this fraction of the plant's size (the 1..99 % diagonal) from the frame's
    # z = 0: a frame whose fitted base missed the stem's lower part (real maize corn_plant01
    # 2023-02-23: 7.5 cm, 17 % of its size). Generator days and the other real captures: within
    # 2 %; trained splat clouds in their true plant frame: up to 3.2 mm (3 %), the cloud standing
    # a pixel above the surface, which is no frame's error.
    max_foot_offset: float = 0.05


@dataclass(frozen=True, eq=False)
class PlantOrgans:
    """The traits, the organ id of every input point (N,) (organs.UNASSIGNED where none), the
    indices of the input points that were not isolated (``kept``), the evened-out samples of
    those that were segmented and measured (``samples`` (M, 3) [m]) and their segmentation; the
    samples, segmentation and heights are in the input frame moved up by ``foot_z_m`` [m] (the
    stem's foot, when the frame's origin missed it; else 0)."""

    traits: PlantTraits
    organ: np.ndarray
    segmentation: Segmentation
    kept: np.ndarray
    samples: np.ndarray
    foot_z_m: float = 0.0


def measure_plant(points: np.ndarray, config: TraitsConfig = TraitsConfig(), device: str = "cpu") -> PlantOrgans:
    """Segment and measure a plant cloud (N, 3) [m] given in its plant frame (module doc).

    Raises EmptyCloudError for fewer than ``config.min_points`` usable points and NotAPlantError
    when no stem is found.
    """
    points = np.asarray(points, dtype=np.float64)
    finite = np.isfinite(points).all(axis=1)
    usable = np.flatnonzero(finite)
    if len(usable) < config.min_points:
        raise EmptyCloudError(
            f"traits: the cloud has {len(usable)} points with finite coordinates, needs at least {config.min_points}")
    kept = usable[~isolated(points[usable], config.isolation_k, config.isolation, device)]
    samples = even_samples(points[kept], config, device)
    seg = segment_organs(samples, config.segment, device)
    if not seg.stem_clusters:
        raise NotAPlantError("traits: no stem found (no connected surface rises from the lowest points); "
                             "is this a plant cloud, and is --up its growth direction?")
    foot = float(np.percentile(samples[seg.organ == organs.STEM, 2], 1))
    if abs(foot) <= config.max_foot_offset * plant_size(samples):
        foot = 0.0
    else:
        # The segmentation does not depend on where z = 0 lies; only the heights do.
        samples = samples - [0.0, 0.0, foot]
        seg = segment_organs(samples, config.segment, device)
    traits = plant_traits(samples, seg, device, config.edge_extension_m)
    stem = traits.stem
    if stem.base_diameter_m > config.max_stem_aspect * stem.length_m:
        raise NotAPlantError(
            f"traits: what rises from the lowest points is no stem: {stem.base_diameter_m:.3g} m wide over "
            f"{stem.length_m:.3g} m of length (a stem is under {config.max_stem_aspect:g} times as wide as long); "
            "a single leaf, a blob, or a cloud whose --up is not its growth direction?")
    organ = np.full(len(points), organs.UNASSIGNED, dtype=np.int32)
    nearest, _ = knn(samples, 1, queries=points[kept] - [0.0, 0.0, foot], device=device)
    organ[kept] = seg.organ[nearest[:, 0]]
    return PlantOrgans(traits, organ, seg, kept, samples, foot)


def even_samples(points: np.ndarray, config: TraitsConfig, device: str = "cpu") -> np.ndarray:
    """The points evened out: voxel means at ``voxel_factor`` x their point scale (coarser, by
    25 % steps, until at most ``max_samples`` remain).

    A splat cloud is anything but even: a thin stem comes out as a few dense lines of splat
    centres a stem's radius apart, each line so dense that its points' neighbours are all on it,
    so no graph edge would cross to the next line. Voxel means space each line like the rest of
    the cloud, and the stem is one piece again.
    """
    voxel = config.voxel_factor * point_scale(points, device)
    while True:
        samples = voxel_downsample(Cloud(points), voxel).points
        if len(samples) <= config.max_samples:
            return samples
        voxel *= 1.25


__all__ = [
    "LeafTraits",
    "NotAPlantError",
    "PlantOrgans",
    "PlantTraits",
    "SegmentConfig",
    "Segmentation",
    "StemTraits",
    "TraitsConfig",
    "for_splats",
    "measure_plant",
    "pixel_footprint_m",
]
