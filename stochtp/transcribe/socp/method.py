"""``method="ipm"``: one problem and horizon through :func:`~.ipm.solve_socp`, returned as coefficient
arrays, an infeasible one with the conic path's verified certificate."""

from __future__ import annotations

import time

import numpy as np

from ..._threads import one_blas_thread
from ...checks import basis_size
from ...lifting import Lifting, lift
from ...problem import StochasticLQ
from ...settings import resolve_settings
from ..base import RawSolution
from .data import SOCPData
from .ipm import IPMResult, IPMSettings, solve_socp

__all__ = ["solve_ipm", "farkas_vector", "causal_coefficients", "ipm_bytes", "IPM_ARRAYS"]

#: The arrays of the states' size (``n·Σ_k L_k`` numbers) that ``method="ipm"`` holds at its peak: the
#: iterate and its costates, the right-hand sides, directions and refinements of its Newton solves, and the
#: dense coefficient arrays of its answer (measured with ``tracemalloc``: 22 at n = 10, N = 100).
IPM_ARRAYS = 24


def causal_coefficients(problem: StochasticLQ, N: int) -> float:
    """``Σ_k L_k``, ``L_k`` the basis functions born by step ``k``: the coefficients of one state."""
    L0 = basis_size(problem, 0)
    grow = basis_size(problem, 1) - L0 if problem.iid else (basis_size(problem, N) - L0) / max(N, 1)
    return N * L0 + grow * N * N / 2.0


def ipm_bytes(problem: StochasticLQ, N: int) -> float:
    """The predicted peak memory of ``method="ipm"`` in bytes: :data:`IPM_ARRAYS` arrays of ``n·Σ_k L_k``
    doubles."""
    return float(8 * IPM_ARRAYS * problem.n * causal_coefficients(problem, N))


def solve_ipm(problem: StochasticLQ, N: int, lifting: Lifting | None = None, *, x0_mean=None,
              settings=None, warm=None) -> RawSolution:
    """Solve the causal PCE SOCP of ``problem`` over ``N`` steps by the structured conic IPM.

    The status is the iteration's (``"Solved"``, ``"PrimalInfeasible"``, ``"MaxIterations"``,
    ``"NumericalError"``, ``"InsufficientProgress"``, ``"TimeLimit"``, or ``"TooLarge"`` where its arrays
    would take more than ``settings.ipm.max_bytes``); a ``"PrimalInfeasible"`` answer
    carries the certificate of :meth:`~stochtp.transcribe.conic.ConicTranscription.certificate`, or
    ``None`` when its Farkas vector does not pass that check.
    """
    from ..riccati import cost_magnitude  # (the closed form's cost, O(N·n³))

    t0 = time.perf_counter()
    options = resolve_settings(settings).ipm
    if ipm_bytes(problem, N) > options.max_bytes:
        return RawSolution(X=None, U=None, status="TooLarge", iterations=0, solve_s=0.0, build_s=0.0)
    lifting = lifting if lifting is not None else lift(problem, N)
    d = SOCPData(problem, N, lifting, x0_mean=x0_mean, cost_scale=cost_magnitude(problem, N, lifting, x0_mean))
    build_s = time.perf_counter() - t0
    limit = options.max_seconds
    ipm_settings = IPMSettings(max_iter=options.max_iter, tol_feas=options.tol_feas, tol_gap=options.tol_gap,
                               max_seconds=limit if np.isfinite(limit) else None, window_tol=options.window_tol)
    # BLAS on one thread: the Schur complement's factorisation and the Riccati passes' small products,
    # which a second thread slows (and a loaded machine far more)
    with one_blas_thread():
        res = solve_socp(d, ipm_settings)
    if res.status == "PrimalInfeasible":
        from ..conic import ConicTranscription

        conic = ConicTranscription(problem, N, lifting=d.lifting)
        p = d.initial[:, 0]
        b = conic.b0 + conic.bp @ p
        cert = conic.certificate(farkas_vector(d, conic, res), b)
        return RawSolution(X=None, U=None, status=res.status if cert is not None else "NumericalError",
                           iterations=res.iterations, solve_s=res.seconds, build_s=build_s, certificate=cert)
    X, U = coefficient_arrays(d, res)
    return RawSolution(X=X, U=U, status=res.status, iterations=res.iterations, solve_s=res.seconds,
                       build_s=build_s, objective=res.objective * d.cost_scale)


def coefficient_arrays(d: SOCPData, res: IPMResult) -> tuple[np.ndarray, np.ndarray]:
    """The dense coefficient arrays ``X (N+1, n, L)``, ``U (N, m, L)`` of an answer."""
    N, L = d.N, d.lifting.L
    x = d.simulate(res.u, 1.0)
    X = np.zeros((N + 1, d.n, L))
    U = np.zeros((N, d.m, L))
    for k, Xk in enumerate(d.X_views(x)):
        X[k, :, :d.Lk[k]] = Xk
    for k, Uk in enumerate(d.inputs(x, res.u)):
        U[k, :, :d.Lk[k]] = Uk
    return X, U


def farkas_vector(d: SOCPData, conic, res: IPMResult) -> np.ndarray:
    """The IPM's Farkas vector in the row order of ``conic`` (a
    :class:`~stochtp.transcribe.conic.ConicTranscription` of the same problem): its sides' and cones'
    multipliers as they are, the dynamics' multipliers the costates that make ``A'y`` vanish on the
    states, ``y(k) = A'y(k + 1) − Σ_g c_g F_g(k + 1)`` (``F`` the weights ``A_in'y`` puts on each
    output)."""
    P = d.problem
    N, n = d.N, d.n
    y = np.zeros(conic.A.shape[0])
    # sides: conic orders them (group, upper before lower), here (group, the row's order)
    where = {(g, s): i for i, (g, s, _) in enumerate(conic.sides)}
    z_side = res.z_side
    for j in range(d.S):
        y[conic.side_rows[where[(int(d.side_group[j]), float(d.side_sign[j]))]]] = z_side[j]
    # cones: conic orders them by group, here by (step, group)
    spread = [g for g in range(d.G) if d.g_has_cone[g]]
    for i, g in enumerate(spread):
        c = d.cone_of_group[g]
        start = conic.cone_start[i]
        y[start] = res.z_head[c]
        s0 = d.cone_start[c]
        y[start + 1:start + 1 + d.cone_len[c]] = res.z_body[s0:s0 + d.cone_len[c]]
    # A_in'y on the states x_b(k), in the problem's own variables (x, u): the outputs' weights of the sides
    # (σ z_side on the mean) and of the cones (−λ z_body)
    mean_w = np.bincount(d.side_group, weights=d.side_sign * z_side, minlength=d.G)
    body_w = -np.repeat(d.cone_lam, d.cone_len) * res.z_body if d.C else np.zeros(0)
    qx, _ = d.output_terms(mean_w, body_w, problem_inputs=True)
    L = d.lifting.L
    F = np.zeros((N + 1, n, L))
    for k, QX in enumerate(d.X_views(qx)):
        F[k, :, :d.Lk[k]] = QX
    # costates of every pair (b, k), k = s_b..N−1: y(N−1) = −F(N), y(k) = A'y(k+1) − F(k+1)
    A = np.asarray(P.A, dtype=float)
    lam = np.zeros((n, L))
    costate = np.zeros((N, n, L))
    for k in range(N - 1, -1, -1):
        lam = A.T @ lam - F[k + 1] if k < N - 1 else -F[N]
        costate[k] = lam
    rows = (conic.pair_start[conic.pb] + conic.pt)  # pair index of each (b, t)
    ks = conic.pk
    vals = costate[ks, :, conic.pb]  # (pairs, n)
    neq = conic.Aeq.shape[0]
    eq = np.zeros((conic.npairs, n))
    eq[rows] = vals
    y[:neq] = eq.ravel()
    return y
