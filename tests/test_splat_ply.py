"""Splat PLY (INRIA layout) and camera JSON files, and the ``growsplat render`` verb."""

from __future__ import annotations

import json

import numpy as np
import plyfile
import pytest
import torch
from reference_renderer import look_at_camera, random_splats

from growsplat.cli import main
from growsplat.io.camera_json import CameraJsonError, read_camera_json, write_camera_json
from growsplat.io.images import read_image
from growsplat.io.splat_ply import SplatPlyError, read_splat_ply, splat_ply_properties, write_splat_ply
from growsplat.raster import rasterize


@pytest.mark.parametrize("degree", [0, 1, 3])
def test_round_trip_is_exact(tmp_path, degree):
    splats = random_splats(50, torch.Generator().manual_seed(degree), sh_degree=degree)
    write_splat_ply(tmp_path / "s.ply", splats)
    back = read_splat_ply(tmp_path / "s.ply")
    for name, t in splats.tensors().items():
        assert torch.equal(getattr(back, name), t), name


def test_layout_is_inria(tmp_path):
    """Property order and channel-major f_rest, checked on the raw file."""
    splats = random_splats(4, torch.Generator().manual_seed(0), sh_degree=2)
    write_splat_ply(tmp_path / "s.ply", splats)
    data = plyfile.PlyData.read(str(tmp_path / "s.ply"))
    vertex = data["vertex"]
    names = [p.name for p in vertex.properties]
    assert names[:9] == ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    assert names[9:33] == [f"f_rest_{j}" for j in range(24)]
    assert names[33:] == ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    assert names == splat_ply_properties(2)
    assert all(p.val_dtype in ("f4", "float32") for p in vertex.properties)
    # f_rest_{c * 8 + k} is rest coefficient k of channel c (all R, then G, then B)
    assert np.float32(vertex["f_rest_0"][1]) == splats.sh_rest[1, 0, 0]
    assert np.float32(vertex["f_rest_7"][2]) == splats.sh_rest[2, 7, 0]
    assert np.float32(vertex["f_rest_8"][3]) == splats.sh_rest[3, 0, 1]
    assert np.float32(vertex["f_rest_23"][0]) == splats.sh_rest[0, 7, 2]
    assert np.float32(vertex["rot_0"][1]) == splats.quats[1, 0]
    assert np.float32(vertex["opacity"][2]) == splats.logit_opacities[2]


def test_reading_gives_the_same_render(tmp_path):
    camera = look_at_camera()
    splats = random_splats(80, torch.Generator().manual_seed(4))
    write_splat_ply(tmp_path / "s.ply", splats)
    a = rasterize(splats, camera, (0.1, 0.2, 0.3))
    b = rasterize(read_splat_ply(tmp_path / "s.ply"), camera, (0.1, 0.2, 0.3))
    assert torch.equal(a.rgb, b.rgb) and torch.equal(a.depth, b.depth)


def _write_vertex(path, names, n=3):
    vertex = np.zeros(n, dtype=[(name, "f4") for name in names])
    vertex["rot_0" if "rot_0" in names else names[0]] = 1.0
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(path))


def test_missing_fields_are_named(tmp_path):
    names = [p for p in splat_ply_properties(1) if p not in ("opacity", "scale_1")]
    _write_vertex(tmp_path / "bad.ply", names)
    with pytest.raises(SplatPlyError, match=r"bad\.ply.*\['opacity', 'scale_1'\]"):
        read_splat_ply(tmp_path / "bad.ply")


def test_wrong_number_of_sh_coefficients(tmp_path):
    names = [p for p in splat_ply_properties(1) if p not in ("f_rest_7", "f_rest_8")]
    _write_vertex(tmp_path / "sh.ply", names)
    with pytest.raises(SplatPlyError, match=r"sh\.ply: 7 f_rest_\* values is not 3 \(K - 1\)"):
        read_splat_ply(tmp_path / "sh.ply")
    with pytest.raises(SplatPlyError, match="not found"):
        read_splat_ply(tmp_path / "absent.ply")


def test_zero_quaternion_is_rejected(tmp_path):
    names = splat_ply_properties(0)
    vertex = np.zeros(2, dtype=[(name, "f4") for name in names])
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(tmp_path / "q.ply"))
    with pytest.raises(SplatPlyError, match="quaternion"):
        read_splat_ply(tmp_path / "q.ply")


def test_camera_json_round_trip_and_errors(tmp_path):
    camera = look_at_camera()
    write_camera_json(tmp_path / "cam.json", camera, background=(0.1, 0.2, 0.3))
    back, background = read_camera_json(tmp_path / "cam.json")
    assert background == (0.1, 0.2, 0.3)
    assert (back.width, back.height, back.fx, back.fy, back.cx, back.cy) == (
        camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy,
    )  # fmt: skip
    assert np.array_equal(back.T_cam_world, camera.T_cam_world)

    doc = json.loads((tmp_path / "cam.json").read_text())
    cases = {
        "missing": ({k: v for k, v in doc.items() if k != "fy"}, r"missing keys \['fy'\]"),
        "size": ({**doc, "width": 0}, "'width' must be a positive integer"),
        "shape": ({**doc, "world_to_camera": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "must be 4 x 4"),
        "rotation": ({**doc, "world_to_camera": np.diag([2.0, 2.0, 2.0, 1.0]).tolist()}, "not a rotation"),
        "background": ({**doc, "background": [0.5, 2.0, 0.0]}, "'background' must be"),
        "fx": ({**doc, "fx": "70"}, "'fx' must be a finite number"),
    }
    for name, (bad, message) in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(CameraJsonError, match=rf"{name}\.json: .*{message}"):
            read_camera_json(path)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(CameraJsonError, match=r"broken\.json: not valid JSON"):
        read_camera_json(tmp_path / "broken.json")


def test_render_verb_writes_the_rasterized_image(tmp_path, capsys):
    camera = look_at_camera()
    splats = random_splats(80, torch.Generator().manual_seed(9))
    write_splat_ply(tmp_path / "s.ply", splats)
    write_camera_json(tmp_path / "cam.json", camera, background=(0.0, 0.0, 1.0))
    argv = ["render", str(tmp_path / "s.ply"), "--camera", str(tmp_path / "cam.json"), "--device", "cpu"]
    assert main([*argv, "--out", str(tmp_path / "a.png")]) == 0
    assert "a.png: 64x48 px" in capsys.readouterr().out
    expected = rasterize(splats, camera, (0.0, 0.0, 1.0)).rgb.clamp(0, 1).mul(255).round().to(torch.uint8).numpy()
    assert np.array_equal(read_image(tmp_path / "a.png"), expected)

    assert main([*argv, "--out", str(tmp_path / "b.png"), "--background", "1", "1", "1"]) == 0
    white = rasterize(splats, camera, (1.0, 1.0, 1.0)).rgb.clamp(0, 1).mul(255).round().to(torch.uint8).numpy()
    assert np.array_equal(read_image(tmp_path / "b.png"), white)

    assert main(["render", str(tmp_path / "none.ply"), "--camera", str(tmp_path / "cam.json"), "--out", str(tmp_path / "c.png"), "--device", "cpu"]) == 1
    assert "none.ply: splat PLY not found" in capsys.readouterr().err
