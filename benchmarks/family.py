"""The test family of chance-constrained problems (``tests/helpers/family.py``), for the benchmarks.

The generator lives with the tests, which check its small members against the independent cvxpy
reference; this module makes it importable from ``benchmarks/`` and prints, or writes, its composition.

Usage::

    python benchmarks/family.py                 # counts by kind, size, feasibility and regime
    python benchmarks/family.py --csv           # also writes results/family.csv (one row per member)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent / "tests"))

from helpers.family import (  # noqa: E402, F401
    MEDIUM_ROWS,
    SMALL_ROWS,
    TAG_KEYS,
    Bound,
    Member,
    apex_members,
    composition,
    family,
    infeasible_member,
    member,
    random_member,
    selection,
    subset,
)


def counts(frame):
    """Counts of members by kind × size × feasible and by each regime tag (a list of small frames)."""
    import pandas as pd

    out = []
    f = frame.assign(feasible=frame["feasible"].map({True: "True", False: "False"}).fillna("None"))
    out.append(("kind × size", pd.crosstab(f["kind"], f["size"], margins=True)))
    out.append(("kind × feasible", pd.crosstab(f["kind"], f["feasible"], margins=True)))
    for key in ("open_loop", "inputs", "binding", "sides", "on", "outputs", "noise", "rule", "apex", "infeasible"):
        col = f[key].astype(str).replace("", "—")
        out.append((key, pd.crosstab(col, f["size"], margins=True)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--csv", action="store_true", help="write results/family.csv")
    args = ap.parse_args(argv)
    frame = composition()
    for title, table in counts(frame):
        print(f"\n## {title}\n{table.to_string()}")
    if args.csv:
        RESULTS.mkdir(exist_ok=True)
        frame.to_csv(RESULTS / "family.csv", index=False)
        print(f"\nwrote {RESULTS / 'family.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
