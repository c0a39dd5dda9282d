"""Environments of the dissertation's experiments, and how they fit together.

Every environment is a pure step over pytrees: a *params* pytree holds one task (a map, a wind
field, a course, physical constants) and a *state* pytree one episode's state, so a task family
is a batch of params and ``jax.vmap`` over params, states and keys runs many tasks at once.

Pure modules (the one implementation of each dynamics):

- ``frozen_lake`` — Ch. 6 Frozen Lake (``reset``/``step`` on ``FrozenLakeParams``, the Markov map
  process, ``transition_matrix``); ``frozen_lake_eval`` its exact DP evaluation.
- ``acrobot`` — Ch. 6 Acrobot (Gymnasium's RK4 dynamics, the unsafe-action cost).
- ``zermelo`` — Ch. 4 team of Zermelo boats (``reset``/``step`` with collisions and arrivals);
  ``wind`` — the Von Karman wind fields they sail in; ``boat`` — the single-boat goal task
  (``BoatSpec``, ``reset``/``step`` with reward, cost and done) that the masked boat family of
  Ch. 6 and ``brax_boat`` both step.
- ``obstacle_course`` — Ch. 5 wheeled robot with the 20-beam depth sensor (``euler_step``,
  ``observe``, ``step``, ``rollout``: the brax ``CourseEnv`` steps the same ``step``); its ray
  and disk queries are ``safejax.geometry``'s.

Adapters to the ecosystem's protocols (they call the pure modules):

- ``gymnax_mdps`` — ``FrozenLake`` and ``Acrobot`` as ``gymnax`` environments (discrete-time
  MDPs: time limit, auto-reset, spaces, ``info["cost"]``).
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
    "frozen_lake",
    "frozen_lake_eval",
    "gymnax_mdps",
    "obstacle_course",
)

__all__ = ["wind", "zermelo", *_LAZY]


_DEPRECATED = ("brax_masked_boat",)  # moved to safejax.rl; the old module is an alias


def __getattr__(name):
    if name in _LAZY or name in _DEPRECATED:
        return importlib.import_module(f"safejax.envs.{name}")
    raise AttributeError(f"module 'safejax.envs' has no attribute {name!r}")
