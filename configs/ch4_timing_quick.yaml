# Quick version of Tables 4.1-4.2: teams of 1, 4 and 8 robots, 8 iterations each.
experiment: ch4_timing
team_sizes: [1, 4, 8]
iterations: 8
r_w: 0.2
field_seed: 0
x64: true
