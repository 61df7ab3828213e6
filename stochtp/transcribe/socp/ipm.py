"""The iteration: Clarabel's primal-dual interior-point method on the homogeneous embedding.

For ``min ½v'Pv + q'v`` s.t. ``Av + s = b``, ``s ∈ K`` (K: nonnegative rows and second-order cones)
the homogeneous self-dual embedding (Goulart & Chen, *Clarabel*, 2024) looks for

``Pv + A'z + qτ = 0``, ``Av + s − bτ = 0``, ``κ = −v'Pv/τ − q'v − b'z``, ``(s, z) ∈ K × K``, ``τ, κ ≥ 0``,

from an interior start, along Nesterov–Todd-scaled Newton steps with Mehrotra's predictor and
corrector.  ``τ > 0, κ → 0`` gives the optimum ``v/τ``; ``τ → 0`` with ``b'z < 0`` a Farkas vector
``z`` (``A'z = 0``, ``z ∈ K``: the problem is infeasible).  Each Newton step is two solves of the
KKT system of :mod:`.kkt` (one for the embedding's constant column, one for the step), one
factorisation per iterate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...settings import DEFAULT_SETTINGS
from .data import SOCPData
from .kkt import KKT

__all__ = ["IPMResult", "solve_socp", "IPMSettings"]


@dataclass(frozen=True)
class IPMSettings:
    """The knobs of :func:`solve_socp`: those a user may tune are :class:`~stochtp.settings.IPMOptions`
    (``Settings.ipm``, their defaults here), the rest are the iteration's own.

    Attributes
    ----------
    max_iter : int
    tol_feas, tol_gap : float
        Relative primal/dual residual and duality gap of the stopping test.
    tol_infeas : float
        ``‖A'z‖ ≤ tol_infeas · (−b'z)`` (normalised) declares primal infeasibility.
    step_fraction : float
        Fraction of the step to the cone boundary that is taken.
    refine_steps : int
        Iterative refinement steps of each KKT solve against the exact operators (at most).
    refine_tol : float
        Refinement stops once the KKT residual is below this fraction of the right-hand side.
    window_tol : float
        The window of the Schur complement (:class:`~.kkt.KKT`): drops the terms of outputs the closed loop
        has forgotten to that fraction, which the refinement makes up for; ``0`` keeps them all (exact
        Newton steps, at the cost of a dense Schur complement).
    almost_factor : float
        Where the iteration stops short (a numerical error, no progress, the iteration limit), its best
        iterate is returned as ``"AlmostSolved"`` if it meets the stopping test's tolerances times this.
    max_seconds : float or None
    """

    max_iter: int = DEFAULT_SETTINGS.ipm.max_iter
    tol_feas: float = DEFAULT_SETTINGS.ipm.tol_feas
    tol_gap: float = DEFAULT_SETTINGS.ipm.tol_gap
    tol_infeas: float = 1e-8
    step_fraction: float = 0.99
    max_seconds: float | None = None
    refine_steps: int = 3
    refine_tol: float = 1e-11
    almost_factor: float = 100.0
    window_tol: float = DEFAULT_SETTINGS.ipm.window_tol


@dataclass
class IPMResult:
    """What :func:`solve_socp` returns.

    Attributes
    ----------
    status : str
        ``"Solved"``, ``"AlmostSolved"`` (see :class:`IPMSettings`), ``"PrimalInfeasible"``,
        ``"MaxIterations"``, ``"TimeLimit"``, ``"InsufficientProgress"`` or ``"NumericalError"``.
    u, t : arrays
        The inputs (flat, :class:`~.data.SOCPData`'s layout) and spreads of the answer.
    z_side, z_head, z_body : arrays
        The duals (the multipliers of the sides and the cones); a Farkas vector when infeasible.
    objective : float
    iterations : int
    history : list of dict
        Per iterate: ``mu``, ``pres``, ``dres``, ``gap``, ``step``, ``sigma``.
    """

    status: str
    u: np.ndarray
    t: np.ndarray
    z_side: np.ndarray
    z_head: np.ndarray
    z_body: np.ndarray
    objective: float
    iterations: int
    seconds: float
    history: list = field(default_factory=list)


class _Cones:
    """Jordan-algebra operations on the cone vectors ``(side (S,), head (C,), body (flat))``."""

    def __init__(self, d: SOCPData):
        self.d = d
        self.start = d.cone_start
        self.empty = d.cone_len == 0

    def bsum(self, v):
        """Per-cone sums of a flat body array."""
        if not self.d.C:
            return np.zeros(0)
        out = np.add.reduceat(v, self.start) if v.size else np.zeros(self.d.C)
        out[self.empty] = 0.0
        return out

    def rep(self, c):
        """A per-cone array spread over the bodies."""
        return np.repeat(c, self.d.cone_len)

    def det(self, head, body):
        """``s₀² − ‖s₁‖²`` in the factored form."""
        nb = np.sqrt(self.bsum(body * body))
        return (head - nb) * (head + nb)

    def min_eig(self, y):
        side, head, body = y
        vals = [side] if side.size else []
        if head.size:
            vals.append(head - np.sqrt(self.bsum(body * body)))
        return float(min(v.min() for v in vals)) if vals else 1.0

    def dot(self, a, b):
        return float(a[0] @ b[0] + a[1] @ b[1] + a[2] @ b[2])

    def circ(self, a, b):
        """The Jordan product ``a ∘ b``."""
        return (a[0] * b[0], a[1] * b[1] + self.bsum(a[2] * b[2]), self.rep(a[1]) * b[2] + self.rep(b[1]) * a[2])

    def inv_circ(self, lam, v):
        """``u`` with ``λ ∘ u = v``."""
        l0, l1 = lam[1], lam[2]
        v0, v1 = v[1], v[2]
        u0 = (l0 * v0 - self.bsum(l1 * v1)) / self.det(l0, l1)
        u1 = (v1 - self.rep(u0) * l1) / self.rep(l0)
        return (v[0] / lam[0], u0, u1)

    def max_step(self, y, dy):
        """The largest ``α ≤ 1e30`` with ``y + α dy`` in the cone."""
        side, head, body = y
        ds, dh, db = dy
        alpha = 1e30
        neg = ds < 0
        if np.any(neg):
            alpha = min(alpha, float(np.min(-side[neg] / ds[neg])))
        if head.size:
            a = dh * dh - self.bsum(db * db)
            b = head * dh - self.bsum(body * db)
            c = self.det(head, body)
            disc = b * b - a * c
            al = np.full(head.size, 1e30)
            # roots of a α² + 2 b α + c (c ≥ 0): the first positive one, where the path leaves the cone
            with np.errstate(invalid="ignore", divide="ignore"):
                sq = np.sqrt(np.maximum(disc, 0.0))
                r_neg_a = (-b - sq) / a  # a < 0: one positive root
                pos_a = (a > 0) & (b < 0) & (disc >= 0)
                al = np.where(a < 0, r_neg_a, al)
                al = np.where(pos_a, c / (-b + sq), al)  # the smaller root, in the stable form
                lin = (a == 0) & (b < 0)
                al = np.where(lin, -c / (2 * b), al)
            # the head must stay positive as well
            negh = dh < 0
            al = np.where(negh, np.minimum(al, -head / np.where(negh, dh, -1.0)), al)
            alpha = min(alpha, float(np.min(al)))
        return max(alpha, 0.0)


class _Scaling:
    """Nesterov–Todd scalings of the iterate ``(s, z)``."""

    def __init__(self, cones: _Cones, s, z):
        self.cones = cones
        self.side_w = np.sqrt(s[0] / z[0])  # nonnegative rows: W = diag(√(s/z))
        ds = np.sqrt(np.maximum(cones.det(s[1], s[2]), 1e-300))
        dz = np.sqrt(np.maximum(cones.det(z[1], z[2]), 1e-300))
        self.eta = np.sqrt(ds / dz)
        sb0, sb1 = s[1] / ds, s[2] / cones.rep(ds)
        zb0, zb1 = z[1] / dz, z[2] / cones.rep(dz)
        gamma = np.sqrt(np.maximum((1.0 + sb0 * zb0 + cones.bsum(sb1 * zb1)) / 2.0, 1e-300))
        self.w0 = (sb0 + zb0) / (2 * gamma)
        self.w1 = (sb1 - zb1) / cones.rep(2 * gamma)
        # w̄'Jw̄ = 1: keep w̄₀ consistent with w̄₁ against rounding
        self.w0 = np.sqrt(1.0 + cones.bsum(self.w1 * self.w1))
        self.lam = self.W(z)

    def W(self, y):
        c = self.cones
        w0, w1, eta = self.w0, self.w1, self.eta
        y0, y1 = y[1], y[2]
        w1y = c.bsum(w1 * y1)
        head = eta * (w0 * y0 + w1y)
        body = c.rep(eta) * (y1 + c.rep(y0 + w1y / (1 + w0)) * w1)
        return (self.side_w * y[0], head, body)

    def Winv(self, y):
        c = self.cones
        w0, w1, eta = self.w0, self.w1, self.eta
        y0, y1 = y[1], y[2]
        w1y = c.bsum(w1 * y1)
        head = (w0 * y0 - w1y) / eta
        body = (y1 + c.rep(-y0 + w1y / (1 + w0)) * w1) / c.rep(eta)
        return (y[0] / self.side_w, head, body)

    def W2(self, y):
        return self.W(self.W(y))

    def W2inv(self, y):
        return self.Winv(self.Winv(y))


def _inf1(v) -> float:
    return float(np.max(np.abs(v))) if v.size else 0.0


def _inf(y) -> float:
    return max((_inf1(a) for a in y), default=0.0)


def _add(a, b, alpha=1.0):
    return tuple(x + alpha * y for x, y in zip(a, b, strict=True))


def _scale(a, alpha):
    return tuple(alpha * x for x in a)


class _Operators:
    """``A``, ``A'``, ``b``, ``P`` and ``q`` of the embedding in the per-step layout."""

    def __init__(self, d: SOCPData):
        self.d = d
        self.cones = _Cones(d)
        u0 = np.zeros(d.nu)
        x_data = d.simulate(u0, 1.0)
        self.mean0, self.body0 = d.outputs(x_data, u0)
        qx, ru, self.c0 = d.cost_terms(x_data, u0, 1.0)
        self.q, _ = d.adjoint(qx, ru)  # the gradient of the cost at v = 0, τ = 1
        # b: the data column of A v + s = b τ
        self.b = (d.side_sign * (d.side_bound - self.mean0[d.side_group]), np.zeros(d.C),
                  self.cones.rep(d.cone_lam) * self.body0 if d.C else np.zeros(0))

    def s_of(self, x, u, t, outputs=None):
        """``b τ − A v`` from the states ``x`` of ``(u, τ)``: the slacks the constraints require (from
        their ``outputs``, :meth:`SOCPData.outputs`, if given)."""
        d = self.d
        mean, body = d.outputs(x, u) if outputs is None else outputs
        tt = np.where(d.side_cone >= 0, t[np.maximum(d.side_cone, 0)] if d.C else 0.0, 0.0)
        return (d.side_sign * (self._tau_bound - mean[d.side_group]) - tt, t.copy(),
                self.cones.rep(d.cone_lam) * body if d.C else np.zeros(0))

    def Av_of(self, s_req, tau):
        """``A v`` of the iterate from its required slacks ``s_req`` (:meth:`s_of`)."""
        return _add(_scale(self.b, tau), s_req, -1.0)

    def Av(self, x, u, t, outputs=None):
        """``A v`` for a direction (``x = simulate(u, 0)``; from its ``outputs`` if given)."""
        d = self.d
        mean, body = d.outputs(x, u) if outputs is None else outputs
        tt = np.where(d.side_cone >= 0, t[np.maximum(d.side_cone, 0)] if d.C else 0.0, 0.0)
        return (d.side_sign * mean[d.side_group] + tt, -t, -self.cones.rep(d.cone_lam) * body if d.C else np.zeros(0))

    def At_terms(self, y):
        """``A'y`` as linear terms on the states and inputs plus the spreads' part."""
        d = self.d
        mean_w = np.bincount(d.side_group, weights=d.side_sign * y[0], minlength=d.G)
        body_w = -self.cones.rep(d.cone_lam) * y[2] if d.C else np.zeros(0)
        has = d.side_cone >= 0
        t_part = np.bincount(d.side_cone[has], weights=y[0][has], minlength=d.C) - y[1]
        qx, ru = d.output_terms(mean_w, body_w)
        return qx, ru, t_part

    def At(self, y):
        qx, ru, t_part = self.At_terms(y)
        g, _ = self.d.adjoint(qx, ru)
        return g, t_part

    def grad(self, u, tau):
        """``(P v + q τ, J(v, τ), x)`` with ``J`` the cost (its data part scaled by ``τ``) and ``x`` the
        states of ``(u, τ)``."""
        d = self.d
        x = d.simulate(u, tau)
        qx, ru, J = d.cost_terms(x, u, tau)
        g, _ = d.adjoint(qx, ru)
        return g, J, x

    def P_At(self, u, y):
        """``(P v + A'y (inputs), A'y (spreads), x)`` for a direction ``v = (u, ·)``, ``x`` its states: the
        cost's and the constraints' linear terms on the states summed before one adjoint pass."""
        d = self.d
        x = d.simulate(u, 0.0)
        qx, ru, _ = d.cost_terms(x, u, 0.0)
        aqx, aru, t_part = self.At_terms(y)
        g, _ = d.adjoint(qx + aqx, ru + aru)
        return g, t_part, x


def solve_socp(d: SOCPData, settings: IPMSettings | None = None) -> IPMResult:
    """Solve the SOCP of ``d`` (see the module notes)."""
    st = settings or IPMSettings()
    t_start = time.perf_counter()
    ops = _Operators(d)
    cones = ops.cones
    kkt = KKT(d, window_tol=st.window_tol)
    S, C = d.S, d.C
    deg = S + C
    ops._tau_bound = d.side_bound  # replaced per iterate by τ·b
    b, q = ops.b, ops.q
    bnorm = max(float(np.max(np.abs(np.concatenate(b)))) if deg else 0.0, 1.0)
    qnorm = max(float(np.max(np.abs(q))) if q.size else 0.0, 1.0)

    def kkt_once(rx_u, rx_t, rz):
        h = scal.W2inv(rz)
        qx, ru, tp = ops.At_terms(h)
        x, u, t, outputs = kkt.solve(qx, ru + rx_u, tp + rx_t)
        dz = scal.W2inv(_add(ops.Av(x, u, t, outputs), rz, -1.0))
        return u, t, dz

    kkt_error = [0.0]  # the largest relative residual of this iterate's refined KKT solves

    def kkt_solve(rx_u, rx_t, rz, refine=True):
        """``[[P, A'], [A, −H]] [Δv; Δz] = [rx; rz]``, with iterative refinement against the exact
        operators (the Schur complement in the outputs loses digits as the scalings grow)."""
        u, t, dz = kkt_once(rx_u, rx_t, rz)
        size = max(float(np.max(np.abs(rx_u))) if rx_u.size else 0.0,
                   float(np.max(np.abs(rx_t))) if rx_t.size else 0.0,
                   float(np.max(np.abs(np.concatenate(rz)))) if deg else 0.0, 1e-300)
        best = None
        for _ in range(st.refine_steps if refine else 0):
            PAtz_u, Atz_t, x = ops.P_At(u, dz)
            e_u = rx_u - PAtz_u
            e_t = rx_t - Atz_t
            e_z = _add(rz, _add(ops.Av(x, u, t), scal.W2(dz), -1.0), -1.0)
            err = max(float(np.max(np.abs(e_u))) if e_u.size else 0.0,
                      float(np.max(np.abs(e_t))) if e_t.size else 0.0,
                      float(np.max(np.abs(np.concatenate(e_z)))) if deg else 0.0)
            if best is not None and err >= 0.5 * best[0]:
                if err > best[0]:  # the last correction made it worse: the one before
                    err, u, t, dz = best
                break
            best = (err, u, t, dz)
            if err <= st.refine_tol * size:
                break
            cu, ct, cz = kkt_once(e_u, e_t, e_z)
            u, t, dz = u + cu, t + ct, _add(dz, cz)
        if best is not None:
            kkt_error[0] = max(kkt_error[0], best[0] / size)
        return u, t, dz

    # -- the start: the KKT system with H = I, then both points shifted into the cones -------
    eta1 = np.ones(C)
    kkt.factor(eta1, np.ones(C), np.zeros(d.body_size), np.ones(S))

    class _Identity:
        @staticmethod
        def W2inv(y):
            return y

        W2 = W2inv

    scal = _Identity
    u, t, z = kkt_solve(-q, np.zeros(C), b)
    s = _scale(z, -1.0)
    for y in (s, z):
        m = cones.min_eig(y)
        if m < 1e-8:
            shift = 1.0 - m
            y[0][:] += shift
            y[1][:] += shift
    s = tuple(np.array(a, copy=True) for a in s)
    z = tuple(np.array(a, copy=True) for a in z)
    tau, kappa = 1.0, 1.0
    history = []
    status = "MaxIterations"
    it = 0
    best = None  # (merit, u, t, z, τ) of the iterate nearest to the stopping test
    short = 0  # consecutive short steps
    for it in range(st.max_iter + 1):
        ops._tau_bound = tau * d.side_bound
        g, J, x = ops.grad(u, tau)
        Atz_u, Atz_t = ops.At(z)
        rx_u = g + Atz_u
        rx_t = Atz_t
        s_req = ops.s_of(x, u, t)
        rz = _add(s, s_req, -1.0)
        a = float(u @ g)
        bJ = J - tau * tau * ops.c0
        vPv = 2.0 * (a - bJ)
        qv = (2.0 * bJ - a) / tau
        bz = cones.dot(b, z)
        r_tau = qv + bz + kappa + vPv / tau
        mu = (cones.dot(s, z) + tau * kappa) / (deg + 1)
        # convergence, in the normalised point
        # Clarabel's tests: each residual against the largest of the terms it is made of
        Pv = g - tau * q
        p_scale = max(bnorm, _inf(s) / tau, _inf(ops.Av_of(s_req, tau)) / tau)
        d_scale = max(qnorm, _inf1(Pv) / tau, max(_inf1(Atz_u), _inf1(Atz_t)) / tau)
        pres = (_inf(rz) if deg else 0.0) / tau / p_scale
        dres = max(_inf1(rx_u), _inf1(rx_t)) / tau / d_scale
        pcost = 0.5 * vPv / tau ** 2 + qv / tau
        dcost = -0.5 * vPv / tau ** 2 - bz / tau
        gap = abs(pcost - dcost) / max(1.0, min(abs(pcost + ops.c0), abs(dcost + ops.c0)))
        history.append(dict(mu=mu, pres=pres, dres=dres, gap=gap, tau=tau, kappa=kappa))
        if not np.isfinite([mu, pres, dres, gap, tau, kappa]).all():
            status = "NumericalError"
            history[-1]["error"] = "the iterate is not finite"
            break
        if pres < st.tol_feas and dres < st.tol_feas and gap < st.tol_gap:
            status = "Solved"
            break
        merit = max(pres / st.tol_feas, dres / st.tol_feas, gap / st.tol_gap)
        if best is None or merit < best[0]:
            best = (merit, u.copy(), t.copy(), tuple(a.copy() for a in z), tau)
        if bz < 0:
            Atz = max(float(np.max(np.abs(Atz_u))) if Atz_u.size else 0.0,
                      float(np.max(np.abs(Atz_t))) if Atz_t.size else 0.0)
            zmax = max(float(np.max(np.abs(np.concatenate(z)))), 1e-300)
            if Atz / zmax < st.tol_infeas * max(1.0, -bz / zmax) and -bz / zmax > st.tol_infeas:
                status = "PrimalInfeasible"
                break
        if it == st.max_iter:
            break
        if st.max_seconds is not None and time.perf_counter() - t_start > st.max_seconds:
            status = "TimeLimit"
            break
        # -- the Newton systems of this iterate ------------------------------------------------
        try:
            scal = _Scaling(cones, s, z)
            kkt.factor(scal.eta, scal.w0, scal.w1, 1.0 / scal.side_w ** 2)
            kkt_error[0] = 0.0
            lam = scal.lam
            # the embedding's constant column: K [x1; z1] = [−q; b]
            u1, t1, z1 = kkt_solve(-q, np.zeros(C), b)
            two_xi_q = 2.0 * g / tau - q  # 2Pξ + q with P v = g − τ q
            denom = kappa / tau + vPv / tau ** 2 - float(two_xi_q @ u1) - cones.dot(b, z1)

            def direction(ds_rhs, d_kappa, sigma, refine=True, lam=lam, scal=scal, rz=rz, rx_u=rx_u, rx_t=rx_t,
                          r_tau=r_tau, tau=tau, kappa=kappa, two_xi_q=two_xi_q, u1=u1, t1=t1, z1=z1, denom=denom):
                lam_ds = cones.inv_circ(lam, ds_rhs)
                rz2 = _add(_scale(rz, -(1.0 - sigma)), scal.W(lam_ds))
                u2, t2, z2 = kkt_solve(-(1.0 - sigma) * rx_u, -(1.0 - sigma) * rx_t, rz2, refine)
                dtau = ((1.0 - sigma) * r_tau - d_kappa / tau + float(two_xi_q @ u2) + cones.dot(b, z2)) / denom
                du, dt = u2 + dtau * u1, t2 + dtau * t1
                dz = _add(z2, z1, dtau)
                dss = _scale(_add(scal.W(lam_ds), scal.W2(dz)), -1.0)
                dkappa = -(d_kappa + kappa * dtau) / tau
                return du, dt, dz, dss, dtau, dkappa

            def step_length(dz, dss, dtau, dkappa, s=s, z=z, tau=tau, kappa=kappa):
                alpha = min(cones.max_step(s, dss), cones.max_step(z, dz))
                if dtau < 0:
                    alpha = min(alpha, -tau / dtau)
                if dkappa < 0:
                    alpha = min(alpha, -kappa / dkappa)
                return alpha

            # predictor
            ds_aff = cones.circ(lam, lam)
            aff = direction(ds_aff, tau * kappa, 0.0)
            alpha_aff = min(1.0, step_length(*aff[2:]))
            sigma = (1.0 - alpha_aff) ** 3
            # corrector: Mehrotra's second-order term in the scaled space
            corr = cones.circ(scal.Winv(aff[3]), scal.W(aff[2]))
            e = (np.ones(S), np.ones(C), np.zeros(d.body_size))
            ds_c = _add(_add(ds_aff, corr), e, -sigma * mu)
            dk_c = tau * kappa + aff[4] * aff[5] - sigma * mu
            du, dt, dz, dss, dtau, dkappa = direction(ds_c, dk_c, sigma)
            alpha = min(1.0, st.step_fraction * step_length(dz, dss, dtau, dkappa))
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as err:
            status = "NumericalError"
            history[-1]["error"] = str(err)
            break
        if not np.isfinite(alpha) or alpha <= 1e-10:
            status = "InsufficientProgress"
            break
        short = short + 1 if alpha < 1e-2 else 0
        if short >= 3:  # three steps in a row blocked by the cones: no progress left to make
            status = "InsufficientProgress"
            break
        history[-1].update(step=alpha, sigma=sigma, kkt_error=kkt_error[0])
        u = u + alpha * du
        t = t + alpha * dt
        z = _add(z, dz, alpha)
        s = _add(s, dss, alpha)
        tau += alpha * dtau
        kappa += alpha * dkappa
    # -- the answer -----------------------------------------------------------------------------
    seconds = time.perf_counter() - t_start
    if status in ("NumericalError", "InsufficientProgress", "MaxIterations") and best is not None \
            and best[0] <= st.almost_factor:
        # the iterate nearest to the test meets it to a factor almost_factor: Clarabel's "AlmostSolved"
        _, u, t, z, tau = best
        status = "AlmostSolved"
    if status == "PrimalInfeasible":
        return IPMResult(status, u / tau, t / tau, z[0], z[1], z[2], np.nan, it, seconds, history)
    uu, tt = u / tau, t / tau
    x = d.simulate(uu, 1.0)
    _, _, Jopt = d.cost_terms(x, uu, 1.0)
    return IPMResult(status, uu, tt, z[0] / tau, z[1] / tau, z[2] / tau, Jopt, it, seconds, history)
