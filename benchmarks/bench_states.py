"""How the solution paths grow with the number of states.

Random systems with n states (spectral radius 1.05), m = ⌈n/3⌉ inputs, ⌈n/3⌉ Gaussian noise
components, identity weights and one two-sided chance constraint on the first state, solved cold
on the moment path (reduced NLP) and, at the shorter horizons, on the full PCE path.  Median of 3
runs of build + solve, in one run.  Writes ``results/states.csv``.

Usage::

    python benchmarks/bench_states.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

import stochtp as st

RESULTS = Path(__file__).resolve().parent / "results"
STATES = (2, 4, 6, 10)
HORIZONS = {"moment": (20, 100, 400), "pce": (20, 100)}


def system(n: int) -> st.StochasticLQ:
    rng = np.random.default_rng(3)
    m = nw = -(-n // 3)
    A = rng.normal(size=(n, n))
    A *= 1.05 / np.max(np.abs(np.linalg.eigvals(A)))
    return st.StochasticLQ(A, rng.normal(size=(n, m)), 0.3 * rng.normal(size=(n, nw)),
                           x0=[st.Normal(1.0, 0.1)] * n, w=[st.Normal(0.0, 0.2)] * nw, Q=np.eye(n), R=np.eye(m),
                           chance=[st.Chance(state=0, lower=-1.5, upper=1.5, prob=0.8)])


def main() -> None:
    rows = []
    for n in STATES:
        for method, horizons in HORIZONS.items():
            for N in horizons:
                for rep in range(3):
                    problem = system(n)  # a fresh object: nothing compiled is reused
                    t0 = time.perf_counter()
                    sol = st.solve(problem, N, method=method)
                    rows.append({"n": n, "m": problem.m, "method": method, "N": N, "rep": rep,
                                 "seconds": time.perf_counter() - t0, "build_s": sol.stats["build_s"],
                                 "iterations": sol.stats["iterations"], "cost": sol.cost})
                    print(rows[-1], flush=True)
    df = pd.DataFrame(rows)
    RESULTS.mkdir(exist_ok=True)
    df.to_csv(RESULTS / "states.csv", index=False)
    med = df.groupby(["n", "m", "method", "N"]).median(numeric_only=True).drop(columns="rep").reset_index()
    print(med.to_string(index=False))


if __name__ == "__main__":
    main()
