"""The Noh implosion, small: problems/noh.toml at n = 16 against Noh's (1987) exact solution.

Fast subset of docs/hydro_validation.md ("Noh implosion"; the full size, n = 32, lives in
analysis/noh.py). The run is measured with the analysis script itself, so the numbers are
computed as the documented ones. Bounds were set after measuring; each says why it is there.
"""

from __future__ import annotations


import pytest

from _analysis import PROBLEMS, load_analysis, momentum_ratio  # noqa: E402


_load = load_analysis  # analysis/<name>.py as a module


common = _load("_hydro_common")
noh = _load("noh")

# n = 16 (8583 particles, ~10 s): the smallest sphere whose smeared shock (1.9 h beyond the
# exact r_s = 0.2 at every n measured, h = 0.068 here) stays inside the region where the exact
# solution holds, r < R - v0 t = 0.4.
NOH_N = 16


def _run(n, tmp):
    summary, snaps = common.run_problem(PROBLEMS / "noh.toml", [f"ics.params.n={n}"], tmp)
    res = noh.analyse(common.load_gas(snaps[-1]), summary.diagnostics)
    res["summary"] = summary
    return res


@pytest.fixture(scope="module")
def noh_res(tmp_path_factory):
    return _run(NOH_N, tmp_path_factory.mktemp("noh"))


def test_noh_shock_position_in_smoothing_lengths(noh_res):
    r = noh_res
    # SPH spreads the shock over ~2 h and puts the v_r = -v0/2 crossing ahead of the exact
    # front by a fixed number of smoothing lengths: +1.88 h here, +1.9 h at n = 32
    # (docs/hydro_validation.md), so the error converges as h. Between 0.5 h and 3 h: a shock
    # at the exact place to within half a kernel would mean the viscous pre-heating that
    # pushes it out (documented) had vanished, and one beyond 3 h a new error.
    assert 0.5 < r["r_shock_dx_over_h"] < 3.0, r["r_shock_dx_over_h"]


def test_noh_post_shock_density_between_inflow_and_exact(noh_res):
    r = noh_res
    # The exact post-shock density is 64; SPH's plateau is below it at this resolution
    # (16.1 here, 35 at n = 32: wall heating and pre-shock viscous heating, both documented)
    # but it is shocked gas: denser than the exact inflow just ahead of the shock,
    # rho0 (1 + v0 t / r_s)^2 = 16 (a 0.5 % margin below it covers the median's scatter), and
    # never above 64.
    assert r["rho_pre_exact_at_shock"] == pytest.approx(16.0, rel=1e-12)
    assert 0.995 * r["rho_pre_exact_at_shock"] < r["rho_plateau_median"] < r["rho_post_exact"]


def test_noh_wall_heating_reported(noh_res):
    r = noh_res
    # Noh's wall-heating error: the gas at the centre holds more entropy than the exact
    # post-shock value and less density (measured +1716 % and a 86 % deficit here, +808 % and
    # 76 % at n = 32). Both must be present and finite: a core at the exact entropy would mean
    # the analysis measured the wrong particles or SPH lost its viscous heating.
    assert r["n_core"] >= 8
    assert r["core_entropy_excess"] > 1.0, r["core_entropy_excess"]
    assert 0.3 < r["core_density_deficit"] < 1.0, r["core_density_deficit"]


def test_noh_energy_and_momentum(noh_res):
    s = noh_res["summary"]
    # adiabatic, no gravity, a free surface that does no work: the total energy is conserved
    # up to the block-step leapfrog's truncation error (measured +2.3e-4 at C = 0.15); 1e-3
    # is 4x that, the same bound as the Sod test's.
    assert abs(noh_res["energy"]["max_abs"]) < 1e-3, noh_res["energy"]
    # The sphere is cut from a centrosymmetric lattice with v = -v0 r_hat, and the pair forces
    # are antisymmetric: momentum stays at round-off even with block steps (measured
    # |p| / sum m|v| = 4.7e-15). 1e-12 allows the summation order of ~100 steps.
    assert momentum_ratio(s) < 1e-12


@pytest.mark.slow
def test_noh_converges(noh_res, tmp_path):
    # n = 16 -> 24: the shock error shrinks with h (fixed in units of h) and the plateau
    # density rises towards 64 (n = 20: 21, n = 32: 35 in docs/hydro_validation.md).
    fine = _run(24, tmp_path)
    assert fine["r_shock_rel_error"] < 0.8 * noh_res["r_shock_rel_error"]
    assert fine["rho_plateau_median"] > 1.1 * noh_res["rho_plateau_median"]
