"""Exact reference solutions for the hydro validation (numpy/scipy; references, not hot loops).

- :mod:`.riemann`: the exact Riemann solver for an ideal gas (Toro 2009, ch. 4) —
  ``riemann(x, t, left, right, gamma, x0)``, ``riemann_star``, ``riemann_waves``,
  ``riemann_periodic`` (the two-interface periodic shock tube).
- :mod:`.sedov`: the Sedov-Taylor similarity solution — ``sedov(r, t, E, rho0, gamma, nu)``,
  ``sedov_shock_radius``, ``sedov_xi0``, ``sedov_alpha``.
- :mod:`.noh`: Noh's (1987) implosion — ``noh(r, t, rho0, v0, gamma, nu)``, ``noh_shock_radius``.
- :mod:`.compare`: ``l1_error`` and ``binned_profile`` for particle data against a profile.
- :mod:`.zeldovich`: the Zel'dovich pancake before its caustic — ``zeldovich_pancake``,
  ``pancake_lagrangian`` (docs/cosmology.md).
- :mod:`.ring`: the viscous spreading ring (Lynden-Bell & Pringle 1974) — ``ring_sigma`` and
  the 1D viscous-diffusion solver ``evolve_viscous`` (docs/disc.md).

See docs/exact_solutions.md.
"""

from .compare import binned_profile, l1_error
from .noh import noh, noh_shock_radius
from .riemann import RiemannSolution, riemann, riemann_periodic, riemann_star, riemann_waves
from .ring import evolve_viscous, ring_sigma
from .sedov import sedov, sedov_alpha, sedov_shock_radius, sedov_xi0
from .zeldovich import pancake_lagrangian, zeldovich_pancake

__all__ = ["riemann", "riemann_star", "riemann_waves", "riemann_periodic", "RiemannSolution",
           "sedov", "sedov_shock_radius", "sedov_xi0", "sedov_alpha", "noh",
           "noh_shock_radius", "l1_error", "binned_profile", "zeldovich_pancake",
           "pancake_lagrangian", "ring_sigma", "evolve_viscous"]
