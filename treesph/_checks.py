"""Scalar parameter checks shared by the IC generators: a clear ValueError naming the field."""

from __future__ import annotations

import math
import numbers

import numpy as np


def real(name: str, x) -> float:
    """A finite real number (not a bool) as float."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real) \
            or not math.isfinite(float(x)):
        raise ValueError(f"{name}: expected a finite number, got {x!r}")
    return float(x)


def positive(name: str, x) -> float:
    """A finite number > 0 as float."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real) \
            or not math.isfinite(float(x)) or float(x) <= 0.0:
        raise ValueError(f"{name}: expected a finite number > 0, got {x!r}")
    return float(x)


def nonnegative(name: str, x) -> float:
    """A finite number >= 0 as float."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real) \
            or not math.isfinite(float(x)) or float(x) < 0.0:
        raise ValueError(f"{name}: expected a finite number >= 0, got {x!r}")
    return float(x)
