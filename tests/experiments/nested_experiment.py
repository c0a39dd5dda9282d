"""A tiny experiment whose config nests two configs, for the config builder's tests: a
``NamedTuple`` (the shape of a library config such as ``ftlpp.FTLPPConfig``) with a key the
experiment sets itself (``config.FIXED``) and a dataclass with its own range check.

Each chunk draws ``draw.num_samples`` values ``x = mean + draw.scale * z`` (``z ~ N(0, 1)`` from
the chunk's key) and returns their sum and sum of squares; ``draw.scale`` is a dotted traced key
(one ``jit(vmap(simulate))`` per chunk in a sweep over it).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from experiments import Experiment, Results
from experiments.framework.config import FIXED


class Draw(NamedTuple):
    """How a chunk draws (a library-style config: hashable, no checks of its own)."""

    scale: float = 1.0  # standard deviation of the draws
    num_samples: int = 8
    offset: float = 0.0  # the draws' mean: the experiment's mean


@dataclasses.dataclass(frozen=True)
class Plan:
    """Attributes:
    chunks: number of chunks.
    """

    chunks: int = 2

    def __post_init__(self):
        if self.chunks < 1:
            raise ValueError(f"chunks: expected an integer >= 1, got {self.chunks}")


@dataclasses.dataclass(frozen=True)
class Config:
    """Attributes:
    mean: the draws' mean.
    draw: the draws (``Draw``; its offset is set from mean).
    plan: the chunks (``Plan``).
    """

    mean: float = 0.0
    draw: Draw = dataclasses.field(
        default=Draw(scale=2.0), metadata={FIXED: {"offset": "set from mean"}}
    )
    plan: Plan = Plan()

    def __post_init__(self):
        if not self.draw.scale > 0:
            raise ValueError(f"draw.scale: expected > 0, got {self.draw.scale}")
        object.__setattr__(self, "draw", self.draw._replace(offset=self.mean))


def simulate(config: Config, key, chunk, traced):
    z = jax.random.normal(key, (config.draw.num_samples,))
    x = config.draw.offset + traced["draw.scale"] * z
    return {"sum": jnp.sum(x), "sumsq": jnp.sum(x * x)}


def summarize(config: Config, outputs, extras) -> Results:
    n = config.draw.num_samples * config.plan.chunks
    total = np.asarray(outputs["sum"], np.float64).sum(axis=-1)
    metrics = {
        "mean": (total / n).tolist(),
        "n": n,
        "sweep_value": None if extras["sweep"] is None else extras["sweep"]["value"],
    }
    return Results(metrics=metrics, report="## Nested config\n")


EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Gaussian draws with nested configs (test experiment for the config builder)",
    chunks=lambda config: config.plan.chunks,
    mode="traced",
    traced=("draw.scale",),
)
