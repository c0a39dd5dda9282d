"""The registry reads one record per reproduction (``EXPERIMENT = Experiment(...)``), and a
``Grid`` decodes a chunk index into its axis coordinates (row-major, the last axis fastest)."""

from __future__ import annotations

import ast
import dataclasses
import importlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import Chunk, Experiment, Grid
from experiments.framework.config import ConfigError
from experiments.framework.registry import load_experiment, package_experiments

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.mark.parametrize("name", package_experiments())
def test_every_reproduction_exposes_one_experiment_record(name):
    record = load_experiment(name)
    assert isinstance(record, Experiment)
    assert record is importlib.import_module(f"experiments.{name}").EXPERIMENT
    config = record.config_cls()  # the defaults construct (paper scale)
    assert hash(config) == hash(record.config_cls())  # static under jit
    n = record.num_chunks(config)
    assert n >= 1
    first, last = record.chunk(config, 0), record.chunk(config, n - 1)
    assert (first.index, last.index) == (0, n - 1)
    if isinstance(record.chunks, Grid):
        assert set(first.at) == set(first.value) == {a for a, _ in record.chunks.axes}
        assert all(p == 0 for p in first.at.values())
        shape = record.chunks.shape(config)
        assert [last.at[a] for a, _ in record.chunks.axes] == [s - 1 for s in shape]
    assert record.description and "\n" not in record.description


@pytest.mark.parametrize("name", package_experiments())
def test_a_reproduction_init_is_its_docstring_imports_and_the_record(name):
    """No re-export face: the package's ``__init__`` holds a docstring, imports and one
    ``EXPERIMENT = Experiment(...)`` assignment, nothing else."""
    tree = ast.parse((EXPERIMENTS / name / "__init__.py").read_text())
    body = tree.body
    assert isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
    imports = [n for n in body[1:] if isinstance(n, (ast.Import, ast.ImportFrom))]
    rest = [n for n in body[1:] if not isinstance(n, (ast.Import, ast.ImportFrom))]
    assert imports and len(rest) == 1, [ast.dump(n)[:60] for n in rest]
    (assign,) = rest
    assert isinstance(assign, ast.Assign) and [t.id for t in assign.targets] == ["EXPERIMENT"]
    assert isinstance(assign.value, ast.Call) and assign.value.func.id == "Experiment"


def test_a_module_without_experiment_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"^experiment: json\.decoder defines no EXPERIMENT"):
        load_experiment("json.decoder", allow_module=True)


def _grid_2x3():
    return Grid(method=lambda c: ("dslap", "known"), r_w=lambda c: 3)


def test_grid_decodes_a_2x3_index_row_major():
    grid = _grid_2x3()
    assert grid.shape(None) == (2, 3)
    # worked by hand: index = 3 * method + r_w
    want = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    for i, (m, r) in enumerate(want):
        chunk = grid.decode(None, i)
        assert chunk == Chunk(
            i, {"method": m, "r_w": r}, {"method": ("dslap", "known")[m], "r_w": r}
        )
        assert (m, r) == divmod(i, 3)  # what ch4_maneuver decoded by hand before
    with pytest.raises(ValueError, match=r"^chunk: expected an index in 0\.\.5, got 6"):
        grid.decode(None, 6)


@dataclasses.dataclass(frozen=True)
class _Config:
    scale: float = 1.0


def _record(**kw):
    base = dict(
        config_cls=_Config,
        simulate=lambda config, key, chunk, traced: {},
        summarize=lambda config, outputs, extras: None,
        description="test record",
    )
    return Experiment(**{**base, **kw})


def test_the_record_takes_its_first_three_fields_by_position_the_rest_by_keyword():
    simulate = lambda config, key, chunk, traced: {}
    summarize = lambda config, outputs, extras: None
    record = Experiment(_Config, simulate, summarize, description="test record")
    assert (record.config_cls, record.simulate, record.summarize) == (_Config, simulate, summarize)
    assert record.chunks is None and record.mode == "host"
    with pytest.raises(TypeError):
        Experiment(_Config, simulate, summarize, "test record")


def test_the_record_decodes_in_both_modes():
    host = _record(chunks=_grid_2x3())
    assert host.mode == "host" and host.num_chunks(_Config()) == 6
    chunk = host.chunk(_Config(), np.int32(5))
    assert type(chunk.index) is int and chunk.value == {"method": "known", "r_w": 2}

    traced = _record(chunks=_grid_2x3(), mode="traced")
    at = jax.jit(lambda i: traced.chunk(_Config(), i).at)(jnp.int32(4))
    assert (int(at["method"]), int(at["r_w"])) == (1, 1)
    assert traced.chunk(_Config(), jnp.int32(4)).value == {}

    counted = _record(chunks=lambda c: 4)
    assert counted.num_chunks(_Config()) == 4 and counted.chunk(_Config(), 3) == Chunk(3, {}, {})
    assert _record().num_chunks(_Config()) == 1


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"mode": "jit"}, "^mode: expected one of"),
        ({"traced": ("snr",)}, r"^traced: \['snr'\] are not fields of _Config"),
        ({"config_cls": dict}, "^config_cls: expected a dataclass"),
        ({"description": "two\nlines"}, "^description: expected one line"),
        ({"chunks": 3}, "^chunks: expected a Grid, a function or None"),
    ],
)
def test_a_malformed_record_names_the_field(bad, message):
    with pytest.raises(ValueError, match=message):
        _record(**bad)


def test_a_bad_chunk_count_names_the_axis():
    with pytest.raises(ValueError, match=r"^chunks: axis 'r_w': expected a non-empty sequence"):
        Grid(r_w=lambda c: ()).shape(None)
    with pytest.raises(ValueError, match=r"^chunks: expected an int >= 1, got 0"):
        _record(chunks=lambda c: 0).num_chunks(_Config())
