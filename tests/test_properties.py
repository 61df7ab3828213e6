"""Property-based and differential tests on random problems (hypothesis).

Random problems: dimensions 1–4, stable and unstable ``A``, Gaussian / uniform / beta /
gamma / chaos noise, deterministic, independent and correlated Gaussian initial states,
with and without active chance constraints.  Each is checked against something that does
not share stochtp's code path:

* the Monte Carlo moments of the realised closed loop (sampled germs, the real system);
* the backward Riccati recursion (``affine_riccati`` in conftest) where no chance
  constraint applies, with the noise moments taken from ``scipy.stats``;
* the same problem in scaled coordinates (state and input scaled by factors 1e-3 … 1e3);
* the convex SOCP (``conic``, Clarabel), the reference of the other solution methods
  (``pce``, ``moment``, ``riccati``): equal optima, or a refusal (``SolveError``) that is never
  a claim of infeasibility;
* invariants: adding a constraint or raising ``prob`` never lowers the cost; every
  coefficient on a germ not yet realised is exactly zero.

Hypothesis runs derandomized (fixed examples, no database), so CI is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from conftest import affine_riccati, realise_closed_loop
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs
from scipy import stats

import stochtp as st
from stochtp.methods import METHODS

PROFILE = settings(deadline=None, derandomize=True, database=None, print_blob=True,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

NOISE_KINDS = ("normal", "uniform", "beta", "gamma", "chaos")
X0_KINDS = ("deterministic", "independent", "mvnormal")
TIGHT = {"tol": 1e-10, "bound_relax_factor": 0.0}
CHANCE_MODES = ("none", "state_upper", "state_lower", "state_two_sided", "input")
#: Against the conic reference: equal optima to REF_COST (relative cost).  Clarabel meets the
#: optimal cost to ~1e-9; on a flat optimum the moments are fixed only to about its square root
#: (measured up to 9e-5 relative to the variable's own scale on 600 random problems), hence REF_MOMENTS.
REF_COST, REF_MOMENTS = 1e-7, 2e-4
#: Share of feasible random problems an NLP may refuse (SolveError) for its test still to pass.
MAX_REFUSED = 0.2
#: ... and the conic path (Clarabel "AlmostSolved", or a point 1e-9 outside a cone: measured on
#: 7 of 3000 random chance-constrained problems).
MAX_REFERENCE_REFUSED = 0.05


def reference_method(problem: st.StochasticLQ) -> str:
    """The reference method: the convex SOCP with chance constraints (the NLPs may refuse a
    point at the apex of a cone), the full PCE NLP without."""
    return "conic" if problem.chance_rows else "pce"


def some_answer(problem: st.StochasticLQ, N: int) -> st.Solution:
    """The reference method's solution, or, where it refuses (never with a claim of
    infeasibility: the problems here are feasible), the other exact method's."""
    first = reference_method(problem)
    try:
        return st.solve(problem, N, method=first)
    except st.SolveError as exc:
        assert_refusal(exc, first)
    return st.solve(problem, N, method="pce" if first == "conic" else "conic")


def assert_refusal(exc: st.SolveError, method: str) -> None:
    """A method's failure on a feasible problem: a plain refusal with a status, never a claim of
    infeasibility (the reference solved the problem)."""
    assert not isinstance(exc, st.InfeasibleError), f"{method} claims a feasible problem infeasible: {exc}"
    assert exc.status and exc.attempts and exc.attempts[0].method == method, (exc.status, exc.attempts)


# --- random problems as plain parameters (so that tests can transform them) ----------------------

def law(kind: str, params: tuple, f: float = 1.0):
    """The stochtp distribution of ``f · D`` and its mean and variance from scipy.stats."""
    if kind == "deterministic":
        (v,) = params
        return st.Deterministic(v * f), v * f, 0.0
    if kind == "normal":
        m, s = params
        ref = stats.norm(m * f, s * f)
        return st.Normal(m * f, s * f), ref.mean(), ref.var()
    if kind == "uniform":
        lo, hi = params
        ref = stats.uniform(lo * f, (hi - lo) * f)
        return st.Uniform(lo * f, hi * f), ref.mean(), ref.var()
    if kind == "beta":
        a, b, lo, hi = params
        ref = stats.beta(a, b, loc=lo * f, scale=(hi - lo) * f)
        return st.Beta(a, b, lo * f, hi * f), ref.mean(), ref.var()
    if kind == "gamma":
        shape, scale, loc = params
        ref = stats.gamma(shape, loc=loc * f, scale=scale * f)
        return st.Gamma(shape, scale * f, loc * f), ref.mean(), ref.var()
    if kind == "chaos":  # c0 + c1 ξ + c2 (ξ² − 1)/√2, ξ ~ N(0, 1): mean c0, variance c1² + c2²
        c0, c1, c2 = params
        return st.Chaos("hermite", [c0 * f, c1 * f, c2 * f]), c0 * f, (c1 ** 2 + c2 ** 2) * f ** 2
    raise AssertionError(kind)


def random_law(kind: str, rng: np.random.Generator, size: float):
    if kind == "normal":
        return (rng.normal(0, 0.3 * size), size * rng.uniform(0.3, 1.0))
    if kind == "uniform":
        lo = rng.normal(0, 0.3 * size)
        return (lo, lo + size * rng.uniform(0.5, 2.0))
    if kind == "beta":
        lo = rng.normal(0, 0.3 * size)
        return (rng.uniform(0.5, 4), rng.uniform(0.5, 4), lo, lo + size * rng.uniform(1.0, 3.0))
    if kind == "gamma":
        return (rng.uniform(0.5, 4), size * rng.uniform(0.2, 0.5), -size * rng.uniform(0, 1))
    if kind == "chaos":
        return (rng.normal(0, 0.3 * size), size * rng.uniform(0.2, 0.7), size * rng.uniform(-0.4, 0.4))
    raise AssertionError(kind)


@dataclass
class Spec:
    """A random problem's parameters (numbers only)."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    q: np.ndarray
    r: np.ndarray
    Qf: np.ndarray
    qf: np.ndarray
    x0: list  # [(kind, params)] per state, or [("mvnormal", (mean, cov))]
    w: list  # [(kind, params)] per noise component
    N: int
    variance: list = field(default_factory=list)  # [(state index, weight)]
    chance: list = field(default_factory=list)  # [(what, index, lower, upper, prob)]
    seed: int = 0
    unstable: bool = False

    @property
    def n(self):
        return self.A.shape[0]

    @property
    def m(self):
        return self.B.shape[1]

    def x0_moments(self, D=None):
        D = np.ones(self.n) if D is None else D
        if self.x0[0][0] == "mvnormal":
            mean, cov = self.x0[0][1]
            return st.MultivariateNormal(D * mean, cov * np.outer(D, D)), D * mean, cov * np.outer(D, D)
        laws = [law(k, p, d) for (k, p), d in zip(self.x0, D, strict=True)]
        return [d for d, _, _ in laws], np.array([mu for _, mu, _ in laws]), np.diag([v for _, _, v in laws])

    def w_moments(self):
        laws = [law(k, p) for k, p in self.w]
        return [d for d, _, _ in laws], np.array([mu for _, mu, _ in laws]), np.diag([v for _, _, v in laws])

    def problem(self, Dx=None, Du=None, chance=None) -> st.StochasticLQ:
        """The problem in coordinates ``x' = Dx x``, ``u' = Du u`` (the same problem)."""
        Dx = np.ones(self.n) if Dx is None else np.asarray(Dx, float)
        Du = np.ones(self.m) if Du is None else np.asarray(Du, float)
        iX, iU = np.diag(1 / Dx), np.diag(1 / Du)
        x0, _, _ = self.x0_moments(Dx)
        w, _, _ = self.w_moments()
        rows = []
        for what, i, lo, hi, prob in (self.chance if chance is None else chance):
            f = Dx[i] if what == "state" else Du[i]
            kw = {what: i}
            rows.append(st.Chance(**kw, lower=None if lo is None else lo * f, upper=None if hi is None else hi * f,
                                  prob=prob))
        var = [st.Variance(state=i, weight=wt / Dx[i] ** 2) for i, wt in self.variance]
        return st.StochasticLQ(np.diag(Dx) @ self.A @ iX, np.diag(Dx) @ self.B @ iU, np.diag(Dx) @ self.E,
                               x0=x0, w=w, Q=iX @ self.Q @ iX, R=iU @ self.R @ iU, S=iX @ self.S @ iU,
                               q=self.q / Dx, r=self.r / Du, Qf=iX @ self.Qf @ iX, qf=self.qf / Dx,
                               variance=var, chance=rows)


@hs.composite
def specs(draw, max_n: int = 4, x0_kinds=X0_KINDS, noise_kinds=NOISE_KINDS, variance=True):
    seed = draw(hs.integers(0, 2 ** 32 - 1))
    n = draw(hs.integers(1, max_n))
    m = draw(hs.integers(1, 2))
    nw = draw(hs.integers(1, n))
    unstable = draw(hs.booleans())
    kinds = [draw(hs.sampled_from(noise_kinds)) for _ in range(nw)]
    x0_kind = draw(hs.sampled_from(x0_kinds))
    N = draw(hs.integers(2, 6))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    rho = rng.uniform(1.05, 1.6) if unstable else rng.uniform(0.2, 0.95)
    A *= rho / max(np.abs(np.linalg.eigvals(A)).max(), 1e-9)
    B = rng.choice([-1.0, 1.0], size=(n, m)) * rng.uniform(0.3, 1.5, size=(n, m))  # every state actuated
    E = rng.normal(size=(n, nw)) * 0.5
    L = rng.normal(size=(n + m, n + m)) * 0.5
    J = L @ L.T + np.diag(np.r_[rng.uniform(0.05, 1, n), rng.uniform(0.2, 1.5, m)])
    Q, S, R = J[:n, :n], J[:n, n:] * rng.choice([0.0, 1.0]), J[n:, n:]
    Qf = Q * rng.uniform(0, 3)
    q, r, qf = rng.normal(0, 0.5, n), rng.normal(0, 0.5, m), rng.normal(0, 0.5, n)
    if x0_kind == "deterministic":
        x0 = [("deterministic", (float(v),)) for v in rng.normal(0, 1, n)]
    elif x0_kind == "independent":
        x0 = [(k, random_law(k, rng, 0.3)) for k in rng.choice(NOISE_KINDS, n)]
    else:
        G = rng.normal(size=(n, n)) * 0.3
        x0 = [("mvnormal", (rng.normal(0, 1, n), G @ G.T + 0.01 * np.eye(n)))]
    w = [(k, random_law(k, rng, 0.2)) for k in kinds]
    var = [(int(rng.integers(n)), float(rng.uniform(0.1, 3)))] if variance and rng.random() < 0.4 else []
    return Spec(A, B, E, Q, R, S, q, r, Qf, qf, x0, w, N, var, [], seed, unstable)


def fresh_std(spec: Spec, i: int) -> float:
    """Std of (E W)_i: what no causal input can remove from x_i(k+1)."""
    _, _, wcov = spec.w_moments()
    return float(np.sqrt((spec.E @ wcov @ spec.E.T)[i, i]))


def with_chance(spec: Spec, mode: str, rng: np.random.Generator, prob: float = 0.8) -> Spec:
    """Add one chance constraint of the given mode that is feasible by construction (and, for
    state constraints, usually active: the bound cuts the unconstrained tightened peak).

    Feasibility: every state is actuated (``e_i'B ≠ 0``), so ``U(k-1)`` can set the mean of
    ``x_i(k)`` and cancel all of its fluctuation but the fresh noise; a bound that ``X0``
    satisfies at ``k = 0`` and, if two-sided, is wider than ``2λ·std(fresh noise)`` can be met.
    An input bound admitting ``u = 0`` is met by ``u = 0``.
    """
    if mode == "none":
        return spec
    if mode == "input":
        j = int(rng.integers(spec.m))
        b = float(rng.uniform(0.2, 1.5))
        lo, hi = [(-b, b), (None, b), (-b, None)][int(rng.integers(3))]
        return replace(spec, chance=[("input", j, lo, hi, prob)])
    i = int(rng.integers(spec.n))
    _, mu0, cov0 = spec.x0_moments()
    base = st.solve(spec.problem(), spec.N)
    mean, sd = base.state_mean[1:, i], np.sqrt(base.state_variance[1:, i])
    two_sided = mode == "state_two_sided"
    lam = st.Chance(state=i, lower=-1.0 if two_sided else None, upper=1.0, prob=prob).tightening
    s0 = float(np.sqrt(cov0[i, i]))
    if mode == "state_lower":  # mirror: a lower bound below the unconstrained tightened trough
        edge0, peak = mu0[i] - lam * s0, float(np.min(mean - lam * sd))
        bound = edge0 - rng.uniform(0.3, 0.8) * max(edge0 - peak, 0.0) - 0.05
        return replace(spec, chance=[("state", i, bound, None, prob)])
    edge0, peak = mu0[i] + lam * s0, float(np.max(mean + lam * sd))
    upper = edge0 + rng.uniform(0.2, 0.7) * max(peak - edge0, 0.0) + 0.05
    if not two_sided:
        return replace(spec, chance=[("state", i, None, upper, prob)])
    width = max(upper - (mu0[i] - lam * s0) + 0.05, 2.4 * lam * fresh_std(spec, i))
    return replace(spec, chance=[("state", i, upper - width, upper, prob)])


def relative_gap(a, b, floor=1e-9):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), floor))


def moment_gap(sol, ref, Dx=None, Du=None):
    """Largest difference of the mean and the std of each variable, relative to that variable's
    largest |mean| or std (the solution's accuracy on the scale of the variable itself).  Moments,
    not coefficients: a correlated Gaussian X0 has a basis that rotates with the coordinates."""
    Dx = np.ones(sol.problem.n) if Dx is None else Dx
    Du = np.ones(sol.problem.m) if Du is None else Du
    gaps = []
    for mean, var, rmean, rvar, D in ((sol.state_mean, sol.state_variance, ref.state_mean, ref.state_variance, Dx),
                                      (sol.input_mean, sol.input_variance, ref.input_mean, ref.input_variance, Du)):
        m, s, rm, rs = mean / D, np.sqrt(var) / D, rmean, np.sqrt(rvar)
        size = np.maximum(np.abs(rm).max(axis=0), rs.max(axis=0))
        diff = np.maximum(np.abs(m - rm).max(axis=0), np.abs(s - rs).max(axis=0))
        gaps.append(np.max(diff / np.maximum(size, 1e-12)))
    return float(max(gaps))


def record(rec, key, value, **extra):
    entry = rec.setdefault(key, {"problems": 0, "worst": 0.0})
    entry["problems"] += 1
    entry["worst"] = max(entry["worst"], float(value))
    for k, v in extra.items():
        entry[k] = entry.get(k, 0) + v


# --- PCE vs Monte Carlo of the realised closed loop ----------------------------------------------

@settings(PROFILE, max_examples=40)
@given(spec=specs(), mode=hs.sampled_from(CHANCE_MODES))
def test_pce_moments_match_monte_carlo(spec, mode, reliability_record):
    rng = np.random.default_rng(spec.seed)
    spec = with_chance(spec, mode, rng)
    sol = some_answer(spec.problem(), spec.N)
    n_s = 20_000
    x, u = realise_closed_loop(sol, n_s, seed=spec.seed % 1000)
    z = 5.0  # per comparison; over all examples together a false alarm has probability < 1e-3
    worst = 0.0
    for Vs, mean, var in ((x, sol.state_mean, sol.state_variance), (u, sol.input_mean, sol.input_variance)):
        emp_mean, emp_var = Vs.mean(axis=0), Vs.var(axis=0, ddof=1)
        se_mean = np.sqrt(var / n_s)
        m4 = ((Vs - emp_mean) ** 4).mean(axis=0)
        se_var = np.sqrt(np.maximum(m4 - emp_var ** 2, 0) / n_s)
        tiny = 1e-9 * (1 + np.abs(mean))
        assert np.all(np.abs(emp_mean - mean) <= z * se_mean + tiny)
        assert np.all(np.abs(emp_var - var) <= z * se_var + tiny)
        with np.errstate(divide="ignore", invalid="ignore"):
            zs = np.r_[np.where(se_mean > 0, np.abs(emp_mean - mean) / se_mean, 0).ravel(),
                       np.where(se_var > 0, np.abs(emp_var - var) / se_var, 0).ravel()]
        worst = max(worst, float(zs.max()))
    record(reliability_record, "pce_vs_monte_carlo", worst, samples=n_s)


# --- PCE vs the Riccati recursion (no chance constraints) -----------------------------------------

@settings(PROFILE, max_examples=60)
@given(spec=specs())
def test_pce_matches_riccati_closed_form(spec, reliability_record):
    P = spec.problem()
    sol = st.solve(P, spec.N, method="pce")
    _, mu0, cov0 = spec.x0_moments()
    _, wmean, wcov = spec.w_moments()
    cost, xm, um, xv, uv = affine_riccati(spec.A, spec.B, spec.E, spec.Q, spec.R, spec.S, spec.q, spec.r,
                                          spec.Qf, spec.qf, spec.N, mu0, cov0, wmean, wcov,
                                          fluct=P.fluctuation_weights)
    gaps = [abs(sol.cost - cost) / max(abs(cost), 1.0), relative_gap(sol.state_mean, xm),
            relative_gap(sol.input_mean, um), relative_gap(sol.state_variance, xv),
            relative_gap(sol.input_variance, uv)]
    assert max(gaps) < 1e-6, gaps
    record(reliability_record, "pce_vs_riccati_recursion", max(gaps))


# --- scaling invariance ----------------------------------------------------------------------------

@settings(PROFILE, max_examples=40)
@given(spec=specs(max_n=3), mode=hs.sampled_from(CHANCE_MODES),
       log_dx=hs.lists(hs.floats(-3, 3), min_size=3, max_size=3),
       log_du=hs.lists(hs.floats(-3, 3), min_size=2, max_size=2))
def test_scaling_the_state_scales_the_solution(spec, mode, log_dx, log_du, reliability_record):
    rng = np.random.default_rng(spec.seed)
    spec = with_chance(spec, mode, rng)
    Dx, Du = 10.0 ** np.array(log_dx[:spec.n]), 10.0 ** np.array(log_du[:spec.m])
    # a tight IPOPT tolerance and no relaxation of the constraint bounds (IPOPT's default relaxes
    # them by 1e-8 in absolute terms, which moves the optimum by ~1e-6 at small scales), so that
    # what is compared is the formulation, not where IPOPT stopped
    ref = st.solve(spec.problem(), spec.N, method="pce", settings=st.Settings(ipopt=TIGHT))
    sol = st.solve(spec.problem(Dx, Du), spec.N, method="pce", settings=st.Settings(ipopt=TIGHT))
    gaps = [abs(sol.cost - ref.cost) / max(abs(ref.cost), 1.0), moment_gap(sol, ref, Dx, Du)]
    assert gaps[0] < 1e-9 and gaps[1] < 1e-7, gaps
    record(reliability_record, "pce_vs_pce_in_scaled_coordinates", max(gaps))


# --- monotonicity of the cost ------------------------------------------------------------------------

@settings(PROFILE, max_examples=25)
@given(spec=specs(max_n=3), mode=hs.sampled_from(CHANCE_MODES[1:]))
def test_adding_a_constraint_never_lowers_the_cost(spec, mode, reliability_record):
    rng = np.random.default_rng(spec.seed)
    free = st.solve(spec.problem(), spec.N, method="pce")
    constrained = st.solve(with_chance(spec, mode, rng).problem(), spec.N, method="pce")
    assert constrained.cost >= free.cost - 1e-7 * max(1.0, abs(free.cost))
    active = constrained.cost > free.cost + 1e-6 * max(1.0, abs(free.cost))
    record(reliability_record, "adding_a_constraint", 0.0, active=int(active))


@settings(PROFILE, max_examples=25)
@given(spec=specs(max_n=3), probs=hs.lists(hs.floats(0.5, 0.97), min_size=3, max_size=3, unique=True))
def test_raising_prob_never_lowers_the_cost(spec, probs, reliability_record):
    rng = np.random.default_rng(spec.seed)
    probs = sorted(probs)
    # one upper bound on one state, placed against the strictest level so that all are feasible
    tight = with_chance(spec, "state_upper", rng, prob=probs[-1])
    what, i, lo, hi, _ = tight.chance[0]
    costs = [st.solve(spec.problem(chance=[(what, i, lo, hi, p)]), spec.N, method="pce").cost for p in probs]
    assert all(b >= a - 1e-7 * max(1.0, abs(a)) for a, b in zip(costs, costs[1:], strict=False)), costs
    record(reliability_record, "raising_prob", 0.0, active=int(costs[-1] > costs[0] * (1 + 1e-6) + 1e-9))


# --- causality -----------------------------------------------------------------------------------------

@settings(PROFILE, max_examples=30)
@given(spec=specs(), mode=hs.sampled_from(CHANCE_MODES))
def test_every_coefficient_is_causal(spec, mode, reliability_record):
    rng = np.random.default_rng(spec.seed)
    sol = some_answer(with_chance(spec, mode, rng).problem(), spec.N)
    lf = sol.lifting
    for k in range(spec.N + 1):
        assert np.all(sol.X[k][:, lf.birth > k] == 0)
        if k < spec.N:
            assert np.all(sol.U[k][:, lf.birth > k] == 0)
    # pathwise: redrawing the germs of W(j), j ≥ k, leaves U(0..k) and X(0..k) unchanged
    germs = [g.family.sample(64, rng) for g in lf.germs]
    k = int(rng.integers(spec.N))
    redrawn = [g.family.sample(64, rng) if t >= k else z for g, z, t in zip(lf.germs, germs, lf.germ_time, strict=True)]
    U1 = np.einsum("kib,sb->ski", sol.U, lf.germ_values(germs))
    U2 = np.einsum("kib,sb->ski", sol.U, lf.germ_values(redrawn))
    np.testing.assert_array_equal(U1[:, :k + 1], U2[:, :k + 1])
    record(reliability_record, "causality", 0.0)


# --- the other solution methods against the conic path -----------------------------------------------

@pytest.mark.parametrize("method", ["pce", "moment", "riccati"])
def test_other_methods_match_the_conic_path(method, reliability_record):
    if method not in METHODS:
        pytest.skip(f"method {method!r} is not available in this build")
    refused, solved, unreferenced = [], [], []

    @settings(PROFILE, max_examples=40)
    @given(spec=specs(), mode=hs.sampled_from(CHANCE_MODES if method != "riccati" else ("none",)))
    def compare(spec, mode):
        rng = np.random.default_rng(spec.seed)
        P = with_chance(spec, mode, rng).problem()
        try:
            ref = st.solve(P, spec.N, method="conic")
        except st.SolveError as exc:  # counted below; no reference to compare with
            assert_refusal(exc, "conic")
            unreferenced.append(f"seed {spec.seed}, {mode}: {exc.status}")
            return
        assert ref.status == "Solved" and ref.stats["method"] == "conic"
        try:
            sol = st.solve(P, spec.N, method=method)
        except st.SolveError as exc:  # the reference solved it: a refusal of this method, counted
            assert_refusal(exc, method)
            refused.append(f"seed {spec.seed}, {mode}: {exc.status}")
            record(reliability_record, f"{method}_vs_conic", 0.0, failed=1)
            return
        gaps = [abs(sol.cost - ref.cost) / max(abs(ref.cost), 1.0), moment_gap(sol, ref)]
        assert gaps[0] < REF_COST and gaps[1] < REF_MOMENTS, gaps
        solved.append(mode)
        record(reliability_record, f"{method}_vs_conic", max(gaps), failed=0)

    compare()
    total = len(refused) + len(solved)
    assert len(refused) <= MAX_REFUSED * total, f"{method} refused {len(refused)} of {total}: {refused[:5]}"
    assert len(unreferenced) <= MAX_REFERENCE_REFUSED * (total + len(unreferenced)), unreferenced
    if method != "riccati":
        assert any(mode != "none" for mode in solved)  # chance-constrained problems were compared


def test_auto_method_answers_every_feasible_problem(reliability_record):
    unchecked, refused = [], []

    @settings(PROFILE, max_examples=30)
    @given(spec=specs(), mode=hs.sampled_from(CHANCE_MODES))
    def answer(spec, mode):
        rng = np.random.default_rng(spec.seed)
        P = with_chance(spec, mode, rng).problem()
        expected = "conic" if P.chance_rows else "riccati"
        try:
            sol = st.solve(P, spec.N)  # "auto" answers a feasible problem
        except st.SolveError as exc:  # or refuses it honestly, rarely (counted below)
            assert not isinstance(exc, st.InfeasibleError), exc
            assert exc.status and exc.attempts[-1].method == expected, exc.attempts
            refused.append(f"seed {spec.seed}, {mode}: {exc.status}")
            return
        assert sol.stats["method"] == expected
        attempts = sol.stats["attempts"]  # every solver run, the accepted one last
        assert (attempts[-1].method, attempts[-1].outcome) == (expected, "accepted")
        assert all(a.outcome == "failed" for a in attempts[:-1]), attempts
        # against the independent NLPs (IPOPT): the full PCE NLP, else the moment NLP, where they answer
        for method in ("pce", "moment"):
            try:
                ref = st.solve(P, spec.N, method=method)
                break
            except st.SolveError as exc:
                assert_refusal(exc, method)
        else:
            unchecked.append(f"seed {spec.seed}, {mode}")
            record(reliability_record, "auto_vs_nlp", 0.0, unchecked=1)
            return
        gaps = [abs(sol.cost - ref.cost) / max(abs(ref.cost), 1.0), moment_gap(sol, ref)]
        assert gaps[0] < REF_COST and gaps[1] < REF_MOMENTS, gaps
        record(reliability_record, "auto_vs_nlp", max(gaps), unchecked=0)

    answer()
    assert len(refused) <= MAX_REFERENCE_REFUSED * 30, refused
    assert len(unchecked) <= MAX_REFUSED * 30, unchecked
