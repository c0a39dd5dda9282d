# Quick Tables 5.2-5.3: 8 learners for K = 60 iterations (paper: 220), |V| in {1, 2, 4, 8},
# one seed, 5000 test courses (paper: 10^4), Fig. 5.4 every 5 iterations on 1000 courses. The stop
# threshold is q = 6.0 (paper scale: the code's 4.219) so that, in a quarter of the iterations,
# learners stop and the Cloud's policy gets adopted (about 3.5 min on 2 CPU cores).
experiment: ch5_fedgen
preset: paper_code
n_learners: 8
team_sizes: [1, 2, 4, 8]
train_seeds: 1
K: 60
q: 6.0
test_envs: 5000
curve_envs: 1000
eval_every: 5
