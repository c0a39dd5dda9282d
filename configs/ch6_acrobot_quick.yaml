# Quick Fig. 6.1 (b): 40 training tasks, 10 test tasks, 2 seeds, right panels 0..10 steps.
experiment: ch6_acrobot
train_seeds: 2
K: 40
n_test: 10
final_steps: 10
