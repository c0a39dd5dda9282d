"""Config and constants of ``ch4_timing`` (Tables 4.1-4.2), shared by
:mod:`experiments.ch4_timing.run` and :mod:`experiments.ch4_timing.report`.
"""

from __future__ import annotations

import dataclasses

from experiments.framework.config import check_at_least

PHASES = ("SL", "Discrete+OCA", "ICA", "AL")


@dataclasses.dataclass(frozen=True)
class Config:
    """Attributes:
    team_sizes: teams for Table 4.2 (the largest one gives Table 4.1).
    iterations: iterations per team (stops earlier when every robot is done).
    r_w: mean wind ratio; field_seed: which field.
    x64: float64.
    """

    team_sizes: tuple[int, ...] = (1, 2, 4, 6, 8)
    iterations: int = 40
    r_w: float = 0.2
    field_seed: int = 0
    x64: bool = True

    def __post_init__(self):
        if not self.team_sizes or any(not 1 <= n <= 8 for n in self.team_sizes):
            raise ValueError(f"team_sizes: expected sizes in 1..8, got {self.team_sizes}")
        check_at_least(self, ("iterations",), 3)
        if not self.r_w > 0:
            raise ValueError(f"r_w: expected > 0, got {self.r_w}")
