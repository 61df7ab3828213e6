"""The chance-constrained problem by an interior-point method whose every step is Riccati passes.

* :mod:`.options`: :class:`StructuredTuning`, every number the method runs on (the user's
  ``Settings.structured`` and the method's constants);
* :mod:`.data`: :class:`StructuredProblem`, the problem in the method's variables (the mean's Green's
  matrix, the fluctuations' Riccati and covariance passes, the variance Jacobian), :func:`memory_steps`
  and the certificate :func:`dual_bound`;
* :mod:`.linalg`: :class:`BandMatrix` and the band Newton system;
* :mod:`.ipm`: the primal-dual iteration (its optimality conditions and the apex of a cone);
* :mod:`.method`: :func:`solve_structured`, the chain of runs, the apex rung and the polish.
"""

from .data import StructuredProblem, dual_bound, memory_steps, primal_dual, variance_jacobian
from .linalg import BandMatrix, NewtonSystem
from .method import solve_structured
from .options import StructuredTuning

__all__ = ["StructuredProblem", "StructuredTuning", "BandMatrix", "NewtonSystem", "solve_structured",
           "variance_jacobian", "dual_bound", "primal_dual", "memory_steps"]
