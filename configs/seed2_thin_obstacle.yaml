# Seed 2, Sec. 7.1 at paper scale: thin wall, n_V = 100, k_NN = 10, p_min = 0.7, N = 3000,
# eps = 0.01; equidistant coarse 0.012 / fine 0.006; 20 offset crossings.
experiment: seed2_thin_obstacle
data_seed: 0
pool_seed: 0
pool_size: 4000
n_vertices: 100
k_nn: 10
p_min: 0.7
options:
  eps: 0.01
  n_samples: 3000
  max_points: 64
coarse_spacing: 0.012
fine_spacing: 0.006
crossing_candidates: 256
edge_candidates: 256
path_candidates: 512
synthetic_candidates: 1201
edge_capacity: 256
path_capacity: 512
n_offsets: 20
offset_heights: [0.3, 0.65]
shuffle_seed: 0
x64: true
