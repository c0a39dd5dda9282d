# Quick version of seed 2, Table A.1: two of the four scenarios, 2 timed runs each (~2 min on 2 cores).
experiment: seed2_runtime
scenarios: [fig2b, fig2e]
n_runs: 2
warmup: 2
n_vertices: 100
k_nn: 5
p_min: 0.7
options:
  n_samples: 3000
  eps: 0.01
  num_candidates: 64
  max_level: 10
pool_size: 4000
data_seed: 0
x64: true
