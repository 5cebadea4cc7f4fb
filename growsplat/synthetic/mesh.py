"""Triangle meshes with vertex colours and part labels, area-weighted surface sampling and PLY files.

The synthetic plant, its pot and the soil are one mesh; every face carries a part label so that
callers pick the plant alone (masks, point clouds, leaf area) or everything (rendering).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from growsplat.organs import STEM, UNASSIGNED, leaf_organ_id

PART_STEM, PART_PETIOLE, PART_LEAF, PART_POT, PART_SOIL = range(5)
PART_NAMES = ("stem", "petiole", "leaf", "pot", "soil")
PLANT_PARTS = (PART_STEM, PART_PETIOLE, PART_LEAF)


@dataclass(frozen=True, eq=False)
class Mesh:
    """Vertices (V, 3) float64 [m], faces (F, 3) int32, vertex colours (V, 3) float32 in 0..1.

    ``face_part`` (F,) uint8 is one of the PART_* labels; ``face_leaf`` (F,) int32 is the leaf index
    (0 = first leaf to emerge) of leaf and petiole faces and -1 for the others, the same for a leaf
    on every day.
    """

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    face_part: np.ndarray
    face_leaf: np.ndarray

    def __post_init__(self):
        v, f = self.vertices, self.faces
        if v.ndim != 2 or v.shape[1] != 3 or self.colors.shape != v.shape:
            raise ValueError(f"Mesh: vertices {v.shape} and colours {self.colors.shape} must both be (V, 3)")
        if f.ndim != 2 or f.shape[1] != 3 or self.face_part.shape != (len(f),) or self.face_leaf.shape != (len(f),):
            raise ValueError(
                f"Mesh: faces {f.shape} must be (F, 3) with face_part {self.face_part.shape} and "
                f"face_leaf {self.face_leaf.shape} of shape (F,)"
            )
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"Mesh: face indices must lie in [0, {len(v)})")

    @property
    def plant_faces(self) -> np.ndarray:
        """(F,) bool: faces of the plant itself (stem, petioles, leaves), not pot or soil."""
        return np.isin(self.face_part, PLANT_PARTS)

    def face_organ(self) -> np.ndarray:
        """(F,) int32 organ id of each face (growsplat.organs): STEM for the stem, the leaf's id for
        its petiole and blade faces, UNASSIGNED for pot and soil."""
        organ = np.full(len(self.faces), UNASSIGNED, dtype=np.int32)
        organ[self.face_part == PART_STEM] = STEM
        leafy = np.isin(self.face_part, (PART_PETIOLE, PART_LEAF))
        # A lookup table of leaf_organ_id keeps the numbering in growsplat.organs alone.
        leaf_ids = np.array([leaf_organ_id(k) for k in range(int(self.face_leaf.max(initial=-1)) + 1)])
        organ[leafy] = leaf_ids[self.face_leaf[leafy]]
        return organ

    def face_areas(self) -> np.ndarray:
        """(F,) triangle areas [m^2]."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit normals by the right-hand rule over (v0, v1, v2); zero for degenerate faces."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def select_faces(self, keep: np.ndarray) -> "Mesh":
        """The sub-mesh of the faces picked by a boolean mask, with unused vertices dropped."""
        faces = self.faces[keep]
        used, inverse = np.unique(faces, return_inverse=True)
        return Mesh(
            self.vertices[used],
            inverse.reshape(faces.shape).astype(np.int32),
            self.colors[used],
            self.face_part[keep],
            self.face_leaf[keep],
        )

    def plant_only(self) -> "Mesh":
        """The plant without pot and soil."""
        return self.select_faces(self.plant_faces)

    def transformed(self, T: np.ndarray) -> "Mesh":
        """The mesh moved by the rigid 4x4 transform T (T_new_old)."""
        vertices = self.vertices @ T[:3, :3].T + T[:3, 3]
        return Mesh(vertices, self.faces, self.colors, self.face_part, self.face_leaf)


def concatenate(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all the given meshes (face indices shifted)."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]).astype(np.int32),
        np.concatenate([m.colors for m in meshes]).astype(np.float32),
        np.concatenate([m.face_part for m in meshes]),
        np.concatenate([m.face_leaf for m in meshes]),
    )


def sample_surface(
    mesh: Mesh, n: int, rng: np.random.Generator, plant_only: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` points uniformly distributed over the surface (area-weighted faces, uniform inside a face).

    Returns points (n, 3) [m, mesh frame], colours (n, 3) float32 interpolated from the vertices
    and unit face normals (n, 3) (winding orientation; leaves are two-sided, so the sign is arbitrary).
    Uniform point in a triangle: p = (1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b + sqrt(r1) r2 c
    (Osada et al. 2002, "Shape distributions", eq. 1).
    """
    points, colors, normals, _ = sample_surface_with_faces(mesh, n, rng, plant_only)
    return points, colors, normals


def sample_surface_with_faces(
    mesh: Mesh, n: int, rng: np.random.Generator, plant_only: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`sample_surface` plus the (n,) int64 index into ``mesh.faces`` of each sample's face
    (the same random draws, so the same points for the same generator state)."""
    picked, weights = sample_surface_barycentric(mesh, n, rng, plant_only)
    points = barycentric_points(mesh, picked, weights)
    return points, barycentric_colors(mesh, picked, weights), mesh.face_normals()[picked], picked


def sample_surface_barycentric(
    mesh: Mesh, n: int, rng: np.random.Generator, plant_only: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """The random draws of :func:`sample_surface`: ``n`` samples uniform over the surface as faces
    and barycentric weights, without evaluating them (the same generator state gives the same
    samples as :func:`sample_surface`).

    Returns face_ids (n,) int64 into ``mesh.faces`` (area-weighted; plant faces only unless
    ``plant_only`` is False) and weights (n, 3) float64 over each face's corners (v0, v1, v2),
    non-negative and summing to 1; :func:`barycentric_points` turns them into points.
    """
    keep = mesh.plant_faces if plant_only else np.ones(len(mesh.faces), dtype=bool)
    face_ids = np.flatnonzero(keep)
    areas = mesh.face_areas()[face_ids]
    total = areas.sum()
    if total <= 0.0:
        raise ValueError("sample_surface: the mesh has no surface area to sample (no plant faces?)")
    cumulative = np.cumsum(areas) / total
    picked = face_ids[np.minimum(np.searchsorted(cumulative, rng.random(n), side="right"), len(face_ids) - 1)]
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    weights = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    return picked, weights


def barycentric_points(mesh: Mesh, face_ids: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n, 3) float64 points [m, mesh frame] at barycentric ``weights`` (n, 3) over the corners
    (v0, v1, v2) of the faces ``face_ids`` (n,)."""
    return np.einsum("nk,nkd->nd", weights, mesh.vertices[mesh.faces[face_ids]])


def barycentric_colors(mesh: Mesh, face_ids: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n, 3) float32 vertex colours interpolated like :func:`barycentric_points` (in float64)."""
    corners = mesh.colors[mesh.faces[face_ids]].astype(np.float64)
    return np.einsum("nk,nkd->nd", weights, corners).astype(np.float32)


def _to_uint8(colors: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(colors) * 255.0), 0, 255).astype(np.uint8)


def write_mesh_ply(path: str | os.PathLike, mesh: Mesh) -> None:
    """Binary PLY: float64 vertex positions [m] with uchar colours; faces with their ``part`` label
    (0 stem, 1 petiole, 2 leaf, 3 pot, 4 soil) and ``leaf`` index. Written atomically."""
    from plyfile import PlyData, PlyElement

    from growsplat.io.atomic import atomic_path

    vertex = np.empty(
        len(mesh.vertices),
        dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1")],
    )
    for i, axis in enumerate("xyz"):
        vertex[axis] = mesh.vertices[:, i]
    for i, channel in enumerate(("red", "green", "blue")):
        vertex[channel] = _to_uint8(mesh.colors[:, i])
    face = np.empty(len(mesh.faces), dtype=[("vertex_indices", "i4", (3,)), ("part", "u1"), ("leaf", "i4")])
    face["vertex_indices"] = mesh.faces
    face["part"] = mesh.face_part
    face["leaf"] = mesh.face_leaf
    data = PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(face, "face")])
    with atomic_path(path) as tmp:
        data.write(str(tmp))


def read_mesh_ply(path: str | os.PathLike) -> Mesh:
    """A mesh written by :func:`write_mesh_ply` (colours come back quantised to 1/255)."""
    from plyfile import PlyData

    data = PlyData.read(str(path))
    vertex, face = data["vertex"], data["face"]
    return Mesh(
        np.stack([vertex[a] for a in "xyz"], axis=1).astype(np.float64),
        np.stack(face["vertex_indices"]).astype(np.int32),
        (np.stack([vertex[c] for c in ("red", "green", "blue")], axis=1) / 255.0).astype(np.float32),
        np.asarray(face["part"], dtype=np.uint8),
        np.asarray(face["leaf"], dtype=np.int32),
    )


def write_points_ply(path: str | os.PathLike, points: np.ndarray, colors: np.ndarray) -> None:
    """Binary PLY of float32 points [m] with uchar colours (the layout of a rig's point cloud), atomic."""
    from plyfile import PlyData, PlyElement

    from growsplat.io.atomic import atomic_path

    vertex = np.empty(
        len(points),
        dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")],
    )
    for i, axis in enumerate("xyz"):
        vertex[axis] = points[:, i]
    for i, channel in enumerate(("red", "green", "blue")):
        vertex[channel] = _to_uint8(colors[:, i])
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(vertex, "vertex")]).write(str(tmp))
