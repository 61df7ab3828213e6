"""The moment NLP by fatrop (CasADi's structure-exploiting interior-point NLP solver) against IPOPT.

The moment path's NLP (:class:`stochtp.transcribe.moment.MomentTranscription`) has the stage
structure of an optimal control problem: stage ``k`` holds the state ``(x̄(k), Σ(k))`` and the
control ``(ū(k), K(k))``, its dynamics rows close the gap to stage ``k + 1`` and its chance rows see
only stage ``k``.  Fatrop solves such problems with a Riccati recursion in every Newton step.
Here the same NLP, with the same written-out derivatives, is handed to fatrop with its rows ordered
by stage and its dynamics rows written ``x(k+1) − F(x(k), u(k))`` (fatrop's manual structure),
on the CSTR of the scale benchmark (``P[x_B ≥ −0.3] ≥ 0.8``) for several horizons.

Fatrop runs at ``tol = 1e-8``: at the moment path's ``1e-10`` it stops with return flag 1 (not
converged) on these problems.  Build and solve times are medians of three (a fresh transcription
and solver each time), in one process; fatrop's build includes the transcription's.  Writes ``results/fatrop.csv``: ``N, solver, build_s, solve_s, iterations, cost,
cost_vs_ipopt`` (relative).

Usage::

    python benchmarks/bench_fatrop.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT.parent))

import stochtp as st  # noqa: E402
from stochtp.transcribe.moment import MomentTranscription  # noqa: E402

HORIZONS = (100, 250, 500, 1000)
REPEATS = 3


def problem() -> st.StochasticLQ:
    return st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])


def fatrop_solver(T: MomentTranscription):
    """The NLP of ``T`` for fatrop: ``(solver, row order, row signs)``."""
    n, m, N, nb = T.problem.n, T.problem.m, T.N, T.block
    controls = m + m * n
    jac = T.nlp_derivatives["jac_g"]
    rows, cols = (np.asarray(v) for v in jac.sparsity_out(1).get_triplet())
    ng = jac.sparsity_out(1).size1()
    # block k of the variables holds the control of stage k and the state of stage k + 1
    stage_of = np.empty(T.nz, dtype=int)
    for k in range(N):
        stage_of[k * nb:k * nb + controls] = k
        stage_of[k * nb + controls:(k + 1) * nb] = k + 1
    right = np.full(ng, -1)
    np.maximum.at(right, rows, cols)
    dynamics = np.arange(ng) < T.n_eq
    owner = stage_of[right] - dynamics  # a dynamics row belongs to the stage it leaves
    order = np.lexsort((np.arange(ng), ~dynamics, owner))
    sign = ca.DM(np.where(dynamics[order], -1.0, 1.0))
    inverse = np.argsort(order).tolist()
    z, p = ca.MX.sym("z", T.nz), ca.MX.sym("p", n)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    g, J = jac(z, p)
    J2 = ca.mtimes(ca.diag(sign), J[order.tolist(), :])
    _, grad = T.nlp_derivatives["grad_f"](z, p)
    upper = T.nlp_derivatives["hess_lag"](z, p, lam_f, (sign * lam_g)[inverse])
    hess = upper + upper.T - ca.diag(ca.diag(upper))
    cache = {"nlp_grad_f": ca.Function("nlp_grad_f", [z, p], [grad]),
             "nlp_jac_g": ca.Function("nlp_jac_g", [z, p], [sign * g[order.tolist()], J2]),
             "nlp_hess_l": ca.Function("nlp_hess_l", [z, p, lam_f, lam_g],
                                       [lam_f * grad + ca.mtimes(J2.T, lam_g), hess])}
    nlp = {"x": T.nlp["x"], "p": T.nlp["p"], "f": T.nlp["f"], "g": sign * T.nlp["g"][order.tolist()]}
    options = {"print_time": False, "cache": cache, "structure_detection": "manual", "N": N,
               "nx": [0] + [nb - controls] * N, "nu": [controls] * N + [0],
               "ng": [int(np.sum((owner == k) & ~dynamics)) for k in range(N + 1)],
               "fatrop": {"print_level": 0, "tol": 1e-8}}
    return ca.nlpsol("stochtp_moment_fatrop", "fatrop", nlp, options), order


def measure(N: int) -> list[dict]:
    P = problem()
    out = []
    runs = {"ipopt": [], "fatrop": []}
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        T = MomentTranscription(P, N)
        built = time.perf_counter()
        raw = T.solve()
        runs["ipopt"].append((built - t0 + 0.0, time.perf_counter() - built, raw.iterations, raw.objective))
        t0 = time.perf_counter()
        solver, order = fatrop_solver(T)
        built = time.perf_counter()
        x0 = T.lifting.initial[:, 0]
        res = solver(x0=T._guess(x0), p=x0, lbg=T.lbg[order], ubg=T.ubg[order], lbx=T.lbx, ubx=T.ubx)
        stats = solver.stats()
        if not stats["success"]:
            raise RuntimeError(f"fatrop failed at N = {N}: {stats['return_status']} after {stats['iter_count']} iterations")
        runs["fatrop"].append((built - t0 + T.build_s, time.perf_counter() - built, int(stats["iter_count"]),
                               float(res["f"])))
    ref = float(np.median([r[3] for r in runs["ipopt"]]))
    for solver, rows in runs.items():
        med = np.median(np.array(rows), axis=0)
        out.append({"N": N, "solver": solver, "build_s": med[0], "solve_s": med[1], "iterations": int(med[2]),
                    "cost": med[3], "cost_vs_ipopt": (med[3] - ref) / abs(ref)})
    return out


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)  # the fatrop interface may write files to the working directory
        for N in HORIZONS:
            rows += measure(N)
            print(pd.DataFrame(rows[-2:]).to_string(index=False), flush=True)
    frame = pd.DataFrame(rows)
    (ROOT / "results").mkdir(exist_ok=True)
    frame.to_csv(ROOT / "results" / "fatrop.csv", index=False)
    print(frame.to_string(index=False))


if __name__ == "__main__":
    main()
