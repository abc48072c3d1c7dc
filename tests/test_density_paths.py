"""The density's two output paths and its reused buffers (treesph.hydro.sph).

``density()`` has the kernel write its results straight to the caller's order (through the
tree's perm); the simulation module's ``_run_density`` has it write them in tree order. Both
run the same kernel on the same lists, so (same build, same candidate order) they must agree
bitwise once mapped to one order. The candidate buffers are kept on the GasTree between calls
and regrown when a group overflows them: neither a regrowth nor a change of the thread count
may change a result.
"""

import numba
import numpy as np
import pytest

from treesph.hydro import GasTree, density, sph
from treesph.kernels import KERNELS

FIELDS = ("rho", "h", "omega", "drho_dh", "divv", "curl", "n_neighbours", "status")


def _set(n=1500, seed=4):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * np.array([1.0, 1.0, 0.5])
    mass = rng.uniform(0.5, 1.5, n) / n
    vel = rng.normal(size=(n, 3))
    active = rng.random(n) < 0.4
    return pos, mass, vel, active, [1.0, 1.0, 0.5]


def _assert_same(a, b):
    for f in FIELDS:
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_caller_order_path_equals_tree_order_path():
    pos, mass, vel, active, box = _set()
    n = len(pos)
    h0 = np.full(n, 0.12)
    res = density(pos, mass, h0, vel=vel, box=box, tol=1e-8, active=active)
    gt = GasTree(pos, mass, h0, box=box)
    gt.h[:] = gt.tree_order(h0)
    out = [np.zeros(n) for _ in range(5)] + [np.zeros(n, np.int64), np.full(n, -1, np.int64)]
    sph._run_density(gt, KERNELS["cubic"], 58.0, 1e-8, 60, 0.0, np.inf, gt.tree_order(active),
                     gt.tree_order(mass), gt.tree_order(vel), out, grow=1.25)
    back = gt.caller_order
    names = ("rho", "drho_dh", "omega", "divv", "curl", "n_neighbours")
    for name, a in zip(names, out[:6]):
        assert np.array_equal(getattr(res, name)[active], back(a)[active]), name
        # the inactive keep the initial values of either path
        assert np.all(getattr(res, name)[~active] == 0), name
    assert np.array_equal(res.h, back(gt.h))
    assert np.array_equal(res.status[active], back(out[6])[active])
    assert np.all(res.status[~active] == -1) and np.all(res.status[active] == 0)
    assert np.array_equal(res.h[~active], h0[~active])


def test_buffer_overflow_and_thread_count_do_not_change_results(monkeypatch):
    pos, mass, vel, _, box = _set(seed=9)
    ref = density(pos, mass, vel=vel, box=box, tol=1e-8)
    # a 16-entry buffer overflows on every group: regrown (x4) until every list fits
    monkeypatch.setattr(sph, "_CAP0", 16)
    gt = GasTree(pos, mass, ref.h, box=box)
    small = density(pos, mass, vel=vel, box=box, tol=1e-8, gas_tree=gt)
    _assert_same(small, ref)
    assert gt._dscratch[0].shape[2] - sph._DPAD >= 64  # it did overflow and grow
    # the same tree again: the grown buffers are reused
    _assert_same(density(pos, mass, vel=vel, box=box, tol=1e-8, gas_tree=gt), ref)
    nt = numba.get_num_threads()
    if nt < 2:
        pytest.skip("one thread only: the thread-count change cannot be tested")
    try:
        numba.set_num_threads(1)
        one = density(pos, mass, vel=vel, box=box, tol=1e-8, gas_tree=gt)
        assert gt._dscratch[0].shape[1] == 1
    finally:
        numba.set_num_threads(nt)
    _assert_same(one, ref)
    _assert_same(density(pos, mass, vel=vel, box=box, tol=1e-8, gas_tree=gt), ref)
    assert gt._dscratch[0].shape[1] == nt


def test_bad_shapes_are_value_errors():
    pos, mass, vel, active, box = _set(n=200)
    with pytest.raises(ValueError, match="vel must have shape"):
        density(pos, mass, vel=vel[:-1], box=box)
    with pytest.raises(ValueError, match="active mask must have shape"):
        density(pos, mass, vel=vel, box=box, active=active[:-1])
    gt = GasTree(pos[:-1], mass[:-1], np.full(199, 0.3), box=box)
    with pytest.raises(ValueError, match="gas_tree holds 199 particles"):
        density(pos, mass, vel=vel, box=box, gas_tree=gt)
