"""The Evrard (1988) collapse: a cold gas sphere with rho ∝ 1/r, at rest.

Evrard (1988, MNRAS 235, 911), sec. 3.1; the ``gassphere`` example of GADGET-2 (Springel 2005,
MNRAS 364, 1105, sec. 6.1):

    rho(r) = M / (2 pi R^2 r)  (r < R),    M(<r) = M (r/R)^2,
    u = u0 = 0.05 G M / R (each particle),  v = 0,  gamma = 5/3,

so the sphere starts far from equilibrium (E_thermal = 0.05, E_potential = -2/3 G M^2 / R in
M = R = G = 1), falls in, and bounces: a shock moves out through the infalling gas. Time unit
sqrt(R^3 / (G M)); pressureless, the shell at r would reach the centre at
t_ff(r) = pi/2 sqrt(r^3 / (2 G M(<r))) = pi/(2 sqrt 2) sqrt(r/R) sqrt(R^3/(G M)), 1.11 at the edge.

Two samplings of the same profile, both with equal masses m = M/n:

- ``"random"`` (Poisson noise, as GADGET-2's own IC and ../shared/data's 50k file): r = R sqrt(X)
  with X uniform in (0, 1], isotropic directions. Not recentred, like those files: the centre of
  mass scatters by R / sqrt(6 n) per axis (<r^2> = R^2/2).
- ``"lattice"`` (low noise): the n sites of a close-packed (fcc) lattice nearest a generic point
  (not a site, so that no two share a radius), a ball of radius R_l, are stretched radially,
  r = R (r_l / R_l)^(3/2), so that the uniform ball's (r_l/R_l)^3 = M(<r)/M = (r/R)^2. R_l is
  taken half-way between the n-th and the (n+1)-th site's radius. The map spaces particles 3/2
  times wider along the radius than across it, everywhere (dr/dr_l = 3/2 r/r_l) — the usual
  price of a stretched lattice (as Phantom's stretchmap). Deterministic: ``seed`` does nothing
  for it.

Every particle is gas (ptype 0) with ``u = u0``, ``rho`` the profile's density at its radius and
``h`` the kernel support radius holding ``n_ngb`` neighbours at that density,
h = (3 n_ngb m / (4 pi rho))^(1/3) (a first guess; the SPH density loop iterates it). ``softening``
is the Plummer-equivalent gravitational softening given to every particle; by default GADGET-2's
gassphere value scaled to n, 0.004 R (1472/n)^(1/3) (a parameter file's gravity.softening
replaces it).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..kernels import DEFAULT_NGB, kernel_id
from ..particles import Particles
from .hydro import lattice, support_radius
from .._checks import positive as _positive, nonnegative as _nonnegative

__all__ = ["EVRARD_SOFTENING_1472", "evrard", "evrard_mass_profile"]

#: GADGET-2's gassphere softening at its 1472 particles (SofteningGas 0.004, M = R = 1)
EVRARD_SOFTENING_1472 = 0.004
_METHODS = ("random", "lattice")
# Centre of the lattice ball, in cells, relative to a site: a generic point, so that no two sites
# share a radius. Centred on a site, the fcc shells (12, 6, 24, ... sites at one radius) make
# M(<r) a staircase: its largest deviation from M (r/R)^2 on a 0.05 R grid was 0.027 at n = 1472
# (Poisson sampling: ~0.013 rms), against 0.0035 from this centre (0.0004 at n = 50 000).
_LATTICE_CENTRE = np.array([0.137, 0.291, 0.419])


def _count(name: str, n) -> int:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Real) \
            or not float(n).is_integer() or n < 2:
        raise ValueError(f"{name}: expected an integer >= 2, got {n!r}")
    return int(n)


def evrard_mass_profile(r, M: float = 1.0, R: float = 1.0) -> np.ndarray:
    """M(<r) = M min(r/R, 1)^2 of the Evrard sphere."""
    x = np.clip(np.asarray(r, dtype=np.float64) / R, 0.0, 1.0)
    return M * x * x


def _random_radii_dirs(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = 1.0 - rng.random(n)  # uniform in (0, 1]: no particle exactly at the centre
    cos_t = 2.0 * rng.random(n) - 1.0
    phi = 2.0 * math.pi * rng.random(n)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    dirs = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    return np.sqrt(x), dirs


def _stretched_lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(r / R, unit vectors) of the n fcc sites nearest _LATTICE_CENTRE, stretched as in the
    module docstring."""
    r_ball = (3.0 * n / (16.0 * math.pi)) ** (1.0 / 3.0)  # fcc: 4 sites per unit cell
    nc = 2 * math.ceil(r_ball + 2.0)  # a margin of >= 2 cells around the ball
    s = lattice(nc, float(nc), "fcc") - (0.5 * nc + _LATTICE_CENTRE)
    r = np.sqrt(np.einsum("ij,ij->i", s, s))
    # sort by radius, ties by position, so the choice within the outer shell is reproducible
    order = np.lexsort((s[:, 2], s[:, 1], s[:, 0], r))
    if order.shape[0] <= n:  # cannot happen with the 2-cell margin; guards the edge choice
        raise RuntimeError("evrard: lattice box too small")
    r_edge = 0.5 * (r[order[n - 1]] + r[order[n]])
    keep = order[:n]
    s, r = s[keep], r[keep]
    dirs = np.zeros_like(s)
    nz = r > 0.0
    dirs[nz] = s[nz] / r[nz, None]
    return (r / r_edge) ** 1.5, dirs


def evrard(n: int = 1472, *, M: float = 1.0, R: float = 1.0, u0: float | None = None,
           G: float = 1.0, seed: int = 0, softening: float | None = None,
           method: str = "random", kernel: str = "cubic",
           n_ngb: float | None = None) -> Particles:
    """Evrard's (1988) collapsing gas sphere, rho = M / (2 pi R^2 r) for r < R (module docstring).

    Parameters
    ----------
    n : number of gas particles (GADGET-2's example: 1472), each of mass M/n.
    M, R : total mass and radius.
    u0 : specific internal energy of every particle; default 0.05 G M / R (Evrard's value).
    G : gravitational constant (used only for the default u0).
    seed : random seed (``method="random"`` only).
    softening : Plummer-equivalent softening of every particle; default
        0.004 R (1472 / n)^(1/3), GADGET-2's gassphere value scaled to n.
    method : "random" (Poisson sampling, r = R sqrt(X)) or "lattice" (stretched fcc lattice).
    kernel, n_ngb : SPH kernel and neighbour number setting the first guess of h (the kernel
        support radius); n_ngb defaults to treesph.kernels.DEFAULT_NGB[kernel].
    """
    name = "evrard"
    n = _count(f"{name}: n", n)
    M = _positive(f"{name}: M", M)
    R = _positive(f"{name}: R", R)
    G = _positive(f"{name}: G", G)
    u0 = 0.05 * G * M / R if u0 is None else _nonnegative(f"{name}: u0", u0)
    eps = (EVRARD_SOFTENING_1472 * R * (1472.0 / n) ** (1.0 / 3.0) if softening is None
           else _nonnegative(f"{name}: softening", softening))
    if method not in _METHODS:
        raise ValueError(f"{name}: method must be one of {', '.join(map(repr, _METHODS))}, "
                         f"got {method!r}")
    try:
        kernel_id(kernel)
    except ValueError as exc:
        raise ValueError(f"{name}: kernel: {exc}") from None
    ngb = DEFAULT_NGB[kernel] if n_ngb is None else _positive(f"{name}: n_ngb", n_ngb)

    if method == "random":
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral) \
                or seed < 0:
            raise ValueError(f"{name}: seed must be an integer >= 0, got {seed!r}")
        x, dirs = _random_radii_dirs(n, np.random.default_rng(int(seed)))
    else:
        x, dirs = _stretched_lattice(n)
    r = R * x
    pos = r[:, None] * dirs
    m = M / n
    # the profile's density at each radius, floored at the radius holding half a particle,
    # M(<r) = m/2, so that rho and the first h stay finite next to the cusp
    r_floor = R * math.sqrt(0.5 / n)
    rho = M / (2.0 * math.pi * R * R * np.maximum(r, r_floor))
    return Particles(pos=pos, vel=np.zeros((n, 3)), mass=np.full(n, m),
                     ptype=np.zeros(n, dtype=np.int8), softening=eps, u=np.full(n, u0),
                     rho=rho, h=support_radius(m, rho, ngb))
