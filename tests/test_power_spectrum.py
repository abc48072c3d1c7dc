"""Power spectrum measurement: a plane wave's power and the Poisson shot noise."""

import math

import numpy as np
import pytest

from treesph.power_spectrum import power_spectrum


def _lattice(n, box):
    # offset 0.3: no particle sits on a mesh node, where the CIC weights' |x| kink would turn
    # the displacement into even harmonics
    g = (np.arange(n) + 0.3) * box / n
    q = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return q


def test_plane_wave_power_is_recovered():
    n, box, A = 32, 100.0, 1e-3
    k0 = 3 * 2 * math.pi / box
    q = _lattice(n, box)
    pos = q.copy()
    # Zel'dovich displacement of a plane wave: delta = A cos(k0 q) to first order in A
    pos[:, 0] = q[:, 0] - A * np.sin(k0 * q[:, 0]) / k0
    errs = []
    for n_mesh in (64, 128):
        ps = power_spectrum(pos, np.ones(n ** 3), box, n_mesh=n_mesh, n_bins=8)
        j = int(np.argmin(np.abs(ps.k - k0)))
        # the bin's power summed over its modes is V <delta^2> = V A^2 / 2 (+-k0 both in it)
        total = ps.P[j] * 2 * ps.n_modes[j]
        errs.append(total / (box ** 3 * A * A / 2) - 1)
        # no power elsewhere below the lattice's own frequency 2 pi / spacing, whose
        # sidebands G - k0 show up near its Nyquist wavenumber
        low = (ps.k < 0.5 * math.pi * n / box) & (np.arange(ps.k.size) != j)
        assert np.all((ps.P * 2 * ps.n_modes)[low] < 1e-5 * total)
    # the deconvolution ignores aliasing: an O((k0 cell)^2) error, measured +7.3e-3 at 64^3
    # and +1.8e-3 at 128^3 (k0 cell = 0.29, 0.15); bounds 1.5e-2, 4e-3 and the ratio ~4 of
    # second order in the cell size
    assert abs(errs[0]) < 1.5e-2 and abs(errs[1]) < 4e-3
    assert 3.0 < errs[0] / errs[1] < 5.0


def test_poisson_particles_have_shot_noise_power():
    rng = np.random.default_rng(5)
    n, box = 40000, 50.0
    pos = rng.uniform(0, box, (n, 3))
    ps = power_spectrum(pos, np.full(n, 2.0), box, n_mesh=64, n_bins=10)
    assert ps.shot_noise == pytest.approx(box ** 3 / n, rel=1e-12)
    low = ps.k < 0.25 * ps.k_nyquist  # aliasing of the noise stays below 2 % there
    ratio = ps.P[low] / ps.shot_noise
    err = 1.0 / np.sqrt(ps.n_modes[low])
    # each bin within 4 sigma (cosmic variance of exponential |delta_k|^2) plus the ~2 %
    # aliasing bias of the undeconvolved noise
    assert np.all(np.abs(ratio - 1) < 4 * err + 0.03), (ratio, err)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="shape"):
        power_spectrum(np.zeros((3, 2)), np.ones(3), 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        power_spectrum(np.array([[np.nan, 0, 0]]), np.ones(1), 1.0)
    with pytest.raises(ValueError, match="mass"):
        power_spectrum(np.zeros((2, 3)), np.array([1.0, 0.0]), 1.0)
    with pytest.raises(ValueError, match="box"):
        power_spectrum(np.zeros((2, 3)), np.ones(2), -1.0)
