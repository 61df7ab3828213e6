"""Closed-loop stochastic MPC on the PCE OCP: Monte Carlo over realisations, and the
turnpike-based performance check against the optimal stationary distribution.

At each step of each run the OCP of horizon ``N`` is solved from the measured
(deterministic) state, its first input is applied, and the real noise is drawn from
the problem's noise law.  Because the measured state is deterministic, ``U(0)`` has
only its mean coefficient (causality), which is the applied input.

The OCP is transcribed once per horizon (and per worker process) and re-solved with the
measured state as its parameter (the mean of ``X(0)``).  With chance constraints the
default method (``"auto"``) is the convex second-order cone program of
:mod:`stochtp.transcribe.conic`, solved by Clarabel; ``method="pce"`` or ``"moment"``
re-solve an IPOPT NLP instead, warm-started from the run's previous NLP step.

**Explicit screen.**  Without its chance constraints the causal PCE problem
(:class:`~stochtp.transcribe.causal.CausalQP`) is an equality-constrained convex QP whose
optimiser is an affine function ``z(p) = z_0 + Z p`` of the measured state ``p`` (one
sparse KKT factorisation per horizon, of the matrices of the transcription the re-solves
use, so the screen builds nothing of its own).  The full OCP is convex, so when ``z(p)``
satisfies every tightened chance constraint it *is* the optimum; otherwise the OCP is
re-solved.  The check is conservative: a state whose ``z(p)`` comes within
``Settings.mpc.screen_margin`` (``1e-9``, relative to ``max(1, |bound|)``) of a tightened bound is
re-solved too.  ``screen=False`` re-solves at every step.  The runs of a chunk advance in
lockstep, so the explicit check is one batched evaluation per step; only the runs it does
not serve are re-solved.

**Softened steps.**  The noise may carry a run to a state from which no causal policy
satisfies the tightened chance constraints: the measured state itself lies outside a state
constraint, or the convex problem has a verified infeasibility certificate (Clarabel's, also
when an NLP method reports infeasibility, see :func:`stochtp.solve`).  Such a step does not
end the run: the *softened* SOCP, in which every tightened cone gets a slack ``t ≥ 0``
(``λ‖r‖ ≤ b − m + t``) and the cost the exact penalty ``ρ·Σt``, is solved from that state
and its first input applied (state constraints at ``k = 0`` concern the measured state,
which no input changes, and are not part of it).  For ``ρ`` above the largest multiplier
of the tightened cones the softened problem has the optimum of the hard one wherever that
exists; where the hard problem is infeasible a large ``ρ`` asks for little total violation
first and low cost second.  A conic re-solve that ends in neither an optimum nor a
certificate after the retries of :func:`stochtp.solve` (its ladder, ``Settings.conic_retries``;
typically from a state on the boundary of the feasible set) is softened too.  Every other
failure stops the run (recorded in
:attr:`ClosedLoop.failures`): a solver failure, an infeasibility that no state could avoid
(the noise alone defeating a two-sided constraint), and any infeasibility with
``Settings(mpc={"soften": None})``.

Each step's ``path`` is ``0`` explicit solution, ``1`` OCP re-solve, ``2`` softened OCP,
``-1`` not reached.

The modules: :mod:`~stochtp.mpc.screen` (the explicit screen), :mod:`~stochtp.mpc.controller` (one
horizon's controller), :mod:`~stochtp.mpc.runner` (``st.mpc``), :mod:`~stochtp.mpc.result`
(:class:`ClosedLoop` and its figure) and :mod:`~stochtp.mpc.polynomial` (a
:class:`~stochtp.PolynomialOCP` on its true nonlinear plant).
"""

from .polynomial import PolynomialClosedLoop
from .result import ClosedLoop, ClosedLoopStats, StationaryComparison
from .runner import mpc

__all__ = ["mpc", "ClosedLoop", "ClosedLoopStats", "StationaryComparison",
           "PolynomialClosedLoop"]
