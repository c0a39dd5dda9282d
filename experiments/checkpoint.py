"""Per-chunk checkpoints of simulation outputs, a small wrapper over orbax-checkpoint.

Layout of ``OUT/checkpoints/``::

    fingerprint.json     the hash of the resolved config these chunks belong to
    chunk_00000/         orbax StandardCheckpointHandler directory of chunk 0's output pytree
    chunk_00001/         ...

orbax writes each chunk into a temporary directory and renames it when complete, so a listed
``chunk_NNNNN`` directory is always whole. Restoring takes the abstract output tree (from
``jax.eval_shape``) as target, so pytree structure, shapes and dtypes come back exactly and the
values are bit-identical to the saved ones.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from experiments import io

_CHUNK = re.compile(r"^chunk_(\d{5,})$")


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

    def reset(self) -> None:
        """Delete earlier checkpoints and record this run's fingerprint."""
        if self.directory.exists():
            shutil.rmtree(self.directory)
        self.directory.mkdir(parents=True)
        io.write_json(self.directory / "fingerprint.json", {"fingerprint": self.fingerprint})

    def stored_fingerprint(self) -> str | None:
        """The fingerprint the existing checkpoints were written for (None if there are none)."""
        path = self.directory / "fingerprint.json"
        if not path.is_file():
            return None
        return json.loads(path.read_text()).get("fingerprint")

    def completed(self) -> list[int]:
        """Indices of the chunks whose checkpoint is complete, sorted."""
        if not self.directory.is_dir():
            return []
        found = (_CHUNK.match(p.name) for p in self.directory.iterdir() if p.is_dir())
        return sorted(int(m.group(1)) for m in found if m)

    def save(self, chunk: int, tree: Any) -> None:
        """Write one chunk's output pytree (numpy or jax leaves)."""
        self._checkpointer.save(self._path(chunk), tree, force=True)

    def restore(self, chunk: int, abstract: Any) -> Any:
        """Read one chunk's outputs back as a pytree of numpy arrays.

        Args:
          chunk: chunk index.
          abstract: pytree of ``jax.ShapeDtypeStruct`` with the output's structure, or None to
            read the saved structure as it is (dicts, lists and arrays).
        """
        tree = self._checkpointer.restore(self._path(chunk), abstract)
        return jax.tree.map(np.asarray, tree)
