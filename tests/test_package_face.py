"""``import safejax`` shows the house: every subpackage is reachable from the top-level module,
imported on first use (importing safejax alone pulls in none of them)."""

import subprocess
import sys

import pytest

import safejax


def test_subpackages_are_reachable_and_listed():
    assert set(safejax.SUBPACKAGES) <= set(dir(safejax)) and set(safejax.SUBPACKAGES) <= set(
        safejax.__all__
    )
    assert safejax.gp.kernels.RBF is not None and callable(safejax.gp.condition)
    assert callable(safejax.consensus.fodac.update)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        safejax.nope  # noqa: B018


def test_import_is_lazy():
    code = (
        "import sys, safejax; "
        "print(sorted(m for m in sys.modules if m.startswith('safejax.') and "
        "m.split('.')[1] in safejax.SUBPACKAGES))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_deprecated_module_paths_are_the_moved_modules():
    """The renamed modules keep their old import paths (CHANGELOG 0.1.0)."""
    import importlib

    import experiments

    pairs = {
        "safejax.lidgpr.baselines": "safejax.lidgpr.gpr_baselines",
        "safejax.lidgpr.scenario": "safejax.lidgpr.scenarios",
        "safejax.planning.baselines": "safejax.planning.path_baselines",
        "safejax.rl.baselines": "safejax.rl.meta_baselines",
        "safejax.rl.baselines.ftml": "safejax.rl.meta_baselines.ftml",
        "experiments.runner": "experiments.framework.runner",
        "experiments.config": "experiments.framework.config",
    }
    for old, new in pairs.items():
        assert importlib.import_module(old) is importlib.import_module(new), old
    from experiments import registry  # the attribute form of the old path

    assert registry is importlib.import_module("experiments.framework.registry")
    assert experiments.Results is importlib.import_module("experiments.framework.report").Results
