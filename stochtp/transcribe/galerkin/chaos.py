"""The chaos algebra of the Galerkin PCE: the causal truncated basis and the exact projection of a
polynomial map on it.

**Basis.**  The germs of step ``k`` are those of ``X0`` and ``Θ`` and those of ``W(j)`` for
``k − K ≤ j ≤ k − 1`` (all ``j < k`` without a memory cap ``K``).  The basis ``B_k`` of ``X(k)``
and ``U(k)`` is every product of orthonormal polynomials of these germs of total degree at most
``d``.  Causality holds by construction: ``U(k)`` sees ``W(0..k−1)`` only.

**Projection.**  ``f`` is evaluated instruction by instruction on chaos expansions (:func:`interpret`):
sums are exact, and the product of two expansions is expanded exactly with the univariate
linearisation coefficients ``E[ψ_a ψ_b ψ_c]`` of each germ's family (Gauss quadrature with
``a + b + 1`` nodes, exact), the multivariate ones being their products over the germs.  No
intermediate result is truncated, so the coefficients of ``f(X(k), U(k), W(k), Θ)`` are exact; ``X(k+1)``
keeps those on ``B_{k+1}`` (the Galerkin projection, the basis being orthonormal) and the mean square
of the rest is reported as the truncation error.  Expected costs are the mean coefficients of the cost
polynomials, exact too.  :func:`check_size` estimates the symbolic terms and memory of the projection
before it is built.
"""

from __future__ import annotations

from functools import cache
from itertools import product as cartesian

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ...basis import Family
from ...checks import _physical_memory
from ...errors import ProblemError
from ...polynomial import PolynomialOCP
from ..pce import to_casadi

__all__ = ["BYTES_PER_TERM", "MAX_TERMS", "linearisation", "step_basis", "absolute", "noise_window", "Expansion",
           "numeric_expansion", "Algebra", "interpret", "product_count", "check_size"]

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


def noise_window(problem: PolynomialOCP, k: int) -> int:
    """The number of noise steps in the basis of step ``k``: ``k``, at most the memory cap."""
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


def numeric_expansion(e: dict) -> Expansion:
    """The expansion of the numeric coefficients ``e`` (basis index → value)."""
    keys = tuple(e)
    return Expansion(keys, ca.DM([float(e[k]) for k in keys]))


class Algebra:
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
        for j, dj in zip(i, pass_on, strict=True):
            need[j] = max(need.get(j, -1), dj)
    return out


def interpret(F: ca.Function, inputs: list[list[Expansion]], alg: Algebra,
              cap: int | None = None) -> list[list[Expansion]]:
    """Evaluate an SX function (checked polynomial) on chaos expansions: one list of expansions per
    input (one per entry), the same for the outputs.  With ``cap``, the outputs' terms of degree at
    most ``cap`` are exact and those above may be missing (see :func:`~stochtp.transcribe.galerkin.chaos._needs`)."""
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


def product_count(F: ca.Function) -> int:
    """The products (and squares) among the instructions of ``F``: what the projection's size grows with."""
    return sum(F.instruction_id(k) in (ca.OP_MUL, ca.OP_SQ) for k in range(F.n_instructions()))


def check_size(problem: PolynomialOCP, N: int, fraction: float = 0.5) -> dict:
    """Guard the basis size before building: the counts, or a :class:`ProblemError` giving them
    and the memory the projection would need."""
    L = problem.basis_sizes(N)
    coefficients = int(problem.n * L.sum() + problem.m * L[:-1].sum())
    distinct = sorted({(noise_window(problem, k), noise_window(problem, k + 1)) for k in range(N)})
    nwg = len(problem.w.germs)
    products = product_count(problem.f_function) + product_count(problem.stage_function)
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

