"""Tables 4.1-4.2, reduced: the phase times are recorded for every active robot and the
metrics are their means."""

import json

import numpy as np
import pytest

from experiments.framework import runner


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch4_timing")
    small = {"team_sizes": (1, 2), "iterations": 3}
    return runner.run_experiment("ch4_timing", quick=True, overrides=small, out=out, progress=False)


def test_phase_table_and_totals(run):
    met = json.loads((run.out / "metrics.json").read_text())
    with np.load(run.out / "arrays.npz") as f:
        times = f["times"]  # (sizes, iterations, 8, phases)
    assert times.shape == (2, 3, 8, 4)
    assert np.isfinite(times[0, :, 0]).all() and np.isnan(times[0, :, 1:]).all()
    assert np.all(times[np.isfinite(times)] > 0)
    for i in (1, 2):
        row = met["phase_seconds"][str(i)]
        assert row["ICA"][0] == pytest.approx(times[1, 2, i - 1, 2])  # one p = 5 iteration
        assert row["total"][0] == pytest.approx(times[1, 2, i - 1].sum())
    assert set(met["phase_share"]) == {"SL", "Discrete+OCA", "ICA", "AL"}
    assert sum(met["phase_share"].values()) == pytest.approx(1.0)
    assert met["total_seconds_by_n"]["2"][0] == pytest.approx(np.nanmean(times[1, 2:].sum(-1)))
