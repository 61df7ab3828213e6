"""An independent reference: the causal PCE problem written out in cvxpy from its definition.

Nothing of stochtp's transcription is used, only the basis (which germ is born when, and the
coefficients it fixes).  Coefficient arrays ``X[k]`` (n × L) and ``U[k]`` (m × L) are cvxpy
variables; causality is imposed as explicit zeros; the dynamics are
``X[k+1] = A X[k] + B U[k] + E W(k)`` on every basis function; the cost of an orthonormal
basis is the mean's stage cost plus the fluctuations' quadratic forms; each tightened chance
constraint is ``mean ± λ‖fluctuation coefficients‖ ≤ bound``.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np

from stochtp.lifting import lift


def reference(problem, N: int, x0_mean=None):
    """``(status, cost)`` of the causal PCE SOCP by cvxpy + Clarabel (cost ``None`` unless optimal)."""
    P = problem
    lf = lift(P, N)
    n, m, L = P.n, P.m, lf.L
    X = [cp.Variable((n, L)) for _ in range(N + 1)]
    U = [cp.Variable((m, L)) for _ in range(N)]
    init = lf.initial.copy()
    if x0_mean is not None:
        init[:, 0] = x0_mean
    cons = []
    for k in range(N + 1):
        unborn = np.flatnonzero(lf.birth > k)
        born_now = np.flatnonzero(lf.birth == k)
        if unborn.size:
            cons.append(X[k][:, unborn] == 0)
        if k == 0:
            cons.append(X[0][:, born_now] == init[:, born_now])
        if k < N:
            later = np.flatnonzero(lf.birth > k)
            if later.size:
                cons.append(U[k][:, later] == 0)
            # W(k)'s coefficients: the mean on basis 0 and its germs on their own columns
            W = np.zeros((P.nw, L))
            W[:, 0] = lf.noise_mean[k]
            cols = np.flatnonzero(lf.time == k)
            W[:, cols] = lf.noise_coef[:, cols]
            cons.append(X[k + 1] == P.A @ X[k] + P.B @ U[k] + P.E @ W)
    Qt, Rt, St = P.fluctuation_weights
    cost = 0
    for k in range(N):
        x0c, u0c = X[k][:, 0], U[k][:, 0]
        cost += cp.quad_form(cp.hstack([x0c, u0c]), np.block([[P.Q, P.S], [P.S.T, P.R]]), assume_PSD=True)
        cost += P.q @ x0c + P.r @ u0c
        if L > 1:
            Z = cp.vstack([X[k][:, 1:], U[k][:, 1:]])
            Wt = np.block([[Qt, St], [St.T, Rt]])
            Wt = 0.5 * (Wt + Wt.T)
            ev, V = np.linalg.eigh(Wt)
            root = V * np.sqrt(np.clip(ev, 0, None))
            cost += cp.sum_squares(root.T @ Z)
    cost += cp.quad_form(X[N][:, 0], P.Qf, assume_PSD=True) + P.qf @ X[N][:, 0]
    if L > 1:
        ev, V = np.linalg.eigh(0.5 * (P.Qf + P.Qf.T))
        cost += cp.sum_squares((V * np.sqrt(np.clip(ev, 0, None))).T @ X[N][:, 1:])
    for row in P.chance_rows:
        for k in row.steps(N):
            y = row.c @ X[k] + (row.d @ U[k] if row.involves_input else 0)
            spread = row.tightening * cp.norm(y[1:]) if L > 1 else 0
            if row.upper is not None:
                cons.append(y[0] + spread <= row.upper)
            if row.lower is not None:
                cons.append(y[0] - spread >= row.lower)
    prob = cp.Problem(cp.Minimize(cost), cons)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-9, tol_gap_rel=1e-9, tol_feas=1e-9)
    if prob.status.endswith("_inaccurate"):  # Clarabel's own default tolerances
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "Solution may be inaccurate": the status says it
            prob.solve(solver=cp.CLARABEL)
    for tol in (1e-8, 1e-7):  # near the apex of a cone Clarabel can stall short of the tighter tolerances
        if not prob.status.endswith("_inaccurate"):
            break
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    return prob.status, (float(prob.value) if prob.status == "optimal" else None)
