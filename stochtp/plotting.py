"""One function per kind of figure of the turnpike study, from tidy frames to matplotlib.

Every function takes the tidy frames stochtp produces (``N, k, variable, ...``). Figures are
created as :class:`matplotlib.figure.Figure` objects, without pyplot, so nothing here touches
global state and everything works under the Agg backend. Sizes and fonts are chosen for a
two-column paper (a full-width figure is 7 in wide).

What a function takes and returns depends only on how many panels it draws, never on the data:

* **One panel** (:func:`pdf_histogram`, :func:`turnpike_distance`, :func:`turnpike_count`,
  :func:`dissipation`): keyword ``ax=None`` and the :class:`~matplotlib.axes.Axes` drawn into
  is returned, as ``DataFrame.plot`` does in pandas (and the ``ax=`` of python-control's
  plots). Given an ``ax``, the function draws into it (a panel of a figure of yours, several
  series on one panel); otherwise into a new figure of its own size, ``ax.figure``.
* **Several panels** (one per variable, horizon or coefficient: :func:`horizon_trajectories`,
  :func:`sample_trajectories`, :func:`coefficient_trajectories`, :func:`moment_trajectories`,
  :func:`pdf_ridges`, :func:`fixed_noise`): keyword ``fig=None`` (a
  :class:`~matplotlib.figure.Figure` or a :class:`~matplotlib.figure.SubFigure`, to place the
  panels in part of a larger figure) and that figure is returned, even when the data make it a
  single panel. The figure, not an array of Axes, because these functions draw figure-level
  artists too (the shared legend above the panels, the constrained layout), and the figure is
  what one saves or shows: a notebook cell ending in such a call displays it. The panels are
  ``fig.axes``, row by row.

>>> import stochtp as st
>>> from stochtp import plotting
>>> sw = st.sweep(st.examples.motivating(), [6, 12])
>>> fig = plotting.horizon_trajectories(sw.moments)
>>> [ax.get_ylabel() for ax in fig.axes]
['$x$', '$u$']
>>> d = st.turnpike(sw, st.stationary(sw.problem)).distances
>>> ax = plotting.turnpike_distance(d)
>>> ax.get_yscale(), ax.figure.get_size_inches().tolist()
('log', [3.5, 2.4])
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure, FigureBase, SubFigure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.lines import Line2D

from .errors import ProblemError

__all__ = [
    "symbol", "aggregate_noise",
    "horizon_trajectories", "sample_trajectories", "coefficient_trajectories", "moment_trajectories",
    "pdf_histogram", "pdf_ridges", "fixed_noise", "turnpike_distance", "turnpike_count", "dissipation",
]

#: Style for a two-column paper: small fonts, thin lines; applied only while drawing.
STYLE = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.0,
    "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5, "legend.frameon": False,
    "savefig.dpi": 200, "figure.dpi": 100,
}

WIDTH = 7.0  # inches: the full width of a two-column paper


# -- helpers ------------------------------------------------------------------------------------
def symbol(name: str) -> str:
    """The math-text symbol of a variable name: ``"x"`` → ``$x$``, ``"xA"`` → ``$x_{A}$``.

    >>> symbol("xA"), symbol("u"), symbol("x_1")
    ('$x_{A}$', '$u$', '$x_{1}$')
    """
    m = re.fullmatch(r"([A-Za-z])_?([A-Za-z0-9]+)?", str(name))
    if m is None:
        return str(name)
    head, sub = m.groups()
    return f"${head}$" if not sub else f"${head}_{{{sub}}}$"


def _inner(name: str) -> str:
    """The symbol without its dollar signs (to build ``E[x]`` and friends)."""
    s = symbol(name)
    return s[1:-1] if s.startswith("$") else rf"\mathrm{{{s}}}"


def _check_frame(frame, argname: str, columns: Iterable[str]) -> pd.DataFrame:
    if not isinstance(frame, pd.DataFrame):
        raise ProblemError(f"{argname}: expected a pandas DataFrame, got {type(frame).__name__}")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ProblemError(f"{argname}: expected columns {list(columns)}, missing {missing} "
                           f"(has {list(frame.columns)})")
    if frame.empty:
        raise ProblemError(f"{argname}: the frame is empty")
    return frame


def _variables(frame: pd.DataFrame, variables, argname: str = "variables") -> list[str]:
    present = list(pd.unique(frame["variable"]))
    if variables is None:
        return present
    if isinstance(variables, str):
        variables = [variables]
    variables = list(variables)
    unknown = [v for v in variables if v not in present]
    if unknown or not variables:
        raise ProblemError(f"{argname}: unknown variable(s) {unknown or variables}; expected some of {present}")
    return variables


def _figure(fig, width: float, height: float) -> FigureBase:
    """The target of a function of several panels: ``fig``, or a new figure of this size."""
    if fig is None:
        return Figure(figsize=(width, height), layout="constrained")
    if not isinstance(fig, FigureBase):
        raise ProblemError(f"fig: expected a matplotlib Figure, a SubFigure or None, got {type(fig).__name__}")
    return fig


def _axes(ax, width: float, height: float) -> Axes:
    """The target of a function of one panel: ``ax``, or the panel of a new figure of this size."""
    if ax is None:
        return Figure(figsize=(width, height), layout="constrained").add_subplot()
    if not isinstance(ax, Axes):
        raise ProblemError(f"ax: expected a matplotlib Axes or None, got {type(ax).__name__}")
    return ax


def _horizon_colours(horizons: Sequence[int]) -> dict[int, tuple]:
    hs = sorted(int(h) for h in horizons)
    cmap = mpl.colormaps["viridis"]
    if len(hs) == 1:
        return {hs[0]: cmap(0.35)}
    return {h: cmap(0.9 * i / (len(hs) - 1)) for i, h in enumerate(hs)}


def _horizon_legend(fig: FigureBase, colours: dict[int, tuple], extra: list | None = None, title: str = "horizon"):
    handles = [Line2D([], [], color=c, lw=1.5, label=f"N = {h}") for h, c in colours.items()]
    handles += extra or []
    fig.legend(handles=handles, loc="outside upper center", ncol=min(len(handles), 9), title=None,
               handlelength=1.5, columnspacing=1.0)


def _horizons_of(frame: pd.DataFrame) -> tuple[pd.DataFrame, list[int]]:
    """Frames of one solution have no ``N`` column: treat them as one horizon ``max k``."""
    if "N" not in frame.columns:
        frame = frame.assign(N=int(frame["k"].max()))
    return frame, sorted(int(h) for h in pd.unique(frame["N"]))


# -- frames derived for plotting -------------------------------------------------------------------
def aggregate_noise(coefficients: pd.DataFrame, basis: pd.DataFrame) -> pd.DataFrame:
    """PCE coefficients with the noise part aggregated as in the paper (Sec. 3.1).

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
    DataFrame ``[N,] k, variable, coefficient, value`` with ``coefficient`` in
    ``"0"`` (the mean), ``"1"``, ``"2"``, … (the germs of ``X0``) and ``"w"`` (``z_Σ^w``).

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 6)
    >>> agg = aggregate_noise(sol.coefficient_frame("monic"), sol.basis)
    >>> sorted(agg["coefficient"].unique())
    ['0', '1', 'w']
    """
    _check_frame(coefficients, "coefficients", ["k", "variable", "basis", "value"])
    _check_frame(basis, "basis", ["basis", "source"])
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
    """Optimal trajectories for a sweep of horizons, one panel per variable (Fig. 1).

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
    frame = _check_frame(frame, "frame", ["k", "variable", value])
    frame, horizons = _horizons_of(frame)
    variables = _variables(frame, variables)
    colours = _horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        fig = _figure(fig, WIDTH, 2.4)
        axes = fig.subplots(1, len(variables), sharex=True, squeeze=False)[0]
        for ax, var in zip(axes, variables, strict=True):
            sub = frame[frame["variable"] == var]
            for N, g in sub.groupby("N"):
                ax.plot(g["k"], g[value], color=colours[int(N)], marker=".", ms=3)
            ax.set_xlabel("$k$")
            inner = _inner(var)
            ax.set_ylabel(symbol(var) if value == "mean" else rf"$\mathbb{{V}}[{inner}]$")
        _horizon_legend(fig, colours)
    return fig


# -- Figs. 2, 6, 10 -------------------------------------------------------------------------------------
def sample_trajectories(samples: pd.DataFrame, variables: Sequence[str] | None = None, *,
                        n: int | None = 16, fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Sample realisations of the optimal solutions, per horizon (Figs. 2, 6, 10).

    One panel per horizon (columns) and variable (rows); each panel shows ``n``
    realisations (thin lines) and their sample mean (thick).

    Parameters
    ----------
    samples : DataFrame
        ``[N,] sample, k, variable, value`` (``Solution.sample``, stacked with ``N``).
    variables : list of str, optional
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
    samples = _check_frame(samples, "samples", ["sample", "k", "variable", "value"])
    samples, horizons = _horizons_of(samples)
    variables = _variables(samples, variables)
    if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1):
        raise ProblemError(f"n: expected a positive number of realisations or None, got {n!r}")
    colours = _horizon_colours(horizons)
    ncols = len(horizons)
    with mpl.rc_context(STYLE):
        fig = _figure(fig, WIDTH, 1.15 * len(variables) + 0.55)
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
    inner = _inner(var)
    head, _, sub = inner.partition("_")
    head = head.strip("{}")
    tail = f"{sub.strip('{}')}," if sub else ""
    if coefficient == "w":
        return rf"${head}^{{w}}_{{{tail}\Sigma}}(k)$"
    return rf"${head}_{{{tail}{coefficient}}}(k)$"


def coefficient_trajectories(frame: pd.DataFrame, variables: Sequence[str] | None = None, *,
                             fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """PCE coefficient trajectories per horizon, noise aggregated (Fig. 3).

    Rows are variables, columns the coefficients ``z_0`` (the mean), ``z_1`` … (the
    germs of ``X0``) and ``z_Σ^w`` (all noise germs, see :func:`aggregate_noise`).

    Parameters
    ----------
    frame : DataFrame
        ``[N,] k, variable, coefficient, value`` from :func:`aggregate_noise`.
    variables : list of str, optional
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
    frame = _check_frame(frame, "frame", ["k", "variable", "coefficient", "value"])
    frame, horizons = _horizons_of(frame)
    variables = _variables(frame, variables)
    coefs = sorted(pd.unique(frame["coefficient"]), key=lambda c: (c == "w", c))
    colours = _horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        fig = _figure(fig, WIDTH, 1.25 * len(variables) + 0.5)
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
        _horizon_legend(fig, colours)
    return fig


# -- Figs. 7, 11 ----------------------------------------------------------------------------------------
def moment_trajectories(moments: pd.DataFrame, variables: Sequence[str] | None = None, *,
                        stationary: pd.DataFrame | None = None,
                        fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Mean (top row) and variance (bottom row) trajectories per horizon (Figs. 7, 11).

    Parameters
    ----------
    moments : DataFrame
        ``[N,] k, variable, mean, variance`` (``Sweep.moments``).
    variables : list of str, optional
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
    moments = _check_frame(moments, "moments", ["k", "variable", "mean", "variance"])
    moments, horizons = _horizons_of(moments)
    variables = _variables(moments, variables)
    if stationary is not None:
        stationary = _check_frame(stationary, "stationary", ["variable", "mean", "variance"])
        stationary = stationary.set_index("variable")
        missing = [v for v in variables if v not in stationary.index]
        if missing:
            raise ProblemError(f"stationary: no moments for variable(s) {missing}")
    colours = _horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        fig = _figure(fig, WIDTH, 3.3)
        axes = fig.subplots(2, len(variables), sharex=True, squeeze=False)
        for j, var in enumerate(variables):
            sub = moments[moments["variable"] == var]
            inner = _inner(var)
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
        _horizon_legend(fig, colours, extra)
    return fig


# -- Fig. 4 ---------------------------------------------------------------------------------------------
def pdf_histogram(samples: pd.DataFrame, pdf: pd.DataFrame, variable: str, *, k: int | None = None,
                  bins: int = 60, pdf_label: str = "stationary PDF", title: str | None = None,
                  ax: Axes | None = None) -> Axes:
    """A density against the histogram of samples (Fig. 4).

    Parameters
    ----------
    samples : DataFrame
        ``[k,] variable, value`` (e.g. ``Solution.sample(10_000)``).
    pdf : DataFrame
        ``[variable,] x, density`` (e.g. from ``Stationary.pdf``).
    variable : str
    k : int, optional
        Restrict the samples to this step (required when they hold several).
    bins : int
    pdf_label : str
    title : str, optional
    ax : Axes, optional
        Draw into it (default: the panel of a new Figure).

    Returns
    -------
    Axes
        ``ax``, or the new panel.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> s = pd.DataFrame({"variable": "x", "value": np.random.default_rng(0).normal(size=1000)})
    >>> x = np.linspace(-4, 4, 101)
    >>> p = pd.DataFrame({"x": x, "density": np.exp(-x**2 / 2) / np.sqrt(2 * np.pi)})
    >>> pdf_histogram(s, p, "x").get_xlabel()
    '$x$'
    """
    samples = _check_frame(samples, "samples", ["variable", "value"])
    pdf = _check_frame(pdf, "pdf", ["x", "density"])
    (variable,) = _variables(samples, [variable], "variable")
    values = samples[samples["variable"] == variable]
    if "k" in values.columns:
        ks = pd.unique(values["k"])
        if k is not None:
            if k not in set(ks):
                raise ProblemError(f"k: no samples at step {k!r} (steps {ks.min()}..{ks.max()})")
            values = values[values["k"] == k]
        elif len(ks) > 1:
            raise ProblemError("k: the samples hold several steps; pass k")
    if "variable" in pdf.columns:
        if variable not in set(pdf["variable"]):
            raise ProblemError(f"pdf: no density for variable {variable!r}")
        pdf = pdf[pdf["variable"] == variable]
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
        raise ProblemError(f"bins: expected a positive integer, got {bins!r}")
    with mpl.rc_context(STYLE):
        ax = _axes(ax, WIDTH / 2, 2.3)
        heights, _, _ = ax.hist(values["value"], bins=bins, density=True, color="C0", alpha=0.45,
                                label=f"histogram ({len(values):,} samples)")
        ax.plot(pdf["x"], pdf["density"], color="C3", lw=1.4, label=pdf_label)
        ax.set_xlabel(symbol(variable))
        ax.set_ylabel("density")
        ax.set_ylim(0, 1.3 * max(heights.max(), pdf["density"].max()))  # room for the legend
        ax.legend(loc="upper left")
        if title:
            ax.set_title(title)
    return ax


# -- Figs. 5, 8, 12 -------------------------------------------------------------------------------------
def pdf_ridges(samples: pd.DataFrame, pdfs: pd.DataFrame, variables: Sequence[str] | None = None, *,
               steps: Sequence[int] | None = None, bins: int = 50, stationary: pd.DataFrame | None = None,
               title: str | None = None, fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Exact PDFs against histograms over time, as a ridge plot (Figs. 5, 8, 12).

    One panel per variable; each ridge is one step ``k`` (histogram of the samples,
    PDF as a line), stacked bottom (``k = 0``) to top; all ridges share one density
    scale, so widths and heights are comparable across ``k``.

    Parameters
    ----------
    samples : DataFrame
        ``sample, k, variable, value``.
    pdfs : DataFrame
        ``k, variable, x, density``.
    variables : list of str, optional
        Default: the variables present in ``pdfs``.
    steps : list of int, optional
        Default: the steps present in ``pdfs``.
    bins : int
    stationary : DataFrame, optional
        ``variable, x, density`` of the stationary distribution, drawn dashed on every ridge.
    title : str, optional
        Title of every panel (e.g. ``"N = 50"``), after the variable's symbol.
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.
    """
    samples = _check_frame(samples, "samples", ["k", "variable", "value"])
    pdfs = _check_frame(pdfs, "pdfs", ["k", "variable", "x", "density"])
    variables = _variables(pdfs, variables)
    _variables(samples, variables)
    all_steps = sorted(int(k) for k in pd.unique(pdfs["k"]))
    if steps is None:
        steps = all_steps
    steps = list(steps)
    bad = [k for k in steps if k not in all_steps or k not in set(samples["k"])]
    if bad or not steps:
        raise ProblemError(f"steps: no samples or density at step(s) {bad or steps}; available {all_steps}")
    if stationary is not None:
        stationary = _check_frame(stationary, "stationary", ["variable", "x", "density"])
    with mpl.rc_context(STYLE):
        fig = _figure(fig, WIDTH if len(variables) > 1 else WIDTH / 2, 3.2)
        axes = fig.subplots(1, len(variables), squeeze=False)[0]
        for ax, var in zip(axes, variables, strict=True):
            P = pdfs[(pdfs["variable"] == var) & pdfs["k"].isin(steps)]
            S = samples[(samples["variable"] == var) & samples["k"].isin(steps)]
            lo, hi = np.percentile(S["value"], [0.05, 99.95])
            edges = np.linspace(lo, hi, bins + 1)
            hists = {k: np.histogram(S.loc[S["k"] == k, "value"], bins=edges, density=True)[0] for k in steps}
            peak = max(P["density"].max(), max(h.max() for h in hists.values()))
            scale = 1.5 / peak  # a ridge may reach 1.5 spacings: overlap, but readable
            cmap = mpl.colormaps["viridis"]
            for i, k in enumerate(reversed(steps)):
                off = len(steps) - 1 - i
                colour = cmap(0.9 * off / max(len(steps) - 1, 1))
                h = hists[k] * scale
                ax.stairs(off + h, edges, baseline=off, fill=True, color=colour, alpha=0.35, zorder=2 * i)
                pk = P[P["k"] == k]
                mask = (pk["x"] >= lo) & (pk["x"] <= hi)
                ax.plot(pk["x"][mask], off + pk["density"][mask] * scale, color=colour, lw=1.2,
                        zorder=2 * i + 1)
                if stationary is not None and var in set(stationary["variable"]):
                    st_ = stationary[stationary["variable"] == var]
                    # only where the stationary density is visible, not along the baseline
                    m = (st_["x"] >= lo) & (st_["x"] <= hi) & (st_["density"] > 1e-3 * st_["density"].max())
                    ax.plot(st_["x"][m], off + st_["density"][m] * scale, color="black", ls="--", lw=0.7,
                            zorder=2 * i + 1)
            ax.set_yticks(range(len(steps)), [f"$k = {k}$" for k in steps])
            ax.set_xlim(lo, hi)
            ax.set_ylim(-0.1, len(steps) + 0.6)
            ax.grid(axis="y", alpha=0.0)
            ax.set_xlabel(symbol(var))
            if title:
                ax.set_title(f"{symbol(var)}, {title}")
        handles = [mpl.patches.Patch(color="grey", alpha=0.35, label=f"histogram ({int(S['k'].eq(steps[0]).sum()):,} samples)"),
                   Line2D([], [], color="grey", lw=1.2, label="exact PDF")]
        if stationary is not None:
            handles.append(Line2D([], [], color="black", ls="--", lw=0.7, label="stationary PDF"))
        # a single half-width panel has no room for three legend entries in a row
        fig.legend(handles=handles, loc="outside upper center", ncol=len(handles) if len(variables) > 1 else 2)
    return fig


# -- Fig. 9 ---------------------------------------------------------------------------------------------
def fixed_noise(frame: pd.DataFrame, variables: Sequence[str] | None = None, *,
                fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Trajectories under one fixed noise realisation, for several horizons and initial
    states (Fig. 9): they all merge into the same noise-driven path.

    Parameters
    ----------
    frame : DataFrame
        ``N, run, k, variable, value`` (``run`` numbers the initial conditions).
    variables : list of str, optional
    fig : Figure or SubFigure, optional
        Draw the panels into it (default: a new Figure).

    Returns
    -------
    Figure or SubFigure
        ``fig``, or the new Figure.
    """
    frame = _check_frame(frame, "frame", ["N", "k", "variable", "value"])
    if "run" not in frame.columns:
        frame = frame.assign(run=0)
    variables = _variables(frame, variables)
    horizons = sorted(int(h) for h in pd.unique(frame["N"]))
    colours = _horizon_colours(horizons)
    runs = sorted(pd.unique(frame["run"]))
    # one initial state per horizon (the paper's pairs): colour says it all; else a style per state
    styles = ["-"] if frame.groupby("N")["run"].nunique().max() == 1 else ["-", "--", ":", "-."]
    with mpl.rc_context(STYLE):
        fig = _figure(fig, WIDTH, 2.5)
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
        _horizon_legend(fig, colours, extra)
    return fig


# -- turnpike measures ---------------------------------------------------------------------------------
def turnpike_distance(distance: pd.DataFrame, *, eps: float | None = None, ylabel: str | None = None,
                      ax: Axes | None = None) -> Axes:
    """Distance of each horizon's solution to the stationary pair over ``k``, on a log scale.

    Parameters
    ----------
    distance : DataFrame
        ``N, k, distance`` (``st.turnpike``).
    eps : float, optional
        The turnpike threshold, drawn as a horizontal line.
    ylabel : str, optional
    ax : Axes, optional
        Draw into it (default: the panel of a new Figure).

    Returns
    -------
    Axes
        ``ax``, or the new panel.

    Examples
    --------
    >>> import pandas as pd
    >>> d = pd.DataFrame({"N": 10, "k": range(11), "distance": [2.0 ** -min(k, 10 - k) for k in range(11)]})
    >>> turnpike_distance(d, eps=0.01).get_yscale()
    'log'
    """
    distance = _check_frame(distance, "distance", ["N", "k", "distance"])
    if eps is not None and not (np.isscalar(eps) and np.isfinite(eps) and eps > 0):
        raise ProblemError(f"eps: expected a positive threshold, got {eps!r}")
    horizons = sorted(int(h) for h in pd.unique(distance["N"]))
    colours = _horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        ax = _axes(ax, WIDTH / 2, 2.4)
        floor = 1e-16
        for N, g in distance.groupby("N"):
            ax.plot(g["k"], np.maximum(g["distance"], floor), color=colours[int(N)], lw=0.9, label=f"N = {N}")
        if eps is not None:
            ax.axhline(eps, color="black", ls="--", lw=0.8, label=rf"$\varepsilon = {eps:g}$")
        ax.set_yscale("log")
        ax.set_xlabel("$k$")
        ax.set_ylabel("distance to the stationary pair" if ylabel is None else ylabel)
        # below the axes: the curves fill the panel (they start and end high, dip in the middle)
        ax.legend(ncol=min(3, len(horizons) + (eps is not None)), loc="upper center",
                  bbox_to_anchor=(0.5, -0.22), fontsize=6, handlelength=1.5, columnspacing=0.8)
    return ax


def turnpike_count(counts: pd.DataFrame, *, hue: str | None = None, ax: Axes | None = None) -> Axes:
    """The turnpike measure against the horizon: the number of steps off the turnpike.

    Bounded independently of ``N`` when there is a turnpike (Grüne & Guglielmi).

    Parameters
    ----------
    counts : DataFrame
        ``N, count`` (plus the ``hue`` column to draw several series, e.g. ``example``); a column
        ``certified_bound`` (``st.turnpike(..., metric="l2").counts``) is drawn dotted beside its count.
    hue : str, optional
    ax : Axes, optional
        Draw into it (default: the panel of a new Figure).

    Returns
    -------
    Axes
        ``ax``, or the new panel.

    Examples
    --------
    >>> import pandas as pd
    >>> turnpike_count(pd.DataFrame({"N": [10, 20], "count": [6, 6]})).get_xlabel()
    '$N$'
    """
    counts = _check_frame(counts, "counts", ["N", "count"])
    if hue is not None and hue not in counts.columns:
        raise ProblemError(f"hue: expected a column of counts, got {hue!r} (has {list(counts.columns)})")
    with mpl.rc_context(STYLE):
        ax = _axes(ax, WIDTH / 2, 2.4)
        groups = counts.groupby(hue, sort=False) if hue else [(None, counts)]
        markers, styles = "osD^v<>", ["-", "--", ":", "-."]
        for i, (name, g) in enumerate(groups):
            g = g.sort_values("N")
            # series may coincide: shrinking hollow markers and varying dashes keep each visible
            line, = ax.plot(g["N"], g["count"], marker=markers[i % len(markers)], ms=6 - 1.2 * (i % 4), lw=1.0,
                            ls=styles[i % len(styles)], mfc="none" if i else None,
                            label=None if name is None else str(name))
            if "certified_bound" in g.columns and g["certified_bound"].notna().any():
                b = g[g["certified_bound"].notna()]
                ax.plot(b["N"], b["certified_bound"].astype(float), color=line.get_color(), lw=0.8, ls=":",
                        marker="_", label="certified bound" if name is None else f"{name}: certified bound")
                ax.set_yscale("symlog", linthresh=10)
        ax.set_xlabel("$N$")
        ax.set_ylabel(r"$\#\{k : \mathrm{distance}(k) > \varepsilon\}$")
        ax.set_ylim(bottom=0)
        if hue or "certified_bound" in counts.columns:
            ax.legend()
    return ax


def dissipation(d, sol, *, ax: Axes | None = None) -> Axes:
    """The rotated stage cost and the storage along one solution (:func:`stochtp.dissipativity`).

    Draws the rotated cost ``ℓ - ℓ^s + λ(k) - λ(k+1)`` (k = 0..N-1), the storage ``λ(k)``
    (k = 0..N) and, for a strictly dissipative problem, the augmented rotated cost with its lower
    bound ``α‖δz(k)‖²``.

    Parameters
    ----------
    d : Dissipativity
    sol : Solution
    ax : Axes, optional
        Draw into it (default: the panel of a new Figure).

    Returns
    -------
    Axes
        ``ax``, or the new panel.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.cstr()
    >>> ax = dissipation(st.dissipativity(p), st.solve(p, 30))
    >>> ax.get_lines()[0].get_label(), ax.get_xlabel()
    ('rotated cost', '$k$')
    """
    from .dissipativity import Dissipativity

    if not isinstance(d, Dissipativity):
        raise ProblemError(f"d: expected a st.Dissipativity, got {type(d).__name__}")
    rotated, storage = d.rotated(sol), d.storage(sol)
    with mpl.rc_context(STYLE):
        ax = _axes(ax, WIDTH / 2, 2.4)
        ax.plot(rotated["k"], rotated["rotated"], color="C0", marker=".", ms=3, label="rotated cost")
        ax.plot(storage["k"], storage["storage"], color="C1", label=r"storage $\lambda(k)$")
        if d.strict:
            if not np.array_equal(storage["augmented"].to_numpy(), storage["storage"].to_numpy()):
                ax.plot(rotated["k"], rotated["augmented"], color="C2", ls="--",
                        label=r"rotated cost, storage $\lambda_Y$")
            ax.plot(rotated["k"], rotated["lower"], color="grey", ls=":",
                    label=rf"$\alpha\,\|\delta z\|^2$, $\alpha = {d.alpha:.3g}$")
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_xlabel("$k$")
        ax.set_ylabel("rotated cost and storage")
        ax.legend(fontsize=6)
    return ax
