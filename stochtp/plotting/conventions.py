"""The conventions every figure shares: the paper's style and width, the symbols of variables, the
check of the tidy frames, and the target of a drawing (``ax=`` → its Axes, ``fig=`` → its Figure)."""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import matplotlib as mpl
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure, FigureBase
from matplotlib.lines import Line2D

from ..errors import ProblemError

__all__ = ["STYLE", "WIDTH", "symbol", "inner_symbol", "check_frame", "pick_variables", "figure_target", "axes_target",
           "horizon_colours", "horizon_legend", "horizons_of"]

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
    """Return the math-text symbol of a variable name: ``"x"`` → ``$x$``, ``"xA"`` → ``$x_{A}$``.

    Parameters
    ----------
    name : str
        A variable name: a letter, then optionally a subscript of letters and digits (after an
        optional ``_``).

    Returns
    -------
    str
        The symbol, or ``name`` itself when it is not of that form.

    Examples
    --------
    >>> symbol("xA"), symbol("u"), symbol("x_1")
    ('$x_{A}$', '$u$', '$x_{1}$')
    """
    m = re.fullmatch(r"([A-Za-z])_?([A-Za-z0-9]+)?", str(name))
    if m is None:
        return str(name)
    head, sub = m.groups()
    return f"${head}$" if not sub else f"${head}_{{{sub}}}$"


def inner_symbol(name: str) -> str:
    """The symbol without its dollar signs (to build ``E[x]`` and friends)."""
    s = symbol(name)
    return s[1:-1] if s.startswith("$") else rf"\mathrm{{{s}}}"


def check_frame(frame, argname: str, columns: Iterable[str]) -> pd.DataFrame:
    if not isinstance(frame, pd.DataFrame):
        raise ProblemError(f"{argname}: expected a pandas DataFrame, got {type(frame).__name__}")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ProblemError(f"{argname}: expected columns {list(columns)}, missing {missing} "
                           f"(has {list(frame.columns)})")
    if frame.empty:
        raise ProblemError(f"{argname}: the frame is empty")
    return frame


def pick_variables(frame: pd.DataFrame, variables, argname: str = "variables") -> list[str]:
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


def figure_target(fig, width: float, height: float) -> FigureBase:
    """The target of a function of several panels: ``fig``, or a new figure of this size."""
    if fig is None:
        return Figure(figsize=(width, height), layout="constrained")
    if not isinstance(fig, FigureBase):
        raise ProblemError(f"fig: expected a matplotlib Figure, a SubFigure or None, got {type(fig).__name__}")
    return fig


def axes_target(ax, width: float, height: float) -> Axes:
    """The target of a function of one panel: ``ax``, or the panel of a new figure of this size."""
    if ax is None:
        return Figure(figsize=(width, height), layout="constrained").add_subplot()
    if not isinstance(ax, Axes):
        raise ProblemError(f"ax: expected a matplotlib Axes or None, got {type(ax).__name__}")
    return ax


def horizon_colours(horizons: Sequence[int]) -> dict[int, tuple]:
    hs = sorted(int(h) for h in horizons)
    cmap = mpl.colormaps["viridis"]
    if len(hs) == 1:
        return {hs[0]: cmap(0.35)}
    return {h: cmap(0.9 * i / (len(hs) - 1)) for i, h in enumerate(hs)}


def horizon_legend(fig: FigureBase, colours: dict[int, tuple], extra: list | None = None, title: str = "horizon"):
    handles = [Line2D([], [], color=c, lw=1.5, label=f"N = {h}") for h, c in colours.items()]
    handles += extra or []
    fig.legend(handles=handles, loc="outside upper center", ncol=min(len(handles), 9), title=None,
               handlelength=1.5, columnspacing=1.0)


def horizons_of(frame: pd.DataFrame) -> tuple[pd.DataFrame, list[int]]:
    """Frames of one solution have no ``N`` column: treat them as one horizon ``max k``."""
    if "N" not in frame.columns:
        frame = frame.assign(N=int(frame["k"].max()))
    return frame, sorted(int(h) for h in pd.unique(frame["N"]))

