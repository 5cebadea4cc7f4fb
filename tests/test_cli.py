import subprocess
import sys

import pytest

from growsplat import __version__
from growsplat.cli import COMMANDS, main

from conftest import make_plant


def test_version():
    out = subprocess.run([sys.executable, "-m", "growsplat.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"growsplat {__version__}"


@pytest.mark.parametrize("verb", COMMANDS)
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as info:
        main([verb, "--help"])
    assert info.value.code == 0
    assert f"growsplat {verb}" in capsys.readouterr().out


def test_validate_reports_problems_with_exit_code(tmp_path, capsys):
    make_plant(tmp_path)
    assert main(["validate", str(tmp_path)]) == 0
    (tmp_path / "2026-03-01" / "masks" / "cam_01.png").unlink()
    assert main(["validate", str(tmp_path)]) == 1
    assert "masks/cam_01.png: mask missing" in capsys.readouterr().err


def test_export_writes_transforms(tmp_path):
    make_plant(tmp_path / "plant")
    assert main(["export", str(tmp_path / "plant"), "--day", "2026-03-03", "--out", str(tmp_path / "ns")]) == 0
    import json

    import numpy as np

    from growsplat.data import load_plant
    from growsplat.io.images import read_image

    frames = json.loads((tmp_path / "ns" / "transforms.json").read_text())["frames"]
    plant = load_plant(tmp_path / "plant")
    day, cam = plant.days[1], plant.rig.cameras[2]
    assert [f["file_path"] for f in frames] == [f"images/{c}.png" for c in plant.rig.names]
    exported = read_image(tmp_path / "ns" / frames[2]["file_path"])
    assert np.array_equal(exported, cam.undistort_image(read_image(day.image_paths[2])))


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has CUDA")
def test_device_cuda_without_cuda_is_one_line_and_writes_nothing(tmp_path, capsys):
    make_plant(tmp_path / "plant")
    for verb in (["run", str(tmp_path / "plant"), "--out", str(tmp_path / "out")],
                 ["synth", str(tmp_path / "synth")]):  # fmt: skip
        assert main(verb + ["--device", "cuda"]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].endswith("; use --device cpu"), err
        assert err[0].startswith(f"growsplat {verb[0]}: --device cuda: this machine cannot run on CUDA")
    assert not (tmp_path / "out").exists() and not (tmp_path / "synth").exists()


def test_synth_realism_presets_and_a_bad_value(tmp_path, capsys):
    import json

    small = ["--days", "1", "--res", "32", "24", "--device", "cpu"]
    for preset, expected in ((None, "real"), ("none", None), ("hard", "hard")):
        out = tmp_path / str(preset)
        assert main(["synth", str(out), *small] + ([] if preset is None else ["--realism", preset])) == 0
        truth = json.loads((out / "ground_truth.json").read_text())
        assert truth.get("realism", {}).get("preset") == expected
        assert f"realism {expected or 'none'}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main(["synth", str(tmp_path / "bad"), *small, "--realism", "wild"])
    assert info.value.code == 2 and not (tmp_path / "bad").exists()
    err = capsys.readouterr().err
    assert "argument --realism: invalid choice: 'wild'" in err and all(name in err for name in ("none", "real", "hard"))


def test_warp_start_up_drops_only_the_no_driver_line(capfd):
    import os

    from growsplat.warp_runtime import NO_DRIVER_WARNING, native_stderr_without

    with native_stderr_without(NO_DRIVER_WARNING):
        os.write(2, f"Warp CUDA warning: {NO_DRIVER_WARNING}. GPU execution will not be available.\n".encode())
        os.write(2, b"a real problem\n")
    assert capfd.readouterr().err == "a real problem\n"


def test_cpu_commands_print_no_warp_driver_warning():
    code = "from growsplat.warp_runtime import default_device; print(default_device())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and "NVIDIA CUDA driver" not in out.stderr, out.stderr


def test_demo_regenerates_a_plant_folder_a_killed_demo_left_half_written(tmp_path):
    from growsplat.commands.demo import DemoSize, ensure_plant

    size = DemoSize(48, 40, 2, 10, 1000, (32, 24), 2)
    folder = ensure_plant(tmp_path / "plant", size, "cpu")
    truth = (folder / "ground_truth.json").read_bytes()
    (folder / "ground_truth.json").unlink()  # killed before the generator's last file
    day = sorted(p for p in folder.iterdir() if p.name[:1].isdigit())[1]
    (day / "images" / "cam_00.png").write_bytes(b"half")
    assert ensure_plant(folder, size, "cpu") == folder
    assert (folder / "ground_truth.json").read_bytes() == truth
    assert (day / "images" / "cam_00.png").read_bytes()[:4] == b"\x89PNG"
    (folder / "my_notes.txt").write_text("not the generator's")  # a folder with other files is left alone
    (folder / "ground_truth.json").unlink()
    with pytest.raises(FileExistsError, match="not empty"):
        ensure_plant(folder, size, "cpu")
