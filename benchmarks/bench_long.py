"""The chance-constrained paths at long horizons: conic, moment and what ``auto`` does with them.

Problems: the CSTR with its variance penalty and a chance constraint on x_B (the paper's
Example 3 with ``P[x_B ≥ −0.3] ≥ 0.8``), the paper's Example 1 and the mass-spring-damper of
``tests/helpers/problems.py``.  Each horizon is solved cold (a fresh problem object) three times per
method (once where a run takes over 20 s) and the median is kept.  Also fits the conic path's
time against its number of cone rows, ``a · rows^p`` (``Settings.auto.conic_time``).

Writes ``results/long.csv`` and ``results/long_fit.csv``.

Usage::

    python benchmarks/bench_long.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

import stochtp as st
from stochtp.lifting import lift

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent / "tests"))
from helpers.problems import msd_problem  # noqa: E402

CASES = {
    "cstr_chance": (lambda: st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)]),
                    (50, 100, 200, 400)),
    "scalar_noise": (st.examples.scalar_noise, (50, 100, 200, 400)),
    "msd": (msd_problem, (20, 45, 100, 200)),
}
METHODS = ("conic", "moment", "auto")


def cone_rows(problem, N) -> int:
    lf = lift(problem, N)
    return int(sum((lf.alive(k) - 1) * sum(k in row.steps(N) for row in problem.chance_rows) for k in range(N + 1)))


def main() -> None:
    rows = []
    for name, (make, horizons) in CASES.items():
        for N in horizons:
            for method in METHODS:
                for rep in range(3):
                    t0 = time.perf_counter()
                    try:
                        sol = st.solve(make(), N, method=method)
                        outcome, cost = "solved", sol.cost
                        path = "+".join(a.method for a in sol.stats["attempts"])
                    except st.SolveError as exc:
                        outcome, cost, path = type(exc).__name__ + ":" + exc.status, np.nan, ""
                    secs = time.perf_counter() - t0
                    rows.append({"problem": name, "N": N, "method": method, "rep": rep, "seconds": secs,
                                 "outcome": outcome, "cost": cost, "attempts": path,
                                 "cone_rows": cone_rows(make(), N)})
                    print(rows[-1], flush=True)
                    if secs > 20:
                        break
    df = pd.DataFrame(rows)
    RESULTS.mkdir(exist_ok=True)
    df.to_csv(RESULTS / "long.csv", index=False)
    med = df.groupby(["problem", "N", "method"]).agg(seconds=("seconds", "median"), outcome=("outcome", "first"),
                                                     cost=("cost", "first"), cone_rows=("cone_rows", "first"),
                                                     runs=("rep", "count")).reset_index()
    print(med.to_string(index=False))
    conic = med[(med["method"] == "conic") & (med["outcome"] == "solved")]
    p, loga = np.polyfit(np.log(conic["cone_rows"]), np.log(conic["seconds"]), 1)
    pd.DataFrame([{"a": float(np.exp(loga)), "p": float(p), "points": len(conic)}]).to_csv(
        RESULTS / "long_fit.csv", index=False)
    print(f"conic seconds ≈ {np.exp(loga):.3g} · rows^{p:.3f}")


if __name__ == "__main__":
    main()
