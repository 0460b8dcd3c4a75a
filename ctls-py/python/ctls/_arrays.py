"""Checks that turn what a user passes into what the native module takes."""

from typing import Any, Optional, Sequence

import numpy as np


def float_array(name: str, value: Any, shape: Sequence[Optional[int]]) -> np.ndarray:
    """``value`` as a C-contiguous float64 array of ``shape`` (``None``: any
    length), or a ``TypeError``/``ValueError`` naming ``name``."""
    try:
        a = np.asarray(value)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name}: not an array ({e})") from None
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{name}: expected real numbers, got an array of dtype {a.dtype}")
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float64)
