"""The causal PCE problem of one horizon as sparse matrices (no solver attached).

Decision variables are only the *causal* coefficients (see :mod:`stochtp.lifting`):
for a basis function born at ``s_b``, the inputs ``u_b(s_b..N-1)`` and the states
``x_b(s_b+1..N)``; ``x_b(s_b)`` is fixed data and every other coefficient is
structurally zero.  The variables of one basis function are stored step by step,
``[u(s), x(s+1), u(s+1), x(s+2), …]``, which makes the KKT matrix banded.

The problem is assembled as sparse matrices (no Python loop over basis functions):

* objective ``½ z'Hz + (c + C_p p)'z`` with ``H`` block diagonal over basis functions;
* lifted dynamics ``A_eq z = b_eq + B_p p`` (one block per basis function);
* for every chance constraint and step (a *group*), the mean ``m = M z + m_0 + M_p p``
  and the fluctuation outputs ``r = R z + r_0``, one per born basis function, whose
  squares summed by ``Ssum`` give the variance.  The tightened constraint of a group is
  the second-order cone ``λ‖r‖ ≤ b − m`` (upper side) or ``λ‖r‖ ≤ m − b`` (lower side).

The parameter ``p`` is the mean of ``X(0)``, so closed-loop MPC re-solves the same
problem from each measured state.  The NLP of :mod:`stochtp.transcribe.pce` and the
conic program of :mod:`stochtp.transcribe.conic` are both built from these matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..lifting import Lifting, lift
from ..problem import StochasticLQ

__all__ = ["CausalQP", "ExplicitScreen"]


@dataclass(frozen=True)
class ExplicitScreen:
    """The optimiser of a :class:`CausalQP` without its chance constraints, as an affine function of
    the parameter ``p`` (the mean of ``X(0)``), and its tightened chance constraints along it: what
    closed-loop MPC needs to decide, for many measured states at once, whether that optimiser is the
    optimum of the full (convex) problem.

    Attributes
    ----------
    u0, u_p : (m,) array, (m, n) array
        The mean of the first input, ``u0 + u_p p``.
    mean0, mean_p : (G,) array, (G, n) array
        The mean of each group's output (one group per chance constraint and step),
        ``mean0 + mean_p p``.
    var0, var_p, var_pp : (G,) array, (G, n) array, (G, n, n) array
        Its variance, ``var0 + var_p p + p' var_pp p``.
    tightening : (G,) array
        The factor ``λ`` of each group: the constraint is ``lower ≤ mean ± λ·std ≤ upper``.
    lower, upper : (G,) arrays
        The bounds (``∓inf`` where a side is absent).
    """

    u0: np.ndarray
    u_p: np.ndarray
    mean0: np.ndarray
    mean_p: np.ndarray
    var0: np.ndarray
    var_p: np.ndarray
    var_pp: np.ndarray
    tightening: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _triplets(rows: np.ndarray, cols: np.ndarray, M: np.ndarray):
    """Entries ``M[i, j]`` at ``(rows + i, cols + j)`` for every base pair (zeros skipped)."""
    i, j = np.nonzero(M)
    return ((rows[:, None] + i).ravel(), (cols[:, None] + j).ravel(), np.tile(M[i, j], rows.shape[0]))


def _coo(parts, shape) -> sp.csc_matrix:
    if not parts:
        return sp.csc_matrix(shape)
    r = np.concatenate([p[0] for p in parts])
    c = np.concatenate([p[1] for p in parts])
    v = np.concatenate([p[2] for p in parts])
    return sp.csc_matrix((v, (r, c)), shape=shape)



class CausalQP:
    """The causal PCE problem of ``problem`` over horizon ``N`` as sparse matrices.

    Attributes
    ----------
    nz : int
        Number of decision variables (causal coefficients).
    H, c, Cp : sparse matrix, array, sparse matrix
        Objective ``½ z'Hz + (c + C_p p)'z``.
    Aeq, beq, Bp : sparse matrix, array, sparse matrix
        Dynamics ``A_eq z = b_eq + B_p p``.
    groups : list of (ChanceRow, int)
        One per chance constraint and step.
    M, m0, Mp, R, r0, Ssum
        Means ``M z + m_0 + M_p p`` and fluctuation outputs ``R z + r_0`` of the groups
        (``Ssum`` sums the squares of a group's outputs).
    """

    def __init__(self, problem: StochasticLQ, N: int, *, lifting: Lifting | None = None):
        self.problem, self.N = problem, N
        self.lifting = lifting if lifting is not None else lift(problem, N)
        self._index()
        self._assemble()

    # -- variable layout ---------------------------------------------------------------------
    def _index(self):
        P, N, lf = self.problem, self.N, self.lifting
        n, m = P.n, P.m
        s = lf.birth
        T = N - s  # steps of each basis function
        nv = n + m
        self.T = T
        self.off = np.concatenate([[0], np.cumsum(T * nv)[:-1]])
        self.nz = int(np.sum(T * nv))
        self.pair_start = np.concatenate([[0], np.cumsum(T)[:-1]])
        npairs = int(T.sum())
        self.pb = np.repeat(np.arange(lf.L), T)
        self.pt = np.arange(npairs) - np.repeat(self.pair_start, T)
        self.pk = s[self.pb] + self.pt
        self.uidx = self.off[self.pb] + self.pt * nv
        self.xidx = self.uidx + m  # x_b(k+1) of pair (b, t), k = s_b + t
        self.npairs = npairs

    def pair(self, b, t):
        return self.pair_start[b] + t

    # -- sparse assembly ---------------------------------------------------------------------
    def _assemble(self):
        P, N, lf = self.problem, self.N, self.lifting
        n, m, nz = P.n, P.m, self.nz
        A, B = P.A, P.B
        pb, pt, pk, ui, xi = self.pb, self.pt, self.pk, self.uidx, self.xidx
        later = pt >= 1
        prev_x = np.where(later, xi - (n + m), -1)  # x_b(k) of pair (b, t) for t ≥ 1
        rows = np.arange(self.npairs) * n

        # lifted dynamics  x_b(k+1) - A x_b(k) - B u_b(k) = [t = 0] A x_b(s_b) + [b = 0] E w̄(k)
        self.Aeq = _coo([_triplets(rows, xi, np.eye(n)), _triplets(rows, ui, -B),
                         _triplets(rows[later], prev_x[later], -A)], (self.npairs * n, nz))
        beq = np.zeros((self.npairs, n))
        first = pt == 0
        beq[first] = (A @ lf.initial[:, pb[first]]).T
        mean_pairs = np.flatnonzero(pb == 0)
        beq[mean_pairs] += lf.noise_mean @ P.E.T
        beq[0] -= A @ lf.initial[:, 0]  # the mean's start is the parameter p
        self.beq = beq.ravel()
        self.Bp = _coo([_triplets(np.array([0]), np.array([0]), A)], (self.npairs * n, n))

        # objective  ½ z'Hz + (c + C_p p)'z ;  stage weights: (Q, R, S) for the mean, fluctuation ones else
        Qt, Rt, St = P.fluctuation_weights
        parts = []
        c = np.zeros(nz)
        for is_mean, (Qw, Rw, Sw) in ((True, (P.Q, P.R, P.S)), (False, (Qt, Rt, St))):
            sel = (pb == 0) if is_mean else (pb > 0)
            lat = sel & later
            parts += [_triplets(ui[sel], ui[sel], 2 * Rw), _triplets(prev_x[lat], prev_x[lat], 2 * Qw),
                      _triplets(prev_x[lat], ui[lat], 2 * Sw), _triplets(ui[lat], prev_x[lat], 2 * Sw.T)]
            fst = sel & first
            c_u = 2 * (lf.initial[:, pb[fst]].T @ Sw)  # cross term with the fixed x_b(s_b)
            c[ui[fst][:, None] + np.arange(m)] += c_u
        last = pt == self.T[pb] - 1
        parts.append(_triplets(xi[last], xi[last], 2 * P.Qf))
        H = _coo(parts, (nz, nz))
        self.H = (H + H.T) * 0.5
        c[ui[0]: ui[0] + m] -= 2 * (lf.initial[:, 0] @ P.S)  # replaced by the parametric term
        mp = mean_pairs
        c[ui[mp][:, None] + np.arange(m)] += P.r
        inner = mp[pk[mp] + 1 <= N - 1]
        c[xi[inner][:, None] + np.arange(n)] += P.q
        c[xi[mp[-1]] + np.arange(n)] += P.qf
        self.c = c
        self.Cp = _coo([_triplets(np.array([ui[0]]), np.array([0]), 2 * P.S.T)], (nz, n))

        self._assemble_chance()

    def _assemble_chance(self):
        P, N, lf = self.problem, self.N, self.lifting
        n, m, nz = P.n, P.m, self.nz
        s = lf.birth
        mean_rows, fl_rows = [], []  # (row id, col, val)
        m0, mp_rows, r0 = [], [], []
        groups = []  # per (constraint, k): (row, side, bound, λ)
        fl_count = 0
        fl_group = []
        for row in P.chance_rows:
            c, d = row.c, row.d
            for k in row.steps(N):
                if k == 0 and not row.involves_input:
                    continue  # fixed data: checked before solving
                gid = len(groups)
                groups.append((row, k))
                # mean  c'x̄(k) + d'ū(k)
                cols, vals = [], []
                if k >= 1:
                    cols.append(self.xidx[self.pair(0, k - 1)] + np.arange(n))
                    vals.append(c)
                else:
                    mp_rows.append((gid, c))
                if k <= N - 1:
                    cols.append(self.uidx[self.pair(0, k)] + np.arange(m))
                    vals.append(d)
                cc, vv = np.concatenate(cols), np.concatenate(vals)
                keep = vv != 0
                mean_rows.append((np.full(keep.sum(), gid), cc[keep], vv[keep]))
                m0.append(0.0)
                # fluctuations  c'x_b(k) + d'u_b(k) for the born basis functions b ≥ 1
                b = np.arange(1, lf.alive(k))
                if b.size == 0:
                    continue
                rid = fl_count + np.arange(b.size)
                fl_count += b.size
                fl_group.append(np.full(b.size, gid))
                const_r = np.zeros(b.size)
                var_x = b[s[b] < k]
                fix_x = s[b] == k
                const_r[fix_x] = lf.initial[:, b[fix_x]].T @ c
                r0.append(const_r)
                if np.any(c) and var_x.size:
                    base = self.xidx[self.pair(var_x, k - 1 - s[var_x])]
                    rr, cl, vl = _triplets(rid[s[b] < k], base, c[None, :])
                    fl_rows.append((rr, cl, vl))
                if np.any(d) and k <= N - 1:
                    base = self.uidx[self.pair(b, k - s[b])]
                    fl_rows.append(_triplets(rid, base, d[None, :]))
        self.groups = groups
        ng = len(groups)
        self.M = _coo(mean_rows, (ng, nz))
        self.m0 = np.asarray(m0, dtype=float)
        self.Mp = sp.csc_matrix((ng, n))
        if mp_rows:
            self.Mp = _coo([(np.full(n, g), np.arange(n), cvec) for g, cvec in mp_rows], (ng, n))
        self.R = _coo(fl_rows, (fl_count, nz))
        self.r0 = np.concatenate(r0) if r0 else np.zeros(0)
        grp = np.concatenate(fl_group) if fl_group else np.zeros(0, dtype=int)
        self.Ssum = sp.csc_matrix((np.ones(fl_count), (grp, np.arange(fl_count))), shape=(ng, fl_count))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of every group (``∓inf`` where a side is absent)."""
        lo = np.array([-np.inf if row.lower is None else row.lower for row, _ in self.groups])
        hi = np.array([np.inf if row.upper is None else row.upper for row, _ in self.groups])
        return lo, hi

    @property
    def group_rows(self) -> np.ndarray:
        """The group of every fluctuation output row of ``R``."""
        S = self.Ssum.tocoo()
        out = np.empty(S.shape[1], dtype=int)
        out[S.col] = S.row
        return out

    def explicit_screen(self) -> ExplicitScreen:
        """The optimiser without chance constraints, ``z(p) = z_0 + Z p``, and the groups' means and
        variances along it (:class:`ExplicitScreen`), from one sparse factorisation of the KKT system
        of ``min ½z'Hz + (c + C_p p)'z`` s.t. ``A_eq z = b_eq + B_p p``.

        Examples
        --------
        >>> import numpy as np, stochtp as st
        >>> from stochtp.transcribe.causal import CausalQP
        >>> p = st.examples.scalar_noise()                      # |x| ≤ 2 with probability 0.8
        >>> screen = CausalQP(p, 10).explicit_screen()
        >>> x = 1.0                                             # a measured state
        >>> u = screen.u0 + screen.u_p @ [x]
        >>> free = st.solve(p.replace(chance=()), 10, method="riccati", x0_mean=[x])
        >>> bool(np.isclose(u[0], free.U[0, 0, 0]))
        True
        >>> k = screen.tightening.size // 2                     # the constraint at some step, along z(p)
        >>> mean = screen.mean0[k] + screen.mean_p[k] @ [x]
        >>> var = screen.var0[k] + screen.var_p[k] @ [x] + x * screen.var_pp[k] @ [x]
        >>> bool(np.isclose(mean, free.state_mean[k + 1, 0]) and np.isclose(var[0], free.state_variance[k + 1, 0]))
        True
        """
        n, m, nz = self.problem.n, self.problem.m, self.nz
        neq = self.Aeq.shape[0]
        lu = spla.splu(sp.bmat([[self.H, self.Aeq.T], [self.Aeq, None]], format="csc"))
        rhs = np.zeros((nz + neq, n + 1))
        rhs[:nz, 0] = -self.c
        rhs[nz:, 0] = self.beq
        rhs[:nz, 1:] = -self.Cp.toarray()
        rhs[nz:, 1:] = self.Bp.toarray()
        sol = lu.solve(rhs)
        z0, Z = sol[:nz, 0], sol[:nz, 1:]
        u = slice(int(self.uidx[0]), int(self.uidx[0]) + m)  # the mean of U(0)
        ng = len(self.groups)
        lower, upper = self.bounds()
        if ng:
            mean0 = self.M @ z0 + self.m0
            mean_p = np.asarray(self.M @ Z) + self.Mp.toarray()
            # fluctuation outputs r = r0 + rP p; the variance of group g is Σ_{b ∈ g} r_b², a quadratic in p
            r0 = self.R @ z0 + self.r0
            rP = np.asarray(self.R @ Z)
            group = self.group_rows
            var0 = np.bincount(group, weights=r0 * r0, minlength=ng)
            var_p = np.zeros((ng, n))
            np.add.at(var_p, group, 2.0 * r0[:, None] * rP)
            var_pp = np.zeros((ng, n, n))
            np.add.at(var_pp, group, rP[:, :, None] * rP[:, None, :])
        else:
            mean0, mean_p, var0 = np.zeros(0), np.zeros((0, n)), np.zeros(0)
            var_p, var_pp = np.zeros((0, n)), np.zeros((0, n, n))
        return ExplicitScreen(u0=z0[u].copy(), u_p=Z[u].copy(), mean0=mean0, mean_p=mean_p, var0=var0,
                              var_p=var_p, var_pp=var_pp,
                              tightening=np.array([row.tightening for row, _ in self.groups], dtype=float),
                              lower=lower, upper=upper)

    def coefficients(self, z: np.ndarray, x0_mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scatter a decision vector into dense coefficient arrays (zeros where not causal)."""
        P, N, lf = self.problem, self.N, self.lifting
        n, m = P.n, P.m
        X = np.zeros((N + 1, n, lf.L))
        U = np.zeros((N, m, lf.L))
        X[lf.birth, :, np.arange(lf.L)] = lf.initial.T
        X[0, :, 0] = x0_mean
        X[self.pk + 1, :, self.pb] = z[self.xidx[:, None] + np.arange(n)]
        U[self.pk, :, self.pb] = z[self.uidx[:, None] + np.arange(m)]
        return X, U

    def decision_vector(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Gather dense coefficient arrays into a decision vector (for warm starts)."""
        n, m = self.problem.n, self.problem.m
        z = np.zeros(self.nz)
        z[self.xidx[:, None] + np.arange(n)] = X[self.pk + 1, :, self.pb]
        z[self.uidx[:, None] + np.arange(m)] = U[self.pk, :, self.pb]
        return z
