"""Periodic TreePM gravity: speed against error, against direct Ewald summation.

64^3 and 128^3 particles in a periodic unit box, Poisson-random and clustered (Plummer spheres
in a uniform background; at 64^3 also a Zel'dovich-like perturbed lattice). For each set,
TreePM (treesph.periodic.periodic_accelerations) runs at a few opening angles and mesh sizes;
its forces on a random subset of targets are compared with direct Ewald summation on those
targets from all particles (treesph.periodic.ewald_direct(..., targets=...), GADGET-2's
tabulated correction). Times are the whole N-particle force evaluation (wall seconds, and the
process CPU seconds, which the shared machine's load disturbs less); the direct Ewald time is
scaled from the targets to all N.

    python benchmarks/treepm.py                       # the report in docs/ (~5 min)
    python benchmarks/treepm.py --sizes 64 --dists random --targets 300   # quick look
    python benchmarks/treepm.py --tree-ewald --sizes 64 --dists random,plummer

``--tree-ewald`` runs only the tree-with-Ewald method (GADGET-2's periodic mode without PM,
``method="tree_ewald"``) at ``--te-thetas``, beside a TreePM rerun at the default settings
and a fresh Ewald reference on the same targets, and merges those rows into the report's
existing JSON (the other TreePM rows are kept as they were).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

import treesph
from treesph.periodic import ewald_direct, periodic_accelerations, wrap_positions

ROOT = Path(__file__).resolve().parents[1]
L = 1.0


def random_set(n1, seed=1):
    return np.random.default_rng(seed).uniform(0, L, size=(n1**3, 3))


def plummer_set(n1, seed=2, n_sph=16, f_sph=0.6):
    """f_sph of the particles in n_sph Plummer spheres (a = L/200 .. L/50), the rest uniform."""
    rng = np.random.default_rng(seed)
    n = n1**3
    n_each = int(f_sph * n) // n_sph
    parts = [rng.uniform(0, L, size=(n - n_each * n_sph, 3))]
    for c, a in zip(rng.uniform(0, L, size=(n_sph, 3)), rng.uniform(0.005, 0.02, n_sph)):
        r = np.minimum(a / np.sqrt(rng.random(n_each) ** (-2.0 / 3.0) - 1.0), 20 * a)
        d = rng.normal(size=(n_each, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        parts.append(c + d * r[:, None])
    return wrap_positions(np.concatenate(parts), L)


def zeldovich_set(n1, seed=3, rms=0.3, index=-2.0):
    """A lattice displaced by the gradient of a Gaussian random field, P(k) ~ k^index up to
    the lattice's Nyquist frequency, scaled to an rms displacement of ``rms`` spacings."""
    rng = np.random.default_rng(seed)
    k = 2 * np.pi * np.fft.fftfreq(n1, L / n1)
    kz = 2 * np.pi * np.fft.rfftfreq(n1, L / n1)
    kx, ky, kzz = np.meshgrid(k, k, kz, indexing="ij")
    k2 = kx**2 + ky**2 + kzz**2
    k2[0, 0, 0] = 1.0
    amp = k2 ** (index / 4.0)
    amp[0, 0, 0] = 0.0
    delta = np.fft.rfftn(rng.normal(size=(n1, n1, n1))) * amp
    disp = np.stack([np.fft.irfftn(1j * kk * delta / k2, s=(n1,) * 3, axes=(0, 1, 2))
                     for kk in (kx, ky, kzz)], axis=-1).reshape(-1, 3)
    disp *= rms * (L / n1) / np.sqrt((disp**2).sum(axis=1).mean())
    g = (np.arange(n1) + 0.5) * (L / n1)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return wrap_positions(lattice + disp, L)


DISTS = {"random": random_set, "plummer": plummer_set, "zeldovich": zeldovich_set}


def timed(fn):
    c, t = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t, time.process_time() - c, out


def errors(acc, ref):
    e = np.linalg.norm(acc - ref, axis=1) / np.linalg.norm(ref, axis=1)
    return {"median": float(np.median(e)), "p90": float(np.percentile(e, 90)),
            "p99": float(np.percentile(e, 99)), "max": float(e.max())}


def settings(n1):
    g = n1  # GADGET's PMGRID ~ N^(1/3): the default
    return [("theta", 0.3, g, 1.25), ("theta", 0.5, g, 1.25), ("theta", 0.7, g, 1.25),
            ("pm_grid", 0.5, g // 2, 1.25), ("pm_grid", 0.5, 2 * g, 1.25),
            ("asmth", 0.5, g, 2.0)]


def run_case(dist, n1, n_targets, rows):
    pos = DISTS[dist](n1)
    n = pos.shape[0]
    m = np.full(n, 1.0 / n)
    eps = L / n1 / 30.0  # 1/30 of the mean spacing, typical of cosmological runs
    tgt = np.sort(np.random.default_rng(9).choice(n, n_targets, replace=False))
    wall, cpu, (ref, _) = timed(lambda: ewald_direct(pos, m, L, softening=eps, targets=tgt))
    scale = n / n_targets
    rows.append({"dist": dist, "n": n, "method": "direct Ewald", "theta": None,
                 "pm_grid": None, "asmth": None, "wall": wall * scale, "cpu": cpu * scale,
                 "err": None,
                 "note": f"{n_targets} targets, time scaled to all N "
                         f"({n_targets * n / cpu:.2e} pairs per CPU second)"})
    print(f"{dist} N={n}: Ewald reference {wall:.1f} s wall", flush=True)
    for kind, theta, grid, asmth in settings(n1):
        wall, cpu, (acc, _, st) = timed(lambda t=theta, g=grid, a=asmth: periodic_accelerations(
            pos, m, eps, L, theta=t, pm_grid=g, asmth=a, return_stats=True))
        err = errors(acc[tgt], ref)
        rows.append({"dist": dist, "n": n, "method": "TreePM", "theta": theta,
                     "pm_grid": grid, "asmth": asmth, "wall": wall, "cpu": cpu, "err": err,
                     "ipp": st.interactions_per_particle, "t_pm": st.t_pm,
                     "t_build": st.t_build, "t_walk": st.t_walk, "vary": kind})
        print(f"  theta={theta} pm_grid={grid} asmth={asmth}: {wall:.2f} s wall, {cpu:.2f} s cpu, "
              f"median {err['median']:.2e} p99 {err['p99']:.2e}", flush=True)


def run_tree_ewald_case(dist, n1, n_targets, thetas, rows):
    """The tree-with-Ewald rows of one case, with a TreePM default rerun (same load)."""
    pos = DISTS[dist](n1)
    n = pos.shape[0]
    m = np.full(n, 1.0 / n)
    eps = L / n1 / 30.0
    tgt = np.sort(np.random.default_rng(9).choice(n, n_targets, replace=False))
    _, _, (ref, _) = timed(lambda: ewald_direct(pos, m, L, softening=eps, targets=tgt))
    wall, cpu, (acc, _) = timed(lambda: periodic_accelerations(pos, m, eps, L, theta=0.5))
    err = errors(acc[tgt], ref)
    rows.append({"dist": dist, "n": n, "method": "TreePM (rerun)", "theta": 0.5,
                 "pm_grid": n1, "asmth": 1.25, "wall": wall, "cpu": cpu, "err": err,
                 "note": "default TreePM, rerun beside the tree+Ewald rows"})
    print(f"{dist} N={n}: TreePM {cpu:.2f} s cpu, median {err['median']:.2e} "
          f"p99 {err['p99']:.2e}", flush=True)
    for theta in thetas:
        wall, cpu, (acc, _) = timed(lambda t=theta: periodic_accelerations(
            pos, m, eps, L, method="tree_ewald", theta=t))
        err = errors(acc[tgt], ref)
        rows.append({"dist": dist, "n": n, "method": "tree+Ewald", "theta": theta,
                     "pm_grid": None, "asmth": None, "wall": wall, "cpu": cpu, "err": err,
                     "note": "Barnes-Hut monopoles, nearest images + Ewald correction"})
        print(f"  tree+Ewald theta={theta}: {wall:.2f} s wall, {cpu:.2f} s cpu, "
              f"median {err['median']:.2e} p99 {err['p99']:.2e}", flush=True)


def _series(tp, vary, n):
    """The rows of one sweep, with the default point (theta 0.5, pm_grid N^(1/3), 1.25)."""
    g = round(n ** (1 / 3))

    def is_default(r):
        return r["theta"] == 0.5 and r["pm_grid"] == g and r["asmth"] == 1.25

    return sorted((r for r in tp if r["vary"] == vary or is_default(r)), key=lambda r: r["cpu"])


def _label(r, vary):
    return {"theta": f"θ={r['theta']}", "pm_grid": f"{r['pm_grid']}³",
            "asmth": f"asmth={r['asmth']}"}[vary]


def write_report(rows, extra, cmd):
    fig_dir = ROOT / "docs" / "figures"
    (fig_dir / "treepm.json").write_text(json.dumps({"rows": rows, **extra}, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({(r["dist"], r["n"]) for r in rows}, key=lambda c: (c[1], c[0]))
    ncol = min(len(cases), 3)
    nrow = -(-len(cases) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.3 * ncol, 3.7 * nrow), squeeze=False)
    for ax in axes.ravel()[len(cases):]:
        ax.set_visible(False)
    for ax, (dist, n) in zip(axes.ravel(), cases):
        sel = [r for r in rows if r["dist"] == dist and r["n"] == n]
        tp = [r for r in sel if r["method"] == "TreePM"]
        for vary, col in (("theta", "C0"), ("pm_grid", "C1"), ("asmth", "C2")):
            pts = _series(tp, vary, n)
            for key, mk in (("median", "o-"), ("p99", "s--")):
                ax.plot([r["cpu"] for r in pts], [r["err"][key] for r in pts], mk, color=col,
                        mfc="none" if key == "p99" else col, ms=4,
                        label=f"{key}, vary {vary}")
            for r in pts:
                if r["vary"] == vary:
                    ax.annotate(_label(r, vary), (r["cpu"], r["err"]["median"]), fontsize=7,
                                color=col, textcoords="offset points", xytext=(3, -9))
        te = sorted((r for r in sel if r["method"] == "tree+Ewald"), key=lambda r: r["cpu"])
        for key, mk in (("median", "o-"), ("p99", "s--")):
            if te:
                ax.plot([r["cpu"] for r in te], [r["err"][key] for r in te], mk, color="C3",
                        mfc="none" if key == "p99" else "C3", ms=4,
                        label=f"{key}, tree+Ewald (θ)")
        for r in te:
            ax.annotate(f"θ={r['theta']}", (r["cpu"], r["err"]["median"]), fontsize=7,
                        color="C3", textcoords="offset points", xytext=(3, -9))
        ewald = [r["cpu"] for r in sel if r["method"] == "direct Ewald"]
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("CPU seconds per force evaluation (all N)")
        ax.set_title(f"{dist}, N = {n1_str(n)}"
                     + (f" (direct Ewald: {ewald[0]:.0f} CPU s)" if ewald else ""), fontsize=9)
        ax.grid(alpha=0.3, which="both")
    for row in axes:
        row[0].set_ylabel("relative force error vs Ewald")
    axes[0][0].legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    fig.savefig(fig_dir / "treepm.png", dpi=110)

    lines = [
        "# Periodic TreePM gravity: speed against error",
        "",
        (f"Made by `{cmd}` on {extra['machine']}; {extra['threads']} Numba threads, numba "
         f"{numba.__version__}, treesph {treesph.__version__}. The machine is shared: wall "
         "times are disturbed by other jobs, CPU seconds (the whole process, all threads) "
         "less so. Compare rows of one table."),
        "",
        ("Periodic unit box, G = 1, equal masses, spline softening eps = 1/30 of the mean "
         "spacing. Errors: |a - a_Ewald| / |a_Ewald| on random targets, against direct Ewald "
         "summation (GADGET-2's tabulated correction, itself good to ~1e-4 of a pair force: "
         "[periodic_gravity.md](../periodic_gravity.md)). TreePM: RCUT = 4.5, monopoles, "
         "leaf_size 16, groups of 32; the default row is theta 0.5, pm_grid = N^(1/3), "
         "asmth 1.25 (GADGET-2's). `ipp`: list entries per particle (nodes + particles "
         "handed to the pair loops, before the r_cut mask)."),
        "",
        ("`tree+Ewald` rows (red in the figure): `method=\"tree_ewald\"`, GADGET-2's "
         "periodic mode without PM (Barnes-Hut monopoles over nearest images, no cutoff, plus "
         "the tabulated Ewald correction of every accepted node and particle), made by the "
         "`--tree-ewald` command in the notes, beside a `TreePM (rerun)` row at the default "
         "settings timed in the same run: at 64^3 (random and Plummer, theta 0.5 and 0.7) and "
         "at 128^3 (random, theta 0.5), each size by its own `--tree-ewald` command."),
        "",
        "![error vs time](../figures/treepm.png)",
        "",
    ]
    for dist, n in cases:
        lines += [f"## {dist}, N = {n1_str(n)}", "",
                  ("| method | theta | pm_grid | asmth | wall [s] | CPU [s] | PM [s] "
                   "| tree build [s] | walk [s] | ipp | median err | p90 | p99 | max | note |"),
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if (r["dist"], r["n"]) != (dist, n):
                continue
            if r["method"] == "direct Ewald":
                lines.append(f"| direct Ewald | – | – | – | {r['wall']:.1f} | {r['cpu']:.1f} "
                             f"| – | – | – | {n - 1} | 0 | 0 | 0 | 0 | {r['note']} |")
            elif r["method"] in ("tree+Ewald", "TreePM (rerun)"):
                e = r["err"]
                pm = "–" if r["pm_grid"] is None else r["pm_grid"]
                am = "–" if r["asmth"] is None else r["asmth"]
                lines.append(
                    f"| {r['method']} | {r['theta']} | {pm} | {am} | {r['wall']:.2f} | "
                    f"{r['cpu']:.2f} | – | – | – | – | {e['median']:.2e} | {e['p90']:.2e} | "
                    f"{e['p99']:.2e} | {e['max']:.2e} | {r['note']} |")
            else:
                e = r["err"]
                lines.append(
                    f"| TreePM | {r['theta']} | {r['pm_grid']} | {r['asmth']} | "
                    f"{r['wall']:.2f} | {r['cpu']:.2f} | {r['t_pm']:.2f} | "
                    f"{r['t_build']:.2f} | {r['t_walk']:.2f} | {r['ipp']:.0f} | "
                    f"{e['median']:.2e} | {e['p90']:.2e} | {e['p99']:.2e} | {e['max']:.2e} | |")
        lines.append("")
    lines += ["## Notes", ""] + [f"- {k}: {v}" for k, v in extra.items()
                                  if k not in ("machine", "threads", "command")]
    (ROOT / "docs" / "benchmarks" / "treepm.md").write_text("\n".join(lines) + "\n")


def n1_str(n):
    n1 = round(n ** (1 / 3))
    return f"{n1}^3" if n1**3 == n else str(n)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="64,128", help="particles per side")
    ap.add_argument("--dists", default="random,plummer,zeldovich")
    ap.add_argument("--zeldovich-max", type=int, default=64,
                    help="largest size for the Zel'dovich set (keeps the run under 5 min)")
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--tree-ewald", action="store_true",
                    help="run only the tree+Ewald rows (and a TreePM rerun) and merge them "
                         "into docs/figures/treepm.json")
    ap.add_argument("--te-thetas", default="0.5", help="opening angles for --tree-ewald")
    ap.add_argument("--replot", action="store_true",
                    help="rewrite the report from docs/figures/treepm.json, without running")
    args = ap.parse_args()
    if args.replot:
        data = json.loads((ROOT / "docs" / "figures" / "treepm.json").read_text())
        rows = data.pop("rows")
        write_report(rows, data, data.get("command", "python benchmarks/treepm.py"))
        return
    extra = {"machine": f"{platform.machine()}, {os.cpu_count()} cores",
             "threads": numba.get_num_threads()}
    # compile and build the Ewald table outside the timings
    warm = random_set(16)
    periodic_accelerations(warm, np.full(len(warm), 1.0), 0.001, L)
    ewald_direct(warm, np.full(len(warm), 1.0), L, softening=0.001, targets=[0])
    if args.tree_ewald:
        path = ROOT / "docs" / "figures" / "treepm.json"
        data = json.loads(path.read_text())
        old = data.pop("rows")
        periodic_accelerations(warm, np.full(len(warm), 1.0), 0.001, L, method="tree_ewald")
        new = []
        t0 = time.perf_counter()
        for n1 in (int(s) for s in args.sizes.split(",")):
            for dist in args.dists.split(","):
                run_tree_ewald_case(dist, n1, args.targets,
                                    [float(t) for t in args.te_thetas.split(",")], new)
        done = {(r["dist"], r["n"]) for r in new}
        rows = [r for r in old if not ((r["dist"], r["n"]) in done and r["method"] in
                                       ("tree+Ewald", "TreePM (rerun)"))] + new
        cmd = ("python benchmarks/treepm.py " + " ".join(sys.argv[1:])).strip()
        entry = f"{cmd} (wall {time.perf_counter() - t0:.0f} s; {numba.get_num_threads()} threads)"
        prev = data.get("tree+Ewald command")
        # one line per size run, the latest of each command kept
        lines = [ln for ln in (prev.split("; then ") if prev else []) if not ln.startswith(cmd)]
        data["tree+Ewald command"] = "; then ".join(lines + [entry])
        if not args.no_write:
            write_report(rows, data, data.get("command", "python benchmarks/treepm.py"))
            print("merged into docs/benchmarks/treepm.md, docs/figures/treepm.png and .json")
        return
    rows = []
    t0 = time.perf_counter()
    for n1 in (int(s) for s in args.sizes.split(",")):
        for dist in args.dists.split(","):
            if dist == "zeldovich" and n1 > args.zeldovich_max:
                continue
            run_case(dist, n1, args.targets, rows)
    extra["total benchmark wall time"] = f"{time.perf_counter() - t0:.0f} s"
    if not args.no_write:
        cmd = ("python benchmarks/treepm.py " + " ".join(sys.argv[1:])).strip()
        extra["command"] = cmd
        write_report(rows, extra, cmd)
        print("wrote docs/benchmarks/treepm.md, docs/figures/treepm.png and treepm.json")


if __name__ == "__main__":
    main()
