# Quick version of seed 2, Sec. 7.1: n_V = 50, N = 2000, 128 candidates and capacity 128 per
# edge, path capacity 384, 10 offsets.
# Same GP, spacings, k_NN, p_min and eps as the paper-scale config.
experiment: seed2_thin_obstacle
data_seed: 0
pool_seed: 0
pool_size: 4000
n_vertices: 50
k_nn: 10
p_min: 0.7
options:
  eps: 0.01
  n_samples: 2000
  max_points: 64
coarse_spacing: 0.012
fine_spacing: 0.006
crossing_candidates: 256
edge_candidates: 128
path_candidates: 512
synthetic_candidates: 1201
edge_capacity: 128
path_capacity: 384
n_offsets: 10
offset_heights: [0.3, 0.65]
shuffle_seed: 0
x64: true
