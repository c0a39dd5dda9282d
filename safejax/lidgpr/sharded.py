"""LiDGPR with the agents sharded over the devices of a mesh (Algorithm 1 under ``shard_map``).

Every device runs :func:`safejax.lidgpr.run` on its block of ``n / n_devices`` agents; the
only communication is the FODAC mixing (an ``all_gather`` of the neighbours' states, Alg. 3)
and the network mean of ``1 / s_i^2`` in the fusion constant ``c`` (a ``psum``). The result
equals the single-device run.

Example::

    from safejax import distributed, lidgpr

    m = distributed.mesh(("agents",))          # e.g. 8 devices, n = 8, 16, ... agents
    final, out = lidgpr.run_sharded(params, Z_traj, Y, W_seq, cfg, m)
    out.mu                                     # (T, n, S), agents spread over the devices
"""

from __future__ import annotations

import functools

import jax
from jax.sharding import Mesh

from safejax import _checks, distributed
from safejax.consensus import graphs
from safejax.lidgpr.constants import Params
from safejax.lidgpr.lidgpr import LiDGPRConfig, _check_cfg, _check_params, init, run

__all__ = ["run_sharded"]

# Agent axis of each Params leaf: only the noise variances are per agent.
_PARAMS_AXES = Params(*([None] * len(Params._fields)))._replace(noise_var=0)


def _state_axes(params: Params, cfg: LiDGPRConfig):
    """Agent axis of each leaf of the final state: 0, or None for the shared scalars (``t``)."""
    shapes = jax.eval_shape(lambda p: init(p, 1, cfg), params)
    return jax.tree.map(lambda x: 0 if x.ndim else None, shapes)


def run_sharded(
    params: Params,
    Z_traj,
    Y,
    W_seq,
    cfg: LiDGPRConfig = LiDGPRConfig(),
    mesh: Mesh | None = None,
    readout=None,
    readout_args=None,
    *,
    axis_name: str = "agents",
):
    """Ch. 3: :func:`safejax.lidgpr.run` with the agents split over the mesh axis ``axis_name``.

    Args:
      params: the problem; its ``noise_var (n,)`` is split over the devices, the rest replicated.
      Z_traj: ``(T, n, 2)`` inputs, split on axis 1.
      Y: ``(T, n)`` observations, split on axis 1.
      W_seq: ``(T, n, n)`` weights, split by rows (axis 1); checked as in :func:`run`.
      cfg: static configuration.
      mesh: a mesh with the axis ``axis_name`` whose size divides ``n`` (default: all devices,
        ``distributed.mesh((axis_name,))``).
      readout: optional ``StepOutput -> pytree`` (or ``(StepOutput, readout_args) -> pytree``)
        as in :func:`run`; every leaf it returns must keep the agent axis first (e.g.
        ``out.mu.mean(-1)`` of shape ``(n_local,)``), so the stacked outputs have it on axis 1.
      readout_args: optional pytree handed to ``readout``, replicated on every device.
      axis_name: the mesh axis holding the agents.

    Returns:
      ``(final_state, outputs)`` with the global shapes of :func:`run`: per-agent leaves sharded
      over the devices on their agent axis (axis 0 of the state, axis 1 of the outputs).
    """
    _check_params(params)
    _check_cfg(cfg)
    if mesh is None:
        mesh = distributed.mesh((axis_name,))
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh: expected a jax.sharding.Mesh, got {type(mesh).__name__}")
    if readout is not None and not callable(readout):
        raise ValueError(f"readout: expected a callable or None, got {type(readout).__name__}")
    # The weights are checked whole (inside each shard only a block of rows is seen).
    graphs.check_weights(_checks.as_array("W_seq", W_seq, ndim=3), name="W_seq")
    state_axes = _state_axes(params, cfg)
    fn = _build(cfg, readout, mesh, axis_name, state_axes)
    return fn(params, Z_traj, Y, W_seq, readout_args)


@functools.lru_cache(maxsize=64)
def _build(cfg: LiDGPRConfig, readout, mesh: Mesh, axis_name: str, state_axes):
    """The jitted sharded run for one static configuration (cached, so no retracing)."""

    def local(params, Z_traj, Y, W_seq, readout_args, *, axis_name):
        final, outs = run(
            params,
            Z_traj,
            Y,
            W_seq,
            cfg,
            readout,
            readout_args=readout_args,
            axis_name=axis_name,
        )
        # The scalar counters are the same on every shard; make them replicated.
        final = jax.tree.map(lambda x: jax.lax.pmax(x, axis_name) if x.ndim == 0 else x, final)
        return final, outs

    fn = distributed.shard_agents(
        local,
        mesh,
        in_axes=(_PARAMS_AXES, 1, 1, 1, None),
        out_axes=(state_axes, 1),
        axis_name=axis_name,
    )
    return jax.jit(fn)
