"""ctls: constrained total least squares for pseudo-linear estimation.

Two parts, both running in the Rust core with the GIL released:

* :mod:`ctls.radar` -- passive-radar localisation with bias registration
  (``locate``, ``locate_batch``, ``simulate``, ``crlb``, ``locate_arrays``),
  in the command line's JSON format, dicts in and out;
* :func:`ctls.solve` -- the classical structured CTLS problem
  ``(H + [F1 E ... FL E]) x = z + F(L+1) E``, ``E ~ N(0, Q)``, with the
  Toeplitz/Hankel/selection/shift structure builders.

Invalid input raises :class:`ValueError` with the command line's one-line
message; a valid case that does not determine its answer raises
:class:`NotIdentifiable` (a ``ValueError``).
"""

from ._native import NotIdentifiable, __version__
from . import radar
from .structured import Solution, hankel, selection, shift, solve, solve_blocks, toeplitz

__all__ = [
    "NotIdentifiable",
    "Solution",
    "__version__",
    "hankel",
    "radar",
    "selection",
    "shift",
    "solve",
    "solve_blocks",
    "toeplitz",
]
