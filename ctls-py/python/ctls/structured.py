"""The classical constrained total least squares problem (Abatzoglou,
Mendel & Harada 1991): measured ``H`` (N x L) and ``z`` (N) whose
noise-free values are ``H + [F1 E ... FL E]`` and ``z + F(L+1) E`` with
``E ~ N(0, Q)``, solved by Newton's method with the exact Hessian.

The solver picks its path from the structure: banded structure matrices
(Toeplitz, Hankel) and a diagonal ``Q`` take the sparse path, linear in N;
a noise component in one equation only takes the separable one.
"""

from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from . import _native
from ._arrays import float_array

Triplets = Tuple[int, int, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Solution:
    """A solved CTLS problem."""

    x: np.ndarray
    """The estimate (L,)."""
    e: np.ndarray
    """The optimal perturbation E* (K,): the noise the estimate explains."""
    cost: float
    """The CTLS cost at ``x``."""
    iterations: int
    """Newton iterations taken."""
    termination: str
    """Why the iteration stopped: ``gradient_tolerance``, ``step_tolerance``,
    ``cost_tolerance``, ``linear_solve`` (converged), or ``max_iterations``,
    ``diverged``, ``numerical_breakdown: ...``."""
    converged: bool
    """Whether a stopping rule was met."""
    covariance: Optional[np.ndarray]
    """The first-order covariance of ``x`` (L, L), or ``None`` (see
    ``covariance_error``)."""
    covariance_error: Optional[str]
    """Why there is no covariance, if there is none."""


def _triplets(j: int, f: Any, n: int) -> Triplets:
    if hasattr(f, "tocoo"):  # a scipy.sparse matrix or array
        c = f.tocoo()
        rows, cols = c.shape
        return (int(rows), int(cols), np.ascontiguousarray(c.row, dtype=np.int64),
                np.ascontiguousarray(c.col, dtype=np.int64), float_array(f"F[{j}]", c.data, (None,)))
    a = float_array(f"F[{j}]", f, (n, None))
    r, c = np.nonzero(a)
    return (a.shape[0], a.shape[1], r.astype(np.int64), c.astype(np.int64), np.ascontiguousarray(a[r, c]))


def solve(
    H: Any,
    z: Any,
    F: Sequence[Any],
    Q: Any = None,
    x0: Any = None,
    weighting: str = "ml",
    *,
    storage: str = "auto",
    max_iterations: Optional[int] = None,
    covariance: bool = True,
) -> Solution:
    """Solves ``min_E Eᵀ Q⁻¹ E`` subject to ``(H + [F1 E ... FL E]) x = z
    + F(L+1) E`` (for ``weighting="ml"``; ``"frobenius"`` is the unweighted
    cost of the original CTLS paper).

    ``H`` is (N, L), ``z`` (N,), ``F`` a list of L + 1 structure matrices,
    each (N, K), dense arrays or ``scipy.sparse`` matrices. ``Q`` is the
    noise covariance: ``None`` (identity), a vector (its diagonal) or a
    (K, K) matrix. ``x0`` is the start (default: the least-squares
    solution). ``storage`` forces a path (``"dense"``, ``"sparse"``,
    ``"separable"``, ``"blocks"``: the last for noise that couples small
    groups of equations with many unknowns local to one group; default
    ``"auto"``). Raises ``ValueError`` naming the
    argument that is wrong.
    """
    h, zz, f, q_diagonal, q_dense = _arrays(H, z, F, Q)
    l_ = h.shape[1]
    start = None if x0 is None else float_array("x0", x0, (l_,))
    out = _native.solve(h, zz, f, q_diagonal, q_dense, start, weighting, storage, max_iterations, covariance)
    return Solution(**out)


def _arrays(H: Any, z: Any, F: Sequence[Any], Q: Any) -> Tuple[Any, ...]:
    """``H``, ``z``, ``F`` as triplets and ``Q`` as its diagonal or matrix,
    checked, as the native solvers take them."""
    h = float_array("H", H, (None, None))
    n, l_ = h.shape
    zz = float_array("z", z, (n,))
    if len(F) != l_ + 1:
        raise ValueError(f"F: expected L + 1 = {l_ + 1} structure matrices, got {len(F)}")
    f = [_triplets(j, fj, n) for j, fj in enumerate(F)]
    k = f[0][1]
    q_diagonal = q_dense = None
    if Q is not None:
        q = np.asarray(Q)
        if q.ndim == 1:
            q_diagonal = float_array("Q", q, (k,))
        else:
            q = float_array("Q", q, (k, k))
            if np.count_nonzero(q - np.diag(np.diag(q))) == 0:
                q_diagonal = np.ascontiguousarray(np.diag(q))
            else:
                q_dense = q
    return h, zz, f, q_diagonal, q_dense


def solve_blocks(
    blocks: Sequence[Tuple[Any, Any, Sequence[Any], Any]],
    shared: int,
    x0: Any = None,
    weighting: str = "ml",
    *,
    max_iterations: Optional[int] = None,
    covariance: bool = True,
) -> Solution:
    """Solves a CTLS problem whose noise couples the equations of one block
    only: ``blocks`` is a sequence of ``(H, z, F, Q)``, each as
    :func:`solve` takes it, whose columns are that block's own unknowns
    followed by the ``shared`` unknowns common to every block (each
    block's noise components are its own). The unknowns are every block's
    own in block order, then the shared ones; ``e`` concatenates the
    blocks' perturbations. The solve is linear in the number of blocks (the
    block-arrowhead path). ``x0`` defaults to the least-squares solution,
    found block by block. Raises ``ValueError`` naming the block or the
    argument that is wrong.
    """
    native = []
    for b, block in enumerate(blocks):
        if len(block) != 4:
            raise ValueError(f"blocks[{b}]: expected (H, z, F, Q), got {len(block)} items")
        h, z, f, q = block
        try:
            native.append(_arrays(h, z, f, q))
        except ValueError as e:
            raise ValueError(f"blocks[{b}]: {e}") from None
    if x0 is None:
        start = _block_least_squares(native, shared)
    else:
        total = sum(h.shape[1] - shared for h, *_ in native) + shared
        start = float_array("x0", x0, (total,))
    out = _native.solve_blocks(native, shared, start, weighting, max_iterations, covariance)
    return Solution(**out)


def _block_least_squares(blocks: Sequence[Tuple[Any, ...]], shared: int) -> np.ndarray:
    """The least-squares solution of the stacked blocks, by eliminating each
    block's own unknowns from the normal equations (a Schur complement on
    the shared ones)."""
    s = shared
    schur = np.zeros((s, s))
    rhs = np.zeros(s)
    kept = []
    for b, (h, z, *_) in enumerate(blocks):
        if h.shape[1] < s:
            raise ValueError(f"blocks[{b}]: H has {h.shape[1]} columns, fewer than the {s} shared unknowns")
        own, common = h[:, : h.shape[1] - s], h[:, h.shape[1] - s :]
        cross = own.T @ common
        if own.shape[1]:
            solved = np.linalg.solve(own.T @ own, np.column_stack([cross, own.T @ z]))
            coupling, local = solved[:, :s], solved[:, s]
        else:
            coupling, local = np.zeros((0, s)), np.zeros(0)
        schur += common.T @ common - cross.T @ coupling
        rhs += common.T @ z - cross.T @ local
        kept.append((coupling, local))
    x_shared = np.linalg.solve(schur, rhs) if s else np.zeros(0)
    return np.ascontiguousarray(np.concatenate([local - coupling @ x_shared for coupling, local in kept] + [x_shared]))


def _sparse(t: Triplets) -> Any:
    try:
        import scipy.sparse as sp  # type: ignore[import-untyped]
    except ImportError:
        raise ImportError("the structure builders return scipy.sparse matrices: pip install scipy") from None
    rows, cols, r, c, v = t
    return sp.csr_matrix((v, (r, c)), shape=(rows, cols))


def toeplitz(rows: int, columns: int, cols: int, first: int) -> List[Any]:
    """The structure matrices of a Toeplitz data matrix ``H[i, j] =
    s(first + i - j)`` (rows x columns) whose sample ``s(t)`` carries noise
    component ``t`` of ``E`` (``cols`` components; ``first >= columns -
    1``): one ``scipy.sparse`` matrix (rows x cols) per column, as ``F``
    takes them."""
    return [_sparse(t) for t in _native.toeplitz(rows, columns, cols, first)]


def hankel(rows: int, columns: int, cols: int, first: int = 0) -> List[Any]:
    """The structure matrices of a Hankel data matrix ``H[i, j] = s(first +
    i + j)`` (rows x columns) over ``cols`` noise components; one
    ``scipy.sparse`` matrix per column."""
    return [_sparse(t) for t in _native.hankel(rows, columns, cols, first)]


def selection(cols: int, columns: Sequence[int]) -> Any:
    """Row ``i`` picks noise component ``columns[i]`` (a ``scipy.sparse``
    matrix, len(columns) x cols)."""
    return _sparse(_native.selection(cols, [int(c) for c in columns]))


def shift(rows: int, cols: int, offset: int) -> Any:
    """Row ``i`` picks noise component ``i + offset`` (rows x cols)."""
    return _sparse(_native.shift(rows, cols, offset))


__all__ = ["Solution", "hankel", "selection", "shift", "solve", "toeplitz"]
