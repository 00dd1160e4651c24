"""Small-vector helpers in plain floats, pure.

On 3- and 4-vectors numpy's per-call overhead (a few microseconds per ``np.all``,
``np.isfinite``, ``np.linalg.norm``, ``np.clip``) is most of what a control tick
costs; these compute the same with the math module on the vector's entries.
"""

from __future__ import annotations

import math
from typing import Any

_isfinite = math.isfinite


def all_finite(values: Any) -> bool:
    """Every entry of a float array (any shape) is finite: ``np.all(np.isfinite(a))``."""
    return all(map(_isfinite, values.ravel().tolist()))


def norm(values: Any) -> float:
    """The Euclidean norm of a 1-D float array: ``np.linalg.norm(a)``."""
    return math.hypot(*values.tolist())


def clip(value: float, low: float, high: float) -> float:
    """``float(np.clip(value, low, high))`` for a scalar (NaN stays NaN)."""
    if value != value:
        return value
    return low if value < low else high if value > high else value
