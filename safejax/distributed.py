"""Sharding of the agent and Monte Carlo axes over devices with ``jax.sharding``.

Two patterns cover the library's scale-out:

* **Agents over devices, consensus as a collective.** :func:`shard_agents` wraps
  ``jax.shard_map``: the function sees this device's block of agents (axis 0 of per-agent
  arrays holds ``n / n_devices`` agents), replicated arrays whole, and the mesh axis name as the
  keyword ``axis_name``, which it hands to consensus steps such as
  ``fodac.update(state, r, W_rows, axis_name=axis_name)``; these gather the other blocks with
  ``all_gather``. A weight matrix is split by rows (``W[rows of my agents, :]``), so a
  ``(n, n)`` matrix is sharded on axis 0 and a ``(P, n, n)`` sequence on axis 1.
* **Monte Carlo seeds over devices, no collectives.** :func:`shard_seeds` places the leading
  seed axis of a pytree (e.g. the keys) with a ``NamedSharding``; ``jax.jit(jax.vmap(run))`` on
  it is partitioned over the devices by the compiler.

The same code runs on one device (a mesh of size 1), on many CPU devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=8``), on accelerators, or across hosts after
``jax.distributed.initialize()``.

Example::

    m = mesh(("agents",))
    def run(R, W_seq, *, axis_name):          # R: (T, n_local, M), W_seq: (P, n_local, n)
        ...fodac.update(state, R[t], weights_at(W_seq, t - 1), axis_name=axis_name)...
    run_sharded = jax.jit(shard_agents(run, m, in_axes=(1, 1), out_axes=0))
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["agent_spec", "mesh", "replicate", "shard_agents", "shard_seeds"]


def mesh(
    axis_names: Sequence[str] = ("agents",),
    devices: Sequence | None = None,
    axis_shapes: Sequence[int] | None = None,
) -> Mesh:
    """A device mesh with named axes.

    Args:
      axis_names: mesh axis names, e.g. ``("agents",)``, ``("seeds",)`` or
        ``("seeds", "agents")``.
      devices: devices to use (default ``jax.devices()``).
      axis_shapes: number of devices per axis; may be omitted for a single axis (all devices).

    Returns:
      A ``jax.sharding.Mesh``.
    """
    names = tuple(axis_names)
    if not names or not all(isinstance(a, str) for a in names) or len(set(names)) != len(names):
        raise ValueError(f"axis_names: expected distinct strings, got {axis_names!r}")
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("devices: expected at least one device")
    if axis_shapes is None:
        if len(names) != 1:
            raise ValueError(
                f"axis_shapes: required for more than one axis name, got names {names}"
            )
        shape = (len(devs),)
    else:
        shape = tuple(int(s) for s in axis_shapes)
        if len(shape) != len(names) or any(s < 1 for s in shape):
            raise ValueError(
                f"axis_shapes: expected {len(names)} positive sizes, got {tuple(axis_shapes)}"
            )
        if math.prod(shape) != len(devs):
            raise ValueError(
                f"axis_shapes: product {math.prod(shape)} must equal the {len(devs)} devices"
            )
    return Mesh(np.asarray(devs, dtype=object).reshape(shape), names)


def agent_spec(axis, axis_name: str = "agents"):
    """PartitionSpec for an array whose agents lie on ``axis`` (None: replicated).

    A ``PartitionSpec`` passes through unchanged.
    """
    if axis is None:
        return PartitionSpec()
    if isinstance(axis, PartitionSpec):
        return axis
    if isinstance(axis, bool) or not isinstance(axis, int) or axis < 0:
        raise ValueError(f"axis: expected a nonnegative int, None or PartitionSpec, got {axis!r}")
    return PartitionSpec(*([None] * axis), axis_name)


def _is_axis_leaf(x) -> bool:
    return x is None or isinstance(x, (int, PartitionSpec))


def _specs(axes, axis_name: str):
    """Map a pytree prefix of ints / None / PartitionSpecs to PartitionSpecs."""
    return jax.tree.map(lambda a: agent_spec(a, axis_name), axes, is_leaf=_is_axis_leaf)


def _check_divisible(name: str, arg, spec: PartitionSpec, m: Mesh) -> None:
    for axis, entry in enumerate(spec):
        if entry is None:
            continue
        names = entry if isinstance(entry, tuple) else (entry,)
        size = math.prod(m.shape[a] for a in names)
        for leaf in jax.tree.leaves(arg):
            shape = np.shape(leaf)
            if len(shape) <= axis or shape[axis] % size:
                raise ValueError(
                    f"{name}: expected axis {axis} divisible by the {size} devices of mesh "
                    f"axis {entry!r}, got shape {shape}"
                )


def shard_agents(
    fn: Callable,
    mesh: Mesh,
    *,
    in_axes=0,
    out_axes=0,
    axis_name: str = "agents",
    pass_axis_name: bool = True,
    check_vma: bool = True,
) -> Callable:
    """Ch. 3: run a per-agent-block function with the agents split over the mesh axis ``axis_name``.

    A thin wrapper over ``jax.shard_map`` with vmap-like axis arguments.

    Args:
      fn: ``fn(*args, axis_name=...)`` (or ``fn(*args)`` if ``pass_axis_name=False``); every
        per-agent array it receives holds only the local block of agents on its agent axis.
      mesh: a mesh with an axis ``axis_name`` (see :func:`mesh`).
      in_axes: agent axis of each positional argument: an int (the same for all), None
        (replicated), a ``PartitionSpec``, or a tuple with one such entry per argument (each
        applies to the whole pytree of that argument).
      out_axes: the same for the outputs (a pytree prefix of the output); an int axis means
        the blocks are concatenated there, None means the output is the same on every device
        (e.g. after ``psum``).
      axis_name: the mesh axis holding the agents.
      pass_axis_name: pass ``axis_name=axis_name`` to ``fn``.
      check_vma: forwarded to ``jax.shard_map``.

    Returns:
      A function of the same positional arguments (global shapes). Wrap it in ``jax.jit``.
    """
    if axis_name not in mesh.axis_names:
        raise ValueError(f"axis_name: {axis_name!r} is not an axis of the mesh {mesh.axis_names}")
    out_specs = _specs(out_axes, axis_name)

    def local(*args):
        return fn(*args, axis_name=axis_name) if pass_axis_name else fn(*args)

    def wrapped(*args):
        if isinstance(in_axes, (tuple, list)) and not isinstance(in_axes, PartitionSpec):
            if len(in_axes) != len(args):
                raise ValueError(
                    f"in_axes: expected {len(args)} entries (one per argument), got {len(in_axes)}"
                )
            in_specs = tuple(_specs(a, axis_name) for a in in_axes)
        else:
            in_specs = (agent_spec(in_axes, axis_name),) * len(args)
        for k, (arg, spec) in enumerate(zip(args, in_specs, strict=True)):
            # Each spec leaf applies to the matching subtree of the argument (pytree prefix).
            check = functools.partial(_check_divisible, f"args[{k}]", m=mesh)
            jax.tree.map(
                lambda s, a, check=check: check(a, s),
                spec,
                arg,
                is_leaf=lambda s: isinstance(s, PartitionSpec),
            )
        mapped = jax.shard_map(
            local, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=check_vma
        )
        return mapped(*args)

    return wrapped


def shard_seeds(x, mesh: Mesh, axis_name: str = "seeds"):
    """Place the leading (Monte Carlo) axis of every leaf of ``x`` across mesh axis ``axis_name``.

    Args:
      x: pytree of arrays with a common leading seed axis (e.g. ``jax.random.split(key, S)``).
      mesh: a mesh with the axis ``axis_name``.
      axis_name: mesh axis for the seeds.

    Returns:
      ``x`` placed with ``NamedSharding(mesh, PartitionSpec(axis_name))``; ``jax.jit(jax.vmap(f))``
      applied to it runs the seeds in parallel over the devices.
    """
    if axis_name not in mesh.axis_names:
        raise ValueError(f"axis_name: {axis_name!r} is not an axis of the mesh {mesh.axis_names}")
    spec = PartitionSpec(axis_name)
    _check_divisible("x", x, spec, mesh)
    return jax.device_put(x, NamedSharding(mesh, spec))


def replicate(x, mesh: Mesh):
    """Place every leaf of ``x`` whole on every device of ``mesh``."""
    return jax.device_put(x, NamedSharding(mesh, PartitionSpec()))
