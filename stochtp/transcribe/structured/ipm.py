"""The primal-dual interior-point iteration of the structured method.

With ``t_i`` the std bound of output ``i`` and ``w_i = t_i² − v_i(ν) ≥ 0`` its slack, the optimality
conditions of the SOCP in the variables of :class:`~stochtp.transcribe.structured.StructuredProblem` are

* ``±ȳ_i + λ_i t_i + z_j = ±b_j``, ``z ≥ 0``, ``μ ≥ 0``, ``μ_j z_j = 0`` (the mean's constraints);
* ``λ_i Σ_{sides} μ_j = 2 ν_i t_i`` (stationarity in ``t``);
* ``ν_i w_i = 0``, ``ν ≥ 0``, ``w ≥ 0`` (the fluctuation's cone).

They are the central path, at ``μz = νw = τ → 0``, of the SOC log-barrier problem (the weights
``ν = τ/w`` are exactly the barrier's stationarity in the fluctuations), so a primal-dual
interior-point method with Mehrotra's predictor-corrector follows it.  Its Newton systems are in
the ``p = rows × steps`` outputs only: the Jacobian ``H = ∂v/∂ν`` and the mean's Green's matrix ``G``,
both truncated where the closed loop has forgotten an output, make the Newton matrix, its unknowns
interleaved per output, a band matrix (:class:`~stochtp.transcribe.structured.linalg.NewtonSystem`).

Where an input's optimal spread is zero (the apex of its cone) its weight grows without bound;
those outputs are iterated in ``ω = 1/ν`` (the complementarity ``w = τω``), in which the apex is a
regular point.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .data import StructuredProblem, primal_dual
from .linalg import NewtonSystem
from .options import StructuredTuning

__all__ = ["Iterate", "Direction", "Failure", "interior_point"]

#: The floor of a divisor: keeps a ratio finite where its denominator vanishes (not a tunable).
_TINY = 1e-300


@dataclass
class Iterate:
    """One point of the iteration: the sides' multipliers ``mu`` and slacks ``z``, the cones' slacks
    ``w`` and weights ``nu``; ``apex`` marks the outputs whose weight is iterated as ``ω = 1/ν``
    (``None``: none)."""

    mu: np.ndarray
    z: np.ndarray
    w: np.ndarray
    nu: np.ndarray
    apex: np.ndarray | None = None

    def copy(self) -> Iterate:
        return Iterate(self.mu.copy(), self.z.copy(), self.w.copy(), self.nu.copy(),
                       None if self.apex is None else self.apex.copy())


@dataclass
class Direction:
    """A Newton direction: ``dmu``, ``dz``, ``dw`` and ``dtheta``, the step of ``ν`` (or of ``ω = 1/ν``
    where the output is at the apex)."""

    dmu: np.ndarray
    dz: np.ndarray
    dtheta: np.ndarray
    dw: np.ndarray


class Failure(Exception):
    """A run that did not converge: its ``status``; ``best``, the iterate of its lowest score (or
    ``None``); ``closest``, its least infeasible iterate (a restart point); ``apex``, the input outputs
    whose weights ran away (the apex rung's guess)."""

    def __init__(self, status: str, message: str, best: Iterate | None = None):
        super().__init__(message)
        self.status = status
        self.best = best
        self.closest: Iterate | None = None
        self.apex: np.ndarray | None = None


def _step_to_boundary(x: np.ndarray, dx: np.ndarray) -> float:
    neg = dx < 0
    return min(1.0, float(np.min(-x[neg] / dx[neg]))) if neg.any() else 1.0


def interior_point(data: StructuredProblem, options: StructuredTuning, record: list, *,
                   deadline: float = np.inf, coarse_start: bool = False, start: Iterate | None = None,
                   forced: np.ndarray | None = None, free_curvature: bool = False) -> tuple[Iterate, int]:
    """The primal-dual iteration (module docstring); returns the converged iterate and its iteration, or
    raises :class:`Failure`.  Each iteration appends its measures to ``record``.

    ``coarse_start`` truncates the Green's matrices of the Newton steps at ``options.forgotten_early``
    while the iterate is far from feasible (relative infeasibility above ``options.early_infeasibility``).

    ``start`` replaces the start (a restart from an earlier run's least infeasible iterate).

    ``forced`` (a mask of input outputs) holds those outputs at the apex of their cones: their weight
    is fixed at ``options.apex_weight`` times their curvature, so their spread is ~1e-8 of its natural size,
    and only the mean sees their constraint (as for the outputs whose spread no weight moves).

    ``free_curvature`` scales the inputs' starting weights by their curvature without weights,
    ``d'(R + B'PB)d``, instead of that under the small weights ``start_weight · λ/(2t)`` (whose size
    depends on the units of the outputs)."""
    o = options
    p, ps = data.p, data.side_out.size
    so, sg, lam = data.side_out, data.side_sign, data.lam
    lam_s = data.side_lam
    bhat = sg * data.side_bound
    tol, max_iter, switch = o.tol, o.max_iter, o.apex_switch
    line_search = o.line_search
    dd = data.d[data.row]
    has_u = np.any(dd != 0, axis=1)
    dnorm2 = np.maximum((dd ** 2).sum(1), _TINY)
    kk = np.minimum(data.step, data.N - 1)

    def outputs_of(side_values):  # Σ over the sides of each output
        return np.bincount(so, weights=side_values, minlength=p)

    # start: the std bounds a little above the unconstrained stds, small weights on the natural
    # scale of each output (its curvature: d'(R + B'PB)d for an input, c'Q̃c for a state), the
    # multipliers that meet the t-stationarity, the slacks of the constraints (kept positive)
    v, K, Acl, G, Sig, _ = data.fluctuations(np.zeros(p))
    dGd_free = np.einsum("pi,pij,pj->p", dd, G[kk], dd)  # the inputs' curvature without weights
    t = (np.sqrt(np.maximum(v, 0.0)) * o.start_std_factor
         + o.start_std_offset * (1.0 + np.sqrt(max(float(v.max()), 0.0))))
    slack = bhat - sg * data.y0[so] - lam_s * t[so]
    floor = o.slack_floor * max(o.min_slack_scale, float(np.abs(slack).mean()))
    w = np.maximum(t ** 2 - v, o.min_cone_slack * t ** 2)
    t = np.sqrt(np.maximum(v, 0.0) + w)
    lam_sum = np.bincount(so, weights=lam_s, minlength=p)  # Σ_{sides} λ_j of each output
    v, K, Acl, G, Sig, _ = data.fluctuations(np.maximum(o.start_weight * lam_sum / (2 * t), o.min_start_weight))
    w = np.maximum(t ** 2 - v, o.min_cone_slack * t ** 2)
    t = np.sqrt(np.maximum(v, 0.0) + w)
    dGd = np.einsum("pi,pij,pj->p", dd, G[kk], dd)
    cc = data.c[data.row]
    cQc = np.einsum("pi,ij,pj->p", cc, data.weights[0], cc)
    cnorm2 = (cc ** 2).sum(1)
    curvature, size = np.where(has_u, dGd_free if free_curvature else dGd, cQc), np.where(has_u, dnorm2, cnorm2) ** 2
    scale = np.ones(p)
    np.divide(curvature, size, out=scale, where=(size > 0) & (curvature > 0))
    nu = o.initial_weight * scale
    v, K, Acl, G, Sig, _ = data.fluctuations(nu)
    w = np.maximum(t ** 2 - v, o.min_cone_slack * t ** 2)
    t = np.sqrt(np.maximum(v, 0.0) + w)
    # outputs whose spread no weight moves (a state, or any output without initial spread, at k = 0):
    # their std bound is their std, their weight stays 0; only the mean sees their constraint
    fixed = (data.step == 0) & ((~has_u) | (float(np.abs(data.W[0]).max()) == 0.0))
    if data.lifting.L == 1:
        fixed[:] = True
    nu[fixed] = o.no_weight
    v, K, Acl, G, Sig, _ = data.fluctuations(nu)
    w[fixed] = 0.0
    t = np.sqrt(np.maximum(v, 0.0) + w)
    mu = (2 * nu * t / np.maximum(lam_sum, _TINY))[so]
    mu = np.maximum(mu, o.min_multiplier_fraction * max(float(mu.max()), o.min_multiplier))
    z = np.maximum(bhat - sg * data.y0[so] - lam_s * t[so], floor)
    if start is not None:  # a restart from an earlier run's least infeasible iterate
        mu, z, w, nu = (np.array(a, dtype=float) for a in (start.mu, start.z, start.w, start.nu))
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
    if forced is not None and (forced & ~fixed).any():
        forced = forced & ~fixed
        nu[forced] = o.apex_weight * scale[forced]
        w[forced] = 0.0
        fixed = fixed | forced
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
        z = np.maximum(z, floor)

    def residuals(x: Iterate, target):
        mu, z, w, nu, apex = x.mu, x.z, x.w, x.nu, x.apex
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
        y = data.outputs(outputs_of(sg * mu))
        r1 = sg * y[so] + lam_s * t[so] + z - bhat
        r3 = outputs_of(lam_s * mu) - 2 * nu * t
        r3 = np.where(apex, r3 / np.where(fixed, 1.0, nu), r3)
        r3[fixed] = 0.0
        c5 = np.where(apex, w - target / np.where(fixed, 1.0, nu), nu * w - target)
        return (v, K, Acl, G, Sig, t, y), r1, r3, c5

    last_step = 1.0
    gap = np.inf
    gap_tol, stall = o.gap_tol, o.stall
    bound_size = np.zeros(data.R)
    np.maximum.at(bound_size, data.row[so], np.abs(data.side_bound))
    best = (np.inf, -1, Iterate(mu, z, w, nu))  # the lowest score, where it was reached, its iterate
    closest = (np.inf, None)  # the least infeasibility and its iterate, to restart from
    least = (np.inf, np.inf, np.inf, 0)  # the least infeasibility, duality gap, residual; the last progress
    buffers: list = []  # the band storage of the Newton systems, kept across iterates
    for it in range(max_iter + 1):
        if time.perf_counter() > deadline:
            raise Failure("TimeLimit", f"stopped at its time limit at iteration {it} "
                          f"(Settings.structured['max_seconds'] = {o.max_seconds})")
        dGd = np.einsum("pi,pij,pj->p", dd, G[kk], dd)
        apex = has_u & (nu * dnorm2 ** 2 > switch * np.maximum(dGd, _TINY)) & ~fixed
        state, r1, r3, _ = residuals(Iterate(mu, z, w, nu, apex), 0.0)
        gap = (mu @ z + nu @ w) / (ps + p)
        res = max(float(np.abs(r1).max()), float(np.abs(r3).max()))
        if it == 0:
            gap0, res0 = gap, max(res, _TINY)
            # the complementarity the certificate needs, with digits to spare (options.gap_floor)
            start_cost = abs(primal_dual(data, mu, nu)[0])
            cost_scale = max(1.0, start_cost) if np.isfinite(start_cost) else 1.0
            gap_floor = o.gap_floor * o.gap_share * gap_tol * cost_scale / (ps + p)
        if not (np.isfinite(gap) and np.isfinite(res)):
            raise Failure("NumericalError", f"non-finite iterate at iteration {it}")
        # optimality, measured as what the answer is held to: the tightened constraints (r1 bounds
        # their violation, since t ≥ σ and z ≥ 0) and the certified duality gap
        # relative to each row's size as the a-posteriori check measures it: its bounds, means and spreads
        y_now = state[-1]
        size = bound_size.copy()
        np.maximum.at(size, data.row, np.maximum(np.abs(y_now), lam * t))
        infeasibility = max(float((r1 / np.maximum(size[data.row[so]], _TINY)).max()), 0.0)
        certified = np.inf
        if infeasibility <= o.certify_below * tol:
            cost, bound = primal_dual(data, mu, nu)
            certified = (cost - bound) / max(1.0, abs(cost))
        score = max(infeasibility / tol, certified / (o.gap_share * gap_tol))
        record.append({"iteration": it, "gap": gap, "residual": res, "infeasibility": infeasibility,
                       "duality_gap": certified, "step": last_step, "apex": int(apex.sum())})
        if score <= 1.0:
            return Iterate(mu, z, w, nu, apex), it
        if score < best[0]:
            best = (score, it, Iterate(mu, z, w, nu).copy())
        if infeasibility < closest[0]:
            closest = (infeasibility, Iterate(mu, z, w, nu).copy())
        if (infeasibility < o.progress * least[0] or certified < o.progress * least[1]
                or res < o.progress * least[2]):
            least = (min(infeasibility, least[0]), min(certified, least[1]), min(res, least[2]), it)
        if it == max_iter or it - least[3] >= stall:
            break
        # far from feasibility the Newton steps are short (blocked by the slacks) and their Jacobians
        # need less accuracy: truncated at options.forgotten_early, a narrower band
        early = coarse_start and infeasibility > o.early_infeasibility
        Gm = data.G_early if early else data.G
        H = data.variance_jacobian(K, Acl, G, Sig, o.forgotten_early if early else None)
        band = max(Gm.band, H.band)  # G and H vanish beyond it
        om = np.where(fixed, 0.0, 1.0 / nu)
        lmu = outputs_of(lam_s * mu)  # Σ λ_j μ_j
        J = np.where(apex, -nu ** 2, 1.0)  # dν = J dθ, θ = ν or ω
        E1 = np.where(apex, -2.0, -2 * nu)  # the t-stationarity row (divided by ν where apex)
        E2 = np.where(apex, lmu, -2 * t)
        E3 = np.where(apex, om, 1.0)  # on d(Σ λ_j μ_j)
        HJ = H.scale_columns(J)
        q = mu / z

        # over an output's sides: Σ μ/z, Σ s λ μ/z, Σ λ² μ/z
        a_i = outputs_of(q)
        b_i = outputs_of(sg * lam_s * q)
        c_i = outputs_of(lam_s ** 2 * q)
        Dt = np.where(fixed, 0.0, 0.5 / np.where(fixed, 1.0, t))
        factors: dict = {}

        def factor(b_,
                   apex=apex, factors=factors, Gm=Gm, H=H, J=J, band=band, a_i=a_i, b_i=b_i, Dt=Dt, E3=E3, E1=E1,
                   c_i=c_i, E2=E2):
            # unknowns (dŝ, dθ): dȳ = −G dŝ, dμ_j = q_j (s_j dȳ + λ_j dt + ρ_j), 2t dt = (HJ + diag b) dθ + a
            key = float(b_[apex].sum()) if apex.any() else 0.0
            if key not in factors:
                slot = len(factors)  # this iterate's systems reuse the band storage of the last one's
                factors[key] = NewtonSystem(Gm, H, J, band, a_i, -b_i * Dt, -E3 * b_i, (E1 + E3 * c_i) * Dt,
                                            b_, E2, fixed, buffers[slot] if slot < len(buffers) else None,
                                            band_fraction=o.band_fraction)
                if factors[key].banded:  # a new storage where the band changed
                    buffers[slot:slot + 1] = [factors[key].buffer]
            return factors[key]

        def direction(r2, corr5, target,
                      apex=apex, w=w, om=om, nu=nu, r1=r1, mu=mu, q=q, b_i=b_i, Dt=Dt, r3=r3, E3=E3, E1=E1, c_i=c_i,
                      HJ=HJ, Gm=Gm, z=z):
            r5 = np.where(apex, w - target * om, nu * w + corr5 - target)
            nu_safe = np.where(fixed, 1.0, nu)
            a_ = np.where(apex, -r5, -r5 / nu_safe)  # dw = a + b dθ
            b_ = np.where(apex, target, -w / nu_safe)
            a_[fixed], b_[fixed] = 0.0, 0.0  # dθ = dt = dw = 0 there
            newton = factor(b_)
            rho = r1 - r2 / mu
            e_i = outputs_of(sg * q * rho)
            f_i = outputs_of(lam_s * q * rho)
            rhs = np.concatenate([e_i + b_i * Dt * a_,
                                  -r3 - E3 * f_i - (E1 + E3 * c_i) * Dt * a_])
            rhs[p + np.flatnonzero(fixed)] = 0.0
            sol = newton.solve(rhs)
            if not np.all(np.isfinite(sol)):
                raise np.linalg.LinAlgError("non-finite Newton step")
            ds, dth = sol[:p], sol[p:]
            dt = Dt * (HJ @ dth + b_ * dth + a_)
            dy = -(Gm @ ds)
            dmu = q * (sg * dy[so] + lam_s * dt[so] + rho)
            dz = (-r2 - z * dmu) / mu
            dw = a_ + b_ * dth
            return Direction(dmu, dz, dth, dw)

        def longest(d: Direction, mu=mu, z=z, w=w, nu=nu, apex=apex, om=om):
            dmu, dz, dth, dw = d.dmu, d.dz, d.dtheta, d.dw
            a = min(_step_to_boundary(mu, dmu), _step_to_boundary(z, dz), _step_to_boundary(w, dw),
                    _step_to_boundary(nu[~apex], dth[~apex]))
            return min(a, _step_to_boundary(om[apex], dth[apex]) if apex.any() else 1.0)

        def weights_at(a, dth, apex=apex, om=om, nu=nu):
            return np.where(apex, 1.0 / np.maximum(om + a * dth, _TINY), nu + a * dth)

        try:
            affine = direction(mu * z, 0.0, 0.0)  # the predictor
            dmu_a, dz_a, dth_a, dw_a = affine.dmu, affine.dz, affine.dtheta, affine.dw
            a = longest(affine)
            comp = np.where(apex, nu * (w + a * dw_a), (nu + a * dth_a) * (w + a * dw_a))
            gap_aff = ((mu + a * dmu_a) @ (z + a * dz_a) + comp.sum()) / (ps + p)
            sigma = min(1.0, gap_aff / gap) ** o.centring_power
            if last_step < o.short_step:
                sigma = max(sigma, o.short_step_centring)
            tau = max(sigma * gap, min(gap, gap_floor)) if forced is None else sigma * gap
            corr5 = np.where(apex, 0.0, dth_a * dw_a)
            step = direction(mu * z + dmu_a * dz_a - tau, corr5, tau)  # the corrector
        except np.linalg.LinAlgError as exc:
            raise Failure("NumericalError", f"singular Newton system at iteration {it} ({exc})") from None
        a = min(1.0, o.to_boundary * longest(step))
        if line_search:
            # backtrack on the residual norm of the centred system; where the corrected direction
            # does not descend (its second-order terms dominate), the plain Newton direction does
            def merit(r1, r3, c5, mu_, z_, tau=tau):
                return float(np.sqrt(r1 @ r1 + r3 @ r3 + np.sum((mu_ * z_ - tau) ** 2) + c5 @ c5))
            _, r1_0, r3_0, c5_0 = residuals(Iterate(mu, z, w, nu, apex), tau)
            phi0 = merit(r1_0, r3_0, c5_0, mu, z)

            def descends(a, d: Direction, mu=mu, z=z, w=w, apex=apex, tau=tau, phi0=phi0, gap0=gap0, res0=res0):
                mu_, z_, w_, nu_ = mu + a * d.dmu, z + a * d.dz, w + a * d.dw, weights_at(a, d.dtheta)
                trial = residuals(Iterate(mu_, z_, w_, nu_, apex), tau)
                if not merit(*trial[1:], mu_, z_) <= (1 - o.armijo * a) * phi0:
                    return False
                # the neighbourhood of infeasible-start methods: the residuals fall with the gap
                res_ = max(float(np.abs(trial[1]).max()), float(np.abs(trial[2]).max()))
                gap_ = (mu_ @ z_ + nu_ @ w_) / (ps + p)
                return res_ * gap0 <= o.neighbourhood * max(gap_, tol) * res0 or res_ < tol

            for plain in (False, True):
                if plain:
                    try:
                        step = direction(mu * z - tau, 0.0, tau)
                    except np.linalg.LinAlgError as exc:
                        raise Failure("NumericalError", f"singular Newton system at iteration {it} ({exc})") from None
                    a = min(1.0, o.to_boundary * longest(step))
                for _ in range(o.backtracks):
                    if descends(a, step):
                        break
                    a *= o.backtrack
                else:
                    continue
                break
        last_step = a
        mu, z, w = mu + a * step.dmu, z + a * step.dz, w + a * step.dw
        nu = weights_at(a, step.dtheta)
        v, K, Acl, G, Sig, _ = data.fluctuations(nu)
        t = np.sqrt(np.maximum(v, 0.0) + w)
    last = Iterate(mu, z, w, nu)
    score, at, best_iterate = best
    if at >= 0 and score <= o.stalled_accept:  # stalled short of the target, within what the check accepts
        return best_iterate, it
    pair = best_iterate if at >= 0 else last
    if it == max_iter:
        failure = Failure("MaxIterations", f"no convergence in {max_iter} iterations (gap {gap:.3g})", pair)
    else:
        failure = Failure("InsufficientProgress", f"no progress in the last {stall} iterations (best at "
                          f"iteration {at}: infeasibility and duality gap {score:.3g} times their tolerances)", pair)
    failure.closest = closest[1]
    # the apex rung's guess: the inputs whose weights ran away, above options.apex_guess of their curvature
    failure.apex = has_u & (data.step < data.N) & ~fixed & (pair.nu * dnorm2 ** 2 > o.apex_guess * dGd_free)
    raise failure
