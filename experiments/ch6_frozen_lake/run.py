"""``simulate`` of ``ch6_frozen_lake``: the shared Fig. 6.1 run (``experiments._ch6.run``) on this
experiment's problem."""

from experiments._ch6 import run as ch6_run
from experiments.ch6_frozen_lake import problem

simulate = ch6_run.simulate_for(problem)
