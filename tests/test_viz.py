"""Rerun logging: a saved recording holds the expected entities, read back with rerun's own reader."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from growsplat.camera import PinholeCamera
from growsplat.cloud import Cloud
from growsplat.data import View
from growsplat.geometry import look_at, make_transform, rot_z
from growsplat.splats import Splats, rgb_to_sh_dc
from growsplat.viz import open_logger


def small_splats(n: int, seed: int = 0) -> Splats:
    g = torch.Generator().manual_seed(seed)
    return Splats(
        means=torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.05,
        quats=torch.randn(n, 4, generator=g, dtype=torch.float64),
        log_scales=torch.full((n, 3), np.log(0.01), dtype=torch.float64),
        logit_opacities=torch.zeros(n, dtype=torch.float64),
        sh_dc=rgb_to_sh_dc(torch.rand(n, 3, generator=g, dtype=torch.float64)),
        sh_rest=torch.zeros(n, 0, 3, dtype=torch.float64),
    )


def small_views() -> list[View]:
    views = []
    for i in range(2):
        a = np.pi * i
        cam = PinholeCamera(16, 12, 20.0, 20.0, 7.5, 5.5, look_at([np.cos(a), np.sin(a), 0.5], [0, 0, 0.2]), f"cam_{i:02d}")
        image = np.full((12, 16, 3), 0.25 * (i + 1), dtype=np.float32)
        mask = np.zeros((12, 16), bool)
        mask[3:9, 4:12] = True
        views.append(View(cam.name, image, mask, cam))
    return views


def read_back(path):
    """(entity paths, archetype short names by entity, timelines) of the first recording in an .rrd."""
    from rerun.chunk import RrdReader

    schema = RrdReader(path).store().schema()
    archetypes: dict[str, set[str]] = {}
    for column in schema.component_columns():
        archetypes.setdefault(column.entity_path, set()).add(column.archetype.rsplit(".", 1)[-1])
    timelines = {column.name for column in schema.index_columns()}
    return set(schema.entity_paths()), archetypes, timelines


def columns(path, entity: str, blueprint: bool = False) -> dict[str, list]:
    """Every logged column of ``entity`` (rows of all its chunks, in file order), by column name."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    out: dict[str, list] = {}
    for chunk in reader.stream(store=reader.blueprints()[0] if blueprint else None):
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name not in ("log_time", "rerun.controls.RowId"):
                out.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


# Organ ids of the 200 points of log_two_days's cloud on its two days (-1 unassigned, 0 stem, leaves).
ORGANS = [np.repeat([-1, 0, 1, 2], 50).astype(np.int32), np.repeat([-1, 0, 1, 2, 4], 40).astype(np.int32)]
TRAITS = [{"plant_height_m": 0.05, "leaf_count": 2, "total_leaf_area_m2": 3e-4,
           "leaves": [{"id": 1, "area_m2": 2e-4}, {"id": 2, "area_m2": 1e-4}]},
          {"plant_height_m": 0.06, "leaf_count": 3, "total_leaf_area_m2": 5e-4,
           "leaves": [{"id": 1, "area_m2": 3e-4}, {"id": 2, "area_m2": 1.5e-4}, {"id": 4, "area_m2": 5e-5}]}]  # fmt: skip


def log_two_days(path) -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3)) * 0.05
    cloud = Cloud(points, rng.uniform(size=(200, 3)))
    T = make_transform(rot_z(0.05), [0.01, 0.0, 0.0])
    with open_logger(f"save:{path}", recording_name="test run") as logger:
        assert logger.enabled
        for day in range(2):
            logger.log_views(day, small_views())
            logger.log_points_init(day, cloud)
            hook = logger.training_hook(day)
            for it in range(3):
                hook(it, {"loss": 1.0 / (it + 1), "psnr": 20.0 + it, "gaussians": 100}, np.zeros((4, 5, 3)) if it == 2 else None)
            logger.log_splats(day, small_splats(30))
            logger.log_world_plant(day, small_splats(50_000 if day else 40, seed=day), max_ellipsoids=1000)
            if day:
                logger.log_registration(day, cloud.transformed(np.linalg.inv(T)), cloud, T, max_distance_m=0.01)
            logger.log_organs(day, cloud, ORGANS[day])
            logger.log_traits(day, TRAITS[day])
        assert not path.exists(), "the .rrd must appear only when the recording is complete"


def test_saved_recording_holds_the_entity_tree(tmp_path):
    path = tmp_path / "run.rrd"
    log_two_days(path)
    entities, archetypes, timelines = read_back(path)
    for cam in ("cam_00", "cam_01"):
        assert {"Pinhole", "Transform3D"} <= archetypes[f"/rig/{cam}"]
        assert archetypes[f"/rig/{cam}/image"] == {"EncodedImage"}
        assert archetypes[f"/rig/{cam}/mask"] == {"SegmentationImage"}
    assert archetypes["/day/points_init"] == {"Points3D"}
    assert archetypes["/day/splats"] == {"Ellipsoids3D"}
    assert archetypes["/train/loss"] == {"Scalars"} and archetypes["/train/psnr"] == {"Scalars"}
    assert "/train/gaussians" in entities and archetypes["/train/render"] == {"Image"}
    assert archetypes["/register/source"] == {"Points3D"} and archetypes["/register/target"] == {"Points3D"}
    assert archetypes["/register/correspondences"] == {"LineStrips3D"}
    # Day 1 has more Gaussians than max_ellipsoids: logged as points, on the same entity.
    assert archetypes["/world/plant"] == {"Ellipsoids3D", "Points3D"}
    assert archetypes["/world/organs"] == {"Points3D", "AnnotationContext"}
    for name in ("height_cm", "leaf_count", "total_leaf_area_cm2", "leaf_area_cm2/1", "leaf_area_cm2/4"):
        assert archetypes[f"/traits/{name}"] == {"Scalars"}, name
    assert {"day", "iteration"} <= timelines
    assert not list(tmp_path.glob(".run.rrd.*")), "temporary recording left behind"


def test_training_iterations_continue_across_days(tmp_path):
    path = tmp_path / "run.rrd"
    log_two_days(path)
    loss = columns(path, "/train/loss")
    assert loss["iteration"] == [0, 1, 2, 3, 4, 5]
    assert np.allclose(np.ravel(loss["Scalars:scalars"]), [1.0, 0.5, 1 / 3] * 2)
    assert columns(path, "/train/render")["iteration"] == [2, 5]


def test_organs_are_classes_of_one_colour_each_and_traits_are_scalars_per_day(tmp_path):
    from growsplat.viz import STEM_RGB, UNASSIGNED_CLASS_ID, UNASSIGNED_RGB, leaf_rgb

    path = tmp_path / "run.rrd"
    log_two_days(path)
    organs = columns(path, "/world/organs")
    assert organs["day"] == [0, 1]
    assert [np.unique(ids).tolist() for ids in organs["Points3D:class_ids"]] == [[0, 1, 2, UNASSIGNED_CLASS_ID],
                                                                                 [0, 1, 2, 4, UNASSIGNED_CLASS_ID]]
    context = organs["AnnotationContext:context"][1][0]
    by_id = {c["class_id"]: c["class_description"]["info"] for c in context}
    assert sorted(by_id) == [0, 1, 2, 4, UNASSIGNED_CLASS_ID]
    assert [by_id[i]["label"] for i in (0, 4, UNASSIGNED_CLASS_ID)] == ["stem", "leaf 4", "unassigned"]
    # colours are stored as RGBA in one u32
    rgb = lambda c: tuple((by_id[c]["color"] >> shift) & 255 for shift in (24, 16, 8))  # noqa: E731
    assert rgb(0) == STEM_RGB and rgb(UNASSIGNED_CLASS_ID) == UNASSIGNED_RGB and rgb(4) == leaf_rgb(4)
    colours = {STEM_RGB, UNASSIGNED_RGB, *(leaf_rgb(i) for i in range(1, 13))}
    assert len(colours) == 14  # every leaf its own colour, none the stem's or grey
    assert np.allclose(np.ravel(columns(path, "/traits/height_cm")["Scalars:scalars"]), [5.0, 6.0])
    assert np.allclose(np.ravel(columns(path, "/traits/total_leaf_area_cm2")["Scalars:scalars"]), [3.0, 5.0])
    leaf4 = columns(path, "/traits/leaf_area_cm2/4")
    assert leaf4["day"] == [1] and np.allclose(np.ravel(leaf4["Scalars:scalars"]), [0.5])


def test_rig_pose_is_camera_to_rig_and_principal_point_uses_pixel_corners(tmp_path):
    path = tmp_path / "rig.rrd"
    view = small_views()[1]
    with open_logger(f"save:{path}") as logger:
        logger.log_views(0, [view])
    cam = columns(path, "/rig/cam_01")
    T_rig_cam = np.linalg.inv(view.camera.T_cam_world)
    assert np.allclose(cam["Transform3D:translation"][0][0], T_rig_cam[:3, 3], atol=1e-6)
    # Rerun stores 3x3 matrices column-major.
    assert np.allclose(np.reshape(cam["Transform3D:mat3x3"][0][0], (3, 3)).T, T_rig_cam[:3, :3], atol=1e-6)
    K = np.reshape(cam["Pinhole:image_from_camera"][0][0], (3, 3)).T
    assert np.allclose(K, view.camera.K + np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]]), atol=1e-5)
    assert cam["Pinhole:resolution"][0][0] == [16.0, 12.0]


def test_registration_lines_join_matches_within_the_threshold(tmp_path):
    target = Cloud(np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]))
    source = Cloud(np.array([[0.001, 0, 0], [0.5, 0.5, 0.5], [1.0, 0.002, 0]]) - [0.1, 0, 0])
    T_target_source = make_transform(np.eye(3), [0.1, 0.0, 0.0])
    path = tmp_path / "reg.rrd"
    with open_logger(f"save:{path}") as logger:
        logger.log_registration(1, source, target, T_target_source, max_distance_m=0.01)
    strips = np.array(columns(path, "/register/correspondences")["LineStrips3D:strips"][0])
    assert np.allclose(strips, [[[0.001, 0, 0], [0, 0, 0]], [[1.0, 0.002, 0], [1, 0, 0]]])
    assert np.allclose(columns(path, "/register/source")["Points3D:positions"][0][1], [0.5, 0.5, 0.5])


def test_blueprint_opens_on_the_world_view_beside_training_and_traits(tmp_path):
    path = tmp_path / "empty.rrd"
    open_logger(f"save:{path}").close()
    viewport = columns(path, "/viewport", blueprint=True)
    assert viewport, "no blueprint saved with the recording"
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    entities = {c.entity_path for c in reader.stream(store=reader.blueprints()[0])}
    blueprint = {e: columns(path, e, blueprint=True) for e in entities}
    # Two tab containers: the scenes (the world view active) and, beside them, training and traits.
    active = [blueprint["/" + c["ContainerBlueprint:active_tab"][0][0]] for c in blueprint.values()
              if "ContainerBlueprint:active_tab" in c]  # fmt: skip
    assert len(active) == 2
    view, side = sorted(active, key=lambda c: "ViewBlueprint:class_identifier" not in c)
    assert view["ViewBlueprint:class_identifier"][0] == ["3D"]
    assert view["ViewBlueprint:space_origin"][0] == ["/world"]
    assert side["ContainerBlueprint:display_name"][0] == ["training"]
    series = {c["ViewBlueprint:space_origin"][0][0] for c in blueprint.values()
              if c.get("ViewBlueprint:class_identifier", [[None]])[0] == ["TimeSeries"]}  # fmt: skip
    assert {"/train/loss", "/train/psnr", "/traits", "/traits/leaf_area_cm2"} <= series


def test_null_logger_imports_nothing_and_does_nothing():
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from growsplat.cloud import Cloud\n"
        "from growsplat.viz import open_logger\n"
        "logger = open_logger(None)\n"
        "assert not logger.enabled and logger.training_hook(0) is None\n"
        "logger.log_points_init(0, Cloud(np.zeros((3, 3))))\n"
        "logger.log_registration(0, Cloud(np.zeros((3, 3))), Cloud(np.zeros((3, 3))), np.eye(4), 0.1)\n"
        "logger.log_views(0, [])\n"
        "logger.close()\n"
        "heavy = [m for m in ('rerun', 'open3d', 'growsplat.register.knn') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("sink", ["save:", "spawn:now", "serve:x", "file.rrd", "connects"])
def test_bad_sink_names_the_accepted_forms(sink):
    with pytest.raises(ValueError, match="save:FILE.rrd"):
        open_logger(sink)


def test_a_run_that_dies_keeps_the_previous_recording(tmp_path):
    path = tmp_path / "run.rrd"
    with open_logger(f"save:{path}", recording_name="first") as logger:
        logger.log_world_plant(0, Cloud(np.zeros((3, 3))))
    good = path.read_bytes()
    with pytest.raises(RuntimeError, match="killed mid-run"):
        with open_logger(f"save:{path}", recording_name="second") as logger:
            logger.log_world_plant(0, Cloud(np.ones((5, 3))))
            raise RuntimeError("killed mid-run")
    assert path.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]  # no partial file left
