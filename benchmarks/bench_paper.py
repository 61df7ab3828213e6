"""Wall-clock time of ``stochtp paper`` as a user runs it: the whole process (interpreter
start, imports, every solve, every figure as PNG and PDF, every frame, the report).

Each configuration runs ``python -m stochtp paper [--fast] --out <tmp> --no-progress``
``--repeats`` times, interleaved so that drifts of the machine's load hit both alike;
the table gives the median, the spread and the ratio to ``--fast`` (figures drawn in the
main process, the default); ``--workers 2`` draws them in two worker processes. The time inside
the run (as printed by the command) is reported too, so the interpreter and import
overhead is visible.

    python benchmarks/bench_paper.py                  # --fast and full, 3 repeats each
    python benchmarks/bench_paper.py --repeats 1 --fast-only   # smoke run
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_once(fast: bool, workers: int | None = None) -> tuple[float, float]:
    """(wall seconds of the process, seconds reported by the run)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "stochtp", "paper", "--out", str(Path(tmp) / "out"), "--no-progress"]
        if fast:
            cmd.append("--fast")
        if workers is not None:
            cmd += ["--workers", str(workers)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"stochtp paper failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    inner = float(re.search(r"in ([0-9.]+) s", proc.stdout).group(1))
    return wall, inner


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fast-only", action="store_true", help="time only --fast")
    args = ap.parse_args(argv)
    configs = {"stochtp paper --fast": (True, None), "stochtp paper --fast --workers 2": (True, 2)}
    if not args.fast_only:
        configs["stochtp paper"] = (False, None)
    walls = {name: [] for name in configs}
    inners = {name: [] for name in configs}
    for _ in range(args.repeats):
        for name, (fast, workers) in configs.items():
            wall, inner = run_once(fast, workers)
            walls[name].append(wall)
            inners[name].append(inner)
    base = statistics.median(walls["stochtp paper --fast"])
    print(f"Python {platform.python_version()}, {os.cpu_count()} CPUs, {args.repeats} repeats; "
          f"load average at the end {os.getloadavg()[0]:.1f}")
    print("| command | wall median (s) | min-max (s) | inside the run (s) | ratio to --fast |")
    print("|---|---|---|---|---|")
    for name in configs:
        w = walls[name]
        print(f"| `{name}` | {statistics.median(w):.1f} | {min(w):.1f}-{max(w):.1f} | "
              f"{statistics.median(inners[name]):.1f} | {statistics.median(w) / base:.2f} |")


if __name__ == "__main__":
    main()
