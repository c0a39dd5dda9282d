# Quick version of Fig. 4.3 (ch. 4): the frozen plan X_safe,1 at p = 4 (17 x 17 x 32 cells; the
# paper's p = 5 grid alone needs ~8e6 RK4 rollout steps), a 12 x 12 region lattice per heading,
# the paper-scale horizon. 1732 rollouts, 4.8e6 RK4 steps: measured 2 min 13 s - 2 min 40 s on 2
# shared cores (load 3-4).
experiment: ch4_safe_grid
planner:
  method: dslap
r_w: 0.2
wind_seed: 0
n_region: 12
t_roll: 800
batch: 256
p: 4
x64: true
