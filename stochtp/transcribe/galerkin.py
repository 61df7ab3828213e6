"""Galerkin PCE of polynomial dynamics: the causal truncated basis, the exact projection, one NLP.

**Basis.**  The germs of step ``k`` are those of ``X0`` and ``Θ`` and those of ``W(j)`` for
``k − K ≤ j ≤ k − 1`` (all ``j < k`` without a memory cap ``K``).  The basis ``B_k`` of ``X(k)``
and ``U(k)`` is every product of orthonormal polynomials of these germs of total degree at most
``d``.  Causality holds by construction: ``U(k)`` sees ``W(0..k−1)`` only.

**Projection.**  ``f`` is evaluated instruction by instruction on chaos expansions: sums are
exact, and the product of two expansions is expanded exactly with the univariate linearisation
coefficients ``E[ψ_a ψ_b ψ_c]`` of each germ's family (Gauss quadrature with ``a + b + 1`` nodes,
exact), the multivariate ones being their products over the germs.  No intermediate result is
truncated, so the coefficients of ``f(X(k), U(k), W(k), Θ)`` are exact; ``X(k+1)`` keeps those on
``B_{k+1}`` (the Galerkin projection, the basis being orthonormal) and the mean square of the
rest is reported as the truncation error.  Expected costs are the mean coefficients of the cost
polynomials, exact too.

**NLP.**  Multiple shooting: the coefficients of ``U(k)`` and ``X(k+1)`` are the variables, the
projected dynamics equality constraints, ``X(0)``'s coefficients the NLP's parameter.  Each stage's
projection, its Jacobian and the Hessian of its Lagrangian are SX functions built once per pattern
of noise windows (with a memory cap one for every step, the opening steps embedded into it) and
called on the MX variables; the constraint Jacobian (block bidiagonal) and the Hessian of the
Lagrangian (block diagonal) are assembled from their blocks and handed to IPOPT, which solves with
these exact derivatives.  Chance constraints are ``m ≤ b`` and ``κ(λ²v − (b − m)²) ≤ 0`` as in
:mod:`stochtp.transcribe.pce`.
"""

from __future__ import annotations

import time
from functools import cache
from itertools import product as cartesian

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..basis import Family
from ..checks import _physical_memory
from ..errors import ProblemError, SolveError, classify_status
from ..polynomial import PolynomialOCP, PolynomialSolution
from ..settings import Settings, resolve_settings
from ..solution import Attempt, SolverStats
from .base import cone_scale, iteration_count
from .pce import to_casadi

__all__ = ["solve_galerkin", "GalerkinTranscription", "step_basis", "linearisation"]

#: Estimated bytes per symbolic operation of the projection (CasADi SX node plus bookkeeping).
BYTES_PER_TERM = 200.0
#: The largest estimated number of symbolic terms the projection may take.
MAX_TERMS = 3e7


@cache
def linearisation(family: Family, a: int, b: int) -> tuple[tuple[int, float], ...]:
    """``ψ_a ψ_b = Σ_c t_c ψ_c`` for one orthonormal family: the pairs ``(c, t_c)``, ``t_c =
    E[ψ_a ψ_b ψ_c]``, exact by Gauss quadrature with ``a + b + 1`` nodes.

    Examples
    --------
    >>> from stochtp.basis import family
    >>> [(c, round(t, 12)) for c, t in linearisation(family("hermite"), 1, 1)]  # ζ² = 1 + √2 ψ_2
    [(0, 1.0), (2, 1.414213562373)]
    """
    z, w = family.quadrature(a + b + 1)
    P = family.evaluate(a + b, z)
    t = (w * P[:, a] * P[:, b]) @ P
    return tuple((c, float(v)) for c, v in enumerate(t) if abs(v) > 1e-12 * max(1.0, np.abs(t).max()))


def _indices(germs: list, d: int) -> list[tuple]:
    """All multi-indices ``((germ, degree), …)`` over ``germs`` of total degree ≤ ``d``, by degree."""
    out = [()]

    def grow(start: int, left: int, prefix: tuple):
        for g in range(start, len(germs)):
            for e in range(1, left + 1):
                index = prefix + ((germs[g], e),)
                out.append(index)
                grow(g + 1, left - e, index)

    grow(0, d, ())
    # the germs of an index in sorted order: the one form the products produce
    return sorted((tuple(sorted(ix)) for ix in out), key=lambda ix: sum(e for _, e in ix))


def _window(problem: PolynomialOCP, k: int) -> int:
    return k if problem.memory is None else min(k, problem.memory)


def step_basis(problem: PolynomialOCP, window: int) -> tuple[tuple, ...]:
    """The basis of a step whose noise window holds ``window`` steps, as relative multi-indices:
    germ keys ``("x0", -1, i)``, ``("theta", -1, i)`` and ``("w", lag, i)`` (``W(k − lag)``)."""
    germs = ([("x0", -1, i) for i in range(len(problem.x0.germs))]
             + [("theta", -1, i) for i in range(len(problem.theta.germs))]
             + [("w", lag, i) for lag in range(1, window + 1) for i in range(len(problem.w.germs))])
    return tuple(_indices(germs, problem.degree))


def absolute(index: tuple, k: int) -> tuple:
    """A relative multi-index of step ``k`` with the noise germs named by their time ``j``."""
    return tuple(((s, k - lag if s == "w" else -1, i), e) for (s, lag, i), e in index)


class Expansion:
    """A chaos expansion: its multi-indices ``keys`` and the column ``vec`` of its coefficients
    (``DM`` when numeric, ``SX`` when symbolic)."""

    __slots__ = ("keys", "vec")

    def __init__(self, keys: tuple, vec):
        self.keys, self.vec = keys, vec

    @property
    def literal(self) -> bool:
        return self.keys == ((),) and isinstance(self.vec, ca.DM)

    def value(self) -> float:
        return float(self.vec[0])


def _numeric(e: dict) -> Expansion:
    keys = tuple(e)
    return Expansion(keys, ca.DM([float(e[k]) for k in keys]))


class _Algebra:
    """Exact arithmetic on chaos expansions, vectorised: a product of two expansions is
    ``S (a[I] ∘ b[J])`` with ``S`` the sparse matrix of the linearisation coefficients of the pairs."""

    def __init__(self, families: dict):
        self.families = families
        self._pairs: dict = {}
        self._plans: dict = {}

    def expand(self, a: tuple, b: tuple) -> list[tuple[tuple, float]]:
        key = (a, b)
        if key not in self._pairs:
            da, db = dict(a), dict(b)
            factors = []
            for g in sorted(set(da) | set(db)):
                i, j = da.get(g, 0), db.get(g, 0)
                if i and j:
                    factors.append([((g, c), t) for c, t in linearisation(self.families[g], i, j)])
                else:
                    factors.append([((g, i or j), 1.0)])
            terms = []
            for combo in cartesian(*factors):
                t = 1.0
                index = []
                for (g, c), v in combo:
                    t *= v
                    if c:
                        index.append((g, c))
                terms.append((tuple(index), t))
            self._pairs[key] = terms
        return self._pairs[key]

    def _plan(self, ka: tuple, kb: tuple, cap: int | None):
        key = (ka, kb, cap)
        if key not in self._plans:
            where: dict = {}
            left, right, rows, vals = [], [], [], []
            for i, ia in enumerate(ka):
                for j, ib in enumerate(kb):
                    for ic, t in self.expand(ia, ib):
                        if cap is not None and sum(e for _, e in ic) > cap:
                            continue
                        left.append(i)
                        right.append(j)
                        rows.append(where.setdefault(ic, len(where)))
                        vals.append(t)
            if not where:
                where[()] = 0
            S = sp.csc_matrix((vals, (rows, np.arange(len(vals)))), shape=(len(where), len(vals)))
            self._plans[key] = (tuple(where), left, right, to_casadi(S))
        return self._plans[key]

    def mul(self, a: Expansion, b: Expansion, cap: int | None = None) -> Expansion:
        """``a·b`` exactly, keeping only the terms of total degree ``≤ cap`` (all when ``None``)."""
        keys, left, right, S = self._plan(a.keys, b.keys, cap)
        if not left:
            return Expansion(keys, ca.DM([0.0]))
        return Expansion(keys, ca.mtimes(S, a.vec[left] * b.vec[right]))

    def add(self, a: Expansion, b: Expansion, sign: float = 1.0) -> Expansion:
        if a.keys == b.keys:
            return Expansion(a.keys, a.vec + sign * b.vec)
        where = {k: i for i, k in enumerate(a.keys)}
        keys = list(a.keys)
        for k in b.keys:
            if k not in where:
                where[k] = len(keys)
                keys.append(k)
        rows = [where[k] for k in b.keys]
        Pb = sp.csc_matrix((np.full(len(rows), sign), (rows, np.arange(len(rows)))), shape=(len(keys), len(b.keys)))
        Pa = sp.eye(len(keys), len(a.keys), format="csc")
        return Expansion(tuple(keys), ca.mtimes(to_casadi(Pa), a.vec) + ca.mtimes(to_casadi(Pb), b.vec))

    @staticmethod
    def scale(a: Expansion, s: float) -> Expansion:
        return Expansion(a.keys, s * a.vec)

    def power(self, a: Expansion, p: int, cap: int | None = None) -> Expansion:
        """``a**p`` by repeated squaring; the last product keeps the terms of degree ``≤ cap``."""
        out, base = None, a
        while p:
            if p & 1:
                out = base if out is None else self.mul(out, base, cap if p == 1 else None)
            p >>= 1
            if p:
                base = self.mul(base, base)
        return Expansion(((),), ca.DM([1.0])) if out is None else out


def _degree(e: Expansion) -> int:
    return max(sum(d for _, d in key) for key in e.keys)


def _needs(F: ca.Function, inputs: list[list[Expansion]], cap: int | None) -> list:
    """The degree to which each instruction's result is needed, for outputs needed to ``cap``.

    A term of degree ``p`` times one of degree ``q`` has components of total degree at least
    ``|p − q|`` only (``E[ψ_a ψ_b ψ_c] = 0`` unless ``|a_g − b_g| ≤ c_g`` in every germ ``g``), so
    where a product ``r = a·b`` is needed to degree ``D``, ``a`` is needed to ``D + deg b`` and its
    terms above that contribute nothing: dropping them, and the product's terms above ``D``,
    keeps every needed coefficient exact.  ``a**p`` needs ``a`` to ``D + (p − 1) deg a``; sums pass
    the need on.  ``cap = None``: no cap.  CasADi reuses the registers of its work vector, so the
    needs are per instruction (``-1``: the result is not used)."""
    n = F.n_instructions()
    if cap is None:
        return [None] * n
    exprs = None
    deg: dict[int, int] = {}
    const: dict[int, float] = {}
    argdeg = []
    for k in range(n):
        op = F.instruction_id(k)
        i, o = F.instruction_input(k), F.instruction_output(k)
        args = [] if op in (ca.OP_INPUT, ca.OP_CONST) else [deg.get(j, 0) for j in i]
        argdeg.append(args)
        if op == ca.OP_OUTPUT:
            continue
        const.pop(o[0], None)
        if op == ca.OP_INPUT:
            d = _degree(inputs[i[0]][i[1]])
        elif op == ca.OP_CONST:
            d = 0
            const[o[0]] = float(F.instruction_constant(k))
        elif all(a == 0 for a in args):
            if exprs is None:
                exprs = F.instructions_sx()
            d = 0
            if all(j in const for j in i):
                const[o[0]] = float(ca.evalf(exprs[k]))
        elif op in (ca.OP_ADD, ca.OP_SUB):
            d = max(args)
        elif op == ca.OP_MUL:
            d = args[0] + args[1]
        elif op == ca.OP_SQ:
            d = 2 * args[0]
        elif op in (ca.OP_POW, ca.OP_CONSTPOW):
            d = args[0] * int(const[i[1]])
        else:  # negation, doubling, division by a constant
            d = args[0]
        deg[o[0]] = d
        argdeg[k] = (args, int(const[i[1]]) if op in (ca.OP_POW, ca.OP_CONSTPOW) and i[1] in const else 1)
    need: dict[int, int] = {}
    out = [-1] * n
    for k in range(n - 1, -1, -1):
        op = F.instruction_id(k)
        i, o = F.instruction_input(k), F.instruction_output(k)
        if op == ca.OP_OUTPUT:
            need[i[0]] = max(need.get(i[0], -1), cap)
            continue
        D = need.pop(o[0], -1)
        out[k] = D
        if D < 0 or op in (ca.OP_INPUT, ca.OP_CONST):
            continue
        args, p = argdeg[k]
        if op == ca.OP_MUL:
            pass_on = [D + args[1], D + args[0]]
        elif op == ca.OP_SQ:
            pass_on = [D + args[0]]
        elif op in (ca.OP_POW, ca.OP_CONSTPOW):
            pass_on = [D + (p - 1) * args[0], 0]
        else:
            pass_on = [D] * len(i)
        for j, dj in zip(i, pass_on):
            need[j] = max(need.get(j, -1), dj)
    return out


def interpret(F: ca.Function, inputs: list[list[Expansion]], alg: _Algebra,
              cap: int | None = None) -> list[list[Expansion]]:
    """Evaluate an SX function (checked polynomial) on chaos expansions: one list of expansions per
    input (one per entry), the same for the outputs.  With ``cap``, the outputs' terms of degree at
    most ``cap`` are exact and those above may be missing (see :func:`_needs`)."""
    exprs = None
    need = _needs(F, inputs, cap)
    reg: dict[int, Expansion] = {}
    zero = Expansion(((),), ca.DM([0.0]))
    outs = [[zero for _ in range(F.nnz_out(j))] for j in range(F.n_out())]
    for k in range(F.n_instructions()):
        op = F.instruction_id(k)
        i, o = F.instruction_input(k), F.instruction_output(k)
        D = need[k]
        if op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = reg[i[0]]
        elif D is not None and D < 0:
            reg[o[0]] = zero  # the result is not used
        elif op == ca.OP_INPUT:
            reg[o[0]] = inputs[i[0]][i[1]]
        elif op == ca.OP_CONST:
            reg[o[0]] = Expansion(((),), ca.DM([float(F.instruction_constant(k))]))
        elif op == ca.OP_ADD:
            reg[o[0]] = alg.add(reg[i[0]], reg[i[1]])
        elif op == ca.OP_SUB:
            reg[o[0]] = alg.add(reg[i[0]], reg[i[1]], -1.0)
        elif op == ca.OP_MUL:
            a, b = reg[i[0]], reg[i[1]]
            reg[o[0]] = (alg.scale(b, a.value()) if a.literal else alg.scale(a, b.value()) if b.literal
                         else alg.mul(a, b, D))
        elif op == ca.OP_NEG:
            reg[o[0]] = alg.scale(reg[i[0]], -1.0)
        elif op == ca.OP_TWICE:
            reg[o[0]] = alg.scale(reg[i[0]], 2.0)
        elif op == ca.OP_SQ:
            reg[o[0]] = alg.mul(reg[i[0]], reg[i[0]], D)
        elif op == ca.OP_DIV and reg[i[1]].literal:
            reg[o[0]] = alg.scale(reg[i[0]], 1.0 / reg[i[1]].value())
        elif op in (ca.OP_POW, ca.OP_CONSTPOW) and reg[i[1]].literal and not reg[i[0]].literal:
            reg[o[0]] = alg.power(reg[i[0]], int(reg[i[1]].value()), D)
        else:  # an operation on constants only (polynomial_degree refused the others)
            if exprs is None:
                exprs = F.instructions_sx()
            reg[o[0]] = Expansion(((),), ca.DM([float(ca.evalf(exprs[k]))]))
    return outs


def _products(F: ca.Function) -> int:
    return sum(F.instruction_id(k) in (ca.OP_MUL, ca.OP_SQ) for k in range(F.n_instructions()))


def check_size(problem: PolynomialOCP, N: int, fraction: float = 0.5) -> dict:
    """Guard the basis size before building: the counts, or a :class:`ProblemError` giving them
    and the memory the projection would need."""
    L = problem.basis_sizes(N)
    coefficients = int(problem.n * L.sum() + problem.m * L[:-1].sum())
    distinct = sorted({(_window(problem, k), _window(problem, k + 1)) for k in range(N)})
    nwg = len(problem.w.germs)
    products = _products(problem.f_function) + _products(problem.stage_function)
    terms = 0.0
    for win, _ in distinct:
        Lin = float(L[min(win, N)])
        Lw = Lin * (1 + nwg)  # the current noise's germs enter the step too
        terms += max(products, 1) * Lw * Lw * (1 + problem.degree)
    need = BYTES_PER_TERM * terms + 8.0 * coefficients
    have = fraction * _physical_memory()
    if terms > MAX_TERMS or need > have:
        hint = "give memory=K (a memory cap)" if problem.memory is None else "lower the memory K"
        raise ProblemError(
            f"degree/memory: the Galerkin basis of horizon N = {N} has {int(L.max())} functions at its largest "
            f"step ({coefficients} coefficients in all); projecting the dynamics on it would take about "
            f"{terms:.3g} symbolic terms (~{need / 2**30:.3g} GiB, limit {min(have, MAX_TERMS * BYTES_PER_TERM) / 2**30:.3g}"
            f" GiB): {hint} or a lower degree")
    return {"basis": L, "coefficients": coefficients, "terms": terms, "memory_bytes": need}


class GalerkinTranscription:
    """The Galerkin PCE NLP of one :class:`~stochtp.PolynomialOCP` and horizon, built once.

    Parameters
    ----------
    problem : PolynomialOCP
    N : int
    settings : Settings, optional
        IPOPT options (``ipopt``, ``ipopt_chance`` with chance constraints) and CasADi options.
    build : bool
        ``False``: the bases and the step functions only (:meth:`step`, :meth:`stage_block`,
        :meth:`stage`, :meth:`dropped`), without the horizon's NLP.
    """

    def __init__(self, problem: PolynomialOCP, N: int, settings: Settings | None = None, *, build: bool = True):
        t0 = time.perf_counter()
        self.problem, self.N = problem, N
        self.settings = resolve_settings(settings)
        P = problem
        fam = {("x0", -1, i): g.family for i, g in enumerate(P.x0.germs)}
        fam.update({("theta", -1, i): g.family for i, g in enumerate(P.theta.germs)})
        top = N if P.memory is None else P.memory
        for lag in range(0, top + 2):
            fam.update({("w", lag, i): g.family for i, g in enumerate(P.w.germs)})
        self.alg = _Algebra(fam)
        self._bases: dict[int, tuple] = {}
        self._steps: dict[tuple, ca.Function] = {}
        self._costs: dict[int, ca.Function] = {}
        self.windows = [_window(P, k) for k in range(N + 1)]
        self.bases = [self.basis(w) for w in self.windows]
        if build:
            self._build()
        self.build_s = time.perf_counter() - t0

    def basis(self, window: int) -> tuple:
        if window not in self._bases:
            self._bases[window] = step_basis(self.problem, window)
        return self._bases[window]

    # -- chaos of the fixed random inputs ------------------------------------------------------
    def _fixed(self, vc, source: str, lag: int) -> list[dict]:
        out = []
        for r in range(vc.dimension):
            e = {(): float(vc.mean[r])}
            for i, g in enumerate(vc.germs):
                for d in range(g.degree):
                    if g.coefficients[r, d] != 0:
                        e[(((source, lag, i), d + 1),)] = float(g.coefficients[r, d])
            out.append(e)
        return out

    def x0_coefficients(self) -> np.ndarray:
        """``X(0)`` on the basis of step 0: ``(n, L_0)``."""
        B = self.bases[0]
        where = {b: i for i, b in enumerate(B)}
        X = np.zeros((self.problem.n, len(B)))
        for r, e in enumerate(self._fixed(self.problem.x0, "x0", -1)):
            for index, v in e.items():
                X[r, where[index]] = v
        return X

    @staticmethod
    def _expansions(sym, rows: int, B: tuple) -> list[Expansion]:
        L = len(B)
        return [Expansion(B, sym[r * L:(r + 1) * L]) for r in range(rows)]

    # -- the projected step and the costs ------------------------------------------------------
    def _project(self, w_in: int, w_out: int, xs, us, cap: int | None) -> tuple[list, list]:
        """``f`` on the chaos of one step, per state: the coefficients on ``B_{k+1}`` (the Galerkin
        projection) and the sum of squares of the rest (exact only without ``cap``)."""
        P = self.problem
        Bi, Bo = self.basis(w_in), self.basis(w_out)
        ins = [self._expansions(xs, P.n, Bi), self._expansions(us, P.m, Bi),
               [_numeric(e) for e in self._fixed(P.w, "w", 0)],
               [_numeric(e) for e in self._fixed(P.theta, "theta", -1)]]
        outs = interpret(P.f_function, ins, self.alg, cap)[0]
        where = {b: i for i, b in enumerate(Bo)}
        xn, dropped = [], []
        for e in outs:
            shifted = [tuple(((s, lag + 1 if s == "w" else lag, i), d) for (s, lag, i), d in index)
                       for index in e.keys]
            kept = [(where[b], j) for j, b in enumerate(shifted) if b in where]
            lost = [j for j, b in enumerate(shifted) if b not in where]
            place = sp.csc_matrix((np.ones(len(kept)), ([r for r, _ in kept], [j for _, j in kept])),
                                  shape=(len(Bo), len(shifted)))
            xn.append(ca.mtimes(to_casadi(place), e.vec))
            dropped.append(ca.sumsqr(e.vec[lost]) if lost else 0.0)
        return xn, dropped

    def step(self, w_in: int, w_out: int) -> ca.Function:
        """``X(k) , U(k) -> X(k+1)`` for a step with noise windows ``w_in``, ``w_out``: the Galerkin
        projection of ``f``, with only the products that reach a coefficient of ``B_{k+1}``
        (:func:`_needs` with the degree cap)."""
        key = (w_in, w_out)
        if key not in self._steps:
            P = self.problem
            Bi = self.basis(w_in)
            xs, us = ca.SX.sym("x", P.n * len(Bi)), ca.SX.sym("u", P.m * len(Bi))
            xn, _ = self._project(w_in, w_out, xs, us, P.degree)
            self._steps[key] = ca.Function(f"galerkin_step_{w_in}_{w_out}", [xs, us],
                                           [ca.densify(ca.vertcat(*[ca.SX(v) for v in xn]))],
                                           ["x", "u"], ["x_next"])
        return self._steps[key]

    def dropped(self, k: int, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """``E[(f − Πf)²]`` per state at step ``k`` for the coefficients ``X`` ``(n, L_k)`` and ``U``
        ``(m, L_k)``: the sum of squares of what the projection drops, from the full product (an SX
        function per pattern of :meth:`_block_pattern`, built when first asked for)."""
        P = self.problem
        w_in, w_out = self._block_pattern(k)
        key = ("dropped", w_in, w_out)
        if key not in self._steps:
            L = len(self.basis(w_in))
            xs, us = ca.SX.sym("x", P.n * L), ca.SX.sym("u", P.m * L)
            _, lost = self._project(w_in, w_out, xs, us, None)
            self._steps[key] = ca.Function("galerkin_dropped", [xs, us], [ca.vertcat(*[ca.SX(v) for v in lost])])
        Lb = len(self.basis(w_in))
        xe = np.zeros(P.n * Lb)
        ue = np.zeros(P.m * Lb)
        xe[self._positions(self.windows[k], w_in, P.n)] = X.ravel()
        ue[self._positions(self.windows[k], w_in, P.m)] = U.ravel()
        return np.asarray(self._steps[key](xe, ue)).ravel()

    def stage(self, window: int, terminal: bool = False) -> ca.Function:
        """The expected stage (or terminal) cost on the basis of a step with ``window``."""
        key = (window, terminal)
        if key not in self._costs:
            P = self.problem
            B = self.basis(window)
            xs, us = ca.SX.sym("x", P.n * len(B)), ca.SX.sym("u", P.m * len(B))
            if terminal:
                e = interpret(P.terminal_function, [self._expansions(xs, P.n, B)], self.alg, 0)[0][0]
            else:
                e = interpret(P.stage_function, [self._expansions(xs, P.n, B), self._expansions(us, P.m, B)],
                              self.alg, 0)[0][0]
            mean = ca.SX(e.vec[e.keys.index(())]) if () in e.keys else ca.SX(0)
            if not terminal and P.variance_rows:
                # the variance penalties: weight·Σ_b (c'X_b + d'U_b)² over the non-constant basis functions
                L = len(B)
                X = ca.reshape(xs, L, P.n).T  # row r: state r's coefficients
                Um = ca.reshape(us, L, P.m).T
                keep = ca.DM([0.0 if b == () else 1.0 for b in B]).T
                for c, d, w in P.variance_rows:
                    y = ca.mtimes(ca.DM(c).T, X) + ca.mtimes(ca.DM(d).T, Um)
                    mean = mean + w * ca.sumsqr(y * keep)
            self._costs[key] = ca.Function("galerkin_cost", [xs, us], [mean])
        return self._costs[key]

    # -- the NLP -------------------------------------------------------------------------------
    def _chance_rows(self, terminal: bool) -> list[tuple[object, int]]:
        """The chance constraint entries of a stage's block: ``(row, entries)`` for every row (the
        terminal block: the state rows only)."""
        return [(row, 1 + len(row.sides)) for row in self.problem.chance_rows
                if not (terminal and row.involves_input)]

    def _chance_values(self, xs, us, L: int, terminal: bool) -> list:
        """The chance constraints of one stage on its coefficient vectors: per row, the mean ``m``
        (bounded by ``lower``/``upper``) and per side ``κ(λ²v − (b − m)²) ≤ 0`` (``v`` the variance,
        the sum of squares of the non-constant coefficients)."""
        P = self.problem
        out = []
        for row, _ in self._chance_rows(terminal):
            y = ca.mtimes(ca.DM(row.c).T, ca.reshape(xs, L, P.n).T)
            if row.involves_input:
                y = y + ca.mtimes(ca.DM(row.d).T, ca.reshape(us, L, P.m).T)
            mean, var = y[0], ca.sumsqr(y[1:])
            out.append(mean)
            for _, b in row.sides:
                out.append(float(cone_scale(b)) * (row.tightening ** 2 * var - (b - mean) ** 2))
        return out

    def _chance_selection(self, k: int) -> tuple[list[int], list, list]:
        """The entries of the block's chance rows that apply at time ``k`` (inputs' rows at
        ``k = 0``, state rows at ``k = N``, all in between) and their bounds."""
        terminal = k == self.N
        keep, lb, ub, pos = [], [], [], 0
        for row, size in self._chance_rows(terminal):
            if k > 0 or row.involves_input:
                keep += list(range(pos, pos + size))
                lb.append(-np.inf if row.lower is None else row.lower)
                ub.append(np.inf if row.upper is None else row.upper)
                lb += [-np.inf] * len(row.sides)
                ub += [0.0] * len(row.sides)
            pos += size
        return keep, lb, ub

    def _block_pattern(self, k: int) -> tuple[int, int]:
        """The noise windows of the block function step ``k`` uses.  With a memory cap every step
        uses the full pattern ``(K, K)``: a step of the opening ``k < K`` has the basis ``B_k ⊂ B_K``
        (lags ``1..k``) and maps into ``B_{k+1} ⊂ B_K``; embedded into ``B_K`` with zeros, the full
        step loses only the terms of lag ``K + 1``, which are zero, so restricting its result to
        ``B_{k+1}`` is the step itself.  A memory of ``N`` steps or more caps nothing: one pattern per step."""
        if k == self.N:
            return (self.windows[k], -1)
        K = self.problem.memory
        if K is not None and K < self.N:  # the full pattern occurs (at k = K..N-1)
            return (K, K)
        return (self.windows[k], self.windows[k + 1])

    def _positions(self, small: int, big: int, rows: int) -> list[int]:
        """Where the coefficients of ``rows`` variables on ``B_small`` sit among those on ``B_big``."""
        where = {b: i for i, b in enumerate(self.basis(big))}
        Bs, Lb = self.basis(small), len(self.basis(big))
        return [r * Lb + where[b] for r in range(rows) for b in Bs]

    def stage_block(self, k: int) -> tuple[ca.Function, ca.Function, ca.Function]:
        """The constraints of a stage and their derivatives, SX functions built once per pattern
        (:meth:`_block_pattern`):

        - ``g(x, u) = [−F(x, u); c(x, u)]``, the projected step and the chance rows (the defect is
          ``X(k+1) + g`` on its rows, linear in ``X(k+1)``), in the stage order fatrop expects too;
        - ``J(x, u) = ∂g/∂(x, u)``;
        - ``H(x, u, σ, λ)``, the upper triangle of ``∇²(σ ℓ + λ'g)`` in ``(x, u)``.

        The terminal stage ``k = N`` has ``g = c(x)`` (the state rows) and the terminal cost."""
        P = self.problem
        w_in, w_out = self._block_pattern(k)
        terminal = w_out < 0
        key = ("block", w_in, w_out)
        if key not in self._steps:
            L = len(self.basis(w_in))
            xs, us = ca.SX.sym("x", P.n * L), ca.SX.sym("u", P.m * L)
            parts = self._chance_values(xs, us, L, terminal)
            if terminal:
                cost = self.stage(w_in, terminal=True)(xs, us)
            else:
                parts.insert(0, -self.step(w_in, w_out)(xs, us))
                cost = self.stage(w_in)(xs, us)
            g = ca.vertcat(*parts) if parts else ca.SX(0, 1)
            v = ca.vertcat(xs, us)
            sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", g.numel())
            lag = sigma * cost + (ca.dot(lam, g) if g.numel() else 0)
            H = ca.triu(ca.hessian(lag, v)[0])
            name = f"galerkin_block_{w_in}_{'terminal' if terminal else w_out}"
            self._steps[key] = (ca.Function(name + "_g", [xs, us], [g]),
                                ca.Function(name + "_jac", [xs, us], [ca.jacobian(g, v)]),
                                ca.Function(name + "_hess", [xs, us, sigma, lam], [H]))
        return self._steps[key]

    def _stage_maps(self, k: int) -> dict:
        """How stage ``k``'s variables and rows sit in its block function: the positions of
        ``X(k)`` and ``U(k)`` among the block's ``(x, u)``, of ``X(k+1)``'s defect rows and of the
        chance entries that apply among the block's rows, and the block's sizes."""
        P, N = self.problem, self.N
        w_in, w_out = self._block_pattern(k)
        Lb = len(self.basis(w_in))
        nxb, nub = P.n * Lb, P.m * Lb
        xpos = self._positions(self.windows[k], w_in, P.n)
        upos = [nxb + i for i in self._positions(self.windows[k], w_in, P.m)] if k < N else []
        keep, lb, ub = self._chance_selection(k)
        if k < N:
            dpos = self._positions(self.windows[k + 1], w_out, P.n)
            nd = P.n * len(self.basis(w_out))
        else:
            dpos, nd = [], 0
        rows = dpos + [nd + i for i in keep]
        cols = upos if k == 0 else xpos + upos  # X(0) is the parameter, not a variable
        return {"xpos": xpos, "upos": upos, "rows": rows, "cols": cols, "nxb": nxb, "nub": nub, "lb": lb, "ub": ub}

    @staticmethod
    def _embed(v, positions: list[int], size: int):
        """``v`` placed at ``positions`` of a zero vector of ``size`` entries."""
        if len(positions) == size and positions == list(range(size)):
            return v
        E = sp.csc_matrix((np.ones(len(positions)), (positions, np.arange(len(positions)))),
                          shape=(size, len(positions)))
        return ca.mtimes(to_casadi(E), v)

    def _build(self):
        """The NLP over ``z = (U(0), X(1), U(1), …, X(N))``, in MX.

        Each stage's projection is an SX function of the coefficient vectors, built once per
        pattern (with a memory cap one for every step, :meth:`_block_pattern`), and the NLP calls
        it at every step instead of inlining it.  The constraint Jacobian and the Hessian of the
        Lagrangian are assembled from the blocks of :meth:`stage_block`: the Lagrangian is a sum of
        stage terms in ``(X(k), U(k))`` (the defect is linear in ``X(k+1)``), so its Hessian is block
        diagonal over ``(U(0)), (X(1), U(1)), …, (X(N))``, and the Jacobian is block bidiagonal with
        identity blocks on ``X(k+1)``."""
        P, N = self.problem, self.N
        L = [len(B) for B in self.bases]
        self.X0 = self.x0_coefficients()
        self._U_sizes = [P.m * L[k] for k in range(N)]
        self._X_sizes = [P.n * L[k] for k in range(1, N + 1)]
        sizes = []
        for k in range(N):
            sizes += [self._U_sizes[k], self._X_sizes[k]]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.nz = int(offsets[-1])
        zz = ca.MX.sym("z", self.nz)
        parts = ca.vertsplit(zz, offsets.tolist())
        U = list(parts[0::2])
        # X(0)'s coefficients are the NLP's parameter: MPC re-solves from a measured state
        p = ca.MX.sym("x0", P.n * L[0])
        X = [p] + list(parts[1::2])
        maps = [self._stage_maps(k) for k in range(N + 1)]
        xe, ue = [], []
        for k in range(N + 1):
            mp = maps[k]
            xe.append(self._embed(X[k], mp["xpos"], mp["nxb"]))
            if k < N:
                ue.append(self._embed(U[k], [i - mp["nxb"] for i in mp["upos"]], mp["nub"]))
            else:
                ue.append(ca.DM.zeros(mp["nub"], 1))
        g, lbg, ubg, rows = [], [], [], []
        cost = 0
        for k in range(N + 1):
            mp = maps[k]
            Gk = self.stage_block(k)[0](xe[k], ue[k])[mp["rows"]]
            if k < N:
                nx = P.n * L[k + 1]
                Gk = Gk + ca.vertcat(X[k + 1], ca.MX(len(mp["lb"]), 1))
                lbg += [0.0] * nx + mp["lb"]
                ubg += [0.0] * nx + mp["ub"]
                cost = cost + self.stage(self.windows[k])(X[k], U[k])
            else:
                lbg += mp["lb"]
                ubg += mp["ub"]
                cost = cost + self.stage(self.windows[N], terminal=True)(X[N], ca.DM.zeros(P.m * L[N], 1))
            g.append(Gk)
            rows.append(len(mp["rows"]))
        self.n_eq = int(sum(self._X_sizes))
        self.z_parts = parts
        gg = ca.vertcat(*g)
        ng = int(sum(rows))

        # the constraint Jacobian, block row by block row
        blocks = []
        for k in range(N + 1):
            mp = maps[k]
            J = self.stage_block(k)[1](xe[k], ue[k])[mp["rows"], mp["cols"]]
            left = 0 if k == 0 else int(offsets[2 * k - 1])
            cols = [ca.MX(rows[k], left), J]
            if k < N:
                nx = P.n * L[k + 1]
                eye = ca.DM(ca.Sparsity.diag(nx), 1.0)
                cols.append(ca.vertcat(eye, ca.DM(rows[k] - nx, nx)))
            used = sum(int(c.shape[1]) for c in cols)
            if used < self.nz:
                cols.append(ca.MX(rows[k], self.nz - used))
            blocks.append(ca.horzcat(*cols))
        jac = ca.vertcat(*blocks)
        # the Hessian of the Lagrangian: block diagonal
        sigma, lam = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
        lams = ca.vertsplit(lam, np.concatenate([[0], np.cumsum(rows)]).astype(int).tolist())
        hess = []
        for k in range(N + 1):
            mp = maps[k]
            nrows = self.stage_block(k)[0].nnz_out(0)
            lk = self._embed(lams[k], mp["rows"], nrows)
            hess.append(self.stage_block(k)[2](xe[k], ue[k], sigma, lk)[mp["cols"], mp["cols"]])
        H = ca.diagcat(*hess)
        ip = {"mumps_pivot_order": 2, **self.settings.ipopt}  # AMF: measured fastest on these KKT systems
        if P.chance_rows:
            ip = {**self.settings.ipopt_chance, **ip}
        opts = {"print_time": False, "ipopt": ip, **self.settings.casadi,
                "jac_g": ca.Function("nlp_jac_g", [zz, p], [gg, jac], ["x", "p"], ["g", "jac_g_x"]),
                "hess_lag": ca.Function("nlp_hess_l", [zz, p, sigma, lam], [H],
                                        ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])}
        self.nlp = {"x": zz, "p": p, "f": cost, "g": gg}
        self.solver = ca.nlpsol("stochtp_galerkin", "ipopt", self.nlp, opts)
        self.lbg = np.asarray(lbg, dtype=float)
        self.ubg = np.asarray(ubg, dtype=float)

    def initial_guess(self, X0: np.ndarray | None = None) -> np.ndarray:
        """``U = 0`` and ``X(k)`` equal to ``X(0)`` on the germs of ``X0`` (zero elsewhere)."""
        P = self.problem
        X0 = self.X0 if X0 is None else X0
        where0 = {b: i for i, b in enumerate(self.bases[0])}
        parts = []
        for k in range(self.N):
            parts.append(np.zeros(P.m * len(self.bases[k])))
            B = self.bases[k + 1]
            Xk = np.zeros((P.n, len(B)))
            for b, index in enumerate(B):
                if index in where0:
                    Xk[:, b] = X0[:, where0[index]]
            parts.append(Xk.ravel())
        return np.concatenate(parts)

    def guess_from(self, other: PolynomialSolution) -> np.ndarray:
        """A primal starting point from the solution of another horizon ``N'`` of the same problem,
        stretched at its middle (the turnpike): step ``j`` takes step ``j`` of ``other`` in the first
        half, the step as far from its end in the last, and its middle step ``⌊N'/2⌋`` in between.  A
        step whose basis differs from the one it would take (an opening step before the memory ``K`` is
        reached) keeps :meth:`initial_guess`."""
        P, N = self.problem, self.N
        if other.problem is not P:
            raise ProblemError("warm_start: expected a solution of the same PolynomialOCP")
        No = other.N
        half = No // 2

        def source(j: int, last: int) -> int:
            jo = j if j <= half else (No - (N - j) if N - j < No - half else half)
            return min(jo, last)

        default = self.initial_guess()
        parts, pos = [], 0
        for k in range(N):
            for which, j, size, blocks, last in (("u", k, P.m * len(self.bases[k]), other.U, No - 1),
                                                 ("x", k + 1, P.n * len(self.bases[k + 1]), other.X, No)):
                jo = source(j, last)
                block = default[pos:pos + size]
                if _window(P, jo) == self.windows[j] and blocks[jo].size == size:
                    block = np.asarray(blocks[jo], dtype=float).ravel()
                parts.append(block)
                pos += size
        return np.concatenate(parts)

    def solve(self, warm: dict | None = None, x0: np.ndarray | None = None,
              guess: np.ndarray | None = None) -> PolynomialSolution:
        """Solve the NLP; a :class:`~stochtp.SolveError` with IPOPT's status when it fails.

        ``x0``: the coefficients ``(n, L_0)`` of ``X(0)`` on the basis of step 0 (the problem's
        ``x0`` by default; a measured state has its value as the constant coefficient).  ``guess``:
        a primal starting point (:meth:`guess_from`) instead of :meth:`initial_guess`."""
        P, N = self.problem, self.N
        X0 = self.X0 if x0 is None else np.asarray(x0, dtype=float).reshape(self.X0.shape)
        start = self.initial_guess(X0) if guess is None else np.asarray(guess, dtype=float)
        if start.shape != (self.nz,):
            raise ProblemError(f"guess: expected a starting point of shape ({self.nz},), got {start.shape}")
        args = {"lbg": self.lbg, "ubg": self.ubg, "x0": start, "p": X0.ravel()}
        if warm is not None:
            if np.shape(warm.get("x")) != (self.nz,):
                raise ProblemError(f"warm_start: expected 'x' of shape ({self.nz},) for this problem and horizon "
                                   f"N = {N}, got {np.shape(warm.get('x'))}")
            args.update({"x0": warm["x"], "lam_g0": warm["lam_g"], "lam_x0": warm["lam_x"]})
        t0 = time.perf_counter()

        def attempt(status, iters, outcome, message=""):
            return Attempt("galerkin", status, int(iters or 0), self.build_s + time.perf_counter() - t0, outcome,
                           message)

        try:
            out = self.solver(**args)
        except RuntimeError as exc:
            message = f"galerkin solve of horizon N = {N} failed inside the solver: {exc}"
            raise SolveError(message, status="solver_exception", horizon=N,
                             attempts=[attempt("solver_exception", 0, "failed", message)]) from exc
        solve_s = time.perf_counter() - t0
        st = self.solver.stats()
        status = st.get("return_status", "unknown")
        iters = iteration_count(st)
        error = classify_status(status)
        if error is not None:
            message = f"galerkin solve of horizon N = {N} failed: IPOPT returned {status!r} after {iters} iterations"
            outcome = "infeasible_claim" if "Infeasible" in status else "failed"
            raise error(message, status=status, iterations=iters, horizon=N,
                        attempts=[attempt(status, iters, outcome, message)])
        zopt = np.asarray(out["x"]).ravel()
        if not np.all(np.isfinite(zopt)):
            message = f"galerkin solve of horizon N = {N} returned non-finite coefficients"
            raise SolveError(message, status="non_finite", iterations=iters, horizon=N,
                             attempts=[attempt("non_finite", iters, "failed", message)])
        Xs, Us, pos = [X0], [], 0
        for k in range(N):
            Lk, Lk1 = len(self.bases[k]), len(self.bases[k + 1])
            Us.append(zopt[pos:pos + P.m * Lk].reshape(P.m, Lk))
            pos += P.m * Lk
            Xs.append(zopt[pos:pos + P.n * Lk1].reshape(P.n, Lk1))
            pos += P.n * Lk1
        costs = np.empty(N + 1)
        trunc = np.empty((N, P.n))
        for k in range(N):
            costs[k] = float(self.stage(self.windows[k])(Xs[k].ravel(), Us[k].ravel()))
            trunc[k] = self.dropped(k, Xs[k], Us[k])
        costs[N] = float(self.stage(self.windows[N], True)(Xs[N].ravel(), np.zeros(P.m * len(self.bases[N]))))
        bases = [tuple(absolute(b, k) for b in B) for k, B in enumerate(self.bases)]
        stats = SolverStats.from_mapping(
            {"method": "galerkin", "solver_status": status, "iterations": iters, "build_s": self.build_s,
             "solve_s": solve_s, "variables": self.nz, "objective": float(out["f"]),
             "attempts": [attempt(status, iters, "accepted").as_dict()],
             "warm": {"x": zopt, "lam_g": np.asarray(out["lam_g"]).ravel(),
                      "lam_x": np.asarray(out["lam_x"]).ravel()}})
        return PolynomialSolution(P, N, Xs, Us, bases, costs, trunc, status, stats)


def _check_initial(problem: PolynomialOCP):
    """Tightened state constraints at ``k = 0`` hold for the data (else :class:`InfeasibleError`)."""
    from ..errors import InfeasibleError

    mean, cov = problem.x0.mean, problem.x0.covariance
    for row in problem.chance_rows:
        if row.involves_input:
            continue
        m, s = float(row.c @ mean), float(np.sqrt(max(row.c @ cov @ row.c, 0.0)))
        for side, _ in row.sides:
            if row.margin(side, m, s) < -1e-9 * row.scale:
                raise InfeasibleError(f"x0: the initial state violates the tightened chance constraint "
                                      f"{row.label} at k = 0 (mean {m:.6g}, std {s:.6g})",
                                      status="infeasible_data", horizon=None)


def solve_galerkin(problem: PolynomialOCP, N: int, *, method: str = "auto", settings: Settings | None = None,
                   warm_start: dict | None = None, guess_from: PolynomialSolution | None = None) -> PolynomialSolution:
    """Solve a :class:`~stochtp.PolynomialOCP` over horizon ``N`` by Galerkin PCE (``st.solve``'s
    path for this problem type); ``guess_from``: another horizon's solution, the starting point
    (:meth:`GalerkinTranscription.guess_from`)."""
    if method not in ("auto", "galerkin"):
        raise ProblemError(f"method: a PolynomialOCP is solved by 'galerkin' (or 'auto'), got {method!r}")
    settings = resolve_settings(settings)
    check_size(problem, N, settings.memory_fraction)
    _check_initial(problem)
    nlp = GalerkinTranscription(problem, N, settings=settings)
    return nlp.solve(warm=warm_start, guess=None if guess_from is None else nlp.guess_from(guess_from))
