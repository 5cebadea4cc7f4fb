"""Atomic output files: complete or absent, with the mode the umask gives."""

import os
import stat

import numpy as np
import pytest

from growsplat.io.atomic import write_json
from growsplat.io.images import write_image


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_get_the_mode_the_umask_gives(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
        write_image(tmp_path / "b.png", np.zeros((4, 5, 3), np.uint8))
        with open(tmp_path / "plain", "w"):  # what a plain open() gives, for reference
            pass
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == {"a.json": mode, "b.png": mode, "plain": mode}
