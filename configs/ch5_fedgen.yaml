# Tables 5.2-5.3 and Figs. 5.3-5.5 at paper scale: 8 learners, K = 220, 30 antithetic pairs,
# 10 courses per iteration, 10^4 unseen test courses, |V| in {1, 2, 4, 6, 8} x 3 seeds. The
# `paper_code` preset (generator, dynamics, noise and surrogate behind Table 5.2) with the
# code's Cloud bias (b_gamma / 7.5, b_gamma / 100 from iteration 101) and stop threshold.
experiment: ch5_fedgen
preset: paper_code
n_learners: 8
team_sizes: [1, 2, 4, 6, 8]
train_seeds: 3
K: 220
test_envs: 10000
curve_envs: 1000
eval_every: 10
