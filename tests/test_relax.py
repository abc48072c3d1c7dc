"""Relaxation of particle sets to target density profiles (treesph.ics.relax)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from treesph.hydro import density
from treesph.ics import ics_types, make_ics
from treesph.ics.relax import (
    RadialMassConstraint,
    evrard_target,
    relax_to_profile,
    relaxed_evrard,
    smoothed_density,
    smoothed_radial_profile,
)


def _evrard_rho(r):
    return 1.0 / (2.0 * math.pi * r)


def test_uniform_box_relaxes_below_one_percent():
    """2000 random particles in a periodic unit box: the SPH density of the random start
    scatters by 52 % rms about the mean (33 % std/mean; its mean is biased high by the
    close pairs), and 100 steps bring rms(rho/rho_0 - 1) to 0.53 % (measured). Bound 1 %: a
    factor 2 above the measured, far below random; a relaxation that stalls, a wrong sign or
    a broken periodic wrap fails it."""
    n = 2000
    pos = np.random.default_rng(3).random((n, 3))
    m = np.full(n, 1.0 / n)  # mean density 1
    p, h, info = relax_to_profile(pos, m, np.ones(n), box=1.0, n_iter=100, tol=0.0)
    assert info["rms_initial"] > 0.3
    assert info["rms_final"] < 0.01
    assert np.all((p >= 0) & (p < 1))
    # the returned h are the SPH supports at the returned positions: an independent density
    # evaluation there gives the same scatter (to the h iteration's tolerance: |dh|/h < 1e-6
    # moves rho by a few 1e-6, i.e. the scatter by a few 1e-6 / 5e-3 relative)
    rho = density(p, m, h, n_ngb=58, box=1.0).rho
    assert np.sqrt(np.mean((rho - 1.0) ** 2)) == pytest.approx(info["rms_final"], rel=1e-3)
    # the centre of mass does not move (the mean shift is removed every step): round-off
    assert info["com_shift"] < 1e-12
    # the descended energy 1/2 sum m (ln phi)^2 fell by orders of magnitude
    assert info["energy"][info["best_iteration"]] < 1e-3 * info["energy"][0]


def test_fixed_particles_stay_put():
    n = 600
    pos = np.random.default_rng(5).random((n, 3))
    fixed = np.arange(0, n, 3)
    p, _, info = relax_to_profile(pos, 1.0 / n, np.ones(n), box=1.0, n_iter=10, tol=0.0,
                                  fixed=fixed)
    assert np.array_equal(p[fixed], pos[fixed])
    assert not np.allclose(np.delete(p, fixed, axis=0), np.delete(pos, fixed, axis=0))
    assert info["rms_final"] < info["rms_initial"]


def test_smoothed_evrard_profile():
    """The kernel-smoothed 1/r profile: 1/r is harmonic, so its average over any sphere that
    excludes the origin is its centre value: rho_s = rho exactly for h(r) < r < R - h(r)
    (quadrature error only: 1e-6). At the centre it stays finite, and the general quadrature
    (smoothed_density, 24 x 32 x 32 points) reproduces the exact 1D formula to 0.3 %
    everywhere, the edge included (measured 0.31 %)."""
    n, ngb = 1472, 50
    T = smoothed_radial_profile(_evrard_rho, 1.0, 1.0 / n, ngb)
    r = T.r
    h = T.h
    inner = (r > h) & (r < 1.0 - h)
    assert inner.sum() > 10
    assert np.allclose(T.rho[inner], _evrard_rho(r[inner]), rtol=1e-6)
    # at the centre: rho_s(0) = 4 pi int rho W r'^2 dr' = 2 int_0^h W(r', h) r' dr' for
    # rho = 1/(2 pi r); for the M4 kernel that integral is (8/pi)(7/80)/h, so
    # rho_s(0) = 1.4 / (pi h(0)) (finite, where rho diverges)
    assert T.rho[0] == pytest.approx(1.4 / (math.pi * h[0]), rel=1e-5)
    assert T.rho[np.argmin(np.abs(r - 1.0))] == pytest.approx(0.5 * _evrard_rho(1.0), rel=0.02)
    # (4 pi / 3) h^3 rho_s = n_ngb m at every table point
    assert np.allclose(4 * math.pi / 3 * h ** 3 * T.rho, ngb / n, rtol=1e-9)

    def rho_true(x):
        rr = np.sqrt(np.einsum("ij,ij->i", x, x))
        return np.where(rr < 1.0, 1.0 / (2.0 * math.pi * np.maximum(rr, 1e-300)), 0.0)

    rq = np.array([0.0, 0.05, 0.2, 0.5, 0.9, 1.0, 1.1])
    pts = np.column_stack([rq, np.zeros_like(rq), np.zeros_like(rq)])
    rho_q, h_q = smoothed_density(rho_true, pts, 1.0 / n, ngb, n_radial=24, n_polar=32,
                                  n_azimuth=32)
    assert np.allclose(rho_q, T(pts), rtol=5e-3)
    assert np.allclose(h_q, np.interp(rq, T.r, T.h), rtol=5e-3)


def test_evrard_sphere_relaxed_keeps_mass_and_scatter_falls():
    """Evrard's sphere, 1472 random particles (seed 1, 50 neighbours), 150 steps towards the
    kernel-smoothed profile with the enclosed-mass constraint. Measured (seeds 1, 2, 3):
    interior (r < R - h(R) = 0.53 R) scatter 64/59/69 % -> 0.81/0.70/0.69 %, all particles
    69/59/67 % -> 0.78/0.76/0.74 %; max |M(<r) - M (r/R)^2| 1.4e-2/2.0e-2/1.0e-2 (Poisson)
    -> 3.5e-4 (the half-particle steps of M(<r): 1/2944 = 3.4e-4); mass inside R: all of it.
    Bounds: 1.2 % on both scatters (1.5x the largest measured), M(<r) to 1e-3, M(<R) = M to
    one particle."""
    rep = {}
    ic = relaxed_evrard(1472, seed=1, n_ngb=50, n_iter=150, report=rep)
    assert rep["rms_region_initial"] > 0.3 and rep["rms_initial"] > 0.3
    assert rep["rms_region_final"] < 0.012
    assert rep["rms_final"] < 0.012
    assert rep["mass_error_initial"] > 5e-3  # Poisson noise of the random start
    assert rep["mass_error_final"] < 1e-3
    r = np.sqrt(np.einsum("ij,ij->i", ic.pos, ic.pos))
    assert np.count_nonzero(r > 1.0 + 1e-9) <= 1
    assert rep["mass_inside_R_final"] >= 1.0 - 1.0 / 1472
    # centre of mass at the origin (the profile's centre): round-off
    com = (ic.mass[:, None] * ic.pos).sum(axis=0) / ic.mass.sum()
    assert np.linalg.norm(com) < 1e-12
    # rho and h are the relaxed SPH values: an independent density evaluation agrees
    res = density(ic.pos, ic.mass, ic.h, n_ngb=50)
    assert np.allclose(res.rho, ic.rho, rtol=1e-5)  # h converged to 1e-6: rho to ~3e-6
    assert np.allclose(ic.u, 0.05) and np.all(ic.vel == 0)


def test_without_mass_constraint_the_edge_moves_out():
    """Why the constraint: the density alone does not pin the outer particle layer (h(R) =
    0.47 R at 1472 particles, 50 neighbours). Without it, 60 steps push mass beyond R while the
    scatter falls just as well (measured, seeds 1-3: M(<R)/M 0.986/0.993/0.992 ->
    0.945/0.943/0.941, interior scatter 0.75-0.83 %). Bound: a loss of more than 0.02 (half the
    smallest measured loss), and the scatter below 1.2 % as with the constraint."""
    rep = {}
    relaxed_evrard(1472, seed=1, n_ngb=50, n_iter=60, keep_mass_profile=False, report=rep)
    assert rep["rms_region_final"] < 0.012
    assert rep["mass_inside_R_final"] < rep["mass_inside_R_initial"] - 0.02


def test_radial_mass_constraint_is_exact():
    pos = np.random.default_rng(2).normal(size=(500, 3))
    c = RadialMassConstraint(lambda f: np.sqrt(f))
    q = c(pos)
    r = np.sort(np.sqrt(np.einsum("ij,ij->i", q, q)))
    assert np.allclose(r, np.sqrt((np.arange(500) + 0.5) / 500))
    # directions kept
    u0 = pos / np.linalg.norm(pos, axis=1)[:, None]
    u1 = q / np.linalg.norm(q, axis=1)[:, None]
    assert np.allclose(u0, u1)


def test_registered_ic_type():
    assert "evrard_relaxed" in ics_types()
    p = make_ics("evrard_relaxed", {"n": 200, "n_ngb": 40, "n_iter": 3}, seed=4)
    assert p.n == 200 and np.all(p.ptype == 0)
    assert np.all(np.sqrt(np.einsum("ij,ij->i", p.pos, p.pos)) <= 1.0 + 1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"pos": "nan"}, "not finite"),
    ({"pos": np.zeros((10, 2))}, "shape"),
    ({"target_density": np.ones(7)}, "shape"),
    ({"target_density": np.zeros(40)}, "finite and > 0"),
    ({"target_density": lambda x: -np.ones(len(x))}, "finite and > 0"),
    ({"target_density": lambda x: np.ones(3)}, "return shape"),
    ({"mass": -1.0}, "mass"),
    ({"mass": np.ones(5)}, "mass"),
    ({"method": "magic"}, "method"),
    ({"fixed": np.ones(40, bool)}, "fixed"),
    ({"box": 1.0, "pos": "outside"}, "outside the periodic box"),
    ({"courant": 2.0}, "courant"),
    ({"n_iter": -1}, "n_iter"),
    ({"n_ngb": 3.0}, "n_ngb"),
    ({"constrain": 3}, "constrain"),
])
def test_bad_input(kwargs, match):
    n = 40
    pos = np.random.default_rng(0).random((n, 3))
    args = {"pos": pos, "mass": 1.0 / n, "target_density": np.ones(n), "n_iter": 2}
    args.update(kwargs)
    if isinstance(args["pos"], str):
        if args["pos"] == "nan":
            pos[7, 1] = np.nan
        else:
            pos[3, 0] = 1.5
        args["pos"] = pos
    p, m, t = args.pop("pos"), args.pop("mass"), args.pop("target_density")
    with pytest.raises(ValueError, match=match):
        relax_to_profile(p, m, t, **args)


def test_bad_profile_input():
    with pytest.raises(ValueError, match="r_edge"):
        smoothed_radial_profile(_evrard_rho, -1.0, 0.01)
    with pytest.raises(ValueError, match="rho_of_r"):
        smoothed_radial_profile(lambda r: -r, 1.0, 0.01)
    with pytest.raises(ValueError, match="fewer than n_ngb"):
        smoothed_radial_profile(lambda r: 0 * r + 1e-3, 1.0, 1.0)
    with pytest.raises(ValueError, match="points"):
        smoothed_density(lambda x: np.ones(len(x)), np.zeros((3, 2)), 0.01)
    with pytest.raises(ValueError, match="n"):
        evrard_target(1)


def test_profile_tables_interpolate_and_differentiate():
    """RadialProfile and AxisymmetricProfile (the targets' tables): values and grad ln rho
    against the analytic function they tabulate. A Gaussian disc, rho = exp(-R^2/2 - z^2 /
    (2 H(R)^2)) / H(R) with H = 0.1 R^1.25, on 80 x 40 points in (R, zeta = z/H): the bicubic
    spline of ln rho reproduces ln rho to 1e-4 and its gradient to 1e-3 (relative to the
    gradient's scale 1/H) inside the table; a 1/r^2-like radial profile likewise."""
    def H(R):
        return 0.1 * np.asarray(R) ** 1.25

    def lnrho(R, z):
        return -0.5 * R ** 2 - 0.5 * (z / H(R)) ** 2 - np.log(H(R))

    from treesph.ics.relax import AxisymmetricProfile, RadialProfile

    Rg = np.linspace(0.4, 2.2, 80)
    zg = np.linspace(0.0, 5.0, 40)
    tab = np.exp(lnrho(Rg[:, None], zg[None, :] * H(Rg)[:, None]))
    T = AxisymmetricProfile(Rg, zg, tab, z_scale=H)
    rng = np.random.default_rng(1)
    R = rng.uniform(0.5, 2.0, 300)
    z = rng.uniform(-3, 3, 300) * H(R)
    phi = rng.uniform(0, 2 * np.pi, 300)
    x = np.column_stack([R * np.cos(phi), R * np.sin(phi), z])
    assert np.allclose(np.log(T(x)), lnrho(R, z), atol=1e-4)
    g = T.grad_log(x)
    eps = 1e-6
    num = np.empty_like(x)
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        xp, xm = x + d, x - d
        num[:, a] = (lnrho(np.hypot(xp[:, 0], xp[:, 1]), xp[:, 2])
                     - lnrho(np.hypot(xm[:, 0], xm[:, 1]), xm[:, 2])) / (2 * eps)
    assert np.allclose(g * H(R)[:, None], num * H(R)[:, None], atol=1e-3)
    # radial: rho = 1/(r^2 + 0.01)
    r = np.linspace(0.0, 1.0, 200)
    P = RadialProfile(r, 1.0 / (r ** 2 + 0.01))
    y = rng.normal(size=(200, 3)) * 0.3
    ry = np.linalg.norm(y, axis=1)
    y = y[ry < 0.95]
    ry = ry[ry < 0.95]
    assert np.allclose(P(y), 1.0 / (ry ** 2 + 0.01), rtol=1e-4)
    assert np.allclose(P.grad_log(y), -2.0 * y / (ry ** 2 + 0.01)[:, None], atol=2e-3)
