"""Point clouds on disk: PLY (ascii or binary) and XYZ / XYZRGB text, in any length unit.

Text: one point a line, ``x y z`` or ``x y z r g b`` (more columns are ignored), separated by
spaces, tabs or commas; ``#`` starts a comment. Colours above 1 are read as 0..255. PLY: a
``vertex`` element with x y z and optional red green blue (uchar 0..255 or float 0..1) and
nx ny nz. Written PLYs are binary little-endian with float64 coordinates, uchar colours and float32
normals, written atomically. Labelled clouds (segmentations, the generator's truth) add an int32
``organ`` property per point (ids of growsplat.organs) and store float32 coordinates.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from growsplat.cloud import Cloud
from growsplat.io.atomic import atomic_path

TEXT_SUFFIXES = (".xyz", ".xyzrgb", ".txt", ".pts", ".csv", ".asc")


class CloudFileError(ValueError):
    """A cloud file is missing, unreadable or not in a supported layout; the message names the file."""


def _colors01(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb / 255.0 if rgb.size and rgb.max() > 1.0 else rgb


def read_cloud(path: str | os.PathLike) -> Cloud:
    """Read a PLY or XYZ[RGB] text cloud (see module doc)."""
    path = Path(path)
    if not path.is_file():
        raise CloudFileError(f"{path}: no such file (expected a .ply or an x y z [r g b] text file)")
    if path.suffix.lower() == ".ply":
        return _read_ply(path)
    try:
        text = path.read_text().replace(",", " ")
        rows = [line.split("#", 1)[0].split() for line in text.splitlines()]
        rows = [r for r in rows if r]
        if not rows:
            raise CloudFileError(f"{path}: holds no points")
        width = min((len(r) for r in rows), default=0)
        if width < 3:
            raise CloudFileError(f"{path}: needs at least 3 columns (x y z) on every line")
        data = np.array([r[: 6 if width >= 6 else 3] for r in rows], dtype=np.float64)
    except (UnicodeDecodeError, ValueError) as error:
        if isinstance(error, CloudFileError):
            raise
        raise CloudFileError(f"{path}: not an x y z [r g b] text cloud ({error})") from None
    colors = _colors01(data[:, 3:6]) if data.shape[1] >= 6 else None
    try:
        return Cloud(data[:, :3], colors)
    except ValueError as error:
        raise CloudFileError(f"{path}: {error}") from None


def _read_ply(path: Path) -> Cloud:
    return _cloud_from_vertex(path, _read_ply_vertex(path))


def _read_ply_vertex(path: Path) -> np.ndarray:
    """The structured array of a PLY's ``vertex`` element."""
    from plyfile import PlyData

    try:
        vertex = PlyData.read(str(path))["vertex"].data
    except Exception as error:  # plyfile raises several types for malformed files
        raise CloudFileError(f"{path}: not a readable PLY with a vertex element ({error})") from None
    if not all(a in vertex.dtype.names for a in "xyz"):
        raise CloudFileError(f"{path}: the vertex element has no x y z properties")
    return vertex


def _cloud_from_vertex(path: Path, vertex: np.ndarray) -> Cloud:
    names = vertex.dtype.names
    points = np.stack([vertex[a] for a in "xyz"], axis=1).astype(np.float64)
    colors = normals = None
    if all(c in names for c in ("red", "green", "blue")):
        raw = np.stack([vertex[c] for c in ("red", "green", "blue")], axis=1)
        colors = raw / 255.0 if np.issubdtype(raw.dtype, np.integer) else _colors01(raw)
    if all(c in names for c in ("nx", "ny", "nz")):
        normals = np.stack([vertex[c] for c in ("nx", "ny", "nz")], axis=1).astype(np.float64)
        length = np.linalg.norm(normals, axis=1)
        normals = normals / np.maximum(length, 1e-300)[:, None] if (length > 0).all() else None
    try:
        return Cloud(points, colors, normals)
    except ValueError as error:
        raise CloudFileError(f"{path}: {error}") from None


def _vertex_array(cloud: Cloud, coordinate: str, extra: tuple[tuple[str, str], ...] = ()) -> np.ndarray:
    """The PLY vertex records of ``cloud``: x y z of dtype ``coordinate``, uchar colours and float32
    normals when present, then the ``extra`` fields (left for the caller to fill)."""
    fields = [("x", coordinate), ("y", coordinate), ("z", coordinate)]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if cloud.normals is not None:
        fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    data = np.empty(len(cloud), dtype=fields + list(extra))
    for i, a in enumerate("xyz"):
        data[a] = cloud.points[:, i]
    if cloud.colors is not None:
        rgb = np.clip(np.round(np.asarray(cloud.colors) * 255.0), 0, 255).astype(np.uint8)
        data["red"], data["green"], data["blue"] = rgb.T
    if cloud.normals is not None:
        data["nx"], data["ny"], data["nz"] = np.asarray(cloud.normals, dtype=np.float32).T
    return data


def _write_vertex_ply(path: str | os.PathLike, data: np.ndarray) -> None:
    from plyfile import PlyData, PlyElement

    with atomic_path(path, suffix=".ply") as tmp:
        PlyData([PlyElement.describe(data, "vertex")], text=False).write(str(tmp))


def write_cloud_ply(path: str | os.PathLike, cloud: Cloud) -> None:
    """Write ``cloud`` as a binary PLY (points, colours and normals when present), atomically."""
    _write_vertex_ply(path, _vertex_array(cloud, "f8"))


def write_labelled_cloud_ply(path: str | os.PathLike, cloud: Cloud, organ: np.ndarray) -> None:
    """Write ``cloud`` with a per-point int32 ``organ`` property (ids of growsplat.organs), atomically.

    Binary PLY: float32 x y z [m] (the precision of a rig's point cloud, so the points are those of
    the cloud it labels), uchar colours and float32 normals when present, then ``organ``.
    """
    organ = np.asarray(organ)
    if organ.shape != (len(cloud),) or not np.issubdtype(organ.dtype, np.integer):
        raise ValueError(
            f"write_labelled_cloud_ply: organ must be ({len(cloud)},) integers, got {organ.dtype} {organ.shape}"
        )
    data = _vertex_array(cloud, "f4", (("organ", "i4"),))
    data["organ"] = organ
    _write_vertex_ply(path, data)


def read_labelled_cloud_ply(path: str | os.PathLike) -> tuple[Cloud, np.ndarray]:
    """A labelled cloud: any PLY whose vertex element has x y z and an integer ``organ`` property
    (colours and normals optional, as in :func:`read_cloud`). Returns the cloud and (N,) int32 organ
    ids, in the file's order."""
    path = Path(path)
    if not path.is_file():
        raise CloudFileError(f"{path}: no such file (expected a PLY with x y z and an organ property)")
    vertex = _read_ply_vertex(path)
    if "organ" not in vertex.dtype.names or not np.issubdtype(vertex["organ"].dtype, np.integer):
        raise CloudFileError(f"{path}: the vertex element has no integer organ property")
    return _cloud_from_vertex(path, vertex), vertex["organ"].astype(np.int32)
