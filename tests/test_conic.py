"""The conic path against an independent reference on 200 random problems of the kinds users write.

Every problem is solved by ``method="auto"`` (the conic path where chance constraints are present)
and by an independent cvxpy formulation of the same causal PCE SOCP (:mod:`reference_socp`):
equal optima to 1e-6 (relative), and infeasibility exactly where the reference finds it, always
as an :class:`~stochtp.InfeasibleError` backed by a certificate or by the data.  The NLP paths are
compared on a subset: they may refuse a point (``SolveError``) but never return a wrong optimum
and never call a feasible problem infeasible.
"""

from __future__ import annotations

import numpy as np
import pytest

import stochtp as st
from stochtp.transcribe.conic import Certificate

from reference_socp import reference

KINDS = ("loose", "near", "tight", "infeasible")
SEEDS = range(200)
BLOCKS = 10


def random_problem(seed: int, N: int | None = None):
    """A random problem, its horizon (drawn from 3..8 unless given) and its kind (how its bounds
    sit against the unconstrained spread)."""
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    n, m = int(rng.integers(1, 6)), int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.5, 1.25) / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    G = rng.normal(size=(n, n))
    Q = G @ G.T / n + 0.1 * np.eye(n)
    R = np.diag(rng.uniform(0.1, 2.0, size=m))
    x0 = [st.Normal(float(rng.normal()), float(rng.uniform(0.01, 0.3))) if rng.random() < 0.7
          else st.Uniform(float(v) - 0.2, float(v) + 0.2) for v in rng.normal(size=n)]
    w = [st.Normal(0.0, float(rng.uniform(0.01, 0.2))) if rng.random() < 0.8
         else st.Uniform(-0.2, 0.2) for _ in range(n)]
    N = int(rng.integers(3, 9)) if N is None else int(N)
    base = st.StochasticLQ(A, B, x0=x0, w=w, Q=Q, R=R, Qf=Q)
    free = st.solve(base, N)
    chances = []
    for _ in range(int(rng.integers(1, 3))):
        on_input = rng.random() < 0.5
        index = int(rng.integers(0, m if on_input else n))
        two = rng.random() < 0.5
        sides = "both" if two else ("upper" if rng.random() < 0.5 else "lower")
        probe = st.Chance(input=index, lower=-1.0, upper=1.0, prob=0.9) if two else \
            st.Chance(input=index, upper=1.0, prob=0.9)
        lam = probe.tightening
        y = free.U[:, index] if on_input else free.X[1:, index]  # k = 0 of a state is data
        mean, std = y[:, 0], np.sqrt(np.sum(y[:, 1:] ** 2, axis=1))
        hi, lo = float((mean + lam * std).max()), float((mean - lam * std).min())
        spread = max(hi - lo, 1e-3)
        cut = {"loose": -0.2, "near": rng.uniform(-0.005, 0.01), "tight": rng.uniform(0.1, 0.3),
               "infeasible": rng.uniform(0.6, 1.2)}[kind]
        upper = hi - cut * spread if sides != "lower" else None
        lower = lo + cut * spread if sides != "upper" else None
        if lower is not None and upper is not None and lower >= upper:
            lower, upper = upper - 1e-3 * spread, upper
        if not on_input:  # the initial distribution must meet a state constraint
            y0 = free.X[0, index]
            m0, s0 = y0[0], np.sqrt(np.sum(y0[1:] ** 2))
            if upper is not None:
                upper = max(upper, m0 + lam * s0 + 1e-3)
            if lower is not None:
                lower = min(lower, m0 - lam * s0 - 1e-3)
            if lower is not None and upper is not None and lower >= upper:
                continue
        target = {"input": index} if on_input else {"state": index}
        chances.append(st.Chance(**target, lower=lower, upper=upper, prob=0.9))
    if kind == "infeasible":  # inputs that can hardly act: the state constraint cannot be steered into
        for j in range(m):
            u = free.U[:, j, 0]
            chances.append(st.Chance(input=j, lower=-0.02 * float(np.abs(u).max()) - 1e-6,
                                     upper=0.02 * float(np.abs(u).max()) + 1e-6, prob=0.9))
    if not chances:
        chances.append(st.Chance(input=0, lower=-10.0, upper=10.0, prob=0.9))
    return base.replace(chance=chances), N, kind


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
