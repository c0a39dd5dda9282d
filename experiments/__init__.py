"""Reproductions of the seeds' experiments, and the runner that executes them.

The library (``safejax``) stays pure; this package owns every file, progress bar, plot and report.

Command line
============

::

    python -m experiments run NAME [--quick] [--set key=value ...] [--out DIR] [--resume]
                                   [--overwrite] [--seeds N] [--sweep key=v1,v2,...] [--seed S]
                                   [--allow-module]
    python -m experiments reproduce [--quick] [--only NAME,...] [--allow-module]
    python -m experiments compare RUN_DIR ... [--keys PATTERN ...] [--plot FILE.png] [--csv FILE]
    python -m experiments list [--allow-module]
    python -m experiments show NAME [--quick] [--allow-module]

``NAME`` is ``configs/NAME.yaml`` (``configs/NAME_quick.yaml`` with ``--quick``) or a path to a
YAML file. The configs directory is ``$SAFEJAX_CONFIGS`` if set, else ``<repo>/configs``; the
directory of ``reproduction.md`` ``$SAFEJAX_DOCS``, else ``<repo>/docs``; the results root
``$SAFEJAX_RESULTS``, else ``results`` under the current working directory (so an installed
package never writes into its own folder; ``--out DIR`` names one run's folder). A bad key, type
or value (also a key given twice, a non-UTF-8 file, ``inf`` / ``nan`` in a field without
``ALLOW_NONFINITE`` metadata) exits with status 2 and one line on stderr that starts with the key.
A name with no config exits 2 naming the file looked for and the configs directory, with a close
name (``unknown experiment 'ch3_lidgp'; did you mean 'ch3_lidgpr'?``) or the way to another
configs directory (``SAFEJAX_CONFIGS=<clone>/configs`` or a config path); so does ``reproduce``
when it finds nothing to run (no configs, ``--only`` naming none of them, ``--quick`` without
``_quick`` variants). ``experiment:`` names an experiment of this package; another module needs
``--allow-module``. Exit status 1: the run failed, or its metrics hold nan / inf at a path the
module does not list in ``NAN_METRICS``; 130: Ctrl-C (the line printed names the
``--resume --out DIR`` command that continues).

``run`` prints the run's scalar metrics (a sweep: a table, one column per sweep value) and, last,
the run folder. ``list`` starts with the configs directory it read and says, for an experiment
without a config, which file it did not find. ``show NAME`` lists the config keys of an
experiment (a config name, a YAML path or an experiment name) with type, default, the config
file's value and the help text of the field: ``metadata={"help": ...}``, an entry of the
``Attributes:`` section of the ``Config`` docstring (or a base class's; ``a, b:`` and
``prefix_*:`` entries cover several keys), an attribute docstring or a trailing ``#`` comment; a
nested dataclass field's keys are dotted (``ftlpp.sigma0``). ``compare`` prints the config keys
whose values differ between the runs (from their ``config.yaml``) before the metric table.

Config files
============

Flat YAML. ``experiment:`` names the module: a plain name is ``experiments.<name>``, a dotted name
is an import path (``tests.experiments.toy_experiment``). Optional reserved keys: ``seed`` (int,
default 0), ``seeds`` (number of vmapped Monte Carlo seeds) and ``sweep`` (``{key: [values]}``);
the command-line options override them. Every other key must be a field of the module's
``Config``; values are read with ``yaml.safe_load`` and checked against the field annotations:
``int``, ``float`` (ints and strings such as ``1e-3`` accepted), ``bool``, ``str``,
``Literal[...]``, ``tuple[T, ...]`` / ``tuple[T1, T2]`` (lists become tuples), ``X | None``.
Range checks are the dataclass's ``__post_init__``, which raises ``ValueError("key: ...")``.

Layout
======

``experiments/framework/`` is the runner (``cli``, ``registry``, ``config``, ``runner``,
``checkpoint``, ``rundir``, ``io``, ``report``, ``compare``, ``progress``); every other package
``experiments/<name>/`` is one reproduction, found by the registry by its folder (names starting
with ``_`` hold code several reproductions share, e.g. ``_ch6``). A reproduction's package is::

    experiments/<name>/__init__.py   what it reproduces (source section); re-exports the protocol
    experiments/<name>/problem.py    Config, the scenario, what both run and report need
    experiments/<name>/run.py        simulate (and measure): imports problem, never report
    experiments/<name>/report.py     summarize, figures, report text: imports problem, never run

A new reproduction: copy this layout, add ``configs/<name>.yaml`` and ``<name>_quick.yaml`` and a
test under ``tests/experiments/``.

Experiment protocol
===================

A reproduction's package ``experiments.<name>`` exposes::

    DESCRIPTION = "one line shown by `python -m experiments list`"

    @dataclasses.dataclass(frozen=True)
    class Config:                      # typed fields with defaults, hashable (static under jit)
        num_agents: int = 4
        snr: float = 10.0
        x64: bool = False              # optional: True runs simulate/summarize in float64
        def __post_init__(self):       # range checks -> ValueError("num_agents: must be >= 1")
            ...

    TRACED = ("snr",)                  # fields simulate() reads from `traced`, may be ()

    def num_chunks(config) -> int:     # optional (default 1): units of checkpointed work
        ...

    def simulate(config, key, chunk, traced):   # pure jax -> pytree of arrays
        ...

    def summarize(config, outputs, extras) -> experiments.Results:
        ...

    def measure(config) -> dict:       # optional: wall-clock timings etc., outside jit
        ...

    JIT_SIMULATE = False               # optional (default True): host-side mode, see below
    NAN_METRICS = ("checks.E4.*",)     # optional: metrics paths (fnmatch) that may be nan / inf

``simulate(config, key, chunk, traced)``
    Runs one chunk. It is jitted with ``config`` static; ``key`` is the chunk's PRNG key
    (``fold_in(base_key, chunk)``, a raw ``uint32[2]`` key from ``jax.random.PRNGKey``);
    ``chunk`` is the chunk index as a *traced* int32 scalar (use it in jax ops, not in Python
    control flow); ``traced`` is ``{name: jax scalar}`` for every key of ``TRACED``. Read traced
    keys from ``traced``, never from ``config``: in a vmapped sweep ``config`` holds the base
    value. Everything else that sets array shapes or Python control flow comes from ``config``.
    All chunks must return the same pytree structure, shapes and dtypes.

Two modes of ``simulate``
    *Traced* (``JIT_SIMULATE = True``, the default): ``simulate`` is pure jax and each chunk is
    ONE ``jit(vmap(simulate))`` call over the seeds and traced sweep values (used by the tests'
    toy experiments and available to any reproduction written as one program).
    *Host-side* (``JIT_SIMULATE = False``): ``simulate`` is ordinary Python that calls jitted
    library functions (``dslap_loop.run``, ``fedgen.run``, ``online.run``, GP-PRM's NumPy /
    SciPy graph search) and may loop on the host; the runner vmaps it over seeds / sweep values
    but does not jit it, so one executable is compiled per piece instead of per chunk, and
    caches and progress bars work. Keys, chunking, checkpoints and ``--resume`` are the same in
    both modes. Every reproduction of the seeds uses the host-side mode (their loops mix
    jitted pieces with host work: roadmaps, per-level grids, per-method programs); the README's
    reproduction table says so.

``summarize(config, outputs, extras)``
    Runs once, outside jit, after all chunks. ``outputs`` is the pytree of ``simulate`` with its
    leaves stacked as numpy arrays of shape ``[seed?, chunk, ...]`` (the seed axis only with
    ``--seeds N``). ``extras`` is a dict::

        seed_axis  bool, True when outputs have the leading seed axis
        num_seeds  N or None
        seed       base seed (int)
        quick      whether a _quick config is running
        sweep      None, or {"key", "value", "index", "values"} for one value of a sweep
        measure    what measure(config) returned ({} without measure)

    It returns :class:`Results` (``metrics`` JSON-able dict, ``arrays`` name -> array,
    ``figures`` name -> matplotlib ``Figure`` (use ``matplotlib.figure.Figure``, not pyplot
    state), ``tables`` name -> CSV text (``<name>.csv``), ``report`` markdown body with a table
    from :func:`paper_vs_ours_table`; refer to
    figures as ``![caption](<name>.png)``; ``timing`` wall-clock measurements, written to
    ``timing.json`` and kept out of ``metrics``, which the same config and seed reproduce).

``measure(config)``
    Optional; called after the simulation, outside jit, for wall-clock measurements (benchmark
    timings). Its dict is passed to ``summarize`` as ``extras["measure"]``.

What the runner does
====================

- Keys: ``key = PRNGKey(seed)``; chunk ``c`` gets ``fold_in(key, c)``. With ``--seeds N`` the
  per-seed keys are ``split(key, N)`` and each chunk is ONE ``jit(vmap(simulate))`` call over
  them. Same config and seed give the same numbers.
- ``--sweep key=v1,v2``: a ``TRACED`` key is swept in one ``jit(vmap)`` over the values (same
  keys for every value); any other key loops over configs with the value replaced. The run folder
  gets ``sweep.json`` / ``sweep.md`` (value -> scalar metrics) and one subfolder per value with
  the files of a single run.
- After every chunk, its outputs are checkpointed with orbax in ``OUT/checkpoints/``.
  ``--resume`` restores completed chunks (with the pytree structure ``simulate`` returned) and
  computes the rest; the result is bit-identical to an uninterrupted run, also after ``kill -9``.
  Checkpoints are kept, so ``--resume`` of a finished run only re-runs ``summarize`` (useful
  while working on plots). Nothing is deleted without ``--overwrite``; the folder rules and the
  lock (one run per folder) are in :mod:`experiments.framework.rundir`.
- Each run folder ``results/NAME/<UTC timestamp>-<config hash>/`` holds ``config.yaml``
  (resolved, re-runnable), ``metrics.json``, ``timing.json`` (if the experiment measured
  wall-clock times), ``arrays.npz``, ``<figure>.png``, ``<table>.csv``, ``report.md`` (a header
  with experiment, config, run id, seed, quick flag and commit, then the experiment's body) and
  ``run.json`` (run id, seeds, commit, timings, and ``versions``: safejax's ``__version__`` and
  the installed versions of jax, jaxlib, flax, optax, brax, gymnax, numpy and scipy, null for
  one that is not installed). Every file is written atomically (with the
  umask's permissions); ``run.json``, the completion marker, is removed before a run writes into
  the folder and written after every other file, so only a folder with ``run.json`` is complete.
- ``reproduce`` runs every ``configs/<name>.yaml`` (``_quick`` variants with ``--quick``) and
  rebuilds ``docs/reproduction.md`` from the most recent run of each experiment.

Python API: :func:`experiments.framework.runner.run_experiment` (same arguments as the command
line, plus ``configs_dir``, ``results_root``, ``progress`` and ``on_chunk``, a callback after each
computed chunk that tests use to interrupt a run) returns ``Run(out, run_id, results, sweep)``;
:func:`experiments.framework.runner.compute_outputs` runs the chunks of one config without any
files; :func:`experiments.framework.runner.reproduce` is ``python -m experiments reproduce``.
"""

from experiments.framework.report import Results, paper_vs_ours_table

__all__ = ["Results", "paper_vs_ours_table"]
