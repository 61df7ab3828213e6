"""The test family (:mod:`helpers.family`) against the independent cvxpy reference (:mod:`reference_socp`).

The fast suite checks a seeded selection of small members that spans every regime of the family
(:data:`helpers.family.SELECTION`): every method of :data:`METHODS` must return the reference optimum to
``1e-7`` (relative to ``max(1, |cost|)``) where the reference is optimal, and raise ``st.InfeasibleError``
where it is infeasible, with a certificate (the conic path's) or, for a band narrower than the noise of one
step, the check of the data.  The family's own claims are checked against the reference too: a member with a
witness is feasible, a member proved infeasible is infeasible, and the bounds of a random member bind (the
optimum costs more than the unconstrained one, where the unconstrained optimum violates them).

Adding a method is adding it to :data:`METHODS`.  ``KNOWN`` marks the (member, method) pairs that fail
with today's code, as non-strict expected failures with the reason: once a method passes there, its entries go.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from helpers.family import BINDINGS, INPUT_COSTS, LAWS, OPEN_LOOPS, choose_selection, family, member, selection, subset
from reference_socp import reference

import stochtp as st

RTOL = 1e-7
#: The statuses of an ``InfeasibleError`` raised by the checks of the data before any solver runs.
DATA_STATUSES = ("infeasible_initial", "infeasible_noise", "infeasible_constraints")

#: The methods checked on the selection.
METHODS = ["conic", "auto", "structured", "ipm"]

_STALLS = ("the reduced structured method, which has no convergence guarantee, stops with InsufficientProgress "
           "short of the optimum (method='ipm', the conic IPM, converges)")
_NO_CERTIFICATE = ("the reduced structured method cannot certify infeasibility: it stops with InsufficientProgress "
                   "(method='ipm' certifies it)")

#: (member, method) pairs where a method fails by design, as non-strict expected failures; those of the
#: structured method run in the slow suite (each takes up to a few seconds to fail).
KNOWN = {
    ("pinned-900-N12", "structured"): _STALLS,
    ("random-053", "structured"): _STALLS,
    ("tanks3-first-N10", "structured"): _STALLS,
    ("quadrotor-N12", "structured"): "the reduced structured method stops at its iteration limit "
                                     "(MaxIterations; method='ipm' converges)",
    ("infeasible-delay-707", "structured"): _NO_CERTIFICATE,
    ("infeasible-delay-710", "structured"): _NO_CERTIFICATE,
    ("infeasible-input-limited-702", "structured"): _NO_CERTIFICATE,
    ("infeasible-input-limited-705", "structured"): _NO_CERTIFICATE,
}


def _cases():
    out = []
    for name in selection():
        for method in METHODS:
            marks = []
            if (name, method) in KNOWN:
                marks.append(pytest.mark.xfail(strict=False, reason=KNOWN[(name, method)]))
                if method == "structured":
                    marks.append(pytest.mark.slow)
            out.append(pytest.param(name, method, marks=marks, id=f"{name}-{method}"))
    return out


@functools.cache
def _reference(name: str):
    m = member(name)
    return reference(m.fresh(), m.N)


@pytest.mark.parametrize("name, method", _cases())
def test_member_matches_the_reference(name, method):
    m = member(name)
    status, ref_cost = _reference(name)
    assert status in ("optimal", "infeasible"), f"{name}: the reference returned {status!r}"
    if status == "infeasible":
        with pytest.raises(st.InfeasibleError) as info:
            st.solve(m.fresh(), m.N, method=method)
        exc = info.value
        if m.tags.get("infeasible") in ("delay", "input-limited"):  # the data alone do not show these
            assert getattr(exc, "certificate", None) is not None, f"{name}: no certificate ({exc.status})"
        else:  # a certificate, or the check of the data
            assert getattr(exc, "certificate", None) is not None or exc.status in DATA_STATUSES, (name, exc.status)
        return
    sol = st.solve(m.fresh(), m.N, method=method)
    assert abs(sol.cost - ref_cost) <= RTOL * max(1.0, abs(ref_cost)), (name, method, sol.cost, ref_cost)


@pytest.mark.parametrize("name", selection())
def test_family_claims_hold_for_the_reference(name):
    m = member(name)
    status, ref_cost = _reference(name)
    if m.feasible is True:
        assert status == "optimal", f"{name}: {m.reason}, but the reference says {status}"
    elif m.feasible is False:
        assert status == "infeasible", f"{name}: {m.reason}, but the reference says {status}"
    if m.binds and status == "optimal":
        free = st.solve(m.fresh().replace(chance=()), m.N, method="riccati").cost
        assert ref_cost > free * (1 + 1e-9) + 1e-12, f"{name}: the bounds do not bind"


def test_selection_spans_every_regime():
    chosen = [member(n) for n in selection()]
    tags = lambda key: {m.tags.get(key) for m in chosen}  # noqa: E731
    rand = [m for m in chosen if m.kind == "random"]
    assert {(m.tags["open_loop"], m.tags["inputs"], m.tags["binding"]) for m in rand} >= \
        {(a, b, c) for a in OPEN_LOOPS for b in INPUT_COSTS for c in BINDINGS}
    assert tags("sides") >= {"one", "two", "mixed"} and tags("on") >= {"states", "inputs", "both"}
    assert {m.tags["noise"] for m in chosen} >= set(LAWS)
    assert {m.tags["rule"] for m in chosen} == {"cantelli", "gaussian"}
    assert "all" in tags("outputs")
    assert sum(m.feasible is False for m in chosen) >= 3
    assert sum(bool(m.tags.get("apex")) for m in chosen) >= 3
    assert all(m.size == "small" for m in chosen)


def test_family_plans_cover_the_regimes():
    members = family()
    assert len(members) >= 200
    assert len({m.name for m in members}) == len(members)
    assert {m.tags["open_loop"] for m in members} == set(OPEN_LOOPS)
    assert {m.tags["inputs"] for m in members} == set(INPUT_COSTS)
    assert {m.tags["binding"] for m in members} == set(BINDINGS)
    assert {m.tags["noise"] for m in members} == set(LAWS)
    assert min(m.n for m in members) == 2 and max(m.n for m in members) >= 50
    assert min(m.N for m in members) == 10 and max(m.N for m in members) >= 900
    assert all(1 <= m.m <= max(1, round(m.n / 3)) or m.kind != "random" for m in members)
    assert {m.tags.get("infeasible") for m in members if m.kind == "infeasible"} == {"noise", "delay", "input-limited"}
    assert {m.kind for m in members if m.tags.get("apex")} >= {"inventory", "quadrotor", "thermal", "tanks", "pinned"}


def test_members_are_reproducible():
    from helpers.family import random_member

    a, b = random_member(7).problem, random_member(7).problem
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B)
    assert [(c.lower, c.upper) for c in a.chance] == [(c.lower, c.upper) for c in b.chance]


@pytest.mark.slow
def test_selection_is_the_rule():
    assert choose_selection() == selection()


@pytest.mark.slow
def test_sizes_of_the_whole_family():
    members = family()
    sizes = [m.size for m in members]
    assert {"small", "medium", "large"} <= set(sizes)
    assert sizes.count("small") + sizes.count("medium") > sizes.count("large")
    assert len(subset("small")) == sizes.count("small")
    assert sum(m.feasible is False for m in members) >= 15


def _bench():
    from pathlib import Path

    from conftest import load_script

    return load_script(Path(__file__).resolve().parents[1] / "benchmarks" / "bench_fastpath.py", "bench_fastpath")


def _rows():
    """A synthetic results table: two members, every method."""
    base = {"n": 10, "m": 3, "N": 400, "size": "large", "kind": "random"}
    rows = []
    for name, feasible, outs in (
            ("a", True, {"riccati": ("solved", 1.0, 0.1, 0), "conic": ("solved", 2.0, 5.0, 20),
                         "structured": ("solved", 2.0 + 1e-9, 0.5, 25), "auto": ("solved", 2.0, 0.8, 25)}),
            ("b", False, {"riccati": ("solved", 1.0, 0.1, 0), "conic": ("infeasible", np.nan, 1.0, 10),
                          "structured": ("failed", np.nan, 3.0, 300), "auto": ("infeasible", np.nan, 4.0, 10)})):
        for method, (outcome, cost, secs, its) in outs.items():
            rows.append({**base, "member": name, "feasible": feasible, "method": method, "outcome": outcome,
                         "cost": cost, "seconds": secs, "iterations": its})
    return rows


def test_fastpath_summary_counts_and_ratios():
    bench = _bench()
    df = bench.derive(__import__("pandas").DataFrame(_rows()))
    s = bench.summarise(df).set_index("method")
    assert s.loc["structured", "share_converged"] == 1.0 and s.loc["structured", "share_certified"] == 0.0
    assert s.loc["conic", "share_certified"] == 1.0 and s.loc["auto", "certified"] == 1
    assert s.loc["structured", "max_cost_rel_err"] == pytest.approx(0.5e-9)
    assert s.loc["structured", "max_ratio_to_riccati_n10_N400"] == pytest.approx(5.0)
    # auto against the fastest single method that solved: structured's 0.5 s on member a
    assert s.loc["auto", "max_ratio_to_fastest"] == pytest.approx(1.6)
    assert s.loc["structured", "median_iterations"] == 25


def test_fastpath_page_is_generated_from_the_summary(tmp_path):
    from pathlib import Path

    import pandas as pd
    from conftest import load_script

    pages = load_script(Path(__file__).resolve().parents[1] / "docs" / "make_benchmark_pages.py", "pages_fastpath")
    bench = _bench()
    df = bench.derive(pd.DataFrame(_rows()))
    df.to_csv(tmp_path / "fastpath_before.csv", index=False)
    bench.summarise(df).to_csv(tmp_path / "fastpath_before_summary.csv", index=False)
    text = pages.fastpath_page(tmp_path, pages.Plots(tmp_path))
    assert "## Before the rewrite" in text and "## Now" not in text
    assert "| structured | 1 | 1 | 100 % | 1 | 0 | 0 % |" in text
    assert "have not been generated yet" in pages.fastpath_page(tmp_path / "none", pages.Plots(tmp_path))
