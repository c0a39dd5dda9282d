# Fig. 4.3 of the dissertation at paper scale: X_safe,1 at p = 5 (33 x 33 x 64 cells) vs the safe
# region of a 100 x 100 lattice per heading, T_roll = 800 s, 44,356 rollouts (~8.7e7 RK4 steps).
# Cost: one heading (chunk) measured 14.6 min on 2 shared cores (2.2e7 steps, 40 us per rollout
# step, plan 16 s), so about 1 h for the four headings on 2 cores (less on an idle machine).
experiment: ch4_safe_grid
planner:
  method: dslap
r_w: 0.2
wind_seed: 0
n_region: 100
t_roll: 800
batch: 2048
p: 5
x64: true
