"""Per-chunk checkpoints of simulation outputs, a small wrapper over orbax-checkpoint.

Layout of ``OUT/checkpoints/``::

    fingerprint.json       the hash of the resolved config these chunks belong to
    chunk_00000.tree.json  the output pytree's structure: containers, leaf shapes and dtypes
    chunk_00000/           orbax StandardCheckpointHandler directory of chunk 0's output pytree
    chunk_00001.tree.json
    chunk_00001/           ...

A chunk's ``.tree.json`` is written (atomically) before its orbax directory, and orbax writes the
directory under a temporary name and renames it when complete, so a chunk that has both is
whole: :meth:`ChunkStore.completed` lists only those. Restoring rebuilds the abstract output tree
from ``.tree.json`` and hands it to orbax as the target, so every chunk comes back with the
structure ``simulate`` returned (tuples stay tuples, NamedTuples stay NamedTuples), the saved
shapes and dtypes, and values bit-identical to the saved ones; this needs no tracing, so it works
for host-side ``simulate`` functions (``mode="host"``, the default) and when every chunk is
restored.

Nothing here deletes checkpoints: :meth:`ChunkStore.create` refuses a directory that already holds
chunks. Replacing a run is the runner's explicit ``--overwrite``
(:mod:`experiments.framework.rundir`).
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from experiments.framework import io

_CHUNK = re.compile(r"^chunk_(\d{5,})$")
TREE_SUFFIX = ".tree.json"


class ChunkStore:
    """Completed-chunk outputs of one run.

    Args:
      directory: the checkpoint directory (``OUT/checkpoints``).
      fingerprint: hash of the resolved config; restoring checks it.
    """

    def __init__(self, directory: str | os.PathLike, fingerprint: str):
        self.directory = Path(directory).absolute()  # orbax needs absolute paths
        self.fingerprint = fingerprint
        self._checkpointer = ocp.Checkpointer(ocp.StandardCheckpointHandler())

    def _path(self, chunk: int) -> Path:
        return self.directory / f"chunk_{chunk:05d}"

    def _tree_path(self, chunk: int) -> Path:
        return self.directory / f"chunk_{chunk:05d}{TREE_SUFFIX}"

    def create(self) -> None:
        """Record this run's fingerprint in a directory without chunks (created if missing).

        Raises:
          FileExistsError: the directory already holds chunk checkpoints (they are never
            deleted here).
        """
        if self.chunk_dirs():
            raise FileExistsError(f"{self.directory} already holds chunk checkpoints")
        self.directory.mkdir(parents=True, exist_ok=True)
        io.write_json(self.directory / "fingerprint.json", {"fingerprint": self.fingerprint})

    def stored_fingerprint(self) -> str | None:
        """The fingerprint the existing checkpoints were written for (None if there are none)."""
        path = self.directory / "fingerprint.json"
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text()).get("fingerprint")
        except (ValueError, AttributeError):
            return None

    def chunk_dirs(self) -> list[Path]:
        """Every ``chunk_NNNNN`` directory, complete or not."""
        if not self.directory.is_dir():
            return []
        return sorted(p for p in self.directory.iterdir() if p.is_dir() and _CHUNK.match(p.name))

    def completed(self) -> list[int]:
        """Indices of the chunks whose checkpoint (orbax directory and structure) is complete."""
        found = (int(_CHUNK.match(p.name).group(1)) for p in self.chunk_dirs())
        return sorted(c for c in found if self._tree_path(c).is_file())

    def save(self, chunk: int, tree: Any) -> None:
        """Write one chunk's output pytree (numpy or jax leaves): its structure, then its values.

        Zero-size leaves (e.g. a sweep over no values) are described in the structure only:
        orbax cannot store them, and their shape and dtype are all they hold."""
        io.write_json(self._tree_path(chunk), encode_tree(tree))
        io.kill_point(self._path(chunk).name)
        values = _without_empty(tree)
        if not jax.tree.leaves(values):
            values = {_NO_VALUES: np.zeros(1)}  # orbax needs at least one array
        self._checkpointer.save(self._path(chunk), values, force=True)

    def restore(self, chunk: int) -> Any:
        """Read one chunk's outputs back as a pytree of numpy arrays with the saved structure."""
        abstract = decode_tree(json.loads(self._tree_path(chunk).read_text()))
        wanted = _without_empty(abstract)
        stored = None
        if jax.tree.leaves(wanted):
            stored = self._checkpointer.restore(self._path(chunk), wanted)
        leaves, treedef = jax.tree.flatten(abstract)
        values = jax.tree.leaves(stored, is_leaf=lambda x: x is None) if stored else []
        if not values:
            values = [None] * len(leaves)
        return treedef.unflatten(
            [
                np.zeros(a.shape, a.dtype) if v is None else np.asarray(v)
                for a, v in zip(leaves, values, strict=True)
            ]
        )


_NO_VALUES = "__no_values__"


def _without_empty(tree: Any) -> Any:
    """``tree`` with every zero-size leaf replaced by None (an empty subtree)."""
    return jax.tree.map(lambda a: None if np.prod(np.shape(a)) == 0 else a, tree)


def encode_tree(tree: Any) -> Any:
    """JSON description of a pytree of arrays: dicts (str keys), lists, tuples, NamedTuples,
    None and array leaves (shape, dtype; Python scalars come back as 0-d arrays).

    Raises:
      TypeError: another container type (flax dataclasses, custom pytree nodes) — return plain
        containers from ``simulate``.
    """
    if tree is None:
        return {"none": None}
    if isinstance(tree, dict):
        if not all(isinstance(k, str) for k in tree):
            raise TypeError(f"simulate outputs: dict keys must be str, got {list(tree)!r}")
        return {"dict": [[k, encode_tree(v)] for k, v in tree.items()]}
    if isinstance(tree, tuple) and hasattr(type(tree), "_fields"):
        cls = type(tree)
        items = [encode_tree(v) for v in tree]
        return {"namedtuple": {"class": f"{cls.__module__}:{cls.__qualname__}", "items": items}}
    if type(tree) in (list, tuple):
        return {type(tree).__name__: [encode_tree(v) for v in tree]}
    if isinstance(tree, (np.ndarray, np.generic, jax.Array, bool, int, float, complex)):
        arr = np.asarray(tree)
        return {"leaf": {"shape": list(arr.shape), "dtype": arr.dtype.str}}
    raise TypeError(
        f"simulate outputs: cannot checkpoint a {type(tree).__name__} node; return dicts, lists, "
        "tuples, NamedTuples and arrays"
    )


def decode_tree(spec: Any) -> Any:
    """The abstract pytree (``jax.ShapeDtypeStruct`` leaves) that :func:`encode_tree` described.

    A NamedTuple class is looked up among the modules already imported (the experiment's), never
    imported from a name found in a file.
    """
    ((kind, value),) = spec.items()
    if kind == "none":
        return None
    if kind == "dict":
        return {k: decode_tree(v) for k, v in value}
    if kind in ("list", "tuple"):
        items = [decode_tree(v) for v in value]
        return items if kind == "list" else tuple(items)
    if kind == "namedtuple":
        return _named_tuple(value["class"])(*(decode_tree(v) for v in value["items"]))
    if kind == "leaf":
        return jax.ShapeDtypeStruct(tuple(value["shape"]), np.dtype(value["dtype"]))
    raise ValueError(f"checkpoint structure: unknown node {kind!r}")


def _named_tuple(path: str) -> type:
    module_name, _, qualname = path.partition(":")
    obj: Any = sys.modules.get(module_name)
    for part in qualname.split("."):
        obj = getattr(obj, part, None)
    if not (isinstance(obj, type) and issubclass(obj, tuple) and hasattr(obj, "_fields")):
        raise ValueError(f"checkpoint structure: NamedTuple {path} is not loaded")
    return obj
