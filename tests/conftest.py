"""Shared fixtures: the paper's problems and independent reference computations."""

import numpy as np
import pytest
import scipy.linalg as sla

import stochtp as st


@pytest.fixture(scope="session")
def scalar_noise():
    return st.examples.scalar_noise()


@pytest.fixture(scope="session")
def cstr():
    return st.examples.cstr()


@pytest.fixture(scope="session")
def cstr_variance():
    return st.examples.cstr_variance()


def lqr(A, B, Q, R):
    """Infinite-horizon LQR gain ``K`` (u = -Kx) and Riccati solution, from scipy."""
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def closed_loop_covariance(A, B, K, W):
    """Stationary covariance of x+ = (A - BK) x + w, w with covariance W (scipy Lyapunov)."""
    Acl = A - B @ K
    return sla.solve_discrete_lyapunov(Acl, W)
