"""The matter power spectrum of particles in a periodic box.

    delta(x) = rho(x) / rho_mean - 1  on an n^3 mesh by cloud-in-cell assignment,
    P(k) = V < |delta_k|^2 > / W_CIC(k)^2  in spherical shells of k,

with delta_k = (1 / n^3) sum_x delta(x) exp(-i k.x), V = L^3, and the CIC window
W_CIC(k) = prod_i sinc^2(k_i L / (2 n)) (Hockney & Eastwood 1988; Jing 2005, eq. 17-18 without
the aliasing sum, so bins beyond about half the mesh Nyquist frequency are biased: only
k <= k_Ny / 2 is returned by default). The Poisson shot noise V / N_eff
(N_eff = (sum m)^2 / sum m^2) is reported, not subtracted: particles on a perturbed lattice
(cosmological initial conditions) have none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .periodic.pm import cic_assign

__all__ = ["PowerSpectrum", "power_spectrum"]


@dataclass(frozen=True)
class PowerSpectrum:
    """Binned P(k): k (mean |k| of the modes in each bin), P, the number of modes (counting
    k and -k once each, so sqrt(1 / n_modes) is the relative cosmic-variance error per bin),
    the shot-noise level V / N_eff and the mesh Nyquist wavenumber; k in radians per code
    length, P in code length^3."""

    k: np.ndarray
    P: np.ndarray
    n_modes: np.ndarray
    shot_noise: float
    k_nyquist: float
    box: float
    n_mesh: int


def power_spectrum(pos, mass, box: float, *, n_mesh: int | None = None, n_bins: int = 16,
                   k_max: float | None = None) -> PowerSpectrum:
    """P(k) of the particles (positions in [0, box)^3 are wrapped) on an n_mesh^3 CIC mesh
    (default: the power of two at or above 2 N^(1/3), at most 512), in ``n_bins`` log-spaced
    shells from the fundamental 2 pi / L to ``k_max`` (default half the mesh Nyquist
    wavenumber); empty shells are dropped."""
    pos = np.asarray(pos, dtype=np.float64)
    mass = np.asarray(mass, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise ValueError(f"power_spectrum: pos must have shape (N, 3), N >= 1; got {pos.shape}")
    n = pos.shape[0]
    if mass.shape != (n,):
        raise ValueError(f"power_spectrum: mass must have shape ({n},), got {mass.shape}")
    if not np.all(np.isfinite(pos)):
        i = int(np.argmax(~np.isfinite(pos).all(axis=1)))
        raise ValueError(f"power_spectrum: particle index {i} has a non-finite position "
                         f"{pos[i]}")
    if not np.all(np.isfinite(mass) & (mass > 0)):
        i = int(np.argmax(~(np.isfinite(mass) & (mass > 0))))
        raise ValueError(f"power_spectrum: mass of particle index {i} is {mass[i]!r}; masses "
                         "must be finite and > 0")
    box = float(box)
    if not (math.isfinite(box) and box > 0):
        raise ValueError(f"power_spectrum: box must be finite and > 0, got {box!r}")
    if n_mesh is None:
        n_mesh = min(512, 1 << max(3, math.ceil(math.log2(2.0 * n ** (1.0 / 3.0)))))
    n_mesh = int(n_mesh)
    if n_mesh < 4:
        raise ValueError(f"power_spectrum: n_mesh must be >= 4, got {n_mesh}")
    if int(n_bins) < 1:
        raise ValueError(f"power_spectrum: n_bins must be >= 1, got {n_bins}")
    x = np.mod(pos, box)
    x[x >= box] = 0.0
    rho = np.zeros((n_mesh, n_mesh, n_mesh))
    cic_assign(np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(x[:, 1]),
               np.ascontiguousarray(x[:, 2]), mass, n_mesh, n_mesh / box, rho)
    delta = rho / rho.mean() - 1.0
    dk = np.fft.rfftn(delta) / n_mesh ** 3
    f1 = np.fft.fftfreq(n_mesh, d=1.0 / n_mesh)
    fz = np.fft.rfftfreq(n_mesh, d=1.0 / n_mesh)
    kf = 2.0 * math.pi / box
    kx, ky, kz = f1[:, None, None], f1[None, :, None], fz[None, None, :]
    kmag = kf * np.sqrt(kx * kx + ky * ky + kz * kz)
    # CIC window: sinc^2 per axis, np.sinc(x) = sin(pi x) / (pi x)
    w = (np.sinc(kx / n_mesh) * np.sinc(ky / n_mesh) * np.sinc(kz / n_mesh)) ** 2
    p3 = box ** 3 * np.abs(dk) ** 2 / (w * w)
    # rfftn holds kz >= 0 only: modes with 0 < kz < Nyquist stand for two (k and -k)
    mult = np.full(fz.shape, 2.0)
    mult[0] = 1.0
    if n_mesh % 2 == 0:
        mult[-1] = 1.0
    mult = np.broadcast_to(mult[None, None, :], p3.shape)
    k_ny = math.pi * n_mesh / box
    k_max = 0.5 * k_ny if k_max is None else float(k_max)
    edges = np.geomspace(kf * (1 - 1e-9), k_max, int(n_bins) + 1)
    sel = (kmag > 0) & (kmag <= k_max)
    idx = np.digitize(kmag[sel], edges) - 1
    ok = (idx >= 0) & (idx < n_bins)
    idx = idx[ok]
    m = mult[sel][ok]
    cnt = np.bincount(idx, weights=m, minlength=n_bins)
    ksum = np.bincount(idx, weights=m * kmag[sel][ok], minlength=n_bins)
    psum = np.bincount(idx, weights=m * p3[sel][ok], minlength=n_bins)
    keep = cnt > 0
    # k and -k are one complex degree of freedom: half the counted modes are independent
    return PowerSpectrum(k=ksum[keep] / cnt[keep], P=psum[keep] / cnt[keep],
                         n_modes=0.5 * cnt[keep],
                         shot_noise=float(box ** 3 * (mass * mass).sum() / mass.sum() ** 2),
                         k_nyquist=k_ny, box=box, n_mesh=n_mesh)
