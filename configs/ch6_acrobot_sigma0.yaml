# Our sensitivity study (not in the thesis): masked FTLPP on Acrobot with zeta's initial
# exploration scale sigma0 (pre-tanh std, theta_max = 3) at 1e-3 (the Acrobot default, the main
# run), 1e-2 and 1e-1 (sigma0_sweep), to see whether FTLPP's flat reward against tasks is forced
# by sigma0 = 1e-3 (the stored theta-hat then differ by ~1e-3 per coordinate and the critic
# cannot tell them apart). Metrics key sigma0_sweep. 40 tasks, 10 test tasks, 3 seeds, masked
# FTLPP only: about 7 min on 2 shared CPU cores.
experiment: ch6_acrobot
train_seeds: 3
K: 40
n_test: 10
final_steps: 10
methods: [masked_ftlpp]
sigma0_sweep: [0.01, 0.1]
