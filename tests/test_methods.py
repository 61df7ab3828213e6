"""The solution paths against each other and against independent references.

* ``moment`` (reduced NLP in mean, gains, covariance) = ``pce`` (the full causal PCE NLP):
  cost, moments and every coefficient, on the paper's examples;
* on random problems with *active* chance constraints, both NLPs against ``conic`` (the
  convex SOCP solved by Clarabel, the reference): equal optima, or a refusal
  (:class:`SolveError`), never a wrong answer and never :class:`InfeasibleError`;
* ``riccati`` (closed form) = ``pce`` and = the DARE / Lyapunov limits from scipy.
"""

import functools

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

import stochtp as st
from stochtp.lq import riccati_pass, stabilising_dare
from stochtp.methods import compiled
from stochtp.transcribe.moment import MomentTranscription
from stochtp.transcribe.riccati import solve_riccati

TIGHT = {"tol": 1e-10}
RTOL = 1e-6
#: Against the conic reference: Clarabel's optimum is within ~1e-9 (relative) of the exact cost,
#: so equal optima agree in cost to REF_COST_RTOL; where the optimum is flat the coefficients and
#: moments are fixed only to about the square root of the cost's accuracy (measured up to 8e-6).
REF_COST_RTOL = 1e-7
REF_RTOL = 5e-5


def assert_same_solution(a: st.Solution, b: st.Solution, rtol: float = RTOL, cost_rtol: float | None = None):
    """Cost (to ``cost_rtol``, default ``rtol``), moments and coefficient arrays agree to
    ``rtol`` relative to their scale."""
    cost_rtol = rtol if cost_rtol is None else cost_rtol
    assert abs(a.cost - b.cost) <= cost_rtol * max(1.0, abs(b.cost)), (a.cost, b.cost)
    scale = 1.0 + np.abs(b.X).max()
    np.testing.assert_allclose(a.X, b.X, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(a.U, b.U, rtol=0, atol=rtol * (1.0 + np.abs(b.U).max()))
    ma, mb = a.moments, b.moments
    assert (ma[["k", "variable"]].values == mb[["k", "variable"]].values).all()
    for col in ("mean", "variance"):
        s = 1.0 + np.abs(mb[col]).max()
        np.testing.assert_allclose(ma[col], mb[col], rtol=0, atol=rtol * s)


def chance_margin(sol: st.Solution, row) -> np.ndarray:
    """``mean ± λ·std − bound`` per step of a chance row (> 0 where it is violated)."""
    out = []
    for k in row.steps(sol.N):
        if k == 0 and not row.involves_input:
            continue
        y = row.c @ sol.X[k] + (row.d @ sol.U[k] if row.involves_input else 0.0)
        mean, std = y[0], np.sqrt(np.sum(y[1:] ** 2))
        v = -np.inf
        if row.upper is not None:
            v = max(v, mean + row.tightening * std - row.upper)
        if row.lower is not None:
            v = max(v, row.lower - (mean - row.tightening * std))
        out.append(v)
    return np.array(out)


# -- the paper's examples ------------------------------------------------------------------------
PAPER_CASES = {
    "motivating": (st.examples.motivating, 12),
    "scalar_noise": (st.examples.scalar_noise, 24),
    "cstr": (st.examples.cstr, 40),
    "cstr_variance": (st.examples.cstr_variance, 40),
    "cstr_variance_chance": (lambda: st.examples.cstr_variance().replace(
        chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)]), 40),
}


@pytest.mark.parametrize("name", sorted(PAPER_CASES))
def test_moment_path_equals_full_pce_on_paper_examples(name):
    make, N = PAPER_CASES[name]
    problem = make()
    full = st.solve(problem, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    reduced = st.solve(problem, N, method="moment", settings=st.Settings(ipopt=TIGHT))
    assert reduced.success and reduced.stats["method"] == "moment"
    assert_same_solution(reduced, full)
    for row in problem.chance_rows:  # the constraints the examples bring are active
        assert chance_margin(full, row).max() > -1e-6


def test_cstr_chance_constraint_is_active_in_the_middle():
    make, N = PAPER_CASES["cstr_variance_chance"]
    problem = make()
    free = st.solve(st.examples.cstr_variance(), N, method="riccati")
    row = problem.chance_rows[0]
    assert chance_margin(free, row)[N // 2] > 0.02  # the unconstrained optimum violates it
    sol = st.solve(problem, N, method="moment", settings=st.Settings(ipopt=TIGHT))
    assert abs(chance_margin(sol, row)[N // 2]) < 1e-7
    assert sol.cost > free.cost + 1.0


# -- random problems with active chance constraints --------------------------------------------------
def _noise(rng, kind):
    s = rng.uniform(0.05, 0.3)
    return {"normal": lambda: st.Normal(0.0, s),
            "uniform": lambda: st.Uniform(-s, s),
            "chaos": lambda: st.Chaos("hermite", [0.0, s, 0.5 * s]),  # non-Gaussian: s ξ + s/2 ψ₂(ξ)
            "beta": lambda: st.Beta(2.0, 3.0, low=-s, high=s),
            "gamma": lambda: st.Gamma(2.0, scale=0.5 * s, loc=-s)}[kind]()


def random_problem(seed: int, *, chance: bool = True):
    """A random stochastic LQ problem; even seeds have an unstable ``A``.  The chance
    constraint's kind cycles with the seed: state/input × upper/lower/two-sided."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 4))
    m = int(rng.integers(1, min(n, 2) + 1))
    nw = int(rng.integers(1, n + 1))
    A = rng.normal(size=(n, n))
    rho = rng.uniform(1.1, 1.6) if seed % 2 == 0 else rng.uniform(0.5, 0.95)
    A *= rho / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    E = rng.normal(size=(n, nw)) * 0.7
    G = rng.normal(size=(n + m, n + m))
    J = G @ G.T * rng.uniform(0.1, 1.0) + np.diag(np.r_[np.zeros(n), np.full(m, 0.2)])
    Q, S, R = J[:n, :n], J[:n, n:] * (seed % 3 != 0), J[n:, n:]
    kinds = ["normal", "uniform", "chaos", "beta", "gamma"]
    w = [_noise(rng, kinds[(seed + i) % len(kinds)]) for i in range(nw)]
    centres = rng.normal(size=n)
    x0 = [st.Normal(c, 0.1) if i % 2 == 0 else st.Uniform(c - 0.3, c + 0.3) for i, c in enumerate(centres)]
    if seed % 5 == 4:
        x0 = [st.Deterministic(float(rng.normal())) for _ in range(n)]
    variance = [st.Variance(state=0, weight=rng.uniform(0.5, 3.0))] if seed % 4 == 1 else []
    problem = st.StochasticLQ(A, B, E, x0=x0, w=w, Q=Q, R=R, S=S, q=rng.normal(size=n), r=rng.normal(size=m),
                              Qf=Q * (seed % 2), variance=variance)
    return problem, int(rng.integers(6, 11)), rng


def _at_apex(sol: st.Solution, free: st.Solution, row) -> bool:
    """Whether the optimum ``sol`` sits at the apex of a cone of ``row``: the constraint active at a
    step where the output has a spread (in the unconstrained optimum ``free``) but ``sol`` removes
    it (mean on the bound, std ≈ 0)."""
    for k in row.steps(sol.N):
        if k == 0 and not row.involves_input:
            continue
        y = row.c @ sol.X[k] + (row.d @ sol.U[k] if row.involves_input else 0.0)
        y_free = row.c @ free.X[k] + (row.d @ free.U[k] if row.involves_input else 0.0)
        mean, std = y[0], np.sqrt(np.sum(y[1:] ** 2))
        scale = max(1.0, abs(mean), *(abs(b) for _, b in row.sides))
        margin = max((mean + row.tightening * std - b) if side == "upper" else (b - mean + row.tightening * std)
                     for side, b in row.sides)
        if margin > -1e-6 * scale and std < 1e-6 * scale and np.any(y_free[1:] != 0):
            return True
    return False


@functools.cache
def with_active_chance(seed: int, apex: bool = False):
    """The random problem of ``seed`` with one chance constraint that cuts into the
    unconstrained optimum (bounds moved inwards from its extremes, relaxed until the conic
    path solves it: too deep a cut can be infeasible; then the other sides are tried), and its
    conic optimum.  ``apex=False`` skips the cuts whose optimum lies at the apex
    ``mean = bound, std = 0`` of a cone (where the NLPs' squared form loses its gradient),
    ``apex=True`` looks for one."""
    base, N, rng = random_problem(seed)
    on_input = seed % 2 == 1
    kinds = ["upper", "lower", "both"]
    wanted = kinds[(seed // 2) % 3]
    free = st.solve(base, N, method="riccati")
    first = int(rng.integers(0, base.m if on_input else base.n))
    count = base.m if on_input else base.n
    for sides, index in [(s, (first + i) % count) for s in [wanted] + [k for k in kinds if k != wanted]
                         for i in range(count)]:
        target = {"input": index} if on_input else {"state": index}
        probe = st.Chance(**target, lower=-1.0 if sides != "upper" else None,
                          upper=1.0 if sides != "lower" else None, prob=0.8)
        lam = probe.tightening
        y = free.U[:, index] if on_input else free.X[:, index]
        mean, std = y[:, 0], np.sqrt(np.sum(y[:, 1:] ** 2, axis=1))
        up, down = mean + lam * std, mean - lam * std
        hi, lo = up.max(), down.min()
        spread = hi - lo
        # a state constraint must hold for the data at k = 0
        hi_floor = -np.inf if on_input else up[0] + 0.02 * spread
        lo_ceil = np.inf if on_input else down[0] - 0.02 * spread
        for cut in (0.15, 0.07, 0.03, 0.01):
            upper = max(hi - cut * spread, hi_floor) if sides != "lower" else None
            lower = min(lo + cut * spread, lo_ceil) if sides != "upper" else None
            if (upper is None or upper >= hi - 1e-3 * spread) and (lower is None or lower <= lo + 1e-3 * spread):
                break  # this output cannot be cut into without violating the data
            problem = base.replace(chance=[st.Chance(**target, lower=lower, upper=upper, prob=0.8)])
            try:
                ref = st.solve(problem, N, method="conic")
            except st.InfeasibleError:  # cut too deep: a certificate says no causal policy meets it
                continue
            if _at_apex(ref, free, problem.chance_rows[0]) != apex:
                continue
            return problem, N, free, ref
    pytest.fail(f"seed {seed}: no feasible active chance constraint found" + (" at an apex" if apex else ""))


@functools.cache
def nlp_outcome(seed: int, method: str, apex: bool = False):
    """``method``'s answer to the problem of :func:`with_active_chance`: a Solution or the
    SolveError it raised."""
    problem, N, _, _ = with_active_chance(seed, apex)
    try:
        return st.solve(problem, N, method=method, settings=st.Settings(ipopt=TIGHT))
    except st.SolveError as exc:
        return exc


def assert_equal_or_refused(out, ref: st.Solution, method: str):
    """An NLP's answer equals the conic optimum, or the NLP refused with a SolveError that is no
    claim of infeasibility (the problem is feasible: the conic path solved it)."""
    if isinstance(out, st.SolveError):
        assert not isinstance(out, st.InfeasibleError), f"{method} claims a feasible problem infeasible: {out}"
        assert out.status and out.attempts and out.attempts[0].method == method, (out.status, out.attempts)
        return False
    assert out.stats["method"] == method
    assert_same_solution(out, ref, rtol=REF_RTOL, cost_rtol=REF_COST_RTOL)
    return True


RANDOM_SEEDS = list(range(24)) + [239]  # 239: deterministic X0; at the apex: input bound active at k = 0 and 1
NLP_METHODS = ["moment", "pce"]


@pytest.mark.parametrize("method", NLP_METHODS)
@pytest.mark.parametrize("seed", RANDOM_SEEDS[:-1])
def test_nlp_paths_equal_the_conic_path_with_active_chance_constraints(seed, method):
    problem, N, free, ref = with_active_chance(seed)
    row = problem.chance_rows[0]
    # active: the unconstrained optimum violates the constraint, the constrained one touches it
    assert ref.status == "Solved" and ref.stats["method"] == "conic"
    assert chance_margin(free, row).max() > 1e-3
    assert abs(chance_margin(ref, row).max()) < 1e-6 * max(1.0, *(abs(b) for _, b in row.sides))
    assert ref.cost > free.cost
    out = nlp_outcome(seed, method)
    if assert_equal_or_refused(out, ref, method) and method == "moment":
        # at the optimum the gains are the Riccati gains of the multiplier-weighted fluctuation LQ
        assert out.stats["check"]["gain_residual"] < 1e-6


@pytest.mark.parametrize("method", NLP_METHODS)
def test_nlp_paths_answer_most_random_problems(method):
    outcomes = [nlp_outcome(seed, method) for seed in RANDOM_SEEDS[:-1]]
    refused = {seed: out.status for seed, out in zip(RANDOM_SEEDS[:-1], outcomes, strict=True) if isinstance(out, st.SolveError)}
    assert len(refused) <= 0.2 * len(outcomes), refused


APEX_SEEDS = [1, 3, 11, 19, 23, 239]


@pytest.mark.parametrize("method", NLP_METHODS)
@pytest.mark.parametrize("seed", APEX_SEEDS)
def test_nlp_paths_at_the_apex_of_a_cone_answer_right_or_refuse(seed, method):
    # the optimum puts the mean of an output on its bound and removes its spread: the squared
    # form κ(λ²V − gap²) ≤ 0 of the NLPs has a vanishing gradient there and meets λ·std ≤ gap only
    # to about the square root of IPOPT's tolerances; the a-posteriori check refuses such a point
    problem, N, free, ref = with_active_chance(seed, apex=True)
    assert ref.status == "Solved" and _at_apex(ref, free, problem.chance_rows[0])
    assert ref.stats["check"]["chance_violation"] <= 1e-9  # the conic path meets the cone to the check's tolerance
    assert_equal_or_refused(nlp_outcome(seed, method, apex=True), ref, method)


def test_a_point_ipopt_accepts_that_is_not_the_optimum_is_refused():
    # the reduced NLP is not convex: IPOPT can stop at a point it accepts (a stationary point, or its
    # acceptable level) that is not the optimum.  Seed 241 stops at such points from some starts, and
    # which ones depends on rounding in the start (IPOPT takes thousands of iterations there): the
    # moment path either reaches the optimum or, every start refused, raises; never a wrong answer.
    # The acceptable level is then forced after one iteration: dynamics, causality and the chance
    # constraint pass the a-posteriori check, but the gains are not the optimal gains at the point's
    # own multipliers
    problem, N, _, ref = with_active_chance(241)
    try:
        sol = st.solve(problem, N, method="moment")
    except st.SolveError as exc:
        assert not isinstance(exc, st.InfeasibleError) and exc.status == "check_failed"
    else:
        assert_same_solution(sol, ref, rtol=REF_RTOL, cost_rtol=REF_COST_RTOL)
    early = {"acceptable_iter": 1, "acceptable_tol": 1e3, "acceptable_dual_inf_tol": 1e10,
             "acceptable_compl_inf_tol": 1e3, "acceptable_constr_viol_tol": 1e-9}
    for options in (early, {**TIGHT, **early}):
        with pytest.raises(st.SolveError, match="not the optimal gains") as err:
            st.solve(problem, N, method="moment", settings=st.Settings(ipopt=options))
        assert not isinstance(err.value, st.InfeasibleError)
        assert err.value.status == "check_failed" and err.value.horizon == N
        # a refused point is a failed start: the next starts are tried, and refused too
        *restarts, last = err.value.attempts
        assert (last.method, last.outcome, last.status) == ("moment", "failed", "check_failed")
        assert all((a.method, a.outcome) == ("moment", "restarted") for a in restarts)
    # the full PCE NLP finds the conic optimum; "auto" solves the convex problem, never the moment NLP
    assert_same_solution(st.solve(problem, N, method="pce", settings=st.Settings(ipopt=TIGHT)), ref, rtol=REF_RTOL,
                         cost_rtol=REF_COST_RTOL)
    sol = st.solve(problem, N)
    assert sol.stats["method"] == "conic" and [a.method for a in sol.stats["attempts"]] == ["conic"]


def test_random_cases_cover_the_required_variety():
    cases = [random_problem(s)[0] for s in RANDOM_SEEDS]
    assert any(np.max(np.abs(np.linalg.eigvals(p.A))) > 1.05 for p in cases)
    families = {g.family.name for p in cases for g in p.noise(0).germs}
    assert {"hermite", "legendre", "jacobi", "laguerre"} <= families
    assert any(g.degree > 1 for p in cases for g in p.noise(0).germs)  # non-Gaussian chaos noise
    assert any(not p.x0.germs for p in cases)  # deterministic X0 (Σ(0) = 0)
    kinds = set()
    for s in RANDOM_SEEDS:
        row = with_active_chance(s)[0].chance_rows[0]
        kinds.add((row.involves_input, row.lower is not None, row.upper is not None))
    assert kinds == {(i, lo, hi) for i in (False, True) for lo, hi in ((True, False), (False, True), (True, True))}


# -- the moment NLP's written-out derivatives -------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 3, 4, 7, 9, 14])
def test_moment_derivatives_equal_casadi_algorithmic_differentiation(seed):
    """``grad_f``, ``jac_g`` and ``hess_lag`` assembled per step equal CasADi's own AD of the
    same NLP (the ``expand=True`` build) at random points and multipliers."""
    base, N, _ = random_problem(seed)
    rng = np.random.default_rng(seed)
    kinds = [dict(state=0, lower=-1.0), dict(input=0, upper=0.5), dict(state=base.n - 1, lower=-2.0, upper=2.0)]
    problem = base.replace(chance=[st.Chance(**kinds[seed % 3], prob=0.8), st.Chance(**kinds[(seed + 1) % 3], prob=0.9)])
    written = MomentTranscription(problem, N)
    algorithmic = MomentTranscription(problem, N, settings=st.Settings(casadi={"expand": True}))
    assert written.nz == algorithmic.nz and written.lbg.size == algorithmic.lbg.size
    for name in ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l"):
        fw, fa = written.solver.get_function(name), algorithmic.solver.get_function(name)
        for _ in range(3):
            z = rng.normal(size=written.nz)
            args = [z, rng.normal(size=problem.n), rng.uniform(0.5, 2.0), rng.normal(size=written.lbg.size)]
            assert fa.name_in()[:fa.n_in()] == ["x", "p", "lam_f", "lam_g"][:fa.n_in()]
            ow, oa = fw(*args[:fw.n_in()]), fa(*args[:fa.n_in()])
            ow, oa = (ow if isinstance(ow, (list, tuple)) else [ow]), (oa if isinstance(oa, (list, tuple)) else [oa])
            for a, b in zip(ow, oa, strict=True):
                a, b = np.array(ca.densify(a)), np.array(ca.densify(b))
                if name == "nlp_hess_l":  # both upper triangles of the symmetric Hessian
                    a, b = np.triu(a + np.triu(a, 1).T), np.triu(b + np.triu(b, 1).T)
                np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * (1 + np.abs(b).max()), err_msg=name)


# -- the closed form ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_riccati_equals_full_pce(seed):
    problem, N, _ = random_problem(100 + seed)
    full = st.solve(problem, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    closed = st.solve(problem, N, method="riccati")
    assert closed.status == "closed_form" and closed.success
    assert_same_solution(closed, full, rtol=1e-8)


@pytest.mark.parametrize("make", [st.examples.cstr, st.examples.cstr_variance])
def test_riccati_equals_full_pce_on_paper_examples(make):
    problem = make()
    full = st.solve(problem, 60, method="pce", settings=st.Settings(ipopt=TIGHT))
    closed = st.solve(problem, 60, method="riccati")
    assert abs(closed.cost - full.cost) <= 1e-10 * abs(full.cost)
    assert_same_solution(closed, full, rtol=1e-8)


def test_riccati_middle_is_the_dare_and_lyapunov_limit():
    # x+ = A x + B u + w with an unstable A, weights on both fluctuations and the mean
    A = np.array([[1.2, 0.3], [0.0, 0.9]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.diag([1.0, 0.5]), np.array([[0.2]])
    problem = st.StochasticLQ(A, B, x0=[st.Normal(1.0, 0.2), st.Uniform(-0.5, 0.5)],
                              w=[st.Normal(0, 0.1), st.Uniform(-0.2, 0.2)], Q=Q, R=R,
                              variance=[st.Variance(state=1, weight=2.0)])
    N = 120
    sol = st.solve(problem, N, method="riccati")
    Qt = Q + 2.0 * np.diag([0.0, 1.0])
    P = sla.solve_discrete_are(A, B, Qt, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    W = np.diag([0.1 ** 2, 0.4 ** 2 / 12])
    Sigma = sla.solve_discrete_lyapunov(A - B @ K, W)
    k = N // 2
    np.testing.assert_allclose(sol.covariance(k)[:2, :2], Sigma, rtol=1e-9)
    # the gain acting on every fluctuation is the DARE gain: U_b = -K X_b for all b ≥ 1
    np.testing.assert_allclose(sol.U[k, :, 1:], -K @ sol.X[k, :, 1:], atol=1e-12)
    # the mean regulates to 0 (no linear terms, zero-mean noise) with the DARE gain of (Q, R)
    assert np.abs(sol.state_mean[k]).max() < 1e-9


@pytest.mark.parametrize("n,m,seed", [(1, 1, 0), (2, 1, 1), (2, 2, 2), (4, 2, 3), (6, 3, 4)])
def test_a_riccati_recursion_that_repeats_is_copied_exactly(n, m, seed):
    """With time-invariant weights the recursion copies its steps once it returns to a matrix it held
    (:func:`~stochtp.lq.riccati_pass`); the same weights given per step (no copying)
    must give the same gains, value matrices and ``R + B'PB`` bit for bit, and the gains the DARE's."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * 0.6
    B = rng.normal(size=(n, m))
    X = rng.normal(size=(n, n))
    Q, R, S = X @ X.T + 0.1 * np.eye(n), np.eye(m) * 0.5, np.zeros((n, m))
    N = 600
    copied = riccati_pass(A, B, Q, R, S, np.eye(n), N)
    stepped = riccati_pass(A, B, np.broadcast_to(Q, (N, n, n)), np.broadcast_to(R, (N, m, m)),
                           np.broadcast_to(S, (N, n, m)), np.eye(n), N)
    for a, b in zip(copied, stepped, strict=True):
        assert np.array_equal(a, b)
    P = sla.solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(copied[0][0], np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), rtol=1e-9, atol=1e-12)


def test_riccati_gains_match_scipy_dare_for_long_horizons():
    A, B = np.array([[2.0]]), np.array([[1.0]])
    K = riccati_pass(A, B, np.eye(1), np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)), 200)[0]
    P = sla.solve_discrete_are(A, B, np.eye(1), np.eye(1))
    assert np.isclose(K[0, 0, 0], (P / (1 + P))[0, 0] * 2, rtol=1e-12)
    assert np.isclose(K[-1, 0, 0], 0.0)  # no terminal weight: the last input does nothing


def test_stabilising_gain_for_zero_state_weight_is_the_minimum_energy_gain():
    K, P = stabilising_dare(np.array([[2.0]]), np.array([[1.0]]), np.zeros((1, 1)), np.eye(1), np.zeros((1, 1)))
    assert np.isclose(K[0, 0], 1.5) and np.isclose(P[0, 0], 3.0)  # P = 4P/(1+P): P = 3


# -- long horizons --------------------------------------------------------------------------------
def test_example1_N1000_via_moment_path_matches_dare_and_lyapunov(scalar_noise):
    A, B = np.array([[2.0]]), np.array([[1.0]])
    P = sla.solve_discrete_are(A, B, np.zeros((1, 1)), np.eye(1))
    K = np.linalg.solve(np.eye(1) + B.T @ P @ B, B.T @ P @ A)
    var_x = sla.solve_discrete_lyapunov(A - B @ K, np.array([[0.25]]))[0, 0]
    N = 1000
    sol = st.solve(scalar_noise, N, method="moment")
    assert sol.success
    assert abs(sol.state_variance[N // 2, 0] - var_x) < 1e-7  # = 1/3
    assert abs(sol.input_variance[N // 2, 0] - K[0, 0] ** 2 * var_x) < 1e-7  # = 0.75
    assert abs(sol.state_variance[N, 0] - 4 / 9) < 1e-6
    assert abs(sol.state_mean[N // 2, 0]) < 1e-6


# -- dispatch, parameters, warm starts, bad input -------------------------------------------------
def test_auto_picks_riccati_without_and_conic_with_chance_constraints(scalar_noise, cstr):
    free = st.solve(cstr, 10)
    assert free.stats["method"] == "riccati" and free.status == "closed_form"
    assert [(a.method, a.status, a.outcome) for a in free.stats["attempts"]] == \
        [("riccati", "closed_form", "accepted")]
    sol = st.solve(scalar_noise, 10)
    assert sol.stats["method"] == "conic" and sol.status == "Solved"
    (attempt,) = sol.stats["attempts"]  # one solver run: no fallback, no polish
    assert attempt.method == "conic" and attempt.outcome == "accepted" and attempt.status == "Solved"
    assert attempt.iterations == sol.stats["iterations"] > 0 and attempt.seconds > 0
    # the answer of "auto" is the optimum the independent NLP finds
    assert_same_solution(sol, st.solve(scalar_noise, 10, method="pce", settings=st.Settings(ipopt=TIGHT)), rtol=REF_RTOL,
                         cost_rtol=REF_COST_RTOL)
    explicit = st.solve(cstr, 10, method="pce")
    assert explicit.stats["method"] == "pce" and [a.method for a in explicit.stats["attempts"]] == ["pce"]


def test_moment_path_is_parametric_in_the_initial_mean_and_warm_starts(scalar_noise, monkeypatch):
    N = 15
    builds = []
    for x0 in (0.3, -0.8):
        full = st.solve(scalar_noise, N, method="pce", x0_mean=[x0], settings=st.Settings(ipopt=TIGHT))
        red = st.solve(scalar_noise, N, method="moment", x0_mean=[x0], settings=st.Settings(ipopt=TIGHT))
        assert_same_solution(red, full)
        nlp, built = compiled(scalar_noise, N, kind="moment", settings=st.Settings(ipopt=TIGHT))
        assert not built
        builds.append(nlp)
    assert builds[0] is builds[1]  # the second initial mean re-solves the same build
    # the warm start reaches the cached NLP with the size it accepts, and leads to the same optimum
    seen = []
    original = type(nlp).solve

    def spy(self, x0_mean=None, warm=None, **kw):
        seen.append((self, warm))
        return original(self, x0_mean, warm=warm, **kw)

    monkeypatch.setattr(type(nlp), "solve", spy)
    again = st.solve(scalar_noise, N, method="moment", x0_mean=[-0.8], settings=st.Settings(ipopt=TIGHT),
                     warm_start=red.stats["warm"])
    assert seen[0][0] is nlp and np.size(seen[0][1]["x"]) == nlp.nz
    np.testing.assert_array_equal(seen[0][1]["x"], red.stats["warm"]["x"])
    assert abs(again.cost - red.cost) < 1e-9 * red.cost


def test_riccati_path_with_x0_mean_equals_full_pce(cstr_variance):
    full = st.solve(cstr_variance, 30, method="pce", x0_mean=[0.2, 0.1], settings=st.Settings(ipopt=TIGHT))
    closed = st.solve(cstr_variance, 30, method="riccati", x0_mean=[0.2, 0.1])
    assert_same_solution(closed, full, rtol=1e-8)


def test_riccati_refuses_chance_constraints(scalar_noise):
    with pytest.raises(st.ProblemError, match="method: 'riccati'"):
        st.solve(scalar_noise, 5, method="riccati")
    with pytest.raises(st.ProblemError, match="method"):
        solve_riccati(scalar_noise, 5)


def test_unknown_method_and_kind_are_rejected(cstr):
    with pytest.raises(st.ProblemError, match="method"):
        st.solve(cstr, 5, method="newton")
    with pytest.raises(st.ProblemError, match="kind"):
        compiled(cstr, 5, kind="sdp")


def test_moment_path_reports_infeasibility_as_a_typed_error():
    # the input may not exceed ±0.1 with 80 % probability, but x+ = 2x + u + w needs more:
    # the mean cannot be held and the chance constraint on x breaks
    problem = st.examples.scalar_noise().replace(
        chance=[st.Chance(state="x", lower=-2, upper=2, prob=0.8), st.Chance(input="u", lower=-0.1, upper=0.1)])
    with pytest.raises(st.SolveError):
        st.solve(problem, 12, method="moment")


# -- the two forms of the chance constraints in the reduced NLP -----------------------------------
def test_std_variable_form_equals_full_pce_on_example1(scalar_noise):
    from stochtp.transcribe.moment import MomentTranscription

    N = 24
    full = st.solve(scalar_noise, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    nlp = MomentTranscription(scalar_noise, N, settings=st.Settings(ipopt=TIGHT), std_variables=True)
    raw = nlp.solve()
    assert raw.status == "Solve_Succeeded"
    X, U = raw.feedback.coefficients(nlp.problem, nlp.lifting)
    np.testing.assert_allclose(X, full.X, rtol=0, atol=1e-6 * (1 + np.abs(full.X).max()))
    np.testing.assert_allclose(U, full.U, rtol=0, atol=1e-6 * (1 + np.abs(full.U).max()))
    assert raw.gain_residual < 1e-6  # the certificate with the σ form's multipliers (V ≤ σ² rows)


@pytest.mark.parametrize("N", [4, 6, 7])
def test_moment_guess_keeps_the_mean_inside_the_bounds_on_short_horizons(scalar_noise, N):
    # Example 1 has no terminal weight: at N ≤ 7 the unconstrained mean is u = 0, x̄ = 2, 4, …, 2^N,
    # far outside |x| ≤ 2, and the squared form started there needed 178-291 iterations; started from
    # the stabilised mean it takes as many as at longer horizons
    full = st.solve(scalar_noise, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    sol = st.solve(scalar_noise, N, method="moment", settings=st.Settings(ipopt=TIGHT))
    assert_same_solution(sol, full)
    nlp, _ = compiled(scalar_noise, N, kind="moment", settings=st.Settings(ipopt=TIGHT))
    p = nlp.lifting.initial[:, 0]
    X, _ = nlp.coefficients(nlp._guess(p), p)
    assert np.abs(X[:, :, 0]).max() <= 2.0  # the start's mean E x(k) is inside |x| ≤ 2 at every step


def test_moment_path_retries_from_the_stabilising_dare():
    # a random problem of the property tests: two-sided state constraint active at k = 1; from the
    # unconstrained Riccati gains both forms of the reduced NLP end in a local minimum of the
    # infeasibility, from the stabilising DARE gain the squared form finds the full optimum
    A = np.array([[0.12779739592333433, -0.13427684585789368, 0.6509520647082669],
                  [0.10662481691059088, -0.5444765019145585, 0.3675401665114504],
                  [1.3254395689621417, 0.9626522546761077, -0.7153055945779538]])
    B = np.array([[-1.3288851319050832], [0.3403026903665572], [1.1755865357159327]])
    E = np.array([[-0.3661336773517258, -0.27212949142865495], [-0.15815007818457727, 0.2058152681870664],
                  [0.5212566847213388, -0.06426733147201713]])
    Q = np.array([[1.707394459754652, -0.02862531884834575, 0.18877471523608744],
                  [-0.02862531884834575, 1.3425213518188193, 0.259258811422715],
                  [0.18877471523608744, 0.259258811422715, 0.6741358853329227]])
    Qf = np.array([[1.648674045263001, -0.02764084184121521, 0.18228240793072154],
                   [-0.02764084184121521, 1.2963495900491222, 0.2503424272911054],
                   [0.18228240793072154, 0.2503424272911054, 0.6509511207436469]])
    x0 = st.MultivariateNormal([-1.184117966757189, -0.6617025720390349, -0.43643524714322124],
                               [[0.30855273283553813, 0.1606954316771665, -0.015101101761377966],
                                [0.1606954316771665, 0.19817689968642027, -0.055468782700349696],
                                [-0.015101101761377966, -0.055468782700349696, 0.08428417409353094]])
    w = [st.Normal(-0.07018811446637184, 0.07270542638667707),
         st.Chaos("hermite", [-0.029754643706529114, 0.06986961328189226, 0.02751918047301749])]
    problem = st.StochasticLQ(A, B, E, x0=x0, w=w, Q=Q, R=[[1.1660823044920936]],
                              q=[0.6729377118911523, 0.39065570035021374, 0.13222781516465176],
                              r=[-0.1569614072682139], Qf=Qf, qf=[0.7290103417684793, 0.9801291582249824, 0.9008174349330625],
                              variance=[st.Variance(state=2, weight=1.1588194879100029)],
                              chance=[st.Chance(state=2, lower=-1.3573873507871463, upper=0.552046323350116, prob=0.8)])
    N = 4
    nlp = MomentTranscription(problem, N)
    p = nlp.lifting.initial[:, 0]
    nlp.solver(x0=nlp._guess(p), p=p, lbg=nlp.lbg, ubg=nlp.ubg, lbx=nlp.lbx, ubx=nlp.ubx)
    # the first start alone fails (how, infeasibility or the iteration limit, moves with rounding in it)
    assert nlp.solver.stats()["return_status"] in ("Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded")
    full = st.solve(problem, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    sol = st.solve(problem, N, method="moment", settings=st.Settings(ipopt=TIGHT))
    assert_same_solution(sol, full)


def test_gain_certificate_sees_a_wrong_gain(scalar_noise):
    # Example 1: the chance constraint binds on most steps, so the optimal gains are the Riccati gains
    # of a multiplier-weighted LQ, far from the unconstrained ones; a gain moved by 10 % at one step
    # shows up in the residual at that size, the optimum's own residual is at the solver's tolerance
    from stochtp.transcribe.moment import MomentTranscription

    nlp = MomentTranscription(scalar_noise, 24, settings=st.Settings(ipopt=TIGHT))
    raw = nlp.solve()
    z, lam = raw.warm["x"], raw.warm["lam_g"]
    assert nlp.gain_residual(z, lam) < 1e-7
    K = nlp.gains(z)
    assert np.ptp(K[:20, 0, 0]) > 1e-3  # time-varying: the constraint multipliers shape the gains
    free = riccati_pass(scalar_noise.A, scalar_noise.B, *scalar_noise.fluctuation_weights, scalar_noise.Qf, 24)[0]
    assert np.abs(K[:20] - free[:20]).max() > 1e-2  # and they differ from the unconstrained Riccati gains
    bad = z.copy()
    bad[12 * nlp.block + scalar_noise.m] *= 1.1  # K(12), stored after ū(12)
    assert nlp.gains(bad)[12, 0, 0] == pytest.approx(1.1 * K[12, 0, 0])
    assert 0.02 < nlp.gain_residual(bad, lam) < 0.5
    assert nlp.gain_residual(z, np.zeros_like(lam)) > 1e-2  # without the multipliers: not the optimum's gains


class _FailsOnce:
    """A solver whose first run reports a failure (to exercise the fallback)."""

    def __init__(self, solver):
        self.solver, self.calls = solver, 0

    def __call__(self, **kw):
        self.calls += 1
        return self.solver(**kw)

    def stats(self):
        st_ = dict(self.solver.stats())
        if self.calls == 1:
            st_["return_status"] = "Restoration_Failed"
        return st_


def test_fallback_to_std_variables_when_the_squared_form_fails(scalar_noise):
    from stochtp.transcribe.moment import MomentTranscription

    N = 18
    full = st.solve(scalar_noise, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    nlp = MomentTranscription(scalar_noise, N, settings=st.Settings(ipopt=TIGHT))
    nlp.solver = _FailsOnce(nlp.solver)
    raw = nlp.solve()
    assert nlp._fallback is not None and nlp.solver.calls == 2  # σ form, then the polish
    assert raw.status == "Solve_Succeeded"
    X, _ = raw.feedback.coefficients(nlp.problem, nlp.lifting)
    np.testing.assert_allclose(X, full.X, rtol=0, atol=1e-7 * (1 + np.abs(full.X).max()))


def test_unstable_deterministic_start_with_the_bound_active_everywhere():
    # A = -1.45, deterministic X0, the lower bound active at every step (the squared form once
    # failed here from a poor initial guess)
    base, N, _ = random_problem(14)
    problem = base.replace(chance=[st.Chance(state=0, lower=-1.317016304568634, prob=0.8)])
    full = st.solve(problem, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    assert chance_margin(full, problem.chance_rows[0]).max() > -1e-6
    assert_same_solution(st.solve(problem, N, method="moment", settings=st.Settings(ipopt=TIGHT)), full)


def test_non_iid_noise_all_paths_agree():
    # periodic noise: the mean and the spread of W(k) change with k
    def noise(k):
        return [st.Normal(0.1 * (-1) ** k, 0.2 + 0.1 * (k % 3)), st.Uniform(-0.1 - 0.05 * (k % 2), 0.1)]

    A = np.array([[1.1, 0.2], [0.0, 0.7]])
    B = np.array([[0.0], [1.0]])
    base = st.StochasticLQ(A, B, x0=[st.Normal(0.5, 0.1), st.Uniform(-0.2, 0.2)], w=noise,
                           Q=np.eye(2), R=[[0.5]], q=[0.3, -0.2])
    N = 12
    full = st.solve(base, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    assert_same_solution(st.solve(base, N, method="riccati"), full, rtol=1e-8)
    y = full.X[1:, 0]
    upper = np.max(y[:, 0] + 2 * np.sqrt(np.sum(y[:, 1:] ** 2, axis=1))) - 0.1
    problem = base.replace(chance=[st.Chance(state=0, upper=upper, prob=0.8)])
    full = st.solve(problem, N, method="pce", settings=st.Settings(ipopt=TIGHT))
    assert chance_margin(full, problem.chance_rows[0]).max() > -1e-6  # active
    assert_same_solution(st.solve(problem, N, method="moment", settings=st.Settings(ipopt=TIGHT)), full)


def test_stabilising_gain_refuses_an_unstabilisable_pair():
    # x+ = 2x with no input acting on it: no gain stabilises it
    with pytest.raises(np.linalg.LinAlgError, match="stabilisable"):
        stabilising_dare(np.array([[2.0]]), np.zeros((1, 1)), np.eye(1), np.eye(1), np.zeros((1, 1)))
