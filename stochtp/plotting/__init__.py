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
  :func:`pdf_ridges`, :func:`fixed_noise`, :func:`closed_loop_trajectories`): keyword ``fig=None`` (a
  :class:`~matplotlib.figure.Figure` or a :class:`~matplotlib.figure.SubFigure`, to place the
  panels in part of a larger figure) and that figure is returned, even when the data make it a
  single panel. The figure, not an array of Axes, because these functions draw figure-level
  artists too (the shared legend above the panels, the constrained layout), and the figure is
  what one saves or shows: a notebook cell ending in such a call displays it. The panels are
  ``fig.axes``, row by row.

The modules, one per kind of figure: :mod:`.trajectories` (over ``k``: horizons, samples, coefficients,
moments, a fixed noise), :mod:`.density` (histograms and PDFs), :mod:`.turnpike` (distances and counts),
:mod:`.dissipation` (the rotated cost and the storage), :mod:`.closed_loop` (MPC's realisations against the
stationary distribution); :mod:`.conventions` holds what they share.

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

from .closed_loop import closed_loop_trajectories
from .conventions import STYLE as STYLE  # the style and width of the paper's figures (stochtp.paper)
from .conventions import WIDTH as WIDTH
from .conventions import symbol
from .density import pdf_histogram, pdf_ridges
from .dissipation import dissipation
from .trajectories import (
    aggregate_noise,
    coefficient_trajectories,
    fixed_noise,
    horizon_trajectories,
    moment_trajectories,
    sample_trajectories,
)
from .turnpike import turnpike_count, turnpike_distance

__all__ = [
    "symbol", "aggregate_noise",
    "horizon_trajectories", "sample_trajectories", "coefficient_trajectories", "moment_trajectories",
    "pdf_histogram", "pdf_ridges", "fixed_noise", "turnpike_distance", "turnpike_count", "dissipation",
    "closed_loop_trajectories",
]
