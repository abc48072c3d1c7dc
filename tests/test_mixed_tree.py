"""One tree per step for gas + collisionless runs (issue 6 item 1): the SPH module builds the
octree over every particle, the gravity walk reuses it unchanged, and the SPH walks visit its
gas-holding nodes only (treesph.tree.subtree.subset_tree, treesph.hydro.sph.GasTree.within),
as GADGET-2's neighbour search walks its one tree and skips the non-gas particles."""

import numpy as np
import pytest

from treesph import gravity
from treesph.config import load_config
from treesph.hydro import GasTree, density, gravsoft, hydro_forces
from treesph.hydro import module as module_mod
from treesph.hydro import sph as sph_mod
from treesph.hydro.eos import EOS
from treesph.hydro.module import SPH
from treesph.ics import make_ics
from treesph.kernels import W
from treesph.particles import Particles
from treesph.simulation import SelfGravity, Simulation
from treesph.sinks import Sinks
from treesph.tree.octree import build_octree
from treesph.tree.subtree import subset_tree


def _mixed(n_gas=300, n_dm=300, seed=3):
    """An Evrard gas sphere (mass 0.1) inside a collisionless Plummer sphere (mass 1): the dark
    matter is denser than the gas everywhere, so a gas density that counted it would be off by
    a large factor."""
    gas = make_ics("evrard", {"n": n_gas, "M": 0.1}, seed=seed)
    dm = make_ics("plummer", {"n": n_dm, "a": 0.5, "r_max": 3.0}, seed=seed + 1)
    n = n_gas + n_dm
    return Particles(np.vstack([gas.pos, dm.pos]), np.vstack([gas.vel, dm.vel]),
                     np.r_[gas.mass, dm.mass], ptype=np.r_[np.zeros(n_gas, np.int8),
                                                           np.ones(n_dm, np.int8)],
                     softening=np.full(n, 0.02), u=np.r_[gas.u, np.zeros(n_dm)])


def _check_structure(s, sel_pos, sel_mass, leaf_size):
    """Depth-first invariants of a (subset) octree, node by node."""
    ns = sel_pos.shape[0]
    assert np.array_equal(np.sort(s.perm), np.arange(ns))
    assert np.array_equal(np.stack([s.x, s.y, s.z], 1), sel_pos[s.perm])
    assert s.start[0] == 0 and s.count[0] == ns and s.next[0] == s.n_nodes
    for i in range(s.n_nodes):
        a, b = s.start[i], s.start[i] + s.count[i]
        assert b > a  # no empty node
        box = np.stack([s.x[a:b], s.y[a:b], s.z[a:b]], 1)
        # tight box and mass of the subset's own particles (bitwise: min/max are exact)
        assert np.array_equal(s.bmin[i], box.min(0)) and np.array_equal(s.bmax[i], box.max(0))
        np.testing.assert_allclose(s.node_mass[i], s.mass[a:b].sum(), rtol=1e-13)  # sum order
        if s.child[i] < 0:
            assert s.next[i] == i + 1 and s.count[i] <= leaf_size
            continue
        assert s.child[i] == i + 1 and s.count[i] > leaf_size
        c, k, at = i + 1, 0, a
        while c < s.next[i]:
            assert s.start[c] == at  # children tile the parent's range in order
            at += s.count[c]
            c, k = s.next[c], k + 1
        assert at == b and c == s.next[i] and k >= 2  # no one-child chains


def test_subset_tree_is_an_octree_over_the_subset():
    """Gas particles (40 %) of a random set: the restricted tree is a complete octree over
    them; its gravity (all moments the subset's own) matches direct summation over the gas."""
    rng = np.random.default_rng(0)
    n = 2000
    pos = rng.standard_normal((n, 3))
    mass = rng.uniform(0.5, 1.5, n) / n
    sel = rng.random(n) < 0.4
    t = build_octree(pos, mass, np.full(n, 0.028), leaf_size=8)
    s = subset_tree(t, sel)
    _check_structure(s, pos[sel], mass[sel], 8)
    assert s.n_nodes < t.n_nodes
    eps = np.full(int(sel.sum()), 0.01)
    a_t, _ = gravity.accelerations(pos[sel], mass[sel], eps, tree=s, theta=0.5)
    a_d, _ = gravity.direct(pos[sel], mass[sel], eps)
    err = np.linalg.norm(a_t - a_d, axis=1) / np.linalg.norm(a_d, axis=1)
    # theta = 0.5 with quadrupoles: p99 relative force error ~1e-3 (docs/gravity.md); wrong
    # moments or a missing node would give errors of order 1
    assert np.percentile(err, 99) < 5e-3


def test_gas_density_counts_gas_only():
    """Density and h of the gas through the one tree against a brute-force sum over the gas
    alone; the dark matter (10x the gas mass, same region) must not enter."""
    p = _mixed()
    gas = p.ptype == 0
    t = build_octree(p.pos, p.mass, 2.8 * p.softening)
    h0 = np.random.default_rng(7).uniform(0.15, 0.25, int(gas.sum()))
    gt = GasTree.within(t, gas, h0)
    s = gt.tree
    # the restricted tree carries the gas supports: node hmax over its gas (symmetric searches)
    assert np.array_equal(gt.h, s.to_tree_order(h0))
    for i in range(s.n_nodes):
        assert s.hmax[i] == gt.h[s.start[i]:s.start[i] + s.count[i]].max()
    pg, mg = p.pos[gas], p.mass[gas]
    res = density(pg, mg, h0, gas_tree=gt, tol=1e-10)
    assert np.all(res.status == 0)
    r = np.linalg.norm(pg[:, None, :] - pg[None, :, :], axis=2)
    rho_bf = (mg[None, :] * W(r, res.h[:, None], "cubic")).sum(1)
    # the same pairs in another order: round-off (1e-12 of the sum)
    np.testing.assert_allclose(res.rho, rho_bf, rtol=1e-12)
    # and h from the fixed kernel mass of the gas: (4 pi / 3) h^3 rho = 58 m, to tol 1e-10
    np.testing.assert_allclose(4.0 / 3.0 * np.pi * res.h ** 3 * res.rho / mg, 58.0, rtol=1e-8)
    # the standalone gas tree gives the same (another tree: round-off)
    ref = density(pg, mg, h0, tol=1e-10)
    np.testing.assert_allclose(res.rho, ref.rho, rtol=1e-12)
    np.testing.assert_allclose(res.h, ref.h, rtol=1e-12)
    assert np.array_equal(res.n_neighbours, ref.n_neighbours)


def test_hydro_forces_match_the_gas_tree():
    """Accelerations, entropy rates and signal speeds through the one tree equal those of
    the standalone gas tree to round-off (the same pairs, summed in another order)."""
    p = _mixed(seed=5)
    gas = p.ptype == 0
    pg, mg, vg = p.pos[gas], p.mass[gas], p.vel[gas]
    d = density(pg, mg, vel=vg)
    P = 0.05 * d.rho ** (5.0 / 3.0)
    cs = np.sqrt(5.0 / 3.0 * P / d.rho)
    t = build_octree(p.pos, p.mass, 2.8 * p.softening)
    out = []
    for gt in (GasTree.within(t, gas, d.h), GasTree(pg, mg, d.h)):
        out.append(hydro_forces(gt, vg, mg, d.h, d.rho, d.omega, P, cs, gamma=5.0 / 3.0))
    for a, b in zip(out[0], out[1]):
        scale = np.abs(b).max()
        # pair sums in another order: 1e-12 of the largest term
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale)
    # momentum: pairwise antisymmetric forces conserve it to round-off
    mom = (mg[:, None] * out[0][0]).sum(0)
    assert np.abs(mom).max() < 1e-12 * (mg[:, None] * np.abs(out[0][0])).sum()


def _cfg(out, adaptive=False):
    return load_config({
        "run": {"name": "mixed", "seed": 1},
        "ics": {"type": "evrard", "params": {"n": 300}},  # replaced by _mixed()
        "hydro": {"enabled": True, "gamma": 5.0 / 3.0},
        "gravity": {"softening": 0.02, "criterion": "relative",
                    "adaptive_softening": adaptive},
        "timestepping": {"t_end": 0.08, "dt_max": 0.04},
        "output": {"dir": str(out), "times": [0.0, 0.08], "checkpoint_interval_s": None},
    })


def _run(out, share, adaptive, monkeypatch):
    calls = []

    def counted(*a, **k):
        calls.append(1)
        return build_octree(*a, **k)
    monkeypatch.setattr(SelfGravity, "share_tree", share)
    for mod in (gravity, sph_mod, module_mod, gravsoft):
        monkeypatch.setattr(mod, "build_octree", counted)
    sim = Simulation.from_config(_cfg(out, adaptive), _particles=_mixed())
    sim.run()
    return sim, len(calls)


@pytest.mark.parametrize("adaptive", [False, True])
def test_one_tree_for_gas_and_dark_matter(tmp_path, monkeypatch, adaptive):
    """Gas sphere in a collisionless Plummer sphere, block steps, the relative criterion (and
    adaptive gas softening, whose correction gathers over the dark matter too): the run on one
    tree gives the particles of the run on two to round-off, with half the builds."""
    a, na = _run(tmp_path / "a", True, adaptive, monkeypatch)
    b, nb = _run(tmp_path / "b", False, adaptive, monkeypatch)
    assert a.modules[1].sph_tree is a.modules[0] and b.modules[1].sph_tree is None
    assert a.integrator.n_steps == b.integrator.n_steps
    evals = a.integrator.n_steps + 1  # the first forces, then one evaluation per step
    per_eval = 2 if adaptive else 1  # adaptive, two trees: the dark matter's own tree too
    assert na == evals + 1  # one build per evaluation, plus the set-up's density
    assert nb == (1 + per_eval) * evals + 1
    # the gravity is bitwise that of its own tree; the SPH sums come in another order: after
    # 8 block steps (3 bins) the runs differ by round-off, measured <= 1e-15 of each field's
    # largest value and <= 3e-14 relative per element (a velocity component near zero); the
    # bounds leave a factor 100 for other platforms' vector widths
    for key in ("pos", "vel", "u", "rho", "h", "softening"):
        x, y = getattr(a.particles, key), getattr(b.particles, key)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-13 * np.abs(y).max(),
                                   err_msg=key)
    assert np.array_equal(a.integrator._bins, b.integrator._bins)  # the same block steps
    assert np.unique(a.integrator._bins).size > 1  # block steps, not one shared step


def test_which_runs_share_the_tree(tmp_path):
    """Gas with collisionless particles shares the tree; sinks (left out of the gravity tree)
    and periodic boxes (their own gravity trees) keep two."""
    sim = Simulation.from_config(_cfg(tmp_path), _particles=_mixed(100, 100))
    assert [m.name for m in sim.modules] == ["SPH", "self-gravity"]
    assert sim.modules[1].sph_tree is sim.modules[0]
    assert sim.modules[0].share_tree is sim.modules[1]
    p = _mixed(100, 100)
    eos = EOS("adiabatic", gamma=5.0 / 3.0)
    p.ptype[-1] = 5  # a sink
    for sph, sg, *more in ((SPH(eos), SelfGravity(box=4.0)), (SPH(eos, box=4.0), SelfGravity()),
                           (SPH(eos), SelfGravity(), Sinks(accretion_radius=0.01))):
        Simulation(p.copy(), [sph, sg, *more], t_end=0.01, dt_max=0.01)
        assert sg.sph_tree is None and sph.share_tree is None


def test_bad_input():
    p = _mixed(100, 100)
    gas = p.ptype == 0
    t = build_octree(p.pos, p.mass, 2.8 * p.softening)
    with pytest.raises(ValueError, match=r"select must be a bool mask of shape \(200,\)"):
        subset_tree(t, gas[:50])
    with pytest.raises(ValueError, match="bool mask"):
        subset_tree(t, gas.astype(int))
    with pytest.raises(ValueError, match="subset is empty"):
        subset_tree(t, np.zeros(200, bool))
    with pytest.raises(ValueError, match=r"is_gas must have shape \(200,\)"):
        GasTree.within(t, gas[:10], np.full(100, 0.1))
    with pytest.raises(ValueError, match="h must hold the 100 gas supports"):
        GasTree.within(t, gas, np.full(200, 0.1))
    with pytest.raises(ValueError, match="outside the periodic box"):
        GasTree.within(t, gas, np.full(100, 0.1), box=0.5)
    # the gravity walk checks a given tree: the gas tree is not the tree over everyone
    gt = GasTree.within(t, gas, np.full(100, 0.1))
    with pytest.raises(ValueError, match="holds 100"):
        gravity.accelerations(p.pos, p.mass, p.softening, tree=gt.tree)
    with pytest.raises(ValueError, match="other positions"):
        gravity.accelerations(p.pos + 1e-9, p.mass, p.softening, tree=gt.shared)
