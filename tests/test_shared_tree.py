"""One tree per step for both walks (issue 6 item 1): when every particle is gas, the SPH
module builds its octree with the softening supports and the gravity walk reuses it; the run
is bitwise the one with two trees, with half the builds. (Gas with collisionless particles:
tests/test_mixed_tree.py.)"""

import numpy as np
import pytest

import treesph.gravity as gravity
import treesph.hydro.sph as sph_mod
from treesph.config import load_config
from treesph.simulation import SelfGravity, Simulation
from treesph.tree.octree import build_octree


def _cfg(out, adaptive=False, **ics):
    return load_config({
        "run": {"name": "shared", "seed": 1},
        "ics": {"type": "evrard", "params": {"n": 500, **ics}},
        "hydro": {"enabled": True, "gamma": 5.0 / 3.0},
        "gravity": {"softening": 0.01, "criterion": "relative",
                    "adaptive_softening": adaptive},
        "timestepping": {"t_end": 0.06, "dt_max": 0.01},
        "output": {"dir": str(out), "times": [0.0, 0.06], "checkpoint_interval_s": None},
    })


def _run(out, share, adaptive, monkeypatch):
    calls = []

    def counted(*a, **k):
        calls.append(1)
        return build_octree(*a, **k)
    monkeypatch.setattr(SelfGravity, "share_tree", share)
    monkeypatch.setattr(gravity, "build_octree", counted)
    monkeypatch.setattr(sph_mod, "build_octree", counted)
    sim = Simulation.from_config(_cfg(out, adaptive))
    sim.run()
    return sim, len(calls)


@pytest.mark.parametrize("adaptive", [False, True])
def test_one_tree_serves_both_walks_bitwise(tmp_path, monkeypatch, adaptive):
    """Evrard sphere, block steps, GADGET-2's relative criterion (and adaptive softening, whose
    supports are refreshed after the density loop): the same particles bitwise, one build per
    force evaluation instead of two."""
    a, na = _run(tmp_path / "a", True, adaptive, monkeypatch)
    b, nb = _run(tmp_path / "b", False, adaptive, monkeypatch)
    assert a.modules[1].sph_tree is a.modules[0] and b.modules[1].sph_tree is None
    evals = a.integrator.n_steps + 1  # the first forces, then one evaluation per step
    assert na == evals + 1  # one build per evaluation, plus the set-up's density
    assert nb == 2 * evals + 1
    for key in ("pos", "vel", "u", "rho", "h", "softening"):
        assert getattr(a.particles, key).tobytes() == getattr(b.particles, key).tobytes(), key


def test_trees_are_shared_when_not_every_particle_is_gas(tmp_path):
    from treesph.ics import make_ics

    p = make_ics("evrard", {"n": 300})
    p.ptype[:10] = 1  # a few collisionless particles: the tree holds more than the gas, and
    # the SPH walks visit its gas-holding nodes (tests/test_mixed_tree.py)
    sim = Simulation.from_config(_cfg(tmp_path), _particles=p)
    assert [m.name for m in sim.modules] == ["SPH", "self-gravity"]
    assert sim.modules[1].sph_tree is sim.modules[0]


def test_a_given_tree_must_fit_the_particles():
    rng = np.random.default_rng(0)
    pos = rng.random((200, 3))
    m = np.full(200, 1.0 / 200)
    eps = np.full(200, 0.01)
    t = build_octree(pos, m, 2.8 * eps)
    a1, p1 = gravity.accelerations(pos, m, eps, tree=t)
    a2, p2 = gravity.accelerations(pos, m, eps)
    assert a1.tobytes() == a2.tobytes() and p1.tobytes() == p2.tobytes()
    with pytest.raises(ValueError, match="other positions"):
        gravity.accelerations(pos + 1e-9, m, eps, tree=t)
    with pytest.raises(ValueError, match="softening"):
        gravity.accelerations(pos, m, 2 * eps, tree=t)
    with pytest.raises(ValueError, match="holds 200"):
        gravity.accelerations(pos[:100], m[:100], eps[:100], tree=t)
