# Quick version of Sec. 3.5: 3 signals x 4 noise draws = 12 simulations, full grids, T = 50.
experiment: ch3_lidgpr
n_signals: 3
n_reps: 4
T: 50
grid_per_side: 40
agg_stride: 2
snr: 2.0
noise_max: 0.25
variance: 3.0
variance_rule: fixed
lengthscale: 0.5
lidgpr:
  fodac_delay: 0
timing_points: [100, 500, 1000]
timing_full_points: [10, 25, 50, 100]
timing_reps: 5
