"""The SPH validation problems, small: Sod and Sedov runs against their exact solutions.

Fast subset of docs/hydro_validation.md (the full-size runs live in analysis/). Each test runs
problems/*.toml at a low resolution in this process and measures it with the analysis scripts
(analysis/sod.py, analysis/sedov.py), so the numbers are computed the same way as the
documented ones. Bounds were set after measuring; each comment says why a bound is where it is.
"""

from __future__ import annotations

import math

import pytest

from _analysis import PROBLEMS, load_analysis, momentum_ratio  # noqa: E402


_load = load_analysis  # analysis/<name>.py as a module


common = _load("_hydro_common")
sod = _load("sod")
sedov = _load("sedov")

# n = 8 is the smallest tube whose low-density state keeps its 58 neighbours: its h (0.094)
# is below the periodic cap of half the tube's width (0.125); at n = 6 h would be capped there.
SOD_N = 8
SOD_T = 0.2  # the problem's own time: both fans developed, not yet interacting (t < 0.27)


@pytest.fixture(scope="module")
def sod_res(tmp_path_factory):
    out = tmp_path_factory.mktemp("sod")
    summary, snaps = common.run_problem(
        PROBLEMS / "sod.toml",
        [f"ics.params.n={SOD_N}", f"timestepping.t_end={SOD_T}", f"output.times=[{SOD_T}]"],
        out)
    res = sod.analyse(common.load_gas(snaps[-1]))
    res["summary"] = summary
    return res


def test_sod_density_l1_against_exact(sod_res):
    l1 = sod_res["l1"]["rho"]["binned"]
    floor = sod_res["l1_rho_kernel_floor"]
    # The floor is the exact density smoothed with the SPH kernel at the run's h: the density an
    # SPH sum gives if every particle sits where the exact solution puts its mass (computed from
    # the exact solution alone). The artificial viscosity spreads a shock over more than one
    # kernel width and the contact carries SPH's pressure blip, so a correct solver sits a small
    # factor above the floor: measured 2.2 at this n (2.0-2.6 for alpha_visc = 0.1-3). The
    # factor grows with n (2.5 at n = 12, 3.0 at n = 16: SPH converges more slowly than the
    # floor), so the bound holds for n = 8 only. A factor 3 fails gross errors: the same
    # particles against the gamma = 1.4 solution give 4.5 floors. (Subtler ones, a few % in a
    # wave speed, are left to the position test below.)
    assert floor > 0
    assert l1 < 3.0 * floor, (l1, floor)
    # and the other fields are sane too: the binned L1 of v, P are below 10 % of their scales
    # (|v| <= 0.84, P <= 1): measured 0.036 and 0.016
    assert sod_res["l1"]["v"]["binned"] < 0.1 * 0.84
    assert sod_res["l1"]["P"]["binned"] < 0.1


def test_sod_wave_positions_within_a_smoothing_length(sod_res):
    # issue 5: the shock, contact and rarefaction within a smoothing length of the exact
    # positions (h = kernel support, the local median); measured |dx| <= 0.26 h at n = 8
    for w in sod_res["waves"]:
        assert math.isfinite(w["dx_over_h"]), w
        assert abs(w["dx_over_h"]) < 1.0, w


def test_sod_two_interfaces_are_mirror_images(sod_res):
    # The periodic tube is mirror-symmetric about the middle of the right state (the lattice
    # and the two Riemann problems map onto each other with v -> -v), so each wave measured at
    # the wrap interface must sit where its mirror image sits at the main one, dx -> -dx.
    # Only round-off and summation order can break that: 0.01 h is far above them and far below
    # the 0.1-0.3 h offsets being compared (a min-image error at x = 0 = L breaks it at ~h).
    waves = {(w["interface"], w["wave"]): w["dx_over_h"] for w in sod_res["waves"]}
    pairs = [("left_rarefaction_head", "right_rarefaction_head"),
             ("left_rarefaction_middle", "right_rarefaction_middle"),
             ("left_rarefaction_tail", "right_rarefaction_tail"),
             ("right_shock", "left_shock"), ("contact", "contact")]
    for a, b in pairs:
        assert abs(waves[("main", a)] + waves[("wrap", b)]) < 0.01, (a, b, waves)


def test_sod_energy_conserved(sod_res):
    # adiabatic and periodic: total energy is conserved up to the leapfrog's O(dt^2) error;
    # measured 2.2e-4 at C = 0.15 (n = 8). 1e-3 leaves a factor 4.5 (the error grows ~C^2,
    # so a doubled step or a missing half-kick of the entropy shows up beyond it).
    assert abs(sod_res["summary"].energy_error) < 1e-3


def test_sod_momentum_block_steps(sod_res):
    # The periodic tube holds two interfaces that are mirror images, and the pair forces are
    # antisymmetric, so the total momentum stays at round-off even with block steps (measured
    # |p| / sum m|v| = 1.1e-14; one fixed step for everyone: 9e-15). 1e-12 (as for Sedov)
    # allows the summation order of the run's steps; a force that is not antisymmetric, or a
    # kick given to one side of a pair only, gives far more. (Without such a symmetry, pairs in
    # different bins are kicked at different times and exchange momentum at the leapfrog's
    # truncation order, as in GADGET-2, SWIFT and Phantom with individual steps.)
    assert momentum_ratio(sod_res["summary"]) < 1e-12


@pytest.mark.parametrize("mode", ["fixed", "block"])
def test_sod_momentum_without_symmetry(mode, tmp_path):
    # A left state moving at v_L = 0.3 breaks the mirror symmetry of the two interfaces.
    # With one fixed step for every particle each pair is kicked together with antisymmetric
    # forces: the momentum stays at round-off (measured 7.3e-14; 1e-12 allows 40 steps'
    # summation order). With block steps a pair in different bins is kicked at different times
    # with forces evaluated at different times, so it exchanges momentum (measured 3.8e-5 of
    # sum m|v| by t = 0.1), as in GADGET-2 and Phantom with individual steps; 2e-4 (5x) bounds
    # it, so a kick given to one side of a pair only (~1e-2) would fail.
    steps = (["timestepping.mode=fixed", "timestepping.dt_fixed=0.0025",
              "timestepping.dt_max=0.0025"] if mode == "fixed" else [])
    summary, _ = common.run_problem(
        PROBLEMS / "sod.toml",
        [f"ics.params.n={SOD_N}", "ics.params.v_L=0.3", "timestepping.t_end=0.1",
         "output.times=[0.1]"] + steps, tmp_path)
    assert momentum_ratio(summary, change=True) < (1e-12 if mode == "fixed" else 2e-4)


# ---------------------------------------------------------------------------------- Sedov

# n = 12 (6912 particles), t = 0.05 (R = 0.347 < box/2). dt_max = t_end lets the cold gas
# take steps up to 2^8 times the blast's, so the run needs the limiter (as Phantom's Sedov
# test does with dtmax = tmax). C = 0.05 gives the step of Phantom's test (C_cour = 0.1 with
# h = H/2 and v_sig ~ c + 2|w|, against dt = 2 C H / (2c + 3|w|) here).
SEDOV = ["ics.params.n=12", "timestepping.t_end=0.05", "output.times=[0.05]",
         "timestepping.dt_max=0.05", "hydro.courant=0.05"]


@pytest.fixture(scope="module")
def sedov_res(tmp_path_factory):
    out = {}
    for name, extra in (("limiter", []), ("no_limiter", ["hydro.limiter=false"])):
        d = tmp_path_factory.mktemp(f"sedov_{name}")
        summary, snaps = common.run_problem(PROBLEMS / "sedov.toml", SEDOV + extra, d)
        res = sedov.analyse(common.load_gas(snaps[-1]), summary.diagnostics)
        res["summary"] = summary
        out[name] = res
    return out


def test_sedov_energy_with_limiter(sedov_res):
    e = sedov_res["limiter"]["energy"]["max_abs"]
    # The leapfrog's energy error grows as C^2 here: measured 7.4e-5, 2.6e-4, 1.3e-3 at
    # C = 0.025, 0.05, 0.1 (n = 12, this set-up). 5e-4 sits between the C = 0.05 and C = 0.1
    # values: a step twice too long or a kick missed at a wake-up exceeds it. (Phantom's 2e-4
    # is met here at C = 0.025 only; see docs/hydro_validation.md.)
    assert e < 5e-4, e


def test_sedov_fails_without_limiter(sedov_res):
    on = sedov_res["limiter"]["energy"]["max_abs"]
    off = sedov_res["no_limiter"]["energy"]["max_abs"]
    # Without the Saitoh & Makino limiter the cold gas on steps of up to dt_max is hit by the
    # shock mid-step: measured |dE/E| = 0.18 against 2.6e-4 with it. A factor 100 between
    # them shows the limiter is what conserves the energy.
    assert off > 100.0 * on, (on, off)


def test_sedov_shock_radius(sedov_res):
    r = sedov_res["limiter"]
    R = r["R_exact"]
    # R_fit: the similarity profile, kernel-averaged, fitted to the binned density (shock
    # position and smoothing free). Measured +0.8 % here (R = 3.2 h, H' = 1.1 h), +0.6 % to
    # +1.1 % at n = 16-24; 3 % = 0.1 h here, a tenth of the smoothing length over which SPH spreads
    # the front.
    assert abs(r["R_fit"] - R) / R < 0.03, r["R_fit"]
    # The exact shock lies inside the SPH front: behind its outer half-height point, ahead of
    # (or at) the peak of the smoothed spike, whose spread is below 2 h.
    assert r["R_peak"] < R * 1.005 and R < r["R_half"], (r["R_peak"], R, r["R_half"])
    assert r["R_half"] - r["R_peak"] < 2.0 * r["h_local"]
    # the fitted smoothing is about the kernel's (the SPH density is a kernel average)
    assert 0.5 < r["H_fit_over_h"] < 2.0


def test_sedov_momentum(sedov_res):
    s = sedov_res["limiter"]["summary"]
    # sedov_blast is centrosymmetric and the pair forces are antisymmetric, so the total
    # momentum stays at round-off even with block steps (measured |p| / sum m|v| = 3e-16).
    # 1e-12 (~5000 epsilon) allows for the summation order of ~100 steps' parallel sums; a
    # force that is not antisymmetric, or a kick applied to one side of a pair only in a
    # symmetric set-up, gives far more. (Without the symmetry, block steps themselves exchange
    # momentum across time levels at the leapfrog's truncation order.)
    assert momentum_ratio(s) < 1e-12


# --------------------------------------------------------------------------------- slow

@pytest.mark.slow
def test_sod_l1_falls_with_resolution(tmp_path):
    # issue 5: the density L1 falls with resolution; measured order ~0.8 (n = 8 -> 12).
    # Order > 0.5 is asked: SPH shocks converge at first order at best, contacts slower.
    l1 = {}
    for n in (8, 12):
        _, snaps = common.run_problem(
            PROBLEMS / "sod.toml", [f"ics.params.n={n}", "output.times=[0.2]"], tmp_path / str(n))
        l1[n] = sod.analyse(common.load_gas(snaps[-1]))["l1"]["rho"]["binned"]
    order = -math.log(l1[12] / l1[8]) / math.log(12 / 8)
    assert order > 0.5, (l1, order)
