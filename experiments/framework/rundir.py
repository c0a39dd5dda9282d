"""Run folders: one run at a time per folder, what a folder holds, and when it is complete.

A run folder ``OUT`` holds, besides the experiment's files::

    .lock                          while a run writes there: that run's pid and host
    checkpoints/fingerprint.json   the hash of the config the folder belongs to, from the start
    run.json                       the completion marker: removed before a run writes anything
                                   into the folder, written after every other file

Rules (:func:`open_run_folder`), which never delete finished work implicitly:

- A folder that does not exist or is empty starts a fresh run.
- ``--resume`` continues a run folder of the same config; it refuses a folder of another config
  or one that is not a run folder (no ``checkpoints/fingerprint.json``). It removes the
  temporary files of writes a kill interrupted there (``io.remove_temp_files``: only names of
  the ``io.atomic_write`` pattern) and says so.
- ``--overwrite`` deletes the folder's contents first; it refuses a folder that holds anything
  the runner does not write (it replaces only an earlier run).
- Anything else (a run folder without either flag, a folder of other files) is refused with a
  message naming the way forward (``--resume``, ``--overwrite``, a new ``--out``).

The lock is an ``fcntl.flock`` on ``OUT/.lock``, released by the kernel when its process dies,
so the lock of a run that was killed is stale and the next run takes it over (and says so).
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import re
import shutil
import socket
import sys
from pathlib import Path

from experiments.framework import io
from experiments.framework.config import ConfigError

LOCK_NAME = ".lock"
MARKER = "run.json"
FINGERPRINT = Path("checkpoints") / "fingerprint.json"
# Names the runner writes into a run folder (sweep values get NN_key=value subfolders).
_OWN = re.compile(
    r"^(checkpoints|config\.yaml|run\.json|metrics\.json|timing\.json|arrays\.npz|report\.md"
    r"|sweep\.json|sweep\.md|\.lock|\.tmp-.*|.*\.png|.*\.csv|\d{2,}_.*=.*)$"
)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class RunLock:
    """Exclusive use of a run folder (a context manager).

    Args:
      directory: the run folder; it must exist.

    Raises (on enter):
      ConfigError: another live run holds the folder, or the lock file cannot be written.
    """

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        for _ in range(20):  # retried only when a releasing run unlinked the file meanwhile
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, io.file_mode())
            except OSError as err:
                raise ConfigError(
                    f"--out: cannot write into {self.directory} ({err.strerror or err})"
                ) from err
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(_read(fd))
                os.close(fd)
                raise ConfigError(
                    f"--out: {self.directory} is in use by another run ({holder}, lock file "
                    f"{self.path}); wait for it to finish or pick another --out"
                ) from None
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            previous = _read(fd)
            if previous:
                _log(
                    f"--out: taking over the stale lock of {_holder(previous)} in "
                    f"{self.directory} (that run ended without releasing it)"
                )
            record = {"pid": os.getpid(), "host": socket.gethostname()}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
            self._fd = fd
            return self
        raise ConfigError(f"--out: cannot lock {self.directory} (the lock file keeps changing)")

    def __exit__(self, *exc) -> None:
        if self._fd is None:
            return
        try:
            if os.path.samestat(os.fstat(self._fd), os.stat(self.path)):
                os.unlink(self.path)  # before closing: a waiting run then retries on a new file
        except FileNotFoundError:
            pass
        finally:
            os.close(self._fd)
            self._fd = None


def _read(fd: int) -> dict:
    try:
        data = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (ValueError, UnicodeDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _holder(record: dict) -> str:
    if "pid" not in record:
        return "pid unknown"
    return f"pid {record['pid']}" + (f" on {record['host']}" if record.get("host") else "")


@dataclasses.dataclass(frozen=True)
class FolderState:
    """What a folder holds.

    Attributes:
      kind: ``"new"`` (missing or empty), ``"run"`` (has ``checkpoints/fingerprint.json``) or
        ``"other"``.
      fingerprint: the recorded config hash of a run folder.
      complete: whether the completion marker is there.
      entries: the names in the folder (the lock file left out).
    """

    kind: str
    fingerprint: str | None
    complete: bool
    entries: tuple[str, ...]

    @property
    def foreign(self) -> tuple[str, ...]:
        """Entries the runner does not write."""
        return tuple(e for e in self.entries if not _OWN.match(e))


def folder_state(directory: Path) -> FolderState:
    """Classify ``directory`` (see :class:`FolderState`)."""
    directory = Path(directory)
    if not directory.is_dir():
        return FolderState("new", None, False, ())
    entries = tuple(sorted(p.name for p in directory.iterdir() if p.name != LOCK_NAME))
    if not entries:
        return FolderState("new", None, False, ())
    digest = None
    try:
        digest = json.loads((directory / FINGERPRINT).read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        pass
    kind = "run" if isinstance(digest, str) else "other"
    return FolderState(kind, digest, (directory / MARKER).is_file(), entries)


def is_complete(directory: Path) -> bool:
    """Whether a run folder holds a finished run (its completion marker is there)."""
    return (Path(directory) / MARKER).is_file()


def remove_marker(directory: Path) -> None:
    """Mark a folder incomplete before anything is written into it."""
    (Path(directory) / MARKER).unlink(missing_ok=True)


def make_folder(directory: Path) -> None:
    """Create a run folder, with a one-line ``ConfigError`` if that is impossible."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"--out: {directory} exists and is not a folder")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(
            f"--out: cannot create the run folder {directory} ({err.strerror or err})"
        ) from err


def open_run_folder(directory: Path, digest: str, resume: bool, overwrite: bool) -> bool:
    """Apply the folder rules of this module to a locked run folder.

    Args:
      directory: the run folder (created and locked by the caller).
      digest: fingerprint of the resolved config.
      resume: ``--resume``.
      overwrite: ``--overwrite``.

    Returns:
      True when an earlier run of this config is continued (its completion marker is removed),
      False for a fresh run (the folder is empty apart from the lock).

    Raises:
      ConfigError: the folder may not be used this way; the message names the way forward.
    """
    if resume and overwrite:
        raise ConfigError("--overwrite: cannot be combined with --resume")
    state = folder_state(directory)
    if state.kind == "new":
        if resume:
            _log(f"resume: {directory} holds no earlier run; starting afresh")
        return False
    if overwrite:
        if state.foreign:
            raise ConfigError(
                f"--overwrite: {directory} holds files the runner did not write "
                f"({_names(state.foreign)}); it replaces only an earlier run, pick a new --out"
            )
        for name in state.entries:
            path = directory / name
            shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
        _log(f"overwrite: removed the earlier run in {directory}")
        return False
    if resume:
        if state.kind != "run":
            raise ConfigError(
                f"--resume: {directory} is not a run folder (no {FINGERPRINT.as_posix()}), "
                "nothing to resume; pick a new --out"
                + ("" if state.foreign else ", or replace it with --overwrite")
            )
        if state.fingerprint != digest:
            raise ConfigError(
                f"resume: checkpoints in {directory / 'checkpoints'} belong to another config "
                f"({state.fingerprint} != {digest}); pick another --out, or replace them with "
                "--overwrite"
            )
        remove_marker(directory)
        stale = io.remove_temp_files(directory)
        if stale:
            names = tuple(sorted(p.name for p in stale))
            _log(
                f"resume: removed {len(stale)} temporary file{'s' * (len(stale) > 1)} of "
                f"interrupted writes in {directory} ({_names(names)})"
            )
        return True
    if state.kind == "run":
        what = "a complete run" if state.complete else "an unfinished run"
        raise ConfigError(
            f"--out: {directory} already holds {what}; continue it with --resume, replace it "
            "with --overwrite, or pick a new --out"
        )
    raise ConfigError(
        f"--out: {directory} is not empty ({_names(state.entries)}); pick a new --out"
        + ("" if state.foreign else ", or replace its run files with --overwrite")
    )


def _names(names: tuple[str, ...], most: int = 3) -> str:
    shown = ", ".join(names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")
