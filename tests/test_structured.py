"""The structured interior-point method (``method="structured"``) against independent references.

* its two closed forms: the Jacobian of the output variances in the weights against central
  differences of the Riccati/Lyapunov passes, the mean's Green's matrix against a dense KKT solve
  of the mean's LQ problem;
* its certificate: the dual bound is below the conic optimum for any multipliers and weights
  (weak duality), and equal to it at the method's answer;
* its answers: equal to the conic path's optimum (Clarabel on the full PCE SOCP) to 1e-7 on the
  random family of the robustness issue, on the paper's examples, on the mass-spring-damper and on
  the scale benchmark's n = 6, N = 40 problem; never an accepted answer on an infeasible problem;
* its place in ``auto``'s chain, its failures (typed, recorded, followed by the next method) and its
  settings.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
from helpers.problems import msd_problem, random_problem
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as hst

import stochtp as st
from stochtp.solve import structured_seconds
from stochtp.transcribe import structured as S
from stochtp.transcribe.structured import method as structured_method

#: The Green's matrices kept to rounding (the closed forms' exactness); the method truncates them at
#: ``StructuredTuning.forgotten`` for its Newton steps only.
UNTRUNCATED = S.StructuredTuning.from_settings().replace(forgotten=1e-16)
FORGOTTEN = S.StructuredTuning.from_settings().forgotten

REL = 1e-7


def _relerr(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


@pytest.fixture(scope="module")
def family():
    """The random family of ``tests/test_conic.py``: (problem, N, kind, conic cost or None)."""
    out = []
    for seed in range(200):
        problem, N, kind = random_problem(seed)
        try:
            ref = st.solve(problem, N, method="conic").cost
        except st.InfeasibleError:
            ref = None
        out.append((seed, problem, N, kind, ref))
    return out


# -- the closed forms ---------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [1, 2, 5, 9, 22])
def test_variance_jacobian_equals_central_differences(seed):
    problem, N, _ = random_problem(seed)
    data = S.StructuredProblem(problem, N, options=UNTRUNCATED)
    rng = np.random.default_rng(seed)
    nu = rng.uniform(0.1, 2.0, data.p)
    H = S.variance_jacobian(data, nu)
    eps = 1e-6
    fd = np.empty_like(H)
    for j in range(data.p):
        e = np.zeros(data.p)
        e[j] = eps
        fd[:, j] = (data.fluctuations(nu + e)[0] - data.fluctuations(nu - e)[0]) / (2 * eps)
    assert np.abs(H - fd).max() <= 1e-6 * max(1.0, np.abs(H).max())
    assert np.allclose(H, H.T, atol=1e-12 * max(1.0, np.abs(H).max()))
    assert np.linalg.eigvalsh(H).max() <= 1e-10 * max(1.0, np.abs(H).max())  # ∂v/∂ν ≼ 0


@pytest.mark.parametrize("seed", [1, 4, 9, 22])
def test_the_fluctuation_pass_equals_the_generic_riccati_pass(seed):
    """The compiled Riccati and covariance passes of the fluctuations (:mod:`stochtp._kernels`)
    against :func:`~stochtp.lq.riccati_pass` with per-step weights ``Q̃ + ν c c'``
    and the covariance recursion written out, at random weights."""
    from stochtp.lq import riccati_pass

    problem, N, _ = random_problem(seed)
    data = S.StructuredProblem(problem, N)
    nu = np.random.default_rng(seed).uniform(0.0, 3.0, data.p)
    v, K, Acl, G, Sig, value = data.fluctuations(nu)
    n, Qt, Rt, St = problem.n, *problem.fluctuation_weights
    g = np.concatenate([data.c, data.d], axis=1)
    weight = np.zeros((N + 1, data.R))
    weight.ravel()[data.index] = nu
    Wk = np.einsum("kr,ri,rj->kij", weight, g, g)
    Kr, Gr, Pr = riccati_pass(problem.A, problem.B, Qt + Wk[:N, :n, :n], Rt + Wk[:N, n:, n:], St + Wk[:N, :n, n:],
                              problem.Qf + Wk[N, :n, :n], N)
    np.testing.assert_allclose(K, Kr, rtol=1e-10, atol=1e-10 * np.abs(Kr).max())
    np.testing.assert_allclose(G, Gr, rtol=1e-10, atol=1e-10 * np.abs(Gr).max())
    assert value == pytest.approx(float(np.einsum("kij,kij->", Pr, data.W)), rel=1e-10)
    cov = [data.W[0]]
    for k in range(N):
        cov.append(Acl[k] @ cov[-1] @ Acl[k].T + data.W[k + 1])
    np.testing.assert_allclose(Sig, np.array(cov), rtol=1e-12, atol=1e-12 * np.abs(Sig).max())
    chat = np.concatenate([data.c[None] - np.einsum("rm,kmn->krn", data.d, K), data.c[None]])
    np.testing.assert_allclose(v, np.einsum("kri,kij,krj->kr", chat, Sig, chat).ravel()[data.index], rtol=1e-10)


def _dense_mean(problem, N, lifting, linear):
    """The mean's LQ problem with extra linear terms, by one dense KKT solve (no Riccati)."""
    n, m = problem.n, problem.m
    nz = (N + 1) * n + N * m
    Hq = np.zeros((nz, nz))
    g = np.zeros(nz)
    ix = lambda k: slice(k * n, (k + 1) * n)  # noqa: E731
    iu = lambda k: slice((N + 1) * n + k * m, (N + 1) * n + (k + 1) * m)  # noqa: E731
    for k in range(N):
        Hq[ix(k), ix(k)] += 2 * problem.Q
        Hq[iu(k), iu(k)] += 2 * problem.R
        Hq[ix(k), iu(k)] += 2 * problem.S
        Hq[iu(k), ix(k)] += 2 * problem.S.T
        g[ix(k)] += problem.q + linear[0][k]
        g[iu(k)] += problem.r + linear[1][k]
    Hq[ix(N), ix(N)] += 2 * problem.Qf
    g[ix(N)] += problem.qf + linear[0][N]
    dist = lifting.noise_mean @ problem.E.T
    Aeq = np.zeros(((N + 1) * n, nz))
    beq = np.zeros((N + 1) * n)
    Aeq[:n, ix(0)] = np.eye(n)
    beq[:n] = lifting.initial[:, 0]
    for k in range(N):
        rows = slice((k + 1) * n, (k + 2) * n)
        Aeq[rows, ix(k + 1)] = np.eye(n)
        Aeq[rows, ix(k)] = -problem.A
        Aeq[rows, iu(k)] = -problem.B
        beq[rows] = dist[k]
    kkt = np.block([[Hq, Aeq.T], [Aeq, np.zeros((Aeq.shape[0], Aeq.shape[0]))]])
    z = np.linalg.solve(kkt, np.concatenate([-g, beq]))[:nz]
    return z[:(N + 1) * n].reshape(N + 1, n), z[(N + 1) * n:].reshape(N, m)


@pytest.mark.parametrize("seed", [1, 3, 6, 10])
def test_mean_response_equals_a_dense_kkt_solve(seed):
    problem, N, _ = random_problem(seed)
    data = S.StructuredProblem(problem, N)
    shat = np.random.default_rng(seed).normal(size=data.p)
    x, u = _dense_mean(problem, N, data.lifting, data._linear_terms(shat))
    y_dense = data.mean_outputs(x, u)
    size = max(1.0, np.abs(y_dense).max())
    # the truncated Green's matrix the Newton steps use is within its truncation of the response
    assert np.abs(data.y0 - data.G @ shat - y_dense).max() <= 10 * FORGOTTEN * size
    exact = S.StructuredProblem(problem, N, options=UNTRUNCATED)  # kept to rounding: the closed form itself
    assert np.allclose(exact.y0 - exact.G @ shat, y_dense, atol=1e-9 * size)
    xs, us = data.mean_trajectory(shat)
    assert np.allclose(xs, x, atol=1e-9 * max(1.0, np.abs(x).max()))


@pytest.mark.parametrize("n,m,N", [(6, 2, 60), (10, 4, 100)])
def test_the_truncated_variance_jacobian_is_within_its_truncation(n, m, N):
    """The Jacobian the Newton steps use, its columns dropped at √forgotten, differs from the closed
    form kept to rounding (itself checked against central differences above) by at most 10·forgotten of
    √(H_ii H_jj) in every entry (measured: 3e-4 and 1.5e-4)."""
    problem = _bench_scale().scale_problem(n, m, 0)
    nu = np.random.default_rng(n).random(S.StructuredProblem(problem, N).p) * 0.1
    data = S.StructuredProblem(problem, N)
    H = data.variance_jacobian(*data.fluctuations(nu)[1:5])
    exact = S.StructuredProblem(problem, N, options=UNTRUNCATED)
    H_exact = exact.variance_jacobian(*exact.fluctuations(nu)[1:5]).toarray()
    scale = np.sqrt(np.outer(np.abs(np.diag(H_exact)), np.abs(np.diag(H_exact))))
    assert H.band < exact.variance_jacobian(*exact.fluctuations(nu)[1:5]).band  # it does truncate
    assert np.all(np.abs(H.toarray() - H_exact) <= 10 * FORGOTTEN * scale)


@pytest.mark.parametrize("make,N", [
    (lambda: st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)]), 300),
    (lambda: _bench_scale().scale_problem(10, 4, 0), 150),
])
def test_the_closed_loops_memory_predicts_the_band_of_the_greens_matrix(make, N):
    """:func:`memory_steps` (the DARE loop's spectral radius) against the band the truncation of
    ``G`` actually keeps, in steps."""
    problem = make()
    data = S.StructuredProblem(problem, N)
    kept = data.G_band / data.R
    assert abs(kept - S.memory_steps(problem)) <= 0.15 * kept


@pytest.mark.parametrize("p,band,banded", [(40, 3, True), (40, 3, False), (60, 11, True), (7, 6, True)])
def test_the_newton_system_in_band_storage_equals_a_dense_solve(p, band, banded):
    """The interleaved band factorisation against ``numpy.linalg.solve`` of the block matrix written
    out densely, on random symmetric band matrices with held rows; a second system written into the
    first one's band storage (as the iterates reuse it) solves as its own dense matrix."""
    rng = np.random.default_rng(p + band)
    offset = np.abs(np.subtract.outer(np.arange(p), np.arange(p)))

    def band_matrix():
        X = rng.normal(size=(p, p))
        return np.where(offset <= band, X + X.T, 0.0)

    buffer = None
    for _ in range(2):
        G, H = band_matrix(), band_matrix()
        J, a, r12, r21, r22, b, e2 = (rng.normal(size=p) for _ in range(7))
        fixed = rng.random(p) < 0.2
        K = H * J[None, :] + np.diag(b)
        M = np.block([[np.eye(p) + a[:, None] * G, r12[:, None] * K],
                      [r21[:, None] * G, r22[:, None] * K + np.diag(e2)]])
        M[p + np.flatnonzero(fixed)] = 0.0
        M[p + np.flatnonzero(fixed), p + np.flatnonzero(fixed)] = 1.0
        rhs = rng.normal(size=2 * p)
        newton = S.NewtonSystem(S.BandMatrix.from_dense(G, band), S.BandMatrix.from_dense(H, band), J, band,
                                a, r12, r21, r22, b, e2, fixed, buffer, band_fraction=10.0 if banded else 0.0)
        assert newton.banded is banded
        assert np.allclose(newton.solve(rhs), np.linalg.solve(M, rhs), rtol=1e-9, atol=1e-9)
        if banded:
            assert buffer is None or newton.buffer is buffer
            buffer = newton.buffer


@hsettings(max_examples=30, deadline=None)
@given(p=hst.integers(1, 30), band=hst.integers(0, 12), draw=hst.integers(0, 2 ** 31 - 1))
def test_a_band_matrix_acts_as_its_dense_matrix(p, band, draw):
    """:class:`BandMatrix` products and column scaling against the dense matrix."""
    rng = np.random.default_rng(draw)
    offset = np.abs(np.subtract.outer(np.arange(p), np.arange(p)))
    X = np.where(offset <= band, rng.normal(size=(p, p)), 0.0)
    M = S.BandMatrix.from_dense(X, band)
    x, J = rng.normal(size=p), rng.normal(size=p)
    assert np.array_equal(M.toarray(), X)
    np.testing.assert_allclose(M @ x, X @ x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(M.scale_columns(J).toarray(), X * J[None, :], rtol=1e-15, atol=0)


# -- the certificate --------------------------------------------------------------------------------

@hsettings(max_examples=25, deadline=None)
@given(seed=hst.sampled_from([1, 5, 9, 13, 17, 25]), draw=hst.integers(0, 2 ** 31 - 1),
       spread=hst.floats(-3.0, 3.0))
def test_dual_bound_never_exceeds_the_conic_optimum(seed, draw, spread):
    """Weak duality: any multipliers and weights give a lower bound on the optimum."""
    problem, N, _ = random_problem(seed)
    ref = _conic_cost(seed)
    data = S.StructuredProblem(problem, N)
    rng = np.random.default_rng(draw)
    mu = rng.exponential(10.0 ** spread, data.side_out.size)
    nu = rng.exponential(10.0 ** spread, data.p)
    assert S.dual_bound(data, mu, nu) <= ref + 1e-9 * max(1.0, abs(ref))


_CONIC: dict = {}


def _conic_cost(seed: int) -> float:
    if seed not in _CONIC:
        problem, N, _ = random_problem(seed)
        _CONIC[seed] = st.solve(problem, N, method="conic").cost
    return _CONIC[seed]


# -- the answers -------------------------------------------------------------------------------------

def test_structured_equals_conic_on_the_random_family(family):
    """Every accepted answer equals the conic optimum to 1e-7 (its means and variances to 1e-5);
    no infeasible problem yields one; the method converges on at least 95 % of the feasible ones
    (measured: 148 of 150)."""
    solved, feasible, wrong, failed = 0, 0, [], []
    for seed, problem, N, _, ref in family:
        feasible += ref is not None
        try:
            sol = st.solve(problem, N, method="structured")
        except st.InfeasibleError:
            assert ref is None, f"seed {seed}: a false infeasibility claim"
            continue
        except st.SolveError as exc:
            assert exc.status in {"MaxIterations", "InsufficientProgress", "NumericalError", "check_failed"}
            if ref is not None:
                failed.append(seed)
            continue
        assert ref is not None, f"seed {seed}: an answer to an infeasible problem"
        solved += 1
        if _relerr(sol.cost, ref) > REL:
            wrong.append((seed, sol.cost, ref))
        gap = sol.stats["check"]["duality_gap"]
        assert gap <= 1e-7
        assert sol.cost - gap * max(1.0, abs(sol.cost)) <= ref + 1e-9 * max(1.0, abs(ref))  # the bound holds
    assert not wrong
    assert solved >= 0.95 * feasible, f"converged on {solved} of {feasible} (failed: {failed})"


def test_moments_equal_the_conic_path():
    for seed in (1, 9, 18, 26):
        problem, N, _ = random_problem(seed)
        a = st.solve(problem, N, method="structured")
        b = st.solve(problem, N, method="conic")
        scale = max(1.0, float(np.abs(b.state_mean).max()))
        assert np.abs(a.state_mean - b.state_mean).max() <= 1e-5 * scale
        assert np.abs(a.input_variance - b.input_variance).max() <= 1e-5 * max(1.0, float(b.input_variance.max()))


@pytest.mark.parametrize("make,N", [
    (lambda: st.examples.motivating(), 20),
    (lambda: st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)]), 40),
    (lambda: st.examples.four_tank(), 15),
    (lambda: st.examples.four_tank(), 40),
    (lambda: msd_problem(), 20),
])
def test_structured_equals_conic_on_the_paper_examples(make, N):
    problem = make()
    ref = st.solve(problem, N, method="conic")
    sol = st.solve(problem, N, method="structured")
    assert _relerr(sol.cost, ref.cost) <= REL
    assert sol.stats["method"] == "structured" and sol.stats["check"]["duality_gap"] <= 1e-7


def test_where_structured_does_not_converge_auto_still_returns_the_optimum():
    """The paper's Example 2 (x+ = 2x + u + w, no state cost): from the runaway unconstrained spread the
    iteration stalls; ``auto`` records the failed attempt and the conic path solves it."""
    problem = st.examples.scalar_noise()
    with pytest.raises(st.SolveError) as info:
        st.solve(problem, 24, method="structured")
    assert info.value.status in {"MaxIterations", "InsufficientProgress"}
    ref = st.solve(problem, 24, method="conic")
    sol = st.solve(problem, 24, settings=st.Settings(auto={"structured_first_above": 0.0, "structured_min_states": 1}))
    assert [a.method for a in sol.stats["attempts"]][0] == "structured"
    # it fails by its own tests, or first runs out of the budget auto gives it (stochtp.solve.MIN_BUDGET here)
    assert sol.stats["attempts"][0].outcome in {"failed", "budget"}
    assert _relerr(sol.cost, ref.cost) <= 1e-9


@pytest.mark.parametrize("seed", [2, 38, 42, 114])
def test_an_input_at_the_apex_of_its_cone(seed):
    """Problems of the family with an input whose optimal spread is zero at some steps (the apex of its
    cone, where its weight has no finite value)."""
    problem, N, _ = random_problem(seed)
    ref = st.solve(problem, N, method="conic")
    assert float(np.sqrt(ref.input_variance).min()) < 1e-6  # the reference sits at the apex
    sol = st.solve(problem, N, method="structured")
    assert _relerr(sol.cost, ref.cost) <= REL


@pytest.mark.parametrize("seed", [6, 110, 139, 186])
def test_the_apex_rung_holds_runaway_inputs_at_their_apex(seed, monkeypatch):
    """Where both interior-point runs stall with input weights running away, the apex rung holds those
    inputs at the apex of their cones, releases those whose dual pair shows a nonzero spread, and solves
    the rest: its answer equals conic's, certified."""
    problem, N, _ = random_problem(seed)
    ref = st.solve(problem, N, method="conic")
    calls = []
    original = structured_method.interior_point

    def spy(data, options, record, **run):
        calls.append(run.get("forced") is not None)
        return original(data, options, record, **run)

    monkeypatch.setattr(structured_method, "interior_point", spy)
    sol = st.solve(problem, N, method="structured")
    held = calls.index(True)  # the ladder's runs (the coarse and the plain first run, the line search) stall
    assert held >= 3 and not any(calls[:held]) and all(calls[held:])
    assert _relerr(sol.cost, ref.cost) <= REL
    assert sol.stats["check"]["duality_gap"] <= 1e-7


def test_where_the_coarse_first_run_fails_the_plain_run_starts_afresh(monkeypatch):
    """The first run's Newton steps use Jacobians truncated at ``forgotten_early`` while far from
    feasible; where that run fails (here: made to), the next run is the plain one from the start, not from
    the coarse run's iterate, and it converges to conic's optimum."""
    problem, N, _ = random_problem(2)
    ref = st.solve(problem, N, method="conic")
    calls = []
    original = structured_method.interior_point

    def spy(data, options, record, **run):
        calls.append((run.get("coarse_start", False), run.get("start") is None))
        if run.get("coarse_start"):
            original(data, options.replace(max_iter=3), record, **run)  # raises
        return original(data, options, record, **run)

    monkeypatch.setattr(structured_method, "interior_point", spy)
    sol = st.solve(problem, N, method="structured")
    assert calls == [(True, True), (False, True)]
    assert _relerr(sol.cost, ref.cost) <= REL


@pytest.mark.parametrize("seed", [30, 82])
def test_a_fresh_start_in_the_unweighted_curvature_solves_what_the_first_start_does_not(seed, monkeypatch):
    """Problems whose input rows the numerical scaling rescales: from the first start (weights scaled by
    the curvature under small weights of a fixed size, which depends on the units of the outputs) both runs
    stall; the fresh start scaled by the curvature without weights converges to conic's optimum."""
    problem, N, _ = random_problem(seed)
    ref = st.solve(problem, N, method="conic")
    calls = []
    original = structured_method.interior_point

    def spy(data, options, record, **run):
        calls.append(run.get("free_curvature", False))
        return original(data, options, record, **run)

    monkeypatch.setattr(structured_method, "interior_point", spy)
    sol = st.solve(problem, N, method="structured")
    assert calls[-1] and not any(calls[:-1]) and len(calls) >= 3
    assert _relerr(sol.cost, ref.cost) <= REL
    assert sol.stats["check"]["duality_gap"] <= 1e-7


def test_the_scale_benchmark_problem_with_n_6_and_N_40():
    """The issue's own case: n = 6, N = 40, two-sided chance constraints on two states and an input."""
    problem = _bench_scale().scale_problem(6, 2, 0)
    ref = st.solve(problem, 40, method="conic")
    sol = st.solve(problem, 40, method="structured")
    assert _relerr(sol.cost, ref.cost) <= REL


def test_the_gap_is_not_driven_below_what_the_certificate_needs(monkeypatch):
    """n = 10, m = 4, N = 20 of the scale benchmark: where the complementarity gap is let collapse to
    1e-16 ahead of the residuals (measured: 40 iterations) the Newton steps stop reducing them; with
    the gap held at what the certificate needs it converges in one run of at most 20 iterations, to
    the conic optimum."""
    problem = _bench_scale().scale_problem(10, 4, 0)
    runs, real = [], structured_method.interior_point

    def spy(*args, **kwargs):
        runs.append(len(args[2]))
        return real(*args, **kwargs)

    monkeypatch.setattr(structured_method, "interior_point", spy)
    sol = st.solve(problem, 20, method="structured")
    assert len(runs) == 1 and sol.stats.iterations <= 20
    ref = st.solve(problem, 20, method="conic")
    assert _relerr(sol.cost, ref.cost) <= REL


# -- the chain, failures and settings ----------------------------------------------------------------

def _bench_scale():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("bench_scale", Path(__file__).parents[1] / "benchmarks" / "bench_scale.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_auto_runs_structured_first_where_the_conic_path_is_slow():
    problem = _bench_scale().scale_problem(6, 2, 0)
    predicted = importlib.import_module("stochtp.solve").conic_seconds(problem, 30)
    assert 0.25 < predicted <= 2.0  # structured first, no moment attempt
    sol = st.solve(problem, 30)
    first = sol.stats["attempts"][0]
    assert first.method == "structured" and first.outcome == "accepted"
    # neither the structured method nor the ipm (predicted slower than the conic path): the conic path alone
    off = st.solve(problem, 30, settings=st.Settings(auto={"structured_first_above": math.inf,
                                                           "ipm_time": (0.0, 0.0, 1e9)}))
    assert {a.method for a in off.stats["attempts"]} == {"conic"}
    assert _relerr(sol.cost, off.cost) <= REL
    few = st.examples.four_tank()  # four states: no structured attempt
    assert "structured" not in {a.method for a in st.solve(few, 30).stats["attempts"]}


def test_a_structured_attempt_that_does_not_converge_is_recorded_and_followed():
    problem = msd_problem()
    cramped = st.Settings(structured={"max_iter": 2, "retry_line_search": False},
                          auto={"structured_first_above": 0.0, "structured_min_states": 1})
    with pytest.raises(st.SolveError) as info:
        st.solve(problem, 30, method="structured", settings=cramped)
    assert info.value.status == "MaxIterations"
    sol = st.solve(problem, 30, settings=cramped)
    outcomes = [(a.method, a.status, a.outcome) for a in sol.stats["attempts"]]
    assert outcomes[0] == ("structured", "MaxIterations", "failed")
    assert outcomes[-1][0] == "conic" and outcomes[-1][2] == "accepted"


def test_infeasible_problems_are_certified_by_the_conic_path_after_a_structured_attempt(family):
    seed, problem, N, *_ = next(f for f in family if f[4] is None and f[3] == "infeasible")
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(problem, N, settings=st.Settings(auto={"structured_first_above": 0.0, "structured_min_states": 1}))
    methods = [a.method for a in info.value.attempts]
    assert methods[0] == "structured" and methods[-1] == "conic"


def test_the_certificate_rejects_an_answer_off_the_optimum(monkeypatch):
    """A law moved off the optimum with the same dual bound fails the duality-gap check."""
    true = S.solve_structured

    def shifted(*args, **kwargs):
        raw = true(*args, **kwargs)
        law = raw.feedback
        raw.feedback = type(law)(K=law.K * 1.05, x_mean=law.x_mean, u_mean=law.u_mean)
        return raw

    monkeypatch.setattr(importlib.import_module("stochtp.methods"), "solve_structured", shifted)
    problem, N, _ = random_problem(9)
    with pytest.raises(st.SolveError) as info:
        st.solve(problem, N, method="structured")
    assert info.value.status == "check_failed"


def test_more_outputs_than_allowed_is_declined():
    problem = st.examples.scalar_noise()
    with pytest.raises(st.SolveError) as info:
        st.solve(problem, 50, method="structured", settings=st.Settings(structured={"max_outputs": 10}))
    assert info.value.status == "TooLarge"


def test_a_structured_run_stops_at_its_time_limit():
    problem = _bench_scale().scale_problem(10, 4, 0)
    with pytest.raises(st.SolveError) as info:
        st.solve(problem, 100, method="structured", settings=st.Settings(structured={"max_seconds": 0.05}))
    assert info.value.status == "TimeLimit"


def test_auto_stops_a_failing_structured_attempt_at_its_budget():
    """Example 2, where the structured method does not converge, allowed 10 000 iterations without a
    stall test: ``auto`` stops it once the call has taken the conic path's predicted time (at least
    ``MIN_BUDGET``), and the conic path answers."""
    problem = st.examples.scalar_noise()
    sol = st.solve(problem, 24, settings=st.Settings(structured={"max_iter": 10_000, "stall": 10_000},
                                                     auto={"structured_first_above": 0.0,
                                                           "structured_min_states": 1}))
    first = sol.stats["attempts"][0]
    assert (first.method, first.status, first.outcome) == ("structured", "TimeLimit", "budget")
    solve_module = importlib.import_module("stochtp.solve")
    budget = max(solve_module.conic_seconds(problem, 24), solve_module.MIN_BUDGET)
    assert structured_seconds(problem, 24) < budget and first.budget <= budget
    assert _relerr(sol.cost, st.solve(problem, 24, method="conic").cost) <= 1e-9


@pytest.mark.parametrize("fields,match", [
    ({"structured": {"tl": 1e-9}}, "unknown option 'tl'"),
    ({"structured": {"max_iter": 0}}, "max_iter"),
    ({"structured": {"line_search": "yes"}}, "line_search"),
    ({"structured": {"gap_tol": -1.0}}, "gap_tol"),
    ({"structured": {"max_seconds": 0.0}}, "max_seconds"),
    ({"auto": {"moment_time": 6.3e-6}}, r"moment_time.*2 finite numbers \(r, s\)"),
    ({"auto": {"moment_time": (6.5e-6, -1.0)}}, "moment_time"),
])
def test_structured_options_are_validated(fields, match):
    with pytest.raises(st.ProblemError, match=match):
        st.Settings(**fields)


def test_no_chance_constraints_is_a_problem_error():
    with pytest.raises(st.ProblemError, match="structured"):
        S.StructuredProblem(st.examples.cstr_variance(), 10)


def test_a_singular_riccati_pass_of_the_weights_is_a_typed_failure_and_auto_certifies():
    """On an infeasible member of the family the weights run away until a Riccati pass of the
    structured method meets a singular R + B'PB: a ``SolveError`` with status ``NumericalError`` (not a
    bare ``LinAlgError``), after which ``auto`` certifies the infeasibility by the ipm."""
    from helpers.family import member

    m = member("infeasible-delay-716")
    assert m.feasible is False
    with pytest.raises(st.SolveError) as info:
        st.solve(m.problem, m.N, method="structured")
    assert info.value.status == "NumericalError" and not isinstance(info.value, st.InfeasibleError)
    with pytest.raises(st.InfeasibleError) as info:
        st.solve(m.problem, m.N)
    assert info.value.certificate is not None
    assert [a.method for a in info.value.attempts][-1] == "ipm"
