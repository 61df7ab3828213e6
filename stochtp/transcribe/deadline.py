"""An IPOPT iteration callback that stops a run at a deadline (the NLP methods' share of a call's time)."""

from __future__ import annotations

import math
import time

import casadi as ca

__all__ = ["Deadline"]


class Deadline(ca.Callback):
    """An IPOPT iteration callback that stops the run (status ``"User_Requested_Stop"``) at the first
    iteration that begins after ``at`` (a :func:`time.perf_counter` time; ``math.inf``: never).

    Built once with the NLP, so that the deadline of each solve is set without rebuilding it
    (IPOPT's own ``max_wall_time`` is an option fixed when CasADi builds the solver, and it bounds
    each IPOPT run, not a method's several runs).  ``stops`` counts the runs it stopped.

    Examples
    --------
    >>> import time, casadi as ca
    >>> from stochtp.transcribe.deadline import Deadline
    >>> from stochtp.transcribe.pce import nlpsol
    >>> x = ca.MX.sym("x", 2)
    >>> nlp = {"x": x, "f": ca.sumsqr(x - 1) + ca.sum1(ca.exp(x)), "g": x[0] - x[1]}
    >>> deadline = Deadline(2, 1, 0)
    >>> solver = nlpsol("f", nlp, {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"},
    ...                            "iteration_callback": deadline})
    >>> _ = solver(x0=[3.0, -2.0], lbg=0, ubg=0); solver.stats()["return_status"]
    'Solve_Succeeded'
    >>> deadline.at = time.perf_counter()
    >>> _ = solver(x0=[3.0, -2.0], lbg=0, ubg=0); solver.stats()["return_status"], deadline.stops
    ('User_Requested_Stop', 1)
    """

    def __init__(self, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
        self.at = math.inf
        self.stops = 0
        self.construct("stochtp_deadline", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        if time.perf_counter() > self.at:
            self.stops += 1
            return [1]
        return [0]
