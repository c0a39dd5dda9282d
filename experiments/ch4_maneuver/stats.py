"""The statistics behind ``ch4_maneuver``'s claims: cluster-robust confidence intervals of a
safe-arrival rate and paired tests of two methods over shared scenarios.

A scenario (r_w, team size, configuration, field) is the unit: its robots share a field and
interact, so they are not independent draws, and every method runs the same scenarios, so two
methods are compared scenario by scenario.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

LEVEL = 0.05


def cluster_ci(arrivals, robots, level: float = LEVEL, strata=None) -> dict:
    """The pooled rate ``sum(arrivals) / sum(robots)`` with a cluster-robust normal CI.

    Args:
      arrivals: (S,) safe arrivals per scenario.
      robots: (S,) robots per scenario.
      level: 1 - confidence.
      strata: optional (S,) labels of the design's fixed strata (the study's r_w grid: the
        scenarios are drawn within each r_w, not across them). The variance is then the sum of
        the within-stratum ones, each about that stratum's own rate (a stratified design's
        variance: the differences between the strata are fixed by the design, not sampled).

    Returns:
      ``{rate, ci: [lo, hi], half_width, scenarios, robots}`` (with ``strata``, also
      ``strata`` (their number) and ``unstratified_half_width``); the variance is the ratio
      estimator's over scenarios, ``sum_h n_h / (n_h - 1) sum_{s in h} (a_s - r_h m_s)^2 /
      (sum_s m_s)^2`` (one stratum: ``r_h`` the pooled rate).
    """
    a, m = np.asarray(arrivals, float), np.asarray(robots, float)
    n_s, total = a.size, float(m.sum())
    rate = float(a.sum() / total) if total else float("nan")
    if n_s < 2 or not total:
        return {"rate": rate, "ci": None, "half_width": None, "scenarios": n_s, "robots": total}
    z = stats.norm.ppf(1 - level / 2)

    def half_width(labels):
        var = 0.0
        for h in np.unique(labels):
            a_h, m_h = a[labels == h], m[labels == h]
            if a_h.size < 2:
                raise ValueError(f"strata: stratum {h!r} has fewer than 2 scenarios")
            r_h = a_h.sum() / m_h.sum()
            var += a_h.size / (a_h.size - 1) * np.sum((a_h - r_h * m_h) ** 2)
        return float(z * np.sqrt(var) / total)

    half = half_width(np.zeros(n_s, int))
    out = {"scenarios": n_s, "robots": int(total)}
    if strata is not None:
        strata = np.asarray(strata)
        if strata.shape != a.shape:
            raise ValueError(f"strata: expected shape {a.shape}, got {strata.shape}")
        out.update(strata=int(np.unique(strata).size), unstratified_half_width=half)
        half = half_width(strata)
    return {
        "rate": rate,
        "ci": [max(0.0, rate - half), min(1.0, rate + half)],
        "half_width": half,
        **out,
    }


def paired_sign_test(arrivals_a, arrivals_b, robots) -> dict:
    """Method a against method b on the same scenarios: the exact sign test on the scenarios
    where their safe-arrival counts differ.

    Returns:
      ``{diff, p_greater, p_less, discordant}``: ``diff`` = rate_a - rate_b (pooled over
      robots); ``p_greater`` the one-sided p-value for "a arrives safely more often"
      (P(Binom(d, 1/2) >= #{a > b}) over the d discordant scenarios), ``p_less`` the reverse.
    """
    a, b = np.asarray(arrivals_a, int), np.asarray(arrivals_b, int)
    m = np.asarray(robots, float)
    wins, losses = int(np.sum(a > b)), int(np.sum(a < b))
    d = wins + losses
    diff = float((a.sum() - b.sum()) / m.sum()) if m.sum() else float("nan")
    if d == 0:
        return {"diff": diff, "p_greater": 1.0, "p_less": 1.0, "discordant": 0}
    return {
        "diff": diff,
        "p_greater": float(stats.binom.sf(wins - 1, d, 0.5)),
        "p_less": float(stats.binom.sf(losses - 1, d, 0.5)),
        "discordant": d,
    }


def ordering_tests(arrivals: dict, robots, order: list, ties=(("known", "dslap"),)) -> dict:
    """Fig. 4.5a's ordering (e.g. Known >= dSLAP > Robust > Vanilla) from paired sign tests of
    adjacent methods at level ``LEVEL``.

    Args:
      arrivals: {method: (S,) safe arrivals per scenario, the same scenarios for all}.
      robots: (S,) robots per scenario.
      order: the claimed order, best first.
      ties: adjacent pairs claimed only as ">=" (no strict difference required).

    Returns:
      ``{verdict, pairs: {"a>b": {diff, p_value, p_reversed, discordant}}, order_checked}``:
      "fails" when some adjacent pair is significantly reversed (at ``LEVEL`` / the number of
      pairs: any one of them would do), "holds" when every strict pair is significant in the
      claimed direction at ``LEVEL``, else "not shown".
    """
    pairs = {}
    for a, b in zip(order, order[1:]):
        t = paired_sign_test(arrivals[a], arrivals[b], robots)
        pairs[f"{a}>{b}"] = {
            "diff": t["diff"],
            "p_value": t["p_greater"],
            "p_reversed": t["p_less"],
            "discordant": t["discordant"],
        }
    strict = [f"{a}>{b}" for a, b in zip(order, order[1:]) if (a, b) not in ties]
    # "holds" needs every strict pair (an intersection-union test: no correction); "fails"
    # needs any one reversed pair, so its level is Bonferroni-corrected over the pairs
    if any(p["p_reversed"] < LEVEL / max(len(pairs), 1) for p in pairs.values()):
        verdict = "fails"
    elif all(pairs[k]["p_value"] < LEVEL for k in strict):
        verdict = "holds"
    else:
        verdict = "not shown"
    return {"verdict": verdict, "pairs": pairs, "order_checked": list(order), "level": LEVEL}
