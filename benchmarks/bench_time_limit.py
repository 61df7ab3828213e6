"""Time limits and budgets: how far past the time it was given a stopped solve runs.

The tests of ``Settings.time_limit`` and of ``auto``'s budgets check what the stopped runs record (their
status, outcome, budget); how long they took is measured here, as a ratio to a baseline timed in the
same run, the median over ``--repeats`` repetitions (5 by default):

* ``limit_moment``, ``limit_structured``, ``limit_conic``, ``limit_pce``: the wall time of a call stopped
  by ``Settings.time_limit`` over that limit (the mass-spring-damper at ``N = 10`` for the reduced NLP,
  whose two IPOPT runs take over 10 s without it; Example 2 at ``N = 24`` for the structured method
  without its stopping tests; the ``scale_problem(6, 2, 0)`` of ``bench_scale.py`` at ``N = 30`` for the
  conic path and the PCE NLP).  Building the transcription, the solver's setup and the iteration under
  way are not interrupted, so the ratio is above 1; the tests used to hold it below about 3 to 5;
* ``auto_budget``: ``auto`` on Example 2 at ``N = 24`` with a structured attempt that never converges in
  front of the conic path, over the conic path alone (its own solve, built once): the attempt is given
  ``MIN_BUDGET``, so the call takes about ``2 t + MIN_BUDGET``;
* ``budget_structured``: the seconds of that structured attempt over the budget it was given.

``ratio`` is the median ratio, ``seconds`` and ``baseline_s`` the medians of the two times.  Writes
``results/time_limit.csv``.

Usage::

    python benchmarks/bench_time_limit.py              # about a minute on 2 cores
    python benchmarks/bench_time_limit.py --repeats 3
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent))
sys.path.insert(0, str(ROOT.parent / "tests"))

from helpers.problems import msd_problem  # noqa: E402

import stochtp as st  # noqa: E402

solve_module = importlib.import_module("stochtp.solve")

#: the structured method without its own stopping tests: on Example 2 it runs until a limit stops it
ENDLESS = {"first_above": 0.0, "min_states": 1, "max_iter": 10_000, "stall": 10_000, "ipm_time": (0.0, 0.0, 1e9)}


def _scale_problem():
    spec = importlib.util.spec_from_file_location("bench_scale", ROOT / "bench_scale.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench.scale_problem(6, 2, 0)


def _stopped(problem, N, **kw) -> float:
    """Wall seconds of a solve that a limit stops (it must raise)."""
    t0 = time.perf_counter()
    try:
        st.solve(problem, N, **kw)
    except st.SolveError:
        return time.perf_counter() - t0
    raise RuntimeError(f"the solve of N = {N} with {kw} was not stopped")


def limits(repeats: int) -> list[dict]:
    scale = _scale_problem()
    cases = [("limit_moment", msd_problem(), 10, "moment", 1.0, None),
             ("limit_structured", st.examples.scalar_noise(), 24, "structured", 0.3, ENDLESS),
             ("limit_conic", scale, 30, "conic", 0.2, None),
             ("limit_pce", scale, 30, "pce", 0.2, None)]
    rows = []
    for name, problem, N, method, limit, structured in cases:
        kw = {"method": method, "settings": st.Settings(time_limit=limit, **({"structured": structured}
                                                                              if structured else {}))}
        times = [_stopped(problem, N, **kw) for _ in range(repeats)]
        rows.append({"case": name, "seconds": statistics.median(times), "baseline_s": limit,
                     "ratio": statistics.median(t / limit for t in times), "repeats": repeats})
        print(rows[-1], flush=True)
    return rows


def budgets(repeats: int) -> list[dict]:
    problem = st.examples.scalar_noise()
    st.solve(problem, 24, method="conic")  # built once, as the chain finds it
    totals, refs, over, given = [], [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        st.solve(problem, 24, method="conic")
        refs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sol = st.solve(problem, 24, settings=st.Settings(structured=ENDLESS))
        totals.append(time.perf_counter() - t0)
        first = sol.stats.attempts[0]
        over.append(first.seconds / first.budget)
        given.append(first.budget)
    return [{"case": "auto_budget", "seconds": statistics.median(totals), "baseline_s": statistics.median(refs),
             "ratio": statistics.median(t / r for t, r in zip(totals, refs, strict=True)), "repeats": repeats},
            {"case": "budget_structured", "seconds": statistics.median(g * o for g, o in zip(given, over, strict=True)),
             "baseline_s": statistics.median(given), "ratio": statistics.median(over), "repeats": repeats}]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=RESULTS / "time_limit.csv")
    args = parser.parse_args(argv)
    # the structured method's compiled kernels loaded first (numba's cache), so that the limits meet
    # its iterations and not its compilation
    try:
        st.solve(st.examples.scalar_noise(), 4, method="structured", settings=st.Settings(structured={"max_iter": 1}))
    except st.SolveError:
        pass
    frame = pd.DataFrame(limits(args.repeats) + budgets(args.repeats))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(args.out, index=False)
    print(frame.to_string(index=False))


if __name__ == "__main__":
    main()
