"""A solution method is one :class:`~stochtp.methods.Method` in :data:`~stochtp.methods.METHODS`: registering
a toy one is all :func:`stochtp.solve` needs to run it, classify its outcome, check its answer and record
its attempt (``docs/architecture.md``, "Adding a method")."""

from __future__ import annotations

import dataclasses
import math

import pytest

import stochtp as st
from stochtp import methods
from stochtp.records import OUTCOMES
from stochtp.settings import METHOD_NAMES, Settings
from stochtp.transcribe.riccati import solve_riccati


def toy_run(problem, N, lifting, *, x0_mean, settings, deadline=math.inf):
    """The closed form of a problem without chance constraints, under a status of its own."""
    raw = solve_riccati(problem, N, lifting, x0_mean=x0_mean, coefficients=False)
    raw.status = "Toy_Solved"
    return raw


def toy_classify(method, raw, problem, N):
    if raw.status != "Toy_Solved":
        raise st.SolveError(f"{method.name} solve of horizon N = {N} failed: {raw.status}", status=raw.status,
                            iterations=raw.iterations, horizon=N)


TOY = methods.Method("toy", toy_run, solver=None, feedback=True, classify=toy_classify)


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(methods.METHODS, "toy", TOY)
    return TOY


def test_a_registered_method_is_run_checked_and_recorded(toy):
    p = st.examples.scalar_noise().replace(chance=())
    sol = st.solve(p, 12, method="toy")
    ref = st.solve(p, 12, method="riccati")
    assert sol.stats["method"] == "toy" and sol.status == "Toy_Solved"
    assert sol.cost == pytest.approx(ref.cost, rel=1e-12)
    assert sol.stats["check"]["dynamics_residual"] < 1e-9  # the a-posteriori check ran on its answer
    (attempt,) = sol.stats["attempts"]
    assert (attempt.method, attempt.outcome) == ("toy", "accepted")


def test_its_classify_step_decides_the_outcome(monkeypatch):
    def stalled(*args, **kwargs):
        raw = toy_run(*args, **kwargs)
        raw.status = "Toy_Stalled"
        return raw

    methods.register(TOY.replace(run=stalled))
    try:
        with pytest.raises(st.SolveError, match="Toy_Stalled") as err:
            st.solve(st.examples.scalar_noise().replace(chance=()), 8, method="toy")
    finally:
        del methods.METHODS["toy"]
    assert err.value.status == "Toy_Stalled"
    assert [(a.method, a.outcome) for a in err.value.attempts] == [("toy", "failed")]
    with pytest.raises(st.ProblemError, match="method: expected 'auto' or one of"):
        st.solve(st.examples.scalar_noise(), 8, method="toy")  # unregistered again


def test_register_takes_only_a_method():
    with pytest.raises(st.ProblemError, match="expected a stochtp.methods.Method"):
        methods.register(toy_run)


def test_the_method_table_is_the_one_list_of_names():
    assert sorted(methods.METHODS) == sorted(METHOD_NAMES)  # the names spec files are validated against
    fields = {f.name for f in dataclasses.fields(Settings)}
    for m in methods.METHODS.values():
        assert m.solver is None or m.solver in fields, m
    assert {m.name for m in methods.METHODS.values() if m.convex} == {"conic", "ipm"}
    assert {m.name for m in methods.METHODS.values() if m.feedback} == {"riccati", "moment", "structured"}


def test_an_attempt_speaks_the_outcome_vocabulary():
    assert {"accepted", "failed", "infeasible", "budget", "time_limit"} <= set(OUTCOMES)
    with pytest.raises(st.ProblemError, match="outcome 'great' is not one of"):
        st.Attempt("conic", "Solved", 3, 0.1, "great")
