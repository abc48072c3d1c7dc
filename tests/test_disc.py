"""Gas discs about a point mass (issue 6): the ICs' equilibrium, the spreading-ring solutions,
short disc and ring runs.

References: the Lynden-Bell & Pringle (1974) / Pringle (1981) Green's function and the
self-similar solution for nu ∝ R (Lynden-Bell & Pringle 1974; Hartmann et al. 1998, ApJ 495, 385)
for the 1D solver; the continuum hydrostatic and centrifugal balance (finite differences of the
analytic P(R, z)) and the SPH forces for the ICs; conservation of L_z for the runs. The test
particle on a circular orbit in the point-mass potential is tests/test_external.py's
(test_circular_orbit_keeps_its_radius_and_energy), not repeated here. Bounds were set after
measuring; each comment says why it is where it is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from treesph.exact.ring import (
    evolve_viscous,
    ring_angular_momentum,
    ring_log_slope,
    ring_mass,
    ring_sigma,
    ring_tau,
    ring_time,
    sqrt_grid,
)
from treesph.external import PointMass
from treesph.hydro.eos import EOS
from treesph.hydro.module import SPH
from treesph.ics import make_ics
from treesph.ics.disc import (disc, disc_scale_height, disc_sigma, ring,  # noqa: E402
                              vertical_profile_integral)
from treesph.simulation import Simulation, State

from _analysis import PROBLEMS, load_analysis  # noqa: E402


_load = load_analysis  # analysis/<name>.py as a module


# ---------------------------------------------------------------------------------------------
# the analytic ring and the 1D solver


def test_green_function_mass_angular_momentum_and_small_tau_limit():
    # mass: m while the drain through the zero-torque centre is negligible (its Sigma(0) ~
    # exp(-1/tau)): measured 0, 0, -5.8e-11 at tau = 1e-3, 1e-2, 0.05 (the drain itself).
    for tau in (1e-3, 1e-2, 0.05):
        assert ring_mass(tau, m=2.0, R0=1.5) == pytest.approx(2.0, rel=1e-9)
    # then it drains monotonically (measured 0.99951 at tau = 0.2, 0.932 at 1, 0.787 at 3) ...
    masses = [ring_mass(t) for t in (0.1, 0.2, 0.5, 1.0, 3.0)]
    assert all(b < a for a, b in zip(masses, masses[1:])) and masses[-1] < 0.9
    # ... while the angular momentum m sqrt(G M R0) is conserved at every tau (zero torque at
    # the centre; measured to 8e-12 at tau = 3)
    for tau in (1e-3, 0.1, 1.0, 3.0):
        assert ring_angular_momentum(tau, m=2.0, R0=1.5, GM=3.0) == pytest.approx(
            2.0 * math.sqrt(3.0 * 1.5), rel=1e-9)
    # tau -> 0: the ring at R0, a Gaussian of variance tau R0^2 / 2 (the diffusion of 3 nu
    # d^2/dR^2 near R0); at tau = 1e-4 the profile is that Gaussian to O(sqrt(tau)) = 1 %
    tau, R0 = 1e-4, 1.5
    sd = R0 * math.sqrt(tau / 2.0)
    R = R0 + sd * np.linspace(-3, 3, 61)
    gauss = 1.0 / (2 * math.pi * R0 * math.sqrt(2 * math.pi) * sd) * np.exp(
        -0.5 * ((R - R0) / sd) ** 2)
    s = ring_sigma(R, tau, R0=R0)
    np.testing.assert_allclose(s, gauss, rtol=0.05, atol=0.01 * gauss.max())
    # the exact log-slope (used by the ring ICs' rotation) against a finite difference
    x = np.linspace(0.6, 1.5, 10)
    d = 1e-6
    fd = (np.log(ring_sigma(x * (1 + d), 0.03)) - np.log(ring_sigma(x * (1 - d), 0.03))) / (
        math.log1p(d) - math.log1p(-d))
    np.testing.assert_allclose(ring_log_slope(x, 0.03), fd, rtol=1e-6, atol=1e-6)
    assert ring_time(ring_tau(3.0, 1e-3, 2.0), 1e-3, 2.0) == pytest.approx(3.0)


def _l1(sol, exact, k):
    return float(np.sum(np.abs(sol.sigma[k] - exact) * sol.area) / np.sum(exact * sol.area))


def test_1d_solver_matches_the_green_function_at_second_order():
    nu, tau0 = 1e-3, 0.02
    taus = np.array([0.05, 0.1, 0.2])
    t = ring_time(taus, nu)
    errs = {}
    for n in (400, 800):
        sol = evolve_viscous(sqrt_grid(0.0, 4.0, n), lambda R: ring_sigma(R, tau0), nu, t,
                             t0=float(ring_time(tau0, nu)), dt=(t[-1] - t[0]) / n)
        errs[n] = [_l1(sol, ring_sigma(sol.R, tau), k) for k, tau in enumerate(taus)]
        # mass: what the grid holds plus what left through the boundaries is the initial mass
        # to round-off
        total = sol.mass + sol.inner_loss + sol.outer_loss
        np.testing.assert_allclose(total, total[0], rtol=1e-12)
    # relative L1 at 800 cells: measured 7.3e-5, 4.8e-5, 2.7e-5; bound 1.5e-4
    assert max(errs[800]) < 1.5e-4, errs
    # second order: halving the cells (and the step) cuts the error 4x (measured 3.98, 3.99,
    # 4.0); 3.3 .. 4.7 allows for the mixed-order start-up
    ratio = np.array(errs[400]) / np.array(errs[800])
    assert np.all((ratio > 3.3) & (ratio < 4.7)), ratio
    # the mass drained through the centre by tau = 0.2 (4.9e-4 of the ring) agrees with the
    # analytic solution's to 1 % (measured 0.03 % at 800 cells)
    drained = sol.inner_loss[-1] / (sol.mass[0])
    assert drained == pytest.approx(1.0 - ring_mass(0.2), rel=0.01)


def test_1d_solver_matches_the_self_similar_solution_for_nu_proportional_to_R():
    # Lynden-Bell & Pringle (1974) similarity solution for nu = nu1 R / R1 (gamma = 1):
    # Sigma = C / (3 pi nu1 r) T^(-3/2) exp(-r / T), r = R / R1, T = 1 + t / t_s,
    # t_s = R1^2 / (3 nu1) (the gamma = 1 case of Hartmann et al. 1998's similarity solution
    # for nu ∝ R^gamma): a test of a variable nu(R), independent of the Green's function.
    nu1, R1 = 1e-3, 1.0
    ts = R1 ** 2 / (3.0 * nu1)

    def exact(R, t):
        T = 1.0 + t / ts
        return 1.0 / (3 * math.pi * nu1 * (R / R1)) * T ** -1.5 * np.exp(-(R / R1) / T)

    times = np.array([0.5, 1.5]) * ts
    sol = evolve_viscous(sqrt_grid(0.0, 60.0, 1600), lambda R: exact(R, 0.0),
                         lambda R: nu1 * R / R1, times, dt=ts / 400, outer="zero_torque")
    for k, t in enumerate(times):
        ex = exact(sol.R, t)
        # relative L1 measured 1.2e-5 and 1.4e-5; bound 1e-4
        assert _l1(sol, ex, k) < 1e-4, (k, _l1(sol, ex, k))
    # a nu twice too large is far off (guards the bound: measured L1 0.25)
    bad = evolve_viscous(sqrt_grid(0.0, 60.0, 400), lambda R: exact(R, 0.0),
                         lambda R: 2 * nu1 * R / R1, times[:1], dt=ts / 200)
    assert _l1(bad, exact(bad.R, times[0]), 0) > 0.05


def test_ring_functions_reject_bad_input():
    with pytest.raises(ValueError, match="tau"):
        ring_sigma([1.0], 0.0)
    with pytest.raises(ValueError, match="R must be"):
        ring_sigma([-1.0], 0.1)
    e = sqrt_grid(0.0, 2.0, 20)
    with pytest.raises(ValueError, match="nu must be finite"):
        evolve_viscous(e, np.ones(20), -1.0, [1.0])
    with pytest.raises(ValueError, match="edges"):
        evolve_viscous([0.0, 1.0], [1.0], 1.0, [1.0])
    with pytest.raises(ValueError, match="sigma0"):
        evolve_viscous(e, np.ones(19), 1.0, [1.0])
    with pytest.raises(ValueError, match="outer"):
        evolve_viscous(e, np.ones(20), 1.0, [1.0], outer="open")
    with pytest.raises(ValueError, match="times"):
        evolve_viscous(e, np.ones(20), 1.0, [2.0, 1.0])
    with pytest.raises(ValueError, match="n must be"):
        sqrt_grid(0.0, 1.0, 2)


# ---------------------------------------------------------------------------------------------
# the ICs


def _cyl(p):
    x, y, z = p.pos.T
    R = np.hypot(x, y)
    vphi = (x * p.vel[:, 1] - y * p.vel[:, 0]) / R
    return R, z, vphi


def test_disc_ics_sample_the_profile():
    n = 20000
    for sampling in ("quasi", "random"):
        p = disc(n, sampling=sampling, seed=4)
        R, z, _ = _cyl(p)
        assert R.min() >= 1.0 and R.max() <= 2.5
        assert p.mass.sum() == pytest.approx(0.01, rel=1e-12)
        # Sigma ∝ 1/R: equal mass per unit radius, so equal counts in equal radial bins
        counts = np.histogram(R, bins=15, range=(1.0, 2.5))[0]
        expect = n / 15
        if sampling == "quasi":  # stratified: every bin within a particle or two (measured 1)
            assert np.all(np.abs(counts - expect) <= 2), counts
        else:  # Poisson: within 4 sigma
            assert np.all(np.abs(counts - expect) < 4 * math.sqrt(expect)), counts
        # vertical: <z^2> / H^2 against the continuum second moment of exp(-dPhi / c_s^2)
        # (computed here by quadrature from the potential), within 4 sampling sigmas
        # (sigma of a mean of z^2 / H^2: sqrt(2 / n) for a Gaussian)
        H = disc_scale_height(R, cs0=0.05, q=0.25, softening=0.1)
        zz = np.mean((z / H) ** 2)
        r, c2 = 1.7, (0.05 * 1.7 ** -0.25) ** 2
        Hr = float(disc_scale_height(r, cs0=0.05, q=0.25, softening=0.1))

        def w(u):
            zz_ = u * Hr
            dphi = 1 / math.sqrt(r * r + 0.01) - 1 / math.sqrt(r * r + zz_ * zz_ + 0.01)
            return math.exp(-dphi / c2)

        m2 = quad(lambda u: u * u * w(u), -5, 5)[0] / quad(w, -5, 5)[0]
        assert zz == pytest.approx(m2, abs=4 * math.sqrt(2.0 / n)), (zz, m2)
        assert m2 > 1.0  # the softened point mass's profile has heavier tails than a Gaussian
        # h: the support radius holding 58 neighbours at the continuum density
        np.testing.assert_allclose(p.h, (3 * 58 * p.mass / (4 * math.pi * p.rho)) ** (1 / 3))
        # the IC's rho integrates to Sigma: rho_mid = Sigma / I
        sig = 0.01 / (2 * math.pi * 1.5) / R  # Sigma_0 R_in / R with R_in = 1
        col = vertical_profile_integral(R, cs0=0.05, q=0.25, softening=0.1)
        ratio = p.rho / (sig / col)
        ph = (1 / np.sqrt(R ** 2 + 0.01) - 1 / np.sqrt(R ** 2 + z ** 2 + 0.01))
        np.testing.assert_allclose(ratio, np.exp(-ph / (0.05 * R ** -0.25) ** 2), rtol=1e-12)


def test_rounded_edges_sample_their_profile():
    # edge_width = 2: tanh steps of width 2 H at both edges, the disc cut 3 widths beyond
    n, k = 40000, 2.0
    p = disc(n, sampling="quasi", seed=4, edge_width=k)
    R, _, _ = _cyl(p)
    H = disc_scale_height(np.array([1.0, 2.5]), cs0=0.05, q=0.25, softening=0.1)
    lo, hi = 1.0 - 3 * k * H[0], 2.5 + 3 * k * H[1]
    assert R.min() >= lo and R.max() <= hi
    assert R.min() < lo + 0.02 and R.max() > hi - 0.05  # the tails are populated
    assert p.mass.sum() == pytest.approx(0.01, rel=1e-12)
    # the half-height points stay at R_in and R_out: there Sigma R / (Sigma R)_middle is 1/2
    # times the other edge's step (S(x) = (1 + tanh x) / 2 at x = distance / width)
    w_in, w_out = k * H
    S = lambda x: 0.5 * (1 + math.tanh(x))  # noqa: E731
    s = disc_sigma(np.array([1.0, 2.5, 1.75]), edge_width=k) * np.array([1.0, 2.5, 1.75])
    mid = s[2] / (S(0.75 / w_in) * S(0.75 / w_out))
    assert s[0] / mid == pytest.approx(0.5 * S(1.5 / w_out), rel=1e-12)
    assert s[1] / mid == pytest.approx(0.5 * S(1.5 / w_in), rel=1e-12)
    # stratified sampling: the mass in each annulus matches the integral of disc_sigma to a
    # particle or two (measured <= 1)
    edges = np.linspace(lo, hi, 41)
    counts = np.histogram(R, bins=edges)[0]
    expect = np.array([quad(lambda r: 2 * math.pi * r * disc_sigma(np.array([r]),
                                                                   edge_width=k)[0],
                            a, b, epsrel=1e-10)[0] for a, b in zip(edges[:-1], edges[1:])])
    assert np.all(np.abs(counts - expect / 0.01 * n) <= 2.0), counts - expect / 0.01 * n
    # sharp edges are the default and the same as edge_width = 0
    np.testing.assert_array_equal(disc(500, seed=1).pos, disc(500, seed=1, edge_width=0).pos)


@pytest.mark.parametrize("q, edge_width", [(0.25, 0.0), (0.0, 0.0), (0.25, 2.0)])
def test_disc_rotation_is_the_pressure_corrected_equilibrium(q, edge_width):
    """v_phi^2 = R dPhi/dR + (R / rho) dP/dR, both sides by centred finite differences of the
    analytic potential and of P = c_s^2 rho with rho from the potential by quadrature and
    Sigma from disc_sigma (independent of the ICs' closed form, including the rounded edges'
    d ln Sigma / d ln R); measured to 1.1e-10, asserted to 1e-7 (the differences' truncation
    and the quadrature)."""
    p = disc(400, q=q, seed=3, edge_width=edge_width)
    R, z, vphi = _cyl(p)

    def sigma(r):
        return float(disc_sigma(np.array([r]), q=q, edge_width=edge_width)[0])

    def phi(r, zz):
        return -1.0 / math.sqrt(r * r + zz * zz + 0.01)

    def cs2(r):
        return (0.05 * r ** -q) ** 2

    def column(r):
        c2 = cs2(r)
        H = math.sqrt(c2) * (r * r + 0.01) ** 0.75
        return quad(lambda zz: math.exp(-(phi(r, zz) - phi(r, 0)) / c2), -5 * H, 5 * H,
                    epsabs=0, epsrel=1e-12)[0]

    def lnP(r, zz):
        return math.log(cs2(r) * sigma(r) / column(r)) - (phi(r, zz) - phi(r, 0)) / cs2(r)

    errs = []
    for i in range(0, 400, 20):
        r, zz = R[i], z[i]
        d = 1e-5 * r
        v2 = (r * (phi(r + d, zz) - phi(r - d, zz)) / (2 * d)
              + r * cs2(r) * (lnP(r + d, zz) - lnP(r - d, zz)) / (2 * d))
        errs.append(vphi[i] ** 2 / v2 - 1.0)
    assert np.max(np.abs(errs)) < 1e-7, errs
    if q == 0.0:  # barotropic: v_phi independent of z at a given R (Poincare-Wavre)
        vk2 = R ** 2 / (R ** 2 + 0.01) ** 1.5
        # v_phi^2 = vK^2 + c^2 (d ln Sigma / d ln R - d ln I / d ln R): with no z term
        resid = (vphi ** 2 - vk2) / 0.05 ** 2
        Rs = np.round(R, 2)
        for r in np.unique(Rs)[:5]:
            s = Rs == r
            if s.sum() > 1:
                assert np.ptp(resid[s]) < 0.05  # over a 0.01 range of R only


@pytest.fixture(scope="module")
def disc_forces():
    """The SPH and external accelerations on the disc ICs (N = 8000, quasi sampling)."""
    p = disc(8000, sampling="quasi", seed=1)
    sph = SPH(EOS.locally_isothermal(0.05, 1.0, 0.25), alpha=0.1, switch="disc")
    ext = PointMass(1.0, softening=0.1)
    sph.setup(p, mode="block")
    idx = np.arange(p.n)
    st = State(p, p.vel, 0.0)
    a_sph = sph.accelerations(st, idx)[0]
    a_ext = ext.accelerations(st, idx)[0]
    return p, a_sph, a_ext


def test_disc_ics_are_in_radial_and_vertical_equilibrium(disc_forces):
    p, a_sph, a_ext = disc_forces
    R, z, vphi = _cyl(p)
    ur = np.stack([p.pos[:, 0] / R, p.pos[:, 1] / R, np.zeros_like(R)], axis=1)
    a_R_sph = np.sum(a_sph * ur, axis=1)
    a_R_ext = np.sum(a_ext * ur, axis=1)
    g = R / (R ** 2 + 0.01) ** 1.5  # the point mass's midplane pull
    need = -vphi ** 2 / R - a_R_ext  # the pressure acceleration the rotation assumes
    # Away from the edges (whose pressure is unbalanced by construction, and whose kernels
    # are half empty) the binned mean residual a_R + v_phi^2 / R is a small fraction of both
    # gravity and the pressure term: measured |resid| <= 0.21 need (<= 1e-3 g) in
    # 1.3 <= R <= 2.2 at N = 8000 (seeds 1 and 2); bound 0.35 need, which still fails an
    # equilibrium without the pressure correction (resid = need, ~5e-3 g) or with its sign
    # flipped (2 need).
    for lo, hi in ((1.3, 1.6), (1.6, 1.9), (1.9, 2.2)):
        s = (R > lo) & (R < hi)
        resid = np.mean(a_R_sph[s] + a_R_ext[s] + vphi[s] ** 2 / R[s])
        assert abs(resid) < 0.35 * np.mean(need[s]), (lo, resid, np.mean(need[s]))
        assert 3e-3 < np.mean(need[s] / g[s]) < 8e-3  # (H/R)^2 (p + ...) ~ 5e-3 of gravity
    # vertical: the SPH pressure's pull over the column against gravity's, sum m a_z z: the
    # kernel (support h ~ 2.2 H here) smooths the density across the disc, so the SPH
    # pressure gradient is short of the continuum one: measured 0.89 .. 0.95 (quasi sampling,
    # N = 8000, seeds 1 and 2); asserted 0.75 .. 1.05. A disc set up at half (twice) the right
    # thickness is off by a factor 4 (1/4).
    for lo, hi in ((1.3, 1.6), (1.6, 1.9), (1.9, 2.2)):
        s = (R > lo) & (R < hi)
        ratio = np.sum(a_sph[s, 2] * z[s]) / np.sum(-a_ext[s, 2] * z[s])
        assert 0.75 < ratio < 1.05, (lo, ratio)
    # per particle the SPH forces are noisy (the E0 error of a disordered distribution):
    # rms of (a_R - need) / g measured 0.028 (N = 8000); bound 0.1
    s = (R > 1.3) & (R < 2.2)
    assert np.std((a_R_sph[s] - need[s]) / g[s]) < 0.1


def test_ring_ics_sample_the_green_function():
    n = 20000
    p = ring(n, tau0=0.03, R_ring=2.0, M_ring=0.5, softening=0.0, cs0=0.03, R0=2.0)
    R, z, vphi = _cyl(p)
    assert p.mass.sum() == pytest.approx(0.5, rel=1e-12)
    edges = np.linspace(1.4, 2.6, 25)
    cnt = np.histogram(R, bins=edges)[0]
    sig = cnt * (0.5 / n) / (math.pi * np.diff(edges ** 2))
    Rc = 0.5 * (edges[1:] + edges[:-1])
    # annulus average of the analytic profile (its mass in the annulus / area)
    exact = np.array([quad(lambda r: 2 * math.pi * r * ring_sigma(r, 0.03, m=0.5, R0=2.0),
                           a, b)[0] for a, b in zip(edges[:-1], edges[1:])]) / (
        math.pi * np.diff(edges ** 2))
    # quasi sampling (stratified in the cumulative mass): measured max deviation 5.5e-4 of
    # the peak (a particle per bin is 1e-3 of the peak's count); bound 2e-3
    np.testing.assert_allclose(sig, exact, rtol=2e-3, atol=2e-3 * exact.max())
    assert Rc[np.argmax(sig)] == pytest.approx(2.0, abs=0.05)
    # unsoftened Kepler: v_phi^2 - v_K^2 is the pressure term, c^2 (d ln Sigma / d ln R + ...):
    # d ln Sigma / d ln R of the narrow ring reaches ~40 in its tails (measured max |dv| 43 c^2)
    dv = (vphi ** 2 - 1.0 / np.sqrt(R ** 2 + z ** 2) ** 3 * R ** 2) / (0.03 ** 2)
    assert np.all(np.abs(dv) < 100) and np.abs(dv).max() > 5
    # the Gaussian profile: mean radius R_ring + w^2 / R_ring, standard deviation the width
    # (measured 1.0100 and 0.0995: to 1 %)
    pg = ring(n, profile="gaussian", width=0.1, seed=2)
    Rg = _cyl(pg)[0]
    assert np.mean(Rg) == pytest.approx(1.0 + 0.1 ** 2 / 1.0, abs=2e-3)  # 2 pi R weighting
    assert np.std(Rg) == pytest.approx(0.1, rel=0.01)


@pytest.mark.parametrize("make, match", [
    (lambda: disc(1), "n: expected an integer >= 2"),
    (lambda: disc(100, R_in=2.0, R_out=1.0), "R_out = 1.0 must be > R_in = 2.0"),
    (lambda: disc(100, cs0=-0.1), "cs0: expected a finite number > 0"),
    (lambda: disc(100, q=-1), "q: expected a finite number >= 0"),
    (lambda: disc(100, softening=float("nan")), "softening"),
    (lambda: disc(100, sampling="lattice"), "sampling: expected one of"),
    (lambda: disc(100, kernel="gauss"), "kernel"),
    (lambda: disc(100, seed=-1), "seed must be an integer >= 0"),
    (lambda: disc(100, cs0=0.8), "pressure gradient exceeds gravity"),
    (lambda: disc(100, edge_width=-1.0), "edge_width: expected a finite number >= 0"),
    (lambda: disc(100, edge_width=8.0), "rounds the inner edge down to"),
    (lambda: ring(100, tau0=0.9), "tau0 = 0.9 must be <= 0.5"),
    (lambda: ring(100, width=0.1), "width is for profile = 'gaussian'"),
    (lambda: ring(100, profile="gaussian", width=2.0), "too large"),
    (lambda: ring(100, profile="top-hat"), "profile: expected one of"),
    (lambda: make_ics("disc", {"n": 100, "H_R": 0.05}), "unknown parameter"),
])
def test_bad_parameters_raise_clear_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@pytest.mark.parametrize("name", ["disc", "ring"])
def test_problem_files_keep_ics_hydro_and_potential_consistent(name):
    from treesph.config import load_config

    mod = _load("disc")
    params = _flat(load_config(PROBLEMS / f"{name}.toml").to_dict())
    s = mod.disc_setup(params, name)  # raises if ics.params and [hydro]/[external] differ
    assert s["switch"] == "disc"
    # alpha_SS ~ 0.005 in the disc at its N = 1e5 (alpha_visc = 0.1, Phantom's lowest
    # meaningful value): alpha_visc <h> / (20 H), <h> the column's mass-weighted mean of the
    # ICs' h = (3 * 58 m / (4 pi rho))^(1/3) (quadrature over z), Sigma from disc_sigma (the
    # rounded edges included): measured 0.0059, 0.0051, 0.0047 at R = 1.3, 1.75, 2.2
    # (<h>/H = 1.18, 1.02, 0.95); bounds 0.0035 .. 0.0075
    if name == "disc":
        n, Md = params["ics.params.n"], params["ics.params.M_disc"]
        Ri, Ro = params["ics.params.R_in"], params["ics.params.R_out"]
        eps2 = s["softening"] ** 2
        for r in (1.3, 1.75, 2.2):
            sig = float(disc_sigma(np.array([r]), M_disc=Md, R_in=Ri, R_out=Ro,
                                   p=params["ics.params.p"], cs0=s["cs0"], q=s["q"],
                                   softening=s["softening"],
                                   edge_width=params.get("ics.params.edge_width", 0.0))[0])
            c2 = (s["cs0"] * r ** -s["q"]) ** 2
            H = float(disc_scale_height(r, cs0=s["cs0"], q=s["q"], softening=s["softening"]))

            def shape(zz):
                return math.exp(-(1 / math.sqrt(r * r + eps2)
                                  - 1 / math.sqrt(r * r + zz * zz + eps2)) / c2)

            norm = quad(shape, -5 * H, 5 * H)[0]

            def h_of(zz):
                return (3 * 58 * (Md / n) / (4 * math.pi * sig / norm * shape(zz))) ** (1 / 3)

            hbar = quad(lambda zz: shape(zz) * h_of(zz), -5 * H, 5 * H)[0] / norm
            assert 0.0035 < s["alpha_visc"] * hbar / (20 * H) < 0.0075, (r, hbar / H)
    bad = dict(params)
    bad["hydro.sound_speed"] = 0.06
    with pytest.raises(ValueError, match="ics.params.cs0 = 0.05 differs from "
                                         "hydro.sound_speed = 0.06"):
        mod.disc_setup(bad, name)


# ---------------------------------------------------------------------------------------------
# runs


def _run(problem, overrides, out):
    """Run a problem file with overrides on one thread: at these sizes each parallel kernel
    launch costs more than its work (~40 ms on a loaded 2-core machine, 5 launches a step)."""
    from treesph.config import load_config

    cfg = load_config(PROBLEMS / problem, list(overrides) + ["run.threads=1"])
    sim = Simulation.from_config(cfg, output_dir=out)
    return sim.run()


def test_short_disc_run_keeps_its_surface_density_and_angular_momentum(tmp_path):
    # 2 orbits at R_in (t = 4 pi, 256 fixed steps) at N = 2000: h ~ 4 H at R_in, so coarse
    # that the edges spread by ~0.3 (about one h) in this time; the interior checked here is
    # [1.45, 2.05] (analysis/disc.py with edge = 0.3), annuli of 0.15 (~200 particles)
    mod = _load("disc")
    t = 4 * math.pi
    _run("disc.toml", ["ics.params.n=2000", "hydro.alpha_visc=0.1",
                       f"timestepping.t_end={t!r}", f"output.times=[0.0, {t!r}]",
                       "output.diagnostics_every=1", "output.checkpoint_interval_s=0"],
         tmp_path)
    res = mod.analyse(tmp_path, edge=0.3, nbins=10)
    first, last = res["_rows"][0], res["_rows"][-1]
    inner = res["_inner"]
    area = math.pi * np.diff(first["annuli"]["edges"] ** 2)
    m0 = np.sum(first["annuli"]["sigma"][inner] * area[inner])
    m1 = np.sum(last["annuli"]["sigma"][inner] * area[inner])
    # Sigma per interior annulus: the SPH force noise of the disordered start (rms ~4 % of
    # gravity per particle) and the edges' spreading move mass: measured max 0.119 (the
    # problem's rounded edges and linear viscosity; 0.125 with sharp edges, 0.15 at N = 2500);
    # bound 0.25. The interior's mass: measured -1.1 % (-2.5 % sharp); bound 10 %. A disc out
    # of equilibrium fails both (v_phi 10 % low: it falls in by ~20 % of R).
    assert res["sigma_max_rel_dev_interior"][-1] < 0.25, res["sigma_max_rel_dev_interior"]
    assert abs(m1 / m0 - 1.0) < 0.10, m1 / m0
    # the viscous reference (analysis/disc.py: the 1D thin-disc equation with the calibrated
    # nu from the run's own <h>): at t = 0 it is the initial profile, and in 2 inner orbits
    # the edges' viscous spreading (~sqrt(12 nu t) ~ 0.1 here) barely reaches the interior
    # (measured 0.0043; 0.02 bounds it)
    vr = res["viscous_reference"][0]
    assert vr["factor"] == 1.0 and vr["viscous_change_interior"][0] < 1e-12
    assert vr["viscous_change_interior"][-1] < 0.02, vr
    # L_z: one fixed step for every particle (the problem's timestepping), central pair forces
    # and a central potential: round-off, measured 4e-15 over 256 steps; bound 1e-12
    assert res["Lz_max_rel_change"] < 1e-12, res["Lz_max_rel_change"]


def test_cold_ring_keeps_its_angular_momentum(tmp_path):
    """A cold (c_s = 0.01, H/R = 0.01) pressure-supported ring of 800 particles for one orbit:
    L_z is conserved to round-off with one fixed step (every pair kicked together: central pair
    forces and a central potential exert no net torque). With individual steps it is not: pairs
    in different bins kick at different times, a second-order error that the viscous shear
    forces make systematic (docs/disc.md; measured 1.5e-4 in this orbit over bins 2..6;
    at N = 1500: 1.7e-4, 4.3e-5 with the external eta halved, 4.5e-5 with the Courant factor
    halved, 1.3e-5 with alpha_visc = 0)."""
    base = ["ics.params.n=800", "ics.params.cs0=0.01", "hydro.sound_speed=0.01",
            "ics.params.tau0=0.05", "hydro.alpha_visc=0.1",
            f"timestepping.t_end={2 * math.pi!r}", f"output.times=[0.0, {2 * math.pi!r}]",
            "output.diagnostics_every=1", "output.checkpoint_interval_s=0"]
    s_fixed = _run("ring.toml", base + ["timestepping.mode=\"fixed\"",
                                        f"timestepping.dt_fixed={2 * math.pi / 128!r}"],
                   tmp_path / "fixed")
    s_block = _run("ring.toml", base + [f"timestepping.dt_max={2 * math.pi / 8!r}"],
                   tmp_path / "block")
    from treesph.diagnostics import read_diagnostics

    lz_f = read_diagnostics(s_fixed.diagnostics)["L_z"]
    lz_b = read_diagnostics(s_block.diagnostics)["L_z"]
    # 128 steps of sums over 800 particles: round-off (measured 3.1e-15)
    assert np.max(np.abs(lz_f / lz_f[0] - 1)) < 1e-12
    # individual steps: the documented drift, measured 1.5e-4; bound 5e-4 (and > 1e-12:
    # it is not round-off)
    assert 1e-12 < np.max(np.abs(lz_b / lz_b[0] - 1)) < 5e-4


@pytest.mark.slow
def test_ring_without_the_quadratic_viscosity_spreads_closer_to_the_calibration(tmp_path):
    # The ring of the test below with hydro.visc_beta = 0, the linear viscosity alone that the
    # calibration nu = alpha_visc c_s <h> / 20 describes: measured/predicted nu 1.29 (1.72 with
    # Monaghan's beta = 3), L1 against the predicted-nu solution 0.065 and 0.069 at t = 8 and
    # 16 (0.125, 0.148 with beta = 3). Bounds: the factor within 1.0 .. 1.5, and at least 0.2
    # below the beta = 3 run's 1.72; L1 with the predicted nu below 0.1.
    mod = _load("ring")
    _run("ring.toml", ["ics.params.n=4000", "ics.params.tau0=0.05", "timestepping.t_end=16.0",
                       "output.times=[0.0, 8.0, 16.0]", "output.checkpoint_interval_s=0",
                       "timestepping.mode=\"fixed\"", "hydro.visc_beta=0",
                       f"timestepping.dt_fixed={2 * math.pi / 128!r}"],
         tmp_path)
    res = mod.analyse(tmp_path, 0.04)
    assert 1.0 < res["nu_fit_factor"] < 1.5, res["nu_fit_factor"]
    assert res["nu_fit_factor"] < 1.72 - 0.2
    assert max(res["l1_predicted_nu"][1:]) < 0.1, res["l1_predicted_nu"]


@pytest.mark.slow
def test_ring_spreads_like_the_1d_viscous_solution(tmp_path):
    # N = 4000 ring (tau0 = 0.05: width 0.16, ~1.7 h at its centre) with alpha_visc = 1 for
    # t = 16 (2.5 orbits): Sigma at t = 8 and 16 against the 1D equation with the calibrated
    # nu = alpha_visc c_s <h> / 20 (analysis/ring.py). One fixed step P(R_0) / 128 (326 steps,
    # ~50 s on a loaded 2-core machine) instead of the problem's block steps (4486 steps,
    # 184 s): the same spreading (nu factor 1.72 against 1.75), and this short a run stops
    # before the gas drained into the centre outruns the fixed step.
    mod = _load("ring")
    _run("ring.toml", ["ics.params.n=4000", "ics.params.tau0=0.05", "timestepping.t_end=16.0",
                       "output.times=[0.0, 8.0, 16.0]", "output.checkpoint_interval_s=0",
                       "timestepping.mode=\"fixed\"",
                       f"timestepping.dt_fixed={2 * math.pi / 128!r}"],
         tmp_path)
    res = mod.analyse(tmp_path, 0.04)
    # the ring spreads faster than the linear calibration predicts: measured/predicted nu
    # 1.72 here (<h>/H = 2.4 .. 2.9 at R_0), 1.6 .. 1.7 at N = 1e4 and 2e4 (docs/disc.md):
    # the quadratic (-3 w) part of the signal velocity and the particle noise add viscosity
    # at h > H. Bounds 1.1 .. 2.5: a viscosity off by a factor 2.5, or no spreading, fails.
    assert 1.1 < res["nu_fit_factor"] < 2.5, res["nu_fit_factor"]
    # with the fitted factor the 1D solution follows the SPH ring at both times: relative L1
    # measured 0.056 and 0.063 (with the predicted nu: 0.125, 0.148); bound 0.12
    assert max(res["l1_fitted_nu"][1:]) < 0.12, res["l1_fitted_nu"]
    # and it did spread: tau at R_0 grew by 0.064 (predicted nu); an unspreading ring would
    # be 0.3 off the spread 1D solution in L1 at t = 16
    assert res["tau_pred_at_R0"][-1] - res["tau_pred_at_R0"][0] > 0.02
    # one fixed step: L_z to round-off (measured 3e-15)
    assert res["Lz_max_rel_change"] < 1e-12
