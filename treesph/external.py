"""External (fixed, analytic) gravitational potentials as force modules (docs/external.md).

Every potential here is spherical about a fixed ``centre`` and, optionally, Plummer-softened:
it is a function of s = sqrt(r^2 + eps^2), r = |x - centre|, so that the acceleration is

    a(x) = -dPhi/ds (x - centre) / s = -f(s) (x - centre),   f(s) = Phi'(s) / s,

exactly minus the gradient of Phi (no drift of the energy sum_i m_i Phi(x_i) + kinetic beyond
the integrator's). f is also the squared angular frequency of a circular orbit, Omega^2 = |a| / r.

- :class:`PointMass`: Phi = -G M / s (a Plummer-softened point mass; eps = 0 is Kepler).
- :class:`Hernquist`: Phi = -G M / (s + a) (Hernquist 1990, ApJ 356, 359, eq. 2);
  M(<r) = M r^2 / (r + a)^2.
- :class:`NFW`: rho = rho_s / [(r/r_s)(1 + r/r_s)^2] (Navarro, Frenk & White 1997, ApJ 490,
  493, eq. 1); M(<r) = 4 pi rho_s r_s^3 m(r/r_s), m(x) = ln(1 + x) - x / (1 + x);
  Phi = -4 pi G rho_s r_s^3 ln(1 + r/r_s) / r (untruncated). Given by (rho_s, r_s) or by
  (M200, R200, c): r_s = R200 / c, rho_s = M200 / (4 pi r_s^3 m(c)).
- :class:`Isothermal`: Phi = v_c^2 ln(s / r_ref): the singular isothermal sphere
  (core_radius = 0; rho = v_c^2 / (4 pi G r^2), M(<r) = v_c^2 r / G; Binney & Tremaine 2008,
  eq. 4.103) or, with core_radius r_c as eps, the cored logarithmic potential
  Phi = (v_c^2 / 2) ln((r^2 + r_c^2) / r_ref^2) (Binney & Tremaine 2008, eq. 2.71 with q = 1),
  M(<r) = v_c^2 r^3 / (G (r^2 + r_c^2)).
- :class:`CombinedPotential` (or ``a + b``): the sum of several.

Timestep (each particle; the run takes the minimum over modules): a fraction ``eta`` of the
local circular orbital period,

    dt = eta * 2 pi / Omega,   Omega^2 = sum_k f_k(s_k)   (= |a_ext| / r for one potential),

SWIFT's external-potential step (a fraction ``timestep_mult`` of the circular orbital period
2 pi r / v_c(r)); Phantom's C_force sqrt(|Phi|) / |a_ext| is the same 1 / Omega for a point
mass. For a spherical mass Omega^2 = G M(<r) / r^3 = (4 pi / 3) G rho_mean(<r): a dynamical
time. The default eta = 0.025 gives 40..80 steps per circular orbit; plunging orbits want less
(docs/external.md has the measured errors).

Potential energy in the diagnostics: sum_i m_i Phi(x_i) -- an external field, so not halved as
self-gravity's 0.5 sum_i m_i phi_i is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numba import prange

from ._jit import njit
from .simulation import ForceModule, State

__all__ = [
    "DEFAULT_ETA",
    "NFW",
    "CombinedPotential",
    "ExternalPotential",
    "Hernquist",
    "Isothermal",
    "PointMass",
    "from_config",
    "nfw_m",
]

#: default fraction of the circular orbital period per step (40 steps per orbit, 40..80 after
#: the power-of-two rounding; Phantom's default C_force = 0.25 on 1 / Omega gives 25)
DEFAULT_ETA = 0.025

# kinds of the kernel's component table
_POINT, _HERNQUIST, _NFW, _ISO = 0, 1, 2, 3

# Below this x = r / r_s the NFW m(x) = ln(1 + x) - x / (1 + x) is summed as its series:
# the difference of two ~x terms loses ~eps / x relative (4e-13 at 1e-3), the series truncated
# after x^6 errs by ~1.7 x^5 relative (2e-15 at 1e-3).
_NFW_SERIES_X = 1e-3


# ---------------------------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------------------------

@njit(cache=True)
def _nfw_m(x):
    """m(x) = ln(1 + x) - x / (1 + x), accurate for small x."""
    if x < _NFW_SERIES_X:
        # sum_{k>=2} (-1)^k (k - 1) x^k / k
        return x * x * (0.5 - x * (2.0 / 3.0 - x * (0.75 - x * (0.8 - x * (5.0 / 6.0)))))
    return math.log1p(x) - x / (1.0 + x)


@njit(cache=True)
def _radial(kind, p0, p2, s):
    """(Phi(s), f(s) = Phi'(s) / s) of one component; f = inf at s = 0 where Phi' > 0 there
    or the profile is cuspy, Phi = -inf where Phi diverges."""
    if kind == _POINT:  # p0 = G M
        if s > 0.0:
            return -p0 / s, p0 / (s * s * s)
        return -np.inf, np.inf
    if kind == _HERNQUIST:  # p0 = G M, p2 = a
        if s > 0.0:
            sa = s + p2
            return -p0 / sa, p0 / (s * sa * sa)
        return -p0 / p2, np.inf
    if kind == _NFW:  # p0 = 4 pi G rho_s r_s^3, p2 = r_s
        if s > 0.0:
            x = s / p2
            return -p0 * math.log1p(x) / s, p0 * _nfw_m(x) / (s * s * s)
        return -p0 / p2, np.inf
    # isothermal: p0 = v_c^2, p2 = r_ref
    if s > 0.0:
        return p0 * math.log(s / p2), p0 / (s * s)
    return -np.inf, np.inf


@njit(cache=True)
def _one(kinds, par, cen, pos, i, acc, pot, omega2, j):
    """Particle i into row j: acc = sum_k -f_k (x_i - c_k), pot = sum_k Phi_k,
    omega2 = sum_k f_k. par[k] = (p0, eps^2, p2). A particle exactly at a
    centre gets no force from that component (the direction is undefined; zero by symmetry)."""
    ax = 0.0
    ay = 0.0
    az = 0.0
    ph = 0.0
    w = 0.0
    for k in range(kinds.shape[0]):
        dx = pos[i, 0] - cen[k, 0]
        dy = pos[i, 1] - cen[k, 1]
        dz = pos[i, 2] - cen[k, 2]
        r2 = dx * dx + dy * dy + dz * dz
        s = math.sqrt(r2 + par[k, 1])
        phi, f = _radial(kinds[k], par[k, 0], par[k, 2], s)
        if r2 > 0.0:
            ax -= f * dx
            ay -= f * dy
            az -= f * dz
        ph += phi
        w += f
    acc[j, 0] = ax
    acc[j, 1] = ay
    acc[j, 2] = az
    pot[j] = ph
    omega2[j] = w


@njit(cache=True)
def _evaluate_serial(kinds, par, cen, pos, idx, acc, pot, omega2):
    for j in range(idx.shape[0]):
        _one(kinds, par, cen, pos, idx[j], acc, pot, omega2, j)


@njit(cache=True, parallel=True)
def _evaluate_parallel(kinds, par, cen, pos, idx, acc, pot, omega2):
    for j in prange(idx.shape[0]):
        _one(kinds, par, cen, pos, idx[j], acc, pot, omega2, j)


# Below this many particles the threads' start-up costs more than the work (~50 ns per
# particle and component): a handful of test particles on block steps would otherwise pay a
# thread synchronisation on every step (tens of microseconds, milliseconds on a busy machine).
_PARALLEL_MIN = 4096


def nfw_m(x):
    """m(x) = ln(1 + x) - x / (1 + x), the NFW enclosed-mass shape: M(<r) = 4 pi rho_s r_s^3
    m(r / r_s). Accepts a scalar or an array."""
    x = np.asarray(x, dtype=np.float64)
    small = x < _NFW_SERIES_X
    xs = np.where(small, x, 0.0)
    series = xs * xs * (0.5 - xs * (2.0 / 3.0 - xs * (0.75 - xs * (0.8 - xs * (5.0 / 6.0)))))
    xl = np.where(small, 1.0, x)
    out = np.where(small, series, np.log1p(xl) - xl / (1.0 + xl))
    return out if out.ndim else float(out)


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------

def _number(owner: str, name: str, value, *, positive=False, nonneg=False) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{owner}: {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0) or (nonneg and v < 0):
        what = " > 0" if positive else " >= 0" if nonneg else ""
        raise ValueError(f"{owner}: {name} must be a finite number{what}, got {value!r}")
    return v


def _centre(owner: str, centre) -> np.ndarray:
    try:
        c = np.array(centre, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: centre must be three numbers, got {centre!r}") from None
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"{owner}: centre must be three finite numbers, got {centre!r}")
    return c


# ---------------------------------------------------------------------------------------------
# force modules
# ---------------------------------------------------------------------------------------------

class ExternalPotential(ForceModule):
    """Base of the external potentials: a table of spherical components evaluated by one
    Numba kernel (parallel over particles from 4096 on). Acts on every particle, whatever its
    type. Parameters are fixed at construction (the kernel's table is built once).

    Public methods besides the :class:`~treesph.simulation.ForceModule` interface:
    :meth:`evaluate`, :meth:`acceleration`, :meth:`potential`, :meth:`circular_velocity`,
    :meth:`enclosed_mass`, :meth:`orbital_period`; ``a + b`` gives a
    :class:`CombinedPotential`.
    """

    name = "external potential"

    def __init__(self, *, centre=(0.0, 0.0, 0.0), G: float = 1.0, eta: float = DEFAULT_ETA):
        owner = type(self).__name__
        self.centre = _centre(owner, centre)
        self.G = _number(owner, "G", G, positive=True)
        self.eta = _number(owner, "eta", eta, positive=True)
        self._cached = None  # the kernel's component table, built on first use

    # -- the component table (kinds (k,), par (k, 3) = (p0, eps^2, p2), centres (k, 3)) -------
    def _table(self):
        raise NotImplementedError

    def _tables(self):
        if self._cached is None:
            kinds, par, cen = self._table()
            self._cached = (np.ascontiguousarray(kinds, dtype=np.int64),
                            np.ascontiguousarray(par, dtype=np.float64).reshape(-1, 3),
                            np.ascontiguousarray(cen, dtype=np.float64).reshape(-1, 3))
        return self._cached

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self, pos, idx=None):
        """(acc (n, 3), specific potential (n,), Omega^2 (n,)) at positions ``pos`` (N, 3),
        for the rows ``idx`` (default all)."""
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"{type(self).__name__}: pos must have shape (n, 3), got "
                             f"{pos.shape}")
        if idx is None:
            idx = np.arange(pos.shape[0], dtype=np.int64)
        else:
            idx = np.ascontiguousarray(idx, dtype=np.int64)
            if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= pos.shape[0])):
                raise ValueError(f"{type(self).__name__}: idx must be indices into the "
                                 f"{pos.shape[0]} positions")
        n = idx.shape[0]
        acc = np.empty((n, 3))
        pot = np.empty(n)
        w = np.empty(n)
        if n:
            kinds, par, cen = self._tables()
            run = _evaluate_parallel if n >= _PARALLEL_MIN else _evaluate_serial
            run(kinds, par, cen, pos, idx, acc, pot, w)
        return acc, pot, w

    def acceleration(self, pos) -> np.ndarray:
        """Acceleration (N, 3) at positions ``pos``."""
        return self.evaluate(pos)[0]

    def potential(self, pos) -> np.ndarray:
        """Specific potential Phi (N,) at positions ``pos``."""
        return self.evaluate(pos)[1]

    def _along(self, r, direction):
        r = np.atleast_1d(np.asarray(r, dtype=np.float64))
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        pos = self.centre[None, :] + r[:, None] * d[None, :]
        acc, _pot, w = self.evaluate(pos)
        return r, -(acc @ d), w  # radial pull g(r) > 0 inwards

    def circular_velocity(self, r, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
        """v_c(r) = sqrt(r g(r)), g the inward radial acceleration at centre + r * direction
        (with softening: the softened field's v_c)."""
        r, g, _w = self._along(r, direction)
        return np.sqrt(np.maximum(r * g, 0.0))

    def enclosed_mass(self, r, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
        """M(<r) = r^2 g(r) / G from the field (the softened field's, with softening)."""
        r, g, _w = self._along(r, direction)
        return r * r * g / self.G

    def orbital_period(self, r, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
        """2 pi / Omega(r): the period of a circular orbit of radius r (what ``eta`` is a
        fraction of)."""
        _r, _g, w = self._along(r, direction)
        with np.errstate(divide="ignore"):
            return 2.0 * math.pi / np.sqrt(w)

    # -- ForceModule -----------------------------------------------------------------------------
    def accelerations(self, state: State, active: np.ndarray):
        acc, pot, _w = self.evaluate(state.particles.pos, active)
        if not np.all(np.isfinite(pot)):
            j = int(np.argmin(np.isfinite(pot)))
            i = int(active[j])
            raise ValueError(
                f"{self.describe()}: particle index {i} (id {int(state.particles.ids[i])}) "
                f"sits at a centre where the potential diverges; give the potential a "
                f"softening > 0")
        return acc, pot

    def timestep(self, state: State, acc: np.ndarray, active: np.ndarray):
        """dt = eta 2 pi / Omega (module docstring); inf where there is no field."""
        _acc, _pot, w = self.evaluate(state.particles.pos, active)
        with np.errstate(divide="ignore"):
            return (self.eta * 2.0 * math.pi) / np.sqrt(w)

    def energy(self, state: State) -> dict[str, float]:
        p = state.particles
        pot = self.evaluate(p.pos)[1]
        return {"potential": float(np.dot(p.mass, pot))}

    def state_dict(self) -> dict:
        """Nothing: the module has no run state (it is built from its parameters)."""
        return {}

    def remove_particles(self, keep: np.ndarray) -> None:
        """Nothing to drop: the module keeps no per-particle state."""

    def __add__(self, other):
        if not isinstance(other, ExternalPotential):
            return NotImplemented
        return CombinedPotential([self, other])

    def _where(self) -> str:
        if np.any(self.centre != 0):
            return f" at ({self.centre[0]:g}, {self.centre[1]:g}, {self.centre[2]:g})"
        return ""


class PointMass(ExternalPotential):
    """Phi = -G M / sqrt(r^2 + eps^2): a point mass M at ``centre`` with Plummer softening eps
    (``softening``; 0 = Keplerian). The force is that of a Plummer sphere of scale eps:
    M(<r) = M r^3 / (r^2 + eps^2)^(3/2)."""

    name = "external point mass"

    def __init__(self, mass: float, *, softening: float = 0.0, centre=(0.0, 0.0, 0.0),
                 G: float = 1.0, eta: float = DEFAULT_ETA):
        super().__init__(centre=centre, G=G, eta=eta)
        self.mass = _number("PointMass", "mass", mass, positive=True)
        self.softening = _number("PointMass", "softening", softening, nonneg=True)

    def _table(self):
        return [_POINT], [[self.G * self.mass, self.softening ** 2, 0.0]], [self.centre]

    def describe(self) -> str:
        return (f"external potential: point mass M = {self.mass:.6g}{self._where()}, Plummer "
                f"softening {self.softening:g}, G = {self.G:.6g}, dt = {self.eta:g} of the "
                f"orbital period")


class Hernquist(ExternalPotential):
    """Hernquist (1990) sphere: Phi = -G M / (s + a), rho = M a / (2 pi r (r + a)^3),
    M(<r) = M r^2 / (r + a)^2; s = sqrt(r^2 + eps^2) (``softening``, default 0)."""

    name = "external Hernquist potential"

    def __init__(self, mass: float, scale_radius: float, *, softening: float = 0.0,
                 centre=(0.0, 0.0, 0.0), G: float = 1.0, eta: float = DEFAULT_ETA):
        super().__init__(centre=centre, G=G, eta=eta)
        self.mass = _number("Hernquist", "mass", mass, positive=True)
        self.scale_radius = _number("Hernquist", "scale_radius", scale_radius, positive=True)
        self.softening = _number("Hernquist", "softening", softening, nonneg=True)

    def _table(self):
        return ([_HERNQUIST], [[self.G * self.mass, self.softening ** 2, self.scale_radius]],
                [self.centre])

    def describe(self) -> str:
        soft = f", softening {self.softening:g}" if self.softening else ""
        return (f"external potential: Hernquist M = {self.mass:.6g}, a = "
                f"{self.scale_radius:.6g}{self._where()}{soft}, G = {self.G:.6g}, dt = "
                f"{self.eta:g} of the orbital period")


class NFW(ExternalPotential):
    """Navarro, Frenk & White (1997) halo, untruncated: rho = rho_s / [x (1 + x)^2],
    x = r / r_s; M(<r) = 4 pi rho_s r_s^3 m(x); Phi = -4 pi G rho_s r_s^3 ln(1 + x) / r.

    ``NFW(rho_s, scale_radius)``, or ``NFW.from_m200(m200, r200, concentration)`` with
    r_s = R200 / c and rho_s = M200 / (4 pi r_s^3 m(c)) so that M(<R200) = M200 (no cosmology
    needed: R200 and M200 together fix the mean density 200 rho_crit). ``softening`` eps as
    for the others (default 0: the cusp's f ~ 1 / r makes steps shrink as sqrt(r) at r -> 0).
    """

    name = "external NFW potential"

    def __init__(self, rho_s: float, scale_radius: float, *, softening: float = 0.0,
                 centre=(0.0, 0.0, 0.0), G: float = 1.0, eta: float = DEFAULT_ETA):
        super().__init__(centre=centre, G=G, eta=eta)
        self.rho_s = _number("NFW", "rho_s", rho_s, positive=True)
        self.scale_radius = _number("NFW", "scale_radius", scale_radius, positive=True)
        self.softening = _number("NFW", "softening", softening, nonneg=True)
        self.m200 = None
        self.r200 = None
        self.concentration = None

    @classmethod
    def from_m200(cls, m200: float, r200: float, concentration: float, **kwargs) -> NFW:
        """The halo with M(<R200) = M200 and r_s = R200 / c (keywords as for NFW())."""
        m200 = _number("NFW", "m200", m200, positive=True)
        r200 = _number("NFW", "r200", r200, positive=True)
        c = _number("NFW", "concentration", concentration, positive=True)
        r_s = r200 / c
        rho_s = m200 / (4.0 * math.pi * r_s ** 3 * float(_nfw_m(c)))
        halo = cls(rho_s, r_s, **kwargs)
        halo.m200, halo.r200, halo.concentration = m200, r200, c
        return halo

    @property
    def mass_scale(self) -> float:
        """4 pi rho_s r_s^3 (M(<r) = mass_scale m(r / r_s))."""
        return 4.0 * math.pi * self.rho_s * self.scale_radius ** 3

    def _table(self):
        return ([_NFW], [[self.G * self.mass_scale, self.softening ** 2, self.scale_radius]],
                [self.centre])

    def describe(self) -> str:
        soft = f", softening {self.softening:g}" if self.softening else ""
        extra = (f" (M200 = {self.m200:.6g}, R200 = {self.r200:.6g}, c = "
                 f"{self.concentration:g})" if self.m200 is not None else "")
        return (f"external potential: NFW rho_s = {self.rho_s:.6g}, r_s = "
                f"{self.scale_radius:.6g}{extra}{self._where()}{soft}, G = {self.G:.6g}, "
                f"dt = {self.eta:g} of the orbital period")


class Isothermal(ExternalPotential):
    """Isothermal sphere of circular velocity v_c: Phi = v_c^2 ln(s / r_ref),
    s = sqrt(r^2 + r_c^2).

    ``core_radius`` r_c = 0: the singular isothermal sphere, rho = v_c^2 / (4 pi G r^2),
    M(<r) = v_c^2 r / G, flat v_c everywhere. r_c > 0: the cored logarithmic potential
    (Binney & Tremaine 2008, eq. 2.71, q = 1), v_c(r)^2 = v_c^2 r^2 / (r^2 + r_c^2),
    M(<r) = v_c^2 r^3 / (G (r^2 + r_c^2)). ``r_ref``: where Phi = 0 (default r_c, or 1 code
    length for the singular sphere); it shifts the potential energy by a constant only.
    """

    name = "external isothermal potential"

    def __init__(self, v_c: float, *, core_radius: float = 0.0, r_ref: float | None = None,
                 centre=(0.0, 0.0, 0.0), G: float = 1.0, eta: float = DEFAULT_ETA):
        super().__init__(centre=centre, G=G, eta=eta)
        self.v_c = _number("Isothermal", "v_c", v_c, positive=True)
        self.core_radius = _number("Isothermal", "core_radius", core_radius, nonneg=True)
        if r_ref is None:
            r_ref = self.core_radius if self.core_radius > 0 else 1.0
        self.r_ref = _number("Isothermal", "r_ref", r_ref, positive=True)

    def _table(self):
        return [_ISO], [[self.v_c ** 2, self.core_radius ** 2, self.r_ref]], [self.centre]

    def describe(self) -> str:
        core = (f"core radius {self.core_radius:g}" if self.core_radius else "singular")
        return (f"external potential: isothermal v_c = {self.v_c:.6g} ({core}){self._where()}, "
                f"Phi = 0 at {self.r_ref:g}, dt = {self.eta:g} of the orbital period")


class CombinedPotential(ExternalPotential):
    """The sum of several external potentials (one kernel pass over all components).

    The timestep uses Omega^2 = sum_k f_k (exact for concentric components: their enclosed
    masses add) with ``eta`` (default: the smallest of the components'). ``centre`` (for
    :meth:`circular_velocity` and friends) is the first component's.
    """

    name = "external potentials"

    def __init__(self, components: Sequence[ExternalPotential], *, eta: float | None = None):
        comps: list[ExternalPotential] = []
        for c in components:
            if isinstance(c, CombinedPotential):
                comps.extend(c.components)
            elif isinstance(c, ExternalPotential):
                comps.append(c)
            else:
                raise ValueError(f"CombinedPotential: components must be external potentials, "
                                 f"got {c!r}")
        if not comps:
            raise ValueError("CombinedPotential: no components")
        Gs = {c.G for c in comps}
        if len(Gs) > 1:
            raise ValueError(f"CombinedPotential: the components have different G: "
                             f"{sorted(Gs)}")
        if eta is None:
            eta = min(c.eta for c in comps)
        super().__init__(centre=comps[0].centre, G=comps[0].G, eta=eta)
        self.components = comps

    def _table(self):
        kinds, par, cen = [], [], []
        for c in self.components:
            k, p, ce = c._tables()
            kinds.extend(k)
            par.extend(p)
            cen.extend(ce)
        return kinds, par, cen

    def describe(self) -> str:
        parts = "; ".join(c.describe().removeprefix("external potential: ").split(", dt =")[0]
                          for c in self.components)
        return (f"external potentials (sum of {len(self.components)}): {parts}; dt = "
                f"{self.eta:g} of the orbital period")


# ---------------------------------------------------------------------------------------------
# from a parameter file
# ---------------------------------------------------------------------------------------------

def _build(sec: Mapping, G: float, eta: float, key: str) -> ExternalPotential:
    """One potential from resolved [external]-style values (code units)."""
    from .config import ConfigError

    t = sec["type"]
    common = {"centre": sec["centre"] if sec["centre"] is not None else (0.0, 0.0, 0.0),
              "G": G, "eta": eta}
    soft = sec["softening"] if sec["softening"] is not None else 0.0
    try:
        if t == "point_mass":
            return PointMass(sec["mass"], softening=soft, **common)
        if t == "hernquist":
            return Hernquist(sec["mass"], sec["scale_radius"], softening=soft, **common)
        if t == "nfw":
            if sec["density"] is not None:
                return NFW(sec["density"], sec["scale_radius"], softening=soft, **common)
            return NFW.from_m200(sec["mass"], sec["r200"], sec["concentration"],
                                 softening=soft, **common)
        if t == "isothermal":
            core = sec["core_radius"] if sec["core_radius"] is not None else 0.0
            return Isothermal(sec["v_c"], core_radius=core, r_ref=sec["r_ref"], **common)
    except ValueError as exc:  # the schema's rules make this a safeguard
        raise ConfigError(f"{key}: {exc}", key=key) from None
    raise ConfigError(f"{key}.type = {t!r}: not an external potential", key=f"{key}.type",
                      value=t)


def from_config(cfg, where: str = "config") -> ExternalPotential | None:
    """The module the [external] section asks for (None for type = "none" without
    components). ``cfg`` is a resolved :class:`treesph.config.Config`."""
    from .config import ConfigError, _external_components

    ext = cfg.external
    G = cfg.units.G
    comps = ext.components
    if comps is not None:
        try:
            resolved = _external_components(comps, cfg.units)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}", key=exc.key, value=exc.value,
                              expected=exc.expected) from None
        mods = [_build(sec, G, ext.eta, f"external.components.{name}")
                for name, sec in resolved.items()]
        return mods[0] if len(mods) == 1 else CombinedPotential(mods, eta=ext.eta)
    if ext.type == "none":
        return None
    return _build(ext, G, ext.eta, "external")
