"""16 agents learn a signal of your choosing with LiDGPR over a graph of your choosing.

python examples/lidgpr_16_agents.py
"""

import jax
import jax.numpy as jnp
import numpy as np

from safejax import gp, lidgpr
from safejax.consensus import graphs
from safejax.lidgpr import scenarios


def signal(z):
    """Any function of (..., 2) positions."""
    return jnp.sin(z[..., 0]) * jnp.cos(0.7 * z[..., 1])


def main(num_agents=16, T=60):
    """Returns the final mean squared error over Z* of LiDGPR (NN) and of agent-based GPR (NN)."""
    k_walk, k_noise, k_obs = jax.random.split(jax.random.key(0), 3)
    # A ring with chords (every agent also hears the agent 4 ahead), Metropolis-Hastings weights.
    adj = np.zeros((num_agents, num_agents), bool)
    for i in range(num_agents):
        for j in (1, 4):
            adj[i, (i + j) % num_agents] = adj[(i + j) % num_agents, i] = True
    W = graphs.metropolis_hastings(adj)

    # Random walks on [0, 10]^2, noisy samples, per-agent noise variances.
    start = jax.random.uniform(k_walk, (num_agents, 2), minval=1.0, maxval=9.0)
    steps = 0.4 * jax.random.normal(jax.random.fold_in(k_walk, 1), (T, num_agents, 2))
    Z = jnp.clip(start + jnp.cumsum(steps, axis=0), 0.0, 10.0)
    noise_var = jax.random.uniform(k_noise, (num_agents,), minval=0.01, maxval=0.25)
    Y = signal(Z) + jnp.sqrt(noise_var) * jax.random.normal(k_obs, (T, num_agents))

    ZS = scenarios.grid(30, 0.0, 10.0)  # test set Z*
    agg = scenarios.subgrid_indices(30, 3)  # communicated subset Z_agg
    kernel = gp.kernels.RBF(variance=1.0, lengthscale=0.7)
    params = lidgpr.make_params(ZS, agg, kernel=kernel, noise_var=noise_var)
    cfg = lidgpr.LiDGPRConfig(fusion_weight="unit")
    W_seq = jnp.broadcast_to(W, (T, num_agents, num_agents))

    def readout(out):
        eta = signal(ZS)
        return jnp.mean((out.mu - eta) ** 2, -1), jnp.mean((out.mu_local - eta) ** 2, -1)

    _, (mse_lidgpr, mse_agent) = lidgpr.run(params, Z, Y, W_seq, cfg, readout)
    return {
        "mse_lidgpr_nn": float(mse_lidgpr[-1].mean()),
        "mse_agent_nn": float(mse_agent[-1].mean()),
    }


if __name__ == "__main__":
    print(main())
