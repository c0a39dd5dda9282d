"""Reproduction of Chapter 5's simulation: FedGen in random obstacle courses (Figs. 5.3-5.5,
Tables 5.2-5.3).

Each chunk is one training seed: a FedGen run (Algorithm 10, ``rl.fedgen.run``) for every |V|
in ``team_sizes`` and for ``n_learners`` (the main run), each followed by the evaluation of its
Init theta_0, Local theta_{k_fs} and Final theta_K policies on the seed's ``test_envs`` unseen
courses:

* Table 5.2: the main run (8 learners) of seed 0; Fig. 5.4: its learners' iterates at every
  ``eval_every``-th iteration on ``curve_envs`` courses against the (T1) / (T2) bounds of the
  y each was measured with; Fig. 5.5: learner 1's three policies in three unseen courses;
* Table 5.3: the mean +- population std over (seed, learner) of the Final policies per |V|.

Learner i's initial policy and its key stream depend only on (seed, i), never on |V| (spec
§2.5), so the first |V| learners of the 8-learner run are the learners of the smaller runs
(the |V| = 1 run is learner 1 alone) and a learner's Local policy is what it would have reached
alone. Training keys (tag 0), the initial policies (tag 1) and the test courses (tag 2) come
from disjoint ``fold_in`` paths of the chunk key.

The environment preset (``preset``: "paper_code", the generator, dynamics, noise and surrogate
that reproduce Table 5.2's Init rows, or "thesis", the text's) and the Cloud's bias
(``bias_scale`` / ``bias_schedule``: the thesis's b_gamma = 0.5147 makes adoption impossible,
spec §4.9.3 fact 3) are config keys; the report names the ones that produced each number.

Modules: ``problem`` (Config, the run sizes and shared helpers), ``run`` (simulate), ``metrics``
(the numbers and checks) and ``report`` (figures, report text, summarize).
"""

from experiments import Experiment
from experiments.ch5_fedgen.problem import Config
from experiments.ch5_fedgen.report import summarize
from experiments.ch5_fedgen.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.5 Tables 5.2-5.3, Figs. 5.3-5.5: FedGen, federated ES with zero-shot bounds",
    chunks=lambda config: config.train_seeds,
)
