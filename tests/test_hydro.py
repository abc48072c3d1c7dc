"""SPH: kernels, neighbour search and density on the tree, forces, conservation (issue 5)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial import cKDTree

from treesph.hydro import GasTree, density, hydro_forces
from treesph.hydro.eos import EOS
from treesph.hydro.module import SPH
from treesph.ics.hydro import lattice
from treesph.ics.nbody import plummer
from treesph.kernels import DEFAULT_NGB, KERNELS, W, dW_dh, dW_dr
from treesph.particles import Particles
from treesph.simulation import Simulation

# ---------------------------------------------------------------------------------------------
# kernels


@pytest.mark.parametrize("kernel", list(KERNELS))
def test_kernel_normalised_compact_and_derivatives(kernel):
    # 3D normalisation: 4 pi int_0^h r^2 W dr = 1; quad's error estimate is ~1e-10 with the
    # M4 break point given
    integral = quad(lambda r: 4 * math.pi * r * r * W(r, 1.0, kernel), 0, 1, points=[0.5])[0]
    assert abs(integral - 1.0) < 1e-9
    assert W(1.0, 1.0, kernel) == 0.0 and W(1.7, 1.0, kernel) == 0.0
    assert dW_dr(1.2, 1.0, kernel) == 0.0
    r = np.array([0.1, 0.37, 0.5, 0.71, 0.93])
    e = 1e-6
    # central differences: truncation ~e^2 W''' ~ 1e-11, round-off ~1e-16/e ~ 1e-10
    fd_r = (W(r + e, 1.3, kernel) - W(r - e, 1.3, kernel)) / (2 * e)
    fd_h = (W(r, 1.3 + e, kernel) - W(r, 1.3 - e, kernel)) / (2 * e)
    assert np.allclose(dW_dr(r, 1.3, kernel), fd_r, rtol=0, atol=1e-8)
    assert np.allclose(dW_dh(r, 1.3, kernel), fd_h, rtol=0, atol=1e-8)
    # W scales as h^-3 f(r/h)
    assert math.isclose(W(0.3, 2.0, kernel), W(0.15, 1.0, kernel) / 8.0, rel_tol=1e-14)


def test_kernel_bad_input():
    with pytest.raises(ValueError, match="h must be"):
        W(0.1, 0.0)
    with pytest.raises(ValueError, match="unknown SPH kernel"):
        W(0.1, 1.0, "gaussian")


# ---------------------------------------------------------------------------------------------
# density and h against a brute-force reference


def _brute_density(pos, mass, h, box=None, idx=None):
    """rho_i = sum_j m_j W(r_ij, h_i) by cKDTree ball queries (the independent reference)."""
    kd = cKDTree(pos, boxsize=box)
    idx = np.arange(pos.shape[0]) if idx is None else idx
    out = np.empty(idx.shape[0])
    cnt = np.empty(idx.shape[0], np.int64)
    for k, i in enumerate(idx):
        nb = np.array(kd.query_ball_point(pos[i], h[i]), dtype=np.int64)
        d = pos[nb] - pos[i]
        if box is not None:
            d -= box * np.round(d / box)
        r = np.sqrt((d * d).sum(axis=1))
        out[k] = (mass[nb] * W(r, np.full(r.shape, h[i]))).sum()
        cnt[k] = np.count_nonzero(r < h[i])
    return out, cnt


@functools.lru_cache(maxsize=1)
def _particle_sets():
    from treesph.ics.glass import glass_positions

    rng = np.random.default_rng(3)
    gl = glass_positions(1500, 1.0, seed=4, steps=30)
    cubic = lattice(12, 1.0, kind="cubic")  # 12^3 sites in the periodic unit cube
    fcc = lattice(8, 1.0, kind="close_packed")
    pl = plummer(3000, seed=2)
    return {
        "cubic lattice, periodic": (cubic, np.full(len(cubic), 1.0 / len(cubic)), 1.0),
        "glass, periodic": (gl, np.full(len(gl), 1.0 / len(gl)), 1.0),
        "glass, open": (gl, np.full(len(gl), 1.0 / len(gl)), None),
        "close-packed, periodic": (fcc, np.full(len(fcc), 1.0 / len(fcc)), 1.0),
        "random, periodic": (rng.random((4000, 3)), rng.uniform(0.5, 1.5, 4000) / 4000, 1.0),
        "random, open": (rng.random((4000, 3)), np.full(4000, 1.0 / 4000), None),
        "Plummer (clustered), open": (pl.pos, pl.mass, None),
    }


_SET_NAMES = ["cubic lattice, periodic", "glass, periodic", "glass, open",
              "close-packed, periodic", "random, periodic", "random, open",
              "Plummer (clustered), open"]


def test_particle_set_names():
    assert sorted(_SET_NAMES) == sorted(_particle_sets())


@pytest.mark.parametrize("name", _SET_NAMES)
def test_density_matches_brute_force_and_fixes_kernel_mass(name):
    pos, mass, box = _particle_sets()[name]
    res = density(pos, mass, box=box, tol=1e-8)
    assert res.n_not_converged == 0 and np.all(res.status == 0)
    # the h equation (4 pi/3) h^3 rho = N m holds to the iteration tolerance (1e-8 in h,
    # N ~ 3 d ln(mass within h)/d ln h ~ a few x 1e-8 relative)
    n_eff = 4 * np.pi / 3 * res.h ** 3 * res.rho / mass
    assert np.max(np.abs(n_eff - DEFAULT_NGB["cubic"])) < 1e-5
    idx = np.random.default_rng(0).choice(len(pos), 150, replace=False)
    ref, cnt = _brute_density(pos, mass, res.h, box, idx)
    # the same sum over the same neighbours, in another order: round-off only
    assert np.max(np.abs(res.rho[idx] / ref - 1)) < 1e-12
    # the gather search finds exactly the particles within h, for every particle
    kd = cKDTree(pos, boxsize=box)
    counts = np.array([len(kd.query_ball_point(pos[i], np.nextafter(res.h[i], 0)))
                       for i in range(len(pos))])
    assert np.array_equal(res.n_neighbours, counts)


def test_density_of_uniform_lattice_is_uniform():
    pos = lattice(10, 1.0, kind="cubic")
    m = np.full(len(pos), 1.0 / len(pos))
    res = density(pos, m, box=1.0)
    # every site of a periodic lattice is equivalent: density identical up to round-off
    # (summation order differs), and within the kernel-sum discretisation error of the true
    # density 1 (measured +7.8e-4 for M4 at 58 neighbours on a cubic lattice; 2e-3 bound)
    assert np.ptp(res.rho) < 1e-12
    assert abs(res.rho.mean() - 1.0) < 2e-3
    assert np.max(np.abs(res.divv)) == 0.0


def test_omega_is_the_h_derivative_of_rho():
    rng = np.random.default_rng(5)
    pos = rng.random((3000, 3))
    m = np.full(3000, 1 / 3000)
    res = density(pos, m, box=1.0, tol=1e-10)
    idx = np.arange(0, 3000, 97)
    e = 1e-6
    up, _ = _brute_density(pos, m, res.h * (1 + e), 1.0, idx)
    dn, _ = _brute_density(pos, m, res.h * (1 - e), 1.0, idx)
    drho = (up - dn) / (2 * e * res.h[idx])
    # central difference of a piecewise-cubic sum: neighbours crossing h in the interval
    # add O(e) jumps, hence 1e-5 relative
    assert np.allclose(res.drho_dh[idx], drho, rtol=1e-5, atol=0)
    omega = 1 + res.h[idx] / (3 * res.rho[idx]) * drho
    assert np.allclose(res.omega[idx], omega, rtol=1e-6)


def test_divergence_of_linear_velocity_field():
    pos = lattice(12, 1.0, kind="cubic")
    n = len(pos)
    m = np.full(n, 1.0 / n)
    vel = np.zeros((n, 3))
    inner = np.all((pos > 0.3) & (pos < 0.7), axis=1)
    vel[:, 0] = 2.0 * pos[:, 0]  # div v = 2, curl v = 0 (away from the periodic seam)
    vel[:, 1] = -0.5 * pos[:, 2]  # adds curl (0.5 along x)
    res = density(pos, m, vel=vel, box=1.0)
    # On a lattice the SPH estimate of a linear field's divergence is the exact value times
    # the discrete gradient normalisation C = -(1/3 rho) sum_j m_j r_ij dW/dr (C = 1 in the
    # continuum limit). Compute C independently and compare: round-off only.
    i = int(np.argmax(inner))
    kd = cKDTree(pos, boxsize=1.0)
    nb = np.array(kd.query_ball_point(pos[i], res.h[i]))
    d = pos[nb] - pos[i]
    d -= np.round(d)
    r = np.sqrt((d * d).sum(axis=1))
    C = -(m[nb] * r * dW_dr(r, np.full(r.shape, res.h[i]))).sum() / (3 * res.rho[i])
    assert np.allclose(res.divv[inner], 2.0 * C, rtol=1e-12)
    assert np.allclose(res.curl[inner], 0.5 * C, rtol=1e-12)
    # and C itself is the known few-per-cent discretisation error of a 58-neighbour M4 sum
    # on a cubic lattice (measured 0.981)
    assert abs(C - 1) < 0.03


def test_density_bad_input():
    pos = np.random.default_rng(0).random((100, 3))
    with pytest.raises(ValueError, match="mass must be finite and > 0; particle index 3"):
        m = np.ones(100)
        m[3] = -1
        density(pos, m)
    bad = pos.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="particle index 7"):
        density(bad, np.ones(100))
    outside = pos.copy()
    outside[5, 2] = 1.5
    with pytest.raises(ValueError, match="particle index 5 lies outside the periodic box"):
        density(outside, np.ones(100), box=1.0)
    with pytest.raises(ValueError, match="h must be finite and > 0"):
        density(pos, np.ones(100), h=np.zeros(100))


# ---------------------------------------------------------------------------------------------
# forces


def _gas_state(n=3000, seed=1, box=1.0):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3))
    m = rng.uniform(0.5, 1.5, n) / n
    vel = rng.normal(size=(n, 3)) * 0.3
    gt = GasTree(pos, m, np.full(n, 0.1), box=box)
    r = density(pos, m, vel=vel, box=box, gas_tree=gt)
    A = rng.uniform(0.5, 2.0, n)
    P = A * r.rho ** (5 / 3)
    cs = np.sqrt(5 / 3 * P / r.rho)
    return gt, pos, m, vel, r, P, cs


@pytest.mark.parametrize("box", [1.0, None])
def test_forces_conserve_momentum_to_round_off(box):
    gt, pos, m, vel, r, P, cs = _gas_state(box=box)
    bal = np.random.default_rng(2).random(len(m))
    acc, dA, vs = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, P, cs, gamma=5 / 3,
                               balsara=bal, alpha=1.0)
    f = m[:, None] * acc
    # pair terms are equal and opposite: the sum cancels to round-off of the largest terms
    assert np.all(np.abs(f.sum(axis=0)) < 1e-13 * np.abs(f).sum(axis=0))
    assert np.all(dA >= 0)  # viscosity only heats
    # exact by construction (v_sig starts at 2 c_i and only grows); the 1e-12 slack only
    # guards a change in the order the kernel evaluates 2 c_i
    assert np.all(vs >= 2 * cs * (1 - 1e-12))


def test_viscosity_beta_weights_the_quadratic_term_only():
    # Pi_ij = -(alpha/2) (c_i + c_j - beta w_ij) w_ij / rho_ij for approaching pairs: with no
    # pressure and no sound speed the whole force is the quadratic term, exactly linear in
    # beta (0 gives no force; 6 gives twice 3, to round-off); with sound speed and no motion
    # there is no viscosity at all whatever beta. The Courant signal velocity keeps beta = 3.
    gt, pos, m, vel, r, P, cs = _gas_state(box=1.0)
    z = np.zeros_like(P)
    kw = dict(gamma=5 / 3, alpha=1.0, all_pairs=True)
    a0, dA0, vs0 = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, z, z, beta_visc=0.0, **kw)
    a3, dA3, vs3 = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, z, z, beta_visc=3.0, **kw)
    a6, dA6, _ = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, z, z, beta_visc=6.0, **kw)
    assert np.all(a0 == 0.0) and np.all(dA0 == 0.0)
    assert np.abs(a3).max() > 0
    np.testing.assert_allclose(a6, 2.0 * a3, rtol=1e-12, atol=1e-14 * np.abs(a3).max())
    np.testing.assert_allclose(dA6, 2.0 * dA3, rtol=1e-12, atol=1e-14 * np.abs(dA3).max())
    np.testing.assert_array_equal(vs0, vs3)
    still = np.zeros_like(vel)
    for b in (0.0, 3.0):
        a, _, _ = hydro_forces(gt, still, m, r.h, r.rho, r.omega, z, cs, beta_visc=b, **kw)
        assert np.all(a == 0.0)
    with pytest.raises(ValueError, match="hydro.visc_beta must be finite and >= 0"):
        SPH(EOS.adiabatic(5 / 3), beta=-1.0)


def _brute_forces(pos, vel, m, h, rho, omega, P, cs, bal, alpha, gamma, box, idx):
    """GADGET-2 eq. 7 and 10 evaluated pair by pair in numpy (the independent reference)."""
    acc = np.zeros((len(idx), 3))
    dA = np.zeros(len(idx))
    for k, i in enumerate(idx):
        d = pos[i] - pos
        if box is not None:
            d -= box * np.round(d / box)
        r = np.sqrt((d * d).sum(axis=1))
        sel = (r > 0) & ((r < h[i]) | (r < h))
        d, r = d[sel], r[sel]
        dwi = dW_dr(r, np.full(r.shape, h[i]))
        dwj = dW_dr(r, h[sel])
        w = ((vel[i] - vel[sel]) * d).sum(axis=1) / r
        vs = cs[i] + cs[sel] - 3 * np.minimum(w, 0)
        visc = np.where(w < 0, -0.5 * 0.5 * (alpha[i] + alpha[sel]) * vs * w
                        / (0.5 * (rho[i] + rho[sel])) * 0.5 * (bal[i] + bal[sel]), 0.0)
        dwbar = 0.5 * (dwi + dwj)
        br = m[sel] * (P[i] / (omega[i] * rho[i] ** 2) * dwi
                       + P[sel] / (omega[sel] * rho[sel] ** 2) * dwj + visc * dwbar)
        acc[k] = -(br[:, None] * d / r[:, None]).sum(axis=0)
        dA[k] = 0.5 * (gamma - 1) / rho[i] ** (gamma - 1) * (m[sel] * visc * w * dwbar).sum()
    return acc, dA


@pytest.mark.parametrize("box", [1.0, None])
def test_forces_match_pairwise_reference(box):
    gt, pos, m, vel, r, P, cs = _gas_state(n=2000, seed=9, box=box)
    rng = np.random.default_rng(11)
    bal = rng.random(len(m))
    al = rng.uniform(0.5, 1.5, len(m))
    acc, dA, _ = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, P, cs, gamma=5 / 3,
                              balsara=bal, alpha=al)
    idx = rng.choice(len(m), 40, replace=False)
    ref, ref_dA = _brute_forces(pos, vel, m, r.h, r.rho, r.omega, P, cs, bal, al, 5 / 3, box,
                                idx)
    # same pairs, same formula, different summation order and fastmath contraction: sums of
    # ~100 terms of mixed sign, so agreement to 1e-10 of the largest acceleration
    scale = np.abs(ref).max()
    assert np.max(np.abs(acc[idx] - ref)) < 1e-10 * scale
    assert np.allclose(dA[idx], ref_dA, rtol=1e-10, atol=1e-14 * np.abs(ref_dA).max())


def test_pressure_gradient_force():
    # P = P0 (1 + 0.1 sin 2 pi x) at uniform density: a = -grad P / rho
    pos = lattice(16, 1.0, kind="cubic")
    n = len(pos)
    m = np.full(n, 1.0 / n)
    gt = GasTree(pos, m, np.full(n, 0.1), box=1.0)
    r = density(pos, m, box=1.0, gas_tree=gt)
    P = 1.0 + 0.1 * np.sin(2 * np.pi * pos[:, 0])
    cs = np.sqrt(5 / 3 * P / r.rho)
    acc, _, _ = hydro_forces(gt, np.zeros((n, 3)), m, r.h, r.rho, r.omega, P, cs,
                             gamma=5 / 3, alpha=0.0)
    expect = -0.1 * 2 * np.pi * np.cos(2 * np.pi * pos[:, 0]) / r.rho
    # SPH's gradient of a sine sampled with h ~ 2.4 spacings = 0.15 wavelength: the kernel
    # smoothing error is ~ (k h)^2 / 10 ~ 8 % ; measured 3.1 %, bound 5 % of the amplitude
    err = np.max(np.abs(acc[:, 0] - expect)) / (0.2 * np.pi)
    assert err < 0.05
    assert np.max(np.abs(acc[:, 1:])) < 1e-12


# ---------------------------------------------------------------------------------------------
# the module in a run


def _gas_box(n_side=8, seed=4, amp=0.3):
    pos = lattice(n_side, 1.0, kind="cubic")
    n = len(pos)
    rng = np.random.default_rng(seed)
    vel = amp * rng.normal(size=(n, 3))
    vel -= vel.mean(axis=0)
    u = np.full(n, 1.0)
    return Particles(pos, vel, np.full(n, 1.0 / n), ptype=np.zeros(n, np.int8), u=u)


def test_fixed_step_run_conserves_momentum_and_energy():
    p = _gas_box()
    sph = SPH(EOS.adiabatic(5 / 3), box=1.0, alpha=1.0)
    sim = Simulation(p, [sph], t_end=0.1, dt_max=0.002, mode="fixed", dt_fixed=0.002)
    sim.run()
    mom = p.momentum()
    # all particles kick with antisymmetric forces each step: momentum stays at round-off
    assert np.all(np.abs(mom) < 1e-14 * np.abs(p.mass[:, None] * p.vel).sum(axis=0))
    # total energy (kinetic + thermal, the entropy formulation with viscous heating) is
    # conserved up to the integration error, second order in dt: measured 3.9e-6 here
    e = [row["E_total"] for row in sim.diagnostics]
    assert abs(e[-1] / e[0] - 1) < 2e-5
    assert sph.n_not_converged == 0


def _hot_spot_run(limiter):
    pos = lattice(10, 1.0, kind="cubic")
    n = len(pos)
    u = np.full(n, 1e-4)
    u[np.linalg.norm(pos - 0.5, axis=1) < 0.12] = 50.0
    p = Particles(pos, np.zeros((n, 3)), np.full(n, 1.0 / n), ptype=np.zeros(n, np.int8), u=u)
    sph = SPH(EOS.adiabatic(5 / 3), box=1.0, alpha=1.0, limiter=limiter)
    # dt_max large enough that the cold gas would sit 3+ bins above the hot spot
    sim = Simulation(p, [sph], t_end=0.05, dt_max=0.05, max_bins=20)
    sim.run()
    e = [row["E_total"] for row in sim.diagnostics]
    return sim.integrator, abs(e[-1] / e[0] - 1), p


def test_block_steps_with_limiter_wake_up():
    # a hot spot in a cold box (a tiny Sedov): without the limiter the cold gas the blast
    # reaches keeps its long step and the energy goes wrong (measured 4.2e-2); with it, new
    # steps are capped at 4x the neighbours' and the cold gas is woken (measured 1.9e-3 at
    # this resolution of 1000 particles, 13 steps)
    integ, de, p = _hot_spot_run(True)
    assert integ.n_woken > 0
    assert de < 5e-3
    assert np.all(np.isfinite(p.vel))
    integ_off, de_off, _ = _hot_spot_run(False)
    assert integ_off.n_woken == 0
    assert de_off > 5 * de


def test_sph_module_bad_input():
    g = _gas_box()
    p = Particles(g.pos, g.vel, g.mass, ptype=np.ones(g.n, np.int8), u=g.u)
    with pytest.raises(ValueError, match="no gas particles"):
        SPH(EOS.adiabatic()).setup(p, mode="block")
    u = np.ones(g.n)
    u[3] = -1.0
    p = Particles(g.pos, g.vel, g.mass, ptype=np.zeros(g.n, np.int8), u=u)
    with pytest.raises(ValueError, match="gas particle index 3"):
        SPH(EOS.adiabatic(), box=1.0).setup(p, mode="block")
    with pytest.raises(ValueError, match="hydro.limiter_factor"):
        SPH(EOS.adiabatic(), limiter_factor=3)
    with pytest.raises(ValueError, match="hydro.gamma"):
        EOS.adiabatic(1.0)


def test_conductivity_only_moves_heat():
    gt, pos, m, vel, r, P, cs = _gas_state(seed=7)
    u = P / ((5 / 3 - 1) * r.rho)
    common = dict(gamma=5 / 3, alpha=0.0)
    _, dA0, _ = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, P, cs, **common)
    _, dA1, _ = hydro_forces(gt, vel, m, r.h, r.rho, r.omega, P, cs, u=u, alpha_u=1.0, **common)
    # without viscosity the entropy is constant; the conductivity's du/dt is antisymmetric in
    # m_i du_i: the heat it moves sums to zero (round-off of the largest terms)
    assert np.max(np.abs(dA0)) == 0.0
    du = (dA1 - dA0) * r.rho ** (2 / 3) / (2 / 3)
    assert abs((m * du).sum()) < 1e-13 * np.abs(m * du).sum()
    assert np.abs(m * du).sum() > 0


def _converging_box(switch, t_end=0.05):
    p = _gas_box(n_side=8, amp=0.0)
    # converges at x = 0 (mod 1) at Mach ~3 (c = 0.75): it steepens into a shock pair
    p.vel[:, 0] = -2.0 * np.sin(2 * np.pi * p.pos[:, 0])
    sph = SPH(EOS.adiabatic(5 / 3), box=1.0, alpha=1.0, switch=switch, alpha_min=0.05)
    sim = Simulation(p, [sph], t_end=t_end, dt_max=0.01, mode="fixed", dt_fixed=0.0025)
    sim.run()
    return sph, p


def test_cullen_dehnen_alpha_rises_where_the_flow_converges():
    sph, p = _converging_box("cullen_dehnen", t_end=0.01)
    a = sph._alpha
    conv = sph._divv < 0
    assert np.all((a >= 0.05 - 1e-15) & (a <= 1.0 + 1e-15))
    # where the flow converges and steepens alpha rises well above the floor (measured
    # 0.33-0.43 after four steps); where it diverges the switch stays at the floor
    assert a[conv].mean() > 0.2
    assert np.all(a[~conv] == 0.05)
    # with the Balsara switch alpha is the constant alpha_visc
    sph_b, _ = _converging_box("balsara", t_end=0.0025)
    assert np.all(sph_b._alpha == 1.0)


def test_prediction_of_inactive_h_is_bounded():
    """An inactive particle's h and rho are predicted as h exp(div v dt / 3): bounded to a
    factor 2 in h (8 in rho), so gas stepping far beyond its Courant step (a fixed step, a
    softened point mass's core) cannot send h to 1e-124 and rho to inf, which a 1e5-particle
    disc did at t = 233 before the bound; inside the Courant step |div v| dt ~ C and the bound
    never acts. And a density gone non-finite is an error naming its particle."""
    from treesph.simulation import State

    p = _gas_box()
    sph = SPH(EOS.adiabatic(5 / 3), box=1.0)
    sph.setup(p, mode="block")
    h0 = sph._h.copy()
    sph._divv[0] = -1e4  # converging far beyond anything a Courant step allows
    sph._divv[1] = 1e4
    sph._t_last[:] = -1.0
    A = sph.entropy.copy()
    active = np.arange(2, p.n)
    sph.accelerations(State(p, p.vel, 0.0, {"entropy": A}), active)
    assert sph.h_now[0] == pytest.approx(0.5 * h0[0], rel=1e-12)
    assert sph.h_now[1] == pytest.approx(2.0 * h0[1], rel=1e-12)
    sph._rho[5] = np.inf
    with pytest.raises(ValueError, match="gas particle index 5"):
        sph._check_density(np.array([5]), sph.gas, p, 0.0)
