"""Scale: chance-constrained solves against the unconstrained closed form, for n states and N steps.

Problems (:func:`scale_problem`): random systems with ``n`` states, ``m`` inputs and noise on
every state (``n_w = n``), two-sided chance constraints on two states and one input
(``prob = 0.9``, Cantelli), bounds at 75 % (states) and 90 % (input) of the unconstrained spread
``mean ± λ·std`` over the horizon, so that they bind; with the input bounded at 75 % as well, most of
these systems cannot reduce their state spread enough (certified infeasible).  The seed of each
``(n, m)`` is the first whose problem is feasible at ``N = 100`` (``n ≤ 10``: solved by the moment path
with its certificate, or by the conic path; larger ``n``: by the conic path at ``N = 10``; an
infeasible one is certified by the conic path's certificate) (:func:`feasible_seed`).  The grid is ``n ∈ {2, 4, 10, 20, 50}`` × ``N ∈ {100, 400, 1000}``
plus the rows of the scale issue's table: ``n = 10, m = 4, N = 400``, ``n = 50, m = 10, N = 200``
and the CSTR of the paper's Example 3 with ``P[x_B ≥ −0.3] ≥ 0.8`` at ``N = 1000``.

Methods: ``riccati`` (the baseline), ``structured`` (:mod:`stochtp.transcribe.structured`), ``ipm``
(:mod:`stochtp.transcribe.socp`), ``moment``,
``conic`` and ``auto``.  Every (case, method) runs in a fresh process (peak memory is that process's maximum resident
set, the interpreter with stochtp imported included: ``baseline_mb``), three times on fresh
problem objects (no cached transcription), and the median is kept.  ``riccati`` solves the same
problem without its chance constraints: the ratio column is ``seconds / riccati seconds``.  A
method whose predicted time exceeds the budget (``--budget``, 120 s by default: the conic path's
:func:`stochtp.solve.conic_seconds`, the moment path's ``r · N · n⁴ + s · N``) is
recorded as ``skipped`` with the prediction.  Fits ``seconds ≈ a · n^p · N^q`` per method.

Writes ``results/scale.csv`` and ``results/scale_fit.csv``.

Usage::

    python benchmarks/bench_scale.py            # the whole grid (about 20 minutes on 2 cores)
    python benchmarks/bench_scale.py --quick    # n ≤ 10, N ≤ 400
    python benchmarks/bench_scale.py --methods auto --update   # re-measure one method, keep the rest
    python benchmarks/bench_scale.py --cases cstr_chance --update   # re-measure one case
    python benchmarks/bench_scale.py --goals --update   # re-measure the rows of the goals only
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"

GRID_N = (2, 4, 10, 20, 50)
GRID_HORIZONS = (100, 400, 1000)
GOALS = ((10, 4, 400), (50, 10, 200))
METHODS = ("riccati", "structured", "ipm", "moment", "conic", "auto")


def inputs_for(n: int) -> int:
    return {2: 2, 4: 2, 10: 4, 20: 6, 50: 10}.get(n, max(1, n // 5))


def scale_problem(n: int, m: int, seed: int = 0, frac: float = 0.75, frac_input: float = 0.9, probe: int = 60):
    """The random problem of the table (see the module docstring)."""
    import stochtp as st

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.95, 1.02) / max(abs(np.linalg.eigvals(A)))
    B = 0.3 * rng.normal(size=(n, m)) / np.sqrt(m)
    x0 = [st.Normal(float(v), 0.02) for v in 0.3 * rng.normal(size=n)]
    w = [st.Normal(0.0, 0.1) for _ in range(n)]
    base = st.StochasticLQ(A, B, x0=x0, w=w, Q=np.eye(n), R=5.0 * np.eye(m), Qf=np.eye(n))
    free = st.solve(base, probe)
    lam = st.Chance(state=0, lower=-1.0, upper=1.0, prob=0.9).tightening
    chances = []
    for kind, i in (("state", 0), ("state", 1), ("input", 0)):
        mean = free.input_mean[:, i] if kind == "input" else free.state_mean[:, i]
        std = np.sqrt(free.input_variance[:, i] if kind == "input" else free.state_variance[:, i])
        hi, lo = float((mean + lam * std).max()), float((mean - lam * std).min())
        centre, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
        f = frac_input if kind == "input" else frac
        chances.append(st.Chance(**{kind: i}, lower=centre - f * half, upper=centre + f * half, prob=0.9))
    return base.replace(chance=tuple(chances))


def feasible_seed(n: int, m: int, tries: int = 10) -> int:
    """The first seed whose problem is feasible (see the module docstring)."""
    import stochtp as st

    for seed in range(tries):
        try:
            st.solve(scale_problem(n, m, seed), 100 if n <= 10 else 10, method="auto" if n <= 10 else "conic")
            return seed
        except st.InfeasibleError:
            continue
    raise RuntimeError(f"no feasible problem with n = {n}, m = {m} among {tries} seeds")


def make(case: str, n: int, m: int, seed: int):
    import stochtp as st

    if case == "cstr_chance":
        return st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
    return scale_problem(n, m, seed)


def peak_rss_mb() -> float:
    """The peak resident set of this process image (``VmHWM``; ``getrusage``'s maximum would include
    the parent's memory at the fork before ``exec``)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def one(case: str, n: int, m: int, N: int, method: str, seed: int, repeats: int, budget: float = 120.0) -> dict:
    """Run in this (fresh) process: up to ``repeats`` solves on fresh problem objects (fewer when
    the first takes over a third of ``budget``)."""
    import stochtp as st

    baseline = peak_rss_mb()
    times, out = [], {}
    for _ in range(repeats):
        if times and times[0] * 3 > budget:
            break
        problem = make(case, n, m, seed)
        if method == "riccati":
            problem = problem.replace(chance=())
        t0 = time.perf_counter()
        try:
            sol = st.solve(problem, N, method=method)
            _ = sol.moments  # the means and variances every analysis starts from
            times.append(time.perf_counter() - t0)
            out = {"outcome": "solved", "cost": sol.cost, "iterations": int(sol.stats.iterations or 0),
                   "path": "+".join(a.method for a in sol.stats.attempts)}
        except (st.SolveError, st.ProblemError) as exc:
            times.append(time.perf_counter() - t0)
            out = {"outcome": f"{type(exc).__name__}:{getattr(exc, 'status', '')}", "cost": np.nan,
                   "iterations": 0, "path": ""}
            break
    out.update(seconds=float(np.median(times)), repeats=len(times), baseline_mb=baseline,
               peak_mb=peak_rss_mb())
    return out


def predicted(case: str, n: int, m: int, N: int, method: str, seed: int) -> float:
    """The time ``stochtp.solve``'s models predict for ``method`` (``auto``: its chain's first attempt)."""
    import importlib

    import stochtp as st

    if method == "riccati":
        return 0.0
    problem = make(case, n, m, seed)
    models = importlib.import_module("stochtp.solve")  # the time models auto orders its chain by
    if method == "auto":
        first = models._chain(problem, N, "auto", st.Settings())[0]
        method = first.method
    return {"conic": models.conic_seconds, "moment": models.moment_seconds, "structured": models.structured_seconds,
            "ipm": models.ipm_seconds}[method](problem, N)


def cases(quick: bool, goals: bool = False):
    rows = [] if goals else [("random", n, inputs_for(n), N) for n in GRID_N for N in GRID_HORIZONS
                             if not quick or (n <= 10 and N <= 400)]
    rows += [("random", n, m, N) for n, m, N in GOALS if not quick or n <= 10]
    rows.append(("cstr_chance", 2, 1, 1000))
    seen, unique = set(), []
    for r in rows:
        if r not in seen:
            seen.add(r)
            unique.append(r)
    return unique


def write(rows: list[dict]) -> pd.DataFrame:
    """``results/scale.csv`` from the rows so far (written after every run: a long run keeps its
    measurements when stopped), with the ratio to ``riccati`` of the same case."""
    df = pd.DataFrame(rows)
    ric = df[df.method == "riccati"].set_index(["case", "n", "m", "N"])["seconds"]
    df["ratio_to_riccati"] = [s / ric.get((c, n, m, N), np.nan) for c, n, m, N, s in
                              zip(df.case, df.n, df.m, df.N, df.seconds, strict=True)]
    RESULTS.mkdir(exist_ok=True)
    df.to_csv(RESULTS / "scale.csv", index=False)
    return df


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--goals", action="store_true", help="only the issue's rows (n = 10, N = 400; n = 50, N = 200; the CSTR)")
    ap.add_argument("--budget", type=float, default=120.0, help="skip runs predicted to take longer (s)")
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS),
                    help="measure only these methods (with --update: replace their rows of results/scale.csv)")
    ap.add_argument("--update", action="store_true", help="keep the other methods' rows of results/scale.csv")
    ap.add_argument("--cases", nargs="+", choices=("random", "cstr_chance"), default=None,
                    help="measure only these cases (with --update: replace only their rows)")
    ap.add_argument("--one", nargs=7, metavar=("CASE", "n", "m", "N", "METHOD", "SEED", "REPEATS"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        case, n, m, N, method, seed, repeats = args.one
        print(json.dumps(one(case, int(n), int(m), int(N), method, int(seed), int(repeats), args.budget)))
        return
    rows = []
    if args.update and (RESULTS / "scale.csv").exists():
        old = pd.read_csv(RESULTS / "scale.csv")
        rows = [r for r in old.drop(columns=["ratio_to_riccati"], errors="ignore").to_dict("records")
                if r["method"] not in args.methods or (args.cases is not None and r["case"] not in args.cases)
                or (args.goals and (r["case"], r["n"], r["m"], r["N"]) not in cases(False, True))]
    seeds: dict = {}
    for case, n, m, N in cases(args.quick, args.goals):
        if args.cases is not None and case not in args.cases:
            continue
        if case == "random" and (n, m) not in seeds:
            seeds[n, m] = feasible_seed(n, m)
        seed = seeds.get((n, m), 0) if case == "random" else 0
        for method in args.methods:
            pred = predicted(case, n, m, N, method, seed)
            row = {"case": case, "n": n, "m": m, "N": N, "seed": seed, "method": method, "predicted_s": pred}
            if pred > args.budget:
                row.update(outcome="skipped", seconds=np.nan)
            else:
                repeats = 3 if pred * 3 <= args.budget else 1
                try:
                    proc = subprocess.run([sys.executable, __file__, "--budget", str(args.budget), "--one", case,
                                           str(n), str(m), str(N), method, str(seed), str(repeats)],
                                          capture_output=True, text=True,
                                          timeout=max(1.5 * args.budget, 5 * pred))
                except subprocess.TimeoutExpired:
                    proc = None
                if proc is None:
                    row.update(outcome="timeout", seconds=np.nan)
                elif proc.returncode != 0:
                    row.update(outcome=f"crashed:{proc.returncode}", seconds=np.nan, message=proc.stderr[-300:])
                else:
                    row.update(json.loads(proc.stdout.strip().splitlines()[-1]))
            rows.append(row)
            print({k: row.get(k) for k in ("case", "n", "N", "method", "outcome", "seconds", "peak_mb")}, flush=True)
            write(rows)
    df = write(rows)
    fits = []
    for method, g in df[(df.case == "random") & (df.outcome == "solved")].groupby("method"):
        if g.n.nunique() >= 2 and g.N.nunique() >= 2 and len(g) >= 3:
            X = np.column_stack([np.ones(len(g)), np.log(g.n), np.log(g.N)])
            coef, *_ = np.linalg.lstsq(X, np.log(g.seconds.to_numpy()), rcond=None)
            fits.append({"method": method, "a": float(np.exp(coef[0])), "exponent_n": float(coef[1]),
                         "exponent_N": float(coef[2]), "points": len(g)})
    pd.DataFrame(fits).to_csv(RESULTS / "scale_fit.csv", index=False)
    print(pd.DataFrame(fits))


if __name__ == "__main__":
    main()
