"""Adaptive gravitational softening of the gas (Price & Monaghan 2007): the mean pair rule in
the tree against direct summation, d phi / d h against finite differences, the zeta and
correction sums against a brute-force reference, momentum conservation, and the energy
conservation the correction exists for."""

import numpy as np
import pytest

from treesph import gravity
from treesph._softening import SPLINE_SUPPORT_PER_EPS, spline_pair
from treesph.hydro.gravsoft import adaptive_softening_terms, dphi_dh, softening_self_energy
from treesph.hydro.sph import GasTree, density, hydro_forces
from treesph.kernels import dW_dr

GAMMA = 5.0 / 3.0


def plummer_positions(n, seed=0):
    rng = np.random.default_rng(seed)
    r = 1.0 / np.sqrt(rng.random(n) ** (-2.0 / 3.0) - 1.0)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return d * r[:, None]


def uniform_ball(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, size=(3 * n, 3))
    return np.ascontiguousarray(x[(x ** 2).sum(1) < 1.0][:n])


def rel_err(a, ref):
    return np.linalg.norm(a - ref, axis=1) / np.linalg.norm(ref, axis=1)


def imbalance(mass, a):
    """|sum m a| relative to sum m |a|: 0 for pairwise antisymmetric forces."""
    return np.abs((mass[:, None] * a).sum(0)).max() / (mass * np.linalg.norm(a, axis=1)).sum()


@pytest.fixture(scope="module")
def plummer_gas():
    """A Plummer sphere whose softening supports are its SPH supports (h spans ~100x)."""
    n = 5000
    pos = plummer_positions(n, 3)
    mass = np.full(n, 1.0 / n)
    d = density(pos, mass)
    eps = d.h / SPLINE_SUPPORT_PER_EPS
    acc_d, pot_d = gravity.direct(pos, mass, eps, pair_softening="mean")
    return pos, mass, d, eps, acc_d, pot_d


# ------------------------------------------------------------------------ the mean pair rule

def test_mean_rule_is_the_average_of_the_two_softened_pairs():
    # two particles inside each other's (different) supports: the pair force of the mean rule
    # is [f(r, h_1) + f(r, h_2)] / 2 from the spline kernel itself, not f(r, max h)
    pos = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    mass = np.array([1.0, 2.0])
    h = np.array([0.5, 1.2])
    r2 = 0.09
    (f1, p1), (f2, p2) = spline_pair(r2, h[0], 1 / h[0]), spline_pair(r2, h[1], 1 / h[1])
    fmax, _ = spline_pair(r2, h[1], 1 / h[1])
    for fn in (gravity.direct, gravity.accelerations):
        acc, pot = fn(pos, mass, h / SPLINE_SUPPORT_PER_EPS, pair_softening="mean")
        np.testing.assert_allclose(acc[0, 0], 2.0 * 0.5 * (f1 + f2) * 0.3, rtol=1e-6)
        np.testing.assert_allclose(pot[0], 2.0 * 0.5 * (p1 + p2), rtol=1e-6)
        # pair forces equal and opposite
        np.testing.assert_allclose(mass[0] * acc[0], -mass[1] * acc[1], rtol=1e-6)
        acc_max, _ = fn(pos, mass, h / SPLINE_SUPPORT_PER_EPS)
        np.testing.assert_allclose(acc_max[0, 0], 2.0 * fmax * 0.3, rtol=1e-6)
    # the rules differ here by a factor ~2, so the option cannot be silently ignored
    assert abs(f1 + f2) / 2 > 1.5 * abs(fmax)


def test_tree_mean_rule_matches_direct(plummer_gas):
    pos, mass, _, eps, acc_d, pot_d = plummer_gas
    acc, pot = gravity.accelerations(pos, mass, eps, theta=0.5, pair_softening="mean")
    # p99 bound at theta = 0.5 with quadrupoles as tests/test_gravity.py (2e-3, about 2x its
    # measured value there); measured here 5.3e-4, the same as the max rule's on these
    # particles (the rules share the node acceptance)
    err = rel_err(acc, acc_d)
    assert np.percentile(err, 99) < 2e-3, np.percentile(err, 99)
    assert np.percentile(np.abs(pot - pot_d) / np.abs(pot_d), 99) < 2e-3
    # theta = 0: every pair explicit, float32 lists: single-precision round-off (measured
    # median 9e-8, max 7e-7; bounds as test_gravity's theta = 0 test)
    acc0, pot0 = gravity.accelerations(pos, mass, eps, theta=0.0, pair_softening="mean")
    err0 = rel_err(acc0, acc_d)
    assert np.median(err0) < 1e-6 and err0.max() < 2e-5
    np.testing.assert_allclose(pot0, pot_d, rtol=2e-6)
    # the max rule is a different force here (softenings differ pair by pair): measured p99
    # difference 0.019, 36x the tree error above; require 10x
    acc_max, _ = gravity.direct(pos, mass, eps)
    assert np.percentile(rel_err(acc_max, acc_d), 99) > 10 * np.percentile(err, 99)
    # direct summation with the mean rule is pairwise antisymmetric: round-off only
    assert imbalance(mass, acc_d) < 1e-13


def test_tree_mean_rule_active_subset(plummer_gas):
    pos, mass, _, eps, acc_d, _ = plummer_gas
    idx = np.arange(0, pos.shape[0], 7)
    acc, _ = gravity.accelerations(pos, mass, eps, theta=0.5, pair_softening="mean",
                                   active=idx)
    assert np.percentile(rel_err(acc, acc_d[idx]), 99) < 2e-3  # as the full set above
    accd, _ = gravity.direct(pos, mass, eps, pair_softening="mean", active=idx)
    np.testing.assert_allclose(accd, acc_d[idx], rtol=1e-12, atol=0)


def test_pair_softening_bad_input():
    pos = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ValueError, match="pair_softening"):
        gravity.accelerations(pos, 1.0, 0.1, pair_softening="min")
    with pytest.raises(ValueError, match="pair_softening"):
        gravity.direct(pos, 1.0, 0.1, pair_softening="min")
    with pytest.raises(ValueError, match="kernel='spline'"):
        gravity.accelerations(pos, 1.0, 0.1, kernel="plummer", pair_softening="mean")
    with pytest.raises(ValueError, match="h must be"):
        dphi_dh(0.1, 0.0)


# --------------------------------------------------------------------------- d phi / d h

def test_dphi_dh_matches_finite_differences():
    h = 0.7
    r = np.concatenate([np.linspace(0.0, 1.3 * h, 53), [0.5 * h, h]])
    dh = 1e-5 * h
    fd = np.array([(spline_pair(x * x, h + dh, 1 / (h + dh))[1]
                    - spline_pair(x * x, h - dh, 1 / (h - dh))[1]) / (2 * dh) for x in r])
    # central differences: truncation ~dh^2 phi''' ~ 1e-10 here, round-off ~1e-16/dh ~ 1e-11;
    # at the kinks u = 1/2 and 1 the one-sided errors are O(dh) (measured max 5.7e-10). 1e-8 of
    # the scale 1/h^2 = 2 leaves room for both and fails any wrong coefficient (>= 1e-2).
    np.testing.assert_allclose(dphi_dh(r, h), fd, rtol=0, atol=1e-8)
    # exact properties: 14/5 / h^2 at r = 0 (phi(0) = -14/5 / h), 0 beyond the support
    assert dphi_dh(0.0, h) == pytest.approx(2.8 / h ** 2, rel=1e-15)
    assert dphi_dh(1.01 * h, h) == 0.0


# ------------------------------------------------------- zeta and the correction, brute force

def _brute_force(pos, mass, h, rho, omega, G, others=None, box=None):
    """zeta and a_corr straight from the module docstring's equations, all pairs (numpy)."""
    dx = pos[:, None, :] - pos[None, :, :]
    if box is not None:
        dx -= box * np.round(dx / box)
    r = np.linalg.norm(dx, axis=2)
    dsum = (mass[None, :] * dphi_dh(r, h[:, None])).sum(1)
    if others is not None:
        opos, omass = others
        ro = np.linalg.norm(pos[:, None, :] - opos[None, :, :], axis=2)
        dsum += (omass[None, :] * dphi_dh(ro, h[:, None])).sum(1)
    zeta = -h / (3 * rho) * dsum
    c = zeta / omega
    bracket = c[:, None] * dW_dr(r, h[:, None]) + c[None, :] * dW_dr(r, h[None, :])
    rs = np.where(r > 0, r, 1.0)
    acc = -0.5 * G * ((mass[None, :] * bracket / rs)[:, :, None] * dx).sum(1)
    return zeta, acc


def test_zeta_and_correction_match_brute_force():
    n = 300
    rng = np.random.default_rng(5)
    pos = plummer_positions(n, 7)
    mass = rng.uniform(0.5, 1.5, n) / n
    d = density(pos, mass)
    others = (rng.normal(size=(40, 3)), rng.uniform(1, 3, 40) / n)
    G = 2.5
    active = rng.random(n) < 0.5
    gt = GasTree(pos, mass, d.h)
    zeta, acc = adaptive_softening_terms(gt, mass, d.h, d.rho, d.omega, active=active, G=G,
                                         others=others)
    zref, aref = _brute_force(pos, mass, d.h, d.rho, d.omega, G, others=others)
    # the same sums in another order: round-off (1e-12 allows ~1e4 ulp of cancellation)
    np.testing.assert_allclose(zeta, zref, rtol=1e-12)
    scale = np.abs(aref).max()
    np.testing.assert_allclose(acc[active], aref[active], rtol=0, atol=1e-12 * scale)
    assert np.all(acc[~active] == 0.0)
    assert np.all(zeta < 0)  # dphi/dh > 0, dh/drho < 0


def test_correction_periodic_box_is_translation_invariant():
    rng = np.random.default_rng(9)
    n, L = 400, 1.0
    pos = rng.uniform(0, L, size=(n, 3))
    mass = np.full(n, 1.0 / n)
    d = density(pos, mass, box=L)
    z1, a1 = adaptive_softening_terms(GasTree(pos, mass, d.h, box=L), mass, d.h, d.rho,
                                      d.omega)
    zref, aref = _brute_force(pos, mass, d.h, d.rho, d.omega, 1.0, box=L)
    np.testing.assert_allclose(z1, zref, rtol=1e-12)
    np.testing.assert_allclose(a1, aref, rtol=0, atol=1e-12 * np.abs(aref).max())
    # shifted across the boundary: the same physics, so the same numbers up to round-off
    shifted = np.mod(pos + np.array([0.37, 0.61, 0.05]), L)
    z2, a2 = adaptive_softening_terms(GasTree(shifted, mass, d.h, box=L), mass, d.h, d.rho,
                                      d.omega)
    np.testing.assert_allclose(z2, z1, rtol=1e-12)
    np.testing.assert_allclose(a2, a1, rtol=0, atol=1e-12 * np.abs(a1).max())


def test_momentum_conserved_to_round_off():
    n = 500
    pos = uniform_ball(n, 4)
    mass = np.random.default_rng(4).uniform(0.5, 1.5, n) / n
    d = density(pos, mass)
    _, acc_c = adaptive_softening_terms(GasTree(pos, mass, d.h), mass, d.h, d.rho, d.omega)
    acc_g, _ = gravity.direct(pos, mass, d.h / SPLINE_SUPPORT_PER_EPS, pair_softening="mean")
    # pairwise antisymmetric sums: round-off, ~1e-16 per term (bound as test_gravity's)
    assert imbalance(mass, acc_c) < 1e-13
    assert imbalance(mass, acc_g + acc_c) < 1e-13
    # and the correction is not negligible: measured median |a_c| / |a_g| = 0.09 (0.16 inside
    # r < 0.5); require 0.02
    assert np.median(np.linalg.norm(acc_c, axis=1) / np.linalg.norm(acc_g, axis=1)) > 0.02


# ------------------------------------------------------------------------------- the energy

def _evolve(correction: bool, dt: float, t_end: float = 0.6, n: int = 300):
    """KDK leapfrog of an adiabatic gas ball (R = 1, M = 1, G = 1, u = 0.05: it collapses,
    t_ff ~ 1.1) with every particle on the step dt; softening supports = SPH supports.
    No viscosity (alpha = 0): the equations of motion are then those of the Lagrangian, so
    only time-stepping error may change the energy. Returns max |E - E0| / |E0|."""
    pos = uniform_ball(n, 2)
    vel = np.zeros((n, 3))
    mass = np.full(n, 1.0 / n)
    d0 = density(pos, mass)
    A = 0.05 * (GAMMA - 1) / d0.rho ** (GAMMA - 1)  # entropy, constant without viscosity

    def forces(h_guess):
        d = density(pos, mass, h_guess, vel=vel, tol=1e-10)
        P = A * d.rho ** GAMMA
        gt = GasTree(pos, mass, d.h)
        a_h, _, _ = hydro_forces(gt, vel, mass, d.h, d.rho, d.omega, P,
                                 np.sqrt(GAMMA * P / d.rho), gamma=GAMMA, alpha=0.0)
        a_g, pot = gravity.direct(pos, mass, d.h / SPLINE_SUPPORT_PER_EPS,
                                  pair_softening="mean")
        acc = a_h + a_g
        if correction:
            acc += adaptive_softening_terms(gt, mass, d.h, d.rho, d.omega)[1]
        e_pot = 0.5 * np.sum(mass * pot) + softening_self_energy(mass, d.h)
        e_th = np.sum(mass * A * d.rho ** (GAMMA - 1) / (GAMMA - 1))
        return acc, d.h, e_pot + e_th

    acc, h, e = forces(d0.h)
    e0 = e
    worst = 0.0
    for _ in range(int(round(t_end / dt))):
        vel += 0.5 * dt * acc
        pos += dt * vel
        acc, h, e = forces(h)
        vel += 0.5 * dt * acc
        worst = max(worst, abs(e + 0.5 * np.sum(mass * (vel ** 2).sum(1)) - e0) / abs(e0))
    return worst


def test_energy_is_conserved_with_the_correction_only():
    with_1 = _evolve(True, 0.01)
    with_2 = _evolve(True, 0.005)
    without_1 = _evolve(False, 0.01)
    without_2 = _evolve(False, 0.005)
    # measured (N = 300, t = 0.6, ~30 % of the way to the first collapse):
    #   with the correction    dE/E = 9.0e-6 (dt = 0.01), 2.2e-6 (dt = 0.005)
    #   without it             dE/E = 8.4e-3 (dt = 0.01), 8.4e-3 (dt = 0.005)
    # With it the error is the leapfrog's, O(dt^2): halving dt divides it by 4 (measured
    # 4.0; require > 3). Without it a force that is not the gradient of the energy drifts it
    # by the same amount at any dt (measured ratio 1.00; require < 1.2).
    # 10x the measured value; 80x below the uncorrected drift. A correction off by 20 % (or of
    # the wrong sign) drifts by 2e-3 (1.2e-2): measured, so this fails on any such error.
    assert with_1 < 1e-4
    assert without_1 > 2e-3  # a quarter of the measured drift
    assert with_1 / with_2 > 3.0
    assert without_1 / without_2 < 1.2
    assert without_2 > 100 * with_2


def test_bad_input_and_clamped():
    pos = uniform_ball(100, 1)
    mass = np.full(100, 0.01)
    d = density(pos, mass)
    gt = GasTree(pos, mass, d.h)
    bad_h = d.h.copy()
    bad_h[3] = np.nan
    with pytest.raises(ValueError, match="h must be finite and > 0; particle index 3"):
        adaptive_softening_terms(gt, mass, bad_h, d.rho, d.omega)
    with pytest.raises(ValueError, match="rho"):
        adaptive_softening_terms(gt, mass, d.h, -d.rho, d.omega)
    with pytest.raises(ValueError, match="clamped"):
        adaptive_softening_terms(gt, mass, d.h, d.rho, d.omega, clamped=np.ones(3, bool))
    # a clamped particle's h does not follow rho: its zeta is 0, the others' are unchanged
    cl = np.zeros(100, bool)
    cl[:10] = True
    z0, _ = adaptive_softening_terms(gt, mass, d.h, d.rho, d.omega)
    z1, _ = adaptive_softening_terms(gt, mass, d.h, d.rho, d.omega, clamped=cl)
    assert np.all(z1[:10] == 0.0) and np.array_equal(z1[10:], z0[10:])
