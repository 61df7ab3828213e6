"""Does a start carried over from a shorter horizon save IPOPT iterations on the full PCE path?

The solution for horizon N' is spliced into a start for N > N' along the turnpike: the first N'/2
steps are copied, the later steps come from N' shifted by N − N' (so the leaving arcs line up), and
every basis function is matched to the germ of the same noise step (shifted as well past the middle).
The start is passed to ``st.solve(..., warm_start=...)`` with zero multipliers, with IPOPT's default
initialisation and with ``warm_start_init_point`` and a small ``mu_init``.  Problems with active
chance constraints only: without them the full path is a QP that IPOPT solves in one Newton step from
any start.  Writes ``results/warm_start.csv``.

Usage::

    python benchmarks/bench_warm_start.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

import stochtp as st
from stochtp.lifting import lift
from stochtp.methods import compiled
from stochtp.scaling import problem_scaling

RESULTS = Path(__file__).resolve().parent / "results"
CASES = [("cstr_chance", 70, 80), ("cstr_chance", 150, 160), ("scalar_noise", 40, 48), ("scalar_noise", 80, 96)]
VARIANTS = {"cold": None, "spliced": {},
            "spliced, warm_start_init_point, mu_init 1e-4": {"warm_start_init_point": "yes", "mu_init": 1e-4}}


def make(name: str) -> st.StochasticLQ:
    if name == "cstr_chance":
        return st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    return getattr(st.examples, name)()


def splice(sol: st.Solution, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient arrays for horizon ``N`` from a solution of a shorter horizon (see above)."""
    P, src = sol.problem, sol.lifting
    Np, shift, middle = src.N, N - src.N, src.N // 2
    lf = lift(P, N)
    index = {(int(t), int(c), int(d)): b for b, (t, c, d) in enumerate(zip(src.time, src.component, src.degree, strict=True))}
    X, U = np.zeros((N + 1, P.n, lf.L)), np.zeros((N, P.m, lf.L))
    for b, (t, c, d) in enumerate(zip(lf.time, lf.component, lf.degree, strict=True)):
        for k in range(N + 1):
            ks, ts = (k, int(t)) if k <= middle else (k - shift, int(t) if t < middle else int(t) - shift)
            bs = index.get((ts, int(c), int(d)))
            if bs is None or ks < 0:
                continue
            X[k, :, b] = sol.X[ks, :, bs]
            if k < N and ks < Np:
                U[k, :, b] = sol.U[ks, :, bs]
    return X, U


def warm_start(P: st.StochasticLQ, N: int, X: np.ndarray, U: np.ndarray, options) -> dict:
    """The start as the decision vector of the NLP st.solve runs (on the scaled problem)."""
    sc = problem_scaling(P)
    nlp, _ = compiled(P if sc.identity else sc.problem, N, kind="pce", settings=st.Settings(ipopt=options or {}))
    z = nlp.decision_vector(X / sc.x[None, :, None], U / sc.u[None, :, None])
    return {"x": z, "lam_g": np.zeros(nlp.lbg.size), "lam_x": np.zeros(nlp.nz)}


def main() -> None:
    rows = []
    for name, Np, N in CASES:
        P = make(name)
        X, U = splice(st.solve(P, Np, method="pce"), N)
        for label, options in VARIANTS.items():
            for rep in range(3):
                ws = None if options is None else warm_start(P, N, X, U, options or None)
                t0 = time.perf_counter()
                try:
                    sol = st.solve(P, N, method="pce", settings=st.Settings(ipopt=options or {}), warm_start=ws)
                    out = {"iterations": sol.stats["iterations"], "solve_s": sol.stats["solve_s"],
                           "cost": sol.cost, "status": sol.status}
                except st.SolveError as exc:  # recorded: a start can also mislead IPOPT
                    out = {"iterations": exc.iterations, "solve_s": np.nan, "cost": np.nan, "status": exc.status}
                rows.append({"problem": name, "from_N": Np, "N": N, "start": label, "rep": rep,
                             "wall_s": time.perf_counter() - t0, **out})
    df = pd.DataFrame(rows)
    RESULTS.mkdir(exist_ok=True)
    df.to_csv(RESULTS / "warm_start.csv", index=False)
    med = df.groupby(["problem", "from_N", "N", "start"], sort=False).agg(
        iterations=("iterations", "median"), solve_s=("solve_s", "median"), cost=("cost", "median"),
        status=("status", "first")).reset_index()
    pd.set_option("display.width", 200)
    print(med.to_string(index=False))


if __name__ == "__main__":
    main()
