"""The options of the path-safety estimators, one record (second source, Secs. 4-6, A.3-A.4).

``path_safety.path_safety`` (one path), ``path_safety.adaptive`` (Algorithm 1 on a given joint
Gaussian), ``screen.screen`` (the marginal certificate) and ``prm.evaluate_paths`` / ``build`` /
``plan_waypoint`` / ``plan_weighted`` (batches of edges and paths) take one
``EstimatorOptions``; fields a method does not use are not read (``spacing`` outside
"equidistant", ``max_level`` outside "until_indefinite", ...).

Example::

    from safejax.planning.options import EstimatorOptions
    fine = EstimatorOptions(method="equidistant", spacing=0.006, max_points=256)
    res = path_safety.path_safety(key, post, path, fine)
    roadmap = prm.build(key, post, pool, n_vertices=100, options=EstimatorOptions(eps=0.05))
"""

from __future__ import annotations

from typing import NamedTuple

from safejax import _checks
from safejax.planning import sequential
from safejax.planning._path_checks import _check_eps, _check_sampling

__all__ = ["METHODS", "PATH_METHODS", "EstimatorOptions", "resolve"]

# every method of ``prm.evaluate_paths``; ``path_safety.path_safety`` takes ``PATH_METHODS``
PATH_METHODS = ("adaptive", "equidistant", "union_bound", "tube")
METHODS = (*PATH_METHODS, "until_indefinite")
STOP_RULES = ("point", "ucb")
SELECTIONS = ("greedy", "intervals")


class EstimatorOptions(NamedTuple):
    """How a path's safety ``xi(tau)`` is estimated (immutable and hashable: the fields that
    shape a compiled estimator are static under ``jit``).

    Attributes:
      method: "adaptive" (Algorithm 1 on ``num_candidates`` points equally spaced in arc length),
        "equidistant" (points at most ``spacing`` apart, at most ``max_points``),
        "union_bound" or "tube" (the marginals at the candidates); "until_indefinite" (Table
        A.1's baseline, ``path_safety.until_indefinite``) in ``prm.evaluate_paths`` only.
      eps: tolerance of Eq. (5) in (0, 1).
      n_samples: Monte Carlo samples N (an int).
      num_candidates: K, the candidate grid of the adaptive and marginal methods (an int >= 2);
        None: the caller's default (256 in ``path_safety``, 64 per roadmap edge in ``prm``,
        ``prm.PATH_CANDIDATES`` per whole path in the planners).
      max_points: capacity of the adaptive / equidistant discretization (an int >= 2).
      spacing: the largest distance between neighbouring points of "equidistant" (> 0).
      gamma: the tube factor (>= 0); None: ``path_safety.gaussian_tail_factor(eps)``.
      stop_rule: "point" (``r_hat < eps``) or "ucb" (``r_hat + 2 se < eps``, Fig. A.15).
      selection: "greedy" (argmax over all candidates) or "intervals" (Fig. A.2 cache).
      estimator: "indicator" (the paper), "rao_blackwell" or "genz" (``sequential``).
      qmc, replicas: randomized Sobol normals in ``replicas`` shifts (>= 2, dividing N).
      screen: "adaptive" in ``prm.evaluate_paths``: paths whose marginals already prove Eq. (5)
        (``screen.screen``) skip the full posterior.
      max_level: "until_indefinite": the last level tried (``2**max_level + 1`` points).
    """

    method: str = "adaptive"
    eps: float = 0.01
    n_samples: int = 3000
    num_candidates: int | None = None
    max_points: int = 64
    spacing: float = 0.012
    gamma: float | None = None
    stop_rule: str = "point"
    selection: str = "greedy"
    estimator: str = "indicator"
    qmc: bool = False
    replicas: int = 8
    screen: bool = True
    max_level: int = 10

    def check(self) -> EstimatorOptions:
        """This record validated (``ValueError`` naming the field), with its counts as ints.

        Value checks of ``eps``, ``spacing`` and ``gamma`` run eagerly on concrete values and in
        checked mode on traced ones (``path_safety`` under ``jit``)."""
        if self.method not in METHODS:
            listed = ", ".join(map(repr, METHODS))
            raise ValueError(f"method: expected one of {listed}, got {self.method!r}")
        if self.stop_rule not in STOP_RULES:
            raise ValueError(f"stop_rule: expected 'point' or 'ucb', got {self.stop_rule!r}")
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection: expected 'greedy' or 'intervals', got {self.selection!r}")
        if self.estimator not in sequential.ESTIMATORS:
            raise ValueError(
                f"estimator: expected one of {sequential.ESTIMATORS}, got {self.estimator!r}"
            )
        n_samples, qmc, replicas = _check_sampling(
            self.n_samples, self.estimator, self.qmc, self.replicas
        )
        _check_eps(self.eps)
        num_candidates = self.num_candidates
        if num_candidates is not None:
            num_candidates = _checks.count("num_candidates", num_candidates, 2)
        _checks.positive("spacing", self.spacing)
        if self.gamma is not None:
            _checks.positive("gamma", self.gamma, allow_zero=True)
        if not isinstance(self.screen, bool):
            raise ValueError(f"screen: expected a bool, got {self.screen!r}")
        return self._replace(
            n_samples=n_samples,
            qmc=qmc,
            replicas=replicas,
            num_candidates=num_candidates,
            max_points=_checks.count("max_points", self.max_points, 2),
            max_level=_checks.count("max_level", self.max_level, 1),
        )

    def static(self) -> EstimatorOptions:
        """The fields that shape a compiled estimator: this record with the values ``eps``,
        ``spacing`` and ``gamma`` (passed to the estimators as arguments, traced or not) and the
        batch-level ``screen`` and ``max_level`` cleared, so equal static parts share a
        compilation."""
        return self._replace(eps=None, spacing=None, gamma=None, screen=None, max_level=None)


def resolve(options, num_candidates: int | None) -> EstimatorOptions:
    """``options`` checked (``ValueError`` naming ``options`` for anything but an
    ``EstimatorOptions``), with the caller's default candidate grid where it is None (None:
    the caller is given its candidates and reads no grid)."""
    if not isinstance(options, EstimatorOptions):
        raise ValueError(
            f"options: expected a safejax.planning.options.EstimatorOptions, got "
            f"{type(options).__name__}"
        )
    options = options.check()
    if options.num_candidates is None:
        options = options._replace(num_candidates=num_candidates)
    return options
