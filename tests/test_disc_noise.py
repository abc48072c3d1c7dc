"""analysis/disc_noise.py: the split of a disc's velocities and forces into the part that
varies smoothly across neighbours and the particle-scale jitter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _analysis import load_analysis

noise = load_analysis("disc_noise")


def _points(n, seed):
    return np.random.default_rng(seed).random((n, 3))


def test_independent_noise_is_particle_scale():
    # unit Gaussian noise on 20000 random points: raw rms 1 (sampling error 1/sqrt(2 n) = 0.5 %;
    # bound 3 %); the mean of k = 58 independent values has rms 1/sqrt(58) = 0.131 (neighbour
    # sets overlap, so the estimate scatters more than 0.5 %: bound 10 %); the residual
    # sqrt(1 - 1/58) = 0.991 (bound 3 %). Measured 0.994, 0.126, 0.986.
    rng = np.random.default_rng(1)
    pos = _points(20000, 2)
    q = rng.standard_normal(20000)
    raw, smooth, res = noise.split_noise(pos, q, np.ones(20000), np.ones(20000, bool), k=58)
    assert abs(raw - 1.0) < 0.03, raw
    assert abs(smooth / (1.0 / math.sqrt(58.0)) - 1.0) < 0.10, smooth
    assert abs(res - math.sqrt(1.0 - 1.0 / 58.0)) < 0.03, res


def test_a_smooth_field_is_not_jitter():
    # q = sin(pi x): the 58 nearest of 20000 points in the unit cube fill a ball of radius
    # r ~ 0.088, over which the mean of sin(k x) is sin(k x0) (1 - (k r)^2 / 10 + ...): 0.8 %
    # low at k = pi (12 % at k = 4 pi, measured 11.5 %). So raw = smoothed to 3 % and the
    # residual (the curvature term and the ball's offset from its centre) below 5 % of raw;
    # independent noise (the test above) has residual ~ raw. Measured: smoothed / raw 0.9926,
    # residual / raw 0.015.
    pos = _points(20000, 3)
    q = np.sin(math.pi * pos[:, 0])
    inside = (pos[:, 0] > 0.1) & (pos[:, 0] < 0.9) & (pos[:, 1] > 0.1) & (pos[:, 1] < 0.9)
    inside &= (pos[:, 2] > 0.1) & (pos[:, 2] < 0.9)  # away from the cube's faces
    raw, smooth, res = noise.split_noise(pos, q, np.ones(20000), inside, k=58)
    assert abs(smooth / raw - 1.0) < 0.03, (raw, smooth)
    assert res < 0.05 * raw, (raw, res)


def test_weights_select_and_weight_the_rms():
    pos = _points(500, 4)
    q = np.where(np.arange(500) < 250, 1.0, 3.0)
    w = np.where(np.arange(500) < 250, 3.0, 1.0)
    raw, _, _ = noise.split_noise(pos, q, w, np.ones(500, bool), k=5)
    assert raw == pytest.approx(math.sqrt((3 * 1 + 1 * 9) / 4.0), rel=1e-12)
    raw, _, _ = noise.split_noise(pos, q, w, np.arange(500) < 250, k=5)
    assert raw == pytest.approx(1.0, rel=1e-12)


def test_circular_orbits_have_no_radial_velocity_and_balance_gravity():
    rng = np.random.default_rng(5)
    n = 1000
    R = rng.uniform(0.5, 2.0, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    v = R ** -0.5
    pos = np.stack([R * np.cos(phi), R * np.sin(phi), rng.normal(0, 0.01, n)], axis=1)
    vel = np.stack([-v * np.sin(phi), v * np.cos(phi), np.zeros(n)], axis=1)
    acc = -(v * v / R)[:, None] * np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
    Rc, vR, vphi, aR = noise.cylindrical(pos, vel, acc)
    np.testing.assert_allclose(Rc, R, rtol=1e-14)
    assert np.max(np.abs(vR)) < 1e-14
    np.testing.assert_allclose(vphi, v, rtol=1e-13)
    assert np.max(np.abs(aR + vphi * vphi / Rc)) < 1e-13


def test_bad_input_raises_clear_errors():
    pos = _points(10, 6)
    with pytest.raises(ValueError, match="no particle selected"):
        noise.split_noise(pos, np.zeros(10), np.ones(10), np.zeros(10, bool))
    with pytest.raises(ValueError, match="k = 11"):
        noise.split_noise(pos, np.zeros(10), np.ones(10), np.ones(10, bool), k=11)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        noise.main(["/nonexistent/run"])
