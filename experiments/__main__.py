"""``python -m experiments``: the command line of :mod:`experiments.framework.cli`."""

import sys

from experiments.framework.cli import main

sys.exit(main())
