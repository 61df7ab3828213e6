"""The BLAS libraries' thread pools, which the interior-point methods run on one thread: LAPACK's band
and block factorisations split their updates into small products, which a second thread slows."""

from __future__ import annotations

import functools

__all__ = ["one_blas_thread"]


@functools.cache
def _controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def one_blas_thread():
    """A context in which BLAS runs on one thread."""
    return _controller().limit(limits=1, user_api="blas")
