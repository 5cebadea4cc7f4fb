"""LLFF loader on the real fern scene: poses, intrinsics, COLMAP points and the holdout split."""

from __future__ import annotations

import numpy as np
import pytest

from growsplat.io.colmap import ColmapError, read_points3d_bin
from growsplat.recon.llff import load_llff


@pytest.fixture
def fern(shared_data):
    folder = shared_data / "llff_fern"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    return load_llff(folder)


def test_split_and_intrinsics(fern):
    assert [v.name for v in fern.test] == ["image000", "image008", "image016"]
    assert len(fern.train) == 17
    cam = fern.train[0].camera
    assert (cam.width, cam.height) == (504, 378)
    assert cam.fx == pytest.approx(3260.5 / 8, abs=0.1)
    assert (cam.cx, cam.cy) == (251.5, 188.5)  # image centre, pixel centres at integers
    assert fern.train[0].image.shape == (378, 504, 3) and fern.train[0].image.dtype == np.float32


def test_points_project_into_the_images_with_their_colours(fern):
    """The README's check: ~99% of points3D land in the image and their colours match the pixels."""
    rng = np.random.default_rng(0)
    points, colours = fern.points.points, fern.points.colors
    assert len(points) > 1000
    for view in fern.train + fern.test:
        xy, z = view.camera.project(points)
        col, row = np.rint(xy[:, 0]).astype(int), np.rint(xy[:, 1]).astype(int)
        inside = (z > 0) & (col >= 0) & (col < view.camera.width) & (row >= 0) & (row < view.camera.height)
        assert inside.mean() > 0.95, view.name
        pixels = view.image[row[inside], col[inside]]
        error = np.median(np.abs(pixels - colours[inside]))
        shuffled = np.median(np.abs(pixels - colours[inside][rng.permutation(inside.sum())]))
        shifted = np.median(np.abs(view.image[row[inside], np.clip(col[inside] + 15, 0, 503)] - colours[inside]))
        # right pose: colours agree far better than with unrelated points or a 15 px shift
        assert error < 0.5 * shuffled and error < 0.65 * shifted, (view.name, error, shuffled, shifted)


def test_points3d_reader_rejects_truncated_files(tmp_path, shared_data):
    raw = (shared_data / "llff_fern" / "sparse" / "0" / "points3D.bin").read_bytes()
    bad = tmp_path / "points3D.bin"
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ColmapError, match="points3D.bin: truncated"):
        read_points3d_bin(bad)


def test_normalisation_is_a_similarity_that_keeps_the_projections(shared_data, fern):
    raw = load_llff(shared_data / "llff_fern", normalise=False)
    centres = np.stack([v.camera.centre_world for v in fern.train + fern.test])
    assert np.median(np.linalg.norm(centres, axis=1)) == pytest.approx(1.0)
    assert np.allclose(np.median(fern.points.points, axis=0), 0.0, atol=1e-9)
    for a, b in zip(raw.train, fern.train):
        xy_a, _ = a.camera.project(raw.points.points)
        xy_b, _ = b.camera.project(fern.points.points)
        np.testing.assert_allclose(xy_a, xy_b, atol=1e-6)
