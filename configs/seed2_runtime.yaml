# Seed 2, Table A.1 at paper scale: four scenarios, 10 timed runs each, n_V = 100, k_NN = 5,
# p_min = 0.7, N = 3000, eps = 0.01 (about 10-15 min on 2 cores, most of it the equidistant baseline).
experiment: seed2_runtime
scenarios: [fig2b, fig2c, fig2d, fig2e]
n_runs: 10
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
