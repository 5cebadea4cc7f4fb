"""Warp start-up and device mapping, in one place.

The kernel cache stays at Warp's default location (``~/.cache/warp/<version>``); setting the
``WARP_CACHE_PATH`` environment variable moves it (Warp reads it at ``wp.init()``).
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import tempfile

import torch

# Warp's native start-up prints this on every machine without an NVIDIA driver, i.e. on every CPU
# run; the CPU is the expected device there, so the line says nothing a user must act on.
NO_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


class DeviceError(ValueError):
    """A ``--device`` this machine cannot run on; the message says what it has."""


@functools.cache
def init():
    """Import and initialise Warp once (warnings and errors only); returns the ``warp`` module.

    Warp's native code writes to the process's stderr directly, so the driver warning is filtered
    there (everything else it writes passes through)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    with native_stderr_without(NO_DRIVER_WARNING):
        wp.init()
    return wp


@contextlib.contextmanager
def native_stderr_without(text: str):
    """File descriptor 2 captured for the block, then written back without the lines holding ``text``."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            lines = captured.read().decode(errors="replace").splitlines(keepends=True)
            sys.stderr.write("".join(line for line in lines if text not in line))
            sys.stderr.flush()


def warp_device(device: torch.device | str) -> str:
    """Warp's device name for a torch device (``cpu`` or ``cuda:N``)."""
    device = torch.device(device)
    if device.type == "cuda":
        return f"cuda:{device.index if device.index is not None else torch.cuda.current_device()}"
    if device.type != "cpu":
        raise ValueError(f"Warp runs on cpu or cuda, not on {device}")
    return "cpu"


def default_device() -> torch.device:
    """cuda when a CUDA device is visible to both torch and Warp, else cpu."""
    if torch.cuda.is_available() and init().is_cuda_available():
        return torch.device("cuda")
    return torch.device("cpu")


def resolve_device(name: str | None) -> torch.device:
    """The torch device of a ``--device`` value (None: :func:`default_device`).

    Raises DeviceError for a name that is neither cpu nor cuda[:N], or a CUDA device this machine
    does not have (so a command fails with one line, not torch's traceback mid-run)."""
    if name is None:
        return default_device()
    try:
        device = torch.device(name)
    except RuntimeError:
        raise DeviceError(f"--device {name}: give cpu or cuda (cuda:N for the N-th GPU)") from None
    if device.type == "cpu":
        return device
    if device.type != "cuda":
        raise DeviceError(f"--device {name}: give cpu or cuda (cuda:N for the N-th GPU)")
    if not torch.cuda.is_available() or not init().is_cuda_available():
        why = "torch was built without CUDA" if not torch.backends.cuda.is_built() else "no NVIDIA GPU or driver is visible"
        raise DeviceError(f"--device {name}: this machine cannot run on CUDA ({why}); use --device cpu")
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise DeviceError(f"--device {name}: this machine has {torch.cuda.device_count()} CUDA device(s), "
                          f"numbered from 0")  # fmt: skip
    return device
