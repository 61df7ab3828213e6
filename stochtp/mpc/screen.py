"""The explicit screen of a closed-loop step: the optimiser of the OCP without its chance constraints,
affine in the measured state, and the check that it meets every tightened chance constraint."""

from __future__ import annotations

import numpy as np

from ..problem import StochasticLQ
from ..settings import DEFAULT_SETTINGS


class _ExplicitMap:
    """The optimiser of the PCE OCP without its chance constraints, affine in the parameter, and the
    tightened chance constraints along it (the transcription's
    :meth:`~stochtp.transcribe.causal.CausalQP.explicit_screen`), so that a check costs a few small
    mat-vecs.

    The screen may be of the transcription of the scaled problem (:mod:`stochtp.scaling`): the
    measured state is then divided by ``x_scale`` and the input multiplied by ``u_scale``
    (powers of two, so exactly).  ``problem`` is the problem of that transcription.  ``margin``
    (``Settings.mpc.screen_margin``) makes the screen
    conservative: a state whose optimiser comes within ``margin·max(1, |bound|)`` of a tightened
    bound goes to the OCP.
    """

    def __init__(self, screen, problem: StochasticLQ, x_scale: np.ndarray | None = None,
                 u_scale: np.ndarray | None = None, margin: float = DEFAULT_SETTINGS.mpc.screen_margin):
        n, m = problem.n, problem.m
        self.x_scale = np.ones(n) if x_scale is None else np.asarray(x_scale, dtype=float)
        self.u_scale = np.ones(m) if u_scale is None else np.asarray(u_scale, dtype=float)
        self.s = screen
        self.grouped = screen.tightening.size > 0
        if self.grouped:
            # screen conservatively: a state within this margin of a bound goes to the OCP
            scale = np.maximum(1.0, np.maximum(np.abs(np.nan_to_num(screen.lower, posinf=0, neginf=0)),
                                               np.abs(np.nan_to_num(screen.upper, posinf=0, neginf=0))))
            self.margin = margin * scale
        # state constraints at k = 0 act on the measured state itself
        self.rows0 = [row for row in problem.chance_rows if not row.involves_input]

    def first_inputs(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First inputs ``(R, m)`` for measured states ``P`` ``(R, n)``, and the mask of the
        states whose unconstrained optimiser satisfies every tightened chance constraint
        (where the mask is False the input is not the optimum and must not be used)."""
        s = self.s
        P = P / self.x_scale[None, :]
        ok = np.ones(P.shape[0], dtype=bool)
        for row in self.rows0:
            y = _rows_times(P, row.c[None, :])[:, 0]
            if row.lower is not None:
                ok &= y >= row.lower
            if row.upper is not None:
                ok &= y <= row.upper
        if self.grouped:
            mean = s.mean0[None, :] + _rows_times(P, s.mean_p)
            var = s.var0[None, :] + _rows_times(P, s.var_p)
            for j in range(P.shape[1]):
                var += P[:, j, None] * _rows_times(P, s.var_pp[:, j, :])
            spread = s.tightening[None, :] * np.sqrt(np.clip(var, 0.0, None))
            ok &= np.all((mean - spread >= (s.lower + self.margin)[None, :])
                         & (mean + spread <= (s.upper - self.margin)[None, :]), axis=1)
        u = s.u0[None, :] + _rows_times(P, s.u_p)
        return u * self.u_scale[None, :], ok


def _rows_times(P: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``P @ M.T`` accumulated over the inner index in a fixed order, so that each row is
    bitwise the same whatever the number of rows (BLAS kernels round differently by size),
    which keeps the closed loop independent of how runs are batched."""
    out = np.zeros((P.shape[0], M.shape[0]))
    for j in range(P.shape[1]):
        out += P[:, j, None] * M[None, :, j]
    return out
