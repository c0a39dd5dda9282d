# Chapter 5 with the thesis's own settings, literally: its course generator, dynamics, Von Karman
# disturbance and surrogate (`thesis` preset), its 24-input 3 x 20 network, q = 0.04, r = 0.01
# (rho = 0.75), the Cloud bias b = b_gamma = 0.5147 (bias_scale 1, no schedule). The spec predicts
# that nothing federates: adoption needs y_i - y_j > 2 b = 1.03 > 1, and ||z|| (3-30) never falls
# below q = 0.04, so no learner stops. One seed, |V| in {1, 8}: about 10 min on 2 CPU cores.
experiment: ch5_fedgen
preset: thesis
n_learners: 8
team_sizes: [1, 8]
train_seeds: 1
fedgen:
  K: 220
  r: 0.01
  step_exponent: 0.75
  bias_scale: 1.0
  bias_schedule: []
  fusion_uses_prev_stop: true
q: 0.04
q_schedule: []
test_envs: 10000
curve_envs: 1000
eval_every: 10
q_sweep: []
