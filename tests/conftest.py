"""Shared test fixtures: small rigs and the optional real datasets in ../shared/data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from growsplat.camera import DivisionCamera
from growsplat.geometry import look_at
from growsplat.io.halcon import write_halcon_rig
from growsplat.io.images import write_image, write_mask
from growsplat.io.rig_files import write_rig_json
from growsplat.rig import Rig

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

# Warp's CPU kernels run on one thread between torch ops; torch's own OpenMP threads then mostly
# spin-wait on a two-core CI machine (measured up to 7x slower), so tests run torch single-threaded.
torch.set_num_threads(1)


# `make test` spreads the tests over one worker process per core (pytest-xdist, --dist loadgroup).
# Tests that share an expensive module fixture (a whole pipeline run, a batch's reference runs)
# stay on one worker, so that the fixture is built once; every other test goes where there is room.
SHARED_FIXTURES = ("finished", "references", "tracked", "views", "synthetic")


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        shared = [name for name in SHARED_FIXTURES if name in getattr(item, "fixturenames", ())]
        if shared:
            item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}:{shared[0]}"))


@pytest.fixture
def shared_data() -> Path:
    """../shared/data beside the checkout; the test is skipped when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real datasets not found at {SHARED_DATA}")
    return SHARED_DATA


def ring_rig(n: int = 3, width: int = 40, height: int = 30, kappa_per_m2: float = -800.0) -> Rig:
    """n division-model cameras on a circle of radius 1 m at 0.5 m height, looking at (0, 0, 0.2)."""
    sx = 0.0088 / width  # a 2/3" sensor is 8.8 mm wide: same field of view at every resolution
    cameras = []
    for i in range(n):
        a = 2 * np.pi * i / n
        T = look_at([np.cos(a), np.sin(a), 0.5], [0.0, 0.0, 0.2])
        cameras.append(DivisionCamera(f"cam_{i:02d}", width, height, 0.012, kappa_per_m2, sx, sx,
                                      (width - 1) / 2 + 0.3, (height - 1) / 2 - 0.2, T))  # fmt: skip
    return Rig(tuple(cameras))


DAYS = ("2026-03-01", "2026-03-03")


def make_plant(root, rig_format="halcon"):
    """A tiny plant folder: 3 cameras, 2 days, random images, a disc mask, a points.ply."""
    rig = ring_rig(3, 40, 30)
    if rig_format == "halcon":
        write_halcon_rig(rig, root / "calibration")
    else:
        write_rig_json(rig, root / "rig.json")
    rng = np.random.default_rng(0)
    ys, xs = np.mgrid[0:30, 0:40]
    for day in DAYS:
        for cam in rig.cameras:
            write_image(root / day / "images" / f"{cam.name}.png", rng.integers(0, 255, (30, 40, 3), dtype=np.uint8))
            write_mask(root / day / "masks" / f"{cam.name}.png", (xs - 20) ** 2 + (ys - 15) ** 2 < 64)
        from plyfile import PlyData, PlyElement

        pts = np.zeros(10, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
        PlyData([PlyElement.describe(pts, "vertex")]).write(str(root / day / "points.ply"))
    return rig
