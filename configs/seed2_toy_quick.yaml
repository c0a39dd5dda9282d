# Quick version of seed 2, A.4.3: 10 Monte Carlo seeds, 1025 candidates, bisection to 513 points.
experiment: seed2_toy
data_seed: 2
n_train: 1000
noise_var: 0.05
n_seeds: 10
options:
  eps: 1.0e-3
  n_samples: 3000
  num_candidates: 1025
  max_points: 64
  stop_rule: point
  selection: greedy
  estimator: indicator
n_fresh: 20000
bisection_points: 513
reference_stride: 2
n_reference: 20000
match_tol: 0.005
x64: true
