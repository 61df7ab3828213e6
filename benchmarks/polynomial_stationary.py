"""Convergence of the stationary problem of the Van de Vusse reactor in the memory ``K`` and the degree.

The reactor of :mod:`bench_nonlinear` (isothermal Van de Vusse, explicit Euler, ``P[x₂ ≥ 0.06] ≥
0.9``): ``st.stationary`` of its ``PolynomialOCP`` for ``K = 1..6`` and degree ``1..3``, the optimal
time-invariant chaos of the lifted map at that memory and degree.

Writes ``results/polynomial_stationary.csv``: ``memory, degree, basis, variables, cost,
<v>_mean, <v>_variance`` for ``v = x1, x2, u``, ``truncation_x1, truncation_x2`` (``E[(f − Πf)²]`` at
the fixed point), ``iterations, build_s, solve_s``, and prints the table of the guide page
``docs/guide/nonlinear.md`` ("The stationary problem").

Usage::

    python benchmarks/polynomial_stationary.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from bench_nonlinear import reactor  # noqa: E402

import stochtp as st  # noqa: E402

MEMORIES = range(1, 7)
DEGREES = range(1, 4)


def run() -> pd.DataFrame:
    rows = []
    for degree in DEGREES:
        for K in MEMORIES:
            s = st.stationary(reactor(degree, K))
            row = {"memory": K, "degree": degree, "basis": s.stats["basis_size"], "variables": s.stats["variables"],
                   "cost": s.cost}
            for r in s.moments.itertuples():
                row[f"{r.variable}_mean"] = r.mean
                row[f"{r.variable}_variance"] = r.variance
            for name, t in zip(s.problem.state_names, s.truncation, strict=True):
                row[f"truncation_{name}"] = float(t)
            row.update({"iterations": s.stats["iterations"], "build_s": s.stats["build_s"],
                        "solve_s": s.stats["solve_s"]})
            rows.append(row)
            print(f"degree {degree}, K = {K}: cost {s.cost:.10g} ({s.stats['iterations']} iterations)", flush=True)
    return pd.DataFrame(rows)


def table(df: pd.DataFrame) -> str:
    """The guide's table: cost and the stationary variances, per degree and memory."""
    lines = ["| degree | K | basis | cost | E x₁ | V x₁ | V x₂ | E u | V u | E(f − Πf)² of x₁ |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in df.itertuples():
        lines.append(f"| {r.degree} | {r.memory} | {r.basis} | {r.cost:.6e} | {r.x1_mean:.6f} | {r.x1_variance:.4e} | "
                     f"{r.x2_variance:.4e} | {r.u_mean:.5f} | {r.u_variance:.4e} | {r.truncation_x1:.2e} |")
    return "\n".join(lines)


def main() -> None:
    df = run()
    out = ROOT / "results" / "polynomial_stationary.csv"
    out.parent.mkdir(exist_ok=True)
    df.to_csv(out, index=False, float_format="%.12g")
    print(table(df))


if __name__ == "__main__":
    main()
