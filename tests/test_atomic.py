"""Atomic output files: complete or absent, with the mode the umask gives."""

import os
import stat
from pathlib import Path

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


def test_a_killed_writers_temporary_files_are_removed_and_no_others(tmp_path):
    import socket
    import subprocess
    import sys

    from growsplat.io.atomic import remove_stale_temporaries

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    host = socket.gethostname().split(".")[0]
    names = {"dead": f".splats.ply.tmp-{host}-{int(dead.stdout)}.abc123.ply",
             "alive": f".splats.ply.tmp-{host}-{os.getpid()}.def456.ply",
             "other host": f".splats.ply.tmp-elsewhere-{int(dead.stdout)}.ghi789.ply",
             "not ours": ".hidden.json"}  # fmt: skip
    (tmp_path / "day").mkdir()
    for name in names.values():
        (tmp_path / "day" / name).write_bytes(b"partial")
    assert remove_stale_temporaries(tmp_path) == [tmp_path / "day" / names["dead"]]
    assert sorted(p.name for p in (tmp_path / "day").iterdir()) == sorted(v for k, v in names.items() if k != "dead")


def _mark_many(folder, prefix):
    from growsplat.stages import mark_done

    for i in range(300):
        mark_done(folder, f"{prefix}{i}", "key", [])


def test_stages_recorded_by_two_processes_at_once_are_all_kept(tmp_path):
    import json
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_mark_many, args=(tmp_path, p)) for p in ("a", "b")]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert len(json.loads((tmp_path / "stages.json").read_text())) == 600


def test_the_next_run_removes_what_a_writer_killed_mid_write_left(tmp_path):
    # A real atomic_path writer killed with SIGKILL between writing and renaming, then the
    # pipeline's entry (output_in_use, what `run` and `batch` take first): the names the writer
    # gives and the names the cleaner looks for must agree.
    import signal
    import subprocess
    import sys

    from growsplat.pipeline import output_in_use

    out = tmp_path / "out"
    writer = ("import sys, time\n"
              "from growsplat.io.atomic import atomic_path\n"
              f"with atomic_path({str(out / 'day' / 'splats.ply')!r}) as tmp:\n"
              "    tmp.write_bytes(b'partial')\n"
              "    print(tmp, flush=True)\n"
              "    time.sleep(600)\n")  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-c", writer], stdout=subprocess.PIPE, text=True)
    left = Path(proc.stdout.readline().strip())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert left.read_bytes() == b"partial" and not (out / "day" / "splats.ply").exists()
    with output_in_use(out):
        assert not left.exists()
    assert sorted(p.name for p in (out / "day").iterdir()) == []
