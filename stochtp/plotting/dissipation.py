"""The dissipativity certificate along one solution: the rotated stage cost and the storage."""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes

from ..errors import ProblemError
from .conventions import STYLE, WIDTH, axes_target

__all__ = ["dissipation"]


def dissipation(d, sol, *, ax: Axes | None = None) -> Axes:
    """Plot the rotated stage cost and the storage along one solution (:func:`stochtp.dissipativity`).

    Draws the rotated cost ``ℓ - ℓ^s + λ(k) - λ(k+1)`` (k = 0..N-1), the storage ``λ(k)``
    (k = 0..N) and, for a strictly dissipative problem, the augmented rotated cost with its lower
    bound ``α‖δz(k)‖²``.

    Parameters
    ----------
    d : Dissipativity
        The result of :func:`stochtp.dissipativity` for the problem of ``sol``.
    sol : Solution
        A solution of that problem, whose trajectory is drawn.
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
    from ..dissipativity import Dissipativity

    if not isinstance(d, Dissipativity):
        raise ProblemError(f"d: expected a st.Dissipativity, got {type(d).__name__}")
    rotated, storage = d.rotated(sol), d.storage(sol)
    with mpl.rc_context(STYLE):
        ax = axes_target(ax, WIDTH / 2, 2.4)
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
