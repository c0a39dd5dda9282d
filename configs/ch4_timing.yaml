# Ch. 4 Tables 4.1-4.2: phase times of dSLAP's computation module for teams of 1-8 robots,
# 40 iterations each (a few minutes on 2 cores).
experiment: ch4_timing
team_sizes: [1, 2, 4, 6, 8]
iterations: 40
r_w: 0.2
field_seed: 0
x64: true
