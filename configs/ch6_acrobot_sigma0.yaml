# Our sensitivity study (not in the thesis): masked FTLPP on Acrobot with zeta's initial
# exploration scale sigma0 (pre-tanh std, theta_max = 3) at 1e-3 (the Acrobot default), 1e-2 and
# 1e-1, to see whether FTLPP's flat reward against tasks is forced by sigma0 = 1e-3 (the stored
# theta-hat then differ by ~1e-3 per coordinate and the critic cannot tell them apart).
# 40 tasks, 10 test tasks, 3 seeds, masked FTLPP only: about 3 x 1.5 min on 2 CPU cores.
experiment: ch6_acrobot
train_seeds: 3
K: 40
n_test: 10
final_steps: 10
methods: [masked_ftlpp]
sweep:
  ftlpp_sigma0: [0.001, 0.01, 0.1]
