"""The causal PCE SOCP of one problem and horizon as per-step coefficient arrays and linear maps.

Variables are the causal input coefficients only: ``U_k`` (m × L_k) at step ``k`` holds ``u_b(k)`` for
the ``L_k`` basis functions born at or before ``k`` (the mean first), and the spread ``t_g`` of every
cone.  The states are not variables: ``X_k = simulate(U, τ)`` follows the lifted dynamics exactly,
``X_{k+1}[:, :L_k] = A X_k + B U_k`` with the basis functions born at ``k + 1`` entering at their
fixed coefficient (theory, "the causal basis"), so no equality constraint is left to a tolerance
however unstable ``A`` is.  Every data term (the births, the mean of ``X(0)``, the noise mean, the
bounds, the linear costs) is multiplied by the homogenising ``τ`` of the embedding.

The conic form (theory, "the conic form"), in Clarabel's convention ``A v + s = b τ``, ``s ∈ K``:

* one second-order cone per group ``g`` (a chance row at a step) with born fluctuations:
  ``s_g = (t_g, λ_g r_g)``, ``r_g`` the fluctuation outputs ``c'x_b(k) + d'u_b(k)``, ``b ≥ 1``;
* one nonnegative row per side: ``τ b_hi − ȳ_g − t_g`` (upper), ``ȳ_g − t_g − τ b_lo`` (lower),
  ``ȳ_g`` the mean output (``t_g`` absent where the group has no cone).

Cone bodies are stored flat, the cones ordered by step and, within a step, by group; the bodies of
one step's cones have one length (the basis functions born before it), so each step's block is a
``(cones, L_k − 1)`` view.
"""

from __future__ import annotations

import numpy as np

from ...lifting import Lifting, lift
from ...problem import StochasticLQ

__all__ = ["SOCPData"]


class SOCPData:
    """The SOCP of ``problem`` over ``N`` steps in the per-step layout (see the module notes).

    Parameters
    ----------
    problem : StochasticLQ
    N : int
    lifting : Lifting, optional
    x0_mean : (n,) array, optional
        Replaces the mean of ``X(0)``.
    cost_scale : float
        The cost is divided by it (:meth:`cost_terms` returns the divided cost).
    """

    def __init__(self, problem: StochasticLQ, N: int, lifting: Lifting | None = None, *,
                 x0_mean: np.ndarray | None = None, cost_scale: float = 1.0):
        P = problem
        self.problem, self.N = P, N
        self.lifting = lf = lifting if lifting is not None else lift(P, N)
        self.n, self.m = n, m = P.n, P.m
        self.A, self.B = np.asarray(P.A, float), np.asarray(P.B, float)
        self.Lk = np.array([lf.alive(k) for k in range(N + 1)], dtype=int)
        self.initial = np.array(lf.initial, dtype=float)
        if x0_mean is not None:
            self.initial[:, 0] = np.asarray(x0_mean, dtype=float)
        self.dist = lf.noise_mean @ P.E.T  # (N, n): E·E[W(k)], entering the mean
        # inputs pre-stabilised, u = ũ − K̄x with K̄ a stabilising DARE gain: the variables are ũ, so
        # that states simulated from them do not grow like |λ_max(A)|^k (an invertible change of
        # variables: weights, linear terms and output rows transformed alike)
        from ..feedback import stabilising_gains

        Kbar = np.asarray(stabilising_gains(P)[0], dtype=float)
        self.Kbar = Kbar
        self.A = self.A - self.B @ Kbar

        def transformed(Q, R, S):
            return Q - S @ Kbar - Kbar.T @ S.T + Kbar.T @ R @ Kbar, R, S - Kbar.T @ R

        # the cost divided by cost_scale (an objective of order one: the embedding's τ then stays of order one)
        c = 1.0 / float(cost_scale)
        self.cost_scale = float(cost_scale)
        self.mean_weights = tuple(c * W for W in transformed(P.Q, P.R, P.S))
        self.fluct_weights = tuple(c * W for W in transformed(*P.fluctuation_weights))
        self.q_lin, self.r_lin, self.qf_lin = c * (P.q - Kbar.T @ P.r), c * P.r, c * P.qf
        self.Qf = c * P.Qf
        # per-step offsets of the flat arrays: inputs (m × L_k, k < N), states (n × L_k, k ≤ N)
        self.Lk = self.Lk.astype(np.int64)
        self.u_off = np.concatenate([[0], np.cumsum(m * self.Lk[:N])]).astype(np.int64)
        self.x_off = np.concatenate([[0], np.cumsum(n * self.Lk)]).astype(np.int64)
        self._groups()

    # -- layout ------------------------------------------------------------------------------
    def _groups(self):
        """Groups (chance row × step, in the order of :class:`~stochtp.transcribe.causal.CausalQP`),
        their cones and sides."""
        P, N = self.problem, self.N
        g_row, g_step = [], []
        for j, row in enumerate(P.chance_rows):
            for k in row.steps(N):
                if k == 0 and not row.involves_input:
                    continue  # fixed data: checked before solving
                g_row.append(j)
                g_step.append(k)
        rows = P.chance_rows
        self.g_row = np.array(g_row, dtype=int)
        self.g_step = np.array(g_step, dtype=int)
        G = self.G = self.g_row.size
        self.g_c = np.array([rows[j].c for j in g_row], dtype=float).reshape(G, self.n)
        self.g_d = np.array([rows[j].d for j in g_row], dtype=float).reshape(G, self.m)
        self.g_c_problem = self.g_c  # the rows of the problem's own inputs u
        self.g_c = self.g_c - self.g_d @ self.Kbar  # c'x + d'u = (c − K̄'d)'x + d'ũ
        self.g_lam = np.array([rows[j].tightening for j in g_row], dtype=float)
        self.g_has_cone = self.Lk[self.g_step] > 1
        # the groups of each step, and the cones ordered by (step, group)
        self.at_step = [np.flatnonzero(self.g_step == k) for k in range(N + 1)]
        order = np.concatenate(self.at_step) if G else np.zeros(0, int)
        self.grp_idx = order.astype(np.int64)  # the groups by step, step k's at grp_ptr[k]:grp_ptr[k + 1]
        self.grp_ptr = np.concatenate([[0], np.cumsum([a.size for a in self.at_step])]).astype(np.int64)
        cone_groups = order[self.g_has_cone[order]]
        self.cone_group = cone_groups
        self.C = cone_groups.size
        self.cone_of_group = np.full(G, -1)
        self.cone_of_group[cone_groups] = np.arange(self.C)
        self.cone_len = self.Lk[self.g_step[cone_groups]] - 1
        self.cone_start = np.concatenate([[0], np.cumsum(self.cone_len)[:-1]]).astype(int) if self.C else \
            np.zeros(0, int)
        self.body_size = int(self.cone_len.sum())
        self.cone_lam = self.g_lam[cone_groups]
        # per step: the cone block of the flat bodies (start, count, length)
        self.step_cones = []
        for k in range(N + 1):
            cones = self.cone_of_group[self.at_step[k]]
            cones = cones[cones >= 0]
            if cones.size:
                self.step_cones.append((int(self.cone_start[cones[0]]), cones.size, int(self.Lk[k] - 1), cones))
            else:
                self.step_cones.append(None)
        # sides: (group, sign, bound); σ = +1 upper (τ b − ȳ − t ≥ 0), −1 lower (ȳ − t − τ b ≥ 0)
        s_group, s_sign, s_bound = [], [], []
        for g, j in enumerate(g_row):
            for name, bound in rows[j].sides:
                s_group.append(g)
                s_sign.append(1.0 if name == "upper" else -1.0)
                s_bound.append(float(bound))
        self.side_group = np.array(s_group, dtype=int)
        self.side_sign = np.array(s_sign)
        self.side_bound = np.array(s_bound)
        self.S = self.side_group.size
        self.side_cone = self.cone_of_group[self.side_group]  # −1: no spread on that side
        self._outputs_args = (np.ascontiguousarray(self.g_c), np.ascontiguousarray(self.g_d), self.grp_ptr,
                              self.grp_idx, self.cone_of_group.astype(np.int64),
                              self.cone_start.astype(np.int64), self.Lk, self.x_off, self.u_off)

    # -- flat arrays and their per-step views --------------------------------------------------
    @property
    def nu(self) -> int:
        """Number of input coefficients."""
        return int(self.u_off[-1])

    def U_views(self, u: np.ndarray) -> list[np.ndarray]:
        m = self.m
        return [u[self.u_off[k]:self.u_off[k + 1]].reshape(m, self.Lk[k]) for k in range(self.N)]

    def X_views(self, x: np.ndarray) -> list[np.ndarray]:
        n = self.n
        return [x[self.x_off[k]:self.x_off[k + 1]].reshape(n, self.Lk[k]) for k in range(self.N + 1)]

    def inputs(self, x: np.ndarray, u: np.ndarray) -> list[np.ndarray]:
        """The problem's input coefficients ``u = ũ − K̄x`` of the variables ``ũ`` (per step)."""
        X, U = self.X_views(x), self.U_views(u)
        return [U[k] - self.Kbar @ X[k] for k in range(self.N)]

    # -- the linear maps -----------------------------------------------------------------------
    def simulate(self, u: np.ndarray, tau: float) -> np.ndarray:
        """The states of the inputs ``u`` (flat) under the lifted dynamics with data scaled by ``τ``."""
        x = np.empty(int(self.x_off[-1]))
        _k().simulate(self.A, self.B, self.initial, self.dist, float(tau), self.Lk, self.x_off, self.u_off,
                      u, x)
        return x

    def outputs(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, body)``: every group's mean output ``ȳ_g`` (G,) and the cones' fluctuation outputs
        ``r_g`` (flat bodies)."""
        mean = np.zeros(self.G)
        body = np.zeros(self.body_size)
        _k().outputs(*self._outputs_args, x, u, mean, body)
        return mean, body

    def output_terms(self, mean_w: np.ndarray, body_w: np.ndarray, *,
                     problem_inputs: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Linear terms ``(qx, ru)`` on the states and inputs (flat) of ``Σ_g mean_w_g ȳ_g + body_w'r``;
        in the problem's own inputs ``u`` where ``problem_inputs``, else in the variables ``ũ``."""
        qx = np.empty(int(self.x_off[-1]))
        ru = np.empty(self.nu)
        args = self._outputs_args
        if problem_inputs:
            args = (np.ascontiguousarray(self.g_c_problem), *args[1:])
        _k().output_terms(*args, np.asarray(mean_w, float), np.asarray(body_w, float), qx, ru)
        return qx, ru

    def adjoint(self, qx: np.ndarray, ru: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The gradient in the inputs of ``qx'x + ru'u`` with ``x = simulate(u, 0)``, and the costates
        ``λ_k = qx_k + A'λ_{k+1}`` (flat, the states' layout)."""
        lam = np.empty_like(qx)
        grad = np.empty_like(ru)
        _k().adjoint(self.A, self.B, self.Lk, self.x_off, self.u_off, qx, ru, grad, lam)
        return grad, lam

    def cost_terms(self, x: np.ndarray, u: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray, float]:
        """``(qx, ru, J)``: the cost ``J`` of ``(x, u)`` with its linear terms scaled by ``τ`` and its
        partial derivatives in the states and inputs (flat)."""
        qx = np.empty_like(x)
        ru = np.empty_like(u)
        J = _k().cost_terms(*self.mean_weights, *self.fluct_weights, self.Qf, self.q_lin, self.r_lin,
                            self.qf_lin, float(tau), self.Lk, self.x_off, self.u_off, x, u, qx, ru)
        return qx, ru, float(J)


def _k():
    """The compiled passes (numba, imported where they are first used)."""
    from . import _compiled

    return _compiled
