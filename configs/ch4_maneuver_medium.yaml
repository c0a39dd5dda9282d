# Figs. 4.4-4.5 at a size that decides the ordering: every r_w of Sec. 4.5.2 (0.1-1.0), 2 fields
# each, 5 configurations, teams of 1, 2 and 4 (300 scenarios, 700 robots per method), the thesis's
# horizon (k_max = 200, 1608 s). The four methods run the same scenarios, so the ordering is
# decided by paired sign tests and each rate gets a scenario-clustered 95 % CI stratified by r_w
# (target half-width <= 0.05; measured 0.026-0.030). Cost: 1,200 scenario-runs, 56 min on 2 CPU
# cores (README); one chunk per (method, r_w), checkpointed, so --resume continues an
# interrupted run.
experiment: ch4_maneuver
methods: [dslap, robust, vanilla, known]
r_w: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
n_fields: 2
n_configs: 5
team_sizes: [1, 2, 4]
planner:
  k_max: 200
  eps: 2.0
  gamma: 1.0
batch: 8
x64: true
