"""Command line: ``stochtp paper`` reruns the paper's study."""

from __future__ import annotations

import argparse
import sys

import pandas as pd

from . import examples
from .errors import ProblemError, SolveError
from .sweep import sweep

__all__ = ["main"]

_PAPER = [("motivating", examples.motivating), ("scalar_noise", examples.scalar_noise),
          ("cstr", examples.cstr), ("cstr_variance", examples.cstr_variance)]


def _paper(args) -> int:
    rows = []
    for name, make in _PAPER:
        horizons = examples.PAPER_HORIZONS[name]
        if args.fast:
            horizons = horizons[::2]
        sw = sweep(make(), horizons)
        for N, sol in sw.solutions.items():
            mid = sol.moments.query("k == @N // 2").set_index("variable")
            row = {"example": name, "N": N, "cost": sol.cost}
            for var, r in mid.iterrows():
                row[f"E[{var}](N/2)"] = r["mean"]
                row[f"V[{var}](N/2)"] = r["variance"]
            rows.append(row)
    table = pd.DataFrame(rows)
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.float_format", "{:.6g}".format):
        for name, frame in table.groupby("example", sort=False):
            print(f"\n{name}: optimal cost and the moments in the middle of the horizon (the turnpike)")
            print(frame.drop(columns="example").dropna(axis=1, how="all").to_string(index=False))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stochtp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="rerun the paper's study")
    p.add_argument("--fast", action="store_true", help="a smaller version (every other horizon)")
    args = parser.parse_args(argv)
    try:
        return _paper(args)
    except (ProblemError, SolveError) as exc:
        print(f"stochtp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
