"""Comoving integration: the clock that turns steps in ln a into drift and kick lengths.

In a comoving run (GADGET-2; Springel 2005, sec. 3.2) the integrator's timeline variable is
T = ln a, positions are comoving x and velocities the canonical momentum p = a^2 dx/dt. The
leapfrog's lengths are then GADGET-2's drift and kick factors,

    drift      D(T0, T1) = int dt / a^2 = int dT / (a^2 H(a))      (x += p D),
    kick       K(T0, T1) = int dt / a   = int dT / (a H(a))        (p += g K),
    field kick F(T0, T1) = int dt       = int dT / H(a)            (A += dA/dt F),

with g = -grad_x phi the comoving acceleration (phi from G m / |x_comoving|, mean density
removed) and dA/dt the entropy rate in physical time. The hydrodynamic acceleration enters
dp/dt with a^(-3 (gamma - 1)) instead of 1/a; the SPH module multiplies it by a^(4 - 3 gamma)
at the evaluation time so that one kick length serves both (a second-order-consistent
approximation of GADGET-2's separate hydro-kick integral; the two agree to O(dT^2) per step).

The integrals are tabulated once, at set-up, as cumulative sums on a uniform grid in ln a
(Gauss-Legendre on each cell, so each node is exact to round-off) and read back by cubic
Hermite interpolation with the integrand as the derivative (error O(dT^4) per cell: below
1e-12 relative with the default 2048 cells over a factor 100 in a). Nothing calls astropy or
quad inside the run.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["Clock"]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


class Clock:
    """Drift and kick lengths between two values of T = ln a (see the module docstring).

    Parameters
    ----------
    hubble : H(a) in code units (inverse code time), vectorised over a numpy array, e.g.
        :meth:`treesph.cosmology.Cosmology.hubble`.
    a_begin, a_end : the run's scale-factor range (the table spans it with a 2 % margin
        in ln a on each side, for the half-tick snapping of output times).
    n : cells of the table.
    """

    def __init__(self, hubble: Callable, a_begin: float, a_end: float, n: int = 2048):
        for name, v in (("a_begin", a_begin), ("a_end", a_end)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"cosmology: {name} must be a finite scale factor > 0, "
                                 f"got {v!r}")
        if not a_end > a_begin:
            raise ValueError(f"cosmology: the final scale factor {a_end!r} must exceed the "
                             f"initial one {a_begin!r}")
        if int(n) < 16:
            raise ValueError(f"Clock: n must be >= 16, got {n!r}")
        self.a_begin = float(a_begin)
        self.a_end = float(a_end)
        lo, hi = math.log(a_begin), math.log(a_end)
        pad = 0.02 * (hi - lo) + 1e-12
        self.T0 = lo - pad
        self.T1 = hi + pad
        self.n = int(n)
        self.dT = (self.T1 - self.T0) / self.n
        self._hubble = hubble
        nodes = self.T0 + self.dT * np.arange(self.n + 1)
        H = np.asarray(hubble(np.exp(nodes)), dtype=np.float64)
        if H.shape != nodes.shape or not np.all(np.isfinite(H) & (H > 0)):
            raise ValueError("cosmology: H(a) must be finite and > 0 over the run's range of a "
                             f"({a_begin:g} .. {a_end:g})")
        # Gauss-Legendre points of every cell
        xm = nodes[:-1, None] + 0.5 * self.dT * (1.0 + _GL_X[None, :])
        a_q = np.exp(xm)
        H_q = np.asarray(hubble(a_q), dtype=np.float64)
        self._tables = {}
        for name, pw in (("drift", 2.0), ("kick", 1.0), ("field", 0.0)):
            f_q = 1.0 / (H_q * a_q ** pw)
            cell = 0.5 * self.dT * (f_q * _GL_W[None, :]).sum(axis=1)
            cum = np.concatenate([[0.0], np.cumsum(cell)])
            f_n = 1.0 / (H * np.exp(nodes) ** pw)
            self._tables[name] = (cum, f_n, pw)

    def _cum(self, name, T):
        cum, f, _ = self._tables[name]
        T = np.asarray(T, dtype=np.float64)
        x = (T - self.T0) / self.dT
        if np.any((x < 0) | (x > self.n)) or not np.all(np.isfinite(x)):
            bad = np.asarray(T).ravel()[np.argmax(((x < 0) | (x > self.n) | ~np.isfinite(x))
                                                  .ravel())]
            raise ValueError(f"Clock: ln a = {bad!r} lies outside the table "
                             f"[{self.T0:.6g}, {self.T1:.6g}] (a = {math.exp(self.T0):.6g} .. "
                             f"{math.exp(self.T1):.6g})")
        k = np.minimum(np.floor(x).astype(np.int64), self.n - 1)
        s = x - k
        h = self.dT
        # cubic Hermite on [T_k, T_k+1]: values cum, derivatives f
        s2 = s * s
        s3 = s2 * s
        h00 = 2 * s3 - 3 * s2 + 1
        h10 = s3 - 2 * s2 + s
        h01 = -2 * s3 + 3 * s2
        h11 = s3 - s2
        return h00 * cum[k] + h10 * h * f[k] + h01 * cum[k + 1] + h11 * h * f[k + 1]

    def _between(self, name, T0, T1):
        out = self._cum(name, T1) - self._cum(name, T0)
        return float(out) if np.ndim(out) == 0 else out

    def drift(self, T0, T1):
        """int dt / a^2 from ln a = T0 to T1 (scalars or arrays)."""
        return self._between("drift", T0, T1)

    def kick(self, T0, T1):
        """int dt / a from ln a = T0 to T1."""
        return self._between("kick", T0, T1)

    def field_kick(self, T0, T1):
        """int dt (cosmic time) from ln a = T0 to T1."""
        return self._between("field", T0, T1)

    def a(self, T) -> float:
        """Scale factor at T = ln a."""
        return math.exp(T)

    def hubble(self, T) -> float:
        """H at T = ln a (code units)."""
        return float(self._hubble(np.asarray([math.exp(T)]))[0])
