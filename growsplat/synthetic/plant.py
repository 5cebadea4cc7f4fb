"""A procedural plant in a pot that grows over capture days, and where the pot stands each day.

Plant frame P (metres): origin at the stem base on the soil surface, +z up. The plant is a
tapered stem with leaves in a 137.5 degree phyllotaxis; each leaf is a petiole (thin tube) and a
blade, a strip swept along a midrib that bends down as the leaf grows, with a width profile and a
slight V-shaped cross-section. Colours live on the blade's parametric coordinates (s along the
midrib, w across it), so a leaf keeps its pattern and stretches as it grows.

Growth (age t in days since sowing; sigma(x) = 1 / (1 + exp(-x))):
  stem height    H(t) = H_max sigma((t - t_H) / tau_H)
  leaf k emerges at t_k (one every ``plastochron_days``, jittered), at the stem tip; its node rises
                 with the tip for ``internode_days`` and then stays: z_k(t) = H(min(t, t_k + d))
  leaf length    L_k(t) = L_max,k sigma((t - t_k - a_L) / tau_L) for t >= t_k, width = aspect_k L_k
  midrib angle   theta(s) = theta0_k - b_k s (s in 0..1), b_k = bend_k (0.3 + 0.7 L_k / L_max,k)
so structure persists: leaf k on one day is the same leaf, larger and a little more bent, later.

``organ_truth`` measures the traits of growsplat.organs (stem, internodes, each leaf's area, length,
width, orientation and insertion) on the same geometry the mesh is built from.

Every random choice comes from ``numpy.random.SeedSequence`` streams of ``GrowthParams.seed``:
one for the plant's structure, one for the capture schedule and one per day for the placement
(the dataset adds one per day for its point cloud and one per pair of days for the material flow),
one per day for the plant's motion, and those of growsplat.synthetic.realism's image effects.

Motion beyond growth (off by default): on each capture day every leaf turns about its insertion by
small offsets of its elevation and azimuth, and the whole plant sways, tilted about its stem base
(``plant_motion``). It is part of the true plant of that day: ``plant_mesh``, ``organ_truth`` and
``material_flow`` all show the moved plant; ``plant_mesh_at_age`` shows the still plant.

``material_flow`` follows material points of the plant surface from one capture to a later one.
"""

from __future__ import annotations

import dataclasses
import datetime
from dataclasses import dataclass

import numpy as np

from growsplat.geometry import make_transform, rot_z, rotvec_to_rotmat, twist_about_z
from growsplat.organs import leaf_organ_id
from growsplat.synthetic.mesh import (
    PART_LEAF,
    PART_NAMES,
    PART_PETIOLE,
    PART_POT,
    PART_SOIL,
    PART_STEM,
    Mesh,
    barycentric_points,
    concatenate,
    sample_surface_barycentric,
)

STREAM_STRUCTURE, STREAM_SCHEDULE, STREAM_PLACEMENT, STREAM_POINTS = 0, 1, 2, 3
# Its own stream, so that adding the flow's draws changed nothing else a seed gives.
STREAM_FLOW = 4
# Issue 16's realism, one stream per effect: none of the streams above changes, and one effect's
# amplitude changes no other effect's draws. The image effects' streams are used by realism.py.
STREAM_MOTION, STREAM_CAMERA, STREAM_EXPOSURE, STREAM_SENSOR, STREAM_MASK, STREAM_DRIFT, STREAM_INTRUDER = range(5, 12)


@dataclass(frozen=True)
class GrowthParams:
    """Shape, growth and placement of one synthetic plant. Lengths [m], angles [deg], times [days]."""

    seed: int = 0
    start_date: datetime.date = datetime.date(2024, 3, 4)
    first_capture_age_days: float = 12.0
    capture_gap_days: tuple[int, int] = (1, 3)
    stem_height_max_m: float = 0.40
    stem_height_mid_age_days: float = 42.0
    stem_height_tau_days: float = 12.0
    stem_radius_base_m: tuple[float, float] = (0.0025, 0.0075)
    stem_radius_top_m: float = 0.0018
    stem_lean_per_m: float = 0.08
    max_leaves: int = 16
    plastochron_days: float = 5.0
    internode_days: float = 6.0
    leaf_length_max_m: float = 0.15
    leaf_mid_age_days: float = 9.0
    leaf_tau_days: float = 3.0
    leaf_aspect: tuple[float, float] = (0.30, 0.40)
    leaf_elevation_deg: tuple[float, float] = (45.0, 65.0)
    leaf_bend_deg: tuple[float, float] = (60.0, 95.0)
    leaf_roll_deg: float = 12.0
    leaf_cross_curvature: tuple[float, float] = (0.15, 0.30)
    petiole_fraction: tuple[float, float] = (0.25, 0.40)
    petiole_elevation_deg: tuple[float, float] = (35.0, 55.0)
    leaf_quads: tuple[int, int] = (48, 12)
    pot_top_radius_m: float = 0.075
    pot_bottom_radius_m: float = 0.055
    pot_rim_height_m: float = 0.012
    pot_depth_m: float = 0.13
    soil_depth_m: float = 0.003
    placement_shift_m: float = 0.04
    # Issue 2's placement is a random yaw and a shift; a tilt (an un-levelled pot) is only for
    # sensitivity studies of registration.
    placement_tilt_deg: float = 0.0
    # Motion beyond growth on each capture day (plant_motion); 0 keeps the plant still.
    leaf_motion_deg: float = 0.0
    sway_deg: float = 0.0


# The GrowthParams fields of the plant's motion: a still plant's records leave them out.
MOTION_FIELDS = ("leaf_motion_deg", "sway_deg")


def stream_rng(params: GrowthParams, *stream: int) -> np.random.Generator:
    """The random generator of one named stream (STREAM_* and optional keys such as a day index)."""
    return np.random.default_rng(np.random.SeedSequence([params.seed, *stream]))


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.asarray(x, dtype=np.float64)))


def capture_ages_days(params: GrowthParams, days: int) -> np.ndarray:
    """Plant age [days] on each of the first ``days`` captures (gaps drawn in ``capture_gap_days``).

    The first k ages are the same whatever ``days`` is (one draw per gap, in order).
    """
    lo, hi = params.capture_gap_days
    gaps = lo + np.floor(stream_rng(params, STREAM_SCHEDULE).random(max(days - 1, 0)) * (hi - lo + 1))
    return params.first_capture_age_days + np.concatenate([[0.0], np.cumsum(gaps)])


def capture_dates(params: GrowthParams, days: int) -> list[datetime.date]:
    """Calendar dates of the first ``days`` captures, starting at ``start_date``."""
    ages = capture_ages_days(params, days)
    return [params.start_date + datetime.timedelta(days=int(round(a - ages[0]))) for a in ages]


def placement(params: GrowthParams, day_index: int) -> np.ndarray:
    """T_rig_plant of one capture: where the pot stands on the conveyor that day (4x4, metres).

    Yaw uniform in [-180, 180) deg about the plant axis, a tilt below ``placement_tilt_deg`` about
    a random horizontal axis (none by default), and a horizontal shift uniform in a disc of
    ``placement_shift_m``. The draws are the same whatever the tilt bound, so a seed's yaws and
    shifts do not depend on it.
    """
    rng = stream_rng(params, STREAM_PLACEMENT, day_index)
    yaw = np.radians(rng.uniform(-180.0, 180.0))
    tilt_axis = rng.uniform(0.0, 2.0 * np.pi)
    tilt = np.radians(rng.uniform(0.0, params.placement_tilt_deg))
    radius = params.placement_shift_m * np.sqrt(rng.random())
    direction = rng.uniform(0.0, 2.0 * np.pi)
    R = rotvec_to_rotmat(tilt * np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0.0])) @ rot_z(yaw)
    return make_transform(R, [radius * np.cos(direction), radius * np.sin(direction), 0.0])


@dataclass(frozen=True, eq=False)
class PlantMotion:
    """How the plant stands on one capture day beyond its growth (radians, frame P).

    ``leaf_elevation`` and ``leaf_azimuth`` (max_leaves,) turn each leaf as a whole about its
    insertion: its petiole and midrib rise by the elevation offset, and the leaf swings about the
    stem by the azimuth offset. ``sway`` (3,) is a horizontal rotation vector that tilts the whole
    plant (stem and leaves, not the pot) about its stem base, the origin of P.
    """

    leaf_elevation: np.ndarray
    leaf_azimuth: np.ndarray
    sway: np.ndarray


# Offsets are normal draws clipped at this many standard deviations, so that no rare tail draw
# turns a leaf into the stem or the soil.
_MOTION_CLIP_SIGMA = 2.5


def plant_motion(params: GrowthParams, day_index: int) -> PlantMotion | None:
    """The plant's motion on capture ``day_index``, drawn anew each day; None for a still plant.

    Each leaf's elevation and azimuth offsets are normal with standard deviation
    ``leaf_motion_deg``, each horizontal component of the sway normal with ``sway_deg`` (both
    clipped at 2.5 standard deviations); the draws are the same whatever the amplitudes.
    """
    if params.leaf_motion_deg == 0.0 and params.sway_deg == 0.0:
        return None
    rng = stream_rng(params, STREAM_MOTION, day_index)
    unit = lambda size: np.clip(rng.standard_normal(size), -_MOTION_CLIP_SIGMA, _MOTION_CLIP_SIGMA)  # noqa: E731
    leaf = np.radians(params.leaf_motion_deg) * unit((2, params.max_leaves))
    sway = np.radians(params.sway_deg) * np.append(unit(2), 0.0)
    return PlantMotion(leaf_elevation=leaf[0], leaf_azimuth=leaf[1], sway=sway)


@dataclass(frozen=True)
class _LeafTraits:
    """Per-leaf constants drawn once per plant (arrays of length max_leaves)."""

    emerge_age: np.ndarray
    azimuth: np.ndarray
    length_max: np.ndarray
    aspect: np.ndarray
    elevation: np.ndarray
    bend: np.ndarray
    roll: np.ndarray
    cross: np.ndarray
    petiole_fraction: np.ndarray
    petiole_elevation: np.ndarray
    base_rgb: np.ndarray
    tip_rgb: np.ndarray
    spot_centres: np.ndarray
    spot_radii: np.ndarray
    spot_rgb: np.ndarray


_SPOTS_PER_LEAF = 7


def _leaf_traits(params: GrowthParams) -> _LeafTraits:
    rng = stream_rng(params, STREAM_STRUCTURE)
    n = params.max_leaves
    u = lambda bounds, size=n: rng.uniform(*bounds, size)  # noqa: E731
    intervals = params.plastochron_days * rng.uniform(0.85, 1.15, n)
    emerge = np.concatenate([[0.0], np.cumsum(intervals[1:])])
    golden = np.radians(137.5) * np.arange(n)
    base_rgb = np.stack([u((0.12, 0.24)), u((0.36, 0.52)), u((0.06, 0.16))], axis=1)
    tip_rgb = base_rgb * u((0.9, 1.1))[:, None] + np.stack([u((0.04, 0.14)), u((0.0, 0.08)), u((0.0, 0.04))], axis=1)
    spot_kind = rng.random((n, _SPOTS_PER_LEAF)) < 0.5
    spot_rgb = np.where(spot_kind[..., None], [0.62, 0.60, 0.20], [0.18, 0.20, 0.07])
    spot_rgb = spot_rgb * rng.uniform(0.85, 1.15, (n, _SPOTS_PER_LEAF, 1))
    return _LeafTraits(
        emerge_age=emerge,
        azimuth=golden + np.radians(rng.normal(0.0, 8.0, n)),
        length_max=params.leaf_length_max_m * rng.uniform(0.8, 1.15, n),
        aspect=u(params.leaf_aspect),
        elevation=np.radians(u(params.leaf_elevation_deg)),
        bend=np.radians(u(params.leaf_bend_deg)),
        roll=np.radians(rng.uniform(-params.leaf_roll_deg, params.leaf_roll_deg, n)),
        cross=u(params.leaf_cross_curvature),
        petiole_fraction=u(params.petiole_fraction),
        petiole_elevation=np.radians(u(params.petiole_elevation_deg)),
        base_rgb=base_rgb,
        tip_rgb=tip_rgb,
        spot_centres=np.stack(
            [rng.uniform(0.1, 0.9, (n, _SPOTS_PER_LEAF)), rng.uniform(-0.8, 0.8, (n, _SPOTS_PER_LEAF))], -1
        ),
        spot_radii=rng.uniform(0.03, 0.07, (n, _SPOTS_PER_LEAF)),
        spot_rgb=spot_rgb,
    )


def _hash01(*keys: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) from integer keys (splitmix64 finaliser)."""
    h = np.zeros(np.broadcast(*keys).shape, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for key in keys:
            h = (h ^ np.asarray(key).astype(np.uint64)) * np.uint64(0x9E3779B97F4A7C15)
            h ^= h >> np.uint64(31)
            h *= np.uint64(0xBF58476D1CE4E5B9)
            h ^= h >> np.uint64(27)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def _grid_faces(rows: int, cols: int) -> np.ndarray:
    """Two triangles per quad of a (rows + 1) x (cols + 1) vertex grid stored row-major."""
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = (i * (cols + 1) + j).ravel()
    b, c, d = a + 1, a + cols + 1, a + cols + 2
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.int32)


def _part(vertices, faces, colors, part: int, leaf: int = -1) -> Mesh:
    return Mesh(
        np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
        faces,
        np.asarray(colors, dtype=np.float32).reshape(-1, 3),
        np.full(len(faces), part, dtype=np.uint8),
        np.full(len(faces), leaf, dtype=np.int32),
    )


def _tube(axis_points: np.ndarray, radii: np.ndarray, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """A tube around a polyline (rows of vertices, one ring per axis point) plus an apex closing its end."""
    tangents = np.gradient(axis_points, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    helper = np.where(np.abs(tangents[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(tangents, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(tangents, e1)
    angles = 2.0 * np.pi * np.arange(sides + 1) / sides
    ring = np.cos(angles)[None, :, None] * e1[:, None] + np.sin(angles)[None, :, None] * e2[:, None]
    vertices = axis_points[:, None] + radii[:, None, None] * ring
    rows = len(axis_points) - 1
    apex = axis_points[-1] + tangents[-1] * radii[-1]
    faces = _grid_faces(rows, sides)
    last_ring = rows * (sides + 1) + np.arange(sides)
    apex_index = (rows + 1) * (sides + 1)
    cap = np.stack([last_ring, np.full(sides, apex_index), last_ring + 1], 1)
    return np.concatenate([vertices.reshape(-1, 3), apex[None]]), np.concatenate([faces, cap]).astype(np.int32)


@dataclass(frozen=True, eq=False)
class _LeafGeometry:
    """One leaf in frame P [m]: the petiole's axis and the blade's vertex grid, meshed by
    ``_Plant.leaf`` and measured by ``_leaf_truth``.

    node (3,) is the insertion on the stem (the petiole's first axis point), petiole_axis (4, 3)
    and petiole_radius (4,) the tube's axis points and radii, midrib (ns+1, 3) the blade's w = 0
    column, blade (ns+1, nw+1, 3) its vertices at the parametric coordinates s (ns+1, 1) in 0..1
    along the midrib and w (1, nw+1) in -1..1 across it.
    """

    node: np.ndarray
    petiole_axis: np.ndarray
    petiole_radius: np.ndarray
    midrib: np.ndarray
    blade: np.ndarray
    s: np.ndarray
    w: np.ndarray


def _polyline_length(points: np.ndarray) -> float:
    """Length [m] of the polyline through the (N, 3) points."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def _leaf_truth(k: int, geometry: _LeafGeometry, petiole: Mesh, blade: Mesh) -> dict:
    """The traits of one leaf (growsplat.organs definitions; metres, degrees, frame P)."""
    faces = concatenate([petiole, blade])
    areas = faces.face_areas()
    centroid = (faces.vertices[faces.faces].mean(axis=1) * areas[:, None]).sum(0) / areas.sum()
    dx, dy, dz = centroid - geometry.node
    row_widths = np.linalg.norm(geometry.blade[:, -1] - geometry.blade[:, 0], axis=1)
    return {
        "id": leaf_organ_id(k),
        "area_m2": float(blade.face_areas().sum()),
        "length_m": _polyline_length(geometry.petiole_axis) + _polyline_length(geometry.midrib),
        "max_width_m": float(row_widths.max()),
        "inclination_deg": float(np.degrees(np.arctan2(dz, np.hypot(dx, dy)))),
        "azimuth_deg": float(np.degrees(np.arctan2(dy, dx))),
        "insertion_height_m": float(geometry.node[2]),
    }


class _Plant:
    """The plant of one ``GrowthParams`` at a given age (all lengths [m], angles [rad]), still or
    moved by a ``PlantMotion``."""

    def __init__(self, params: GrowthParams, age_days: float, motion: PlantMotion | None = None):
        self.p = params
        self.t = float(age_days)
        self.traits = _leaf_traits(params)
        self.motion = motion
        self.sway = None if motion is None else rotvec_to_rotmat(motion.sway)

    def swayed(self, mesh: Mesh) -> Mesh:
        """A plant part tilted by the day's sway about the stem base (unchanged for a still plant)."""
        return mesh if self.sway is None else mesh.transformed(make_transform(self.sway, np.zeros(3)))

    def swayed_geometry(self, geometry: _LeafGeometry) -> _LeafGeometry:
        """A leaf's geometry tilted like :meth:`swayed` tilts its meshes."""
        if self.sway is None:
            return geometry
        R = self.sway
        return dataclasses.replace(
            geometry,
            node=R @ geometry.node,
            petiole_axis=geometry.petiole_axis @ R.T,
            midrib=geometry.midrib @ R.T,
            blade=geometry.blade @ R.T,
        )

    def height_at(self, age) -> np.ndarray:
        p = self.p
        return p.stem_height_max_m * _sigmoid((np.asarray(age) - p.stem_height_mid_age_days) / p.stem_height_tau_days)

    def axis(self, z: np.ndarray) -> np.ndarray:
        """Stem axis points at heights z [m] (a slight lean along +x, fixed for the plant)."""
        z = np.asarray(z, dtype=np.float64)
        return np.stack([self.p.stem_lean_per_m * z**2, np.zeros_like(z), z], axis=-1)

    def stem_radius(self, z: np.ndarray) -> np.ndarray:
        p, H = self.p, float(self.height_at(self.t))
        lo, hi = p.stem_radius_base_m
        base = lo + (hi - lo) * H / p.stem_height_max_m
        return base + (p.stem_radius_top_m - base) * np.asarray(z) / H

    def leaf_lengths(self) -> np.ndarray:
        """(max_leaves,) blade length [m]; 0 for leaves not yet emerged."""
        p, tr = self.p, self.traits
        age = self.t - tr.emerge_age
        length = tr.length_max * _sigmoid((age - p.leaf_mid_age_days) / p.leaf_tau_days)
        return np.where(age >= 0.0, length, 0.0)

    def stem_heights(self) -> np.ndarray:
        """(25,) heights [m] of the stem's axis points (one ring of the tube each), base to top."""
        return np.linspace(0.0, float(self.height_at(self.t)), 25)

    def stem(self) -> Mesh:
        z = self.stem_heights()
        radii = self.stem_radius(z)
        vertices, faces = _tube(self.axis(z), radii, sides=12)
        frac = np.concatenate([np.repeat(z / z[-1], 13), [1.0]])[:, None]
        colors = (1.0 - frac) * np.array([0.33, 0.36, 0.16]) + frac * np.array([0.30, 0.52, 0.18])
        return self.swayed(_part(vertices, faces, colors, PART_STEM))

    def leaf_geometry(self, k: int, length: float) -> _LeafGeometry:
        """Where leaf ``k`` of blade length ``length`` [m] lies: petiole axis and blade grid in frame P,
        turned by the day's leaf motion (the sway comes after, in :meth:`leaves`)."""
        p, tr = self.p, self.traits
        growth = length / tr.length_max[k]
        node_z = float(self.height_at(min(self.t, tr.emerge_age[k] + p.internode_days)))
        motion = self.motion
        # Raising the petiole and the midrib by one angle turns the leaf rigidly about its insertion.
        lift, swing = (0.0, 0.0) if motion is None else (motion.leaf_elevation[k], motion.leaf_azimuth[k])
        phi = tr.azimuth[k] + swing
        out = np.array([np.cos(phi), np.sin(phi), 0.0])
        side = np.array([-np.sin(phi), np.cos(phi), 0.0])
        up = np.array([0.0, 0.0, 1.0])

        node = self.axis(node_z) + out * float(self.stem_radius(node_z)) * 0.8
        pe = tr.petiole_elevation[k] + lift
        petiole_dir = np.cos(pe) * out + np.sin(pe) * up
        petiole_len = tr.petiole_fraction[k] * length
        s = np.linspace(0.0, 1.0, 4)
        petiole_axis = node + s[:, None] * petiole_len * petiole_dir
        petiole_radius = (0.0006 + 0.0012 * growth) * (1.0 - 0.4 * s)

        ns, nw = p.leaf_quads
        s = np.linspace(0.0, 1.0, ns + 1)[:, None]
        w = np.linspace(-1.0, 1.0, nw + 1)[None, :]
        theta0 = tr.elevation[k] + lift - np.radians(10.0) * growth
        bend = max(tr.bend[k] * (0.3 + 0.7 * growth), 1e-6)
        theta = theta0 - bend * s
        # Closed-form integral of the unit tangent (cos theta, sin theta) along the bending midrib.
        horizontal = length * (np.sin(theta0) - np.sin(theta)) / bend
        vertical = length * (np.cos(theta) - np.cos(theta0)) / bend
        tangent = np.cos(theta)[..., None] * out + np.sin(theta)[..., None] * up
        normal = -np.sin(theta)[..., None] * out + np.cos(theta)[..., None] * up
        roll = tr.roll[k]
        across = np.cos(roll) * side + np.sin(roll) * normal
        normal = np.cross(across, tangent)
        half_width = 0.5 * tr.aspect[k] * length * np.sin(np.pi * s**0.65) ** 0.9
        midrib = petiole_axis[-1] + horizontal[..., None] * out + vertical[..., None] * up
        blade = midrib + (w * half_width)[..., None] * across + (tr.cross[k] * half_width * w**2)[..., None] * normal
        return _LeafGeometry(node, petiole_axis, petiole_radius, midrib[:, 0], blade, s, w)

    def leaf(self, k: int, geometry: _LeafGeometry) -> tuple[Mesh, Mesh]:
        """Petiole and blade meshes of leaf ``k`` (face_leaf = k)."""
        pv, pf = _tube(geometry.petiole_axis, geometry.petiole_radius, sides=6)
        petiole = _part(pv, pf, np.tile([0.36, 0.55, 0.20], (len(pv), 1)), PART_PETIOLE, k)
        ns, nw = self.p.leaf_quads
        colors = self.leaf_colors(k, geometry.s, geometry.w)
        blade = _part(geometry.blade, _grid_faces(ns, nw), colors, PART_LEAF, k)
        return petiole, blade

    def leaf_colors(self, k: int, s: np.ndarray, w: np.ndarray) -> np.ndarray:
        """(ns+1, nw+1, 3) blade colours as a function of the parametric coordinates only."""
        tr = self.traits
        sw = np.broadcast_to(s, np.broadcast(s, w).shape)
        ww = np.broadcast_to(w, sw.shape)
        rgb = (1.0 - sw[..., None]) * tr.base_rgb[k] + sw[..., None] * tr.tip_rgb[k]
        shade = 1.0 - 0.35 * np.exp(-((ww / 0.12) ** 2))
        # Secondary veins leave the midrib towards the tip: thin lines of constant s - 0.35 |w|.
        veins = np.maximum(np.cos(2.0 * np.pi * 7.0 * (sw - 0.35 * np.abs(ww))), 0.0) ** 6
        shade = shade * (1.0 - 0.22 * veins * (sw > 0.05))
        i = np.rint(sw * 1000).astype(np.int64)
        j = np.rint((ww + 1.0) * 1000).astype(np.int64)
        mottle = 0.9 + 0.2 * _hash01(np.int64(self.p.seed), np.int64(k), i, j)
        rgb = rgb * (shade * mottle)[..., None]
        for c, radius, spot in zip(tr.spot_centres[k], tr.spot_radii[k], tr.spot_rgb[k]):
            d2 = ((sw - c[0]) / radius) ** 2 + ((ww - c[1]) / (4.0 * radius)) ** 2
            weight = 0.8 * np.exp(-d2)[..., None]
            rgb = (1.0 - weight) * rgb + weight * spot
        return np.clip(rgb, 0.0, 1.0)

    def pot(self) -> list[Mesh]:
        p = self.p
        sectors, rows = 48, 6
        z = np.linspace(p.pot_rim_height_m, p.pot_rim_height_m - p.pot_depth_m, rows + 1)
        frac = (p.pot_rim_height_m - z) / p.pot_depth_m
        radius = p.pot_top_radius_m + (p.pot_bottom_radius_m - p.pot_top_radius_m) * frac
        angle = 2.0 * np.pi * np.arange(sectors + 1) / sectors
        height = np.broadcast_to(z[:, None], (rows + 1, sectors + 1))
        vertices = np.stack([radius[:, None] * np.cos(angle), radius[:, None] * np.sin(angle), height], axis=-1)
        stripe = 0.92 + 0.08 * np.cos(6.0 * angle)[None, :] * np.ones((rows + 1, 1))
        colors = stripe[..., None] * np.array([0.64, 0.34, 0.20])
        pot = _part(vertices, _grid_faces(rows, sectors), colors, PART_POT)

        rings = 8
        soil_z = -p.soil_depth_m
        taper = (p.pot_bottom_radius_m - p.pot_top_radius_m) / p.pot_depth_m
        soil_radius = p.pot_top_radius_m + taper * (p.pot_rim_height_m - soil_z)
        r = np.linspace(0.0, soil_radius, rings + 1)
        soil_vertices = np.stack(
            [r[:, None] * np.cos(angle), r[:, None] * np.sin(angle), np.full((rings + 1, sectors + 1), soil_z)], axis=-1
        )
        grain = _hash01(np.int64(self.p.seed), np.arange(rings + 1)[:, None], np.arange(sectors + 1)[None, :])
        soil_colors = (0.8 + 0.4 * grain)[..., None] * np.array([0.26, 0.18, 0.11])
        soil = _part(soil_vertices, _grid_faces(rings, sectors), soil_colors, PART_SOIL)
        return [pot, soil]

    def leaves(self) -> list[tuple[int, _LeafGeometry, Mesh, Mesh]]:
        """(k, geometry, petiole, blade) of every emerged leaf, in order of emergence."""
        lengths = self.leaf_lengths()
        out = []
        for k in np.flatnonzero(lengths > 0.0):
            geometry = self.leaf_geometry(int(k), float(lengths[k]))
            # Meshed before the sway and tilted after, so that the sway moves the tissue rigidly.
            petiole, blade = self.leaf(int(k), geometry)
            out.append((int(k), self.swayed_geometry(geometry), self.swayed(petiole), self.swayed(blade)))
        return out

    def mesh(self) -> Mesh:
        leaves = [m for _, _, petiole, blade in self.leaves() for m in (petiole, blade)]
        return concatenate([self.stem(), *leaves, *self.pot()])

    def organ_truth(self) -> dict:
        """The traits of growsplat.organs for this plant (frame P, metres, degrees); see organ_truth."""
        stem = self.stem()
        leaves = self.leaves()
        z = self.stem_heights()
        records = [_leaf_truth(k, geometry, petiole, blade) for k, geometry, petiole, blade in leaves]
        insertion = np.sort([r["insertion_height_m"] for r in records])
        plant = concatenate([stem] + [m for _, _, petiole, blade in leaves for m in (petiole, blade)])
        return {
            "plant_height_m": plant_height_m(plant),
            "leaf_count": len(records),
            "total_leaf_area_m2": float(sum(r["area_m2"] for r in records)),
            "stem": {
                "length_m": _polyline_length(self.axis(z)),
                "base_diameter_m": 2.0 * float(self.stem_radius(0.0)),
            },
            "internode_lengths_m": np.diff(insertion).tolist(),
            "leaves": records,
        }


def _capture_plant(params: GrowthParams, day_index: int) -> _Plant:
    """The plant as captured on ``day_index``: its age that day, moved by that day's motion."""
    return _Plant(params, capture_ages_days(params, day_index + 1)[-1], plant_motion(params, day_index))


def plant_mesh(params: GrowthParams, day_index: int) -> Mesh:
    """The plant, its pot and the soil on capture ``day_index`` (0-based), in the plant frame P [m],
    moved by that day's ``plant_motion`` (none by default)."""
    if day_index < 0:
        raise ValueError(f"plant_mesh: day_index must be >= 0, got {day_index}")
    return _capture_plant(params, day_index).mesh()


def plant_mesh_at_age(params: GrowthParams, age_days: float) -> Mesh:
    """The plant, its pot and the soil at any age [days] (between captures too), in the plant frame P [m].

    The still plant: the motion is drawn per capture day and has no value between captures, so a
    moving plant's capture (``plant_mesh``) differs from this at its own age by that day's motion.
    """
    return _Plant(params, age_days).mesh()


def motion_yaw(params: GrowthParams, day_index: int) -> float:
    """The rigid part of a capture's motion that a registration of the plant alone can see [rad].

    The rotation about the stem base (the origin of P; the base does not move) that best carries
    the still plant of that age onto the moved one, area-weighted least squares over their
    corresponding plant faces' centroids s -> m (Kabsch without centring: R = V diag(1, 1, d) U^T of
    H = sum a s m^T = U S V^T); returned is its turn about the stem (geometry.twist_about_z), its tilt
    being the sway's. The leaves' azimuth offsets do not average out on a plant of a few leaves and
    the pot is not in the plant's clouds, so this, not 0, is the turn a right answer shows.
    0.0 for a still plant.
    """
    if plant_motion(params, day_index) is None:
        return 0.0
    age = float(capture_ages_days(params, day_index + 1)[day_index])
    moved, still = plant_mesh(params, day_index).plant_only(), plant_mesh_at_age(params, age).plant_only()
    m, s = moved.vertices[moved.faces].mean(axis=1), still.vertices[still.faces].mean(axis=1)
    U, _, Vt = np.linalg.svd((s * still.face_areas()[:, None]).T @ m)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return twist_about_z(Vt.T @ np.diag([1.0, 1.0, d]) @ U.T)


def stance(T_rig_plant: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Where a plant itself stands (4x4): its pot's placement T_rig_plant turned about the stem by
    the day's :func:`motion_yaw` ``yaw_rad``; a right registration between two days maps one day's
    stance onto the other's."""
    return T_rig_plant @ make_transform(rot_z(yaw_rad), np.zeros(3))


def organ_truth(params: GrowthParams, day_index: int) -> dict:
    """Organ-level ground truth of capture ``day_index`` in frame P (metres, degrees).

    The traits of growsplat.organs, measured on the very geometry the mesh is built from::

        {"plant_height_m", "leaf_count", "total_leaf_area_m2",
         "stem": {"length_m", "base_diameter_m"}, "internode_lengths_m": [...],
         "leaves": [{"id", "area_m2", "length_m", "max_width_m", "inclination_deg",
                     "azimuth_deg", "insertion_height_m"}, ...]}

    For this generator: stem length is the length of the stem's axis polyline from z = 0 to H;
    leaf area is the blade's mesh area (petiole excluded; the leaves sum to ``leaf_area_m2``);
    leaf length is the petiole's plus the length of the blade's midrib polyline (the w = 0
    column of the blade grid); max width is the largest distance between the w = -1 and w = +1
    vertices of one blade row (constant s); the insertion is the petiole's first axis point;
    inclination and azimuth are those of the area-weighted centroid of the leaf's faces (petiole
    and blade) seen from the insertion. Leaves are in id order, emerged leaves only. All of it is
    measured on the day's moved plant (``plant_motion``), like ``plant_mesh``.
    """
    if day_index < 0:
        raise ValueError(f"organ_truth: day_index must be >= 0, got {day_index}")
    return _capture_plant(params, day_index).organ_truth()


def material_flow(
    params: GrowthParams, older_day_index: int, newer_day_index: int, n: int, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """Ground-truth motion of ``n`` material points of the plant from capture ``older_day_index`` to
    capture ``newer_day_index`` >= ``older_day_index`` (0-based), both in the plant frame P [m].

    A material point is a piece of tissue named by its organ and its material coordinates, which
    are the organ's parametric coordinates: the stem's by the fraction of its height and the angle
    around its axis, a petiole's by the fraction along its axis and the angle around it, a blade's
    by (s, w) (s in 0..1 along the midrib, w in -1..1 across it; the blade's colours are a function
    of them). Each organ is meshed over these coordinates with the same topology on every day, so a
    material point is a face of an organ with barycentric weights, and the same weights on the same
    face of that organ on the newer day's mesh are the same material. Faces are matched by their
    organ part (``face_part``, ``face_leaf``) and their order within it.

    On a moving plant (``plant_motion``) both days are the moved plants of their own days, so the
    flow carries the motion between the captures as well as the growth.

    A known simplification of the generator follows: the stem stretches uniformly with its height
    (a material point at half the height stays at half the height), while a leaf's insertion stops
    rising ``internode_days`` after the leaf emerged, so the stem's material slides up past the
    insertions of grown leaves (in a real plant a grown internode stays with its nodes).

    Returns ``points`` (n, 3) float64 [m, P]: samples uniform over the area of the older day's plant
    (stem, petioles and blades; not the pot or the soil), drawn from ``rng`` as by
    :func:`growsplat.synthetic.mesh.sample_surface_barycentric`; ``moved`` (n, 3) float64 [m, P]:
    the same material points on the newer day (not area-uniform there: they follow the growth);
    ``organ`` (n,) int32: the organ id of each point (``Mesh.face_organ``, growsplat.organs).
    """
    if not 0 <= older_day_index <= newer_day_index:
        raise ValueError(
            f"material_flow: need 0 <= older_day_index <= newer_day_index, got {older_day_index} and {newer_day_index}"
        )
    older, newer = plant_mesh(params, older_day_index), plant_mesh(params, newer_day_index)
    faces, weights = sample_surface_barycentric(older, n, rng, plant_only=True)
    return {
        "points": barycentric_points(older, faces, weights),
        "moved": barycentric_points(newer, _same_material_faces(older, newer)[faces], weights),
        "organ": older.face_organ()[faces],
    }


def _same_material_faces(older: Mesh, newer: Mesh) -> np.ndarray:
    """(F_older,) int64: for each face of ``older``, the index of the face of ``newer`` over the same
    material coordinates (the same rank among the faces of the same part and leaf)."""
    stride = 2 + int(max(older.face_leaf.max(initial=-1), newer.face_leaf.max(initial=-1)))
    key_old, key_new = (m.face_part.astype(np.int64) * stride + m.face_leaf + 1 for m in (older, newer))
    order_old, order_new = np.argsort(key_old, kind="stable"), np.argsort(key_new, kind="stable")
    sorted_old, sorted_new = key_old[order_old], key_new[order_new]
    groups, count_old = np.unique(sorted_old, return_counts=True)
    first_new = np.searchsorted(sorted_new, groups, side="left")
    count_new = np.searchsorted(sorted_new, groups, side="right") - first_new
    mismatched = np.flatnonzero(count_old != count_new)
    if len(mismatched):
        g = mismatched[0]
        part, leaf = divmod(int(groups[g]), stride)
        owner = f"leaf {leaf - 1}" if leaf > 0 else "the plant"
        raise ValueError(
            f"material_flow: {owner} has {count_old[g]} {PART_NAMES[part]} faces on the older day and "
            f"{count_new[g]} on the newer one; an organ must keep its mesh topology from day to day"
        )
    # Rank of each (sorted) older face within its group, then the face of that rank in the newer group.
    rank = np.arange(len(sorted_old)) - np.repeat(np.searchsorted(sorted_old, groups, side="left"), count_old)
    matched = np.empty(len(older.faces), dtype=np.int64)
    matched[order_old] = order_new[np.repeat(first_new, count_old) + rank]
    return matched


def leaf_count(params: GrowthParams, day_index: int) -> int:
    """Number of leaves that have emerged by capture ``day_index``."""
    return int(np.count_nonzero(_Plant(params, capture_ages_days(params, day_index + 1)[-1]).leaf_lengths() > 0.0))


def plant_height_m(mesh: Mesh) -> float:
    """Height of the plant's highest point above the soil surface (z = 0 of frame P) [m]."""
    return float(mesh.vertices[np.unique(mesh.faces[mesh.plant_faces]), 2].max())


def leaf_area_m2(mesh: Mesh) -> float:
    """One-sided area of all leaf blades [m^2]."""
    return float(mesh.face_areas()[mesh.face_part == PART_LEAF].sum())
