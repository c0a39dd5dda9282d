experiment: tests.experiments.tuple_experiment
chunks: 3
