"""The Galerkin PCE path on the isothermal Van de Vusse reactor: build and solve time against N, degree
and K, and against a hand-written CasADi ``Opti`` formulation of the same lifted NLP.

The reactor (the scaled isothermal model of the economic MPC literature, rate constants
``k = (50, 100, 100)``):

    ẋ₁ = −k₁x₁ − k₃x₁² + (1 − x₁)u,    ẋ₂ = k₁x₁ − k₂x₂ − x₂u,

discretised by explicit Euler with step ``h = 0.002`` (which keeps it polynomial, of degree 2).  The
steady state at ``u = 25`` is ``(0.25, 0.1)``; the stage cost tracks it, ``(x₁ − 0.25)² + (x₂ − 0.1)² +
10⁻⁴(u − 25)²``.  ``X0`` is Gaussian with mean ``(0.4, 0.1)`` and standard deviations ``(0.02,
0.005)``; one additive noise on ``x₁``, ``N(0, 0.002²)``; the chance constraint ``P[x₂ ≥ 0.06] ≥ 0.9``.

**Baseline.**  :func:`opti_reactor` writes the same lifted NLP by hand, independently of stochtp's
transcription: the basis of step ``k`` is every product of probabilists' Hermite polynomials of the
germs of ``X0`` and ``W(k−K..k−1)`` of total degree ``≤ d``; the products ``x₁²``, ``x₁u``, ``x₂u`` are
contracted with the triple products ``E[ψ_iψ_jψ_c]`` from their closed form (numpy), as one SX
function per step pattern; ``Opti`` holds the coefficient vectors and IPOPT solves it with the same
options (``expand=True``, the usual way to get SX speed out of ``Opti``).  Its optimal cost equals
stochtp's (the column ``cost_vs_opti``), an independent check of the projection.

Each case runs in a fresh process (its peak resident memory is the case's own); the headline case
is repeated, the two formulations interleaved so that both see the same load of the machine, and
the medians are reported.  Writes ``results/nonlinear.csv``: ``case, formulation,
N, degree, memory, basis, variables, build_s, solve_s, total_s, iterations, cost, cost_vs_opti,
peak_rss_mb, repeats, total_vs_opti``, prints it and writes it into the guide page
``docs/guide/nonlinear.md``.

Usage::

    python benchmarks/bench_nonlinear.py            # headline (N = 100, degree 2, K = 10, both) and the grid
    python benchmarks/bench_nonlinear.py --quick    # the headline case only
    python benchmarks/bench_nonlinear.py --docs     # the guide's table from results/nonlinear.csv
    python benchmarks/bench_nonlinear.py --mpc      # closed-loop MPC, 100 runs × 40 steps, 1 and 2 workers: results/nonlinear_mpc.csv
    python benchmarks/bench_nonlinear.py --fatrop   # IPOPT against fatrop on the same NLP: results/nonlinear_fatrop.csv
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from collections import Counter
from itertools import combinations_with_replacement, product
from math import factorial, sqrt
from pathlib import Path

import numpy as np
import pandas as pd

import stochtp as st

ROOT = Path(__file__).resolve().parent
H = 0.002
K1, K2, K3 = 50.0, 100.0, 100.0
X0_MEAN, X0_STD, W_STD = (0.4, 0.1), (0.02, 0.005), 0.002
REPEATS = 3


def reactor(degree: int = 2, memory: int | None = 10) -> st.PolynomialOCP:
    def f(x, u, w, th):
        x1, x2 = x[0], x[1]
        return [x1 + H * (-K1 * x1 - K3 * x1 ** 2 + (1 - x1) * u[0]) + w[0],
                x2 + H * (K1 * x1 - K2 * x2 - x2 * u[0])]

    return st.PolynomialOCP(
        f, x0=[st.Normal(X0_MEAN[0], X0_STD[0]), st.Normal(X0_MEAN[1], X0_STD[1])], w=[st.Normal(0.0, W_STD)],
        stage_cost=lambda x, u: (x[0] - 0.25) ** 2 + (x[1] - 0.1) ** 2 + 1e-4 * (u[0] - 25.0) ** 2,
        terminal_cost=lambda x: (x[0] - 0.25) ** 2 + (x[1] - 0.1) ** 2,
        chance=st.Chance(state="x2", lower=0.06, prob=0.9), degree=degree, memory=memory,
        state_names=["x1", "x2"], input_names=["u"])


# -- the hand-written baseline ---------------------------------------------------------------------

def _hermite_triple(a: int, b: int, c: int) -> float:
    """``E[ψ_a ψ_b ψ_c]`` for the orthonormal probabilists' Hermite polynomials, in closed form:
    ``a! b! c! / ((s−a)! (s−b)! (s−c)!)`` over ``√(a! b! c!)``, ``2s = a + b + c`` even and ``s ≥ a, b, c``."""
    if (a + b + c) % 2:
        return 0.0
    s = (a + b + c) // 2
    if s < max(a, b, c):
        return 0.0
    return sqrt(factorial(a) * factorial(b) * factorial(c)) / (factorial(s - a) * factorial(s - b) * factorial(s - c))


def _basis(germs: list, d: int) -> list[dict]:
    """Every multi-index ``{germ: degree}`` over ``germs`` of total degree ``≤ d``."""
    return [dict(Counter(combo)) for t in range(d + 1) for combo in combinations_with_replacement(germs, t)]


def _key(ix: dict) -> tuple:
    return tuple(sorted(ix.items(), key=str))


def _product(ia: dict, ib: dict) -> list[tuple[dict, float]]:
    """``ψ_ia ψ_ib = Σ_c t_c ψ_c``, germ by germ (``c`` from ``|a − b|`` to ``a + b`` in steps of 2)."""
    factors = []
    for g in set(ia) | set(ib):
        a, b = ia.get(g, 0), ib.get(g, 0)
        factors.append([(g, c, _hermite_triple(a, b, c)) for c in range(abs(a - b), a + b + 1, 2)])
    out = []
    for combo in product(*factors):
        t = 1.0
        for _, _, v in combo:
            t *= v
        if t:
            out.append(({g: c for g, c, _ in combo if c}, t))
    return out


def opti_reactor(N: int, degree: int, memory: int, *, options: dict) -> dict:
    """The lifted reactor NLP written by hand with ``casadi.Opti``; build and solve times, cost."""
    import casadi as ca

    t0 = time.perf_counter()
    lam = reactor(degree, memory).chance_rows[0].tightening

    def germs(k):
        return ["a", "b"] + [("w", j) for j in range(max(0, k - memory), k)]

    bases = [_basis(germs(k), degree) for k in range(N + 1)]
    keys = [[_key(ix) for ix in B] for B in bases]

    def tensor(k):
        """``T[c]``, sparse ``L×L``: ``(a·b)_c = a' T[c] b`` on the basis of step ``k``, for every ``c`` of
        the basis of ``k + 1`` (``None`` for those with the current noise, which enters additively)."""
        B, out_keys = bases[k], keys[k + 1]
        entries: dict = {kk: ([], [], []) for kk in out_keys}
        for i, ia in enumerate(B):
            for j, ib in enumerate(B):
                for ic, t in _product(ia, ib):
                    kk = _key(ic)
                    if kk in entries:
                        rows, cols, vals = entries[kk]
                        rows.append(i)
                        cols.append(j)
                        vals.append(t)
        where = {kk: i for i, kk in enumerate(keys[k])}
        T = []
        for okey in out_keys:
            if ("w", k) in dict(okey):
                T.append(None)
                continue
            rows, cols, vals = entries[okey]
            T.append((where.get(okey), ca.DM(ca.Sparsity.triplet(len(B), len(B), rows, cols), vals)))
        return T

    patterns: dict = {}

    def step(k):
        pat = (min(k, memory), min(k + 1, memory))
        if pat not in patterns:
            L, Lo = len(bases[k]), len(bases[k + 1])
            x1, x2, u = ca.SX.sym("x1", L), ca.SX.sym("x2", L), ca.SX.sym("u", L)
            T = tensor(k)
            n1, n2 = [], []
            for c, okey in enumerate(keys[k + 1]):
                if T[c] is None:
                    n1.append(W_STD if okey == ((("w", k), 1),) else 0.0)
                    n2.append(0.0)
                    continue
                ci, Tc = T[c]
                lin1 = x1[ci] + H * (-K1 * x1[ci] + u[ci]) if ci is not None else 0
                lin2 = x2[ci] + H * (K1 * x1[ci] - K2 * x2[ci]) if ci is not None else 0
                n1.append(lin1 + H * (-K3 * ca.bilin(Tc, x1, x1) - ca.bilin(Tc, x1, u)))
                n2.append(lin2 - H * ca.bilin(Tc, x2, u))
            patterns[pat] = ca.Function("lifted_step", [x1, x2, u], [ca.vertcat(*n1), ca.vertcat(*n2)])
            assert Lo == len(n1)
        return patterns[pat]

    opti = ca.Opti()
    L = [len(B) for B in bases]
    X1, X2 = [None] * (N + 1), [None] * (N + 1)
    x0_1, x0_2 = np.zeros(L[0]), np.zeros(L[0])
    where0 = {kk: i for i, kk in enumerate(keys[0])}
    x0_1[where0[()]], x0_1[where0[(("a", 1),)]] = X0_MEAN[0], X0_STD[0]
    x0_2[where0[()]], x0_2[where0[(("b", 1),)]] = X0_MEAN[1], X0_STD[1]
    X1[0], X2[0] = ca.DM(x0_1), ca.DM(x0_2)
    Us = []
    cost = 0
    for k in range(N):
        u = opti.variable(L[k])
        opti.set_initial(u, 0.0)
        X1[k + 1], X2[k + 1] = opti.variable(L[k + 1]), opti.variable(L[k + 1])
        for X, x0 in ((X1[k + 1], x0_1), (X2[k + 1], x0_2)):
            guess = np.zeros(L[k + 1])
            wk = {kk: i for i, kk in enumerate(keys[k + 1])}
            for kk, i in where0.items():
                if kk in wk:
                    guess[wk[kk]] = x0[i]
            opti.set_initial(X, guess)
        n1, n2 = step(k)(X1[k], X2[k], u)
        opti.subject_to(X1[k + 1] == n1)
        opti.subject_to(X2[k + 1] == n2)
        cost += (X1[k][0] - 0.25) ** 2 + ca.sumsqr(X1[k][1:]) + (X2[k][0] - 0.1) ** 2 + ca.sumsqr(X2[k][1:])
        cost += 1e-4 * ((u[0] - 25.0) ** 2 + ca.sumsqr(u[1:]))
        mean, var = X2[k + 1][0], ca.sumsqr(X2[k + 1][1:])
        opti.subject_to(mean >= 0.06)
        opti.subject_to(lam ** 2 * var - (mean - 0.06) ** 2 <= 0)
        Us.append(u)
    cost += (X1[N][0] - 0.25) ** 2 + ca.sumsqr(X1[N][1:]) + (X2[N][0] - 0.1) ** 2 + ca.sumsqr(X2[N][1:])
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False, "expand": True}, options)
    built = time.perf_counter()
    sol = opti.solve()
    done = time.perf_counter()
    stats = opti.stats()
    return {"build_s": built - t0, "solve_s": done - built, "iterations": int(stats["iter_count"]),
            "cost": float(sol.value(cost)), "variables": int(opti.nx), "status": stats["return_status"]}


# -- one case in this process ------------------------------------------------------------------------

def run_case(formulation: str, N: int, degree: int, memory: int) -> dict:
    p = reactor(degree, memory)
    if formulation == "stochtp":
        solve = st.solve  # imported before the clock starts, as casadi is for the baseline
        t0 = time.perf_counter()
        sol = solve(p, N)
        total = time.perf_counter() - t0
        out = {"build_s": sol.stats["build_s"], "solve_s": sol.stats["solve_s"], "total_s": total,
               "iterations": sol.stats["iterations"], "cost": sol.cost, "variables": sol.stats["variables"]}
    else:
        ip = {**st.Settings().ipopt_chance, **st.Settings().ipopt, "mumps_pivot_order": 2}
        out = opti_reactor(N, degree, memory, options=ip)
        out["total_s"] = out["build_s"] + out["solve_s"]
        if out.pop("status") not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            raise RuntimeError(f"the Opti baseline failed at N = {N}")
    out.update({"formulation": formulation, "N": N, "degree": degree, "memory": memory,
                "basis": int(p.basis_sizes(N).max()),
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
    return out


def fresh(formulation: str, N: int, degree: int, memory: int) -> dict:
    """One case in a fresh Python process (its own peak memory)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--case", formulation, str(N), str(degree), str(memory)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def summarise(rows: list[dict], case: str) -> dict:
    frame = pd.DataFrame(rows)
    med = frame.median(numeric_only=True).to_dict()
    first = rows[0]
    out = {"case": case, "formulation": first["formulation"], "N": first["N"], "degree": first["degree"],
           "memory": first["memory"], "basis": first["basis"], "variables": first["variables"]}
    for c in ("build_s", "solve_s", "total_s", "iterations", "cost", "peak_rss_mb"):
        out[c] = med[c]
    out["repeats"] = len(rows)
    return out


def write_docs(frame: pd.DataFrame, page: Path = ROOT.parent / "docs" / "guide" / "nonlinear.md") -> None:
    """The table of the guide page, between its markers ``<!-- perf:start -->`` and ``<!-- perf:end -->``."""
    cols = ["case", "formulation", "N", "degree", "memory", "basis", "variables", "build_s", "solve_s", "total_s",
            "iterations", "peak_rss_mb", "cost_vs_opti", "total_vs_opti"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in frame[cols].itertuples(index=False):
        lines.append("| " + " | ".join(format(v, ".3g") if isinstance(v, float) else str(v) for v in r) + " |")
    text = ("<!-- written by benchmarks/bench_nonlinear.py from results/nonlinear.csv -->\n\n"
            + "\n".join(lines))
    doc = page.read_text(encoding="utf-8")
    head, rest = doc.split("<!-- perf:start -->")
    _, tail = rest.split("<!-- perf:end -->")
    page.write_text(head + "<!-- perf:start -->\n" + text + "\n<!-- perf:end -->" + tail, encoding="utf-8")


def mpc_case(runs: int = 100, steps: int = 40, N: int = 10, memory: int = 3, workers: int = 0) -> pd.DataFrame:
    """Closed-loop MPC of the reactor on the true plant, in this process (``workers = 0``) or on a pool
    of worker processes: wall time, per-step solve times, failures and the largest violation frequency of
    ``P[x₂ ≥ 0.06] ≥ 0.9``."""
    from concurrent.futures import ProcessPoolExecutor

    p = reactor(2, memory)
    t0 = time.perf_counter()
    if workers:
        with ProcessPoolExecutor(workers) as pool:
            cl = st.mpc(p, N, steps, runs=runs, seed=0, executor=pool, chunks=workers, progress=False)
    else:
        cl = st.mpc(p, N, steps, runs=runs, seed=0, progress=False)
    wall = time.perf_counter() - t0
    v = cl.violations()
    return pd.DataFrame([{"runs": runs, "steps": steps, "N": N, "degree": 2, "memory": memory, "workers": workers,
                          "wall_s": wall,
                          "median_solve_s": float(np.nanmedian(cl.solve_s)),
                          "p95_solve_s": float(np.nanpercentile(cl.solve_s, 95)), "failures": len(cl.failures),
                          "max_violation_frequency": float(v["frequency"].max()),
                          "max_ci_high": float(v["ci_high"].max()), "allowed_risk": float((1 - v["prob"]).max()),
                          "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}])


def fatrop_case(N: int, degree: int = 2, memory: int = 10) -> list[dict]:
    """The same Galerkin NLP by IPOPT and by fatrop (CasADi's structure-exploiting interior-point
    solver), in this process.  stochtp's NLP is already stagewise: ``z = (U(0), X(1), U(1), …, X(N))``,
    per stage the dynamics rows ``X(k+1) − F(X(k), U(k))`` before that stage's chance rows, so fatrop's
    manual structure is the stage sizes; its derivatives are stochtp's block-assembled ones (the
    Hessian completed from its upper triangle).  fatrop runs at ``tol = 1e-8``."""
    import casadi as ca

    from stochtp.transcribe.galerkin import GalerkinTranscription

    p = reactor(degree, memory)
    t0 = time.perf_counter()
    T = GalerkinTranscription(p, N)
    built = time.perf_counter()
    sol = T.solve()
    rows = [{"N": N, "degree": degree, "memory": memory, "solver": "ipopt", "build_s": built - t0,
             "solve_s": time.perf_counter() - built, "iterations": sol.stats["iterations"], "cost": sol.cost}]
    t1 = time.perf_counter()
    jac, hess = T.solver.get_function("nlp_jac_g"), T.solver.get_function("nlp_hess_l")
    z, par = ca.MX.sym("z", T.nz), ca.MX.sym("p", T.X0.size)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", T.lbg.size)
    g, J = jac(z, par)
    grad = ca.Function("grad", [T.nlp["x"], T.nlp["p"]], [ca.gradient(T.nlp["f"], T.nlp["x"])])(z, par)
    upper = hess(z, par, lam_f, lam_g)
    cache = {"nlp_grad_f": ca.Function("nlp_grad_f", [z, par], [grad]),
             "nlp_jac_g": ca.Function("nlp_jac_g", [z, par], [g, J]),
             "nlp_hess_l": ca.Function("nlp_hess_l", [z, par, lam_f, lam_g],
                                       [lam_f * grad + ca.mtimes(J.T, lam_g), upper + upper.T - ca.diag(ca.diag(upper))])}
    L = [len(B) for B in T.bases]
    options = {"print_time": False, "cache": cache, "structure_detection": "manual", "N": N,
               "nx": [0] + [p.n * L[k] for k in range(1, N + 1)], "nu": [p.m * L[k] for k in range(N)] + [0],
               "ng": [len(T._chance_selection(k)[1]) for k in range(N + 1)],
               "fatrop": {"print_level": 0, "tol": 1e-8}}
    solver = ca.nlpsol("galerkin_fatrop", "fatrop", T.nlp, options)
    t2 = time.perf_counter()
    out = solver(x0=T.initial_guess(), p=T.X0.ravel(), lbg=T.lbg, ubg=T.ubg)
    t3 = time.perf_counter()
    stats = solver.stats()
    if not stats["success"]:
        raise RuntimeError(f"fatrop failed at N = {N}: {stats['return_status']}")
    rows.append({"N": N, "degree": degree, "memory": memory, "solver": "fatrop", "build_s": (built - t0) + (t2 - t1),
                 "solve_s": t3 - t2, "iterations": int(stats["iter_count"]), "cost": float(out["f"])})
    for r in rows:
        r["cost_vs_ipopt"] = (r["cost"] - sol.cost) / abs(sol.cost)
    return rows


def main(argv: list[str]) -> pd.DataFrame:
    if argv[:1] == ["--case"]:
        print(json.dumps(run_case(argv[1], *map(int, argv[2:5]))))
        return pd.DataFrame()
    if argv[:1] == ["--mpc"]:  # 100 runs × 40 steps, in one process and on 2 workers
        frame = pd.concat([mpc_case(workers=0), mpc_case(workers=2)], ignore_index=True)
        (ROOT / "results").mkdir(exist_ok=True)
        frame.to_csv(ROOT / "results" / "nonlinear_mpc.csv", index=False)
        print(frame.to_string(index=False))
        return frame
    if argv[:1] == ["--fatrop"]:  # IPOPT against fatrop on the same NLP, N = 20, 50, 100
        import os
        import tempfile

        rows = []
        with tempfile.TemporaryDirectory() as scratch:
            os.chdir(scratch)  # the fatrop interface may write files to the working directory
            for N in (20, 50, 100):
                rows += fatrop_case(N)
                print(pd.DataFrame(rows[-2:]).to_string(index=False), flush=True)
        frame = pd.DataFrame(rows)
        frame.to_csv(ROOT / "results" / "nonlinear_fatrop.csv", index=False)
        print(frame.to_string(index=False))
        return frame
    if argv[:1] == ["--docs"]:  # the guide's table from the results file, nothing run
        frame = pd.read_csv(ROOT / "results" / "nonlinear.csv")
        write_docs(frame)
        return frame
    rows = []
    runs: dict = {"stochtp": [], "opti": []}
    for _ in range(REPEATS):  # interleaved: both formulations see the same load of the machine
        for formulation in runs:
            runs[formulation].append(fresh(formulation, 100, 2, 10))
    for done in runs.values():
        rows.append(summarise(done, "headline"))
        print(pd.DataFrame(rows[-1:]).to_string(index=False), flush=True)
    if "--quick" not in argv:
        grid = ([(N, 2, 10) for N in (25, 50)] + [(50, d, 5) for d in (1, 2, 3)] + [(50, 2, 2)])
        for N, d, K in grid:
            rows.append(summarise([fresh("stochtp", N, d, K)], "grid"))
            print(pd.DataFrame(rows[-1:]).to_string(index=False), flush=True)
    frame = pd.DataFrame(rows)
    opti = frame.query("formulation == 'opti'").set_index(["N", "degree", "memory"])["cost"]
    ref = [opti.get((r.N, r.degree, r.memory), np.nan) for r in frame.itertuples()]
    frame["cost_vs_opti"] = (frame["cost"] - ref) / np.abs(ref)
    base = frame.query("case == 'headline' and formulation == 'opti'")["total_s"].iloc[0]
    frame["total_vs_opti"] = frame["total_s"] / base
    (ROOT / "results").mkdir(exist_ok=True)
    frame.to_csv(ROOT / "results" / "nonlinear.csv", index=False)
    write_docs(frame)
    print(frame.to_string(index=False))
    return frame


if __name__ == "__main__":
    main(sys.argv[1:])
