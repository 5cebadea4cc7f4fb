"""Atomic file output: write to a temporary file beside the target, fsync, then rename.

A reader (or a rerun after a crash, a kill or a full disk) sees either the old file or the complete
new one, never a partial file.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import socket
import tempfile
from pathlib import Path

# Temporary files are named .<target>.tmp-<host>-<pid>.<random><suffix>: a process killed between
# writing and renaming leaves one behind, and the owner in the name tells a later run whether it
# may remove it (see remove_stale_temporaries).
TEMP_TAG = "tmp-"
_TEMP_NAME = re.compile(r"^\..+\.tmp-(?P<host>[^.]*)-(?P<pid>\d+)\.")


def _host() -> str:
    return socket.gethostname().split(".")[0]


def _owner() -> str:
    return f"{_host()}-{os.getpid()}"


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None):
    """Yield a temporary path next to ``target``; on success it is renamed onto ``target``.

    The temporary file keeps the target's suffix (or ``suffix``) so that writers that pick a format
    from the file name (OpenCV, Open3D) still work. On any exception the temporary file is removed.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{TEMP_TAG}{_owner()}.", suffix=suffix or target.suffix,
                               dir=target.parent)  # fmt: skip
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        # mkstemp creates 0600 files: give the mode a plain open() would (0644 under umask 022),
        # so that colleagues sharing the output folder can read the results.
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def current_umask() -> int:
    """The process's file-creation mask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_bytes(target: str | os.PathLike, data: bytes) -> None:
    """Atomically write ``data`` to ``target``."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def write_text(target: str | os.PathLike, text: str) -> None:
    """Atomically write ``text`` (UTF-8) to ``target``."""
    write_bytes(target, text.encode("utf-8"))


def write_json(target: str | os.PathLike, obj) -> None:
    """Atomically write ``obj`` as indented JSON to ``target``."""
    write_text(target, json.dumps(obj, indent=2) + "\n")


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove, under ``folder``, the temporary files of :func:`atomic_path` whose writer is dead (a
    process of this host that no longer runs); returns them. Another host's files are kept: its
    process may still be writing (a shared file system)."""
    host, removed = _host(), []
    for path in Path(folder).rglob(".*"):
        match = _TEMP_NAME.match(path.name)
        if match is None or match["host"] != host or not path.is_file() or _alive(int(match["pid"])):
            continue
        path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class FolderBusy(OSError):
    """Another process holds the folder's lock; the message names it."""


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, name: str, wait: bool = True):
    """Hold an exclusive lock on ``folder/name`` for the block (released when the process dies, so
    a killed holder leaves no stale lock). ``wait`` False: raise FolderBusy at once when another
    process holds it, naming that process (its host and pid are written into the lock file)."""
    path = Path(folder) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise FolderBusy(f"{folder}: in use by {holder}") from None
        f.seek(0)
        f.truncate()
        f.write(f"growsplat pid {os.getpid()} on {socket.gethostname()}\n")
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


@contextlib.contextmanager
def directory_lock(folder: str | os.PathLike):
    """Hold an exclusive lock on the directory ``folder`` itself for the block (no lock file left
    behind; waits for other processes holding it)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)
