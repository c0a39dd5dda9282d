experiment: tests.experiments.host_experiment
chunks: 3
size: 4
