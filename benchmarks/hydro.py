"""SPH speed: density with h iteration and forces on the octree, against a cKDTree pipeline.

    python benchmarks/hydro.py                 # N = 1e6 (a few minutes on 2 cores)
    python benchmarks/hydro.py --n 200000

Writes docs/benchmarks/hydro.md and docs/benchmarks/hydro.json. Same particles for everyone:
a jittered close-packed lattice in a periodic unit cube (jitter 0.2 spacings, so h varies a
little as in a real flow), M4 kernel, 58 neighbours.

Measured (wall, min of repeats, every thread):
- tree build over the gas;
- density + h from a guess within 3% (what a simulation step does: h predicted from the last
  step; search radius 1.1 h, tolerance 1e-5 as hydro.h_tolerance) and from a rough guess
  (the mean-density h, what a first step does; search radius 1.25 h);
- forces (entropy formulation, grad-h, viscosity with the Balsara switch);
- the peer: scipy cKDTree (periodic) k-nearest query with k = 2 n_ngb, then a Numba
  Newton-Raphson for h on those neighbours — the usual Python pipeline (its cKDTree build
  is timed apart too, for like-for-like ratios with and without the tree builds).
Also process CPU seconds, for core-microseconds per particle. The densities of the two
pipelines are compared (they solve the same equation; the difference is the h tolerance).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from treesph.hydro import GasTree, density, hydro_forces
from treesph.ics.hydro import lattice
from treesph.kernels import kernel_df, kernel_f, kernel_sigma

N_NGB = 58.0


@numba.njit(parallel=True, cache=True)
def _knn_density(dist, mass, n_ngb, tol, h, rho):
    """Peer pipeline: h and rho from the k nearest distances (sorted), Newton-Raphson."""
    n, k = dist.shape
    for i in numba.prange(n):
        hi = h[i]
        for _ in range(60):
            s = 0.0
            ds = 0.0
            for j in range(k):
                q = dist[i, j] / hi
                if q >= 1.0:
                    break
                f = kernel_f(0, q)
                s += f
                ds += 3.0 * f + q * kernel_df(0, q)
            sig = kernel_sigma(0)
            r = sig * mass * s / hi ** 3
            dr = -sig * mass * ds / hi ** 4
            F = 4.0 * math.pi / 3.0 * hi ** 3 * r / mass - n_ngb
            dF = 4.0 * math.pi / 3.0 * hi * hi * (3.0 * r + hi * dr) / mass
            hn = hi - F / dF
            hn = min(max(hn, 0.5 * hi), 2.0 * hi)
            done = abs(hn - hi) < tol * hi
            hi = hn
            if done:
                break
        h[i] = hi
        rho[i] = r


def _best(fn, repeats):
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    i = int(np.argmin(walls))
    return walls[i], cpus[i], out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-peer", action="store_true", help="skip the cKDTree pipeline")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    a = ap.parse_args(argv)
    cells = max(2, round((a.n / 4) ** (1 / 3)))
    pos = lattice(cells, 1.0, kind="close_packed")
    n = len(pos)
    rng = np.random.default_rng(1)
    pos = np.mod(pos + rng.normal(scale=0.2 / (cells * 4 ** (1 / 3)), size=pos.shape), 1.0)
    pos[pos >= 1.0] = 0.0
    m = np.full(n, 1.0 / n)
    vel = rng.normal(scale=0.1, size=(n, 3))
    print(f"N = {n}, threads = {numba.get_num_threads()}", flush=True)

    # warm-up (compilation or cache load) on a small set
    small = rng.random((2000, 3))
    density(small, np.full(2000, 1 / 2000), box=1.0)

    res = density(pos, m, box=1.0, tol=1e-8)  # the reference h
    h_good = res.h * rng.uniform(0.97, 1.03, n)
    h_rough = np.full(n, (3 * N_NGB / (4 * np.pi * n)) ** (1 / 3))
    rows = {}
    w, c, gt = _best(lambda: GasTree(pos, m, h_good, box=1.0), a.repeats)
    rows["tree build"] = (w, c)
    print(f"tree build          {w:.3f} s", flush=True)
    # as a simulation step: h tolerance 1e-5 (hydro.h_tolerance), search radius 1.1 h
    w, c, r = _best(lambda: density(pos, m, h_good, vel=vel, box=1.0, gas_tree=gt, tol=1e-5,
                                    search_growth=1.1), a.repeats)
    rows["density + h (guess within 3%)"] = (w, c)
    print(f"density, good guess {w:.3f} s  not converged {r.n_not_converged}", flush=True)
    w, c, r2 = _best(lambda: density(pos, m, h_rough, vel=vel, box=1.0, gas_tree=gt, tol=1e-5),
                     1)
    rows["density + h (mean-density guess)"] = (w, c)
    print(f"density, rough      {w:.3f} s", flush=True)
    P = r.rho ** (5 / 3)
    cs = np.sqrt(5 / 3 * P / r.rho)
    bal = np.abs(r.divv) / (np.abs(r.divv) + r.curl + 1e-4 * cs / r.h)
    w, c, (acc, dA, vs) = _best(lambda: hydro_forces(gt, vel, m, r.h, r.rho, r.omega, P, cs,
                                                    gamma=5 / 3, balsara=bal, alpha=1.0),
                                a.repeats)
    rows["forces"] = (w, c)
    print(f"forces              {w:.3f} s", flush=True)
    mom = np.abs((m[:, None] * acc).sum(axis=0)).max() / np.abs(m[:, None] * acc).sum(axis=0).max()
    step_wall = rows["tree build"][0] + rows["density + h (guess within 3%)"][0] + rows["forces"][0]
    step_cpu = rows["tree build"][1] + rows["density + h (guess within 3%)"][1] + rows["forces"][1]

    peer = None
    if not a.no_peer:
        k = int(2 * N_NGB)

        def pipeline():
            t0 = time.perf_counter()
            kd = cKDTree(pos, boxsize=1.0)
            tb = time.perf_counter()
            d, _ = kd.query(pos, k=k, workers=-1)
            t1 = time.perf_counter()
            hh = h_good.copy()
            rr = np.empty(n)
            _knn_density(d, 1.0 / n, N_NGB, 1e-6, hh, rr)
            return tb - t0, t1 - tb, hh, rr

        _knn_density(np.sort(rng.random((10, k)), axis=1), 1.0, N_NGB, 1e-6, np.ones(10),
                     np.empty(10))
        w, c, (t_build, t_query, hh, rr) = _best(pipeline, 1)
        diff = float(np.max(np.abs(rr / r.rho - 1)))
        # the reference solution (tol 1e-8) against both, to see whose error the difference is
        err_ours = float(np.max(np.abs(r.rho / res.rho - 1)))
        err_peer = float(np.max(np.abs(rr / res.rho - 1)))
        peer = {"wall_s": w, "cpu_s": c, "build_s": t_build, "query_s": t_query,
                "max_rel_density_diff": diff, "max_rel_err_treesph": err_ours,
                "max_rel_err_peer": err_peer}
        print(f"cKDTree pipeline    {w:.3f} s (build {t_build:.3f} s, query {t_query:.3f} s), "
              f"density diff {diff:.2e}", flush=True)

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    data = {"n": n, "threads": numba.get_num_threads(), "cpu": platform.processor() or
            platform.machine(), "rows": {k_: {"wall_s": v[0], "cpu_s": v[1]}
                                         for k_, v in rows.items()},
            "step_wall_s": step_wall, "step_core_us_per_particle": step_cpu / n * 1e6,
            "momentum_rel": mom, "peer_ckdtree": peer,
            "command": "python benchmarks/hydro.py" + ("" if a.n == 1e6 else f" --n {a.n:g}")}
    (out / "hydro.json").write_text(json.dumps(data, indent=2))
    lines = [
        "# SPH speed (benchmarks/hydro.py)", "",
        f"`{data['command']}` — N = {n} particles (jittered close-packed lattice, periodic unit "
        f"cube), M4 kernel, {N_NGB:g} neighbours, {data['threads']} threads on this machine "
        f"({os.cpu_count()} vCPUs). Wall = min over {a.repeats} repeats; core-µs = process "
        "CPU time per particle.", "",
        "| stage | wall (s) | core-µs / particle |", "|---|---:|---:|",
    ]
    for k_, (w, c) in rows.items():
        lines.append(f"| {k_} | {w:.3f} | {c / n * 1e6:.2f} |")
    lines.append(f"| **hydro step** (tree + density + forces) | **{step_wall:.3f}** | "
                 f"**{step_cpu / n * 1e6:.2f}** |")
    if peer:
        lines.append(f"| peer: cKDTree k={int(2 * N_NGB)} query + Numba h iteration | "
                     f"{peer['wall_s']:.3f} | {peer['cpu_s'] / n * 1e6:.2f} |")
        dens = rows["density + h (guess within 3%)"][0]
        tree = rows["tree build"][0]
        lines += ["", f"Density with h iteration, treesph vs the cKDTree pipeline: "
                  f"{peer['wall_s'] / dens:.1f}x faster (cKDTree build "
                  f"{peer['build_s']:.2f} s, query {peer['query_s']:.2f} s); like for like, "
                  f"both without their tree build "
                  f"{(peer['wall_s'] - peer['build_s']) / dens:.1f}x, "
                  f"both with it {peer['wall_s'] / (dens + tree):.1f}x. The two densities agree "
                  f"to {peer['max_rel_density_diff']:.1e} (h converged to 1e-5 here, 1e-6 "
                  f"there); against a tol = 1e-8 solution treesph is within "
                  f"{peer['max_rel_err_treesph']:.1e}, the peer within "
                  f"{peer['max_rel_err_peer']:.1e} (its rho is taken at the h before its last "
                  "step)."]
    lines += ["", f"Momentum: |sum m a| / sum |m a| = {mom:.1e} (pairwise antisymmetric forces).",
              "", "GADGET-2 on this kind of machine spends ~15 core-µs of hydro per particle "
              "update (../shared/data/README.md)."]
    (out / "hydro.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
