"""A host-side test experiment (the default mode) whose chunk outputs hold a tuple and a
NamedTuple, for the runner's resume and run-folder tests.

Chunk ``c`` returns ``{"pair": (c, c^2), "point": Point(x=c + u, y=-u)}`` with ``u`` uniform from
the chunk's key, after sleeping ``sleep`` seconds (a slow chunk for the Ctrl-C test). The metrics
always hold ``declared``, nan and listed in ``nan_metrics``; ``nan_metric=True`` adds an
undeclared nan under ``checks.bad``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import jax
import numpy as np

from experiments import Experiment, Results
from experiments.framework.config import ALLOW_NONFINITE


class Point(NamedTuple):
    x: np.ndarray  # [3]
    y: np.ndarray  # [3]


@dataclasses.dataclass(frozen=True)
class Config:
    chunks: int = 3
    sleep: float = 0.0
    nan_metric: bool = False
    limit: float = dataclasses.field(default=math.inf, metadata={ALLOW_NONFINITE: True})


def simulate(config, key, chunk, traced):
    time.sleep(config.sleep)
    c = chunk.index
    u = np.asarray(jax.random.uniform(key, (3,)), np.float64)
    return {
        "pair": (np.int64(c), np.int64(c * c)),
        "point": Point(x=c + u, y=-u),
    }


def summarize(config, outputs, extras):
    first, second = outputs["pair"]
    point = outputs["point"]
    assert isinstance(outputs["pair"], tuple) and isinstance(point, Point)
    metrics = {
        "pair_sum": int(np.sum(first) + np.sum(second)),
        "x_sum": float(np.sum(point.x)),
        "declared": math.nan,
    }
    if config.nan_metric:
        metrics["checks"] = {"bad": [1.0, math.nan]}
    arrays = {"first": first, "second": second, "x": point.x, "y": point.y}
    return Results(metrics=metrics, arrays=arrays, timing={"sleep_s": config.sleep})


EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="host-side experiment with tuple outputs (test of the runner)",
    chunks=lambda config: config.chunks,
    nan_metrics=("declared",),
)
