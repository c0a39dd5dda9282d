# Seed 2, A.4.3 at paper scale: one data draw, 20 Monte Carlo seeds, eps = 1e-3, N = 3000,
# 2049 candidates, bisection grid of 1000 points (the paper's 1000 iterations).
experiment: seed2_toy
data_seed: 2
n_train: 1000
noise_var: 0.05
n_seeds: 20
options:
  eps: 1.0e-3
  n_samples: 3000
  num_candidates: 2049
  max_points: 64
  stop_rule: point
  selection: greedy
  estimator: indicator
n_fresh: 20000
bisection_points: 1000
reference_stride: 2
n_reference: 20000
match_tol: 0.005
x64: true
