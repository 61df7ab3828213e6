"""The Galerkin PCE NLP of polynomial dynamics, built once per problem and horizon.

**NLP.**  Multiple shooting: the coefficients of ``U(k)`` and ``X(k+1)`` are the variables, the
projected dynamics (:mod:`~stochtp.transcribe.galerkin.chaos`) equality constraints, ``X(0)``'s
coefficients the NLP's parameter.  Each stage's projection, its Jacobian and the Hessian of its
Lagrangian are SX functions built once per pattern of noise windows (with a memory cap one for every
step, the opening steps embedded into it) and called on the MX variables; the constraint Jacobian
(block bidiagonal) and the Hessian of the Lagrangian (block diagonal) are assembled from their blocks
and handed to IPOPT, which solves with these exact derivatives.  Chance constraints are ``m ≤ b`` and
``κ(λ²v − (b − m)²) ≤ 0`` as in :mod:`stochtp.transcribe.pce`.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ...errors import ProblemError, SolveError, classify_status
from ...polynomial import PolynomialOCP, PolynomialSolution
from ...records import Attempt, SolverStats
from ...settings import Settings, resolve_settings
from ..base import cone_scale, iteration_count
from ..pce import to_casadi
from .chaos import Algebra, Expansion, absolute, check_size, interpret, noise_window, numeric_expansion, step_basis

__all__ = ["GalerkinTranscription", "solve_galerkin"]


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
        self.alg = Algebra(fam)
        self._bases: dict[int, tuple] = {}
        self._steps: dict[tuple, ca.Function] = {}
        self._costs: dict[int, ca.Function] = {}
        self.windows = [noise_window(P, k) for k in range(N + 1)]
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
               [numeric_expansion(e) for e in self._fixed(P.w, "w", 0)],
               [numeric_expansion(e) for e in self._fixed(P.theta, "theta", -1)]]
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
        (:func:`~stochtp.transcribe.galerkin.chaos._needs` with the degree cap)."""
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
            for _, j, size, blocks, last in (("u", k, P.m * len(self.bases[k]), other.U, No - 1),
                                                 ("x", k + 1, P.n * len(self.bases[k + 1]), other.X, No)):
                jo = source(j, last)
                block = default[pos:pos + size]
                if noise_window(P, jo) == self.windows[j] and blocks[jo].size == size:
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
    from ...errors import InfeasibleError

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
