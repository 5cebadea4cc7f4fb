"""A synthetic rig as hard as a real one (growsplat.synthetic.realism): each recorded effect measured
back from the written files against independent references (an ideal render of the same seed, our
own sRGB curve, vignetting law, camera drift and ray-cast distances), and the ground truth still exact
for a plant that moves between days."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from growsplat.geometry import make_transform, transform_points
from growsplat.io.halcon import read_halcon_rig
from growsplat.io.cloud_io import read_labelled_cloud_ply
from growsplat.io.images import read_image, read_mask
from growsplat.rig import Rig
from growsplat.synthetic import (
    DEFAULT_REALISM,
    PART_POT,
    PART_SOIL,
    REALISM,
    GrowthParams,
    Mesh,
    Realism,
    Shading,
    SyntheticConfig,
    capture_ages_days,
    generate,
    make_rig,
    motion_yaw,
    organ_truth,
    plant_mesh,
    plant_mesh_at_age,
    read_ground_truth,
    read_mesh_ply,
    render_day,
)
from growsplat.synthetic.dataset import read_flow
from growsplat.synthetic.plant import STREAM_FLOW, material_flow, plant_motion, stream_rng

W, H, DAYS, SEED = 96, 80, 3, 5
# An older plant than the default first capture, so that it covers enough pixels of a small image.
GROWTH = GrowthParams(first_capture_age_days=28.0)


def _config(realism: Realism | None = None) -> SyntheticConfig:
    base = SyntheticConfig(growth=GROWTH, points_per_day=3000)
    return base if realism is None else dataclasses.replace(base, realism=realism)


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("realism")
    out = {"default": generate(root / "default", DAYS, W, H, SEED, "cpu", _config())}
    for name in ("none", "real", "hard"):
        out[name] = generate(root / name, DAYS, W, H, SEED, "cpu", _config(REALISM[name]))
    return out


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _json(folder: Path) -> dict:
    return json.loads((folder / "ground_truth.json").read_text())


def _cameras(folder: Path, day: int) -> list[dict]:
    return _json(folder)["days"][day]["realism"]["cameras"]


def _day_dir(folder: Path, day: int) -> Path:
    return folder / _json(folder)["days"][day]["date"]


# ----------------------------------------------------------------------------- independent references
def _linear(code: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of 8-bit codes."""
    c = code.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _vignetting(cam, falloff: float) -> np.ndarray:
    """1 - falloff (r / r_corner)^2 about the principal point; r_corner reaches the farthest pixel corner."""
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    corners = np.array([[x, y] for x in (-0.5, cam.width - 0.5) for y in (-0.5, cam.height - 0.5)])
    corner2 = ((corners - [cam.cx_px, cam.cy_px]) ** 2).sum(1).max()
    return 1.0 - falloff * ((xs - cam.cx_px) ** 2 + (ys - cam.cy_px) ** 2) / corner2


def _flat_background(ideal: np.ndarray, margin_px: int = 5) -> np.ndarray:
    """(H, W) bool: pixels of the ideal image whose whole (2 margin + 1)^2 window is plain background,
    so that neither a drift of the camera nor a blur brings the plant or the pot into them."""
    code = np.round(np.asarray(Shading().background_rgb) * 255).astype(np.uint8)
    plain = np.all(ideal == code, axis=-1).astype(np.uint8)
    return cv2.erode(plain, np.ones((2 * margin_px + 1,) * 2, np.uint8), borderType=cv2.BORDER_REPLICATE) > 0


def _render_camera(cam, record: dict):
    """The camera that took the image: the written pose turned by the recorded rotation (camera frame)
    and its centre moved by the recorded shift (rig frame)."""
    R = Rotation.from_rotvec(np.radians(record["drift_rotation_deg"])).as_matrix() @ cam.T_cam_world[:3, :3]
    centre = -cam.T_cam_world[:3, :3].T @ cam.T_cam_world[:3, 3] + np.asarray(record["drift_centre_m"])
    return dataclasses.replace(cam, T_cam_world=make_transform(R, -R @ centre))


def _growth(folder: Path) -> GrowthParams:
    """The plant a folder's ground_truth.json names (its growth record)."""
    return GrowthParams(**{**_json(folder)["growth"], "start_date": GROWTH.start_date})


def _scene(folder: Path, day: int) -> Mesh:
    """Day ``day``'s plant, pot and soil in its rig frame (the mesh PLY has the same vertices but
    colours quantised to 8 bits, so renders are made from the generator's own mesh)."""
    return plant_mesh(_growth(folder), day).transformed(read_ground_truth(folder)[day].T_rig_plant)


def _open3d_scene(mesh: Mesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    vertices, faces = mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32)
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))
    return scene


def _distance_to_surface(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    import open3d as o3d

    return _open3d_scene(mesh).compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


# ------------------------------------------------------------------------------------------------ tests
def test_presets_and_the_ideal_capture_stays_byte_identical(folders):
    assert DEFAULT_REALISM == "real" and set(REALISM) == {"none", "real", "hard"}
    assert REALISM["none"] == Realism() and SyntheticConfig().realism == REALISM["none"]
    assert _files(folders["none"]) == _files(folders["default"]), "none must be the generator without realism"
    truth = _json(folders["none"])
    assert "realism" not in truth and all("realism" not in day for day in truth["days"])
    assert "leaf_motion_deg" not in truth["growth"] and "sway_deg" not in truth["growth"]
    # The ideal images are the renderer's own, through the written rig.
    day = read_ground_truth(folders["none"])[1]
    images, masks = render_day(make_rig(W, H), _scene(folders["none"], 1), "cpu", Shading())
    for c, name in enumerate(make_rig(W, H).names):
        assert np.array_equal(read_image(folders["none"] / day.date / "images" / f"{name}.png"), images[c])
        assert np.array_equal(read_mask(folders["none"] / day.date / "masks" / f"{name}.png"), masks[c])
    real = _json(folders["real"])
    assert real["realism"] == {"preset": "real", **json.loads(json.dumps(dataclasses.asdict(REALISM["real"])))}
    assert real["growth"]["leaf_motion_deg"] == 3.0 and real["growth"]["sway_deg"] == 1.0


def test_exposure_and_white_balance_are_measured_back_against_the_ideal_render(folders):
    rig = read_halcon_rig(folders["real"] / "calibration")
    exposures = []
    for day in range(DAYS):
        records = _cameras(folders["real"], day)
        for cam, record in zip(rig.cameras, records):
            ideal = read_image(_day_dir(folders["none"], day) / "images" / f"{cam.name}.png")
            real = read_image(_day_dir(folders["real"], day) / "images" / f"{cam.name}.png")
            flat = _flat_background(ideal)
            assert flat.sum() > 1500, f"{cam.name}: too little plain background to measure on"
            # Fit gain = a (1 - v q), q = (r / r_corner)^2, to the ratio of linear light in each channel:
            # a is the exposure times the white balance, v the vignetting.
            q = 1.0 - _vignetting(cam, 1.0)[flat]
            ratio = _linear(real)[flat] / _linear(ideal)[flat]
            slope, intercept = np.polyfit(q, ratio, 1)
            expected = record["exposure"] * np.asarray(record["white_balance"])
            where = f"day {day} {cam.name}"
            np.testing.assert_allclose(intercept, expected, rtol=0.005, err_msg=where)
            np.testing.assert_allclose(-slope / intercept, record["vignetting"], atol=0.01, err_msg=where)
        exposures.append([r["exposure"] for r in records])
    exposures = np.array(exposures)
    dark = exposures < 0.75
    assert np.all(dark.sum(1) == 3) and np.all(dark == dark[0]), "the same 3 cameras are darker every day"
    assert np.all(exposures[dark] >= 0.5 * 0.94) and np.all(exposures[dark] <= 0.7 * 1.06)
    assert np.all(np.abs(np.diff(exposures, axis=0)) > 0), "exposure changes from day to day"
    balance = np.array([[r["white_balance"] for r in _cameras(folders["real"], d)] for d in range(DAYS)])
    assert np.all(balance[..., 1] == 1.0) and np.abs(balance - 1).max() > 0.02 and np.abs(balance - 1).max() <= 0.06


def test_sensor_noise_has_the_recorded_shot_and_read_variance(folders):
    rig = read_halcon_rig(folders["real"] / "calibration")
    ratios = []
    for day in range(DAYS):
        for cam, record in zip(rig.cameras, _cameras(folders["real"], day)):
            ideal = read_image(_day_dir(folders["none"], day) / "images" / f"{cam.name}.png")
            real = read_image(_day_dir(folders["real"], day) / "images" / f"{cam.name}.png")
            flat = _flat_background(ideal)
            falloff = _vignetting(cam, record["vignetting"])[..., None]
            gain = record["exposure"] * np.asarray(record["white_balance"]) * falloff
            clean = (_linear(ideal) * gain)[flat]
            residual = _linear(real)[flat] - clean
            # 8-bit coding adds the variance of a uniform step of one code, in linear light.
            step = _linear(np.minimum(real[flat].astype(int) + 1, 255)) - _linear(real[flat])
            expected = record["shot_noise"] ** 2 * clean + record["read_noise"] ** 2 + step**2 / 12
            ratios.append(residual.var() / expected.mean())
    ratios = np.array(ratios)
    # Over 15000 pixel values per camera: the variance is known to ~1 %.
    assert np.all((ratios > 0.95) & (ratios < 1.05)), np.round(ratios, 3)
    assert abs(np.median(ratios) - 1) < 0.01


def test_masks_carry_the_recorded_errors_around_the_drifted_silhouette(folders):
    rig = read_halcon_rig(folders["real"] / "calibration")
    kernel = lambda r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))  # noqa: E731
    ious, seen = [], {"edge": 0, "lost": 0, "hole": 0, "blob": 0}
    for day in range(DAYS):
        records = _cameras(folders["real"], day)
        cams = Rig(tuple(_render_camera(cam, r) for cam, r in zip(rig.cameras, records)))
        _, silhouettes = render_day(cams, _scene(folders["real"], day), "cpu", Shading())
        for cam, record, silhouette in zip(rig.cameras, records, silhouettes):
            mask = read_mask(_day_dir(folders["real"], day) / "masks" / f"{cam.name}.png")
            sil = silhouette.astype(np.uint8)
            union = np.count_nonzero(mask | silhouette)
            assert record["mask_iou"] == pytest.approx(np.count_nonzero(mask & silhouette) / union, abs=1e-12)
            ious.append(record["mask_iou"])
            edge, blob = record["mask_edge_px"], record["mask_blob_px"]
            assert abs(edge) <= 2
            lost = record["mask_lost_px"] + record["mask_hole_px"]
            if edge > 0:
                grown = cv2.dilate(sil, kernel(edge)) > 0
                assert np.count_nonzero(mask & ~grown) == blob
                assert np.count_nonzero(silhouette & ~mask) <= lost
                assert mask.sum() > silhouette.sum() + lost, f"{cam.name}: dilation not visible"
            elif edge < 0:
                assert np.count_nonzero(mask & ~silhouette) == blob
                shrunk = cv2.erode(sil, kernel(-edge)) > 0
                assert np.count_nonzero(shrunk & ~mask) <= lost
                assert mask.sum() < silhouette.sum() + blob, f"{cam.name}: erosion not visible"
            else:
                assert np.count_nonzero(mask ^ silhouette) == lost + blob
            seen["edge"] += edge != 0
            seen["lost"] += record["mask_lost_px"] > 0
            seen["hole"] += record["mask_hole_px"] > 0
            seen["blob"] += blob > 0
    assert all(count > 0 for count in seen.values()), seen
    # Stated range: an edge error keeps the area within a factor 2, so no view loses its plant.
    assert 0.4 < min(ious) and 0.7 < np.mean(ious) < 0.97, np.round(ious, 2)


def test_calibration_drift_is_small_and_recorded_and_the_written_rig_is_nominal(folders, tmp_path):
    written, nominal = read_halcon_rig(folders["real"] / "calibration"), make_rig(W, H)
    for a, b in zip(written.cameras, nominal.cameras):
        np.testing.assert_allclose(a.T_cam_world, b.T_cam_world, atol=1e-12)
    rms = []
    for day in range(DAYS):
        scene = _scene(folders["real"], day)
        points = scene.vertices[np.unique(scene.faces[scene.plant_faces])]
        for cam, record in zip(written.cameras, _cameras(folders["real"], day)):
            moved = _render_camera(cam, record)
            d = moved.project(points)[0] - cam.project(points)[0]
            measured = float(np.sqrt(np.mean((d**2).sum(1))))
            assert measured == pytest.approx(record["drift_rms_px"], rel=1e-6)
            rms.append(measured)
    assert 0.15 < min(rms) and max(rms) < 1.5 and np.std(rms) > 0.1, np.round(rms, 2)
    # The images are rendered through exactly the recorded drift: with drift alone, the written
    # images and masks are the renderer's through our own drifted rig, and not through the nominal one.
    drift_only = generate(tmp_path / "drift", 1, W, H, SEED, "cpu", _config(Realism(drift_px=(0.5, 1.0))))
    (record,) = _json(drift_only)["days"]
    cams = Rig(tuple(_render_camera(c, r) for c, r in zip(written.cameras, record["realism"]["cameras"])))
    images, masks = render_day(cams, _scene(drift_only, 0), "cpu", Shading())
    _, nominal_masks = render_day(nominal, _scene(drift_only, 0), "cpu", Shading())
    for c, name in enumerate(written.names):
        assert np.array_equal(read_image(drift_only / record["date"] / "images" / f"{name}.png"), images[c])
        assert np.array_equal(read_mask(drift_only / record["date"] / "masks" / f"{name}.png"), masks[c])
    assert (masks != nominal_masks).sum() > 15 * 5


def test_defocus_blur_has_the_recorded_sigma(folders, tmp_path):
    from scipy.ndimage import gaussian_filter

    folder = generate(tmp_path / "blur", 1, W, H, SEED, "cpu", _config(Realism(blur_sigma_px=(0.3, 1.0))))
    (record,) = _json(folder)["days"]
    day_dir, ideal_dir = folder / record["date"], _day_dir(folders["none"], 0)
    sigmas = []
    for camera in record["realism"]["cameras"]:
        ideal = _linear(read_image(ideal_dir / "images" / f"{camera['camera']}.png"))
        blurred = _linear(read_image(day_dir / "images" / f"{camera['camera']}.png"))
        # Blur alone: the image is the ideal one blurred in linear light (within 8-bit coding), and
        # the sigma that explains it best is the recorded one.
        error = {s: np.abs(gaussian_filter(ideal, (s, s, 0), mode="reflect") - blurred).mean()
                 for s in np.round(np.arange(0.2, 1.21, 0.05), 2)}  # fmt: skip
        best = min(error, key=error.get)
        assert abs(best - camera["blur_sigma_px"]) <= 0.05, (camera["camera"], best, camera["blur_sigma_px"])
        sigmas.append(camera["blur_sigma_px"])
    assert 0.3 <= min(sigmas) and max(sigmas) <= 1.0 and np.ptp(sigmas) > 0.3


def test_leaf_offsets_show_in_the_organ_truth(tmp_path):
    folder = generate(tmp_path / "leaves", 2, 64, 48, SEED, "cpu", _config(Realism(leaf_motion_deg=3.0)))
    still = dataclasses.replace(GROWTH, seed=SEED)
    offsets = []
    for day, record in enumerate(_json(folder)["days"]):
        assert record["realism"]["sway_deg"] == [0.0, 0.0, 0.0]
        cameras = record["realism"]["cameras"]
        assert all(camera["exposure"] == 1.0 and camera["drift_rms_px"] == 0.0 for camera in cameras)
        before = {leaf["id"]: leaf for leaf in organ_truth(still, day)["leaves"]}
        assert [leaf["id"] for leaf in record["leaves"]] == [m["id"] for m in record["realism"]["leaves"]]
        for leaf, motion in zip(record["leaves"], record["realism"]["leaves"]):
            old = before[leaf["id"]]
            turn = (leaf["azimuth_deg"] - old["azimuth_deg"] + 180) % 360 - 180
            # The leaf turns rigidly about its insertion: its centroid's azimuth turns by the azimuth
            # offset, its inclination by the elevation offset (but for the small side-ways lean a
            # rolled blade gives its centroid).
            assert turn == pytest.approx(motion["azimuth_offset_deg"], abs=0.05)
            lift = leaf["inclination_deg"] - old["inclination_deg"]
            assert lift == pytest.approx(motion["elevation_offset_deg"], abs=0.05)
            # Size and insertion do not move.
            for key in ("area_m2", "length_m", "max_width_m", "insertion_height_m"):
                assert leaf[key] == pytest.approx(old[key], rel=1e-9)
            offsets += [motion["azimuth_offset_deg"], motion["elevation_offset_deg"]]
    assert 1.5 < np.std(offsets) < 4.5 and np.abs(offsets).max() <= 2.5 * 3.0 + 1e-9


def test_sway_tilts_the_whole_plant_about_its_base():
    moving = GrowthParams(seed=SEED, first_capture_age_days=28.0, sway_deg=1.0)
    still = dataclasses.replace(moving, sway_deg=0.0)
    for day in range(DAYS):
        sway = plant_motion(moving, day).sway
        a, b = plant_mesh(moving, day), plant_mesh(still, day)
        assert sway[2] == 0.0 and 0.0 < np.degrees(np.linalg.norm(sway)) <= 2.5 * np.sqrt(2)
        R = Rotation.from_rotvec(sway).as_matrix()
        pot = np.isin(b.face_part, (PART_POT, PART_SOIL))
        plant_vertices = np.unique(b.faces[~pot])
        np.testing.assert_allclose(a.vertices[plant_vertices], b.vertices[plant_vertices] @ R.T, atol=1e-12)
        pot_vertices = np.unique(b.faces[pot])
        np.testing.assert_array_equal(a.vertices[pot_vertices], b.vertices[pot_vertices])


def test_a_moving_plants_ground_truth_is_exact(folders):
    folder = folders["real"]
    truth = read_ground_truth(folder)
    growth = _growth(folder)
    assert growth.leaf_motion_deg == 3.0 and growth.seed == SEED
    for older, newer in zip(truth, truth[1:]):
        points, moved, organ = read_flow(newer.flow_from_previous_path)
        scenes = [_scene(folder, day.day_index) for day in (older, newer)]
        for scene, cloud in zip(scenes, (points, moved)):
            for i in np.unique(organ):
                distance = _distance_to_surface(scene.select_faces(scene.face_organ() == i), cloud[organ == i])
                assert distance.max() < 2e-6, f"organ {i}: {distance.max():.2e} m off its true surface"
        # The motion is in the flow: a still plant's flow ends elsewhere.
        still = dataclasses.replace(growth, leaf_motion_deg=0.0, sway_deg=0.0)
        rng = stream_rng(still, STREAM_FLOW, older.day_index)
        grown = transform_points(newer.T_rig_plant, material_flow(still, older.day_index, newer.day_index,
                                                                  len(points), rng)["moved"])  # fmt: skip
        assert np.median(np.linalg.norm(grown - moved, axis=1)) > 1e-3
    for day in truth:
        expected = organ_truth(growth, day.day_index)
        assert day.leaves == expected["leaves"] and day.stem == expected["stem"]
        assert day.leaf_area_m2 == pytest.approx(sum(leaf["area_m2"] for leaf in day.leaves), rel=1e-12)
        mesh, labelled = read_mesh_ply(day.mesh_path), read_labelled_cloud_ply(day.organs_path)
        np.testing.assert_array_equal(mesh.vertices, plant_mesh(growth, day.day_index).vertices)
        # points.ply's organ labels: each point within the sensor noise (6 sigma) of its organ's moved surface.
        scene, (cloud, organ) = _scene(folder, day.day_index), labelled
        for i in np.unique(organ[organ >= 0]):
            distance = _distance_to_surface(scene.select_faces(scene.face_organ() == i), cloud.points[organ == i])
            assert distance.max() < 6 * SyntheticConfig().point_noise_m


def test_the_rigid_part_of_a_days_motion_is_the_best_rotation_about_the_stem_base(folders):
    """motion_yaw_deg against scipy's weighted Kabsch (Rotation.align_vectors) of the still plant's
    face centroids onto the moved plant's, its turn about z read from scipy's quaternion."""
    truth = read_ground_truth(folders["real"])
    growth = _growth(folders["real"])
    ages = capture_ages_days(growth, DAYS)
    for day in truth:
        moved = plant_mesh(growth, day.day_index).plant_only()
        still = plant_mesh_at_age(growth, ages[day.day_index]).plant_only()
        R, _ = Rotation.align_vectors(moved.vertices[moved.faces].mean(axis=1), still.vertices[still.faces].mean(axis=1),
                                      weights=still.face_areas())  # fmt: skip
        x, y, z, w = R.as_quat()
        assert day.motion_yaw_deg == pytest.approx(np.degrees(2 * np.arctan2(z, w)), abs=1e-6)
        turn = Rotation.from_euler("z", day.motion_yaw_deg, degrees=True).as_matrix()
        np.testing.assert_allclose(day.T_rig_stance, day.T_rig_plant @ make_transform(turn, np.zeros(3)), atol=1e-12)
    assert max(abs(day.motion_yaw_deg) for day in truth) > 0.3
    # A sway alone tilts about the base and turns nothing; a still plant stands where its pot does.
    swaying = dataclasses.replace(_growth(folders["real"]), leaf_motion_deg=0.0)
    assert all(abs(motion_yaw(swaying, d)) < 1e-9 for d in range(DAYS))
    for day in read_ground_truth(folders["none"]):
        assert day.motion_yaw_deg == 0.0
        np.testing.assert_array_equal(day.T_rig_stance, day.T_rig_plant)


def test_hard_has_one_badly_exposed_camera_a_day_and_neighbouring_leaves(folders):
    rig = read_halcon_rig(folders["hard"] / "calibration")
    intruders = 0
    for day in range(DAYS):
        records = _cameras(folders["hard"], day)
        flagged = [r["camera"] for r in records if r["exposure_error"]]
        assert len(flagged) == 1 and [r["exposure"] for r in records if r["exposure_error"]][0] in (0.3, 2.5)
        strong = []
        for cam, record in zip(rig.cameras, records):
            ideal = read_image(_day_dir(folders["none"], day) / "images" / f"{cam.name}.png")
            hard = read_image(_day_dir(folders["hard"], day) / "images" / f"{cam.name}.png")
            mask = read_mask(_day_dir(folders["hard"], day) / "masks" / f"{cam.name}.png")
            flat = _flat_background(ideal) & ~(cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)
            falloff = _vignetting(cam, record["vignetting"])[flat]
            green = _linear(hard[..., 1])[flat] / _linear(ideal[..., 1])[flat] / falloff
            clipped = (hard[..., 1][flat] == 255).mean()
            if np.median(green) < 0.42 or clipped > 0.5:
                strong.append(cam.name)
            # A neighbour's leaf reaches in from a border: in the mask there and green in the image.
            border = np.zeros(mask.shape, bool)
            border[[0, -1], :] = border[:, [0, -1]] = True
            on_border = mask & border
            assert on_border.any() == (record["intruder_px"] > 0), cam.name
            if record["intruder_px"]:
                intruders += 1
                pixels = hard[on_border].astype(int)
                assert np.mean((pixels[:, 1] > pixels[:, 0]) & (pixels[:, 1] > pixels[:, 2])) > 0.8
                assert mask.sum() >= record["intruder_px"]
        assert strong == flagged, f"day {day}: measured {strong}, recorded {flagged}"
    assert intruders >= 3
    # The real preset has neither.
    for day in range(DAYS):
        assert not any(r["exposure_error"] or r["intruder_px"] for r in _cameras(folders["real"], day))


def test_same_seed_same_bytes(tmp_path):
    a, b, c = (generate(tmp_path / name, 2, 64, 48, seed, "cpu", _config(REALISM["hard"]))
               for name, seed in (("a", 3), ("b", 3), ("c", 4)))  # fmt: skip
    files_a, files_c = _files(a), _files(c)
    assert files_a == _files(b)
    assert files_a["ground_truth.json"] != files_c["ground_truth.json"]
    pngs = [name for name in files_a if name.endswith(".png")]
    assert sum(files_a[n] != files_c.get(n) for n in pngs) > len(pngs) // 2


def test_a_plant_moves_in_one_place():
    from growsplat.synthetic.realism import with_motion

    own = GrowthParams(leaf_motion_deg=2.0)
    assert with_motion(own, REALISM["none"]) == own
    assert with_motion(GrowthParams(), REALISM["real"]).leaf_motion_deg == 3.0
    with pytest.raises(ValueError, match="set leaf_motion_deg and sway_deg in one of them"):
        with_motion(own, REALISM["real"])
