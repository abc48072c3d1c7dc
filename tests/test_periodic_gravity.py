"""Periodic gravity (treesph.periodic): Ewald sums against an independent brute-force image sum,
the potential's zero, lattices, TreePM against direct Ewald summation, conservation, the box
boundary, the mesh far field, and bad input."""

import math

import numpy as np
import pytest

from treesph.periodic import (
    EWALD_PSI0,
    default_pm_grid,
    ewald_correction,
    ewald_direct,
    ewald_field,
    periodic_accelerations,
    wrap_positions,
)
from treesph.periodic.ewald import ALPHA_L, ewald_table
from treesph.periodic.short_range import split_factors, split_polynomials

L = 1.0


# ------------------------------------------------------------- independent brute-force sums

def _prism_terms(x, y, z):
    """Corner terms of the field (g) and potential (phi) of a uniform box, G = rho = 1.

    Closed forms for a rectangular prism (e.g. Nagy 1966, Geophysics 31, 362), corner
    coordinates relative to the field point; ln(a + r) written stably for a < 0.
    """
    r = np.sqrt(x * x + y * y + z * z)

    def log_(a):
        return np.where(a >= 0, np.log(a + r), np.log((r * r - a * a) / (r - a)))

    def atan_(a, b, c, power):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a != 0, a**power * np.arctan(b * c / (a * r)), 0.0)

    gx = y * log_(z) + z * log_(y) - atan_(x, y, z, 1)
    gy = z * log_(x) + x * log_(z) - atan_(y, z, x, 1)
    gz = x * log_(y) + y * log_(x) - atan_(z, x, y, 1)
    phi = (x * y * log_(z) + y * z * log_(x) + z * x * log_(y)
           - 0.5 * (atan_(x, y, z, 2) + atan_(y, z, x, 2) + atan_(z, x, y, 2)))
    return gx, gy, gz, phi


def uniform_cube_field(t, centres, half):
    """Acceleration (M, 3) and potential (M,) at point t of unit-density cubes (G = 1)."""
    acc = np.zeros(centres.shape)
    pot = np.zeros(centres.shape[0])
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                gx, gy, gz, ph = _prism_terms(centres[:, 0] + sx * half - t[0],
                                              centres[:, 1] + sy * half - t[1],
                                              centres[:, 2] + sz * half - t[2])
                s = sx * sy * sz
                acc[:, 0] -= s * gx
                acc[:, 1] -= s * gy
                acc[:, 2] -= s * gz
                pot -= s * ph
    return acc, pot


def neutral_cell_sum(dx, k):
    """Field at dx of a unit mass at the origin, its images and the background, by brute force.

    The sum runs over the (2k+1)^3 cells centred on the source's images; each cell is the
    point mass minus a uniform cube of the same mass (the background's share). Such a cell
    has no monopole, dipole or quadrupole (a cube's second moment is isotropic), so the sum
    converges absolutely, the force like k^-5 (measured: 7e-11 relative at k = 16); it is
    independent of Ewald's splitting and of any Fourier sum.
    """
    n = np.arange(-k, k + 1, dtype=np.float64)
    cells = np.stack(np.meshgrid(n, n, n, indexing="ij"), -1).reshape(-1, 3)
    d = dx[None, :] - cells
    r = np.linalg.norm(d, axis=1)
    a_pt = -(d / r[:, None] ** 3).sum(axis=0)
    p_pt = -(1.0 / r).sum()
    a_cube, p_cube = uniform_cube_field(dx, cells, 0.5)
    return a_pt - a_cube.sum(axis=0), p_pt - p_cube.sum()


def test_uniform_cube_field_matches_quadrature():
    # the brute-force reference's building block against a 40^3-point Gauss-Legendre rule
    t = np.array([0.3, -0.2, 0.7])
    centres = np.array([[0.0, 0.0, 0.0], [3.0, -2.0, 1.5]])
    acc, pot = uniform_cube_field(t, centres, 0.5)
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * x, 0.5 * w
    for c, a_ref, p_ref in zip(centres, acc, pot):
        X, Y, Z = np.meshgrid(x + c[0], x + c[1], x + c[2], indexing="ij")
        W = w[:, None, None] * w[None, :, None] * w[None, None, :]
        d = np.stack([X - t[0], Y - t[1], Z - t[2]], -1)
        r = np.linalg.norm(d, axis=-1)
        # 1e-9: the quadrature of the near cube (t is inside it: 1/r is singular) is good
        # to ~1e-10 at 40 points; the far cube to round-off
        np.testing.assert_allclose(a_ref, (W[..., None] * d / r[..., None] ** 3).sum((0, 1, 2)),
                                   rtol=0, atol=1e-9)
        assert abs(p_ref + (W / r).sum()) < 1e-9


def test_ewald_force_matches_brute_force_image_sum():
    """Two particles: the Ewald force (exact sums) against the neutral-cell image sum."""
    rng = np.random.default_rng(3)
    dxs = rng.uniform(-0.5, 0.5, size=(3, 3))
    a_ew, p_ew = ewald_field(dxs, L)
    p_bf = []
    for dx, a in zip(dxs, a_ew):
        a_bf, p = neutral_cell_sum(dx, 16)
        p_bf.append(p)
        # 1e-9: the brute-force sum at k = 16 is converged to ~1e-10 (measured 7e-11)
        assert np.linalg.norm(a_bf - a) / np.linalg.norm(a) < 1e-9
    # Potential differences converge as fast as forces (the slowly converging k^-2 part of
    # the cell sum is the same constant everywhere); 1e-9 for the same reason
    p_bf = np.array(p_bf)
    np.testing.assert_allclose(p_bf - p_bf[0], p_ew - p_ew[0], rtol=0, atol=1e-9)


def test_potential_zero_is_the_box_mean():
    """The Ewald potential has zero mean over the box (k = 0 mode removed), two ways."""
    # (1) quadrature: mean(phi) = mean(psi) - mean(1/r); psi is smooth in the octant
    x, w = np.polynomial.legendre.leggauss(16)
    x, w = 0.25 * (x + 1.0), 0.25 * w
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    W = (w[:, None, None] * w[None, :, None] * w[None, None, :]).ravel()
    _, psi = ewald_correction(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1), L)
    mean_psi = 8.0 * (W * psi).sum()  # eight octants by symmetry
    _, p_cube = uniform_cube_field(np.zeros(3), np.zeros((1, 3)), 0.5)  # = -int 1/r
    # 1e-10: the truncation of the Ewald sums (1e-11) and the 16^3-point rule
    assert abs(mean_psi + p_cube[0]) < 1e-10
    # (2) the brute-force cell sum's constant: its box mean is (2 pi / 3) * (second moment
    # of a cell, -L^2/4) = -pi/6 (G m / L); its k^-2 convergence is Richardson-extrapolated
    dx = np.array([0.17, -0.31, 0.05])
    _, p_ew = ewald_field(dx[None], L)
    p8 = neutral_cell_sum(dx, 8)[1]
    p16 = neutral_cell_sum(dx, 16)[1]
    # 5e-6: the extrapolation's remainder (measured 1.8e-6); without the pi/6 the error
    # would be 0.52, without extrapolation 2.4e-5
    assert abs((4.0 * p16 - p8) / 3.0 + math.pi / 6.0 - p_ew[0]) < 5e-6


def test_ewald_sums_converged_and_alpha_independent():
    # alpha only moves terms between the real- and Fourier-space sums: other alphas (with
    # more terms) and twice the terms agree to 1e-10 relative (measured 1e-11, the real
    # sum's truncation at |n_i| <= 2)
    d = np.random.default_rng(1).uniform(-0.5, 0.5, size=(200, 3))
    f0, p0 = ewald_field(d, L)
    scale = np.linalg.norm(f0, axis=1).min()
    for kw in ({"alpha_l": 1.5, "n_real": 4, "n_fourier": 6},
               {"alpha_l": 2.5, "n_real": 4, "n_fourier": 6},
               {"alpha_l": ALPHA_L, "n_real": 4, "n_fourier": 6}):
        f, p = ewald_field(d, L, **kw)
        assert np.abs(f - f0).max() / scale < 1e-10
        assert np.abs(p - p0).max() < 1e-10


def test_self_image_constant():
    # psi(0): the simple-cubic lattice constant (GADGET-2 potential.c uses 2.8372975)
    _, psi0 = ewald_correction(np.zeros((1, 3)), L)
    assert abs(psi0[0] - EWALD_PSI0) < 1e-13
    assert abs(EWALD_PSI0 - 2.8372975) < 1e-7
    # box size scaling: psi ~ 1/L, correction force ~ 1/L^2
    d = np.array([[0.1, 0.2, -0.3]])
    f1, p1 = ewald_correction(d, 1.0)
    f3, p3 = ewald_correction(3.0 * d, 3.0)
    np.testing.assert_allclose(f3, f1 / 9.0, rtol=1e-13)
    np.testing.assert_allclose(p3, p1 / 3.0, rtol=1e-13)


def test_table_matches_exact_correction():
    """GADGET-2's trilinear table against the exact sums, per pair."""
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, L, size=(60, 3))
    m = rng.uniform(0.5, 1.5, 60)
    acc_t, pot_t = ewald_direct(pos, m, L)
    acc_x, pot_x = ewald_direct(pos, m, L, exact=True)
    err = np.linalg.norm(acc_t - acc_x, axis=1) / np.linalg.norm(acc_x, axis=1)
    # EN = 64 (spacing L/128): per pair, the interpolated correction is good to a median
    # 2e-5 of the pair force (max 1.5e-3 near the faces |x_i| = L/2, where the other images
    # curve it and the pair force itself vanishes); on these sums median 8e-6, max 5.4e-5
    assert np.median(err) < 3e-5
    assert err.max() < 2e-4
    # psi is tabulated as psi + (2 pi / 3) x^2 (harmonic: no interpolation bias): measured
    # 2.3e-6 of the potential's spread (3e-4 without the trick)
    assert np.abs(pot_t - pot_x).max() < 1e-5 * np.ptp(pot_x)
    tab = ewald_table()
    assert tab.shape == (65, 65, 65, 4) and np.isfinite(tab).all()


# --------------------------------------------------------------------------- lattices

def _lattice(n1, offset=0.5):
    g = (np.arange(n1) + offset) * (L / n1)
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def test_lattice_force_vanishes_and_potential_is_madelung():
    for n1, exact in ((8, False), (4, True)):
        pos = _lattice(n1)
        n = pos.shape[0]
        m = np.full(n, 1.0 / n)
        unit = m[0] / (L / n1) ** 2  # G m / a^2: one neighbour's force
        acc, pot = ewald_direct(pos, m, L, exact=exact)
        # zero by symmetry; 1e-10 G m / a^2: the Ewald sums' truncation (1e-11) times the
        # neighbours at exactly L/2, which have no mirror partner (measured 1e-11)
        assert np.abs(acc).max() < 1e-10 * unit
        # a lattice of spacing a is a periodic box of side a holding one particle:
        # pot = EWALD_PSI0 G m / a at every site (the sc lattice constant)
        np.testing.assert_allclose(pot, EWALD_PSI0 * m[0] * n1 / L, rtol=1e-9)
    pos = _lattice(8)
    m = np.full(512, 1.0 / 512)
    unit = m[0] / (L / 8) ** 2
    acc, pot = periodic_accelerations(pos, m, 0.0, L, theta=0.5)
    # TreePM: the mesh is exactly symmetric (CIC + four-point differences); the tree's
    # float32 lists leave ~1e-7 of the neighbour forces (measured 5e-7 G m / a^2)
    assert np.abs(acc).max() < 1e-5 * unit


# ------------------------------------------------------------------ TreePM against Ewald

def _plummer_spheres(rng, n_sph, n_each, n_bg, a):
    parts = [rng.uniform(0, L, size=(n_bg, 3))]
    for c in rng.uniform(0, L, size=(n_sph, 3)):
        r = np.minimum(a / np.sqrt(rng.random(n_each) ** (-2.0 / 3.0) - 1.0), 10 * a)
        d = rng.normal(size=(n_each, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        parts.append(c + d * r[:, None])
    return wrap_positions(np.concatenate(parts), L)


@pytest.fixture(scope="module", params=["random", "plummer"])
def config(request):
    rng = np.random.default_rng(5)
    if request.param == "random":
        pos = rng.uniform(0, L, size=(4096, 3))
    else:  # three Plummer spheres (a = L/50) in a uniform background
        pos = _plummer_spheres(np.random.default_rng(7), 3, 1000, 1096, 0.02)
    n = pos.shape[0]
    m = np.full(n, 1.0 / n)
    eps = 0.002
    acc, pot = ewald_direct(pos, m, L, softening=eps)
    return request.param, pos, m, eps, acc, pot


# measured (N = 4096, pm_grid 16, theta 0.5): random median 4.3e-3, p99 2.6e-2 (three other
# seeds: 4.0-4.1e-3, 2.4-2.5e-2); Plummer 4.6e-4, 1.8e-2. The bounds are ~1.5x these: the
# error is GADGET-2's (CIC mesh + four-point differences, ~1% pair-force error at r ~ 2-4
# r_s; it falls with larger ASMTH), not a tolerance to widen.
BOUNDS = {"random": (6.5e-3, 4e-2), "plummer": (1e-3, 3e-2)}


def test_treepm_matches_ewald(config):
    name, pos, m, eps, acc_ref, pot_ref = config
    acc, pot = periodic_accelerations(pos, m, eps, L, theta=0.5)
    err = np.linalg.norm(acc - acc_ref, axis=1) / np.linalg.norm(acc_ref, axis=1)
    med_max, p99_max = BOUNDS[name]
    assert np.median(err) < med_max
    assert np.percentile(err, 99) < p99_max
    # the potential in the same convention (zero box mean, own images kept): measured
    # p99 3.3e-2 (random) and 6e-3 (Plummer) of the potential's spread across particles
    assert np.percentile(np.abs(pot - pot_ref), 99) < 0.05 * pot_ref.std()


def test_treepm_theta_zero_isolates_the_mesh_error(config):
    # theta = 0 opens every node: what is left is the mesh's (PM + split) error, which
    # therefore bounds the TreePM error from below; a tree bug would show here as a gap
    name, pos, m, eps, acc_ref, _ = config
    acc0, _ = periodic_accelerations(pos, m, eps, L, theta=0.0)
    acc5, _ = periodic_accelerations(pos, m, eps, L, theta=0.5)
    e0 = np.median(np.linalg.norm(acc0 - acc_ref, axis=1) / np.linalg.norm(acc_ref, axis=1))
    e5 = np.median(np.linalg.norm(acc5 - acc_ref, axis=1) / np.linalg.norm(acc_ref, axis=1))
    assert e0 <= e5 * 1.05  # the tree adds error (5%: noise of a median over 4096)
    assert e0 < BOUNDS[name][0]


def test_treepm_momentum(config):
    _, pos, m, eps, _, _ = config
    acc, _ = periodic_accelerations(pos, m, eps, L, theta=0.5)
    total = np.linalg.norm((m[:, None] * acc).sum(axis=0))
    scale = (m * np.linalg.norm(acc, axis=1)).sum()
    # the mesh force is antisymmetric exactly; the tree's Barnes-Hut nodes are not
    # (measured 2.5e-6 random, 6.5e-6 Plummer at theta = 0.5)
    assert total < 1e-4 * scale


def test_active_subset_matches_full_evaluation(config):
    _, pos, m, eps, _, _ = config
    idx = np.random.default_rng(4).choice(pos.shape[0], 300, replace=False)
    # theta = 0: no node approximations, so both runs sum the same pairs, in other orders
    # and other float32 group frames (sums of ~3000 float32 terms: measured 3.5e-6 of the
    # largest potential, 1e-6 of the largest force)
    acc, pot = periodic_accelerations(pos, m, eps, L, theta=0.0)
    acc_a, pot_a = periodic_accelerations(pos, m, eps, L, theta=0.0, active=idx)
    np.testing.assert_allclose(acc_a, acc[idx], rtol=0,
                               atol=1e-5 * np.abs(acc).max())
    np.testing.assert_allclose(pot_a, pot[idx], rtol=0, atol=2e-5 * np.abs(pot).max())
    mask = np.zeros(pos.shape[0], bool)
    mask[idx] = True
    acc_m, _ = periodic_accelerations(pos, m, eps, L, theta=0.0, active=mask)
    np.testing.assert_allclose(acc_m, acc[np.sort(idx)], rtol=0, atol=1e-5 * np.abs(acc).max())


# --------------------------------------------------------------------- the box boundary

def test_mirror_symmetry_across_the_boundary():
    """A configuration mirrored in the plane x = 0 (= L): forces mirror, for both methods."""
    rng = np.random.default_rng(11)
    half = rng.uniform(0, L, size=(1000, 3))
    half[:, 0] = rng.uniform(0.001, 0.2, 1000)  # a slab next to x = 0 ...
    mirror = half.copy()
    mirror[:, 0] = L - half[:, 0]  # ... and its mirror image next to x = L
    pos = np.concatenate([half, mirror])
    m = np.full(2000, 1.0 / 2000)
    flip = np.array([-1.0, 1.0, 1.0])
    acc, _ = ewald_direct(pos, m, L, softening=0.001)
    # Ewald: exact symmetry up to the table's round-off
    np.testing.assert_allclose(acc[1000:], acc[:1000] * flip, rtol=0,
                               atol=1e-9 * np.abs(acc).max())
    accp, _ = periodic_accelerations(pos, m, 0.001, L, method="pm", pm_grid=32)
    # the mesh maps onto itself under x -> L - x (nodes at g L / N): exact up to round-off
    np.testing.assert_allclose(accp[1000:], accp[:1000] * flip, rtol=0,
                               atol=1e-9 * np.abs(accp).max())
    acct, _ = periodic_accelerations(pos, m, 0.001, L)
    err = np.linalg.norm(acct[1000:] - acct[:1000] * flip, axis=1) / np.linalg.norm(acc[:1000],
                                                                                     axis=1)
    # TreePM: the tree's nodes are not mirror images of each other; the asymmetry is at
    # the tree's error level (theta = 0.5; measured median 1e-4)
    assert np.median(err) < 2e-3


def test_force_continuous_across_the_boundary():
    """A probe just inside x = L and just inside x = 0 (2 delta apart through the boundary)."""
    rng = np.random.default_rng(12)
    pos = rng.uniform(0, L, size=(2000, 3))
    m = np.full(2001, 1.0 / 2001)
    delta = 1e-7
    probe = np.array([[L - delta, 0.37, 0.61], [delta, 0.37, 0.61]])
    acc = {}
    for k, p in enumerate(probe):
        allpos = np.concatenate([pos, p[None]])
        acc["ewald", k] = ewald_direct(allpos, m, L, softening=0.001, targets=[2000])[0][0]
        acc["pm", k] = periodic_accelerations(allpos, m, 0.001, L, method="pm",
                                              active=[2000])[0][0]
        acc["treepm", k] = periodic_accelerations(allpos, m, 0.001, L, active=[2000])[0][0]
    scale = np.linalg.norm(acc["ewald", 0])
    # Ewald and PM are continuous: a 2e-7 L step changes the force by ~1e-6 of it
    for meth in ("ewald", "pm"):
        assert np.linalg.norm(acc[meth, 0] - acc[meth, 1]) < 1e-5 * scale
    # the tree is continuous up to its node acceptances, which change across any cell edge
    # (measured 2e-4 here): bounded by the tree's own error
    assert np.linalg.norm(acc["treepm", 0] - acc["treepm", 1]) < 1e-2 * scale


def test_translation_with_wrapping():
    # shifting every particle (so that many cross the boundary) and wrapping leaves the
    # Ewald forces unchanged (to the table's round-off) and the TreePM forces within their
    # error (the mesh and the tree see a different discretisation)
    rng = np.random.default_rng(13)
    pos = rng.uniform(0, L, size=(1500, 3))
    m = np.full(1500, 1.0 / 1500)
    shifted = wrap_positions(pos + np.array([0.37, -0.21, 0.55]), L)
    a0, _ = ewald_direct(pos, m, L, softening=0.002)
    a1, _ = ewald_direct(shifted, m, L, softening=0.002)
    # 1e-6: the table's interpolation error differs between the two sets of separations
    assert np.linalg.norm(a1 - a0, axis=1).max() < 1e-6 * np.linalg.norm(a0, axis=1).max()
    t0, _ = periodic_accelerations(pos, m, 0.002, L)
    t1, _ = periodic_accelerations(shifted, m, 0.002, L)
    err = np.linalg.norm(t1 - t0, axis=1) / np.linalg.norm(a0, axis=1)
    assert np.median(err) < 1e-2  # twice the TreePM median error (random: 4e-3)


# ------------------------------------------------------------------- mesh and split alone

def test_pm_far_field_and_short_range_cutoff():
    """At separations >> r_s the mesh alone gives the Ewald force; the tree gives nothing."""
    rng = np.random.default_rng(14)
    grid = 32
    r_s = 1.25 * L / grid
    errs = []
    for _ in range(10):
        x0 = rng.uniform(0, L, 3)
        d = rng.normal(size=3)
        d *= 0.3 * L / np.linalg.norm(d)  # 7.7 r_s, beyond r_cut = 4.5 r_s
        pos = wrap_positions(np.array([x0, x0 + d]), L)
        m = np.array([1.0, 1e-6])
        a_pm, _ = periodic_accelerations(pos, m, 0.0, L, method="pm", pm_grid=grid)
        a_tp, _ = periodic_accelerations(pos, m, 0.0, L, pm_grid=grid)
        np.testing.assert_array_equal(a_tp, a_pm)  # the short-range part vanishes exactly
        a_ew, _ = ewald_field((pos[1] - pos[0])[None], L)
        errs.append(np.linalg.norm(a_pm[1] - a_ew[0]) / np.linalg.norm(a_ew[0]))
    assert 4.5 * r_s < 0.3 * L
    # measured: max 6e-3 (CIC aliasing); "within a few per cent"
    assert max(errs) < 2e-2


def test_split_polynomials():
    u = np.linspace(0.0, 2.25, 10001)
    sf, sp = split_factors(u)
    c = split_polynomials(4.5)
    x = u / 1.125 - 1.0
    # degree-16 Chebyshev fits: 9e-10 measured (float32 evaluation in the walk adds 1e-7)
    assert np.abs(np.polynomial.polynomial.polyval(x, c[0]) - sf).max() < 2e-9
    assert np.abs(np.polynomial.polynomial.polyval(x, c[1]) - sp).max() < 2e-9
    assert sf[0] == 1.0 and sp[0] == 1.0


def test_single_particle_and_scaling():
    pos = np.array([[0.3, 0.4, 0.5]])
    acc, pot = ewald_direct(pos, [2.0], L, G=3.0)
    assert np.abs(acc).max() < 1e-13
    assert pot[0] == pytest.approx(3.0 * 2.0 * EWALD_PSI0 / L, rel=1e-14)
    acc, pot = periodic_accelerations(pos, [2.0], 0.0, L, G=3.0)
    assert np.abs(acc).max() < 1e-12  # CIC + antisymmetric differences: no self-force
    # the mesh's own smoothed self-potential is good to ~3% at pm_grid 16 (measured 2.8%);
    # for many particles this error is G m / Delta per particle, negligible
    assert pot[0] == pytest.approx(3.0 * 2.0 * EWALD_PSI0 / L, rel=0.05)
    # G and box scaling: a = G m / L^2 f(x / L)
    rng = np.random.default_rng(15)
    p1 = rng.uniform(0, 1, size=(300, 3))
    m = rng.uniform(1, 2, 300)
    a1, q1 = periodic_accelerations(p1, m, 0.001, 1.0)
    a2, q2 = periodic_accelerations(5.0 * p1, m, 0.005, 5.0, G=2.0)
    np.testing.assert_allclose(a2, a1 * 2.0 / 25.0, rtol=1e-5, atol=1e-6 * np.abs(a2).max())
    np.testing.assert_allclose(q2, q1 * 2.0 / 5.0, rtol=1e-5, atol=1e-6 * np.abs(q2).max())


def test_default_pm_grid():
    assert default_pm_grid(1) == 16
    assert default_pm_grid(4096) == 16
    assert default_pm_grid(4097) == 32
    assert default_pm_grid(64**3) == 64
    assert default_pm_grid(64**3 + 1) == 128


def test_wrap_positions():
    pos = np.array([[-1e-20, 1.0, 2.5], [-0.25, 0.999, 7.0]])
    w = wrap_positions(pos, 1.0)
    assert ((w >= 0) & (w < 1.0)).all()
    np.testing.assert_allclose(w, [[0.0, 0.0, 0.5], [0.75, 0.999, 0.0]], atol=1e-15)


# -------------------------------------------------------------------------- bad input

def test_bad_input():
    pos = np.random.default_rng(0).uniform(0, 1, size=(10, 3))
    m = np.ones(10)
    with pytest.raises(ValueError, match="index 3 has y = 1.0"):
        bad = pos.copy()
        bad[3, 1] = 1.0
        periodic_accelerations(bad, m, 0.0, 1.0)
    with pytest.raises(ValueError, match="index 2 has x = -0.1"):
        bad = pos.copy()
        bad[2, 0] = -0.1
        ewald_direct(bad, m, 1.0)
    with pytest.raises(ValueError, match="not finite"):
        bad = pos.copy()
        bad[5, 2] = np.nan
        periodic_accelerations(bad, m, 0.0, 1.0)
    with pytest.raises(ValueError, match="cubic"):
        periodic_accelerations(pos, m, 0.0, [1.0, 1.0, 2.0])
    for box in (0.0, -1.0, np.inf, "1", [1.0, 1.0]):
        with pytest.raises(ValueError, match="box"):
            periodic_accelerations(pos, m, 0.0, box)
    with pytest.raises(ValueError, match="softening"):
        periodic_accelerations(pos, m, -0.1, 1.0)
    with pytest.raises(ValueError, match="softening.*r_s"):
        periodic_accelerations(pos, m, 0.2, 1.0)  # 2.8 eps beyond r_cut
    with pytest.raises(ValueError, match="mass"):
        periodic_accelerations(pos, np.zeros(10), 0.0, 1.0)
    for grid in (4, 7.5, True, 10**6):
        with pytest.raises(ValueError, match="pm_grid"):
            periodic_accelerations(pos, m, 0.0, 1.0, pm_grid=grid)
    with pytest.raises(ValueError, match="half the box"):
        periodic_accelerations(pos, m, 0.0, 1.0, pm_grid=8)
    with pytest.raises(ValueError, match="method"):
        periodic_accelerations(pos, m, 0.0, 1.0, method="p3m")
    with pytest.raises(ValueError, match="theta"):
        periodic_accelerations(pos, m, 0.0, 1.0, theta=-1.0)
    with pytest.raises(ValueError, match="G"):
        periodic_accelerations(pos, m, 0.0, 1.0, G=0.0)
    with pytest.raises(ValueError, match="asmth"):
        periodic_accelerations(pos, m, 0.0, 1.0, asmth=np.nan)
    with pytest.raises(ValueError, match="shape"):
        periodic_accelerations(pos[:, :2], m, 0.0, 1.0)
    with pytest.raises(ValueError, match="active"):
        periodic_accelerations(pos, m, 0.0, 1.0, active=[0, 10])
    with pytest.raises(ValueError, match="same position"):
        ewald_direct(np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]]), [1.0, 1.0], 1.0)
    # an empty set is fine
    acc, pot = periodic_accelerations(np.zeros((0, 3)), np.zeros(0), 0.0, 1.0)
    assert acc.shape == (0, 3) and pot.shape == (0,)


# ------------------------------------------- tree with the Ewald correction ("tree_ewald")

@pytest.fixture(scope="module", params=["random", "plummer"])
def te_config(request):
    """~2000 particles, with the direct Ewald reference (same table, same softening)."""
    if request.param == "random":
        pos = np.random.default_rng(11).uniform(0, L, size=(2000, 3))
    else:  # two Plummer spheres (a = L/50) in a uniform background
        pos = _plummer_spheres(np.random.default_rng(11), 2, 600, 800, 0.02)
    n = pos.shape[0]
    m = np.full(n, 1.0 / n)
    eps = 0.002
    acc, pot = ewald_direct(pos, m, L, softening=eps)
    return request.param, pos, m, eps, acc, pot


# measured at theta = 0.5 (seeds 11, 12, 13): random median 1.1-1.3e-2, p99 7.5-9.2e-2;
# Plummer median 1.6-1.7e-3, p99 1.5-4.4e-2. Bounds ~1.5x the worst seed. The error is the
# monopole's (GADGET-2's walk has no quadrupoles): in a near-uniform periodic box the net
# force is a small residual of large, cancelling node forces, so its relative error is ~10x
# that of a clustered set (which is why GADGET-2 prefers TreePM there)
TE_BOUNDS = {"random": (1.9e-2, 0.14), "plummer": (2.5e-3, 6.5e-2)}
# max |pot - pot_ref| / max |pot_ref| at theta = 0.5: measured random 0.08-0.19 (the periodic
# potential of a uniform set is itself a small residual), Plummer 0.8-1.4e-3
TE_POT_BOUNDS = {"random": 0.3, "plummer": 2.5e-3}


def _rel_err(acc, ref):
    return np.linalg.norm(acc - ref, axis=1) / np.linalg.norm(ref, axis=1)


def test_tree_ewald_matches_ewald(te_config):
    name, pos, m, eps, acc_ref, pot_ref = te_config
    acc, pot = periodic_accelerations(pos, m, eps, L, method="tree_ewald", theta=0.5)
    err = _rel_err(acc, acc_ref)
    med_max, p99_max = TE_BOUNDS[name]
    assert np.median(err) < med_max
    assert np.percentile(err, 99) < p99_max
    assert np.abs(pot - pot_ref).max() < TE_POT_BOUNDS[name] * np.abs(pot_ref).max()


def test_tree_ewald_converges_to_ewald_as_theta_falls(te_config):
    _, pos, m, eps, acc_ref, pot_ref = te_config
    med = []
    for theta in (0.7, 0.5, 0.3):
        acc, _ = periodic_accelerations(pos, m, eps, L, method="tree_ewald", theta=theta)
        med.append(np.median(_rel_err(acc, acc_ref)))
    # monopole errors fall like theta^2 or faster: measured ratios 2.6-2.8 (0.7 -> 0.5) and
    # 6 to 1e12 (0.5 -> 0.3; at N = 2000 theta = 0.3 opens nearly every node of a uniform set)
    assert med[1] < 0.5 * med[0] and med[2] < 0.5 * med[1]
    # theta = 0 opens every node: the same pairs as ewald_direct (same spline, same table),
    # summed in another order (measured 2e-14 relative, p99)
    acc, pot = periodic_accelerations(pos, m, eps, L, method="tree_ewald", theta=0.0)
    assert np.percentile(_rel_err(acc, acc_ref), 99) < 1e-12
    np.testing.assert_allclose(pot, pot_ref, rtol=0, atol=1e-12 * np.abs(pot_ref).max())


def test_tree_ewald_lattice():
    pos = _lattice(8)
    n = pos.shape[0]
    m = np.full(n, 1.0 / n)
    unit = m[0] / (L / 8) ** 2  # one neighbour's force
    for theta in (0.5, 0.7):
        acc, pot = periodic_accelerations(pos, m, 0.0, L, method="tree_ewald", theta=theta)
        # every node is a cube of lattice sites: its quadrupole is isotropic and its odd
        # moments vanish, so the monopole's error is of hexadecapole order and cancels by
        # the lattice's symmetry; lattice separations fall on table points (exact
        # interpolation). Measured 1e-11 G m / a^2; 1e-10 as for ewald_direct. (Without the
        # L/4 node-size rule theta = 0.7 gave 2e-2 here.)
        assert np.abs(acc).max() < 1e-10 * unit
        # Madelung: EWALD_PSI0 G m / a at every site (measured 5e-12 relative)
        np.testing.assert_allclose(pot, EWALD_PSI0 * m[0] * 8 / L, rtol=1e-9)


def test_tree_ewald_active_subset(te_config):
    _, pos, m, eps, _, _ = te_config
    idx = np.random.default_rng(4).choice(pos.shape[0], 300, replace=False)
    acc, pot = periodic_accelerations(pos, m, eps, L, method="tree_ewald", theta=0.5)
    # one walk per target, the same with or without the others: the same sums (measured
    # identical; 1e-12 leaves room for another vectorisation of the loop)
    acc_a, pot_a = periodic_accelerations(pos, m, eps, L, method="tree_ewald", theta=0.5,
                                          active=idx)
    np.testing.assert_allclose(acc_a, acc[idx], rtol=0, atol=1e-12 * np.abs(acc).max())
    np.testing.assert_allclose(pot_a, pot[idx], rtol=0, atol=1e-12 * np.abs(pot).max())
    mask = np.zeros(pos.shape[0], bool)
    mask[idx] = True
    acc_m, _ = periodic_accelerations(pos, m, eps, L, method="tree_ewald", theta=0.5,
                                      active=mask)
    np.testing.assert_allclose(acc_m, acc[np.sort(idx)], rtol=0,
                               atol=1e-12 * np.abs(acc).max())


def test_tree_ewald_ignores_mesh_options_and_checks_input():
    pos = np.random.default_rng(3).uniform(0, L, size=(64, 3))
    m = np.full(64, 1.0 / 64)
    # pm_grid 8 would put TreePM's cutoff beyond L/2; the tree+Ewald method has no cutoff
    acc8, _ = periodic_accelerations(pos, m, 0.01, L, method="tree_ewald", pm_grid=8)
    acc, _ = periodic_accelerations(pos, m, 0.01, L, method="tree_ewald")
    np.testing.assert_array_equal(acc8, acc)
    with pytest.raises(ValueError, match="theta"):
        periodic_accelerations(pos, m, 0.01, L, method="tree_ewald", theta=-0.1)
    with pytest.raises(ValueError, match="same position"):
        periodic_accelerations(np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]]), [1.0, 1.0], 0.0,
                               L, method="tree_ewald", theta=0.0)
