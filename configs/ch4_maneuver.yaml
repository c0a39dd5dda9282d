# Ch. 4 Figs. 4.4-4.5 at paper scale: 10 r_w x 60 fields x 5 team sizes x 10 configurations
# = 30,000 scenarios per method, 4 methods. Cost: see README (hours on 2 CPU cores; one chunk
# per (method, r_w), checkpointed, so --resume continues an interrupted run).
experiment: ch4_maneuver
methods: [dslap, robust, vanilla, known]
r_w: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
n_fields: 60
n_configs: 10
team_sizes: [1, 2, 4, 6, 8]
planner:
  k_max: 200
  eps: 2.0
  gamma: 1.0
batch: 8
x64: true
