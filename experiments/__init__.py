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
record does not list in ``nan_metrics``; 130: Ctrl-C (the line printed names the
``--resume --out DIR`` command that continues).

``run`` prints the run's scalar metrics (a sweep: a table, one column per sweep value) and, last,
the run folder. ``list`` starts with the configs directory it read and says, for an experiment
without a config, which file it did not find. ``show NAME`` lists the config keys of an
experiment (a config name, a YAML path or an experiment name) with type, default, the config
file's value and the help text of the field: ``metadata={"help": ...}``, an entry of the
``Attributes:`` section of the ``Config`` docstring (or a base class's; ``a, b:`` and
``prefix_*:`` entries cover several keys), an attribute docstring or a trailing ``#`` comment; a
nested config's keys are dotted (``ftlpp.sigma0``). ``compare`` prints the config keys
whose values differ between the runs (from their ``config.yaml``) before the metric table.

Config files
============

YAML. ``experiment:`` names the module: a plain name is ``experiments.<name>``, a dotted name
is an import path (``tests.experiments.toy_experiment``). Optional reserved keys: ``seed`` (int,
default 0), ``seeds`` (number of vmapped Monte Carlo seeds) and ``sweep`` (``{key: [values]}``);
the command-line options override them. Every other key must be a field of the record's
``config_cls``; values are read with ``yaml.safe_load`` and checked against the field annotations:
``int``, ``float`` (ints and strings such as ``1e-3`` accepted), ``bool``, ``str``,
``Literal[...]``, ``tuple[T, ...]`` / ``tuple[T1, T2]`` (lists become tuples), ``X | None``.
Range checks are the dataclass's ``__post_init__``, which raises ``ValueError("key: ...")``.

An experiment config nests the library configs it uses instead of copying their fields: a
field typed as a library ``NamedTuple`` (``ftlpp: FTLPPConfig = FTLPPConfig(sigma0=1e-3)``, the
experiment's own defaults where they differ) or as a dataclass takes a mapping of its keys,
which override the field's default one by one::

    ftlpp:
      sigma0: 1.0e-3        # the same as the dotted key  ftlpp.sigma0: 1.0e-3

``--set ftlpp.sigma0=1e-3``, ``--sweep ftlpp.sigma0=1e-3,1e-2`` and ``traced=("options.eps",)``
take dotted keys; the nested fields are type-checked like the others and every message names
the dotted key (``ftlpp.sigma0: expected float, got 'x' (str)``; an unknown key lists the known
ones and the close dotted keys, so the flat ``ftlpp_sigma0`` suggests ``ftlpp.sigma0``).
Keys of a nested config the experiment sets itself from other settings, or does not read, are
listed in the field's ``metadata={config.FIXED: {key: why}}`` and are not config keys (Ch. 6
sets every method's ``adapt`` from one shared ``adapt`` key and its buffer's ``capacity`` from
``K``). A setting the library does not have stays a plain field. ``config.yaml``, the run's hash,
``show`` and ``compare`` carry the nested values (``compare`` and ``show`` as dotted keys); a
``Config.__post_init__`` validates a nested library config with
``experiments.framework.config.check_nested`` (its errors as ``ftlpp.sigma0: ...``).

Layout
======

``experiments/framework/`` is the runner (``cli``, ``registry``, ``experiment``, ``config``,
``runner``, ``checkpoint``, ``rundir``, ``io``, ``report``, ``compare``, ``progress``); every
other package ``experiments/<name>/`` is one reproduction, found by the registry by its folder
(names starting with ``_`` hold code several reproductions share, e.g. ``_ch6``). A
reproduction's package is::

    experiments/<name>/__init__.py   what it reproduces (source section); EXPERIMENT = Experiment()
    experiments/<name>/problem.py    Config, the scenario, what both run and report need
    experiments/<name>/run.py        simulate (and measure): imports problem, never report
    experiments/<name>/report.py     summarize, figures, report text: imports problem, never run

A new reproduction: copy this layout, add ``configs/<name>.yaml`` and ``<name>_quick.yaml`` and a
test under ``tests/experiments/``.

Experiment protocol
===================

A reproduction's package ``experiments/<name>/__init__.py`` is its docstring and one record,
which is all the registry reads (a package without it is an error)::

    from experiments import Experiment, Grid
    from experiments.<name>.problem import Config
    from experiments.<name>.report import summarize
    from experiments.<name>.run import measure, simulate

    EXPERIMENT = Experiment(
        Config,                        # frozen dataclass, typed fields with defaults (see below)
        simulate,                      # (config, key, chunk, traced) -> pytree of arrays
        summarize,                     # (config, outputs, extras) -> experiments.Results
        description="one line shown by `python -m experiments list`",  # the rest: keywords
        chunks=Grid(method=lambda c: c.methods, r_w=lambda c: c.r_w),  # or config -> int
        mode="host",                   # the default; "traced": one jit(vmap(simulate)) per chunk
        traced=("snr",),               # fields simulate() reads from `traced` (default ())
        nan_metrics=("checks.E4.*",),  # metrics paths (fnmatch) that may be nan / inf
        measure=measure,               # optional: wall-clock timings etc., outside jit
    )

    @dataclasses.dataclass(frozen=True)
    class Config:                      # hashable (static under jit)
        num_agents: int = 4
        snr: float = 10.0
        x64: bool = False              # optional: True runs simulate/summarize in float64
        def __post_init__(self):       # range checks -> ValueError("num_agents: must be >= 1")
            ...

``chunks``
    The units of checkpointed work: ``None`` (one chunk), a function ``config -> int`` (a plain
    count), or a :class:`Grid` of named axes, each a function of the config giving the axis'
    values (a sequence) or their count (an int). The chunks are the axes' product in row-major
    order (the last axis fastest): in ``Grid(method=..., r_w=...)`` with 2 methods and 3 r_w,
    chunk 4 is ``method`` position 1, ``r_w`` position 1. The runner enumerates chunks
    ``0 .. n - 1`` either way (checkpoints, ``--resume`` and keys go by that index).

``simulate(config, key, chunk, traced)``
    Runs one chunk. ``key`` is the chunk's PRNG key (``fold_in(base_key, chunk.index)``, a raw
    ``uint32[2]`` key from ``jax.random.PRNGKey``); ``chunk`` is a :class:`Chunk`: ``index``
    (the chunk number), ``at`` (``{axis: position}`` of a Grid) and ``value``
    (``{axis: value}``, e.g. ``chunk.value["method"]``); ``traced`` is ``{name: jax scalar}``
    for every key of ``traced``. Read traced keys from ``traced``, never from ``config``: in a
    vmapped sweep ``config`` holds the base value. Everything else that sets array shapes or
    Python control flow comes from ``config``. All chunks must return the same pytree
    structure, shapes and dtypes.

Two modes of ``simulate``
    *Host-side* (``mode="host"``, the default): ``simulate`` is ordinary Python that calls
    jitted library functions (``dslap.loop.run``, ``fedgen.run``, ``online.run``, GP-PRM's
    NumPy / SciPy graph search) and may loop on the host; the runner vmaps it over seeds /
    sweep values but does not jit it, so one executable is compiled per piece instead of per
    chunk, and caches and progress bars work; ``chunk.index`` and the positions are ints.
    *Traced* (``mode="traced"``): ``simulate`` is pure jax and each chunk is ONE
    ``jit(vmap(simulate))`` call over the seeds and traced sweep values, with ``config``
    static; ``chunk.index`` and ``chunk.at`` are traced int32 scalars (use them in jax ops, not
    in Python control flow) and ``chunk.value`` is empty. ``seed2_toy`` and the tests' toy
    experiment use it; every other reproduction mixes jitted pieces with host work (roadmaps,
    per-level grids, per-method programs). Keys, chunking, checkpoints and ``--resume`` are the
    same in both modes.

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
  per-seed keys are ``split(key, N)`` and each chunk is ONE call vmapped over them (jitted in
  traced mode). Same config and seed give the same numbers.
- ``--sweep key=v1,v2``: a ``traced`` key is swept in one vmapped call over the values (same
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

from experiments.framework.experiment import Chunk, Experiment, Grid
from experiments.framework.report import Results, paper_vs_ours_table

__all__ = ["Chunk", "Experiment", "Grid", "Results", "paper_vs_ours_table"]
