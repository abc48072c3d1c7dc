"""treesph.cosmology: H(a) against astropy, drift/kick tables against quad and closed forms,
growth against an independent ODE integration, cosmic time, velocity conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from treesph.cosmology import (Cosmology, FactorTable, a_of_z, canonical_from_gadget,
                               gadget_from_canonical, gadget_from_peculiar, peculiar_from_gadget,
                               table_integral, z_of_a)
from treesph.units import UnitSystem

GADGET = UnitSystem("1 kpc", "1e10 Msun", "1 km/s")
EDS = Cosmology(1.0, 0.0, 0.7)
LCDM = Cosmology(0.3, 0.7, 0.7, 0.045)
OPEN = Cosmology(0.3, 0.0, 0.7)
CLOSED = Cosmology(0.4, 0.75, 0.7)  # Omega_k = -0.15
MODELS = [LCDM, OPEN, CLOSED]


# ----------------------------------------------------------------------------------------------
# background


def test_from_units_gadget_h_scaled():
    # GADGET: H0 = 100 km/s/Mpc x (kpc/h)/(km/s) = 0.1 whatever h; literal units: 0.1 h
    c = Cosmology.from_units(GADGET, 0.3, 0.7, 0.7)
    assert c.hubble0 == pytest.approx(0.1, rel=1e-14)  # float round-off of the unit conversion
    lit = Cosmology.from_units(GADGET, 0.3, 0.7, 0.7, h_scaled=False)
    assert lit.hubble0 == pytest.approx(0.07, rel=1e-14)
    mpc = Cosmology.from_units(UnitSystem("1 Mpc", "1e10 Msun", "1 km/s"), 0.3, 0.7, 0.7)
    assert mpc.hubble0 == pytest.approx(100.0, rel=1e-14)


def test_hubble_matches_astropy():
    a = np.geomspace(1e-3, 3.0, 200)
    for c in MODELS + [EDS]:
        ac = c.to_astropy()
        assert ac.Tcmb0.value == 0.0
        # same closed form, so only round-off separates them (1e-12 is ~5000 ulp)
        np.testing.assert_allclose(c.hubble(a) / c.hubble0, ac.efunc(1.0 / a - 1.0),
                                   rtol=1e-12, atol=0)
    assert type(LCDM.to_astropy()).__name__ == "FlatLambdaCDM"
    assert type(OPEN.to_astropy()).__name__ == "LambdaCDM"
    assert OPEN.to_astropy().Ok0 == pytest.approx(0.7, rel=1e-14)


def test_bad_cosmologies_are_refused():
    for kwargs, field in [(dict(omega0=0.0, omega_lambda=0.7, hubble_param=0.7), "omega0"),
                          (dict(omega0=0.3, omega_lambda=math.nan, hubble_param=0.7),
                           "omega_lambda"),
                          (dict(omega0=0.3, omega_lambda=0.7, hubble_param=True), "hubble_param"),
                          (dict(omega0=0.3, omega_lambda=0.7, hubble_param=0.7,
                                omega_baryon=0.4), "omega_baryon"),
                          (dict(omega0=0.3, omega_lambda=0.7, hubble_param=0.7, hubble0=-1.0),
                           "hubble0")]:
        with pytest.raises(ValueError, match=field):
            Cosmology(**kwargs)
    # a loitering / bouncing universe: a^3 E^2 = 0.05 - 2.95 a + 3.9 a^3 < 0 near a = 0.5
    with pytest.raises(ValueError, match="H\\(a\\)\\^2 <= 0"):
        Cosmology(0.05, 3.9, 0.7)
    with pytest.raises(ValueError, match="UnitSystem with physical"):
        Cosmology.from_units(UnitSystem(), 0.3, 0.7, 0.7)
    with pytest.raises(ValueError, match="scale factor"):
        LCDM.hubble(-0.5)
    # a closed universe without Lambda turns around at a_max = Omega_0 / |Omega_k| = 5
    closed = Cosmology(1.25, 0.0, 0.7)
    with pytest.raises(ValueError, match="turned around"):
        closed.hubble(6.0)


def test_redshift_helpers():
    assert a_of_z(0.0) == 1.0 and a_of_z(99.0) == pytest.approx(0.01, rel=1e-15)
    np.testing.assert_allclose(z_of_a(a_of_z(np.array([0.0, 1.0, 49.0]))), [0.0, 1.0, 49.0],
                               rtol=0, atol=1e-12)  # two divisions of round-off
    with pytest.raises(ValueError, match="z > -1"):
        a_of_z(-1.0)


def test_velocity_conventions():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(10, 3))
    a = 0.04
    p = canonical_from_gadget(u, a)
    np.testing.assert_allclose(p, a ** 1.5 * u, rtol=1e-15)
    np.testing.assert_allclose(gadget_from_canonical(p, a), u, rtol=1e-14)
    v = peculiar_from_gadget(u, a)
    np.testing.assert_allclose(v, math.sqrt(a) * u, rtol=1e-15)
    np.testing.assert_allclose(gadget_from_peculiar(v, a), u, rtol=1e-14)
    # p = a v_pec: the canonical momentum is a times the peculiar velocity
    np.testing.assert_allclose(p, a * v, rtol=1e-14)


# ----------------------------------------------------------------------------------------------
# drift / kick tables


def test_factor_tables_eds_closed_forms():
    H0 = EDS.hubble0
    tab = FactorTable(EDS, 0.01, 1.0)
    a0 = np.geomspace(0.01, 0.99, 300)
    a1 = a0 * np.geomspace(1.001, 1.01, 300)  # steps of 0.1 % to 1 % in a
    drift = 2.0 / H0 * (a0 ** -0.5 - a1 ** -0.5)  # int da / (a^3 H0 a^-3/2)
    kick = 2.0 / H0 * (a1 ** 0.5 - a0 ** 0.5)  # int da / (a^2 H0 a^-3/2)
    # quintic Hermite in ln a, 1000 cells: measured <= 9e-13 (round-off of the reference at
    # 0.1 % steps); the issue asks 1e-10
    np.testing.assert_allclose(tab.drift(a0, a1), drift, rtol=1e-10, atol=0)
    np.testing.assert_allclose(tab.gravkick(a0, a1), kick, rtol=1e-10, atol=0)
    np.testing.assert_allclose(tab.hydrokick(a0, a1), drift, rtol=1e-10)  # gamma = 5/3
    # short steps (da/a = 1e-4, inside one cell) keep their relative accuracy: the floor is
    # the round-off of ln a (~5e-16 absolute) over the step, ~1e-11; the reference is written
    # without cancellation
    a1s = a0 * (1.0 + 1e-4)
    eps = (a1s - a0) / a0
    short = 2.0 / H0 * a0 ** -0.5 * -np.expm1(-0.5 * np.log1p(eps))
    np.testing.assert_allclose(tab.drift(a0, a1s), short, rtol=1e-9)
    # whole range and reversed order
    assert tab.drift(0.01, 1.0) == pytest.approx(2.0 / H0 * 9.0, rel=1e-12)
    assert tab.drift(0.5, 0.2) == pytest.approx(-tab.drift(0.2, 0.5), rel=1e-14)
    assert tab.drift(0.3, 0.3) == 0.0
    # gamma = 1.4: integrand a^(7/2 - 3 gamma) / H0 = a^-0.7 / H0
    t14 = FactorTable(EDS, 0.01, 1.0, gamma=1.4)
    np.testing.assert_allclose(t14.hydrokick(a0, a1), (a1 ** 0.3 - a0 ** 0.3) / (0.3 * H0),
                               rtol=1e-10)


@pytest.mark.parametrize("cosmo", MODELS, ids=["lcdm", "open", "closed"])
def test_factor_tables_against_quad(cosmo):
    gamma = 1.4
    tab = FactorTable(cosmo, 1.0 / 128.0, 1.0, gamma=gamma)
    H = cosmo.hubble
    integrands = {"drift": lambda a: 1.0 / (a ** 3 * H(a)),
                  "gravkick": lambda a: 1.0 / (a ** 2 * H(a)),
                  "hydrokick": lambda a: 1.0 / (a ** (3 * (gamma - 1)) * a * H(a))}
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(40):
        a0, a1 = np.sort(np.exp(rng.uniform(math.log(1 / 128), 0.0, 2)))
        for name, f in integrands.items():
            ref = integrate.quad(f, a0, a1, epsabs=0, epsrel=1e-13)[0]
            worst = max(worst, abs(getattr(tab, name)(a0, a1) / ref - 1.0))
    assert worst < 1e-8  # measured <= 8e-14 (round-off); the issue asks 1e-8


def test_table_kernel_and_range_checks():
    tab = FactorTable(LCDM, 0.02, 1.0)
    cum, lb, dl = tab.kernel_args("gravkick")
    a0, a1 = 0.05, 0.06
    assert table_integral(cum, lb, dl, math.log(a0), math.log(a1)) == tab.gravkick(a0, a1)
    with pytest.raises(ValueError, match="outside"):
        table_integral(cum, lb, dl, math.log(0.01), math.log(0.5))
    with pytest.raises(ValueError, match="outside the table range"):
        tab.drift(0.01, 0.5)
    with pytest.raises(ValueError, match="kind"):
        tab.kernel_args("hydro")
    with pytest.raises(ValueError, match="a_end > a_begin"):
        FactorTable(LCDM, 0.5, 0.1)
    with pytest.raises(ValueError, match="gamma"):
        FactorTable(LCDM, 0.1, 0.5, gamma=1.0)
    # arrays broadcast against a scalar
    out = tab.drift(0.05, np.array([0.1, 0.2, 0.4]))
    assert out.shape == (3,) and np.all(np.diff(out) > 0)


# ----------------------------------------------------------------------------------------------
# growth and time


def _ode_growth(cosmo, a_eval):
    """D(a)/D(1) from the linear growth ODE in ln a, independent of the Heath integral:
    D'' + (2 + dln H/dln a) D' - 3/2 Omega_m(a) D = 0, from the EdS growing mode at a = 1e-5
    (curvature/Lambda corrections there are O(1e-5) in the growing mode, which cancels in the
    normalisation, and the decaying mode they excite decays as a^-5/2)."""
    def rhs(x, y):
        a = math.exp(x)
        return [y[1], -(2.0 + cosmo.dlnh_dlna(a)) * y[1] + 1.5 * cosmo.omega_m(a) * y[0]]

    a_eval = np.atleast_1d(a_eval)
    xs = np.unique(np.log(np.concatenate([a_eval, [1.0]])))
    a0 = 1e-5
    sol = integrate.solve_ivp(rhs, (math.log(a0), xs[-1]), [a0, a0], method="DOP853",
                              t_eval=xs, rtol=1e-12, atol=1e-30)
    idx = np.searchsorted(xs, np.log(a_eval))
    D, dD = sol.y[0], sol.y[1]
    d1 = D[np.searchsorted(xs, 0.0)]
    return D[idx] / d1, dD[idx] / D[idx]


def test_growth_eds_exact():
    a = np.array([1e-3, 0.02, 0.3, 1.0, 2.0])
    np.testing.assert_allclose(EDS.growth_factor(a), a, rtol=1e-12)  # quad round-off
    np.testing.assert_allclose(EDS.growth_rate(a), 1.0, rtol=1e-12)


@pytest.mark.parametrize("cosmo", MODELS, ids=["lcdm", "open", "closed"])
def test_growth_against_ode(cosmo):
    a = np.array([0.01, 0.05, 0.2, 0.5, 1.0, 1.5])
    D_ode, f_ode = _ode_growth(cosmo, a)
    # measured <= 1e-11 (ODE rtol 1e-12, quad 1e-13); the issue asks 1e-6
    np.testing.assert_allclose(cosmo.growth_factor(a), D_ode, rtol=1e-9)
    np.testing.assert_allclose(cosmo.growth_rate(a), f_ode, rtol=1e-9)


def test_growth_lcdm_sanity():
    # Carroll, Press & Turner (1992) fit, good to ~1 % for flat LCDM; Linder's (2005)
    # f = Om(a)^0.55, a fit good to ~1 % (measured 0.57 % at a = 1, Omega_0 = 0.3)
    def g(a):
        om, ol = LCDM.omega_m(a), 1.0 - LCDM.omega_m(a)
        return 2.5 * om / (om ** (4 / 7) - ol + (1 + om / 2) * (1 + ol / 70))

    a = np.array([0.1, 0.5, 1.0])
    cpt = np.array([ai * g(ai) for ai in a]) / g(1.0)
    np.testing.assert_allclose(LCDM.growth_factor(a), cpt, rtol=0.01)
    np.testing.assert_allclose(LCDM.growth_rate(a), LCDM.omega_m(a) ** 0.55, rtol=0.01)


def test_cosmic_time():
    a = np.array([0.01, 0.5, 1.0])
    H0 = LCDM.hubble0
    np.testing.assert_allclose(EDS.time(a), 2.0 / (3.0 * H0) * a ** 1.5, rtol=1e-11)
    ol, om = LCDM.omega_lambda, LCDM.omega0
    flat = 2.0 / (3.0 * H0 * math.sqrt(ol)) * np.arcsinh(math.sqrt(ol / om) * a ** 1.5)
    np.testing.assert_allclose(LCDM.time(a), flat, rtol=1e-11)
    # astropy's age (Tcmb0 = 0) in Gyr, with the code time unit (kpc/h)/(km/s) / h
    t_gyr = LCDM.time(1.0) * GADGET.unit_time.to("Gyr") / LCDM.hubble_param
    assert t_gyr == pytest.approx(LCDM.to_astropy().age(0).to_value("Gyr"), rel=1e-9)
