"""Command line: ``stochtp paper`` reruns the paper's study."""

from __future__ import annotations

import argparse
import os
import sys

from .errors import ProblemError, SolveError

__all__ = ["main"]


def _paper(args) -> int:
    from .paper import run

    result = run(args.out, fast=args.fast, progress=not args.no_progress, workers=args.workers)
    print(f"stochtp paper: {len(result.figures)} figures, {len(result.frames)} frames and "
          f"{result.report.name} written to {result.out} in {result.seconds:.1f} s")
    return 0


def _add_sweep_parser(sub) -> None:
    s = sub.add_parser("sweep", help="solve a spec file's problem over its horizons and parameter grid",
                       description="Solve the problem of SPEC.toml over the horizons and grid of its [sweep] "
                                   "table. Each finished point is written atomically to DIR as Parquet; a "
                                   "rerun into the same DIR recomputes nothing that was solved and solves the "
                                   "failed points again (--keep-failed keeps them). DIR/manifest.json records "
                                   "why each failed point failed. DIR/summary.csv "
                                   "holds N, cost, status, iterations, build_s, solve_s and one column per grid "
                                   "parameter. Exit status: 0 all points solved, 1 some points failed, 2 bad "
                                   "spec or arguments.")
    s.add_argument("spec", metavar="SPEC.toml", help="the problem and sweep description (TOML)")
    s.add_argument("--out", required=True, metavar="DIR", help="results directory (created if missing)")
    s.add_argument("--workers", type=int, default=1, metavar="K",
                   help="worker processes (default 1: solve in this process)")
    s.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the points on a dask.distributed scheduler (e.g. tcp://host:8786) instead")
    s.add_argument("--errors", choices=["record", "raise"], default="record",
                   help="record a failed point and go on (default), or stop at the first one")
    s.add_argument("--keep-failed", action="store_true",
                   help="read the points DIR holds as failed back as failed instead of solving them again")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sweep_command(args) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from .spec import load_spec
    from .store import atomic_write_bytes
    from .sweep import sweep

    if args.workers < 1:
        print(f"stochtp sweep: error: --workers: expected a positive integer, got {args.workers}", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        client = None
        if args.dask:
            try:
                from distributed import Client
            except ImportError:
                print("stochtp sweep: error: --dask needs dask.distributed (pip install \"stochtp[dask]\")",
                      file=sys.stderr)
                return 2
            client = Client(args.dask)
            executor = client.get_executor()
        else:
            executor = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
        try:
            sw = sweep(spec.problem, spec.horizons, method=spec.method, grid=spec.grid or None, store=args.out,
                       settings=spec.settings,
                       executor=executor, progress=not args.no_progress, errors=args.errors,
                       retry_failed=not args.keep_failed)
        finally:
            if client is not None:
                client.close()
            elif executor is not None:
                executor.shutdown(cancel_futures=True)
    except ProblemError as exc:
        print(f"stochtp sweep: error: {exc}", file=sys.stderr)
        return 2
    except SolveError as exc:
        print(f"stochtp sweep: a point failed ({type(exc).__name__}, status {exc.status!r}): {exc}",
              file=sys.stderr)
        if exc.attempts:
            print(f"  solver runs: {'; '.join(map(str, exc.attempts))}", file=sys.stderr)
        return 1
    from pathlib import Path

    out = Path(args.out)
    atomic_write_bytes(out / "summary.csv", sw.summary.to_csv(index=False).encode())
    solved = len(sw.solutions)
    print(f"stochtp sweep: {solved} of {solved + len(sw.failures)} points solved "
          f"({len(sw.loaded)} read from {out}, {len(sw.retried)} failed before and solved again); "
          f"summary in {out / 'summary.csv'}")
    for key, exc in sw.failures.items():
        print(f"  failed: N = {sw._N(key)} {sw.params(key) or ''} {type(exc).__name__} ({exc.status}): {exc}",
              file=sys.stderr)
        if exc.attempts:
            print(f"    solver runs: {'; '.join(map(str, exc.attempts))}", file=sys.stderr)
    return 1 if sw.failures else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stochtp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="rerun the paper's study")
    p.add_argument("--fast", action="store_true", help="a smaller version (every other horizon)")
    p.add_argument("--out", default="stochtp-paper", metavar="DIR",
                   help="output directory for figures/, frames/ and report.md (default: ./stochtp-paper)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--workers", type=int, default=2 if (os.cpu_count() or 1) >= 2 else 0, metavar="K",
                   help="processes drawing the figures while the study goes on (default: 2 where there are "
                        "2 or more cores, else 0: this process)")
    _add_sweep_parser(sub)
    args = parser.parse_args(argv)
    if args.command == "sweep":
        return _sweep_command(args)
    try:
        return _paper(args)
    except (ProblemError, SolveError) as exc:
        print(f"stochtp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
