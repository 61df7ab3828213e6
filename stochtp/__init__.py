"""stochtp: stochastic linear-quadratic optimal control through polynomial chaos, for turnpike studies.

The data flow: distributions → basis → problem → transcription → solution frames → analysis.

>>> import stochtp as st
>>> sol = st.solve(st.examples.scalar_noise(), 12)
>>> sol.moments.query("variable == 'x'").shape[0]
13
"""

from . import examples
from .distributions import Beta, Chaos, Deterministic, Gamma, MultivariateNormal, Normal, Uniform
from .errors import InfeasibleError, ProblemError, SolveError, UnboundedError
from .problem import Chance, StochasticLQ, Variance
from .solution import Solution
from .solve import solve
from .spec import SpecError, load_spec
from .store import StoreError
from .sweep import Sweep, load_sweep, sweep
from .stationary import ActiveConstraint, Stationary, stationary
from .density import DensityApproximationWarning, ScalarChaos
from .turnpike import Rate, Turnpike, coefficient_distance, fixed_noise_experiment, turnpike
from .dissipativity import Dissipativity, dissipativity, l2_distance
from .mpc import ClosedLoop, mpc, plot_closed_loop

__version__ = "0.1.0"

__all__ = [
    "Beta", "Chaos", "Deterministic", "Gamma", "MultivariateNormal", "Normal", "Uniform",
    "Chance", "StochasticLQ", "Variance",
    "Solution", "solve", "Sweep", "sweep",
    "load_spec", "load_sweep", "SpecError", "StoreError",
    "ProblemError", "SolveError", "InfeasibleError", "UnboundedError",
    "Stationary", "ActiveConstraint", "stationary", "ScalarChaos", "DensityApproximationWarning",
    "Turnpike", "Rate", "turnpike", "coefficient_distance", "fixed_noise_experiment",
    "Dissipativity", "dissipativity", "l2_distance",
    "mpc", "ClosedLoop", "plot_closed_loop",
    "examples", "__version__",
]
