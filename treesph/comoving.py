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
at the evaluation time so that one kick length serves both (GADGET-2 integrates that factor
over the half step with its hydro-kick table instead; the two agree to O(dT^2) per step,
the order of the leapfrog itself).

The integrals come from :class:`treesph.cosmology.FactorTable` (cumulative Gauss-Legendre
cell integrals in ln a, quintic Hermite in between; 1e-12 relative), built once at set-up;
nothing calls astropy or quad inside the run.
"""

from __future__ import annotations

import math

import numpy as np

from .cosmology import Cosmology, FactorTable, _table_integrals

__all__ = ["Clock"]

#: the table spans the run's ln a range with this fraction of it as margin on each side, for
#: the half-tick snapping of output times
_PAD = 0.02


class Clock:
    """Drift and kick lengths between two values of T = ln a (see the module docstring).

    Parameters
    ----------
    cosmo : the run's :class:`treesph.cosmology.Cosmology`.
    a_begin, a_end : the run's scale-factor range.
    n : cells of the table (default 4096 over the padded range).
    """

    def __init__(self, cosmo: Cosmology, a_begin: float, a_end: float, n: int = 4096):
        if not isinstance(cosmo, Cosmology):
            raise ValueError(f"Clock: cosmo must be a treesph.cosmology.Cosmology, got "
                             f"{cosmo!r}")
        for name, v in (("a_begin", a_begin), ("a_end", a_end)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                    not (math.isfinite(v) and v > 0):
                raise ValueError(f"cosmology: {name} must be a finite scale factor > 0, "
                                 f"got {v!r}")
        if not a_end > a_begin:
            raise ValueError(f"cosmology: the final scale factor {a_end!r} must exceed the "
                             f"initial one {a_begin!r}")
        self.cosmo = cosmo
        self.a_begin = float(a_begin)
        self.a_end = float(a_end)
        lo, hi = math.log(a_begin), math.log(a_end)
        pad = _PAD * (hi - lo) + 1e-12
        self.table = FactorTable(cosmo, math.exp(lo - pad), math.exp(hi + pad), n=n)
        self.T0 = self.table.loga_begin
        self.T1 = self.table.loga_end
        self._args = {k: self.table.kernel_args(k) for k in ("drift", "gravkick", "time")}

    def _between(self, kind, T0, T1):
        b0, b1 = np.broadcast_arrays(np.asarray(T0, dtype=np.float64),
                                     np.asarray(T1, dtype=np.float64))
        l0 = np.ascontiguousarray(b0).ravel()
        l1 = np.ascontiguousarray(b1).ravel()
        for arr in (l0, l1):
            bad = ~np.isfinite(arr) | (arr < self.T0) | (arr > self.T1)
            if bad.any():
                v = float(arr[np.argmax(bad)])
                raise ValueError(f"Clock: ln a = {v!r} lies outside the table "
                                 f"[{self.T0:.6g}, {self.T1:.6g}] (a = {math.exp(self.T0):.6g}"
                                 f" .. {math.exp(self.T1):.6g})")
        cum, lb, dl = self._args[kind]
        out = np.empty(l0.size)
        _table_integrals(cum, lb, dl, l0, l1, out)
        out = out.reshape(b0.shape)
        return float(out) if out.ndim == 0 else out

    def drift(self, T0, T1):
        """int dt / a^2 from ln a = T0 to T1 (scalars or arrays)."""
        return self._between("drift", T0, T1)

    def kick(self, T0, T1):
        """int dt / a from ln a = T0 to T1."""
        return self._between("gravkick", T0, T1)

    def field_kick(self, T0, T1):
        """int dt (cosmic time) from ln a = T0 to T1."""
        return self._between("time", T0, T1)

    def hubble(self, T) -> float:
        """H at T = ln a (code units)."""
        return float(self.cosmo.hubble(math.exp(T)))
