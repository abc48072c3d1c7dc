"""Input checks for the periodic-gravity front ends (clear ValueErrors, never a Numba crash)."""

from __future__ import annotations

import math

import numpy as np

from ..gravity import _check_active, _check_per_particle

__all__ = ["check_box", "check_positions", "check_per_particle", "check_positive",
           "check_active"]


def check_box(box) -> float:
    """The side L of a cubic box: a number, or three equal sides."""
    arr = np.asarray(box, dtype=np.float64) if not isinstance(box, str) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] not in (1, 3)):
        raise ValueError(f"box: expected the side of a cubic box (a number or three equal "
                         f"sides), got {box!r}")
    sides = np.atleast_1d(arr)
    if not np.isfinite(sides).all() or (sides <= 0).any():
        raise ValueError(f"box: sides must be finite and > 0, got {sides.tolist()}")
    if sides.shape[0] == 3 and not (sides[0] == sides[1] == sides[2]):
        raise ValueError(f"box: only cubic periodic boxes are supported (GADGET-2's TreePM and "
                         f"Ewald tables assume one side L), got sides {sides.tolist()}")
    return float(sides[0])


def check_positions(name: str, pos, box: float) -> np.ndarray:
    """(N, 3) finite float64 coordinates inside [0, L)^3 (the caller wraps; see wrap_positions)."""
    arr = np.asarray(pos)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected an array of shape (N, 3), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~(np.isfinite(arr) & (arr >= 0.0) & (arr < box))
    if bad.any():
        i, k = np.unravel_index(int(np.argmax(bad)), bad.shape)
        v = float(arr[i, k])
        what = "is not finite" if not np.isfinite(v) else f"is outside [0, {box!r})"
        raise ValueError(f"{name}: particle index {i} has {'xyz'[k]} = {v!r}, which {what}; "
                         f"periodic gravity needs every particle inside the box "
                         f"(treesph.periodic.wrap_positions(pos, box) wraps them)")
    return arr


# the same per-particle validation as the isolated gravity's
check_per_particle = _check_per_particle


def check_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
    return v


check_active = _check_active  # indices or a boolean mask -> int64 indices
