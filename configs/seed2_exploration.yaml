# Seed 2, Sec. 7.3 / A.4.2 at paper scale (A.4.1): 10 runs x 51 iterations, n_V = 230, k_NN = 5,
# N = 1000, eps = 0.02, p_min 0.7 / 0.8, rho = 10. Estimated cost on 2 CPU cores: about 4-5 s per
# iteration (one roadmap of ~650 edges + 36 target paths), i.e. 35-45 min for the 510 iterations.
experiment: seed2_exploration
n_runs: 10
n_iterations: 51
n_vertices: 230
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
pool_size: 4000
n_start: 8
start_radius: 0.04
sensor_step: 0.03
min_separation: 0.03
leg_length: 0.4
n_directions: 16
max_data: 1536
bucket: 128
x64: true
