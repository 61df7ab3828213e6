"""Polynomial nonlinear dynamics with uncertain parameters: the problem and its solution.

.. math::

    \\min \\sum_{k=0}^{N-1} \\mathbb E[\\ell(X(k), U(k))] + \\mathbb E[\\ell_f(X(N))]

subject to ``X(k+1) = f(X(k), U(k), W(k), Θ)``, ``X(0) = X0`` and the chance constraints
``P[lower ≤ c'X + d'U ≤ upper] ≥ prob`` tightened to ``lower ≤ mean ± λ·std ≤ upper``.

``f``, ``ℓ`` and ``ℓ_f`` are polynomials, given as Python functions of CasADi symbols; ``Θ`` are
uncertain parameters, realised at ``k = 0`` and constant afterwards.  The problem is solved by
Galerkin projection on a causal polynomial chaos basis (:mod:`stochtp.transcribe.galerkin`).
CasADi is imported only when a problem is built.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from math import comb
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .distributions import Distribution, MultivariateNormal, VectorChaos, vector_chaos
from .errors import ProblemError
from .problem import Chance, Variance, _names, _row_sequence, chance_rows, variance_rows

if TYPE_CHECKING:
    from .records import SolverStats

__all__ = ["PolynomialOCP", "PolynomialSolution", "polynomial_degree"]

#: The largest chaos degree accepted.
MAX_DEGREE = 12

def _op_names(ca) -> dict[int, str]:
    return {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}


def polynomial_degree(F, argname: str = "f") -> int:
    """The total degree of the polynomial a CasADi SX ``Function`` computes.

    The expression graph is walked instruction by instruction: sums, products, negation,
    squares, division by a constant and powers with a constant non-negative integer exponent
    keep it polynomial; any other operation on an expression of the variables (``exp``, ``sin``,
    division by a variable, ``sqrt``, …) raises :class:`~stochtp.ProblemError` naming the term.

    Examples
    --------
    >>> import casadi as ca
    >>> from stochtp.polynomial import polynomial_degree
    >>> x = ca.SX.sym("x")
    >>> polynomial_degree(ca.Function("f", [x], [x - 0.1 * x**3]))
    3
    """
    import casadi as ca

    names = _op_names(ca)
    exprs = None
    deg: dict[int, int] = {}
    const: dict[int, float] = {}
    best = 0
    for k in range(F.n_instructions()):
        op = F.instruction_id(k)
        i, o = F.instruction_input(k), F.instruction_output(k)
        if op == ca.OP_INPUT:
            deg[o[0]] = 1
            const.pop(o[0], None)
            continue
        if op == ca.OP_OUTPUT:
            best = max(best, deg[i[0]])
            continue
        if op == ca.OP_CONST:
            deg[o[0]], const[o[0]] = 0, float(F.instruction_constant(k))
            continue
        args = [deg[j] for j in i]
        if all(a == 0 for a in args):  # a constant expression: any operation is fine
            if exprs is None:
                exprs = F.instructions_sx()
            deg[o[0]] = 0
            const[o[0]] = float(ca.evalf(exprs[k]))
            continue
        name = names.get(op, str(op))
        if name in ("OP_ADD", "OP_SUB"):
            d = max(args)
        elif name == "OP_MUL":
            d = args[0] + args[1]
        elif name in ("OP_NEG", "OP_TWICE"):
            d = args[0]
        elif name == "OP_SQ":
            d = 2 * args[0]
        elif name == "OP_DIV" and args[1] == 0:
            d = args[0]
        elif name in ("OP_POW", "OP_CONSTPOW") and args[1] == 0 and _natural(const.get(i[1])):
            d = args[0] * int(const[i[1]])
        else:
            if exprs is None:
                exprs = F.instructions_sx()
            what = {"OP_DIV": "a division by an expression of the variables",
                    "OP_POW": "a power with a non-integer or variable exponent",
                    "OP_CONSTPOW": "a power with a non-integer or negative exponent"}.get(
                name, f"the non-polynomial operation {name[3:].lower()!r}")
            raise ProblemError(f"{argname}: expected a polynomial, but it contains {what}: {exprs[k]} "
                               "(a polynomial fit or Taylor expansion of the term is an approximation "
                               "stochtp does not make for you)")
        deg[o[0]] = d
        const.pop(o[0], None)
    return best


def _natural(value) -> bool:
    return value is not None and value >= 0 and float(value).is_integer()


def _chaos(value, argname: str, allow_empty: bool) -> tuple[VectorChaos, int, object]:
    """A random vector given as distributions: its chaos, dimension and the input as given."""
    if value is None or (isinstance(value, (list, tuple)) and len(value) == 0):
        if not allow_empty:
            raise ProblemError(f"{argname}: expected a list of distributions (one per component), got {value!r}")
        return VectorChaos(np.zeros(0)), 0, ()
    if isinstance(value, MultivariateNormal):
        return value.chaos(), value.dimension, value
    if isinstance(value, (Distribution, int, float, np.integer, np.floating)) and not isinstance(value, bool):
        value = [value]
    if callable(value):
        raise ProblemError(f"{argname}: expected a list of distributions or a MultivariateNormal; "
                           "time-varying noise (a callable) is not supported by PolynomialOCP")
    try:
        size = len(value)
    except TypeError:
        raise ProblemError(f"{argname}: expected a list of distributions or a MultivariateNormal, got "
                           f"{type(value).__name__}") from None
    return vector_chaos(value, size, argname), size, value


class _Evaluate:
    """A CasADi function as the callable a :class:`PolynomialOCP` is given (picklable, unlike a lambda)."""

    def __init__(self, function):
        self.function = function

    def __call__(self, *args):
        return self.function(*args)


def _rebuild(f, kwargs) -> PolynomialOCP:
    return PolynomialOCP(f, **kwargs)


def _positive_int(value, argname: str, expected: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ProblemError(f"{argname}: expected {expected}, got {value!r}")
    return int(value)


class PolynomialOCP:
    """A stochastic optimal control problem with polynomial dynamics and uncertain parameters.

    Parameters
    ----------
    f : callable ``f(x, u, w, theta) -> x_next``
        The dynamics, a function of CasADi ``SX`` column vectors (``x`` of length ``n``, ``u`` of
        length ``m``, ``w`` of length ``n_w``, ``theta`` of length ``n_θ``) returning ``n``
        polynomial expressions (an ``SX`` vector or a list).  Non-polynomial terms (``exp``, ``sin``,
        division by a state) are refused.
    x0 : list of distributions, MultivariateNormal or distribution
        The law of the initial state: one distribution per state, a
        :class:`~stochtp.MultivariateNormal`, or one distribution when ``n = 1``; ``n`` is its
        dimension.
    w : list of distributions, a :class:`~stochtp.MultivariateNormal`, or None
        The additive or multiplicative noise ``W(k)``, i.i.d. over time.
    theta : list of distributions, a :class:`~stochtp.MultivariateNormal`, or None
        Uncertain parameters, drawn once at ``k = 0``.  The inputs may depend on them (the usual
        choice of PCE-based stochastic MPC, where the measured state reveals ``Θ``).
    stage_cost : callable ``(x, u) -> scalar``, optional
        A polynomial; its expectation is taken by the chaos.  Zero by default.
    terminal_cost : callable ``x -> scalar``, optional
        A polynomial, the terminal cost; its expectation is taken by the chaos.  Zero by default.
    chance : :class:`~stochtp.Chance` or a sequence of them
        On states and inputs; tightened with ``mean ± λ·std`` as for :class:`~stochtp.StochasticLQ`.
    variance : :class:`~stochtp.Variance` or a sequence of them
        ``weight·V[c'x + d'u]`` added to every stage cost, as for :class:`~stochtp.StochasticLQ` (a
        variance is no expectation of a polynomial of the state, so it has an argument of its own).
    degree : int
        The total-degree cap of the chaos basis (at least the chaos degree of ``x0``, ``w`` and
        ``theta``).
    memory : int, optional
        ``K``: the basis keeps only germs of the last ``K`` noise steps (with those of ``x0`` and
        ``theta``); without it the basis grows like ``C(N·n_w + d, d)``.
    inputs : int, optional
        ``m``, the number of inputs: ``len(input_names)`` when those are given, otherwise 1.
    state_names, input_names, theta_names : sequence of str, optional
        The names of the states, inputs and parameters; ``x1.., u1.., theta1..`` by default.

    Examples
    --------
    Example 1 of the paper with an uncertain gain ``a ~ U(1.8, 2.2)``:

    >>> import stochtp as st
    >>> p = st.PolynomialOCP(lambda x, u, w, th: th[0] * x + u + w, x0=st.Uniform(0.6, 1.4),
    ...                      w=st.Normal(0, 0.5), theta=st.Uniform(1.8, 2.2),
    ...                      stage_cost=lambda x, u: u[0] ** 2, degree=2,
    ...                      chance=st.Chance(state=0, lower=-2, upper=2, prob=0.8))
    >>> p.n, p.m, p.nw, p.ntheta, p.f_degree
    (1, 1, 1, 1, 2)
    """

    def __init__(self, f: Callable, x0, w=None, theta=None, *, stage_cost: Callable | None = None,
                 terminal_cost: Callable | None = None, chance: Sequence[Chance] | Chance = (),
                 variance: Sequence[Variance] | Variance = (), degree: int = 2, memory: int | None = None, inputs: int | None = None,
                 state_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None,
                 theta_names: Sequence[str] | None = None):
        import casadi as ca

        self.x0, n, self._x0_input = _chaos(x0, "x0", allow_empty=False)
        self.w, nw, self._w_input = _chaos(w, "w", allow_empty=True)
        self.theta, nth, self._theta_input = _chaos(theta, "theta", allow_empty=True)
        if inputs is None:
            m = 1 if input_names is None or isinstance(input_names, str) else len(tuple(input_names)) or 1
        else:
            m = _positive_int(inputs, "inputs", "a positive number of inputs")
        self.n, self.m, self.nw, self.ntheta = n, m, nw, nth
        self.state_names = _names(state_names, n, "x", "state_names")
        self.input_names = _names(input_names, m, "u", "input_names")
        self.theta_names = _names(theta_names, nth, "theta", "theta_names")
        if len(set(self.state_names + self.input_names + self.theta_names)) != n + m + nth:
            raise ProblemError("state_names, input_names and theta_names must not share a name")

        self.degree = _positive_int(degree, "degree", f"a positive integer chaos degree (at most {MAX_DEGREE})")
        if self.degree > MAX_DEGREE:
            raise ProblemError(f"degree: expected a positive integer chaos degree (at most {MAX_DEGREE}), "
                               f"got {degree!r}")
        for name, vc in (("x0", self.x0), ("w", self.w), ("theta", self.theta)):
            top = max((g.degree for g in vc.germs), default=0)
            if top > self.degree:
                raise ProblemError(f"degree: expected at least the chaos degree {top} of {name}, got {degree!r}")
        self.memory = None if memory is None else _positive_int(memory, "memory",
                                                                "a positive number of noise steps K (or None)")

        x = ca.vertcat(*[ca.SX.sym(s) for s in self.state_names])
        u = ca.vertcat(*[ca.SX.sym(s) for s in self.input_names])
        ws = ca.vertcat(*[ca.SX.sym(f"w{i + 1}") for i in range(nw)]) if nw else ca.SX(0, 1)
        th = ca.vertcat(*[ca.SX.sym(s) for s in self.theta_names]) if nth else ca.SX(0, 1)
        self._symbols = (x, u, ws, th)
        if not callable(f):
            raise ProblemError(f"f: expected a function f(x, u, w, theta) -> x_next, got {type(f).__name__}")
        xn = self._call(f, "f", (x, u, ws, th), n)
        self.f, self.f_expr = f, xn
        self.f_function = ca.Function("f", [x, u, ws, th], [xn], ["x", "u", "w", "theta"], ["x_next"])
        self.f_degree = polynomial_degree(self.f_function, "f")
        self.stage_cost, self.terminal_cost = stage_cost, terminal_cost
        zero = ca.densify(ca.SX(1, 1))
        self.stage_expr = zero if stage_cost is None else self._call(stage_cost, "stage_cost", (x, u), 1)
        self.terminal_expr = zero if terminal_cost is None else self._call(terminal_cost, "terminal_cost", (x,), 1)
        self.stage_function = ca.Function("stage_cost", [x, u], [self.stage_expr])
        self.terminal_function = ca.Function("terminal_cost", [x], [self.terminal_expr])
        self.cost_degree = max(polynomial_degree(self.stage_function, "stage_cost"),
                               polynomial_degree(self.terminal_function, "terminal_cost"))

        self.chance = _row_sequence(chance, Chance, "chance")
        self.chance_rows = chance_rows(self.chance, n, m, self.state_names, self.input_names)
        # weight·V[c'x + d'u] in every stage cost: the sum of squares of the output's coefficients on the
        # basis functions other than the constant (the basis is orthonormal)
        self.variance = _row_sequence(variance, Variance, "variance")
        self.variance_rows = variance_rows(self.variance, n, m, self.state_names, self.input_names)
        self._frozen = True

    def _call(self, fn, argname: str, args, size: int):
        """``fn(*args)`` as a dense SX column of ``size`` entries (a ProblemError naming ``argname``)."""
        import casadi as ca

        if not callable(fn):
            raise ProblemError(f"{argname}: expected a function of CasADi symbols, got {type(fn).__name__}")
        try:
            out = fn(*args)
            if out is None or isinstance(out, (str, bytes, dict)):
                what = "a scalar expression" if size == 1 else f"{size} polynomial expressions (an SX vector or a list)"
                raise ProblemError(f"{argname}: expected {what}, got {type(out).__name__} {out!r}")
            if isinstance(out, (list, tuple)):
                out = ca.vertcat(*out)
            out = ca.densify(ca.SX(out))
        except ProblemError:
            raise
        except Exception as exc:  # the user's function: report it as bad input
            raise ProblemError(f"{argname}: calling it with CasADi symbols raised {type(exc).__name__}: {exc}") from exc
        if out.shape not in ((size, 1), (1, size)):
            what = "a scalar" if size == 1 else f"{size} entries (one per state)"
            raise ProblemError(f"{argname}: expected {what}, got shape {out.shape}")
        return ca.reshape(out, size, 1)

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(f"PolynomialOCP is immutable: cannot set {name!r}")
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        raise AttributeError(f"PolynomialOCP is immutable: cannot delete {name!r}")

    def __reduce__(self):
        """Pickled as its CasADi functions (which pickle) and its other arguments, so that a problem
        given by lambdas reaches the worker processes of an executor (``st.mpc(..., executor=)``)."""
        args = dict(x0=self._x0_input, w=self._w_input, theta=self._theta_input,
                    stage_cost=_Evaluate(self.stage_function), terminal_cost=_Evaluate(self.terminal_function),
                    chance=self.chance, variance=self.variance, degree=self.degree, memory=self.memory,
                    inputs=self.m, state_names=self.state_names, input_names=self.input_names,
                    theta_names=self.theta_names)
        return (_rebuild, (_Evaluate(self.f_function), args))

    @property
    def variables(self) -> tuple[str, ...]:
        """The names of the states, then of the inputs."""
        return self.state_names + self.input_names

    def basis_sizes(self, N: int) -> np.ndarray:
        """Count ``L_k``, the size of the basis of ``X(k)`` and ``U(k)``, ``k = 0..N``, without building it.

        Parameters
        ----------
        N : int
            The horizon.

        Returns
        -------
        numpy.ndarray
            ``(N+1,)`` integers: the number of multi-indices of total degree at most ``degree`` in the
            germs of ``X0``, ``Θ`` and of the noise steps the basis of step ``k`` keeps.
        """
        base = len(self.x0.germs) + len(self.theta.germs)
        nwg = len(self.w.germs)
        steps = np.arange(N + 1)
        window = steps if self.memory is None else np.minimum(steps, self.memory)
        return np.array([comb(base + int(j) * nwg + self.degree, self.degree) for j in window])

    def __repr__(self) -> str:
        return (f"PolynomialOCP(n={self.n}, m={self.m}, nw={self.nw}, ntheta={self.ntheta}, "
                f"degree={self.degree}, memory={self.memory}, f_degree={self.f_degree}, "
                f"chance={len(self.chance)})")


@dataclass(frozen=True)
class PolynomialSolution:
    """The Galerkin PCE solution of a :class:`PolynomialOCP` over one horizon.

    Made by :func:`~stochtp.solve`.  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    problem : PolynomialOCP
        The problem solved.
    N : int
        The horizon.
    X, U : list of arrays
        ``X[k]`` of shape ``(n, L_k)`` (``k = 0..N``) and ``U[k]`` of shape ``(m, L_k)``
        (``k = 0..N-1``): orthonormal coefficients on the basis of step ``k``.
    bases : list of tuples
        ``bases[k][b]``: the basis function ``b`` of step ``k`` as a multi-index, a tuple of
        ``((source, step, component), degree)`` with source ``"x0"``, ``"theta"`` or ``"w"``
        (``step`` the time ``j`` of ``W(j)``, ``-1`` otherwise).
    stage_costs : (N+1,) array
        Expected stage costs and the terminal cost.
    truncation : (N, n) array
        ``E[(f − Πf)²]`` per step and state: the mean square of what the projection onto the
        truncated basis of ``X(k+1)`` drops (degree cap and memory), an estimate of the truncation
        error.
    status : str
        IPOPT's return status.
    stats : SolverStats
        ``method`` (``"galerkin"``), ``iterations``, ``build_s``, ``solve_s``, ``attempts`` (one
        :class:`~stochtp.Attempt`), ``warm`` (the primal-dual point of the NLP); ``variables`` and
        ``objective`` among its extra keys (``stats["variables"]``).
    """

    problem: PolynomialOCP
    N: int
    X: list
    U: list
    bases: list
    stage_costs: np.ndarray
    truncation: np.ndarray
    status: str
    stats: SolverStats

    @property
    def success(self) -> bool:
        """Whether IPOPT's status is a success (``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``)."""
        return self.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")

    @property
    def cost(self) -> float:
        """The expected cost, the sum of :attr:`stage_costs`."""
        return float(np.sum(self.stage_costs))

    @property
    def state_mean(self) -> np.ndarray:
        """The state means ``(N+1, n)``."""
        return np.array([X[:, 0] for X in self.X])

    @property
    def input_mean(self) -> np.ndarray:
        """The input means ``(N, m)``."""
        return np.array([U[:, 0] for U in self.U]).reshape(self.N, self.problem.m)

    @property
    def state_variance(self) -> np.ndarray:
        """The state variances ``(N+1, n)``."""
        return np.array([np.sum(X[:, 1:] ** 2, axis=1) for X in self.X])

    @property
    def input_variance(self) -> np.ndarray:
        """The input variances ``(N, m)``."""
        return np.array([np.sum(U[:, 1:] ** 2, axis=1) for U in self.U]).reshape(self.N, self.problem.m)

    @cached_property
    def moments(self) -> pd.DataFrame:
        """Tidy frame ``k, variable, mean, variance`` (states k = 0..N, inputs k = 0..N-1)."""
        P = self.problem
        frames = []
        for names, mean, var in ((P.state_names, self.state_mean, self.state_variance),
                                 (P.input_names, self.input_mean, self.input_variance)):
            K = mean.shape[0]
            frames.append(pd.DataFrame({"k": np.repeat(np.arange(K), len(names)),
                                        "variable": np.tile(np.asarray(names, dtype=object), K),
                                        "mean": mean.ravel(), "variance": var.ravel()}))
        return pd.concat(frames, ignore_index=True)

    def to_pandas(self) -> pd.DataFrame:
        """Give the frame :attr:`moments`.

        Returns
        -------
        DataFrame
            ``k, variable, mean, variance``.
        """
        return self.moments

    @cached_property
    def _labels(self) -> dict:
        """Every basis function of the horizon, in order of first appearance: its global index."""
        out: dict = {}
        for B in self.bases:
            for b in B:
                out.setdefault(b, len(out))
        return out

    @staticmethod
    def _term(index) -> str:
        if not index:
            return "1"
        parts = []
        for (src, j, c), d in index:
            name = f"{src}{c + 1}" if j < 0 else f"{src}{c + 1}({j})"
            parts.append(name if d == 1 else f"{name}^{d}")
        return "·".join(parts)

    @cached_property
    def basis(self) -> pd.DataFrame:
        """The basis functions of the horizon: ``basis, term, degree``.

        ``term`` names the product of germs: ``x01`` is the first germ of ``X0``, ``theta1`` that of
        ``Θ``, ``w1(3)^2`` the second orthonormal polynomial of the first germ of ``W(3)``.
        """
        idx = list(self._labels)
        return pd.DataFrame({"basis": np.arange(len(idx)), "term": [self._term(b) for b in idx],
                             "degree": [sum(d for _, d in b) for b in idx]})

    @cached_property
    def coefficients(self) -> pd.DataFrame:
        """Long frame ``k, variable, basis, value`` (orthonormal basis; ``basis`` indexes :attr:`basis`)."""
        P, lab = self.problem, self._labels
        frames = []
        for names, C in ((P.state_names, self.X), (P.input_names, self.U)):
            for k, Ck in enumerate(C):
                ids = np.array([lab[b] for b in self.bases[k]])
                frames.append(pd.DataFrame({"k": k, "variable": np.repeat(np.asarray(names, dtype=object), ids.size),
                                            "basis": np.tile(ids, len(names)), "value": Ck.ravel()}))
        return pd.concat(frames, ignore_index=True)

    def _germ_samples(self, runs: int, rng: np.random.Generator) -> dict:
        P = self.problem
        z = {}
        for i, g in enumerate(P.x0.germs):
            z[("x0", -1, i)] = g.family.sample(runs, rng)
        for i, g in enumerate(P.theta.germs):
            z[("theta", -1, i)] = g.family.sample(runs, rng)
        for j in range(self.N):
            for i, g in enumerate(P.w.germs):
                z[("w", j, i)] = g.family.sample(runs, rng)
        return z

    def _families(self) -> dict:
        P = self.problem
        fam = {("x0", -1, i): g.family for i, g in enumerate(P.x0.germs)}
        fam.update({("theta", -1, i): g.family for i, g in enumerate(P.theta.germs)})
        return fam

    def simulate(self, runs: int = 10_000, seed: int | np.random.Generator | None = 0, *,
                 moments: bool = True) -> pd.DataFrame:
        """Drive the true nonlinear system with the causal policy.

        Germs of ``X0``, ``Θ`` and every ``W(j)`` are drawn; the input chaos ``U(k)`` is evaluated at
        the realised germs (of ``X0``, ``Θ`` and ``W(0..k-1)`` only) and the true dynamics
        ``x(k+1) = f(x(k), u(k), w(k), θ)`` are simulated, with no projection.

        Parameters
        ----------
        runs : int
            The number of simulated runs, at least 2.
        seed : int or Generator, optional
            The seed of the draws (a non-negative integer), or the generator to draw with; fresh
            entropy for ``None``.
        moments : bool
            ``True``: the frame ``k, variable, mean, variance, runs`` of the sample moments (compare
            with :attr:`moments`); ``False``: the trajectories ``sample, k, variable, value`` (the frame of
            :meth:`stochtp.Solution.sample`, for :func:`stochtp.plotting.sample_trajectories`).

        Examples
        --------
        >>> import stochtp as st
        >>> p = st.PolynomialOCP(lambda x, u, w, th: x - 0.1 * x**3 + u + w, x0=st.Normal(1, 0.1),
        ...                      w=st.Normal(0, 0.1), stage_cost=lambda x, u: x[0]**2 + u[0]**2, degree=3)
        >>> sol = st.solve(p, 5)
        >>> mc = sol.simulate(2000, seed=1)
        >>> bool(abs(mc.query("k == 5 and variable == 'x1'")["mean"].iloc[0]
        ...          - sol.moments.query("k == 5 and variable == 'x1'")["mean"].iloc[0]) < 0.02)
        True
        """
        if isinstance(runs, (bool, np.bool_)) or not isinstance(runs, (int, np.integer)) or runs < 2:
            raise ProblemError(f"runs: expected an integer number of runs >= 2, got {runs!r}")
        P, N, runs = self.problem, self.N, int(runs)
        if not (seed is None or isinstance(seed, np.random.Generator)
                or (isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)) and seed >= 0)):
            raise ProblemError(f"seed: expected a non-negative integer, a numpy Generator or None, got {seed!r}")
        rng = np.random.default_rng(seed)
        z = self._germ_samples(runs, rng)
        fam = self._families()
        for i, g in enumerate(P.w.germs):
            for j in range(N):
                fam[("w", j, i)] = g.family
        cache: dict = {}

        def psi(key, d):
            if (key, d) not in cache:
                cache[key, d] = fam[key].evaluate(d, z[key])[:, d]
            return cache[key, d]

        def basis_values(B):
            out = np.ones((runs, len(B)))
            for b, index in enumerate(B):
                for key, d in index:
                    out[:, b] *= psi(key, d)
            return out

        def realise(vc: VectorChaos, keys):
            return vc.from_germs([z[k] for k in keys]) if vc.germs else np.tile(vc.mean, (runs, 1))

        x = realise(P.x0, [("x0", -1, i) for i in range(len(P.x0.germs))])
        th = realise(P.theta, [("theta", -1, i) for i in range(len(P.theta.germs))])
        F = P.f_function.map(runs)
        xs = np.empty((runs, N + 1, P.n))
        us = np.empty((runs, N, P.m))
        xs[:, 0] = x
        for k in range(N):
            u = basis_values(self.bases[k]) @ self.U[k].T
            w = realise(P.w, [("w", k, i) for i in range(len(P.w.germs))]) if P.nw else np.zeros((runs, 0))
            x = np.asarray(F(x.T, u.T, w.T, th.T)).T.reshape(runs, P.n)
            xs[:, k + 1], us[:, k] = x, u
        if moments:
            frames = []
            for names, V in ((P.state_names, xs), (P.input_names, us)):
                K = V.shape[1]
                frames.append(pd.DataFrame({"k": np.repeat(np.arange(K), len(names)),
                                            "variable": np.tile(np.asarray(names, dtype=object), K),
                                            "mean": V.mean(axis=0).ravel(),
                                            "variance": V.var(axis=0, ddof=1).ravel(), "runs": runs}))
            return pd.concat(frames, ignore_index=True)
        frames = []
        for names, V in ((P.state_names, xs), (P.input_names, us)):
            S, K, d = V.shape
            frames.append(pd.DataFrame({"sample": np.repeat(np.arange(S), K * d),
                                        "k": np.tile(np.repeat(np.arange(K), d), S),
                                        "variable": np.tile(np.asarray(names, dtype=object), S * K),
                                        "value": V.ravel()}))
        return pd.concat(frames, ignore_index=True)

    def __repr__(self) -> str:
        return f"PolynomialSolution(N={self.N}, status={self.status!r}, cost={self.cost:.6g})"
