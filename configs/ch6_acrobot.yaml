# Fig. 6.1 (b) at paper scale: 100 training tasks, 50 test tasks, 5 seeds, 4 methods; left
# panels every 5 tasks after 1 adaptation step, right panels after 100 tasks for 0..20 steps.
experiment: ch6_acrobot
train_seeds: 5
K: 100
n_test: 50
