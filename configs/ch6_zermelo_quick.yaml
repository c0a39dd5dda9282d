# Quick boat run: 20 wind-field tasks, 5 test tasks x 10 episodes, 2 seeds, left panels every 5
# tasks, right panels 0..3 steps.
experiment: ch6_zermelo
train_seeds: 2
K: 20
n_test: 5
n_test_episodes: 10
final_steps: 3
