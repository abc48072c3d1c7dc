"""Energy conservation of the Sedov blast (issue 5): where the error comes from.

docs/hydro_validation.md ("Energy") has the measurements behind these tests. With one small
fixed step the entropy formulation with its viscous heating conserves the energy to 1e-6 and
the error falls as dt^2; the diagnostics' thermal energy at a synchronised time is the one a
fresh density of every particle gives. What remains in a run is the leapfrog's truncation error
at the Courant step (|dE/E| ~ C^2; block steps about double it against one global step at the
same C), not an inconsistency of the formulation, the wake-up or the measurement.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from treesph.config import load_config
from treesph.hydro.sph import density
from treesph.simulation import Simulation

PROBLEM = Path(__file__).resolve().parent.parent / "problems" / "sedov.toml"


def _run(overrides, out):
    cfg = load_config(PROBLEM, list(overrides) + ["output.checkpoint_interval_s=0"])
    sim = Simulation.from_config(cfg, output_dir=out)
    summary = sim.run()
    return summary.energy_error, sim


def test_fixed_step_energy_error_is_second_order(tmp_path):
    # n = 8 (2048 particles) to t = 0.02 (the shock has left the injection region and swept
    # the first cold shells), every particle on one fixed step, both steps below every
    # particle's Courant step. Measured dE/E = -4.79e-6 (dt = 4e-4) and -1.20e-6 (dt = 2e-4):
    # a ratio of 4.00, the leapfrog's second order. An entropy kick over the wrong length, a
    # heating rate sampled at the wrong time or a diagnostic u at a stale density is a first-
    # order (or O(1)) error: the ratio would fall towards 2 and the error grow far beyond
    # 5e-6 (4x the measured value, the margin for summation order and thread count).
    base = ["ics.params.n=8", "timestepping.t_end=0.02", "output.times=[0.02]",
            "timestepping.mode=fixed"]
    e1, _ = _run(base + ["timestepping.dt_fixed=4e-4"], tmp_path / "a")
    e2, _ = _run(base + ["timestepping.dt_fixed=2e-4"], tmp_path / "b")
    assert abs(e2) < 5e-6, e2
    assert 3.3 < abs(e1 / e2) < 4.8, (e1, e2)


def test_block_run_diagnostics_use_current_densities(tmp_path):
    # Block steps with the limiter and wake-up (n = 8, C = 0.05, dt_max = t_end, so only the
    # end is synchronised). The diagnostics' thermal energy sum m u, u from the entropy at
    # each particle's last density, must be the one a fresh density of every particle at the
    # final positions gives: at a synchronised time every particle has just been evaluated.
    # Measured here: densities equal to 1.6e-13, thermal energies to 3.8e-15 of E. The run's
    # Newton iteration in h stops far below its tolerance (1e-5 in h, i.e. up to 3e-5 in rho);
    # 1e-6 in rho and 1e-8 E in thermal energy leave that room. A particle left on a
    # predicted density (rho exp(-div v dt), second order in its step) is off by far more
    # near the shock.
    e, sim = _run(["ics.params.n=8", "hydro.courant=0.05", "timestepping.t_end=0.03",
                   "timestepping.dt_max=0.03", "output.times=[0.03]"], tmp_path)
    assert sim.integrator.synchronised()
    assert sim.integrator.n_woken > 0  # the wake-up took part
    sph = next(m for m in sim.modules if hasattr(m, "entropy"))
    p = sim.particles
    g = sph.gas
    res = density(p.pos[g], p.mass[g], p.h[g].copy(), vel=p.vel[g], n_ngb=sph.n_ngb,
                  kernel=sph.kernel, box=sph.box, tol=1e-10, max_iter=100)
    assert np.max(np.abs(res.rho / p.rho[g] - 1.0)) < 1e-6
    u_fresh = sph.eos.u_from_entropy(sph.entropy[g], res.rho)
    E = sim.diagnostics[-1]["E_total"]
    assert abs(np.dot(p.mass[g], u_fresh - p.u[g])) < 1e-8 * abs(E)
    assert np.isfinite(e)


def test_phantom_sedov_set_up_meets_its_tolerance_with_individual_steps(tmp_path):
    """Issue 5's energy target on Phantom's own Sedov test (its test suite: a 16^3 cubic
    lattice, C_cour = 0.1 with h_Phantom = h / 2, i.e. C = 0.05 here, t = 0.1, dt_max = t_end,
    conductivity alpha_u = 1, neighbours' bins at most one apart, i.e. limiter factor 2;
    tolerance 2e-4): with individual steps and the limiter |dE/E| = 9.7e-5 (measured), below
    the 2e-4; without the limiter the same run is off by 0.18 (the blast outruns the cold gas's
    long steps). 0.01 separates the two by far."""
    phantom = ["ics.params.kind=cubic", "ics.params.n=16", "hydro.courant=0.05",
               "timestepping.t_end=0.1", "timestepping.dt_max=0.1", "output.times=[0.1]",
               "hydro.limiter_factor=2", "hydro.conductivity=1.0"]
    e, sim = _run(phantom, tmp_path / "limiter")
    assert sim.integrator.n_woken > 0 and len(np.unique(sim.integrator.bins)) > 1
    assert abs(e) < 2e-4, e
    e_off, _ = _run(phantom + ["hydro.limiter=false"], tmp_path / "off")
    assert abs(e_off) > 1e-2, e_off
