"""The navigation oracle of Chapter 5: y and the NES gradient of one learner in random courses.

One call of :func:`oracle`'s function is line 6 of Algorithm 10 for one learner (spec ch5 §2.3,
§7.5): it draws ``n_env`` fresh courses ``E_l ~ P_E`` and ``n_init`` initial states per course
(a point mass at ``x_0``, so the ``n_init`` rollouts of a course differ only in their
disturbance draws), and returns

* ``y`` — the mean normalized arrival cost ``J`` of the mean policy ``theta = mu`` on that batch
  (Sec. 5.3.1; ``J`` in [0, 1], so Hoeffding's bound of Theorem 5.3.1 applies), or on a fresh
  batch of ``y_envs`` courses (``y_envs > 0``, the code's larger y sample);
* ``z`` — the antithetic NES gradient (``rl.es.nes_gradient``) of the surrogate cost: the
  thesis's ``J_hat = 0.1 rho + J`` (``surrogate="thesis"``) or the code's
  ``0.1 rho_code + 0.1 collided`` (``"code"``), evaluated with common random numbers: all
  ``2 P`` perturbed policies drive the same courses with the same disturbances;
* ``g_sigma`` and ``noise_var`` (the per-pair variance of ``z``, for ``q = 4 sigma_hat``).

:func:`evaluate` measures policies on a fixed batch of unseen courses (the tables' 10^4 test
environments) in chunks, and :func:`init_learners` draws the initial search distributions of
the code (``sigma_es ~ U(0.016, 0.02)``) around ``policies.init``'s straight-driving network.

Two networks (:data:`NETWORKS`, spec §4.6): the thesis's (24 inputs ``[x1, x2, sin, cos, h]``
scaled to [-1, 1] by :func:`obs_scale`, 3 x 20 ReLU, n_theta = 1361) and the code's (the 20
inverse depths ``1 / (h + 0.1)``, one hidden layer of 20, every kernel U(-0.02, 0.02),
n_theta = 441); :func:`features` maps the observation to the network's input.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.envs import courses as _courses
from safejax.envs import obstacle_course as oc
from safejax.rl import es, fedgen, policies

__all__ = [
    "NavConfig",
    "EvalMetrics",
    "nav_config",
    "oracle",
    "rollouts",
    "act",
    "obs_scale",
    "features",
    "NETWORKS",
    "sample_batch",
    "evaluate",
    "init_learners",
]

SURROGATES = ("thesis", "code")
FEATURES = ("state", "inverse_depth")
# name -> (network, its input map); "code": the reference code's network and initialisation
NETWORKS = {
    "thesis": (policies.PolicySpec(), "state"),
    "code": (
        policies.PolicySpec(
            obs_size=_courses.N_BEAMS, hidden=(20,), init="uniform", init_scale=0.02
        ),
        "inverse_depth",
    ),
}


class NavConfig(NamedTuple):
    """What one learner's oracle does (hashable: static under jit).

    Attributes:
      course: the environment distribution and robot (``envs.courses.course_config``).
      policy: the network (``policies.PolicySpec``; 24 inputs, 3 x 20 ReLU).
      features: its input: "state" (the 24 scaled inputs) or "inverse_depth" (1 / (h + 0.1)
        of the 20 depths, the code's).
      n_env, n_init: courses per iteration and initial states per course (10, 1).
      n_pairs: antithetic NES pairs (30).
      surrogate: "thesis" (0.1 rho + J) or "code" (0.1 rho_code + 0.1 collided).
      y_envs: 0 — y on the gradient's batch (thesis); > 0 — on a fresh batch of that many courses.
      sigma_grad_clip: per-sample clip of the sigma gradient (the code: 1.0), or None.
      shaping: fitness shaping of ``es.nes_gradient`` ("none" is the thesis's estimator).
    """

    course: _courses.CourseConfig = _courses.course_config("thesis")
    policy: policies.PolicySpec = policies.PolicySpec()
    features: str = "state"
    n_env: int = 10
    n_init: int = 1
    n_pairs: int = 30
    surrogate: str = "thesis"
    y_envs: int = 0
    sigma_grad_clip: float | None = None
    shaping: str = "none"

    def check(self) -> NavConfig:
        """This config, validated (``ValueError`` naming the field): ``check_config(self)``."""
        return check_config(self)


def nav_config(preset: str = "thesis", network: str | None = None, **overrides) -> NavConfig:
    """The oracle of a preset, with keyword overrides.

    ``"thesis"``: the text's environment (15-30 obstacles, R in [0.1, 0.25], tan(u)/L steering,
    Von Karman disturbance), surrogate and network. ``"paper_code"``: the generator, dynamics,
    noise, surrogate and network behind Table 5.2 (spec §4.9.3), y on 200 fresh courses, sigma
    gradient clipped to 1. ``network`` ("thesis" | "code", a key of :data:`NETWORKS`) replaces
    the preset's network and its input map.
    """
    if preset == "thesis":
        base, default_net = NavConfig(), "thesis"
    elif preset == "paper_code":
        base = NavConfig(
            course=_courses.course_config("paper_code"),
            surrogate="code",
            y_envs=200,
            sigma_grad_clip=1.0,
        )
        default_net = "code"
    else:
        raise ValueError(f"preset: expected 'thesis' or 'paper_code', got {preset!r}")
    network = default_net if network is None else network
    if network not in NETWORKS:
        raise ValueError(f"network: expected one of {tuple(NETWORKS)}, got {network!r}")
    spec, feats = NETWORKS[network]
    base = base._replace(policy=spec, features=feats)
    bad = set(overrides) - set(NavConfig._fields)
    if bad:
        raise ValueError(f"{sorted(bad)[0]}: not a NavConfig field (fields: {NavConfig._fields})")
    return check_config(base._replace(**overrides))


def check_config(cfg: NavConfig) -> NavConfig:
    """Validate a :class:`NavConfig`; ValueError naming the field."""
    if not isinstance(cfg.course, _courses.CourseConfig):
        raise ValueError(f"course: expected a CourseConfig, got {type(cfg.course).__name__}")
    if not isinstance(cfg.policy, policies.PolicySpec):
        raise ValueError(f"policy: expected a PolicySpec, got {type(cfg.policy).__name__}")
    if cfg.features not in FEATURES:
        raise ValueError(f"features: expected one of {FEATURES}, got {cfg.features!r}")
    n_in = oc.OBS_SIZE if cfg.features == "state" else _courses.N_BEAMS
    if cfg.policy.obs_size != n_in or cfg.policy.out != oc.ACTION_SIZE:
        raise ValueError(
            f"policy: expected obs_size {n_in} (features {cfg.features!r}) and out "
            f"{oc.ACTION_SIZE}, got {cfg.policy.obs_size} and {cfg.policy.out}"
        )
    for name in ("n_env", "n_init", "n_pairs"):
        _checks.count(name, getattr(cfg, name), 1)
    _checks.count("y_envs", cfg.y_envs, 0)
    if cfg.surrogate not in SURROGATES:
        raise ValueError(f"surrogate: expected one of {SURROGATES}, got {cfg.surrogate!r}")
    if cfg.sigma_grad_clip is not None and not cfg.sigma_grad_clip > 0:
        raise ValueError(f"sigma_grad_clip: expected None or > 0, got {cfg.sigma_grad_clip}")
    return cfg


def sample_batch(key, n_env: int, n_init: int, course_cfg: _courses.CourseConfig):
    """``n_env`` courses, each repeated ``n_init`` times, and one disturbance key per rollout.

    Returns:
      (courses, keys): a batched ``Course`` with leading axis ``n_env * n_init`` and keys
      (n_env * n_init, 2).
    """
    k_env, k_dist = jax.random.split(key)
    courses = jax.vmap(lambda k: _courses.sample_course(k, course_cfg))(
        jax.random.split(k_env, n_env)
    )
    courses = jax.tree.map(lambda a: jnp.repeat(a, n_init, axis=0), courses)
    return courses, jax.random.split(k_dist, n_env * n_init)


def obs_scale(course_cfg: _courses.CourseConfig) -> jax.Array:
    """(24,) divisors that bring the observation to [-1, 1]: the arena's half width and height
    for (x1, x2), 1 for (sin, cos), the sensor range for the 20 depths (choices D5)."""
    return jnp.asarray((5.0, 10.0, 1.0, 1.0) + (course_cfg.sensor_range,) * _courses.N_BEAMS)


def features(obs, cfg: NavConfig):
    """The network's input for an observation (..., 24): the observation scaled by
    :func:`obs_scale` (``"state"``) or ``1 / (h + 0.1)`` of its 20 depths (``"inverse_depth"``)."""
    if cfg.features == "inverse_depth":
        return 1.0 / (obs[..., 4:] + 0.1)
    return obs / obs_scale(cfg.course)


def act(theta, obs, cfg: NavConfig):
    """The policy's action (1,) for an observation (24,): the MLP on :func:`features`."""
    return policies.apply(cfg.policy, theta, features(obs, cfg))


def rollouts(theta, courses, keys, cfg: NavConfig, record: bool = False) -> oc.Rollout:
    """Rollouts of the deterministic policy ``theta`` (n_theta,) on a batch of courses."""

    def one(course, key):
        return oc.rollout(lambda o: act(theta, o, cfg), course, key, cfg.course, record)

    return jax.vmap(one)(courses, keys)


def _surrogate(r: oc.Rollout, surrogate: str):
    return r.J_hat if surrogate == "thesis" else r.cost_code


def oracle(cfg: NavConfig):
    """The learner oracle ``(theta, sigma, key) -> fedgen.OracleOutput`` (see module doc).

    Args:
      cfg: a :class:`NavConfig` (validated here).

    Returns:
      A pure function of ``theta`` (n_theta,), ``sigma`` (n_theta,) and a PRNG key; jit / vmap it.
    """
    cfg = check_config(cfg)

    def fn(theta, sigma, key):
        k_batch, k_eps, k_y = jax.random.split(key, 3)
        courses, dkeys = sample_batch(k_batch, cfg.n_env, cfg.n_init, cfg.course)

        def loss(th):
            return jnp.mean(_surrogate(rollouts(th, courses, dkeys, cfg), cfg.surrogate))

        est = es.nes_gradient(
            loss,
            theta,
            sigma,
            k_eps,
            n_pairs=cfg.n_pairs,
            shaping=cfg.shaping,
            sigma_grad_clip=cfg.sigma_grad_clip,
        )
        if cfg.y_envs:
            courses, dkeys = sample_batch(k_y, cfg.y_envs, 1, cfg.course)
        y = jnp.mean(rollouts(theta, courses, dkeys, cfg).J)
        finite = est.finite & jnp.isfinite(y)
        return fedgen.OracleOutput(
            y=jnp.where(finite, y, 1.0),
            z=est.g_mu,
            g_sigma=est.g_sigma,
            noise_var=est.noise_var,
            finite=finite,
        )

    return fn


class EvalMetrics(NamedTuple):
    """Generalized performance on a batch of unseen courses (each field: (M,) for M policies).

    Attributes:
      dist_cost: 0.1 E[rho] (the thesis's distance-to-goal term).
      arrival_cost: E[J] (normalized arrival time).
      safe_rate: P(J < 1) (safe arrival).
      cost_code: E[0.1 rho_code + 0.1 collided] (the number printed as 0.1 E[rho] in Table 5.2).
      collision_rate, timeout_rate: P(collided), P(neither arrived nor collided).
    """

    dist_cost: jax.Array
    arrival_cost: jax.Array
    safe_rate: jax.Array
    cost_code: jax.Array
    collision_rate: jax.Array
    timeout_rate: jax.Array


def evaluate(thetas, courses, keys, cfg: NavConfig, chunk: int = 1024) -> EvalMetrics:
    """Test metrics of M policies on N fixed courses (the same courses and disturbances for all).

    Args:
      thetas: (M, n_theta) policy parameters (the deterministic mean policies).
      courses, keys: a batched ``Course`` (N,) and disturbance keys (N, 2), e.g. from
        :func:`sample_batch` with a key disjoint from training.
      cfg: the oracle config (its ``course`` and ``policy``).
      chunk: rollouts per vectorized call; N must be a multiple of ``min(chunk, N)``.

    Returns:
      :class:`EvalMetrics` with (M,) fields.
    """
    thetas = _checks.as_array("thetas", thetas, ndim=2)
    n = keys.shape[0]
    c = min(chunk, n)
    if n % c:
        raise ValueError(f"chunk: expected a divisor of the {n} test courses, got {chunk}")
    split = jax.tree.map(lambda a: a.reshape((n // c, c) + a.shape[1:]), (courses, keys))

    def one_policy(theta):
        def part(args):
            r = rollouts(theta, *args, cfg)
            timeout = (~r.arrived) & (~r.collided)
            stats = (r.rho, r.J, r.arrived, r.cost_code, r.collided, timeout)
            return jnp.stack([jnp.sum(s.astype(r.J.dtype)) for s in stats])

        return jnp.sum(jax.lax.map(part, split), axis=0) / n

    tot = jax.lax.map(one_policy, thetas)
    return EvalMetrics(
        dist_cost=0.1 * tot[:, 0],
        arrival_cost=tot[:, 1],
        safe_rate=tot[:, 2],
        cost_code=tot[:, 3],
        collision_rate=tot[:, 4],
        timeout_rate=tot[:, 5],
    )


def init_learners(key, n_learners: int, cfg: NavConfig, sigma_range=(0.016, 0.02)):
    """Independent initial search distributions (Theorem 5.3.7 wants i.i.d. theta_0^[i]).

    Returns:
      (theta0, sigma0): (n_learners, n_theta) each; ``policies.init`` per learner (its output
      is 0: the policy drives straight, the Init rows of Table 5.2) and ``sigma_es ~
      U(sigma_range)`` per parameter (the code's).
    """
    _checks.count("n_learners", n_learners, 1)
    lo, hi = sigma_range
    if not 0 < lo <= hi:
        raise ValueError(f"sigma_range: expected 0 < low <= high, got {sigma_range}")
    k_theta, k_sigma = jax.random.split(key)
    theta0 = jax.vmap(lambda k: policies.init(cfg.policy, k))(jax.random.split(k_theta, n_learners))
    sigma0 = jax.random.uniform(k_sigma, theta0.shape, theta0.dtype, lo, hi)
    return theta0, sigma0
