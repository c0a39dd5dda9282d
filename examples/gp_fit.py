"""Fit a GP to noisy 1-d data, learn its hyperparameters, and plot the mean with a 2-sigma band.

python examples/gp_fit.py [out.png]
"""

import sys

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from safejax import gp  # noqa: E402


def main(out=None):
    """Returns the RMSE to sin(x), the 2-sigma coverage of new observations, the fitted noise."""
    key_x, key_e = jax.random.split(jax.random.key(0))
    X = jax.random.uniform(key_x, (60, 1), minval=0.0, maxval=10.0)
    y = jnp.sin(X[:, 0]) + 0.2 * jax.random.normal(key_e, (60,))
    Xs = jnp.linspace(0.0, 10.0, 200)[:, None]

    kernel0 = gp.kernels.RBF(variance=1.0, lengthscale=1.0)
    fitted = gp.fit(kernel0, X, y, noise_var=0.1, num_steps=200)
    post = gp.condition(fitted.kernel, X, y, noise_var=fitted.noise_var)
    mean, var = gp.predict(post, Xs)
    std = jnp.sqrt(var + fitted.noise_var)  # predictive band of a new noisy observation

    truth = jnp.sin(Xs[:, 0])
    rmse = float(jnp.sqrt(jnp.mean((mean - truth) ** 2)))
    # coverage of fresh noisy observations by the 2-sigma predictive band (about 95%)
    y_new = truth + 0.2 * jax.random.normal(jax.random.key(1), truth.shape)
    inside = float(jnp.mean(jnp.abs(y_new - mean) <= 2 * std))
    if out:
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.fill_between(Xs[:, 0], mean - 2 * std, mean + 2 * std, alpha=0.3, label="±2σ")
        ax.plot(Xs[:, 0], mean, label="posterior mean")
        ax.plot(Xs[:, 0], truth, "k--", lw=1, label="sin(x)")
        ax.plot(X[:, 0], y, ".", ms=4, label="data")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out, dpi=120)
    return {"rmse": rmse, "inside_2sigma": inside, "noise_var": float(fitted.noise_var)}


if __name__ == "__main__":
    print(main(sys.argv[1] if len(sys.argv) > 1 else "gp_fit.png"))
