"""Atomic file writes for experiment outputs.

Every writer here produces its bytes into a temporary file in the destination's directory
(``.tmp-<name>-XXXX``) and moves it into place with :func:`os.replace`, which is atomic on POSIX
file systems. A reader therefore sees either the previous file or the complete new one, never a
half-written file, and a crash leaves no partial output behind (the temporary file is removed on
error). Files get the permissions of a plain ``open(path, "w")``: ``0o666`` less the process's
umask (``mkstemp`` alone would leave them ``0o600``).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import signal
import tempfile
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

TMP_PREFIX = ".tmp-"
# The names atomic_write's temporary files get: the prefix, the destination's name, a dash and
# tempfile.mkstemp's 8 random characters (lower-case letters, digits, underscore).
TMP_NAME = re.compile(rf"^{re.escape(TMP_PREFIX)}.+-[a-z0-9_]{{8}}$")
_UMASK_LOCK = threading.Lock()
# Test hook: when set to the name of a file the runner writes (``metrics.json``, ``report.md``,
# ``run.json`` ...) or of a chunk checkpoint (``chunk_00002``: after its ``.tree.json``, before its
# orbax directory), the process SIGKILLs itself just before writing it, so tests can stop a run at
# an exact point. Never set it otherwise.
KILL_BEFORE_ENV = "SAFEJAX_TEST_KILL_BEFORE"


def kill_point(name: str) -> None:
    """SIGKILL this process if :data:`KILL_BEFORE_ENV` names ``name`` (a test hook)."""
    if os.environ.get(KILL_BEFORE_ENV) == name:
        os.kill(os.getpid(), signal.SIGKILL)


def file_mode() -> int:
    """Permission bits of a new file: ``0o666`` less the process's umask.

    The umask is read from ``/proc/self/status`` where there is one (Linux), so it is never
    changed, not even for an instant; elsewhere by setting and restoring it under a lock.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Write a file atomically.

    Args:
      path: destination; its parent directory is created if missing.
      write: called with a binary file object opened on a temporary file in the same directory.

    Returns:
      The destination path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f"{TMP_PREFIX}{path.name}-")
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Atomically write ``data`` to ``path``."""
    return atomic_write(path, lambda f: f.write(data))


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write UTF-8 ``text`` to ``path``."""
    return write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Convert numpy / jax scalars and arrays, tuples and paths into JSON-able Python values.

    Non-finite floats become the strings ``"nan"``, ``"inf"``, ``"-inf"`` so the output is
    strict JSON.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, int):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else str(obj)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if hasattr(obj, "__array__") or isinstance(obj, np.generic):
        arr = np.asarray(obj)
        return to_jsonable(arr.item() if arr.ndim == 0 else arr.tolist())
    raise TypeError(f"value of type {type(obj).__name__} is not JSON-serialisable: {obj!r}")


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON (numpy values converted, keys kept in order)."""
    text = json.dumps(to_jsonable(obj), indent=2) + "\n"
    return write_text(path, text)


def write_yaml(path: str | os.PathLike, obj: Mapping[str, Any]) -> Path:
    """Atomically write a mapping as block-style YAML, keys in insertion order."""
    text = yaml.safe_dump(to_jsonable(obj), sort_keys=False, default_flow_style=None)
    return write_text(path, text)


def write_npz(path: str | os.PathLike, arrays: Mapping[str, Any]) -> Path:
    """Atomically write named arrays to a compressed ``.npz`` file."""
    arrays = {str(k): np.asarray(v) for k, v in arrays.items()}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def write_png(path: str | os.PathLike, figure, dpi: int = 120) -> Path:
    """Atomically save a matplotlib ``Figure`` as PNG."""
    buf = io.BytesIO()
    figure.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return write_bytes(path, buf.getvalue())


def leftover_temp_files(root: str | os.PathLike) -> list[Path]:
    """Temporary files of interrupted writes below ``root`` (empty after clean runs)."""
    return sorted(p for p in Path(root).rglob(f"{TMP_PREFIX}*") if p.is_file())


def remove_temp_files(root: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that interrupted :func:`atomic_write` calls left in ``root``
    and its sub-folders (a process killed between ``mkstemp`` and ``os.replace``).

    Only regular files whose name matches :data:`TMP_NAME` go; symbolic links, folders and every
    other file stay, and links to folders are not followed. Call it only on a folder this
    process holds (the run lock), where no write is in progress.

    Returns:
      The removed paths, sorted.
    """
    removed = []
    for folder, _, files in os.walk(root):  # followlinks=False
        for name in files:
            path = Path(folder) / name
            if TMP_NAME.match(name) and path.is_file() and not path.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path)
    return sorted(removed)
