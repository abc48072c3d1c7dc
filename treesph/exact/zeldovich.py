"""The Zel'dovich pancake: a single plane-wave perturbation, exact until the first caustic.

Zel'dovich (1970, A&A 5, 84); the cosmological SPH/mesh test of Bryan et al. (1995, CoPhC 89,
149), Springel (2010, MNRAS 401, 791, sec. 8.4 "Zel'dovich pancake") and SWIFT's
ZeldovichPancake example. In a plane-symmetric flow the Zel'dovich approximation is the exact
solution of the pressureless equations until shell crossing. With Lagrangian coordinate q
measured from the pancake's mid-plane x_c (q - x_c in [-L/2, L/2)), k = 2 pi / L and
s(a) = D(a) / D(a_c):

    x(q, a)      = q - s(a) sin(k (q - x_c)) / k                          (comoving)
    dx/dt        = -s f H sin(k (q - x_c)) / k,   f = dln D / dln a
    v_pec        = a dx/dt,   GADGET u = v_pec / sqrt(a),   p = a^2 dx/dt
    rho / rho_mean = (dx/dq)^-1 = 1 / (1 - s cos(k (q - x_c)))

The caustic (infinite density at q = x_c) forms at a = a_c; beyond it the map q -> x is
multivalued and the solution is refused. Einstein-de Sitter (the standard test): D = a, f = 1,
H = H0 a^(-3/2), so v_pec = -H0 a^(1/2) / a_c sin(k q) / k and u = -H0 / a_c sin(k q) / k is
constant in time.

Gas. The pressure of the cold gas (T_i = 100 K at z = 100 in the standard set-up) is neglected
in the dynamics (its sound crossing time of the box is ~1e3 Hubble times), and the gas is
adiabatic: T ∝ rho_phys^(gamma - 1) with rho_phys = rho_comoving / a^3, so along a fluid element

    T(q, a) = T_i (a_i / a)^(3 (gamma - 1)) (rho(q, a) / rho_mean)^(gamma - 1),

i.e. (a_i/a)^2 (rho/rho_mean)^(2/3) for gamma = 5/3. T_i is the temperature at a_i of gas at
the mean density: the entropy is uniform (the set-up of SWIFT's example, where the initial
T = T_i (rho_i / rho_mean)^(2/3) itself varies by the ~1 % initial perturbation). The specific
internal energy scales the same way.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["PancakeSolution", "zeldovich_pancake", "pancake_lagrangian"]

# Newton on q for the inverse map: stop at |dq| <= this times the box (1e-14: a few ulps of L,
# the round-off floor of q - s sin(kq)/k itself).
_NEWTON_TOL = 1e-14
_NEWTON_MAX = 100


@dataclass(frozen=True)
class PancakeSolution:
    """The exact pancake at scale factor ``a`` (arrays of the shape of the input coordinate).

    q, x : Lagrangian and comoving Eulerian position along the wave (box coordinates, [0, L)).
    v_pec : peculiar velocity a dx/dt; vel_gadget : GADGET's u = v_pec / sqrt(a);
    momentum : canonical p = a^2 dx/dt.
    density_ratio : rho / rho_mean; rho : rho_mean * density_ratio (comoving).
    T : temperature (same units as T_init); u : specific internal energy (None unless u_init).
    s : D(a) / D(a_c).
    """

    a: float
    q: np.ndarray
    x: np.ndarray
    v_pec: np.ndarray
    vel_gadget: np.ndarray
    momentum: np.ndarray
    density_ratio: np.ndarray
    rho: np.ndarray
    T: np.ndarray
    u: np.ndarray | None
    s: float


def _positive(name: str, x) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        raise ValueError(f"{name}: expected a number > 0, got {x!r}")
    val = float(x)
    if not (math.isfinite(val) and val > 0.0):
        raise ValueError(f"{name}: expected a finite number > 0, got {x!r}")
    return val


def _background(where, a, a_caustic, hubble0, cosmology):
    """(s = D/D_c, f, H) at a, for EdS (cosmology None) or a treesph Cosmology."""
    if cosmology is None:
        h0 = 0.1 if hubble0 is None else _positive(f"{where} hubble0", hubble0)
        return a / a_caustic, 1.0, h0 * a ** -1.5
    from ..cosmology import Cosmology

    if not isinstance(cosmology, Cosmology):
        raise ValueError(f"{where} cosmology: expected a treesph.cosmology.Cosmology or None, "
                         f"got {cosmology!r}")
    if hubble0 is not None and abs(float(hubble0) - cosmology.hubble0) > \
            1e-12 * cosmology.hubble0:
        raise ValueError(f"{where}: hubble0 = {hubble0!r} differs from cosmology.hubble0 = "
                         f"{cosmology.hubble0!r}; give one of them")
    d = cosmology.growth_factor(np.array([a, a_caustic]))
    return float(d[0] / d[1]), float(cosmology.growth_rate(a)), float(cosmology.hubble(a))


def _setup(where, a, box, a_caustic, centre):
    a = _positive(f"{where} a", a)
    box = _positive(f"{where} box", box)
    a_caustic = _positive(f"{where} a_caustic", a_caustic)
    if not a < a_caustic:
        raise ValueError(f"{where}: a = {a!r} >= a_caustic = {a_caustic!r}; the pancake's "
                         "caustic has formed and the Zel'dovich solution is multivalued there")
    if centre is None:
        centre = 0.5 * box
    elif isinstance(centre, (bool, np.bool_)) or not isinstance(centre, numbers.Real) or \
            not math.isfinite(float(centre)):
        raise ValueError(f"{where} centre: expected a finite number or None, got {centre!r}")
    return a, box, a_caustic, float(centre)


def _wrap_rel(y, box):
    """y (relative to the mid-plane) into [-L/2, L/2)."""
    return y - box * np.floor(y / box + 0.5)


def _coords(where, values):
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected positions (number or array), got "
                         f"{values!r}") from None
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: positions must be finite")
    return arr


def _lagrangian(x, s, box, centre):
    """Invert x = q - s sin(k(q - c))/k (box coordinates) by safeguarded Newton."""
    k = 2.0 * math.pi / box
    y = _wrap_rel(x - centre, box)  # target, relative, in [-L/2, L/2)
    lo = np.full(y.shape, -0.5 * box)  # g(lo) = lo - y <= 0, g(hi) = hi - y >= 0
    hi = np.full(y.shape, 0.5 * box)
    r = y.copy()  # q - c
    for _ in range(_NEWTON_MAX):
        g = r - s * np.sin(k * r) / k - y
        lo = np.where(g <= 0.0, r, lo)
        hi = np.where(g >= 0.0, r, hi)
        dg = 1.0 - s * np.cos(k * r)  # >= 1 - s > 0: the map is monotonic before the caustic
        step = g / dg
        new = r - step
        out = (new <= lo) | (new >= hi)
        new = np.where(out, 0.5 * (lo + hi), new)  # bisect when Newton leaves the bracket
        done = np.abs(new - r) <= _NEWTON_TOL * box
        r = new
        if np.all(done):
            break
    else:
        raise RuntimeError("pancake_lagrangian: Newton did not converge (bug)")
    return x + (r - y)  # q in the periodic image of x (q - x = r - y is the displacement)


def pancake_lagrangian(x, a, *, box, a_caustic, centre=None, hubble0=None, cosmology=None):
    """Lagrangian coordinate q of the fluid element at comoving position x at scale factor a.

    Solves x = q - s sin(k (q - x_c)) / k (monotonic in q for a < a_caustic) by Newton's
    method, safeguarded by bisection; converged to 1e-14 of the box. Any periodic image of x
    is accepted; q is returned in the same image (x - q is the displacement, |x - q| < L/(2 pi)).
    """
    where = "pancake_lagrangian"
    a, box, a_caustic, centre = _setup(where, a, box, a_caustic, centre)
    s, _f, _h = _background(where, a, a_caustic, hubble0, cosmology)
    xx = _coords(f"{where} x", x)
    q = _lagrangian(xx, s, box, centre)
    return float(q) if q.ndim == 0 else q


def zeldovich_pancake(q, a, *, box, a_caustic, hubble0=None, T_init=100.0, a_init=1.0 / 101.0,
                      gamma=5.0 / 3.0, centre=None, cosmology=None, coordinate="lagrangian",
                      u_init=None, rho_mean=1.0) -> PancakeSolution:
    """The exact Zel'dovich pancake at scale factor ``a`` < ``a_caustic``.

    Parameters
    ----------
    q : positions along the wave (box coordinates): Lagrangian (default) or, with
        ``coordinate="eulerian"``, comoving Eulerian x (inverted with
        :func:`pancake_lagrangian`, for plotting at particle positions).
    a : scale factor, 0 < a < a_caustic.
    box : box side L = the wavelength (code length units).
    a_caustic : scale factor of caustic formation (1/(1 + z_c); z_c = 1 in the standard test).
    hubble0 : H0 in code units (default 0.1, GADGET's h-scaled units) for the Einstein-de
        Sitter background; with ``cosmology`` (a treesph Cosmology) that background is used
        instead (D, f and H from it; the 1D Zel'dovich solution is exact for any D).
    T_init, a_init : temperature of mean-density gas at a_init (default 100 K at z = 100).
    gamma : adiabatic index.
    centre : the pancake's mid-plane x_c (default box / 2).
    u_init : specific internal energy of mean-density gas at a_init (optional).
    rho_mean : comoving mean density, for ``rho`` (default 1: rho = rho / rho_mean).
    """
    where = "zeldovich_pancake"
    a, box, a_caustic, centre = _setup(where, a, box, a_caustic, centre)
    T_init = _positive(f"{where} T_init", T_init)
    a_init = _positive(f"{where} a_init", a_init)
    rho_mean = _positive(f"{where} rho_mean", rho_mean)
    gamma = _positive(f"{where} gamma", gamma)
    if not gamma > 1.0:
        raise ValueError(f"{where} gamma: expected gamma > 1, got {gamma!r}")
    if u_init is not None:
        u_init = _positive(f"{where} u_init", u_init)
    if coordinate not in ("lagrangian", "eulerian"):
        raise ValueError(f"{where} coordinate: expected 'lagrangian' or 'eulerian', "
                         f"got {coordinate!r}")
    s, f, H = _background(where, a, a_caustic, hubble0, cosmology)
    arr = _coords(f"{where} q", q)
    if coordinate == "eulerian":
        qq = _lagrangian(arr, s, box, centre)
    else:
        qq = arr
    k = 2.0 * math.pi / box
    r = qq - centre
    sin, cos = np.sin(k * r), np.cos(k * r)
    x = qq - s * sin / k
    dxdt = -s * f * H * sin / k
    ratio = 1.0 / (1.0 - s * cos)
    adiabat = (a_init / a) ** (3.0 * (gamma - 1.0)) * ratio ** (gamma - 1.0)
    return PancakeSolution(
        a=a, q=qq, x=x, v_pec=a * dxdt, vel_gadget=math.sqrt(a) * dxdt,
        momentum=a * a * dxdt, density_ratio=ratio, rho=rho_mean * ratio,
        T=T_init * adiabat, u=None if u_init is None else u_init * adiabat, s=s)
