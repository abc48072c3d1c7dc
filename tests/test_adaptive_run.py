"""gravity.adaptive_softening in a run (issue 6 item 1; the kernels are tested in
tests/test_adaptive_softening.py): the SPH module goes first and hands h to the tree, the gas
softening follows h, and K + U + W (with the softening's self-energy) is conserved to the
leapfrog's second-order error."""

import numpy as np
import pytest

from treesph.config import ConfigError, load_config
from treesph.simulation import Simulation


def _cfg(dt, adaptive=True, out="unused", **gravity):
    return load_config({
        "run": {"name": "adaptive", "seed": 1},
        "ics": {"type": "evrard", "params": {"n": 300, "method": "lattice"}},
        "hydro": {"enabled": True, "gamma": 5.0 / 3.0, "alpha_visc": 0.0,
                  "viscosity_switch": "none"},
        "gravity": {"softening": 0.02, "adaptive_softening": adaptive, "method": "direct",
                    **gravity},
        "timestepping": {"t_end": 0.2, "dt_max": 0.01, "mode": "fixed", "dt_fixed": dt},
        "output": {"dir": str(out), "times": [0.0, 0.2], "checkpoint_interval_s": None},
    })


def _error(dt, out):
    sim = Simulation.from_config(_cfg(dt, out=out))
    assert [m.name for m in sim.modules] == ["SPH", "self-gravity"]
    sim.run()
    E = np.array([r["E_total"] for r in sim.diagnostics])
    p = sim.particles
    sph = sim.modules[0]
    # the gas softening is the SPH support over 2.8 (GADGET's spline: h = 2.8 eps)
    assert np.allclose(p.softening * 2.8, sph.h_now, rtol=1e-14, atol=0)
    return np.abs(E - E[0]).max() / abs(sim.diagnostics[0]["E_potential"])


def test_adaptive_softening_run_conserves_energy_to_second_order(tmp_path):
    """Evrard sphere (300 particles, no viscosity, fixed steps) to t = 0.2: measured
    dE / |W(0)| = 1.55e-6 at dt = 0.01 and 3.9e-7 at 0.005 (a factor 4.0: second order). The
    bounds are ~2x the measured; without the correction force the kernel tests' ball drifts
    by 8e-3 of E whatever the step, so a correction lost in the wiring fails both."""
    e1 = _error(0.01, tmp_path / "a")
    e2 = _error(0.005, tmp_path / "b")
    assert e1 < 3e-6 and e2 < 8e-7
    assert e1 / e2 > 3.0  # second order (4 expected)


def test_adaptive_softening_needs_hydro_and_open_boundaries(tmp_path):
    cfg = _cfg(0.01, out=tmp_path)
    d = cfg.to_dict()
    d["hydro"]["enabled"] = False
    with pytest.raises(ConfigError, match="adaptive_softening"):
        Simulation.from_config(load_config(d))
    with pytest.raises(ConfigError, match="adaptive_softening"):
        Simulation.from_config(_cfg(0.01, out=tmp_path, kernel="plummer"))
