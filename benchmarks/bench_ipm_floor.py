"""A floor under ``method="ipm"``'s time at ``n = 10, N = 400``: its passes over the coefficients.

A standard interior-point method on the causal SOCP holds its iterate in the coefficients themselves:
``n·Σ_k L_k`` numbers per state trajectory (``L_k`` the basis functions born by step ``k``), which at
``n = 10, N = 400`` with noise on every state is about 8·10⁶.  Every Newton solve reads and writes them a
few times (a simulation, an adjoint, a Riccati solve, and the refinement's residuals).  The unconstrained
Riccati solve never forms them: it works on gains and covariances, ``O(N·n³)``.

For each member of the family with ``n = 10, N = 400`` (``tests/helpers/family.py``) this measures, in one
process and as medians of five runs:

* ``riccati_s``: ``st.solve`` of the problem without its chance constraints (the goal's baseline);
* ``pass_s``: one compiled pass of each kind over the member's coefficients (simulation, adjoint, output
  terms, Riccati solve), their mean;

and, from ``method="ipm"`` runs on the family's small and medium members with a counter on every kernel
call, ``passes_per_iteration`` (its median over those runs: the count does not depend on ``N``).
``floor_ratio = passes_per_iteration · iterations · pass_s / riccati_s`` is then the least ratio to Riccati
an iteration made of these passes can reach, with ``iterations`` the median iteration count of the
small members (``results/fastpath.csv``), whatever the Schur complement costs (it is left out).
``least_ratio`` is the same with :data:`LEAST_PASSES` passes per iteration, fewer than any
primal-dual iteration can make: its residuals need the iterate's states, outputs and costates (a
simulation, an output pass and an adjoint), and each of its Newton solves (the predictor and the
corrector) at least a Riccati solve and a simulation of the direction; the homogeneous embedding's
third solve, the outputs of the directions and every refinement are left out.

Writes ``results/ipm_floor.csv``.

Usage::

    python benchmarks/bench_ipm_floor.py
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
#: Passes over the coefficients that no primal-dual iteration can do without (see the module docstring).
LEAST_PASSES = 3 + 2 * 2
sys.path.insert(0, str(ROOT.parent / "tests"))


def _median(f, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def passes_per_iteration(members) -> list[float]:
    """Kernel calls over the coefficients per iteration of ``method="ipm"`` on ``members``."""
    import stochtp as st
    from stochtp import _kernels
    from stochtp.transcribe.socp import _compiled

    counts = collections.Counter()
    call = _kernels.Kernel.__call__
    passes = {_compiled.simulate, _compiled.adjoint, _compiled.output_terms, _compiled.outputs,
              _compiled.cost_terms, _compiled.riccati_solve}

    def counted(self, *args):
        if self in passes:
            counts["pass"] += 1
        return call(self, *args)

    out = []
    _kernels.Kernel.__call__ = counted
    try:
        for m in members:
            counts.clear()
            try:
                sol = st.solve(m.problem, m.N, method="ipm")
            except st.SolveError:
                continue
            if sol.stats.iterations:
                out.append(counts["pass"] / sol.stats.iterations)
    finally:
        _kernels.Kernel.__call__ = call
    return out


def main() -> None:
    from helpers.family import subset

    import stochtp as st
    from stochtp.transcribe.socp.data import SOCPData

    small = [m for m in subset("small") if m.feasible][:20]
    medium = [m for m in subset("medium") if m.feasible][:6]
    per_iteration = passes_per_iteration(small + medium)
    fastpath = pd.read_csv(RESULTS / "fastpath.csv")
    iterations = float(fastpath[(fastpath.method == "ipm") & (fastpath.outcome == "solved")].iterations.median())
    rows = []
    for m in subset("large"):
        if m.n != 10 or m.N != 400:
            continue
        free = m.problem.replace(chance=())
        riccati_s = _median(lambda free=free, N=m.N: st.solve(free, N, method="riccati").moments)
        d = SOCPData(m.problem, m.N)
        u = np.zeros(d.nu)
        x = d.simulate(u, 1.0)
        mean_w, body_w = d.outputs(x, u)
        kinds = {"simulate": lambda d=d, u=u: d.simulate(u, 1.0),
                 "adjoint": lambda d=d, x=x: d.adjoint(x, np.zeros(d.nu)),
                 "output_terms": lambda d=d, mean_w=mean_w, body_w=body_w: d.output_terms(mean_w, body_w)}
        kinds["simulate"]()  # compiled (or loaded) before timing
        pass_s = {k: _median(f) for k, f in kinds.items()}
        mean_pass = float(np.mean(list(pass_s.values())))
        rows.append({"member": m.name, "n": m.n, "N": m.N, "coefficients": int(d.n * d.Lk.sum()),
                     "riccati_s": riccati_s, **{f"{k}_s": v for k, v in pass_s.items()}, "pass_s": mean_pass,
                     "pass_to_riccati": mean_pass / riccati_s,
                     "passes_per_iteration": float(np.median(per_iteration)),
                     "iterations": iterations,
                     "floor_ratio": float(np.median(per_iteration)) * iterations * mean_pass / riccati_s,
                     "least_passes": LEAST_PASSES, "least_ratio": LEAST_PASSES * iterations * mean_pass / riccati_s})
        print(rows[-1], flush=True)
    RESULTS.mkdir(exist_ok=True)
    pd.DataFrame(rows).to_csv(RESULTS / "ipm_floor.csv", index=False)


if __name__ == "__main__":
    main()
