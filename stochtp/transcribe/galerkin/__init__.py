"""Galerkin PCE of polynomial dynamics: the causal truncated basis, the exact projection, one NLP.

* :mod:`.chaos`: the basis of each step and the exact projection of a polynomial map on it (the chaos
  algebra), and the size guard of the projection;
* :mod:`.transcription`: :class:`GalerkinTranscription`, the multiple-shooting NLP with exact
  derivatives, and :func:`solve_galerkin`.
"""

from .chaos import BYTES_PER_TERM, MAX_TERMS, check_size, linearisation, step_basis
from .transcription import GalerkinTranscription, solve_galerkin

__all__ = ["solve_galerkin", "GalerkinTranscription", "step_basis", "linearisation", "check_size", "BYTES_PER_TERM",
           "MAX_TERMS"]
