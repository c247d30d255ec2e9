"""The checks of single parameters that every layer shares: a finite number, an integer.

Each returns the value in its plain Python type or raises a ``ValueError`` naming the
parameter (``key``, which callers prefix with where it comes from, e.g. ``"evaluate: seed"``)
and the value given.  No dependency beyond the standard library, so that physics, task,
baselines, evaluation and learning can all use it.
"""

from __future__ import annotations

import math
import numbers

__all__ = ["finite_parameter", "integer_parameter"]


def finite_parameter(key: str, value, positive: bool = False) -> float:
    """``value`` as a float, finite and >= 0 (> 0 with ``positive``), else a ValueError naming
    ``key``."""
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{key} must be finite and {'> 0' if positive else '>= 0'}, "
                         f"got {value!r}")
    return value


def integer_parameter(key: str, value, minimum: int = 0) -> int:
    """``value`` as an int, an integer (Python's or numpy's, not a bool) >= ``minimum``, else a
    ValueError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{key} must be an integer >= {minimum}, got {value!r}")
    return int(value)
