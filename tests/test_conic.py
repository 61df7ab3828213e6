"""The conic path against an independent reference on 200 random problems of the kinds users write.

Every problem is solved by ``method="auto"`` (the conic path where chance constraints are present)
and by an independent cvxpy formulation of the same causal PCE SOCP (:mod:`reference_socp`):
equal optima to 1e-6 (relative), and infeasibility exactly where the reference finds it, always
as an :class:`~stochtp.InfeasibleError` backed by a certificate or by the data.  The NLP paths are
compared on a subset: they may refuse a point (``SolveError``) but never return a wrong optimum
and never call a feasible problem infeasible.
"""

from __future__ import annotations

import pytest
from helpers.problems import KINDS, random_problem
from reference_socp import reference

import stochtp as st
from stochtp.transcribe.conic import Certificate

SEEDS = range(200)
BLOCKS = 10


def _outcome(problem, N, method="auto"):
    try:
        sol = st.solve(problem, N, method=method)
    except st.InfeasibleError as exc:
        return "infeasible", exc
    except st.SolveError as exc:
        return "failed", exc
    return "solved", sol


@pytest.fixture(scope="module")
def tally():
    return {"kinds": {}, "infeasible": 0, "solved": 0, "nlp": {"right": 0, "refused": 0}}


@pytest.mark.parametrize("block", range(BLOCKS))
def test_auto_equals_the_independent_reference_on_random_problems(block, tally):
    for seed in SEEDS[block::BLOCKS]:
        problem, N, kind = random_problem(seed)
        status, ref_cost = reference(problem, N)
        outcome, result = _outcome(problem, N)
        tally["kinds"][kind] = tally["kinds"].get(kind, 0) + 1
        if status == "infeasible":
            assert outcome == "infeasible", f"seed {seed}: the reference is infeasible, auto gave {result!r}"
            cert = getattr(result, "certificate", None)
            # a proof: a verified Farkas certificate, or the data alone (checked before any solve)
            assert isinstance(cert, Certificate) or result.status.startswith("infeasible_"), seed
            if cert is not None:
                assert cert.gap < 0 and cert.residual < 1e-6 and 0 < cert.weight <= 1
                assert problem.chance_rows[cert.constraint].label == cert.label
            tally["infeasible"] += 1
            continue
        if status == "optimal_inaccurate":  # cvxpy's Clarabel stalled: the IPOPT path is the second reference
            got, res = _outcome(problem, N, "pce")
            tally["second_reference"] = tally.get("second_reference", 0) + 1
            if got != "solved":  # no reference: auto's answer must still be a checked feasible point
                assert outcome == "solved", f"seed {seed}: {result}"
                tally["undecided"] = tally.get("undecided", 0) + 1
                continue
            status, ref_cost = "optimal", res.cost
        assert status == "optimal", f"seed {seed}: reference status {status}"
        assert outcome == "solved", f"seed {seed} ({kind}): auto raised {type(result).__name__}: {result}"
        assert abs(result.cost - ref_cost) <= 1e-6 * max(1.0, abs(ref_cost)), (seed, result.cost, ref_cost)
        assert result.stats["check"]["probability_shortfall"] <= 5e-7
        tally["solved"] += 1
        if seed % 5 == 0:  # the NLP paths against the same reference
            for method in ("pce", "moment"):
                got, res = _outcome(problem, N, method)
                assert got != "infeasible", f"seed {seed}: {method} called a feasible problem infeasible"
                if got == "solved":
                    assert abs(res.cost - ref_cost) <= 1e-6 * max(1.0, abs(ref_cost)), (seed, method)
                    tally["nlp"]["right"] += 1
                else:
                    assert res.status, (seed, method)
                    tally["nlp"]["refused"] += 1


def test_the_random_family_covers_every_kind(tally):
    if sum(tally["kinds"].values()) < len(SEEDS):
        pytest.skip("runs after the random-problem blocks")
    assert set(tally["kinds"]) == set(KINDS)
    assert tally["infeasible"] >= 20 and tally["solved"] >= 100
    assert tally.get("second_reference", 0) <= 10 and tally.get("undecided", 0) <= 3
    # the NLPs answer most of their share (the failures are refused points, never wrong ones)
    assert tally["nlp"]["right"] >= 0.7 * (tally["nlp"]["right"] + tally["nlp"]["refused"])


def test_random_family_has_active_and_inactive_constraints():
    active = inactive = 0
    for seed in range(0, 40):
        problem, N, kind = random_problem(seed)
        if kind not in ("tight", "loose"):
            continue
        free = st.solve(problem.replace(chance=()), N)
        try:
            sol = st.solve(problem, N)
        except st.InfeasibleError:
            continue
        if sol.cost > free.cost * (1 + 1e-9) + 1e-12:
            active += 1
        else:
            inactive += 1
    assert active >= 5 and inactive >= 5
