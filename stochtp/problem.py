"""The stochastic LQ problem: validated once at the door, immutable afterwards.

.. math::

    \\min \\sum_{k=0}^{N-1} \\mathbb E[x'Qx + u'Ru + 2x'Su + q'x + r'u]
          + \\sum_v w_v \\mathbb V[c_v'x + d_v'u]
          + \\mathbb E[x(N)'Q_f x(N) + q_f'x(N)]

subject to ``X(k+1) = A X(k) + B U(k) + E W(k)``, ``X(0) = X0`` and the chance
constraints ``P[lower ≤ c'X + d'U ≤ upper] ≥ prob``, tightened to
``lower ≤ mean ± λ·std ≤ upper``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from .distributions import Distribution, MultivariateNormal, VectorChaos, distribution_from_spec, vector_chaos
from .errors import ProblemError
from .validate import real_array, real_number

__all__ = ["Variance", "Chance", "StochasticLQ", "tightening_factor", "problem_from_dict", "names_of", "distributions_of",
           "ROW_KEYS", "NAME_ALIASES"]

_RULES = ("cantelli", "gaussian")


def tightening_factor(risk: float, rule: str) -> float:
    """``λ`` such that ``mean + λ·std ≤ b`` implies ``P[Y > b] ≤ risk``.

    ``"cantelli"`` is distribution-free: ``P[Y - μ ≥ λσ] ≤ 1/(1+λ²)``, so ``λ = sqrt((1-risk)/risk)``;
    ``"gaussian"`` uses the normal quantile ``Φ⁻¹(1 - risk)``.
    """
    risk = real_number(risk, "risk", "a probability in (0, 1)")
    if not 0.0 < risk < 1.0:
        raise ProblemError(f"risk: expected a probability in (0, 1), got {risk!r}")
    if not isinstance(rule, str) or rule not in _RULES:
        raise ProblemError(f"rule: expected one of {list(_RULES)}, got {rule!r}")
    if rule == "cantelli":
        return float(np.sqrt((1.0 - risk) / risk))
    from scipy.special import ndtri  # the normal quantile, as scipy.stats.norm.ppf computes it

    return float(ndtri(1.0 - risk))


def _resolve_index(value, names: Sequence[str], what: str, argname: str) -> int:
    if isinstance(value, str):
        if value not in names:
            raise ProblemError(f"{argname}: unknown {what} name {value!r}; expected one of {list(names)}")
        return list(names).index(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ProblemError(f"{argname}: expected a {what} index or name, got {value!r}")
    if not 0 <= int(value) < len(names):
        raise ProblemError(f"{argname}: {what} index {value} out of range 0..{len(names) - 1}")
    return int(value)


def _resolve_row(owner, n: int, m: int, state_names, input_names, argname: str):
    """The output row ``(c, d)`` of a :class:`Variance` or :class:`Chance`."""
    given = [owner.state is not None, owner.input is not None, owner.c is not None or owner.d is not None]
    if sum(given) != 1:
        raise ProblemError(f"{argname}: give exactly one of state=, input= or c=/d=")
    c, d = np.zeros(n), np.zeros(m)
    if owner.state is not None:
        c[_resolve_index(owner.state, state_names, "state", f"{argname}.state")] = 1.0
    elif owner.input is not None:
        d[_resolve_index(owner.input, input_names, "input", f"{argname}.input")] = 1.0
    else:
        if owner.c is not None:
            c = _vector(owner.c, n, f"{argname}.c")
        if owner.d is not None:
            d = _vector(owner.d, m, f"{argname}.d")
        if not (np.any(c) or np.any(d)):
            raise ProblemError(f"{argname}: c and d are both zero")
    return c, d


def _output_label(c, d, state_names, input_names) -> str:
    text = ""
    for coef, name in [*zip(c, state_names, strict=True), *zip(d, input_names, strict=True)]:
        if coef == 0:
            continue
        sign = "-" if coef < 0 else "+"
        term = name if abs(coef) == 1 else f"{abs(coef):g}·{name}"
        text = (f"-{term}" if sign == "-" else term) if not text else f"{text} {sign} {term}"
    return text


@dataclass(frozen=True)
class Variance:
    """A variance penalty ``weight · V[c'x + d'u]`` in every stage cost.

    Give the output as ``state=`` (index or name), ``input=``, or ``c=``/``d=`` (exactly one of
    the three; the problem checks it).  Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    state : int or str, optional
        The state the output is: its index or its name.
    input : int or str, optional
        The input the output is: its index or its name.
    c : array_like, optional
        The output's weights on the states, ``(n,)`` (zero when only ``d`` is given).
    d : array_like, optional
        The output's weights on the inputs, ``(m,)`` (zero when only ``c`` is given).
    weight : float
        The penalty's weight, a finite number ``≥ 0``.
    """

    state: int | str | None = None
    input: int | str | None = None
    c: ArrayLike | None = None
    d: ArrayLike | None = None
    weight: float = 1.0

    def __post_init__(self):
        w = real_number(self.weight, "Variance weight", "a finite number >= 0")
        if w < 0:
            raise ProblemError(f"Variance weight: expected a finite number >= 0, got {self.weight!r}")


@dataclass(frozen=True)
class Chance:
    """A chance constraint ``P[lower ≤ c'x + d'u ≤ upper] ≥ prob``.

    It is tightened to ``lower ≤ mean - λ·std`` and ``mean + λ·std ≤ upper``.  A
    two-sided constraint splits the risk ``1 - prob`` equally between its sides
    (Cantelli then gives the paper's ``λ = sqrt((1+p)/(1-p))``, 3 at p = 0.8); a
    one-sided one takes all of it.  ``rule="gaussian"`` uses the normal quantile.

    Give the output as for :class:`Variance`.  Each parameter is kept as the attribute of the same
    name.

    Parameters
    ----------
    state : int or str, optional
        The state the output is: its index or its name.
    input : int or str, optional
        The input the output is: its index or its name.
    c : array_like, optional
        The output's weights on the states, ``(n,)`` (zero when only ``d`` is given).
    d : array_like, optional
        The output's weights on the inputs, ``(m,)`` (zero when only ``c`` is given).
    lower : float, optional
        The lower bound; none when omitted.
    upper : float, optional
        The upper bound (``> lower``); none when omitted.  At least one bound is given.
    prob : float
        The probability the output must stay within the bounds with, in (0, 1).
    rule : {"cantelli", "gaussian"}
        The tightening: Cantelli's distribution-free bound, or the normal quantile.

    Examples
    --------
    >>> import stochtp as st
    >>> round(st.Chance(state=0, lower=-2, upper=2, prob=0.8).tightening, 12)
    3.0
    """

    state: int | str | None = None
    input: int | str | None = None
    c: ArrayLike | None = None
    d: ArrayLike | None = None
    lower: float | None = None
    upper: float | None = None
    prob: float = 0.8
    rule: str = "cantelli"

    def __post_init__(self):
        p = real_number(self.prob, "Chance prob", "a probability in (0, 1)")
        if not 0.0 < p < 1.0:
            raise ProblemError(f"Chance prob: expected a probability in (0, 1), got {self.prob!r}")
        if not isinstance(self.rule, str) or self.rule not in _RULES:
            raise ProblemError(f"Chance rule: expected one of {list(_RULES)}, got {self.rule!r}")
        for side in ("lower", "upper"):
            v = getattr(self, side)
            if v is not None:
                real_number(v, f"Chance {side}", "a finite number (leave it None for no bound)")
        if self.lower is None and self.upper is None:
            raise ProblemError("Chance: give lower=, upper= or both")
        if self.lower is not None and self.upper is not None and not float(self.lower) < float(self.upper):
            raise ProblemError(f"Chance: expected lower < upper, got lower={self.lower}, upper={self.upper}")

    @property
    def two_sided(self) -> bool:
        """Whether both bounds are given."""
        return self.lower is not None and self.upper is not None

    @property
    def risk_per_side(self) -> float:
        """The risk ``1 - prob`` of each side: half of it for a two-sided constraint."""
        risk = 1.0 - float(self.prob)
        return risk / 2.0 if self.two_sided else risk

    @property
    def tightening(self) -> float:
        """The factor ``λ`` of the tightened constraint ``mean ± λ·std``."""
        return tightening_factor(self.risk_per_side, self.rule)


@dataclass(frozen=True)
class ChanceRow:
    """A chance constraint resolved against a problem: vectors, bounds, time range."""

    index: int
    c: np.ndarray
    d: np.ndarray
    lower: float | None
    upper: float | None
    tightening: float
    prob: float
    rule: str
    label: str

    @property
    def two_sided(self) -> bool:
        return self.lower is not None and self.upper is not None

    @property
    def involves_input(self) -> bool:
        return bool(np.any(self.d))

    @property
    def scale(self) -> float:
        """The magnitude tolerances on this constraint are relative to: ``max(1, |bounds|)``."""
        return max(1.0, *(abs(b) for _, b in self.sides))

    def margin(self, side: str, mean, std):
        """How far ``mean ∓ λ·std`` lies inside the bound of ``side`` (negative outside); arrays
        broadcast."""
        if side == "lower":
            return mean - self.tightening * std - self.lower
        if side == "upper":
            return self.upper - mean - self.tightening * std
        raise ProblemError(f"side: expected 'lower' or 'upper', got {side!r}")

    @property
    def risk_per_side(self) -> float:
        """The violation probability each side may have: ``1 − prob``, split between two sides."""
        return (1.0 - self.prob) / (2.0 if self.two_sided else 1.0)

    def steps(self, N: int) -> range:
        """``k = 0..N`` for state constraints, ``0..N-1`` when an input enters."""
        return range(N) if self.involves_input else range(N + 1)

    @property
    def sides(self) -> list[tuple[str, float]]:
        return [(s, b) for s, b in (("lower", self.lower), ("upper", self.upper)) if b is not None]


def _matrix(value, shape, name) -> np.ndarray:
    a = real_array(value, name, f"shape {shape}")
    if a.ndim == 0 and shape == (1, 1):
        a = a.reshape(1, 1)
    if a.shape != shape:
        raise ProblemError(f"{name}: expected shape {shape}, got {a.shape}")
    a = a.copy()
    a.setflags(write=False)
    return a


def _square(value, n, name) -> np.ndarray:
    """A weight matrix ``(n, n)``; a scalar is accepted when ``n = 1``."""
    a = real_array(value, name, f"shape ({n}, {n})")
    return np.atleast_2d(a) if a.ndim < 2 else a


def _vector(value, n, name) -> np.ndarray:
    a = np.atleast_1d(real_array(value, name, f"a vector of shape ({n},)"))
    if a.shape == (n, 1) or a.shape == (1, n):
        a = a.ravel()
    if a.shape != (n,):
        raise ProblemError(f"{name}: expected shape ({n},), got {a.shape}")
    a = a.copy()
    a.setflags(write=False)
    return a


def _check_psd(M, name, *, definite=False, hint=""):
    # Tolerances relative to the matrix itself, after the symmetric diagonal equilibration
    # D^{-1/2} M D^{-1/2} (D = diag M): definiteness does not change under it, and badly scaled
    # but valid data (weights from 1e-6 to 1e6) pass while a truly indefinite matrix does not.
    scale = float(np.abs(M).max())
    asym = float(np.abs(M - M.T).max())
    if asym > 1e-10 * scale:
        raise ProblemError(f"{name}: expected a symmetric matrix, got max |{name} - {name}'| = {asym:.3g}")
    Ms = 0.5 * (M + M.T)
    diag = np.diag(Ms)
    root = np.sqrt(np.where(diag > 0, diag, 1.0))
    ev_eq = np.linalg.eigvalsh(Ms / np.outer(root, root)) if scale > 0 else np.zeros(len(M))
    smallest = float(np.linalg.eigvalsh(Ms).min())
    if definite and (scale == 0.0 or np.any(diag <= 0) or ev_eq.min() <= 1e-12 * np.abs(ev_eq).max()):
        raise ProblemError(f"{name}: expected positive definite, smallest eigenvalue {smallest:.3g}{hint}")
    if np.any(diag < 0) or ev_eq.min() < -1e-10 * max(np.abs(ev_eq).max(), 1e-300):
        raise ProblemError(f"{name}: expected positive semidefinite, smallest eigenvalue {smallest:.3g}")


def _names(names, count, prefix, argname):
    if names is None:
        return tuple(f"{prefix}{i + 1}" for i in range(count))
    if isinstance(names, str):
        names = [names]
    try:
        names = tuple(names)
    except TypeError:
        raise ProblemError(f"{argname}: expected a sequence of {count} non-empty strings, got "
                           f"{type(names).__name__} {names!r}") from None
    if len(names) != count or not all(isinstance(s, str) and s for s in names):
        raise ProblemError(f"{argname}: expected {count} non-empty strings, got {list(names)}")
    if len(set(names)) != count:
        raise ProblemError(f"{argname}: names must be unique, got {list(names)}")
    return names


def _row_sequence(rows, cls, argname) -> tuple:
    """``variance=`` / ``chance=``: one object of ``cls`` or a list/tuple of them."""
    if isinstance(rows, cls):
        return (rows,)
    if rows is None:
        return ()
    if not isinstance(rows, (list, tuple)):
        raise ProblemError(f"{argname}: expected a st.{cls.__name__} or a list of them, got "
                           f"{type(rows).__name__} {rows!r}")
    return tuple(rows)


def variance_rows(variance: Sequence[Variance], n: int, m: int, state_names, input_names) -> tuple:
    """``(c, d, weight)`` of each :class:`Variance` (``variance[i]`` named in its errors)."""
    rows = []
    for i, v in enumerate(variance):
        if not isinstance(v, Variance):
            raise ProblemError(f"variance[{i}]: expected st.Variance, got {v!r}")
        c, d = _resolve_row(v, n, m, state_names, input_names, f"variance[{i}]")
        rows.append((c, d, float(v.weight)))
    return tuple(rows)


def chance_rows(chance: Sequence[Chance], n: int, m: int, state_names, input_names) -> tuple[ChanceRow, ...]:
    """The :class:`ChanceRow` of each :class:`Chance` (``chance[i]`` named in its errors)."""
    rows = []
    for i, ch in enumerate(chance):
        if not isinstance(ch, Chance):
            raise ProblemError(f"chance[{i}]: expected st.Chance, got {ch!r}")
        c, d = _resolve_row(ch, n, m, state_names, input_names, f"chance[{i}]")
        label = _output_label(c, d, state_names, input_names)
        lo = "" if ch.lower is None else f"{float(ch.lower):g} ≤ "
        hi = "" if ch.upper is None else f" ≤ {float(ch.upper):g}"
        rows.append(ChanceRow(i, c, d, None if ch.lower is None else float(ch.lower),
                              None if ch.upper is None else float(ch.upper), ch.tightening, float(ch.prob),
                              ch.rule, f"P[{lo}{label}{hi}] ≥ {float(ch.prob):g}"))
    return tuple(rows)


class StochasticLQ:
    """A stochastic linear-quadratic optimal control problem.

    Parameters
    ----------
    A : (n, n) array_like
        The state matrix of ``X(k+1) = A X(k) + B U(k) + E W(k)``.
    B : (n, m) array_like
        The input matrix (a length-n vector is one input).
    E : (n, n_w) array_like, optional
        Noise input matrix, the identity by default.
    x0 : list of distributions, MultivariateNormal, distribution or float
        The law of the initial state: one distribution per state, a
        :class:`~stochtp.MultivariateNormal`, or one distribution / number when ``n = 1``.
    w : list of distributions, MultivariateNormal or callable
        The law of the noise: one distribution per noise component (i.i.d. over time), a
        :class:`~stochtp.MultivariateNormal`, or a callable ``k -> list`` for non-i.i.d. noise.
    Q, R, S, q, r, Qf, qf : array_like, optional
        Stage cost ``E[x'Qx + u'Ru + 2x'Su + q'x + r'u]`` and terminal cost
        ``E[x'Qf x + qf'x]``; zero by default.  ``R`` must be positive definite.
    variance : sequence of Variance
        The variance penalties of the stage cost (:class:`Variance`; one alone is accepted).
    chance : sequence of Chance
        The chance constraints, at every step (:class:`Chance`; one alone is accepted).
    state_names, input_names : sequence of str, optional
        The names of the states and inputs; ``x1.., u1..`` by default.

    Examples
    --------
    The paper's Example 1 (x+ = 2x + u + w):

    >>> import stochtp as st
    >>> p = st.StochasticLQ(2.0, 1.0, x0=[st.Uniform(0.6, 1.4)], w=[st.Normal(0, 0.5)],
    ...                     R=1.0, chance=[st.Chance(state=0, lower=-2, upper=2, prob=0.8)],
    ...                     state_names=["x"], input_names=["u"])
    >>> p.n, p.m
    (1, 1)
    """

    def __init__(self, A: ArrayLike, B: ArrayLike, E: ArrayLike | None = None, *, x0, w,
                 Q: ArrayLike | None = None, R: ArrayLike | None = None, S: ArrayLike | None = None,
                 q: ArrayLike | None = None, r: ArrayLike | None = None, Qf: ArrayLike | None = None,
                 qf: ArrayLike | None = None, variance: Sequence[Variance] | Variance = (),
                 chance: Sequence[Chance] | Chance = (), state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None):
        A_arr = real_array(A, "A", "a square (n, n) matrix")
        A_arr = np.atleast_2d(A_arr) if A_arr.ndim < 2 else A_arr
        if A_arr.ndim != 2 or A_arr.shape[0] != A_arr.shape[1] or A_arr.size == 0:
            raise ProblemError(f"A: expected a square (n, n) matrix, got shape {A_arr.shape}")
        n = A_arr.shape[0]
        self.A = _matrix(A_arr, (n, n), "A")
        B_arr = real_array(B, "B", f"shape (n, m) = ({n}, m): one row per state, one column per input")
        if B_arr.ndim <= 1:
            B_arr = B_arr.reshape(n, 1) if B_arr.size == n else B_arr.reshape(1, -1)
        if B_arr.ndim != 2 or B_arr.shape[0] != n or B_arr.shape[1] == 0:
            raise ProblemError(f"B: expected shape (n, m) = ({n}, m) (one row per state, one column per "
                               f"input; a length-{n} vector is one input), got shape {np.shape(B)}")
        m = B_arr.shape[1]
        self.B = _matrix(B_arr, (n, m), "B")
        if E is None:
            E_arr = np.eye(n)
        else:
            E_arr = real_array(E, "E", f"shape (n, n_w) = ({n}, n_w): one row per state, one column per "
                                       "noise component")
            if E_arr.ndim <= 1:
                E_arr = E_arr.reshape(n, -1) if E_arr.size % n == 0 and E_arr.size > 0 else E_arr.reshape(1, -1)
            if E_arr.ndim != 2 or E_arr.shape[0] != n or E_arr.shape[1] == 0:
                raise ProblemError(f"E: expected shape (n, n_w) = ({n}, n_w) (one row per state, one column "
                                   f"per noise component), got shape {np.shape(E)}")
        self.E = _matrix(E_arr, (n, E_arr.shape[1]), "E")
        nw = self.E.shape[1]
        self.n, self.m, self.nw = n, m, nw

        self.state_names = _names(state_names, n, "x", "state_names")
        self.input_names = _names(input_names, m, "u", "input_names")
        if set(self.state_names) & set(self.input_names):
            raise ProblemError("state_names and input_names must not share a name")

        self.Q = _matrix(np.zeros((n, n)) if Q is None else _square(Q, n, "Q"), (n, n), "Q")
        self.R = _matrix(np.zeros((m, m)) if R is None else _square(R, m, "R"), (m, m), "R")
        S_arr = None if S is None else real_array(S, "S", f"shape (n, m) = ({n}, {m})")
        if S_arr is not None and S_arr.shape != (n, m) and S_arr.size == n * m and S_arr.ndim <= 1:
            S_arr = S_arr.reshape(n, m)
        self.S = _matrix(np.zeros((n, m)) if S_arr is None else S_arr, (n, m), "S")
        self.q = _vector(np.zeros(n) if q is None else q, n, "q")
        self.r = _vector(np.zeros(m) if r is None else r, m, "r")
        self.Qf = _matrix(np.zeros((n, n)) if Qf is None else _square(Qf, n, "Qf"), (n, n), "Qf")
        self.qf = _vector(np.zeros(n) if qf is None else qf, n, "qf")
        _check_psd(self.Q, "Q")
        _check_psd(self.Qf, "Qf")
        _check_psd(self.R, "R", definite=True,
                   hint=" (without a positive definite R the expected-value cost is unbounded below "
                        "or its minimiser is not unique)")
        _check_psd(np.block([[self.Q, self.S], [self.S.T, self.R]]), "[[Q, S], [S', R]] (joint stage cost)")

        self.variance = _row_sequence(variance, Variance, "variance")
        self.chance = _row_sequence(chance, Chance, "chance")
        self.variance_rows = variance_rows(self.variance, n, m, self.state_names, self.input_names)
        self.chance_rows = chance_rows(self.chance, n, m, self.state_names, self.input_names)

        self._x0_input = x0
        self.x0 = vector_chaos(x0 if not (n == 1 and isinstance(x0, (Distribution, int, float))) else [x0], n, "x0")
        self._w_input = w
        self._noise_cache: dict[int, VectorChaos] = {}
        self._noise_inputs: dict[int, object] = {}  # what the noise callable returned, validated
        if callable(w) and not isinstance(w, (Distribution, MultivariateNormal)):
            self._noise_fn: Callable | None = w
            self._noise_iid = None
            self.noise(0)  # validate the first step at the door
        else:
            self._noise_fn = None
            w_list = w if not (nw == 1 and isinstance(w, (Distribution, int, float))) else [w]
            self._noise_iid = vector_chaos(w_list, nw, "w")
        self._frozen = True

    def __setattr__(self, name, value):
        # validated once at the door, immutable afterwards (a changed copy: ``problem.replace(...)``)
        if getattr(self, "_frozen", False):
            raise AttributeError(f"StochasticLQ is immutable: cannot set {name!r}; use problem.replace({name}=...)")
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        raise AttributeError(f"StochasticLQ is immutable: cannot delete {name!r}")

    # -- noise -------------------------------------------------------------------------------
    @property
    def iid(self) -> bool:
        """Whether the noise is i.i.d. over time."""
        return self._noise_fn is None

    def noise(self, k: int) -> VectorChaos:
        """Give the chaos of ``W(k)``.

        A noise callable is called once per step, and what it returns is validated (a
        :class:`~stochtp.ProblemError` naming ``w`` and the step otherwise) and kept.

        Parameters
        ----------
        k : int
            The step, ``≥ 0`` (any step for i.i.d. noise).

        Returns
        -------
        VectorChaos
            The chaos of the noise at that step.
        """
        if self._noise_iid is not None:
            return self._noise_iid
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ProblemError(f"k: expected a step index >= 0, got {k!r}")
        k = int(k)
        if k not in self._noise_cache:
            try:
                value = self._noise_fn(k)
            except Exception as exc:  # the user's callable: report it as bad input, naming the step
                raise ProblemError(f"w: the noise callable raised {type(exc).__name__}: {exc} at k = {k} "
                                   "(expected a list of distributions for every step k >= 0)") from exc
            if isinstance(value, (str, bytes)):
                raise ProblemError(f"w({k}): the noise callable returned {value!r}; expected a list of "
                                   f"{self.nw} distributions or a MultivariateNormal")
            if not isinstance(value, (Distribution, MultivariateNormal, int, float, np.ndarray, dict)) \
                    and value is not None:
                try:  # any iterable (a generator too): read once, kept as a list
                    value = list(value)
                except TypeError:
                    pass  # vector_chaos names the type
            self._noise_cache[k] = vector_chaos(value, self.nw, f"w({k})")
            self._noise_inputs[k] = value
        return self._noise_cache[k]

    def _noise_input(self, k: int):
        """The distributions of ``W(k)`` as given (validated): a list, or a MultivariateNormal."""
        self.noise(k)
        value = self._w_input if self._noise_fn is None else self._noise_inputs[int(k)]
        return [value] if isinstance(value, (Distribution, int, float)) else value

    # -- derived weights ---------------------------------------------------------------------
    @cached_property
    def fluctuation_weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Q̃, R̃, S̃)``: the stage weights of the zero-mean part, variance penalties included."""
        Qt, Rt, St = self.Q.copy(), self.R.copy(), self.S.copy()
        for c, d, w in self.variance_rows:
            Qt += w * np.outer(c, c)
            Rt += w * np.outer(d, d)
            St += w * np.outer(c, d)
        return Qt, Rt, St

    def output(self, variable: str) -> tuple[np.ndarray, np.ndarray]:
        """Give the output row ``(c, d)`` with ``c'x + d'u`` equal to the state or input ``variable``.

        Parameters
        ----------
        variable : str
            The name of a state or an input.

        Returns
        -------
        c : numpy.ndarray
            The weights on the states, ``(n,)``.
        d : numpy.ndarray
            The weights on the inputs, ``(m,)``.
        """
        names = list(self.variables)
        if not isinstance(variable, str) or variable not in names:
            raise ProblemError(f"variable: expected one of {names}, got {variable!r}")
        i = names.index(variable)
        c, d = np.zeros(self.n), np.zeros(self.m)
        if i < self.n:
            c[i] = 1.0
        else:
            d[i - self.n] = 1.0
        return c, d

    @property
    def variables(self) -> tuple[str, ...]:
        """The names of the states, then of the inputs."""
        return self.state_names + self.input_names

    # -- copies and identity -----------------------------------------------------------------
    def replace(self, **changes) -> StochasticLQ:
        """Make a new problem with some arguments changed (validated again).

        Parameters
        ----------
        **changes
            Arguments of the constructor (``A``, ``w``, ``chance``, …) and their new values.

        Returns
        -------
        StochasticLQ
            The new problem; this one is unchanged.

        Raises
        ------
        ProblemError
            An unknown argument, or new values that are invalid.
        """
        args = dict(A=self.A, B=self.B, E=self.E, x0=self._x0_input, w=self._w_input, Q=self.Q, R=self.R,
                    S=self.S, q=self.q, r=self.r, Qf=self.Qf, qf=self.qf, variance=self.variance,
                    chance=self.chance, state_names=self.state_names, input_names=self.input_names)
        unknown = set(changes) - set(args)
        if unknown:
            raise ProblemError(f"replace: unknown argument(s) {sorted(unknown)}")
        args.update(changes)
        A, B, E = args.pop("A"), args.pop("B"), args.pop("E")
        return StochasticLQ(A, B, E, **args)

    def to_spec(self) -> dict:
        """A plain description of the problem (JSON-compatible); raises for callable noise."""
        if self._noise_fn is not None:
            raise ProblemError("w: a problem with callable (non-i.i.d.) noise has no plain spec")

        def dist_spec(d):
            if isinstance(d, MultivariateNormal):
                return d.to_spec()
            if isinstance(d, (list, tuple)):
                return [dist_spec(x) for x in d]
            if isinstance(d, Distribution):
                return d.to_spec()
            return {"dist": "deterministic", "value": float(d)}

        def row(obj):
            out = {}
            for key in ("state", "input", "c", "d", "weight", "lower", "upper", "prob", "rule"):
                if hasattr(obj, key):
                    v = getattr(obj, key)
                    if v is None:
                        continue
                    out[key] = np.asarray(v).tolist() if key in ("c", "d") else v
            return out

        return {
            "A": self.A.tolist(), "B": self.B.tolist(), "E": self.E.tolist(),
            "x0": dist_spec(self._x0_input), "w": dist_spec(self._w_input),
            "Q": self.Q.tolist(), "R": self.R.tolist(), "S": self.S.tolist(), "q": self.q.tolist(),
            "r": self.r.tolist(), "Qf": self.Qf.tolist(), "qf": self.qf.tolist(),
            "variance": [row(v) for v in self.variance], "chance": [row(c) for c in self.chance],
            "state_names": list(self.state_names), "input_names": list(self.input_names),
        }

    def spec_hash(self) -> str:
        """A hash of :meth:`to_spec`, stable across processes and sessions."""
        text = json.dumps(self.to_spec(), sort_keys=True, default=float)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def __reduce__(self):
        # Ship problems between processes as their plain spec, never as live objects.
        if self._noise_fn is None:
            return (problem_from_dict, (self.to_spec(),))
        return (_from_state, (self.__dict__.copy(),))

    def __repr__(self) -> str:
        return (f"StochasticLQ(n={self.n}, m={self.m}, nw={self.nw}, states={list(self.state_names)}, "
                f"inputs={list(self.input_names)}, variance={len(self.variance)}, chance={len(self.chance)})")


def _from_state(state: dict) -> StochasticLQ:
    obj = StochasticLQ.__new__(StochasticLQ)
    obj.__dict__.update(state)
    return obj


# -- the plain spec of a problem -------------------------------------------------------------------
ROW_KEYS = {"variance": {"state", "input", "c", "d", "weight"},
             "chance": {"state", "input", "c", "d", "lower", "upper", "prob", "rule"}}
#: The other spelling of the name lists: the spec key ``states`` is the argument ``state_names``.
NAME_ALIASES = {"states": "state_names", "inputs": "input_names"}


def names_of(table: dict, where: str = "") -> dict:
    """``{"state_names": ..., "input_names": ...}`` from ``states``/``state_names`` (and inputs) of
    ``table``, which loses those keys; both spellings of one is an error."""
    out = {}
    for short, long in NAME_ALIASES.items():
        if short in table and long in table:
            raise ProblemError(f"{where}{long}: give {short} or {long}, not both (they are the same list)")
        if short in table or long in table:
            out[long] = table.pop(short) if short in table else table.pop(long)
    return out


def distributions_of(value, where):
    """The distribution (or list of them) of a spec's ``x0`` or ``w`` entry, ``where`` naming it in errors."""
    if isinstance(value, dict):
        return distribution_from_spec(value, where)
    if not isinstance(value, (list, tuple)):
        raise ProblemError(f"{where}: expected a list of distribution tables, got {value!r}")
    return [distribution_from_spec(v, f"{where}[{i}]") for i, v in enumerate(value)]


def problem_from_dict(spec: dict) -> StochasticLQ:
    """Build a problem from the dict of :meth:`StochasticLQ.to_spec`."""
    spec = dict(spec)
    rows = {}
    for kind, cls in (("variance", Variance), ("chance", Chance)):
        items = []
        for i, row in enumerate(spec.pop(kind, []) or []):
            if not isinstance(row, dict):
                raise ProblemError(f"{kind}[{i}]: expected a table, got {row!r}")
            unknown = set(row) - ROW_KEYS[kind]
            if unknown:
                raise ProblemError(f"{kind}[{i}]: unknown key(s) {sorted(unknown)}; expected {sorted(ROW_KEYS[kind])}")
            items.append(cls(**row))
        rows[kind] = items
    for key in ("A", "B", "x0", "w"):
        if key not in spec:
            raise ProblemError(f"{key}: missing (required)")
    x0 = distributions_of(spec.pop("x0"), "x0")
    w = distributions_of(spec.pop("w"), "w")
    A, B, E = spec.pop("A"), spec.pop("B"), spec.pop("E", None)
    x0 = x0 if isinstance(x0, (list, MultivariateNormal)) else [x0]
    w = w if isinstance(w, (list, MultivariateNormal)) else [w]
    names = names_of(spec)
    return StochasticLQ(A, B, E, x0=x0, w=w, **rows, **names, **spec)
