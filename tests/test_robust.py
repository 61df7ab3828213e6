"""Regression tests: the failures a new user hit on an ordinary 3-state problem, and their kin.

The reference for every optimum is the causal PCE SOCP written independently in cvxpy
(:mod:`reference_socp`).
"""

from __future__ import annotations

import importlib
import tracemalloc

import numpy as np
import pytest
from helpers.problems import msd_problem
from reference_socp import reference

import stochtp as st
from stochtp.checks import verify, violation_probability
from stochtp.transcribe.conic import Certificate


def variance_growth(umax=1e-3):
    """Inputs that can hardly act and a state whose variance grows past its chance bound."""
    A = np.array([[1.02, 0.1], [0.0, 1.01]])
    B = np.array([[0.0], [0.1]])
    return st.StochasticLQ(A, B, x0=[st.Normal(0.5, 0.05), st.Normal(0.0, 0.05)],
                           w=[st.Normal(0, 0.05), st.Normal(0, 0.05)], Q=np.eye(2), R=1.0,
                           chance=[st.Chance(input=0, lower=-umax, upper=umax, prob=0.9),
                                   st.Chance(state=0, upper=1.5, prob=0.6)])


@pytest.mark.parametrize("N", [20, 30, 45])
def test_auto_solves_the_mass_spring_damper_at_the_reference_optimum(N):
    problem = msd_problem()
    sol = st.solve(problem, N)
    status, cost = reference(problem, N)
    assert status == "optimal"
    assert sol.stats["method"] in ("conic", "ipm") and len(sol.stats["attempts"]) == 1  # one convex run
    assert abs(sol.cost - cost) <= 1e-7 * abs(cost)
    assert sol.stats["check"]["chance_violation"] <= 1e-9


def test_from_the_deterministic_state_that_failed_at_N_15():
    problem = msd_problem().replace(x0=[st.Deterministic(v) for v in (0.967984, 0.019639, -0.003932)])
    for N in (15, 20):
        sol = st.solve(problem, N)
        status, cost = reference(problem, N)
        assert status == "optimal" and abs(sol.cost - cost) <= 1e-7 * abs(cost)


def test_the_pce_path_is_never_wrongly_infeasible_on_the_mass_spring_damper():
    # the IPOPT path may refuse a point, but a claim of infeasibility is settled by the convex problem
    for N in (20, 30):
        try:
            sol = st.solve(msd_problem(), N, method="pce")
        except st.InfeasibleError as exc:  # pragma: no cover - the failure this test guards against
            pytest.fail(f"N = {N}: pce raised InfeasibleError on a feasible problem: {exc}")
        except st.SolveError as exc:
            assert exc.status and any(a.method == "pce" for a in exc.attempts)
        else:
            status, cost = reference(msd_problem(), N)
            assert abs(sol.cost - cost) <= 1e-7 * abs(cost)


def test_a_truly_infeasible_problem_is_certified():
    # its time is measured with the infeasible members of benchmarks/bench_robust.py
    problem = variance_growth()
    with pytest.raises(st.InfeasibleError) as err:
        st.solve(problem, 50)
    cert = err.value.certificate
    assert isinstance(cert, Certificate) and cert.constraint in (0, 1) and 0 <= cert.step <= 50
    assert cert.gap < 0 and cert.residual < 1e-6
    assert err.value.status in ("PrimalInfeasible", "AlmostPrimalInfeasible")
    assert reference(problem, 50)[0] == "infeasible"
    # a shorter horizon, before the variance reaches the bound, is feasible, at the reference optimum
    status, cost = reference(problem, 20)
    assert status == "optimal" and abs(st.solve(problem, 20).cost - cost) <= 1e-7 * abs(cost)


def test_an_nlp_claim_of_infeasibility_becomes_a_certified_error(monkeypatch):
    solve_module = importlib.import_module("stochtp.solve")
    from stochtp.transcribe.base import RawSolution

    def claims_infeasible(problem, N, lifting, **kw):
        X = np.zeros((N + 1, problem.n, lifting.L))
        U = np.zeros((N, problem.m, lifting.L))
        return RawSolution(X=X, U=U, status="Infeasible_Problem_Detected", iterations=7, solve_s=0.0, build_s=0.0)

    monkeypatch.setitem(solve_module.METHODS, "pce", solve_module.METHODS["pce"].replace(run=claims_infeasible))
    # on a truly infeasible problem the convex solver's certificate makes the error
    with pytest.raises(st.InfeasibleError) as err:
        st.solve(variance_growth(), 50, method="pce")
    assert isinstance(err.value.certificate, Certificate)
    assert [a.outcome for a in err.value.attempts] == ["infeasible_claim", "infeasible"]
    # on a feasible one the claim is refused: a SolveError, not an InfeasibleError
    with pytest.raises(st.SolveError, match="no proof") as err:
        st.solve(msd_problem(), 20, method="pce")
    assert not isinstance(err.value, st.InfeasibleError)
    assert [a.outcome for a in err.value.attempts] == ["not_certified", "accepted"]


def test_the_apex_point_of_a_chance_constraint_is_refused():
    # the case a user met: an input on its bound with std 3.1e-7 and mean 1.35e-6 past it meets
    # mean + λ·std ≤ b to ~1e-6, but the probability it promises is about one half
    gap, std = np.array([-1.35e-6]), np.array([3.1e-7])
    assert violation_probability("cantelli", gap, std)[0] == 1.0
    assert violation_probability("gaussian", gap, std)[0] > 0.99
    # and an answer built like it does not pass the check
    problem = st.StochasticLQ(1.0, 1.0, x0=[st.Normal(0.0, 0.1)], w=[st.Normal(0, 0.1)], R=1.0,
                              chance=[st.Chance(input=0, upper=0.5, prob=0.9)])
    sol = st.solve(problem.replace(chance=()), 3)
    X, U = sol.X.copy(), sol.U.copy()
    U[1, 0, 0], U[1, 0, 1:] = 0.5 + 1.35e-6, 0.0
    U[1, 0, 1] = 3.1e-7
    X[2:] = 0.0
    for k in range(1, 3):  # consistent dynamics for the edited input
        X[k + 1] = problem.A @ X[k] + problem.B @ U[k]
        X[k + 1, :, sol.lifting.birth == k + 1] += sol.X[k + 1, :, sol.lifting.birth == k + 1]
    with pytest.raises(st.SolveError, match="probability_shortfall") as err:
        verify(problem, sol.lifting, X, U)
    assert err.value.report["probability_shortfall"] > 0.5


def test_probabilities_of_a_conic_answer_hold_by_monte_carlo():
    # non-Gaussian noise, active input and state constraints: each step's empirical satisfaction
    # frequency is at least prob minus a 4-sigma Monte Carlo margin
    A = np.array([[1.05, 0.2], [0.0, 0.9]])
    problem = st.StochasticLQ(A, np.array([[0.0], [1.0]]), x0=[st.Beta(2, 3, 0.5, 1.5), st.Uniform(-0.1, 0.1)],
                              w=[st.Gamma(2.0, 0.02, -0.04), st.Beta(2, 2, -0.1, 0.1)], Q=np.eye(2), R=0.5,
                              chance=[st.Chance(input=0, lower=-0.6, upper=0.6, prob=0.9),
                                      st.Chance(state=0, upper=1.4, prob=0.8)])
    sol = st.solve(problem, 15)
    samples = sol.sample(20_000, seed=3)
    for row, name in ((problem.chance_rows[0], "u1"), (problem.chance_rows[1], "x1")):
        y = samples[samples["variable"] == name].pivot(index="sample", columns="k", values="value")
        inside = np.ones(y.shape, dtype=bool)
        if row.lower is not None:
            inside &= y.to_numpy() >= row.lower
        if row.upper is not None:
            inside &= y.to_numpy() <= row.upper
        freq = inside.mean(axis=0)
        margin = 4 * np.sqrt(row.prob * (1 - row.prob) / y.shape[0])
        assert np.all(freq >= row.prob - margin), (name, freq.min())


def test_a_huge_horizon_is_a_problem_error_naming_n_and_the_memory():
    # the methods that build the O(N·L) coefficient arrays refuse such a horizon before allocating;
    # the closed form returns its answer in feedback form (tests/test_feedback.py)
    problem = st.examples.cstr().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    # (auto's chain checks the memory before the first method that builds them: with the moment path
    # switched off that is its first step; with it on, the feedback-form paths run first)
    no_moment = st.Settings(auto={"moment_first_above": float("inf")})
    st.solve(problem, 5)  # what a first solve imports and caches is not counted below
    for N, method in ((10 ** 5, "auto"), (10 ** 6, "conic"), (10 ** 5, "pce")):
        tracemalloc.start()
        try:
            with pytest.raises(st.ProblemError, match=rf"N = {N} needs .* GiB"):
                st.solve(problem, N, method=method, settings=no_moment)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 64 * 2 ** 20, (N, method, peak)  # refused before any array of the horizon's size
    # a long but feasible horizon is still solved
    assert st.solve(problem.replace(chance=()), 2000).success


def test_default_accuracy_of_every_method_against_the_reference():
    # a binding chance constraint and a small input matrix: IPOPT's default tolerance used to stop
    # 2e-5 (relative) above the optimum
    A = np.array([[0.95, 0.05], [0.0, 0.9]])
    problem = st.StochasticLQ(A, np.array([[0.0], [5e-3]]), x0=[st.Normal(1.0, 0.02), st.Normal(0.5, 0.02)],
                              w=[st.Normal(0, 0.01), st.Normal(0, 0.01)], Q=np.eye(2), R=1e-4,
                              chance=[st.Chance(state=0, lower=0.55, prob=0.9)])
    N = 20
    status, cost = reference(problem, N)
    assert status == "optimal"
    free = st.solve(problem.replace(chance=()), N)
    assert free.cost < cost * (1 - 1e-6)  # the constraint binds
    for method in ("auto", "conic", "pce", "moment"):
        sol = st.solve(problem, N, method=method)
        assert abs(sol.cost - cost) <= 1e-7 * abs(cost), (method, sol.cost, cost)


def test_the_reduced_nlps_restarts_are_recorded_as_attempts():
    # on the mass-spring-damper the reduced NLP fails from the Riccati gains and restarts; every IPOPT
    # run is one attempt.  How the last start fails depends on rounding in the starts (IPOPT runs for
    # thousands of iterations there): a claim of infeasibility is refuted by the convex problem, any
    # other failure is the moment path's own
    with pytest.raises(st.SolveError) as err:
        st.solve(msd_problem(), 10, method="moment")
    att = err.value.attempts
    assert [a.outcome for a in att[:2]] == ["restarted", "restarted"]
    assert att[0].message.endswith("unconstrained Riccati gains") and att[1].message.endswith("stabilising gain")
    final = [a for a in att if a.method == "moment"][-1]
    if final.status == "Infeasible_Problem_Detected":
        assert final.outcome == "not_certified"
        assert att[-1].method == "conic" and att[-1].outcome == "accepted"
    else:
        assert att[-1] is final and final.outcome == "failed" and not isinstance(err.value, st.InfeasibleError)
    assert sum(a.iterations for a in att if a.method == "moment" and a.outcome == "restarted") \
        <= next(a.iterations for a in att if a.method == "moment" and a.outcome != "restarted")


def test_one_margin_for_every_check_of_a_tightened_constraint():
    # the tightened constraint lower ≤ mean - λ·std, mean + λ·std ≤ upper, written out here
    row = msd_problem().chance_rows[1]  # P[-0.3 ≤ x1 ≤ 1.5] ≥ 0.9: λ = sqrt(0.95 / 0.05)
    lam = np.sqrt(0.95 / 0.05)
    mean, std = np.array([0.0, 1.4, -0.25]), np.array([0.01, 0.01, 0.02])
    np.testing.assert_allclose(row.margin("lower", mean, std), mean - lam * std + 0.3)
    np.testing.assert_allclose(row.margin("upper", mean, std), 1.5 - mean - lam * std)
    assert row.scale == 1.5
    with pytest.raises(st.ProblemError, match="side"):
        row.margin("middle", mean, std)
    # the stationary pair's constraint frame uses the same margin
    s = st.stationary(msd_problem(0.1, chance=("p",)))
    r = s.constraints.iloc[0]
    assert r["margin"] == pytest.approx(min(s.problem.chance_rows[0].margin(side, r["mean"], r["std"])
                                            for side in ("lower", "upper")), abs=1e-12)


def test_a_problem_is_immutable_after_validation():
    p = msd_problem()
    with pytest.raises(AttributeError, match="immutable"):
        p.R = np.zeros((1, 1))
    with pytest.raises(AttributeError, match="immutable"):
        del p.A
    assert isinstance(p.chance_rows, tuple) and isinstance(p.variance_rows, tuple)
    # a changed copy goes through validation again
    with pytest.raises(st.ProblemError, match="R: expected positive definite"):
        p.replace(R=0.0)
