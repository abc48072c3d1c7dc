"""Cosmological ICs (treesph.ics.cosmo) and the exact Zel'dovich pancake (treesph.exact.zeldovich).

References: the power of the generated field against the input P(k) within cosmic variance; the
CIC density of the displaced particles against the linear prediction; LPT fields against closed
forms; the pancake against SWIFT's closed-form EdS set-up and against finite differences of its
own trajectories; astropy for the temperature -> energy conversion.
"""

from __future__ import annotations

import math

import astropy.constants as const
import astropy.units as u
import numpy as np
import pytest

from treesph.cosmology import Cosmology
from treesph.exact.zeldovich import pancake_lagrangian, zeldovich_pancake
from treesph.ics import make_ics
from treesph.ics.cosmo import (LinearPower, cosmo_box, displacement_fields,
                               eisenstein_hu_nowiggle, linear_density_k, zeldovich_pancake_ics)
from treesph.units import UnitSystem

GADGET = UnitSystem("1 kpc", "1e10 Msun", "1 km/s")
LCDM = Cosmology(0.3, 0.7, 0.7, 0.045)
X_H = 0.76


# ----------------------------------------------------------------------------------------------
# power spectrum


def test_eisenstein_hu_limits_and_bbks():
    kw = dict(omega0=0.3, hubble_param=0.7, omega_baryon=0.045)
    # T -> 1 as k -> 0: 1 - T ~ C0 q^2 / L0 = 745 q^2 / 1.69 ~ 1e-14 at k = 1e-9 h/Mpc
    assert eisenstein_hu_nowiggle(1e-9, **kw) == pytest.approx(1.0, abs=1e-12)
    assert eisenstein_hu_nowiggle(0.0, **kw) == 1.0
    # BBKS (Bardeen et al. 1986, eq. G3) with Sugiyama's (1995) Gamma: an independent fit of
    # the same physics; the two differ by <= 4.6 % on 1e-3..10 h/Mpc (measured), 10 % allowed
    k = np.geomspace(1e-3, 10.0, 25)
    gam = 0.3 * 0.7 * math.exp(-0.045 - math.sqrt(2 * 0.7) * 0.045 / 0.3)
    q = k / gam
    bbks = np.log(1 + 2.34 * q) / (2.34 * q) * (1 + 3.89 * q + (16.1 * q) ** 2
                                                + (5.46 * q) ** 3 + (6.71 * q) ** 4) ** -0.25
    np.testing.assert_allclose(eisenstein_hu_nowiggle(k, **kw, T_cmb=2.7255), bbks, rtol=0.10)
    # zero baryons: eqs. (28)-(29) with Gamma = Omega_0 h, Theta = 1 (T_cmb = 2.7 K)
    q0 = k / (0.3 * 0.7)
    L0 = np.log(2 * math.e + 1.8 * q0)
    T0 = L0 / (L0 + (14.2 + 731 / (1 + 62.5 * q0)) * q0 ** 2)
    np.testing.assert_allclose(eisenstein_hu_nowiggle(k, omega0=0.3, hubble_param=0.7,
                                                      omega_baryon=0.0, T_cmb=2.7), T0,
                               rtol=1e-14)
    # baryons suppress small-scale power (alpha_Gamma < 1)
    assert eisenstein_hu_nowiggle(1.0, **kw) < eisenstein_hu_nowiggle(
        1.0, omega0=0.3, hubble_param=0.7, omega_baryon=0.0)
    with pytest.raises(ValueError, match="omega_baryon"):
        eisenstein_hu_nowiggle(0.1, omega0=0.3, hubble_param=0.7, omega_baryon=0.5)


def test_sigma8_normalisation():
    from scipy import integrate

    P = LinearPower(LCDM, sigma8=0.81, n_s=0.965)
    R = 8.0

    def f(k):
        x = k * R
        w = 3 * (math.sin(x) - x * math.cos(x)) / x ** 3
        return k * k * P(k) * w * w / (2 * math.pi ** 2)

    # independent quadrature: QUADPACK on half-period panels of the window
    edges = np.concatenate([[1e-7], np.arange(1, 3001) * math.pi / R])
    s2 = sum(integrate.quad(f, lo, hi, epsabs=0, epsrel=1e-12)[0]
             for lo, hi in zip(edges[:-1], edges[1:]))
    assert math.sqrt(s2) == pytest.approx(0.81, rel=1e-6)  # asked: 1e-6
    assert P(0.0) == 0.0
    assert P.sigma(16.0) < 0.81 < P.sigma(4.0)


# ----------------------------------------------------------------------------------------------
# Gaussian field


def _mode_weights(n):
    """Full-k-space multiplicity of each rfftn mode (2 for 0 < kz < Nyquist, 1 for kz = 0)."""
    w = np.full((n, n, n // 2 + 1), 2.0)
    w[:, :, 0] = 1.0
    w[:, :, -1] = 0.0  # Nyquist (zeroed by the generator)
    w[n // 2, :, :] = 0.0
    w[:, n // 2, :] = 0.0
    w[0, 0, 0] = 0.0
    return w


def _kmag(n, box):
    k1 = 2 * math.pi / box * np.fft.fftfreq(n, 1.0 / n)
    kz = 2 * math.pi / box * np.fft.rfftfreq(n, 1.0 / n)
    return np.sqrt(k1[:, None, None] ** 2 + k1[None, :, None] ** 2 + kz[None, None, :] ** 2)


def test_field_reproducible_and_hermitian():
    P = LinearPower(LCDM)
    a = linear_density_k(16, 100.0, P, seed=5)
    b = linear_density_k(16, 100.0, P, seed=5)
    c = linear_density_k(16, 100.0, P, seed=6)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert a[0, 0, 0] == 0 and np.all(a[8] == 0) and np.all(a[:, 8] == 0) and np.all(a[..., 8] == 0)
    # Hermitian: the real field transforms back to the same coefficients
    real = np.fft.irfftn(a, s=(16, 16, 16), axes=(0, 1, 2))
    np.testing.assert_allclose(np.fft.rfftn(real), a, rtol=0, atol=1e-12 * np.abs(a).max())
    assert abs(real.mean()) < 1e-15 * np.abs(real).max() * 16 ** 3


def test_field_power_within_cosmic_variance():
    n, box = 64, 400.0  # Mpc/h
    P = LinearPower(LCDM)
    w = _mode_weights(n)
    k = _kmag(n, box)
    kf = 2 * math.pi / box
    shell = np.rint(k / kf).astype(int)  # bins of width k_f, up to the Nyquist k_f n/2
    pk = P(k)
    devs = []
    for seed in range(4):
        dk = linear_density_k(n, box, P, seed=seed)
        ratio = np.abs(dk) ** 2 * box ** 3 / n ** 6 / np.where(pk > 0, pk, 1.0)
        for b in range(1, n // 2):
            sel = (shell == b) & (w > 0)
            nm = w[sel].sum()
            mean = (w[sel] * ratio[sel]).sum() / nm
            sigma = math.sqrt(2.0 / nm)  # |delta|^2 is exponential: sd = mean per complex mode
            devs.append((mean - 1.0) / sigma)
    devs = np.array(devs)
    # every bin within 4 sigma (p ~ 6e-5 per bin, 124 bins), and the deviations distributed
    # as a unit normal: |mean| < 3/sqrt(124) = 0.27, sd in [0.8, 1.2] (+-2.2 sigma of sd)
    assert np.max(np.abs(devs)) < 4.0
    assert abs(devs.mean()) < 0.27
    assert 0.8 < devs.std() < 1.2


# ----------------------------------------------------------------------------------------------
# LPT fields


def test_lpt_fields_plane_waves():
    n, box = 32, 10.0
    k0 = 2 * math.pi / box * 2
    x = np.arange(n) * box / n
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    A, B = 0.3, -0.2
    # phi1 = A cos(k0 x) + B cos(k0 y)  ->  delta = grad^2 phi1
    delta = -k0 ** 2 * (A * np.cos(k0 * X) + B * np.cos(k0 * Y))
    psi1, psi2 = displacement_fields(np.fft.rfftn(delta), box, lpt=2)
    tol = 1e-12 * k0 * max(abs(A), abs(B))  # FFT round-off
    np.testing.assert_allclose(psi1[0], A * k0 * np.sin(k0 * X), atol=tol)  # -d phi1/dx
    np.testing.assert_allclose(psi1[1], B * k0 * np.sin(k0 * Y), atol=tol)
    np.testing.assert_allclose(psi1[2], 0.0, atol=tol)
    # phi1_xx phi1_yy = A B k0^4 cos cos = grad^2 phi2 -> phi2 = -(A B k0^2 / 2) cos cos
    amp = A * B * k0 ** 3 / 2
    tol2 = 1e-11 * abs(amp)
    np.testing.assert_allclose(psi2[0], amp * np.sin(k0 * X) * np.cos(k0 * Y), atol=tol2)
    np.testing.assert_allclose(psi2[1], amp * np.cos(k0 * X) * np.sin(k0 * Y), atol=tol2)
    np.testing.assert_allclose(psi2[2], 0.0, atol=tol2)
    # one plane wave: the Zel'dovich solution is exact, no second-order term
    _, psi2_1d = displacement_fields(np.fft.rfftn(-k0 ** 2 * A * np.cos(k0 * X)), box, lpt=2)
    np.testing.assert_allclose(psi2_1d, 0.0, atol=1e-12 * A * k0 ** 3)
    # half-cell shift samples the same continuous field at q + box / (2 n)
    s1, _ = displacement_fields(np.fft.rfftn(delta), box, lpt=1, shift=0.5)
    h = 0.5 * box / n
    np.testing.assert_allclose(s1[0], A * k0 * np.sin(k0 * (X + h)), atol=tol)


# ----------------------------------------------------------------------------------------------
# the cosmological box


def _cic_mesh_offset(pos, n, box):
    """CIC number-density contrast on mesh nodes at (j + 1/2) box / n."""
    dx = box / n
    s = pos / dx - 0.5
    i0 = np.floor(s).astype(int)
    f = s - i0
    rho = np.zeros((n, n, n))
    for cx in (0, 1):
        wx = f[:, 0] if cx else 1 - f[:, 0]
        for cy in (0, 1):
            wy = f[:, 1] if cy else 1 - f[:, 1]
            for cz in (0, 1):
                wz = f[:, 2] if cz else 1 - f[:, 2]
                np.add.at(rho, ((i0[:, 0] + cx) % n, (i0[:, 1] + cy) % n, (i0[:, 2] + cz) % n),
                          wx * wy * wz)
    return rho / (pos.shape[0] / n ** 3) - 1.0


def test_box_reproducible_and_masses():
    kw = dict(box=50000.0, z_start=49.0, gas=True, seed=11)
    p = cosmo_box(8, **kw)
    q = cosmo_box(8, **kw)
    r = cosmo_box(8, **{**kw, "seed": 12})
    assert np.array_equal(p.pos, q.pos) and np.array_equal(p.vel, q.vel)
    assert not np.allclose(p.pos, r.pos)
    G = GADGET.G
    rho_m = 3 * 0.1 ** 2 * 0.3 / (8 * math.pi * G)  # H0 = 0.1 in GADGET units
    gas, dm = p.ptype == 0, p.ptype == 1
    assert gas.sum() == dm.sum() == 512 and np.all(p.ptype[:512] == 0)  # gas first
    assert p.mass.sum() == pytest.approx(rho_m * 50000.0 ** 3, rel=1e-12)
    assert p.mass[gas].sum() / p.mass.sum() == pytest.approx(0.045 / 0.3, rel=1e-12)
    assert np.all((p.pos >= 0) & (p.pos < 50000.0))
    np.testing.assert_allclose(p.softening, 50000.0 / 8 / 30, rtol=1e-15)
    # gas energy: default T = T_cmb 151 (50/151)^2 = 45 K (neutral, mu = 4/(1+3X))
    T = 2.7255 * 151 * (50 / 151) ** 2
    mu = 4 / (1 + 3 * X_H)
    u_ref = (const.k_B * T * u.K / ((2 / 3) * mu * const.m_p)).to_value(u.km ** 2 / u.s ** 2)
    np.testing.assert_allclose(p.u[gas], u_ref, rtol=1e-12)
    assert np.all(p.u[dm] == 0) and np.all(p.h[gas] > 0)


def test_box_displacements_mean_zero_and_velocity_ratio():
    a = 1.0 / 51.0
    for lattice_gas in (False, True):
        p = cosmo_box(16, box=100000.0, a_start=a, gas=lattice_gas, lpt=1, seed=3)
        for t, shift in ((1, 0.0), (0, 0.5)):
            sel = p.ptype == t
            if not sel.any():
                continue
            dx = 100000.0 / 16
            g = (np.arange(16) + shift) * dx
            q = np.stack([c.ravel() for c in np.meshgrid(g, g, g, indexing="ij")], axis=1)
            d = p.pos[sel] - q
            d -= 100000.0 * np.rint(d / 100000.0)  # minimum image
            rms = np.sqrt((d ** 2).mean())
            assert 0 < rms < dx  # displaced, but no shell crossing at z = 50
            # the k = 0 mode is zero: the lattice mean of the displacement vanishes
            assert np.all(np.abs(d.mean(axis=0)) < 1e-12 * rms)
            # Zel'dovich: v_pec = a H f x displacement, and u = v_pec / sqrt(a)
            fac = a * LCDM.hubble(a) * LCDM.growth_rate(a)
            v_pec = p.vel[sel] * math.sqrt(a)
            assert np.max(np.abs(v_pec - fac * d)) < 1e-9 * fac * rms  # positions are wrapped


def test_box_density_matches_linear_theory():
    """CIC density of the displaced dark matter against D(a) times the linear field, mode by
    mode (the CIC response of a lattice to small displacements is worked out analytically), at
    two starting redshifts: the residual is second order, so it halves when D halves."""
    n, box = 32, 100000.0  # 100 Mpc/h
    kw = dict(box=box, omega_baryon=0.045, lpt=1, seed=2)
    P = LinearPower(LCDM)
    dk = linear_density_k(n, box / 1000.0, P, seed=2)
    kx = 2 * math.pi / box * np.fft.fftfreq(n, 1.0 / n)
    kz = 2 * math.pi / box * np.fft.rfftfreq(n, 1.0 / n)
    K = (kx[:, None, None], kx[None, :, None], kz[None, None, :])
    k2 = K[0] ** 2 + K[1] ** 2 + K[2] ** 2
    k2[0, 0, 0] = 1.0
    dx = box / n
    c = [np.cos(Ki * dx / 2) for Ki in K]
    resp = sum(2 * K[i] / (dx * k2) * np.sin(K[i] * dx / 2) * c[(i + 1) % 3] * c[(i + 2) % 3]
               for i in range(3))
    phase = np.exp(0.5j * dx * (K[0] + K[1] + K[2]))
    errs = []
    for z in (199.0, 399.0):
        a = 1 / (1 + z)
        p = cosmo_box(n, z_start=z, **kw)
        mesh = np.fft.rfftn(_cic_mesh_offset(p.pos, n, box))
        pred = LCDM.growth_factor(a) * dk * resp * phase
        errs.append(np.linalg.norm(mesh - pred) / np.linalg.norm(pred))
    # measured 8.1e-3 and 4.1e-3: second order in D (delta_rms = 0.94 % on the mesh at z = 199)
    assert errs[0] < 0.02
    assert 0.4 < errs[1] / errs[0] < 0.6


def _grad(field, box):
    """Spectral gradient of a periodic (n, n, n) field: array (3, n, n, n)."""
    n = field.shape[0]
    k1 = 2 * math.pi / box * np.fft.fftfreq(n, 1.0 / n)
    kz = 2 * math.pi / box * np.fft.rfftfreq(n, 1.0 / n)
    K = (k1[:, None, None], k1[None, :, None], kz[None, None, :])
    fk = np.fft.rfftn(field)
    return np.stack([np.fft.irfftn(1j * Ki * fk, s=field.shape, axes=(0, 1, 2)) for Ki in K])


def test_lpt2_reproduces_second_order_density():
    """Density following the fluid, 1/det(I + grad Psi) - 1, against second-order perturbation
    theory in Lagrangian coordinates, delta_L = D delta + D^2 [17/21 delta^2 + 2/7 s_ij s_ij]
    (the F2 kernel without its shift term; s_ij the tidal tensor): exact to O(D^3) with
    D2 = -3/7 D^2, wrong at O(D^2) for the Zel'dovich approximation (D2 = 0)."""
    n, box = 32, 1.0
    rng = np.random.default_rng(8)
    k = _kmag(n, box)
    kny = math.pi * n / box
    # band-limited to |k| < k_Ny / 2, so every product of two fields is alias-free on the grid
    amp = np.where((k > 0) & (k < 0.5 * kny), np.where(k > 0, k, 1.0) ** -1.0, 0.0)
    dk = np.fft.rfftn(rng.standard_normal((n, n, n))) * amp
    delta = np.fft.irfftn(dk, s=(n, n, n), axes=(0, 1, 2))
    delta /= delta.std()
    dk = np.fft.rfftn(delta)
    psi1, psi2 = displacement_fields(dk, box, lpt=2)
    k1 = 2 * math.pi / box * np.fft.fftfreq(n, 1.0 / n)
    kz = 2 * math.pi / box * np.fft.rfftfreq(n, 1.0 / n)
    K = (k1[:, None, None], k1[None, :, None], kz[None, None, :])
    k2 = K[0] ** 2 + K[1] ** 2 + K[2] ** 2
    k2[0, 0, 0] = 1.0
    s2 = sum((np.fft.irfftn(K[i] * K[j] * dk / k2, s=(n, n, n), axes=(0, 1, 2))
              - (delta / 3 if i == j else 0.0)) ** 2 for i in range(3) for j in range(3))
    X = 17 / 21 * delta ** 2 + 2 / 7 * s2

    def second_order(D1, D2):
        Psi = D1 * psi1 + D2 * psi2
        jac = np.stack([_grad(Psi[i], box) for i in range(3)])  # jac[i, j] = d Psi_i / d q_j
        J = np.linalg.det(np.moveaxis(jac, (0, 1), (-2, -1)) + np.eye(3))
        return (1.0 / J - 1.0 - D1 * delta) / D1 ** 2

    rel = []
    for D1 in (1e-3, 2e-3):
        rel.append(np.linalg.norm(second_order(D1, -3 / 7 * D1 ** 2) - X) / np.linalg.norm(X))
    # third-order remainder ~ D1 delta_rms: measured 1.6e-3 and 3.2e-3
    assert rel[0] < 5e-3 and 1.7 < rel[1] / rel[0] < 2.3
    za = np.linalg.norm(second_order(1e-3, 0.0) - X) / np.linalg.norm(X)
    assert za > 0.1  # the Zel'dovich approximation misses the second order (measured 0.14)


def test_box_lpt2_wiring():
    """cosmo_box's 2LPT terms: D2 = -3/7 D1^2 Omega_m(a)^(-1/143) on psi2, f2 = 2 Om^(6/11)."""
    n, box, z = 16, 100000.0, 49.0
    a = 1 / (1 + z)
    kw = dict(n=n, box=box, z_start=z, seed=4)
    p1, p2 = cosmo_box(lpt=1, **kw), cosmo_box(lpt=2, **kw)
    dk = linear_density_k(n, box / 1000.0, LinearPower(LCDM), seed=4)
    _, psi2 = displacement_fields(dk, box, lpt=2)
    psi2 = np.ascontiguousarray(psi2.reshape(3, -1).T)
    om = LCDM.omega_m(a)
    D2 = -3 / 7 * LCDM.growth_factor(a) ** 2 * om ** (-1 / 143)
    d = p2.pos - p1.pos
    d -= box * np.rint(d / box)
    scale = np.abs(D2 * psi2).max()
    assert scale > 1e-4 * box / n  # a real second-order term (~1e-2 of the first order here)
    np.testing.assert_allclose(d, D2 * psi2, rtol=0, atol=1e-9 * scale + 1e-11 * box)
    dv = (p2.vel - p1.vel) * math.sqrt(a)  # v_pec
    np.testing.assert_allclose(dv, a * LCDM.hubble(a) * 2 * om ** (6 / 11) * D2 * psi2,
                               rtol=0, atol=1e-9 * np.abs(dv).max())


def test_make_ics_registration_and_errors():
    p = make_ics("cosmo_box", {"n": 8, "box": "40 Mpc", "z_start": 99, "lpt": 1}, GADGET,
                 seed=1)
    assert p.n == 512 and p.pos.max() < 40000.0
    # make_ics hands the generator the run's units: a Mpc system gives a 100 (Mpc/h) box
    r = make_ics("cosmo_box", {"n": 8, "lpt": 1}, UnitSystem("1 Mpc", "1e10 Msun", "1 km/s"))
    assert 50.0 < r.pos.max() < 100.0
    with pytest.raises(ValueError, match="omega_baryon > 0"):
        cosmo_box(8, gas=True, omega_baryon=0.0)
    with pytest.raises(ValueError, match="lpt"):
        cosmo_box(8, lpt=3)
    with pytest.raises(ValueError, match="disagree"):
        cosmo_box(8, a_start=0.1, z_start=3.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        make_ics("cosmo_box", {"n": 8, "sigma_8": 0.8}, GADGET)
    # other units, given explicitly: box 100 Mpc/h in Mpc units
    q = cosmo_box(8, units=UnitSystem("1 Mpc", "1e10 Msun", "1 km/s"), lpt=1)
    assert q.pos.max() < 100.0


# ----------------------------------------------------------------------------------------------
# the Zel'dovich pancake: exact solution


L = 64000.0
A_C = 0.5  # z_c = 1
A_I = 1.0 / 101.0


def test_pancake_mass_conservation_and_inversion():
    a = 0.45  # s = 0.9: density contrast 10 at the mid-plane
    x = np.linspace(0.0, L, 4001)[:-1]
    sol = zeldovich_pancake(x, a, box=L, a_caustic=A_C, coordinate="eulerian")
    # periodic trapezoid rule: spectrally accurate for this smooth periodic density
    assert sol.density_ratio.mean() == pytest.approx(1.0, rel=1e-10)
    back = zeldovich_pancake(sol.q, a, box=L, a_caustic=A_C)
    np.testing.assert_allclose(back.x, x, rtol=0, atol=1e-10 * L)
    assert sol.density_ratio.max() == pytest.approx(10.0, rel=1e-6)  # at x = L/2 exactly
    # periodic images map to images
    q2 = pancake_lagrangian(x[:5] + L, a, box=L, a_caustic=A_C)
    np.testing.assert_allclose(q2, sol.q[:5] + L, rtol=0, atol=1e-9 * L)
    with pytest.raises(ValueError, match="caustic"):
        zeldovich_pancake(x, A_C, box=L, a_caustic=A_C)
    with pytest.raises(ValueError, match="caustic"):
        pancake_lagrangian(x, 0.6, box=L, a_caustic=A_C)


@pytest.mark.parametrize("cosmo", [None, LCDM], ids=["eds", "lcdm"])
def test_pancake_velocity_is_a_dxdt(cosmo):
    q = np.linspace(0.0, L, 64, endpoint=False)
    a, da = 0.2, 1e-5
    kw = dict(box=L, a_caustic=A_C, cosmology=cosmo)
    sol = zeldovich_pancake(q, a, **kw)
    dxda = (zeldovich_pancake(q, a + da, **kw).x - zeldovich_pancake(q, a - da, **kw).x) / (2 * da)
    H = 0.1 * a ** -1.5 if cosmo is None else cosmo.hubble(a)
    v_ref = a * dxda * a * H  # v_pec = a dx/dt, dt = da / (a H)
    # central difference: O(da^2) ~ 1e-10 truncation, round-off ~1e-16 L / da ~ 1e-11 of v
    np.testing.assert_allclose(sol.v_pec, v_ref, rtol=0, atol=1e-7 * np.abs(v_ref).max())
    np.testing.assert_allclose(sol.vel_gadget, sol.v_pec / math.sqrt(a), rtol=1e-14)
    np.testing.assert_allclose(sol.momentum, a * sol.v_pec, rtol=1e-14)


def test_pancake_gas_is_adiabatic():
    q = np.linspace(0.0, L, 50, endpoint=False)
    gamma = 5.0 / 3.0
    entropies = []
    for a in (A_I, 0.1, 0.3, 0.49):
        s = zeldovich_pancake(q, a, box=L, a_caustic=A_C, T_init=100.0, a_init=A_I)
        rho_phys = s.density_ratio / a ** 3
        entropies.append(s.T / rho_phys ** (gamma - 1))  # T / rho_phys^(gamma-1) is conserved
    for e in entropies[1:]:
        np.testing.assert_allclose(e, entropies[0], rtol=1e-12)
    # at a_i the mean-density gas (cos k(q - L/2) = 0) is at T_init
    s = zeldovich_pancake(np.array([L / 4]), A_I, box=L, a_caustic=A_C, T_init=100.0,
                          a_init=A_I)
    assert s.T[0] == pytest.approx(100.0, rel=1e-12)


# ----------------------------------------------------------------------------------------------
# the Zel'dovich pancake: initial conditions


def test_pancake_ics_match_swift_closed_form():
    n = 16
    p = zeldovich_pancake_ics(n)
    dx = L / n
    g = (np.arange(n) + 0.5) * dx
    qx = np.meshgrid(g, g, g, indexing="ij")[0].ravel() - L / 2  # relative to the mid-plane
    k = 2 * math.pi / L
    zfac = (1 + 1.0) / (1 + 100.0)
    H0 = 0.1
    # SWIFT's makeIC.py (EdS): x = q - zfac sin(kq)/k; v_pec = -H0 (1+z_c)/sqrt(1+z_i) sin/k
    x_ref = qx - zfac * np.sin(k * qx) / k + L / 2
    v_ref = -H0 * 2.0 / math.sqrt(101.0) * np.sin(k * qx) / k
    np.testing.assert_allclose(p.pos[:, 0], x_ref, rtol=0, atol=1e-10 * L)
    np.testing.assert_allclose(p.vel[:, 0], v_ref * math.sqrt(101.0), rtol=1e-12,
                               atol=1e-12 * np.abs(v_ref).max())  # u = v_pec / sqrt(a)
    assert np.all(p.vel[:, 1:] == 0)
    rho_mean = 3 * H0 ** 2 / (8 * math.pi * GADGET.G)
    np.testing.assert_allclose(p.rho, rho_mean / (1 - zfac * np.cos(k * qx)), rtol=1e-12)
    assert p.mass.sum() == pytest.approx(rho_mean * L ** 3, rel=1e-12)
    mu = 4 / (1 + 3 * X_H)
    T = 100.0 * (1 / (1 - zfac * np.cos(k * qx))) ** (2 / 3)
    u_ref = (const.k_B * T * u.K / ((2 / 3) * mu * const.m_p)).to_value(u.km ** 2 / u.s ** 2)
    np.testing.assert_allclose(p.u, u_ref, rtol=1e-12)
    assert np.all(p.ptype == 0)


def test_pancake_ics_dark_matter_and_registry():
    p = make_ics("zeldovich_pancake", {"n": 8, "dark_matter": True, "omega_baryon": 0.2},
                 GADGET)
    gas, dm = p.ptype == 0, p.ptype == 1
    assert gas.sum() == dm.sum() == 512
    assert p.mass[gas].sum() / p.mass.sum() == pytest.approx(0.2, rel=1e-12)
    # dark matter follows the same exact solution from its own lattice
    g = np.arange(8) * L / 8
    qx = np.meshgrid(g, g, g, indexing="ij")[0].ravel()
    ref = zeldovich_pancake(qx, A_I, box=L, a_caustic=A_C)
    np.testing.assert_allclose(p.pos[dm, 0], np.mod(ref.x, L), rtol=0, atol=1e-10 * L)
    np.testing.assert_allclose(p.vel[dm, 0], ref.vel_gadget, rtol=1e-12,
                               atol=1e-12 * np.abs(ref.vel_gadget).max())
    with pytest.raises(ValueError, match="omega_baryon"):
        zeldovich_pancake_ics(8, dark_matter=True)
    with pytest.raises(ValueError, match="z_init > z_caustic"):
        zeldovich_pancake_ics(8, z_init=0.5)
