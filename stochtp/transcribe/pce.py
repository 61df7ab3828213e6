"""The full causal PCE transcription: one CasADi NLP per horizon, solved by IPOPT.

The sparse matrices of :class:`~stochtp.transcribe.causal.CausalQP` become an NLP whose
chance constraints are in the smooth squared form ``m ≤ b`` and ``λ² v − (b − m)² ≤ 0``
(``v = Σ_b r_b²``).  That form is degenerate at the apex of the cone (``v → 0`` on the
bound: its gradient vanishes), so :mod:`stochtp.transcribe.conic` is the reference path
for chance-constrained problems; this NLP stays for comparison and warm-started re-solves.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from ..errors import ProblemError
from ..lifting import Lifting
from ..problem import StochasticLQ
from ..settings import Settings, resolve_settings
from .base import RawSolution, cone_scale, iteration_count
from .causal import CausalQP

if TYPE_CHECKING:
    import casadi as ca

    from .deadline import Deadline

__all__ = ["PCETranscription", "RawSolution", "cone_scale", "iteration_count", "to_casadi"]


def to_casadi(M: sp.spmatrix) -> ca.DM:
    """A scipy sparse matrix as a CasADi sparse ``DM`` (structure kept)."""
    import casadi as ca  # CasADi only for the NLP methods

    M = sp.csc_matrix(M)
    M.sort_indices()
    sparsity = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.astype(np.int64).tolist(),
                           M.indices.astype(np.int64).tolist())
    # through a list: several times faster than handing CasADi the numpy array
    return ca.DM(sparsity, ca.DM(M.data.tolist()))


def nlp_deadline(nlp: dict) -> Deadline:
    """The :class:`~stochtp.transcribe.deadline.Deadline` callback of an NLP ``{"x", "p", "g", ...}``."""
    from .deadline import Deadline  # CasADi only for the NLP methods

    size = lambda key: int(nlp[key].numel()) if key in nlp else 0  # noqa: E731
    return Deadline(size("x"), size("g"), size("p"))


def nlpsol(name: str, nlp: dict, options: dict):
    """``casadi.nlpsol(name, "ipopt", nlp, options)``; options CasADi refuses while building the
    solver (a value of the wrong type: the names are checked before) are a
    :class:`~stochtp.ProblemError`."""
    import casadi as ca  # CasADi only for the NLP methods

    try:
        return ca.nlpsol(name, "ipopt", nlp, options)
    except RuntimeError as exc:
        text = str(exc)
        if any(s in text for s in ("type mismatch", "Unknown option", "No such IPOPT option")):
            detail = " ".join(line.strip() for line in text.splitlines() if line.strip())
            raise ProblemError(f"settings: CasADi refused the options of the NLP ({detail})") from None
        raise


class PCETranscription(CausalQP):
    """The causal PCE NLP of one problem and horizon, built once and re-solvable.

    Parameters
    ----------
    problem : StochasticLQ
    N : int
    settings : Settings, optional
        Where the IPOPT options (``ipopt``, and ``ipopt_chance`` with chance constraints) and the
        CasADi options (``casadi``) come from; the defaults when omitted.
    """

    def __init__(self, problem: StochasticLQ, N: int, *, lifting: Lifting | None = None,
                 settings: Settings | None = None):
        t0 = time.perf_counter()
        super().__init__(problem, N, lifting=lifting)
        self.settings = resolve_settings(settings)
        self._build_solver(self.settings)
        self.build_s = time.perf_counter() - t0

    # -- the CasADi NLP ----------------------------------------------------------------------
    def _build_solver(self, settings: Settings):
        """The NLP with its derivatives written out from the sparse matrices (no AD):

        * ``∇f = H z + c + C_p p``;
        * the Jacobian is ``A_eq`` and ``M`` (constant) and, for an SOC row
          ``s_i = κ_i (λ_i² v_i − (b_i − m_i)²)``, ``∇s_i = 2κ_i (λ_i² Σ_b r_b ∇r_b + (b_i − m_i) ∇m_i)``;
        * the Hessian of the Lagrangian is ``σ H + 2 R' diag(S'(μ∘κ∘λ²)) R − 2 M' diag(μ∘κ) M``.
        """
        import casadi as ca  # CasADi only for the NLP methods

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
            for gid, (row, _) in enumerate(self.groups):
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
        ip = {"mumps_pivot_order": 0}  # AMD: measured faster on these banded KKT systems with dense rows
        if not self.groups:
            # an equality-constrained convex QP: one Newton step from any multipliers solves it, so
            # IPOPT's least-squares estimate of the initial multipliers (a factorisation) is skipped
            ip.update({"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes",
                       "constr_mult_init_max": 0.0})
        else:
            ip.update({"jac_c_constant": "yes", **settings.ipopt_chance})
        ip.update(settings.ipopt)
        self.deadline = nlp_deadline(nlp)
        opts = {"print_time": False, "ipopt": ip, "grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag,
                "iteration_callback": self.deadline}
        opts.update(settings.casadi)
        self.solver = nlpsol("stochtp_pce", nlp, opts)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)

    # -- solving -----------------------------------------------------------------------------
    def solve(self, x0_mean: np.ndarray | None = None, warm: dict | None = None,
              deadline: float = math.inf) -> RawSolution:
        """Solve for the mean ``x0_mean`` of ``X(0)`` (the problem's by default); IPOPT stops at the
        first iteration after ``deadline`` (a :func:`time.perf_counter` time), status
        ``"User_Requested_Stop"``."""
        lf = self.lifting
        p = lf.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
        args = {"p": p, "lbg": self.lbg, "ubg": self.ubg, "x0": 0.0}
        if warm is not None:
            args.update({"x0": warm["x"], "lam_g0": warm["lam_g"], "lam_x0": warm["lam_x"]})
        t0 = time.perf_counter()
        self.deadline.at = float(deadline)
        try:
            out = self.solver(**args)
        finally:
            self.deadline.at = math.inf
        solve_s = time.perf_counter() - t0
        st = self.solver.stats()
        zopt = np.asarray(out["x"]).ravel()
        X, U = self.coefficients(zopt, p)
        return RawSolution(X=X, U=U, status=st.get("return_status", "unknown"),
                           iterations=iteration_count(st), solve_s=solve_s, build_s=self.build_s,
                           objective=float(out["f"]),
                           warm={"x": zopt, "lam_g": np.asarray(out["lam_g"]).ravel(),
                                 "lam_x": np.asarray(out["lam_x"]).ravel()})
