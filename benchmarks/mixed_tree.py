"""One tree vs two for gas + collisionless runs (docs/gravity.md, "One tree per step").

    NUMBA_NUM_THREADS=1 python benchmarks/mixed_tree.py            # 5e4 gas + 5e4 halo
    NUMBA_NUM_THREADS=1 python benchmarks/mixed_tree.py --n 20000

An Evrard gas sphere (mass 0.1) inside a collisionless Plummer sphere (mass 1, a = 0.5), half
the particles each. Process CPU seconds, min of repeats: the gravity tree over everyone; the
gas tree of the two-tree run (its own build) against its restriction from the one tree
(GasTree.within); the density loop and the force loop on either gas tree; and one whole force
evaluation of a Simulation (its SPH and tree-gravity modules, every particle active) sharing
the tree or not, the two alternating.
Prints a table; writes nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from treesph.config import load_config
from treesph.hydro.sph import GasTree, _run_density, density, hydro_forces
from treesph.ics import make_ics
from treesph.particles import Particles
from treesph.simulation import SelfGravity, Simulation
from treesph.tree import build_octree


def _best(f, repeats):
    out, ts = None, []
    for _ in range(repeats):
        t = time.process_time()
        out = f()
        ts.append(time.process_time() - t)
    return min(ts), out


def _particles(n):
    ng = n // 2
    gas = make_ics("evrard", {"n": ng, "M": 0.1}, seed=1)
    dm = make_ics("plummer", {"n": n - ng, "a": 0.5, "r_max": 3.0}, seed=2)
    return Particles(np.vstack([gas.pos, dm.pos]), np.vstack([gas.vel, dm.vel]),
                     np.r_[gas.mass, dm.mass],
                     ptype=np.r_[np.zeros(ng, np.int8), np.ones(n - ng, np.int8)],
                     softening=np.full(n, 0.01), u=np.r_[gas.u, np.zeros(n - ng)])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="particles in all (half gas)")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    p = _particles(a.n)
    is_gas = p.ptype == 0
    pg, mg, vg = p.pos[is_gas], p.mass[is_gas], p.vel[is_gas]
    ng = pg.shape[0]
    soft = 2.8 * p.softening
    d = density(pg, mg, vel=vg)
    P = 0.05 * d.rho ** (5.0 / 3.0)
    cs = np.sqrt(5.0 / 3.0 * P / d.rho)
    act = np.ones(ng, np.bool_)

    full = build_octree(p.pos, p.mass, soft)  # compiles everything once
    t_full, full = _best(lambda: build_octree(p.pos, p.mass, soft), a.repeats)
    t_own, own = _best(lambda: GasTree(pg, mg, d.h), a.repeats)
    t_in, within = _best(lambda: GasTree.within(full, is_gas, d.h), a.repeats)
    rows = [("gravity tree over all", t_full, t_full),
            ("gas tree (own build | restriction)", t_own, t_in)]

    def dens(gt):
        out = [np.zeros(ng) for _ in range(5)] + [np.zeros(ng, np.int64),
                                                  np.full(ng, -1, np.int64)]
        _run_density(gt, 0, 58.0, 1e-5, 60, 0.0, np.inf, gt.tree_order(act), gt.tree_order(mg),
                     gt.tree_order(vg), out, grow=1.1)

    def forces(gt):
        hydro_forces(gt, vg, mg, d.h, d.rho, d.omega, P, cs, gamma=5.0 / 3.0)

    for name, fn in (("density + h", dens), ("forces", forces)):
        fn(own)
        fn(within)
        rows.append((name, _best(lambda f=fn: f(own), 3)[0],
                     _best(lambda f=fn: f(within), 3)[0]))

    # whole force evaluations, the two runs alternating (the machine's load drifts), per module
    sims = {}
    for share in (False, True):
        SelfGravity.share_tree = share
        cfg = load_config({"run": {"name": "bench"}, "ics": {"type": "evrard"},
                           "hydro": {"enabled": True}, "gravity": {"softening": 0.01},
                           "timestepping": {"t_end": 0.01, "dt_max": 0.01},
                           "output": {"dir": "/tmp/treesph_bench_mixed", "times": [],
                                      "checkpoint_interval_s": None}})
        sims[share] = Simulation.from_config(cfg, _particles=p.copy())  # set up: 1st density
        assert (sims[share].modules[1].sph_tree is not None) == share
    SelfGravity.share_tree = True
    every = np.arange(p.n, dtype=np.int64)
    times = {share: [] for share in sims}
    for _ in range(a.repeats):
        for share, sim in sims.items():
            st = sim._mkstate(sim.particles.vel, 0.0, sim._fields())
            ts = []
            for m in sim.modules:  # SPH, then the gravity that reuses its tree
                t0 = time.process_time()
                m.accelerations(st, every)
                ts.append(time.process_time() - t0)
            times[share].append(ts)
    best = {k: np.min(np.array(v), axis=0) for k, v in times.items()}
    for k, name in enumerate(("SPH module (with its tree)", "self-gravity module")):
        rows.append((name, best[False][k], best[True][k]))
    rows.append(("force evaluation (sum)", best[False].sum(), best[True].sum()))

    print(f"N = {a.n} ({ng} gas), one thread expected (NUMBA_NUM_THREADS); process CPU s, min")
    print(f"{'':36s} {'two trees':>10s} {'one tree':>10s}")
    for name, t2, t1 in rows:
        print(f"{name:36s} {t2:10.4f} {t1:10.4f}")
    print(f"gas-tree nodes: own {own.tree.n_nodes}, restricted {within.tree.n_nodes}; "
          f"walk groups {own.gstart.size}, {within.gstart.size}")


if __name__ == "__main__":
    main()
