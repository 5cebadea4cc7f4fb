"""Traits of a segmented plant cloud, with the definitions of growsplat.organs.

Leaf area by the coarea formula: for the geodesic distance g from the base (|grad g| = 1 on the
surface), area = integral over s of the length of the level curve {g = s}. Each slice of the
segmentation holds one piece of a level curve per leaf; its length is measured along the surface
(through the centroids of short chunks across it, so a folded or rolled leaf counts its full
width and the points' noise averages out), corrected for the sampling gap at its two ends, and
times the slice's true width. The graph's paths zigzag, so graph distance overstates surface
distance by a factor kappa; kappa is measured per leaf as the leaf's g range over the length of its
midrib (the polyline through its slices' centroids), and the slice width is divided by it. Holes
in the capture (a missing patch, a gap between two views) do not lower the area: a slice's length
spans the hole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from growsplat import organs
from growsplat.register.knn import knn
from growsplat.traits.segment import Segmentation

# A level-curve piece is measured through chunks at least this many point scales long, and at
# most MAX_CHUNKS of them (a leaf's cross-section is a gentle curve; more chunks only add noise).
CHUNK_FACTOR = 2.0
MAX_CHUNKS = 6
# kappa is clamped to this range: below 1 the midrib polyline is longer than the geodesic (noise),
# above it the leaf is too short or broken to tell.
KAPPA_RANGE = (1.0, 1.0)
# The top of the plant: the highest points once each is averaged over its TOP_NEIGHBOURS nearest
# are the TOP_CANDIDATES candidates; the top is measured on the surface patch within
# TOP_PATCH_SCALES point scales of each (top_height). A patch of 3 scales left young plants' tops
# 1 % high (their top is a rising leaf tip, whose last points the noise spreads), 4 gave 97 % of
# the sampled days within 1 % (BENCHMARKS.md).
TOP_NEIGHBOURS = 8
TOP_CANDIDATES = 5
TOP_PATCH_SCALES = 4.0
# The midrib is the polyline through the slices' centres averaged over this many slices (a thin
# slice's centre wanders across a noisy leaf).
MIDRIB_SLICES = 5
# The blade starts where the leaf is this wide, as a fraction of its widest (organs: leaf area is
# the blade's; a blade tapering to its base loses under 1 % of its area below it).
PETIOLE_WIDTH_FRACTION = 0.25
# The stem's base ring: points of its lowest slices within this many times their median distance
# from the axis. A stem's own points lie within ~1.5x of it (noise on a ring); real maize
# plant04 2023-02-15 has a leaf fragment at its base reaching 7x, which made the ring 77 mm wide.
BASE_RING_SPREAD = 3.0


@dataclass(frozen=True)
class LeafTraits:
    id: int
    area_m2: float
    length_m: float
    max_width_m: float
    inclination_deg: float
    azimuth_deg: float
    insertion_height_m: float
    point_count: int


@dataclass(frozen=True)
class StemTraits:
    length_m: float
    base_diameter_m: float


@dataclass(frozen=True)
class PlantTraits:
    plant_height_m: float
    leaf_count: int
    total_leaf_area_m2: float
    convex_hull_volume_m3: float
    projected_area_m2: float
    stem: StemTraits
    internode_lengths_m: list[float]
    leaves: list[LeafTraits]

    def to_json(self) -> dict:
        return {
            "plant_height_m": self.plant_height_m,
            "leaf_count": self.leaf_count,
            "total_leaf_area_m2": self.total_leaf_area_m2,
            "convex_hull_volume_m3": self.convex_hull_volume_m3,
            "projected_area_m2": self.projected_area_m2,
            "stem": {"length_m": self.stem.length_m, "base_diameter_m": self.stem.base_diameter_m},
            "internode_lengths_m": list(self.internode_lengths_m),
            "leaves": [
                {k: v for k, v in vars(leaf).items() if k != "point_count"} | {"point_count": leaf.point_count}
                for leaf in self.leaves
            ],
        }


def level_curve_length(points: np.ndarray, chunk: float, along: np.ndarray | None = None) -> tuple[float, float]:
    """(length along the curve, straight width between its ends) [m] of points sampling one piece
    of a level curve.

    ``along`` (3,): the midrib's direction there; the points are flattened along it first, so the
    slice's own thickness does not add a zigzag. The points are ordered along their principal
    direction t and cut into at most MAX_CHUNKS chunks of equal t-range, each at least ``chunk``
    long; the curve runs through the chunk centroids (the noise across the surface averages out).
    Its ends are where the end chunks' points would end if uniform: an end chunk's mean lies half
    way between the curve's end and the chunk's inner boundary. Unlike the extreme points, that
    estimate neither falls short by the sampling gap nor overshoots by the points' noise. A single
    chunk's width is sqrt(12 var(t)), the width of a uniform distribution of that variance.
    """
    n = len(points)
    if n < 3:
        return 0.0, 0.0
    centred = points - points.mean(axis=0)
    if along is not None:
        centred = centred - np.outer(centred @ along, along)
    direction = np.linalg.eigh(centred.T @ centred)[1][:, -1]
    t = centred @ direction
    lo, extent = float(t.min()), float(t.max() - t.min())
    pieces = int(np.clip(extent / chunk, 1, min(MAX_CHUNKS, n // 3)))
    if pieces < 2:
        width = float(np.sqrt(12.0 * t.var()))
        return width, width
    step = extent / pieces
    piece = np.minimum(((t - lo) / step).astype(np.int64), pieces - 1)
    counts = np.bincount(piece, minlength=pieces)
    used = counts > 0
    means = np.stack([np.bincount(piece, centred[:, a], minlength=pieces) for a in range(3)], 1)[used]
    means /= counts[used, None]
    mean_t = means @ direction
    first, last = np.flatnonzero(used)[[0, -1]]
    start_gap = (lo + (first + 1) * step) - mean_t[0]
    end_gap = mean_t[-1] - (lo + last * step)
    length = float(np.linalg.norm(np.diff(means, axis=0), axis=1).sum() + start_gap + end_gap)
    width = float(mean_t[-1] - mean_t[0] + start_gap + end_gap)
    return length, width


def _smoothed(path: np.ndarray, window: int) -> np.ndarray:
    """A polyline's vertices averaged over ``window`` neighbours (fewer at its ends, which stay)."""
    if len(path) < 3:
        return path
    half = min(window, len(path)) // 2
    out = np.array([path[max(0, i - half): i + half + 1].mean(axis=0) for i in range(len(path))])
    out[0], out[-1] = path[0], path[-1]
    return out


def _polyline_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0


def leaf_traits(points: np.ndarray, seg: Segmentation, leaf: int, edge_m: float = 0.0) -> LeafTraits:
    """One leaf's traits (module doc) from its points in the plant frame [m]; ``edge_m`` [m]: how far
    the surface runs on past the outermost points (plant_traits)."""
    mask = seg.organ == leaf
    p, g, sl = points[mask], seg.geodesic[mask], seg.slice_index[mask]
    attach = seg.cluster_centroid[seg.leaf_attachment[leaf]]
    slices = np.unique(sl)
    chunk = CHUNK_FACTOR * seg.scale
    lengths, chords, centres, gs = [], [], [], []
    for s in slices:
        centres.append(p[sl == s].mean(axis=0))
        gs.append(g[sl == s].mean())
    centres, gs = np.asarray(centres), np.asarray(gs)
    # The midrib's direction at each slice: from the previous slice's centre to the next one's.
    ahead = np.concatenate([centres[1:], centres[-1:]]) - np.concatenate([centres[:1], centres[:-1]])
    for s, a in zip(slices, ahead):
        norm = np.linalg.norm(a)
        length, chord = level_curve_length(p[sl == s], chunk, a / norm if norm > 0 else None)
        lengths.append(length)
        chords.append(chord)
    lengths, chords = np.asarray(lengths), np.asarray(chords)
    # The petiole test below compares the points' own widths: the edge a splat cloud misses is
    # as wide for a petiole as for a blade, so with it a petiole would pass for blade.
    raw_smooth = np.convolve(chords, np.ones(3) / 3.0, mode="same") if len(chords) >= 3 else chords
    lengths = np.where(lengths > 0, lengths + 2.0 * edge_m, 0.0)
    chords = np.where(chords > 0, chords + 2.0 * edge_m, 0.0)
    midrib = _polyline_length(_smoothed(centres, MIDRIB_SLICES))
    kappa = (gs[-1] - gs[0]) / midrib if midrib > 0 else KAPPA_RANGE[0]
    kappa = float(np.clip(kappa, *KAPPA_RANGE))
    # The smoothed width profile: one slice's width carries its noise.
    smooth = np.convolve(chords, np.ones(3) / 3.0, mode="same") if len(chords) >= 3 else chords
    max_width = float(smooth.max()) if len(smooth) else 0.0
    # A petiole is no blade: the slices from the insertion up to where the leaf first reaches
    # PETIOLE_WIDTH_FRACTION of its widest (a tube's level curve would count twice its diameter).
    wide = np.flatnonzero(raw_smooth >= PETIOLE_WIDTH_FRACTION * raw_smooth.max()) if len(raw_smooth) else []
    blade = slice(int(wide[0]) if len(wide) else 0, None)
    area = float(lengths[blade].sum() * seg.slice_width / kappa)
    tip = p[np.argmax(g)]
    length = float(np.linalg.norm(centres[0] - attach) + midrib + np.linalg.norm(tip - centres[-1]))
    centroid = (lengths[:, None] * centres).sum(0) / lengths.sum() if lengths.sum() > 0 else p.mean(0)
    v = centroid - attach
    inclination = float(np.degrees(np.arctan2(v[2], np.hypot(v[0], v[1]))))
    azimuth = float(np.degrees(np.arctan2(v[1], v[0])))
    entry = np.flatnonzero(mask)[np.argmin(g)]
    return LeafTraits(leaf, area, length, max_width, inclination, azimuth,
                      float(points[entry, 2]), int(mask.sum()))


def stem_traits(points: np.ndarray, seg: Segmentation, edge_m: float = 0.0) -> StemTraits:
    """Stem length along its fitted axis (segment.StemAxis, robust to the slices where leaves join)
    from the base to the stem's highest point, and base diameter from a circle fit across the axis
    to the stem points of the lowest slices within BASE_RING_SPREAD x their median distance from
    the axis (a leaf fragment lying on the ground at the base is no part of the stem's girth).
    ``edge_m`` lengthens the stem only: a splat cloud's centres on a stem a few pixels wide lie on
    its surface, not short of its silhouette (8 trained days at 640 x 512 px, 600 steps: median
    distance from the axis 1.0-1.2 x the true radius; BENCHMARKS.md), so its diameter gets nothing
    back."""
    if not seg.stem_clusters or seg.axis is None:
        return StemTraits(0.0, 0.0)
    stem = seg.organ == organs.STEM
    top = float(points[stem, 2].max()) + edge_m
    length = _polyline_length(seg.axis.at(np.linspace(seg.base[2], top, 200)))
    low = points[stem & (seg.slice_index >= 1) & (seg.slice_index <= 3)]
    offset = seg.axis.offset(low)
    low = low[offset <= BASE_RING_SPREAD * np.median(offset)] if len(low) else low
    return StemTraits(length, 2.0 * circle_radius(low[:, :2]) if len(low) >= 5 else 0.0)


def circle_radius(xy: np.ndarray) -> float:
    """Radius [m] of the least-squares circle x^2 + y^2 + D x + E y + F = 0 through 2-D points (Kasa);
    the points' mean distance from their centroid when the fit is not to be trusted: a radius over
    1.5 x the points' largest distance from their centroid comes from a short arc or a cluster (a
    stem seen as one line of samples), not from a circle around them."""
    A = np.column_stack([xy, np.ones(len(xy))])
    b = -(xy**2).sum(axis=1)
    (D, E, F), *_ = np.linalg.lstsq(A, b, rcond=None)
    r2 = D * D / 4 + E * E / 4 - F
    distance = np.linalg.norm(xy - xy.mean(0), axis=1)
    return float(np.sqrt(r2)) if r2 > 0 and np.sqrt(r2) <= 1.5 * distance.max() else float(distance.mean())


def projected_area(points: np.ndarray, cell: float) -> float:
    """Area [m^2] seen from above: xy cells of width ``cell`` holding a point, closed by one cell."""
    import cv2

    if len(points) == 0:
        return 0.0
    ij = np.floor((points[:, :2] - points[:, :2].min(0)) / cell).astype(np.int64) + 2
    grid = np.zeros(tuple(ij.max(0) + 3), dtype=np.uint8)
    grid[ij[:, 0], ij[:, 1]] = 1
    closed = cv2.morphologyEx(grid, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    return float(closed.sum() * cell * cell)


def convex_hull_volume(points: np.ndarray) -> float:
    """Volume [m^3] of the points' convex hull (Open3D's qhull); 0 for flat or tiny sets."""
    import open3d as o3d

    if len(points) < 4:
        return 0.0
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    try:
        hull, _ = cloud.compute_convex_hull()
    except RuntimeError:
        return 0.0
    return float(hull.get_volume()) if hull.is_watertight() else 0.0


def top_height(points: np.ndarray, scale: float, device: str = "cpu") -> float:
    """Height [m] of the plant's top above z = 0, from points (N, 3) [m] of point scale ``scale`` [m].

    The highest point of a noisy cloud stands about three noise sigmas above the surface, and the
    mean of its neighbours falls short of a tip. Around each candidate (TOP_CANDIDATES highest
    points after averaging over their TOP_NEIGHBOURS nearest), the points within TOP_PATCH_SCALES x
    ``scale`` are projected onto their least-squares plane, which takes out the noise across the
    surface. Their heights z then run evenly up to the patch's top t, as on a leaf tip rising
    through the patch or on the cap of a bend (a paraboloid's height is uniform over its area), so
    t = mean(z) + sqrt(3 var_even), where var_even is var(z) less what the noise along the plane
    adds to it: the noise variance (the variance across the plane, lambda_min) times the share of
    the plane's directions in z (1 - n_z^2). On a level patch var(z) -> 0 and t is its height. The
    top is the largest t over the candidates.
    """
    k = min(TOP_NEIGHBOURS, len(points))
    index, _ = knn(points, k, device=device)
    smoothed = points[index].mean(axis=1)[:, 2]
    candidates = np.argsort(-smoothed, kind="stable")[:TOP_CANDIDATES]
    # A patch of 4 scales' radius holds about 8 x 4^2 points of a surface; room for a fold or two.
    patch, _ = knn(points, min(len(points), 512), queries=points[candidates], radius=TOP_PATCH_SCALES * scale,
                   device=device)
    tops = []
    for row in patch:
        q = points[row[row >= 0]]
        if len(q) < 4:
            continue
        centred = q - q.mean(axis=0)
        variance, axes = np.linalg.eigh(centred.T @ centred / len(q))
        normal = axes[:, 0]
        z = (q - np.outer(centred @ normal, normal))[:, 2]
        tops.append(z.mean() + np.sqrt(3.0 * max(z.var() - variance[0] * (1.0 - normal[2] ** 2), 0.0)))
    return float(max(tops)) if tops else float(smoothed.max())


def plant_traits(points: np.ndarray, seg: Segmentation, device: str = "cpu", edge_m: float = 0.0) -> PlantTraits:
    """Every trait of the plant (growsplat.organs) from its cloud in the plant frame [m].

    ``edge_m`` [m]: how far the surface runs on past the outermost points at every edge; 0 for
    samples of the surface. A splat cloud's centres stop short of each silhouette edge by about a
    pixel's footprint (traits.EDGE_PX); leaf widths, areas and lengths, the stem's length and the
    plant's height get it back (on 24 trained days at 640 x 512 px the height came out 1.3 % low
    without and 0.9 % high with it, BENCHMARKS.md).
    """
    plant = points[seg.organ >= organs.STEM]
    leaves = [leaf_traits(points, seg, leaf, edge_m) for leaf in seg.leaf_ids]
    heights = sorted(leaf.insertion_height_m for leaf in leaves)
    return PlantTraits(
        plant_height_m=top_height(plant, seg.scale, device) + edge_m if len(plant) else 0.0,
        leaf_count=len(leaves),
        total_leaf_area_m2=float(sum(leaf.area_m2 for leaf in leaves)),
        convex_hull_volume_m3=convex_hull_volume(plant),
        projected_area_m2=projected_area(plant, 2.0 * seg.scale),
        stem=stem_traits(points, seg, edge_m),
        internode_lengths_m=[float(d) for d in np.diff(heights)],
        leaves=leaves,
    )
