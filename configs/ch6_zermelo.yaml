# Masked FTLPP vs Meta SRL on the Zermelo boat (beyond the thesis): 100 wind-field tasks, 50 test
# tasks, 5 seeds, the Fig. 6.1 panels.
experiment: ch6_zermelo
train_seeds: 5
K: 100
n_test: 50
