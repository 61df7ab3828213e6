"""A :class:`~stochtp.StochasticLQ` written as a :class:`~stochtp.PolynomialOCP`, for the tests that
hold the Galerkin path to the LQ paths (:func:`as_polynomial`)."""

from __future__ import annotations

import casadi as ca
import numpy as np

import stochtp as st


def as_polynomial(lq, degree=1):
    """A StochasticLQ as a PolynomialOCP: f = Ax + Bu + w, the same quadratic and linear costs and
    variance penalties."""
    A, B = ca.DM(lq.A), ca.DM(lq.B)
    Q, R, Qf = ca.DM(lq.Q), ca.DM(lq.R), ca.DM(lq.Qf)
    q, r, qf = ca.DM(lq.q), ca.DM(lq.r), ca.DM(getattr(lq, "qf", np.zeros(lq.n)))
    return st.PolynomialOCP(lambda x, u, w, th: ca.mtimes(A, x) + ca.mtimes(B, u) + w,
                            x0=lq._x0_input, w=lq._w_input,
                            stage_cost=lambda x, u: ca.bilin(Q, x) + ca.bilin(R, u) + ca.dot(q, x) + ca.dot(r, u),
                            terminal_cost=lambda x: ca.bilin(Qf, x) + ca.dot(qf, x),
                            chance=lq.chance, variance=lq.variance, degree=degree, state_names=lq.state_names,
                            input_names=lq.input_names)
