"""Every method on a random family of user problems, against an independent reference.

The family is the one of the test suite (``tests/helpers/problems.py``): 1–5 states, 1–3 inputs, one
or two input or state chance constraints, one- or two-sided, with bounds loose, near activation,
tight, or infeasible (inputs that can hardly act), here at horizons N = 10 and 20.  Each problem is
solved cold (a fresh problem object, nothing cached) by ``auto``, ``conic``, ``pce``, ``moment``
and by the same causal SOCP written independently in cvxpy + Clarabel (``tests/reference_socp.py``),
the reference.  Per method: the counts of answers that are right (the reference optimum to 1e-6,
or an ``InfeasibleError`` where the reference is infeasible), wrongly infeasible, failed
(``SolveError``), and off (a solution whose cost is off, or a solution of an infeasible problem);
and the median time ratio to ``conic`` and to cvxpy on the same problem.  The NLP paths get an
IPOPT wall-time limit of 60 s per solve (a solve that hits it counts as failed).

Also the mass-spring-damper of ``tests/helpers/problems.py`` (input and position chance constraints)
at N = 20, 30, 45: ``auto``, ``conic`` and cvxpy + Clarabel, build + solve, median of 3.

Writes ``results/robust.csv`` (one row per problem and method), ``results/robust_summary.csv`` and
``results/robust_trial.csv``.

Usage::

    python benchmarks/bench_robust.py [problems per horizon, default 40]
    python benchmarks/bench_robust.py --trial      # the mass-spring-damper only
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

import stochtp as st

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent / "tests"))
from helpers.problems import (  # noqa: E402
    msd_problem,
    random_problem,
)
from reference_socp import reference  # noqa: E402

METHODS = ("auto", "conic", "pce", "moment")
NLP_LIMIT = {"max_wall_time": 60.0}


def run(problem, N, method):
    settings = st.Settings(ipopt=NLP_LIMIT) if method in ("pce", "moment") else None
    t0 = time.perf_counter()
    try:
        sol = st.solve(problem.replace(), N, method=method, settings=settings)
        return "solved", sol.cost, time.perf_counter() - t0, ""
    except st.InfeasibleError as exc:
        return "infeasible", np.nan, time.perf_counter() - t0, exc.status
    except st.SolveError as exc:
        return "failed", np.nan, time.perf_counter() - t0, exc.status


def verdict(outcome, cost, ref_status, ref_cost):
    if ref_status == "infeasible":
        return {"infeasible": "right", "failed": "failed", "solved": "off"}[outcome]
    if outcome == "infeasible":
        return "wrongly_infeasible"
    if outcome == "failed":
        return "failed"
    return "right" if abs(cost - ref_cost) <= 1e-6 * max(1.0, abs(ref_cost)) else "off"


def main(count: int = 40) -> None:
    rows = []
    for N in (10, 20):
        for seed in range(count):
            problem, _, kind = random_problem(seed, N)
            t0 = time.perf_counter()
            ref_status, ref_cost = reference(problem.replace(), N)
            ref_s = time.perf_counter() - t0
            if ref_status not in ("optimal", "infeasible"):
                print(f"N={N} seed={seed}: reference {ref_status}, skipped", flush=True)
                continue
            rows.append({"N": N, "seed": seed, "kind": kind, "n": problem.n, "m": problem.m, "method": "cvxpy",
                         "outcome": "solved" if ref_status == "optimal" else "infeasible", "verdict": "right",
                         "cost": ref_cost, "seconds": ref_s, "status": ref_status})
            for method in METHODS:
                outcome, cost, secs, status = run(problem, N, method)
                rows.append({"N": N, "seed": seed, "kind": kind, "n": problem.n, "m": problem.m, "method": method,
                             "outcome": outcome, "verdict": verdict(outcome, cost, ref_status, ref_cost),
                             "cost": cost, "seconds": secs, "status": status})
            print(N, seed, kind, [(r["method"], r["verdict"], round(r["seconds"], 3)) for r in rows[-5:]], flush=True)
    df = pd.DataFrame(rows)
    RESULTS.mkdir(exist_ok=True)
    df.to_csv(RESULTS / "robust.csv", index=False)
    print(summarise(df).to_string(index=False))


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    """Counts per method and horizon, and median time ratios to conic and to cvxpy."""
    wide = df.pivot_table(index=["N", "seed"], columns="method", values="seconds")
    out = []
    for (N, method), part in df.groupby(["N", "method"]):
        counts = part["verdict"].value_counts()
        w = wide.loc[N]
        out.append({"N": N, "method": method, "problems": len(part),
                    **{v: int(counts.get(v, 0)) for v in ("right", "wrongly_infeasible", "failed", "off")},
                    "median_s": float(part["seconds"].median()),
                    "ratio_to_conic": float((w[method] / w["conic"]).median()),
                    "ratio_to_cvxpy": float((w[method] / w["cvxpy"]).median())})
    summary = pd.DataFrame(out)
    summary.to_csv(RESULTS / "robust_summary.csv", index=False)
    return summary


def trial() -> pd.DataFrame:
    """The mass-spring-damper: auto and conic against cvxpy + Clarabel, median of 3."""
    rows = []
    for N in (20, 30, 45):
        for rep in range(3):
            t0 = time.perf_counter()
            status, ref_cost = reference(msd_problem(), N)
            rows.append({"N": N, "method": "cvxpy", "rep": rep, "seconds": time.perf_counter() - t0,
                         "cost": ref_cost, "status": status})
            for method in ("auto", "conic"):
                t0 = time.perf_counter()
                sol = st.solve(msd_problem(), N, method=method)
                rows.append({"N": N, "method": method, "rep": rep, "seconds": time.perf_counter() - t0,
                             "cost": sol.cost, "status": sol.status})
    df = pd.DataFrame(rows)
    med = df.groupby(["N", "method"]).agg(seconds=("seconds", "median"), cost=("cost", "first")).reset_index()
    ref = med[med["method"] == "cvxpy"].set_index("N")
    med["ratio_to_cvxpy"] = med["seconds"] / med["N"].map(ref["seconds"])
    med["cost_rel_to_cvxpy"] = (med["cost"] - med["N"].map(ref["cost"])) / med["N"].map(ref["cost"]).abs()
    RESULTS.mkdir(exist_ok=True)
    med.to_csv(RESULTS / "robust_trial.csv", index=False)
    print(med.to_string(index=False))
    return med


if __name__ == "__main__":
    if "--trial" in sys.argv:
        trial()
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
        trial()
