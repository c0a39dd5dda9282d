# Quick version of Figs. 4.4-4.5: r_w 0.2 and 0.6, 2 fields each, 2 configurations, teams of
# 1, 2 and 4 robots (24 scenarios per method), horizon 61 iterations (488 s).
experiment: ch4_maneuver
methods: [dslap, robust, vanilla, known]
r_w: [0.2, 0.6]
n_fields: 2
n_configs: 2
team_sizes: [1, 2, 4]
planner:
  k_max: 60
  eps: 2.0
  gamma: 1.0
batch: 4
x64: true
