"""A tiny experiment for the runner's tests: Monte Carlo estimate of a Gaussian mean.

Each chunk draws ``num_samples`` values ``x = mean + scale * z`` with ``z ~ N(0, 1)`` from the
chunk's key (``z`` and ``-z`` with ``method="antithetic"``) and returns their sum, sum of squares,
the first four draws and, per probe ``p``, the count of draws ``x <= p``. ``scale`` is traced; the
experiment runs in traced mode (one ``jit(vmap(simulate))`` per chunk).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from experiments import Experiment, Results, paper_vs_ours_table
from experiments.framework import progress
from safejax import _progress


@dataclasses.dataclass(frozen=True)
class Config:
    mean: float = 1.0
    scale: float = 2.0
    num_samples: int = 32
    chunks: int = 3
    method: Literal["plain", "antithetic"] = "plain"
    probes: tuple[float, ...] = (0.0, 1.0)
    plot: bool = False

    def __post_init__(self):
        if self.scale <= 0:
            raise ValueError(f"scale: must be > 0, got {self.scale}")
        if self.num_samples < 1:
            raise ValueError(f"num_samples: must be >= 1, got {self.num_samples}")
        if self.chunks < 1:
            raise ValueError(f"chunks: must be >= 1, got {self.chunks}")


def draws(config: Config, key, scale):
    """The chunk's samples, shape [num_samples] (or [2 num_samples] antithetic)."""
    z = jax.random.normal(key, (config.num_samples,))
    if config.method == "antithetic":
        z = jnp.concatenate([z, -z])
    return config.mean + scale * z


def simulate(config: Config, key, chunk, traced):
    x = draws(config, key, traced["scale"])
    # its draws, reported to the runner's in-chunk bar (off: nothing is compiled in)
    _progress.tick(progress.reporter("draws"), chunk.index * 0 + x.shape[0], x.shape[0])
    probes = jnp.asarray(config.probes, dtype=x.dtype)
    return {
        "sum": jnp.sum(x),
        "sumsq": jnp.sum(x * x),
        "first": x[:4],
        "below": jnp.sum(x[:, None] <= probes[None, :], axis=0),
        "chunk": chunk.index,
    }


def summarize(config: Config, outputs, extras) -> Results:
    per_chunk = config.num_samples * (2 if config.method == "antithetic" else 1)
    n = per_chunk * config.chunks
    total = outputs["sum"].astype(np.float64).sum(axis=-1)  # [seed?]
    mean = total / n
    var = outputs["sumsq"].astype(np.float64).sum(axis=-1) / n - mean**2
    below = outputs["below"].sum(axis=-2) / n  # [seed?, probes]
    metrics = {
        "mean": mean.tolist(),
        "std_error": np.sqrt(var / n).tolist(),
        "n": n,
        "fraction_below": below.tolist(),
        "sweep_value": None if extras["sweep"] is None else extras["sweep"]["value"],
        "seed_axis": extras["seed_axis"],
    }
    figures = {}
    if config.plot:
        fig = Figure(figsize=(3, 2))
        ax = fig.add_subplot()
        ax.plot(np.ravel(outputs["sum"]) / per_chunk, "o")
        ax.set_ylabel("chunk mean")
        figures["chunk_means"] = fig
    table = paper_vs_ours_table(
        [("mean", config.mean, float(np.mean(mean)), "true mean vs estimate"), ("n", None, n)]
    )
    report = "## Gaussian mean\n\n" + table
    if figures:
        report += "\n![chunk means](chunk_means.png)\n"
    arrays = {"sum": outputs["sum"], "first": outputs["first"], "chunk": outputs["chunk"]}
    return Results(metrics=metrics, arrays=arrays, figures=figures, report=report)


def measure(config: Config) -> dict:
    return {"num_samples": config.num_samples}


EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Monte Carlo estimate of a Gaussian mean (test experiment for the runner)",
    chunks=lambda config: config.chunks,
    mode="traced",
    traced=("scale",),
    measure=measure,
)
