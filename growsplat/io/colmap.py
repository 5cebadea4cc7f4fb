"""COLMAP sparse models: cameras, images and points3D, binary (``*.bin``) or text (``*.txt``).

COLMAP's conventions: an image's pose is the unit quaternion (qw, qx, qy, qz) and translation t of
world-to-camera, p_cam = R(q) p_world + t, camera axes as OpenCV (x right, y down, z forward), world
units whatever the reconstruction used; pixel coordinates put the image *corner* at (0, 0), so the
cx, cy returned by :func:`opencv_intrinsics` are COLMAP's minus 0.5 (our convention: camera.py).

Binary layouts (COLMAP's ``Write*Binary``, little-endian):

- cameras.bin: uint64 count; per camera int32 id, int32 model id, uint64 width, uint64 height,
  float64 params[n(model)];
- images.bin: uint64 count; per image int32 id, float64 qw qx qy qz, float64 tx ty tz, int32 camera
  id, the name (bytes up to a NUL), uint64 n2D, n2D x (float64 x, float64 y, int64 point3D id);
- points3D.bin: uint64 count; per point uint64 id, float64 x y z, uint8 r g b, float64 error,
  uint64 track length L, L x (int32 image id, int32 point2D index).

Text files hold the same fields, one camera or point a line; an image takes two lines (the second,
its 2D points, may be empty); lines starting with '#' are comments.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import make_transform, quat_to_rotmat

# COLMAP's camera models: id -> (name, number of parameters).
CAMERA_MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
                 4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5),
                 8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12)}  # fmt: skip
_PARAMS = {name: n for name, n in CAMERA_MODELS.values()}
# The models whose projection is OPENCV's radial-tangential one with some coefficients zero.
SUPPORTED_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")
MODEL_FILES = ("cameras", "images", "points3D")


class ColmapError(ValueError):
    """A COLMAP file is missing, unreadable or holds what growsplat cannot use; the message names it."""


@dataclass(frozen=True)
class ColmapCamera:
    """One COLMAP camera: model name, image size [px] and the model's parameters (COLMAP's order)."""

    camera_id: int
    model: str
    width: int
    height: int
    params: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class ColmapImage:
    """One registered image: quaternion (w, x, y, z) and translation of world-to-camera, its camera, file name."""

    image_id: int
    qvec: np.ndarray
    tvec: np.ndarray
    camera_id: int
    name: str

    @property
    def T_cam_world(self) -> np.ndarray:
        """4x4 world-to-camera (OpenCV axes, the model's units)."""
        return make_transform(quat_to_rotmat(np.asarray(self.qvec, dtype=np.float64)[None])[0], self.tvec)


@dataclass(frozen=True, eq=False)
class ColmapModel:
    """A sparse model: cameras by id, images in id order, the points (None without a points3D file)."""

    cameras: dict[int, ColmapCamera]
    images: tuple[ColmapImage, ...]
    points: Cloud | None


def find_model(folder: Path) -> Path | None:
    """The model folder at ``folder``, ``folder/sparse/0`` or ``folder/sparse`` (the first holding
    cameras and images as .bin or .txt), or None."""
    folder = Path(folder)
    for candidate in (folder, folder / "sparse" / "0", folder / "sparse"):
        if any(all((candidate / f"{n}{ext}").is_file() for n in MODEL_FILES[:2]) for ext in (".bin", ".txt")):
            return candidate
    return None


def read_model(folder: Path) -> ColmapModel:
    """The model in ``folder``: binary when cameras.bin is there, else text; points3D optional."""
    folder = Path(folder)
    ext = ".bin" if (folder / "cameras.bin").is_file() else ".txt"
    readers = {".bin": (read_cameras_bin, read_images_bin, read_points3d_bin),
               ".txt": (read_cameras_txt, read_images_txt, read_points3d_txt)}[ext]  # fmt: skip
    paths = [folder / f"{n}{ext}" for n in MODEL_FILES]
    for path in paths[:2]:
        if not path.is_file():
            raise ColmapError(f"{path}: not found; a COLMAP model needs cameras{ext} and images{ext}")
    points = readers[2](paths[2]) if paths[2].is_file() else None
    return ColmapModel(readers[0](paths[0]), readers[1](paths[1]), points)


def opencv_intrinsics(camera: ColmapCamera, where: str) -> tuple[float, float, float, float, dict[str, float]]:
    """(fx, fy, cx, cy [px, pixel-centre convention], OPENCV coefficients k1..k4, p1, p2) of a camera
    of one of :data:`SUPPORTED_MODELS`; ColmapError naming ``where`` for any other model."""
    p = camera.params
    d = dict.fromkeys(("k1", "k2", "k3", "k4", "p1", "p2"), 0.0)
    if camera.model == "SIMPLE_PINHOLE":
        fx = fy = p[0]
        cx, cy = p[1], p[2]
    elif camera.model == "PINHOLE":
        fx, fy, cx, cy = p
    elif camera.model in ("SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        d["k1"] = p[3]
        d["k2"] = p[4] if camera.model == "RADIAL" else 0.0
    elif camera.model == "OPENCV":
        fx, fy, cx, cy = p[:4]
        d.update(k1=p[4], k2=p[5], p1=p[6], p2=p[7])
    else:
        raise ColmapError(f"{where}: camera {camera.camera_id} has model {camera.model}, which growsplat does not "
                          f"import (supported: {', '.join(SUPPORTED_MODELS)}); undistort the model with "
                          "`colmap image_undistorter` and import its PINHOLE output")  # fmt: skip
    return float(fx), float(fy), float(cx) - 0.5, float(cy) - 0.5, {k: float(v) for k, v in d.items()}


# ------------------------------------------------------------------------------------------ binary
class _Reader:
    """Sequential little-endian reads from a file's bytes; struct errors name the file."""

    def __init__(self, path: Path, what: str):
        self.path, self.what = Path(path), what
        try:
            self.raw = self.path.read_bytes()
        except OSError as e:
            raise ColmapError(f"{path}: cannot read ({e.strerror})") from e
        self.offset = 0

    def take(self, fmt: str) -> tuple:
        try:
            values = struct.unpack_from("<" + fmt, self.raw, self.offset)
        except struct.error as e:
            raise ColmapError(f"{self.path}: truncated or not a COLMAP {self.what} ({e})") from e
        self.offset += struct.calcsize("<" + fmt)
        return values

    def name(self) -> str:
        end = self.raw.find(b"\0", self.offset)
        if end < 0:
            raise ColmapError(f"{self.path}: truncated or not a COLMAP {self.what} (unterminated image name)")
        text = self.raw[self.offset : end].decode("utf-8", errors="replace")
        self.offset = end + 1
        return text

    def done(self, count: int) -> None:
        if self.offset != len(self.raw):
            raise ColmapError(f"{self.path}: {len(self.raw) - self.offset} trailing bytes after {count} entries; "
                              f"not a COLMAP {self.what}")  # fmt: skip


def _camera(path: Path, camera_id: int, model: str, width: int, height: int, params) -> ColmapCamera:
    if width <= 0 or height <= 0 or not np.all(np.isfinite(params)):
        raise ColmapError(f"{path}: camera {camera_id} has a bad size {width}x{height} or non-finite parameters")
    return ColmapCamera(camera_id, model, width, height, tuple(float(v) for v in params))


def read_cameras_bin(path: Path) -> dict[int, ColmapCamera]:
    """Cameras of a ``cameras.bin``, by id."""
    r = _Reader(path, "cameras.bin")
    (count,) = r.take("Q")
    cameras = {}
    for _ in range(count):
        camera_id, model_id, width, height = r.take("iiQQ")
        if model_id not in CAMERA_MODELS:
            raise ColmapError(f"{path}: camera {camera_id} has unknown model id {model_id} "
                              f"(known: {', '.join(f'{k} {n}' for k, (n, _) in CAMERA_MODELS.items())})")  # fmt: skip
        model, n = CAMERA_MODELS[model_id]
        cameras[camera_id] = _camera(Path(path), camera_id, model, width, height, r.take(f"{n}d"))
    r.done(count)
    return cameras


def read_images_bin(path: Path) -> tuple[ColmapImage, ...]:
    """Registered images of an ``images.bin``, in id order (their 2D points are skipped)."""
    r = _Reader(path, "images.bin")
    (count,) = r.take("Q")
    images = []
    for _ in range(count):
        image_id, *pose, camera_id = r.take("i7di")
        name = r.name()
        (n2d,) = r.take("Q")
        r.take(f"{3 * n2d}d")  # x, y, point id: same size as 3 doubles
        images.append(ColmapImage(image_id, np.array(pose[:4]), np.array(pose[4:]), camera_id, name))
    r.done(count)
    return tuple(sorted(images, key=lambda i: i.image_id))


def read_points3d_bin(path: Path) -> Cloud:
    """Positions (model units) and colours (0..1) of a ``points3D.bin``."""
    r = _Reader(path, "points3D.bin")
    (count,) = r.take("Q")
    xyz, rgb = np.empty((count, 3)), np.empty((count, 3), dtype=np.uint8)
    for i in range(count):
        _, x, y, z, red, green, blue, _, track = r.take("Q3d3BdQ")
        xyz[i], rgb[i] = (x, y, z), (red, green, blue)
        r.offset += 8 * track
    if r.offset > len(r.raw):
        raise ColmapError(f"{path}: truncated or not a COLMAP points3D.bin (a track runs past the end)")
    r.done(count)
    return _cloud(Path(path), xyz, rgb)


def _cloud(path: Path, xyz: np.ndarray, rgb: np.ndarray) -> Cloud:
    if not np.all(np.isfinite(xyz)):
        raise ColmapError(f"{path}: point positions hold NaN or inf")
    return Cloud(xyz, rgb.astype(np.float64) / 255.0)


# -------------------------------------------------------------------------------------------- text
def _data_lines(path: Path, what: str) -> list[tuple[int, str]]:
    """(line number, text) of every line of a text model file, comments kept out but empty lines in
    (an image's 2D-point line may be empty)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError as e:
        raise ColmapError(f"{path}: cannot read the COLMAP {what} ({e.strerror})") from e
    return [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1) if not line.lstrip().startswith("#")]


def _fields(path: Path, number: int, line: str, count: int, what: str) -> list[str]:
    fields = line.split()
    if len(fields) < count:
        raise ColmapError(f"{path}:{number}: expected {what}, got {line!r}")
    return fields


def read_cameras_txt(path: Path) -> dict[int, ColmapCamera]:
    """Cameras of a ``cameras.txt`` (CAMERA_ID MODEL WIDTH HEIGHT PARAMS...), by id."""
    cameras = {}
    for number, line in _data_lines(path, "cameras.txt"):
        if not line:
            continue
        fields = _fields(path, number, line, 4, "CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]")
        model = fields[1]
        if model not in _PARAMS:
            raise ColmapError(f"{path}:{number}: unknown camera model {model!r} (known: {', '.join(_PARAMS)})")
        try:
            camera_id, width, height = int(fields[0]), int(fields[2]), int(fields[3])
            params = [float(v) for v in fields[4:]]
        except ValueError as e:
            raise ColmapError(f"{path}:{number}: non-numeric camera field ({e})") from e
        if len(params) != _PARAMS[model]:
            raise ColmapError(f"{path}:{number}: {model} has {_PARAMS[model]} parameters, got {len(params)}")
        cameras[camera_id] = _camera(Path(path), camera_id, model, width, height, params)
    return cameras


def read_images_txt(path: Path) -> tuple[ColmapImage, ...]:
    """Registered images of an ``images.txt``: per image IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME,
    then a line of 2D points (skipped), in id order."""
    lines = _data_lines(path, "images.txt")
    images, i = [], 0
    while i < len(lines):
        number, line = lines[i]
        if not line:
            i += 1
            continue
        fields = _fields(path, number, line, 10, "IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME")
        try:
            values = [float(v) for v in fields[1:8]]
            image_id, camera_id = int(fields[0]), int(fields[8])
        except ValueError as e:
            raise ColmapError(f"{path}:{number}: non-numeric image field ({e})") from e
        if not np.all(np.isfinite(values)):
            raise ColmapError(f"{path}:{number}: pose holds NaN or inf")
        name = " ".join(fields[9:])
        images.append(ColmapImage(image_id, np.array(values[:4]), np.array(values[4:]), camera_id, name))
        i += 2  # the 2D-point line that follows belongs to this image
    return tuple(sorted(images, key=lambda im: im.image_id))


def read_points3d_txt(path: Path) -> Cloud:
    """Positions and colours (0..1) of a ``points3D.txt`` (POINT3D_ID X Y Z R G B ERROR TRACK...)."""
    xyz, rgb = [], []
    for number, line in _data_lines(path, "points3D.txt"):
        if not line:
            continue
        fields = _fields(path, number, line, 8, "POINT3D_ID X Y Z R G B ERROR TRACK[]")
        try:
            xyz.append([float(v) for v in fields[1:4]])
            rgb.append([int(v) for v in fields[4:7]])
        except ValueError as e:
            raise ColmapError(f"{path}:{number}: non-numeric point field ({e})") from e
    return _cloud(Path(path), np.array(xyz, dtype=np.float64).reshape(-1, 3),
                  np.clip(np.array(rgb, dtype=np.int64).reshape(-1, 3), 0, 255).astype(np.uint8))  # fmt: skip
