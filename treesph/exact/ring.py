"""The spreading viscous ring: the Green's function for constant nu and a 1D solver for any nu(R).

A thin Keplerian disc of surface density Sigma(R, t) and kinematic viscosity nu evolves by
(Lynden-Bell & Pringle 1974, MNRAS 168, 603; Pringle 1981, ARA&A 19, 137, sec. 3)

    dSigma/dt = (3 / R) d/dR [ R^(1/2) d/dR (nu Sigma R^(1/2)) ].

**Green's function** (constant nu; Lynden-Bell & Pringle 1974; Pringle 1981, sec. 3):
a ring of mass m at R_0 at t = 0 spreads as

    Sigma(x, tau) = m / (pi R_0^2) tau^-1 x^(-1/4) exp(-(1 + x^2) / tau) I_(1/4)(2 x / tau),
    x = R / R_0,   tau = 12 nu t / R_0^2,

I_(1/4) the modified Bessel function of the first kind. It is evaluated with the exponentially
scaled ``scipy.special.ive`` (ive(v, z) = I_v(z) e^(-z)), so that the exponent becomes
-(1 - x)^2 / tau and nothing overflows at small tau. This is the solution with zero torque at
R = 0: mass drains through the centre (the total mass falls below m once tau ~ 0.1..1) while
the angular momentum, carried outwards, is conserved. As tau -> 0 it tends to the ring (a
Gaussian of variance tau R_0^2 / 2 about R_0, of mass m).

**1D solver** (:func:`evolve_viscous`): the same equation, finite volumes on cells of any
spacing (default: uniform in R^(1/2), fine near the centre), for any nu(R) or nu(R, t). With
the outward mass flux F = 2 pi R Sigma v_R = -6 pi R^(1/2) d(nu Sigma R^(1/2))/dR at the
cell edges, each cell's mass M_i = A_i Sigma_i (A_i its annulus area) obeys
dM_i/dt = F_(i-1/2) - F_(i+1/2), so mass is conserved to round-off apart from the boundary
fluxes (reported). Inner boundary: zero torque, nu Sigma R^(1/2) = 0 at R_in (mass leaves
through it, as onto an accreting star); outer boundary: zero flux (default) or zero torque.
Time stepping: Crank-Nicolson (theta = 1/2) on the tridiagonal system, with two
backward-Euler half steps first (Rannacher 1984 start-up, which damps the grid-scale modes a
sharp initial profile excites). Second order in space and time.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.linalg import solve_banded
from scipy.special import ive

__all__ = ["ring_sigma", "ring_log_slope", "ring_tau", "ring_time", "ring_mass",
           "ring_angular_momentum", "ViscousSolution", "evolve_viscous", "sqrt_grid"]


def _pos(name: str, x) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real) \
            or not math.isfinite(float(x)) or float(x) <= 0.0:
        raise ValueError(f"{name}: expected a finite number > 0, got {x!r}")
    return float(x)


def ring_tau(t, nu: float, R0: float = 1.0):
    """The dimensionless time tau = 12 nu t / R_0^2."""
    return 12.0 * _pos("ring_tau: nu", nu) * np.asarray(t, dtype=np.float64) \
        / _pos("ring_tau: R0", R0) ** 2


def ring_time(tau, nu: float, R0: float = 1.0):
    """The time t = tau R_0^2 / (12 nu) of a dimensionless time tau."""
    return np.asarray(tau, dtype=np.float64) * _pos("ring_time: R0", R0) ** 2 \
        / (12.0 * _pos("ring_time: nu", nu))


def ring_sigma(R, tau: float, *, m: float = 1.0, R0: float = 1.0) -> np.ndarray:
    """Sigma(R) of a ring of mass ``m`` started at ``R0``, at dimensionless time ``tau``
    (= 12 nu t / R0^2, :func:`ring_tau`), constant nu (module docstring). ``R`` >= 0; at R = 0
    the limit m / (pi R0^2) tau^(-5/4) exp(-1/tau) / Gamma(5/4) is returned."""
    tau = _pos("ring_sigma: tau", tau)
    m = _pos("ring_sigma: m", m)
    R0 = _pos("ring_sigma: R0", R0)
    R = np.asarray(R, dtype=np.float64)
    if np.any(~np.isfinite(R)) or np.any(R < 0):
        raise ValueError("ring_sigma: R must be finite and >= 0")
    x = R / R0
    z = 2.0 * x / tau
    with np.errstate(divide="ignore", invalid="ignore"):
        core = x ** -0.25 * np.exp(-(1.0 - x) ** 2 / tau) * ive(0.25, z)
    # x -> 0: I_(1/4)(z) -> (z/2)^(1/4) / Gamma(5/4), so x^(-1/4) I(z) -> tau^(-1/4) / Gamma(5/4)
    small = x < 1e-300
    if np.any(small):
        core = np.where(small, tau ** -0.25 / math.gamma(1.25) * math.exp(-1.0 / tau), core)
    return m / (math.pi * R0 * R0 * tau) * core


def ring_log_slope(x, tau: float) -> np.ndarray:
    """d ln Sigma / d ln R of :func:`ring_sigma` (exact: d ln I_v(z)/dz = I_(v+1)/I_v + v/z),

        d ln Sigma / d ln x = 2 x (1 - x) / tau + (2 x / tau) (I_(5/4)(z) / I_(1/4)(z) - 1),

    z = 2 x / tau, at x = R / R0."""
    x = np.asarray(x, dtype=np.float64)
    z = 2.0 * x / tau
    ratio = np.where(z > 0, ive(1.25, z) / np.where(z > 0, ive(0.25, z), 1.0), 0.0)
    return 2.0 * x * (1.0 - x) / tau + z * (ratio - 1.0)


def _radial_integral(tau, m, R0, weight):
    """int_0^inf 2 pi R Sigma(R) weight(R) dR on the ring's support (Gauss-Legendre pieces)."""
    # Sigma ~ exp(-(1 - x)^2 / tau) about x = 1, plus a tail at large x; integrate to where it
    # is below 1e-30 of its peak: (1 - x)^2 / tau > 70
    w = math.sqrt(70.0 * tau)
    xmax = 1.0 + w + 5.0 * tau  # + the tail's drift at large tau
    edges = np.linspace(0.0, max(xmax, 2.0), 801)
    gx, gw = np.polynomial.legendre.leggauss(16)
    a, b = edges[:-1, None], edges[1:, None]
    xs = 0.5 * (b - a) * gx[None, :] + 0.5 * (a + b)
    ws = 0.5 * (b - a) * gw[None, :]
    R = xs * R0
    f = 2.0 * math.pi * R * ring_sigma(R, tau, m=m, R0=R0) * weight(R)
    return float(np.sum(f * ws) * R0)


def ring_mass(tau: float, *, m: float = 1.0, R0: float = 1.0) -> float:
    """Total mass of :func:`ring_sigma` at tau (numerical quadrature, ~1e-12 relative): m at
    tau -> 0, falling as mass drains through the zero-torque centre."""
    return _radial_integral(_pos("ring_mass: tau", tau), m, R0, lambda R: 1.0)


def ring_angular_momentum(tau: float, *, m: float = 1.0, R0: float = 1.0,
                          GM: float = 1.0) -> float:
    """Total angular momentum int 2 pi R Sigma sqrt(G M R) dR of :func:`ring_sigma`
    (Keplerian): m sqrt(G M R0) for every tau (the zero-torque solution conserves it)."""
    return _radial_integral(_pos("ring_angular_momentum: tau", tau), m, R0,
                            lambda R: np.sqrt(GM * R))


# ---------------------------------------------------------------------------------------------
# the 1D solver
# ---------------------------------------------------------------------------------------------


def sqrt_grid(R_in: float, R_out: float, n: int) -> np.ndarray:
    """``n + 1`` cell edges from R_in to R_out, uniform in R^(1/2) (fine near the centre)."""
    R_in = float(R_in)
    R_out = _pos("sqrt_grid: R_out", R_out)
    if not (math.isfinite(R_in) and 0 <= R_in < R_out):
        raise ValueError(f"sqrt_grid: need 0 <= R_in < R_out, got R_in = {R_in!r}, "
                         f"R_out = {R_out!r}")
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral) or n < 4:
        raise ValueError(f"sqrt_grid: n must be an integer >= 4, got {n!r}")
    return np.linspace(math.sqrt(R_in), math.sqrt(R_out), int(n) + 1) ** 2


@dataclass
class ViscousSolution:
    """What :func:`evolve_viscous` returns.

    ``edges`` (n+1,), ``R`` (n,) cell centres (mid-points in R^(1/2)), ``area`` (n,) annulus areas,
    ``times`` (k,), ``sigma`` (k, n) at those times, ``mass`` (k,) total mass in the grid,
    ``inner_loss`` and ``outer_loss`` (k,) mass that left through each boundary so far
    (mass + inner_loss + outer_loss is the initial mass to round-off), ``steps`` taken.
    """

    edges: np.ndarray
    R: np.ndarray
    area: np.ndarray
    times: np.ndarray
    sigma: np.ndarray
    mass: np.ndarray
    inner_loss: np.ndarray
    outer_loss: np.ndarray
    steps: int


def _nu_fn(nu, Rc) -> Callable[[float], np.ndarray]:
    """nu as a function of time on the cell centres: a number, an array (cells), a callable
    nu(R) or nu(R, t)."""
    if callable(nu):
        import inspect

        try:
            nargs = len([p for p in inspect.signature(nu).parameters.values()
                         if p.default is inspect._empty and p.kind in
                         (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)])
        except (TypeError, ValueError):
            nargs = 1
        if nargs >= 2:
            def f(t):
                return np.broadcast_to(np.asarray(nu(Rc, t), dtype=np.float64), Rc.shape)
        else:
            fixed = np.broadcast_to(np.asarray(nu(Rc), dtype=np.float64), Rc.shape).copy()

            def f(t):
                return fixed
        return f
    arr = np.asarray(nu, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(Rc.shape, float(arr))
    if arr.shape != Rc.shape:
        raise ValueError(f"evolve_viscous: nu must be a number, {Rc.size} cell values or a "
                         f"callable, got shape {arr.shape}")
    fixed = arr.copy()
    return lambda t: fixed


def _operator(xe, xc, nu, outer):
    """The tridiagonal L (banded (3, n)) with dM/dt = A dSigma/dt = (L Sigma) (cell masses),
    and the boundary flux coefficients: inner outflow = cin * Sigma_0, outer = cout *
    Sigma_(n-1). In x = R^(1/2) the flux is F = -6 pi R^(1/2) dG/dR = -3 pi dG/dx,
    G = nu Sigma R^(1/2), differenced between cell centres x_c (G ~ x near R = 0: exact)."""
    n = xc.size
    g = nu * xc  # G_i = g_i Sigma_i
    k = 3.0 * math.pi / (xc[1:] - xc[:-1])  # F_(i+1/2) = -k (G_(i+1) - G_i)
    ab = np.zeros((3, n))
    # cell i gains F_(i-1/2) - F_(i+1/2)
    ab[1, :-1] -= k * g[:-1]  # -F_(i+1/2) on cell i, diagonal
    ab[0, 1:] += k * g[1:]  # -F_(i+1/2) on cell i, from Sigma_(i+1) (upper diagonal)
    ab[1, 1:] -= k * g[1:]  # +F_(i+1/2) on cell i+1, diagonal
    ab[2, :-1] += k * g[:-1]  # +F_(i+1/2) on cell i+1, from Sigma_i (lower diagonal)
    # inner: zero torque, G(R_in) = 0: F_(-1/2) = -kin (G_0 - 0); the outflow is -F_(-1/2)
    cin = 3.0 * math.pi / (xc[0] - xe[0]) * g[0]
    ab[1, 0] -= cin
    cout = 0.0
    if outer == "zero_torque":
        cout = 3.0 * math.pi / (xe[-1] - xc[-1]) * g[-1]
        ab[1, -1] -= cout
    return ab, cin, cout


def evolve_viscous(edges, sigma0, nu, times, *, dt: float | None = None,
                   outer: str = "zero_flux", t0: float = 0.0) -> ViscousSolution:
    """Evolve Sigma by dSigma/dt = (3/R) d/dR [R^(1/2) d/dR (nu Sigma R^(1/2))] (module
    docstring) from ``sigma0`` at ``t0`` and return it at ``times``.

    Parameters
    ----------
    edges : (n+1,) increasing cell edges, edges[0] >= 0 the zero-torque inner boundary
        (e.g. :func:`sqrt_grid`).
    sigma0 : (n,) initial Sigma on the cells, or a callable Sigma(R) evaluated at the centres.
    nu : the kinematic viscosity: a number, (n,) cell values, a callable nu(R) or nu(R, t).
    times : output times (>= t0, increasing).
    dt : the step (default: (t_end - t0) / 400, and at least 40 steps between outputs).
    outer : "zero_flux" (default; no mass crosses R_out) or "zero_torque".
    """
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 5 or not np.all(np.isfinite(edges)) \
            or edges[0] < 0 or np.any(np.diff(edges) <= 0):
        raise ValueError("evolve_viscous: edges must be >= 5 increasing finite radii >= 0")
    if outer not in ("zero_flux", "zero_torque"):
        raise ValueError(f"evolve_viscous: outer must be 'zero_flux' or 'zero_torque', got "
                         f"{outer!r}")
    xe = np.sqrt(edges)
    xc = 0.5 * (xe[1:] + xe[:-1])
    Rc = xc * xc  # cell centres: mid-points in R^(1/2)
    area = math.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    s = np.asarray(sigma0(Rc) if callable(sigma0) else sigma0, dtype=np.float64).copy()
    if s.shape != Rc.shape or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"evolve_viscous: sigma0 must be {Rc.size} finite values >= 0")
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if not np.all(np.isfinite(times)) or np.any(times < t0) or np.any(np.diff(times) < 0):
        raise ValueError(f"evolve_viscous: times must be finite, >= t0 = {t0!r} and "
                         "increasing")
    nu_at = _nu_fn(nu, Rc)
    t_end = float(times[-1])
    if dt is None:
        dt = (t_end - t0) / 400.0 if t_end > t0 else 1.0
    else:
        dt = _pos("evolve_viscous: dt", dt)
    out_s = np.empty((times.size, Rc.size))
    out_in = np.empty(times.size)
    out_out = np.empty(times.size)
    lost_in = 0.0
    lost_out = 0.0
    t = float(t0)
    steps = 0
    first = True

    def step(s, t, h, theta):
        nu_c = nu_at(t + 0.5 * h)
        if np.any(~np.isfinite(nu_c)) or np.any(nu_c < 0):
            raise ValueError(f"evolve_viscous: nu must be finite and >= 0 (at t = {t:g})")
        ab, cin, cout = _operator(xe, xc, nu_c, outer)
        M = area * s
        rhs = M + (1.0 - theta) * h * _apply(ab, s)
        lhs = -theta * h * ab
        lhs[1] += area
        s_new = solve_banded((1, 1), lhs, rhs)
        # boundary losses, consistent with the theta-weighted fluxes
        d_in = h * cin * ((1.0 - theta) * s[0] + theta * s_new[0])
        d_out = h * cout * ((1.0 - theta) * s[-1] + theta * s_new[-1])
        return s_new, d_in, d_out

    for k, t_out in enumerate(times):
        span = t_out - t
        if span > 0:
            nsteps = max(int(math.ceil(span / dt)), 40 if span > 0 else 0)
            h = span / nsteps
            i = 0
            while i < nsteps:
                if first:  # Rannacher start: 2 backward-Euler half steps
                    for _ in range(2):
                        s, a, b = step(s, t, 0.5 * h, 1.0)
                        lost_in += a
                        lost_out += b
                        t += 0.5 * h
                    first = False
                else:
                    s, a, b = step(s, t, h, 0.5)
                    lost_in += a
                    lost_out += b
                    t += h
                steps += 1
                i += 1
            t = float(t_out)
        out_s[k] = s
        out_in[k] = lost_in
        out_out[k] = lost_out
    mass = out_s @ area
    return ViscousSolution(edges=edges, R=Rc, area=area, times=times, sigma=out_s, mass=mass,
                           inner_loss=out_in, outer_loss=out_out, steps=steps)


def _apply(ab, s):
    """The banded (1, 1) matrix ab times s."""
    out = ab[1] * s
    out[:-1] += ab[0, 1:] * s[1:]
    out[1:] += ab[2, :-1] * s[:-1]
    return out
