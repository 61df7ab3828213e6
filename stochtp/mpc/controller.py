"""The receding-horizon controller of one horizon: the OCP built once, re-solved from each measured
state (the explicit screen first, the softened SOCP where the hard one is infeasible)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..distributions import Deterministic
from ..errors import InfeasibleError, SolveError
from ..lifting import lift
from ..methods import METHODS, compiled, compiled_conic
from ..problem import StochasticLQ
from ..scaling import problem_scaling
from ..settings import Settings
from ..solve import solve
from .screen import _ExplicitMap

#: Clarabel statuses of a hard conic re-solve that decide nothing (no optimum, no certificate): the
#: step goes to the softened SOCP (measured: 1 step of 50 000 in the 1000 x 50 mass-spring-damper run,
#: a state on the boundary of feasibility, MaxIterations at every tolerance).
_STALLED = frozenset({"MaxIterations", "AlmostSolved", "InsufficientProgress", "NumericalError", "MaxTime"})

#: Clarabel statuses accepted from a softened solve.  Its optimum at an infeasible state is
#: degenerate (slacks and cone sides active together), where Clarabel may stop at its reduced
#: tolerances (``AlmostSolved``); the first input is then as accurate (measured within 1e-10 of
#: the fully solved one), which is all a closed-loop step uses.
_SOFT_ACCEPTED = frozenset({"Solved", "AlmostSolved"})

#: Path codes of a closed-loop step.
EXPLICIT, RESOLVED, SOFTENED, NOT_REACHED = 0, 1, 2, -1


class _Controller:
    """Receding-horizon controller: the OCP of one horizon from a measured state."""

    def __init__(self, problem: StochasticLQ, N: int, *, method: str, screen: bool, soften: float | None,
                 settings: Settings):
        self.ocp = problem.replace(x0=[Deterministic(float(v)) for v in problem.x0.mean])
        self.N, self.method = N, method
        # the method that actually re-solves ("auto" resolved as st.solve resolves it)
        self.kind = method if method != "auto" else ("conic" if self.ocp.chance_rows else "riccati")
        self.settings = settings
        self.soften = soften
        self.builds = 0
        self.screen = screen
        self.explicit = None  # built at the first step (so that the build is counted where it happens)
        self.warm: dict = {}  # run -> primal-dual point of its last NLP solve

    def reset(self):
        """Forget the warm starts (each run starts cold, so runs do not depend on their order)."""
        self.warm = {}

    def _transcription(self):
        """The causal QP of the re-solves (the scaled problem's, where :func:`stochtp.solve`
        scales), built as :func:`stochtp.scaling.run_scaled` builds it so that the screen and
        the re-solves share one cached transcription; its problem and the state and input factors."""
        lifting = lift(self.ocp, self.N)
        sc = problem_scaling(self.ocp, self.settings, solver=METHODS[self.kind].solver if self.kind in METHODS else None)
        if sc.identity:
            problem, x_scale, u_scale = self.ocp, None, None
        else:
            problem, x_scale, u_scale = sc.problem, sc.x, sc.u
            lifting = dataclasses.replace(lifting, initial=lifting.initial / sc.x[:, None])
        if self.kind == "pce":
            qp, built = compiled(problem, self.N, lifting=lifting, settings=self.settings)
        else:
            qp, built = compiled_conic(problem, self.N, lifting=lifting, settings=self.settings)
        self.builds += int(built)
        return qp.explicit_screen(), problem, x_scale, u_scale

    def explicit_inputs(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Explicit first inputs for measured states ``X`` ``(R, n)`` and where they are optimal."""
        if not self.screen:
            return np.full((X.shape[0], self.ocp.m), np.nan), np.zeros(X.shape[0], dtype=bool)
        if self.explicit is None:
            self.explicit = _ExplicitMap(*self._transcription(), margin=self.settings.mpc.screen_margin)
        return self.explicit.first_inputs(X)

    def ocp_input(self, x: np.ndarray, run: int) -> tuple[np.ndarray, int]:
        """``(u, iterations)`` of the OCP re-solved from ``x`` (an NLP warm-started from the run's
        previous NLP step); raises :class:`SolveError` when the OCP fails.

        :func:`stochtp.solve` runs its own retries (the conic path's ladder,
        ``Settings.conic_retries``); a conic solve that ends in neither an optimum nor a
        certificate after them is softened by the caller.
        """
        sol = solve(self.ocp, self.N, method=self.method, settings=self.settings, x0_mean=x,
                    warm_start=self.warm.get(run))
        self.builds += int(sol.stats.get("build_s", 0.0) > 0.0)
        self.warm[run] = sol.stats.get("warm")
        return np.array(sol.input_mean[0], dtype=float), int(sol.stats.get("iterations") or 0)

    def infeasibility(self, exc: InfeasibleError, x: np.ndarray) -> tuple[int, int] | None:
        """``(constraint, step)`` of an infeasibility that the measured state ``x`` causes and that
        is proved (a verified certificate, or ``x`` itself outside a state constraint at ``k = 0``);
        ``None`` for any other (e.g. the noise alone defeating a constraint, whatever the state)."""
        cert = getattr(exc, "certificate", None)
        if cert is not None:
            return int(cert.constraint), int(cert.step)
        if exc.status == "infeasible_initial":
            for row in self.ocp.chance_rows:
                if row.involves_input:
                    continue
                y = float(row.c @ x)
                if (row.lower is not None and y < row.lower) or (row.upper is not None and y > row.upper):
                    return int(row.index), 0
        return None

    def measured_violation(self, x: np.ndarray) -> np.ndarray:
        """How far the measured state ``x`` lies outside the bounds of each chance constraint, one
        entry per ``problem.chance`` (in the constraint's units; 0 inside its bounds, NaN for a
        constraint on an input, which the measured state alone does not decide).  A measured state
        is deterministic, so its constraints at ``k = 0`` are the bounds themselves."""
        out = np.full(len(self.ocp.chance_rows), np.nan)
        for row in self.ocp.chance_rows:
            if row.involves_input:
                continue
            y = float(row.c @ x)
            below = row.lower - y if row.lower is not None else 0.0
            above = y - row.upper if row.upper is not None else 0.0
            out[row.index] = max(0.0, below, above)
        return out

    def soft_input(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``(u, largest slack, slack sum, iterations)`` of the softened SOCP from ``x``, the slacks
        per chance constraint (over its cones, in the constraint's units); raises
        :class:`SolveError` unless Clarabel solves it."""
        socp, built = compiled_conic(self.ocp, self.N, soft=self.soften, settings=self.settings)
        self.builds += int(built)
        raw = socp.solve(x)
        if raw.status not in _SOFT_ACCEPTED or not (np.all(np.isfinite(raw.U)) and np.all(np.isfinite(raw.slack))):
            raise SolveError(f"softened conic solve of horizon N = {self.N} (penalty {self.soften:g}) failed: "
                             f"Clarabel returned {raw.status!r} after {raw.iterations} iterations",
                             status=raw.status, iterations=raw.iterations, horizon=self.N)
        largest, total = socp.constraint_slacks(raw.slack)
        return raw.U[0, :, 0].copy(), largest, total, int(raw.iterations)

    def softened_rows(self, run: int, k: int, x: np.ndarray, largest: np.ndarray,
                      total: np.ndarray) -> list[dict]:
        """The rows of :attr:`ClosedLoop.softening` of one softened step."""
        violation = self.measured_violation(x)
        out = []
        for row in self.ocp.chance_rows:
            i = row.index
            out.append({"run": run, "k": k, "constraint": i, "label": row.label,
                        "measured": np.nan if row.involves_input else float(row.c @ x),
                        "violation": float(violation[i]), "slack": float(largest[i]),
                        "slack_sum": float(total[i])})
        return out
