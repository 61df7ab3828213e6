"""A parameter sweep through 1 and 2 worker processes, against the in-process loop.

The sweep: the paper's CSTR with variance penalty (Example 3), horizons × weights gamma
(default 4 horizons × 25 weights = 100 points), solved by the full causal PCE NLP (``--method pce``,
CasADi + IPOPT: the path whose cost calls for worker processes; ``--method auto`` takes the Riccati
closed form here, a few milliseconds a point, where process overhead dominates).  Every configuration runs the whole
``st.sweep`` call, including starting the process pool, ``--repeats`` times; the table
gives the medians and the ratios to the in-process run of the same invocation.

    python benchmarks/bench_sweep.py                       # 100 points, 3 repeats
    python benchmarks/bench_sweep.py --horizons 10 20 --gammas 3 --repeats 1   # smoke run
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's stochtp
import stochtp as st


def _burn(n: int) -> float:
    """A pure-Python CPU loop; its time alone vs two at once measures the free cores."""
    t0 = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i
    return time.perf_counter() - t0


def free_cores(n: int = 5_000_000) -> float:
    """Effective number of free cores for 2 processes: 2·t(one alone) / t(two at once) (2 on an idle
    2-core machine, 1 when other jobs hold a core)."""
    with ProcessPoolExecutor(2) as pool:
        list(pool.map(_burn, [1000] * 2))
        alone = statistics.median(pool.submit(_burn, n).result() for _ in range(3))
        both = statistics.median(max(pool.map(_burn, [n, n])) for _ in range(3))
    return 2 * alone / both


def run(workers: int, horizons, gammas, method: str) -> tuple[float, st.Sweep]:
    problem = st.examples.cstr_variance()
    t0 = time.perf_counter()
    if workers == 0:
        sw = st.sweep(problem, horizons, grid={"gamma": gammas}, progress=False, method=method)
    else:
        with ProcessPoolExecutor(workers) as pool:
            sw = st.sweep(problem, horizons, grid={"gamma": gammas}, progress=False, method=method,
                          executor=pool)
    return time.perf_counter() - t0, sw


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--horizons", type=int, nargs="+", default=[20, 40, 60, 80])
    ap.add_argument("--gammas", type=int, default=25, help="number of weights: 0 and a log grid up to 1e4")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--method", default="pce", help="solution method of every point (default pce)")
    args = ap.parse_args(argv)
    gammas = [0.0, *np.logspace(0, 4, args.gammas - 1).tolist()][: args.gammas]
    points = len(args.horizons) * len(gammas)
    configs = {"in-process loop": 0, "1 worker process": 1, "2 worker processes": 2}
    times = {name: [] for name in configs}
    load_before = os.getloadavg()[0]
    cores_before = free_cores()
    ref = None
    for _ in range(args.repeats):
        for name, workers in configs.items():  # interleaved, so drifts in machine load hit all alike
            t, sw = run(workers, args.horizons, gammas, args.method)
            times[name].append(t)
            if ref is None:
                ref = sw
            else:  # the same numbers whichever way they were computed
                assert all(np.array_equal(sw[k].X, ref[k].X) for k in ref.solutions)
    base = statistics.median(times["in-process loop"])
    print(f"stochtp {st.__version__}, Python {platform.python_version()}, {os.cpu_count()} CPUs; "
          f"{points} points (N in {args.horizons} x {len(gammas)} gammas, method {args.method}), "
          f"median of {args.repeats}")
    print(f"solver time inside the sweep (sum of build_s + solve_s): "
          f"{(ref.summary['build_s'] + ref.summary['solve_s']).sum():.2f} s")
    print("| configuration | median wall time (s) | runs (s) | ratio to in-process |")
    print("|---|---|---|---|")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"| {name} | {med:.2f} | {', '.join(f'{t:.2f}' for t in ts)} | {med / base:.2f} |")
    one, two = statistics.median(times["1 worker process"]), statistics.median(times["2 worker processes"])
    print(f"speed-up of 2 over 1 worker process: {one / two:.2f}x")
    print(f"1-minute load average of the machine: {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
          f"free cores for 2 processes (pure-Python loop, 2 = idle): {cores_before:.2f} before, "
          f"{free_cores():.2f} after")


if __name__ == "__main__":
    main()
