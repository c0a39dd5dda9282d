"""The set-up shared by the reproductions' tests: one reduced run per test module.

run = reduced_run("seed2_toy", SMALL)   # module fixture: the quick config with SMALL's keys
arrays = saved_arrays()                 # module fixture: the run's arrays.npz as a dict
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.framework import runner


def reduced_run(name: str, overrides: dict):
    """A module-scoped fixture ``run``: experiment ``name``'s quick config with ``overrides``
    (dotted keys), run once through the runner into a fresh temporary folder, without progress
    bars; its value is the runner's ``Run`` (``.out`` the run folder, ``.results``)."""

    @pytest.fixture(scope="module")
    def run(tmp_path_factory):
        out = tmp_path_factory.mktemp(name)
        return runner.run_experiment(name, quick=True, overrides=overrides, out=out, progress=False)

    return run


def saved_arrays():
    """A module-scoped fixture ``arrays``: the ``arrays.npz`` of the module's ``run`` fixture,
    loaded into a dict of NumPy arrays."""

    @pytest.fixture(scope="module")
    def arrays(run):
        with np.load(run.out / "arrays.npz") as f:
            return dict(f)

    return arrays
