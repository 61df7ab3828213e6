"""``auto`` always answers: each attempt's budget is the predicted time of what follows it, and
``Settings.time_limit`` bounds a whole call, passed down to every solver run."""

import importlib
import math
import sys
from pathlib import Path

import pytest

import stochtp as st

sys.path.insert(0, str(Path(__file__).parent))
from helpers.problems import msd_problem

solve_module = importlib.import_module("stochtp.solve")

#: the structured method without its own stopping tests: on Example 2 (where it does not converge) it
#: runs until a time limit stops it
# structured first and iterating for ever; ipm predicted slower than every other method, so not in the chain
ENDLESS = {"structured": {"max_iter": 10_000, "stall": 10_000},
           "auto": {"structured_first_above": 0.0, "structured_min_states": 1, "ipm_time": (0.0, 0.0, 1e9)}}


def _bench_scale():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_scale", Path(__file__).parents[1] / "benchmarks" / "bench_scale.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


@pytest.fixture(scope="module", autouse=True)
def compiled_kernels():
    """The structured method's compiled kernels loaded (numba's cache, once per process), so that the
    time limits below meet its iterations."""
    with pytest.raises(st.SolveError):
        st.solve(st.examples.scalar_noise(), 4, method="structured", settings=st.Settings(structured={"max_iter": 1}))


@pytest.mark.parametrize("value", [0, -1.0, "10", True, math.nan, [1.0]])
def test_the_time_limit_is_a_positive_number_or_none(value):
    with pytest.raises(ValueError, match="Settings.time_limit"):
        st.Settings(time_limit=value)


def test_the_time_limit_defaults_to_none():
    assert st.Settings().time_limit is None
    assert st.Settings(time_limit=2.5).time_limit == 2.5 and st.Settings(time_limit=math.inf).time_limit == math.inf
    assert st.Settings(time_limit=2.5).replace(time_limit=None).time_limit is None


def _stopped(problem, N, **kw):
    """The error of a solve that must fail (how long it ran is measured by benchmarks/bench_time_limit.py)."""
    with pytest.raises(st.SolveError) as err:
        st.solve(problem, N, **kw)
    return err.value


def _lists_its_attempts(error):
    assert error.status == "time_limit" and error.attempts
    assert error.attempts[-1].outcome == "time_limit"
    for a in error.attempts:
        assert str(a) in str(error)


def test_the_time_limit_stops_the_reduced_nlp_across_its_restarts():
    # the moment path fails on the mass-spring-damper after two IPOPT runs of 3000 iterations each
    # (over 10 s); the deadline stops them all
    problem = msd_problem()
    error = _stopped(problem, 10, method="moment", settings=st.Settings(time_limit=1.0))
    _lists_its_attempts(error)
    assert error.attempts[-1].status == "User_Requested_Stop" and error.attempts[-1].method == "moment"
    assert error.attempts[-1].iterations > 0  # stopped while iterating, not before
    assert sum(a.iterations for a in error.attempts) < 3000  # short of even one run's iteration cap


def test_the_time_limit_stops_the_structured_method():
    error = _stopped(st.examples.scalar_noise(), 24, method="structured",
                     settings=st.Settings(**ENDLESS, time_limit=0.3))
    _lists_its_attempts(error)
    assert error.attempts[-1].status == "TimeLimit"
    assert 0 < error.attempts[-1].iterations < ENDLESS["structured"]["max_iter"]  # stopped by the limit, not its cap


@pytest.mark.parametrize("method, status", [("conic", "MaxTime"), ("pce", "User_Requested_Stop")])
def test_the_time_limit_stops_the_conic_path_and_the_pce_nlp(method, status):
    # 1.7 s (conic, two runs) and 5.5 s (pce) to the optimum here without a limit
    problem = _bench_scale().scale_problem(6, 2, 0)
    error = _stopped(problem, 30, method=method, settings=st.Settings(time_limit=0.2))
    _lists_its_attempts(error)
    assert error.attempts[-1].status == status  # the solver's own word for a stop at its time limit


def test_auto_with_a_time_limit_lists_every_attempt():
    # the conic path takes over a second here (two runs), a structured attempt of two iterations a
    # fraction of that; the ipm left out (its arrays allowed no memory)
    problem = _bench_scale().scale_problem(6, 2, 0)
    cramped = st.Settings(structured={"max_iter": 2, "retry_line_search": False}, ipm={"max_bytes": 1.0},
                          time_limit=0.8)
    error = _stopped(problem, 30, settings=cramped)
    _lists_its_attempts(error)
    outcomes = [(a.method, a.outcome) for a in error.attempts]
    assert outcomes[0] == ("structured", "failed") and outcomes[-1] == ("conic", "time_limit")
    assert all(o == ("conic", "failed") for o in outcomes[1:-1])
    assert error.attempts[-1].budget < 0.8


def test_each_attempt_is_budgeted_by_the_methods_after_it(monkeypatch):
    problem = _bench_scale().scale_problem(6, 2, 0)
    s, m, c = (solve_module.structured_seconds(problem, 30), solve_module.moment_seconds(problem, 30),
               solve_module.conic_seconds(problem, 30))
    assert s < m < c  # the structured method first, then the reduced NLP, then the conic path's ladder
    # the ipm predicted slower than the conic path: after its ladder, as its rescue
    settings = st.Settings(auto={"moment_first_above": 0.0, "structured_first_above": 0.0,
                                 "ipm_time": (0.0, 0.0, 2 * c)})
    chain = solve_module._chain(problem, 30, "auto", settings)
    assert [step.method for step in chain] == ["structured", "moment", "conic", "conic", "conic", "ipm"]
    assert chain[0].budget == max(min(m, c), solve_module.MIN_BUDGET)
    assert chain[1].budget == max(c, solve_module.MIN_BUDGET)
    assert all(step.budget == math.inf for step in chain[2:])
    # predicted between the structured method and the reduced NLP: second, and the budget of the first
    between = (s + m) / 2
    settings = settings.replace(auto={"structured_first_above": 0.0, "ipm_time": (0.0, 0.0, between)})
    chain = solve_module._chain(problem, 30, "auto", settings)
    assert [step.method for step in chain] == ["structured", "ipm", "moment", "conic", "conic", "conic"]
    assert chain[0].budget == max(between, solve_module.MIN_BUDGET)
    assert chain[1].budget == max(m, solve_module.MIN_BUDGET)
    monkeypatch.setattr(solve_module, "MIN_BUDGET", 0.0)
    assert solve_module._chain(problem, 30, "auto", settings)[2].budget == c
    # no auto: one method, no budget
    assert [(x.method, x.budget) for x in solve_module._chain(problem, 30, "structured", settings)] == \
        [("structured", math.inf)]


def test_a_failing_attempt_runs_until_the_predicted_time_of_the_conic_path():
    # the conic path predicted at 1.5 s (conic_time, rows^1): the structured attempt, predicted far
    # cheaper and never stopping by its own tests, is stopped when the call has taken that long
    problem = st.examples.scalar_noise()
    rows = solve_module.conic_seconds(problem, 24, st.Settings(auto={"conic_time": (1.0, 1.0)}))
    settings = st.Settings(**ENDLESS).replace(auto={"conic_time": (1.5 / rows, 1.0)})
    predicted = solve_module.conic_seconds(problem, 24, settings)
    assert predicted == pytest.approx(1.5) and solve_module.structured_seconds(problem, 24, settings) < 0.01
    sol = st.solve(problem, 24, settings=settings)
    first, last = sol.stats.attempts[0], sol.stats.attempts[-1]
    assert (first.method, first.status, first.outcome) == ("structured", "TimeLimit", "budget")
    assert predicted - 0.2 < first.budget <= predicted
    assert (last.method, last.outcome) == ("conic", "accepted")
    ref = st.solve(problem, 24, method="conic")
    assert sol.cost == pytest.approx(ref.cost, rel=1e-9)


def test_auto_hands_over_at_the_budget_to_the_method_that_answers():
    # a structured attempt that never converges in front of a conic path predicted at ~0.01 s: it gets
    # MIN_BUDGET and hands over to the conic path (the whole call's time, about 2t + MIN_BUDGET with t
    # the conic path's own, is measured by benchmarks/bench_time_limit.py)
    problem = st.examples.scalar_noise()
    ref = st.solve(problem, 24, method="conic")
    sol = st.solve(problem, 24, settings=st.Settings(**ENDLESS))
    first = sol.stats.attempts[0]
    assert [(a.method, a.outcome) for a in sol.stats.attempts] == [("structured", "budget"), ("conic", "accepted")]
    assert first.status == "TimeLimit" and first.budget <= solve_module.MIN_BUDGET + 1e-12
    assert sol.cost == pytest.approx(ref.cost, rel=1e-9)


def test_a_convex_attempt_stopped_at_its_budget_hands_over_to_the_conic_path(monkeypatch):
    """The ipm first (predicted faster) but stopped at its budget: a convex method's failure is no
    answer, so the chain goes on to the conic path."""
    problem = st.examples.scalar_noise()
    monkeypatch.setattr(solve_module, "MIN_BUDGET", 0.0)
    rows = solve_module.conic_seconds(problem, 20, st.Settings(auto={"conic_time": (1.0, 1.0)}))
    settings = st.Settings(auto={"conic_time": (1e-6 / rows, 1.0), "ipm_time": (0.0, 0.0, 1e-9)})
    sol = st.solve(problem, 20, settings=settings)
    assert [(a.method, a.outcome) for a in sol.stats["attempts"]] == [("ipm", "budget"), ("conic", "accepted")]
    assert sol.stats["attempts"][0].status == "TimeLimit"
    assert abs(sol.cost - st.solve(problem, 20, method="conic").cost) <= 1e-9 * abs(sol.cost)
