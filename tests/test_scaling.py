"""Badly scaled problems converge to the right answer, checked against closed forms.

The cases: the paper's Example 1 with its state, its input or its cost scaled by 1e-4 … 1e4
(the middle of the horizon must be the DARE/Lyapunov pair scaled accordingly: Var x → s²/3,
Var x(N) = 4 s²/9), and the CSTR of Examples 2/3 with γ up to 1e6, B = 0.005, states in
mol/m³ (×1e3) — against the backward Riccati recursion, and with chance constraints against
the same problem in its original units.  Without the scaling some of these stop at a wrong
point that IPOPT calls optimal; the a-posteriori check or the reference catches that.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import affine_riccati

import stochtp as st
from stochtp.scaling import problem_scaling

N1 = 40  # Example 1: the middle k = 20 is within 1e-7 of the stationary pair


def example1(x=1.0, u=1.0, cost=1.0):
    """Example 1 in units ``x' = x·x``, ``u' = u·u`` and cost ``J' = cost·J`` (same problem)."""
    return st.StochasticLQ(2.0, x / u, x0=[st.Uniform(0.6 * x, 1.4 * x)], w=[st.Normal(0.0, 0.5 * x)],
                           R=cost / u ** 2, chance=[st.Chance(state=0, lower=-2 * x, upper=2 * x, prob=0.8)],
                           state_names=["x"], input_names=["u"])


EXAMPLE1_CASES = [(f"state ×{s:g}", dict(x=s)) for s in (1e-4, 1e-3, 1e3, 1e4)] + \
                 [(f"input ×{s:g}", dict(u=s)) for s in (1e-4, 1e4)] + \
                 [(f"cost ×{s:g}", dict(cost=s)) for s in (1e-4, 1e4)] + \
                 [(f"state ×{s:g}, cost ×{s ** -2:g}", dict(x=s, cost=s ** -2)) for s in (1e-3, 1e4)]


def data_range(p: st.StochasticLQ) -> tuple[float, float]:
    vals = np.abs(np.concatenate([a.ravel() for a in (p.A, p.B, p.E, p.Q, p.R, p.q, p.r)] +
                                 [p.x0.mean, np.sqrt(np.diag(p.x0.covariance))] +
                                 [np.array([b for _, b in row.sides]) for row in p.chance_rows] +
                                 [np.array([w for _, _, w in p.variance_rows])]))
    vals = vals[vals > 0]
    return float(vals.min()), float(vals.max())


@pytest.mark.parametrize("label,kw", EXAMPLE1_CASES, ids=[c[0] for c in EXAMPLE1_CASES])
def test_badly_scaled_example1_meets_the_dare_turnpike(label, kw, reliability_record):
    s = kw.get("x", 1.0)
    p = example1(**kw)
    sol = st.solve(p, N1, method="pce")
    # independent: the DARE gain of x+ = 2x + u is 1.5, the closed loop 0.5 x + w gives Var x = 0.25/0.75
    ref_var, ref_end = 1 / 3, 4 / 9
    var_mid = sol.state_variance[N1 // 2, 0] / s ** 2
    var_end = sol.state_variance[N1, 0] / s ** 2
    err = max(abs(var_mid - ref_var) / ref_var, abs(var_end - ref_end) / ref_end,
              abs(sol.state_mean[N1 // 2, 0]) / s)
    assert err < 1e-6, (var_mid, var_end)
    # and the cost is the unscaled problem's times the cost factor
    base = st.solve(example1(), N1, method="pce")
    cost_err = abs(sol.cost / kw.get("cost", 1.0) - base.cost) / base.cost
    assert cost_err < 1e-7
    lo, hi = data_range(p)
    reliability_record.setdefault("scaling_cases", []).append({
        "case": f"Example 1, {label}", "N": N1, "data": f"{lo:.0e} … {hi:.0e}", "status": sol.status,
        "iterations": sol.stats["iterations"],
        "reference": f"cost of Example 1 in its units; DARE Var x(N/2) = 1/3 and Var x(N) = 4/9 within {err:.0e}",
        "error": cost_err, "factors": problem_scaling(p).as_dict()})


def cstr(gamma=1e4, units=1.0, chance=()):
    """Examples 2/3 with the concentrations in units ×``units`` (1e3: mol/m³ instead of kmol/m³)."""
    base = st.examples.cstr_variance(gamma)
    s = units
    return st.StochasticLQ(base.A, base.B * s, E=np.eye(2) * s, x0=[st.Normal(0.5 * s, 0.05 * s),
                                                                 st.Normal(0.8 * s, 0.08 * s)],
                           w=[st.Uniform(-0.1, 0.1), st.Uniform(-0.1, 0.1)], R=base.R, q=base.q / s, r=base.r,
                           variance=[st.Variance(state="xA", weight=gamma / s ** 2)] if gamma else [],
                           chance=list(chance), state_names=["xA", "xB"], input_names=["u"])


CSTR_CASES = [("γ = 1e4", dict(gamma=1e4)), ("γ = 1e6", dict(gamma=1e6)),
              ("γ = 1e4, states ×1e3", dict(gamma=1e4, units=1e3)),
              ("γ = 1e4, states ×1e-3", dict(gamma=1e4, units=1e-3))]


@pytest.mark.parametrize("label,kw", CSTR_CASES, ids=[c[0] for c in CSTR_CASES])
def test_badly_scaled_cstr_matches_the_riccati_recursion(label, kw, reliability_record):
    N = 60
    p = cstr(**kw)
    sol = st.solve(p, N, method="pce")
    s = kw.get("units", 1.0)
    Wcov = np.eye(2) * 0.2 ** 2 / 12  # U[-0.1, 0.1]
    cost, xm, um, xv, uv = affine_riccati(p.A, p.B, p.E, p.Q, p.R, p.S, p.q, p.r, p.Qf, p.qf, N,
                                          np.array([0.5, 0.8]) * s, np.diag([0.05, 0.08]) ** 2 * s ** 2,
                                          np.zeros(2), Wcov, fluct=p.fluctuation_weights)
    err = max(abs(sol.cost - cost) / abs(cost), np.abs(sol.state_mean - xm).max() / np.abs(xm).max(),
              np.abs(sol.state_variance - xv).max() / np.abs(xv).max(),
              np.abs(sol.input_variance - uv).max() / np.abs(uv).max())
    assert err < 1e-7
    lo, hi = data_range(p)
    reliability_record.setdefault("scaling_cases", []).append({
        "case": f"CSTR, {label}", "N": N, "data": f"{lo:.0e} … {hi:.0e}", "status": sol.status,
        "iterations": sol.stats["iterations"], "reference": "backward Riccati recursion",
        "error": err, "factors": problem_scaling(p).as_dict()})


CHANCE_CASES = [("γ = 1e4, P[xB ≥ 0.5] ≥ 0.9", 1e4), ("γ = 1e6, P[xB ≥ 0.5] ≥ 0.9", 1e6)]


@pytest.mark.parametrize("label,gamma", CHANCE_CASES, ids=[c[0] for c in CHANCE_CASES])
@pytest.mark.parametrize("units", [pytest.param(1e3, marks=pytest.mark.slow), 1e-3])  # 1e3: ~5-10 s each
def test_badly_scaled_cstr_with_chance_constraints_is_unit_invariant(label, gamma, units, reliability_record):
    N = 40
    tight = {"tol": 1e-10, "bound_relax_factor": 0.0}
    row = lambda s: [st.Chance(state="xB", lower=0.5 * s, prob=0.9)]  # noqa: E731
    ref = st.solve(cstr(gamma, 1.0, row(1.0)), N, method="pce", settings=st.Settings(ipopt=tight))
    p = cstr(gamma, units, row(units))
    sol = st.solve(p, N, method="pce", settings=st.Settings(ipopt=tight))
    assert ref.stats["check"]["chance_violation"] < 1e-8
    # the constraint is active: the unconstrained CSTR drives xB below 0.5
    free = st.solve(cstr(gamma, 1.0), N, method="pce")
    assert ref.cost > free.cost * (1 + 1e-3)
    err = max(abs(sol.cost - ref.cost) / abs(ref.cost),
              np.abs(sol.state_mean / units - ref.state_mean).max() / np.abs(ref.state_mean).max(),
              np.abs(np.sqrt(sol.state_variance) / units - np.sqrt(ref.state_variance)).max()
              / np.sqrt(ref.state_variance).max())
    assert err < 2e-6  # γ = 1e6: the objective spans twelve orders of magnitude
    lo, hi = data_range(p)
    reliability_record.setdefault("scaling_cases", []).append({
        "case": f"CSTR, {label}, states ×{units:g}", "N": N, "data": f"{lo:.0e} … {hi:.0e}",
        "status": sol.status, "iterations": sol.stats["iterations"],
        "reference": "the same problem in kmol/m³", "error": err, "factors": problem_scaling(p).as_dict()})


@pytest.mark.parametrize("kw", [dict(x=1e-3), dict(x=1e4, cost=1e-8)], ids=["state ×1e-3", "state ×1e4, cost ×1e-8"])
def test_without_scaling_these_cases_are_not_silently_wrong(kw, reliability_record):
    """Without the scaling IPOPT stops at a point it calls optimal: either the a-posteriori
    check refuses it (and only a tight re-solve recovers), or it is measurably off the DARE
    turnpike — the reason for scaling."""
    p = example1(**kw)
    s = kw.get("x", 1.0)
    try:
        sol = st.solve(p, N1, method="pce", scaling=False)
    except st.SolveError as exc:
        outcome = f"refused: {exc.status}"
        assert exc.status == "check_failed"
    else:
        err = abs(sol.state_variance[N1 // 2, 0] / s ** 2 - 1 / 3) * 3
        base = st.solve(example1(), N1, method="pce")
        cost_err = abs(sol.cost / kw.get("cost", 1.0) - base.cost) / base.cost
        if "polished" in sol.stats:  # refused first, right only after the tight re-solve
            outcome = f"first answer refused by the a-posteriori check, re-solved at tol 1e-10: cost off by {cost_err:.1e}"
            assert "chance_violation" in sol.stats["polished"]["first"] and max(err, cost_err) < 1e-6
        else:
            outcome = f"accepted, cost off by {cost_err:.1e}"
            assert max(err, cost_err) > 1e-5  # the unscaled answer is wrong …
    scaled = st.solve(p, N1, method="pce")  # … and the scaled one is right (see the DARE test)
    assert abs(scaled.state_variance[N1 // 2, 0] / s ** 2 - 1 / 3) < 1e-6
    reliability_record.setdefault("unscaled_cases", []).append(
        {"case": f"Example 1, {', '.join(f'{k} ×{v:g}' for k, v in kw.items())}", "without scaling": outcome})


def test_well_scaled_problems_are_solved_as_given():
    for make in (st.examples.scalar_noise, st.examples.motivating):
        assert problem_scaling(make()).identity
    sc = problem_scaling(example1(x=1e-3))
    assert not sc.identity and sc.x[0] == 2.0 ** -9  # the bound 2e-3 → 2^-9; powers of two: exact in floating point
    sol = st.solve(example1(x=1e-3), 6)
    assert sol.stats["scaling"]["x"] == [2.0 ** -9]
