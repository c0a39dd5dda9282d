"""Run folders and the command line's refusals: never delete finished work implicitly, one run per
folder (lock), the completion marker, Ctrl-C, non-finite values, one-line errors, module imports
and file permissions. Everything runs the tiny host-side ``tuple_experiment`` in this process."""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.framework import io, rundir
from experiments.framework.checkpoint import ChunkStore
from experiments.framework.cli import main
from experiments.framework.config import ConfigError, build_config
from experiments.framework.registry import load_experiment

REPO = Path(__file__).resolve().parents[2]
MODULE = "tests.experiments.tuple_experiment"


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "tup.yaml"
    path.write_text(f"experiment: {MODULE}\nchunks: 2\n")
    return path


def cli(capsys, *args):
    """``main(["run", *args, "--no-progress", "--allow-module"])`` -> (rc, stdout, stderr lines)."""
    rc = main(["run", *map(str, args), "--no-progress", "--allow-module"])
    out, err = capsys.readouterr()
    return rc, out, [line for line in err.splitlines() if line.strip()]


def snapshot(directory: Path) -> dict[str, int]:
    """Every file below ``directory`` with its mtime (ns), the lock file left out."""
    return {
        str(p.relative_to(directory)): p.stat().st_mtime_ns
        for p in directory.rglob("*")
        if p.is_file() and p.name != rundir.LOCK_NAME
    }


# --- folder rules ------------------------------------------------------------------------------


def _finished_run(out, config, capsys):
    assert cli(capsys, config, "--out", out)[0] == 0
    assert rundir.is_complete(out)


def _user_file_in_checkpoints(out, config, capsys):
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "notes.txt").write_text("mine")


def _run_without_fingerprint(out, config, capsys):
    _finished_run(out, config, capsys)
    (out / "checkpoints" / "fingerprint.json").unlink()


@pytest.mark.parametrize(
    "prepare, flags, expected",
    [
        (_finished_run, [], "--resume"),  # an earlier run, no flag
        (_user_file_in_checkpoints, ["--resume"], "not a run folder"),
        (_run_without_fingerprint, ["--resume"], "not a run folder"),
    ],
    ids=["rerun-without-resume", "resume-into-non-run", "resume-without-fingerprint"],
)
def test_existing_folder_is_refused_and_kept(tmp_path, capsys, config, prepare, flags, expected):
    out = tmp_path / "run"
    prepare(out, config, capsys)
    before = snapshot(out)
    rc, stdout, err = cli(capsys, config, "--out", out, *flags)
    assert rc == 2 and stdout == ""
    assert len(err) == 1 and err[0].startswith("error: --")
    assert expected in err[0] and ("--out" in err[0])
    assert snapshot(out) == before  # nothing deleted or rewritten


def test_overwrite_replaces_only_an_earlier_run(tmp_path, capsys, config):
    out = tmp_path / "run"
    _finished_run(out, config, capsys)
    chunk = out / "checkpoints" / "chunk_00000.tree.json"
    old = chunk.stat().st_mtime_ns
    rc, _, err = cli(capsys, config, "--out", out, "--overwrite")
    assert rc == 0 and err == [f"overwrite: removed the earlier run in {out}"]
    assert chunk.stat().st_mtime_ns != old and rundir.is_complete(out)

    (out / "thesis.tex").write_text("not the runner's")
    rc, _, err = cli(capsys, config, "--out", out, "--overwrite")
    assert rc == 2 and len(err) == 1 and "thesis.tex" in err[0]
    assert (out / "thesis.tex").read_text() == "not the runner's" and rundir.is_complete(out)

    rc, _, err = cli(capsys, config, "--out", out, "--overwrite", "--resume")
    assert rc == 2 and err == ["error: --overwrite: cannot be combined with --resume"]


def test_a_held_lock_refuses_a_second_run_and_a_stale_one_is_taken_over(tmp_path, capsys, config):
    out = tmp_path / "run"
    out.mkdir()
    with rundir.RunLock(out):
        record = json.loads((out / rundir.LOCK_NAME).read_text())
        assert record["pid"] == os.getpid()
        rc, _, err = cli(capsys, config, "--out", out)
    assert rc == 2 and len(err) == 1
    assert f"in use by another run (pid {os.getpid()}" in err[0]
    assert not (out / "checkpoints").exists()  # nothing was written
    assert not (out / rundir.LOCK_NAME).exists()  # released on exit

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / rundir.LOCK_NAME).write_text(json.dumps({"pid": dead.pid}))  # left by a killed run
    rc, _, err = cli(capsys, config, "--out", out)
    assert rc == 0 and len(err) == 1
    assert err[0].startswith(f"--out: taking over the stale lock of pid {dead.pid} in {out}")
    assert rundir.is_complete(out) and not (out / rundir.LOCK_NAME).exists()


# --- Ctrl-C ------------------------------------------------------------------------------------


def test_ctrl_c_prints_the_resume_command_and_exits_130(tmp_path, capsys, config, monkeypatch):
    out = tmp_path / "run"
    save = ChunkStore.save

    def save_then_interrupt(self, chunk, tree):
        save(self, chunk, tree)
        raise KeyboardInterrupt

    monkeypatch.setattr(ChunkStore, "save", save_then_interrupt)
    rc, stdout, err = cli(capsys, config, "--out", out)
    assert rc == 130 and stdout == ""
    resume = f"python -m experiments run {config} --no-progress --allow-module --resume --out {out}"
    assert err == [f"interrupted: finished chunks are kept; continue with: {resume}"]
    assert ChunkStore(out / "checkpoints", "").completed() == [0]
    monkeypatch.undo()
    assert cli(capsys, config, "--resume", "--out", out)[0] == 0  # the printed command works


@pytest.mark.parametrize(
    "sig, status, word",
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 128 + 15, "terminated")],
    ids=["SIGINT", "SIGTERM"],
)
def test_a_signal_to_a_running_process(tmp_path, capsys, sig, status, word):
    """Ctrl-C and SIGTERM (what ``kill``, a scheduler or a container stop sends) alike: the lock
    is released, one line names the command to continue, and that command finishes the run
    without a stale-lock message. Before, SIGTERM killed the process silently, ``.lock`` left."""
    out = tmp_path / "run"
    config = tmp_path / "slow.yaml"
    config.write_text(f"experiment: {MODULE}\nchunks: 10\nsleep: 0.15\n")
    cmd = [sys.executable, "-m", "experiments", "run", str(config), "--out", str(out)]
    cmd += ["--allow-module", "--no-progress"]
    pipe = subprocess.PIPE
    # Without the suite's persistent compilation cache: XLA:CPU logs an error line to stderr for
    # each executable it loads from a cache on some hosts (a CPU-feature mismatch report), and
    # this test counts stderr's lines.
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=pipe, stderr=pipe, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (out / "checkpoints" / "chunk_00000").is_dir() and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.02)
        proc.send_signal(sig)  # mid-run: chunk 0 is saved, 9 chunks (1.35 s) to go
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == status, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert lines[0].startswith(f"{word}: finished chunks are kept; continue with: python -m")
    assert lines[0].endswith(f"--allow-module --no-progress --resume --out {out}")
    assert not (out / rundir.LOCK_NAME).exists()  # released, not left stale
    assert 1 <= len(ChunkStore(out / "checkpoints", "").completed()) < 10
    assert not rundir.is_complete(out)
    argv = shlex.split(lines[0].split("continue with: ", 1)[1])[3:]  # after python -m experiments
    assert main(argv) == 0
    assert "stale lock" not in capsys.readouterr().err
    assert rundir.is_complete(out)


# --- non-finite values -------------------------------------------------------------------------


@pytest.mark.parametrize("value", [".inf", "-.inf", ".nan"])
def test_non_finite_config_values_are_rejected(tmp_path, capsys, value):
    out = tmp_path / "run"
    rc = main(["run", "ch3_lidgpr", "--quick", "--set", f"snr={value}", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2  # before: snr=.inf passed the > 0 check and the run wrote nan metrics
    assert err == f"error: snr: expected finite numbers, got {float(value.replace('.', '', 1))}"
    assert not out.exists()


def test_a_field_may_allow_non_finite_values():
    cls = load_experiment(MODULE, allow_module=True).config_cls
    assert build_config(cls, {"limit": math.inf}).limit == math.inf
    with pytest.raises(ConfigError, match=r"^sleep: expected finite numbers"):
        build_config(cls, {"sleep": math.nan})


def test_undeclared_nan_metric_fails_the_run_naming_the_key(tmp_path, capsys, config):
    out = tmp_path / "ok"
    assert cli(capsys, config, "--out", out)[0] == 0  # "declared" is nan, listed in nan_metrics
    assert json.loads((out / "metrics.json").read_text())["declared"] == "nan"

    out = tmp_path / "bad"
    rc, _, err = cli(capsys, config, "--out", out, "--set", "nan_metric=true")
    assert rc == 1 and len(err) == 1
    assert err[0].startswith("error: metrics: non-finite value at checks.bad[1] (see ")
    assert "declared" not in err[0].split(" (see ")[0]
    assert (out / "metrics.json").is_file() and not rundir.is_complete(out)


# --- one-line errors ---------------------------------------------------------------------------


def _unwritable_parent(tmp_path):
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        return locked / "run"
    if not Path("/sys").is_dir():
        pytest.skip("running as root and no read-only file system at hand")
    return Path("/sys/safejax-run")  # sysfs refuses new folders, even root's


@pytest.mark.parametrize(
    "case, expected",
    [
        ("latin1-config", r"^error: config: .* is not UTF-8 text \(byte 0xe9 at offset 22\)$"),
        ("duplicate-key", r"^error: chunks: given twice in .* \(lines 2 and 3\)$"),
        ("out-below-a-device", r"^error: --out: cannot create the run folder /dev/null/x \("),
        ("out-on-a-file", r"^error: --out: .*file\.txt exists and is not a folder$"),
        ("out-unwritable", r"^error: --out: cannot create the run folder .*\(.+\)$"),
    ],
)
def test_bad_configs_and_out_folders_give_one_line_and_exit_2(tmp_path, capsys, case, expected):
    config = tmp_path / "tup.yaml"
    config.write_text(f"experiment: {MODULE}\nchunks: 2\n")
    out = tmp_path / "run"
    if case == "latin1-config":
        config.write_bytes(f"experiment: {MODULE}\n# caf\xe9\n".encode("latin-1"))
        expected = expected.replace("22", str(len(f"experiment: {MODULE}\n# caf")))
    elif case == "duplicate-key":
        config.write_text(f"experiment: {MODULE}\nchunks: 2\nchunks: 3\n")
    elif case == "out-below-a-device":
        out = Path("/dev/null/x")
    elif case == "out-on-a-file":
        out = tmp_path / "file.txt"
        out.write_text("data")
    else:
        out = _unwritable_parent(tmp_path)
    rc, stdout, err = cli(capsys, config, "--out", out)
    assert rc == 2 and stdout == ""
    assert len(err) == 1 and re.match(expected, err[0]), err


def test_experiment_outside_the_package_needs_allow_module(tmp_path, capsys):
    config = tmp_path / "zen.yaml"
    config.write_text("experiment: this.zen\n")
    sys.modules.pop("this", None)
    rc = main(["run", str(config), "--out", str(tmp_path / "run"), "--no-progress"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""  # the Zen of Python was not printed: `this` was not imported
    assert "this" not in sys.modules
    assert err.strip() == (
        "error: experiment: 'this.zen' is not an experiment of the experiments package (see "
        "`python -m experiments list`); pass --allow-module to import another module"
    )


# --- completion marker and file modes ----------------------------------------------------------


def test_a_rerun_killed_before_report_md_leaves_the_folder_incomplete(tmp_path, capsys, config):
    from experiments.framework.report import latest_runs

    results = tmp_path / "results"
    out = results / "tup" / "run-1"
    _finished_run(out, config, capsys)
    assert list(latest_runs(results).values()) == [out]
    old_report = (out / "report.md").read_text()

    env = {**os.environ, io.KILL_BEFORE_ENV: "report.md"}
    cmd = [sys.executable, "-m", "experiments", "run", str(config), "--out", str(out)]
    cmd += ["--resume", "--no-progress", "--allow-module", "--set", "sleep=0.0"]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    # New metrics.json beside the old report.md: the marker went first, so the folder is not
    # complete and neither reproduce's collector nor a status check takes it.
    assert (out / "metrics.json").stat().st_mtime_ns > (out / "report.md").stat().st_mtime_ns
    assert (out / "report.md").read_text() == old_report
    assert not rundir.is_complete(out) and not rundir.folder_state(out).complete
    assert latest_runs(results) == {}

    assert cli(capsys, config, "--resume", "--out", out)[0] == 0
    assert rundir.is_complete(out) and list(latest_runs(results).values()) == [out]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_output_files_respect_the_umask(tmp_path, capsys, config, umask, mode):
    previous = os.umask(umask)
    try:
        assert io.file_mode() == mode
        io.write_json(tmp_path / "a.json", {"a": 1})
        assert (tmp_path / "a.json").stat().st_mode & 0o777 == mode
        out = tmp_path / "run"
        assert cli(capsys, config, "--out", out)[0] == 0
    finally:
        os.umask(previous)
    for name in ("metrics.json", "arrays.npz", "report.md", "run.json", "config.yaml"):
        assert (out / name).stat().st_mode & 0o777 == mode, name
