import json

import numpy as np
import pytest

from growsplat.data import load_plant
from growsplat.io.images import read_image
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
    for frame, cam, source in zip(frames, plant.rig.cameras, day.image_paths):
        pin = cam.pinhole()
        assert np.allclose(frame.camera.T_cam_world, cam.T_cam_world, atol=1e-12)
        assert np.isclose(frame.camera.fx, pin.fx) and np.isclose(frame.camera.cx, pin.cx)
        assert frame.halcon.kappa_per_m2 == cam.kappa_per_m2 and frame.halcon.focus_m == cam.focus_m
        assert frame.image_path.is_file() and frame.mask_path.is_file()
        if mode == "exact":
            assert all(v == 0.0 for v in frame.distortion.values())
            assert np.array_equal(read_image(frame.image_path), cam.undistort_image(read_image(source)))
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
        # nerfstudio's cx counts from the image corner, ours from the first pixel centre
        raw = data["frames"][plant.rig.names.index(cam.name)]
        assert raw["cx"] == pytest.approx(cam.cx_px + 0.5)


@pytest.mark.parametrize("mode", ["kappa", "series"])
def test_mapping_error_is_zero_without_distortion_and_grows_with_kappa(mode):
    from conftest import ring_rig

    assert mapping_error_px(ring_rig(1, 400, 300, kappa_per_m2=0.0).cameras[0], mode) == pytest.approx(0.0, abs=1e-9)
    small = mapping_error_px(ring_rig(1, 400, 300, kappa_per_m2=-100.0).cameras[0], mode)
    large = mapping_error_px(ring_rig(1, 400, 300, kappa_per_m2=-800.0).cameras[0], mode)
    assert 0.0 < small < large


def test_series_mapping_is_accurate_where_the_seed_mapping_is_not():
    from conftest import ring_rig

    cam = ring_rig(1, 1024, 768, kappa_per_m2=-1200.0).cameras[0]
    assert mapping_error_px(cam, "series") < 0.1
    assert mapping_error_px(cam, "kappa") > 10.0
