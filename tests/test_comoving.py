"""Comoving integration: the clock's drift/kick lengths and the leapfrog in ln a."""

import math

import numpy as np
import pytest

from treesph.comoving import Clock
from treesph.cosmology import Cosmology
from treesph.integrator import BlockLeapfrog
from treesph.particles import Particles

H0 = 0.1  # GADGET's internal units (1 kpc/h, 1e10 Msun/h, 1 km/s)
eds = Cosmology(omega0=1.0, omega_lambda=0.0, hubble_param=1.0, hubble0=H0)


def test_clock_matches_einstein_de_sitter_integrals():
    clock = Clock(eds, 0.01, 1.0)
    a0, a1 = 0.013, 0.71
    T0, T1 = math.log(a0), math.log(a1)
    # EdS: int dt/a^2 = 2/H0 (a0^-1/2 - a1^-1/2), int dt/a = 2/H0 (a1^1/2 - a0^1/2),
    # int dt = 2/(3 H0) (a1^3/2 - a0^3/2)
    want = {"drift": 2 / H0 * (a0 ** -0.5 - a1 ** -0.5),
            "kick": 2 / H0 * (a1 ** 0.5 - a0 ** 0.5),
            "field_kick": 2 / (3 * H0) * (a1 ** 1.5 - a0 ** 1.5)}
    for name, w in want.items():
        got = getattr(clock, name)(T0, T1)
        # 1e-12: Gauss-Legendre nodes are exact to round-off and the Hermite read-back errs
        # by O(dT^4) ~ (2.3e-3)^4 f'''' per cell; measured ~1e-15
        assert abs(got - w) < 1e-12 * abs(w), (name, got, w)
        assert abs(getattr(clock, name)(T1, T0) + w) < 1e-12 * abs(w)
    arr = clock.kick(np.array([T0, T0]), np.array([T1, T0]))
    assert arr.shape == (2,) and arr[1] == 0.0


def test_clock_refuses_times_outside_its_table():
    clock = Clock(eds, 0.1, 1.0)
    with pytest.raises(ValueError, match="outside the table"):
        clock.drift(math.log(0.01), 0.0)
    with pytest.raises(ValueError, match="a_begin"):
        Clock(eds, 0.0, 1.0)
    with pytest.raises(ValueError, match="must exceed"):
        Clock(eds, 1.0, 0.5)
    with pytest.raises(ValueError, match="Cosmology"):
        Clock(lambda a: a, 0.1, 1.0)


def _growing_mode_run(dlna, a_begin=0.02, a_end=1.0, mode="block"):
    """Independent particles in EdS with the linear-theory force of their own displacement:
    g = 4 pi G rho_mean psi = (3/2) H0^2 psi (Omega0 = 1), whose growing mode is psi = a s
    exactly (the Zel'dovich approximation is exact for this force)."""
    rng = np.random.default_rng(3)
    n = 50
    q = rng.uniform(0, 100, (n, 3))
    s = rng.normal(0, 1, (n, 3))
    pos = q + a_begin * s
    # p = a^2 dx/dt = a^2 (H a s) = H0 a^(3/2) s in EdS
    vel = H0 * a_begin ** 1.5 * s
    p = Particles(pos=pos, vel=vel, mass=np.ones(n), softening=np.full(n, 1.0))

    def forces(x, v, active, t):
        return 1.5 * H0 ** 2 * (x[active] - q[active]), np.zeros(active.shape[0])

    steps = np.full(n, dlna)
    steps[::2] *= 0.5  # two bins, so the block hierarchy is exercised

    def timestep(x, v, acc, idx, t):
        return steps[idx]

    clock = Clock(eds, a_begin, a_end)
    kw = dict(dt_max=dlna, mode="block") if mode == "block" else dict(mode="fixed",
                                                                       dt_fixed=dlna)
    integ = BlockLeapfrog(p, forces, timestep_fn=timestep, t0=math.log(a_begin), clock=clock,
                          max_bins=10, **kw)
    integ.advance_to(math.log(a_end))
    err_x = np.abs(p.pos - (q + a_end * s)).max() / np.abs(a_end * s).max()
    err_p = np.abs(p.vel - H0 * a_end ** 1.5 * s).max() / np.abs(H0 * a_end ** 1.5 * s).max()
    return err_x, err_p


def test_growing_mode_is_followed_to_second_order_in_dlna():
    e1 = _growing_mode_run(0.1)
    e2 = _growing_mode_run(0.05)
    # a factor 50 in a: errors of a few 1e-3 at dln a = 0.1 (measured 3.3e-3 in x, 1.8e-3 in
    # p), and they fall by ~4 when the step halves (second order; measured ratios 3.95, 3.88)
    assert e1[0] < 5e-3 and e1[1] < 5e-3, e1
    assert 3.5 < e1[0] / e2[0] < 4.5 and 3.5 < e1[1] / e2[1] < 4.5, (e1, e2)


def test_free_particles_drift_by_the_exact_factor():
    a0, a1 = 0.1, 0.5
    n = 4
    rng = np.random.default_rng(0)
    x0 = rng.uniform(0, 1, (n, 3))
    v0 = rng.normal(0, 1, (n, 3))
    p = Particles(pos=x0.copy(), vel=v0.copy(), mass=np.ones(n), softening=np.ones(n))
    clock = Clock(eds, a0, a1)
    integ = BlockLeapfrog(p, lambda x, v, act, t: (np.zeros((act.shape[0], 3)),
                                                    np.zeros(act.shape[0])),
                          timestep_fn=lambda x, v, acc, idx, t: np.full(idx.shape[0], 0.07),
                          dt_max=0.1, t0=math.log(a0), clock=clock)
    integ.advance_to(math.log(a1))
    # x = x0 + p int dt / a^2: drifts are additive; what remains is advance_to's snapping of
    # ln a1 to the tick grid (at most half a tick, 0.1 * 2^-31 = 4.7e-11 in ln a; measured
    # 4.6e-12 relative in x), so 2e-11
    want = x0 + v0 * 2 / H0 * (a0 ** -0.5 - a1 ** -0.5)
    assert np.allclose(p.pos, want, rtol=2e-11, atol=0)
    assert np.array_equal(p.vel, v0)


def test_a_clock_needs_a_timestep_function():
    p = Particles(pos=np.zeros((1, 3)), vel=np.zeros((1, 3)), mass=np.ones(1),
                  softening=np.ones(1))
    with pytest.raises(ValueError, match="timestep_fn"):
        BlockLeapfrog(p, lambda x, v, act, t: (np.zeros((1, 3)), np.zeros(1)), dt_max=0.1,
                      t0=math.log(0.1), clock=Clock(eds, 0.1, 1.0))
