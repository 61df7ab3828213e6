"""Closed-loop MPC on the mass-spring-damper of ``tests/helpers/problems.py`` (N = 15), where the input
and position chance constraints bind and some measured states leave the OCP infeasible.

Runs ``st.mpc(problem, 15, steps, runs=runs, seed=1)`` in this process and on a
``ProcessPoolExecutor`` of 2 workers (wall time of the call, which includes the workers' start and
their builds) and reports the failed runs, the softened steps and how the steps were served.

Writes ``results/mpc_msd.csv``.

Usage::

    python benchmarks/bench_mpc_msd.py                   # 100 runs x 40 steps
    python benchmarks/bench_mpc_msd.py --runs 1000 --steps 50 --workers-only
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd

import stochtp as st

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent / "tests"))
from helpers.problems import msd_problem  # noqa: E402


def one(runs: int, steps: int, workers: int) -> dict:
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            cl = st.mpc(msd_problem(), 15, steps, runs=runs, seed=1, progress=False, executor=pool)
    else:
        cl = st.mpc(msd_problem(), 15, steps, runs=runs, seed=1, progress=False)
    wall = time.perf_counter() - t0
    t = cl.summary.iloc[0]
    return {"runs": runs, "steps": steps, "workers": workers, "wall_s": wall, "failed_runs": len(cl.failures),
            "explicit_steps": int(t["explicit"]), "resolved_steps": int(t["nlp"]), "softened_steps": int(t["softened"]),
            "median_step_s": float(t["median_s"])}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--workers-only", action="store_true")
    args = parser.parse_args(argv)
    rows = [] if args.workers_only else [one(args.runs, args.steps, 1)]
    rows.append(one(args.runs, args.steps, 2))
    df = pd.DataFrame(rows)
    print(df.to_string(index=False))
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / "mpc_msd.csv"
    if out.exists():
        old = pd.read_csv(out)
        keep = ~old.set_index(["runs", "steps", "workers"]).index.isin(df.set_index(["runs", "steps", "workers"]).index)
        df = pd.concat([old[keep], df], ignore_index=True)
    df.to_csv(out, index=False)


if __name__ == "__main__":
    main()
