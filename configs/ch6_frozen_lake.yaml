# Fig. 6.1 (a) at paper scale: 100 training maps, 50 test maps, 5 seeds, 4 methods; left panels
# every 5 tasks after 1 adaptation step, right panels after 100 tasks for 0..10 steps
# (about 5 min on 2 CPU cores).
experiment: ch6_frozen_lake
train_seeds: 5
K: 100
n_test: 50
