"""Progress callbacks of the long calls: called once per iteration with (done, total), also
inside jit; absent from the program when off."""

import jax
import jax.numpy as jnp
import pytest

from safejax import _progress
from safejax.rl import fedgen as fg
from safejax.rl import meta_tasks, online
from safejax.rl import synthetic as syn
from safejax.rl.meta_baselines import meta_srl


def test_tick_eager_traced_and_off():
    seen = []

    def record(done, total):
        seen.append((done, total))

    _progress.tick(record, 2, 5)  # concrete: called at once
    assert seen == [(2, 5)]

    def body(c, i):
        _progress.tick(record, i, 3)
        return c + i, None

    jax.block_until_ready(jax.jit(lambda: jax.lax.scan(body, 0, jnp.arange(1, 4)))())
    jax.effects_barrier()
    assert sorted(seen[1:]) == [(1, 3), (2, 3), (3, 3)]

    def quiet(c, i):
        _progress.tick(None, i, 3)
        return c + i, None

    assert "callback" not in str(jax.make_jaxpr(lambda: jax.lax.scan(quiet, 0, jnp.arange(3)))())
    with pytest.raises(ValueError, match="^progress: expected None or a callable"):
        _progress.check(3)


def test_fedgen_run_reports_every_iteration():
    problem = syn.two_wells(1)
    cfg = fg.FedGenConfig(K=3, n_env=50, r=0.2, step_exponent=0.7, q=0.15)
    oracle = syn.make_oracle(problem, 50, 0.025)
    seen = []
    fg.run(
        jnp.zeros((2, 1)),
        jnp.full((2, 1), 0.5),
        jax.random.key(0),
        oracle,
        cfg,
        progress=lambda d, t: seen.append((d, t)),
    )
    jax.effects_barrier()
    assert sorted(seen) == [(1, 3), (2, 3), (3, 3)]


def test_online_run_reports_every_round():
    """Traced only (compiling a run costs ~15 s): the round callback is in the program when
    asked for and absent otherwise; the values are the ones ``tick`` gets (tested above)."""
    env = meta_tasks.frozen_lake_env(horizon=10)
    train, test, prev = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(1), 4, 1)
    ctx, nctx = online.contexts(env, train)
    m = meta_srl.method(env, meta_srl.MetaSRLConfig())

    def program(progress):
        def run(key):
            return online.run(
                env,
                m,
                key,
                (train, ctx, nctx),
                (test, ctx[:1]),
                eval_every=2,
                final_steps=1,
                n_test_episodes=1,
                progress=progress,
            )

        return str(jax.make_jaxpr(run)(jax.random.PRNGKey(0)))

    assert "debug_callback" in program(lambda d, t: None)
    assert "debug_callback" not in program(None)
