"""Command line: ``stochtp paper`` reruns the paper's study."""

from __future__ import annotations

import argparse
import sys

from .errors import ProblemError, SolveError

__all__ = ["main"]


def _paper(args) -> int:
    from .paper import run

    result = run(args.out, fast=args.fast, progress=not args.no_progress)
    print(f"stochtp paper: {len(result.figures)} figures, {len(result.frames)} frames and "
          f"{result.report.name} written to {result.out} in {result.seconds:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stochtp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="rerun the paper's study")
    p.add_argument("--fast", action="store_true", help="a smaller version (every other horizon)")
    p.add_argument("--out", default="stochtp-paper", metavar="DIR",
                   help="output directory for figures/, frames/ and report.md (default: ./stochtp-paper)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        return _paper(args)
    except (ProblemError, SolveError) as exc:
        print(f"stochtp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
