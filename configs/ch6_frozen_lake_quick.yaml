# Quick Fig. 6.1 (a): the paper-scale protocol with 2 seeds and 20 test maps.
experiment: ch6_frozen_lake
train_seeds: 2
K: 100
n_test: 20
