# Fig. 4.3 at p = 5 as ch4_safe_grid, with exits judged by position (planner.exit_rule: position,
# choices C16): an FR box whose continuous extent leaves [0, 100]^2 is an exit even when its
# outward-rounded index box ends on the border point. Same cost as ch4_safe_grid (about 1 h on
# 2 cores).
experiment: ch4_safe_grid
planner:
  method: dslap
  exit_rule: position
r_w: 0.2
wind_seed: 0
n_region: 100
t_roll: 800
batch: 2048
p: 5
x64: true
