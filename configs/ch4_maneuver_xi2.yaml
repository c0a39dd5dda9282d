# Sensitivity of the quick study to the iteration length: xi = 2 s (eps = 2 s, one Execute step
# per iteration) and k_max x 4 (the same 488 s horizon), so that the higher-priority robots move
# xi m <= h / 2 per iteration at r_w <= 0.4 (Lemma 4.4.16's recursive feasibility). Compare its
# contact rates per method with the xi = 8 s quick run. Cost: about 4x the quick run's iterations.
experiment: ch4_maneuver
methods: [dslap, robust, vanilla, known]
r_w: [0.2, 0.6]
n_fields: 2
n_configs: 2
team_sizes: [1, 2, 4]
planner:
  xi: 2.0
  k_max: 243
  eps: 2.0
  gamma: 1.0
batch: 4
x64: true
