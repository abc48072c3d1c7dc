"""Comoving runs end to end: TreePM gravity, the comoving leapfrog, the parameter file."""

import math

import numpy as np
import pytest

from treesph.config import load_config
from treesph.cosmology import Cosmology
from treesph.exact.zeldovich import zeldovich_pancake
from treesph.particles import Particles
from treesph.simulation import SelfGravity, Simulation

H0 = 0.1
G = 43007.1  # GADGET's units


def _lattice(n, box, shift=0.5):
    g = (np.arange(n) + shift) * box / n
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def _mean_mass(cosmo, box, n):
    return cosmo.mean_matter_density(G) * box ** 3 / n ** 3


def _run(particles, cosmo, box, a0, a1, dlna=0.05):
    grav = SelfGravity(G=G, box=box, eta=0.025)
    sim = Simulation(particles, [grav], t_begin=a0, t_end=a1, dt_max=dlna, max_bins=12,
                     cosmology=cosmo)
    sim.run()
    return sim


def test_uniform_lattice_stays_at_rest_under_expansion():
    cosmo = Cosmology(0.3, 0.7, 0.7, hubble0=H0)
    n, box = 8, 10000.0
    q = _lattice(n, box)
    m = _mean_mass(cosmo, box, n)
    p = Particles(pos=q.copy(), vel=np.zeros_like(q), mass=np.full(n ** 3, m),
                  softening=np.full(n ** 3, box / n / 30))
    _run(p, cosmo, box, 0.05, 0.5)
    # a perfect lattice commensurate with the mesh feels no force; TreePM's residual on it
    # (~5e-7 G m / spacing^2) drifts it by 1.6e-7 of a spacing over a factor 10 in a
    # (measured); bound 1e-6
    d = p.pos - q
    d -= box * np.round(d / box)
    assert np.abs(d).max() < 1e-6 * box / n


def test_single_mode_grows_with_the_linear_growth_factor_in_lcdm():
    """A small plane-wave displacement psi = A D(a) sin(k q) / k, p = a^2 H f psi: in 1D the
    Zel'dovich approximation is exact, so the mode's amplitude must follow D(a) of the
    background (here flat LCDM, where D differs from a by 20 % at a = 1)."""
    cosmo = Cosmology(0.3, 0.7, 0.7, hubble0=H0)
    n, box = 8, 20000.0
    k = 2 * math.pi / box
    q = _lattice(n, box)
    a0, a1 = 0.1, 1.0
    A = 0.02  # delta amplitude at a0: psi = A sin(kq) / k
    D0 = cosmo.growth_factor(a0)
    s0 = A * np.sin(k * q[:, 0]) / k
    pos = q.copy()
    pos[:, 0] += s0
    vel = np.zeros_like(q)
    # canonical p = a^2 dx/dt = a^2 H f psi
    vel[:, 0] = a0 ** 2 * cosmo.hubble(a0) * cosmo.growth_rate(a0) * s0
    m = _mean_mass(cosmo, box, n)
    p = Particles(pos=np.mod(pos, box), vel=vel, mass=np.full(n ** 3, m),
                  softening=np.full(n ** 3, box / n / 30))
    _run(p, cosmo, box, a0, a1)
    d = p.pos[:, 0] - q[:, 0]
    d -= box * np.round(d / box)
    amp = 2 * np.mean(d * np.sin(k * q[:, 0])) * k  # projection on the mode
    want = A * cosmo.growth_factor(a1) / D0
    # 1e-2: TreePM's force on the 8^3 near-lattice (its error there is a per-cent of the
    # small net force) and the second-order leapfrog in ln a (measured 7.4e-3); EdS growth
    # would be off by 22 %, so a wrong background cannot pass
    assert abs(amp / want - 1) < 1e-2, (amp, want)
    assert abs(cosmo.growth_factor(a1) / D0 - a1 / a0) > 0.15 * a1 / a0


def _pancake_errors(tmp_path, method):
    cfg = load_config("problems/zeldovich.toml", [
        "ics.params.n=8", "gravity.softening=266.7", "hydro.enabled=false",
        "gravity.pm_grid=64", f"gravity.periodic_method={method}",
        "timestepping.t_end=0.3333333333333333",
        "output.times=[0.009900990099009901,0.3333333333333333]",
        "output.checkpoint_interval_s=0"])
    sim = Simulation.from_config(cfg, output_dir=tmp_path / method)
    summary = sim.run()
    assert summary.t_end == pytest.approx(1 / 3, rel=1e-12)
    from treesph.io import read_snapshot

    snap = read_snapshot(summary.snapshots[-1])
    assert snap.time == pytest.approx(1 / 3, rel=1e-12)
    assert snap.redshift == pytest.approx(2.0, rel=1e-9)
    g = snap.gas
    x = np.asarray(g.raw("Coordinates"))[:, 0]
    u = np.asarray(g.raw("Velocities"))[:, 0]
    ids = np.asarray(g.raw("ParticleIDs")).astype(np.int64)
    box, n = 64000.0, 8
    qx = ((ids - 1) // (n * n) + 0.5) * box / n
    ex = zeldovich_pancake(qx, 1 / 3, box=box, a_caustic=0.5, hubble0=H0)
    dx = x - ex.x
    dx -= box * np.round(dx / box)
    amp = H0 / 0.5 * box / (2 * math.pi)  # |u| of the wave (EdS: constant)
    rows = sim.diagnostics
    return (np.abs(dx).max() / (box / n), np.abs(u - ex.vel_gadget).max() / amp,
            abs(rows[-1]["E_total"] - rows[0]["E_total"]) / rows[-1]["E_kinetic"])


def test_zeldovich_pancake_problem_follows_the_exact_solution(tmp_path):
    """problems/zeldovich.toml at 8^3, gravity only (the gas is cold: its pressure does not
    matter before the caustic), to z = 2, against the exact solution and against the same
    run with direct Ewald summation."""
    tpm = _pancake_errors(tmp_path, "treepm")
    ewald = _pancake_errors(tmp_path, "ewald")
    # At s = D/D_c = 2/3 the particles have moved up to 0.85 spacings. Eight sheets of 8 x 8
    # particles are not the continuous medium of the exact solution: even the exact periodic
    # force (Ewald) leaves them 4.0 % of a spacing and 19 % of the wave's velocity amplitude
    # off at the mid-plane sheets (measured); TreePM on a 64^3 mesh 4.6 % and 21 %. Bounds:
    # 6 % and 30 %, and TreePM within 30 % of Ewald's error.
    assert tpm[0] < 0.06 and tpm[1] < 0.30, tpm
    assert tpm[0] < 1.3 * ewald[0] and tpm[1] < 1.3 * ewald[1], (tpm, ewald)
    # the Layzer-Irvine energy is E_total in comoving runs: with the exact periodic potential
    # (Ewald) it is conserved to the step error, 2.3e-3 of the kinetic energy (measured).
    # (TreePM's potential, not its force, carries a configuration-dependent error on
    # near-lattice positions that shows as 0.18 K here: a known limit, docs/cosmology.md.)
    assert ewald[2] < 1e-2, ewald


def test_uniform_gas_keeps_its_entropy_under_pure_expansion():
    """A uniform periodic gas lattice in EdS with SPH and TreePM: no pressure gradients, no
    forces, the Hubble flow makes every pair recede (no viscosity), so the entropy stays put
    and the physical u falls as a^(-3 (gamma - 1)) = a^-2 (adiabatic expansion)."""
    from treesph.hydro.eos import EOS
    from treesph.hydro.module import SPH

    cosmo = Cosmology(1.0, 0.0, 1.0, hubble0=H0)
    # 8^3: a lattice commensurate with TreePM's 16^3 mesh (on one that is not, e.g. 6^3 or
    # 7^3, the mesh's anisotropy leaves spurious forces of 5-13 % of G m / spacing^2, which
    # a perfect lattice shows bare: docs/periodic_gravity.md)
    n, box = 8, 8000.0
    q = _lattice(n, box)
    m = _mean_mass(cosmo, box, n)
    u0 = 50.0  # (km/s)^2
    p = Particles(pos=q.copy(), vel=np.zeros_like(q), mass=np.full(n ** 3, m),
                  softening=np.full(n ** 3, box / n / 30), u=np.full(n ** 3, u0),
                  ptype=np.zeros(n ** 3, np.int8))
    sph = SPH(EOS.adiabatic(5.0 / 3.0), box=box, courant=0.15)
    grav = SelfGravity(G=G, box=box, eta=0.025)
    a0, a1 = 0.1, 0.4
    sim = Simulation(p, [grav, sph], t_begin=a0, t_end=a1, dt_max=0.05, max_bins=12,
                     cosmology=cosmo)
    first = []
    sim.add_callback(lambda s_, integ: first.append(sph.entropy.copy()) if not first else None)
    sim.run()
    A0 = first[0]  # after the first step (the module sets the entropy up in run())
    # entropy: only round-off (no viscosity acts on receding pairs, pressure forces cancel
    # on the lattice); 1e-10 relative
    assert np.allclose(sph.entropy, A0, rtol=1e-10, atol=0)
    # u_phys = u0 (a0 / a1)^2 for gamma = 5/3; the lattice's SPH density is uniform, so
    # the same for every particle to the h iteration's tolerance (1e-5 in h -> 3e-5 in rho)
    assert np.allclose(p.u, u0 * (a0 / a1) ** 2, rtol=1e-4), (p.u.min(), p.u.max())
    d = p.pos - q
    d -= box * np.round(d / box)
    assert np.abs(d).max() < 1e-6 * box / n  # and the lattice stays at rest


def test_comoving_sph_run_resumed_from_a_checkpoint_is_bitwise_identical(tmp_path):
    """The 8^3 pancake with SPH and TreePM, stopped by request_stop and continued with
    Simulation.from_checkpoint: the clock, the canonical velocities, the SPH state and the
    Layzer-Irvine sum carry over (positions, velocities, entropies, diagnostics equal)."""
    over = ["ics.params.n=8", "gravity.softening=266.7", "timestepping.t_end=0.05",
            "output.times=[0.009900990099009901,0.03,0.05]",
            "output.checkpoint_interval_s=0"]
    ref = Simulation.from_config(load_config("problems/zeldovich.toml", over),
                                 output_dir=tmp_path / "ref")
    ref.run()
    a = Simulation.from_config(load_config("problems/zeldovich.toml", over),
                               output_dir=tmp_path / "a")

    def stop(sim, integ):
        if integ.n_steps >= 12:
            sim.request_stop("test")
    a.add_callback(stop)
    from treesph.simulation import RunInterrupted

    with pytest.raises(RunInterrupted) as info:
        a.run()
    assert 0.0099 < info.value.time < 0.05  # reported as a scale factor
    b = Simulation.from_checkpoint(tmp_path / "a")
    b.run()
    for key in ("pos", "vel", "u", "rho", "h"):
        assert getattr(ref.particles, key).tobytes() == getattr(b.particles, key).tobytes(), key
    assert ref.modules[1].entropy.tobytes() == b.modules[1].entropy.tobytes()
    rows_ref = [(r["time"], r["E_total"]) for r in ref.diagnostics]
    rows_b = [(r["time"], r["E_total"]) for r in b.diagnostics]
    assert rows_ref == rows_b


def _pancake_gas_heating(tmp_path, switch):
    """Max over the gas of u / u_adiabatic - 1 on the 8^3 pancake at z = 2 (before the
    caustic: the exact gas is adiabatic, T ~ a^-2 (rho / rho_mean)^(2/3))."""
    cfg = load_config("problems/zeldovich.toml", [
        "ics.params.n=8", "gravity.softening=266.7", "gravity.pm_grid=64",
        f"hydro.viscosity_switch={switch}", "timestepping.t_end=0.3333333333333333",
        "output.times=[0.009900990099009901,0.3333333333333333]",
        "output.checkpoint_interval_s=0"])
    summary = Simulation.from_config(cfg, output_dir=tmp_path / switch).run()
    from treesph.io import read_snapshot

    snap = read_snapshot(summary.snapshots[-1])
    g = snap.gas
    x = np.asarray(g.raw("Coordinates"))[:, 0]
    u = np.asarray(g.raw("InternalEnergy"))
    u0 = np.asarray(read_snapshot(summary.snapshots[0]).gas.raw("InternalEnergy"))
    ex = zeldovich_pancake(x, 1 / 3, box=64000.0, a_caustic=0.5, hubble0=H0,
                           coordinate="eulerian")
    # the ICs' u is that of the uniform entropy at a_i: u = u_i (a_i / a)^2 (rho/rho_mean)^(2/3)
    u_ad = np.median(u0) * (3 / 101) ** 2 * ex.density_ratio ** (2 / 3)
    return float(np.max(u / u_ad - 1.0))


def test_cullen_dehnen_keeps_the_cold_converging_gas_adiabatic(tmp_path):
    """Comoving SPH with the Cullen & Dehnen switch (physical div v including the Hubble flow,
    its time derivative in cosmic time): the gas falling onto the pancake stays on its adiabat
    until the caustic, where the Balsara switch (inactive in pure compression) heats it."""
    cd = _pancake_gas_heating(tmp_path, "cullen_dehnen")
    bal = _pancake_gas_heating(tmp_path, "balsara")
    # measured on 8^3 at z = 2: Cullen & Dehnen 0.096 above the adiabat at most (the SPH
    # density of the central sheets differs from the exact one), Balsara 3.8e6 (T ~ 1e5 K
    # instead of ~0.1 K); bounds 0.3 and 1e3
    assert cd < 0.3, cd
    assert bal > 1e3, bal
