"""The fast path on the test family: every method against the conic reference, with wall-time limits.

Members: the family of ``tests/helpers/family.py`` (``benchmarks/family.py`` prints its composition),
``--subset small|medium|large|all|selection``, ``--members NAME ...``, ``--limit K`` (the first K of them).

Methods (``--methods``): ``conic`` (the reference: the causal PCE SOCP by Clarabel, with certificates),
``structured``, ``auto`` and ``riccati`` (the same problem without its chance constraints: the baseline
of ``ratio_to_riccati``).  Each (member, method) runs in a worker process that has solved a small
problem once (numba's cache loaded), on fresh problem objects, ``--repeats`` times (once where the
first run takes over ``--repeat-below`` seconds or does not solve), and the median time is kept.

Every call has a wall-time limit ``--time-limit`` (seconds) through ``st.Settings``: Clarabel's
``time_limit`` (each run of the conic path's ladder), ``structured.max_seconds``, ``ipm.max_seconds``,
IPOPT's ``max_wall_time`` (``auto``'s moment attempt) and ``time_limit`` for the whole call.  The worker itself is stopped when a call overruns its limits (``outcome = timeout``), and a
new one takes the next call.  ``conic`` is ``skipped`` where its predicted time
(:func:`stochtp.solve.conic_seconds`) exceeds ``--budget``.

Recorded per (member, method): ``outcome`` (``solved``, ``infeasible`` with ``certificate`` =
``certificate`` / ``data`` / ``none``, ``failed``, ``timeout``, ``skipped``), the error type and solver
status, the cost and its relative difference to conic's, the iterations of the accepted run
(``iterations``) and of all runs (``total_iterations``, ``attempts``), seconds, seconds per iteration,
the ratio to riccati and to the fastest single method (``conic`` or ``structured``, solved), with the
member's metadata (``n``, ``m``, ``N``, size, regime tags, the family's ``feasible``).  ``truth`` is
the family's ``feasible`` where known, else conic's answer.

Writes ``results/<out>.csv`` (one row per member and method, rewritten after every member) and
``results/<out>_summary.csv`` (one row per method, :func:`summarise`).  ``--out`` is ``fastpath`` by
default; the measurements of the structured method before its rewrite are ``fastpath_before``.

Usage::

    python benchmarks/bench_fastpath.py --subset small                      # every small member
    python benchmarks/bench_fastpath.py --subset small --out fastpath_before --repeats 1
    python benchmarks/bench_fastpath.py --members quadrotor-N50 inventory-N60 --methods conic auto
    python benchmarks/bench_fastpath.py --summarise-only --out fastpath_before
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent / "tests"))

METHODS = ("conic", "ipm", "structured", "auto", "riccati", "ipm_exact", "auto_ordered")
#: Benchmark variants of a method: ``ipm_exact`` is ``ipm`` with exact Newton steps (the whole Schur
#: complement, ``Settings.ipm.window_tol = 0``), against its windowed default.
#: ``auto_ordered`` is ``auto`` with every method a candidate before the conic path, in the order of the
#: predicted times alone (no threshold of the conic path's predicted time, no least number of states).
VARIANTS = {"ipm_exact": ("ipm", {"ipm": {"window_tol": 0.0}}),
            "auto_ordered": ("auto", {"auto": {"structured_first_above": 0.0, "structured_min_states": 1}})}
#: Single methods that solve the constrained problem: the fastest of them is what ``auto`` is held to.
SINGLE = ("conic", "ipm", "structured")
#: Relative cost difference to conic's above which a solution counts as wrong.
COST_RTOL = 1e-7


# -- the worker ---------------------------------------------------------------------------------

def _settings(st, method: str, limit: float):
    """``st.Settings`` with every wall-time limit the method has set to ``limit`` seconds."""
    method, extra = VARIANTS.get(method, (method, {}))
    fields = {name: dict(options) for name, options in extra.items()}
    if method in ("conic", "auto"):
        fields["clarabel"] = {"time_limit": float(limit)}
    for section in ("structured", "ipm"):
        if method in (section, "auto"):
            fields[section] = {**fields.get(section, {}), "max_seconds": float(limit)}
    if method == "auto":
        fields["ipopt"] = {"max_wall_time": float(limit)}
    fields["time_limit"] = float(limit)
    return st.Settings(**fields)


def _attempts(sol_or_exc) -> list[dict]:
    """The attempts of a solve as dicts (``Attempt`` objects or dicts)."""
    raw = getattr(sol_or_exc, "attempts", None)
    if raw is None and hasattr(sol_or_exc, "stats"):
        raw = sol_or_exc.stats.attempts
    out = []
    for a in raw or ():
        out.append(dict(a) if isinstance(a, dict) else (a.as_dict() if hasattr(a, "as_dict") else vars(a)))
    return out


def run_one(st, member, method: str, repeats: int, limit: float, repeat_below: float) -> dict:
    """Solve ``member`` by ``method`` up to ``repeats`` times on fresh problem objects (in this process)."""
    times, out = [], {}
    for _ in range(repeats):
        problem = member.fresh()
        if method == "riccati":
            problem = problem.replace(chance=())
        settings = _settings(st, method, limit)
        t0 = time.perf_counter()
        try:
            sol = st.solve(problem, member.N, method=VARIANTS.get(method, (method,))[0], settings=settings)
            _ = sol.moments  # the means and variances every analysis starts from
            times.append(time.perf_counter() - t0)
            attempts = _attempts(sol)
            out = {"outcome": "solved", "error": "", "status": str(sol.stats.solver_status), "cost": float(sol.cost),
                   "method_used": sol.stats.method, "iterations": int(sol.stats.iterations or 0),
                   "total_iterations": int(sum(int(a.get("iterations") or 0) for a in attempts)),
                   "attempts": "+".join(f"{a.get('method')}:{a.get('status')}" for a in attempts),
                   "certificate": ""}
        except st.SolveError as exc:
            times.append(time.perf_counter() - t0)
            attempts = _attempts(exc)
            infeasible = isinstance(exc, st.InfeasibleError)
            cert = ""
            if infeasible:
                cert = ("certificate" if getattr(exc, "certificate", None) is not None else
                        "data" if str(exc.status).startswith("infeasible_") else "none")
            out = {"outcome": "infeasible" if infeasible else "failed", "error": type(exc).__name__,
                   "status": str(exc.status), "cost": np.nan, "method_used": attempts[-1]["method"] if attempts else "",
                   "iterations": int(exc.iterations or 0),
                   "total_iterations": int(sum(int(a.get("iterations") or 0) for a in attempts)),
                   "attempts": "+".join(f"{a.get('method')}:{a.get('status')}" for a in attempts),
                   "certificate": cert}
        except (st.ProblemError, MemoryError) as exc:
            times.append(time.perf_counter() - t0)
            out = {"outcome": "failed", "error": type(exc).__name__, "status": str(exc)[:80], "cost": np.nan,
                   "method_used": "", "iterations": 0, "total_iterations": 0, "attempts": "", "certificate": ""}
        if out["outcome"] == "failed" or times[0] > repeat_below:
            break
    out.update(seconds=float(np.median(times)), repeats=len(times))
    return out


def _warm_up(st) -> None:
    """One small chance-constrained solve by every method: numba's cache and Clarabel loaded."""
    p = st.StochasticLQ([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]], x0=[st.Normal(0.5, 0.01), st.Normal(0, 0.01)],
                        w=[st.Normal(0, 0.02), st.Normal(0, 0.02)], Q=np.eye(2), R=0.1, Qf=np.eye(2),
                        chance=[st.Chance(state=0, lower=-0.6, upper=0.6, prob=0.9)])
    for method in ("conic", "ipm", "structured", "riccati"):
        try:
            st.solve(p if method != "riccati" else p.replace(chance=()), 12, method=method)
        except st.SolveError:
            pass


def worker() -> int:
    """Serve requests (one JSON object per line on stdin), answer one JSON object per line on stdout."""
    from helpers.family import member as get_member

    import stochtp as st

    _warm_up(st)
    print(json.dumps({"ready": True}), flush=True)
    built = {}
    for line in sys.stdin:
        req = json.loads(line)
        name = req["member"]
        if name not in built:
            built[name] = get_member(name)
        res = run_one(st, built[name], req["method"], int(req["repeats"]), float(req["limit"]),
                      float(req["repeat_below"]))
        print(json.dumps(res, default=float), flush=True)
    return 0


class Worker:
    """A worker process and a thread that reads its answers (so that a read can time out)."""

    def __init__(self):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)
        self.lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        ready = self.lines.get(timeout=300)
        if ready is None or not json.loads(ready).get("ready"):
            raise RuntimeError("the worker did not start")

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def ask(self, request: dict, timeout: float) -> dict | None:
        """The answer, or ``None`` when the worker overran ``timeout`` (it is then stopped)."""
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            self.stop()
            return None
        if line is None:
            self.stop()
            return {"outcome": "failed", "error": "WorkerDied", "status": f"exit {self.proc.poll()}"}
        return json.loads(line)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None


# -- the driver ---------------------------------------------------------------------------------

def _call_timeout(method: str, limit: float, repeats: int) -> float:
    """How long a call may take before its worker is stopped: the limits of every run it can make."""
    runs = {"conic": 3, "ipm": 3, "structured": 1.5, "auto": 5, "riccati": 1}[VARIANTS.get(method, (method,))[0]]
    return repeats * (runs * limit + 30.0) + 30.0


def derive(frame: pd.DataFrame) -> pd.DataFrame:
    """Columns computed across methods: relative cost difference to conic's, ratios to riccati and to the
    fastest single method, seconds per iteration, and ``truth`` (the family's feasibility, else conic's)."""
    df = frame.copy()
    solved = df["outcome"] == "solved"
    conic = df[(df.method == "conic") & solved].set_index("member")["cost"]
    ric = df[(df.method == "riccati") & solved].set_index("member")["seconds"]
    single = df[df.method.isin(SINGLE) & solved].groupby("member")["seconds"].min()
    ref = df["member"].map(conic)
    constrained = df["method"] != "riccati"
    df["cost_rel_err"] = np.where(solved & ref.notna() & constrained,
                                  (df["cost"] - ref).abs() / np.maximum(1.0, ref.abs()), np.nan)
    df["ratio_to_riccati"] = df["seconds"] / df["member"].map(ric)
    df["ratio_to_fastest"] = (df["seconds"] / df["member"].map(single)).where(constrained)
    iters = df["iterations"].where(df["iterations"] > 0)
    df["s_per_iteration"] = df["seconds"] / iters
    conic_out = df[df.method == "conic"].set_index("member")["outcome"]

    def truth(row):
        if isinstance(row["feasible"], (bool, np.bool_)) or row["feasible"] in ("True", "False"):
            return str(row["feasible"]) == "True"
        got = conic_out.get(row["member"])
        return True if got == "solved" else False if got == "infeasible" else None

    df["truth"] = [truth(r) for _, r in df.iterrows()]
    return df


def _n10_N400(df):
    return (df["n"] == 10) & (df["N"] == 400)


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    """One row per method: shares converged (of the feasible members it ran on, not skipped) and certified
    (of the infeasible ones), wrong answers, iterations, largest cost difference to conic, ratios to riccati (at n = 10,
    N = 400 and overall) and to the fastest single method."""
    rows = []
    for method, g in df.groupby("method", sort=False):
        ran = g[g.outcome != "skipped"]  # the shares are of the members the method ran on
        truth = ran["truth"]
        feas = ran[truth.eq(True)] if method != "riccati" else ran
        infeas = ran[truth.eq(False)] if method != "riccati" else ran.iloc[0:0]
        solved = g[g.outcome == "solved"]
        wrong = solved[(solved["truth"].eq(False)) | (solved["cost_rel_err"] > COST_RTOL)] if method != "riccati" \
            else solved.iloc[0:0]
        conv = feas[(feas.outcome == "solved") & ~feas.index.isin(wrong.index)]
        cert = infeas[infeas.outcome == "infeasible"]
        it = solved["iterations"][solved["iterations"] > 0]
        r10 = solved[_n10_N400(solved)]["ratio_to_riccati"]
        rows.append({
            "method": method, "members": len(g), "feasible": len(feas), "converged": len(conv),
            "share_converged": len(conv) / len(feas) if len(feas) else np.nan,
            "infeasible": len(infeas), "certified": len(cert),
            "share_certified": len(cert) / len(infeas) if len(infeas) else np.nan,
            "wrong": len(wrong), "failed": int((g.outcome == "failed").sum()),
            "timeouts": int((g.outcome == "timeout").sum()), "skipped": int((g.outcome == "skipped").sum()),
            "median_iterations": float(it.median()) if len(it) else np.nan,
            "max_iterations": float(it.max()) if len(it) else np.nan,
            "median_s_per_iteration": float(solved["s_per_iteration"].median()) if len(solved) else np.nan,
            "max_cost_rel_err": float(solved["cost_rel_err"].max()) if solved["cost_rel_err"].notna().any() else np.nan,
            "median_ratio_to_riccati": float(solved["ratio_to_riccati"].median()) if len(solved) else np.nan,
            "max_ratio_to_riccati_n10_N400": float(r10.max()) if len(r10) else np.nan,
            "median_ratio_to_fastest": float(solved["ratio_to_fastest"].median()) if len(solved) else np.nan,
            "max_ratio_to_fastest": float(solved["ratio_to_fastest"].max()) if len(solved) else np.nan,
        })
    return pd.DataFrame(rows)


def write(rows: list[dict], out: str) -> pd.DataFrame:
    RESULTS.mkdir(exist_ok=True)
    df = derive(pd.DataFrame(rows))
    df.to_csv(RESULTS / f"{out}.csv", index=False)
    summarise(df).to_csv(RESULTS / f"{out}_summary.csv", index=False)
    return df


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--subset", default="small", choices=["small", "medium", "large", "all", "selection"])
    ap.add_argument("--members", nargs="+", help="these members (by name) instead of a subset")
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    ap.add_argument("--limit", type=int, help="the first K members of the subset")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--repeat-below", type=float, default=5.0, help="repeat only runs shorter than this (s)")
    ap.add_argument("--time-limit", type=float, default=60.0, help="wall-time limit of each solver run (s)")
    ap.add_argument("--budget", type=float, default=120.0, help="skip conic where predicted slower (s)")
    ap.add_argument("--out", default="fastpath", help="results/<out>.csv and results/<out>_summary.csv")
    ap.add_argument("--summarise-only", action="store_true", help="recompute the derived columns and summary")
    args = ap.parse_args(argv)
    if args.worker:
        return worker()
    if args.summarise_only:
        df = pd.read_csv(RESULTS / f"{args.out}.csv", keep_default_na=False, na_values=[""])
        base = [c for c in df.columns if c not in ("cost_rel_err", "ratio_to_riccati", "ratio_to_fastest",
                                                  "s_per_iteration", "truth")]
        df = derive(df[base])
        df.to_csv(RESULTS / f"{args.out}.csv", index=False)
        summary = summarise(df)
        summary.to_csv(RESULTS / f"{args.out}_summary.csv", index=False)
        print(summary.to_string())
        return 0

    import importlib

    from helpers.family import member as get_member
    from helpers.family import subset

    models = importlib.import_module("stochtp.solve")
    members = [get_member(n) for n in args.members] if args.members else subset(args.subset)
    if args.limit:
        members = members[:args.limit]
    order = [m for m in dict.fromkeys(("riccati", *METHODS)) if m in args.methods]
    rows: list[dict] = []
    w = Worker()
    t_start = time.perf_counter()
    try:
        for i, mem in enumerate(members):
            meta = mem.row()
            predicted = models.conic_seconds(mem.problem, mem.N)
            for method in order:
                base = {**meta, "method": method, "conic_predicted_s": predicted}
                if method == "conic" and predicted > args.budget:
                    rows.append({**base, "outcome": "skipped", "status": f"predicted {predicted:.3g} s",
                                 "seconds": np.nan})
                    continue
                if not w.alive:
                    w = Worker()
                req = {"member": mem.name, "method": method, "repeats": args.repeats, "limit": args.time_limit,
                       "repeat_below": args.repeat_below}
                timeout = _call_timeout(method, args.time_limit, args.repeats)
                t0 = time.perf_counter()
                res = w.ask(req, timeout)
                if res is None:
                    res = {"outcome": "timeout", "error": "", "status": f"over {timeout:.0f} s",
                           "seconds": time.perf_counter() - t0}
                rows.append({**base, **res})
            df = write(rows, args.out)
            last = df[df.member == mem.name]
            cells = " ".join(f"{r.method}={r.outcome}({r.seconds:.2g}s,{int(r.iterations) if r.iterations == r.iterations else 0}it)"
                             for r in last.itertuples())
            print(f"[{i + 1}/{len(members)} {time.perf_counter() - t_start:.0f}s] {mem.name} {mem.size} "
                  f"feasible={mem.feasible}: {cells}", flush=True)
    finally:
        w.stop()
    df = write(rows, args.out)
    print(summarise(df).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
