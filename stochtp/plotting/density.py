"""Densities: a histogram of samples with a PDF over it (Fig. 4), and ridges of PDFs over ``k``."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.lines import Line2D

from ..errors import ProblemError
from .conventions import STYLE, WIDTH, axes_target, check_frame, figure_target, pick_variables, symbol

__all__ = ["pdf_histogram", "pdf_ridges"]


# -- Fig. 4 ---------------------------------------------------------------------------------------------
def pdf_histogram(samples: pd.DataFrame, pdf: pd.DataFrame, variable: str, *, k: int | None = None,
                  bins: int = 60, pdf_label: str = "stationary PDF", title: str | None = None,
                  ax: Axes | None = None) -> Axes:
    """Plot a density against the histogram of samples (Fig. 4).

    Parameters
    ----------
    samples : DataFrame
        ``[k,] variable, value`` (e.g. ``Solution.sample(10_000)``).
    pdf : DataFrame
        ``[variable,] x, density`` (e.g. from ``Stationary.pdf``).
    variable : str
        The variable drawn (a name of ``samples``' ``variable`` column).
    k : int, optional
        Restrict the samples to this step (required when they hold several).
    bins : int, default 60
        The number of bins of the histogram.
    pdf_label : str, default "stationary PDF"
        The legend's label of the density.
    title : str, optional
        The panel's title (none by default).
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
    samples = check_frame(samples, "samples", ["variable", "value"])
    pdf = check_frame(pdf, "pdf", ["x", "density"])
    (variable,) = pick_variables(samples, [variable], "variable")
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
        ax = axes_target(ax, WIDTH / 2, 2.3)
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
    """Plot exact PDFs against histograms over time, as a ridge plot (Figs. 5, 8, 12).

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
    bins : int, default 50
        The number of bins of each histogram (the same edges at every step of a variable).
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
    samples = check_frame(samples, "samples", ["k", "variable", "value"])
    pdfs = check_frame(pdfs, "pdfs", ["k", "variable", "x", "density"])
    variables = pick_variables(pdfs, variables)
    pick_variables(samples, variables)
    all_steps = sorted(int(k) for k in pd.unique(pdfs["k"]))
    if steps is None:
        steps = all_steps
    steps = list(steps)
    bad = [k for k in steps if k not in all_steps or k not in set(samples["k"])]
    if bad or not steps:
        raise ProblemError(f"steps: no samples or density at step(s) {bad or steps}; available {all_steps}")
    if stationary is not None:
        stationary = check_frame(stationary, "stationary", ["variable", "x", "density"])
    with mpl.rc_context(STYLE):
        fig = figure_target(fig, WIDTH if len(variables) > 1 else WIDTH / 2, 3.2)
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

