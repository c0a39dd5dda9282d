"""What the simulator knows (``Truth``) and what a method may know (``Belief``), Ch. 4.

The closed loop (``loop``) takes the two as separate arguments, so no planner reads the true
wind by accident:

* ``Truth``: the wind the boats move in. Execute integrates the boats in it and labels the
  measurements with it; the confidence event (4.8) is checked against it (a log, simulation
  only).
* ``Belief``: Algorithm 5's a-priori knowledge of one method: its GP prior of the wind (a kernel
  object, so any stationary kernel reaches the planner), the GP's measurement-noise variance,
  the rate bound m of Assumption 4.2.1, and, for the Known baseline alone, the wind it is given
  exactly.

``Config`` stays hashable (a static argument of every jitted piece); the belief is a pytree
argument. ``belief`` builds the thesis's belief of each method (Sec. 4.5.2): the prior
``PRIOR``, ``noise_var = noise_std**2`` (the learner knows the sensors' noise) and
``rate_bound``'s m.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.dslap.config import Config
from safejax.envs import wind as _wind
from safejax.envs import zermelo
from safejax.gp import kernels

__all__ = ["PRIOR", "Truth", "Belief", "rate_bound", "belief", "check"]

# The thesis's prior of the wind (spec §6 A3, A5): sigma_f = 0.05 m/s, length scale 1 in the
# scaled positions (x_q1 / D, x_q2 / D).
PRIOR = kernels.RBF(variance=0.0025, lengthscale=1.0)


class Truth(NamedTuple):
    """What only the simulator knows.

    Attributes:
      field: the true wind, a ``envs.wind.WindField``; in ``loop.run`` a batch of S fields
        (leading axis S on every leaf, one per scenario), in ``plan_team`` / ``execute`` one.
    """

    field: _wind.WindField


class Belief(NamedTuple):
    """What a method may know before the run (Algorithm 5's a-priori knowledge; a pytree).

    Attributes:
      kernel: the GP prior of the wind over scaled positions, a ``gp.kernels.Stationary`` (its
        ``variance`` bounds every posterior variance, hence dSLAP's boxes: ``config.level``);
        shared by every robot and scenario of a run. Read by dSLAP only (the baselines do not
        learn).
      noise_var: () the GP's measurement-noise variance ((m/s)^2).
      m_q: the rate bound m of Assumption 4.2.1 (m/s), at most ``Config.m_q``: (S,) in
        ``loop.run``, () in ``plan_team``.
      wind: the wind the method is given exactly: the Known baseline's (a ``WindField``, or a
        ``plan.GridWind`` already on the grid; batched like ``Truth.field`` in ``loop.run``);
        None for every other method.
    """

    kernel: kernels.Stationary
    noise_var: Any
    m_q: Any
    wind: Any = None


def rate_bound(params: zermelo.Params, field, cfg: Config | None = None):
    """Ch. 4, Assumption 4.2.1: the a priori bound m on |dx_q / dt| (the m of Algorithms 6-8).

    dSLAP and Known (and every method without ``cfg``, or with ``cfg.baseline_m ==
    "true_wind"``): ``v + r_w v + 5 (0.02 v)`` from the field's nominal mean and standard
    deviation (choice C6; spec §6 A5 uses the r_w = 1 value 1.05 m/s for all). With
    ``cfg.baseline_m == "own_model"`` (default; Algorithm 5: m bounds the method's own dynamic
    model, choice C14) Vanilla uses ``v`` (no wind) and Robust ``v (1 + r_w_hat)``. The shape
    is that of ``field.offset`` (one value per field of a batch).
    """
    true = params.speed + field.offset + 5 * field.scale
    if cfg is None or cfg.baseline_m == "true_wind" or cfg.method in ("dslap", "known"):
        return true
    if cfg.method == "vanilla":
        return jnp.full_like(true, params.speed)
    return jnp.full_like(true, params.speed * (1 + cfg.r_w_hat))


def belief(
    cfg: Config,
    params: zermelo.Params,
    truth: Truth,
    *,
    kernel: kernels.Stationary = PRIOR,
    noise_var=None,
) -> Belief:
    """Ch. 4, Sec. 4.5.2: the thesis's belief of ``cfg.method`` in the world ``truth``.

    Args:
      cfg: ``Config``; params: ``zermelo.Params``; truth: ``Truth`` (one field or a batch).
      kernel: the GP prior (default ``PRIOR``; any ``gp.kernels.Stationary``).
      noise_var: the GP's noise variance; default ``cfg.noise_std**2`` (the sensors' noise).

    Returns:
      ``Belief`` with ``m_q = rate_bound(params, truth.field, cfg)`` (one per field) and, for
      Known, ``wind = truth.field``.
    """
    noise_var = cfg.noise_std**2 if noise_var is None else noise_var
    wind = truth.field if cfg.method == "known" else None
    return Belief(kernel, noise_var, rate_bound(params, truth.field, cfg), wind)


def _batch(name: str, tree, S: int | None) -> None:
    if S is None:
        return
    shapes = {tuple(jnp.shape(x))[:1] for x in jax.tree.leaves(tree)}
    if shapes != {(S,)}:
        raise ValueError(
            f"{name}: expected a batch of S = {S} WindFields (one per scenario, leading axis "
            f"{S} on every leaf), got leading axes {sorted(shapes)}"
        )


def check(cfg: Config, truth: Truth, belief: Belief, S: int | None = None) -> None:
    """Validate a truth / belief pair (``ValueError`` naming the field); ``S``: the number of
    scenarios of a batch (``loop.run``), None for one scenario."""
    if not isinstance(truth, Truth):
        raise ValueError(f"truth: expected a dslap.knowledge.Truth, got {type(truth).__name__}")
    if not isinstance(belief, Belief):
        raise ValueError(f"belief: expected a dslap.knowledge.Belief, got {type(belief).__name__}")
    _batch("truth.field", truth.field, S)
    if not isinstance(belief.kernel, kernels.Stationary):
        raise ValueError(
            "belief.kernel: expected a safejax.gp.kernels.Stationary prior, got "
            f"{type(belief.kernel).__name__}"
        )
    _checks.positive(
        "belief.noise_var", _checks.as_array("belief.noise_var", belief.noise_var, ndim=0)
    )
    m_q = _checks.as_array("belief.m_q", belief.m_q, ndim=1 if S is not None else 0)
    if S is not None and m_q.shape != (S,):
        raise ValueError(f"belief.m_q: expected shape ({S},), got {m_q.shape}")
    xp, v = _checks.values(m_q)
    _checks.check(
        "belief.m_q",
        xp.all((v > 0) & (v <= cfg.m_q * (1 + 1e-6))),
        f"expected bounds in (0, Config.m_q = {cfg.m_q}], got {{}}",
        v,
    )
    if (cfg.method == "known") != (belief.wind is not None):
        raise ValueError(
            "belief.wind: expected the wind Known is given (and None for the other methods), "
            f"got {'None' if belief.wind is None else 'a wind'} for method {cfg.method!r}"
        )
    if belief.wind is not None and not hasattr(belief.wind, "nu"):
        _batch("belief.wind", belief.wind, S)
