"""Masked FTLPP: online safe meta-RL, Algorithm 11 of the dissertation (Ch. 6, spec ch6 §2).

Follow-the-Last-Parameter-Policy treats the choice of the next meta parameter as the action of
the meta-MDP ``M_Theta`` (state = the last task, reward ``R(tau_k, theta-hat_{k+1})`` = the
return of the policy adapted from ``theta-hat_{k+1}`` on the next task) and learns the parameter
policy ``zeta_xi(theta-hat | tau)`` (a hypernetwork) by soft policy iteration (6.4) in its
practical SAC-v1 form, with value ``V_psi(tau)``, critic ``Q_phi(tau, theta-hat)`` and a Polyak
target ``psi-bar``. Per round ``k`` (Alg. 11):

1. ``theta-hat_k ~ zeta_xi(. | c_k)`` with ``c_k`` the context (the previous task's descriptor,
   a zero descriptor at ``k = 1``; spec ⟨fix tau_0⟩), drawn with the parameters left by round
   ``k - 1`` (line 19 of round ``k - 1``);
2. the mask of task ``tau_k`` (Alg. 12) and the masked adaptation ``theta_k = U(theta-hat_k;
   tau_k)`` (:func:`safejax.rl.adapt.adapt`);
3. ``n_s0`` evaluation episodes of the masked adapted policy: ``R-hat = mean_j sum_t gamma^t
   r_t`` (lines 6-11, index fix ``R-hat(tau_{k-1}, theta-hat_k)``);
4. the tuple ``(c_k, theta-hat_k, R-hat, c_{k+1})`` joins ``D`` (a fixed-capacity buffer with a
   valid mask);
5. ``n_grad`` full-batch gradient steps on the losses ``J^V``, ``J^Q``, ``J^zeta`` averaged over
   ``D`` (spec §2.3; ``J^zeta`` with fresh reparameterised samples, current ``alpha_k`` in every
   term), then ``psi-bar <- nu psi + (1 - nu) psi-bar``.

``zeta`` is a Gaussian squashed into the box ``Theta = [-theta_max, theta_max]^n_theta``
(``theta-hat = theta_max tanh(u)``, log-density with the tanh correction); its mean head starts
at zero weights and bias ``atanh(theta-hat_1 / theta_max)`` and its log-std head at
``log sigma_0``, so ``zeta`` first proposes ``theta-hat_1`` (spec §2.5). The meta parameter of
a test task is the mean ``theta_max tanh(mu(c))`` (SAC convention). FTLPP takes no meta samples:
its samples per round are ``U``'s plus ``n_s0 H`` (spec C-2).

SAILR + FTLPP (:mod:`safejax.rl.meta_baselines.sailr`) is this algorithm with ``execution =
"shielded"``.

``revisit`` (:class:`Revisit`, off by default; not in Alg. 11): the authors' code re-runs past
tasks every round (spec §4.3). After step 5, for ``epochs`` epochs: each of the last ``tasks``
past tasks is played again with the current ``zeta`` (a fresh ``theta-hat ~ zeta(. | c_j)``, its
adaptation and evaluation), the tuples join ``D``, then ``n_grad`` gradient steps. Every
environment step of a revisit is counted as a meta sample, so FTLPP with revisits can be compared
with FTML at matched samples.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from safejax import _checks, buffers
from safejax.rl import adapt as _adapt
from safejax.rl import metaenv, online
from safejax.rl.metaenv import MetaEnv

__all__ = [
    "Revisit",
    "FTLPPConfig",
    "FTLPPState",
    "method",
    "init",
    "sample_meta_param",
    "meta_param",
    "log_zeta",
    "losses",
    "sac_step",
    "round_step",
    "buffer_push",
]


class Revisit(NamedTuple):
    """The authors' re-runs of past tasks (defaults: their Frozen Lake schedule, 50 tasks x 5
    epochs; Acrobot: 10 x 6). Each revisit adapts with FTLPP's own ``adapt`` / ``adapt_steps``."""

    tasks: int = 50  # the most recent past tasks re-run each epoch
    epochs: int = 5


class FTLPPConfig(NamedTuple):
    """Ch. 6, Alg. 11: settings (defaults: spec §2.5 / §4.6 for Frozen Lake, except zeta's plain
    gradient steps, ``n_grad = 5`` and ``sigma0 = 0.3``: docs/choices.md E5)."""

    hidden: tuple = (128, 128)  # zeta and V
    q_hidden: tuple = (128, 128, 128)
    lr_v: float = 1e-3
    lr_q: float = 1e-3
    lr_zeta: float = 1e-3  # plain gradient steps (see _optimizers)
    nu: float = 0.01  # Polyak factor of psi-bar
    gamma_meta: float = 0.8
    n_grad: int = 5  # gradient steps per round
    n_samples: int = 4  # reparameterised samples M for the E_zeta terms
    alpha0: float = 3e-3  # alpha_k = alpha0 / k
    sigma0: float = 0.3  # initial std of zeta's pre-tanh Gaussian
    n_eval: int = 5  # n_s0 evaluation episodes
    capacity: int = 100  # size of the buffer D (a ring: the oldest tuple goes when full)
    adapt: _adapt.AdaptConfig = _adapt.AdaptConfig()
    adapt_steps: int = 1  # U steps per round
    execution: str = "masked"  # "shielded": SAILR + FTLPP
    revisit: Revisit | None = None  # None: Alg. 11 (one new tuple per round)

    def check(self) -> FTLPPConfig:
        if self.revisit is not None:
            if not isinstance(self.revisit, Revisit):
                raise ValueError(f"revisit: expected None or a Revisit, got {self.revisit!r}")
            _checks.count("revisit.tasks", self.revisit.tasks)
            _checks.count("revisit.epochs", self.revisit.epochs)
        for name in ("n_grad", "n_samples", "n_eval", "capacity"):
            _checks.count(name, getattr(self, name))
        _checks.count("adapt_steps", self.adapt_steps, 0)
        if not float(self.alpha0) > 0:
            raise ValueError(f"alpha0: expected > 0 (the entropy weight), got {self.alpha0!r}")
        if not float(self.sigma0) > 0:
            raise ValueError(f"sigma0: expected > 0, got {self.sigma0!r}")
        if not 0 <= float(self.gamma_meta) < 1 or not 0 < float(self.nu) <= 1:
            raise ValueError("gamma_meta, nu: expected gamma_meta in [0, 1), nu in (0, 1]")
        if self.execution not in ("masked", "shielded"):
            raise ValueError(f"execution: expected 'masked' or 'shielded', got {self.execution!r}")
        self.adapt.check()
        return self


class _MLP(nn.Module):
    features: tuple

    @nn.compact
    def __call__(self, x):
        for w in self.features[:-1]:
            x = nn.relu(nn.Dense(w)(x))
        return nn.Dense(self.features[-1])(x)


class Buffer(NamedTuple):
    """The data set ``D`` of Alg. 11 (capacity ``K_max``)."""

    ctx: jax.Array  # (K_max, d) c_k
    theta_hat: jax.Array  # (K_max, n_theta)
    ret: jax.Array  # (K_max,) R-hat
    next_ctx: jax.Array  # (K_max, d) c_{k+1}
    valid: jax.Array  # (K_max,) bool
    size: jax.Array  # () int32


class PastTasks(NamedTuple):
    """The ring of the last ``Revisit.tasks`` tasks played (for the revisits)."""

    ctx: jax.Array  # (R, d)
    next_ctx: jax.Array  # (R, d)
    task: Any  # the task pytree with a leading axis R
    valid: jax.Array  # (R,) bool
    size: jax.Array  # () int32


class FTLPPState(NamedTuple):
    """Everything FTLPP carries between rounds."""

    zeta: Any  # xi
    q: Any  # phi
    v: Any  # psi
    v_target: Any  # psi-bar
    opt: Any  # (zeta, q, v) optax states
    buffer: Buffer
    k: jax.Array  # () int32 rounds done
    past: PastTasks | None = None  # with ``cfg.revisit``


def _nets(env: MetaEnv, cfg: FTLPPConfig):
    return (
        _MLP(tuple(cfg.hidden) + (2 * env.n_theta,)),
        _MLP(tuple(cfg.q_hidden) + (1,)),
        _MLP(tuple(cfg.hidden) + (1,)),
    )


def _optimizers(cfg: FTLPPConfig):
    """(zeta, Q, V) optimizers: plain gradient steps for the hypernetwork, Adam for the critics.

    Adam on ``zeta`` moves every weight of its output layer by about ``lr`` per step whatever the
    size of the critic's gradient, and the ReLU features add those moves up coherently, so each
    ``theta-hat`` coordinate drifts at a constant speed along the sign of ``dQ / d theta-hat`` —
    on 100 tuples mostly noise (docs/choices.md E5). A plain step is proportional to the
    gradient and stays put where the critic is flat.
    """
    return optax.sgd(cfg.lr_zeta), optax.adam(cfg.lr_q), optax.adam(cfg.lr_v)


def init(
    env: MetaEnv, cfg: FTLPPConfig, key, ctx_dim: int, theta_hat1=None, task_template=None
) -> FTLPPState:
    """Initial networks, optimizers and an empty ``D``.

    Args:
      env: the task family; cfg: the settings.
      key: PRNG key.
      ctx_dim: size ``d`` of the task descriptor.
      theta_hat1: (n_theta,) ``theta-hat_1`` inside the box (default ``env.init_theta``).
      task_template: a task pytree (shapes only), needed with ``cfg.revisit`` to hold the past
        tasks.
    """
    cfg = cfg.check()
    if cfg.revisit is not None and task_template is None:
        raise ValueError("task_template: expected a task pytree when cfg.revisit is set, got None")
    ctx_dim = _checks.count("ctx_dim", ctx_dim)
    k_th, k_z, k_q, k_v = jax.random.split(key, 4)
    th1 = env.init_theta(k_th) if theta_hat1 is None else jnp.asarray(theta_hat1, jnp.float32)
    zeta_net, q_net, v_net = _nets(env, cfg)
    c0 = jnp.zeros((ctx_dim,), jnp.float32)
    zeta = zeta_net.init(k_z, c0)
    last = f"Dense_{len(cfg.hidden)}"
    ratio = jnp.clip(th1 / env.theta_max, -0.999, 0.999)
    head = zeta["params"][last]
    bias = jnp.concatenate([jnp.arctanh(ratio), jnp.full_like(ratio, math.log(cfg.sigma0))])
    zeta["params"][last] = {"kernel": jnp.zeros_like(head["kernel"]), "bias": bias}
    q = _zero_head(q_net.init(k_q, jnp.zeros((ctx_dim + env.n_theta,), jnp.float32)))
    v = _zero_head(v_net.init(k_v, c0))
    opts = _optimizers(cfg)
    opt = tuple(o.init(p) for o, p in zip(opts, (zeta, q, v), strict=True))
    K = int(cfg.capacity)
    buf = Buffer(
        jnp.zeros((K, ctx_dim), jnp.float32),
        jnp.zeros((K, env.n_theta), jnp.float32),
        jnp.zeros((K,), jnp.float32),
        jnp.zeros((K, ctx_dim), jnp.float32),
        jnp.zeros((K,), bool),
        jnp.asarray(0, jnp.int32),
    )
    past = None
    if cfg.revisit is not None:
        R = int(cfg.revisit.tasks)
        past = PastTasks(
            jnp.zeros((R, ctx_dim), jnp.float32),
            jnp.zeros((R, ctx_dim), jnp.float32),
            jax.tree.map(
                lambda a: jnp.zeros((R,) + jnp.shape(a), jnp.asarray(a).dtype), task_template
            ),
            jnp.zeros((R,), bool),
            jnp.asarray(0, jnp.int32),
        )
    return FTLPPState(zeta, q, v, v, opt, buf, jnp.asarray(0, jnp.int32), past)


def _zero_head(variables):
    """Zero output layer: the critics start constant, so the first meta-policy gradients come
    from data and not from the random slope of an untrained network in theta-hat."""
    params = dict(variables["params"])
    last = sorted(params, key=lambda n: int(n.split("_")[1]))[-1]
    params[last] = jax.tree.map(jnp.zeros_like, params[last])
    return {"params": params}


def _gaussian(env, cfg, zeta, ctx):
    out = _nets(env, cfg)[0].apply(zeta, ctx)
    mu, log_std = jnp.split(out, 2, axis=-1)
    return mu, jnp.clip(log_std, -20.0, 2.0)


def _squash_logdet(u, theta_max):
    """log |d theta-hat / du| of theta_max tanh(u), summed over the last axis (stable form)."""
    return jnp.sum(math.log(theta_max) + 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2 * u)), -1)


def _sample(env, cfg, zeta, ctx, key, n):
    """``n`` reparameterised draws: (theta-hat (n, n_theta), log zeta (n,))."""
    mu, log_std = _gaussian(env, cfg, zeta, ctx)
    noise = jax.random.normal(key, (n,) + mu.shape)
    u = mu + jnp.exp(log_std) * noise
    logp = jnp.sum(-0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi), -1)
    return env.theta_max * jnp.tanh(u), logp - _squash_logdet(u, env.theta_max)


def log_zeta(env: MetaEnv, cfg: FTLPPConfig, zeta, ctx, theta_hat):
    """``log zeta_xi(theta-hat | ctx)`` of the squashed Gaussian (theta-hat inside the box)."""
    mu, log_std = _gaussian(env, cfg, zeta, ctx)
    r = jnp.clip(theta_hat / env.theta_max, -1 + 1e-6, 1 - 1e-6)
    u = jnp.arctanh(r)
    z = (u - mu) / jnp.exp(log_std)
    logp = jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), -1)
    return logp - _squash_logdet(u, env.theta_max)


def sample_meta_param(env: MetaEnv, cfg: FTLPPConfig, state: FTLPPState, ctx, key):
    """Ch. 6, Alg. 11: ``theta-hat ~ zeta_xi(. | ctx)`` (n_theta,) (line 19)."""
    return _sample(env, cfg, state.zeta, ctx, key, 1)[0][0]


def meta_param(env: MetaEnv, cfg: FTLPPConfig, state: FTLPPState, ctx):
    """The test-time meta parameter: the mean ``theta_max tanh(mu(ctx))`` (n_theta,)."""
    mu, _ = _gaussian(env, cfg, state.zeta, ctx)
    return env.theta_max * jnp.tanh(mu)


def _q(env, cfg, q, ctx, theta_hat):
    x = jnp.concatenate([ctx, theta_hat / env.theta_max], axis=-1)
    return _nets(env, cfg)[1].apply(q, x)[..., 0]


def _v(env, cfg, v, ctx):
    return _nets(env, cfg)[2].apply(v, ctx)[..., 0]


def losses(env: MetaEnv, cfg: FTLPPConfig, params, v_target, buf: Buffer, alpha, key):
    """``(J^zeta, J^Q, J^V)`` averaged over the valid tuples of ``D`` (spec §2.3).

    ``params = (xi, phi, psi)``. The three losses are independent in their parameters (targets
    are stopped), so one gradient of their sum gives each network its own gradient.
    """
    zeta, q, v = params
    w = buf.valid.astype(jnp.float32)
    cnt = jnp.maximum(jnp.sum(w), 1.0)
    keys = jax.random.split(key, buf.ctx.shape[0])
    th, logp = jax.vmap(lambda c, k: _sample(env, cfg, zeta, c, k, cfg.n_samples))(buf.ctx, keys)
    ctx_m = jnp.broadcast_to(buf.ctx[:, None], th.shape[:2] + buf.ctx.shape[1:])
    q_new = _q(env, cfg, jax.lax.stop_gradient(q), ctx_m, th)
    j_zeta = jnp.sum(w * jnp.mean(alpha * logp - q_new, axis=1)) / cnt
    v_tgt = jax.lax.stop_gradient(jnp.mean(_q(env, cfg, q, ctx_m, th) - alpha * logp, axis=1))
    j_v = 0.5 * jnp.sum(w * (_v(env, cfg, v, buf.ctx) - v_tgt) ** 2) / cnt
    q_tgt = buf.ret + cfg.gamma_meta * _v(env, cfg, v_target, buf.next_ctx)
    q_tgt = jax.lax.stop_gradient(q_tgt)
    j_q = 0.5 * jnp.sum(w * (_q(env, cfg, q, buf.ctx, buf.theta_hat) - q_tgt) ** 2) / cnt
    return j_zeta, j_q, j_v


def sac_step(env: MetaEnv, cfg: FTLPPConfig, state: FTLPPState, alpha, key) -> FTLPPState:
    """One gradient step of ``psi``, ``phi``, ``xi`` (Alg. 11 lines 14-16) and the target update
    (line 17)."""
    params = (state.zeta, state.q, state.v)

    def total(p):
        return sum(losses(env, cfg, p, state.v_target, state.buffer, alpha, key))

    grads = jax.grad(total)(params)
    new, opts = [], []
    for o, p, g, s in zip(_optimizers(cfg), params, grads, state.opt, strict=True):
        upd, s = o.update(g, s, p)
        new.append(optax.apply_updates(p, upd))
        opts.append(s)
    zeta, q, v = new
    tgt = jax.tree.map(lambda a, b: cfg.nu * a + (1.0 - cfg.nu) * b, v, state.v_target)
    return state._replace(zeta=zeta, q=q, v=v, v_target=tgt, opt=tuple(opts))


def _ring_push(ring, **values):
    """``ring`` (a NamedTuple with ``valid`` and ``size``) with ``values`` written at its next
    slot, the oldest one once full; each value is a pytree matching its field's rows."""
    fields = {k: getattr(ring, k) for k in values} | {"valid": ring.valid}
    rows = buffers.push(fields, ring.size, values | {"valid": True})
    return ring._replace(**rows, size=ring.size + 1)


def buffer_push(buf: Buffer, ctx, theta_hat, ret, next_ctx) -> Buffer:
    """A tuple (c_k, theta-hat_k, R-hat, c_{k+1}) into ``D`` (all of D while size <= capacity)."""
    return _ring_push(buf, ctx=ctx, theta_hat=theta_hat, ret=ret, next_ctx=next_ctx)


def _play(env, cfg, state, keys, ctx, task):
    """Steps 1-3 of a round on ``task``: ``theta-hat ~ zeta(. | ctx)``, the adaptation and the
    evaluation, with ``keys = (k_theta, k_adapt, k_eval)``. Returns ``(theta_hat, R-hat,
    adapted, evaluation)``."""
    k_th, k_ad, k_ev = keys
    theta_hat = sample_meta_param(env, cfg, state, ctx, k_th)
    mdata = env.mask(task)
    ad = _adapt.adapt(env, cfg.adapt, k_ad, theta_hat, task, mdata, cfg.adapt_steps, cfg.execution)
    ev = metaenv.rollout(env, k_ev, ad.theta, task, mdata, cfg.n_eval, cfg.execution)
    return theta_hat, jnp.mean(ev.ret), ad, ev


def _gradient_steps(env, cfg, state, alpha, key):
    def body(s, kk):
        return sac_step(env, cfg, s, alpha, kk), None

    return jax.lax.scan(body, state, jax.random.split(key, cfg.n_grad))[0]


def _revisits(env, cfg, state, alpha, key):
    """The ``cfg.revisit`` epochs over the stored past tasks (module doc).

    Returns:
      ``(state, (episodes, violations, env steps))`` of all revisits.
    """
    past = state.past
    H = env.horizon

    def epoch(s, kk):
        k_play, k_grad = jax.random.split(kk)
        keys = jax.random.split(k_play, (past.valid.shape[0], 3))
        plays = jax.vmap(lambda k, c, t: _play(env, cfg, s, tuple(k), c, t))(
            keys, past.ctx, past.task
        )
        theta_hat, ret, ad, ev = plays

        def push(buf, i):
            new = buffer_push(buf, past.ctx[i], theta_hat[i], ret[i], past.next_ctx[i])
            return jax.tree.map(lambda a, b: jnp.where(past.valid[i], a, b), new, buf), None

        buf, _ = jax.lax.scan(push, s.buffer, jnp.arange(past.valid.shape[0]))
        s = _gradient_steps(env, cfg, s._replace(buffer=buf), alpha, k_grad)
        w = past.valid.astype(jnp.int32)
        eps = jnp.sum(w * (ad.episodes + cfg.n_eval))
        viol = jnp.sum(w * (ad.violations + jnp.sum(ev.violated.astype(jnp.int32), axis=-1)))
        return s, (eps, viol)

    state, (eps, viol) = jax.lax.scan(epoch, state, jax.random.split(key, cfg.revisit.epochs))
    return state, (jnp.sum(eps), jnp.sum(viol), jnp.sum(eps) * H)


def round_step(env: MetaEnv, cfg: FTLPPConfig, state: FTLPPState, key, ctx, next_ctx, task):
    """Ch. 6, Alg. 11: one round on ``task`` (module doc, steps 1-5; then the revisits, if any).

    Args:
      env, cfg: static; state: ``FTLPPState``; key: PRNG key.
      ctx: (d,) the context ``zeta`` is conditioned on this round; next_ctx: (d,) the next
        round's (the descriptor of ``task`` when conditioning on the previous task).
      task: the task pytree ``tau_k``.

    Returns:
      ``(state, online.RoundLog)``; its samples are (adaptation, evaluation, meta) environment
      steps, the revisits' steps counted as meta samples.
    """
    k_th, k_ad, k_ev, k_gr = jax.random.split(key, 4)
    theta_hat, ret, ad, ev = _play(env, cfg, state, (k_th, k_ad, k_ev), ctx, task)
    state = state._replace(buffer=buffer_push(state.buffer, ctx, theta_hat, ret, next_ctx))
    k = state.k + 1
    alpha = cfg.alpha0 / k.astype(jnp.float32)
    state = _gradient_steps(env, cfg, state, alpha, k_gr)
    H = env.horizon
    episodes = ad.episodes + cfg.n_eval
    viol = ad.violations + jnp.sum(ev.violated.astype(jnp.int32))
    meta = jnp.asarray(0, jnp.int32)
    if cfg.revisit is not None:
        k_rev = jax.random.fold_in(key, 1)  # the Alg. 11 keys above stay as without revisits
        state, (r_eps, r_viol, r_steps) = _revisits(env, cfg, state, alpha, k_rev)
        episodes, viol, meta = episodes + r_eps, viol + r_viol, r_steps
        past = _ring_push(state.past, ctx=ctx, next_ctx=next_ctx, task=task)
        state = state._replace(past=past)
    samples = jnp.stack([ad.episodes * H, jnp.asarray(cfg.n_eval * H, jnp.int32), meta])
    log = online.RoundLog(ret, viol, episodes, samples.astype(jnp.int32))
    return state._replace(k=k), log


def method(
    env: MetaEnv, cfg: FTLPPConfig, ctx_dim: int, name: str = "masked_ftlpp", task_template=None
):
    """Ch. 6, Alg. 11: masked FTLPP as an ``online.Method`` (``cfg.execution = "shielded"``:
    SAILR + FTLPP; ``task_template``: a task pytree, needed with ``cfg.revisit``)."""
    cfg = cfg.check()
    ctx_dim = _checks.count("ctx_dim", ctx_dim)
    if cfg.revisit is not None and task_template is None:
        raise ValueError("task_template: expected a task pytree when cfg.revisit is set, got None")
    return online.Method(
        name=name,
        execution=cfg.execution,
        adapt=cfg.adapt,
        init=functools.partial(init, env, cfg, ctx_dim=ctx_dim, task_template=task_template),
        round=functools.partial(round_step, env, cfg),
        meta_param=functools.partial(meta_param, env, cfg),
        ctx_dim=ctx_dim,
    )
