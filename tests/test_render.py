"""Orbit cameras, video round trips, splat renders through the orbit, and the metrics plot."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from parity import case, cpu_results
import torch

from growsplat.render import (
    burn_label,
    growth_video,
    metrics_figure,
    orbit_cameras,
    orbit_from_cameras,
    orbit_video,
    plot_metrics,
    render_frames,
    write_video,
)
from growsplat.splats import Splats, rgb_to_sh_dc

CENTRE = np.array([0.1, -0.05, 0.2])


def read_video(path) -> tuple[list[np.ndarray], str]:
    """(RGB frames, fourcc) as OpenCV decodes them."""
    cap = cv2.VideoCapture(str(path))
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode("ascii", "replace")
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    return frames, fourcc


def test_orbit_cameras_circle_the_centre_at_the_given_radius_and_height():
    cams = orbit_cameras(CENTRE, 0.8, 0.6, 12, 64, 48, start_angle_rad=0.3)
    centres = np.stack([c.centre_world for c in cams])
    assert np.allclose(np.linalg.norm(centres[:, :2] - CENTRE[:2], axis=1), 0.8)
    assert np.allclose(centres[:, 2], 0.6)
    angles = np.arctan2(centres[:, 1] - CENTRE[1], centres[:, 0] - CENTRE[0])
    assert np.allclose(np.angle(np.exp(1j * (angles - 0.3 - 2 * np.pi * np.arange(12) / 12))), 0.0, atol=1e-9)
    assert orbit_from_cameras(centres, CENTRE) == pytest.approx((0.8, 0.6))


def test_orbit_cameras_look_at_the_centre_with_up_up():
    cams = orbit_cameras(CENTRE, 0.8, 0.6, 7, 64, 48)
    for cam in cams:
        xy, z = cam.project(np.stack([CENTRE, CENTRE + [0, 0, 0.05]]))
        assert z[0] > 0
        assert np.allclose(xy[0], [31.5, 23.5], atol=1e-9)  # pixel centres at integers: (W-1)/2, (H-1)/2
        assert xy[1, 1] < xy[0, 1]  # world +z is up in the image


def test_orbit_focal_length_matches_the_horizontal_field_of_view():
    cam = orbit_cameras([0, 0, 0], 1.0, 0.0, 1, 64, 48, hfov_deg=60.0)[0]
    # A point 30 degrees to the side of the optical axis lands on the image's left/right edge.
    eye = cam.centre_world
    forward = -eye / np.linalg.norm(eye)
    side = np.cross(forward, [0, 0, 1.0])
    point = eye + forward * math.cos(math.radians(30)) + side * math.sin(math.radians(30))
    xy, _ = cam.project(point[None])
    assert abs(xy[0, 0] - cam.cx) == pytest.approx(32.0)
    assert orbit_cameras([0, 0, 0], 1.0, 0.0, 1, 64, 48, focal_px=50.0)[0].fx == 50.0


def test_orbit_path_is_the_same_for_the_same_arguments():
    a = orbit_cameras(CENTRE, 0.8, 0.6, 5, 64, 48)
    b = orbit_cameras(CENTRE.tolist(), 0.8, 0.6, 5, 64, 48)
    assert all(np.array_equal(x.T_cam_world, y.T_cam_world) and x.K.tolist() == y.K.tolist() for x, y in zip(a, b))
    with pytest.raises(ValueError, match="radius"):
        orbit_cameras(CENTRE, 0.0, 0.6, 5, 64, 48)


COLOURS = [(200, 30, 30), (30, 200, 30), (30, 30, 200), (220, 220, 40), (128, 128, 128), (250, 250, 250)]


@pytest.mark.parametrize("encoder", ["h264", "mp4v"])
def test_video_round_trip_keeps_count_size_and_colours(tmp_path, encoder):
    frames = [np.full((48, 64, 3), c, np.uint8) for c in COLOURS]
    path = tmp_path / "out" / "clip.mp4"
    assert write_video(path, iter(frames), fps=10, encoder=encoder) == len(frames)
    back, fourcc = read_video(path)
    assert len(back) == len(frames) and back[0].shape == (48, 64, 3)
    assert fourcc in (("h264", "avc1") if encoder == "h264" else ("mp4v", "FMP4"))  # OpenCV names MPEG-4 Part 2 FMP4
    for got, want in zip(back, COLOURS):
        assert np.abs(got.reshape(-1, 3).mean(axis=0) - want).max() < 6
    assert [p.name for p in path.parent.iterdir()] == ["clip.mp4"]


@pytest.mark.parametrize("encoder", ["h264", "mp4v"])
def test_bad_frames_leave_no_file(tmp_path, encoder):
    path = tmp_path / "clip.mp4"
    with pytest.raises(ValueError, match="even width and height"):
        write_video(path, [np.zeros((47, 64, 3), np.uint8)], encoder=encoder)
    with pytest.raises(ValueError, match="frame 1"):
        write_video(path, [np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64, 3), np.float32)], encoder=encoder)
    with pytest.raises(ValueError, match="no frames"):
        write_video(path, [], encoder=encoder)
    with pytest.raises(ValueError, match="unknown video encoder"):
        write_video(path, [np.zeros((48, 64, 3), np.uint8)], encoder="gif")
    assert list(tmp_path.iterdir()) == []


def blob(centre, rgb, n: int = 3, sigma_m: float = 0.02) -> Splats:
    """n nearly opaque isotropic Gaussians of colour rgb (0..1) stacked at ``centre``."""
    return Splats(
        means=torch.tensor(np.tile(centre, (n, 1)), dtype=torch.float32),
        quats=torch.tensor([[1.0, 0.0, 0.0, 0.0]] * n),
        log_scales=torch.full((n, 3), math.log(sigma_m)),
        logit_opacities=torch.full((n,), 4.0),
        sh_dc=rgb_to_sh_dc(torch.tensor([rgb] * n, dtype=torch.float32)),
        sh_rest=torch.zeros(n, 0, 3),
    )


def colour_centroid(frame: np.ndarray, channel: int) -> tuple[float, float, float]:
    """(x, y, pixel count) of pixels where ``channel`` dominates."""
    f = frame.astype(float)
    mask = (f[..., channel] > 100) & (f[..., channel] > f.sum(axis=2) - f[..., channel])
    ys, xs = np.nonzero(mask)
    return float(xs.mean()) if len(xs) else np.nan, float(ys.mean()) if len(ys) else np.nan, int(mask.sum())


def test_splats_at_the_orbit_centre_render_in_the_middle_of_every_frame():
    cams = orbit_cameras(CENTRE, 0.8, 0.6, 6, 48, 32)
    frames = render_frames(blob(CENTRE, (0.9, 0.1, 0.1)), cams, device="cpu")
    assert len(frames) == 6
    for frame in frames:
        assert frame.dtype == np.uint8 and frame.shape == (32, 48, 3)
        x, y, count = colour_centroid(frame, 0)
        assert count > 4 and abs(x - 23.5) < 0.6 and abs(y - 15.5) < 0.6
        assert frame[0, 0].tolist() == [0, 0, 0] and frame[-1, -1].tolist() == [0, 0, 0]


@pytest.mark.cuda
@case
def orbit_parity(device: str) -> dict[str, np.ndarray]:
    cams = orbit_cameras(CENTRE, 0.8, 0.6, 4, 48, 32)
    return {"frames": np.stack(render_frames(blob(CENTRE, (0.9, 0.4, 0.1), n=5), cams, device=device))}


@pytest.mark.cuda
def test_orbit_frames_on_cuda_match_cpu():
    cpu, gpu = cpu_results("orbit_parity")["frames"], orbit_parity("cuda")["frames"]
    assert np.abs(cpu.astype(int) - gpu.astype(int)).max() <= 1


def test_growth_video_shows_each_day_on_its_orbit_segment_with_its_label(tmp_path):
    cams = orbit_cameras(CENTRE, 0.8, 0.6, 6, 96, 64)
    days = [blob(CENTRE, (0.9, 0.1, 0.1)), blob(CENTRE, (0.1, 0.9, 0.1))]
    path = tmp_path / "growth.mp4"
    growth_video(days, path, cams, ["2026-03-01", "2026-03-03"], fps=6, device="cpu")
    frames, _ = read_video(path)
    assert len(frames) == 6
    for i, frame in enumerate(frames):
        x, y, count = colour_centroid(frame, 0 if i < 3 else 1)
        assert count > 4 and abs(x - 47.5) < 1.0 and abs(y - 31.5) < 1.0
        label = frame[:20, :60].astype(int)
        assert (label.min(axis=2) > 180).sum() > 10, "no white label text in the top-left corner"
    # more days than orbit frames (a long series, a short orbit): one frame a day, in day order
    growth_video(days * 4, path, cams, [f"d{d}" for d in range(8)], fps=6, device="cpu")
    frames, _ = read_video(path)
    assert len(frames) == 8
    for i, frame in enumerate(frames):
        assert colour_centroid(frame, i % 2)[2] > 4
    with pytest.raises(ValueError, match="nothing to show"):
        growth_video([], path, cams, [])


def test_orbit_video_writes_one_frame_per_camera(tmp_path):
    cams = orbit_cameras(CENTRE, 0.8, 0.6, 4, 48, 32)
    orbit_video(blob(CENTRE, (0.1, 0.1, 0.9)), tmp_path / "orbit.mp4", cams, fps=4, device="cpu")
    frames, _ = read_video(tmp_path / "orbit.mp4")
    assert len(frames) == 4 and all(colour_centroid(f, 2)[2] > 4 for f in frames)


def test_burn_label_draws_only_in_the_corner():
    frame = np.zeros((64, 96, 3), np.uint8)
    out = burn_label(frame, "2026-03-01")
    assert frame.max() == 0, "input frame modified"
    ys, _ = np.nonzero(out.max(axis=2))
    assert len(ys) and ys.max() < 32


ROWS = [
    {"date": "2026-03-01", "psnr_heldout_db": 28.0, "registration_fitness": None, "registration_rmse_m": None,
     "num_gaussians": 1000, "plant_height_m": 0.05},
    {"date": "2026-03-03", "psnr_heldout_db": 27.5, "registration_fitness": 0.9, "registration_rmse_m": 0.002,
     "num_gaussians": 1500, "plant_height_m": 0.07, "registration_ok": True},
    {"date": "2026-03-05", "registration_fitness": 0.3, "registration_rmse_m": 0.009,
     "num_gaussians": 2100, "plant_height_m": 0.1, "registration_ok": False},
]  # fmt: skip


def test_metrics_figure_plots_each_metric_per_day_with_gaps():
    fig = metrics_figure(ROWS)
    lines = {line.get_label(): np.asarray(line.get_ydata(), float) for ax in fig.axes for line in ax.get_lines()}
    np.testing.assert_allclose(lines["PSNR [dB]"], [28.0, 27.5, np.nan])
    np.testing.assert_allclose(lines["fitness"], [np.nan, 0.9, 0.3])
    np.testing.assert_allclose(lines["inlier RMSE [mm]"], [np.nan, 2.0, 9.0])
    np.testing.assert_allclose(lines["count"], [1000, 1500, 2100])
    np.testing.assert_allclose(lines["height [cm]"], [5.0, 7.0, 10.0])
    failed = next(line for ax in fig.axes for line in ax.get_lines() if line.get_label() == "failed checks")
    assert list(failed.get_xdata()) == [2]
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == [r["date"] for r in ROWS]


def test_plot_metrics_writes_a_png(tmp_path):
    path = tmp_path / "plots" / "metrics.png"
    plot_metrics(ROWS, path)
    image = cv2.imread(str(path))
    assert image.shape == (700, 1000, 3) and image.std() > 10
    assert [p.name for p in path.parent.iterdir()] == ["metrics.png"]
    with pytest.raises(ValueError, match="date"):
        plot_metrics([{"psnr_heldout_db": 1.0}], tmp_path / "bad.png")
