"""kill -9 in the middle of the chunk loop, then ``--resume``: the same metrics.json and
arrays.npz as an uninterrupted run, with restored and computed chunks mixed; SIGTERM handled like
Ctrl-C (the lock released, the resume command printed, exit 143); ``--resume`` removing the
temporary files of writes a kill interrupted.

Each case runs two real processes: one SIGKILLed just before it checkpoints chunk ``k`` (its
``.tree.json`` written, its orbax directory not: the ``SAFEJAX_TEST_KILL_BEFORE`` hook), then one
that runs the ``--resume`` of that folder (chunks ``< k`` restored, the rest computed) and an
uninterrupted run into another folder, both through the CLI's ``main``. They share a persistent
JAX compilation cache.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments.framework import io, rundir, runner
from experiments.framework.checkpoint import ChunkStore
from experiments.framework.cli import main

REPO = Path(__file__).resolve().parents[2]
HOST = REPO / "tests" / "experiments" / "configs" / "tuple_kill.yaml"
TINY = {
    # The host-side tuple experiment (the default mode): 3 chunks whose outputs hold a tuple and
    # a NamedTuple, and a timing.json.
    "host": (str(HOST), ["--allow-module"]),
    # seed2_toy, a real reproduction in the traced mode: 2 Monte Carlo seeds (chunks), 50
    # training points, 65 candidates.
    "seed2_toy": (
        "seed2_toy",
        ["--quick", "--set", "n_seeds=2", "--set", "n_train=50"]
        + ["--set", "options.n_samples=200", "--set", "n_fresh=400"]
        + ["--set", "options.num_candidates=65", "--set", "options.max_points=16"]
        + ["--set", "bisection_points=17", "--set", "n_reference=400"],
    ),
}
TIMED = ("host",)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = tmp_path_factory.mktemp("jax-cache")
    return {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": str(cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1",
        "PYTHONWARNINGS": "ignore",
    }


def run_cli(env, name, args, out, kill_before=None):
    cmd = [sys.executable, "-m", "experiments", "run", name, *args, "--out", str(out)]
    env = {**env, io.KILL_BEFORE_ENV: kill_before} if kill_before else env
    cmd.append("--no-progress")
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=240)


# The resume and the uninterrupted reference in one process (each through the CLI's main): the
# reference reuses the resume's compiled programs, so a case costs two processes, not three.
_RESUME_THEN_REFERENCE = """
import json, sys
from experiments.framework.cli import main
resume, reference = json.loads(sys.argv[1])
print(json.dumps([main(resume), main(reference)]))
"""


def resume_then_reference(env, name, args, out, ref):
    cli = ["run", name, *args, "--no-progress"]
    argv = json.dumps([[*cli, "--resume", "--out", str(out)], [*cli, "--out", str(ref)]])
    proc = subprocess.run(
        [sys.executable, "-c", _RESUME_THEN_REFERENCE, argv],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def mtimes(directory: Path) -> dict[str, int]:
    return {str(p.relative_to(directory)): p.stat().st_mtime_ns for p in directory.rglob("*")}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(TINY))
def test_kill_9_then_resume_equals_an_uninterrupted_run(tmp_path, env, case):
    (name, args), k = TINY[case], 1
    out = tmp_path / "killed"
    killed = run_cli(env, name, args, out, kill_before=f"chunk_{k:05d}")
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    store = ChunkStore(out / "checkpoints", "")
    assert store.completed() == list(range(k))
    assert (out / "checkpoints" / f"chunk_{k:05d}.tree.json").is_file()  # half-saved chunk k
    assert not (out / "metrics.json").exists() and not rundir.is_complete(out)
    restored = {p: t for p, t in mtimes(out / "checkpoints").items() if p.startswith("chunk_0000")}

    ref = tmp_path / "uninterrupted"
    assert resume_then_reference(env, name, args, out, ref) == [0, 0]
    assert rundir.is_complete(out) and rundir.is_complete(ref)
    now = mtimes(out / "checkpoints")
    for chunk in range(k):  # restored, not recomputed
        prefix = f"chunk_{chunk:05d}"
        assert {p: t for p, t in now.items() if p.startswith(prefix)} == {
            p: t for p, t in restored.items() if p.startswith(prefix)
        }

    metrics = [json.loads((d / "metrics.json").read_text()) for d in (out, ref)]
    assert metrics[0] == metrics[1]
    # wall-clock timings live in timing.json (the host experiment's sleep), never in metrics.json
    assert (out / "timing.json").is_file() == (ref / "timing.json").is_file() == (case in TIMED)
    with np.load(out / "arrays.npz") as a, np.load(ref / "arrays.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


class Interrupt(Exception):
    pass


def test_resume_mixes_restored_and_computed_tuple_chunks(tmp_path):
    """In-process: chunk 0 restored, chunks 1 and 2 computed, outputs with a tuple and a
    NamedTuple from a host-side simulate (the restored chunk must keep both containers)."""
    config = tmp_path / "tup.yaml"
    config.write_text("experiment: tests.experiments.tuple_experiment\nchunks: 3\n")
    kw = dict(progress=False, allow_module=True)

    def stop(chunk):
        if chunk == 0:
            raise Interrupt

    with pytest.raises(Interrupt):
        runner.run_experiment(config, out=tmp_path / "killed", on_chunk=stop, **kw)
    computed = []
    resumed = runner.run_experiment(
        config, out=tmp_path / "killed", resume=True, on_chunk=computed.append, **kw
    )
    reference = runner.run_experiment(config, out=tmp_path / "uninterrupted", **kw)
    assert computed == [1, 2]
    assert resumed.results.metrics["pair_sum"] == (0 + 1 + 2) + (0 + 1 + 4)
    assert io.to_jsonable(resumed.results.metrics) == io.to_jsonable(reference.results.metrics)
    for key, value in reference.results.arrays.items():
        np.testing.assert_array_equal(resumed.results.arrays[key], value)


# --- SIGTERM and the temporary files of a killed write ------------------------------------------

TUPLE = "tests.experiments.tuple_experiment"


def test_resume_removes_only_the_runs_own_temporary_files(tmp_path, capsys):
    """A process killed inside ``io.atomic_write`` leaves its ``.tmp-<name>-XXXXXXXX`` file (the
    ``tempfile.mkstemp`` name) behind; ``--resume`` removes those in the run folder and keeps
    every other file."""
    config = tmp_path / "tup.yaml"
    config.write_text(f"experiment: {TUPLE}\nchunks: 2\n")
    out = tmp_path / "run"

    def stop(chunk):
        raise Interrupt

    with pytest.raises(Interrupt):
        runner.run_experiment(config, out=out, on_chunk=stop, progress=False, allow_module=True)
    stale = [out / ".tmp-metrics.json-ab12cd_3", out / "checkpoints" / ".tmp-chunk.json-zz99yy00"]
    kept = [out / "notes.txt", out / ".tmp-notes", out / ".tmp-x-abc", out / ".tmp-y-ABCDEFGH"]
    for path in stale + kept:
        path.write_text("partial")
    (out / ".tmp-dir-abcdefgh").mkdir()  # a folder, not a file of a write: kept
    kept.append(out / ".tmp-dir-abcdefgh")
    argv = ["run", str(config), "--resume", "--out", str(out), "--no-progress", "--allow-module"]
    assert main(argv) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert err == [
        f"resume: removed 2 temporary files of interrupted writes in {out} "
        "(.tmp-chunk.json-zz99yy00, .tmp-metrics.json-ab12cd_3)"
    ]
    assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in kept)
    assert (
        rundir.is_complete(out) and json.loads((out / "metrics.json").read_text())["pair_sum"] == 2
    )
