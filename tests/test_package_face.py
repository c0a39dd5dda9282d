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


@pytest.mark.parametrize(
    "old",
    [
        "safejax.lidgpr.baselines",
        "safejax.lidgpr.scenario",
        "safejax.planning.baselines",
        "safejax.planning.geometry",
        "safejax.planning.dslap",
        "safejax.planning.dslap_loop",
        "safejax.planning.grid",
        "safejax.rl.baselines",
        "safejax.envs.brax_masked_boat",
        "experiments.runner",
        "experiments.config",
    ],
)
def test_renamed_module_paths_are_gone(old):
    """Before the first tag a rename fixes its callers: no alias module, no ``sys.modules``
    injection, no import hook keeps an old path alive (README, Contributing)."""
    import importlib

    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)


def test_no_import_hook_is_installed():
    import sys

    import experiments  # noqa: F401
    import safejax.lidgpr  # noqa: F401
    import safejax.planning  # noqa: F401
    import safejax.rl  # noqa: F401

    owners = {type(f).__module__.split(".")[0] for f in sys.meta_path}
    assert not owners & {"safejax", "experiments"}, owners


_NO_PATCH_SCRIPT = r"""
import importlib, json, pkgutil, sys, types
import jax, jax.numpy, jax.lax, jax.random, jax.tree_util, jax.sharding
MODULES = [jax, jax.numpy, jax.lax, jax.random, jax.tree_util, jax.sharding]

def snapshot():
    return {m.__name__: {k: id(getattr(m, k)) for k in dir(m) if not k.startswith("_")}
            for m in MODULES}

before = snapshot()
import safejax
names = [m.name for m in pkgutil.walk_packages(safejax.__path__, "safejax.")]
for name in names:
    importlib.import_module(name)
after = snapshot()

def submodule(m, k):  # a submodule imported on the way (jax.extend by brax): not a patch
    v = getattr(sys.modules[m], k, None)
    return isinstance(v, types.ModuleType) and v.__name__ == f"{m}.{k}"

changed = {m: sorted(k for k in set(before[m]) ^ set(after[m]) if not submodule(m, k))
              + sorted(k for k in before[m] if k in after[m] and before[m][k] != after[m][k])
           for m in before}
print(json.dumps({"modules": len(names), "changed": {m: c for m, c in changed.items() if c}}))
"""


def test_importing_safejax_changes_nothing_in_jax():
    """Every safejax module imported (brax and gymnax adapters included): the public attributes
    of jax and its main namespaces are the same objects as before (no global patch)."""
    import json

    out = subprocess.run(
        [sys.executable, "-c", _NO_PATCH_SCRIPT], capture_output=True, text=True, check=True
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["modules"] > 60, res  # the walk reached the whole package
    assert res["changed"] == {}, res["changed"]
