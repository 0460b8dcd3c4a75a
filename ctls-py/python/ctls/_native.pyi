"""Type stubs of the native module; the documented API is ctls.radar and
ctls.structured, which check their arguments and call these."""

from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

__all__ = [
    "NotIdentifiable",
    "__version__",
    "crlb",
    "hankel",
    "locate",
    "locate_arrays",
    "locate_batch",
    "option_defaults",
    "selection",
    "shift",
    "simulate",
    "solve",
    "solve_blocks",
    "toeplitz",
]
__version__: str

class NotIdentifiable(ValueError):
    """The case is valid but does not determine its answer."""

def locate(case: Any, **options: Any) -> Dict[str, Any]:
    """One case (a dict, str or bytes) solved to its result dict."""

def locate_batch(cases: Sequence[Any], jobs: Optional[int] = ..., **options: Any) -> List[Dict[str, Any]]:
    """Many cases in parallel, in input order; {"error": ...} for a bad one."""

def simulate(**options: Any) -> str:
    """The JSON text `ctls-radar simulate` writes."""

def option_defaults() -> Dict[str, Dict[str, Any]]:
    """Every option of locate and simulate with its default."""

def crlb(case: Any) -> Dict[str, Any]:
    """The Cramér–Rao bound of a case with its truth."""

def locate_arrays(
    receiver: np.ndarray,
    transmitters: np.ndarray,
    azimuth: np.ndarray,
    bistatic_range: np.ndarray,
    azimuth_std: float,
    range_std: float,
    azimuth_bias: str = ...,
    range_bias: str = ...,
    **options: Any,
) -> Dict[str, Any]:
    """A planar case from C-contiguous float64 arrays."""

_Triplets = Tuple[int, int, np.ndarray, np.ndarray, np.ndarray]

def solve(
    h: np.ndarray,
    z: np.ndarray,
    f: List[_Triplets],
    q_diagonal: Optional[np.ndarray] = ...,
    q_dense: Optional[np.ndarray] = ...,
    x0: Optional[np.ndarray] = ...,
    weighting: str = ...,
    storage: str = ...,
    max_iterations: Optional[int] = ...,
    covariance: bool = ...,
) -> Dict[str, Any]:
    """The classical CTLS problem from arrays and COO triplets."""

def solve_blocks(
    blocks: List[Tuple[np.ndarray, np.ndarray, List[_Triplets], Optional[np.ndarray], Optional[np.ndarray]]],
    shared: int,
    x0: np.ndarray,
    weighting: str = ...,
    max_iterations: Optional[int] = ...,
    covariance: bool = ...,
) -> Dict[str, Any]:
    """A CTLS problem by blocks whose noise is their own, sharing `shared` unknowns."""

def toeplitz(rows: int, columns: int, cols: int, first: int) -> List[_Triplets]:
    """Toeplitz structure matrices as COO triplets."""

def hankel(rows: int, columns: int, cols: int, first: int) -> List[_Triplets]:
    """Hankel structure matrices as COO triplets."""

def selection(cols: int, columns: List[int]) -> _Triplets:
    """A selection structure matrix as COO triplets."""

def shift(rows: int, cols: int, offset: int) -> _Triplets:
    """A shift structure matrix as COO triplets."""
