"""The Galerkin PCE path on the isothermal Van de Vusse reactor: build and solve time against N, degree, K.

The reactor (the scaled isothermal model of the economic MPC literature, rate constants
``k = (50, 100, 100)``):

    ẋ₁ = −k₁x₁ − k₃x₁² + (1 − x₁)u,    ẋ₂ = k₁x₁ − k₂x₂ − x₂u,

discretised by explicit Euler with step ``h = 0.002`` (which keeps it polynomial, of degree 2).  The
steady state at ``u = 25`` is ``(0.25, 0.1)``; the stage cost tracks it, ``(x₁ − 0.25)² + (x₂ − 0.1)² +
10⁻⁴(u − 25)²``.  ``X0`` is Gaussian with mean ``(0.4, 0.1)`` and standard deviations ``(0.02,
0.005)``; one additive noise on ``x₁``, ``N(0, 0.002²)``; the chance constraint ``P[x₂ ≥ 0.06] ≥ 0.9``.

Writes ``results/nonlinear.csv``: ``N, degree, memory, basis, variables, build_s, solve_s,
iterations, cost, peak_rss_mb``, and prints it.

Usage::

    python benchmarks/bench_nonlinear.py            # the headline case: degree 2, K = 10, N = 100
    python benchmarks/bench_nonlinear.py --grid     # N ∈ {25, 50, 100}, degree ∈ {1, 2}, K ∈ {2, 5, 10}
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import pandas as pd

import stochtp as st

H = 0.002
K1, K2, K3 = 50.0, 100.0, 100.0


def reactor(degree: int = 2, memory: int | None = 10) -> st.PolynomialOCP:
    def f(x, u, w, th):
        x1, x2 = x[0], x[1]
        return [x1 + H * (-K1 * x1 - K3 * x1 ** 2 + (1 - x1) * u[0]) + w[0],
                x2 + H * (K1 * x1 - K2 * x2 - x2 * u[0])]

    return st.PolynomialOCP(
        f, x0=[st.Normal(0.4, 0.02), st.Normal(0.1, 0.005)], w=[st.Normal(0.0, 0.002)],
        stage_cost=lambda x, u: (x[0] - 0.25) ** 2 + (x[1] - 0.1) ** 2 + 1e-4 * (u[0] - 25.0) ** 2,
        terminal_cost=lambda x: (x[0] - 0.25) ** 2 + (x[1] - 0.1) ** 2,
        chance=st.Chance(state="x2", lower=0.06, prob=0.9), degree=degree, memory=memory,
        state_names=["x1", "x2"], input_names=["u"])


def run(N: int, degree: int, memory: int) -> dict:
    p = reactor(degree, memory)
    t0 = time.perf_counter()
    sol = st.solve(p, N)
    total = time.perf_counter() - t0
    return {"N": N, "degree": degree, "memory": memory, "basis": int(p.basis_sizes(N).max()),
            "variables": sol.stats["variables"], "build_s": round(sol.stats["build_s"], 3),
            "solve_s": round(sol.stats["solve_s"], 3), "total_s": round(total, 3),
            "iterations": sol.stats["iterations"], "cost": sol.cost,
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}


def main(argv: list[str]) -> pd.DataFrame:
    if "--grid" in argv:
        cases = [(N, d, K) for N in (25, 50, 100) for d in (1, 2) for K in (2, 5, 10)]
    else:
        cases = [(100, 2, 10)]
    frame = pd.DataFrame([run(*c) for c in cases])
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    frame.to_csv(out / "nonlinear.csv", index=False)
    print(frame.to_string(index=False))
    return frame


if __name__ == "__main__":
    main(sys.argv[1:])
