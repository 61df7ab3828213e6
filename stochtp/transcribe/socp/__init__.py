"""The causal PCE second-order cone program solved by a structure-exploiting conic interior-point method.

The method is Clarabel's algorithm (a homogeneous self-dual embedding, Nesterov–Todd scaling of each
cone, Mehrotra's predictor–corrector) applied to the SOCP of :mod:`stochtp.transcribe.conic`, with the
lifted dynamics built into the variables and a KKT solve made of Riccati passes:

* :mod:`.data`: the problem as per-step coefficient arrays and the linear maps of the SOCP
  (simulation, outputs, their adjoints, the cost);
* :mod:`.kkt`: the Newton system — one Riccati pass shared by every fluctuation basis function for
  the identity part of the cones' scalings, and a dense Schur complement in the constrained
  outputs for their low-rank parts, the spreads and the sides;
* :mod:`.ipm`: the iteration, its termination tests and its certificates;
* :mod:`.method`: ``method="ipm"`` of :func:`stochtp.solve`: the answer as coefficient arrays, an infeasible
  problem's Farkas vector in the conic path's rows, checked there.
"""

from .data import SOCPData
from .ipm import IPMResult, solve_socp

__all__ = ["IPMResult", "SOCPData", "solve_socp"]
