"""Compare two outputs of ``stochtp paper`` (two commits, two machines): frames, figures and report.

Every frame of ``frames/`` (Parquet) is compared column by column: numbers to a relative tolerance of
``max(1, |old|)``, everything else exactly; a frame whose columns or shape changed is listed.  The PNG
figures are compared byte for byte (matplotlib's Agg output is deterministic; the PDFs carry their
creation date, so they are compared as PNGs only).  Prints one line per difference and a summary.

Usage::

    git worktree add /tmp/old <commit>
    PYTHONPATH=/tmp/old python3 -m stochtp.cli paper --fast --out /tmp/paper_old --workers 0
    python3 -m stochtp.cli paper --fast --out /tmp/paper_new --workers 0
    python3 benchmarks/compare_paper.py /tmp/paper_old /tmp/paper_new
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd


def compare(old: Path, new: Path, rtol: float = 1e-9) -> list[str]:
    """The differences between the ``stochtp paper`` outputs in ``old`` and ``new``."""
    out = []
    frames_old = {p.name for p in (old / "frames").glob("*.parquet")}
    frames_new = {p.name for p in (new / "frames").glob("*.parquet")}
    out += [f"frame only in {old}: {n}" for n in sorted(frames_old - frames_new)]
    out += [f"frame only in {new}: {n}" for n in sorted(frames_new - frames_old)]
    for name in sorted(frames_old & frames_new):
        a, b = pd.read_parquet(old / "frames" / name), pd.read_parquet(new / "frames" / name)
        if list(a.columns) != list(b.columns) or a.shape != b.shape:
            out.append(f"{name}: columns or shape changed, {a.shape} {list(a.columns)} -> {b.shape} {list(b.columns)}")
            continue
        for col in a.columns:
            x, y = a[col], b[col]
            if pd.api.types.is_numeric_dtype(x) and pd.api.types.is_numeric_dtype(y):
                xv, yv = x.to_numpy(float), y.to_numpy(float)
                same_nan = np.array_equal(np.isnan(xv), np.isnan(yv))
                err = np.abs(xv - yv) / np.maximum(1.0, np.abs(xv))
                worst = float(np.nanmax(err)) if err.size and not np.all(np.isnan(err)) else 0.0
                if not same_nan or worst > rtol:
                    out.append(f"{name}[{col}]: largest relative difference {worst:.3g}")
            elif not x.astype(str).equals(y.astype(str)):
                out.append(f"{name}[{col}]: values differ")
    for png in sorted((old / "figures").glob("*.png")):
        other = new / "figures" / png.name
        if not other.exists():
            out.append(f"figure missing in {new}: {png.name}")
        elif png.read_bytes() != other.read_bytes():
            out.append(f"figure differs: {png.name}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    diffs = compare(args.old, args.new, args.rtol)
    for line in diffs:
        print(line)
    frames = len(list((args.old / "frames").glob("*.parquet")))
    figures = len(list((args.old / "figures").glob("*.png")))
    print(f"{len(diffs)} differences over {frames} frames and {figures} figures")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
