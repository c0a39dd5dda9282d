"""Atomic file writes for experiment outputs.

Every writer here produces its bytes into a temporary file in the destination's directory
(``.tmp-<name>-XXXX``) and moves it into place with :func:`os.replace`, which is atomic on POSIX
file systems. A reader therefore sees either the previous file or the complete new one, never a
half-written file, and a crash leaves no partial output behind (the temporary file is removed on
error).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

TMP_PREFIX = ".tmp-"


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
