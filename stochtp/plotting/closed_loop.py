"""Closed-loop MPC figures: realisations of :func:`stochtp.mpc` against the stationary distribution."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure, SubFigure

from ..errors import ProblemError
from .conventions import WIDTH, figure_target

__all__ = ["closed_loop_trajectories"]


def closed_loop_trajectories(closed_loop, variables: Sequence[str] | None = None, *, stationary=None,
                             comparison=None, n_trajectories: int = 10,
                             fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Plot closed-loop realisations with the ensemble mean ± 2 std and the stationary mean ± 2 std.

    Given ``stationary`` or ``comparison``, also the Wasserstein-2 distance to the stationary
    distribution over ``k``: one panel per variable (and one for the distance), drawn into ``fig``
    (a :class:`~matplotlib.figure.Figure` or :class:`~matplotlib.figure.SubFigure`) or a new figure
    made without pyplot, as the several-panel figures of :mod:`stochtp.plotting`.  The bounds of
    the chance constraints on a single variable are dashed lines.

    Parameters
    ----------
    closed_loop : ClosedLoop
        The result of :func:`stochtp.mpc`.
    variables : sequence of str, optional
        The states and inputs to draw, one panel each (all of them by default).
    stationary : Stationary, optional
        The stationary pair to compare with (``closed_loop.compare(stationary)``); not needed with
        a ``comparison``.
    comparison : StationaryComparison, optional
        The result of :meth:`stochtp.ClosedLoop.compare`, whose stationary moments and distances
        are drawn; without it and without ``stationary``, only the closed loop is.
    n_trajectories : int, default 10
        The number of runs drawn as thin grey lines.
    fig : Figure or SubFigure, optional
        Where to draw; a new figure, 7 in wide, by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into; its panels are ``fig.axes``, the variables' then the distance's.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp import plotting
    >>> cl = st.mpc(st.examples.cstr(), 10, 8, runs=20, seed=0, progress=False)
    >>> fig = plotting.closed_loop_trajectories(cl)
    >>> len(fig.axes)
    3
    """
    from ..mpc.result import ClosedLoop

    if not isinstance(closed_loop, ClosedLoop):
        raise ProblemError(f"closed_loop: expected the st.ClosedLoop of st.mpc, got {type(closed_loop).__name__}")
    P = closed_loop.problem
    names = list(variables) if variables is not None else list(P.variables)
    unknown = [v for v in names if v not in P.variables]
    if unknown:
        raise ProblemError(f"variables: unknown {unknown}; expected names from {list(P.variables)}")
    if comparison is None and stationary is not None:
        comparison = closed_loop.compare(stationary)
    panels = len(names) + (comparison is not None)
    fig = figure_target(fig, WIDTH, 1.9 * panels)
    axes = fig.subplots(panels, 1, sharex=True, squeeze=False)[:, 0]
    mom = closed_loop.moments
    rows = {r.index: r for r in P.chance_rows}
    for ax, name in zip(axes, names, strict=False):  # the last axes, past the names, hold the distance
        is_state = name in P.state_names
        V = closed_loop.states if is_state else closed_loop.inputs
        j = (P.state_names if is_state else P.input_names).index(name)
        k = np.arange(V.shape[1])
        ax.plot(k, V[:n_trajectories, :, j].T, lw=0.6, alpha=0.6, color="0.5")
        mv = mom[mom["variable"] == name]
        mean, std = mv["mean"].to_numpy(), np.sqrt(mv["variance"].to_numpy())
        ax.plot(mv["k"], mean, color="C0", lw=1.5, label="closed-loop mean ± 2 std")
        ax.fill_between(mv["k"], mean - 2 * std, mean + 2 * std, color="C0", alpha=0.2)
        if comparison is not None:
            sm = comparison.moments[comparison.moments["variable"] == name].iloc[0]
            s_std = np.sqrt(sm["stationary_variance"])
            for level, style in ((sm["stationary_mean"], "-"), (sm["stationary_mean"] - 2 * s_std, ":"),
                                 (sm["stationary_mean"] + 2 * s_std, ":")):
                ax.axhline(level, color="C3", ls=style, lw=1.0)
            ax.plot([], [], color="C3", lw=1.0, label="stationary mean ± 2 std")
        for row in rows.values():
            vec = row.c if is_state else row.d
            if np.count_nonzero(vec) == 1 and vec[j] == 1:
                for _, b in row.sides:
                    ax.axhline(b, color="k", ls="--", lw=0.8)
        ax.set_ylabel(name)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center", ncol=2, fontsize="small")
    if comparison is not None:
        d = comparison.distance
        axes[-1].semilogy(d["k"], d["wasserstein2"], color="C3", label="W2 (moments) to stationary")
        axes[-1].set_ylabel("distance")
        axes[-1].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("k")
    return fig
