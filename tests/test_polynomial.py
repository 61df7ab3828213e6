"""PolynomialOCP and its Galerkin PCE solution: against the LQ paths, the true system and itself."""

import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd
import pytest

import stochtp as st
from stochtp.transcribe.galerkin import linearisation

sys.path.insert(0, str(Path(__file__).parent))
from helpers.polynomial import as_polynomial


def example1(theta=None, degree=1, memory=None):
    """Example 1 of the paper (x+ = a x + u + w) as a PolynomialOCP; ``a`` is θ when given."""
    f = (lambda x, u, w, th: th[0] * x + u + w) if theta is not None else (lambda x, u, w, th: 2 * x + u + w)
    return st.PolynomialOCP(f, x0=st.Uniform(0.6, 1.4), w=st.Normal(0, 0.5), theta=theta,
                            stage_cost=lambda x, u: u[0] ** 2, degree=degree, memory=memory,
                            chance=st.Chance(state=0, lower=-2, upper=2, prob=0.8),
                            state_names=["x"], input_names=["u"])


def cubic(degree, memory=1):
    return st.PolynomialOCP(lambda x, u, w, th: x - 0.1 * x ** 3 + u + w, x0=st.Normal(1.5, 0.3),
                            w=st.Normal(0, 0.2), stage_cost=lambda x, u: x[0] ** 2 + u[0] ** 2,
                            terminal_cost=lambda x: x[0] ** 2, degree=degree, memory=memory)


def compare(sol, ref, tol):
    assert sol.cost == pytest.approx(ref.cost, rel=tol, abs=tol)
    for a, b in ((sol.state_mean, ref.state_mean), (sol.state_variance, ref.state_variance),
                 (sol.input_mean, ref.input_mean), (sol.input_variance, ref.input_variance)):
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol)


# -- (a) linear dynamics, quadratic cost: the LQ answer ------------------------------------------

def test_linear_scalar_matches_the_lq_nlp_and_the_conic_path():
    N = 8
    sol = st.solve(example1(), N)
    assert sol.success and sol.stats["method"] == "galerkin"
    compare(sol, st.solve(st.examples.scalar_noise(), N, method="pce"), 1e-8)
    # the convex path to its own accuracy (its optimum is within ~1e-7 of the exact one)
    compare(sol, st.solve(st.examples.scalar_noise(), N, method="conic"), 1e-5)
    assert np.all(sol.truncation == 0.0)  # a linear map on the degree-1 causal basis is exact


def test_linear_two_states_match_the_closed_form():
    A, B = np.array([[0.9, 0.2], [-0.1, 0.8]]), np.array([[0.0], [0.5]])
    Q, R, Qf = np.diag([1.0, 2.0]), np.array([[0.3]]), np.eye(2)
    lq = st.StochasticLQ(A, B, x0=[st.Normal(1.0, 0.2), st.Uniform(-0.5, 0.5)],
                         w=[st.Normal(0, 0.1), st.Uniform(-0.1, 0.1)], Q=Q, R=R, Qf=Qf, q=[0.5, 0.0])

    def f(x, u, w, th):
        return ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u) + w

    p = st.PolynomialOCP(f, x0=[st.Normal(1.0, 0.2), st.Uniform(-0.5, 0.5)],
                         w=[st.Normal(0, 0.1), st.Uniform(-0.1, 0.1)],
                         stage_cost=lambda x, u: ca.bilin(ca.DM(Q), x) + ca.bilin(ca.DM(R), u) + 0.5 * x[0],
                         terminal_cost=lambda x: ca.bilin(ca.DM(Qf), x), degree=2)
    N = 6
    sol = st.solve(p, N)
    ref = st.solve(lq, N, method="riccati")
    compare(sol, ref, 1e-7)
    # the degree-2 coefficients of a linear problem vanish
    frame = sol.coefficients.merge(sol.basis, on="basis")
    assert frame.query("degree == 2")["value"].abs().max() < 1e-8


# -- (b) an uncertain gain: the PCE moments against the true system ---------------------------

def test_uncertain_gain_monte_carlo_of_the_true_system():
    sol = st.solve(example1(theta=st.Uniform(1.8, 2.2), degree=3), 6)
    assert sol.success
    runs = 10_000
    traj = sol.simulate(runs, seed=7, moments=False)
    for (k, var), g in traj.groupby(["k", "variable"]):
        v = g["value"].to_numpy()
        pce = sol.moments.query("k == @k and variable == @var").iloc[0]
        mean, s2 = v.mean(), v.var(ddof=1)
        m4 = np.mean((v - mean) ** 4)
        assert abs(mean - pce["mean"]) <= 4 * np.sqrt(s2 / runs) + 1e-12, (k, var)
        assert abs(s2 - pce["variance"]) <= 4 * np.sqrt(max(m4 - s2 ** 2, 0) / runs) + 1e-12, (k, var)
    mc = sol.simulate(runs, seed=7)
    assert list(mc.columns) == ["k", "variable", "mean", "variance", "runs"]
    # the input may depend on θ: its chaos has θ germs
    terms = sol.coefficients.merge(sol.basis, on="basis").query("variable == 'u' and k == 0")
    assert terms[terms["term"].str.contains("theta")]["value"].abs().max() > 1e-3


def test_causality_of_the_basis():
    sol = st.solve(example1(degree=2, memory=2), 5)
    for k, B in enumerate(sol.bases):
        times = [j for index in B for (src, j, _), _ in index if src == "w"]
        assert all(k - 2 <= j < k for j in times), k
    assert len(sol.bases[5]) == len(sol.bases[2])  # C(3 + 2, 2) = 10 from k = K on


# -- (c) non-polynomial terms are refused, naming them -----------------------------------------

@pytest.mark.parametrize("f, term", [
    (lambda x, u, w, th: ca.exp(x) + u, r"'exp'.*exp\(x1\)"),
    (lambda x, u, w, th: ca.sin(x) + u + w, r"'sin'.*sin\(x1\)"),
    (lambda x, u, w, th: 1 / x + u, r"1\./x1"),
    (lambda x, u, w, th: x / (1 + x ** 2) + u, r"division by an expression"),
    (lambda x, u, w, th: ca.sqrt(x) + u, r"'sqrt'"),
    (lambda x, u, w, th: x ** 2.5 + u, r"power with a non-integer"),
    (lambda x, u, w, th: x ** u + w, r"power with a non-integer or variable exponent"),
])
def test_non_polynomial_dynamics_are_refused(f, term):
    with pytest.raises(st.ProblemError, match=r"^f: expected a polynomial.*" + term):
        st.PolynomialOCP(f, x0=st.Normal(1, 0.1), w=st.Normal(0, 0.1))


def test_non_polynomial_cost_is_refused():
    with pytest.raises(st.ProblemError, match=r"^stage_cost: expected a polynomial.*'fabs'"):
        st.PolynomialOCP(lambda x, u, w, th: x + u, x0=st.Normal(1, 0.1), stage_cost=lambda x, u: ca.fabs(u))
    # constants may go through any function
    p = st.PolynomialOCP(lambda x, u, w, th: np.exp(0.1) * x + u, x0=st.Normal(1, 0.1))
    assert p.f_degree == 1


# -- (d) bad input, each naming its argument ---------------------------------------------------

GOOD = dict(f=lambda x, u, w, th: x + u + w, x0=st.Normal(1, 0.1), w=st.Normal(0, 0.1))


@pytest.mark.parametrize("changes, message", [
    ({"degree": 0}, r"^degree: expected a positive integer"),
    ({"degree": 2.5}, r"^degree: expected a positive integer"),
    ({"degree": 13}, r"^degree: expected a positive integer chaos degree \(at most 12\)"),
    ({"x0": st.Chaos("hermite", [1.0, 0.1, 0.1, 0.1]), "degree": 2}, r"^degree: expected at least the chaos degree 3 of x0"),
    ({"memory": 0}, r"^memory: expected a positive number"),
    ({"memory": 1.5}, r"^memory: expected a positive number"),
    ({"f": lambda x, u, w, th: ca.vertcat(x, x)}, r"^f: expected 1 entries|^f: expected a scalar"),
    ({"f": "x + u"}, r"^f: expected a function"),
    ({"f": lambda x, u, w, th: x + th[3]}, r"^f: calling it with CasADi symbols raised"),
    ({"x0": "normal"}, r"^x0"),
    ({"x0": []}, r"^x0: expected a list of distributions"),
    ({"w": lambda k: [st.Normal()]}, r"^w: .*callable"),
    ({"stage_cost": lambda x, u: ca.vertcat(x, u)}, r"^stage_cost: expected a scalar"),
    ({"chance": st.Chance(state="y", upper=1)}, r"^chance\[0\]\.state: unknown state name 'y'"),
    ({"chance": "x1 <= 1"}, r"^chance: expected a st.Chance"),
    ({"inputs": 0}, r"^inputs: expected a positive number"),
    ({"f": lambda x, u, w, th: None}, r"^f: expected a scalar expression, got NoneType"),
    ({"f": lambda x, u, w, th: x + w[1]}, r"^f: calling it with CasADi symbols raised"),
    ({"terminal_cost": lambda x: ca.vertcat(x, x)}, r"^terminal_cost: expected a scalar, got shape \(2, 1\)"),
    ({"stage_cost": lambda x: x[0]}, r"^stage_cost: calling it with CasADi symbols raised TypeError"),
    ({"theta": [1, "a"]}, r"^theta\[1\]: expected a stochtp distribution"),
    ({"memory": True}, r"^memory: expected a positive number"),
    ({"degree": True}, r"^degree: expected a positive integer"),
    ({"theta": st.Uniform(0, 1), "theta_names": ["a", "b"]}, r"^theta_names: expected 1 non-empty strings"),
    ({"chance": st.Chance(input=3, upper=1)}, r"^chance\[0\]\.input: input index 3 out of range"),
    ({"state_names": ["a", "b"]}, r"^state_names: expected 1 non-empty strings"),
])
def test_bad_problem_input(changes, message):
    with pytest.raises(st.ProblemError, match=message):
        st.PolynomialOCP(**{**GOOD, **changes})


def test_bad_solve_input_and_the_basis_guard():
    p = st.PolynomialOCP(**GOOD, degree=3)
    with pytest.raises(st.ProblemError, match=r"^N: expected a positive integer"):
        st.solve(p, 0)
    with pytest.raises(st.ProblemError, match=r"^method: a PolynomialOCP is solved by 'galerkin'"):
        st.solve(p, 3, method="conic")
    with pytest.raises(st.ProblemError, match=r"^degree/memory: .* N = 400 has \d+ functions .* coefficients.*"
                                              r"GiB.*memory=K"):
        st.solve(p, 400)
    with pytest.raises(AttributeError, match="immutable"):
        p.degree = 2
    with pytest.raises(st.ProblemError, match=r"^warm_start: expected 'x' of shape"):
        st.solve(p, 3, warm_start={"x": np.zeros(2)})
    sol = st.solve(p, 2)
    with pytest.raises(st.ProblemError, match=r"^seed: expected a non-negative integer"):
        sol.simulate(10, seed="a")
    with pytest.raises(st.ProblemError, match=r"^runs: expected an integer number of runs >= 2"):
        sol.simulate(1)


def test_infeasible_and_failed_solves_are_typed():
    p = example1().__class__(lambda x, u, w, th: 2 * x + u + w, x0=st.Uniform(1.6, 2.4), w=st.Normal(0, 0.5),
                             stage_cost=lambda x, u: u[0] ** 2, chance=st.Chance(state=0, upper=2, prob=0.8))
    with pytest.raises(st.InfeasibleError, match="k = 0"):
        st.solve(p, 3)
    with pytest.raises(st.SolveError) as info:
        st.solve(example1(), 6, settings=st.Settings(ipopt={"max_iter": 1}))
    assert info.value.status == "Maximum_Iterations_Exceeded" and info.value.horizon == 6
    (attempt,) = info.value.attempts
    assert (attempt.method, attempt.status, attempt.iterations, attempt.outcome) == \
        ("galerkin", "Maximum_Iterations_Exceeded", 1, "failed")
    # an accepted solve records its one attempt too
    ok = st.solve(example1(), 6)
    assert [a.outcome for a in ok.stats.attempts] == ["accepted"]
    assert ok.stats.attempts[0].iterations == ok.stats.iterations


# -- (e) convergence in the degree; the exact linearisation coefficients ---------------------

def test_cost_converges_in_degree():
    costs = [st.solve(cubic(d), 4).cost for d in (2, 3, 4)]
    assert abs(costs[2] - costs[1]) < abs(costs[1] - costs[0])
    assert abs(costs[2] - costs[1]) < 1e-4 * abs(costs[2])


@pytest.mark.parametrize("name", ["hermite", "legendre", "laguerre", "jacobi"])
def test_linearisation_coefficients_against_monte_carlo_free_quadrature(name):
    from stochtp.basis import family

    fam = family(name, 0.5, 1.5)
    z, w = fam.quadrature(20)
    P = fam.evaluate(6, z)
    for a, b in ((1, 1), (2, 3), (3, 3)):
        t = dict(linearisation(fam, a, b))
        for c in range(7):
            assert t.get(c, 0.0) == pytest.approx(np.sum(w * P[:, a] * P[:, b] * P[:, c]), abs=1e-10)


# -- (f) the paper's examples as PolynomialOCPs: the LQ answer to 1e-8 ---------------------------

def test_paper_example_2_cstr_matches_the_closed_form():
    lq = st.examples.cstr()
    N = 8
    sol = st.solve(as_polynomial(lq), N)
    compare(sol, st.solve(lq, N, method="riccati"), 1e-8)


def test_paper_example_3_the_variance_penalty_matches_the_closed_form():
    """Example 3 (Example 2 with 10⁴·V[x_A] in every stage cost): the variance penalty of the
    PolynomialOCP against the LQ closed form, and against the LQ answer without it."""
    lq = st.examples.cstr_variance()
    N = 8
    sol = st.solve(as_polynomial(lq), N)
    ref = st.solve(lq, N, method="riccati")
    compare(sol, ref, 1e-8)
    plain = st.solve(st.examples.cstr(), N, method="riccati")  # the penalty changes the answer
    assert float(sol.state_variance[1:N, 0].max()) < 0.6 * float(plain.state_variance[1:N, 0].max())


def test_paper_example_1_at_another_horizon_matches_the_lq_nlp():
    lq = st.examples.scalar_noise()
    sol = st.solve(as_polynomial(lq), 12)
    compare(sol, st.solve(lq, 12, method="pce"), 1e-8)


# -- (g) sweeps, turnpikes and MPC of a PolynomialOCP --------------------------------------------

def test_turnpike_of_a_linear_problem_equals_the_lq_turnpike():
    """Example 1 as a PolynomialOCP, with the LQ stationary pair as the reference: the moment
    distances equal st.turnpike's on the LQ sweep (an independent path)."""
    lq = st.examples.scalar_noise()
    horizons = [6, 10]
    sw = st.sweep(as_polynomial(lq), horizons, progress=False)
    assert sw.summary["status"].eq("Solve_Succeeded").all()
    stat = st.stationary(lq)
    ref = pd.DataFrame({"variable": list(stat.problem.variables), "mean": stat.mean,
                        "variance": np.diag(stat.covariance)})
    tp = st.turnpike(sw, ref, eps=1e-2)
    assert tp.reference == "given"
    want = st.turnpike(st.sweep(lq, horizons, method="pce", progress=False), stat, eps=1e-2)
    got = tp.distances.merge(want.distances, on=["N", "k"], suffixes=("", "_lq"))
    assert len(got) == len(want.distances)
    np.testing.assert_allclose(got["distance"], got["distance_lq"], atol=1e-7)
    assert tp.counts["count"].tolist() == want.counts["count"].tolist()
    # without a reference: the middle of the longest horizon, said so; zero distance there
    mid = st.turnpike(sw)
    assert mid.reference == "middle of the longest horizon, N = 10, k = 5"
    assert mid.distances.query("N == 10 and k == 5")["distance"].iloc[0] == 0.0


def test_mpc_on_the_true_plant_applies_the_lq_first_input():
    """Unconstrained linear-quadratic MPC: the applied input is the mean of U(0) of the OCP from the
    measured state, which the Riccati closed form gives independently; the plant is f itself."""
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    lq = st.StochasticLQ(A, B, x0=[st.Normal(1.0, 0.1), st.Normal(0.0, 0.1)], w=[st.Normal(0, 0.05)] * 2,
                         Q=np.eye(2), R=np.array([[0.5]]), Qf=np.eye(2))
    p = as_polynomial(lq)
    cl = st.mpc(p, 6, 4, runs=2, seed=3, progress=False)
    assert cl.failures.empty and np.all(np.isfinite(cl.states))
    for r in range(2):
        for t in range(4):
            x = cl.states[r, t]
            ref = st.solve(lq.replace(x0=[st.Deterministic(v) for v in x]), 6, method="riccati")
            np.testing.assert_allclose(cl.inputs[r, t], ref.input_mean[0], atol=1e-7)
            np.testing.assert_allclose(cl.states[r, t + 1], A @ x + B @ cl.inputs[r, t] + cl.noise[r, t],
                                       atol=1e-12)


def test_mpc_keeps_the_chance_constraint_on_the_true_plant():
    """Example 1 with an uncertain gain in closed loop: the violation frequency of P[|x| ≤ 2] ≥ 0.8
    is below the allowed risk 0.2 at every step (Clopper–Pearson lower bound at 95 %)."""
    p = example1(theta=st.Uniform(1.8, 2.2), degree=2, memory=2)
    cl = st.mpc(p, 4, 5, runs=60, seed=2, progress=False)
    assert cl.failures.empty
    v = cl.violations()
    assert (v["prob"] == 0.8).all() and (v["ci_low"] <= 1 - v["prob"]).all()
    assert cl.theta.min() >= 1.8 and cl.theta.max() <= 2.2 and cl.theta.std() > 0.05


def test_mpc_on_workers_is_the_serial_closed_loop():
    """The runs split into chunks on the worker processes of an executor (the problem, given by lambdas,
    pickled as its CasADi functions): the same realisations and the same closed loop as in one process."""
    from concurrent.futures import ProcessPoolExecutor

    p = example1(theta=st.Uniform(1.8, 2.2), degree=2, memory=2)
    serial = st.mpc(p, 4, 3, runs=6, seed=5, progress=False)
    with ProcessPoolExecutor(2) as pool:
        parallel = st.mpc(p, 4, 3, runs=6, seed=5, executor=pool, chunks=3, progress=False)
    assert serial.failures.empty and parallel.failures.empty
    np.testing.assert_allclose(parallel.states, serial.states, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(parallel.inputs, serial.inputs, rtol=1e-9, atol=1e-12)
    with pytest.raises(st.ProblemError, match=r"^chunks: expected a positive integer"):
        st.mpc(p, 4, 3, chunks=0, progress=False)


def test_analysis_bad_input():
    p = example1()
    with pytest.raises(st.ProblemError, match=r"^problem: a PolynomialOCP is swept over horizons only"):
        st.sweep(p, [3], grid={"gamma": [1.0]})
    with pytest.raises(st.ProblemError, match=r"^horizons: expected"):
        st.sweep(p, [], progress=False)
    sw = st.sweep(p, [3, 4], progress=False)
    with pytest.raises(st.ProblemError, match=r"^metric: a PolynomialOCP's turnpike is measured in moments"):
        st.turnpike(sw, metric="l2")
    with pytest.raises(st.ProblemError, match=r"^stationary: for the solutions of a PolynomialOCP"):
        st.turnpike(sw, np.zeros(2))
    with pytest.raises(st.ProblemError, match=r"^stationary: the reference has no moments of \['u'\]"):
        st.turnpike(sw, pd.DataFrame({"variable": ["x"], "mean": [0.0], "variance": [1.0]}))
    with pytest.raises(st.ProblemError, match=r"^x0: expected a finite initial state of shape \(1,\)"):
        st.mpc(p, 3, 2, x0=[1.0, 2.0], progress=False)
    with pytest.raises(st.ProblemError, match=r"^steps: expected a positive integer"):
        st.mpc(p, 3, 0, progress=False)


# -- (h) the nonlinear anchors -----------------------------------------------------------------

def _bench():
    from pathlib import Path

    from conftest import load_script

    return load_script(Path(__file__).resolve().parents[1] / "benchmarks" / "bench_nonlinear.py", "bench_nonlinear")


def _mc_agrees(sol, runs, seed, z=4.5):
    """Every PCE mean and variance within ``z`` standard errors of the Monte Carlo of the true system."""
    traj = sol.simulate(runs, seed=seed, moments=False)
    worst = 0.0
    moments = sol.moments.set_index(["k", "variable"])
    for key, g in traj.groupby(["k", "variable"]):
        v = g["value"].to_numpy()
        pce = moments.loc[key]
        m, s2 = v.mean(), v.var(ddof=1)
        se_m, se_v = np.sqrt(s2 / runs), np.sqrt(max(np.mean((v - m) ** 4) - s2 ** 2, 0) / runs)
        if se_m > 0:
            worst = max(worst, abs(m - pce["mean"]) / se_m)
        if se_v > 0:
            worst = max(worst, abs(s2 - pce["variance"]) / se_v)
    assert worst < z, worst
    return traj


def test_reactor_equals_a_hand_written_lifted_nlp():
    """The Van de Vusse reactor: stochtp's Galerkin NLP against the same lifted NLP written by hand
    with casadi.Opti from the closed-form Hermite triple products (benchmarks/bench_nonlinear.py)."""
    bench = _bench()
    for N, degree, K in ((6, 2, 2), (5, 3, 1)):
        sol = st.solve(bench.reactor(degree, K), N)
        ref = bench.opti_reactor(N, degree, K, options={**st.Settings().ipopt_chance, **st.Settings().ipopt})
        assert ref["status"] == "Solve_Succeeded"
        assert sol.cost == pytest.approx(ref["cost"], rel=1e-9)
        assert sol.stats["variables"] == ref["variables"]


def test_reactor_against_the_true_system_and_its_chance_constraint():
    bench = _bench()
    N = 8
    sol = st.solve(bench.reactor(2, N), N)  # memory = N: no memory truncation
    traj = _mc_agrees(sol, 4000, seed=5)
    x2 = traj.query("variable == 'x2' and k >= 1")
    from scipy import stats

    for k, g in x2.groupby("k"):
        bad = int(np.sum(g["value"] < 0.06))
        low = stats.beta.ppf(0.025, bad, len(g) - bad + 1) if bad else 0.0
        assert low <= 0.1, k


def test_reactor_cost_converges_in_the_memory():
    bench = _bench()
    N = 6
    costs = {K: st.solve(bench.reactor(2, K), N).cost for K in (1, 2, 4, 6)}
    gaps = [abs(costs[K] - costs[6]) for K in (1, 2, 4)]
    assert gaps[0] > gaps[1] > gaps[2] > 0


def test_van_der_pol_against_the_true_system():
    h = 0.1

    def f(x, u, w, th):
        return [x[0] + h * x[1], x[1] + h * (-0.1 * (1 - x[0] ** 2) * x[1] - x[0] + u[0]) + w[0]]

    p = st.PolynomialOCP(f, x0=[st.Normal(1.0, 0.1), st.Normal(0.0, 0.1)], w=[st.Normal(0.0, 0.05)],
                         stage_cost=lambda x, u: x[0] ** 2 + x[1] ** 2 + 0.1 * u[0] ** 2,
                         chance=st.Chance(state=1, lower=-0.6, prob=0.9), degree=2)
    sol = st.solve(p, 5)
    assert p.f_degree == 3
    _mc_agrees(sol, 4000, seed=9)


def test_a_sweep_starts_each_horizon_from_the_one_before():
    """The warm start of a sweep (the previous horizon stretched at its middle) reaches the same optimum
    as a cold start at every horizon, in no more IPOPT iterations; a variance penalty of a bad type is
    refused naming it."""
    reactor = _bench().reactor(degree=2, memory=3)
    horizons = [10, 16, 22]
    from stochtp.sweep import polynomial_sweep

    cold = polynomial_sweep(reactor, horizons, warm_start=False)
    warm = polynomial_sweep(reactor, horizons, warm_start=True)
    for N in horizons:
        assert warm.solutions[N].cost == pytest.approx(cold.solutions[N].cost, rel=1e-8)
    assert sum(warm.solutions[N].stats.iterations for N in horizons[1:]) <= \
        sum(cold.solutions[N].stats.iterations for N in horizons[1:])
    with pytest.raises(st.ProblemError, match=r"variance\[0\]"):
        st.PolynomialOCP(lambda x, u, w, th: x + u + w, x0=st.Normal(0, 1), w=st.Normal(0, 1),
                         variance=[st.Chance(state=0, upper=1.0, prob=0.9)])
