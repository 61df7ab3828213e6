"""Write the benchmark pages of the documentation from ``benchmarks/results/``.

Every table and plot of ``docs/benchmarks/generated/`` comes from a results file written by a
script of ``benchmarks/``; nothing is typed by hand.  A results file that is missing gives a page
that says so and names the command that writes it.  ``docs/conf.py`` runs this at every build;
to run it alone::

    python docs/make_benchmark_pages.py                    # writes docs/benchmarks/generated/
    python docs/make_benchmark_pages.py --results DIR --out DIR
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
RESULTS = ROOT / "benchmarks" / "results"
OUT = DOCS / "benchmarks" / "generated"

#: The machine every results file in ``benchmarks/results/`` was measured on.
MACHINE = ("2 cores (KVM guest; CPU model in `/proc/cpuinfo`: Intel(R) Xeon(R) Processor), 24 GB of memory, "
           "Linux, Python 3.11.7")

#: The pages, in the order of the benchmark index: name -> (title, writer).
PAGES: dict[str, tuple[str, Callable]] = {}


def page(name: str, title: str, *, command: str, sources: Sequence[str], intro: str,
         needs: Sequence[str] | None = None):
    """Register the writer of one page: its title, the header (``intro``, the ``command`` that writes its
    results ``sources``, the machine) above the lines that ``body(results, plots)`` returns.  Where the
    results it needs (``needs``, default the first of ``sources``) are missing, or ``body`` returns
    ``None``, the page says so instead."""
    def register(body: Callable[[Path, Plots], list[str] | None]) -> Callable[[Path, Plots], str]:
        @functools.wraps(body)
        def write(results: Path, plots: Plots) -> str:
            lines = body(results, plots) if have(results, sources[:1] if needs is None else needs) else None
            if lines is None:
                return missing(title, command, sources, intro)
            return "\n".join(header(title, command, sources, intro) + lines)

        PAGES[name] = (title, write)
        return write
    return register


# -- formatting ---------------------------------------------------------------------------------

def fmt(value, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant digits, ``—`` for a missing value."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if v == 0:
            return "0"
        if v.is_integer() and abs(v) < 1e6:
            return str(int(v))
        if 1e-3 <= abs(v) < 1e5:
            return f"{v:.{digits}g}"
        return f"{v:.{max(digits - 1, 1)}e}"
    return str(value).replace("|", "\\|")


def seconds(value) -> str:
    """A time in seconds, in the unit that reads best."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    v = float(value)
    if v < 1e-3:
        return f"{v * 1e6:.3g} µs"
    if v < 1:
        return f"{v * 1e3:.3g} ms"
    return f"{v:.3g} s"


def table(frame: pd.DataFrame, formats: dict[str, Callable] | None = None) -> str:
    """A Markdown table of ``frame`` (its index is not shown)."""
    formats = formats or {}
    cols = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = [formats.get(c, fmt)(v) for c, v in zip(cols, row, strict=True)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def header(title: str, command: str, sources: Sequence[str], intro: str = "") -> list[str]:
    files = ", ".join(f"`benchmarks/results/{s}`" for s in sources)
    out = [f"# {title}", ""]
    if intro:
        out += [intro, ""]
    out += [f"**Command:** `{command}` (writes {files}).", "",
            f"**Machine:** {MACHINE}.", ""]
    return out


def missing(title: str, command: str, sources: Sequence[str], intro: str = "") -> str:
    lines = header(title, command, sources, intro)
    names = ", ".join(f"`benchmarks/results/{s}`" for s in sources)
    verb = "is" if len(sources) == 1 else "are"
    lines += ["```{note}", f"These results have not been generated yet: {names} {verb} missing. Run `{command}` "
              "and rebuild the documentation.", "```", ""]
    return "\n".join(lines)


def have(results: Path, names: Iterable[str]) -> bool:
    return all((results / n).is_file() for n in names)


class Plots:
    """PNG files written next to the pages (only when their bytes change)."""

    def __init__(self, out: Path):
        self.out = out
        self.written: list[Path] = []

    def save(self, fig, name: str) -> str:
        import io

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
        path = self.out / name
        _write_bytes(path, buf.getvalue())
        self.written.append(path)
        return name


def _figure(ncols: int, width: float = 3.3, height: float = 2.8):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, axes


def _colors(names: Iterable) -> dict:
    """One colour per series name, the same in every panel."""
    return {name: f"C{i % 10}" for i, name in enumerate(sorted(set(names)))}


def _loglog(ax, frame: pd.DataFrame, x: str, y: str, by: str, title: str, ylabel: str = "seconds",
            colors: dict | None = None):
    colors = colors or _colors(frame[by])
    for name, grp in frame.groupby(by, sort=True):
        grp = grp.sort_values(x)
        ax.plot(grp[x], grp[y], marker="o", markersize=3, linewidth=1.2, label=str(name), color=colors[name])
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter

    xs = sorted(set(float(v) for v in frame[x]))
    ax.xaxis.set_minor_formatter(NullFormatter())
    if 1 < len(xs) <= 6:  # a short range: label the measured values themselves
        ax.xaxis.set_major_locator(FixedLocator(xs))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(x, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
    ax.legend(fontsize=6, frameon=False)


# -- pages --------------------------------------------------------------------------------------

ROBUST_INTRO = (
    "Every method of `st.solve` on a random family of user problems (1–5 states, 1–3 inputs, one or two "
    "input or state chance constraints, one- or two-sided, with bounds loose, near activation, tight, or "
    "infeasible), each solved cold, against the same causal SOCP written independently in cvxpy + Clarabel "
    "(`tests/reference_socp.py`). An answer is *right* when it matches the reference optimum to 1e-6, or is "
    "an `InfeasibleError` where the reference is infeasible; *wrongly infeasible* is an `InfeasibleError` on a "
    "feasible problem; *failed* a `SolveError`; *off* a solution whose cost is off, or a solution of an "
    "infeasible problem. Times are medians over the problems; the ratios are medians of the per-problem ratios.")


@page("robust", "Robustness: every method on random problems", command="python benchmarks/bench_robust.py",
      sources=["robust.csv", "robust_summary.csv"], intro=ROBUST_INTRO, needs=["robust_summary.csv"])
def robust_page(results: Path, plots: Plots) -> list[str] | None:
    summary = pd.read_csv(results / "robust_summary.csv")
    lines: list[str] = []
    for N, grp in summary.groupby("N", sort=True):
        lines += [f"## N = {N}", ""]
        cols = ["method", "problems", "right", "wrongly_infeasible", "failed", "off", "median_s", "ratio_to_conic",
                "ratio_to_cvxpy"]
        shown = grp[[c for c in cols if c in grp.columns]].rename(columns={
            "wrongly_infeasible": "wrongly infeasible", "median_s": "median time",
            "ratio_to_conic": "time / conic", "ratio_to_cvxpy": "time / cvxpy"})
        lines += [table(shown, {"median time": seconds}), ""]
    if have(results, ["robust.csv"]):
        raw = pd.read_csv(results / "robust.csv")
        if {"kind", "method", "verdict"} <= set(raw.columns):
            right = (raw.assign(right=raw["verdict"].eq("right"))
                     .groupby(["kind", "method"])["right"].agg(["sum", "count"]).reset_index())
            right["cell"] = [f"{int(s)} / {int(c)}" for s, c in zip(right["sum"], right["count"], strict=True)]
            wide = right.pivot(index="kind", columns="method", values="cell").reset_index()
            wide.columns.name = None
            lines += ["## Right answers by kind of bound", "",
                      "Both horizons together; `infeasible` problems are right when the method raises "
                      "`InfeasibleError`.", "", table(wide), ""]
    if have(results, ["robust_trial.csv"]):
        trial = pd.read_csv(results / "robust_trial.csv").rename(columns={
            "seconds": "median time", "ratio_to_cvxpy": "time / cvxpy", "cost_rel_to_cvxpy": "cost − cvxpy's (relative)"})
        lines += ["## The mass–spring–damper", "",
                  "Input and position chance constraints (`tests/helpers/problems.py`), build + solve, median of 3 "
                  "(`python benchmarks/bench_robust.py --trial`, `results/robust_trial.csv`).", "",
                  table(trial, {"median time": seconds}), ""]
    return lines


LONG_INTRO = (
    "The chance-constrained paths at long horizons: `conic`, `moment` and what `auto` makes of them, on the "
    "CSTR with its variance penalty and the chance constraint P[x_B ≥ −0.3] ≥ 0.8, on Example 1 and on a "
    "mass–spring–damper. Each horizon is solved cold, three times per method (once where a run takes over "
    "20 s), and the median is kept. *attempts* lists the solver runs of the call in order "
    "(`sol.stats[\"attempts\"]`); *cone rows* is the number of fluctuation outputs of all chance constraints "
    "and steps, the size that the conic path's time is fitted against.")


@page("long", "Long horizons: conic, moment and auto", command="python benchmarks/bench_long.py",
      sources=["long.csv", "long_fit.csv"], intro=LONG_INTRO)
def long_page(results: Path, plots: Plots) -> list[str] | None:
    raw = pd.read_csv(results / "long.csv", keep_default_na=False, na_values=[""])
    lines: list[str] = []
    agg = {"seconds": ("seconds", "median"), "runs": ("seconds", "size")}
    for col in ("outcome", "attempts", "cone_rows", "cost"):
        if col in raw.columns:
            agg[col] = (col, "first")
    med = raw.groupby(["problem", "N", "method"], sort=True).agg(**agg).reset_index()
    problems = sorted(med["problem"].unique())
    fig, axes = _figure(len(problems))
    for ax, name in zip(axes, problems, strict=True):
        sub = med[med["problem"] == name]
        if "outcome" in sub:
            sub = sub[sub["outcome"] == "solved"]
        _loglog(ax, sub, "N", "seconds", "method", name, colors=_colors(med["method"]))
    lines += [f"![time against N]({plots.save(fig, 'long_time.png')})", ""]
    for name in problems:
        sub = med[med["problem"] == name].copy()
        ok = sub["outcome"].eq("solved") if "outcome" in sub else pd.Series(True, index=sub.index)
        sub["cell"] = [seconds(t) if good else f"{seconds(t)} (no solution)" for t, good in zip(sub["seconds"], ok, strict=True)]
        wide = sub.pivot(index="N", columns="method", values="cell")
        wide.columns = [f"{c}" for c in wide.columns]
        wide = wide.reset_index()
        if "cone_rows" in sub:
            rows = sub.groupby("N")["cone_rows"].first()
            wide.insert(1, "cone rows", wide["N"].map(rows))
        lines += [f"## {name}", "", "Median time per call:", "", table(wide), ""]
        detail = [c for c in ("N", "method", "outcome", "attempts", "cost") if c in sub.columns]
        odd = sub[detail]
        if "outcome" in sub and "attempts" in sub:
            lines += ["Outcome and solver runs per call:", "",
                      table(odd, {"cost": lambda v: fmt(v, 10)}), ""]
    if have(results, ["long_fit.csv"]):
        fit = pd.read_csv(results / "long_fit.csv")
        lines += ["## The conic path's time against its size", "",
                  "A fit `seconds ≈ a · rows^p` over the solved conic runs (`Settings.auto.conic_time` holds the "
                  "constants `auto` uses to predict the conic path's time):", "",
                  table(fit, {"a": lambda v: fmt(v, 3), "p": lambda v: fmt(v, 3)}), ""]
    return lines


SCALE_INTRO = (
    "Random systems with n states, m inputs and noise on every state, two-sided chance constraints on two states "
    "and one input (prob 0.9, Cantelli), bounds at 75 % (states) and 90 % (input) of the unconstrained spread; "
    "`riccati` solves the same problem without its constraints. Methods: `structured` (the interior-point method "
    "on the cone weights whose every step is Riccati passes), `moment` (the reduced NLP), `conic` (the full causal "
    "PCE SOCP, Clarabel) and `auto` (the chain `st.solve` picks). Each (case, method) runs in a fresh process, "
    "three times on fresh problem objects (once where a run is predicted to take over a third of the budget), "
    "median kept; `peak MB` is that process's peak resident set (`VmHWM`; the interpreter with stochtp imported "
    "takes about 305 MB, 110 MB of it numba's compiler). Runs predicted to exceed the budget of 120 s by the time models `auto` orders its chain "
    "by (`stochtp.solve.structured_seconds`, `moment_seconds`, `conic_seconds`) are `skipped`, runs that exceed "
    "180 s are stopped (`timeout`). The structured method's Newton systems are band matrices whose band is the "
    "closed loop's memory to 1e-3 (`stochtp.transcribe.structured.memory_steps`), so its cost grows like N at a fixed "
    "system. The conic path at n = 10 does not finish in 180 s even at N = 100: it solves the full causal PCE "
    "problem, whose size grows like N²·n·n_w. All rows are from one run of the whole grid.")


@page("scale", "Scale: states and horizons", command="python benchmarks/bench_scale.py",
      sources=["scale.csv", "scale_fit.csv"], intro=SCALE_INTRO)
def scale_page(results: Path, plots: Plots) -> list[str] | None:
    raw = pd.read_csv(results / "scale.csv", keep_default_na=False, na_values=[""])
    lines: list[str] = []
    raw["cell"] = [seconds(t) if o == "solved" else ("skipped" if o == "skipped" else f"{o}")
                   for t, o in zip(raw["seconds"], raw["outcome"], strict=True)]
    for case, sub in raw.groupby("case", sort=False):
        wide = sub.pivot_table(index=["n", "m", "N"], columns="method", values="cell", aggfunc="first")
        wide = wide.reset_index()
        ratio = sub[sub["method"] != "riccati"].pivot_table(index=["n", "m", "N"], columns="method",
                                                              values="ratio_to_riccati", aggfunc="first")
        peak = sub.pivot_table(index=["n", "m", "N"], columns="method", values="peak_mb", aggfunc="first")
        lines += [f"## {case}", "", "Median seconds per call (`st.solve` and the moments frame):", "",
                  table(wide), "", "Ratio to `riccati` on the same problem without its chance constraints:", "",
                  table(ratio.reset_index(), {c: lambda v: fmt(v, 3) for c in ratio.columns}), "",
                  "Peak memory (MB) of the process:", "",
                  table(peak.reset_index(), {c: lambda v: fmt(v, 4) for c in peak.columns}), ""]
    solved = raw[(raw["outcome"] == "solved") & (raw["case"] == "random")]
    if len(solved):
        fig, axes = _figure(1)
        _loglog(axes[0], solved[solved["n"] == solved["n"].min()], "N", "seconds", "method",
                f"n = {solved['n'].min()}", colors=_colors(raw["method"]))
        lines += [f"![time against N]({plots.save(fig, 'scale_time.png')})", ""]
    if have(results, ["scale_fit.csv"]):
        fit = pd.read_csv(results / "scale_fit.csv")
        if len(fit):
            lines += ["## Exponents", "", "A fit `seconds ≈ a · n^p · N^q` over the solved runs of each method:",
                      "", table(fit, {c: lambda v: fmt(v, 3) for c in ("a", "exponent_n", "exponent_N")}), ""]
    if have(results, ["fatrop.csv"]):
        fat = pd.read_csv(results / "fatrop.csv")
        lines += ["## The reduced NLP by fatrop", "", FATROP_INTRO, "",
                  table(fat, {"build_s": lambda v: fmt(v, 3), "solve_s": lambda v: fmt(v, 3),
                              "cost": lambda v: f"{v:.10g}", "cost_vs_ipopt": lambda v: f"{v:.1e}"}), ""]
    return lines


FATROP_INTRO = (
    "`python benchmarks/bench_fatrop.py` (`results/fatrop.csv`): the moment path's NLP on the CSTR, with the same "
    "written-out derivatives, solved by IPOPT (the moment path) and by fatrop (CasADi's structure-exploiting "
    "interior-point NLP solver, a Riccati recursion per Newton step; rows ordered by stage, manual structure). "
    "Medians of 3 in one process; fatrop's build includes the transcription's. Fatrop's solve is 10–40 % "
    "shorter, but CasADi's fatrop interface takes a time quadratic in N to set up, and at the moment path's "
    "tolerance 1e-10 it stops unconverged (it runs at 1e-8 here, and ends 2e-8 below IPOPT's cost): the moment "
    "path stays with IPOPT.")


SOLVERS_INTRO = (
    "stochtp's solution paths against peers that solve the same problem, build + solve, cold (a fresh problem "
    "object per run, one subprocess per path and problem), median of 3 runs. Paths: `pce`, `moment`, `riccati` "
    "(`st.solve` with that method), `riccati_raw` (the closed form without `st.solve`'s checks and frames), "
    "`opti_full` (PolyOCP.jl's formulation ported to `casadi.Opti`: every coefficient of the joint basis a "
    "variable at every step, causality as equality constraints), `opti` (a hand-vectorised `casadi.Opti` "
    "transcription in stochtp's causal layout), `cvxpy` (the same SOCP in cvxpy + Clarabel) and `numpy` (a plain "
    "numpy Riccati recursion and propagation of every germ). `cstr_chance` is Example 3 with the active "
    "constraint P[x_B ≥ −0.3] ≥ 0.8. These results predate `method=\"conic\"`; see "
    "[Long horizons](long.md) and [Robustness](robust.md) for it.")


@page("solvers", "Solution paths against peers", command="python benchmarks/bench_solvers.py",
      sources=["solvers.csv", "solvers_summary.csv", "solvers_exponents.csv"], intro=SOLVERS_INTRO,
      needs=["solvers_summary.csv"])
def solvers_page(results: Path, plots: Plots) -> list[str] | None:
    summary = pd.read_csv(results / "solvers_summary.csv")
    lines: list[str] = []
    problems = sorted(summary["problem"].unique())
    fig, axes = _figure(len(problems), width=3.0)
    for ax, name in zip(axes, problems, strict=True):
        _loglog(ax, summary[summary["problem"] == name], "N", "seconds", "path", name, "wall seconds",
                colors=_colors(summary["path"]))
    lines += [f"![build + solve time against N]({plots.save(fig, 'solvers_time.png')})", ""]
    lines += ["## Median times", "", "Median wall time of build + solve per problem; the peak resident memory of "
              "the run is in `solvers_summary.csv` (`peak_mb`).", ""]
    for name in problems:
        sub = summary[summary["problem"] == name]
        wide = sub.pivot(index="N", columns="path", values="seconds").reset_index()
        wide.columns.name = None
        lines += [f"### {name}", "", table(wide, {c: seconds for c in wide.columns if c != "N"}), ""]
    if "cost_rel_diff_vs_pce" in summary:
        agree = (summary.groupby("path")["cost_rel_diff_vs_pce"].max().reset_index()
                 .rename(columns={"cost_rel_diff_vs_pce": "largest relative cost difference to pce"}))
        lines += ["## Agreement", "", "Every path's optimal cost against the full PCE path's, over all problems "
                  "and horizons:", "", table(agree), ""]
    if have(results, ["solvers_exponents.csv"]):
        expo = pd.read_csv(results / "solvers_exponents.csv")
        wide = expo.pivot(index="path", columns="problem", values="exponent").reset_index()
        wide.columns.name = None
        lines += ["## Growth with the horizon", "",
                  "Fitted exponent `p` of wall time ∝ N^p (N ≥ 40; `—` where the series is too short):", "",
                  table(wide, {c: (lambda v: fmt(v, 2)) for c in wide.columns if c != "path"}), ""]
    return lines


STATES_INTRO = (
    "How the paths grow with the number of states: random systems with n states (spectral radius 1.05), "
    "m = ⌈n/3⌉ inputs and as many Gaussian noise components, identity weights and one two-sided chance "
    "constraint on the first state, on the reduced (`moment`) path and, at the shorter horizons, on the full "
    "PCE path (`pce`). Median of 3 runs of build + solve.")


@page("states", "Growth with the number of states", command="python benchmarks/bench_states.py",
      sources=["states.csv"], intro=STATES_INTRO)
def states_page(results: Path, plots: Plots) -> list[str] | None:
    raw = pd.read_csv(results / "states.csv")
    med = raw.groupby(["n", "m", "method", "N"]).agg(seconds=("seconds", "median"),
                                                     iterations=("iterations", "median")).reset_index()
    med["column"] = [f"{m} N = {N}" for m, N in zip(med["method"], med["N"], strict=True)]
    wide = med.pivot(index=["n", "m"], columns="column", values="seconds")
    order = sorted(wide.columns, key=lambda c: (c.split()[0], int(c.split()[-1])))
    wide = wide[order].reset_index()
    wide.columns.name = None
    lines: list[str] = []
    lines += [table(wide, {c: seconds for c in wide.columns if c not in ("n", "m")}), ""]
    return lines


WARM_INTRO = (
    "Does a start carried over from a shorter horizon save IPOPT iterations on the full PCE path? The solution "
    "for the shorter horizon is spliced along the turnpike into a start for the longer one and passed to "
    "`st.solve(..., method=\"pce\", warm_start=...)`, with IPOPT's default initialisation and with "
    "`warm_start_init_point` and a small `mu_init`. Medians of 3 runs.")


@page("warm_start", "Warm starts across horizons", command="python benchmarks/bench_warm_start.py",
      sources=["warm_start.csv"], intro=WARM_INTRO)
def warm_start_page(results: Path, plots: Plots) -> list[str] | None:
    raw = pd.read_csv(results / "warm_start.csv")
    med = (raw.groupby(["problem", "from_N", "N", "start"], sort=False)
           .agg(wall=("wall_s", "median"), iterations=("iterations", "median"), status=("status", "first"))
           .reset_index().rename(columns={"from_N": "from N", "wall": "wall time"}))
    lines: list[str] = []
    lines += [table(med, {"wall time": seconds}), ""]
    return lines


MPC_INTRO = (
    "Closed-loop MPC on the four-tank system of PolyOCP.jl (N = 10): the per-step solve time of each way "
    "`st.mpc` can solve a step (medians over measured states), and the closed-loop experiment as a whole "
    "process (interpreter start, imports, builds, all runs).")

_PER_STEP = [("rebuild_s", "rebuild the NLP every step (baseline)"),
             ("resolve_solve_s", "parametric re-solve, full PCE NLP through `st.solve`"),
             ("resolve_transcription_s", "parametric re-solve, the transcription called directly"),
             ("resolve_moment_s", "parametric re-solve, reduced moment NLP"),
             ("explicit_s", "explicit screening, one state"),
             ("explicit_batched_s", "explicit screening, per run of a batch of runs in lockstep")]


@page("mpc", "Closed-loop MPC", command="python benchmarks/bench_mpc.py",
      sources=["bench_mpc.json"], intro=MPC_INTRO)
def mpc_page(results: Path, plots: Plots) -> list[str] | None:
    data = json.loads((results / "bench_mpc.json").read_text())
    lines: list[str] = []
    per = data.get("per_step", {})
    base = per.get("rebuild_s")
    rows = []
    for key, label in _PER_STEP:
        if key in per:
            rows.append({"per step": label, "wall": per[key],
                         "speed-up over rebuild": base / per[key] if base and per[key] else float("nan")})
    if rows:
        lines += ["## Per step", "", table(pd.DataFrame(rows), {"wall": seconds,
                                                              "speed-up over rebuild": lambda v: fmt(v, 3)}), ""]
        if "explicit_setup_s" in per:
            lines += [f"The explicit screen costs {seconds(per['explicit_setup_s'])} of set-up per horizon "
                      "(one sparse KKT factorisation).", ""]
    exps = data.get("experiments", [])
    if exps:
        rows = []
        for e in exps:
            rows.append({"runs × steps": f"{e.get('runs')} × {e.get('steps')}", "workers": e.get("workers"),
                         "screen": bool(e.get("screen")), "method": e.get("method", ""),
                         "explicit steps": e.get("explicit_steps"), "re-solved steps": e.get("nlp_steps"),
                         "failures": e.get("failures"), "process wall": e.get("process_wall_s"),
                         "process CPU": e.get("process_cpu_s"),
                         "extrapolated to 1000 runs": e.get("extrapolated_full_s")})
        lines += ["## The closed-loop experiment", "",
                  "`extrapolated` is linear in the number of runs (not measured).", "",
                  table(pd.DataFrame(rows), {"process wall": seconds, "process CPU": seconds,
                                             "extrapolated to 1000 runs": seconds}), ""]
    if have(results, ["mpc_msd.csv"]):
        msd = pd.read_csv(results / "mpc_msd.csv").rename(columns={
            "wall_s": "wall", "failed_runs": "failed runs", "explicit_steps": "explicit steps",
            "resolved_steps": "re-solved steps", "softened_steps": "softened steps", "median_step_s": "median step"})
        lines += ["## Where the constraints bind: the mass–spring–damper", "",
                  "`st.mpc` on the mass–spring–damper of `tests/helpers/problems.py`, N = 15, conic re-solves, "
                  "certified-infeasible steps softened (`python benchmarks/bench_mpc_msd.py`, "
                  "`results/mpc_msd.csv`; the wall time of the call, worker start included).", "",
                  table(msd, {"wall": seconds, "median step": seconds}), ""]
    return lines


FASTPATH_INTRO = (
    "Every method on the test family of `tests/helpers/family.py` (`python benchmarks/family.py` prints its "
    "composition): seeded random systems with stable, marginal and unstable open loops, cheap and expensive "
    "inputs, bounds that bind in the transient or in the middle, one- and two-sided, on states and on inputs, "
    "from one output to every state; infeasible members whose bounds are tighter than the noise allows; apex "
    "members (pinned inputs, a 3-echelon inventory, a quadrotor near hover, a thermal network, chains of tanks). "
    "`feasible` is the family's own verdict (a witness policy, or a proof of infeasibility), else the conic "
    "path's answer. A method *converged* on a feasible member when it returned conic's cost to 1e-7; it "
    "*certified* an infeasible one when it raised `InfeasibleError`. Each call has a wall-time limit; the "
    "ratios are to the Riccati solve of the same problem without its chance constraints and to the fastest "
    "single method (`conic`, `ipm` or `structured`, solved) on that member. `ipm_exact` is `ipm` with exact "
    "Newton steps (its whole Schur complement, `Settings.ipm.window_tol = 0`), against the "
    "windowed default whose dropped terms the refinement makes up for. On the medium members the conic rows "
    "come from a separate run of the same day (60 s limit, a more loaded machine), the others' from one run; on "
    "the n = 10, N = 400 members the conic path is not run (its predicted time is hours) and the cost errors "
    "are not computed.")

_FASTPATH_COLUMNS = {
    "method": "method", "feasible": "feasible", "converged": "converged", "share_converged": "share converged",
    "infeasible": "infeasible", "certified": "certified", "share_certified": "share certified", "wrong": "wrong",
    "failed": "failed", "timeouts": "timeouts", "median_iterations": "median iterations",
    "max_iterations": "max iterations", "median_s_per_iteration": "median s / iteration",
    "max_cost_rel_err": "max cost error vs conic", "median_ratio_to_riccati": "median × riccati",
    "max_ratio_to_riccati_n10_N400": "max × riccati (n = 10, N = 400)",
    "median_ratio_to_fastest": "median × fastest", "max_ratio_to_fastest": "max × fastest"}


def _fastpath_tables(raw: pd.DataFrame, summary: pd.DataFrame) -> list[str]:
    shown = summary[[c for c in _FASTPATH_COLUMNS if c in summary.columns]].rename(columns=_FASTPATH_COLUMNS)
    pct = lambda v: "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * float(v):.0f} %"  # noqa: E731
    lines = [table(shown, {"share converged": pct, "share certified": pct, "median s / iteration": seconds,
                           "max cost error vs conic": lambda v: fmt(v, 2)}), ""]
    if raw is None or not {"method", "outcome", "size"} <= set(raw.columns):
        return lines
    solved = raw[raw["outcome"] == "solved"]
    grp = solved.groupby(["method", "size"], sort=True)
    by = grp.agg(solved=("member", "size"), median_iterations=("iterations", "median"),
                 p90_iterations=("iterations", lambda v: float(np.percentile(v, 90))),
                 median_s=("seconds", "median"), median_ratio=("ratio_to_riccati", "median"),
                 max_ratio=("ratio_to_riccati", "max")).reset_index()
    by = by.rename(columns={"median_iterations": "median iterations", "p90_iterations": "90th pct iterations",
                            "median_s": "median time", "median_ratio": "median × riccati", "max_ratio": "max × riccati"})
    lines += ["By size class (solved calls only):", "", table(by, {"median time": seconds}), ""]
    bins = solved.assign(
        n_range=pd.cut(solved["n"], [1, 5, 12, 50], labels=["2–5", "6–12", "13–50"]).astype(str),
        N_range=pd.cut(solved["N"], [9, 40, 200, 1000], labels=["10–40", "41–200", "201–1000"]).astype(str))
    grid = (bins[bins["method"] != "riccati"].groupby(["method", "n_range", "N_range"], sort=True)
            .agg(solved=("member", "size"), median_iterations=("iterations", "median"),
                 median_s_per_iteration=("s_per_iteration", "median"), median_ratio=("ratio_to_riccati", "median"),
                 max_ratio=("ratio_to_riccati", "max")).reset_index()
            .rename(columns={"n_range": "n", "N_range": "N", "median_iterations": "median iterations",
                             "median_s_per_iteration": "median s / iteration", "median_ratio": "median × riccati",
                             "max_ratio": "max × riccati"}))
    lines += ["Against n and N (solved calls only):", "", table(grid, {"median s / iteration": seconds}), ""]
    outcomes = raw.assign(cell=raw["outcome"].astype(str)).pivot_table(index="method", columns="cell", values="member",
                                                                        aggfunc="count", fill_value=0).reset_index()
    outcomes.columns.name = None
    lines += ["Outcomes per method (calls):", "", table(outcomes), ""]
    return lines


#: The runs of ``bench_fastpath.py``: results name and section title.
_FASTPATH_RUNS = (("fastpath", "Small members"), ("fastpath_medium", "Medium members"),
                  ("fastpath_n10_N400", "n = 10, N = 400"),
                  ("fastpath_order", "auto's chain: its thresholds against the predicted times alone (auto_ordered)"),
                  ("fastpath_before", "Before the rewrite"))


@page("fastpath", "The fast path on the test family", command="python benchmarks/bench_fastpath.py",
      sources=[*(f"{name}{end}" for name, _ in _FASTPATH_RUNS for end in (".csv", "_summary.csv")), "ipm_floor.csv"],
      intro=FASTPATH_INTRO, needs=())
def fastpath_page(results: Path, plots: Plots) -> list[str] | None:
    named = _FASTPATH_RUNS
    runs = [(name, label) for name, label in named if have(results, [f"{name}_summary.csv"])]
    if not runs:
        return None
    lines: list[str] = []
    if have(results, ["family.csv"]):
        fam = pd.read_csv(results / "family.csv", keep_default_na=False)
        fam["feasible"] = fam["feasible"].replace({"": "unknown"})
        comp = pd.crosstab([fam["kind"]], [fam["size"]]).reset_index()
        comp.columns.name = None
        feas = pd.crosstab(fam["kind"], fam["feasible"]).reset_index()
        feas.columns.name = None
        lines += ["## The family", "", f"{len(fam)} members (`python benchmarks/family.py --csv`, "
                  "`results/family.csv`). By kind and size class:", "", table(comp), "",
                  "By kind and the family's verdict on feasibility:", "", table(feas), ""]
    for name, label in runs:
        summary = pd.read_csv(results / f"{name}_summary.csv")
        raw = (pd.read_csv(results / f"{name}.csv", keep_default_na=False, na_values=[""])
               if have(results, [f"{name}.csv"]) else None)
        where = ""
        if raw is not None and "size" in raw.columns:
            where = f" on the {', '.join(sorted(raw['size'].unique()))} members ({raw['member'].nunique()})"
        lines += [f"## {label}", "", f"`results/{name}_summary.csv`{where}:", ""]
        lines += _fastpath_tables(raw, summary)
    if have(results, ["ipm_floor.csv"]):
        lines += _ipm_floor(pd.read_csv(results / "ipm_floor.csv"))
    return lines


def _ipm_floor(floor: pd.DataFrame) -> list[str]:
    """The section of ``results/ipm_floor.csv`` (``benchmarks/bench_ipm_floor.py``)."""
    shown = floor[["member", "coefficients", "riccati_s", "pass_s", "pass_to_riccati", "passes_per_iteration",
                   "iterations", "floor_ratio", "least_ratio"]].rename(columns={
        "riccati_s": "riccati", "pass_s": "one pass", "pass_to_riccati": "pass / riccati",
        "passes_per_iteration": "passes / iteration", "floor_ratio": "× riccati at that count",
        "least_ratio": f"× riccati at {int(floor['least_passes'].iloc[0])} passes"})
    return ["## The ipm's floor at n = 10, N = 400", "",
            "`python benchmarks/bench_ipm_floor.py`, `results/ipm_floor.csv`: one compiled pass over each member's "
            "coefficients (the mean of a simulation, an adjoint and an output pass) against the unconstrained Riccati "
            "solve, measured in the same process; the passes an iteration of `method=\"ipm\"` makes (counted on the "
            "small and medium members) and the least any primal-dual iteration can make; times the median iteration "
            "count of the small members. The Schur complement is left out, so these are lower bounds on the ratio "
            "to Riccati of a conic interior-point method that holds its iterate in the coefficients.", "",
            table(shown, {"riccati": seconds, "one pass": seconds}), ""]


STARTUP_INTRO = (
    "What a new process pays before and during its first solve, each case in a fresh interpreter (the median of "
    "the repeats): the import of `numpy` and `pandas` (the baseline), of `stochtp`, of `stochtp` with every "
    "public name resolved, `stochtp --help`, and the first structured solve of the CSTR with "
    "P[x_B ≥ −0.3] ≥ 0.8 at N = 200, with numba's cache empty (the first process after installing: the "
    "kernels compile, announced by one warning) and filled by an earlier process. The import cases time the "
    "whole process, the solve cases the solve call alone (`process` is the whole process).")


@page("startup", "Startup: imports and the first solve", command="python benchmarks/bench_startup.py",
      sources=["startup.csv"], intro=STARTUP_INTRO)
def startup_page(results: Path, plots: Plots) -> list[str] | None:
    raw = pd.read_csv(results / "startup.csv")
    frame = raw.rename(columns={"seconds": "median", "min_s": "min", "max_s": "max",
                                "process_s": "process", "peak_mb": "peak MB", "over_baseline_s": "over baseline",
                                "announced": "compiles announced"})
    frame = frame[["what", "median", "min", "max", "over baseline", "process", "peak MB", "repeats",
                   "compiles announced"]]
    lines: list[str] = []
    def signed(v) -> str:
        return seconds(v) if v is None or not np.isfinite(v) else ("+" if v >= 0 else "−") + seconds(abs(v))

    lines += [table(frame, {c: seconds for c in ("median", "min", "max", "process")}
                    | {"over baseline": signed, "peak MB": lambda v: fmt(v, 3)}), ""]
    return lines


# -- driver -------------------------------------------------------------------------------------

def _write_text(path: Path, text: str) -> None:
    _write_bytes(path, text.encode("utf-8"))


def _write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` unless the file holds it already (so that Sphinx does not rebuild the page)."""
    if path.is_file() and path.read_bytes() == data:
        return
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def write_pages(results: Path = RESULTS, out: Path = OUT) -> list[Path]:
    """Write one Markdown page per benchmark (and its plots) into ``out``; return the pages."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    out.mkdir(parents=True, exist_ok=True)
    plots = Plots(out)
    pages = []
    for name, (_, writer) in PAGES.items():
        path = out / f"{name}.md"
        _write_text(path, writer(Path(results), plots).rstrip() + "\n")
        pages.append(path)
    keep = set(pages) | set(plots.written)
    for stale in out.iterdir():
        if stale.is_file() and stale not in keep and stale.suffix in (".md", ".png"):
            stale.unlink()
    return pages


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=RESULTS, help="the results directory (benchmarks/results)")
    ap.add_argument("--out", type=Path, default=OUT, help="where the pages go (docs/benchmarks/generated)")
    args = ap.parse_args(argv)
    for path in write_pages(args.results, args.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
