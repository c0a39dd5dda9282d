# Tables 5.2-5.3 and Figs. 5.3-5.5 at paper scale: 8 learners, K = 220, 30 antithetic pairs,
# 10 courses per iteration, 10^4 unseen test courses, |V| in {1, 2, 4, 6, 8} x 3 seeds. The
# `paper_code` preset (generator, dynamics, noise and surrogate behind Table 5.2) with the
# code's Cloud bias (b_gamma / 7.5, b_gamma / 100 from iteration 101), its 441-parameter network
# and its stop threshold q = 2 sqrt(n_theta) q_c = 4.32 (halved from iteration 101); the q sweep
# runs the 8 learners of seed 0 for 60 iterations at each q.
experiment: ch5_fedgen
preset: paper_code
n_learners: 8
team_sizes: [1, 2, 4, 6, 8]
train_seeds: 3
fedgen:
  K: 220
test_envs: 10000
curve_envs: 1000
eval_every: 10
q_sweep: [4.2, 5.05, 5.9, 6.75, 7.6]
q_sweep_K: 60
