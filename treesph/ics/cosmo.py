"""Cosmological initial conditions: a Gaussian random field in a periodic box, Zeldovich pancake.

Linear power spectrum (z = 0, k in h/Mpc, P in (Mpc/h)^3)

    P(k) = A k^n_s T(k)^2,   normalised so that sigma(R = 8 Mpc/h) = sigma_8 with the top-hat
    sigma^2(R) = 1/(2 pi^2) int k^2 P(k) W(kR)^2 dk,  W(x) = 3 (sin x - x cos x) / x^3,

T(k) the "no-wiggle" fit of Eisenstein & Hu (1998, ApJ 496, 605), eqs. (26)-(31):

    s = 44.5 ln(9.83 / w_m) / sqrt(1 + 10 w_b^(3/4)) Mpc             (26, sound horizon)
    alpha_G = 1 - 0.328 ln(431 w_m) f_b + 0.38 ln(22.3 w_m) f_b^2     (31)
    Gamma_eff = Omega_0 h [alpha_G + (1 - alpha_G) / (1 + (0.43 k s)^4)]   (30, k in 1/Mpc)
    q = k / (h Mpc^-1) Theta_2.7^2 / Gamma_eff                        (28)
    T0 = L0 / (L0 + C0 q^2),  L0 = ln(2 e + 1.8 q),  C0 = 14.2 + 731 / (1 + 62.5 q)   (29)

with w_m = Omega_0 h^2, w_b = Omega_b h^2, f_b = Omega_b / Omega_0, Theta_2.7 = T_cmb / 2.7 K.

Density field (``cosmo_box``). Unit-variance white noise on the n^3 grid from
``numpy.random.default_rng(seed)`` is Fourier transformed (``numpy.fft.rfftn``: Hermitian by
construction) and multiplied by sqrt(N P(k) / V), so that <|delta_k|^2> = N^2 P(k) / V in numpy's
convention; the k = 0 mode and, for even n, the Nyquist planes are set to zero (a derivative
i k_i at the Nyquist frequency has no real counterpart). The seed fixes the field for a given
n (a different n draws a different realisation).

Lagrangian perturbation theory. With delta the linear field at a = 1, grad^2 phi1 = delta,
psi1 = -grad phi1 (Zel'dovich), and grad^2 phi2 = sum_{i>j} (phi1_ii phi1_jj - phi1_ij^2)
(Scoccimarro 1998; Crocce, Pueblas & Scoccimarro 2006), positions and peculiar velocities are

    x = q + D1 psi1 + D2 grad phi2,
    v_pec = a H [f1 D1 psi1 + f2 D2 grad phi2],

D1 = D(a), f1 = dln D / dln a from treesph.cosmology, D2 = -3/7 D1^2 Omega_m(a)^(-1/143),
f2 = 2 Omega_m(a)^(6/11) (Bouchet et al. 1995). ``lpt=1`` keeps the Zel'dovich terms only.
Velocities are returned in GADGET's convention u = v_pec / sqrt(a) (see treesph.cosmology).

Particles. Dark matter (type 1) on the grid nodes q = (i, j, k) L/n, gas (type 0, ``gas=True``)
on the staggered lattice offset by half a cell (its displacements are the same field sampled
there by a Fourier phase shift). Masses from the comoving mean matter density
rho_m = 3 H0^2 Omega_0 / (8 pi G): m_gas = (Omega_b/Omega_0) rho_m L^3 / n^3,
m_dm = (1 - Omega_b/Omega_0) rho_m L^3 / n^3 (all matter in dark matter without gas). Gas
specific internal energy (physical, as in GADGET ICs) u = k_B T / ((gamma - 1) mu m_p), with
mu by GADGET-2's rule unless given: neutral 4 / (1 + 3 X) = 1.22 for T <= 1e4 K, fully ionised
4 / (3 + 5 X) = 0.588 above, X = 0.76. Default T_init: T_cmb (1 + z) for z >= 150, adiabatic
cooling T_cmb 151 ((1 + z) / 151)^2 below (thermal decoupling at z ~ 150). Softening: 1/30 of
the mean inter-particle spacing L / n unless given. Gas ``rho`` is the mean comoving gas density
and ``h`` the support radius for n_ngb neighbours there (first guesses).

Units. Without ``units`` the generators assume GADGET's h-scaled units (1 kpc/h, 1e10 Msun/h,
1 km/s; H0 = 0.1, G = 43009 with astropy's constants); when called through ``make_ics`` they
check that G agrees with those units (to 1e-3: GADGET's own cgs constants differ by 1e-4).
Pass ``units`` (a UnitSystem) to use other units; ``h_scaled`` says whether they carry 1/h.

The Zel'dovich pancake (``zeldovich_pancake_ics``): Einstein-de Sitter, one plane wave along x
with caustic at z_c = 1, start at z_i = 100, T_i = 100 K, box 64 Mpc/h, n^3 gas particles on a
cubic lattice (cell centres), optionally dark matter on the staggered lattice, from the exact
solution in :mod:`treesph.exact.zeldovich` (gas entropy uniform: T = T_i (rho/rho_mean)^(2/3)).
"""

from __future__ import annotations

import math
import numbers
import warnings

import numpy as np

from ..cosmology import Cosmology, a_of_z
from ..exact.zeldovich import zeldovich_pancake
from ..kernels import DEFAULT_NGB, kernel_id
from ..particles import Particles
from ..units import UnitSystem
from .hydro import support_radius

__all__ = ["eisenstein_hu_nowiggle", "LinearPower", "tophat_window", "linear_density_k",
           "displacement_fields", "cosmo_box", "zeldovich_pancake_ics", "gadget_units",
           "HYDROGEN_MASSFRAC", "molecular_weight"]

HYDROGEN_MASSFRAC = 0.76  # X, primordial (GADGET-2's HYDROGEN_MASSFRAC)
T_CMB = 2.7255  # K, Fixsen (2009)
_SIGMA_R = 8.0  # Mpc/h, the sigma_8 top-hat radius

# make_ics passes G but not the units: G must equal GADGET's-unit G to this relative tolerance
# (GADGET-2's cgs constants give 43007.1, astropy's 43009.2: 5e-5 apart; another unit system
# differs by orders of magnitude).
_G_UNITS_RTOL = 1e-3

# Composite Gauss-Legendre for sigma(R): 16 nodes per panel, panels a half period pi/R of
# the window long above kR = pi and 48 logarithmic panels below (down to kR = 1e-6); the tail
# beyond kR = 1000 pi adds < 1e-15 relatively (integrand ~ k^(n_s - 6)).
_GL16_X, _GL16_W = np.polynomial.legendre.leggauss(16)


def gadget_units() -> UnitSystem:
    """GADGET's cosmological units: 1 kpc(/h), 1e10 Msun(/h), 1 km/s."""
    return UnitSystem("1 kpc", "1e10 Msun", "1 km/s")


# ----------------------------------------------------------------------------------------------
# validation helpers


def _real(name: str, x) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real) \
            or not math.isfinite(float(x)):
        raise ValueError(f"{name}: expected a finite number, got {x!r}")
    return float(x)


def _pos(name: str, x) -> float:
    val = _real(name, x)
    if not val > 0.0:
        raise ValueError(f"{name}: expected a number > 0, got {x!r}")
    return val


def _int(name: str, n, lo: int = 1) -> int:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Real) \
            or not float(n).is_integer() or n < lo:
        raise ValueError(f"{name}: expected an integer >= {lo}, got {n!r}")
    return int(n)


def _bool(name: str, x) -> bool:
    if not isinstance(x, (bool, np.bool_)):
        raise ValueError(f"{name}: expected true or false, got {x!r}")
    return bool(x)


def _seed(name: str, seed):
    if isinstance(seed, (bool, np.bool_)) or not (seed is None
                                                  or isinstance(seed, numbers.Integral)):
        raise ValueError(f"{name}: expected an integer, got {seed!r}")
    return np.random.default_rng(seed)


def _units(where: str, units, G):
    """(UnitSystem, G in code units), checking a G given by make_ics against the units."""
    if units is None:
        units = gadget_units()
        rtol, hint = _G_UNITS_RTOL, (" (without `units` the generator assumes GADGET's units "
                                     "1 kpc/h, 1e10 Msun/h, 1 km/s; call it from Python with "
                                     "units=... for others)")
    else:
        if not isinstance(units, UnitSystem) or units.is_dimensionless:
            raise ValueError(f"{where} units: expected a UnitSystem with physical units, "
                             f"got {units!r}")
        rtol, hint = 1e-10, ""
    if G is not None:
        G = _pos(f"{where} G", G)
        if abs(G - units.G) > rtol * units.G:
            raise ValueError(f"{where}: G = {G!r} does not match the units' G = {units.G!r}"
                             + hint)
    return units, units.G


def _length_in_mpch(units: UnitSystem, hubble_param: float, h_scaled: bool) -> float:
    """One code length unit in Mpc/h."""
    import astropy.units as u

    mpc = float((1.0 * units.unit_length).to_value(u.Mpc))
    return mpc if h_scaled else mpc * hubble_param


def _scale_factor(where: str, a_start, z_start, default_z: float) -> float:
    if a_start is not None and z_start is not None:
        a1 = _pos(f"{where} a_start", a_start)
        a2 = a_of_z(_real(f"{where} z_start", z_start))
        if abs(a1 - a2) > 1e-12 * a1:
            raise ValueError(f"{where}: a_start = {a_start!r} and z_start = {z_start!r} "
                             "disagree; give one of them")
        return a1
    if a_start is not None:
        a = _pos(f"{where} a_start", a_start)
    elif z_start is not None:
        z = _real(f"{where} z_start", z_start)
        if not z > -1.0:
            raise ValueError(f"{where} z_start: expected z > -1, got {z_start!r}")
        a = 1.0 / (1.0 + z)
    else:
        a = 1.0 / (1.0 + default_z)
    if not a < 1.0:
        raise ValueError(f"{where}: the start must lie in the past (a < 1, z > 0), got a = {a!r}")
    return a


def molecular_weight(T: float, mu=None) -> float:
    """mu: as given, else GADGET-2's rule (neutral below 1e4 K, fully ionised above)."""
    if mu is not None:
        return _pos("mu", mu)
    X = HYDROGEN_MASSFRAC
    return 4.0 / (8.0 - 5.0 * (1.0 - X)) if T > 1.0e4 else 4.0 / (1.0 + 3.0 * X)


def _u_of_T(units: UnitSystem, T: float, mu: float, gamma: float) -> float:
    """Specific internal energy k_B T / ((gamma - 1) mu m_p) in code units."""
    import astropy.constants as const
    import astropy.units as u

    q = const.k_B * (T * u.K) / ((gamma - 1.0) * mu * const.m_p)
    return float(units.to_code(q.to(u.cm ** 2 / u.s ** 2), "specific_energy"))


def _softening(where: str, softening, spacing: float) -> float:
    if softening is None:
        return spacing / 30.0
    val = _real(f"{where} softening", softening)
    if val < 0.0:
        raise ValueError(f"{where} softening: expected a number >= 0, got {softening!r}")
    return val


def _ngb(where: str, kernel) -> float:
    try:
        kernel_id(kernel)
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"{where} kernel: unknown kernel {kernel!r}; known: "
                         f"{', '.join(DEFAULT_NGB)}") from None
    return DEFAULT_NGB[kernel]


def _wrap(x: np.ndarray, box: float) -> np.ndarray:
    """Positions into [0, box) (np.mod can return box itself for tiny negative x)."""
    x = np.mod(x, box)
    return np.where(x >= box, x - box, x)


# ----------------------------------------------------------------------------------------------
# power spectrum


def eisenstein_hu_nowiggle(k, *, omega0: float, hubble_param: float, omega_baryon: float,
                           T_cmb: float = T_CMB):
    """Eisenstein & Hu (1998) no-wiggle transfer function T(k), k in h/Mpc; T(0) = 1."""
    om = _pos("eisenstein_hu_nowiggle omega0", omega0)
    h = _pos("eisenstein_hu_nowiggle hubble_param", hubble_param)
    ob = _real("eisenstein_hu_nowiggle omega_baryon", omega_baryon)
    if not 0.0 <= ob <= om:
        raise ValueError(f"eisenstein_hu_nowiggle omega_baryon: expected 0 <= omega_baryon <= "
                         f"omega0 = {om!r}, got {omega_baryon!r}")
    theta = _pos("eisenstein_hu_nowiggle T_cmb", T_cmb) / 2.7
    kk = np.asarray(k, dtype=np.float64)
    if kk.size and not (np.all(np.isfinite(kk)) and np.all(kk >= 0.0)):
        raise ValueError("eisenstein_hu_nowiggle k: expected finite wavenumbers >= 0")
    wm, wb, fb = om * h * h, ob * h * h, ob / om
    s = 44.5 * math.log(9.83 / wm) / math.sqrt(1.0 + 10.0 * wb ** 0.75)  # Mpc
    alpha = 1.0 - 0.328 * math.log(431.0 * wm) * fb + 0.38 * math.log(22.3 * wm) * fb * fb
    gamma_eff = om * h * (alpha + (1.0 - alpha) / (1.0 + (0.43 * kk * h * s) ** 4))
    q = kk * theta * theta / gamma_eff
    L0 = np.log(2.0 * math.e + 1.8 * q)
    C0 = 14.2 + 731.0 / (1.0 + 62.5 * q)
    T = L0 / (L0 + C0 * q * q)
    return float(T) if T.ndim == 0 else T


def tophat_window(x):
    """W(x) = 3 (sin x - x cos x) / x^3 (series below x = 1e-3), W(0) = 1."""
    x = np.asarray(x, dtype=np.float64)
    small = np.abs(x) < 1e-3
    xs = np.where(small, 1.0, x)
    w = 3.0 * (np.sin(xs) - xs * np.cos(xs)) / xs ** 3
    x2 = x * x
    return np.where(small, 1.0 - x2 / 10.0 + x2 * x2 / 280.0, w)


class LinearPower:
    """The linear matter power spectrum at a = 1, P(k) in (Mpc/h)^3 with k in h/Mpc.

    P(k) = A k^n_s T_EH(k)^2 with A fixed by sigma(8 Mpc/h) = sigma8. Scale to another epoch
    with D(a)^2. ``omega_baryon`` = 0 gives the baryon-free shape (Gamma = Omega_0 h).
    """

    def __init__(self, cosmo: Cosmology, sigma8: float = 0.8, n_s: float = 0.96,
                 T_cmb: float = T_CMB):
        if not isinstance(cosmo, Cosmology):
            raise ValueError(f"LinearPower cosmo: expected a Cosmology, got {cosmo!r}")
        self.cosmo = cosmo
        self.sigma8 = _pos("LinearPower sigma8", sigma8)
        self.n_s = _real("LinearPower n_s", n_s)
        self.T_cmb = _pos("LinearPower T_cmb", T_cmb)
        self.amplitude = 1.0
        self.amplitude = self.sigma8 ** 2 / self.sigma(_SIGMA_R) ** 2

    def transfer(self, k):
        return eisenstein_hu_nowiggle(k, omega0=self.cosmo.omega0,
                                      hubble_param=self.cosmo.hubble_param,
                                      omega_baryon=self.cosmo.omega_baryon, T_cmb=self.T_cmb)

    def __call__(self, k):
        """P(k) at a = 1; P(0) = 0."""
        kk = np.asarray(k, dtype=np.float64)
        if kk.size and not (np.all(np.isfinite(kk)) and np.all(kk >= 0.0)):
            raise ValueError("LinearPower k: expected finite wavenumbers >= 0")
        safe = np.where(kk > 0.0, kk, 1.0)
        p = np.where(kk > 0.0, self.amplitude * safe ** self.n_s
                     * np.asarray(self.transfer(safe)) ** 2, 0.0)
        return float(p) if p.ndim == 0 else p

    def sigma(self, R: float) -> float:
        """rms linear overdensity in a top-hat sphere of radius R (Mpc/h), at a = 1."""
        R = _pos("LinearPower.sigma R", R)
        # log panels from kR = 1e-6 to pi, then half-period panels up to kR = 1000 pi
        edges = np.linspace(math.log(1e-6), math.log(math.pi), 49)
        lo, hi = edges[:-1, None], edges[1:, None]
        lnx = 0.5 * (hi - lo) * _GL16_X[None, :] + 0.5 * (hi + lo)
        wlog = (0.5 * (hi - lo) * _GL16_W[None, :]).ravel()
        x_log = np.exp(lnx).ravel()
        j = np.arange(1, 1000)[:, None]
        x_lin = ((j + 0.5) * math.pi + 0.5 * math.pi * _GL16_X[None, :]).ravel()
        w_lin = np.broadcast_to(0.5 * math.pi * _GL16_W[None, :], (j.size, 16)).ravel()
        x = np.concatenate([x_log, x_lin])  # x = k R
        w = np.concatenate([wlog * x_log, w_lin])  # dx = x dln x on the log panels
        k = x / R
        integrand = k * k * self(k) * tophat_window(x) ** 2 / (2.0 * math.pi ** 2) / R
        return math.sqrt(float(np.sum(w * integrand)))


# ----------------------------------------------------------------------------------------------
# Gaussian field and LPT displacements


def _kgrid(n: int, box: float):
    k1 = 2.0 * math.pi / box * np.fft.fftfreq(n, d=1.0 / n)
    kz = 2.0 * math.pi / box * np.fft.rfftfreq(n, d=1.0 / n)
    return k1[:, None, None], k1[None, :, None], kz[None, None, :]


def _zero_nyquist(fk: np.ndarray, n: int) -> None:
    fk[0, 0, 0] = 0.0
    if n % 2 == 0:
        fk[n // 2, :, :] = 0.0
        fk[:, n // 2, :] = 0.0
        fk[:, :, n // 2] = 0.0


def linear_density_k(n, box_mpch, power, seed=0) -> np.ndarray:
    """Fourier coefficients (numpy rfftn convention, shape (n, n, n//2 + 1)) of a Gaussian
    random field with power spectrum ``power(k)`` ((Mpc/h)^3, k in h/Mpc) in a periodic box of
    side ``box_mpch`` Mpc/h: <|delta_k|^2> = n^6 P(k) / V; k = 0 and Nyquist modes are zero."""
    n = _int("linear_density_k n", n, 2)
    box_mpch = _pos("linear_density_k box_mpch", box_mpch)
    if not callable(power):
        raise ValueError(f"linear_density_k power: expected a callable P(k), got {power!r}")
    rng = _seed("linear_density_k seed", seed)
    white = rng.standard_normal((n, n, n))
    fk = np.fft.rfftn(white)
    kx, ky, kz = _kgrid(n, box_mpch)
    k = np.sqrt(kx * kx + ky * ky + kz * kz)
    pk = np.asarray(power(k), dtype=np.float64)
    if pk.shape != k.shape or not (np.all(np.isfinite(pk)) and np.all(pk >= 0.0)):
        raise ValueError("linear_density_k power: P(k) must return finite values >= 0 of the "
                         "shape of k")
    fk *= np.sqrt(n ** 3 * pk / box_mpch ** 3)
    _zero_nyquist(fk, n)
    return fk


def displacement_fields(delta_k, box, lpt=1, shift=0.0):
    """LPT displacement fields of the linear density ``delta_k`` (rfftn coefficients at a = 1).

    Returns (psi1, psi2), arrays of shape (3, n, n, n) in the units of ``box``, sampled at the
    lattice q = (i + shift, j + shift, k + shift) box / n: psi1 = -grad phi1 (grad^2 phi1 =
    delta) and, for lpt = 2, psi2 = grad phi2 with grad^2 phi2 = sum_{i>j} (phi1_ii phi1_jj -
    phi1_ij^2) (else None). Positions are x = q + D1 psi1 + D2 psi2.
    """
    delta_k = np.asarray(delta_k)
    if delta_k.ndim != 3 or delta_k.shape[0] != delta_k.shape[1] or \
            delta_k.shape[2] != delta_k.shape[0] // 2 + 1:
        raise ValueError(f"displacement_fields delta_k: expected rfftn coefficients of shape "
                         f"(n, n, n//2 + 1), got {delta_k.shape}")
    n = delta_k.shape[0]
    box = _pos("displacement_fields box", box)
    if lpt not in (1, 2) or isinstance(lpt, bool):
        raise ValueError(f"displacement_fields lpt: expected 1 or 2, got {lpt!r}")
    shift = _real("displacement_fields shift", shift)
    kx, ky, kz = _kgrid(n, box)
    kv = (kx, ky, kz)
    k2 = kx * kx + ky * ky + kz * kz
    k2[0, 0, 0] = 1.0  # delta_k = 0 there
    dk = np.array(delta_k, dtype=np.complex128)
    _zero_nyquist(dk, n)
    phase = 1.0
    if shift != 0.0:
        d = shift * box / n
        phase = np.exp(1j * (kx + ky + kz) * d)
    shape = (n, n, n)
    psi1 = np.empty((3, n, n, n))
    for i in range(3):
        psi1[i] = np.fft.irfftn(1j * kv[i] * dk / k2 * phase, s=shape, axes=(0, 1, 2))
    if lpt == 1:
        return psi1, None
    # second derivatives of phi1 on the grid nodes: phi1_ij -> k_i k_j delta_k / k^2
    d2 = {}
    for i in range(3):
        for j in range(i, 3):
            d2[i, j] = np.fft.irfftn(kv[i] * kv[j] * dk / k2, s=shape, axes=(0, 1, 2))
    source = (d2[0, 0] * d2[1, 1] + d2[0, 0] * d2[2, 2] + d2[1, 1] * d2[2, 2]
              - d2[0, 1] ** 2 - d2[0, 2] ** 2 - d2[1, 2] ** 2)
    del d2
    sk = np.fft.rfftn(source)
    _zero_nyquist(sk, n)
    phi2k = -sk / k2
    psi2 = np.empty((3, n, n, n))
    for i in range(3):
        psi2[i] = np.fft.irfftn(1j * kv[i] * phi2k * phase, s=shape, axes=(0, 1, 2))
    return psi1, psi2


# ----------------------------------------------------------------------------------------------
# the cosmological box


def _lattice(n: int, spacing: float, shift: float) -> np.ndarray:
    g = (np.arange(n) + shift) * spacing
    qx, qy, qz = np.meshgrid(g, g, g, indexing="ij")
    return np.stack([qx.ravel(), qy.ravel(), qz.ravel()], axis=1)


def _flat(field: np.ndarray) -> np.ndarray:
    """(3, n, n, n) -> (n^3, 3) in the lattice order of :func:`_lattice`."""
    return np.ascontiguousarray(field.reshape(3, -1).T)


def _default_T(a: float, T_cmb: float) -> float:
    z = 1.0 / a - 1.0
    return T_cmb * (1.0 + z) if z >= 150.0 else T_cmb * 151.0 * ((1.0 + z) / 151.0) ** 2


def cosmo_box(n=32, *, box=None, a_start=None, z_start=None, sigma8=0.8, n_s=0.96,
              omega0=0.3, omega_lambda=0.7, hubble_param=0.7, omega_baryon=0.045, gas=False,
              T_init=None, mu=None, gamma=5.0 / 3.0, lpt=2, seed=0, softening=None,
              kernel="cubic", T_cmb=T_CMB, h_scaled=True, units=None, G=None) -> Particles:
    """Cosmological initial conditions in a periodic box (see the module docstring).

    Parameters
    ----------
    n : particles per dimension (n^3 dark matter, and n^3 gas with ``gas``), >= 2.
    box : box side in code units (default 100 Mpc/h in ``units``).
    a_start / z_start : the starting epoch (one of them; default z = 49).
    sigma8, n_s : normalisation and spectral index of the z = 0 linear spectrum.
    omega0, omega_lambda, hubble_param, omega_baryon : the cosmology (omega_baryon enters the
        Eisenstein-Hu shape and, with gas, the gas fraction).
    gas : add SPH gas particles (type 0) on the staggered lattice; needs omega_baryon > 0.
    T_init, mu, gamma : gas temperature (K; default see module docstring), mean molecular
        weight (default GADGET-2's rule), adiabatic index.
    lpt : 1 (Zel'dovich) or 2 (2LPT, default).
    seed : random seed. softening : default 1/30 of the mean spacing box / n.
    kernel : SPH kernel name for the first smoothing-length guess.
    h_scaled : the units carry 1/h (GADGET's convention, default).
    units : a UnitSystem (default GADGET's 1 kpc, 1e10 Msun, 1 km/s); G : checked against it.

    Velocities are GADGET's u = v_pec / sqrt(a_start) (treesph.cosmology); gas ``u`` is the
    physical specific internal energy at a_start.
    """
    where = "cosmo_box"
    n = _int(f"{where} n", n, 2)
    units, G = _units(where, units, G)
    h_scaled = _bool(f"{where} h_scaled", h_scaled)
    gas = _bool(f"{where} gas", gas)
    if lpt not in (1, 2) or isinstance(lpt, bool):
        raise ValueError(f"{where} lpt: expected 1 or 2, got {lpt!r}")
    a = _scale_factor(where, a_start, z_start, 49.0)
    cosmo = Cosmology.from_units(units, omega0, omega_lambda, hubble_param, omega_baryon,
                                 h_scaled=h_scaled)
    if gas and not cosmo.omega_baryon > 0.0:
        raise ValueError(f"{where}: gas = true needs omega_baryon > 0, got {omega_baryon!r}")
    ell = _length_in_mpch(units, cosmo.hubble_param, h_scaled)
    box = 100.0 / ell if box is None else _pos(f"{where} box", box)
    gamma = _pos(f"{where} gamma", gamma)
    if gas and not gamma > 1.0:
        raise ValueError(f"{where} gamma: expected gamma > 1, got {gamma!r}")
    spacing = box / n
    soft = _softening(where, softening, spacing)
    n_ngb = _ngb(where, kernel)
    power = LinearPower(cosmo, sigma8, n_s, T_cmb)

    delta_k = linear_density_k(n, box * ell, power, seed)
    D1 = float(cosmo.growth_factor(a))
    f1 = float(cosmo.growth_rate(a))
    H = float(cosmo.hubble(a))
    om_a = float(cosmo.omega_m(a))
    D2 = -3.0 / 7.0 * D1 * D1 * om_a ** (-1.0 / 143.0)
    f2 = 2.0 * om_a ** (6.0 / 11.0)

    def particles_at(shift):
        psi1, psi2 = displacement_fields(delta_k, box, lpt, shift)
        disp = D1 * psi1
        vel = f1 * D1 * psi1
        if psi2 is not None:
            disp += D2 * psi2
            vel += f2 * D2 * psi2
        vel *= a * H / math.sqrt(a)  # v_pec = a H (...); GADGET u = v_pec / sqrt(a)
        q = _lattice(n, spacing, shift)
        return q, _flat(disp), _flat(vel)

    q_dm, d_dm, v_dm = particles_at(0.0)
    big = float(np.max(np.abs(d_dm))) if d_dm.size else 0.0
    if big > spacing:
        warnings.warn(f"cosmo_box: the largest displacement ({big:.3g}) exceeds the mean "
                      f"spacing ({spacing:.3g}) at a_start = {a:.4g}: particles have crossed; "
                      "start earlier", stacklevel=2)
    rho_m = cosmo.mean_matter_density(G)
    n3 = n ** 3
    fb = cosmo.omega_baryon / cosmo.omega0 if gas else 0.0
    m_dm = (1.0 - fb) * rho_m * box ** 3 / n3
    pos = [_wrap(q_dm + d_dm, box)]
    vel = [v_dm]
    mass = [np.full(n3, m_dm)]
    ptype = [np.ones(n3, dtype=np.int8)]
    ids = [np.arange(1, n3 + 1, dtype=np.uint64)]
    u_arr = [np.zeros(n3)]
    rho = [np.zeros(n3)]
    hsml = [np.zeros(n3)]
    if gas:
        q_g, d_g, v_g = particles_at(0.5)
        m_gas = fb * rho_m * box ** 3 / n3
        rho_gas = fb * rho_m
        T = _default_T(a, power.T_cmb) if T_init is None else _pos(f"{where} T_init", T_init)
        u_gas = _u_of_T(units, T, molecular_weight(T, mu), gamma)
        # GADGET's order: gas first
        pos.insert(0, _wrap(q_g + d_g, box))
        vel.insert(0, v_g)
        mass.insert(0, np.full(n3, m_gas))
        ptype.insert(0, np.zeros(n3, dtype=np.int8))
        ids.insert(0, np.arange(n3 + 1, 2 * n3 + 1, dtype=np.uint64))
        u_arr.insert(0, np.full(n3, u_gas))
        rho.insert(0, np.full(n3, rho_gas))
        hsml.insert(0, np.full(n3, float(support_radius(m_gas, rho_gas, n_ngb))))
    return Particles(pos=np.concatenate(pos), vel=np.concatenate(vel),
                     mass=np.concatenate(mass), ids=np.concatenate(ids),
                     ptype=np.concatenate(ptype), softening=soft, u=np.concatenate(u_arr),
                     rho=np.concatenate(rho), h=np.concatenate(hsml))


# ----------------------------------------------------------------------------------------------
# the Zel'dovich pancake


def zeldovich_pancake_ics(n=32, *, box=None, z_caustic=1.0, z_init=100.0, T_init=100.0,
                          mu=None, gamma=5.0 / 3.0, dark_matter=False, omega_baryon=None,
                          hubble_param=1.0, softening=None, kernel="cubic", h_scaled=True,
                          units=None, G=None) -> Particles:
    """The Zel'dovich pancake at z_init (Einstein-de Sitter; see treesph.exact.zeldovich).

    Parameters
    ----------
    n : particles per dimension (n^3 gas; n^3 dark matter with ``dark_matter``), >= 2.
    box : box side = wavelength, code units (default 64 Mpc/h in ``units``).
    z_caustic, z_init : caustic and starting redshifts (z_init > z_caustic).
    T_init : temperature of mean-density gas at z_init, K (entropy uniform).
    mu, gamma : mean molecular weight (default GADGET-2's rule), adiabatic index.
    dark_matter : add dark matter (type 1) on the staggered lattice, same displacement field.
    omega_baryon : gas fraction of Omega_0 = 1 (default 1 without dark matter; required with).
    hubble_param : h, used only when ``h_scaled`` is false (H0 = 100 h km/s/Mpc literally).
    softening : default 1/30 of the spacing. units, G : as for :func:`cosmo_box`.

    Gas sits at x(q, a_i) of the cell-centred lattice q = (i + 1/2) L / n along x; the pancake's
    mid-plane is x = L/2. Velocities are GADGET's u = v_pec / sqrt(a_i).
    """
    where = "zeldovich_pancake"
    n = _int(f"{where} n", n, 2)
    units, G = _units(where, units, G)
    h_scaled = _bool(f"{where} h_scaled", h_scaled)
    dark_matter = _bool(f"{where} dark_matter", dark_matter)
    z_c = _real(f"{where} z_caustic", z_caustic)
    z_i = _real(f"{where} z_init", z_init)
    if not (z_c > -1.0 and z_i > z_c):
        raise ValueError(f"{where}: expected z_init > z_caustic > -1, got z_init = "
                         f"{z_init!r}, z_caustic = {z_caustic!r}")
    a_c, a_i = 1.0 / (1.0 + z_c), 1.0 / (1.0 + z_i)
    if omega_baryon is None:
        if dark_matter:
            raise ValueError(f"{where}: dark_matter = true needs omega_baryon (the gas share "
                             "of Omega_0 = 1, 0 < omega_baryon < 1)")
        omega_baryon = 1.0
    ob = _real(f"{where} omega_baryon", omega_baryon)
    if not (0.0 < ob < 1.0 if dark_matter else ob == 1.0):
        raise ValueError(f"{where} omega_baryon: expected 0 < omega_baryon < 1 with dark "
                         f"matter, 1 (or None) without, got {omega_baryon!r}")
    cosmo = Cosmology.from_units(units, 1.0, 0.0, hubble_param, ob, h_scaled=h_scaled)
    ell = _length_in_mpch(units, cosmo.hubble_param, h_scaled)
    box = 64.0 / ell if box is None else _pos(f"{where} box", box)
    T_init = _pos(f"{where} T_init", T_init)
    gamma = _pos(f"{where} gamma", gamma)
    if not gamma > 1.0:
        raise ValueError(f"{where} gamma: expected gamma > 1, got {gamma!r}")
    spacing = box / n
    soft = _softening(where, softening, spacing)
    n_ngb = _ngb(where, kernel)
    u_init = _u_of_T(units, T_init, molecular_weight(T_init, mu), gamma)
    rho_m = cosmo.mean_matter_density(G)
    n3 = n ** 3

    def plane(shift, rho_mean):
        q = _lattice(n, spacing, shift)
        sol = zeldovich_pancake(q[:, 0], a_i, box=box, a_caustic=a_c, hubble0=cosmo.hubble0,
                                T_init=T_init, a_init=a_i, gamma=gamma, u_init=u_init,
                                rho_mean=rho_mean)
        pos = q.copy()
        pos[:, 0] = sol.x
        vel = np.zeros_like(pos)
        vel[:, 0] = sol.vel_gadget
        return _wrap(pos, box), vel, sol

    fb = ob
    pos_g, vel_g, sol = plane(0.5, fb * rho_m)
    m_gas = fb * rho_m * box ** 3 / n3
    parts = dict(pos=[pos_g], vel=[vel_g], mass=[np.full(n3, m_gas)],
                 ptype=[np.zeros(n3, dtype=np.int8)], ids=[np.arange(1, n3 + 1, dtype=np.uint64)],
                 u=[sol.u], rho=[sol.rho], h=[support_radius(m_gas, sol.rho, n_ngb)])
    if dark_matter:
        pos_d, vel_d, _ = plane(0.0, (1.0 - fb) * rho_m)
        parts["pos"].append(pos_d)
        parts["vel"].append(vel_d)
        parts["mass"].append(np.full(n3, (1.0 - fb) * rho_m * box ** 3 / n3))
        parts["ptype"].append(np.ones(n3, dtype=np.int8))
        parts["ids"].append(np.arange(n3 + 1, 2 * n3 + 1, dtype=np.uint64))
        for key in ("u", "rho", "h"):
            parts[key].append(np.zeros(n3))
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return Particles(softening=soft, **cat)


# ----------------------------------------------------------------------------------------------
# registration with make_ics (the package imports this module at its end)

from . import register_ics  # noqa: E402  (treesph.ics defines it before importing us)

_COSMO = {"omega0": None, "omega_lambda": None, "hubble_param": None, "omega_baryon": None,
          "h_scaled": None}
register_ics("cosmo_box", cosmo_box,
             {"n": None, "box": "length", "a_start": None, "z_start": None, "sigma8": None,
              "n_s": None, "gas": None, "T_init": None, "mu": None, "gamma": None, "lpt": None,
              "softening": "length", "kernel": None, "T_cmb": None, **_COSMO}, uses_G=True,
             uses_units=True)
register_ics("zeldovich_pancake", zeldovich_pancake_ics,
             {"n": None, "box": "length", "z_caustic": None, "z_init": None, "T_init": None,
              "mu": None, "gamma": None, "dark_matter": None, "omega_baryon": None,
              "hubble_param": None, "softening": "length", "kernel": None, "h_scaled": None},
             seeded=False, uses_G=True, uses_units=True)
