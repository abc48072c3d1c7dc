"""Ewald summation: the exact force and potential of a point mass in a periodic cubic box.

The periodic problem is Poisson's equation with the mean density subtracted (the k = 0 mode
removed): a unit mass at the origin of a box of side L, its images at n L and a uniform
background of density -1/L^3 (Hernquist, Bouchet & Suto 1991, ApJS 75, 231; GADGET-2's
ewald.c). With alpha = 2/L (GADGET-2's choice) and x in units of L, G = 1, unit mass:

  phi(x) = pi / (alpha^2) - sum_n erfc(alpha r_n) / r_n
           - (1/pi) sum_{h != 0} exp(-pi^2 h^2 / alpha^2) / h^2 cos(2 pi h.x),      r_n = |x - n|
  a(x)   = - sum_n (x - n) / r_n^3 [erfc(alpha r_n) + 2 alpha r_n / sqrt(pi) exp(-alpha^2 r_n^2)]
           - 2 sum_{h != 0} h / h^2 exp(-pi^2 h^2 / alpha^2) sin(2 pi h.x).

The constant pi / alpha^2 makes the potential's mean over the box zero (the integral of
erfc(alpha r)/r over space is pi/alpha^2). The **correction** is the periodic field minus the
Newtonian field of the nearest image: psi(x) = phi(x) + 1/r, f(x) = a(x) + x/r^3 (GADGET-2's
``ewald_psi``/``ewald_force``), smooth everywhere in [-1/2, 1/2]^3. psi(0) = 2.8372975 (the
simple-cubic lattice constant): a particle's own images and its share of the background raise
its potential by 2.8372975 G m / L.

Truncation (box units, |x_i| <= 1/2 after taking the nearest image): real space |n_i| <= 2
(the nearest omitted image is 2.5 L away: its force term, (erfc(5) + 10/sqrt(pi) e^-25) / 2.5^2,
is 1e-11), Fourier space |h_i| <= 3
(the largest omitted term is exp(-4 pi^2) ~ 7e-18). The tests check 1e-10 agreement with twice
as many terms and with other alpha (measured 1e-11), and against an independent brute-force
image sum.

For fast pair sums GADGET-2 tabulates the correction on an (EN+1)^3 grid over one octant
[0, L/2]^3 (EN = 64) and interpolates trilinearly; the other octants follow from symmetry
(f_x is odd in x and even in y, z; psi is even in all three). :func:`ewald_direct` sums the
softened nearest-image pair force plus the tabulated (or exact) correction over all pairs.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
from numba import prange

from .._jit import CACHE_DIR, njit
from .._softening import FASTMATH, SPLINE_SUPPORT_PER_EPS, inverse_support, spline_pair
from ._checks import (
    check_active,
    check_box,
    check_per_particle,
    check_positions,
    check_positive,
)

__all__ = ["ewald_direct", "ewald_field", "ewald_correction", "EWALD_PSI0", "ALPHA_L",
           "TABLE_EN"]

ALPHA_L = 2.0  #: alpha * L (GADGET-2: alpha = 2 / BoxSize)
N_REAL = 2  #: real-space images |n_i| <= N_REAL
N_FOURIER = 3  #: Fourier modes |h_i| <= N_FOURIER
TABLE_EN = 64  #: GADGET-2's EN: table points per octant side, minus one

_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)


@njit(cache=True, inline="always")
def _erf_gauss_over_u3(u):
    """(erf(u) - 2u/sqrt(pi) exp(-u^2)) / u^3, with a series below u = 0.1 (cancellation)."""
    if u < 0.1:
        u2 = u * u
        # (2/sqrt pi) sum_{k>=1} (-1)^(k+1) 2k / (k! (2k+1)) u^(2k-2)
        s = 2.0 / 3.0 - u2 * (0.4 - u2 * (1.0 / 7.0 - u2 * (1.0 / 27.0 - u2 * (
            1.0 / 132.0 - u2 * (1.0 / 780.0)))))
        return _TWO_OVER_SQRT_PI * s
    return (math.erf(u) - _TWO_OVER_SQRT_PI * u * math.exp(-u * u)) / (u * u * u)


@njit(cache=True, inline="always")
def _erf_over_u(u):
    if u < 1e-8:
        return _TWO_OVER_SQRT_PI
    return math.erf(u) / u


@njit(cache=True)
def correction_raw(dx, dy, dz, alpha, n_real, n_fourier):
    """(f_x, f_y, f_z, psi) at x = (dx, dy, dz) in box units, unit mass, G = 1, no wrapping.

    The n = 0 real-space image is taken as the Newtonian one (so x should be the nearest
    image, |x_i| <= 1/2, for the stated accuracy); its erfc term is combined analytically with
    the subtracted Newtonian term, which keeps the correction exact as r -> 0.
    """
    fx = 0.0
    fy = 0.0
    fz = 0.0
    psi = math.pi / (alpha * alpha)
    for nx in range(-n_real, n_real + 1):
        for ny in range(-n_real, n_real + 1):
            for nz in range(-n_real, n_real + 1):
                rx = dx - nx
                ry = dy - ny
                rz = dz - nz
                r2 = rx * rx + ry * ry + rz * rz
                r = math.sqrt(r2)
                u = alpha * r
                if nx == 0 and ny == 0 and nz == 0:
                    # exact n = 0 term minus Newtonian: x/r^3 [erf - gauss], and erf(a r)/r
                    g = alpha * alpha * alpha * _erf_gauss_over_u3(u)
                    fx += rx * g
                    fy += ry * g
                    fz += rz * g
                    psi += alpha * _erf_over_u(u)
                else:
                    ec = math.erfc(u)
                    g = (ec + _TWO_OVER_SQRT_PI * u * math.exp(-u * u)) / (r2 * r)
                    fx -= rx * g
                    fy -= ry * g
                    fz -= rz * g
                    psi -= ec / r
    pi2_a2 = math.pi * math.pi / (alpha * alpha)
    two_pi = 2.0 * math.pi
    for hx in range(-n_fourier, n_fourier + 1):
        for hy in range(-n_fourier, n_fourier + 1):
            for hz in range(-n_fourier, n_fourier + 1):
                h2 = hx * hx + hy * hy + hz * hz
                if h2 == 0:
                    continue
                c = math.exp(-pi2_a2 * h2) / h2
                phase = two_pi * (hx * dx + hy * dy + hz * dz)
                psi -= c * math.cos(phase) / math.pi
                s = 2.0 * c * math.sin(phase)
                fx -= hx * s
                fy -= hy * s
                fz -= hz * s
    return fx, fy, fz, psi


@njit(cache=True, inline="always")
def _nearest(d):
    """Box-unit separation -> its nearest image in [-1/2, 1/2)."""
    return d - math.floor(d + 0.5)


@njit(parallel=True, cache=True)
def _correction_many(d, alpha, n_real, n_fourier, out):
    for i in prange(d.shape[0]):
        fx, fy, fz, p = correction_raw(_nearest(d[i, 0]), _nearest(d[i, 1]),
                                       _nearest(d[i, 2]), alpha, n_real, n_fourier)
        out[i, 0] = fx
        out[i, 1] = fy
        out[i, 2] = fz
        out[i, 3] = p


# Laplacian(psi) = -4 pi (box units): psi is concave, and trilinear interpolation of it is
# biased by -(h^2 / 12) Laplacian = +pi h^2 / 3 on average (6e-5 G m / L per pair at EN = 64,
# all of one sign). The table holds psi + (2 pi / 3) |x|^2, which is harmonic, and the lookup
# subtracts the quadratic exactly: the bias goes. (The force needs no such help: the
# corresponding linear term (4 pi / 3) x is reproduced exactly by trilinear interpolation.)
_PSI_QUAD = 2.0 * math.pi / 3.0


@njit(parallel=True, cache=True)
def _build_table(en, alpha, n_real, n_fourier, out):
    """Correction at (i, j, k) * (1/2) / en, i, j, k = 0..en (box units), into out[i, j, k, :].

    Component 3 holds psi + (2 pi / 3) |x|^2 (see _PSI_QUAD).
    """
    n1 = en + 1
    for idx in prange(n1 * n1 * n1):
        i = idx // (n1 * n1)
        j = (idx // n1) % n1
        k = idx % n1
        # the octant's far faces (x = 1/2) are limits from inside: no wrapping here
        x = 0.5 * i / en
        y = 0.5 * j / en
        z = 0.5 * k / en
        fx, fy, fz, p = correction_raw(x, y, z, alpha, n_real, n_fourier)
        out[i, j, k, 0] = fx
        out[i, j, k, 1] = fy
        out[i, j, k, 2] = fz
        out[i, j, k, 3] = p + _PSI_QUAD * (x * x + y * y + z * z)


#: psi(0) in box units: the potential of a particle's own images and background is
#: EWALD_PSI0 * G m / L (the simple-cubic lattice constant 2.8372975, GADGET-2 potential.c)
EWALD_PSI0 = 2.837297479480620

_TABLES: dict[int, np.ndarray] = {}


def ewald_table(en: int = TABLE_EN) -> np.ndarray:
    """The correction table (en+1, en+1, en+1, 4) in box units (f_x, f_y, f_z, psi + 2pi/3 x^2).

    Built once per process (~1 s) and cached in memory and in the treesph cache folder
    (keyed by the kernel sources, as the Numba cache is), written atomically.
    """
    en = int(en)
    if en < 2:
        raise ValueError(f"ewald table: en must be >= 2, got {en}")
    tab = _TABLES.get(en)
    if tab is not None:
        return tab
    path = Path(CACHE_DIR) / f"ewald_table_en{en}_a{ALPHA_L:g}_r{N_REAL}_f{N_FOURIER}_q.npy"
    shape = (en + 1, en + 1, en + 1, 4)
    try:
        tab = np.load(path)
        if tab.shape != shape or tab.dtype != np.float64 or not np.isfinite(tab).all():
            tab = None
    except (OSError, ValueError):
        tab = None
    if tab is None:
        tab = np.empty(shape)
        _build_table(en, ALPHA_L, N_REAL, N_FOURIER, tab)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npy.tmp")
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, tab)
            os.replace(tmp, path)  # atomic: a reader never sees half a table
        except OSError:
            pass  # a read-only cache folder only costs the rebuild
    tab = np.ascontiguousarray(tab)
    tab.setflags(write=False)
    _TABLES[en] = tab
    return tab


@njit(cache=True, inline="always")
def table_lookup(tab, scale, en, dx, dy, dz):
    """Trilinear interpolation of the correction at a box-unit separation in [-1/2, 1/2]^3.

    ``scale`` = 2 en (table points per box length). Returns (f_x, f_y, f_z, psi).
    """
    ux = abs(dx) * scale
    uy = abs(dy) * scale
    uz = abs(dz) * scale
    i = min(int(ux), en - 1)
    j = min(int(uy), en - 1)
    k = min(int(uz), en - 1)
    tx = ux - i
    ty = uy - j
    tz = uz - k
    sx = 1.0 - tx
    sy = 1.0 - ty
    sz = 1.0 - tz
    w000 = sx * sy * sz
    w001 = sx * sy * tz
    w010 = sx * ty * sz
    w011 = sx * ty * tz
    w100 = tx * sy * sz
    w101 = tx * sy * tz
    w110 = tx * ty * sz
    w111 = tx * ty * tz
    fx = (w000 * tab[i, j, k, 0] + w001 * tab[i, j, k + 1, 0] + w010 * tab[i, j + 1, k, 0]
          + w011 * tab[i, j + 1, k + 1, 0] + w100 * tab[i + 1, j, k, 0]
          + w101 * tab[i + 1, j, k + 1, 0] + w110 * tab[i + 1, j + 1, k, 0]
          + w111 * tab[i + 1, j + 1, k + 1, 0])
    fy = (w000 * tab[i, j, k, 1] + w001 * tab[i, j, k + 1, 1] + w010 * tab[i, j + 1, k, 1]
          + w011 * tab[i, j + 1, k + 1, 1] + w100 * tab[i + 1, j, k, 1]
          + w101 * tab[i + 1, j, k + 1, 1] + w110 * tab[i + 1, j + 1, k, 1]
          + w111 * tab[i + 1, j + 1, k + 1, 1])
    fz = (w000 * tab[i, j, k, 2] + w001 * tab[i, j, k + 1, 2] + w010 * tab[i, j + 1, k, 2]
          + w011 * tab[i, j + 1, k + 1, 2] + w100 * tab[i + 1, j, k, 2]
          + w101 * tab[i + 1, j, k + 1, 2] + w110 * tab[i + 1, j + 1, k, 2]
          + w111 * tab[i + 1, j + 1, k + 1, 2])
    p = (w000 * tab[i, j, k, 3] + w001 * tab[i, j, k + 1, 3] + w010 * tab[i, j + 1, k, 3]
         + w011 * tab[i, j + 1, k + 1, 3] + w100 * tab[i + 1, j, k, 3]
         + w101 * tab[i + 1, j, k + 1, 3] + w110 * tab[i + 1, j + 1, k, 3]
         + w111 * tab[i + 1, j + 1, k + 1, 3])
    p -= _PSI_QUAD * (dx * dx + dy * dy + dz * dz)
    # the octant's symmetry: f_x odd in x, psi even
    fx = fx if dx >= 0.0 else -fx
    fy = fy if dy >= 0.0 else -fy
    fz = fz if dz >= 0.0 else -fz
    return fx, fy, fz, p


@njit(cache=True, inline="always")
def wrap_separation(d, box, half):
    """Nearest image of a separation of two points inside [0, box): d in (-box, box)."""
    d = d - box if d >= half else d
    return d + box if d < -half else d


@njit(parallel=True, cache=True, fastmath=FASTMATH, error_model="numpy")
def _ewald_pairs(tidx, tx, ty, tz, th, thinv, x, y, z, m, h, hinv, box, tab, en, exact,
                 alpha, n_real, n_fourier, ax, ay, az, pot):
    """Softened nearest-image pair force plus the Ewald correction, summed over all sources.

    Results for G = 1. ``tidx[t]`` is the target's own index among the sources (skipped), or
    -1. The target's own periodic images (psi(0)) are added by the caller.
    """
    nt = tx.shape[0]
    ns = x.shape[0]
    half = 0.5 * box
    inv_box = 1.0 / box
    inv_box2 = inv_box * inv_box
    scale = 2.0 * en
    for t in prange(nt):
        xi = tx[t]
        yi = ty[t]
        zi = tz[t]
        hi = th[t]
        hii = thinv[t]
        me = tidx[t]
        sax = 0.0
        say = 0.0
        saz = 0.0
        sp = 0.0
        for j in range(ns):
            if j == me:
                continue
            dx = wrap_separation(xi - x[j], box, half)
            dy = wrap_separation(yi - y[j], box, half)
            dz = wrap_separation(zi - z[j], box, half)
            r2 = dx * dx + dy * dy + dz * dz
            f, p = spline_pair(r2, max(hi, h[j]), min(hii, hinv[j]))
            if exact:
                cx, cy, cz, cp = correction_raw(dx * inv_box, dy * inv_box, dz * inv_box,
                                                alpha, n_real, n_fourier)
            else:
                cx, cy, cz, cp = table_lookup(tab, scale, en, dx * inv_box, dy * inv_box,
                                              dz * inv_box)
            mj = m[j]
            sax += mj * (cx * inv_box2 - f * dx)
            say += mj * (cy * inv_box2 - f * dy)
            saz += mj * (cz * inv_box2 - f * dz)
            sp += mj * (p + cp * inv_box)
        ax[t] = sax
        ay[t] = say
        az[t] = saz
        pot[t] = sp


def ewald_direct(pos, mass, box, *, G: float = 1.0, softening=None, targets=None,
                 exact: bool = False, table_en: int = TABLE_EN):
    """Periodic accelerations and potentials by direct Ewald summation, O(N_targets N).

    Every pair: GADGET-2's spline-softened force of the nearest image (softening = the
    Plummer-equivalent eps, scalar or per particle, support 2.8 eps, the larger of a pair;
    default 0: Newtonian) plus the Ewald correction (exact periodic minus nearest-image
    Newtonian), from GADGET-2's trilinear table (``exact=False``, EN = ``table_en``) or the
    exact sums (``exact=True``, ~10 us per pair: small N only). Positions must lie in
    [0, box)^3; ``box`` is the side of a cubic box.

    Potential zero (module docstring): the periodic potential with the mean density removed,
    including each particle's own images and background, ``EWALD_PSI0 * G m_i / L``, and
    excluding only its own singular (softened) self-term, as GADGET-2's potential.c.
    W = 0.5 sum m_i pot_i is then the Ewald energy of the periodic system per box.

    ``targets`` (indices or a mask) evaluates only those particles, from all particles
    (the reference for large N). Returns ``(acc (n_t, 3), pot (n_t,))``.
    """
    L = check_box(box)
    pos = check_positions("pos", pos, L)
    n = pos.shape[0]
    mass = check_per_particle("mass", mass, n, positive=True)
    eps = check_per_particle("softening", 0.0 if softening is None else softening, n,
                             positive=False)
    G = check_positive("G", G)
    idx = check_active(targets, n)
    nt = idx.shape[0]
    if nt == 0:
        return np.zeros((0, 3)), np.zeros(0)
    tab = ewald_table(table_en) if not exact else np.zeros((2, 2, 2, 4))
    en = tab.shape[0] - 1
    soft = eps * SPLINE_SUPPORT_PER_EPS
    sinv = inverse_support(soft)
    x = np.ascontiguousarray(pos[:, 0])
    y = np.ascontiguousarray(pos[:, 1])
    z = np.ascontiguousarray(pos[:, 2])
    ax = np.empty(nt)
    ay = np.empty(nt)
    az = np.empty(nt)
    pot = np.empty(nt)
    _ewald_pairs(idx, x[idx], y[idx], z[idx], soft[idx], sinv[idx], x, y, z, mass, soft, sinv,
                 L, tab, en, bool(exact), ALPHA_L, N_REAL, N_FOURIER, ax, ay, az, pot)
    acc = G * np.stack([ax, ay, az], axis=1)
    pot = G * (pot + mass[idx] * EWALD_PSI0 / L)
    if not (np.isfinite(acc).all() and np.isfinite(pot).all()):
        i = int(np.argmin(np.isfinite(acc).all(axis=1) & np.isfinite(pot)))
        raise ValueError(f"ewald_direct: non-finite force at target {int(idx[i])}; particles "
                         "at the same position need softening > 0")
    return acc, pot


def ewald_correction(dx, box, *, alpha_l: float = ALPHA_L, n_real: int = N_REAL,
                     n_fourier: int = N_FOURIER):
    """Exact Ewald correction at separations ``dx`` (M, 3), for a unit mass and G = 1.

    Returns ``(f (M, 3), psi (M,))``: the periodic acceleration and potential minus those of
    the nearest image's Newtonian point mass. Separations are reduced to the nearest image.
    """
    L = check_box(box)
    d = np.atleast_2d(np.asarray(dx, dtype=np.float64))
    if d.ndim != 2 or d.shape[1] != 3 or not np.isfinite(d).all():
        raise ValueError(f"dx: expected finite separations of shape (M, 3), got {d.shape}")
    if not (math.isfinite(alpha_l) and alpha_l > 0):
        raise ValueError(f"alpha_l: must be finite and > 0, got {alpha_l!r}")
    out = np.empty((d.shape[0], 4))
    _correction_many(np.ascontiguousarray(d / L), float(alpha_l), int(n_real), int(n_fourier),
                     out)
    return out[:, :3] / L**2, out[:, 3] / L


def ewald_field(dx, box, **kw):
    """The full periodic field of a unit mass (G = 1) at separations ``dx`` (M, 3).

    Returns ``(acc (M, 3), pot (M,))`` = nearest-image Newtonian + :func:`ewald_correction`
    (same keywords). Zero separations give the correction alone (the self-image term).
    """
    L = check_box(box)
    d = np.atleast_2d(np.asarray(dx, dtype=np.float64))
    f, psi = ewald_correction(d, L, **kw)
    dn = d - L * np.floor(d / L + 0.5)
    r = np.linalg.norm(dn, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rinv = np.where(r > 0, 1.0 / r, 0.0)
    return f - dn * rinv[:, None] ** 3, psi - rinv
