experiment: tests.experiments.toy_experiment
seed: 3
mean: -0.5
scale: 1
num_samples: 8
chunks: 3
