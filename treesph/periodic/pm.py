"""Particle-mesh long-range gravity in a periodic cube (GADGET-2's pm_periodic.c; Springel 2005,
MNRAS 364, 1105, section 3.3; Hockney & Eastwood 1988 for CIC and its deconvolution).

1. Cloud-in-cell assignment of the masses to an N_mesh^3 mesh with nodes at g L / N_mesh
   (Hockney & Eastwood 1988, section 5-3).
2. FFT (real-to-complex), multiplication by the long-range Green's function
       G(k) = -4 pi G / k^2 exp(-k^2 r_s^2),    r_s = ASMTH L / N_mesh,
   divided by W(k)^2, W(k) = prod_i sinc^2(k_i L / (2 N_mesh)): the CIC window deconvolved once
   for the assignment and once for the interpolation; the k = 0 mode is set to zero (the mean
   density is subtracted, as in :mod:`treesph.periodic.ewald`). The long-range potential of a
   point mass is then -G m erf(r / (2 r_s)) / r (plus its images and the background).
3. Inverse FFT: the potential on the mesh.
4. Accelerations on the mesh by GADGET-2's four-point (fourth-order) central difference,
       a_x(g) = -[ 2/3 (phi(g+1) - phi(g-1)) - 1/12 (phi(g+2) - phi(g-2)) ] / Delta,
   in real space (not spectral i k), and CIC interpolation of a and phi back to the particles.

Using the same CIC weights for assignment and interpolation with an antisymmetric difference
operator makes the mesh pair force antisymmetric: the PM force conserves momentum and exerts
no self-force (Hockney & Eastwood 1988, section 5-5). The FFTs are scipy.fft (pocketfft, the
same code as numpy.fft, with threads).
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
import scipy.fft
from numba import prange

from .._jit import njit

__all__ = ["pm_accelerations", "green_function", "cic_assign", "mesh_forces",
           "cic_interpolate"]


@njit(cache=True, inline="always")
def _cell(s, n):
    """Lower mesh node and fractional offset of a mesh coordinate s in [0, n)."""
    i = int(s)
    i = min(max(i, 0), n - 1)  # x = L - ulp can round to s = n: GADGET-2's guard
    return i, s - i


@njit(cache=True)
def cic_assign(x, y, z, m, n, inv_cell, rho):
    """Add the CIC masses of particles (x, y, z in [0, L), inv_cell = n / L) to rho (n, n, n).

    Serial: a scatter from 10^6 particles takes ~20 ms, below the FFT and far below the tree.
    """
    for p in range(x.shape[0]):
        i, dx = _cell(x[p] * inv_cell, n)
        j, dy = _cell(y[p] * inv_cell, n)
        k, dz = _cell(z[p] * inv_cell, n)
        i1 = i + 1 if i + 1 < n else 0
        j1 = j + 1 if j + 1 < n else 0
        k1 = k + 1 if k + 1 < n else 0
        mp = m[p]
        ex = 1.0 - dx
        ey = 1.0 - dy
        ez = 1.0 - dz
        rho[i, j, k] += mp * ex * ey * ez
        rho[i, j, k1] += mp * ex * ey * dz
        rho[i, j1, k] += mp * ex * dy * ez
        rho[i, j1, k1] += mp * ex * dy * dz
        rho[i1, j, k] += mp * dx * ey * ez
        rho[i1, j, k1] += mp * dx * ey * dz
        rho[i1, j1, k] += mp * dx * dy * ez
        rho[i1, j1, k1] += mp * dx * dy * dz


@njit(parallel=True, cache=True)
def mesh_forces(phi, inv_cell, out):
    """out[..., 0:3] = four-point difference accelerations of phi, out[..., 3] = phi."""
    n = phi.shape[0]
    c1 = 2.0 / 3.0 * inv_cell
    c2 = 1.0 / 12.0 * inv_cell
    for i in prange(n):
        ip1 = (i + 1) % n
        ip2 = (i + 2) % n
        im1 = (i - 1) % n
        im2 = (i - 2) % n
        for j in range(n):
            jp1 = (j + 1) % n
            jp2 = (j + 2) % n
            jm1 = (j - 1) % n
            jm2 = (j - 2) % n
            for k in range(n):
                kp1 = (k + 1) % n
                kp2 = (k + 2) % n
                km1 = (k - 1) % n
                km2 = (k - 2) % n
                out[i, j, k, 0] = -(c1 * (phi[ip1, j, k] - phi[im1, j, k])
                                    - c2 * (phi[ip2, j, k] - phi[im2, j, k]))
                out[i, j, k, 1] = -(c1 * (phi[i, jp1, k] - phi[i, jm1, k])
                                    - c2 * (phi[i, jp2, k] - phi[i, jm2, k]))
                out[i, j, k, 2] = -(c1 * (phi[i, j, kp1] - phi[i, j, km1])
                                    - c2 * (phi[i, j, kp2] - phi[i, j, km2]))
                out[i, j, k, 3] = phi[i, j, k]


@njit(parallel=True, cache=True)
def cic_interpolate(x, y, z, n, inv_cell, grid, ax, ay, az, pot):
    """CIC interpolation of grid (n, n, n, 4) = (a_x, a_y, a_z, phi) to points in [0, L)."""
    for p in prange(x.shape[0]):
        i, dx = _cell(x[p] * inv_cell, n)
        j, dy = _cell(y[p] * inv_cell, n)
        k, dz = _cell(z[p] * inv_cell, n)
        i1 = i + 1 if i + 1 < n else 0
        j1 = j + 1 if j + 1 < n else 0
        k1 = k + 1 if k + 1 < n else 0
        ex = 1.0 - dx
        ey = 1.0 - dy
        ez = 1.0 - dz
        w000 = ex * ey * ez
        w001 = ex * ey * dz
        w010 = ex * dy * ez
        w011 = ex * dy * dz
        w100 = dx * ey * ez
        w101 = dx * ey * dz
        w110 = dx * dy * ez
        w111 = dx * dy * dz
        for c in range(4):
            v = (w000 * grid[i, j, k, c] + w001 * grid[i, j, k1, c]
                 + w010 * grid[i, j1, k, c] + w011 * grid[i, j1, k1, c]
                 + w100 * grid[i1, j, k, c] + w101 * grid[i1, j, k1, c]
                 + w110 * grid[i1, j1, k, c] + w111 * grid[i1, j1, k1, c])
            if c == 0:
                ax[p] = v
            elif c == 1:
                ay[p] = v
            elif c == 2:
                az[p] = v
            else:
                pot[p] = v


@functools.lru_cache(maxsize=4)
def green_function(n: int, asmth: float) -> np.ndarray:
    """Dimensionless long-range Green's function on the rfftn grid (n, n, n//2 + 1).

    -exp(-k^2 (2 pi ASMTH / n)^2) / k^2 / prod sinc^4(pi k_i / n), k in integer units (as
    GADGET-2), zero at k = 0; phi_mesh = G / (pi L) * IFFT_unnormalised(G_k * FFT(mass mesh)).
    """
    k = np.fft.fftfreq(n, 1.0 / n)
    kz = np.arange(n // 2 + 1, dtype=np.float64)
    k2 = k[:, None, None] ** 2 + k[None, :, None] ** 2 + kz[None, None, :] ** 2
    w = (np.sinc(k / n)[:, None, None] * np.sinc(k / n)[None, :, None]
         * np.sinc(kz / n)[None, None, :])  # numpy's sinc(x) = sin(pi x) / (pi x)
    a2 = (2.0 * math.pi * asmth / n) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        g = -np.exp(-k2 * a2) / k2 / w**4
    g[0, 0, 0] = 0.0
    g.setflags(write=False)
    return g


def pm_accelerations(pos, mass, box: float, n_mesh: int, *, G: float = 1.0,
                     asmth: float = 1.25, targets=None):
    """Long-range PM accelerations and potentials at ``targets`` (default: the particles).

    Inputs are assumed validated (:func:`treesph.periodic.periodic_accelerations` checks
    them): positions (N, 3) in [0, box)^3, masses (N,). Returns ``(acc (M, 3), pot (M,))``.
    The potential at a particle includes its own smoothed long-range term,
    ~ G m (EWALD_PSI0 / L - 1 / (sqrt(pi) r_s)).
    """
    n = int(n_mesh)
    L = float(box)
    inv_cell = n / L
    rho = np.zeros((n, n, n))
    cic_assign(np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]),
               np.ascontiguousarray(pos[:, 2]), mass, n, inv_cell, rho)
    workers = numba.get_num_threads()
    rk = scipy.fft.rfftn(rho, workers=workers)
    rk *= green_function(n, float(asmth))
    # numpy/scipy's inverse transform divides by n^3; GADGET-2's (FFTW's) does not
    phi = scipy.fft.irfftn(rk, s=(n, n, n), workers=workers)
    phi *= G / (math.pi * L) * n**3
    del rk, rho
    grid = np.empty((n, n, n, 4))
    mesh_forces(phi, inv_cell, grid)
    tpos = pos if targets is None else targets
    nt = tpos.shape[0]
    ax = np.empty(nt)
    ay = np.empty(nt)
    az = np.empty(nt)
    pot = np.empty(nt)
    cic_interpolate(np.ascontiguousarray(tpos[:, 0]), np.ascontiguousarray(tpos[:, 1]),
                    np.ascontiguousarray(tpos[:, 2]), n, inv_cell, grid, ax, ay, az, pot)
    return np.stack([ax, ay, az], axis=1), pot
