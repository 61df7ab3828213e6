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


def _add_sweep_parser(sub) -> None:
    s = sub.add_parser("sweep", help="solve a spec file's problem over its horizons and parameter grid",
                       description="Solve the problem of SPEC.toml over the horizons and grid of its [sweep] "
                                   "table. Each finished point is written atomically to DIR as Parquet; a "
                                   "rerun into the same DIR recomputes nothing that finished. DIR/summary.csv "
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
    s.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sweep_command(args) -> int:
    from concurrent.futures import ProcessPoolExecutor  # noqa: PLC0415

    from .spec import load_spec  # noqa: PLC0415
    from .store import atomic_write_bytes  # noqa: PLC0415

    if args.workers < 1:
        print(f"stochtp sweep: error: --workers: expected a positive integer, got {args.workers}", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        client = None
        if args.dask:
            try:
                from distributed import Client  # noqa: PLC0415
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
                       executor=executor, progress=not args.no_progress, errors=args.errors)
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
        return 1
    from pathlib import Path  # noqa: PLC0415

    out = Path(args.out)
    atomic_write_bytes(out / "summary.csv", sw.summary.to_csv(index=False).encode())
    solved = len(sw.solutions)
    print(f"stochtp sweep: {solved} of {solved + len(sw.failures)} points solved "
          f"({len(sw.loaded)} read from {out}); summary in {out / 'summary.csv'}")
    for key, exc in sw.failures.items():
        print(f"  failed: N = {sw._N(key)} {sw.params(key) or ''} {type(exc).__name__} ({exc.status}): {exc}",
              file=sys.stderr)
    return 1 if sw.failures else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stochtp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="rerun the paper's study")
    p.add_argument("--fast", action="store_true", help="a smaller version (every other horizon)")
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
