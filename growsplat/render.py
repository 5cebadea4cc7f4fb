"""Orbit renders, videos and the per-day metrics plot.

The orbit: ``n_frames`` pinhole cameras evenly spaced on a horizontal circle of radius ``radius_m``
around the vertical axis through ``centre_m``, at height ``height_m`` (z in the world frame W, +z
up), each looking at ``centre_m``. The same arguments give the same path, so every day's orbit video
and the growth video share one camera path. The growth video shows day d on the d-th of D equal
segments of one orbit, the day's label (its date) burned into the top-left corner; the daily growth
video shows the plant at uniform time steps the same way, one turn over the whole series, each frame
with its date and time.

Videos are H.264 mp4 (yuv420p, faststart: plays in browsers) through imageio-ffmpeg's ffmpeg when
it is installed, else OpenCV's 'mp4v' (MPEG-4 Part 2: OpenCV's wheels ship no H.264 encoder).
Every file is written atomically and read back with OpenCV before it is moved into place.
"""

from __future__ import annotations

import itertools
import math
from typing import Iterable, Iterator, Sequence

import cv2
import numpy as np
import torch

from growsplat.camera import PinholeCamera
from growsplat.geometry import look_at
from growsplat.io.atomic import atomic_path
from growsplat.raster import rasterize
from growsplat.splats import Splats

H264_OPTIONS = ["-crf", "18", "-preset", "medium", "-movflags", "+faststart"]
LABEL_RGB = (255, 255, 255)


def orbit_cameras(centre_m, radius_m: float, height_m: float, n_frames: int, width_px: int, height_px: int,
                  hfov_deg: float = 40.0, focal_px: float | None = None,
                  start_angle_rad: float = 0.0) -> list[PinholeCamera]:  # fmt: skip
    """Cameras on the orbit (module doc), frame i at angle start + 2 pi i / n_frames about +z.

    The focal length is ``focal_px`` or the one giving a horizontal field of view of ``hfov_deg``;
    the principal point is the image centre, so ``centre_m`` projects to the middle of every frame.
    """
    centre = np.asarray(centre_m, dtype=np.float64).reshape(3)
    if not radius_m > 0:
        raise ValueError(f"orbit radius must be positive, got {radius_m} m")
    if n_frames < 1:
        raise ValueError(f"orbit needs at least one frame, got {n_frames}")
    focal = focal_px if focal_px is not None else (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    cameras = []
    for i in range(n_frames):
        angle = start_angle_rad + 2.0 * math.pi * i / n_frames
        eye = [centre[0] + radius_m * math.cos(angle), centre[1] + radius_m * math.sin(angle), height_m]
        cameras.append(PinholeCamera(width_px, height_px, focal, focal, (width_px - 1) / 2.0, (height_px - 1) / 2.0,
                                     look_at(eye, centre), f"orbit_{i:04d}"))  # fmt: skip
    return cameras


def orbit_from_cameras(camera_centres_m: np.ndarray, centre_m) -> tuple[float, float]:
    """(radius [m], height [m]) of an orbit through a rig: the median horizontal distance of the
    camera centres (C, 3) from the vertical axis through ``centre_m``, and their median z."""
    c = np.asarray(camera_centres_m, dtype=np.float64).reshape(-1, 3)
    centre = np.asarray(centre_m, dtype=np.float64).reshape(3)
    return float(np.median(np.linalg.norm(c[:, :2] - centre[:2], axis=1))), float(np.median(c[:, 2]))


def _to_u8(rgb: torch.Tensor) -> np.ndarray:
    return (rgb.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).cpu().numpy()


def iter_frames(splats: Splats, cameras: Iterable[PinholeCamera], device: str | torch.device | None = None,
                background=(0.0, 0.0, 0.0)) -> Iterator[np.ndarray]:  # fmt: skip
    """RGB frames (H, W, 3) uint8 of ``splats`` through each camera, rendered one at a time on
    ``device`` (default: the splats' device) without autograd."""
    device = splats.device if device is None else torch.device(device)
    s = splats.map(lambda t: t.detach().to(device=device, dtype=torch.float32))
    for cam in cameras:
        with torch.no_grad():
            rgb = rasterize(s, cam, background=background).rgb
        yield _to_u8(rgb)


def render_frames(splats: Splats, cameras: Sequence[PinholeCamera], device: str | torch.device | None = None,
                  background=(0.0, 0.0, 0.0)) -> list[np.ndarray]:  # fmt: skip
    """The frames of :func:`iter_frames` as a list."""
    return list(iter_frames(splats, cameras, device, background))


def _checked(frames: Iterable[np.ndarray], path) -> Iterator[np.ndarray]:
    """The frames, each checked against the first: uint8 (H, W, 3), even H and W (yuv420p)."""
    shape = None
    for i, f in enumerate(frames):
        shape = shape or f.shape
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape != shape or f.shape[2] != 3:
            raise ValueError(f"{path}: frame {i} is {f.dtype} {f.shape}, expected uint8 (H, W, 3) RGB like frame 0 "
                             f"{shape}")  # fmt: skip
        if f.shape[0] % 2 or f.shape[1] % 2:
            raise ValueError(f"{path}: video frames must have even width and height (yuv420p), got "
                             f"{f.shape[1]}x{f.shape[0]}")  # fmt: skip
        yield np.ascontiguousarray(f)


def _encode_h264(tmp, first: np.ndarray, frames: Iterator[np.ndarray], fps: float) -> int:
    import imageio_ffmpeg

    size = (first.shape[1], first.shape[0])
    writer = imageio_ffmpeg.write_frames(str(tmp), size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                         pix_fmt_out="yuv420p", quality=None, macro_block_size=1,
                                         output_params=H264_OPTIONS, ffmpeg_log_level="error")  # fmt: skip
    writer.send(None)
    count = 0
    try:
        for f in itertools.chain([first], frames):
            writer.send(f)
            count += 1
    finally:
        # Also on a bad frame: ffmpeg must exit before the temporary file is removed.
        writer.close()
    return count


def _encode_mp4v(tmp, first: np.ndarray, frames: Iterator[np.ndarray], fps: float) -> int:
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (first.shape[1], first.shape[0]))
    if not writer.isOpened():
        raise RuntimeError(f"{tmp}: OpenCV cannot open an mp4v video writer")
    count = 0
    try:
        for f in itertools.chain([first], frames):
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
            count += 1
    finally:
        writer.release()
    return count


def default_encoder() -> str:
    """'h264' when imageio-ffmpeg (with its own ffmpeg) is installed, else OpenCV's 'mp4v'."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return "mp4v"
    return "h264"


def _check_readback(tmp, target, count: int, size: tuple[int, int]) -> None:
    cap = cv2.VideoCapture(str(tmp))
    try:
        got = (int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
               int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))  # fmt: skip
    finally:
        cap.release()
    if got != (count, *size):
        raise RuntimeError(f"{target}: video reads back as {got[0]} frames of {got[1]}x{got[2]}, "
                           f"wrote {count} of {size[0]}x{size[1]}")  # fmt: skip


def write_video(path, frames: Iterable[np.ndarray], fps: float = 30.0, encoder: str | None = None) -> int:
    """Write RGB uint8 frames (even width and height) as an mp4 at ``fps``, atomically; the count.

    ``frames`` may be a generator (frames are encoded as they come). ``encoder``: 'h264'
    (imageio-ffmpeg) or 'mp4v' (OpenCV); default :func:`default_encoder`.
    """
    encode = {"h264": _encode_h264, "mp4v": _encode_mp4v}.get(encoder or default_encoder())
    if encode is None:
        raise ValueError(f"{path}: unknown video encoder {encoder!r} (use 'h264' or 'mp4v')")
    checked = _checked(frames, path)
    first = next(checked, None)
    if first is None:
        raise ValueError(f"{path}: no frames to write")
    with atomic_path(path, suffix=".mp4") as tmp:
        count = encode(tmp, first, checked, fps)
        _check_readback(tmp, path, count, (first.shape[1], first.shape[0]))
    return count


def orbit_video(splats: Splats, path, cameras: Sequence[PinholeCamera], fps: float = 30.0,
                device: str | torch.device | None = None, background=(0.0, 0.0, 0.0)) -> None:  # fmt: skip
    """One day's orbit video: ``splats`` rendered through every orbit camera."""
    write_video(path, iter_frames(splats, cameras, device, background), fps)


def burn_label(frame: np.ndarray, text: str) -> np.ndarray:
    """A copy of ``frame`` with ``text`` in the top-left corner (white on a dark outline)."""
    out = frame.copy()
    scale = max(frame.shape[0] / 480.0, 0.3)
    thickness = max(1, round(2 * scale))
    origin = (round(12 * scale), round(36 * scale))
    cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
    cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, LABEL_RGB, thickness, cv2.LINE_AA)
    return out


def growth_video(splats_per_day_in_W: Sequence[Splats], path, cameras: Sequence[PinholeCamera],
                 labels: Sequence[str], fps: float = 30.0, device: str | torch.device | None = None,
                 background=(0.0, 0.0, 0.0)) -> None:  # fmt: skip
    """All days in W along one orbit: day d on frames [d n / D, (d + 1) n / D) of the n orbit
    cameras, labelled; with more days than cameras each day gets one frame (the orbit slows)."""
    days, n = len(splats_per_day_in_W), len(cameras)
    if len(labels) != days:
        raise ValueError(f"{path}: {len(labels)} labels for {days} days")
    if days == 0 or n == 0:
        raise ValueError(f"{path}: nothing to show ({days} days, {n} orbit frames)")
    frames = (
        burn_label(frame, label)
        for d, (splats, label) in enumerate(zip(splats_per_day_in_W, labels))
        for frame in iter_frames(splats, cameras[d * n // days : max((d + 1) * n // days, d * n // days + 1)],
                                 device, background)  # fmt: skip
    )
    write_video(path, frames, fps)


def timed_video(plants: Iterable[tuple[str, Splats]], count: int, path, cameras: Sequence[PinholeCamera],
                fps: float = 8.0, device: str | torch.device | None = None,
                background=(0.0, 0.0, 0.0)) -> None:  # fmt: skip
    """(label, splats) pairs, ``count`` of them, along one orbit: the i-th through camera
    i n // count (so the whole series makes one turn, as growth_video's days do), labelled."""
    n = len(cameras)
    if count < 1:
        raise ValueError(f"{path}: no plants to show")
    frames = (
        burn_label(next(iter_frames(splats, [cameras[i * n // count]], device, background)), text)
        for i, (text, splats) in enumerate(plants)
    )
    write_video(path, frames, fps)


# (row key, axis label, factor from the stored unit to the plotted one)
PANELS = (
    ("held-out PSNR", (("psnr_heldout_db", "PSNR [dB]", 1.0),)),
    ("registration to the previous day", (("registration_fitness", "fitness", 1.0),
                                          ("registration_rmse_m", "inlier RMSE [mm]", 1e3))),
    ("Gaussians", (("num_gaussians", "count", 1.0),)),
    ("plant height", (("plant_height_m", "height [cm]", 1e2),)),
)  # fmt: skip


def _series(rows: list[dict], key: str, factor: float) -> np.ndarray:
    return np.array([np.nan if row.get(key) is None else float(row[key]) * factor for row in rows])


def metrics_figure(per_day_rows: list[dict]):
    """A matplotlib Figure (Agg, no pyplot state) with one panel per entry of :data:`PANELS`.

    Each row needs ``date``; a missing or None metric leaves a gap. Rows with
    ``registration_ok`` False get a red cross on the registration panel.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not per_day_rows or any("date" not in row for row in per_day_rows):
        raise ValueError("plot_metrics: need at least one row, each with a 'date'")
    x = np.arange(len(per_day_rows))
    dates = [str(row["date"]) for row in per_day_rows]
    fig = Figure(figsize=(10, 7), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    for ax, (title, series) in zip(fig.subplots(2, 2).ravel(), PANELS):
        axes = [ax] + [ax.twinx() for _ in series[1:]]
        for a, (key, label, factor), colour in zip(axes, series, ("tab:blue", "tab:orange")):
            a.plot(x, _series(per_day_rows, key, factor), "o-", color=colour, label=label)
            a.set_ylabel(label, color=colour)
        if title.startswith("registration"):
            failed = np.array([row.get("registration_ok") is False for row in per_day_rows])
            ax.plot(x[failed], np.zeros(failed.sum()), "x", color="red", markersize=10, label="failed checks")
        ax.set_title(title)
        ax.set_xticks(x, dates, rotation=30, ha="right")
    return fig


def plot_metrics(per_day_rows: list[dict], path_png) -> None:
    """Write :func:`metrics_figure` of the rows as a PNG, atomically."""
    fig = metrics_figure(per_day_rows)
    with atomic_path(path_png, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
