"""Radial and cylindrical profiles (treesph.profiles) against analytic distributions: a uniform
sphere, a Plummer sphere, a Keplerian R^-1 disc, a Hubble flow; weighted statistics against a
brute-force reference and numpy; bad input; the snapshot wrapper's units."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from treesph.profiles import cylindrical_profile, profile_snapshot, radial_profile

# Counts in a bin are Poisson/binomial: a deviation of 5 standard deviations happens with
# probability 6e-7 per bin, so with the few dozen bins here a correct profile fails by chance
# less than once in 1e4 runs (and the seeds are fixed), while a wrong volume or a wrong radius
# is off by far more than 5 sigma at these N.
NSIG = 5.0
ROUND_OFF = 1e-12  # sums of <= 2e4 float64 terms of one sign


def _isotropic(rng, r):
    mu = rng.uniform(-1.0, 1.0, r.size)
    phi = rng.uniform(0.0, 2 * np.pi, r.size)
    s = np.sqrt(1 - mu * mu)
    return r[:, None] * np.stack([s * np.cos(phi), s * np.sin(phi), mu], axis=1)


def test_uniform_sphere_density_and_enclosed_mass():
    """rho = 3 M / (4 pi R^3) in every shell, M(<r) = M (r/R)^3, within Poisson bounds."""
    rng = np.random.default_rng(1)
    N, R, M = 20000, 1.0, 1.0
    pos = _isotropic(rng, R * rng.uniform(0, 1, N) ** (1 / 3))
    mass = np.full(N, M / N)
    p = radial_profile(pos, mass, centre=[0, 0, 0], bins=10, r_min=0.1, r_max=R, log=False)
    rho0 = 3 * M / (4 * np.pi * R ** 3)
    expected = N * (p.edges[1:] ** 3 - p.edges[:-1] ** 3) / R ** 3  # particles per shell
    np.testing.assert_allclose(p.density / rho0, p.count / expected, rtol=ROUND_OFF)
    # each shell within 5 sigma (sigma_n = sqrt(E n)); and the shells together: Pearson's
    # chi^2 over 10 bins below 35.6, its 99.99th percentile
    assert np.all(np.abs(p.count - expected) < NSIG * np.sqrt(expected))
    assert np.sum((p.count - expected) ** 2 / expected) < 35.6
    assert np.all(np.abs(p.density / rho0 - 1) < NSIG / np.sqrt(expected))
    F = (p.edges[1:] / R) ** 3  # binomial: sigma(M(<r)) = M sqrt(F (1 - F) / N)
    sig = M * np.sqrt(F * (1 - F) / N) + 1e-12
    assert np.all(np.abs(p.enclosed_mass - M * F) <= NSIG * sig)
    assert p.enclosed_mass[-1] == pytest.approx(M, rel=ROUND_OFF)  # r = r_max is included
    assert p.count.sum() + np.sum(np.linalg.norm(pos - p.centre, axis=1) < 0.1) == N
    np.testing.assert_allclose(p.centres, 0.5 * (p.edges[1:] + p.edges[:-1]))
    # the default centre is the centre of mass: each coordinate scatters by
    # sqrt(<x^2>) / sqrt(N) = R sqrt(1/5) / sqrt(N) about 0
    q = radial_profile(pos, mass, bins=10, r_min=0.1, r_max=R, log=False)
    np.testing.assert_allclose(q.centre, mass @ pos / M, rtol=ROUND_OFF)
    assert np.all(np.abs(q.centre) < NSIG * R * math.sqrt(0.2 / N))


def test_plummer_enclosed_mass_and_density():
    """M(<r) = M r^3 / (r^2 + a^2)^(3/2) (Plummer 1911) and the shell density against the
    exact shell mass over the shell volume."""
    rng = np.random.default_rng(2)
    N, a, M = 20000, 0.7, 2.0
    X = rng.uniform(0, 1, N)
    r = a / np.sqrt(X ** (-2.0 / 3.0) - 1.0)  # inverse of M(<r)/M
    pos = _isotropic(rng, r) + np.array([3.0, -1.0, 2.0])
    mass = np.full(N, M / N)
    p = radial_profile(pos, mass, centre=[3.0, -1.0, 2.0], bins=20, r_min=0.05, r_max=20.0)
    assert p.edges[0] == pytest.approx(0.05) and p.edges[-1] == pytest.approx(20.0)
    np.testing.assert_allclose(p.centres, np.sqrt(p.edges[1:] * p.edges[:-1]))

    def F(x):
        return x ** 3 / (x * x + a * a) ** 1.5

    f = F(p.edges[1:])
    sig = M * np.sqrt(f * (1 - f) / N)
    assert np.all(np.abs(p.enclosed_mass - M * f) <= NSIG * sig + 1e-12)
    n_exp = N * (F(p.edges[1:]) - F(p.edges[:-1]))
    ok = n_exp > 5  # the outermost shells hold a handful: Poisson with small means
    assert np.all(np.abs(p.count[ok] - n_exp[ok]) < NSIG * np.sqrt(n_exp[ok]) + 1)
    shell = 4 * np.pi / 3 * (p.edges[1:] ** 3 - p.edges[:-1] ** 3)
    exact = M * (F(p.edges[1:]) - F(p.edges[:-1])) / shell
    assert np.all(np.abs(p.density[ok] / exact[ok] - 1) < NSIG / np.sqrt(n_exp[ok]) + 1 /
                  n_exp[ok])


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_keplerian_disc_sigma_vphi_and_scale_height():
    """A tilted, offset, moving disc with Sigma ~ R^-1 on [0.5, 5] (R uniform), z ~ N(0, 0.05 R)
    and v_phi = sqrt(G M / R): Sigma, v_phi, v_R and z_rms of each annulus against their
    exact bin averages."""
    rng = np.random.default_rng(3)
    N, Ri, Ro, GM, M = 20000, 0.5, 5.0, 1.0, 0.01
    R = rng.uniform(Ri, Ro, N)
    phi = rng.uniform(0, 2 * np.pi, N)
    z = rng.normal(0.0, 0.05 * R)
    vphi = np.sqrt(GM / R)
    x = np.stack([R * np.cos(phi), R * np.sin(phi), z], axis=1)
    v = np.stack([-vphi * np.sin(phi), vphi * np.cos(phi), np.zeros(N)], axis=1)
    rot = _rotation([1.0, 2.0, 0.5], 0.7)
    c0, v0 = np.array([10.0, -3.0, 1.0]), np.array([0.3, 0.1, -0.2])
    pos, vel = x @ rot.T + c0, v @ rot.T + v0
    n = rot @ np.array([0.0, 0.0, 1.0])
    mass = np.full(N, M / N)
    p = cylindrical_profile(pos, mass, centre=c0, axis=n, vel=vel, vcentre=v0, bins=9,
                            r_min=Ri, r_max=Ro, log=False)
    a, b = p.edges[:-1], p.edges[1:]
    n_exp = N * (b - a) / (Ro - Ri)
    assert np.all(np.abs(p.count - n_exp) < NSIG * np.sqrt(n_exp))
    sigma_exact = M * (b - a) / (Ro - Ri) / (np.pi * (b * b - a * a))
    assert np.all(np.abs(p.density / sigma_exact - 1) < NSIG / np.sqrt(n_exp))
    # v_phi: the bin mean of sqrt(GM/R) over R uniform in [a, b], 2 (sqrt b - sqrt a)/(b - a);
    # its sampling error is std(R^-1/2) / sqrt(n), with E[R^-1] = ln(b/a) / (b - a)
    mean = math.sqrt(GM) * 2 * (np.sqrt(b) - np.sqrt(a)) / (b - a)
    var = GM * np.log(b / a) / (b - a) - mean ** 2
    assert np.all(np.abs(p.v_phi - mean) < NSIG * np.sqrt(var / p.count))
    assert np.all(np.abs(p.v_R) < 1e-12)  # velocities exactly tangential, up to round-off
    # z_rms: E[z^2 | bin] = 0.05^2 E[R^2], var(z^2) = 3 * 0.05^4 E[R^4] - (0.05^2 E[R^2])^2
    ER2 = (b ** 3 - a ** 3) / (3 * (b - a))
    ER4 = (b ** 5 - a ** 5) / (5 * (b - a))
    z2, var_z2 = 0.05 ** 2 * ER2, 3 * 0.05 ** 4 * ER4 - (0.05 ** 2 * ER2) ** 2
    tol = NSIG * np.sqrt(var_z2 / p.count) / (2 * np.sqrt(z2))  # delta method for sqrt
    assert np.all(np.abs(p.scale_height - np.sqrt(z2)) < tol)
    # the angular-momentum axis is the disc's normal (the z-offsets tilt it by ~1e-4)
    q = cylindrical_profile(pos, mass, centre=c0, axis="L", vel=vel, vcentre=v0, bins=9,
                            r_min=Ri, r_max=Ro, log=False)
    assert float(np.arccos(np.clip(q.axis @ n, -1, 1))) < 2e-3
    # a thin slab: z_max keeps |z| <= z_max only (counts fall; Sigma of what is kept)
    s = cylindrical_profile(pos, mass, centre=c0, axis=n, bins=9, r_min=Ri, r_max=Ro,
                            log=False, z_max=0.05)
    assert np.all(s.count <= p.count) and s.count.sum() < p.count.sum()


def test_hubble_flow_radial_velocity():
    """v = H x + v0: relative to the centre-of-mass velocity (the default vcentre) each particle
    has v_r = H r exactly, so each shell's mass-weighted v_r is H times its mass-weighted r."""
    rng = np.random.default_rng(4)
    N, H = 5000, 0.7
    pos = rng.normal(size=(N, 3))
    mass = rng.uniform(0.5, 1.5, N)
    vel = H * pos + np.array([1.0, 2.0, 3.0])
    p = radial_profile(pos, mass, vel=vel, bins=8, r_min=0.2, r_max=3.0)
    r = np.linalg.norm(pos - p.centre, axis=1)
    ref = []
    for lo, hi in zip(p.edges[:-1], p.edges[1:]):
        s = (r >= lo) & (r < hi)
        ref.append(H * np.sum(mass[s] * r[s]) / np.sum(mass[s]))
    np.testing.assert_allclose(p.v_r, ref, rtol=1e-10)  # round-off of the frame shifts


def _inverse_cdf(v, w, q):
    o = np.argsort(v, kind="stable")
    c = np.cumsum(w[o])
    return v[o][np.searchsorted(c, q * c[-1] * (1 - 1e-13), side="left")]


def test_weighted_statistics_against_brute_force():
    rng = np.random.default_rng(5)
    N = 3000
    pos = rng.uniform(-1, 1, (N, 3))
    mass = rng.uniform(0.1, 2.0, N)
    vals = rng.lognormal(size=N)
    h = rng.uniform(0.05, 0.1, N)
    kw = dict(centre=[0, 0, 0], bins=6, r_min=0.1, r_max=1.5, log=False)
    r = np.linalg.norm(pos, axis=1)
    for weights, w in (("mass", mass), (None, np.ones(N)), ("volume", h ** 3)):
        p = radial_profile(pos, mass, vals, weights=weights, h=h, **kw)
        for i, (lo, hi) in enumerate(zip(p.edges[:-1], p.edges[1:])):
            s = (r >= lo) & ((r < hi) if i < p.n_bins - 1 else (r <= hi))
            assert p.count[i] == s.sum()
            assert p.mean[i] == pytest.approx(np.sum(w[s] * vals[s]) / np.sum(w[s]),
                                              rel=1e-12)
            for q, got in ((0.16, p.p16[i]), (0.5, p.median[i]), (0.84, p.p84[i])):
                assert got == _inverse_cdf(vals[s], w[s], q)
            if weights is None:  # numpy's definition of the same estimator
                assert p.median[i] == np.percentile(vals[s], 50, method="inverted_cdf")
    rho = mass / h ** 3
    pv = radial_profile(pos, mass, vals, weights="volume", rho=rho, **kw)
    ph = radial_profile(pos, mass, vals, weights="volume", h=h, **kw)
    np.testing.assert_allclose(pv.mean, ph.mean, rtol=1e-12)  # m / rho = h^3 here
    # an empty bin: NaN statistics, zero count and density
    e = radial_profile(pos, mass, vals, bins=[0.0, 0.001, 2.0], log=False, centre=[5, 5, 5])
    assert e.count[0] == 0 and math.isnan(e.mean[0]) and math.isnan(e.median[0])
    assert e.density[0] == 0.0


@pytest.mark.parametrize("call, match", [
    (lambda p, m: radial_profile(p[:, :2], m), "pos: expected shape"),
    (lambda p, m: radial_profile(p, m[:-1]), "mass: expected 100 entries"),
    (lambda p, m: radial_profile(p, -m), "mass: must be > 0"),
    (lambda p, m: radial_profile(np.where(p > 0.9, np.nan, p), m), "pos: entry"),
    (lambda p, m: radial_profile(p, m, bins=0), "bins: need at least 1"),
    (lambda p, m: radial_profile(p, m, bins=[1.0, 0.5]), "strictly increasing"),
    (lambda p, m: radial_profile(p, m, bins=[0.1, 0.5], r_min=0.1), "either bin edges"),
    (lambda p, m: radial_profile(p, m, r_min=0.0), "log bins need r_min > 0"),
    (lambda p, m: radial_profile(p, m, r_min=0.5, r_max=0.2), "r_max: must be > r_min"),
    (lambda p, m: radial_profile(p, m, np.ones(100), weights="numbers"), "weights: expected"),
    (lambda p, m: radial_profile(p, m, np.ones(100), weights="volume"), "needs rho"),
    (lambda p, m: radial_profile(p, m, np.ones(99)), "values: expected 100"),
    (lambda p, m: radial_profile(p, m, centre=[0, 0]), "centre: expected 3"),
    (lambda p, m: cylindrical_profile(p, m, axis=[0, 0, 0]), "zero vector"),
    (lambda p, m: cylindrical_profile(p, m, axis="w"), "axis: expected"),
    (lambda p, m: cylindrical_profile(p, m, axis="L"), "needs vel"),
    (lambda p, m: cylindrical_profile(p, m, z_max=-1.0), "z_max: must be > 0"),
    (lambda p, m: radial_profile(np.zeros((0, 3)), np.zeros(0)), "no particles"),
])
def test_bad_input_is_a_clear_value_error(call, match):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=match):
        call(rng.uniform(-1, 1, (100, 3)), np.ones(100))


def test_profile_snapshot_units_png_and_json(tmp_path):
    """A Plummer sphere in kpc / 1e10 Msun: the plotted density is in Msun / kpc^3 and equals
    the code-unit profile times 1e10; the PNG and the JSON are written."""
    import astropy.units as u

    from treesph import Particles
    from treesph.io import write_snapshot
    from treesph.units import UnitSystem

    rng = np.random.default_rng(6)
    N = 2000
    r = 1.0 / np.sqrt(rng.uniform(0.001, 0.999, N) ** (-2 / 3) - 1)
    pos = _isotropic(rng, r)
    p = Particles(pos=pos, vel=rng.normal(size=(N, 3)), mass=np.full(N, 1.0 / N))
    snap = tmp_path / "snapshot_000.hdf5"
    write_snapshot(snap, p, time=0.5,
                   units=UnitSystem(length="1 kpc", mass="1e10 Msun", velocity="1 km/s"))
    png, js = tmp_path / "rho.png", tmp_path / "rho.json"
    prof, info = profile_snapshot(snap, bins=12, r_min="0.1 kpc", r_max=10.0, out=png,
                                  json_out=js)
    assert info["y"].unit.is_equivalent(u.Msun / u.kpc ** 3)
    np.testing.assert_allclose(info["y"].to_value(u.Msun / u.kpc ** 3), prof.density * 1e10,
                               rtol=1e-9)  # UnitSystem's Msun vs astropy's: the same constant
    assert prof.edges[0] == pytest.approx(0.1)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(js.read_text())
    assert d["kind"] == "radial" and len(d["y"]) == 12
    assert u.Unit(d["y_unit"]) == u.Msun / u.kpc ** 3
    _, info = profile_snapshot(snap, field="Velocities_x", bins=6, r_min=0.1, r_max=10.0)
    assert info["y"].unit == u.km / u.s and info["spread"] is not None
    _, info = profile_snapshot(snap, field="v_phi", kind="cylindrical", bins=6, r_min=0.1,
                               r_max=10.0)
    assert info["y"].unit == u.km / u.s
    with pytest.raises(ValueError, match="cylindrical quantity"):
        profile_snapshot(snap, field="v_phi", kind="radial")
    with pytest.raises(ValueError, match="field: 'nope'"):
        profile_snapshot(snap, field="nope")
    with pytest.raises(FileNotFoundError):
        profile_snapshot(snap, out=tmp_path / "no" / "where.png")
