"""Checks made around every solve: infeasibility that the data already decide, and the
a-posteriori verification of a returned solution."""

from __future__ import annotations

import numpy as np

from .errors import InfeasibleError, SolveError
from .lifting import Lifting
from .problem import StochasticLQ

__all__ = ["check_data_feasibility", "verify"]


def _violation(row, mean, std):
    """How far ``mean ± λ·std`` lies outside the bounds (≤ 0 when it is inside)."""
    out = -np.inf
    if row.lower is not None:
        out = max(out, row.lower - (mean - row.tightening * std))
    if row.upper is not None:
        out = max(out, (mean + row.tightening * std) - row.upper)
    return out


def _scale(row) -> float:
    return max(1.0, *(abs(b) for _, b in row.sides))


def check_data_feasibility(problem: StochasticLQ, lifting: Lifting, x0_mean: np.ndarray | None = None,
                           tol: float = 1e-9) -> None:
    """Raise :class:`InfeasibleError` when the data alone violate a tightened constraint.

    * at ``k = 0`` a state constraint sees only ``X0``, which no input changes;
    * at ``k ≥ 1`` the noise born at that step enters ``c'X(k)`` with a variance that no
      causal input can cancel; if ``λ·std`` of it exceeds half the width of a two-sided
      constraint, no mean can fit.
    """
    N = lifting.N
    mean0 = lifting.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
    x0_coef = lifting.initial[:, 1:lifting.alive(0)]
    for row in problem.chance_rows:
        if not row.involves_input:
            std = float(np.sqrt(np.sum((row.c @ x0_coef) ** 2)))
            v = _violation(row, float(row.c @ mean0), std)
            if v > tol * _scale(row):
                raise InfeasibleError(
                    f"chance constraint {row.index} ({row.label}) is violated at k = 0 by the initial "
                    f"distribution alone: mean {row.c @ mean0:.6g}, std {std:.6g}, λ = {row.tightening:.6g}",
                    status="infeasible_initial", horizon=N)
            if row.two_sided:
                for k in range(1, N + 1):
                    fresh = (lifting.birth == k)
                    std_k = float(np.sqrt(np.sum((row.c @ lifting.initial[:, fresh]) ** 2)))
                    if 2 * row.tightening * std_k > (row.upper - row.lower) * (1 + tol):
                        raise InfeasibleError(
                            f"chance constraint {row.index} ({row.label}) cannot hold at k = {k}: the noise "
                            f"entering at that step alone has std {std_k:.6g}, and λ·std exceeds half the "
                            f"width {(row.upper - row.lower) / 2:.6g}", status="infeasible_noise", horizon=N)


def verify(problem: StochasticLQ, lifting: Lifting, X: np.ndarray, U: np.ndarray, *,
           x0_mean: np.ndarray | None = None, rtol: float = 1e-6, status: str = "", iterations=None) -> dict:
    """Check a solution a posteriori; raise :class:`SolveError` when it fails.

    Checks the lifted dynamics residual, the initial coefficients, causality (zero
    coefficients on germs not yet realised) and the tightened chance constraints, each
    to ``rtol`` relative to the problem's scale.  Returns the residuals.
    """
    P, N = problem, lifting.N
    scale = 1.0 + float(np.abs(X).max())
    W = np.zeros((N, P.nw, lifting.L))
    W[:, :, 0] = lifting.noise_mean
    noise = lifting.time >= 0
    W[lifting.time[noise], :, np.flatnonzero(noise)] = lifting.noise_coef[:, noise].T
    dyn = X[1:] - np.einsum("ij,kjb->kib", P.A, X[:-1]) - np.einsum("ij,kjb->kib", P.B, U) \
        - np.einsum("ij,kjb->kib", P.E, W)
    dyn_res = float(np.abs(dyn).max()) if dyn.size else 0.0
    init = X[0].copy()
    expected0 = lifting.initial[:, :lifting.alive(0)].copy()
    if x0_mean is not None:
        expected0[:, 0] = x0_mean
    init_res = float(np.abs(init[:, :expected0.shape[1]] - expected0).max())
    kx = np.arange(N + 1)[:, None]
    future_x = lifting.birth[None, :] > kx
    future_u = lifting.birth[None, :] > kx[:-1]
    caus = max(float(np.abs(X[future_x.nonzero()[0], :, future_x.nonzero()[1]]).max(initial=0.0)),
               float(np.abs(U[future_u.nonzero()[0], :, future_u.nonzero()[1]]).max(initial=0.0)))
    chance_res = 0.0
    for row in P.chance_rows:
        for k in row.steps(N):
            xk = X[k]
            y = row.c @ xk + (row.d @ U[k] if row.involves_input else 0.0)
            mean, std = float(y[0]), float(np.sqrt(np.sum(y[1:] ** 2)))
            chance_res = max(chance_res, _violation(row, mean, std) / _scale(row))
    report = {"dynamics_residual": dyn_res / scale, "initial_residual": init_res / scale,
              "causality_residual": caus, "chance_violation": max(chance_res, 0.0)}
    failed = [k for k, v in report.items() if not v <= rtol * (1 if k != "chance_violation" else 10)]
    if failed:
        raise SolveError(f"the solver reported {status!r} but the solution fails the a-posteriori check "
                         f"({', '.join(f'{k} = {report[k]:.3g}' for k in failed)}; tolerance {rtol:g})",
                         status="check_failed", iterations=iterations, horizon=N)
    return report
