"""Sink particles (treesph.sinks, issue 6 item 4): accretion criteria, conservation of mass,
momentum and angular momentum to round-off through accretion events, the energy booked, sinks
on the smallest step, sink gravity, restarts after accretion, snapshots."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from treesph import gravity
from treesph.config import ConfigError, load_config
from treesph.hydro.eos import EOS
from treesph.hydro.module import SPH
from treesph.io.checkpoint import read_checkpoint
from treesph.particles import Particles
from treesph.simulation import RunInterrupted, SelfGravity, Simulation
from treesph.sinks import Sinks


def _infall(n=200, seed=1):
    """A rotating gas shell (0.12 < r < 0.6, mass 0.1) falling onto a sink of mass 1 that
    sits slightly off the centre and moves; every pair interacts (direct gravity)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.12, 0.6, n)
    mu = rng.uniform(-1, 1, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - mu ** 2)
    pos = np.stack([r * s * np.cos(ph), r * s * np.sin(ph), r * mu], 1)
    vel = 0.3 * np.stack([-pos[:, 1], pos[:, 0], np.zeros(n)], 1) \
        + 0.05 * rng.standard_normal((n, 3))
    pos = np.vstack([pos, [[0.01, 0.0, 0.0]]])
    vel = np.vstack([vel, [[0.0, 0.02, 0.0]]])
    return Particles(pos, vel, np.r_[np.full(n, 0.1 / n), 1.0],
                     ptype=np.r_[np.zeros(n, np.int8), 5],
                     softening=np.r_[np.full(n, 0.02), 0.0], u=np.full(n + 1, 0.05))


def _infall_sim(mode="fixed", t_end=0.1, **sink_kw):
    p = _infall()
    sph = SPH(EOS.adiabatic(5.0 / 3.0))
    sk = Sinks(accretion_radius=0.15, softening=0.01, **sink_kw)
    sim = Simulation(p, [SelfGravity(method="direct", eta=0.025), sph, sk], t_end=t_end,
                     dt_max=0.05, mode=mode, dt_fixed=0.001, diagnostics_every=5)
    return sim, sph, sk


def _totals(sim, sk):
    p = sim.particles
    spin = sk.spin.sum(axis=0) if sk.spin is not None else 0.0  # None before setup
    return (p.mass.sum(), p.momentum(), p.angular_momentum() + spin)


def test_accretion_conserves_mass_momentum_and_angular_momentum_to_round_off():
    """Fixed steps (every pair kicked together), direct gravity, SPH: without sinks p and L
    are conserved to round-off; the accretion events (tens of them) must keep it so, the
    sinks' spins included. Measured: |dP| = 1e-17, |dL| = 4e-19, |dm| = 1.6e-15 over 28
    events (44 particles accreted)."""
    sim, sph, sk = _infall_sim()
    n0 = sim.particles.n
    m0, P0, L0 = _totals(sim, sk)
    scale_p = float(np.sum(sim.particles.mass * np.linalg.norm(sim.particles.vel, axis=1)))
    scale_l = float(np.sum(sim.particles.mass * np.linalg.norm(
        np.cross(sim.particles.pos, sim.particles.vel), axis=1)))
    sim.run()
    m1, P1, L1 = _totals(sim, sk)
    assert sk.events > 10 and sim.particles.n < n0 - 10  # accretion happened, often
    assert sim.particles.n == n0 - sk.n_accreted.sum()
    assert sk.accreted_mass[0] == pytest.approx((n0 - sim.particles.n) * 0.1 / 200, rel=1e-12)
    # a few ulp per event of the sums (the sink's m v and m x x v are rebuilt each event)
    assert abs(m1 - m0) < 1e-14 * m0
    assert np.abs(P1 - P0).max() < 1e-13 * scale_p
    assert np.abs(L1 - L0).max() < 1e-13 * scale_l
    assert np.linalg.norm(sk.spin[0]) > 1e3 * np.abs(L1 - L0).max()  # the spin carries L
    # the diagnostics' L includes the spins: constant to round-off over the rows
    Lz = np.array([r["L_z"] for r in sim.diagnostics])
    assert np.abs(Lz - Lz[0]).max() < 1e-13 * scale_l


def test_each_event_books_its_energy():
    """At every accretion event K + U + W (exact sums, before and after, at the same time)
    changes by what E_accreted books, to round-off: the accreted particles' own kinetic,
    thermal and binding energy, the sink's move, and the neighbours' thermal energy, which
    falls as the particle leaves their density sums (U here from densities summed at the
    neighbours' h, which is what the booking assumes; measured 1e-16 of |E| ~ 0.2)."""
    from treesph.kernels import W as kernel_W

    sim, sph, sk = _infall_sim(t_end=0.05)
    orig = sim._accrete

    def energy():
        p = sim.particles
        g = np.flatnonzero(p.ptype == 0)
        _a, pg = gravity.direct(p.pos[g], p.mass[g], p.softening[g])
        r = np.linalg.norm(p.pos[g][:, None, :] - p.pos[g][None, :, :], axis=2)
        h = sph.h_now[:, None]
        rho = (p.mass[g][None, :] * kernel_W(r, np.broadcast_to(h, r.shape))).sum(axis=1)
        U = float(np.dot(p.mass[g], sph.eos.u_from_entropy(sph.entropy[g], rho)))
        W = 0.5 * float(np.dot(p.mass[g], pg)) + sk.energy(sim._mkstate(p.vel, 0.0))["potential"]
        return p.kinetic_energy() + U + W

    jumps = []

    def wrapped(integ, opened):
        e0, b0 = energy(), sk.E_accreted
        orig(integ, opened)
        if sk.E_accreted != b0:
            jumps.append((energy() - e0, sk.E_accreted - b0))
    sim._accrete = wrapped
    sim.run()
    j = np.array(jumps)
    assert j.shape[0] > 5
    assert np.abs(j[:, 0]).min() > 1e-5  # each event moves energy...
    assert np.abs(j[:, 0] + j[:, 1]).max() < 1e-13  # ... and books all of it


def _pair(dx, dv, *, m_gas=1e-3, r_acc=0.1, sinks=((0.0, 0.0, 0.0),), check_bound=True):
    """One gas particle at dx with velocity dv relative to the first of the given sinks."""
    ns = len(sinks)
    pos = np.vstack([np.asarray(sinks, float), np.asarray(sinks[0]) + np.asarray(dx)])
    vel = np.vstack([np.zeros((ns, 3)), [dv]])
    p = Particles(pos, vel, np.r_[np.ones(ns), m_gas], ptype=np.r_[np.full(ns, 5), 0])
    sk = Sinks(accretion_radius=r_acc, softening=0.0, check_bound=check_bound)
    sk.setup(p, mode="block")
    acc = np.zeros((p.n, 3))
    gone = sk.accrete(p, np.arange(p.n), acc, np.zeros(p.n))
    return gone, sk, p


def test_accretion_criteria():
    """Bate, Bonnell & Price (1995): inside r_acc, bound, with less angular momentum than a
    circular orbit at r_acc, and most bound to this sink."""
    v_esc = math.sqrt(2 * (1 + 1e-3) / 0.05)
    assert _pair((0.05, 0, 0), (-0.5, 0, 0))[0].tolist() == [1]  # bound, radial
    assert _pair((0.05, 0, 0), (-1.01 * v_esc, 0, 0))[0].size == 0  # unbound
    # bound but too much angular momentum: r = 0.09, v_t just above j_acc / r and below v_esc
    r = 0.09
    vt = 1.05 * math.sqrt((1 + 1e-3) * 0.1) / r
    assert vt < math.sqrt(2 * (1 + 1e-3) / r)
    assert _pair((r, 0, 0), (0, vt, 0))[0].size == 0
    assert _pair((r, 0, 0), (0, 0.95 * vt / 1.05, 0))[0].tolist() == [1]
    assert _pair((0.11, 0, 0), (0, 0, 0))[0].size == 0  # outside r_acc
    assert _pair((0.05, 0, 0), (-1.5 * v_esc, 0, 0), check_bound=False)[0].tolist() == [1]
    # two sinks at x = 0 and x = 0.15: a particle at x = 0.08 at rest relative to the first is
    # inside both; it goes to the one it is most bound to (the nearer, second one here)
    gone, sk, p = _pair((0.08, 0, 0), (0, 0, 0), sinks=((0, 0, 0), (0.15, 0, 0)))
    assert gone.tolist() == [2] and sk.n_accreted.tolist() == [0, 1]


def test_merge_moves_the_sink_to_the_centre_of_mass_and_keeps_the_spin():
    gone, sk, p = _pair((0.05, 0, 0), (0, 0.5, 0), m_gas=0.25, r_acc=0.1)
    assert gone.tolist() == [1]
    assert p.mass[0] == 1.25
    assert np.allclose(p.pos[0], [0.01, 0, 0], rtol=0, atol=1e-15)
    assert np.allclose(p.vel[0], [0, 0.1, 0], rtol=0, atol=1e-15)
    # internal angular momentum: mu r v = (1 * 0.25 / 1.25) * 0.05 * 0.5
    assert sk.spin[0] == pytest.approx([0, 0, 0.2 * 0.05 * 0.5], abs=1e-16)


def test_sinks_take_the_smallest_step_and_the_gas_keeps_its_own():
    """Block steps: whenever any particle's step ends, every sink's does (the limiter keeps
    sinks in the smallest occupied bin), while the gas spreads over several bins."""
    sim, sph, sk = _infall_sim(mode="block", t_end=0.2)
    seen = {"steps": 0, "bins": set()}

    def check(s, integ):
        act = set(integ.active.tolist())
        sinks = np.flatnonzero(s.particles.ptype == 5)
        assert all(int(i) in act for i in sinks)
        seen["steps"] += 1
        seen["bins"].update(np.unique(integ.bins).tolist())
    sim.add_callback(check)
    sim.run()
    assert seen["steps"] > 20 and len(seen["bins"]) >= 3
    assert sk.events > 0


def test_sink_gravity_is_newtonian_beyond_the_softening_and_symmetric():
    """Sink pairs against direct summation: exactly Newtonian beyond 2.8 eps (to 1e-14), and
    the forces on a sink equal and opposite to the forces it exerts (to round-off)."""
    rng = np.random.default_rng(3)
    n = 50
    pos = np.vstack([rng.uniform(-1, 1, (n, 3)), [[0.0, 0.0, 0.0], [0.5, 0.1, 0.0]]])
    p = Particles(pos, np.zeros((n + 2, 3)), np.r_[rng.uniform(0.1, 1, n), 2.0, 0.5],
                  ptype=np.r_[np.zeros(n, np.int8), 5, 5])
    sk = Sinks(softening=[0.01, 0.02])
    sk.setup(p, mode="block")
    acc, pot = sk.accelerations(sim_state(p), np.arange(p.n))
    # Newtonian reference, pairs that involve a sink only
    s = [n, n + 1]
    ref = np.zeros((p.n, 3))
    for i in range(p.n):
        for k in s:
            if k == i:
                continue
            d = p.pos[i] - p.pos[k]
            r = np.linalg.norm(d)
            assert r > 2.8 * 0.02
            ref[i] -= p.mass[k] * d / r ** 3
        if i in s:
            for j in range(n):
                d = p.pos[i] - p.pos[j]
                ref[i] -= p.mass[j] * d / np.linalg.norm(d) ** 3
    assert np.abs(acc - ref).max() < 1e-13 * np.abs(ref).max()
    assert np.abs((p.mass[:, None] * acc).sum(axis=0)).max() < 1e-14 * np.abs(
        p.mass[:, None] * acc).sum()


def sim_state(p):
    from treesph.simulation import State
    return State(p, p.vel, 0.0)


def test_binary_of_sinks_keeps_its_orbit():
    """Two sinks on a circular orbit (no gas), 5 orbits at 128 steps per orbit: the
    separation stays within the leapfrog error (measured 2e-5), the energy within 1e-4
    (measured 1.5e-6), and the orbit is that of two point masses under the self-gravity
    module's direct sum at the same fixed step (Newtonian at r > 2.8 eps in both; measured
    7e-14 apart; the common phase lag, 0.025 rad, is the leapfrog's)."""
    m1, m2, a = 1.0, 0.3, 1.0
    v = math.sqrt((m1 + m2) / a)
    x0 = [[-m2 / (m1 + m2) * a, 0, 0], [m1 / (m1 + m2) * a, 0, 0]]
    v0 = [[0, -m2 / (m1 + m2) * v, 0], [0, m1 / (m1 + m2) * v, 0]]
    P = 2 * math.pi * math.sqrt(a ** 3 / (m1 + m2))
    p = Particles(x0, v0, [m1, m2], ptype=[5, 5])
    sk = Sinks(softening=0.01, eta=0.0125, accrete=False)
    sim = Simulation(p, [sk], t_end=5 * P, dt_max=P / 16, diagnostics_every=16)
    sim.run()
    assert np.all(sim.integrator.bins == 3)  # eta = 0.0125 of P -> P / 128
    sep = np.linalg.norm(p.pos[1] - p.pos[0])
    assert abs(sep - a) < 2e-4
    E = np.array([r["E_total"] for r in sim.diagnostics])
    assert np.abs(E - E[0]).max() < 1e-4 * abs(E[0])
    q = Particles(x0, v0, [m1, m2], ptype=[1, 1], softening=0.01)
    ref = Simulation(q, [SelfGravity(method="direct")], t_end=5 * P, dt_max=P / 16,
                     mode="fixed", dt_fixed=P / 128, diagnostics_every=1000)
    ref.run()
    assert np.abs(q.pos - p.pos).max() < 1e-11  # round-off over 640 steps


# ---------------------------------------------------------------------------------------------
# from a parameter file


def _disc_cfg(out, **extra):
    cfg = {
        "run": {"name": "sinkdisc", "seed": 2},
        "ics": {"type": "disc", "params": {
            "n": 600, "M": 1.0, "softening": 0.0, "M_disc": 0.001, "R_in": 0.3, "R_out": 1.5,
            "cs0": 0.05, "sampling": "quasi", "central_sink": True, "planet_mass": 0.01,
            "planet_radius": 0.8}},
        "sinks": {"enabled": True, "accretion_radius": [0.35, 0.05],
                  "softening": [0.02, 0.01]},
        "hydro": {"enabled": True, "eos": "locally_isothermal", "sound_speed": 0.05,
                  "viscosity_switch": "disc", "alpha_visc": 0.1},
        "gravity": {"enabled": False},
        "timestepping": {"t_end": 1.0, "dt_max": 0.1},
        "output": {"dir": str(out), "times": [0.0, 0.5, 1.0], "checkpoint_interval_s": 0.0},
    }
    for k, v in extra.items():
        cfg[k] = {**cfg[k], **v}
    return load_config(cfg)


def test_disc_with_star_and_planet_sinks_restarts_bitwise_after_accretion(tmp_path):
    """A disc about a star sink with a planet sink (problems/planet_gap.toml in small): the
    star swallows the inner edge (r_acc beyond R_in), the run is stopped after the particle
    count changed and resumed from its checkpoint: same particles, sinks and snapshots."""
    ref = Simulation.from_config(_disc_cfg(tmp_path / "ref"))
    ref.run()
    sk = ref.modules[-1]
    assert sk.n_accreted[0] > 0  # the star accreted
    n_end = ref.particles.n

    a = Simulation.from_config(_disc_cfg(tmp_path / "a"))
    n0 = a.particles.n

    def stop(sim, integ):
        if sim.particles.n < n0 and integ.synchronised() and integ.time > 0.2:
            sim.request_stop("test")
    a.add_callback(stop)
    with pytest.raises(RunInterrupted) as info:
        a.run()
    ck = read_checkpoint(info.value.checkpoint)
    assert len(ck["particles"]["mass"]) < n0
    b = Simulation.from_checkpoint(tmp_path / "a")
    b.run()
    assert b.particles.n == n_end
    for key in ("pos", "vel", "mass", "ids", "ptype"):
        assert getattr(b.particles, key).tobytes() == getattr(ref.particles, key).tobytes()
    skb = b.modules[-1]
    assert skb.spin.tobytes() == sk.spin.tobytes()
    assert skb.n_accreted.tolist() == sk.n_accreted.tolist()
    with h5py.File(tmp_path / "ref" / "snapshot_002.hdf5") as f, \
            h5py.File(tmp_path / "a" / "snapshot_002.hdf5") as g:
        for name in ("Coordinates", "Masses", "AccretedMass", "SpinAngularMomentum"):
            assert f["PartType5"][name][()].tobytes() == g["PartType5"][name][()].tobytes()
        assert f["Header"].attrs["NumPart_ThisFile"][0] == n_end - 2
        assert f["PartType5"]["AccretionRadius"][()].tolist() == [0.35, 0.05]
        assert f["PartType5"]["NumberOfAccretedParticles"][()].sum() == n0 - n_end


def test_sinks_bad_input(tmp_path):
    with pytest.raises(ConfigError, match="type 5"):
        Simulation.from_config(_disc_cfg(tmp_path, ics={"params": {
            "n": 200, "R_in": 0.3, "R_out": 1.5, "softening": 0.0, "central_sink": False}}))
    with pytest.raises(ConfigError, match="sinks.accretion_radius"):
        Simulation.from_config(_disc_cfg(tmp_path, sinks={"accretion_radius": [0.1, 0.1, 0.1]}))
    with pytest.raises(ConfigError, match="sinks.softening"):
        _disc_cfg(tmp_path, sinks={"softening": [-1.0]})
    with pytest.raises(ValueError, match="planet_mass"):
        from treesph.ics import make_ics
        make_ics("disc", {"n": 100, "planet_mass": 0.01, "planet_radius": 1.0})
