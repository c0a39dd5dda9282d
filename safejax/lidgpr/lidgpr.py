"""LiDGPR, Algorithm 1 of the dissertation (Sec. 3.3, Fig. 3.1).

Every iteration ``t`` each agent ``i`` (all agents in parallel, synchronously):

1. adds its sample ``(z^i(t), y^i(t))`` to its local data (line 6),
2. runs agent-based GPR on Z* (Alg. 2, :mod:`safejax.lidgpr.agpr`),
3. runs distributed GPR on Z_agg, one FODAC step with the neighbours' states from ``t - 1``
   (Alg. 3, :mod:`safejax.lidgpr.dgpr`),
4. fuses both on Z* (Alg. 4, :mod:`safejax.lidgpr.fgpr`).

Agents are a ``vmap`` axis; only the FODAC mixing communicates, so inside ``shard_map`` over
agents (``axis_name``) the same :func:`step` runs on a block of agents and the mixing becomes an
``all_gather``. :func:`run` scans :func:`step` over time; the whole run is one jitted function.

Weight-matrix index: ``step`` takes ``W = A(t-1)``, the matrix that mixes the states of step
``t - 1``; :func:`run` uses ``W_seq[k]`` at step ``t = k + 1`` (so ``W_seq[k] = A(k)``).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.consensus import graphs
from safejax.gp import nn
from safejax.lidgpr import agpr, dgpr, fgpr
from safejax.lidgpr.constants import Params

__all__ = ["LiDGPRConfig", "LiDGPRState", "StepOutput", "init", "step", "run"]


@dataclasses.dataclass(frozen=True)
class LiDGPRConfig:
    """Static configuration (hashable; changing it recompiles).

    Attributes:
      fusion_weight: ``"theory"`` (``max{0, c - psi_i}`` as printed, default), ``"gated_unit"``
        (``1[c > psi_i]``) or ``"unit"`` (1, as in the author code) -- choices A2.
      fodac_delay: 0 (default, ``X(t) = A X(t-1) + R(t) - R(t-1)``) or 1 (literal Alg. 3) -- A1.
      local: ``"nn"`` (Alg. 2, default) or ``"full"`` (full GPR on all local data: the
        "LiDGPR (full)" baseline).
      capacity: local buffer size ``T_max`` for ``local="full"`` (the horizon must not exceed it).
    """

    fusion_weight: str = "theory"
    fodac_delay: int = 0
    local: str = "nn"
    capacity: int | None = None

    def check(self) -> LiDGPRConfig:
        """This config: validated at construction already (``check`` is every config's method)."""
        return self

    def __post_init__(self):
        if self.fusion_weight not in fgpr.FUSION_WEIGHTS:
            raise ValueError(
                f"fusion_weight: expected one of {fgpr.FUSION_WEIGHTS}, got {self.fusion_weight!r}"
            )
        if self.fodac_delay not in (0, 1) or isinstance(self.fodac_delay, bool):
            raise ValueError(f"fodac_delay: expected 0 or 1, got {self.fodac_delay!r}")
        if self.local not in ("nn", "full"):
            raise ValueError(f"local: expected 'nn' or 'full', got {self.local!r}")
        if self.local == "full":
            if not isinstance(self.capacity, int) or self.capacity <= 0:
                raise ValueError(
                    f"capacity: expected a positive int T_max for local='full', got "
                    f"{self.capacity!r}"
                )


class LiDGPRState(NamedTuple):
    """State of all agents (leading agent axis ``n``).

    Attributes:
      nn: nearest-neighbour state, fields ``(n, S, ...)`` (kept in both modes; gives the
        distances ``rho(z*, Z^i(t))`` used by the bounds).
      buffer: local data buffer ``X (n, T_max, 2)`` etc. for ``local="full"``, else None.
      dgpr: FODAC states ``(n, 3, M)`` and the last references.
      t: ``()`` int32 number of completed iterations.
    """

    nn: nn.NNState
    buffer: agpr.Buffer | None
    dgpr: dgpr.DGPRState
    t: jax.Array


class StepOutput(NamedTuple):
    """Outputs of one iteration (leading agent axis ``n``).

    Attributes:
      mu_local, var_local: ``(n, S)`` agent-based GPR (Alg. 2 or full GPR).
      mu_hat, var_hat, var_ave: ``(n, M)`` distributed GPR estimates on Z_agg (Alg. 3).
      mu, var: ``(n, S)`` fused prediction (Alg. 4), the output of LiDGPR.
      qualified: ``(n, M)`` bool, the qualified set ``Zagg^i(t)``.
      nearest: ``(n, S)`` int32 index into Z_agg of the fused point ``z_a`` (-1: none).
      v: ``(n, S)`` correction gain ``v^i_{z*}(t)``.
      nn_d2: ``(n, S)`` squared distance from each test point to the agent's data.
      w: ``(n,)`` fusion weight of each agent.
    """

    mu_local: jax.Array
    var_local: jax.Array
    mu_hat: jax.Array
    var_hat: jax.Array
    var_ave: jax.Array
    mu: jax.Array
    var: jax.Array
    qualified: jax.Array
    nearest: jax.Array
    v: jax.Array
    nn_d2: jax.Array
    w: jax.Array


def _check_params(params):
    if not isinstance(params, Params):
        raise ValueError(f"params: expected a lidgpr Params (make_params), got {type(params)}")


def _check_cfg(cfg):
    if not isinstance(cfg, LiDGPRConfig):
        raise ValueError(f"cfg: expected a LiDGPRConfig, got {type(cfg).__name__}")


def init(params: Params, n_agents: int, cfg: LiDGPRConfig = LiDGPRConfig()) -> LiDGPRState:
    """Ch. 3, Alg. 1: initial state (line 3): no data, FODAC at the prior references.

    Args:
      params: the problem (:func:`safejax.lidgpr.make_params`).
      n_agents: number of agents held by this state (the local block inside ``shard_map``).
      cfg: static configuration.

    Returns:
      :class:`LiDGPRState`.
    """
    _check_params(params)
    _check_cfg(cfg)
    if not isinstance(n_agents, int) or n_agents <= 0:
        raise ValueError(f"n_agents: expected a positive int, got {n_agents!r}")
    dtype = params.ZS.dtype
    S, M = params.ZS.shape[0], params.agg_idx.shape[0]
    buf = None
    if cfg.local == "full":
        buf = agpr.buffer_init((n_agents,), cfg.capacity, params.ZS.shape[1], dtype)
    return LiDGPRState(
        nn=agpr.nn_init(n_agents, S, dtype),
        buffer=buf,
        dgpr=dgpr.init(n_agents, M, params.kernel.variance, dtype, cfg.fodac_delay),
        t=jnp.zeros((), jnp.int32),
    )


def _mean_over_agents(x, axis_name):
    """Network mean over the agent axis (a ``psum`` when the agents are sharded)."""
    if axis_name is None:
        return jnp.mean(x)
    total = jax.lax.psum(jnp.sum(x), axis_name)
    count = jax.lax.psum(x.shape[0], axis_name)
    return total / count


def _step(state: LiDGPRState, z_t, y_t, W, params: Params, cfg: LiDGPRConfig, axis_name):
    noise_var = params.noise_var
    variance = params.kernel.variance
    # Constants: psi_i local, c = sigma_f^2 / (sigma_f^2 + s_h^2) from the network mean.
    psi = variance / (variance + noise_var)
    c = variance / (variance + 1.0 / _mean_over_agents(1.0 / noise_var, axis_name))
    w = fgpr.weight(cfg.fusion_weight, c, psi)
    # Alg. 2: agent-based GPR on Z*.
    nn_state = agpr.nn_update(state.nn, params.ZS, z_t, y_t)
    buf = state.buffer
    if cfg.local == "nn":
        mu_c, var_c = agpr.nn_predict(nn_state, params, noise_var)
    else:
        noise_t = jnp.broadcast_to(noise_var, y_t.shape)
        buf = agpr.buffer_push(buf, z_t[:, None, :], y_t[:, None], noise_t[:, None])
        mu_c, var_c = agpr.buffer_predict(buf, params)
    # Alg. 3: distributed GPR on Z_agg.
    dg, (mu_hat, var_hat, var_ave) = dgpr.update(
        state.dgpr,
        mu_c[:, params.agg_idx],
        var_c[:, params.agg_idx],
        W,
        delay=cfg.fodac_delay,
        axis_name=axis_name,
    )
    # Alg. 4: fused GPR on Z*.
    fused = jax.vmap(fgpr.fuse, in_axes=(0, 0, 0, 0, 0, 0, None))(
        mu_c, var_c, mu_hat, var_hat, var_ave, w, params
    )
    out = StepOutput(
        mu_local=mu_c,
        var_local=var_c,
        mu_hat=mu_hat,
        var_hat=var_hat,
        var_ave=var_ave,
        mu=fused.mu,
        var=fused.var,
        qualified=fused.qualified,
        nearest=fused.nearest,
        v=fused.v,
        nn_d2=nn_state.best_d2,
        w=w,
    )
    return LiDGPRState(nn=nn_state, buffer=buf, dgpr=dg, t=state.t + 1), out


@functools.partial(jax.jit, static_argnames=("cfg", "axis_name"))
def _step_jit(state, z_t, y_t, W, params, cfg, axis_name):
    return _step(state, z_t, y_t, W, params, cfg, axis_name)


def _check_data(params, z, y, z_name, y_name, n_local=None):
    z = _checks.as_array(z_name, z)
    y = _checks.as_array(y_name, y)
    if z.ndim != y.ndim + 1 or z.shape[-1] != params.ZS.shape[1] or z.shape[:-1] != y.shape:
        raise ValueError(
            f"{z_name}: expected shape {(*y.shape, params.ZS.shape[1])} to match {y_name} "
            f"{y.shape}, got {z.shape}"
        )
    n = params.noise_var.shape[0] if n_local is None else n_local
    if y.shape[-1] != n:
        raise ValueError(f"{y_name}: expected {n} agents on the last axis, got shape {y.shape}")
    return z, y


def step(state: LiDGPRState, z_t, y_t, W, params: Params, cfg=LiDGPRConfig(), *, axis_name=None):
    """Ch. 3, Alg. 1: one iteration of LiDGPR for all agents.

    Args:
      state: the state after iteration ``t - 1``.
      z_t: ``(n, 2)`` the agents' new inputs ``z^i(t)``.
      y_t: ``(n,)`` the observations ``y^i(t)``.
      W: ``(n, n)`` doubly stochastic weights ``A(t-1)`` (rows = receivers); with ``axis_name``
        the local block of rows ``(n_local, n)``.
      params: the problem; inside ``shard_map`` its ``noise_var`` is the local block.
      cfg: static configuration.
      axis_name: agent-axis name inside ``shard_map`` (only the FODAC mixing and the network mean
        of ``1/s_i^2`` communicate).

    Returns:
      ``(state, StepOutput)``.
    """
    _check_params(params)
    _check_cfg(cfg)
    n_local = state.nn.best_d2.shape[0]
    z_t, y_t = _check_data(params, z_t, y_t, "z_t", "y_t", n_local)
    W = _checks.as_array("W", W, ndim=2)
    if axis_name is None:
        graphs.check_weights(W, name="W")
        if W.shape[0] != n_local:
            raise ValueError(f"W: expected shape ({n_local}, {n_local}), got {W.shape}")
    return _step_jit(state, z_t, y_t, W, params, cfg, axis_name)


@functools.partial(jax.jit, static_argnames=("cfg", "readout", "axis_name"))
def _run(params, Z_traj, Y, W_seq, cfg, readout, readout_args, axis_name):
    n = Y.shape[1]
    state0 = init(params, n, cfg)
    if axis_name is not None:  # the carry varies over the agent shards
        state0 = jax.tree_util.tree_map(
            lambda x: jax.lax.pcast(x, (axis_name,), to="varying"), state0
        )

    def body(state, xs):
        z_t, y_t, W = xs
        state, out = _step(state, z_t, y_t, W, params, cfg, axis_name)
        if readout is None:
            return state, out
        return state, (readout(out) if readout_args is None else readout(out, readout_args))

    return jax.lax.scan(body, state0, (Z_traj, Y, W_seq))


def run(
    params: Params,
    Z_traj,
    Y,
    W_seq,
    cfg=LiDGPRConfig(),
    readout=None,
    *,
    readout_args=None,
    axis_name=None,
):
    """Ch. 3, Alg. 1: ``T`` iterations (one ``lax.scan``, jitted; ``vmap`` it over seeds).

    Args:
      params: the problem (:func:`safejax.lidgpr.make_params`).
      Z_traj: ``(T, n, 2)`` inputs ``z^i(t)``, ``t = 1..T``.
      Y: ``(T, n)`` observations.
      W_seq: ``(T, n, n)`` weights; step ``t`` mixes with ``W_seq[t - 1] = A(t - 1)``.
      cfg: static configuration (with ``local="full"`` need ``T <= cfg.capacity``).
      readout: optional function ``StepOutput -> pytree`` (or ``(StepOutput, readout_args) ->
        pytree``) applied to every step's output (e.g. means over Z*), so that ``T x n x S`` maps
        need not be stored; static and hashable (a module-level function).
      readout_args: optional traced pytree handed to ``readout`` (e.g. the ground truth
        ``eta(Z*)`` for errors); it may vary under ``vmap``.
      axis_name: agent-axis name inside ``shard_map``.

    Returns:
      ``(final_state, outputs)`` with the per-step outputs stacked on a leading ``T`` axis.
    """
    _check_params(params)
    _check_cfg(cfg)
    n_local = None if axis_name is None else Y.shape[-1]
    Z_traj, Y = _check_data(params, Z_traj, Y, "Z_traj", "Y", n_local)
    if Y.ndim != 2:
        raise ValueError(f"Y: expected shape (T, n), got {Y.shape}")
    _checks.nonempty("Y", Y)
    W_seq = _checks.as_array("W_seq", W_seq, ndim=3)
    T, n = Y.shape
    if W_seq.shape[0] != T or W_seq.shape[1] != n:
        raise ValueError(f"W_seq: expected shape ({T}, {n}, n_agents), got {W_seq.shape}")
    if axis_name is None:
        graphs.check_weights(W_seq, name="W_seq")
    if cfg.local == "full" and T > cfg.capacity:
        raise ValueError(f"cfg: capacity {cfg.capacity} is smaller than the horizon T = {T}")
    if readout is not None and not callable(readout):
        raise ValueError(f"readout: expected a callable or None, got {type(readout).__name__}")
    return _run(params, Z_traj, Y, W_seq, cfg, readout, readout_args, axis_name)
