"""The turnpike measures: the distance to the stationary pair over ``k``, and the steps off the
turnpike against the horizon."""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.axes import Axes

from ..errors import ProblemError
from .conventions import STYLE, WIDTH, axes_target, check_frame, horizon_colours

__all__ = ["turnpike_distance", "turnpike_count"]


# -- turnpike measures ---------------------------------------------------------------------------------
def turnpike_distance(distance: pd.DataFrame, *, eps: float | None = None, ylabel: str | None = None,
                      ax: Axes | None = None) -> Axes:
    """Plot the distance of each horizon's solution to the stationary pair over ``k``, on a log scale.

    Parameters
    ----------
    distance : DataFrame
        ``N, k, distance`` (``st.turnpike``).
    eps : float, optional
        The turnpike threshold, drawn as a horizontal line.
    ylabel : str, optional
        The label of the y axis (default: ``"distance to the stationary pair"``).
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
    distance = check_frame(distance, "distance", ["N", "k", "distance"])
    if eps is not None and not (np.isscalar(eps) and np.isfinite(eps) and eps > 0):
        raise ProblemError(f"eps: expected a positive threshold, got {eps!r}")
    horizons = sorted(int(h) for h in pd.unique(distance["N"]))
    colours = horizon_colours(horizons)
    with mpl.rc_context(STYLE):
        ax = axes_target(ax, WIDTH / 2, 2.4)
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
    """Plot the turnpike measure against the horizon: the number of steps off the turnpike.

    Bounded independently of ``N`` when there is a turnpike (Grüne & Guglielmi).

    Parameters
    ----------
    counts : DataFrame
        ``N, count`` (plus the ``hue`` column to draw several series, e.g. ``example``); a column
        ``certified_bound`` (``st.turnpike(..., metric="l2").counts``) is drawn dotted beside its count.
    hue : str, optional
        A column of ``counts`` whose values are drawn as separate series (one series by default).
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
    counts = check_frame(counts, "counts", ["N", "count"])
    if hue is not None and hue not in counts.columns:
        raise ProblemError(f"hue: expected a column of counts, got {hue!r} (has {list(counts.columns)})")
    with mpl.rc_context(STYLE):
        ax = axes_target(ax, WIDTH / 2, 2.4)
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

