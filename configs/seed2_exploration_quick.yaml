# Quick version of seed 2, Sec. 7.3 / A.4.2: 2 runs x 18 iterations, n_V = 120 (about 2 min on
# 2 CPU cores); everything else as in the paper config.
experiment: seed2_exploration
n_runs: 2
n_iterations: 18
n_vertices: 120
k_nn: 5
rho: 10.0
p_min_explore: 0.7
p_min_eval: 0.8
options:
  eps: 0.02
  n_samples: 1000
  num_candidates: 64
  max_points: 64
path_candidates: 128
pool_size: 3000
n_start: 8
start_radius: 0.04
sensor_step: 0.03
min_separation: 0.03
leg_length: 0.4
n_directions: 16
max_data: 1536
bucket: 128
x64: true
