"""stochtp's solution paths against the peers, timed in one run on one machine.

Paths (build + solve, cold: a fresh problem object each repetition, so nothing is cached):

* ``pce``      st.solve(method="pce"): the full causal PCE NLP (sparse assembly, CasADi, IPOPT);
* ``moment``   st.solve(method="moment"): the reduced NLP in (mean, gains, covariance);
* ``riccati``  st.solve(method="riccati"): the closed form (problems without chance constraints);
* ``riccati_raw`` the closed form on a prebuilt basis, without st.solve's checks and frames;
* ``opti_full`` the straightforward ``casadi.Opti`` transcription: PolyOCP.jl's formulation ported to
  Opti (every coefficient of the joint basis a variable at every step, dynamics per basis function,
  causality as equality constraints, cost and chance constraints summed coefficient by coefficient;
  MX, IPOPT defaults);
* ``opti``     a hand-vectorised ``casadi.Opti`` transcription that already uses stochtp's causal layout
  (one block of only the causal coefficients per time step; MX, IPOPT defaults): a stronger baseline;
* ``cvxpy``    the same SOCP in cvxpy, solved by Clarabel;
* ``numpy``    a plain numpy Riccati recursion + propagation of every germ (no chance constraints).

Each (path, problem) series runs in its own subprocess, horizons in increasing order, so that the
peak resident memory (``ru_maxrss``) after a horizon is that horizon's peak.  Every timing is the
median of 3 runs (2 with ``--quick``), as wall time and as the process's CPU time (all threads; on
a shared machine the CPU time is the steadier of the two).  Writes ``results/solvers.csv`` (one row per run),
``results/solvers_summary.csv`` (medians, ratios, cost agreement), ``results/solvers_exponents.csv``
(fitted exponent of time vs N) and ``results/solvers.png`` (log-log).

Usage::

    python benchmarks/bench_solvers.py --quick      # a smoke run at small sizes (~1 min)
    python benchmarks/bench_solvers.py              # the full run (~15-25 min on 2 cores)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"

PROBLEMS = ("scalar_noise", "cstr", "cstr_variance", "cstr_chance")


def make_problem(name: str):
    import stochtp as st

    if name == "cstr_chance":  # Example 3 with an active chance constraint on xB
        return st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    return getattr(st.examples, name)()


# -- the peers -------------------------------------------------------------------------------------
def _data(problem, N):
    """Basis data of the causal PCE (the same joint basis every path uses)."""
    from stochtp.lifting import lift

    lf = lift(problem, N)
    alive = [lf.alive(k) for k in range(N + 1)]
    return lf, alive


def solve_opti(problem, N):
    """The causal PCE problem as a user would write it with casadi.Opti."""
    import casadi as ca

    P = problem
    lf, alive = _data(P, N)
    Qt, Rt, St = P.fluctuation_weights
    dist = lf.noise_mean @ P.E.T
    opti = ca.Opti()
    X = [ca.DM(lf.initial[:, :alive[0]])]
    U = []
    J = 0
    for k in range(N):
        a = alive[k]
        Uk = opti.variable(P.m, a)
        Xn = opti.variable(P.n, a)
        Wk = np.zeros((P.n, a))
        Wk[:, 0] = dist[k]
        opti.subject_to(Xn == ca.mtimes(P.A, X[k]) + ca.mtimes(P.B, Uk) + Wk)
        U.append(Uk)
        X.append(ca.horzcat(Xn, ca.DM(lf.initial[:, a:alive[k + 1]])) if alive[k + 1] > a else Xn)
        xm, um = X[k][:, 0], Uk[:, 0]
        J += (ca.bilin(P.Q, xm, xm) + ca.bilin(P.R, um, um) + 2 * ca.bilin(P.S, xm, um)
              + ca.dot(P.q, xm) + ca.dot(P.r, um))
        if a > 1:
            xf, uf = X[k][:, 1:], Uk[:, 1:]
            J += (ca.dot(xf, ca.mtimes(Qt, xf)) + ca.dot(uf, ca.mtimes(Rt, uf))
                  + 2 * ca.dot(xf, ca.mtimes(St, uf)))
    J += ca.dot(X[N], ca.mtimes(P.Qf, X[N])) + ca.dot(P.qf, X[N][:, 0])
    for row in P.chance_rows:
        for k in row.steps(N):
            if k == 0 and not row.involves_input:
                continue
            y = ca.mtimes(row.c[None, :], X[k])
            if row.involves_input:
                y = y + ca.mtimes(row.d[None, :], U[k])
            mean, var = y[0], ca.sumsqr(y[1:])
            lam2 = row.tightening ** 2
            if row.upper is not None:
                opti.subject_to(mean <= row.upper)
                opti.subject_to(lam2 * var <= (row.upper - mean) ** 2)
            if row.lower is not None:
                opti.subject_to(mean >= row.lower)
                opti.subject_to(lam2 * var <= (mean - row.lower) ** 2)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
    sol = opti.solve()
    return float(sol.value(J))


def solve_opti_full(problem, N):
    """The PCE problem the way PolyOCP.jl formulates it, ported to casadi.Opti: every coefficient
    of the joint basis is a variable at every step (including the structurally zero ones), the
    dynamics hold per basis function, causality is an equality constraint on the inputs, and the
    cost and the chance constraints are summed coefficient by coefficient."""
    import casadi as ca

    P = problem
    lf, alive = _data(P, N)
    L = lf.L
    Qt, Rt, St = P.fluctuation_weights
    dist = lf.noise_mean @ P.E.T
    opti = ca.Opti()
    X = [opti.variable(P.n, N + 1) for _ in range(L)]  # X[j][:, k]: coefficient j of X(k)
    U = [opti.variable(P.m, N) for _ in range(L)]
    J = 0
    for j in range(L):
        Wj = dist.T.copy() if j == 0 else np.zeros((P.n, N))  # E W(k) on basis function j
        x0 = lf.initial[:, j] if lf.birth[j] == 0 else np.zeros(P.n)
        if lf.birth[j] > 0:
            Wj[:, lf.birth[j] - 1] = lf.initial[:, j]
        opti.subject_to(X[j][:, 0] == x0)
        opti.subject_to(X[j][:, 1:] == ca.mtimes(P.A, X[j][:, :-1]) + ca.mtimes(P.B, U[j]) + Wj)
        Qw, Rw, Sw = (P.Q, P.R, P.S) if j == 0 else (Qt, Rt, St)
        for k in range(N):
            x, u = X[j][:, k], U[j][:, k]
            J += ca.bilin(Qw, x, x) + ca.bilin(Rw, u, u) + 2 * ca.bilin(Sw, x, u)
        J += ca.bilin(P.Qf, X[j][:, N], X[j][:, N])
    J += sum(ca.dot(P.q, X[0][:, k]) + ca.dot(P.r, U[0][:, k]) for k in range(N)) + ca.dot(P.qf, X[0][:, N])
    for k in range(N):  # causality: no input coefficient on a germ not yet realised
        if alive[k] < L:
            opti.subject_to(ca.horzcat(*[U[j][:, k] for j in range(alive[k], L)]) == 0)
    for row in P.chance_rows:
        for k in row.steps(N):
            if k == 0 and not row.involves_input:
                continue
            y = [ca.dot(row.c, X[j][:, k]) + (ca.dot(row.d, U[j][:, k]) if row.involves_input else 0)
                 for j in range(L)]
            var = sum(yj ** 2 for yj in y[1:])
            for side, b in row.sides:
                gap = (b - y[0]) if side == "upper" else (y[0] - b)
                opti.subject_to(gap >= 0)
                opti.subject_to(row.tightening ** 2 * var - gap ** 2 <= 0)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
    sol = opti.solve()
    return float(sol.value(J))


def solve_cvxpy(problem, N):
    """The same SOCP in cvxpy (Clarabel)."""
    import cvxpy as cp

    P = problem
    lf, alive = _data(P, N)
    Qt, Rt, St = P.fluctuation_weights
    dist = lf.noise_mean @ P.E.T

    def factor(M):  # G with G'G = M (M PSD)
        w, V = np.linalg.eigh(0.5 * (M + M.T))
        keep = w > 1e-12 * max(1.0, w.max())
        return (V[:, keep] * np.sqrt(w[keep])).T

    G_mean = factor(np.block([[P.Q, P.S], [P.S.T, P.R]]))
    G_fl = factor(np.block([[Qt, St], [St.T, Rt]]))
    G_f = factor(P.Qf) if np.any(P.Qf) else None
    X = [lf.initial[:, :alive[0]]]
    U, cons, J = [], [], 0
    for k in range(N):
        a = alive[k]
        Uk = cp.Variable((P.m, a))
        Xn = cp.Variable((P.n, a))
        Wk = np.zeros((P.n, a))
        Wk[:, 0] = dist[k]
        cons.append(Xn == P.A @ X[k] + P.B @ Uk + Wk)
        U.append(Uk)
        Z = cp.vstack([X[k], Uk])
        J += cp.sum_squares(G_mean @ Z[:, 0]) + P.q @ Z[:P.n, 0] + P.r @ Z[P.n:, 0]
        if a > 1:
            J += cp.sum_squares(G_fl @ Z[:, 1:])
        X.append(cp.hstack([Xn, lf.initial[:, a:alive[k + 1]]]) if alive[k + 1] > a else Xn)
    if G_f is not None:
        J += cp.sum_squares(G_f @ X[N])
    J += P.qf @ X[N][:, 0]
    for row in P.chance_rows:
        for k in row.steps(N):
            if k == 0 and not row.involves_input:
                continue
            y = row.c @ X[k]
            if row.involves_input:
                y = y + row.d @ U[k]
            if row.upper is not None:
                cons.append(row.tightening * cp.norm(y[1:]) <= row.upper - y[0])
            if row.lower is not None:
                cons.append(row.tightening * cp.norm(y[1:]) <= y[0] - row.lower)
    prob = cp.Problem(cp.Minimize(J), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status != "optimal":
        raise RuntimeError(f"cvxpy/Clarabel returned {prob.status}")
    return float(prob.value)


def solve_numpy(problem, N):
    """Plain numpy: affine Riccati for the mean, Riccati gains for the fluctuations, and the
    propagation of every germ through the closed loop."""
    P = problem
    if P.chance_rows:
        raise ValueError("numpy Riccati: no chance constraints")
    lf, alive = _data(P, N)
    A, B = P.A, P.B
    Qt, Rt, St = P.fluctuation_weights
    dist = lf.noise_mean @ P.E.T
    Km, vm, Kf = [None] * N, [None] * N, [None] * N
    Pm, pm, Pf = P.Qf.copy(), 0.5 * P.qf, P.Qf.copy()
    for k in range(N - 1, -1, -1):
        G = P.R + B.T @ Pm @ B
        H = B.T @ Pm @ A + P.S.T
        nxt = Pm @ dist[k] + pm
        Km[k] = np.linalg.solve(G, H)
        vm[k] = np.linalg.solve(G, B.T @ nxt + 0.5 * P.r)
        pm = 0.5 * P.q + A.T @ nxt - H.T @ vm[k]
        Pm = P.Q + A.T @ Pm @ A - H.T @ Km[k]
        Gf = Rt + B.T @ Pf @ B
        Hf = B.T @ Pf @ A + St.T
        Kf[k] = np.linalg.solve(Gf, Hf)
        Pf = Qt + A.T @ Pf @ A - Hf.T @ Kf[k]
    L = lf.L
    X = np.zeros((N + 1, P.n, L))
    U = np.zeros((N, P.m, L))
    X[lf.birth, :, np.arange(L)] = lf.initial.T
    cost = 0.0
    for k in range(N):
        a = alive[k]
        U[k, :, 0] = -Km[k] @ X[k, :, 0] - vm[k]
        U[k, :, 1:a] = -Kf[k] @ X[k, :, 1:a]
        X[k + 1, :, :a] = A @ X[k, :, :a] + B @ U[k, :, :a]
        X[k + 1, :, 0] += dist[k]
        xm, um, xf, uf = X[k, :, 0], U[k, :, 0], X[k, :, 1:a], U[k, :, 1:a]
        cost += (xm @ P.Q @ xm + um @ P.R @ um + 2 * xm @ P.S @ um + P.q @ xm + P.r @ um
                 + np.sum(xf * (Qt @ xf)) + np.sum(uf * (Rt @ uf)) + 2 * np.sum(xf * (St @ uf)))
    cost += np.sum(X[N] * (P.Qf @ X[N])) + P.qf @ X[N, :, 0]
    return float(cost)


def run_path(path: str, problem_name: str, N: int) -> float:
    """Build and solve once, cold; returns the optimal cost."""
    import stochtp as st
    from stochtp.lifting import lift
    from stochtp.methods import METHODS

    problem = make_problem(problem_name)  # a fresh object: no compiled NLP is reused
    if path in ("pce", "moment", "riccati"):
        return st.solve(problem, N, method=path).cost
    if path == "riccati_raw":
        from stochtp.solution import stage_costs

        raw = METHODS["riccati"].run(problem, N, lift(problem, N), x0_mean=None, settings=st.Settings(), warm=None)
        return float(stage_costs(problem, raw.X, raw.U).sum())
    return {"opti": solve_opti, "opti_full": solve_opti_full, "cvxpy": solve_cvxpy,
            "numpy": solve_numpy}[path](problem, N)


def worker(spec: dict) -> None:
    """Run one (path, problem) series and print one JSON line per run."""
    try:  # warm-up (imports, first-call costs), not recorded
        run_path(spec["path"], spec["problem"], min(spec["horizons"]))
    except Exception:  # the timed runs below report the error
        pass
    for N in spec["horizons"]:
        for rep in range(spec["repeat"]):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                cost, error = run_path(spec["path"], spec["problem"], N), ""
            except Exception as exc:  # reported in the CSV, never hidden
                cost, error = float("nan"), f"{type(exc).__name__}: {exc}"[:200]
            elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MB (Linux: kB)
            print(json.dumps({"path": spec["path"], "problem": spec["problem"], "N": N, "rep": rep,
                              "seconds": elapsed, "cpu_seconds": cpu, "cost": cost, "peak_mb": peak, "error": error}), flush=True)
            if error or elapsed > spec["budget"]:
                return  # larger horizons would only take longer


def sweep_solve_time(path: str) -> dict:
    """Solve time (and wall time) of the whole paper sweep of Examples 1-3 on one path."""
    import stochtp as st

    out = {}
    for name in ("scalar_noise", "cstr", "cstr_variance"):
        problem = make_problem(name)
        t0 = time.perf_counter()
        solve_s = build_s = 0.0
        for N in st.examples.PAPER_HORIZONS[name]:
            sol = st.solve(problem, N, method=path)
            solve_s += sol.stats["solve_s"]
            build_s += sol.stats["build_s"]
        out[name] = {"solve_s": solve_s, "build_s": build_s, "wall_s": time.perf_counter() - t0}
    return out


# -- the plan --------------------------------------------------------------------------------------
def plan(quick: bool) -> list[dict]:
    import stochtp as st

    paper = {name: list(st.examples.PAPER_HORIZONS.get(name, st.examples.PAPER_HORIZONS["cstr"]))
             for name in PROBLEMS}
    if quick:
        scale = {"pce": [20, 40, 80], "moment": [20, 80, 250], "riccati": [20, 80, 250], "riccati_raw": [80, 250],
                 "numpy": [20, 80, 250], "opti": [20, 40], "opti_full": [20, 40], "cvxpy": [20, 40, 80]}
        paper = {k: v[-2:] for k, v in paper.items()}
    else:
        scale = {"pce": [20, 40, 80, 160, 250, 400], "moment": [20, 40, 80, 160, 250, 400, 600, 1000],
                 "riccati": [20, 40, 80, 160, 250, 400, 600, 1000],
                 "riccati_raw": [20, 40, 80, 160, 250, 400, 600, 1000],
                 "numpy": [20, 40, 80, 160, 250, 400, 600, 1000], "opti": [20, 40, 80, 160],
                 "opti_full": [20, 40, 80, 160],
                 "cvxpy": [20, 40, 80, 160, 250]}
    budget = {"opti": 60.0, "opti_full": 20.0, "cvxpy": 60.0}
    specs = []
    for path, Ns in scale.items():
        for name in PROBLEMS:
            chance = name in ("scalar_noise", "cstr_chance")
            if chance and path in ("riccati", "riccati_raw", "numpy"):
                continue
            if name == "scalar_noise":  # Example 1: its paper horizons, and long ones for the fast paths
                horizons = sorted(set(paper[name]) | ({100, 1000} if path == "moment" and not quick else set()))
                if path in ("pce", "cvxpy", "opti", "opti_full") and not quick:
                    horizons = sorted(set(horizons) | {48, 96})
            else:
                horizons = sorted(set(paper[name]) | set(Ns)) if name == "cstr_variance" else sorted(set(paper[name]) | {Ns[-1]})
            specs.append({"path": path, "problem": name, "horizons": horizons,
                          "repeat": 2 if quick else 3, "budget": budget.get(path, 120.0)})
    return specs


def fit_exponent(df: pd.DataFrame) -> float:
    d = df[df["N"] >= 40]
    if len(d) < 3:
        return float("nan")
    return float(np.polyfit(np.log(d["N"]), np.log(d["seconds"]), 1)[0])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, 2 repetitions (smoke run)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--paths", help="comma-separated paths to (re-)run; their rows replace those in an "
                                    "existing solvers.csv, the other paths' rows are kept")
    args = ap.parse_args(argv)
    if args.worker:
        worker(json.loads(args.worker))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    rows = []
    t_start = time.time()
    load0 = os.getloadavg()
    specs = plan(args.quick)
    previous = pd.DataFrame()
    if args.paths:
        chosen = set(args.paths.split(","))
        specs = [s for s in specs if s["path"] in chosen]
        if (out / "solvers.csv").exists():
            previous = pd.read_csv(out / "solvers.csv", keep_default_na=False,
                                   dtype={"error": str}).query("path not in @chosen")
    for i, spec in enumerate(specs):
        print(f"[{i + 1}/{len(specs)}] {spec['path']:12s} {spec['problem']:14s} N = {spec['horizons']}", flush=True)
        proc = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], env=env,
                              capture_output=True, text=True)
        for line in proc.stdout.splitlines():
            if line.startswith("{"):
                rows.append(json.loads(line))
        if proc.returncode != 0:
            print(proc.stderr[-2000:], file=sys.stderr)
    raw = pd.concat([previous, pd.DataFrame(rows)], ignore_index=True)
    raw["error"] = raw["error"].fillna("").astype(str)
    raw.to_csv(out / "solvers.csv", index=False)

    ok = raw[raw["error"] == ""]
    med = (ok.groupby(["problem", "path", "N"])
           .agg(seconds=("seconds", "median"), cpu_seconds=("cpu_seconds", "median"), cost=("cost", "median"),
                peak_mb=("peak_mb", "max"),
                runs=("seconds", "size")).reset_index())
    ref_cost = med[med["path"] == "pce"].set_index(["problem", "N"])["cost"]
    med["cost_rel_diff_vs_pce"] = [
        abs(c - ref_cost.get((p, n), np.nan)) / max(1.0, abs(ref_cost.get((p, n), np.nan)))
        for p, n, c in zip(med["problem"], med["N"], med["cost"], strict=True)]
    wide = med.pivot_table(index=["problem", "N"], columns="path", values="seconds")
    for peer in ("opti", "opti_full", "cvxpy"):
        if peer in wide and "pce" in wide:
            wide[f"{peer}/pce"] = wide[peer] / wide["pce"]
        if peer in wide and "moment" in wide:
            wide[f"{peer}/moment"] = wide[peer] / wide["moment"]
    for fast in ("riccati", "riccati_raw"):
        if fast in wide and "numpy" in wide:
            wide[f"{fast}/numpy"] = wide[fast] / wide["numpy"]
    med.to_csv(out / "solvers_summary.csv", index=False)
    wide.reset_index().to_csv(out / "solvers_wide.csv", index=False)
    expo = (med.groupby(["problem", "path"]).apply(fit_exponent, include_groups=False)
            .rename("exponent").reset_index())
    expo.to_csv(out / "solvers_exponents.csv", index=False)

    # the paper sweep on the fast paths, in this process
    sweeps = {path: sweep_solve_time(path) for path in ("moment", "pce")}
    with open(out / "solvers_sweep.json", "w") as fh:
        json.dump({"sweeps": sweeps, "machine": machine(), "load_before": load0,
                   "load_after": os.getloadavg(), "wall_s": time.time() - t_start,
                   "quick": args.quick}, fh, indent=2)

    plot(med, out / "solvers.png")
    (out / "solvers_table.md").write_text(markdown_table(med))
    pd.set_option("display.width", 200)
    pd.set_option("display.max_rows", 500)
    print(wide.round(4).to_string())
    print(expo.round(2).to_string(index=False))
    print("max |cost - pce cost| / max(1, |pce cost|):",
          f"{med['cost_rel_diff_vs_pce'].max():.2e}")
    for path, sw in sweeps.items():
        tot = {k: sum(v[k] for v in sw.values()) for k in ("solve_s", "build_s", "wall_s")}
        print(f"paper sweep (Examples 1-3, all horizons) on {path}: solve {tot['solve_s']:.3f} s, "
              f"build {tot['build_s']:.3f} s, wall {tot['wall_s']:.3f} s")
    print("load average before / after:", load0, os.getloadavg())


TABLE_ROWS = [("scalar_noise", 24), ("scalar_noise", 96), ("scalar_noise", 1000), ("cstr", 80), ("cstr", 400),
              ("cstr", 1000), ("cstr_variance", 80), ("cstr_variance", 160), ("cstr_variance", 250),
              ("cstr_variance", 400), ("cstr_variance", 1000), ("cstr_chance", 80), ("cstr_chance", 250),
              ("cstr_chance", 400), ("cstr_chance", 1000)]
TABLE_PATHS = ["pce", "moment", "riccati", "numpy", "opti_full", "opti", "cvxpy"]


def markdown_table(med: pd.DataFrame) -> str:
    """The README's table: median build + solve wall / CPU seconds (peak MB) per path, and the
    ratios of wall (CPU) times."""
    idx = med.set_index(["problem", "N", "path"])
    head = ("| problem | N | " + " | ".join(TABLE_PATHS)
            + " | Opti full / pce | Opti / pce | cvxpy / pce | Opti / moment |")
    lines = [head, "|" + "---|" * (len(TABLE_PATHS) + 6)]
    for prob, N in TABLE_ROWS:
        cells, secs, cpus = [], {}, {}
        for pth in TABLE_PATHS:
            if (prob, N, pth) in idx.index:
                r = idx.loc[(prob, N, pth)]
                secs[pth], cpus[pth] = r["seconds"], r["cpu_seconds"]
                cells.append(f"{r['seconds']:.3g} s / {r['cpu_seconds']:.3g} s ({r['peak_mb']:.0f} MB)")
            else:
                cells.append("—")
        if not secs:
            continue

        def ratio(a, b, secs=secs, cpus=cpus):
            if a not in secs or b not in secs:
                return "—"
            return f"{secs[a] / secs[b]:.1f}× ({cpus[a] / cpus[b]:.1f}×)"

        lines.append(f"| {prob} | {N} | " + " | ".join(cells)
                     + f" | {ratio('opti_full', 'pce')} | {ratio('opti', 'pce')} | {ratio('cvxpy', 'pce')}"
                     f" | {ratio('opti', 'moment')} |")
    return "\n".join(lines) + "\n"


def machine() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()}
    try:
        info["lscpu"] = subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()[:16]
    except OSError:
        pass
    import casadi

    info["casadi"] = casadi.__version__
    return info


COLORS = {"pce": "C3", "moment": "C1", "riccati": "C5", "riccati_raw": "C6", "numpy": "C2", "opti": "C0",
          "opti_full": "C7",
          "cvxpy": "C4"}


def plot(med: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    probs = [p for p in ("cstr_variance", "cstr_chance", "scalar_noise") if p in set(med["problem"])]
    fig, axes = plt.subplots(1, len(probs), figsize=(5 * len(probs), 4), squeeze=False)
    for ax, prob in zip(axes[0], probs, strict=True):
        for i, (pth, d) in enumerate(med[med["problem"] == prob].groupby("path")):
            ax.loglog(d["N"], d["seconds"], "o-", label=pth, ms=3, color=COLORS.get(pth, f"C{i}"))
        ax.set_title(prob)
        ax.set_xlabel("horizon N")
        ax.set_ylabel("build + solve [s] (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
