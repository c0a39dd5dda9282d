"""brax's own ES and PPO trainers on our Envs, with tiny budgets, and the re-evaluation of the
reward they report (loaded by the brax Env tests with ``importlib``, like the oracles).

``train(kind, env, episode_length)`` runs ``brax.training.agents.{es,ppo}.train`` with a
deterministic evaluation; ``FixedReset`` makes an Env's reset ignore its key (one start, one
task), so that evaluation is one reproducible episode, and ``episode_return`` re-plays it by
scanning the Env's own ``step`` with the returned policy.
"""

import functools

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base
from brax.training.agents.es import networks as es_networks
from brax.training.agents.es import train as es_train
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo_train


class FixedReset(brax_base.Wrapper):
    """Every reset is the wrapped Env's reset with ``PRNGKey(seed)``."""

    def __init__(self, env, seed: int = 0):
        super().__init__(env)
        self._seed = seed

    def reset(self, rng):
        del rng
        return self.env.reset(jax.random.PRNGKey(self._seed))


def train(kind: str, env, episode_length: int, seed: int = 0):
    """``(make_policy, params, metrics)`` of brax's ``kind`` ("es" or "ppo") trainer, tiny
    budgets (two iterations), hidden layers of 8, deterministic evaluation."""
    if kind == "es":
        return es_train.train(
            env,
            num_timesteps=2 * 8 * episode_length,
            episode_length=episode_length,
            population_size=4,
            num_eval_envs=2,
            deterministic_eval=True,
            network_factory=functools.partial(
                es_networks.make_es_networks, hidden_layer_sizes=(8,)
            ),
            seed=seed,
        )
    return ppo_train.train(
        env,
        num_timesteps=4 * 4 * 5 * 2,
        episode_length=episode_length,
        num_envs=4,
        batch_size=4,
        num_minibatches=1,
        unroll_length=5,
        num_updates_per_batch=1,
        num_evals=2,
        num_eval_envs=2,
        deterministic_eval=True,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=(8,),
            value_hidden_layer_sizes=(8,),
        ),
        seed=seed,
    )


def episode_return(env, make_policy, params, episode_length: int) -> float:
    """The return of one episode of ``episode_length`` steps of ``env.step`` from
    ``env.reset(PRNGKey(0))`` with the deterministic policy, rewards counted until ``done``."""
    policy = make_policy(params, deterministic=True)

    @jax.jit
    def play():
        def body(carry, _):
            state, live, total = carry
            action = policy(state.obs, jax.random.PRNGKey(0))[0]
            state = env.step(state, action)
            return (state, live * (1 - state.done), total + live * state.reward), None

        start = env.reset(jax.random.PRNGKey(0))
        return jax.lax.scan(body, (start, 1.0, jnp.zeros(())), None, length=episode_length)[0][2]

    return float(play())
