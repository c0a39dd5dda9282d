"""simulate and measure of ``ch3_lidgpr`` (Sec. 3.5): every method on one signal per chunk."""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.ch3_lidgpr.problem import NN_WEIGHTS, Config, _problem, _variance
from safejax import gp, lidgpr
from safejax.consensus import graphs
from safejax.lidgpr import bounds, scenarios


def _per_point(mu, var, eta):
    """Means over Z* of latent variance and squared error, per agent."""
    return jnp.mean(var, axis=-1), jnp.mean((mu - eta) ** 2, axis=-1)


def _lidgpr_readout(out: lidgpr.StepOutput, eta):
    """Per-step reduction of a LiDGPR run (``eta``: the signal on Z*)."""
    var_l, err_l = _per_point(out.mu_local, out.var_local, eta)
    var_f, err_f = _per_point(out.mu, out.var, eta)
    return {
        "var_local": var_l,
        "err_local": err_l,
        "var": var_f,
        "err": err_f,
        "var_gain": jnp.mean(out.var_local - out.var, axis=-1),
        "err_gain": err_l - err_f,
        "qualified": jnp.mean(out.qualified, axis=-1),
        # kept per point for the bounds, evaluated after the scan (_bounds)
        "nn_d2": out.nn_d2,
        "nearest": out.nearest,
        "v": out.v,
    }


def _bounds(params, reduced, norm_eta, ell_eta, eps):
    """Bound terms of Thms 3.3.3 / 3.3.8 per step, from the per-point quantities of a run."""

    def one(nn_d2, nearest, v):
        d = jnp.sqrt(jnp.max(nn_d2, axis=-1))  # dispersion over Z*, (n,)
        lo, up = bounds.thm333_part1(params.noise_var, params.kernel, d)
        err_bound = bounds.thm338_part1(params.noise_var, params.kernel, d, eps, ell_eta, norm_eta)
        return {
            "thm333_lower": jnp.broadcast_to(lo, d.shape),
            "thm333_upper": up,
            "thm338_part1": err_bound**2,
            "thm333_part2": jnp.mean(bounds.thm333_part2_lb(nn_d2, nearest, params), axis=-1),
            "thm338_part2": -jnp.mean(bounds.thm338_part2_proxy(v, nearest, params), axis=-1),
        }

    per_point = {k: reduced.pop(k) for k in ("nn_d2", "nearest", "v")}
    reduced.update(jax.vmap(lambda x: one(**x))(per_point))
    return reduced


def _concat_last(reduced, last):
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), reduced, last)


@functools.partial(jax.jit, static_argnames=("cfg",))
def _lidgpr_piece(params, Z_traj, Y, W_seq, eta, consts, cfg):
    """One LiDGPR run: per-step reductions with bounds, and the maps of the last step."""
    state, reduced = lidgpr.run(
        params, Z_traj[:-1], Y[:-1], W_seq[:-1], cfg, _lidgpr_readout, readout_args=eta
    )
    _, last = lidgpr.step(state, Z_traj[-1], Y[-1], W_seq[-1], params, cfg)
    reduced = _concat_last(reduced, _lidgpr_readout(last, eta))
    return _bounds(params, reduced, *consts), last


@functools.partial(jax.jit, static_argnames=("method",))
def _baseline_piece(params, Z_traj, Y, eta, method):
    """A pooled baseline: per-step means over Z* and the final maps."""
    readout = lambda out: _per_point(out[0], out[1], eta)
    T = Y.shape[0]
    state, reduced = lidgpr.gpr_baselines.run(params, Z_traj[:-1], Y[:-1], method, T, readout)
    _, last = getattr(lidgpr.gpr_baselines, f"{method}_step")(state, Z_traj[-1], Y[-1], params)
    var, err = _concat_last(reduced, readout(last))
    return {"var": var, "err": err}, last


@functools.partial(jax.jit, static_argnames=("config",))
def _draw_run(config: Config, key, signal, variance):
    """Noise variances, observations and the problem of one noise repetition."""
    ZS, agg, Z_traj, _ = _problem(config)
    k_noise, k_obs = jax.random.split(key)
    n = Z_traj.shape[1]
    noise_var = jnp.maximum(
        jax.random.uniform(k_noise, (n,), ZS.dtype, 0.0, config.noise_max), 1e-6
    )
    Y = scenarios.observations(k_obs, signal, Z_traj, noise_var)
    kernel = gp.kernels.RBF(_variance(config, noise_var, variance), config.lengthscale)
    params = lidgpr.make_params(ZS, agg, kernel, noise_var)
    return params, Y, lidgpr.choose_variance(noise_var, "eq3.4")


# Host-side mode: simulate() jits its pieces itself (see _lidgpr_piece, _baseline_piece); one
# executable for the whole chunk made XLA's CPU runtime stall on 2 cores (all workers idle, the
# result never ready).
def simulate(config: Config, key, chunk, traced):
    """One signal (chunk) x ``n_reps`` noise draws, all methods; vmaps over the repetitions."""
    del chunk  # the runner already folded it into the key
    variance = traced.get("variance", config.variance)
    snr = traced.get("snr", config.snr)
    ZS, agg, Z_traj, W_seq = _problem(config)
    k_signal, k_reps = jax.random.split(key)
    signal = scenarios.sine_signal(k_signal, ZS, mean_square=snr * config.noise_max / 2)
    eta = signal(ZS)
    norm_eta = signal.beta * jnp.sum(jnp.abs(signal.alpha))
    ell_eta = signal.beta * jnp.sum(jnp.abs(signal.alpha) * jnp.linalg.norm(signal.w, axis=1))

    def one_rep(k):
        params, Y, variance_eq34 = _draw_run(config, k, signal, variance)
        consts = (norm_eta, ell_eta, 2.0 * jnp.sqrt(params.noise_var.max()))
        out, maps = {}, {}
        for w in NN_WEIGHTS:
            cfg = dataclasses.replace(config.lidgpr, fusion_weight=w)
            out[f"lidgpr_nn_{w}"], last = _lidgpr_piece(params, Z_traj, Y, W_seq, eta, consts, cfg)
            maps[f"lidgpr_nn_{w}"] = (last.mu, last.var)
            maps[f"qualified_{w}"] = last.qualified
        maps["agent_nn"] = (last.mu_local, last.var_local)  # the same for every weight
        cfg = dataclasses.replace(config.lidgpr, local="full", capacity=config.T)
        out["lidgpr_full"], last = _lidgpr_piece(params, Z_traj, Y, W_seq, eta, consts, cfg)
        maps["lidgpr_full"] = (last.mu, last.var)
        maps["agent_full"] = (last.mu_local, last.var_local)
        for method in ("cnn", "central_full"):
            out[method], maps[method] = _baseline_piece(params, Z_traj, Y, eta, method)
        return {
            "metrics": out,
            "maps": maps,
            "noise_var": params.noise_var,
            "variance": params.kernel.variance,
            "variance_eq34": variance_eq34,
            "Y": Y,
        }

    reps = jax.vmap(one_rep)(jax.random.split(k_reps, config.n_reps))
    reps["eta"] = eta
    reps["signal"] = signal._asdict()
    return reps


def _timed(fn, *args, reps):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


@functools.partial(jax.jit, static_argnums=5)
def _step_var(state, z, y, W, params, cfg):
    """One LiDGPR step's fused variance (compiled once per shape and config, not per call)."""
    return lidgpr.step(state, z, y, W, params, cfg)[1].var


def _timing_params(config: Config):
    """The problem the timings use: the config's Z*, 4 agents of fixed noise variances."""
    ZS, agg, _, _ = _problem(config)
    noise_var = jnp.array([0.05, 0.1, 0.15, 0.2], ZS.dtype)
    kernel = gp.kernels.RBF(config.variance, config.lengthscale)
    return lidgpr.make_params(ZS, agg, kernel, noise_var)


def _step_time(config: Config, cfg: lidgpr.LiDGPRConfig, t_points, key):
    """Median wall time of one LiDGPR step for all 4 agents after t local points."""
    params = _timing_params(config)
    dtype = params.ZS.dtype
    out = []
    for t in t_points:
        kz, ky = jax.random.split(jax.random.fold_in(key, t))
        Z = jax.random.uniform(kz, (t + 1, 4, 2), dtype, 1.0, 10.0)
        Y = jax.random.normal(ky, (t + 1, 4), dtype)
        W = jnp.broadcast_to(graphs.lidgpr_ring_matrix(dtype), (t, 4, 4))
        cfg_t = dataclasses.replace(cfg, capacity=t + 1) if cfg.local == "full" else cfg
        state, _ = lidgpr.run(params, Z[:-1], Y[:-1], W, cfg_t)
        args = (state, Z[-1], Y[-1], W[-1], params, cfg_t)
        out.append(_timed(_step_var, *args, reps=config.timing_reps))
    return np.asarray(out)


@jax.jit
def bruteforce_nn_var(Z, params):
    """1-NN GPR variance at every test point for every agent, the nearest datum found by a scan
    over all ``t`` stored points (``Z`` (n, t, 2)): the O(t) prediction the paper timed."""
    d2 = jnp.sum((params.ZS[None, :, None, :] - Z[:, None, :, :]) ** 2, -1)  # (n, S, t)
    k = params.kernel.of_sqdist(jnp.min(d2, -1))
    variance = params.kernel.variance
    return variance - k**2 / (variance + params.noise_var[:, None])


def _bruteforce_time(config: Config, t_points, key):
    """Median wall time of the brute-force 1-NN prediction for 4 agents after t local points."""
    params = _timing_params(config)
    out = []
    for t in t_points:
        Z = jax.random.uniform(jax.random.fold_in(key, t), (4, t, 2), params.ZS.dtype, 1.0, 10.0)
        out.append(_timed(bruteforce_nn_var, Z, params, reps=config.timing_reps))
    return np.asarray(out)


def linear_fit_ms(t, seconds) -> dict:
    """Least-squares line ``slope t + intercept`` of times in ms (``seconds`` x 1e3) against t."""
    slope, intercept = np.polyfit(np.asarray(t, float), np.asarray(seconds) * 1e3, 1)
    return {"slope": float(slope), "intercept": float(intercept)}


def measure(config: Config) -> dict:
    """Wall-clock timings (outside jit): LiDGPR (NN) and (full) step time against t."""
    key = jax.random.key(1)
    S = config.grid_per_side**2
    n = 4
    t_nn = np.asarray(config.timing_points, float)
    step_nn = _step_time(config, lidgpr.LiDGPRConfig(), config.timing_points, key)
    per_point = step_nn / n / S  # seconds per test point per agent
    slope, intercept = np.polyfit(t_nn, per_point, 1)
    t_full = np.asarray(config.timing_full_points, float)
    step_full = _step_time(
        config, lidgpr.LiDGPRConfig(local="full", capacity=1), config.timing_full_points, key
    )
    cubic = np.polyfit(t_full, step_full * 1e3, min(3, len(t_full) - 1))
    brute = _bruteforce_time(config, config.timing_points, key)
    return {
        "t_points": t_nn.tolist(),
        "step_seconds_nn": step_nn.tolist(),
        "predictions_per_second": (1.0 / per_point).tolist(),
        "timing_fit": {
            "slope_s_per_point_per_datum": float(slope),
            "intercept_s_per_point": float(intercept),
        },
        "t_points_full": t_full.tolist(),
        "step_seconds_full": step_full.tolist(),
        "full_cubic_fit_ms": [float(c) for c in cubic],
        "step_seconds_bruteforce_nn": brute.tolist(),
        "timing_fits": {  # step time of all 4 agents (ms) against t, as the paper fits it
            "lidgpr_nn_ms": linear_fit_ms(t_nn, step_nn),
            "bruteforce_nn_ms": linear_fit_ms(t_nn, brute),
            "lidgpr_full_ms_cubic": [float(c) for c in cubic],
            "paper": {
                "lidgpr_nn_ms": {"slope": 33.2, "intercept": 200.0},
                "lidgpr_full_ms_cubic": [0.256, -0.1, -0.512, 27.6],
            },
        },
    }
