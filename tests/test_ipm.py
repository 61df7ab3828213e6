"""The structured conic interior-point method (``method="ipm"``) against the independent cvxpy reference.

The problems are drawn here by their own process (not the scale benchmark's): open loops scaled to a
spectral radius of 0.8, 1 or 1.1, cheap or expensive inputs, unit or zero initial means, one- and
two-sided bounds on states and inputs set from the unconstrained optimum's spread over the first
steps (binding in the transient) or over the whole horizon; some tight enough to be infeasible.
"""

import importlib
import math

import numpy as np
import pytest
from reference_socp import reference

import stochtp as st
from stochtp.transcribe.socp import SOCPData, solve_socp
from stochtp.transcribe.socp.kkt import KKT


def drawn_problem(seed: int):
    """A random chance-constrained problem and horizon (see the module notes)."""
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(2, 5))
    m = int(rng.integers(1, min(n, 3) + 1))
    N = int(rng.integers(6, 16))
    rho = (0.8, 1.0, 1.1)[seed % 3]
    A = rng.normal(size=(n, n))
    A *= rho / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m)) / np.sqrt(n)
    R = (0.05 if seed % 2 else 3.0) * np.eye(m)
    mean0 = rng.normal(size=n) if seed % 4 < 2 else np.zeros(n)
    laws = [st.Normal(float(v), 0.05) if i % 2 else st.Uniform(float(v) - 0.1, float(v) + 0.1)
            for i, v in enumerate(mean0)]
    w = [st.Normal(0.0, 0.05) for _ in range(n)]
    base = st.StochasticLQ(A, B, x0=laws, w=w, Q=np.eye(n), R=R)
    free = st.solve(base, N, method="riccati")
    horizon = slice(1, 5) if seed % 5 < 3 else slice(1, None)
    chances = []
    kinds = [("state", int(i)) for i in rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False)]
    if seed % 3 != 1:
        kinds.append(("input", 0))
    frac = 0.8 if seed % 7 else 0.05  # 0.05: far below what the noise allows
    for kind, i in kinds:
        mean = (free.input_mean if kind == "input" else free.state_mean)[horizon, i]
        std = np.sqrt((free.input_variance if kind == "input" else free.state_variance)[horizon, i])
        lam = 3.0
        hi, lo = float((mean + lam * std).max()), float((mean - lam * std).min())
        centre, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
        floor = lam * 0.05 if kind == "state" else 0.0  # λ·std of the noise entering a state
        half = max(frac * half, 1.5 * floor) if frac > 0.5 else 1.02 * floor + 0.05 * half
        side = rng.integers(3)
        lower = centre - half if side != 1 else None
        upper = centre + half if side != 2 else None
        chances.append(st.Chance(**{kind: i}, lower=lower, upper=upper, prob=0.8))
    return base.replace(chance=tuple(chances)), N


SEEDS = range(24)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_ipm_matches_the_reference_or_certifies_infeasibility(seed):
    problem, N = drawn_problem(seed)
    status, cost = reference(problem, N)
    if status == "optimal":
        sol = st.solve(problem, N, method="ipm")
        assert sol.cost == pytest.approx(cost, rel=1e-6, abs=1e-8)
        assert sol.stats["iterations"] <= 50
    else:
        assert status == "infeasible"
        with pytest.raises(st.InfeasibleError):
            st.solve(problem, N, method="ipm")


def test_the_family_holds_feasible_and_infeasible_members():
    statuses = {reference(*drawn_problem(s))[0] for s in SEEDS}
    assert {"optimal", "infeasible"} <= statuses


def test_an_infeasible_problem_comes_with_the_conic_paths_verified_certificate():
    # drawn problem 0: its data pass the per-step check, the cones admit no policy
    problem, N = drawn_problem(0)
    status, _ = reference(problem, N)
    assert status == "infeasible"
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(problem, N, method="ipm")
    cert = info.value.certificate
    assert cert is not None and cert.gap < 0 and cert.residual < 1e-7


def test_the_paper_example_with_its_unstable_open_loop_at_a_long_horizon():
    # x+ = 2x + u + w: states simulated from open-loop inputs would grow like 2^k; the pre-stabilised
    # inputs keep the iterates exact at N = 60
    p = st.examples.scalar_noise()
    sol = st.solve(p, 60, method="ipm")
    ref = st.solve(p, 60, method="conic")
    assert sol.cost == pytest.approx(ref.cost, rel=1e-8)
    assert sol.stats["iterations"] <= 25


def test_the_schur_complement_solve_is_the_newton_step_of_the_dense_kkt_system():
    """At random scalings, the structured solve against ``(P + A'H⁻¹A)⁻¹ρ`` assembled column by column
    from the operators (every input coefficient and spread a unit vector)."""
    problem, N = drawn_problem(0)
    d = SOCPData(problem, 5)
    from stochtp.transcribe.socp.ipm import _Operators, _Scaling

    ops = _Operators(d)
    rng = np.random.default_rng(3)
    # a random interior point (s, z) and its scalings
    def interior():
        side = rng.uniform(0.1, 2.0, d.S)
        body = rng.normal(size=d.body_size)
        head = np.sqrt(ops.cones.bsum(body * body)) + rng.uniform(0.01, 1.0, d.C)
        return side, head, body
    s, z = interior(), interior()
    scal = _Scaling(ops.cones, s, z)
    kkt = KKT(d)
    kkt.factor(scal.eta, scal.w0, scal.w1, 1.0 / scal.side_w ** 2)

    def M(du, dt):
        Pu, _, _ = ops.grad(du, 0.0)
        h = scal.W2inv(ops.Av(d.simulate(du, 0.0), du, dt))
        g, gt = ops.At(h)
        return np.concatenate([Pu + g, gt])

    nv = d.nu + d.C
    dense = np.column_stack([M(e[:d.nu], e[d.nu:]) for e in np.eye(nv)])
    rho = rng.normal(size=nv)
    _, du, dt, _ = kkt.solve(np.zeros(int(d.x_off[-1])), rho[:d.nu], rho[d.nu:])
    expected = np.linalg.solve(dense, rho)
    assert np.allclose(np.concatenate([du, dt]), expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())


def test_the_iteration_reports_its_history_and_stops_at_the_iteration_limit():
    from stochtp.transcribe.socp.ipm import IPMSettings

    problem, N = drawn_problem(0)
    res = solve_socp(SOCPData(problem, N), IPMSettings(max_iter=2))
    assert res.status == "MaxIterations" and len(res.history) == 3


def test_auto_ends_with_the_ipm_where_the_conic_path_is_predicted_slow():
    """With the conic path predicted slow, ``auto`` runs the ipm before it: an infeasible member whose
    proof needs a certificate (no input reaches the state within a step) ends with the ipm's, and a
    member the fast attempts do not solve gets the reference optimum from it; the conic path never runs."""
    from helpers.family import member

    slow_conic = st.Settings(auto={"conic_time": (1.0, 1.0)})
    infeasible = member("infeasible-delay-710")
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(infeasible.problem, infeasible.N, settings=slow_conic)
    assert info.value.certificate is not None
    assert [a.method for a in info.value.attempts][-1] == "ipm"
    assert "conic" not in [a.method for a in info.value.attempts]
    feasible = member("random-053")
    status, cost = reference(feasible.problem, feasible.N)
    assert status == "optimal"
    sol = st.solve(feasible.problem, feasible.N, settings=slow_conic)
    assert sol.cost == pytest.approx(cost, rel=1e-7)
    assert "conic" not in [a.method for a in sol.stats.attempts]


def test_auto_certifies_through_the_ipm_where_every_run_of_the_conic_path_stops_short():
    """A delay-infeasible member on which Clarabel stops with NumericalError at every rung of its
    ladder (through cvxpy too): ``auto`` then runs the other convex method, whose certificate proves the
    infeasibility."""
    from helpers.family import member

    m = member("infeasible-delay-713")
    assert m.feasible is False  # by the family's construction (a band narrower than two steps of noise)
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(m.problem, m.N)
    assert info.value.certificate is not None
    assert [a.method for a in info.value.attempts][-1] == "ipm"


@pytest.mark.slow
def test_an_input_pinned_at_the_apex_for_many_steps():
    """``P[u1 ≤ 0] ≥ 0.9`` and ``P[0 ≤ u1] ≥ 0.9`` pin an input at the apex of its cones for 80 steps:
    their weights grow like 1/η² without bound, and through the pre-stabilised inputs they weigh the
    states too.  The Riccati pass keeps its cost-to-go in Joseph's form, so they do not cancel in it.
    The reference is independent: u1 = 0 is the only policy for the pinned input, so the optimum is the
    conic path's on the problem without it (no apex there)."""
    from helpers.family import member

    m = member("pinned-904-N120")
    p, N = m.problem, 80
    sol = st.solve(p, N, method="ipm")
    assert sol.stats.iterations <= 50
    assert float(np.abs(sol.input_mean[:, 0]).max()) <= 1e-8 and float(sol.input_variance[:, 0].max()) <= 1e-12
    without = p.replace(B=np.asarray(p.B)[:, 1:], R=np.asarray(p.R)[1:, 1:], S=np.asarray(p.S)[:, 1:],
                        r=np.asarray(p.r)[1:], chance=[st.Chance(input=0, lower=0.0, prob=0.8, rule=p.chance[2].rule)], input_names=None)
    ref = st.solve(without, N, method="conic")
    assert abs(sol.cost - ref.cost) <= 1e-7 * abs(ref.cost)


def test_the_ipm_declines_a_problem_whose_arrays_would_not_fit():
    """Above ``Settings.ipm.max_bytes`` the IPM declines (status ``TooLarge``, with the memory it
    would need) and ``auto`` does not run it: the conic path answers alone."""
    problem = st.examples.scalar_noise()
    N = 30
    need = importlib.import_module("stochtp.solve").ipm_bytes(problem, N)
    # the estimate holds the states' coefficients, n·Σ_k L_k doubles, a few dozen times
    lifting = importlib.import_module("stochtp.lifting").lift(problem, N)
    per_state = sum(lifting.alive(k) for k in range(N + 1)) * problem.n * 8
    assert 10 * per_state <= need <= 40 * per_state
    small = st.Settings(ipm={"max_bytes": need / 2})
    with pytest.raises(st.SolveError, match=r"Settings.ipm\['max_bytes'\]") as info:
        st.solve(problem, N, method="ipm", settings=small)
    assert info.value.status == "TooLarge"
    sol = st.solve(problem, N, settings=small.replace(auto={"structured_first_above": math.inf}))
    assert [a.method for a in sol.stats["attempts"]] == ["conic"]
    ref = st.solve(problem, N, method="conic")
    assert abs(sol.cost - ref.cost) <= 1e-9 * abs(ref.cost)
