"""Environments of the dissertation's experiments, and how they fit together.

Every in-house environment is a pure step over pytrees, in gymnax's shape: a *params* pytree
holds one task (a map, a wind field, a course, physical constants) and a *state* pytree one
episode's state, and

    reset(key, params) -> (obs, state)
    step(key, state, action, params) -> (obs, state, reward, cost, done, info)

(``cost`` the indicator of entering the unsafe set, ``done`` the end of the episode), so a task
family is a batch of params and ``jax.vmap`` over params, states and keys runs many tasks at
once. Settings that fix shapes or switch code paths are static fields of the params (part of the
tree structure, as ``AcrobotParams.reward``), never leaves.

Pure modules (the one implementation of each dynamics):

- ``frozen_lake`` — Ch. 6 Frozen Lake (``FrozenLakeParams``, the Markov map process,
  ``transition_matrix``); ``frozen_lake_eval`` its exact DP evaluation.
- ``acrobot`` — Ch. 6 Acrobot (``AcrobotParams``; Gymnasium's RK4 dynamics, the unsafe-action
  cost).
- ``boat`` — the single Zermelo boat steering to a goal (``BoatParams``: the wind field, the
  start, the static ``BoatSpec``), the step of the masked boat family of Ch. 6, of
  ``brax_boat`` and of ``gymnax_mdps.Boat``.
- ``obstacle_course`` — Ch. 5 wheeled robot with the 20-beam depth sensor (``CourseParams``: the
  course, the episode's disturbances, the static ``CourseConfig``; ``rollout`` scans its step,
  as do the brax ``CourseEnv`` and ``gymnax_mdps.Course``); ``courses`` — its courses (the
  config, the distribution P_E, the depth beams and collisions: ``safejax.geometry``'s ray and
  disk queries).
- ``zermelo`` — Ch. 4 team of Zermelo boats, the one documented exception to the shape above:
  ``reset(params, starts, goals) -> State`` and ``step(params, state, controls, field) ->
  (State, Events)``. It is a multi-robot simulator, not an MDP: no reward, no observation, a
  control per robot, per-robot events (arrival, obstacle, robot collision, exit) for dSLAP's
  closed loop; ``boat`` is its single-robot MDP. ``wind`` — the Von Karman wind fields.

Adapters to the ecosystem's protocols (they call the pure modules):

- ``gymnax_mdps`` — ``FrozenLake``, ``Acrobot``, ``Boat`` and ``Course`` as ``gymnax``
  environments (time limit, auto-reset, spaces, ``info["cost"]``).
- ``brax_course``, ``brax_boat`` — ``brax.envs.Env`` s of the course and the boat, for brax's
  wrappers and trainers (the masked boat family's Env is ``safejax.rl.brax_masked_boat``: it
  needs the masks of ``rl``).

To add an environment: write the pure ``reset``/``step`` on params/state pytrees first, test it
against a brute-force transcription, then add an adapter only where a trainer needs one.
Modules other than ``wind`` and ``zermelo`` are imported on first access (brax and gymnax are
slow to import).
"""

import importlib

from safejax.envs import wind, zermelo

_LAZY = (
    "acrobot",
    "boat",
    "brax_boat",
    "brax_course",
    "courses",
    "frozen_lake",
    "frozen_lake_eval",
    "gymnax_mdps",
    "obstacle_course",
)

__all__ = ["wind", "zermelo", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        return importlib.import_module(f"safejax.envs.{name}")
    raise AttributeError(f"module 'safejax.envs' has no attribute {name!r}")
