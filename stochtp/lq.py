"""The linear-quadratic kernels every method shares, and the one way stochtp calls Clarabel.

* :func:`riccati_pass`: the finite-horizon backward Riccati recursion (its compiled twin with joint
  per-step weights is :func:`weighted_riccati`);
* :func:`dare_gain`, :func:`dare` and :func:`stabilising_dare`: the gain
  ``K = (R + B'XB)⁻¹(B'XA + S')`` of a value matrix ``X``, with ``X`` the DARE's solution, and the
  regularisation ladder that finds a stabilising one where the weights leave a mode undetectable;
* :func:`closed_loop_covariances`: ``Σ(k+1) = A_cl(k) Σ(k) A_cl(k)' + W(k+1)``, kept symmetric;
  :func:`lyapunov` and :func:`lyapunov_residual`: its fixed point and how far a matrix is from it;
* :func:`stage_costs`: the expected stage costs of chaos coefficients;
* :func:`clarabel_settings` and :func:`solve_clarabel`: Clarabel's settings from a mapping (checked,
  with close matches for an unknown name) and one solve, its status read as one word.

The compiled loops live in :mod:`stochtp._kernels` (numba, compiled on first call).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as sla

from ._kernels import closed_loop_covariances, weighted_riccati
from .settings import DEFAULT_CLARABEL
from .solver_names import check_clarabel_settings

if TYPE_CHECKING:
    import clarabel

__all__ = ["solve_small", "riccati_pass", "weighted_riccati", "dare_gain", "dare", "stabilising_dare",
           "closed_loop_covariances", "lyapunov", "lyapunov_residual",
           "clarabel_settings", "ClarabelResult", "solve_clarabel", "stage_costs"]


# -- the finite-horizon Riccati pass ------------------------------------------------------------------
def solve_small(G: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``G⁻¹ rhs`` for the small matrices of a Riccati step: a division when ``G`` is 1 × 1 (one
    input), where :func:`numpy.linalg.solve`'s call overhead is most of a step's cost at long horizons."""
    if G.shape[0] == 1:
        g = G[0, 0]
        if g == 0 or not np.isfinite(g):
            raise np.linalg.LinAlgError("Singular matrix")
        return rhs / g
    return np.linalg.solve(G, rhs)


#: A Riccati recursion with time-invariant data is a fixed map ``P(k+1) ↦ P(k)``; once it returns to
#: a value it held within this many steps it repeats itself exactly (bit for bit), and the rest of
#: the horizon is copied rather than computed.  Small systems reach such a cycle after a few
#: hundred steps (the CSTR after 12, n = 4 of the scale benchmark after 165 with period 7).
_REPEAT_WINDOW = 16


def riccati_pass(A, B, Q, R, S, Qf, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The backward Riccati recursion of ``min Σ x'Qx + u'Ru + 2x'Su + x(N)'Qf x(N)``.

    ``P(N) = Qf``; ``G = R + B'PB``, ``K = G⁻¹(B'PA + S')``; ``P ← Q + A'PA − (A'PB + S)K``
    (``P`` of step ``k + 1`` on the right).  ``Q``, ``R``, ``S`` are one matrix each or one per
    step (arrays ``(N, ·, ·)``).  With one matrix each the recursion is a fixed map, and where it
    comes back to a matrix it held within ``_REPEAT_WINDOW`` steps the remaining steps repeat that
    cycle exactly and are copied.

    Returns ``K (N, m, n)`` (``u = -K(k) x``), ``G (N, m, m)`` and ``P (N+1, n, n)``.

    Examples
    --------
    >>> import numpy as np
    >>> K, G, P = riccati_pass(np.eye(1), np.eye(1), np.eye(1), np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)), 30)
    >>> round(float(K[0, 0, 0]), 6), round(float(P[0, 0, 0]), 6)  # the DARE's (√5 − 1)/2 and (1 + √5)/2
    (0.618034, 1.618034)
    """
    n, m = B.shape
    invariant = all(np.ndim(M) == 2 for M in (Q, R, S))
    Q, R, S = (np.broadcast_to(M, (N, *np.shape(M)[-2:])) for M in (Q, R, S))
    K = np.empty((N, m, n))
    Gs = np.empty((N, m, m))
    Ps = np.empty((N + 1, n, n))
    P = Ps[N] = np.array(Qf, dtype=float)
    recent: dict[bytes, int] = {}
    for k in range(N - 1, -1, -1):
        if invariant:
            key = P.tobytes()
            first = recent.get(key)
            if first is not None:
                # P(k+1) = P(first+1): steps k, k-1, … repeat steps first, first-1, … exactly
                idx = k + 1 + (np.arange(k + 1) - (k + 1)) % (first - k)
                K[:k + 1], Gs[:k + 1], Ps[:k + 1] = K[idx], Gs[idx], Ps[idx]
                return K, Gs, Ps
            recent[key] = k
            if len(recent) > _REPEAT_WINDOW:
                del recent[next(iter(recent))]
        BP = B.T @ P
        Gs[k] = R[k] + BP @ B
        Hux = BP @ A + S[k].T
        K[k] = solve_small(Gs[k], Hux)
        P = Q[k] + A.T @ P @ A - Hux.T @ K[k]
        P = Ps[k] = 0.5 * (P + P.T)
    return K, Gs, Ps


# -- the infinite-horizon gain ------------------------------------------------------------------------
def dare_gain(A, B, X, R, S) -> np.ndarray:
    """The LQR gain ``K = (R + B'XB)⁻¹(B'XA + S')`` of the value matrix ``X`` (``u = -K x``).

    Examples
    --------
    >>> import numpy as np
    >>> dare_gain(np.eye(1), np.eye(1), np.array([[3.0]]), np.eye(1), np.zeros((1, 1))).round(6).tolist()
    [[0.75]]
    """
    return np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A + S.T)


def dare(A, B, Q, R, S) -> tuple[np.ndarray, np.ndarray]:
    """``(K, X)``: the stabilising solution ``X`` of the DARE with cross term ``S`` and its gain
    (:func:`dare_gain`).  Raises :class:`numpy.linalg.LinAlgError` or :class:`ValueError` where
    :func:`scipy.linalg.solve_discrete_are` finds none."""
    X = sla.solve_discrete_are(A, B, Q, R, s=S)
    return dare_gain(A, B, X, R, S), X


#: The multiples of ``max(1, |Q|, |R|)·I`` that :func:`stabilising_dare` adds to ``Q`` in turn.
DARE_REGULARISATION = (0.0, 1e-8, 1e-5, 1e-2)


def stabilising_dare(A, B, Q, R, S) -> tuple[np.ndarray, np.ndarray]:
    """``(K, X)``: a stabilising gain and its value matrix from the DARE of the weights ``(Q, R, S)``.

    Where the DARE has no stabilising solution for these weights (e.g. an unobservable mode on the
    unit circle) the multiples :data:`DARE_REGULARISATION` of the identity are added to ``Q`` in
    turn, until :func:`dare` returns a gain with ``ρ(A − BK) < 1``.

    Raises
    ------
    numpy.linalg.LinAlgError
        When no step of the ladder gives one: ``(A, B)`` is not stabilisable.

    Examples
    --------
    >>> import numpy as np
    >>> K, X = stabilising_dare(np.array([[2.0]]), np.eye(1), np.zeros((1, 1)), np.eye(1), np.zeros((1, 1)))
    >>> round(float(K[0, 0]), 9), round(float(X[0, 0]), 9)  # the minimum-energy gain of x+ = 2x + u
    (1.5, 3.0)
    """
    n = A.shape[0]
    scale = max(1.0, float(np.abs(Q).max()), float(np.abs(R).max()))
    for eps in DARE_REGULARISATION:
        try:
            X = sla.solve_discrete_are(A, B, Q + eps * scale * np.eye(n), R, s=S)
        except (np.linalg.LinAlgError, ValueError):
            continue
        K = dare_gain(A, B, X, R, S)
        if np.all(np.isfinite(K)) and np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0 + 1e-9:
            return K, X
    raise np.linalg.LinAlgError("no stabilising gain found: (A, B) may not be stabilisable")


# -- covariances --------------------------------------------------------------------------------------
def lyapunov(Acl: np.ndarray, W: np.ndarray) -> np.ndarray:
    """The symmetric solution ``Σ = A_cl Σ A_cl' + W`` of a stable ``A_cl``.

    Examples
    --------
    >>> import numpy as np
    >>> lyapunov(np.array([[0.5]]), np.array([[0.75]])).tolist()
    [[1.0]]
    """
    S = sla.solve_discrete_lyapunov(Acl, W)
    return 0.5 * (S + S.T)


def lyapunov_residual(Acl: np.ndarray, Sigma: np.ndarray, W: np.ndarray, Sigma_next: np.ndarray | None = None) -> float:
    """``max |Σ⁺ − A_cl Σ A_cl' − W|``, ``Σ⁺ = Σ`` unless given (a step of a periodic orbit).

    Examples
    --------
    >>> import numpy as np
    >>> lyapunov_residual(np.array([[0.5]]), np.array([[1.0]]), np.array([[0.5]]))
    0.25
    """
    after = Sigma if Sigma_next is None else Sigma_next
    return float(np.abs(after - Acl @ Sigma @ Acl.T - W).max())


# -- the expected cost of chaos coefficients ---------------------------------------------------------
def stage_costs(problem, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Expected stage costs ``ℓ(k)``, ``k = 0..N-1``, and the terminal cost as entry ``N``.

    Evaluated from the coefficients ``X (N+1, n, L)``, ``U (N, m, L)`` of a
    :class:`~stochtp.StochasticLQ` ``problem`` on an orthonormal basis: ``E[x'Qx] = Σ_b x_b'Q x_b`` and
    ``V[y] = Σ_{b≥1} y_b²``.
    """
    P = problem
    Xs, Xn = X[:-1], X[-1]
    quad = (np.einsum("kib,ij,kjb->k", Xs, P.Q, Xs) + np.einsum("kib,ij,kjb->k", U, P.R, U)
            + 2 * np.einsum("kib,ij,kjb->k", Xs, P.S, U))
    lin = Xs[:, :, 0] @ P.q + U[:, :, 0] @ P.r
    var = np.zeros(len(quad))
    for c, d, w in P.variance_rows:
        y = np.einsum("i,kib->kb", c, Xs[:, :, 1:]) + np.einsum("i,kib->kb", d, U[:, :, 1:])
        var += w * np.sum(y * y, axis=1)
    terminal = np.einsum("ib,ij,jb->", Xn, P.Qf, Xn) + Xn[:, 0] @ P.qf
    return np.concatenate([quad + lin + var, [terminal]])


# -- Clarabel -----------------------------------------------------------------------------------------
def clarabel_settings(options: Mapping[str, Any] | None, *, base: Mapping[str, Any] | None = DEFAULT_CLARABEL,
                      argname: str = "Settings.clarabel") -> clarabel.DefaultSettings:
    """Clarabel settings: Clarabel's defaults, then ``base`` (:data:`~stochtp.settings.DEFAULT_CLARABEL`
    unless given; ``None`` for none), then ``options``.

    Raises :class:`~stochtp.ProblemError` naming ``argname`` and an unknown key (with the close
    matches among Clarabel's settings), or a value Clarabel refuses.
    """
    return check_clarabel_settings({**(base or {}), **(options or {})}, argname)


@dataclass(frozen=True)
class ClarabelResult:
    """One Clarabel solve: its status as one word (``"Solved"``, ``"PrimalInfeasible"``, …), the
    primal point ``x``, the dual ``z`` (a Farkas vector where the status is ``PrimalInfeasible``),
    the iteration count and the objective."""

    status: str
    x: np.ndarray
    z: np.ndarray
    iterations: int
    objective: float


#: The cone kinds :func:`solve_clarabel` accepts, with Clarabel's constructor of each.
_CONES = {"zero": "ZeroConeT", "nonnegative": "NonnegativeConeT", "soc": "SecondOrderConeT",
          "psd": "PSDTriangleConeT"}


def solve_clarabel(P, q, A, b, cones: Sequence[tuple[str, int]], settings: clarabel.DefaultSettings | None = None
                   ) -> ClarabelResult:
    """``min ½x'Px + q'x`` subject to ``b − Ax ∈ K`` by Clarabel, ``K`` the product of ``cones``,
    each ``(kind, dimension)`` with ``kind`` one of ``"zero"``, ``"nonnegative"``, ``"soc"`` and
    ``"psd"`` (a triangle of a ``dimension × dimension`` matrix); ``P`` (upper triangle) and ``A``
    sparse.  ``settings``: :func:`clarabel_settings` of ``{}`` (silent) unless given.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> r = solve_clarabel(sp.csc_matrix((1, 1)), np.array([1.0]), sp.csc_matrix([[-1.0]]), np.array([-2.0]),
    ...                    [("nonnegative", 1)], clarabel_settings({"verbose": False}, base=None))
    >>> r.status, round(float(r.x[0]), 6)  # min x subject to x ≥ 2
    ('Solved', 2.0)
    """
    import clarabel

    if settings is None:
        settings = clarabel_settings({"verbose": False}, base=None)
    kinds = [getattr(clarabel, _CONES[kind])(int(dim)) for kind, dim in cones]
    out = clarabel.DefaultSolver(P, q, A, b, kinds, settings).solve()
    return ClarabelResult(status=str(out.status).split(".")[-1], x=np.asarray(out.x, dtype=float),
                          z=np.asarray(out.z, dtype=float), iterations=int(out.iterations),
                          objective=float(out.obj_val))
