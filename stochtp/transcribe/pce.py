"""The full causal PCE transcription: one CasADi NLP per horizon, solved by IPOPT.

Decision variables are only the *causal* coefficients (see :mod:`stochtp.lifting`):
for a basis function born at ``s_b``, the inputs ``u_b(s_b..N-1)`` and the states
``x_b(s_b+1..N)``; ``x_b(s_b)`` is fixed data and every other coefficient is
structurally zero.  The variables of one basis function are stored step by step,
``[u(s), x(s+1), u(s+1), x(s+2), …]``, which makes the KKT matrix banded.

The problem is assembled as sparse matrices (no Python loop over basis functions
builds symbolic expressions):

* objective ``½ z'Hz + (c + C_p p)'z`` with ``H`` block diagonal over basis functions;
* lifted dynamics ``A_eq z = b_eq + B_p p`` (one block per basis function);
* for every chance constraint and step, the mean ``m = M z + m_0 + M_p p`` and the
  variance ``v = Σ_b r_b²`` with ``r = R z + r_0`` the fluctuation outputs, in the smooth
  SOC-equivalent form ``m ≤ b`` and ``λ² v − (b − m)² ≤ 0`` (valid also where ``v = 0``).

The parameter ``p`` is the mean of ``X(0)``, so closed-loop MPC re-solves the same
NLP from each measured state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..lifting import Lifting, lift
from ..problem import StochasticLQ

__all__ = ["PCETranscription", "RawSolution", "cone_scale", "iteration_count", "to_casadi"]


@dataclass
class RawSolution:
    """What a transcription returns: coefficient arrays and the solver's account."""

    X: np.ndarray  # (N+1, n, L)
    U: np.ndarray  # (N, m, L)
    status: str
    iterations: int
    solve_s: float
    build_s: float
    objective: float | None = None
    warm: dict | None = None  # primal/dual point for warm starts
    gain_residual: float | None = None  # reduced NLP only: distance from the full optimum's gains


def iteration_count(stats: dict) -> int:
    """IPOPT's iteration count from a CasADi solver's ``stats()``; 0 where IPOPT stopped before
    its first iteration (e.g. ``Invalid_Option``: CasADi then reports an uninitialised count)."""
    if stats.get("return_status") in ("Invalid_Option", "Invalid_Problem_Definition"):
        return 0
    count = int(stats.get("iter_count", 0))
    return count if count >= 0 else 0


def cone_scale(bound):
    """The factor ``κ = 1 / max(|b|, 1)²`` of a squared cone row ``κ(λ²V − (b − E y)²) ≤ 0``, which
    keeps the row of order one for large bounds (works on scalars and arrays)."""
    return 1.0 / np.maximum(np.abs(bound), 1.0) ** 2


def to_casadi(M: sp.spmatrix) -> ca.DM:
    """A scipy sparse matrix as a CasADi sparse ``DM`` (structure kept)."""
    M = sp.csc_matrix(M)
    M.sort_indices()
    sparsity = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.astype(np.int64).tolist(),
                           M.indices.astype(np.int64).tolist())
    # through a list: several times faster than handing CasADi the numpy array
    return ca.DM(sparsity, ca.DM(M.data.tolist()))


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


DEFAULT_IPOPT = {"print_level": 0, "sb": "yes"}


class PCETranscription:
    """The causal PCE NLP of one problem and horizon, built once and re-solvable.

    Parameters
    ----------
    problem : StochasticLQ
    N : int
    ipopt_options : dict, optional
        Passed to IPOPT (merged over ``print_level=0``).
    casadi_options : dict, optional
        CasADi ``nlpsol`` plugin options (merged over ``print_time=False``).
    """

    def __init__(self, problem: StochasticLQ, N: int, *, lifting: Lifting | None = None,
                 ipopt_options: dict | None = None, casadi_options: dict | None = None):
        t0 = time.perf_counter()
        self.problem, self.N = problem, N
        self.lifting = lifting if lifting is not None else lift(problem, N)
        self._index()
        self._assemble()
        self._build_solver(ipopt_options or {}, casadi_options or {})
        self.build_s = time.perf_counter() - t0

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
                    cols.append(self.xidx[self.pair(0, k - 1)] + np.arange(n)); vals.append(c)
                else:
                    mp_rows.append((gid, c))
                if k <= N - 1:
                    cols.append(self.uidx[self.pair(0, k)] + np.arange(m)); vals.append(d)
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

    # -- the CasADi NLP ----------------------------------------------------------------------
    def _build_solver(self, ipopt_options: dict, casadi_options: dict):
        """The NLP with its derivatives written out from the sparse matrices (no AD):

        * ``∇f = H z + c + C_p p``;
        * the Jacobian is ``A_eq`` and ``M`` (constant) and, for an SOC row
          ``s_i = κ_i (λ_i² v_i − (b_i − m_i)²)``, ``∇s_i = 2κ_i (λ_i² Σ_b r_b ∇r_b + (b_i − m_i) ∇m_i)``;
        * the Hessian of the Lagrangian is ``σ H + 2 R' diag(S'(μ∘κ∘λ²)) R − 2 M' diag(μ∘κ) M``.
        """
        P = self.problem
        z = ca.MX.sym("z", self.nz)
        p = ca.MX.sym("p", P.n)
        H = to_casadi(self.H)
        lin = ca.DM(self.c) + ca.mtimes(to_casadi(self.Cp), p)
        Hz = ca.mtimes(H, z)
        f = 0.5 * ca.dot(z, Hz) + ca.dot(lin, z)
        Aeq = to_casadi(self.Aeq)
        g = [ca.mtimes(Aeq, z) - ca.mtimes(to_casadi(self.Bp), p)]
        jac = [Aeq]
        lbg = [self.beq]
        ubg = [self.beq]
        self.n_eq = self.Aeq.shape[0]
        lam_f = ca.MX.sym("lam_f")
        hess = lam_f * H
        soc = []  # (rows, κ, λ², bounds) per side
        if self.groups:
            Mdm = to_casadi(self.M)
            mean = ca.mtimes(Mdm, z) + ca.DM(self.m0) + ca.mtimes(to_casadi(self.Mp), p)
            r = ca.mtimes(to_casadi(self.R), z) + ca.DM(self.r0)
            var = ca.mtimes(to_casadi(self.Ssum), r * r)
            bounds_lo = np.full(len(self.groups), -np.inf)
            bounds_hi = np.full(len(self.groups), np.inf)
            for gid, (row, k) in enumerate(self.groups):
                if row.lower is not None:
                    bounds_lo[gid] = row.lower
                if row.upper is not None:
                    bounds_hi[gid] = row.upper
            g.append(mean)
            jac.append(Mdm)
            lbg.append(bounds_lo)
            ubg.append(bounds_hi)
            lam2 = np.array([row.tightening ** 2 for row, _ in self.groups])
            rR = ca.mtimes(ca.diag(r), to_casadi(self.R))  # rows r_b ∇r_b
            # scale each SOC row by its bound's magnitude so badly scaled problems stay conditioned
            for bnd in (bounds_lo, bounds_hi):
                sel = np.flatnonzero(np.isfinite(bnd))
                if sel.size == 0:
                    continue
                kappa = cone_scale(bnd[sel])
                gap = ca.DM(bnd[sel]) - mean[sel.tolist()]
                g.append(ca.DM(kappa) * (ca.DM(lam2[sel]) * var[sel.tolist()] - gap * gap))
                Ssel = to_casadi(sp.diags(2 * kappa * lam2[sel]) @ self.Ssum[sel])
                Msel = to_casadi(self.M[sel])
                jac.append(ca.mtimes(Ssel, rR) + ca.mtimes(ca.diag(2 * ca.DM(kappa) * gap), Msel))
                lbg.append(np.full(sel.size, -np.inf))
                ubg.append(np.zeros(sel.size))
                soc.append((sel, kappa, lam2[sel]))
        self.g_sizes = [int(np.size(v)) for v in lbg]
        ng = int(sum(self.g_sizes))
        lam_g = ca.MX.sym("lam_g", ng)
        if soc:
            Rdm = to_casadi(self.R)
            offset = sum(self.g_sizes[:2])
            w_r, w_m = 0, 0
            for sel, kappa, l2 in soc:
                mu = lam_g[offset:offset + sel.size]
                offset += sel.size
                Ssel = to_casadi(self.Ssum[sel].T.tocsc() @ sp.diags(2 * kappa * l2))
                w_r = w_r + ca.mtimes(Ssel, mu)
                Esel = to_casadi(sp.csc_matrix((2 * kappa, (sel, np.arange(sel.size))),
                                               shape=(len(self.groups), sel.size)))
                w_m = w_m + ca.mtimes(Esel, mu)
            Mdm = to_casadi(self.M)
            hess = hess + ca.mtimes([Rdm.T, ca.diag(w_r), Rdm]) - ca.mtimes([Mdm.T, ca.diag(w_m), Mdm])
        gvec = ca.vertcat(*g)
        J = ca.vertcat(*jac)
        grad_f = ca.Function("grad_f", [z, p], [f, Hz + lin])
        jac_g = ca.Function("jac_g", [z, p], [gvec, J])
        hess_lag = ca.Function("hess_lag", [z, p, lam_f, lam_g], [ca.triu(hess)])
        nlp = {"x": z, "p": p, "f": f, "g": gvec}
        ip = dict(DEFAULT_IPOPT)
        ip["mumps_pivot_order"] = 0  # AMD: measured faster on these banded KKT systems with dense rows
        if not self.groups:
            # an equality-constrained convex QP: one Newton step from any multipliers solves it, so
            # IPOPT's least-squares estimate of the initial multipliers (a factorisation) is skipped
            ip.update({"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes",
                       "constr_mult_init_max": 0.0})
        else:
            ip.update({"jac_c_constant": "yes"})
        ip.update(ipopt_options)
        opts = {"print_time": False, "ipopt": ip, "grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}
        opts.update(casadi_options)
        self.solver = ca.nlpsol("stochtp_pce", "ipopt", nlp, opts)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)

    # -- solving -----------------------------------------------------------------------------
    def solve(self, x0_mean: np.ndarray | None = None, warm: dict | None = None) -> RawSolution:
        """Solve for the mean ``x0_mean`` of ``X(0)`` (the problem's by default)."""
        lf = self.lifting
        p = lf.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
        args = {"p": p, "lbg": self.lbg, "ubg": self.ubg, "x0": 0.0}
        if warm is not None:
            args.update({"x0": warm["x"], "lam_g0": warm["lam_g"], "lam_x0": warm["lam_x"]})
        t0 = time.perf_counter()
        out = self.solver(**args)
        solve_s = time.perf_counter() - t0
        st = self.solver.stats()
        zopt = np.asarray(out["x"]).ravel()
        X, U = self.coefficients(zopt, p)
        return RawSolution(X=X, U=U, status=st.get("return_status", "unknown"),
                           iterations=iteration_count(st), solve_s=solve_s, build_s=self.build_s,
                           objective=float(out["f"]),
                           warm={"x": zopt, "lam_g": np.asarray(out["lam_g"]).ravel(),
                                 "lam_x": np.asarray(out["lam_x"]).ravel()})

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
