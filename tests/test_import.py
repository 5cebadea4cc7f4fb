"""growsplat import: nerfstudio folders and COLMAP models as plant folders (docs/import.md)."""

import filecmp
import json
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from growsplat.cli import main
from growsplat.data import load_plant
from growsplat.io.colmap import ColmapError, read_cameras_bin, read_model, read_points3d_bin
from growsplat.io.halcon import read_halcon_rig
from growsplat.io.images import read_image, read_mask
from growsplat.io.nerfstudio import export_transforms, mapping_error_px

INTRINSICS = ("width", "height", "focus_m", "kappa_per_m2", "sx_m", "sy_m", "cx_px", "cy_px")


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A tiny synthetic plant (2 days, 64 x 48 px) and its days exported as nerfstudio folders."""
    from growsplat.synthetic import generate

    root = tmp_path_factory.mktemp("synthetic")
    generate(root / "plant", 2, 64, 48, seed=3, device="cpu")
    plant = load_plant(root / "plant")
    for mode in ("kappa", "series", "exact"):
        for day in plant.days:
            export_transforms(day, plant.rig, root / mode / day.date, mode=mode)
    return root, plant


def _import(capsys, *argv):
    """(exit code, stdout, stderr lines) of `growsplat import ARGV`."""
    code = main(["import", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip().splitlines()


@pytest.mark.parametrize("mode", ["kappa", "series"])
def test_round_trip_of_an_exported_synthetic_plant_is_exact(synthetic, tmp_path, capsys, mode):
    root, plant = synthetic
    out = tmp_path / "plant"
    code, stdout, err = _import(capsys, *(root / mode / d.date for d in plant.days), "--out", out)
    assert code == 0, err
    assert "15 exact (growsplat_camera)" in stdout
    rig = read_halcon_rig(out / "calibration")
    assert rig.names == plant.rig.names
    for got, want in zip(rig.cameras, plant.rig.cameras):
        assert all(getattr(got, k) == getattr(want, k) for k in INTRINSICS), got.name
        assert np.abs(got.T_cam_world - want.T_cam_world).max() < 1e-12
    for day in plant.days:
        for name, image, mask in zip(plant.rig.names, day.image_paths, day.mask_paths):
            assert filecmp.cmp(out / day.date / "images" / f"{name}.png", image, shallow=False)
            assert np.array_equal(read_mask(out / day.date / "masks" / f"{name}.png"), read_mask(mask))
        assert filecmp.cmp(out / day.date / "points.ply", day.points_path, shallow=False)
    assert main(["validate", str(out)]) == 0
    # A second import into the same folder needs --overwrite, and then gives the same files.
    assert _import(capsys, *(root / mode / d.date for d in plant.days), "--out", out)[0] == 1
    assert _import(capsys, *(root / mode / d.date for d in plant.days), "--out", out, "--overwrite")[0] == 0
    assert main(["validate", str(out)]) == 0


def test_exact_export_imports_as_the_pinhole_cameras_of_its_undistorted_images(synthetic, tmp_path, capsys):
    root, plant = synthetic
    out = tmp_path / "plant"
    assert _import(capsys, *(root / "exact" / d.date for d in plant.days), "--out", out)[0] == 0
    for got, want in zip(read_halcon_rig(out / "calibration").cameras, plant.rig.cameras):
        assert got.kappa_per_m2 == 0.0
        assert all(getattr(got, k) == getattr(want, k) for k in INTRINSICS if k != "kappa_per_m2"), got.name
    for day in plant.days:
        exported = root / "exact" / day.date / "images" / "cam_04.png"
        assert filecmp.cmp(out / day.date / "images" / "cam_04.png", exported, shallow=False)
    assert main(["validate", str(out)]) == 0


def test_seed_mapping_without_growsplat_camera_gives_back_kappa(synthetic, tmp_path, capsys):
    """The seed paper's K1 = -kappa / sqrt(w^2 + h^2) inverts exactly when Sx is the rig's (8.8 mm / W)."""
    root, plant = synthetic
    sources = []
    for day in plant.days:
        data = json.loads((root / "kappa" / day.date / "transforms.json").read_text())
        for frame in data["frames"]:
            del frame["growsplat_camera"]
            frame["file_path"] = str(root / "kappa" / day.date / frame["file_path"])
            frame["mask_path"] = str(root / "kappa" / day.date / frame["mask_path"])
        data["ply_file_path"] = str(root / "kappa" / day.date / data["ply_file_path"])
        (tmp_path / day.date).mkdir()
        (tmp_path / day.date / "transforms.json").write_text(json.dumps(data))
        sources.append(tmp_path / day.date)
    code, stdout, err = _import(capsys, *sources, "--out", tmp_path / "plant")
    assert code == 0, err
    rig = read_halcon_rig(tmp_path / "plant" / "calibration")
    for got, want in zip(rig.cameras, plant.rig.cameras):
        for key in INTRINSICS:
            assert getattr(got, key) == pytest.approx(getattr(want, key), rel=1e-12), (got.name, key)
        assert np.abs(got.T_cam_world - want.T_cam_world).max() < 1e-12
    errors = [mapping_error_px(c, "kappa") for c in rig.cameras]
    assert f"Sx = 8.8 mm / W): an approximation, off the file's OPENCV cameras by {min(errors):.3g} .. " in stdout
    assert main(["validate", str(tmp_path / "plant")]) == 0


# ------------------------------------------------------------------------- hand-written nerfstudio
W, H = 40, 30
ZERO = {"k3": 0.0, "k4": 0.0, "p1": 0.0, "p2": 0.0}


def _disc(cx, cy, radius=6):
    ys, xs = np.mgrid[0:H, 0:W]
    return (xs - cx) ** 2 + (ys - cy) ** 2 < radius**2


def write_nerfstudio_day(folder, frames_distortion, shift_m=0.0, mask_path_for=(), size=(W, H)):
    """A nerfstudio folder by hand: one frame per distortion dict, cameras on the +x, +y, -x side of
    the origin at 2 m looking at it (c2w in OpenGL axes; the first moved sideways by ``shift_m``),
    40 x 30 px images, masks/ beside images/ except for the frames in ``mask_path_for`` (their mask
    only through mask_path); w, h = ``size``."""
    rng = np.random.default_rng(1)
    (folder / "images").mkdir(parents=True)
    (folder / "masks").mkdir()
    (folder / "other").mkdir()
    c2w = [  # columns: camera x, y (up), z (back) and centre in the world
        [[0, 0, 1, 2], [1, 0, 0, shift_m], [0, 1, 0, 0], [0, 0, 0, 1]],
        [[-1, 0, 0, 0], [0, 0, 1, 2], [0, 1, 0, 0], [0, 0, 0, 1]],
        [[0, 0, -1, -2], [-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]],
    ]
    frames = []
    for i, distortion in enumerate(frames_distortion):
        name = f"view{i}"
        cv2.imwrite(str(folder / "images" / f"{name}.png"), rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
        mask_dir = "other" if i in mask_path_for else "masks"
        cv2.imwrite(str(folder / mask_dir / f"{name}.png"), np.where(_disc(20, 15), 255, 0).astype(np.uint8))
        frame = {"file_path": f"images/{name}.png", "transform_matrix": c2w[i], "fl_x": 50.0, "fl_y": 51.0,
                 "cx": 20.5, "cy": 15.0, **ZERO, **distortion}  # fmt: skip
        if i in mask_path_for:
            frame["mask_path"] = f"other/{name}.png"
        frames.append(frame)
    data = {"camera_model": "OPENCV", "w": size[0], "h": size[1], "frames": frames}
    (folder / "transforms.json").write_text(json.dumps(data, indent=1))
    return folder


SEED = {"k1": 0.02, "k2": 0.02**2}


def test_hand_written_nerfstudio_folder_imports(tmp_path, capsys):
    frames = [SEED, SEED, {"k1": -0.08, "k2": 0.0}]  # the last is no seed mapping (K2 != K1^2)
    src = write_nerfstudio_day(tmp_path / "2025-06-01_maize", frames, mask_path_for=(1,))
    out = tmp_path / "plant"
    code, stdout, err = _import(capsys, src, "--out", out)
    assert code == 0, err
    rig = read_halcon_rig(out / "calibration")
    assert rig.names == ("view0", "view1", "view2")
    seed, undistorted = rig.cameras[0], rig.cameras[2]
    # The seed mapping backwards, Sx from the default 8.8 mm sensor; cx from the corner convention.
    assert seed.kappa_per_m2 == pytest.approx(-0.02 * np.hypot(W, H), rel=1e-12)
    assert seed.sx_m == pytest.approx(8.8e-3 / W) and seed.fx == pytest.approx(50.0) and seed.fy == pytest.approx(51.0)
    assert (seed.cx_px, seed.cy_px) == pytest.approx((20.0, 14.5))
    error = mapping_error_px(seed, "kappa")
    assert 0.0 < error < 5.0 and f"by {error:.3g} .. {error:.3g} px at the image corners" in stdout
    assert undistorted.kappa_per_m2 == 0.0 and "1 undistorted from OPENCV distortion" in stdout
    # Camera 0 sits at (2, 0, 0) looking at the origin: world +y is image right, world +z image up.
    xy, z = seed.pinhole().project(np.array([[0.0, 0.1, 0.05]]))
    assert z[0] == pytest.approx(2.0) and xy[0] == pytest.approx([20.0 + 50 * 0.05, 14.5 - 51 * 0.025])
    # Seed-mapped images are the very files; the mask of frame 1 came through mask_path.
    assert filecmp.cmp(out / "2025-06-01" / "images" / "view0.png", src / "images" / "view0.png", shallow=False)
    assert np.array_equal(read_mask(out / "2025-06-01" / "masks" / "view1.png"), _disc(20, 15))
    assert not (out / "2025-06-01" / "points.ply").exists()
    assert main(["validate", str(out)]) == 0


def test_names_that_are_no_file_names_are_numbered_alike_on_every_day(tmp_path, capsys):
    sources = []
    for date in ("2025-06-01", "2025-06-03"):
        src = write_nerfstudio_day(tmp_path / date, [SEED, {"k1": -0.08, "k2": 0.0}])
        data = json.loads((src / "transforms.json").read_text())
        for frame, name in zip(data["frames"], ("side view", "top view")):
            (src / frame["file_path"]).rename(src / "images" / f"{name}.png")
            (src / "masks" / Path(frame["file_path"]).name).rename(src / "masks" / f"{name}.png")
            frame["file_path"] = f"images/{name}.png"
        (src / "transforms.json").write_text(json.dumps(data))
        sources.append(src)
    out = tmp_path / "plant"
    code, _, err = _import(capsys, *sources, "--out", out)
    assert code == 0, err
    assert read_halcon_rig(out / "calibration").names == ("cam_00", "cam_01")
    for src in sources:
        assert filecmp.cmp(out / src.name / "images" / "cam_00.png", src / "images" / "side view.png", shallow=False)
    assert main(["validate", str(out)]) == 0


# --------------------------------------------------------------------------------- COLMAP models
# Camera 1: PINHOLE, camera 2: OPENCV with tangential terms (images undistorted on import).
CAMERAS_TXT = """# Camera list with one line of data per camera:
#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]
1 PINHOLE 40 30 50 52 20 15
2 OPENCV 40 30 45 46 19.5 15.5 -0.05 0.01 0.002 -0.001
"""
S = float(np.sqrt(0.5))
# Image 1: no rotation, t = (0, 0, 2); image 2: 90 deg about z (R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
# t = (0.1, 0, 2.5).
IMAGES_TXT = f"""# Image list with two lines of data per image:
#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME
#   POINTS2D[] as (X, Y, POINT3D_ID)
1 1 0 0 0 0 0 2 1 a.png
10.0 12.0 -1 20.0 11.0 1
2 {S!r} 0 0 {S!r} 0.1 0 2.5 2 b.png

"""
POINTS_TXT = """# 3D point list with one line of data per point:
#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)
1 0.2 -0.1 1.0 255 0 0 0.5 1 1 2 0
2 -0.1 0.05 0.9 10 200 30 0.7 1 0
"""
POINT = np.array([0.2, -0.1, 1.0])


def _opencv_pixel(x, y, fx, fy, cx, cy, k1, k2, p1, p2):
    """COLMAP's OPENCV projection of normalised (x, y), in our pixel-centre convention."""
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + 2 * p2 * x * y + p1 * (r2 + 2 * y * y)
    return fx * xd + cx - 0.5, fy * yd + cy - 0.5


def _blob(x, y, sigma=1.5):
    ys, xs = np.mgrid[0:H, 0:W]
    value = 40 + 200 * np.exp(-((xs - x) ** 2 + (ys - y) ** 2) / (2 * sigma**2))
    return np.repeat(np.round(value).astype(np.uint8)[..., None], 3, axis=2)


def _centroid(image):
    weight = image[..., 0].astype(np.float64) - 40
    weight[weight < 20] = 0
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    return np.array([(xs * weight).sum(), (ys * weight).sum()]) / weight.sum()


def write_colmap_day(day_dir, model_text=(CAMERAS_TXT, IMAGES_TXT, POINTS_TXT)):
    """A COLMAP project by hand: sparse/0/*.txt, images/a.png and b.png (a blob where POINT is seen),
    masks/a.png and masks/b.png.png (COLMAP's mask naming)."""
    (day_dir / "sparse" / "0").mkdir(parents=True)
    for name, text in zip(("cameras", "images", "points3D"), model_text):
        (day_dir / "sparse" / "0" / f"{name}.txt").write_text(text)
    (day_dir / "images").mkdir()
    (day_dir / "masks").mkdir()
    a = (50 * 0.2 / 3 + 20 - 0.5, 52 * -0.1 / 3 + 15 - 0.5)  # camera point (0.2, -0.1, 3)
    # camera point (0.2, 0.2, 3.5) through camera 2
    b = _opencv_pixel(0.2 / 3.5, 0.2 / 3.5, 45, 46, 19.5, 15.5, -0.05, 0.01, 0.002, -0.001)
    for name, mask_name, pixel in (("a.png", "a.png", a), ("b.png", "b.png.png", b)):
        cv2.imwrite(str(day_dir / "images" / name), _blob(*pixel))
        cv2.imwrite(str(day_dir / "masks" / mask_name), np.where(_disc(20, 15, 10), 255, 0).astype(np.uint8))
    return day_dir, a


def test_hand_written_colmap_text_model_imports_with_the_right_poses(tmp_path, capsys):
    day, pixel_a = write_colmap_day(tmp_path / "pot7_2025-06-02")
    out = tmp_path / "plant"
    code, stdout, err = _import(capsys, day / "sparse" / "0", "--out", out)  # the date is the project folder's
    assert code == 0, err
    assert "1 pinhole; 1 undistorted from OPENCV distortion" in stdout and "+ points.ply" in stdout
    plant = load_plant(out)
    assert [d.date for d in plant.days] == ["2025-06-02"]
    a, b = plant.rig.camera("a"), plant.rig.camera("b")
    assert a.project(POINT[None])[0][0] == pytest.approx(pixel_a, abs=1e-12)
    # b's image was undistorted: the blob drawn where OPENCV put the point is now at the pinhole projection.
    xy, _ = b.pinhole().project(POINT[None])
    assert xy[0] == pytest.approx([45 * 0.2 / 3.5 + 19.0, 46 * 0.2 / 3.5 + 15.0])
    assert np.linalg.norm(_centroid(read_image(out / "2025-06-02" / "images" / "b.png")) - xy[0]) < 0.15
    assert filecmp.cmp(out / "2025-06-02" / "images" / "a.png", day / "images" / "a.png", shallow=False)
    from growsplat.io.cloud_io import read_cloud

    cloud = read_cloud(out / "2025-06-02" / "points.ply")
    assert np.array_equal(cloud.points, [[0.2, -0.1, 1.0], [-0.1, 0.05, 0.9]])
    assert np.array_equal(np.round(cloud.colors * 255), [[255, 0, 0], [10, 200, 30]])
    assert main(["validate", str(out)]) == 0


def _write_binary_model(folder, model):
    """cameras.bin, images.bin, points3D.bin of a model, packed here after COLMAP's layout."""
    ids = {"PINHOLE": 1, "OPENCV": 4}
    folder.mkdir(parents=True)
    cams = struct.pack("<Q", len(model.cameras))
    for c in model.cameras.values():
        cams += struct.pack(f"<iiQQ{len(c.params)}d", c.camera_id, ids[c.model], c.width, c.height, *c.params)
    (folder / "cameras.bin").write_bytes(cams)
    images = struct.pack("<Q", len(model.images))
    for im in model.images:
        images += struct.pack("<i7di", im.image_id, *im.qvec, *im.tvec, im.camera_id) + im.name.encode() + b"\0"
        images += struct.pack("<Q", 1) + struct.pack("<ddq", 1.5, 2.5, -1)
    (folder / "images.bin").write_bytes(images)
    points = struct.pack("<Q", len(model.points))
    for i, (p, c) in enumerate(zip(model.points.points, np.round(model.points.colors * 255).astype(int))):
        points += struct.pack("<Q3d3BdQ", i + 1, *p, *c, 0.5, 2) + struct.pack("<iiii", 1, 0, 2, 0)
    (folder / "points3D.bin").write_bytes(points)


def test_binary_model_reads_as_its_text_twin(tmp_path):
    day, _ = write_colmap_day(tmp_path / "text")
    text = read_model(day / "sparse" / "0")
    _write_binary_model(tmp_path / "bin" / "sparse" / "0", text)
    binary = read_model(tmp_path / "bin" / "sparse" / "0")
    assert binary.cameras == text.cameras
    fields = lambda model: [(i.image_id, i.camera_id, i.name) for i in model.images]  # noqa: E731
    assert fields(binary) == fields(text)
    assert all(np.array_equal(p.T_cam_world, q.T_cam_world) for p, q in zip(binary.images, text.images))
    assert np.array_equal(binary.points.points, text.points.points)
    assert np.array_equal(binary.points.colors, text.points.colors)
    images_bin = tmp_path / "bin" / "sparse" / "0" / "images.bin"
    images_bin.write_bytes(images_bin.read_bytes()[:-5])
    with pytest.raises(ColmapError, match="images.bin: truncated or not a COLMAP images.bin"):
        read_model(images_bin.parent)


def _points3d_reference(path):
    """points3D.bin parsed as COLMAP's WritePoints3DBinary lays it out: uint64 count, then per point
    uint64 id, 3 float64 xyz, 3 uint8 rgb, float64 error, uint64 track length L, L x 2 int32."""
    raw = path.read_bytes()
    (count,) = struct.unpack_from("<Q", raw, 0)
    offset, xyz, rgb = 8, [], []
    for _ in range(count):
        fields = struct.unpack_from("<Q3d3BdQ", raw, offset)
        xyz.append(fields[1:4])
        rgb.append(fields[4:7])
        offset += struct.calcsize("<Q3d3BdQ") + 8 * fields[8]
    assert offset == len(raw)
    return np.array(xyz), np.array(rgb) / 255.0


def test_binary_readers_on_the_fern_model(shared_data):
    sparse = shared_data / "llff_fern" / "sparse" / "0"
    if not (sparse / "cameras.bin").is_file():
        pytest.skip(f"{sparse}/cameras.bin not found")
    (camera,) = read_cameras_bin(sparse / "cameras.bin").values()
    assert (camera.model, camera.width, camera.height) == ("SIMPLE_RADIAL", 4032, 3024)
    assert camera.params[:3] == pytest.approx((3260.5, 2016.0, 1512.0), abs=0.1)
    points = read_points3d_bin(sparse / "points3D.bin")
    xyz, rgb = _points3d_reference(sparse / "points3D.bin")
    assert len(points) > 1000
    assert np.array_equal(points.points, xyz) and np.array_equal(points.colors, rgb)


# ------------------------------------------------------------------------------------- bad input
def _day(t):
    return write_nerfstudio_day(t / "2025-06-01", [SEED, SEED])


def _empty(t):
    (t / "2025-06-01").mkdir()
    return t / "2025-06-01"


def _without(path):
    path.unlink()
    return path.parents[1]


def _edited(src, change):
    data = json.loads((src / "transforms.json").read_text())
    change(data)
    (src / "transforms.json").write_text(json.dumps(data))
    return src


def _colmap_with_camera(t, line):
    return write_colmap_day(t / "2025-06-02", (CAMERAS_TXT.replace("1 PINHOLE 40 30 50 52 20 15", line), IMAGES_TXT,
                                                POINTS_TXT))[0]  # fmt: skip


def _moved_second_day(t):
    return [write_nerfstudio_day(t / "2025-06-01", [SEED, SEED]),
            write_nerfstudio_day(t / "2025-06-03", [SEED, SEED], shift_m=0.01)]  # fmt: skip


# case: (SRC arguments from the input folder, what the error line says)
BAD = {
    "no transforms.json": (lambda t: [_empty(t), "--format", "nerfstudio"], "2025-06-01/transforms.json: not found"),
    "neither format": (lambda t: [_empty(t)], "neither a nerfstudio folder (transforms.json) nor a COLMAP model"),
    "image missing": (lambda t: [_without(_day(t) / "images" / "view0.png")],
                      "images/view0.png not found; fix the frame's file_path"),
    "mask missing": (lambda t: [_without(_day(t) / "masks" / "view0.png")], "frame #0: no plant mask for view0.png"),
    "unknown nerfstudio model": (lambda t: [_edited(_day(t), lambda d: d.update(camera_model="OPENCV_FISHEYE"))],
                                 "camera_model OPENCV_FISHEYE is not imported"),
    "unknown COLMAP model": (lambda t: [_colmap_with_camera(t, "1 FOV 40 30 50 52 20 15 0.1")],
                             "camera 1 has model FOV, which growsplat does not import"),
    "missing intrinsics": (lambda t: [_edited(_day(t), lambda d: d.pop("w"))], "frame #0 lacks w;"),
    "image size": (lambda t: [write_nerfstudio_day(t / "2025-06-01", [SEED, SEED], size=(41, 30))],
                   "view0.png: image is 40x30 px but its camera in"),
    "no date": (lambda t: [write_nerfstudio_day(t / "day_one", [SEED])], "day_one: no capture date (YYYY-MM-DD)"),
    "moved camera": (_moved_second_day, "camera view0 of day 2025-06-03 differs from the first day's (2025-06-01) by"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_line_exit_1_and_writes_nothing(tmp_path, capsys, case):
    make, message = BAD[case]
    (tmp_path / "in").mkdir()
    argv = make(tmp_path / "in")
    code, stdout, err = _import(capsys, *argv, "--out", tmp_path / "out" / "plant")
    assert code == 1 and len(err) == 1 and message in err[0], err
    assert err[0].startswith("growsplat import: ")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_refuses_a_non_empty_output_folder_and_a_dateless_date(tmp_path, capsys):
    src = write_nerfstudio_day(tmp_path / "2025-06-01", [SEED])
    (tmp_path / "plant").mkdir()
    (tmp_path / "plant" / "notes.txt").write_text("mine")
    code, _, err = _import(capsys, src, "--out", tmp_path / "plant")
    assert code == 1 and err == [f"growsplat import: {tmp_path / 'plant'}: output folder is not empty; choose a new "
                                 "folder or overwrite it (--overwrite)"]  # fmt: skip
    assert sorted(p.name for p in (tmp_path / "plant").iterdir()) == ["notes.txt"]
    code, _, err = _import(capsys, src, "--out", tmp_path / "new", "--date", "2025-02-30")
    assert code == 1 and "--date 2025-02-30: not a calendar date" in err[0] and not (tmp_path / "new").exists()
    assert _import(capsys, src, "--out", tmp_path / "plant", "--overwrite", "--date", "2025-07-01")[0] == 0
    assert (tmp_path / "plant" / "notes.txt").read_text() == "mine" and (tmp_path / "plant" / "2025-07-01").is_dir()
