import json

import numpy as np
import pytest

from growsplat.data import DatasetError, crop_to_mask, day_views, load_plant
from growsplat.io.images import write_image, write_mask

from conftest import DAYS, make_plant

def listing(root):
    return sorted((p.relative_to(root).as_posix(), p.stat().st_size) for p in root.rglob("*"))


@pytest.mark.parametrize("rig_format", ["halcon", "json"])
def test_valid_plant_loads(tmp_path, rig_format):
    rig = make_plant(tmp_path, rig_format)
    plant = load_plant(tmp_path)
    assert [d.date for d in plant.days] == list(DAYS)
    assert plant.rig.names == rig.names
    day = plant.days[1]
    assert [p.name for p in day.image_paths] == ["cam_00.png", "cam_01.png", "cam_02.png"]
    assert day.points_path == tmp_path / DAYS[1] / "points.ply"
    views = day_views(day, plant.rig, scale=0.5)
    assert len(views) == 3 and views[0].image.shape == (15, 20, 3) and views[0].mask.dtype == bool
    assert views[0].camera.width == 20 and 0.0 <= views[0].image.min() and views[0].image.max() <= 1.0


def corrupt_image(root):
    (root / DAYS[1] / "images" / "cam_01.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    return "cam_01.png: cannot decode image"


def missing_image(root):
    (root / DAYS[0] / "images" / "cam_02.png").unlink()
    return "images/cam_02.png: image missing for camera cam_02"


def wrong_size(root):
    write_image(root / DAYS[0] / "images" / "cam_00.png", np.zeros((31, 40, 3), np.uint8))
    return "cam_00.png: image is 40x31 px but the calibration of cam_00 says 40x30"


def mask_size_mismatch(root):
    write_mask(root / DAYS[0] / "masks" / "cam_00.png", np.ones((30, 41), bool))
    return "masks/cam_00.png: mask is 41x30 px, its image is 40x30"


def missing_mask(root):
    (root / DAYS[1] / "masks" / "cam_00.png").unlink()
    return "masks/cam_00.png: mask missing"


def empty_mask(root):
    write_mask(root / DAYS[1] / "masks" / "cam_02.png", np.zeros((30, 40), bool))
    return "masks/cam_02.png: mask is empty"


def extra_camera(root):
    write_image(root / DAYS[0] / "images" / "cam_07.png", np.zeros((30, 40, 3), np.uint8))
    return "images/cam_07.png: image of a camera not in the rig (cam_07)"


def nan_calibration(root):
    p = root / "calibration" / "cam_01_pose.dat"
    p.write_text(p.read_text().replace("\nt ", "\nt nan "))
    return "cam_01_pose.dat"


def unknown_pose_code(root):
    p = root / "calibration" / "cam_00_pose.dat"
    p.write_text(p.read_text().replace("\nf 0", "\nf 7"))
    return "cam_00_pose.dat: unknown HALCON pose type code 7"


def nan_points(root):
    from plyfile import PlyData, PlyElement

    pts = np.full(4, np.nan, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(pts, "vertex")]).write(str(root / DAYS[0] / "points.ply"))
    return "points.ply: initial point cloud holds NaN"


def no_rig(root):
    import shutil

    shutil.rmtree(root / "calibration")
    return "no rig calibration"


@pytest.mark.parametrize(
    "damage",
    [corrupt_image, missing_image, wrong_size, mask_size_mismatch, missing_mask, empty_mask, extra_camera,
     nan_calibration, unknown_pose_code, nan_points, no_rig],  # fmt: skip
)
def test_bad_input_names_the_file_and_writes_nothing(tmp_path, damage):
    make_plant(tmp_path)
    expected = damage(tmp_path)
    before = listing(tmp_path)
    with pytest.raises(DatasetError) as info:
        load_plant(tmp_path)
    assert expected in str(info.value)
    assert listing(tmp_path) == before


def test_all_problems_are_reported_at_once(tmp_path):
    make_plant(tmp_path)
    corrupt_image(tmp_path)
    empty_mask(tmp_path)
    with pytest.raises(DatasetError) as info:
        load_plant(tmp_path)
    assert len(info.value.problems) == 2


def test_non_rotation_matrix_in_json_rig(tmp_path):
    make_plant(tmp_path, "json")
    data = json.loads((tmp_path / "rig.json").read_text())
    data["cameras"][0]["T_cam_world"][1][1] += 0.2
    (tmp_path / "rig.json").write_text(json.dumps(data))
    with pytest.raises(DatasetError, match="rig.json: camera #0 .*not a rotation"):
        load_plant(tmp_path)


def test_crop_to_mask_keeps_the_plant_and_its_projection(tmp_path):
    make_plant(tmp_path)
    plant = load_plant(tmp_path)
    view = day_views(plant.days[0], plant.rig)[1]
    crop = crop_to_mask(view, 0.25, min_size_px=8)
    assert crop.mask.sum() == view.mask.sum()  # every plant pixel kept
    assert crop.image.shape[:2] == crop.mask.shape == (crop.camera.height, crop.camera.width)
    assert crop.image.shape[0] < view.image.shape[0] and crop.image.shape[1] < view.image.shape[1]
    point = np.array([[0.01, -0.02, 0.21]])
    (x, y), = view.camera.project(point)[0]
    (cx, cy), = crop.camera.project(point)[0]
    x0, y0 = round(x - cx), round(y - cy)  # the window's offset in whole pixels
    assert abs(x - cx - x0) < 1e-9 and abs(y - cy - y0) < 1e-9
    assert np.array_equal(crop.image, view.image[y0 : y0 + crop.camera.height, x0 : x0 + crop.camera.width])


def test_run_loading_leaves_bad_views_out_and_keeps_the_rest(tmp_path):
    # What `run` and `batch` load: one bad view does not sink the plant; validate (strict) lists it.
    make_plant(tmp_path)
    corrupt_image(tmp_path)
    empty_mask(tmp_path)
    write_image(tmp_path / DAYS[0] / "images" / "cam_02.png", np.full((30, 40, 3), 20, np.uint8))
    with pytest.raises(DatasetError, match="far darker"):
        load_plant(tmp_path)
    plant = load_plant(tmp_path, strict=False)
    first, second = plant.days
    assert [c for c, _ in first.skipped] == ["cam_02"] and "far darker" in first.skipped[0][1]
    assert "cam_02.png" in first.skipped[0][1] and "mean grey 20 " in first.skipped[0][1]
    assert [c for c, _ in second.skipped] == ["cam_01", "cam_02"]
    assert "cam_01.png: cannot decode" in second.skipped[0][1] and "mask is empty" in second.skipped[1][1]
    assert [v.name for v in day_views(second, plant.rig)] == ["cam_00"]
    assert not first.problem and not second.problem


def test_a_day_folder_that_cannot_be_read_fails_alone(tmp_path):
    import shutil

    make_plant(tmp_path)
    shutil.rmtree(tmp_path / DAYS[1] / "masks")
    plant = load_plant(tmp_path, strict=False)
    assert not plant.days[0].problem and "masks: folder missing" in plant.days[1].problem


def test_a_tiny_mask_box_is_cropped_to_at_least_the_minimum():
    import torch

    from growsplat.camera import PinholeCamera
    from growsplat.data import View
    from growsplat.recon.evaluate import ssim

    mask = np.zeros((96, 128), bool)
    mask[40:60, 3:6] = True  # a stem 3 px wide at the image's border
    camera = PinholeCamera(128, 96, 100.0, 100.0, 64.0, 48.0, np.eye(4))
    view = View("cam", np.random.default_rng(0).random((96, 128, 3), dtype=np.float32), mask, camera)
    crop = crop_to_mask(view, 0.1)
    assert crop.mask.shape == (32, 32) and crop.mask.sum() == mask.sum()
    assert crop.camera.cx == 64.0 and crop.camera.cy == 48.0 - 34  # rows 38..61 grown to 34..65
    image = torch.from_numpy(crop.image)
    assert float(ssim(image, image, torch.from_numpy(crop.mask))) == pytest.approx(1.0)


def test_a_folder_named_like_a_date_that_is_none_is_refused_by_name(tmp_path):
    import shutil

    make_plant(tmp_path)
    shutil.copytree(tmp_path / DAYS[0], tmp_path / "2024-13-45")
    for strict in (True, False):
        with pytest.raises(DatasetError, match="2024-13-45'? is not a calendar date"):
            load_plant(tmp_path, strict=strict)
