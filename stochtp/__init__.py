"""stochtp: stochastic linear-quadratic optimal control through polynomial chaos, for turnpike studies.

The data flow: distributions → basis → problem → transcription → solution frames → analysis.

>>> import stochtp as st
>>> sol = st.solve(st.examples.scalar_noise(), 12)
>>> sol.moments.query("variable == 'x'").shape[0]
13

The result types the functions return are exported too (:class:`Solution`, :class:`Sweep`,
:class:`SweepSpec`, :class:`Stationary`, :class:`Turnpike`, :class:`ClosedLoop`,
:class:`ClosedLoopSummary`, :class:`StationaryComparison`, :class:`Attempt`, :class:`Certificate`, …),
for ``isinstance`` checks and annotations.  :class:`Settings` holds everything a solve can be tuned
with (solver options, the retry ladder, thresholds, the check's tolerances):

>>> sol.stats["attempts"][0].outcome
'accepted'

``st.__version__`` is the version of the installed distribution (``pyproject.toml`` is the one
place it is written).
"""

from . import examples
from .distributions import Beta, Chaos, Deterministic, Gamma, MultivariateNormal, Normal, Uniform
from .errors import InfeasibleError, ProblemError, SolveError, UnboundedError
from .problem import Chance, StochasticLQ, Variance
from .polynomial import PolynomialOCP, PolynomialSolution
from .settings import Settings
from .solution import Solution
from .solve import Attempt, solve
from .spec import SpecError, SweepSpec, load_spec
from .store import StoreError
from .sweep import Sweep, load_sweep, sweep
from .stationary import ActiveConstraint, PeriodicStationary, Stationary, StationaryPhase, stationary
from .density import DensityApproximationWarning, ScalarChaos
from .turnpike import Rate, Turnpike, coefficient_distance, fixed_noise_experiment, turnpike
from .dissipativity import Dissipativity, dissipativity, l2_distance
from .mpc import ClosedLoop, ClosedLoopSummary, StationaryComparison, mpc, plot_closed_loop
from .transcribe.conic import Certificate


def _version() -> str:
    """The version of the installed distribution; in a tree that is not installed, the one of its
    ``pyproject.toml``. ``pyproject.toml`` is the one place the version is written."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stochtp")
    except PackageNotFoundError:
        pass
    import tomllib
    from pathlib import Path

    try:
        project = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text("utf-8"))
        if project["project"]["name"] == "stochtp":
            return str(project["project"]["version"])
    except (OSError, KeyError, TypeError, tomllib.TOMLDecodeError):
        pass
    return "0+unknown"


__version__ = _version()

__all__ = [
    "Beta", "Chaos", "Deterministic", "Gamma", "MultivariateNormal", "Normal", "Uniform",
    "Chance", "StochasticLQ", "Variance", "PolynomialOCP", "PolynomialSolution",
    "Solution", "solve", "Settings", "Attempt", "Certificate", "Sweep", "sweep",
    "load_spec", "load_sweep", "SweepSpec", "SpecError", "StoreError",
    "ProblemError", "SolveError", "InfeasibleError", "UnboundedError",
    "Stationary", "PeriodicStationary", "StationaryPhase", "ActiveConstraint", "stationary", "ScalarChaos", "DensityApproximationWarning",
    "Turnpike", "Rate", "turnpike", "coefficient_distance", "fixed_noise_experiment",
    "Dissipativity", "dissipativity", "l2_distance",
    "mpc", "ClosedLoop", "ClosedLoopSummary", "StationaryComparison", "plot_closed_loop",
    "examples", "__version__",
]
