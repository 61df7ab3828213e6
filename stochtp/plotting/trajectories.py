"""Trajectories over ``k``, one panel per variable or coefficient: of the means or variances over
horizons (Fig. 1), of sampled realisations (Fig. 2), of the PCE coefficients (Fig. 3), of the
moments with their stationary values, and under one fixed noise realisation (Fig. 9); the noise part
of the coefficients aggregated as in the paper."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.figure import Figure, SubFigure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.lines import Line2D

from ..errors import ProblemError
from .conventions import (
    STYLE,
    WIDTH,
    check_frame,
    figure_target,
    horizon_colours,
    horizon_legend,
    horizons_of,
    inner_symbol,
    pick_variables,
    symbol,
)

__all__ = ["aggregate_noise", "horizon_trajectories", "sample_trajectories", "coefficient_trajectories",
           "moment_trajectories", "fixed_noise"]


# -- frames derived for plotting -------------------------------------------------------------------
def aggregate_noise(coefficients: pd.DataFrame, basis: pd.DataFrame) -> pd.DataFrame:
    """Aggregate the noise part of PCE coefficients as in the paper (Sec. 3.1).

    ``z_Σ^w(k) = sqrt(Σ_i z_i^w(k)²)`` over every basis function of the noise; the mean
    and the germs of ``X0`` are kept. Pass the coefficients in the paper's convention,
    ``Solution.coefficient_frame("monic")`` (with a Gaussian noise germ the monic and
    the orthonormal noise coefficients coincide, so ``z_Σ^w`` is then the noise-induced
    standard deviation).

    Parameters
    ----------
    coefficients : DataFrame
        ``[N,] k, variable, basis, value``.
    basis : DataFrame
        ``basis, source, component`` (``Solution.basis``; the basis of the longest
        horizon serves every shorter one, since the joint basis of ``N`` is a prefix of
        that of ``N + 1``).

    Returns
    -------
    DataFrame
        ``[N,] k, variable, coefficient, value`` with ``coefficient`` in ``"0"`` (the mean),
        ``"1"``, ``"2"``, … (the germs of ``X0``) and ``"w"`` (``z_Σ^w``).

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 6)
    >>> agg = aggregate_noise(sol.coefficient_frame("monic"), sol.basis)
    >>> sorted(agg["coefficient"].unique())
    ['0', '1', 'w']
    """
    check_frame(coefficients, "coefficients", ["k", "variable", "basis", "value"])
    check_frame(basis, "basis", ["basis", "source"])
    keys = [c for c in ("N",) if c in coefficients.columns] + ["k", "variable"]
    src = basis.set_index("basis")["source"]
    unknown = set(coefficients["basis"]) - set(src.index)
    if unknown:
        raise ProblemError(f"basis: missing basis functions {sorted(unknown)[:5]} of the coefficients")
    frame = coefficients.assign(source=coefficients["basis"].map(src).to_numpy())
    x0_rank = {b: str(i + 1) for i, b in enumerate(src.index[src == "x0"])}
    kept = frame[frame["source"] != "w"]
    kept = kept.assign(coefficient=np.where(kept["source"] == "mean", "0", kept["basis"].map(x0_rank)))
    noise = frame[frame["source"] == "w"]
    # a step with no noise germ yet (k = 0) has z_Σ^w = 0
    agg = (noise.assign(value=noise["value"] ** 2).groupby(keys, sort=False)["value"].sum()
           .pow(0.5).reindex(pd.MultiIndex.from_frame(kept[keys].drop_duplicates()), fill_value=0.0)
           .reset_index().assign(coefficient="w"))
    out = pd.concat([kept[keys + ["coefficient", "value"]], agg[keys + ["coefficient", "value"]]],
                    ignore_index=True)
    order = {v: i for i, v in enumerate(pd.unique(coefficients["variable"]))}
    out = out.assign(_v=out["variable"].map(order))
    return (out.sort_values([*keys[:-1], "_v", "coefficient"], kind="stable").drop(columns="_v")
            .reset_index(drop=True))


# -- Fig. 1 -------------------------------------------------------------------------------------------
def horizon_trajectories(frame: pd.DataFrame, variables: Sequence[str] | None = None, *, value: str = "mean",
                         fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Plot the optimal trajectories for a sweep of horizons, one panel per variable (Fig. 1).

    Parameters
    ----------
    frame : DataFrame
        ``N, k, variable, <value>`` (``Sweep.moments``; for a deterministic problem the
        mean is the trajectory).
    variables : list of str, optional
        Which variables (default: all, states first).
    value : str
        The column to draw (``"mean"`` or ``"variance"``).
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.

    Examples
    --------
    >>> import stochtp as st
    >>> fig = horizon_trajectories(st.sweep(st.examples.motivating(), [3, 6]).moments)
    >>> len(fig.axes)
    2
    """
    frame = check_frame(frame, "frame", ["k", "variable", value])
    frame, horizons = horizons_of(frame)
    variables = pick_variables(frame, variables)
    colours = horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        fig = figure_target(fig, WIDTH, 2.4)
        axes = fig.subplots(1, len(variables), sharex=True, squeeze=False)[0]
        for ax, var in zip(axes, variables, strict=True):
            sub = frame[frame["variable"] == var]
            for N, g in sub.groupby("N"):
                ax.plot(g["k"], g[value], color=colours[int(N)], marker=".", ms=3)
            ax.set_xlabel("$k$")
            inner = inner_symbol(var)
            ax.set_ylabel(symbol(var) if value == "mean" else rf"$\mathbb{{V}}[{inner}]$")
        horizon_legend(fig, colours)
    return fig


# -- Figs. 2, 6, 10 -------------------------------------------------------------------------------------
def sample_trajectories(samples: pd.DataFrame, variables: Sequence[str] | None = None, *,
                        n: int | None = 16, fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Plot sample realisations of the optimal solutions, per horizon (Figs. 2, 6, 10).

    One panel per horizon (columns) and variable (rows); each panel shows ``n``
    realisations (thin lines) and their sample mean (thick).

    Parameters
    ----------
    samples : DataFrame
        ``[N,] sample, k, variable, value`` (``Solution.sample``, stacked with ``N``).
    variables : list of str, optional
        Which variables (default: all, states first).
    n : int, optional
        At most this many realisations per horizon (default 16, as in the paper).
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 6)
    >>> fig = sample_trajectories(sol.sample(16, seed=0))
    >>> fig.axes[0].get_ylabel()
    '$x$'
    """
    samples = check_frame(samples, "samples", ["sample", "k", "variable", "value"])
    samples, horizons = horizons_of(samples)
    variables = pick_variables(samples, variables)
    if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1):
        raise ProblemError(f"n: expected a positive number of realisations or None, got {n!r}")
    colours = horizon_colours(horizons)
    ncols = len(horizons)
    with mpl.rc_context(STYLE):
        fig = figure_target(fig, WIDTH, 1.15 * len(variables) + 0.55)
        axes = fig.subplots(len(variables), ncols, sharex="col", sharey="row", squeeze=False)
        for i, var in enumerate(variables):
            sub = samples[samples["variable"] == var]
            for j, N in enumerate(horizons):
                ax = axes[i, j]
                g = sub[sub["N"] == N]
                if n is not None:
                    g = g[g["sample"] < n]
                wide = g.pivot_table(index="k", columns="sample", values="value")
                ax.plot(wide.index, wide.to_numpy(), color=colours[N], lw=0.5, alpha=0.55)
                ax.plot(wide.index, wide.mean(axis=1), color="black", lw=1.0)
                if i == 0:
                    ax.set_title(f"N = {N}")
                if i == len(variables) - 1:
                    ax.set_xlabel("$k$")
                if j == 0:
                    ax.set_ylabel(symbol(var))
                ax.set_xlim(0, N)
                ax.set_xticks([0, N // 2, N])
                if i == len(variables) - 1:  # edge labels inside the panel, never on the neighbour's
                    labels = ax.set_xticklabels(["0", str(N // 2), str(N)])
                    labels[0].set_horizontalalignment("left")
                    labels[-1].set_horizontalalignment("right")
        engine = fig.get_layout_engine()
        if isinstance(fig, Figure) and isinstance(engine, ConstrainedLayoutEngine):
            # tight panels; a figure without constrained layout, or a parent's, is left as it is
            engine.set(w_pad=0.02, h_pad=0.02, wspace=0.03, hspace=0.03)
        fig.legend(handles=[Line2D([], [], color="grey", lw=0.6, label=f"{n or ''} realisations".strip()),
                            Line2D([], [], color="black", lw=1.0, label="sample mean")],
                   loc="outside upper center", ncol=2)
    return fig


# -- Fig. 3 ---------------------------------------------------------------------------------------------
def _coefficient_label(var: str, coefficient: str) -> str:
    inner = inner_symbol(var)
    head, _, sub = inner.partition("_")
    head = head.strip("{}")
    tail = f"{sub.strip('{}')}," if sub else ""
    if coefficient == "w":
        return rf"${head}^{{w}}_{{{tail}\Sigma}}(k)$"
    return rf"${head}_{{{tail}{coefficient}}}(k)$"


def coefficient_trajectories(frame: pd.DataFrame, variables: Sequence[str] | None = None, *,
                             fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Plot the PCE coefficient trajectories per horizon, noise aggregated (Fig. 3).

    Rows are variables, columns the coefficients ``z_0`` (the mean), ``z_1`` … (the
    germs of ``X0``) and ``z_Σ^w`` (all noise germs, see :func:`aggregate_noise`).

    Parameters
    ----------
    frame : DataFrame
        ``[N,] k, variable, coefficient, value`` from :func:`aggregate_noise`.
    variables : list of str, optional
        Which variables (default: all, states first).
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.

    Examples
    --------
    >>> import stochtp as st
    >>> import pandas as pd
    >>> sw = st.sweep(st.examples.scalar_noise(), [6, 12])
    >>> monic = pd.concat([sw[N].coefficient_frame("monic").assign(N=N) for N in sw.horizons])
    >>> agg = aggregate_noise(monic, sw[12].basis)
    >>> len(coefficient_trajectories(agg).axes)
    6
    """
    frame = check_frame(frame, "frame", ["k", "variable", "coefficient", "value"])
    frame, horizons = horizons_of(frame)
    variables = pick_variables(frame, variables)
    coefs = sorted(pd.unique(frame["coefficient"]), key=lambda c: (c == "w", c))
    colours = horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        fig = figure_target(fig, WIDTH, 1.25 * len(variables) + 0.5)
        axes = fig.subplots(len(variables), len(coefs), sharex=True, squeeze=False)
        for i, var in enumerate(variables):
            for j, c in enumerate(coefs):
                ax = axes[i, j]
                g = frame[(frame["variable"] == var) & (frame["coefficient"] == c)]
                tiny = g.empty or np.nanmax(np.abs(g["value"].to_numpy(float))) < 1e-12
                for N, h in g.groupby("N"):
                    ax.plot(h["k"], 0.0 * h["value"] if tiny else h["value"], color=colours[int(N)],
                            marker=".", ms=2.5)
                ax.set_ylabel(_coefficient_label(var, c))
                if i == len(variables) - 1:
                    ax.set_xlabel("$k$")
        horizon_legend(fig, colours)
    return fig


# -- Figs. 7, 11 ----------------------------------------------------------------------------------------
def moment_trajectories(moments: pd.DataFrame, variables: Sequence[str] | None = None, *,
                        stationary: pd.DataFrame | None = None,
                        fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Plot the mean (top row) and variance (bottom row) trajectories per horizon (Figs. 7, 11).

    Parameters
    ----------
    moments : DataFrame
        ``[N,] k, variable, mean, variance`` (``Sweep.moments``).
    variables : list of str, optional
        Which variables (default: all, states first).
    stationary : DataFrame, optional
        ``variable, mean, variance`` of the optimal stationary pair
        (``st.stationary(problem).moments``), drawn as dashed lines: the turnpike.
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.

    Examples
    --------
    >>> import stochtp as st
    >>> fig = moment_trajectories(st.sweep(st.examples.cstr(), [10, 20]).moments)
    >>> fig.axes[3].get_ylabel()
    '$\\\\mathbb{V}[x_{A}]$'
    """
    moments = check_frame(moments, "moments", ["k", "variable", "mean", "variance"])
    moments, horizons = horizons_of(moments)
    variables = pick_variables(moments, variables)
    if stationary is not None:
        stationary = check_frame(stationary, "stationary", ["variable", "mean", "variance"])
        stationary = stationary.set_index("variable")
        missing = [v for v in variables if v not in stationary.index]
        if missing:
            raise ProblemError(f"stationary: no moments for variable(s) {missing}")
    colours = horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        fig = figure_target(fig, WIDTH, 3.3)
        axes = fig.subplots(2, len(variables), sharex=True, squeeze=False)
        for j, var in enumerate(variables):
            sub = moments[moments["variable"] == var]
            inner = inner_symbol(var)
            for i, (col, name) in enumerate((("mean", r"\mathbb{E}"), ("variance", r"\mathbb{V}"))):
                ax = axes[i, j]
                tiny = np.nanmax(np.abs(sub[col].to_numpy(float))) < 1e-12
                for N, g in sub.groupby("N"):
                    ax.plot(g["k"], 0.0 * g[col] if tiny else g[col], color=colours[int(N)], lw=0.9)
                if stationary is not None:
                    ax.axhline(stationary.loc[var, col], color="black", ls="--", lw=0.9)
                ax.set_ylabel(rf"${name}[{inner}]$")
                if i == 1:
                    ax.set_xlabel("$k$")
        extra = ([Line2D([], [], color="black", ls="--", lw=0.9, label="stationary")]
                 if stationary is not None else None)
        horizon_legend(fig, colours, extra)
    return fig




# -- Fig. 9 ---------------------------------------------------------------------------------------------
def fixed_noise(frame: pd.DataFrame, variables: Sequence[str] | None = None, *,
                fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Plot trajectories under one fixed noise realisation, for several horizons and initial states.

    Fig. 9: they all merge into the same noise-driven path.

    Parameters
    ----------
    frame : DataFrame
        ``N, run, k, variable, value`` (``run`` numbers the initial conditions).
    variables : list of str, optional
        Which variables (default: all, states first).
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.
    """
    frame = check_frame(frame, "frame", ["N", "k", "variable", "value"])
    if "run" not in frame.columns:
        frame = frame.assign(run=0)
    variables = pick_variables(frame, variables)
    horizons = sorted(int(h) for h in pd.unique(frame["N"]))
    colours = horizon_colours(horizons)
    runs = sorted(pd.unique(frame["run"]))
    # one initial state per horizon (the paper's pairs): colour says it all; else a style per state
    styles = ["-"] if frame.groupby("N")["run"].nunique().max() == 1 else ["-", "--", ":", "-."]
    with mpl.rc_context(STYLE):
        fig = figure_target(fig, WIDTH, 2.5)
        axes = fig.subplots(1, len(variables), sharex=True, squeeze=False)[0]
        for ax, var in zip(axes, variables, strict=True):
            sub = frame[frame["variable"] == var]
            # longest horizon first, so that the shorter ones, which end earlier, stay visible on top
            for (N, run), g in sorted(sub.groupby(["N", "run"]), key=lambda item: -item[0][0]):
                ax.plot(g["k"], g["value"], color=colours[int(N)], ls=styles[runs.index(run) % len(styles)],
                        lw=1.0)
            ax.set_xlabel("$k$")
            ax.set_ylabel(symbol(var))
        extra = [Line2D([], [], color="grey", ls=styles[i % len(styles)], label=f"$x_0^{{({i + 1})}}$")
                 for i in range(len(runs))] if len(styles) > 1 else None
        horizon_legend(fig, colours, extra)
    return fig


