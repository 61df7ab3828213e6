"""Closed-loop MPC benchmark: per-step solve time and the four-tank experiment of PolyOCP.jl.

1. Per-step solve time on the four-tank OCP (N = 10) from a sequence of measured states:
   * the parametric re-solve (the NLP built once, re-solved with the state as parameter,
     warm-started), through ``st.solve`` and through the transcription directly;
   * the same with the reduced NLP (``method="moment"``);
   * rebuilding the NLP at every step (``PCETranscription`` + solve), the baseline;
   * the explicit-solution screening of ``st.mpc`` (exact when no chance constraint binds), for
     one state and batched over 1000 runs (``st.mpc`` advances the runs of a chunk in lockstep).
   Medians over the states, ratios against the rebuild in the same run.
2. The four-tank experiment (1000 runs × 50 steps, X(0) ~ U[-1, 1]⁴) as a whole process
   (interpreter start, imports, NLP builds, all runs) on 1 and 2 worker processes, with the
   default screening; and with the NLP re-solved at every step (``screen=False``), on as
   many runs as ``--nlp-runs`` (the full size is extrapolated linearly and labelled so), with
   ``--method`` (default ``pce``, the full PCE NLP; ``moment``: the reduced NLP).

Usage::

    python benchmarks/bench_mpc.py                 # the full benchmark
    python benchmarks/bench_mpc.py --quick         # a smoke run at small size
    python benchmarks/bench_mpc.py --experiment --workers 2 --runs 1000 --steps 50 [--no-screen]

Results are printed as a table and written to ``benchmarks/results/bench_mpc.json``.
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
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import stochtp as st  # noqa: E402
from stochtp.methods import compiled  # noqa: E402
from stochtp.mpc.screen import _ExplicitMap  # noqa: E402
from stochtp.transcribe.pce import PCETranscription  # noqa: E402


def per_step(states: int, seed: int = 0) -> dict:
    """Median seconds per step of each way to solve the OCP from a measured state."""
    problem = st.examples.four_tank()
    N = st.examples.FOUR_TANK_MPC["N"]
    rng = np.random.default_rng(seed)
    xs = rng.uniform(-1, 1, size=(states, problem.n))
    ocp = problem.replace(x0=[st.Deterministic(0.0)] * problem.n)

    cpu = {}

    def timed(fn):
        # median wall seconds per call; the CPU seconds (less sensitive to a shared machine's load)
        # go to cpu[fn's label] as the median too
        out, used = [], []
        for x in xs:
            c0, t0 = time.process_time(), time.perf_counter()
            fn(x)
            out.append(time.perf_counter() - t0)
            used.append(time.process_time() - c0)
        cpu[len(cpu)] = float(np.median(used))
        return float(np.median(out))

    rebuild = timed(lambda x: PCETranscription(ocp, N).solve(x))
    nlp, _ = compiled(ocp, N)
    warm = {"w": None}

    def resolve_solve(x):
        sol = st.solve(ocp, N, method="pce", x0_mean=x, warm_start=warm["w"])
        warm["w"] = sol.stats["warm"]

    st.solve(ocp, N, method="pce")  # the build happens here, outside the timing
    resolve = timed(resolve_solve)
    raw = {"w": None}

    def resolve_raw(x):
        r = nlp.solve(x, warm=raw["w"])
        raw["w"] = r.warm

    resolve_transcription = timed(resolve_raw)
    st.solve(ocp, N, method="moment")  # build the reduced NLP outside the timing
    warm["w"] = None

    def resolve_moment(x):
        sol = st.solve(ocp, N, method="moment", x0_mean=x, warm_start=warm["w"])
        warm["w"] = sol.stats["warm"]

    moment = timed(resolve_moment)
    explicit_map = _ExplicitMap(nlp.explicit_screen(), nlp.problem)
    explicit = timed(lambda x: explicit_map.first_inputs(x[None, :]))
    batch = rng.uniform(-1, 1, size=(1000, problem.n))
    t0 = time.perf_counter()
    for _ in range(5):
        explicit_map.first_inputs(batch)
    explicit_batched = (time.perf_counter() - t0) / 5 / batch.shape[0]
    t0 = time.perf_counter()
    _ExplicitMap(nlp.explicit_screen(), nlp.problem)
    explicit_setup = time.perf_counter() - t0
    labels = ["rebuild", "resolve_solve", "resolve_transcription", "resolve_moment", "explicit"]
    return {"cpu_s": dict(zip(labels, cpu.values(), strict=True)), "states": states, "rebuild_s": rebuild, "resolve_solve_s": resolve,
            "resolve_transcription_s": resolve_transcription, "resolve_moment_s": moment,
            "speedup_moment": rebuild / moment, "explicit_s": explicit, "explicit_batched_s": explicit_batched,
            "explicit_setup_s": explicit_setup, "speedup_resolve": rebuild / resolve,
            "speedup_explicit": rebuild / explicit}


def experiment(workers: int, runs: int, steps: int, screen: bool, method: str = "pce", seed: int = 1) -> dict:
    """One closed-loop experiment in this process; returns its figures."""
    cfg = st.examples.FOUR_TANK_MPC
    problem = st.examples.four_tank()
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            cl = st.mpc(problem, cfg["N"], steps, runs=runs, seed=seed, x0=cfg["x0"], executor=pool,
                        progress=False, screen=screen, method=method)
    else:
        cl = st.mpc(problem, cfg["N"], steps, runs=runs, seed=seed, x0=cfg["x0"], progress=False, screen=screen,
                    method=method)
    wall = time.perf_counter() - t0
    t = cl.summary.iloc[0]
    worst = cl.violations()["frequency"].max()
    return {"workers": workers, "runs": runs, "steps": steps, "screen": screen, "method": method, "mpc_wall_s": wall,
            "explicit_steps": int(t["explicit"]), "nlp_steps": int(t["nlp"]), "median_step_s": float(t["median_s"]),
            "failures": int(t["failures"]), "average_cost": float(t["cost"]),
            "max_violation_frequency": float(worst)}


def whole_process(workers: int, runs: int, steps: int, screen: bool, method: str) -> dict:
    """The experiment as a separate process, timed from outside (start-up and imports included)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--experiment", "--workers", str(workers),
           "--runs", str(runs), "--steps", str(steps), "--method", method] + ([] if screen else ["--no-screen"])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    load_before = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the process and its reaped pool workers
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = wall
    res["process_cpu_s"] = cpu
    res["load_average_1min"] = [load_before, os.getloadavg()[0]]  # the machine is shared: say how busy
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run at small size")
    ap.add_argument("--experiment", action="store_true", help="run one experiment and print its JSON")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--nlp-runs", type=int, default=50, help="runs of the NLP-every-step experiment")
    ap.add_argument("--states", type=int, default=30, help="measured states of the per-step timing")
    ap.add_argument("--no-screen", action="store_true")
    ap.add_argument("--method", default="pce")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "bench_mpc.json"))
    args = ap.parse_args(argv)
    if args.experiment:
        print(json.dumps(experiment(args.workers, args.runs, args.steps, not args.no_screen, args.method)))
        return
    if args.quick:
        args.runs, args.steps, args.nlp_runs, args.states = 20, 10, 4, 5
    report = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "platform": platform.platform()},
              "per_step": per_step(args.states)}
    ps = report["per_step"]
    print(f"load average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} cpus")
    print(f"per-step solve, four-tank N = 10 (median of {ps['states']} measured states):")
    c = ps["cpu_s"]
    print(f"  (CPU ms: rebuild {c['rebuild'] * 1e3:.2f}, re-solve {c['resolve_solve'] * 1e3:.2f}, transcription "
          f"{c['resolve_transcription'] * 1e3:.2f}, moment {c['resolve_moment'] * 1e3:.2f}, explicit "
          f"{c['explicit'] * 1e3:.3f})")
    print(f"  rebuild NLP every step      {ps['rebuild_s'] * 1e3:8.2f} ms   (baseline)")
    print(f"  parametric re-solve (solve) {ps['resolve_solve_s'] * 1e3:8.2f} ms   x{ps['speedup_resolve']:.1f}")
    print(f"  parametric re-solve (raw)   {ps['resolve_transcription_s'] * 1e3:8.2f} ms")
    print(f"  parametric re-solve, moment {ps['resolve_moment_s'] * 1e3:8.2f} ms   x{ps['speedup_moment']:.1f}"
          "   (the reduced NLP of method='moment')")
    print(f"  explicit screening          {ps['explicit_s'] * 1e6:8.1f} µs   x{ps['speedup_explicit']:.0f}"
          f"   (setup {ps['explicit_setup_s'] * 1e3:.1f} ms per horizon)")
    print(f"  explicit, 1000 runs batched {ps['explicit_batched_s'] * 1e6:8.2f} µs per run and step")
    rows = []
    for screen, runs in ((True, args.runs), (False, args.nlp_runs)):
        for workers in (1, 2):
            res = whole_process(workers, runs, args.steps, screen, args.method)
            # fixed part (start-up, imports, pool, builds) once, the closed loop itself scaled by runs
            res["extrapolated_full_s"] = (res["process_wall_s"] + res["mpc_wall_s"] * (args.runs / runs - 1)
                                          if runs != args.runs else None)
            rows.append(res)
            extra = (f"  → {res['extrapolated_full_s']:.0f} s for {args.runs} runs (extrapolated)"
                     if res["extrapolated_full_s"] else "")
            print(f"four-tank {runs} runs × {args.steps} steps, screen={screen}, method={args.method}, "
                  f"{workers} worker(s): "
                  f"whole process {res['process_wall_s']:.1f} s, CPU {res['process_cpu_s']:.1f} s (mpc {res['mpc_wall_s']:.1f} s, "
                  f"{res['nlp_steps']} NLP / {res['explicit_steps']} explicit steps, failures {res['failures']}, "
                  f"average cost {res['average_cost']:.4f}, max violation frequency "
                  f"{res['max_violation_frequency']:.3f}; load average {res['load_average_1min'][0]:.1f} → "
                  f"{res['load_average_1min'][1]:.1f}){extra}")
    report["experiments"] = rows
    out = Path(args.out)
    if not args.quick:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2))
        print(f"written {out}")


if __name__ == "__main__":
    main()
