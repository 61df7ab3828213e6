"""stochtp: stochastic linear-quadratic optimal control through polynomial chaos, for turnpike studies.

The data flow: distributions → basis → problem → transcription → solution frames → analysis.

>>> import stochtp as st
>>> sol = st.solve(st.examples.scalar_noise(), 12)
>>> sol.moments.query("variable == 'x'").shape[0]
13

The result types the functions return are exported too (:class:`Solution`, :class:`Sweep`,
:class:`SweepSpec`, :class:`Stationary`, :class:`Turnpike`, :class:`ClosedLoop`,
:class:`StationaryComparison`, :class:`Attempt`, :class:`Certificate`, …), and the typed records of
what a call did (:class:`SolverStats`, :class:`StationaryStats`, :class:`ClosedLoopStats`), for
``isinstance`` checks and annotations.  :class:`Settings` holds everything a solve can be tuned
with (solver options, the retry ladder, thresholds, the check's tolerances):

>>> sol.stats.attempts[0].outcome
'accepted'

``st.__version__`` is the version of the installed distribution (``pyproject.toml`` is the one
place it is written).

``import stochtp`` imports nothing else: each name imports its module when it is first used, and
each module the dependencies it needs (CasADi, Clarabel, numba, matplotlib, ``scipy.stats``) where
it uses them.
"""

import importlib
import sys
import types

#: Where each public name lives: ``name -> submodule`` (``None``: the name is the submodule itself).
#: Nothing is imported before a name is first used, so ``import stochtp`` costs only this file;
#: a name's module imports what that module needs.
_EXPORTS = {
    **dict.fromkeys(("Beta", "Chaos", "Deterministic", "Gamma", "MultivariateNormal", "Normal", "Uniform"),
                    "distributions"),
    **dict.fromkeys(("InfeasibleError", "ProblemError", "SolveError", "UnboundedError", "Certificate"), "errors"),
    **dict.fromkeys(("Chance", "StochasticLQ", "Variance"), "problem"),
    "Settings": "settings",
    "Solution": "solution",
    **dict.fromkeys(("Attempt", "SolverStats"), "records"),
    "solve": "solve",
    **dict.fromkeys(("SpecError", "SweepSpec", "load_spec"), "spec"),
    "StoreError": "store",
    **dict.fromkeys(("Sweep", "load_sweep", "sweep"), "sweep"),
    **dict.fromkeys(("ActiveConstraint", "PeriodicStationary", "PolynomialStationary", "Stationary",
                    "StationaryPhase", "StationaryStats", "stationary"),
                    "stationary"),
    **dict.fromkeys(("DensityApproximationWarning", "ScalarChaos"), "density"),
    **dict.fromkeys(("Rate", "Turnpike", "coefficient_distance", "fixed_noise_experiment", "turnpike"), "turnpike"),
    **dict.fromkeys(("Dissipativity", "dissipativity"), "dissipativity"),
    "l2_distance": "metrics",
    **dict.fromkeys(("ClosedLoop", "ClosedLoopStats", "StationaryComparison", "mpc"), "mpc"),
    **dict.fromkeys(("PolynomialOCP", "PolynomialSolution"), "polynomial"),
    "PolynomialTurnpike": "turnpike",
    "PolynomialClosedLoop": "mpc",
    "examples": None,
    "plotting": None,  # imports matplotlib: resolved where it is used, and not in ``__all__``
}

#: Public functions named like the submodule that defines them (``st.solve`` is the function, the
#: module is ``sys.modules["stochtp.solve"]``).
_SHADOWED = frozenset(name for name, module in _EXPORTS.items() if name == module)


class _Package(types.ModuleType):
    """The package module: importing a submodule binds it as an attribute of its package, which would
    replace a public function of the same name (``solve``, ``sweep``, ``stationary``, ``turnpike``,
    ``dissipativity``, ``mpc``); the function is kept."""

    def __setattr__(self, name, value):
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    if name == "__version__":
        from .version import version

        value = version()
    elif name in _EXPORTS:
        module = _EXPORTS[name]
        value = importlib.import_module(f"{__name__}.{module or name}")
        if module is not None:
            value = getattr(value, name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS) | {"__version__"})


__all__ = [
    "Beta", "Chaos", "Deterministic", "Gamma", "MultivariateNormal", "Normal", "Uniform",
    "Chance", "StochasticLQ", "Variance",
    "Solution", "SolverStats", "solve", "Settings", "Attempt", "Certificate", "Sweep", "sweep",
    "load_spec", "load_sweep", "SweepSpec", "SpecError", "StoreError",
    "ProblemError", "SolveError", "InfeasibleError", "UnboundedError",
    "Stationary", "PeriodicStationary", "StationaryPhase", "StationaryStats", "ActiveConstraint", "stationary", "ScalarChaos", "DensityApproximationWarning",
    "Turnpike", "Rate", "turnpike", "coefficient_distance", "fixed_noise_experiment",
    "Dissipativity", "dissipativity", "l2_distance",
    "mpc", "ClosedLoop", "ClosedLoopStats", "StationaryComparison",
    "PolynomialOCP", "PolynomialSolution", "PolynomialStationary", "PolynomialTurnpike", "PolynomialClosedLoop",
    "examples", "__version__",
]
