"""Stage bookkeeping for resumable runs: a stage is done when its recorded key matches and its outputs exist.

A stage's key is a fingerprint of everything its outputs depend on (input file contents, upstream
stage keys, the stage's own config section), so a changed config invalidates exactly the stages it
reaches. Each output folder keeps ``stages.json``: {stage: {"key": ..., "outputs": [names]}}; it is
rewritten atomically after the stage's outputs are in place, so a run killed at any point leaves
either a finished stage or one that will be redone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from growsplat.io.atomic import directory_lock, write_json

RECORD = "stages.json"


def _canonical(obj):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__dataclass__": type(obj).__name__, **{k: _canonical(v) for k, v in dataclasses.asdict(obj).items()}}
    if isinstance(obj, Path):
        return {"__file__": file_digest(obj) if obj.is_file() else None}
    if isinstance(obj, np.ndarray):
        return {"__array__": hashlib.sha256(np.ascontiguousarray(obj).tobytes()).hexdigest(), "shape": obj.shape}
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    raise TypeError(f"cannot fingerprint a {type(obj).__name__}")


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def fingerprint(*parts) -> str:
    """A short stable key of dataclasses, paths (by content), arrays, dicts, lists and scalars."""
    text = json.dumps([_canonical(p) for p in parts], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _read(folder: Path) -> dict:
    try:
        return json.loads((folder / RECORD).read_text())
    except (OSError, ValueError):
        return {}


def is_done(folder: Path, stage: str, key: str) -> bool:
    """Whether ``stage`` finished in ``folder`` with this key and all its outputs are still there."""
    entry = _read(Path(folder)).get(stage)
    return bool(entry) and entry.get("key") == key and all((Path(folder) / o).exists() for o in entry["outputs"])


def mark_done(folder: Path, stage: str, key: str, outputs: list[str], info: dict | None = None) -> None:
    """Record ``stage`` as finished with ``key``; call after its outputs were written (atomically)."""
    folder = Path(folder)
    # Read, change, write under a lock: batch workers record stages of one plant at the same time.
    folder.mkdir(parents=True, exist_ok=True)
    with directory_lock(folder):
        record = _read(folder)
        record[stage] = {"key": key, "outputs": list(outputs), **({"info": info} if info else {})}
        write_json(folder / RECORD, record)


def stage_info(folder: Path, stage: str) -> dict:
    """The ``info`` dict a finished stage recorded (empty when none)."""
    return _read(Path(folder)).get(stage, {}).get("info", {})
