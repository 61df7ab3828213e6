"""The causal PCE problem as the convex second-order cone program it is, solved by Clarabel.

From the sparse matrices of :class:`~stochtp.transcribe.causal.CausalQP`, in Clarabel's
standard form ``min ½ z'Pz + q'z`` s.t. ``A z + s = b``, ``s ∈ K``:

* the lifted dynamics ``A_eq z = b_eq + B_p p`` are a zero cone;
* each side of each tightened chance constraint at each step (a *group*) is one
  second-order cone ``λ‖r‖ ≤ b − m`` (upper side) or ``λ‖r‖ ≤ m − b`` (lower side), with
  ``m = M z + m_0 + M_p p`` the mean and ``r = R z + r_0`` the fluctuation outputs of the
  group; a group without fluctuations (nothing born yet) is a linear inequality.

No squared form, so the apex ``r = 0`` of a cone is an ordinary point of the interior-point
method, and the solver's answer comes with a certificate: an optimal primal-dual pair, a
primal infeasibility certificate (a Farkas vector ``y ∈ K*`` with ``A'y = 0``, ``b'y < 0``,
checked here in numpy before it is believed) or a dual one (unboundedness).

``soft=ρ`` (closed-loop MPC from a measured state that leaves no feasible point) adds a
slack ``t ≥ 0`` to every cone, ``λ‖r‖ ≤ b − m + t``, and the exact penalty ``ρ·Σ t`` to the
cost: for ``ρ`` above the largest cone multiplier the soft problem has the hard one's optimum
whenever that exists (an exact ℓ1 penalty).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import Certificate, ProblemError
from ..lifting import Lifting
from ..lq import clarabel_settings, solve_clarabel
from ..problem import StochasticLQ
from ..settings import Settings, resolve_settings
from .base import RawSolution
from .causal import CausalQP

__all__ = ["ConicTranscription", "Certificate"]


class ConicTranscription(CausalQP):
    """The causal PCE SOCP of one problem and horizon, built once and re-solvable.

    Parameters
    ----------
    problem : StochasticLQ
    N : int
    lifting : Lifting, optional
    soft : float, optional
        Exact-penalty weight of softened chance constraints (see the module notes).
    settings : Settings, optional
        Where the Clarabel settings come from (``clarabel``, e.g. ``Settings(clarabel={"verbose": True})``);
        the defaults when omitted.

    Examples
    --------
    >>> import stochtp as st
    >>> from stochtp.transcribe.conic import ConicTranscription
    >>> raw = ConicTranscription(st.examples.scalar_noise(), 10).solve()
    >>> raw.status
    'Solved'
    """

    def __init__(self, problem: StochasticLQ, N: int, *, lifting: Lifting | None = None,
                 soft: float | None = None, settings: Settings | None = None):
        t0 = time.perf_counter()
        super().__init__(problem, N, lifting=lifting)
        self.settings = resolve_settings(settings)
        self.clarabel = clarabel_settings(self.settings.clarabel, base=None, argname="Settings.clarabel")
        if soft is not None and not (np.isfinite(soft) and soft > 0):
            raise ProblemError(f"soft: expected a positive penalty weight, got {soft!r}")
        self.soft = soft
        self._cones()
        self.build_s = time.perf_counter() - t0

    # -- the conic form ----------------------------------------------------------------------
    def _cones(self):
        """``A``, ``b = b_0 + B_p p`` and the cones.

        Every group with fluctuations gets one spread variable ``t_g`` and one cone
        ``t_g ≥ λ‖r_g‖``; its sides are then linear, ``m + t_g ≤ b_hi`` and ``m − t_g ≥ b_lo``
        (a two-sided constraint shares its cone between its sides).  Rows: the dynamics (zero
        cone), the sides (nonnegative cone, one row each, with the slack ``−t`` of ``soft``),
        the slacks ``t ≥ 0`` (``soft`` only), then the second-order cones.
        """
        nz = self.nz
        lo, hi = self.bounds()
        ng = len(self.groups)
        lam = np.array([row.tightening for row, _ in self.groups])
        grp = self.group_rows
        order = np.argsort(grp, kind="stable")
        counts = np.bincount(grp, minlength=ng) if ng else np.zeros(0, int)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]]) if ng else np.zeros(0, int)
        spread = np.flatnonzero(counts > 0)  # groups with a spread variable
        t_col = np.full(ng, -1)
        t_col[spread] = nz + np.arange(spread.size)
        sides = []  # (group, σ, bound): σ(b − m) − t_g ≥ 0
        for g in range(ng):
            if np.isfinite(hi[g]):
                sides.append((g, 1.0, hi[g]))
            if np.isfinite(lo[g]):
                sides.append((g, -1.0, lo[g]))
        self.sides = sides
        n_t = spread.size
        n_soft = len(sides) if self.soft is not None else 0
        self.soft_col = nz + n_t
        nvar = nz + n_t + n_soft
        n = self.problem.n
        neq = self.Aeq.shape[0]
        # dynamics:  A_eq z + s = b_eq + B_p p,  s = 0
        blocks = [sp.hstack([self.Aeq, sp.csc_matrix((neq, n_t + n_soft))], format="csr")]
        b0, bp = [self.beq], [sp.csr_matrix(self.Bp)]
        # sides:  σ M_g z + t_g − soft_i + s = σ(b − m_0 − M_p p),  s ≥ 0
        ns = len(sides)
        if ns:
            gi = np.array([g for g, _, _ in sides])
            sig = np.array([sg for _, sg, _ in sides])
            bnd = np.array([bd for _, _, bd in sides])
            rows = sp.diags(sig) @ self.M.tocsr()[gi]
            extra = sp.lil_matrix((ns, n_t + n_soft))
            for i, g in enumerate(gi):
                if t_col[g] >= 0:
                    extra[i, t_col[g] - nz] = 1.0
                if n_soft:
                    extra[i, n_t + i] = -1.0
            blocks.append(sp.hstack([rows, extra.tocsr()], format="csr"))
            b0.append(sig * (bnd - self.m0[gi]))
            bp.append(sp.csr_matrix(-(sp.diags(sig) @ self.Mp.tocsr()[gi])))
        if n_soft:  # slacks:  −soft + s = 0,  s ≥ 0
            blocks.append(sp.hstack([sp.csr_matrix((n_soft, nz + n_t)), -sp.identity(n_soft)], format="csr"))
            b0.append(np.zeros(n_soft))
            bp.append(sp.csr_matrix((n_soft, n)))
        # cones:  [−t_g; −λ R_g z] + s = [0; λ r_0],  s ∈ SOC
        R = self.R.tocsr()
        dims = []
        for g in spread:
            r_rows = order[first[g]:first[g] + counts[g]]
            head = sp.csr_matrix(([-1.0], ([0], [t_col[g]])), shape=(1, nvar))
            body = sp.hstack([-lam[g] * R[r_rows], sp.csr_matrix((r_rows.size, n_t + n_soft))], format="csr")
            blocks += [head, body]
            b0 += [np.zeros(1), lam[g] * self.r0[r_rows]]
            bp.append(sp.csr_matrix((1 + r_rows.size, n)))
            dims.append(1 + r_rows.size)
        self.A = sp.vstack(blocks, format="csc")
        self.b0 = np.concatenate(b0)
        self.bp = sp.vstack(bp, format="csr")
        cones = [("zero", neq)]
        if ns + n_soft:
            cones.append(("nonnegative", ns + n_soft))
        cones += [("soc", d) for d in dims]
        self.cone_list = cones
        self.side_rows = neq + np.arange(ns)  # the row of each side (its multiplier, its certificate weight)
        self.cone_start = neq + ns + n_soft + np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(int) \
            if dims else np.zeros(0, int)
        self.cone_size = np.asarray(dims, dtype=int)
        P = sp.triu(self.H, format="csc")
        self.P = sp.block_diag([P, sp.csc_matrix((n_t + n_soft, n_t + n_soft))], format="csc")
        self.nvar = nvar

    def _q(self, p: np.ndarray) -> np.ndarray:
        q = self.c + self.Cp @ p
        if self.soft is not None:
            q = np.concatenate([q, np.zeros(self.soft_col - self.nz), np.full(len(self.sides), float(self.soft))])
        else:
            q = np.concatenate([q, np.zeros(self.nvar - self.nz)])
        return q

    # -- solving -----------------------------------------------------------------------------
    def solve(self, x0_mean: np.ndarray | None = None, cost_scale: float = 1.0,
              time_limit: float | None = None) -> RawSolution:
        """Solve for the mean ``x0_mean`` of ``X(0)`` (the problem's by default).

        ``cost_scale`` divides the objective handed to Clarabel (the returned objective is in the
        problem's units): Clarabel's gap tolerances are absolute for objectives below one, so an
        objective scaled to order one makes them relative to the cost.  ``time_limit`` (seconds)
        is Clarabel's ``time_limit`` for this solve (the smaller of it and the settings' one);
        Clarabel tests it between iterations, after its setup and first factorisation, and stops
        with status ``"MaxTime"``.
        """
        if not (np.isfinite(cost_scale) and cost_scale > 0):
            raise ProblemError(f"cost_scale: expected a positive number, got {cost_scale!r}")
        settings = self.clarabel
        if time_limit is not None:
            if not time_limit > 0:
                raise ProblemError(f"time_limit: expected a positive number of seconds, got {time_limit!r}")
            limit = min(float(time_limit), float(self.settings.clarabel.get("time_limit", np.inf)))
            settings = clarabel_settings({**self.settings.clarabel, "time_limit": limit}, base=None,
                                         argname="Settings.clarabel")
        lf = self.lifting
        p = lf.initial[:, 0] if x0_mean is None else np.asarray(x0_mean, dtype=float)
        b = self.b0 + self.bp @ p
        q = self._q(p) / cost_scale
        t0 = time.perf_counter()
        # a new Clarabel solver per solve: an updated one (same KKT structure, new q and b) saves
        # ~30 % but its answer then depends, at the level of rounding, on the solves before it, and
        # closed-loop runs must not depend on which worker ran them
        P = self.P if cost_scale == 1.0 else self.P / cost_scale
        out = solve_clarabel(P, q, self.A, b, self.cone_list, settings)
        solve_s = time.perf_counter() - t0
        status, z, y = out.status, out.x, out.z
        X, U = self.coefficients(z[:self.nz], p)
        infeasible = status in ("PrimalInfeasible", "AlmostPrimalInfeasible")
        return RawSolution(X=X, U=U, status=status, iterations=out.iterations, solve_s=solve_s,
                           build_s=self.build_s, objective=out.objective * cost_scale,
                           certificate=self.certificate(y, b) if infeasible else None,
                           slack=z[self.soft_col:] if self.soft is not None else None)

    def constraint_slacks(self, slack: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(largest, total)``: the largest slack and the sum of the slacks of each chance constraint
        (one entry per ``problem.chance``, over its steps and sides), from the slacks of a softened
        solve (``RawSolution.slack``, one per side of a cone; a negative rounding residue counts as 0)."""
        if self.soft is None:
            raise ProblemError("constraint_slacks: this transcription is not softened (soft=None)")
        slack = np.asarray(slack, dtype=float)
        if slack.shape != (len(self.sides),):
            raise ProblemError(f"slack: expected one slack per cone side, shape ({len(self.sides)},), "
                               f"got {slack.shape}")
        rows = len(self.problem.chance_rows)
        largest, total = np.zeros(rows), np.zeros(rows)
        for (group, _, _), t in zip(self.sides, np.maximum(slack, 0.0), strict=True):
            i = self.groups[group][0].index
            largest[i] = max(largest[i], t)
            total[i] += t
        return largest, total

    def certificate(self, y: np.ndarray, b: np.ndarray) -> Certificate | None:
        """Check a Farkas vector ``y`` (``y ∈ K*``, ``A'y ≈ 0``, ``b'y < 0``) in numpy and reduce it
        to the cone it weighs most; ``None`` when ``y`` is no certificate.

        Every cone here is self-dual, so ``y ∈ K*`` is ``y`` in the same cones.  Membership is
        relative to ``‖y‖∞``; ``A'y`` is judged against ``max |A|'|y|``, the size of its terms.
        """
        if not len(self.sides) or not np.all(np.isfinite(y)):
            return None
        ysize = float(np.abs(y).max())
        if ysize == 0 or self.soft is not None:
            return None
        y = y / ysize
        tol = 1e-7
        nonneg = y[self.side_rows]
        if np.any(nonneg < -tol):
            return None
        for start, size in zip(self.cone_start, self.cone_size, strict=True):
            blk = y[start:start + size]
            if np.linalg.norm(blk[1:]) > blk[0] + tol:
                return None
        weights = np.clip(nonneg, 0.0, None)
        size = float((abs(self.A).T @ np.abs(y)).max(initial=0.0))
        residual = float(np.abs(self.A.T @ y).max(initial=0.0)) / max(size, 1e-300)
        gap = float(b @ y) / max(float(np.abs(b).max()), 1e-300)
        if not (gap < 0 and residual < 1e-6 and weights.sum() > 0):
            return None
        i = int(np.argmax(weights))
        g, sig, _ = self.sides[i]
        row, k = self.groups[g]
        return Certificate(constraint=row.index, side="upper" if sig > 0 else "lower", step=int(k),
                           weight=float(weights[i] / weights.sum()), label=row.label, residual=residual,
                           gap=gap / max(float(np.abs(y).sum()), 1e-300))
