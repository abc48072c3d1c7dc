"""Cosmological background: H(a), GADGET-2 drift/kick factors, linear growth, velocity conventions.

Background (matter + curvature + cosmological constant, no radiation; GADGET-2's ``hubble_a``)

    H(a) = H0 E(a),   E(a)^2 = Omega_0 / a^3 + Omega_k / a^2 + Omega_Lambda,
    Omega_k = 1 - Omega_0 - Omega_Lambda.

This equals astropy's ``LambdaCDM(..., Tcmb0=0)`` (no photons, no neutrinos) to round-off;
:meth:`Cosmology.to_astropy` builds that object. astropy is only used there (set-up, tests),
never in a loop.

Units and h. ``Cosmology.hubble0`` is H0 in *code* units. GADGET's internal units are
h-scaled: the length unit "1 kpc" means 1 kpc/h and the mass unit "1e10 Msun" means 1e10 Msun/h,
velocities carry no h. Then the code time unit is (kpc/h)/(km/s), H0 = 100 h km/s/Mpc is
0.1 code units whatever h is, and G in code units is the same as without the h's (the h's
cancel in G M / (L V^2)). :meth:`Cosmology.from_units` follows this convention by default
(``h_scaled=True``): H0_code = (100 km/s/Mpc) x UnitTime, exactly what GADGET-2 computes
(``All.Hubble = HUBBLE * UnitTime_in_s``). With ``h_scaled=False`` the units are taken literally
and H0_code = 100 h km/s/Mpc x UnitTime. treesph's :class:`~treesph.units.UnitSystem` knows no
h: in the h-scaled convention "64 Mpc" in a parameter file means 64 Mpc/h.

Comoving variables and velocities (GADGET-2; Springel 2005, MNRAS 364, 1105, sec. 3)

    x        comoving position, r = a x
    p        = a^2 dx/dt, the canonical momentum per unit mass (what the integrator evolves)
    v_pec    = a dx/dt, the peculiar velocity
    u        = sqrt(a) dx/dt = v_pec / sqrt(a) = p / a^(3/2), GADGET's snapshot / IC velocity

:func:`canonical_from_gadget`, :func:`gadget_from_canonical`, :func:`peculiar_from_gadget`,
:func:`gadget_from_peculiar` convert between them.

Drift and kick factors (GADGET-2 ``driftfac.c``; Springel 2005 eqs. 25-29). With p = a^2 dx/dt,
comoving gravitational accelerations g_c = -grad_x phi_c (phi_c from comoving positions,
G m / |x|) and comoving SPH accelerations computed from comoving density and P_c = A rho_c^gamma
(A the entropic function, the same A as for physical quantities):

    dx = p  * int dt / a^2              = p  * int da / (a^3 H)              (drift)
    dp = g_c * int dt / a               = g_c * int da / (a^2 H)             (gravkick)
    dp = a_hyd,c * int dt / a^(3(gamma-1)) = a_hyd,c * int da / (a^(3 gamma - 2) H) (hydrokick)

GADGET-2's integrands are exactly ``drift_integ = 1/(H a^3)``, ``gravkick_integ = 1/(H a^2)``,
``hydrokick_integ = 1/(H a^(3 (gamma-1)) a)``; for gamma = 5/3 the hydro kick equals the drift.
The hydro factor follows from the physical pressure acceleration -grad_r P / rho =
-a^(2 - 3 gamma) grad_x P_c / rho_c and d(a v_pec)/dt = a f_phys. (GADGET-2 advances the
entropy in ln a, with dA/dln a = (gamma - 1) / (a^2 H rho_c^(gamma-1)) times the comoving
heating sum, see its hydra.c ``hubble_a2 = a^2 H``.)

:class:`FactorTable` tabulates the cumulative integrals on a uniform grid in ln a between
a_begin and a_end (GADGET-2 does the same with 1000 points and linear interpolation). Here each
cell is integrated with 10-point Gauss-Legendre (exact to round-off for these smooth
integrands), and inside a cell the cumulative integral is the quintic Hermite polynomial through
its value, first and second ln a derivatives (the integrand and its derivative, both in closed
form) at the two cell ends: error O(h^6), h the cell width in ln a, i.e. round-off level for the
default 1000 cells over a factor 100 in a. A step spanning a few cells is summed from the cell
integrals, so short steps keep their relative accuracy. tests/test_cosmology.py measures the
tables against scipy.integrate.quad and the Einstein-de Sitter closed forms (docs/cosmology.md
lists the numbers). :func:`table_integral` is the Numba kernel the integrator calls.

Linear growth (Heath 1977, MNRAS 179, 351; valid for matter + curvature + Lambda)

    D(a) ∝ E(a) int_0^a da' / (a' E(a'))^3,   D(1) = 1,
    f = dln D / dln a = dln E / dln a + 1 / (a^2 E^3 int_0^a da'/(a' E)^3).

Cosmic time t(a) = int_0^a da' / (a' H(a')).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy import integrate

from ._jit import njit

__all__ = ["Cosmology", "FactorTable", "table_integral", "table_value", "a_of_z", "z_of_a",
           "canonical_from_gadget", "gadget_from_canonical", "peculiar_from_gadget",
           "gadget_from_peculiar"]

# 10-point Gauss-Legendre nodes/weights on [0, 1] for the table cells: a cell is <= ~0.05 in
# ln a wide and the integrands are smooth power laws in a, so the rule is exact to round-off.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W

# Relative tolerance of the quad integrals for D(a) and t(a): far below any use (the tests ask
# 1e-6 for D) and still reached by QUADPACK's 21-point rule on these smooth integrands.
_QUAD_RTOL = 1e-13

_DEFAULT_TABLE_N = 1000  # GADGET-2's DRIFT_TABLE_LENGTH


# ----------------------------------------------------------------------------------------------
# validation helpers


def _real(name: str, x) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        raise ValueError(f"{name}: expected a real number, got {x!r}")
    val = float(x)
    if not math.isfinite(val):
        raise ValueError(f"{name}: expected a finite number, got {x!r}")
    return val


def _positive(name: str, x) -> float:
    val = _real(name, x)
    if not val > 0.0:
        raise ValueError(f"{name}: expected a number > 0, got {x!r}")
    return val


def _scale_factors(name: str, a) -> np.ndarray:
    """a as a float64 array (any shape), every entry finite and > 0."""
    if isinstance(a, (bool, np.bool_)):
        raise ValueError(f"{name}: expected a scale factor > 0, got {a!r}")
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a scale factor > 0 (number or array), "
                         f"got {a!r}") from None
    if arr.size and not (np.all(np.isfinite(arr)) and np.all(arr > 0.0)):
        bad = arr.ravel()[np.argmax(~(np.isfinite(arr.ravel()) & (arr.ravel() > 0.0)))]
        raise ValueError(f"{name}: expected scale factors > 0 and finite, got {bad!r}")
    return arr


def _out(arr: np.ndarray, like):
    """Return a float for scalar input, else the array."""
    return float(arr) if np.ndim(like) == 0 else arr


# ----------------------------------------------------------------------------------------------
# redshift <-> scale factor and velocity conventions


def a_of_z(z):
    """Scale factor a = 1 / (1 + z); z > -1."""
    zz = np.asarray(z, dtype=np.float64)
    if isinstance(z, (bool, np.bool_)) or not np.all(np.isfinite(zz)) or np.any(zz <= -1.0):
        raise ValueError(f"a_of_z: expected redshifts z > -1, got {z!r}")
    return _out(1.0 / (1.0 + zz), z)


def z_of_a(a):
    """Redshift z = 1/a - 1; a > 0."""
    arr = _scale_factors("z_of_a a", a)
    return _out(1.0 / arr - 1.0, a)


def canonical_from_gadget(u, a):
    """GADGET velocity u = sqrt(a) dx/dt -> canonical momentum p = a^2 dx/dt = a^(3/2) u."""
    aa = _scale_factors("canonical_from_gadget a", a)
    return np.asarray(u, dtype=np.float64) * aa ** 1.5


def gadget_from_canonical(p, a):
    """Canonical momentum p = a^2 dx/dt -> GADGET velocity u = p / a^(3/2)."""
    aa = _scale_factors("gadget_from_canonical a", a)
    return np.asarray(p, dtype=np.float64) / aa ** 1.5


def peculiar_from_gadget(u, a):
    """GADGET velocity u -> peculiar velocity v_pec = a dx/dt = sqrt(a) u."""
    aa = _scale_factors("peculiar_from_gadget a", a)
    return np.asarray(u, dtype=np.float64) * np.sqrt(aa)


def gadget_from_peculiar(v, a):
    """Peculiar velocity v_pec -> GADGET velocity u = v_pec / sqrt(a)."""
    aa = _scale_factors("gadget_from_peculiar a", a)
    return np.asarray(v, dtype=np.float64) / np.sqrt(aa)


# ----------------------------------------------------------------------------------------------
# the background


@dataclass(frozen=True)
class Cosmology:
    """A matter + curvature + Lambda background (no radiation), in code units.

    Parameters
    ----------
    omega0 : Omega_0, matter (dark matter + baryons) density in units of critical today, > 0.
    omega_lambda : Omega_Lambda (any finite value; Omega_k = 1 - omega0 - omega_lambda).
    hubble_param : h = H0 / (100 km/s/Mpc), > 0 (used for the power spectrum, physical
        conversions and astropy; the code-unit H0 is ``hubble0``).
    omega_baryon : Omega_b, 0 <= omega_baryon <= omega0 (0: not set).
    hubble0 : H0 in code units, default 0.1 (GADGET's h-scaled 1 kpc/h, 1 km/s units).

    The expansion must be monotonic from a = 0 to a = 1 (E(a)^2 > 0 there): a closed universe
    that turns around before today or a loitering one is refused.
    """

    omega0: float
    omega_lambda: float
    hubble_param: float
    omega_baryon: float = 0.0
    hubble0: float = 0.1

    def __post_init__(self):
        om = _positive("Cosmology omega0", self.omega0)
        ol = _real("Cosmology omega_lambda", self.omega_lambda)
        h = _positive("Cosmology hubble_param", self.hubble_param)
        ob = _real("Cosmology omega_baryon", self.omega_baryon)
        if not 0.0 <= ob <= om:
            raise ValueError(f"Cosmology omega_baryon: expected 0 <= omega_baryon <= omega0 "
                             f"= {om!r}, got {self.omega_baryon!r}")
        h0 = _positive("Cosmology hubble0", self.hubble0)
        for name, val in (("omega0", om), ("omega_lambda", ol), ("hubble_param", h),
                          ("omega_baryon", ob), ("hubble0", h0)):
            object.__setattr__(self, name, val)
        # a^3 E^2 = om + ok a + ol a^3 is a cubic with value om > 0 at a = 0 and 1 at a = 1;
        # its only interior minimum is at a* = sqrt(-ok / (3 ol)) when ok / ol < 0.
        ok = self.omega_k
        if ol != 0.0 and ok * ol < 0.0:
            astar = math.sqrt(-ok / (3.0 * ol))
            if astar < 1.0 and om + ok * astar + ol * astar ** 3 <= 0.0:
                raise ValueError(
                    f"Cosmology: omega0 = {om!r}, omega_lambda = {ol!r} give H(a)^2 <= 0 at "
                    f"a = {astar:.6g} < 1 (no monotonic expansion from the big bang to today)")

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_units(cls, units, omega0, omega_lambda, hubble_param, omega_baryon=0.0, *,
                   h_scaled: bool = True) -> "Cosmology":
        """A Cosmology with H0 in the code units of ``units`` (treesph.units.UnitSystem).

        ``h_scaled=True`` (GADGET's convention): the length and mass units carry 1/h, so
        H0_code = (100 km/s/Mpc) x UnitTime, e.g. 0.1 for 1 kpc(/h), 1 km/s.
        ``h_scaled=False``: the units are literal, H0_code = 100 h km/s/Mpc x UnitTime.
        """
        import astropy.units as u

        if units is None or getattr(units, "is_dimensionless", True):
            raise ValueError("Cosmology.from_units: units must be a UnitSystem with physical "
                             f"length, mass and velocity units, got {units!r}; for "
                             "dimensionless runs give hubble0 to Cosmology(...) directly")
        if not isinstance(h_scaled, (bool, np.bool_)):
            raise ValueError(f"Cosmology.from_units h_scaled: expected True or False, "
                             f"got {h_scaled!r}")
        h = _positive("Cosmology hubble_param", hubble_param)
        h100 = 100.0 * u.km / u.s / u.Mpc
        h0 = float((h100 * units.unit_time).decompose().value) * (1.0 if h_scaled else h)
        return cls(omega0, omega_lambda, h, omega_baryon, h0)

    def to_astropy(self):
        """astropy's FlatLambdaCDM (if Omega_k == 0 to 1e-15) or LambdaCDM, with Tcmb0 = 0.

        With no photons or neutrinos astropy's E(z) is the same function as :meth:`efunc`.
        """
        from astropy.cosmology import FlatLambdaCDM, LambdaCDM

        H0 = 100.0 * self.hubble_param
        if abs(self.omega_k) < 1e-15:
            return FlatLambdaCDM(H0=H0, Om0=self.omega0, Tcmb0=0.0, Ob0=self.omega_baryon)
        return LambdaCDM(H0=H0, Om0=self.omega0, Ode0=self.omega_lambda, Tcmb0=0.0,
                         Ob0=self.omega_baryon)

    # -- background -----------------------------------------------------------------------------
    @property
    def omega_k(self) -> float:
        """Curvature density parameter 1 - Omega_0 - Omega_Lambda."""
        return 1.0 - self.omega0 - self.omega_lambda

    @property
    def is_flat(self) -> bool:
        return abs(self.omega_k) < 1e-15

    def _e2(self, a: np.ndarray, where: str) -> np.ndarray:
        e2 = self.omega0 / a ** 3 + self.omega_k / a ** 2 + self.omega_lambda
        if e2.size and not np.all(e2 > 0.0):
            bad = a.ravel()[np.argmax(~(e2.ravel() > 0.0))]
            raise ValueError(f"{where}: H(a)^2 <= 0 at a = {bad!r} (the expansion turned "
                             f"around before this a)")
        return e2

    def efunc(self, a):
        """E(a) = H(a) / H0."""
        arr = _scale_factors("Cosmology.efunc a", a)
        return _out(np.sqrt(self._e2(arr, "Cosmology.efunc")), a)

    def hubble(self, a):
        """H(a) = H0 sqrt(Omega_0/a^3 + Omega_k/a^2 + Omega_Lambda), code units."""
        arr = _scale_factors("Cosmology.hubble a", a)
        return _out(self.hubble0 * np.sqrt(self._e2(arr, "Cosmology.hubble")), a)

    def omega_m(self, a):
        """Omega_m(a) = Omega_0 a^-3 / E(a)^2."""
        arr = _scale_factors("Cosmology.omega_m a", a)
        return _out(self.omega0 / arr ** 3 / self._e2(arr, "Cosmology.omega_m"), a)

    def dlnh_dlna(self, a):
        """dln H / dln a = -(3 Omega_0 a^-3 + 2 Omega_k a^-2) / (2 E^2)."""
        arr = _scale_factors("Cosmology.dlnh_dlna a", a)
        e2 = self._e2(arr, "Cosmology.dlnh_dlna")
        return _out(-(3.0 * self.omega0 / arr ** 3 + 2.0 * self.omega_k / arr ** 2)
                    / (2.0 * e2), a)

    def critical_density(self, G: float) -> float:
        """rho_crit,0 = 3 H0^2 / (8 pi G), code units (G in code units)."""
        G = _positive("Cosmology.critical_density G", G)
        return 3.0 * self.hubble0 ** 2 / (8.0 * math.pi * G)

    def mean_matter_density(self, G: float) -> float:
        """Comoving mean matter density Omega_0 rho_crit,0 (code units)."""
        return self.omega0 * self.critical_density(G)

    # -- integrals ------------------------------------------------------------------------------
    def _check_path(self, amax: float, where: str) -> None:
        # E^2 > 0 on (0, 1] holds by construction; beyond a = 1 check the cubic's minimum.
        if amax <= 1.0:
            return
        grid = np.geomspace(1.0, amax, 257)
        self._e2(grid, where)

    def _growth_integral(self, a: float) -> float:
        """int_0^a da' / (a' E(a'))^3 (H0 = 1)."""
        om, ok, ol = self.omega0, self.omega_k, self.omega_lambda

        def f(x):  # (x E)^-3 = x^(3/2) (om + ok x + ol x^3)^(-3/2)
            return x ** 1.5 * (om + ok * x + ol * x ** 3) ** -1.5

        val, _err = integrate.quad(f, 0.0, a, epsabs=0.0, epsrel=_QUAD_RTOL, limit=200)
        return val

    def _growth_unnormalised(self, a: np.ndarray) -> np.ndarray:
        flat = a.ravel()
        out = np.empty(flat.size)
        for i, ai in enumerate(flat):
            out[i] = math.sqrt(self._e2(np.array(ai), "Cosmology.growth_factor")) * \
                self._growth_integral(float(ai))
        return out.reshape(a.shape)

    def growth_factor(self, a):
        """Linear growth factor D(a), D(1) = 1 (Heath 1977 integral; exact for this background).

        Einstein-de Sitter: D = a.
        """
        arr = _scale_factors("Cosmology.growth_factor a", a)
        if arr.size:
            self._check_path(float(arr.max()), "Cosmology.growth_factor")
        d1 = self._growth_unnormalised(np.array(1.0))
        return _out(self._growth_unnormalised(arr) / d1, a)

    def growth_rate(self, a):
        """f(a) = dln D / dln a (= 1 in Einstein-de Sitter)."""
        arr = _scale_factors("Cosmology.growth_rate a", a)
        if arr.size:
            self._check_path(float(arr.max()), "Cosmology.growth_rate")
        flat = arr.ravel()
        out = np.empty(flat.size)
        for i, ai in enumerate(flat):
            e2 = float(self._e2(np.array(ai), "Cosmology.growth_rate"))
            integral = self._growth_integral(float(ai))
            out[i] = float(self.dlnh_dlna(ai)) + 1.0 / (ai * ai * e2 ** 1.5 * integral)
        return _out(out.reshape(arr.shape), a)

    def time(self, a):
        """Cosmic time t(a) = int_0^a da' / (a' H(a')), code units.

        Einstein-de Sitter: t = 2 / (3 H0) a^(3/2). In h-scaled units the code time unit is
        UnitTime / h in physical seconds.
        """
        arr = _scale_factors("Cosmology.time a", a)
        if arr.size:
            self._check_path(float(arr.max()), "Cosmology.time")
        om, ok, ol = self.omega0, self.omega_k, self.omega_lambda

        def f(x):  # 1 / (x E) = x^(1/2) (om + ok x + ol x^3)^(-1/2)
            return math.sqrt(x) / math.sqrt(om + ok * x + ol * x ** 3)

        flat = arr.ravel()
        out = np.empty(flat.size)
        for i, ai in enumerate(flat):
            out[i] = integrate.quad(f, 0.0, float(ai), epsabs=0.0, epsrel=_QUAD_RTOL,
                                    limit=200)[0] / self.hubble0
        return _out(out.reshape(arr.shape), a)


# ----------------------------------------------------------------------------------------------
# drift / kick tables


@njit(cache=True)
def _locate(cum, loga_begin, dloga, loga):
    """(cell index i, fraction t in [0, 1]) of loga in the table."""
    n = cum.shape[1] - 1
    u = (loga - loga_begin) / dloga
    # 1e-6 of a cell beyond the ends: round-off of ln(a_end) vs loga_begin + n dloga only
    if not (u >= -1e-6 and u <= n + 1e-6):  # also catches NaN
        raise ValueError("table_integral: ln a outside the drift/kick table")
    i = int(math.floor(u))
    if i < 0:
        i = 0
    elif i > n - 1:
        i = n - 1
    return i, u - i


@njit(cache=True)
def _partial(cum, i, t):
    """Integral from the start of cell i to fraction t of it: the quintic Hermite polynomial
    through the cumulative integral's value, first and second derivative at both cell ends
    (the value at the start drops out: H0 = 1 - H3)."""
    t2 = t * t
    t3 = t2 * t
    t4 = t3 * t
    t5 = t4 * t
    h1 = t - 6.0 * t3 + 8.0 * t4 - 3.0 * t5
    h2 = 0.5 * (t2 - 3.0 * t3 + 3.0 * t4 - t5)
    h3 = 10.0 * t3 - 15.0 * t4 + 6.0 * t5
    h4 = -4.0 * t3 + 7.0 * t4 - 3.0 * t5
    h5 = 0.5 * (t3 - 2.0 * t4 + t5)
    return (h3 * cum[3, i] + h1 * cum[1, i] + h2 * cum[2, i] + h4 * cum[1, i + 1]
            + h5 * cum[2, i + 1])


@njit(cache=True)
def table_value(cum, loga_begin, dloga, loga):
    """The tabulated integral from loga_begin to ``loga`` (quintic Hermite interpolation).

    ``cum`` has shape (4, n + 1), at the nodes loga_begin + i dloga: ``cum[0, i]`` the integral
    from loga_begin, ``cum[1, i]`` the integrand g (its ln a derivative) times dloga,
    ``cum[2, i]`` dg/dln a times dloga^2, ``cum[3, i]`` the integral over cell i
    (``cum[3, n]`` = 0). Raises ValueError when loga lies outside the table (by more than 1e-6
    of a cell).
    """
    i, t = _locate(cum, loga_begin, dloga, loga)
    return cum[0, i] + _partial(cum, i, t)


@njit(cache=True)
def table_integral(cum, loga_begin, dloga, loga0, loga1):
    """The factor from ln a0 to ln a1 (negative if a1 < a0), from a :class:`FactorTable`.

    ``cum``, ``loga_begin``, ``dloga`` come from :meth:`FactorTable.kernel_args`. Nearby
    end points are summed cell by cell from the cell integrals, so a short step keeps its
    relative accuracy instead of cancelling two large cumulative values.
    """
    if loga0 == loga1:
        return 0.0
    sign = 1.0
    if loga1 < loga0:
        loga0, loga1 = loga1, loga0
        sign = -1.0
    i0, t0 = _locate(cum, loga_begin, dloga, loga0)
    i1, t1 = _locate(cum, loga_begin, dloga, loga1)
    if i1 - i0 <= 8:
        whole = 0.0
        for i in range(i0, i1):
            whole += cum[3, i]
    else:
        whole = cum[0, i1] - cum[0, i0]
    return sign * (whole + _partial(cum, i1, t1) - _partial(cum, i0, t0))


@njit(cache=True)
def _table_integrals(cum, loga_begin, dloga, loga0, loga1, out):
    for i in range(out.shape[0]):
        out[i] = table_integral(cum, loga_begin, dloga, loga0[i], loga1[i])


class FactorTable:
    """GADGET-2's cosmological drift and kick factors, tabulated in ln a.

    Parameters
    ----------
    cosmo : Cosmology
    a_begin, a_end : the range of scale factors the run covers, 0 < a_begin < a_end.
    gamma : adiabatic index of the gas (hydro kick exponent 3 (gamma - 1)), > 1.
    n : number of table cells in ln a (>= 3; default 1000 as GADGET-2).

    ``drift(a0, a1)`` = int da / (a^3 H), ``gravkick(a0, a1)`` = int da / (a^2 H),
    ``hydrokick(a0, a1)`` = int da / (a^(3 gamma - 2) H), in code time units; a0, a1 scalars
    or arrays (broadcast), each within [a_begin, a_end].

    Attributes: ``loga_begin``, ``loga_end``, ``dloga``, ``loga`` (the n + 1 nodes), and
    ``drift_table``, ``gravkick_table``, ``hydrokick_table``: (4, n + 1) arrays (the cumulative
    integral from a_begin, the integrand and its ln a derivative scaled by dloga and dloga^2,
    the cell integrals; see :func:`table_value`) for the Numba kernel :func:`table_integral`.
    """

    def __init__(self, cosmo: Cosmology, a_begin, a_end, gamma: float = 5.0 / 3.0,
                 n: int = _DEFAULT_TABLE_N):
        if not isinstance(cosmo, Cosmology):
            raise ValueError(f"FactorTable cosmo: expected a Cosmology, got {cosmo!r}")
        a_begin = _positive("FactorTable a_begin", a_begin)
        a_end = _positive("FactorTable a_end", a_end)
        if not a_end > a_begin:
            raise ValueError(f"FactorTable: expected a_end > a_begin, got a_begin = "
                             f"{a_begin!r}, a_end = {a_end!r}")
        gamma = _real("FactorTable gamma", gamma)
        if not gamma > 1.0:
            raise ValueError(f"FactorTable gamma: expected gamma > 1, got {gamma!r}")
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral) or n < 3:
            raise ValueError(f"FactorTable n: expected an integer >= 3, got {n!r}")
        n = int(n)
        self.cosmo = cosmo
        self.a_begin, self.a_end, self.gamma, self.n = a_begin, a_end, gamma, n
        self.loga_begin = math.log(a_begin)
        self.loga_end = math.log(a_end)
        self.dloga = (self.loga_end - self.loga_begin) / n
        self.loga = self.loga_begin + self.dloga * np.arange(n + 1)

        # Integrands in ln a (da = a dln a): 1/(a^2 H), 1/(a H), 1/(a^(3(gamma-1)) H).
        x = (self.loga[:-1, None] + self.dloga * _GL_X[None, :]).ravel()
        a = np.exp(x)
        H = np.asarray(cosmo.hubble(a))  # also refuses H^2 <= 0 inside the range
        w = np.tile(_GL_W * self.dloga, n)

        an = np.exp(self.loga)
        Hn = np.asarray(cosmo.hubble(an))
        dlnh = np.asarray(cosmo.dlnh_dlna(an))

        def cumulative(p):
            # integrand g = a^-p / H in ln a; dg/dln a = g (-p - dln H/dln a)
            cells = (w / (a ** p * H)).reshape(n, _GL_X.size).sum(axis=1)
            gn = 1.0 / (an ** p * Hn)
            return np.stack([np.concatenate([[0.0], np.cumsum(cells)]), gn * self.dloga,
                             gn * (-p - dlnh) * self.dloga ** 2,
                             np.concatenate([cells, [0.0]])])

        self.drift_table = cumulative(2.0)
        self.gravkick_table = cumulative(1.0)
        self.hydrokick_table = cumulative(3.0 * (gamma - 1.0))
        self.time_table = cumulative(0.0)  # int dt, for fields kicked in cosmic time

    def kernel_args(self, kind: str):
        """(cum, loga_begin, dloga) for :func:`table_integral`; kind is "drift", "gravkick",
        "hydrokick" or "time" (int dt, cosmic time)."""
        tables = {"drift": self.drift_table, "gravkick": self.gravkick_table,
                  "hydrokick": self.hydrokick_table, "time": self.time_table}
        if kind not in tables:
            raise ValueError(f"FactorTable.kernel_args kind: expected one of "
                             f"{', '.join(tables)}, got {kind!r}")
        return tables[kind], self.loga_begin, self.dloga

    def _eval(self, cum, a0, a1, what):
        a0a = _scale_factors(f"FactorTable.{what} a0", a0)
        a1a = _scale_factors(f"FactorTable.{what} a1", a1)
        lo, hi = self.a_begin * (1.0 - 1e-12), self.a_end * (1.0 + 1e-12)  # round-off only
        for name, arr in (("a0", a0a), ("a1", a1a)):
            if arr.size and (arr.min() < lo or arr.max() > hi):
                bad = arr.ravel()[np.argmax((arr.ravel() < lo) | (arr.ravel() > hi))]
                raise ValueError(f"FactorTable.{what} {name}: {bad!r} outside the table range "
                                 f"[{self.a_begin!r}, {self.a_end!r}]")
        b0, b1 = np.broadcast_arrays(np.log(a0a), np.log(a1a))
        l0 = np.clip(np.ascontiguousarray(b0, dtype=np.float64).ravel(), self.loga_begin,
                     self.loga_end)
        l1 = np.clip(np.ascontiguousarray(b1, dtype=np.float64).ravel(), self.loga_begin,
                     self.loga_end)
        out = np.empty(l0.size)
        _table_integrals(cum, self.loga_begin, self.dloga, l0, l1, out)
        out = out.reshape(b0.shape)
        return float(out) if out.ndim == 0 else out

    def drift(self, a0, a1):
        """int_{a0}^{a1} da / (a^3 H(a))."""
        return self._eval(self.drift_table, a0, a1, "drift")

    def gravkick(self, a0, a1):
        """int_{a0}^{a1} da / (a^2 H(a))."""
        return self._eval(self.gravkick_table, a0, a1, "gravkick")

    def hydrokick(self, a0, a1):
        """int_{a0}^{a1} da / (a^(3 (gamma - 1)) a H(a))."""
        return self._eval(self.hydrokick_table, a0, a1, "hydrokick")
