experiment: tests.experiments.toy_experiment
mean: 1.0
scale: 2.0
num_samples: 32
chunks: 3
