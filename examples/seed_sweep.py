"""A Monte Carlo sweep over seeds as one compiled call: ``jax.jit(jax.vmap(run))(keys)``.

Each seed draws a Sec. 3.5 signal and noise, runs LiDGPR (NN) on the four spiral robots and
returns robot 1's final mean squared error over Z*.

    python examples/seed_sweep.py
"""

import jax
import jax.numpy as jnp

from safejax import gp, lidgpr
from safejax.consensus import graphs
from safejax.lidgpr import scenarios

T = 40
ZS = scenarios.grid(20)
AGG = scenarios.subgrid_indices(20, 2)
Z_TRAJ = scenarios.spiral_trajectories(T)
W_SEQ = jax.vmap(graphs.lidgpr_alternating)(jnp.arange(T))


def run(key):
    """One seed -> (final MSE of LiDGPR (NN), final MSE of agent-based GPR (NN)), robot 1."""
    k_sig, k_noise, k_obs = jax.random.split(key, 3)
    signal = scenarios.sine_signal(k_sig, ZS)
    noise_var = jax.random.uniform(k_noise, (4,), minval=1e-3, maxval=0.25)
    Y = scenarios.observations(k_obs, signal, Z_TRAJ, noise_var)
    kernel = gp.kernels.RBF(variance=3.0, lengthscale=0.5)
    params = lidgpr.make_params(ZS, AGG, kernel=kernel, noise_var=noise_var)
    eta = signal(ZS)

    def readout(out):
        return jnp.mean((out.mu[0] - eta) ** 2), jnp.mean((out.mu_local[0] - eta) ** 2)

    _, (mse_fused, mse_agent) = lidgpr.run(params, Z_TRAJ, Y, W_SEQ, readout=readout)
    return mse_fused[-1], mse_agent[-1]


def main(num_seeds=64):
    keys = jax.random.split(jax.random.key(0), num_seeds)
    mse_fused, mse_agent = jax.jit(jax.vmap(run))(keys)
    return {"mse_fused": mse_fused, "mse_agent": mse_agent}


if __name__ == "__main__":
    out = main()
    print({k: float(v.mean()) for k, v in out.items()})
