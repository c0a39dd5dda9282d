"""A tiny host-side experiment for the runner's tests (the default mode): simulate uses NumPy and
the chunk index as a Python int, as the GP-PRM reproductions do."""

from __future__ import annotations

import dataclasses

import numpy as np

from experiments import Experiment, Results


@dataclasses.dataclass(frozen=True)
class Config:
    chunks: int = 3
    size: int = 4


def simulate(config, key, chunk, traced):
    rng = np.random.default_rng([chunk.index, *np.asarray(key).tolist()])
    return {"x": rng.normal(size=config.size), "n": np.int64(chunk.index * 10)}


def summarize(config, outputs, extras):
    return Results(metrics={"sum": float(np.sum(outputs["x"]))}, arrays=dict(outputs))


EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="host-side NumPy experiment (test of the runner)",
    chunks=lambda config: config.chunks,
)
