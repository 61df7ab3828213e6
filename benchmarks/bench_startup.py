"""Startup: what a new process pays before and during its first solve.

Each case runs in a fresh interpreter (``sys.executable``, the repository's ``stochtp`` first on the
path), ``--repeats`` times (5 by default), and the median is kept:

* ``baseline``: ``import numpy, pandas``;
* ``import``: ``import stochtp``;
* ``import_all``: ``import stochtp`` and every name of ``stochtp.__all__`` resolved;
* ``help``: ``python -m stochtp --help`` (what the ``stochtp`` command runs);
* ``solve_cold``: the first structured solve of the CSTR with ``P[x_B ≥ −0.3] ≥ 0.8`` at ``N = 200``,
  numba's cache empty (a fresh ``NUMBA_CACHE_DIR`` per process: the first solve after installing);
* ``solve_warm``: the same with the cache filled by an earlier process (every later process).

``seconds`` is the wall time of the whole process for the import cases and of the solve call alone
for the solve cases (``process_s`` is the whole process then); ``peak_mb`` the process's peak resident
memory.  Writes ``results/startup.csv``.

Usage::

    python benchmarks/bench_startup.py              # about 2 minutes on 2 cores
    python benchmarks/bench_startup.py --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
REPO = ROOT.parent

SOLVE = """
import json, sys, time
t0 = time.perf_counter()
import stochtp as st
p = st.examples.cstr_variance().replace(chance=[st.Chance(state="xB", lower=-0.3, prob=0.8)])
t1 = time.perf_counter()
sol = st.solve(p, 200, method="structured")
t2 = time.perf_counter()
print(json.dumps({"solve_s": t2 - t1, "import_s": t1 - t0, "cost": sol.cost, "status": sol.status}))
"""

# the peak resident memory of the process, written at its exit (Linux: VmHWM; ru_maxrss of a child
# counts the parent's memory from before its exec)
PEAK = ("import atexit, sys\n"
        "def _peak():\n"
        "    try:\n"
        "        kb = open('/proc/self/status').read().split('VmHWM:')[1].split()[0]\n"
        "    except (OSError, IndexError):\n"
        "        return\n"
        "    sys.stderr.write(f'peak_kb {kb}\\n')\n"
        "atexit.register(_peak)\n")

CASES = {
    "baseline": ("import numpy, pandas", "import numpy, pandas"),
    "import": ("import stochtp", "import stochtp"),
    "import_all": ("import stochtp, every public name resolved", "import stochtp as st\nfor n in st.__all__: getattr(st, n)"),
    "help": ("stochtp --help", "import runpy\nsys.argv = ['stochtp', '--help']\n"
                               "runpy.run_module('stochtp', run_name='__main__', alter_sys=True)"),
    "solve_cold": ("first structured solve, CSTR N = 200, numba cache empty", SOLVE),
    "solve_warm": ("first structured solve, CSTR N = 200, numba cache warm", SOLVE),
}


def run(code: str, env: dict) -> dict:
    """One fresh process running ``code``: its wall time, peak resident memory and what it printed
    (JSON, if any)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", PEAK + code], env=env, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{code.splitlines()[0]!r} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    peak = [line.split()[1] for line in proc.stderr.splitlines() if line.startswith("peak_kb ")]
    row = {"process_s": wall, "peak_mb": int(peak[-1]) / 1024.0 if peak else float("nan"),
           "announced": "numba is compiling" in proc.stderr}
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if lines:
        row.update(json.loads(lines[-1]))
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="fresh processes per case (default 5)")
    ap.add_argument("--out", type=Path, default=RESULTS / "startup.csv")
    args = ap.parse_args(argv)
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    base["PYTHONPATH"] = str(REPO)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        warm_cache = Path(tmp) / "warm"
        run(SOLVE, {**base, "NUMBA_CACHE_DIR": str(warm_cache)})  # fills the warm cache
        for case, (what, cmd) in CASES.items():
            for rep in range(args.repeats):
                cache = Path(tmp) / f"cold{rep}" if case == "solve_cold" else warm_cache
                r = run(cmd, {**base, "NUMBA_CACHE_DIR": str(cache)})
                seconds = r["solve_s"] if case.startswith("solve") else r["process_s"]
                rows.append({"case": case, "what": what, "rep": rep, "seconds": seconds, **r})
                print(f"{case:11s} {rep}: {seconds:7.3f} s  process {r['process_s']:6.3f} s  "
                      f"{r['peak_mb']:6.0f} MB{'  (compiled, announced)' if r['announced'] else ''}", flush=True)
    raw = pd.DataFrame(rows)
    summary = (raw.groupby("case", sort=False)
               .agg(what=("what", "first"), seconds=("seconds", "median"), min_s=("seconds", "min"),
                    max_s=("seconds", "max"), process_s=("process_s", "median"), peak_mb=("peak_mb", "median"),
                    repeats=("seconds", "size"), announced=("announced", "sum"))
               .reset_index())
    base_s = float(summary.loc[summary["case"] == "baseline", "seconds"].iloc[0])
    summary["over_baseline_s"] = [s - base_s if c in ("import", "import_all", "help") else float("nan")
                                  for c, s in zip(summary["case"], summary["seconds"], strict=True)]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    summary.to_csv(args.out, index=False)
    print(summary.to_string(index=False))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
