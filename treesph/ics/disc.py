"""Gas discs in equilibrium about a central point mass: a power-law disc and a narrow ring.

The central mass is the external potential ``external.type = "point_mass"`` (mass ``M``,
Plummer softening ``softening``: Phi = -G M / sqrt(R^2 + z^2 + eps^2)); the gas is light (no
self-gravity in the equilibrium) and locally isothermal, c_s(R) = cs0 (R / R0)^(-q)
(``hydro.eos = "locally_isothermal"`` with ``hydro.sound_speed = cs0``, ``hydro.R0 = R0``,
``hydro.q = q``: the same three numbers; docs/disc.md). Every particle is gas (ptype 0) of
mass M_gas / n.

Structure (continuum equilibrium, exact for this potential and EOS):

- Surface density: ``disc``: Sigma ∝ R^-p for R_in <= R <= R_out (sharp edges), or with
  ``edge_width = k > 0`` rounded edges, Sigma ∝ R^-p S((R - R_in) / w_in) S((R_out - R) / w_out),
  S(x) = (1 + tanh x) / 2, w = k H at each edge, cut at 3 w beyond each edge (S = 0.0025):
  R_in and R_out stay the half-height points (:func:`disc_sigma`);
  ``ring``: a Gaussian exp(-(R - R_ring)^2 / (2 w^2)), or the Lynden-Bell & Pringle (1974)
  spreading ring at a small tau0 (:func:`treesph.exact.ring.ring_sigma`), cut where it falls
  below 1e-6 of its peak. Radii are drawn from the tabulated cumulative mass.
- Vertical hydrostatic equilibrium in the softened potential, c_s depending on R only:
  rho(R, z) = rho_mid(R) exp(-[Phi(R, z) - Phi(R, 0)] / c_s^2). In u = z / H,
  H = c_s / Omega_mid, Omega_mid^2 = G M / s^3, s^2 = R^2 + eps^2, the exponent is
  f(u) = (s/H)^2 [1 - (1 + (H/s)^2 u^2)^(-1/2)] = u^2/2 - (3/8) (H/s)^2 u^4 + ...: a Gaussian
  of scale height H = c_s / Omega to O((H/R)^2) (heavier tails). Cut at |u| = 5 (the Gaussian
  holds 6e-7 of its mass beyond); z is drawn by rejection under the Gaussian of variance
  25 / (2 f(5)) (exact: f(u) / u^2 falls with u), rho_mid = Sigma / I, I(R) = H int exp(-f) du
  (64-point Gauss-Legendre).
- Rotation from the radial Euler equation, v_phi^2 = R dPhi/dR + (R / rho) dP/dR with
  P = c_s^2 rho, which for this rho is

      v_phi^2(R, z) = G M R^2 / s^3 + c_s^2 [d ln Sigma/d ln R - d ln I/d ln R - 2 q - 2 q f(u)]

  (the vertical R-dependence of Phi cancels; v_phi is independent of z when q = 0, the
  Poincare-Wavre theorem). d ln Sigma / d ln R is the profile's exact gradient (-p inside the
  power-law disc; the ring's analytic one); d ln I / d ln R by a centred difference of the
  quadrature (relative step 1e-4, error ~1e-8). v_R = v_z = 0.
- Sampling: ``"random"`` (seeded, independent radii, azimuths and heights) or ``"quasi"``
  (less noise: stratified radii R_i from the cumulative mass at (i + 1/2) / n, golden-angle
  azimuths phi_i = 2 pi frac(i / golden ratio + phase): a Vogel (1979) sunflower spiral, whose
  binned Sigma(R) and azimuthal m = 1, 2 moments are near-exact; heights still random).
- ``rho`` the continuum density at the particle, ``h`` the kernel support radius holding
  ``n_ngb`` neighbours at that density (a first guess, iterated by the SPH density loop),
  ``u`` = c_s^2 / (gamma - 1) with gamma = 5/3 (the SPH module rewrites u with its own gamma;
  the isothermal EOS does not use it).

Parameters and their consistency with the run's [hydro] and [external] sections are described
in docs/disc.md; the generators cannot see those sections, so the analysis scripts check the
echoed values and refuse a run where they differ.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..kernels import DEFAULT_NGB, kernel_id
from ..particles import Particles
from .hydro import support_radius
from .._checks import positive as _positive, nonnegative as _nonnegative, real as _real

__all__ = ["disc", "disc_sigma", "ring", "disc_sound_speed", "disc_scale_height",
           "vertical_profile_integral"]

_U_MAX = 5.0  # vertical cut in units of H (6e-7 of a Gaussian's mass lies beyond)
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0  # 1 / golden ratio: the golden-angle fraction
_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_DLN = 1e-4  # relative step of the centred difference of ln I
_TABLE = 20001  # points of the tabulated cumulative mass
_RING_CUT = 1e-6  # the ring profile is cut where Sigma < this fraction of its peak
_SAMPLINGS = ("random", "quasi")
_EDGE_CUT = 3.0  # a rounded edge is cut 3 widths out, where S = (1 + tanh(-3)) / 2 = 0.0025
_RING_PROFILES = ("gaussian", "green")


# ---------------------------------------------------------------------------------------------
# validation


def _count(name: str, n) -> int:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Real) \
            or not float(n).is_integer() or n < 2:
        raise ValueError(f"{name}: expected an integer >= 2, got {n!r}")
    return int(n)


def _seed(name: str, seed) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"{name}: seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def _choice(name: str, value, allowed) -> str:
    if value not in allowed:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got "
                         f"{value!r}")
    return value


def _ngb(name: str, kernel, n_ngb) -> float:
    try:
        kernel_id(kernel)
    except ValueError as exc:
        raise ValueError(f"{name}: kernel: {exc}") from None
    return DEFAULT_NGB[kernel] if n_ngb is None else _positive(f"{name}: n_ngb", n_ngb)


# ---------------------------------------------------------------------------------------------
# thermodynamics and vertical structure


def disc_sound_speed(R, cs0: float, R0: float = 1.0, q: float = 0.25):
    """c_s(R) = cs0 (R / R0)^(-q), the locally isothermal EOS's (treesph.hydro.eos)."""
    return cs0 * (np.asarray(R, dtype=np.float64) / R0) ** (-q)


def disc_scale_height(R, *, cs0: float, R0: float = 1.0, q: float = 0.25, M: float = 1.0,
                      softening: float = 0.0, G: float = 1.0):
    """H(R) = c_s / Omega_mid, Omega_mid^2 = G M / (R^2 + eps^2)^(3/2): the Gaussian scale
    height of the vertical profile (module docstring)."""
    R = np.asarray(R, dtype=np.float64)
    s2 = R * R + softening * softening
    return disc_sound_speed(R, cs0, R0, q) * s2 ** 0.75 / math.sqrt(G * M)


def _f(u, eps_h):
    """[Phi(R, z) - Phi(R, 0)] / c_s^2 at z = u H, eps_h = H / s (module docstring); the
    series for tiny eps_h u avoids the cancellation."""
    a = (eps_h * u) ** 2
    big = a > 1e-4
    safe = np.where(big, a, 1.0)
    exact = (1.0 - 1.0 / np.sqrt(1.0 + safe)) / np.where(big, eps_h * eps_h, 1.0)
    series = u * u * (0.5 - a * (0.375 - a * 0.3125))
    return np.where(big, exact, series)


def _profile_integral_over_H(eps_h):
    """I / H = int_{-U}^{U} exp(-f(u)) du for each eps_h (64-point Gauss-Legendre on [0, U])."""
    eps_h = np.asarray(eps_h, dtype=np.float64)
    u = 0.5 * _U_MAX * (_GL_X + 1.0)
    w = 0.5 * _U_MAX * _GL_W
    ex = np.exp(-_f(u[None, :], eps_h.reshape(-1, 1)))
    return (2.0 * ex @ w).reshape(eps_h.shape)


def vertical_profile_integral(R, *, cs0: float, R0: float = 1.0, q: float = 0.25,
                              M: float = 1.0, softening: float = 0.0, G: float = 1.0):
    """I(R) = int rho dz / rho_mid over |z| < 5 H (so rho_mid = Sigma / I); sqrt(2 pi) H in
    the thin-disc limit."""
    R = np.asarray(R, dtype=np.float64)
    H = disc_scale_height(R, cs0=cs0, R0=R0, q=q, M=M, softening=softening, G=G)
    s = np.sqrt(R * R + softening * softening)
    return H * _profile_integral_over_H(H / s)


def _dlnI_dlnR(R, **kw):
    up = vertical_profile_integral(R * (1.0 + _DLN), **kw)
    dn = vertical_profile_integral(R * (1.0 - _DLN), **kw)
    return (np.log(up) - np.log(dn)) / (math.log1p(_DLN) - math.log1p(-_DLN))


def _sample_heights(eps_h, rng):
    """u = z / H for each particle, drawn from exp(-f(u)) on |u| < U by rejection."""
    n = eps_h.shape[0]
    fmax = _f(np.array([_U_MAX]), eps_h)  # f(U) per particle
    var = _U_MAX * _U_MAX / (2.0 * fmax)  # envelope exp(-u^2 / (2 var)) >= exp(-f(u))
    out = np.empty(n)
    todo = np.arange(n)
    while todo.size:
        sd = np.sqrt(var[todo])
        u = rng.standard_normal(todo.size) * sd
        acc = np.abs(u) < _U_MAX
        x = rng.random(todo.size)
        ok = acc & (x < np.exp(-_f(u, eps_h[todo]) + u * u / (2.0 * var[todo])))
        out[todo[ok]] = u[ok]
        todo = todo[~ok]
    return out


# ---------------------------------------------------------------------------------------------
# the common builder


def _build(name, n, R_lo, R_hi, sigma_fn, dlnsigma_fn, M_gas, *, M, softening, cs0, R0, q,
           G, seed, sampling, kernel, n_ngb) -> Particles:
    """Particles of an axisymmetric disc of surface density ∝ sigma_fn(R) on [R_lo, R_hi]
    with total mass M_gas (module docstring)."""
    ngb = _ngb(name, kernel, n_ngb)
    rng = np.random.default_rng(_seed(name, seed))
    # radii from the tabulated cumulative mass (trapezoid on a fine grid: the sampled density
    # is piecewise linear between grid points, relative error ~ (dR / L)^2 / 8, < 1e-8 here)
    Rg = np.linspace(R_lo, R_hi, _TABLE)
    dm = 2.0 * math.pi * Rg * sigma_fn(Rg)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dm[1:] + dm[:-1]) * np.diff(Rg))])
    norm = M_gas / cum[-1]  # Sigma = norm * sigma_fn
    if sampling == "random":
        X = rng.random(n)
        phi = 2.0 * math.pi * rng.random(n)
    else:
        X = (np.arange(n) + 0.5) / n
        phi = 2.0 * math.pi * np.mod(np.arange(n) * _GOLDEN + rng.random(), 1.0)
    R = _invert_cumulative(Rg, dm, cum, X * cum[-1])
    kw = {"cs0": cs0, "R0": R0, "q": q, "M": M, "softening": softening, "G": G}
    s = np.sqrt(R * R + softening * softening)
    H = disc_scale_height(R, **kw)
    eps_h = H / s
    u = _sample_heights(eps_h, rng)
    z = u * H
    cs = disc_sound_speed(R, cs0, R0, q)
    col = H * _profile_integral_over_H(eps_h)  # I(R): rho_mid = Sigma / I
    fu = _f(u, eps_h)
    vphi2 = G * M * R * R / s ** 3 + cs * cs * (dlnsigma_fn(R) - _dlnI_dlnR(R, **kw) - 2.0 * q
                                                - 2.0 * q * fu)
    if np.any(vphi2 <= 0):
        i = int(np.argmin(vphi2))
        raise ValueError(f"{name}: the pressure gradient exceeds gravity at R = {R[i]:.4g} "
                         f"(v_phi^2 = {vphi2[i]:.3g} < 0): the disc is too hot (cs0 = {cs0:g}) "
                         f"for this profile; lower cs0 or widen the profile")
    vphi = np.sqrt(vphi2)
    c, sn = np.cos(phi), np.sin(phi)
    pos = np.stack([R * c, R * sn, z], axis=1)
    vel = np.stack([-vphi * sn, vphi * c, np.zeros(n)], axis=1)
    m = M_gas / n
    rho = norm * sigma_fn(R) / col * np.exp(-fu)
    return Particles(pos=pos, vel=vel, mass=np.full(n, m), ptype=np.zeros(n, dtype=np.int8),
                     softening=0.0, u=cs * cs / (2.0 / 3.0), rho=rho,
                     h=support_radius(m, rho, ngb))


def _edge_widths(R_in, R_out, edge_width, kw):
    """(w_in, w_out) = edge_width times the scale height at each edge (0, 0: sharp)."""
    if edge_width == 0:
        return 0.0, 0.0
    H = disc_scale_height(np.array([R_in, R_out]), **kw)
    return float(edge_width * H[0]), float(edge_width * H[1])


def _disc_shape(R_in, R_out, p, w_in, w_out):
    """(sigma(R), d ln sigma / d ln R, R_lo, R_hi) of the disc's unnormalised profile."""
    def sigma(R):
        R = np.asarray(R, dtype=np.float64)
        s = (R / R_in) ** (-p)
        if w_in > 0:
            s = s * 0.5 * (1.0 + np.tanh((R - R_in) / w_in))
        if w_out > 0:
            s = s * 0.5 * (1.0 + np.tanh((R_out - R) / w_out))
        return s

    def dln(R):
        R = np.asarray(R, dtype=np.float64)
        d = np.full(R.shape, -float(p))
        # d ln S(x) / dx = 1 - tanh x
        if w_in > 0:
            d = d + R / w_in * (1.0 - np.tanh((R - R_in) / w_in))
        if w_out > 0:
            d = d - R / w_out * (1.0 - np.tanh((R_out - R) / w_out))
        return d

    return sigma, dln, R_in - _EDGE_CUT * w_in, R_out + _EDGE_CUT * w_out


def disc_sigma(R, *, M_disc: float = 0.01, R_in: float = 1.0, R_out: float = 2.5,
               p: float = 1.0, edge_width: float = 0.0, cs0: float = 0.05, R0: float = 1.0,
               q: float = 0.25, M: float = 1.0, softening: float = 0.1,
               G: float = 1.0) -> np.ndarray:
    """The surface density Sigma(R) of :func:`disc` with these parameters (0 where the disc
    is cut), normalised to M_disc as the generator does (module docstring)."""
    kw = {"cs0": cs0, "R0": R0, "q": q, "M": M, "softening": softening, "G": G}
    sigma, _, lo, hi = _disc_shape(R_in, R_out, p, *_edge_widths(R_in, R_out, edge_width, kw))
    Rg = np.linspace(lo, hi, _TABLE)
    dm = 2.0 * math.pi * Rg * sigma(Rg)
    mass = float(np.sum(0.5 * (dm[1:] + dm[:-1]) * np.diff(Rg)))
    R = np.asarray(R, dtype=np.float64)
    return np.where((R >= lo) & (R <= hi), M_disc / mass * sigma(R), 0.0)


def _invert_cumulative(Rg, dm, cum, target):
    """R with cumulative mass ``target``: the exact inverse of the trapezoid's piecewise
    quadratic cumulative (the density dm/dR linear in each grid cell)."""
    j = np.clip(np.searchsorted(cum, target, side="right") - 1, 0, Rg.size - 2)
    dR = Rg[j + 1] - Rg[j]
    a = dm[j]
    b = (dm[j + 1] - dm[j]) / dR
    rem = target - cum[j]
    # a x + b x^2 / 2 = rem, x in [0, dR]; the stable root 2 rem / (a + sqrt(a^2 + 2 b rem))
    disc_ = np.maximum(a * a + 2.0 * b * rem, 0.0)
    den = a + np.sqrt(disc_)
    x = np.where(den > 0, 2.0 * rem / np.where(den > 0, den, 1.0), 0.0)
    return Rg[j] + np.clip(x, 0.0, dR)


def _common(name, M, softening, cs0, R0, q, G):
    M = _positive(f"{name}: M", M)
    softening = _nonnegative(f"{name}: softening", softening)
    cs0 = _positive(f"{name}: cs0", cs0)
    R0 = _positive(f"{name}: R0", R0)
    q = _nonnegative(f"{name}: q", q)
    G = _positive(f"{name}: G", G)
    return M, softening, cs0, R0, q, G


# ---------------------------------------------------------------------------------------------
# generators


def disc(n: int = 20000, *, M: float = 1.0, M_disc: float = 0.01, R_in: float = 1.0,
         R_out: float = 2.5, p: float = 1.0, cs0: float = 0.05, R0: float = 1.0,
         q: float = 0.25, softening: float = 0.1, sampling: str = "random", G: float = 1.0,
         seed: int = 0, kernel: str = "cubic", n_ngb: float | None = None,
         central_sink: bool = False, planet_mass: float = 0.0,
         planet_radius: float | None = None, edge_width: float = 0.0) -> Particles:
    """A locally isothermal gas disc, Sigma ∝ R^-p on [R_in, R_out], in equilibrium about a
    softened point mass (module docstring).

    Parameters
    ----------
    n : number of gas particles (mass M_disc / n each).
    M, softening : the central point mass and its Plummer softening (the run's
        external.mass and external.softening; the default 0.1 changes Omega at R = 1 by
        0.75 %, and is accounted for exactly).
    M_disc : the disc's total mass (light: no self-gravity in the equilibrium).
    R_in, R_out : the inner and outer edges (sharp, or the half-height points of rounded ones).
    p : Sigma ∝ R^-p (p = 1: equal mass per unit radius).
    edge_width : 0 (default) for sharp edges; k > 0 rounds each edge with a tanh step of width
        k H (H the scale height there), the disc then reaching 3 k H beyond R_in and R_out
        (:func:`disc_sigma`). The rotation includes the steps' pressure gradient exactly.
    cs0, R0, q : c_s = cs0 (R / R0)^-q, the run's hydro.sound_speed, hydro.R0, hydro.q. The
        defaults give H / R = 0.05 at R = 1 (0.0504 with the softening) rising as R^(1/4) to
        0.063 at R = 2.5.
    sampling : "random" or "quasi" (stratified radii, golden-angle azimuths; less noise).
    G, seed, kernel, n_ngb : the gravitational constant, the random seed, and the kernel and
        neighbour number of the first guess of h.
    central_sink : the central mass is a sink particle (type 5, mass M, the last particle)
        instead of an external potential: run with [sinks] on and no [external]. Its spline
        softening is exactly Newtonian beyond 2.8 sinks.softening, so give ``softening = 0``
        here (the equilibrium is then Kepler's) and keep 2.8 sinks.softening inside R_in.
    planet_mass, planet_radius : a second sink (the planet) of this mass on a circular orbit
        of this radius in the midplane (needs central_sink): the star and the planet orbit
        their common centre of mass at the origin, at the separation planet_radius, with the
        two-body speed sqrt(G (M + m_p) / a); the gas is set up about the star's mass alone.
    """
    name = "disc"
    n = _count(f"{name}: n", n)
    M, softening, cs0, R0, q, G = _common(name, M, softening, cs0, R0, q, G)
    M_disc = _positive(f"{name}: M_disc", M_disc)
    R_in = _positive(f"{name}: R_in", R_in)
    R_out = _positive(f"{name}: R_out", R_out)
    if not R_out > R_in:
        raise ValueError(f"{name}: R_out = {R_out!r} must be > R_in = {R_in!r}")
    p = _real(f"{name}: p", p)
    sampling = _choice(f"{name}: sampling", sampling, _SAMPLINGS)
    edge_width = _nonnegative(f"{name}: edge_width", edge_width)
    kw = {"cs0": cs0, "R0": R0, "q": q, "M": M, "softening": softening, "G": G}
    w_in, w_out = _edge_widths(R_in, R_out, edge_width, kw)
    sigma_fn, dln_fn, R_lo, R_hi = _disc_shape(R_in, R_out, p, w_in, w_out)
    if not R_lo > 0:
        raise ValueError(f"{name}: edge_width = {edge_width!r} rounds the inner edge down to "
                         f"R = {R_lo:.4g} <= 0 (3 widths of {w_in:.4g} inside R_in = {R_in!r}); "
                         f"use a smaller edge_width or a larger R_in")
    gas = _build(name, n, R_lo, R_hi, sigma_fn, dln_fn, M_disc, M=M, softening=softening,
                 cs0=cs0, R0=R0, q=q, G=G, seed=seed, sampling=sampling, kernel=kernel,
                 n_ngb=n_ngb)
    if not isinstance(central_sink, (bool, np.bool_)):
        raise ValueError(f"{name}: central_sink must be true or false, got {central_sink!r}")
    planet_mass = _nonnegative(f"{name}: planet_mass", planet_mass)
    if planet_mass > 0 and not central_sink:
        raise ValueError(f"{name}: planet_mass > 0 needs central_sink = true (the star and the "
                         f"planet are both sinks)")
    if not central_sink:
        return gas
    return _with_sinks(gas, M, G, planet_mass, planet_radius, name)


def _with_sinks(gas: Particles, M, G, m_p, a, name) -> Particles:
    """The gas plus the star (and the planet) as type-5 particles (:func:`disc`)."""
    spos = [[0.0, 0.0, 0.0]]
    svel = [[0.0, 0.0, 0.0]]
    smass = [M]
    if m_p > 0:
        if a is None:
            raise ValueError(f"{name}: planet_mass > 0 needs planet_radius")
        a = _positive(f"{name}: planet_radius", a)
        mt = M + m_p
        v = math.sqrt(G * mt / a)  # relative speed of the circular two-body orbit
        spos = [[-m_p / mt * a, 0.0, 0.0], [M / mt * a, 0.0, 0.0]]
        svel = [[0.0, -m_p / mt * v, 0.0], [0.0, M / mt * v, 0.0]]
        smass = [M, m_p]
    ns = len(smass)
    n = gas.n
    return Particles(pos=np.vstack([gas.pos, spos]), vel=np.vstack([gas.vel, svel]),
                     mass=np.concatenate([gas.mass, smass]),
                     ids=np.arange(1, n + ns + 1, dtype=np.uint64),
                     ptype=np.concatenate([gas.ptype, np.full(ns, 5, np.int8)]),
                     softening=0.0, u=np.concatenate([gas.u, np.zeros(ns)]),
                     rho=np.concatenate([gas.rho, np.zeros(ns)]),
                     h=np.concatenate([gas.h, np.zeros(ns)]))


def ring(n: int = 20000, *, M: float = 1.0, M_ring: float = 0.01, R_ring: float = 1.0,
         profile: str = "green", tau0: float = 0.02, width: float | None = None,
         cs0: float = 0.05, R0: float = 1.0, q: float = 0.25, softening: float = 0.1,
         sampling: str = "quasi", G: float = 1.0, seed: int = 0, kernel: str = "cubic",
         n_ngb: float | None = None) -> Particles:
    """A narrow gas ring about a softened point mass, for the viscous spreading test.

    Parameters
    ----------
    n : number of gas particles (mass M_ring / n each).
    M, softening : the central point mass and its softening (external.mass / .softening).
    M_ring : the ring's mass.
    R_ring : the ring's radius (the R_0 of the spreading solution).
    profile : "green" (default): Sigma = :func:`treesph.exact.ring.ring_sigma` at ``tau0``
        (the constant-nu solution of a ring released at tau = 0; its width is
        ~ R_ring sqrt(tau0 / 2)), or "gaussian": exp(-(R - R_ring)^2 / (2 width^2)).
    tau0 : the dimensionless age of the "green" profile (12 nu t0 / R_ring^2).
    width : the Gaussian's standard deviation (profile "gaussian"; default
        R_ring sqrt(tau0 / 2), the "green" profile's small-tau width).
    cs0, R0, q, sampling, G, seed, kernel, n_ngb : as for :func:`disc` (default sampling
        "quasi": the test compares binned Sigma(R, t), whose sampling noise this removes).

    Both profiles are cut where Sigma < 1e-6 of its peak and renormalised to M_ring.
    """
    from ..exact.ring import ring_log_slope, ring_sigma

    name = "ring"
    n = _count(f"{name}: n", n)
    M, softening, cs0, R0, q, G = _common(name, M, softening, cs0, R0, q, G)
    M_ring = _positive(f"{name}: M_ring", M_ring)
    R_ring = _positive(f"{name}: R_ring", R_ring)
    profile = _choice(f"{name}: profile", profile, _RING_PROFILES)
    tau0 = _positive(f"{name}: tau0", tau0)
    if tau0 > 0.5:
        raise ValueError(f"{name}: tau0 = {tau0!r} must be <= 0.5 (a narrow ring; at larger "
                         "tau the solution has drained into the centre)")
    sampling = _choice(f"{name}: sampling", sampling, _SAMPLINGS)
    if profile == "gaussian":
        w = R_ring * math.sqrt(0.5 * tau0) if width is None else _positive(f"{name}: width",
                                                                             width)
        half = w * math.sqrt(-2.0 * math.log(_RING_CUT))
        R_lo, R_hi = R_ring - half, R_ring + half
        if R_lo <= 0:
            raise ValueError(f"{name}: width = {w!r} is too large for R_ring = {R_ring!r} "
                             f"(the ring would reach the centre)")

        def sig(R):
            return np.exp(-0.5 * ((R - R_ring) / w) ** 2)

        def dsig(R):
            return -R * (R - R_ring) / (w * w)
    else:
        if width is not None:
            raise ValueError(f"{name}: width is for profile = 'gaussian'; the 'green' "
                             f"profile's width follows from tau0")
        x = np.linspace(1e-4, 1.0 + 12.0 * math.sqrt(tau0) + 4.0 * tau0, 200001)
        s = ring_sigma(x, tau0)
        keep = np.nonzero(s >= _RING_CUT * s.max())[0]
        R_lo, R_hi = x[keep[0]] * R_ring, x[keep[-1]] * R_ring

        def sig(R):
            return ring_sigma(R / R_ring, tau0)

        def dsig(R):
            return ring_log_slope(R / R_ring, tau0)
    return _build(name, n, R_lo, R_hi, sig, dsig, M_ring, M=M, softening=softening, cs0=cs0,
                  R0=R0, q=q, G=G, seed=seed, sampling=sampling, kernel=kernel, n_ngb=n_ngb)


def _register() -> None:
    from . import register_ics

    common = {"M": "mass", "softening": "length", "cs0": "velocity", "R0": "length", "q": None,
              "sampling": None, "kernel": None, "n_ngb": None, "n": None}
    register_ics("disc", disc, {**common, "M_disc": "mass", "R_in": "length",
                                "R_out": "length", "p": None, "central_sink": None,
                                "planet_mass": "mass", "planet_radius": "length",
                                "edge_width": None},
                 uses_G=True)
    register_ics("ring", ring, {**common, "M_ring": "mass", "R_ring": "length",
                                "profile": None, "tau0": None, "width": "length"},
                 uses_G=True)


_register()
