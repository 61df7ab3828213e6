"""The reduced NLP in (mean trajectory, feedback gains, covariance), solved by IPOPT.

The structural fact (issue: performance): with costs and chance constraints that see
only means and (co)variances, the stationarity conditions of every fluctuation basis
function's coefficient trajectory are the *same* time-varying LQ problem — the
multipliers ``μ`` of the tightened chance constraints ``λ² V[y] ≤ (b − E y)²`` only add
the state/input weight ``μ λ² (c, d)(c, d)'`` — so the optimal fluctuations are
``u_b(k) = -K(k) x_b(k)`` for one gain sequence ``K(k)`` shared by all ``b ≥ 1``.  The
problem therefore has an exact form whose size does not grow with the PCE dimension:

* mean: ``x̄(k+1) = A x̄(k) + B ū(k) + E w̄(k)``, ``x̄(0) = p`` (the NLP parameter);
* covariance: ``Σ(k+1) = (A − BK) Σ (A − BK)' + W(k+1)`` with ``W`` the covariance of the
  noise born at that step, ``Σ(0) = Cov X0``;
* cost: the mean's ``x̄'Qx̄ + ū'Rū + 2x̄'Sū + q'x̄ + r'ū`` plus
  ``tr(Q̃Σ) + tr(R̃KΣK') − 2 tr(S̃KΣ)`` per stage, terminal ``x̄'Qf x̄ + qf'x̄ + tr(Qf Σ)``;
* chance constraints on ``y = c'x + d'u``: ``E y = c'x̄ + d'ū``,
  ``V y = (c − K'd)' Σ (c − K'd)``, in the same SOC-equivalent squared form as the full
  PCE NLP (:mod:`~stochtp.transcribe.pce`).

The variables are stored step by step, ``[ū(k), K(k), x̄(k+1), Σ(k+1)]`` (upper triangle),
so the KKT matrix is banded; one step is a CasADi SX function mapped over the horizon, and so
are its gradient, Jacobian and Lagrangian Hessian, which are handed to IPOPT written out
(:meth:`MomentTranscription._derivatives`), so building and every iteration cost little even
at N = 1000 (``Settings(casadi={"expand": True})`` instead expands the whole NLP to SX and lets
CasADi differentiate it).  The initial guess is the
unconstrained optimum where it keeps the covariance moderate, else a stabilising DARE gain of
the fluctuation cost: from ``K = 0`` an unstable ``A`` makes ``Σ`` overflow at long horizons.

After solving, the coefficients are recovered by propagating every germ through
``A − B K(k)`` (:func:`~stochtp.transcribe.feedback.propagate_fluctuations`).
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp

from ..errors import SUCCESS_STATUSES
from ..lifting import Lifting, lift
from ..lq import closed_loop_covariances, riccati_pass
from ..problem import StochasticLQ
from ..settings import Settings, resolve_settings
from .base import RawSolution, cone_scale, iteration_count
from .feedback import FeedbackLaw, affine_riccati, fresh_covariances, stabilising_gains
from .pce import nlp_deadline, nlpsol, to_casadi

__all__ = ["MomentTranscription"]

# IPOPT statuses that mean "a limit the caller set was reached": no fallback for those (running out
# of IPOPT's default 3000 iterations is a failure of the squared form, not a caller's limit)
_LIMITS = {"Maximum_Iterations_Exceeded": "max_iter", "Maximum_CpuTime_Exceeded": "max_cpu_time",
           "Maximum_WallTime_Exceeded": "max_wall_time", "User_Requested_Stop": None}

class MomentTranscription:
    """The reduced (mean, gain, covariance) NLP of one problem and horizon, built once.

    Parameters
    ----------
    problem : StochasticLQ
    N : int
    lifting : Lifting, optional
    settings : Settings, optional
        Where the IPOPT options (``ipopt``, and ``ipopt_chance`` with chance constraints or
        fluctuations) and the CasADi options (``casadi``, applied over ``print_time=False``,
        ``expand=False``) come from; the defaults when omitted.
    std_variables : bool
        Write each chance constraint with a std variable ``σ ≥ 0`` (``V ≤ σ²``,
        ``lower ≤ E y − λσ``, ``E y + λσ ≤ upper``) instead of the squared form
        ``λ²V ≤ (b − E y)²``.  The squared form is the default (it is the most accurate);
        when IPOPT fails on it, :meth:`solve` retries once with the σ form, whose iterates
        cannot cross the apex of the cone from an initial mean on the wrong side, and
        polishes its optimum with the squared form.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.transcribe.moment import MomentTranscription
    >>> nlp = MomentTranscription(st.examples.scalar_noise(), 24)
    >>> raw = nlp.solve()
    >>> Sigma = raw.feedback.covariances(nlp.problem, nlp.lifting)
    >>> raw.status, round(float(Sigma[-1, 0, 0]), 4)  # Var x(N) = 4/9
    ('Solve_Succeeded', 0.4444)
    """

    def __init__(self, problem: StochasticLQ, N: int, *, lifting: Lifting | None = None,
                 std_variables: bool = False, settings: Settings | None = None):
        t0 = time.perf_counter()
        self.std_variables = std_variables
        self.settings = resolve_settings(settings)
        self._fallback: MomentTranscription | None = None
        self.problem, self.N = problem, N
        self.lifting = lifting if lifting is not None else lift(problem, N)
        self.W = fresh_covariances(self.lifting)
        self.fluctuating = self.lifting.L > 1
        self._build(self.settings)
        self._initial_guess()
        self.build_s = time.perf_counter() - t0

    # -- layout ------------------------------------------------------------------------------
    @property
    def block(self) -> int:
        """Variables per step: ``ū (m)``, ``K (m·n)``, ``x̄ (n)``, ``Σ (n(n+1)/2)``."""
        n, m = self.problem.n, self.problem.m
        return m + n + ((m * n + n * (n + 1) // 2) if self.fluctuating else 0)

    def _split(self, Z):
        """Rows of the (block, N) variable matrix: ū, K (column-major), x̄(k+1), Σ(k+1)."""
        n, m = self.problem.n, self.problem.m
        u = Z[:m, :]
        if not self.fluctuating:
            return u, None, Z[m:m + n, :], None
        K = Z[m:m + m * n, :]
        x = Z[m + m * n:m + m * n + n, :]
        S = Z[m + m * n + n:, :]
        return u, K, x, S

    # -- the NLP -----------------------------------------------------------------------------
    def _build(self, settings: Settings):
        import casadi as ca  # CasADi only for the NLP methods

        P, N, lf = self.problem, self.N, self.lifting
        n, m = P.n, P.m
        A, B = ca.DM(P.A), ca.DM(P.B)
        Qt, Rt, St = P.fluctuation_weights
        iu, ju = np.triu_indices(n)
        nt = iu.size
        fl = self.fluctuating

        def full(s):  # symmetric matrix from its upper triangle
            M = ca.SX.zeros(n, n)
            for t in range(nt):
                M[iu[t], ju[t]] = s[t]
                M[ju[t], iu[t]] = s[t]
            return M

        def tri(M):
            return ca.vertcat(*[M[iu[t], ju[t]] for t in range(nt)])

        rows = P.chance_rows
        nr = len(rows)
        Cm = ca.DM(np.array([r.c for r in rows]).reshape(nr, n))
        Dm = ca.DM(np.array([r.d for r in rows]).reshape(nr, m))

        # one step: (x̄, Σ, ū, K, d, W⁺) -> (x̄⁺, Σ⁺, stage cost, E y, V y)
        xs, us, ds = ca.SX.sym("x", n), ca.SX.sym("u", m), ca.SX.sym("d", n)
        ss, ks, ws = ca.SX.sym("s", nt), ca.SX.sym("k", m * n), ca.SX.sym("w", nt)
        mean_cost = (ca.bilin(ca.DM(P.Q), xs, xs) + ca.bilin(ca.DM(P.R), us, us)
                     + 2 * ca.bilin(ca.DM(P.S), xs, us) + ca.dot(ca.DM(P.q), xs) + ca.dot(ca.DM(P.r), us))
        x_next = ca.mtimes(A, xs) + ca.mtimes(B, us) + ds
        ey = ca.mtimes(Cm, xs) + ca.mtimes(Dm, us)
        if fl:
            Sig = full(ss)
            Kmat = ca.reshape(ks, m, n)
            Acl = A - ca.mtimes(B, Kmat)
            s_next = tri(ca.mtimes([Acl, Sig, Acl.T])) + ws
            KS = ca.mtimes(Kmat, Sig)
            fl_cost = (ca.trace(ca.mtimes(ca.DM(Qt), Sig)) + ca.trace(ca.mtimes([ca.DM(Rt), KS, Kmat.T]))
                       - 2 * ca.trace(ca.mtimes(ca.DM(St), KS)))
            G = Cm - ca.mtimes(Dm, Kmat)  # rows (c − K'd)'
            vy = ca.sum2(ca.mtimes(G, Sig) * G) if nr else ca.SX(0, 1)
            step = ca.Function("step", [xs, ss, us, ks, ds, ws],
                               [x_next, s_next, mean_cost + fl_cost, ey, vy])
            step_outputs = (x_next, s_next, mean_cost + fl_cost, ey, vy)
        else:
            step = ca.Function("step", [xs, us, ds], [x_next, mean_cost, ey])

        nb = self.block
        Z = ca.MX.sym("z", nb, N)
        p = ca.MX.sym("p", n)
        u, K, x, S = self._split(Z)
        X_all = ca.horzcat(p, x)  # x̄(0..N)
        dist = ca.DM((lf.noise_mean @ P.E.T).T)  # (n, N)
        mapped = step.map(N)
        if fl:
            W_tri = np.stack([self.W[k][iu, ju] for k in range(N + 1)], axis=1)  # (nt, N+1)
            S_all = ca.horzcat(ca.DM(W_tri[:, 0]), S)
            xn, sn, cost, EY, VY = mapped(X_all[:, :N], S_all[:, :N], u, K, dist, ca.DM(W_tri[:, 1:]))
            term_fl_fun = ca.Function("tv", [ss], [ca.trace(ca.mtimes(ca.DM(P.Qf), full(ss))),
                                                   ca.sum2(ca.mtimes(Cm, full(ss)) * Cm) if nr else ca.SX(0, 1)])
            trQ, VY_N = term_fl_fun(S_all[:, N])
            g_dyn = [ca.vec(xn - x), ca.vec(sn - S)]
        else:
            xn, cost, EY = mapped(X_all[:, :N], u, dist)
            trQ, VY_N = 0, ca.MX(nr, 1)
            VY = ca.MX(nr, N)
            g_dyn = [ca.vec(xn - x)]
        xN = X_all[:, N]
        f = ca.sum2(cost) + ca.bilin(ca.DM(P.Qf), xN, xN) + ca.dot(ca.DM(P.qf), xN) + trQ
        EY_N = ca.mtimes(Cm, xN)

        g, lbg, ubg = list(g_dyn), [np.zeros(int(v.numel())) for v in g_dyn], []
        ubg = [b.copy() for b in lbg]
        self.n_eq = int(sum(v.size for v in lbg))
        mean_terms, var_terms, lo, hi, lam2, zero_var, entry_rk = [], [], [], [], [], [], []
        for r_i, row in enumerate(rows):
            ks_ = np.array([k for k in row.steps(N) if not (k == 0 and not row.involves_input)], dtype=int)
            if ks_.size == 0:
                continue
            inner = ks_[ks_ < N].tolist()
            ey_r = [EY[r_i, inner]] if inner else []
            vy_r = [VY[r_i, inner]] if inner else []
            if ks_[-1] == N:
                ey_r.append(EY_N[r_i])
                vy_r.append(VY_N[r_i])
            mean_terms.append(ca.horzcat(*ey_r).T)
            var_terms.append(ca.horzcat(*vy_r).T)
            lo.append(np.full(ks_.size, -np.inf if row.lower is None else row.lower))
            hi.append(np.full(ks_.size, np.inf if row.upper is None else row.upper))
            lam2.append(np.full(ks_.size, row.tightening ** 2))
            zero_var.append((ks_ == 0) & (not np.any(self.W[0])))
            entry_rk += [(r_i, int(k)) for k in ks_]
        self.n_chance = nc = int(sum(v.size for v in lo))
        # (rows of g, chance row, step, factor) of the rows where V y enters, as factor·V y
        variance_rows = []
        use_sigma = fl and self.std_variables
        sig = ca.MX.sym("sigma", nc if use_sigma else 0)
        if mean_terms:
            mean = ca.vertcat(*mean_terms)
            var = ca.vertcat(*var_terms)
            lo, hi, lam = np.concatenate(lo), np.concatenate(hi), np.sqrt(np.concatenate(lam2))
            # at k = 0 with a deterministic X(0) the variance is structurally zero: only the
            # mean bounds remain (the cone row would be degenerate there)
            self._zero_var = zero_var = np.concatenate(zero_var)
            if use_sigma:
                # σ ≥ 0 bounds the output's std: V ≤ σ² and lower ≤ E y − λσ, E y + λσ ≤ upper.
                # IPOPT keeps σ strictly positive, so the iterates never cross the apex of the
                # cone (where the squared form λ²V ≤ (b − E y)² switches branch).
                scale = cone_scale(np.maximum(np.where(np.isfinite(lo), np.abs(lo), 0),
                                              np.where(np.isfinite(hi), np.abs(hi), 0)))
                live = np.flatnonzero(~zero_var).tolist()
                rk = np.asarray(entry_rk, dtype=int).reshape(-1, 2)
                first = int(sum(v.size for v in lbg))
                variance_rows.append((first + np.arange(len(live)), rk[live, 0], rk[live, 1], scale[live]))
                g.append(ca.DM(scale[live]) * (var[live] - sig[live] * sig[live]))
                lbg.append(np.full(len(live), -np.inf))
                ubg.append(np.zeros(len(live)))
                for bnd, sign in ((lo, -1.0), (hi, 1.0)):
                    sel = np.flatnonzero(np.isfinite(bnd))
                    if sel.size:
                        g.append(mean[sel.tolist()] + sign * ca.DM(lam[sel]) * sig[sel.tolist()])
                        lbg.append(bnd[sel] if sign < 0 else np.full(sel.size, -np.inf))
                        ubg.append(np.full(sel.size, np.inf) if sign < 0 else bnd[sel])
            else:  # the mean inside the bounds and λ²V ≤ (b − E y)², as in the full PCE NLP
                g.append(mean)
                lbg.append(lo)
                ubg.append(hi)
                rk = np.asarray(entry_rk, dtype=int).reshape(-1, 2)
                for bnd in (lo, hi):
                    sel = np.flatnonzero(np.isfinite(bnd) & ~zero_var)
                    if fl and sel.size:
                        scale = cone_scale(bnd[sel])
                        first = int(sum(v.size for v in lbg))
                        variance_rows.append((first + np.arange(sel.size), rk[sel, 0], rk[sel, 1],
                                              scale * lam[sel] ** 2))
                        gap = ca.DM(bnd[sel]) - mean[sel.tolist()]
                        g.append(ca.DM(scale) * (ca.DM(lam[sel] ** 2) * var[sel.tolist()] - gap * gap))
                        lbg.append(np.full(sel.size, -np.inf))
                        ubg.append(np.zeros(sel.size))
            self._var_fun = ca.Function("chance_variance", [ca.vec(Z), p], [var])
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._variance_rows = tuple(np.concatenate(p_) for p_ in zip(*variance_rows, strict=True)) if variance_rows else None
        nlp = {"x": ca.vertcat(ca.vec(Z), sig), "p": p, "f": f, "g": ca.vertcat(*g)}
        derivatives = {}
        if fl and not use_sigma and not settings.casadi.get("expand", False):
            derivatives = self._derivatives(
                nlp, (xs, ss, us, ks, ds, ws), step_outputs, (Cm, full),
                (X_all[:, :N], S_all[:, :N], u, K, dist, ca.DM(W_tri[:, 1:])), (xN, S_all[:, N]),
                entry_rk, (lo, hi, zero_var) if mean_terms else None)
        if not fl and not mean_terms:
            ip = {"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes"}
        else:
            ip = dict(settings.ipopt_chance)
        ip.update(settings.ipopt)
        self.deadline = nlp_deadline(nlp)
        opts = {"print_time": False, "expand": False, "ipopt": ip, **derivatives, "iteration_callback": self.deadline}
        opts.update(settings.casadi)
        self.solver = nlpsol("stochtp_moment", nlp, opts)
        # the NLP and its written-out derivatives as handed to IPOPT (for other NLP solvers: see
        # benchmarks/bench_fatrop.py)
        self.nlp, self.nlp_derivatives = nlp, derivatives
        self.n_sigma = int(sig.numel())
        self.nz = nb * N + self.n_sigma

    def _derivatives(self, nlp, syms, step_outputs, term_data, stage_args, term_args, entry_rk, chance) -> dict:
        """``grad_f``, ``jac_g`` and ``hess_lag`` of the squared-form NLP, written out per step.

        Every constraint row and every cost term belongs to one step ``k`` (or to the terminal
        stage) and sees only that step's local variables ``v_k = (x̄(k), Σ(k), ū(k), K(k))``.
        So the derivatives are the SX derivatives of one step, mapped over the horizon, and
        scattered into the global sparse matrices by constant index maps (the local-to-global
        map is increasing, so local upper triangles land in the global upper triangle).  Against
        CasADi's MX algorithmic differentiation of the mapped step this evaluates the Jacobian and
        the Hessian about three times faster and spares the differentiation at build time.
        """
        import casadi as ca  # CasADi only for the NLP methods

        P, N = self.problem, self.N
        n, m = P.n, P.m
        nt, nr, nb = n * (n + 1) // 2, len(P.chance_rows), self.block
        xs, ss, us, ks, ds, ws = syms
        x_next, s_next, cost, ey, vy = step_outputs
        Cm, full = term_data
        v = ca.vertcat(xs, ss, us, ks)
        nl = int(v.numel())

        def squared(mean, var):  # the rows κ(λ²V − (b − E y)²) of every chance row and side
            out = []
            for side in ("lower", "upper"):
                for r, row in enumerate(P.chance_rows):
                    b = getattr(row, side)
                    if b is None:
                        out.append(ca.SX(0))
                        continue
                    kappa = float(cone_scale(b))
                    out.append(kappa * (row.tightening ** 2 * var[r] - (b - mean[r]) ** 2))
            return ca.vertcat(*out) if out else ca.SX(0, 1)

        go = ca.vertcat(x_next, s_next, ey, squared(ey, vy))  # one step's constraint outputs
        no = int(go.numel())
        xT, sT = ca.SX.sym("xT", n), ca.SX.sym("sT", nt)
        vT = ca.vertcat(xT, sT)
        ST = full(sT)
        costT = (ca.bilin(ca.DM(P.Qf), xT, xT) + ca.dot(ca.DM(P.qf), xT)
                 + ca.trace(ca.mtimes(ca.DM(P.Qf), ST)))
        eyT = ca.mtimes(Cm, xT)
        goT = ca.vertcat(eyT, squared(eyT, ca.sum2(ca.mtimes(Cm, ST) * Cm) if nr else ca.SX(0, 1)))
        noT = int(goT.numel())
        sigma, lam, lamT = ca.SX.sym("sigma"), ca.SX.sym("lam", no), ca.SX.sym("lamT", noT)

        def nonzeros(M):  # (rows, cols) of a sparse SX matrix and its nonzeros as a column
            r, c = M.sparsity().get_triplet()
            return np.asarray(r, dtype=int), np.asarray(c, dtype=int), ca.vertcat(*M.nonzeros())

        J, JT = ca.jacobian(go, v), ca.jacobian(goT, vT)
        H = ca.triu(ca.hessian(sigma * cost + ca.dot(lam, go), v)[0])
        HT = ca.triu(ca.hessian(sigma * costT + ca.dot(lamT, goT), vT)[0])
        (jr, jc, jv), (jrT, jcT, jvT) = nonzeros(J), nonzeros(JT)
        (hr, hc, hv), (hrT, hcT, hvT) = nonzeros(H), nonzeros(HT)
        ins = [xs, ss, us, ks, ds, ws]
        jac_step = ca.Function("jac_step", ins, [jv]).map(N)
        grad_step = ca.Function("grad_step", ins, [ca.gradient(cost, v)]).map(N)
        hess_step = ca.Function("hess_step", ins + [sigma, lam], [hv]).map(N)
        term_jac = ca.Function("term_jac", [xT, sT], [jvT])
        term_grad = ca.Function("term_grad", [xT, sT], [ca.gradient(costT, vT)])
        term_hess = ca.Function("term_hess", [xT, sT, sigma, lamT], [hvT])

        # global indices of the local variables (-1: the parameter x̄(0) or the data Σ(0))
        k = np.arange(N)[:, None]
        ox, os_ = m + m * n, m + m * n + n
        loc = np.hstack([np.where(k >= 1, (k - 1) * nb + ox + np.arange(n), -1),
                         np.where(k >= 1, (k - 1) * nb + os_ + np.arange(nt), -1),
                         k * nb + np.arange(m), k * nb + m + np.arange(m * n)])  # (N, nl)
        locT = np.concatenate([(N - 1) * nb + ox + np.arange(n), (N - 1) * nb + os_ + np.arange(nt)])

        # which (step, output) every row of g is, in the order g was built
        ng = int(nlp["g"].numel())
        grow = np.full((N, no), -1)
        growT = np.full(noT, -1)
        grow[:, :n] = k * n + np.arange(n)
        grow[:, n:n + nt] = n * N + k * nt + np.arange(nt)
        nxt = n * N + nt * N
        const_rows = np.concatenate([grow[:, :n].ravel(), grow[:, n:n + nt].ravel()])
        const_cols = np.concatenate([(k * nb + ox + np.arange(n)).ravel(), (k * nb + os_ + np.arange(nt)).ravel()])
        if chance is not None:
            lo, hi, zero_var = chance
            rk = np.asarray(entry_rk, dtype=int).reshape(-1, 2)
            blocks = [(np.arange(len(rk)), 0)]
            for j, bnd in enumerate((lo, hi)):
                blocks.append((np.flatnonzero(np.isfinite(bnd) & ~zero_var), nr * (1 + j)))
            for sel, first in blocks:
                r, kk = rk[sel, 0], rk[sel, 1]
                rows = nxt + np.arange(sel.size)
                inner = kk < N
                grow[kk[inner], n + nt + first + r[inner]] = rows[inner]
                growT[first + r[~inner]] = rows[~inner]
                nxt += sel.size
        if nxt != ng:
            raise AssertionError(f"moment NLP: {nxt} constraint rows mapped, {ng} built")
        nz = int(nlp["x"].numel())

        def scatter(shape, parts):
            """A CasADi sparse matrix from parts ``(rows, cols, source, index)``: the entry at
            ``(rows[i], cols[i])`` is ``source[index[i]]`` (``source`` an MX column)."""
            rows = np.concatenate([pt[0] for pt in parts])
            cols = np.concatenate([pt[1] for pt in parts])
            order = sp.csc_matrix((np.arange(1, rows.size + 1), (rows, cols)), shape=shape)
            if order.nnz != rows.size:
                raise AssertionError("moment NLP: two derivative entries at one position")
            order.sort_indices()
            sizes = [int(pt[2].numel()) for pt in parts]
            starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            flat = np.concatenate([pt[3] + st for pt, st in zip(parts, starts, strict=True)])[order.data - 1]
            # one constant selection matrix gathers every nonzero, in CSC order, from its source
            G = sp.csc_matrix((np.ones(flat.size), (np.arange(flat.size), flat)), shape=(flat.size, sum(sizes)))
            vals = ca.mtimes(to_casadi(G), ca.vertcat(*[pt[2] for pt in parts]))
            return ca.MX(ca.Sparsity(shape[0], shape[1], order.indptr.tolist(), order.indices.tolist()), vals)

        def stage(rows_local, cols_local, row_map, col_map, source):
            """Entries of a mapped per-step pattern: step k's entry e is ``source[k·nnz + e]``."""
            nnz = rows_local.size
            kk, e = np.repeat(np.arange(N), nnz), np.tile(np.arange(nnz), N)
            r, c = row_map[kk, rows_local[e]], col_map[kk, cols_local[e]]
            keep = (r >= 0) & (c >= 0)
            return r[keep], c[keep], source, (kk * nnz + e)[keep]

        def terminal(rows_local, cols_local, row_map, col_map, source):
            r, c = row_map[rows_local], col_map[cols_local]
            keep = (r >= 0) & (c >= 0)
            return r[keep], c[keep], source, np.flatnonzero(keep)

        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)

        def gather(row_map):  # Λ(o, k): the multiplier of step k's output o (0 if o is no row of g)
            idx = row_map.ravel()
            live = np.flatnonzero(idx >= 0)
            return to_casadi(sp.csc_matrix((np.ones(live.size), (live, idx[live])), shape=(idx.size, ng)))

        Lam = ca.reshape(ca.mtimes(gather(grow), lam_g), no, N)
        LamT = ca.mtimes(gather(growT[None, :]), lam_g)
        minus_one = ca.DM(np.full(const_rows.size, -1.0))  # the -x̄(k+1), -Σ(k+1) of the dynamics rows
        jac = scatter((ng, nz), [stage(jr, jc, grow, loc, ca.vec(jac_step(*stage_args))),
                                 terminal(jrT, jcT, growT, locT, term_jac(*term_args)),
                                 (const_rows, const_cols, minus_one, np.arange(const_rows.size))])
        hess = scatter((nz, nz), [stage(hr, hc, loc, loc, ca.vec(hess_step(*stage_args, lam_f, Lam))),
                                  terminal(hrT, hcT, locT, locT, term_hess(*term_args, lam_f, LamT))])
        grad = scatter((nz, 1), [stage(np.arange(nl), np.zeros(nl, dtype=int), loc, np.zeros((N, nl), dtype=int),
                                       ca.vec(grad_step(*stage_args))),
                                 terminal(np.arange(locT.size), np.zeros(locT.size, dtype=int), locT,
                                          np.zeros(1, dtype=int), term_grad(*term_args))])
        z_in, p_in = nlp["x"], nlp["p"]
        return {"grad_f": ca.Function("grad_f", [z_in, p_in], [nlp["f"], ca.densify(grad)]),
                "jac_g": ca.Function("jac_g", [z_in, p_in], [nlp["g"], jac]),
                "hess_lag": ca.Function("hess_lag", [z_in, p_in, lam_f, lam_g], [hess])}

    # -- initial guess -------------------------------------------------------------------------
    def _initial_guess(self):
        """Gains and covariances to start from: the unconstrained optimum (finite-horizon
        Riccati gains) where it keeps the covariance moderate, else a stabilising DARE gain
        (from ``K = 0`` an unstable ``A`` makes ``Σ`` overflow at long horizons)."""
        P, N, lf = self.problem, self.N, self.lifting
        n, m = P.n, P.m
        K0, Pm = stabilising_gains(P)
        self._stable_start = None
        self._dist = lf.noise_mean @ P.E.T
        self._Pm = Pm
        lbx = np.full((self.block, N), -np.inf)
        ubx = np.full((self.block, N), np.inf)
        if self.fluctuating:
            iu, ju = np.triu_indices(n)
            exact = riccati_pass(P.A, P.B, *P.fluctuation_weights, P.Qf, N)[0]
            stable = np.broadcast_to(K0, (N, m, n))
            S_exact, S_stable = self._propagate_covariance(exact), self._propagate_covariance(stable)
            size = lambda S: float(np.max(np.abs(S))) if np.all(np.isfinite(S)) else np.inf  # noqa: E731
            use_exact = size(S_exact) <= 100.0 * size(S_stable) + 1e-12
            self._K_guess = exact if use_exact else np.array(stable)
            self._S_guess = (S_exact if use_exact else S_stable)[:, iu, ju].T  # (nt, N): Σ(1..N)
            # the second start, if the first fails: the stabilising gain everywhere
            self._stable_start = (np.array(stable), S_stable[:, iu, ju].T) if use_exact else None
            if not np.any(self.W[0]):
                # Σ(0) = 0: K(0) acts on nothing; fix it rather than leave a free direction
                r = slice(m, m + m * n)
                lbx[r, 0] = ubx[r, 0] = self._K_guess[0].T.ravel()
            if self.n_chance or not use_exact:
                # the variances are ≥ 0 (Σ ⪰ 0): keeps the iterates out of the region where a
                # "negative variance" would pay (the reduced NLP is not convex).  Not needed when
                # the start is already the exact unconstrained optimum.
                diag = m + m * n + n + np.flatnonzero(iu == ju)
                lbx[diag, :] = 0.0
        self.lbx = np.concatenate([lbx.T.ravel(), np.zeros(self.n_sigma)])
        ub_sigma = np.full(self.n_sigma, np.inf)
        if self.n_sigma:
            ub_sigma[self._zero_var] = 0.0  # σ = 0 where the variance is structurally zero
        self.ubx = np.concatenate([ubx.T.ravel(), ub_sigma])

    def _propagate_covariance(self, K: np.ndarray) -> np.ndarray:
        """``Σ(k+1) = (A − BK(k)) Σ(k) (A − BK(k))' + W(k+1)``, ``k = 0..N-1``: shape ``(N, n, n)``."""
        P = self.problem
        return closed_loop_covariances(P.A[None] - np.matmul(P.B, K), self.W)[1:]

    def _guess(self, p: np.ndarray, start: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The initial point for mean ``p``: the mean guess with the gains and covariances of
        ``start`` (``(K, Σ upper triangles)``; the first choice of :meth:`_initial_guess` by default)."""
        P, N = self.problem, self.N
        n, m = P.n, P.m
        x, u = affine_riccati(P, self._dist, p, N)  # the unconstrained optimum of the mean
        huge = not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 100.0 * (1.0 + np.max(np.abs(p)))
        outside = 0.0 if huge else self._mean_outside(x, u)
        if huge or outside > 0:
            # its stabilised version, when the unconstrained mean blows up or leaves a chance bound:
            # a mean on the wrong side of a bound starts the squared form λ²V ≤ (b − E y)² on its
            # mirror branch (Example 1 at N = 6: 291 iterations from x̄ = 2, 4, …, 64, 8 from here)
            xs, us = affine_riccati(P, self._dist, p, N, Qf_extra=self._Pm)
            if huge or self._mean_outside(xs, us) < outside:
                x, u = xs, us
        Zg = np.empty((self.block, N))
        Zg[:m] = u.T
        if self.fluctuating:
            K_guess, S_guess = start if start is not None else (self._K_guess, self._S_guess)
            Zg[m:m + m * n] = K_guess.transpose(0, 2, 1).reshape(N, m * n).T  # column-major vec of K
            Zg[m + m * n:m + m * n + n] = x[1:].T
            Zg[m + m * n + n:] = S_guess
        else:
            Zg[m:m + n] = x[1:].T
        zg = Zg.T.ravel()
        if self.n_sigma:
            v = np.asarray(self._var_fun(zg, p)).ravel()
            zg = np.concatenate([zg, np.sqrt(np.maximum(v, 0.0)) * 1.01 + 1e-6])
        return zg

    def _mean_outside(self, x: np.ndarray, u: np.ndarray) -> float:
        """How far the chance-constrained outputs of a mean trajectory lie outside their bounds (summed)."""
        N, total = self.N, 0.0
        for row in self.problem.chance_rows:
            ks = np.array(list(row.steps(N)), dtype=int)
            y = x[ks] @ row.c + np.where(ks < N, u[np.minimum(ks, N - 1)] @ row.d, 0.0)
            if row.lower is not None:
                total += float(np.maximum(row.lower - y, 0.0).sum())
            if row.upper is not None:
                total += float(np.maximum(y - row.upper, 0.0).sum())
        return total

    # -- solving -----------------------------------------------------------------------------
    def solve(self, x0_mean: np.ndarray | None = None, warm: dict | None = None,
              deadline: float = math.inf) -> RawSolution:
        """Solve for the mean ``x0_mean`` of ``X(0)`` (the problem's by default).

        Every IPOPT run is recorded in the result's ``runs`` (form, start, status, iterations,
        seconds), in order: the squared form from the Riccati (or warm) start, from the stabilising
        gain, the σ form, and the squared form polished from the σ form's optimum.  ``deadline`` (a
        :func:`time.perf_counter` time) bounds them all: IPOPT stops at the first iteration after it
        (status ``"User_Requested_Stop"``), and no run starts after it.
        """
        lf = self.lifting
        p = lf.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
        args = {"p": p, "lbg": self.lbg, "ubg": self.ubg, "lbx": self.lbx, "ubx": self.ubx}
        if warm is not None and np.size(warm.get("x", ())) == self.nz:
            args.update({"x0": warm["x"], "lam_g0": warm["lam_g"], "lam_x0": warm["lam_x"]})
            start = "warm start"
        else:
            args["x0"] = self._guess(p)
            start = "unconstrained Riccati gains"
        form = "σ form" if self.std_variables else "squared form"
        runs: list[dict] = []

        def run(arguments, start):
            t_run = time.perf_counter()
            self.deadline.at = float(deadline)
            try:
                out = self.solver(**arguments)
            finally:
                self.deadline.at = math.inf
            st = self.solver.stats()
            runs.append({"form": form, "start": start, "status": st.get("return_status", "unknown"),
                         "iterations": iteration_count(st), "seconds": time.perf_counter() - t_run})
            # the gain check of a point IPOPT accepts (:meth:`gain_residual`): the reduced NLP is not
            # convex, and such a point can be a stationary point that is not the optimum
            residual = None
            if st.get("return_status") in SUCCESS_STATUSES:
                residual = self.gain_residual(np.asarray(out["x"]).ravel(), np.asarray(out["lam_g"]).ravel())
            return out, st, residual

        def optimal(residual) -> bool:  # IPOPT's success and the gain check: else the next start
            return residual is not None and residual <= self.settings.check.gain_tol

        t0 = time.perf_counter()
        out, st, residual = run(args, start)
        status = st.get("return_status", "unknown")
        iterations = iteration_count(st)
        first, first_stats, first_residual = out, dict(st), residual
        caller_limit = status in _LIMITS and (_LIMITS[status] is None or _LIMITS[status] in self.settings.ipopt)

        def late() -> bool:
            return time.perf_counter() > deadline

        if (not optimal(residual) and not caller_limit and not late() and self.n_chance and self.fluctuating
                and not self.std_variables):
            if self._stable_start is not None:
                # the same NLP from the stabilising gain (the reduced NLP is not convex: from the
                # unconstrained Riccati gains IPOPT can end in a local minimum of the infeasibility)
                retry = {**args, "x0": self._guess(p, self._stable_start)}
                retry.pop("lam_g0", None), retry.pop("lam_x0", None)
                out, st, residual = run(retry, "stabilising gain")
                iterations += iteration_count(st)
                if optimal(residual) or late():
                    return self._raw(out, st, p, t0, iterations=iterations, runs=runs, residual=residual)
            if self._fallback is None:
                self._fallback = MomentTranscription(self.problem, self.N, lifting=self.lifting,
                                                     settings=self.settings, std_variables=True)
            raw = self._fallback.solve(x0_mean, warm=warm, deadline=deadline)
            runs.extend(raw.runs or [])
            raw.iterations += iterations
            raw.build_s = self.build_s
            if raw.status == "User_Requested_Stop" or (raw.status in SUCCESS_STATUSES and late()):
                # the deadline stopped the σ form, or leaves no time to polish its optimum
                raw.solve_s = time.perf_counter() - t0
                raw.runs = runs
                return raw
            if raw.status in SUCCESS_STATUSES:
                # polish: the squared form from the σ form's optimum (on the right branch of the
                # cone) is the more accurate of the two
                args["x0"] = raw.warm["x"][:self.nz]
                args.pop("lam_g0", None), args.pop("lam_x0", None)
                out, st, residual = run(args, "σ form's optimum")
                if optimal(residual):
                    return self._raw(out, st, p, t0, iterations=raw.iterations + iteration_count(st), runs=runs,
                                     residual=residual)
                raw.solve_s = time.perf_counter() - t0  # includes building the fallback
                raw.runs = runs
                return raw
            # both forms failed: report the squared form's failure
            out, st, residual = first, first_stats, first_residual
        return self._raw(out, st, p, t0, iterations=iterations, runs=runs, residual=residual)

    def _raw(self, out, st, p, t0, iterations, runs=None, residual: float | None = None) -> RawSolution:
        zopt = np.asarray(out["x"]).ravel()
        lam_g = np.asarray(out["lam_g"]).ravel()
        law = self.feedback_law(zopt, p)
        if residual is None:
            residual = self.gain_residual(zopt, lam_g)
        return RawSolution(X=None, U=None, feedback=law, status=st.get("return_status", "unknown"), iterations=iterations,
                           solve_s=time.perf_counter() - t0, build_s=self.build_s, objective=float(out["f"]),
                           warm={"x": zopt, "lam_g": lam_g, "lam_x": np.asarray(out["lam_x"]).ravel()},
                           gain_residual=residual, runs=runs)

    def gains(self, z: np.ndarray) -> np.ndarray:
        """The gains ``K(k)`` of a decision vector, shape ``(N, m, n)``."""
        n, m, N = self.problem.n, self.problem.m, self.N
        Zm = z[:N * self.block].reshape(N, self.block)
        if not self.fluctuating:
            return np.zeros((N, m, n))
        return Zm[:, m:m + m * n].reshape(N, n, m).transpose(0, 2, 1)

    def covariances(self, z: np.ndarray) -> np.ndarray:
        """The state covariances ``Σ(k)``, ``k = 0..N``, of a decision vector, shape ``(N+1, n, n)``."""
        n, m, N = self.problem.n, self.problem.m, self.N
        out = np.empty((N + 1, n, n))
        out[0] = self.W[0]
        if not self.fluctuating:
            out[1:] = 0.0
            return out
        iu, ju = np.triu_indices(n)
        tri = z[:N * self.block].reshape(N, self.block)[:, m + m * n + n:]
        out[1:, iu, ju] = tri
        out[1:, ju, iu] = tri
        return out

    def gain_residual(self, z: np.ndarray, lam_g: np.ndarray) -> float:
        """How far the gains of a KKT point of this (non-convex) reduced NLP are from the optimal
        gains of the full, convex, PCE problem at the same chance-constraint multipliers.

        At the full problem's optimum every fluctuation obeys one LQ problem whose weights are the
        fluctuation weights plus ``μ κ λ² (c, d)(c, d)'`` for each squared cone row ``κ(λ²V − gap²) ≤ 0``
        with multiplier ``μ`` (``μ κ (c, d)(c, d)'`` for a row ``κ(V − σ²) ≤ 0`` of the σ form; the
        structural fact in the module docstring); its Riccati gains ``K_μ(k)`` must act like
        ``K(k)`` on the covariance.  Returns ``max_k ‖(K − K_μ) Σ^½‖ / max_k ‖K_μ Σ^½‖`` (Frobenius):
        zero at the full optimum, of the order of IPOPT's tolerance in practice; a stationary point
        of the reduced NLP that is not the full optimum shows a larger value.
        """
        P, N = self.problem, self.N
        n, m = P.n, P.m
        if not self.fluctuating:
            return 0.0
        W = np.zeros((N + 1, n + m, n + m))  # extra weights on (x, u) per step
        if self._variance_rows is not None:
            rows, r, k, factor = self._variance_rows
            mu = np.maximum(np.asarray(lam_g, dtype=float)[rows], 0.0)
            live = np.flatnonzero(mu)
            cd = np.array([np.concatenate([row.c, row.d]) for row in P.chance_rows])[r[live]]
            cd[k[live] == N, n:] = 0.0  # no input at the last step
            np.add.at(W, k[live], (mu[live] * factor[live])[:, None, None] * np.einsum("ji,jl->jil", cd, cd))
        Qt, Rt, St = P.fluctuation_weights
        K, Sig = self.gains(z), self.covariances(z)
        K_mu = riccati_pass(P.A, P.B, Qt + W[:N, :n, :n], Rt + W[:N, n:, n:], St + W[:N, :n, n:],
                            P.Qf + W[N, :n, :n], N)[0]
        D = K - K_mu

        def size(M):  # max over the steps of ‖M(k) Σ(k)^½‖_F
            return float(np.sqrt(max(np.einsum("kij,kjl,kil->k", M, Sig[:N], M).max(initial=0.0), 0.0)))

        err, scale = size(D), size(K_mu)
        return err / scale if scale > 0 else err

    def feedback_law(self, z: np.ndarray, x0_mean: np.ndarray) -> FeedbackLaw:
        """The policy of the point ``z``: its means and gains."""
        n, m, N = self.problem.n, self.problem.m, self.N
        Zm = z[:N * self.block].reshape(N, self.block)
        u_mean = Zm[:, :m].copy()
        off = m + (m * n if self.fluctuating else 0)
        x_mean = np.vstack([np.asarray(x0_mean, dtype=float)[None, :], Zm[:, off:off + n]])
        return FeedbackLaw(K=self.gains(z), x_mean=x_mean, u_mean=u_mean)

    def coefficients(self, z: np.ndarray, x0_mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coefficient arrays: the mean from ``z``, every fluctuation propagated through
        ``A − B K(k)``."""
        return self.feedback_law(z, x0_mean).coefficients(self.problem, self.lifting)
