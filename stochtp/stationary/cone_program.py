"""The stationary problem in its convex system-level form: a second-order cone program over
policies with ``T`` free impulse-response lags followed by a fixed gain, solved by Clarabel, and the
classification of its outcome (a certificate of infeasibility is sought for the relaxation)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import InfeasibleError, SolveError, UnboundedError
from ..lq import solve_clarabel
from ..problem import StochasticLQ


def _noise_factor(P: StochasticLQ) -> np.ndarray:
    """``E L_w`` with ``L_w L_w' = Cov(W)`` on the directions of nonzero variance, shape (n, r)."""
    W = P.noise(0).covariance
    ev, V = np.linalg.eigh(0.5 * (W + W.T))
    top = float(ev.max()) if ev.size else 0.0
    keep = ev > 1e-14 * top if top > 0 else np.zeros(ev.shape, dtype=bool)
    return P.E @ (V[:, keep] * np.sqrt(ev[keep]))


def _lags(Acl: np.ndarray, limits: tuple[int, int], rel: float = 1e-10) -> int:
    """Free lags of the cone program: the tail of ``A - B K_T`` decays to ``rel`` (in variance),
    within ``limits = (min, max)`` (``Settings.stationary.lags``)."""
    lo, hi = limits
    rho = float(max(abs(np.linalg.eigvals(Acl))))
    if rho < 1e-3:
        return lo
    return int(min(max(int(np.ceil(np.log(rel) / (2.0 * np.log(rho)))), lo), hi))


def _psd_factor(G: np.ndarray) -> np.ndarray:
    """``F`` with ``F'F = G`` for a symmetric positive semidefinite ``G`` (rows of zero dropped)."""
    ev, V = np.linalg.eigh(0.5 * (G + G.T))
    top = float(ev.max()) if ev.size else 0.0
    keep = ev > 1e-15 * top if top > 0 else np.zeros(ev.shape, dtype=bool)
    return (V[:, keep] * np.sqrt(ev[keep])).T


@dataclass
class _Conic:
    """The answer of the cone program over ``lags`` free lags."""

    lags: int
    status: str
    iterations: int
    cost: float
    mean: np.ndarray  #: (x̄, ū)
    covariance: np.ndarray  #: Cov(X, U) of its policy (the tail included)
    std: np.ndarray  #: per chance row
    multipliers: dict  #: (row, side) -> μ ≥ 0 of ``mean ± λ·std`` within the bound
    margins: dict  #: (row, side) -> margin of that side under the policy
    certificate: np.ndarray  #: Clarabel's dual (a Farkas certificate when infeasible)
    side_rows: list  #: (row, side) per nonnegative-cone row, in order
    n_eq: int  #: number of equality rows before them


def _solve_conic(P: StochasticLQ, T: int, KT: np.ndarray, EL: np.ndarray, settings, *,
                 relaxed: bool = False) -> _Conic:
    """The stationary problem over policies with ``T`` free impulse-response lags followed by the
    gain ``KT``, as a second-order cone program for Clarabel: a restriction of the stationary
    problem.  With ``relaxed`` the lags from ``T`` on are left out of the output variances
    instead, a relaxation (used to prove infeasibility).

    Variables: ``(x̄, ū)``, ``Ψ(i) = [Φx(i); Φu(i)] L_w`` for ``i < T`` (column-major), ``Φx(T) L_w``
    and one std bound ``σ_j`` per chance row.  Cones: the steady state and the impulse-response
    recursion (zero cone), ``b_u - g'z̄ - λσ_j ≥ 0`` / ``g'z̄ - b_l - λσ_j ≥ 0`` (nonnegative), and
    ``(σ_j, [g'Ψ(i)]_i, F_j Φx(T) L_w) ∈ SOC`` with ``F_j'F_j`` the tail's variance form.
    """
    n, m, r = P.n, P.m, EL.shape[1]
    nz = n + m
    rows = P.chance_rows
    blk = nz * r
    o_tail = nz + T * blk
    o_sig = o_tail + n * r
    nv = o_sig + len(rows)
    Qt, Rt, St = P.fluctuation_weights
    W = np.block([[Qt, St], [St.T, Rt]])
    AclT = P.A - P.B @ KT
    Lx = np.vstack([np.eye(n), -KT])
    Gtail = sla.solve_discrete_lyapunov(AclT.T, Lx.T @ W @ Lx)

    blocks = [sp.csc_matrix(2.0 * np.block([[P.Q, P.S], [P.S.T, P.R]]))]
    if r:
        blocks += [sp.kron(sp.identity(T * r), sp.csc_matrix(2.0 * W)),
                   sp.kron(sp.identity(r), sp.csc_matrix(Gtail + Gtail.T))]
    blocks.append(sp.csc_matrix((len(rows), len(rows))))
    Pm = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
    q = np.zeros(nv)
    q[:n], q[n:nz] = P.q, P.r

    ri, ci, vi, bb = [], [], [], []

    def put(rr, cc, vv):
        rr, cc = np.broadcast_arrays(rr, cc)
        ri.append(np.ravel(rr))
        ci.append(np.ravel(cc))
        vi.append(np.ravel(np.broadcast_to(vv, rr.shape)))

    # steady state (I - A) x̄ - B ū = E w̄
    Gss = np.hstack([np.eye(n) - P.A, -P.B])
    rr, cc = np.indices(Gss.shape)
    put(rr, cc, Gss)
    bb.append(P.E @ P.noise(0).mean)
    row0 = n
    if r:
        # Φx(0) L_w = E L_w
        k, a = np.divmod(np.arange(n * r), n)
        put(row0 + np.arange(n * r), nz + k * nz + a, 1.0)
        bb.append(EL.ravel(order="F"))
        row0 += n * r
        # Φx(i+1) - A Φx(i) - B Φu(i) = 0 for i = 0..T-1 (Φx(T) is the tail's variable)
        D = sp.coo_matrix(sp.kron(sp.identity(r), sp.csc_matrix(-np.hstack([P.A, P.B]))))
        Sx = sp.coo_matrix(sp.kron(sp.identity(r), sp.csc_matrix(np.eye(n, nz))))
        i = np.arange(T)[:, None]
        put(row0 + i * n * r + D.row, nz + i * blk + D.col, np.broadcast_to(D.data, (T, D.nnz)))
        i = np.arange(T - 1)[:, None]
        put(row0 + i * n * r + Sx.row, nz + (i + 1) * blk + Sx.col, np.broadcast_to(Sx.data, (T - 1, Sx.nnz)))
        put(row0 + (T - 1) * n * r + np.arange(n * r), o_tail + np.arange(n * r), 1.0)
        bb.append(np.zeros(T * n * r))
        row0 += T * n * r
    n_eq = row0
    cones = [("zero", n_eq)]

    side_rows = []
    for j, row in enumerate(rows):
        g = np.concatenate([row.c, row.d])
        for side, bound in row.sides:
            sign = 1.0 if side == "upper" else -1.0
            put(row0, np.arange(nz), sign * g)
            put(row0, o_sig + j, row.tightening)
            bb.append([sign * bound])
            side_rows.append((j, side))
            row0 += 1
    cones.append(("nonnegative", len(side_rows)))

    for j, row in enumerate(rows):
        g = np.concatenate([row.c, row.d])
        start = row0
        put(row0, o_sig + j, -1.0)
        row0 += 1
        if r:
            idx = np.arange(T * r)[:, None]  # (lag, column) pairs: Ψ(i)[:, k] sits at nz + (i r + k) nz
            put(row0 + idx, nz + idx * nz + np.arange(nz), -g)
            row0 += T * r
            F = _psd_factor(sla.solve_discrete_lyapunov(AclT.T, np.outer(*(2 * [row.c - KT.T @ row.d]))))
            if relaxed:
                F = F[:0]
            nf = F.shape[0]
            rr, cc = np.indices(F.shape)
            for k in range(r):
                put(row0 + k * nf + rr, o_tail + k * n + cc, -F)
            row0 += r * nf
        bb.append(np.zeros(row0 - start))
        cones.append(("soc" if row0 - start >= 2 else "nonnegative", row0 - start))

    vals = np.concatenate(vi)
    nonzero = vals != 0
    Am = sp.csc_matrix((vals[nonzero], (np.concatenate(ri)[nonzero], np.concatenate(ci)[nonzero])),
                       shape=(row0, nv))
    b = np.concatenate([np.ravel(x) for x in bb]).astype(float)
    solution = solve_clarabel(Pm, q, Am, b, cones, settings)
    x, z = solution.x, solution.z

    C = np.zeros((nz, nz))
    if r and x.size == nv:
        psi = x[nz:o_tail].reshape(T, r, nz)  # psi[i, k] = Ψ(i)[:, k]
        C = np.einsum("ika,ikb->ab", psi, psi)
        tail = x[o_tail:o_sig].reshape(r, n).T
        C += Lx @ sla.solve_discrete_lyapunov(AclT, tail @ tail.T) @ Lx.T
    mean = x[:nz] if x.size == nv else np.full(nz, np.nan)
    std = np.array([np.sqrt(max(float(g @ C @ g), 0.0))
                    for g in (np.concatenate([row.c, row.d]) for row in rows)])
    mult = {key: max(float(z[n_eq + i]), 0.0) if z.size == row0 else np.nan for i, key in enumerate(side_rows)}
    margins = {(j, side): row.margin(side, float(np.concatenate([row.c, row.d]) @ mean), float(std[j]))
               for j, row in enumerate(rows) for side, _ in row.sides}
    return _Conic(T, solution.status, solution.iterations, solution.objective, mean,
                  0.5 * (C + C.T), std, mult, margins, z, side_rows, n_eq)


#: Clarabel statuses whose last iterate starts the exact refinement: it ended at (or near) its best
#: point.  An answer from any of them must still pass the optimality conditions; the limits that
#: the settings impose (``MaxIterations``, ``MaxTime``) are reported as they are.
_STARTS = ("Solved", "AlmostSolved", "InsufficientProgress", "NumericalError")


class _Undecided(Exception):
    """The restricted cone program is infeasible, its relaxation is not: more lags decide."""


def _checked_conic(P: StochasticLQ, T: int, KT, EL, settings) -> _Conic:
    """Solve the cone program and classify Clarabel's outcome.

    Infeasibility of the restriction (the tail fixed to ``KT``) proves nothing about the
    stationary problem; it is proved by a certificate for the relaxation (the tail left out of
    the variances), which every stationary policy's first ``T`` lags satisfy.  Unboundedness of
    the restriction proves it for the stationary problem.
    """
    res = _solve_conic(P, T, KT, EL, settings)
    if res.status == "PrimalInfeasible":
        rel = _solve_conic(P, T, KT, EL, settings, relaxed=True)
        if rel.status != "PrimalInfeasible":
            raise _Undecided(rel.status)
        z = rel.certificate[rel.n_eq:rel.n_eq + len(rel.side_rows)]
        weight = np.abs(z)
        involved = sorted({j for (j, _), w in zip(rel.side_rows, weight, strict=True) if w > 1e-6 * max(weight.max(), 1e-300)})
        labels = ", ".join(f"{P.chance_rows[j].label}" for j in involved) or "the tightened chance constraints"
        raise InfeasibleError(f"stationary problem infeasible: no stationary pair satisfies {labels} (Clarabel "
                              f"returned a certificate of primal infeasibility for the relaxation over the first "
                              f"{T} lags of the noise)", status=rel.status, iterations=res.iterations + rel.iterations)
    if res.status == "DualInfeasible":
        raise UnboundedError("stationary problem unbounded: the stage cost decreases without bound over the "
                             "stationary pairs that satisfy the tightened chance constraints (Clarabel returned a "
                             "certificate of dual infeasibility)", status=res.status, iterations=res.iterations)
    if res.status not in _STARTS or not np.all(np.isfinite(res.mean)):
        raise SolveError(f"the stationary cone program failed: Clarabel returned {res.status!r} after "
                         f"{res.iterations} iterations ({T} lags)", status=res.status, iterations=res.iterations)
    return res


def _conic_gain(P: StochasticLQ, conic: _Conic, KT: np.ndarray) -> np.ndarray:
    """The static gain ``-Σ_ux Σ⁻¹`` of the cone program's policy (``KT`` on the directions the
    noise does not excite)."""
    n = P.n
    Sxx, Sux = conic.covariance[:n, :n], conic.covariance[n:, :n]
    return KT - (Sux + KT @ Sxx) @ np.linalg.pinv(Sxx, rcond=1e-12, hermitian=True)
