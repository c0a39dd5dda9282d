# Sec. 3.5 at paper scale: 10 signals x 10 noise draws = 100 simulations, |Z*| = 1600, |Z_agg| = 400.
experiment: ch3_lidgpr
n_signals: 10
n_reps: 10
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
timing_points: [100, 250, 500, 1000]
timing_full_points: [25, 50, 100, 200]
timing_reps: 20
