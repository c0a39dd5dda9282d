# Quick Tables 5.2-5.3: 8 learners for K = 60 iterations (paper: 220), |V| in {1, 2, 4, 8},
# one seed, 5000 test courses (paper: 10^4), Fig. 5.4 every 5 iterations on 1000 courses. The stop
# threshold is the paper-scale one: the code's q = 2 sqrt(n_theta) q_c for its 441-parameter
# network (4.32). The q sweep keeps its two ends (paper scale: 5 values in 4.2-7.6).
experiment: ch5_fedgen
preset: paper_code
n_learners: 8
team_sizes: [1, 2, 4, 8]
train_seeds: 1
fedgen:
  K: 60
test_envs: 5000
curve_envs: 1000
eval_every: 5
q_sweep: [4.2, 7.6]
