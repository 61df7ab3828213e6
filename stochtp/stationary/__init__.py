"""The optimal stationary pair of a stochastic LQ problem.

The stationary problem minimises the stage cost over stationary joint distributions of
``(X, U)``: ``X⁺ = A X + B U + E W`` with ``W`` independent of ``(X, U)`` and ``X⁺``
distributed like ``X``, subject to the problem's (tightened) chance constraints and
variance penalties.  For linear dynamics the cost and the constraints see only the mean
``(x̄, ū)`` and the covariance of ``(X, U)``.  Extra input randomness, or a dependence on
older noise, never helps: for any stationary linear policy the static gain
``K = -Σ_ux Σ⁻¹`` gives a smaller state covariance and no larger output variances.  So the
optimum is a constant linear feedback on the fluctuations, ``U - ū = -K (X - x̄)``:

.. math::

    \\bar X = \\bar x + \\sum_{i \\ge 0} (A - BK)^i E \\,(W(-1-i) - \\mathbb E W),
    \\qquad \\Sigma = (A-BK) \\Sigma (A-BK)' + E \\,\\mathrm{Cov}(W) E'.

The mean and the fluctuations couple only through the chance constraints.

* Without active chance constraints they separate (``method="riccati"``): the mean is the
  deterministic steady-state problem (an equality-constrained QP, solved through its KKT
  system) and ``K`` is the LQR gain of the fluctuation weights ``(Q̃, R̃, S̃)`` (DARE), ``Σ``
  its closed-loop Lyapunov solution.
* When that pair violates a tightened chance constraint (``method="conic"``), the problem is
  solved in its convex system-level form.  With ``L_w L_w' = Cov(W)`` and white ``ξ``, a
  stationary linear policy is its impulse response
  ``X(k) - x̄ = Σ_i Φx(i) L_w ξ(k-1-i)``, ``U(k) - ū = Σ_i Φu(i) L_w ξ(k-1-i)`` with
  ``Φx(0) = E`` and ``Φx(i+1) = A Φx(i) + B Φu(i)``; the cost is a convex quadratic in
  ``(x̄, ū, Φu)`` and each tightened side ``mean ± λ·std`` a second-order cone, the std of
  ``c'X + d'U`` being ``‖[(c'Φx(i) + d'Φu(i)) L_w]_i‖₂``.  The first ``T`` lags are free and
  the later ones follow the unconstrained gain, ``Φu(i) = -K_T Φx(i)`` for ``i ≥ T``, whose
  cost and variances are exact quadratic forms in ``Φx(T)`` (discrete Lyapunov equations):
  a second-order cone program over a class of feasible policies, solved by Clarabel.
  ``T`` comes from the spectral radius of ``A - B K_T``.

  A certificate of infeasibility is sought for the relaxation that leaves the lags from ``T``
  on out of the variances (every stationary policy satisfies it), so an ``InfeasibleError``
  is a proof; when only the restriction is infeasible, ``T`` is doubled.

  The cone program's active set and multipliers then make the answer exact.  With weights
  ``ν`` on the active output variances the optimal gain is the DARE gain of the fluctuation
  weights augmented by ``ν g g'`` in the joint ``(x, u)`` space (``g = (c, d)``), and the
  mean solves the steady-state QP with the active sides as equalities.  Newton's method on
  these conditions, in the mean, its multipliers ``μ`` and ``ν`` (one weight per active row),
  makes ``2·std·ν = λ·μ`` hold (or, for a row with both sides active, ``λ·std`` equal to its
  half-width), adjusting the active set until ``μ ≥ 0`` and every other side holds.  A row
  whose weight diverges has a deterministic output at the optimum (the apex of its cone, e.g.
  an input pinned at its bound): its fluctuation is then constrained to vanish in the Riccati
  equation, and the cone's dual condition is checked.  The result satisfies the optimality
  conditions of the convex problem to rounding (the multipliers are in ``Stationary.stats``)
  and ``Σ`` is the Lyapunov solution of the returned gain.  Should the refinement fail, the
  gain ``-Σ_ux Σ⁻¹`` of the cone program's policy is returned after the lags were doubled
  until its cost settled; the a-posteriori check decides whether it is accepted.

Noise whose law is periodic in ``k`` (``w(k)`` and ``w(k + p)`` equal in law) has no stationary
pair but an optimal ``p``-periodic orbit, one law per phase (``st.stationary(problem,
period=p)``, :func:`~stochtp.stationary.periodic.periodic_stationary`, a :class:`PeriodicStationary`).  Without binding
chance constraints the mean orbit is the periodic solution of the deterministic problem with
the disturbance ``E E[W(k)]`` (a linear KKT system over one period), the gain is the DARE gain
``K`` above (time-invariant, as the weights are) and the covariances solve the periodic
Lyapunov equation ``Σ(k+1) = (A-BK) Σ(k) (A-BK)' + E Cov(W(k)) E'``, through the Lyapunov
equation of the monodromy matrix ``(A-BK)^p``.  Periodic orbits with binding chance
constraints, whose optimal gains are periodic too, are not supported yet.

The modules: :mod:`~stochtp.stationary.result` (the result types), :mod:`~stochtp.stationary.closed_form`
(the data's checks, the steady-state QP, the DARE pair), :mod:`~stochtp.stationary.cone_program` (the
system-level cone program), :mod:`~stochtp.stationary.polish` (the exact answer from its multipliers),
:mod:`~stochtp.stationary.pair` (``st.stationary``) , :mod:`~stochtp.stationary.periodic` (the orbits) and :mod:`~stochtp.stationary.polynomial` (the
stationary chaos of a :class:`~stochtp.PolynomialOCP` at a memory cap, the fixed point of its
Galerkin step).
"""

from .pair import stationary
from .periodic import check_period, periodic_stationary
from .polynomial import PolynomialStationary, stationary_polynomial
from .result import ActiveConstraint, PeriodicStationary, Stationary, StationaryPhase, StationaryStats

__all__ = ["Stationary", "StationaryStats", "ActiveConstraint", "stationary", "PeriodicStationary", "StationaryPhase",
           "periodic_stationary", "check_period", "PolynomialStationary", "stationary_polynomial"]
