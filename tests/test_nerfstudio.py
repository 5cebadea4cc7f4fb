import json

import numpy as np
import pytest

from growsplat.data import load_plant
from growsplat.io.images import read_image, read_mask
from growsplat.io.nerfstudio import export_transforms, mapping_error_px, read_transforms

from conftest import make_plant


@pytest.mark.parametrize("mode", ["exact", "kappa", "series"])
def test_transforms_json_round_trip(tmp_path, mode):
    make_plant(tmp_path / "plant")
    plant = load_plant(tmp_path / "plant")
    day = plant.days[0]
    path = export_transforms(day, plant.rig, tmp_path / "ns", mode=mode)
    data = json.loads(path.read_text())
    assert data["camera_model"] == "OPENCV" and data["ply_file_path"].endswith("points.ply")
    frames, ply = read_transforms(path)
    assert ply.resolve() == day.points_path.resolve()
    assert len(frames) == len(plant.rig)
    for frame, cam, source, source_mask in zip(frames, plant.rig.cameras, day.image_paths, day.mask_paths):
        pin = cam.pinhole()
        assert np.allclose(frame.camera.T_cam_world, cam.T_cam_world, atol=1e-12)
        assert np.isclose(frame.camera.fx, pin.fx) and np.isclose(frame.camera.cx, pin.cx)
        assert frame.halcon.kappa_per_m2 == cam.kappa_per_m2 and frame.halcon.focus_m == cam.focus_m
        if mode == "exact":
            assert all(v == 0.0 for v in frame.distortion.values())
            assert np.array_equal(read_image(frame.image_path), cam.undistort_image(read_image(source)))
            mask = cam.undistort_image(read_mask(source_mask).astype(np.uint8), nearest=True) > 0
            assert np.array_equal(read_mask(frame.mask_path), mask) and mask.any()
        else:
            # The mappings written out here (module doc), not through the exporter's functions.
            k, f = cam.kappa_per_m2, cam.focus_m
            if mode == "kappa":
                k1 = -k / np.hypot(cam.width, cam.height)
                want = {"k1": k1, "k2": k1**2, "k3": 0.0, "k4": 0.0}
            else:
                want = {"k1": k * f**2, "k2": 2 * (k * f**2) ** 2, "k3": 5 * (k * f**2) ** 3, "k4": 14 * (k * f**2) ** 4}
            assert frame.distortion == pytest.approx({**want, "p1": 0.0, "p2": 0.0}, rel=1e-12, abs=1e-300)
            assert frame.image_path.resolve() == source.resolve()
            assert frame.mask_path.resolve() == source_mask.resolve()
        # nerfstudio's cx counts from the image corner, ours from the first pixel centre
        raw = data["frames"][plant.rig.names.index(cam.name)]
        assert raw["cx"] == pytest.approx(cam.cx_px + 0.5)


def corner_error_px(cam, mode: str) -> float:
    """The largest corner error of a mapping, written out apart from io/nerfstudio.py: HALCON's
    division model takes each corner pixel to its undistorted normalised point, the OPENCV radial
    model with the mapping's coefficients takes that point back to pixels."""
    k, f = cam.kappa_per_m2, cam.focus_m
    if mode == "kappa":
        k1 = -k / np.hypot(cam.width, cam.height)
        coefficients = (k1, k1**2, 0.0, 0.0)
    else:
        coefficients = (k * f**2, 2 * (k * f**2) ** 2, 5 * (k * f**2) ** 3, 14 * (k * f**2) ** 4)
    worst = 0.0
    for col in (-0.5, cam.width - 0.5):
        for row in (-0.5, cam.height - 0.5):
            ud, vd = (col - cam.cx_px) * cam.sx_m, (row - cam.cy_px) * cam.sy_m
            x, y = np.array([ud, vd]) / (1.0 + k * (ud**2 + vd**2)) / f
            r2 = x * x + y * y
            radial = 1.0 + sum(c * r2 ** (i + 1) for i, c in enumerate(coefficients))
            mapped = (f / cam.sx_m * x * radial + cam.cx_px, f / cam.sy_m * y * radial + cam.cy_px)
            worst = max(worst, float(np.hypot(mapped[0] - col, mapped[1] - row)))
    return worst


@pytest.mark.parametrize("mode", ["kappa", "series"])
def test_mapping_error_is_zero_without_distortion_and_grows_with_kappa(mode):
    from conftest import ring_rig

    assert mapping_error_px(ring_rig(1, 400, 300, kappa_per_m2=0.0).cameras[0], mode) == pytest.approx(0.0, abs=1e-9)
    errors = []
    for kappa in (-100.0, -800.0):
        cam = ring_rig(1, 400, 300, kappa_per_m2=kappa).cameras[0]
        errors.append(mapping_error_px(cam, mode))
        assert errors[-1] == pytest.approx(corner_error_px(cam, mode), rel=1e-9)
    assert 0.0 < errors[0] < errors[1]


def test_series_mapping_is_accurate_where_the_seed_mapping_is_not():
    from conftest import ring_rig

    cam = ring_rig(1, 1024, 768, kappa_per_m2=-1200.0).cameras[0]
    assert corner_error_px(cam, "series") < 0.1 and corner_error_px(cam, "kappa") > 10.0
    assert mapping_error_px(cam, "series") == pytest.approx(corner_error_px(cam, "series"), rel=1e-9)
    assert mapping_error_px(cam, "kappa") == pytest.approx(corner_error_px(cam, "kappa"), rel=1e-9)
