"""Initial-condition relaxation (treesph.ics.relax): density scatter before and after, and what
the initial noise does to the Evrard collapse.

``python analysis/relax.py [--skip-scatter] [--skip-runs] [--n 1472] [--t-end 3]
[--seeds 1 2] [--rerun]``

1. Scatter, rms of rho_sph / rho_t - 1 (rho_t the kernel-smoothed target, rho_sph the SPH
   density at the particles' own h), random sampling against relaxed:
   - a periodic unit box, N = 5000 (58 neighbours): the "log" relaxation, Phantom's
     "isothermal" force, and treesph.ics.glass (glass_positions) on the same N and seed;
   - Evrard's sphere, N = 1472 and 5000 (50 neighbours, as problems/evrard.toml), with the
     enclosed-mass constraint (the default) and, at 1472, without it; the interior r < R - h(R)
     and all particles; Phantom's isothermal force without the constraint; the stretched
     lattice for comparison;
   - a disc, N = 5000: Sigma ∝ 1/R on 0.5 <= R < 2, H = 0.1 R^1.25 (c_s ∝ R^-1/4), the body
     R_in + h(R_in) < R < R_out - h(R_out), |z| < H, and all particles.
   Figure docs/figures/relax_scatter.png (scatter against iteration; the distributions of
   |rho_sph / rho_t - 1| before and after).
2. The Evrard collapse, problems/evrard.toml (N = 1472, GADGET-2's parameters) to t = 3 from
   (a) random sampling (run.seed = 1, 2, ...), (b) the stretched lattice, (c) the relaxed
   sphere (relaxed_evrard, 400 steps, from the random sample of the same seed), and two
   controls: relaxed from the lattice, and relaxed without the mass constraint. Figure
   docs/figures/relax_evrard_energy.png; runs in output/relax/ (reused unless --rerun).
   GADGET-2's 50 000-particle curve (../shared/data) is a different N and is not drawn.

Numbers go to docs/figures/relax.json. CPU seconds are process times.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _hydro_common import FIGURES, PROBLEMS, ROOT, cli, save_figure, write_json

from treesph.config import load_config
from treesph.diagnostics import read_diagnostics
from treesph.hydro import density
from treesph.ics.evrard import evrard
from treesph.ics.glass import glass_positions
from treesph.ics.relax import (
    disc_target,
    evrard_target,
    relax_disc,
    relax_to_profile,
    relaxed_evrard,
)
from treesph.simulation import Simulation

OUT = ROOT / "output" / "relax"
NGB_EVRARD = 50  # problems/evrard.toml (GADGET-2's DesNumNgb)


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


# ----------------------------------------------------------------------------------------------
# 1. scatter


def box_study(n=5000, seed=0, n_iter=300):
    out = {}
    pos = np.random.default_rng(seed).random((n, 3))
    m = np.full(n, 1.0 / n)
    for method in ("log", "isothermal"):
        t = time.process_time()
        # the isothermal force oscillates above C ~ 0.4 (glass.py's xi = 0.05 is C = 0.32)
        _, _, info = relax_to_profile(pos, m, np.ones(n), box=1.0, n_iter=n_iter, tol=0.0,
                                      method=method, courant=0.7 if method == "log" else 0.3)
        rho = info["ratio_final"]
        out[method] = {"rms_initial": info["rms_initial"], "rms_final": info["rms_final"],
                       "std_over_mean_final": float(np.std(rho) / np.mean(rho)),
                       "iterations": info["iterations"], "best": info["best_iteration"],
                       "cpu_s": time.process_time() - t, "history": info["rms"],
                       "delta_initial": info["ratio_initial"] - 1.0, "delta_final": rho - 1.0}
    t = time.process_time()
    g = glass_positions(n, 1.0, seed=seed)
    cpu = time.process_time() - t
    rho = density(g, m, n_ngb=58, box=1.0).rho
    out["glass_py"] = {"rms_final": _rms(rho - 1.0),
                       "std_over_mean_final": float(np.std(rho) / np.mean(rho)), "cpu_s": cpu}
    return out


def evrard_study(n, seed=1, n_iter=400, free=False):
    out = {}
    variants = [("constrained", True, "log")]
    if free:
        variants += [("free", False, "log"), ("isothermal_free", False, "isothermal")]
    for name, keep, method in variants:
        t = time.process_time()
        rep = {}
        relaxed_evrard(n, seed=seed, n_ngb=NGB_EVRARD, n_iter=n_iter, tol=0.0,
                       keep_mass_profile=keep, method=method, report=rep,
                       courant=0.7 if method == "log" else 0.3)
        out[name] = {k: rep[k] for k in (
            "rms_initial", "rms_final", "rms_region_initial", "rms_region_final",
            "mass_error_initial", "mass_error_final", "mass_inside_R_initial",
            "mass_inside_R_final", "iterations", "best_iteration", "r_region", "h_edge",
            "com_shift")}
        out[name].update(cpu_s=time.process_time() - t, history=rep["rms"],
                         history_region=rep["rms_region"],
                         delta_initial=rep["ratio_initial"][rep["region_initial"]] - 1.0,
                         delta_final=rep["ratio_final"][rep["region_final"]] - 1.0)
    # the stretched lattice, unrelaxed, against the same target
    T = evrard_target(n, n_ngb=NGB_EVRARD)
    lat = evrard(n, method="lattice", n_ngb=NGB_EVRARD)
    d = density(lat.pos, lat.mass, lat.h, n_ngb=NGB_EVRARD).rho / T(lat.pos) - 1.0
    r = np.sqrt(np.einsum("ij,ij->i", lat.pos, lat.pos))
    hE = float(np.interp(1.0, T.r, T.h))
    out["lattice"] = {"rms": _rms(d), "rms_region": _rms(d[r < 1.0 - hE])}
    return out


def disc_study(n=5000, seed=0, n_iter=300):
    t = time.process_time()
    target = disc_target(n)
    cpu_target = time.process_time() - t
    _, _, free = relax_disc(n, seed=seed, n_iter=n_iter, target=target, keep_mass_profile=False)
    t = time.process_time()
    _, _, info = relax_disc(n, seed=seed, n_iter=n_iter, target=target)
    return {"cpu_target_s": cpu_target,
            "free": {"rms_region_final": free["rms_region_final"],
                     "rms_final": free["rms_final"],
                     "mass_error_final": free["mass_error_final"]},
            "rms_initial": info["rms_initial"], "rms_final": info["rms_final"],
            "rms_region_initial": info["rms_region_initial"],
            "rms_region_final": info["rms_region_final"],
            "region_bounds_R": info["region_bounds"], "n_region": int(info["region_final"].sum()),
            "mass_error_initial": info["mass_error_initial"],
            "mass_error_final": info["mass_error_final"],
            "iterations": info["iterations"], "best_iteration": info["best_iteration"],
            "cpu_s": time.process_time() - t, "history": info["rms"],
            "history_region": info["rms_region"],
            "delta_initial": info["ratio_initial"][info["region_initial"]] - 1.0,
            "delta_final": info["ratio_final"][info["region_final"]] - 1.0}


def scatter_figure(box, ev, ev5, disc, path):
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    a.semilogy(box["log"]["history"], "C0-", label="box N=5000, log")
    a.semilogy(box["isothermal"]["history"], "C0:", label="box N=5000, isothermal (Phantom)")
    a.axhline(box["glass_py"]["rms_final"], color="C0", lw=0.8, ls="--",
              label="box, glass.py final")
    c = ev["constrained"]
    a.semilogy(c["history_region"], "C1-", label="Evrard 1472, r < R - h(R)")
    a.semilogy(c["history"], "C1--", label="Evrard 1472, all")
    if "free" in ev:
        a.semilogy(ev["free"]["history_region"], "C1:",
                   label="Evrard 1472, no mass constraint")
    a.semilogy(ev5["constrained"]["history_region"], "C3-", label="Evrard 5000, r < R - h(R)")
    a.semilogy(disc["history_region"], "C2-", label="disc 5000, body")
    a.semilogy(disc["history"], "C2--", label="disc 5000, all")
    a.set_xlabel("iteration")
    a.set_ylabel("rms(rho_sph / rho_target - 1)")
    a.set_title("density scatter during relaxation")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=7)
    bins = np.logspace(-6, 1, 120)
    for lab, col, d0, d1 in (("box", "C0", box["log"]["delta_initial"],
                              box["log"]["delta_final"]),
                             ("Evrard 1472 (r < R - h)", "C1", c["delta_initial"],
                              c["delta_final"]),
                             ("disc (body)", "C2", disc["delta_initial"], disc["delta_final"])):
        for d, ls, when in ((d0, ":", "random"), (d1, "-", "relaxed")):
            x = np.sort(np.abs(d))
            b.plot(x, np.arange(1, x.size + 1) / x.size, color=col, ls=ls,
                   label=f"{lab}, {when}")
    b.set_xscale("log")
    b.set_xlim(bins[0], bins[-1])
    b.set_xlabel("|rho_sph / rho_target - 1|")
    b.set_ylabel("fraction of particles below")
    b.set_title("distribution before (dotted) and after (solid)")
    b.grid(True, which="both", alpha=0.3)
    b.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


# ----------------------------------------------------------------------------------------------
# 2. the Evrard collapse from three kinds of initial conditions


def _run(tag, overrides, particles, rerun):
    d = OUT / tag
    diag = d / "diagnostics.csv"
    t_end = float(dict(o.split("=", 1) for o in overrides)["timestepping.t_end"])
    if diag.exists() and not rerun:
        dd = read_diagnostics(diag)
        if dd["time"].size and dd["time"][-1] >= t_end - 1e-9:
            return dd
    cfg = load_config(PROBLEMS / "evrard.toml", list(overrides))
    t = time.process_time()
    Simulation.from_config(cfg, output_dir=d, _particles=particles).run()
    print(f"  {tag}: {time.process_time() - t:.0f} cpu-s", flush=True)
    return read_diagnostics(diag)


def evrard_runs(n, t_end, seeds, rerun):
    base = [f"ics.params.n={n}", f"timestepping.t_end={t_end}",
            f"output.times=[0.0, {t_end}]",
            f"gravity.softening={0.004 * (1472.0 / n) ** (1.0 / 3.0):.6g}"]
    runs = {}
    for s in seeds:
        runs[f"random_{s}"] = _run(f"n{n}_random_{s}", base + [f"run.seed={s}"], None, rerun)
    runs["lattice"] = _run(f"n{n}_lattice", base + ['ics.params.method="lattice"'], None,
                           rerun)
    for s in seeds:
        tag = f"n{n}_relaxed_{s}"
        p = None
        if rerun or not (OUT / tag / "diagnostics.csv").exists():
            t = time.process_time()
            p = relaxed_evrard(n, seed=s, n_ngb=NGB_EVRARD, n_iter=400, u0=0.05)
            print(f"  relaxed IC seed {s}: {time.process_time() - t:.0f} cpu-s", flush=True)
        runs[f"relaxed_{s}"] = _run(tag, base + [f"run.seed={s}"], p, rerun)
    # two controls: relaxed from the lattice (what the start leaves behind), and relaxed
    # without the enclosed-mass constraint (mass pushed beyond R)
    extra = (("relaxedlattice", f"n{n}_relaxedfromlattice", {"start": "lattice"}),
             ("relaxedfree_1", f"n{n}_relaxedfree_1", {"seed": 1, "keep_mass_profile": False}))
    for name, tag, kw in extra:
        p = None
        if rerun or not (OUT / tag / "diagnostics.csv").exists():
            p = relaxed_evrard(n, n_ngb=NGB_EVRARD, n_iter=400, u0=0.05, **kw)
        runs[name] = _run(tag, base + ["run.seed=1"], p, rerun)
    return runs


def _at(d, key, t):
    return float(np.interp(t, d["time"], d[key]))


def evrard_numbers(runs):
    out = {}
    for name, d in runs.items():
        w0 = abs(d["E_potential"][0])
        k = int(np.argmax(d["E_thermal"]))
        out[name] = {
            "W0": float(d["E_potential"][0]),
            "E_kin_0.05": _at(d, "E_kinetic", 0.05), "E_kin_0.4": _at(d, "E_kinetic", 0.4),
            "E_th_0.4_minus_0": _at(d, "E_thermal", 0.4) - float(d["E_thermal"][0]),
            "E_th_peak": float(d["E_thermal"][k]), "t_peak": float(d["time"][k]),
            "E_kin_max": float(d["E_kinetic"].max()),
            "t_kin_max": float(d["time"][int(np.argmax(d["E_kinetic"]))]),
            "E_th_end": float(d["E_thermal"][-1]),
            "dE_max": float(np.max(np.abs(d["E_total"] - d["E_total"][0])) / w0),
            "dE_end": float((d["E_total"][-1] - d["E_total"][0]) / w0),
            "steps": int(d["step"][-1]) if "step" in d else None,
        }
    return out


def energy_figure(runs, n, path):
    import matplotlib.pyplot as plt

    style = {"random": ("C0", "random sampling"), "lattice": ("C2", "stretched lattice"),
             "relaxed": ("C3", "relaxed (this page)"),
             "relaxedlattice": ("C1", "relaxed from the lattice"),
             "relaxedfree": ("C7", "relaxed, no mass constraint")}
    fig, ax = plt.subplots(2, 2, figsize=(12, 8.5))
    a, b, c, e = ax[0, 0], ax[0, 1], ax[1, 0], ax[1, 1]
    seen = set()
    for name, d in runs.items():
        kind = name.split("_")[0]
        col, lab = style[kind]
        ls = "--" if name.endswith("_2") else ("-." if kind == "relaxedfree" else "-")
        lab = lab if kind not in seen else None
        seen.add(kind)
        t = d["time"]
        for key, lw in (("E_thermal", 1.2), ("E_kinetic", 1.2), ("E_potential", 1.2),
                        ("E_total", 1.6)):
            a.plot(t, d[key], color=col, ls=ls, lw=lw, label=lab if key == "E_total" else None)
        early = t <= 0.6
        b.semilogy(t[early][1:], d["E_kinetic"][early][1:], color=col, ls=ls, label=lab)
        c.plot(t[early], d["E_thermal"][early] - d["E_thermal"][0], color=col, ls=ls,
               label=lab)
        e.plot(t, (d["E_total"] - d["E_total"][0]) / abs(d["E_potential"][0]), color=col,
               ls=ls, label=lab)
    for x, y, s in ((1.2, 1.0, "thermal"), (0.9, 0.45, "kinetic"), (1.2, -0.2, "total"),
                    (1.2, -1.6, "potential")):
        a.text(x, y, s, fontsize=8)
    a.set_title(f"Evrard collapse, N = {n}: energies (solid seed 1, dashed seed 2)")
    a.set_xlabel("t")
    a.legend(fontsize=8)
    b.set_title("kinetic energy, early: the noise's pressure forces")
    b.set_xlabel("t")
    b.legend(fontsize=8)
    c.set_title("thermal energy gained, early: noise-driven viscous heating")
    c.set_xlabel("t")
    c.legend(fontsize=8)
    e.set_title("energy error (E(t) - E(0)) / |W(0)|")
    e.set_xlabel("t")
    e.legend(fontsize=8)
    for x in ax.ravel():
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-scatter", action="store_true")
    ap.add_argument("--skip-runs", action="store_true")
    ap.add_argument("--n", type=int, default=1472)
    ap.add_argument("--t-end", type=float, default=3.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rerun", action="store_true")
    ap.add_argument("--prefix", default=str(FIGURES / "relax"))
    args = ap.parse_args()
    jpath = Path(args.prefix + ".json")
    data = {}
    if jpath.exists():
        import json

        data = json.loads(jpath.read_text())
    if not args.skip_scatter:
        box = box_study()
        ev = evrard_study(1472, free=True)
        ev5 = evrard_study(5000)
        disc = disc_study()
        scatter_figure(box, ev, ev5, disc, args.prefix + "_scatter.png")

        def strip(d):
            return {k: (strip(v) if isinstance(v, dict) else v) for k, v in d.items()
                    if not k.startswith(("delta", "history"))}

        data["scatter"] = {"box_5000": strip(box), "evrard_1472": strip(ev),
                           "evrard_5000": strip(ev5), "disc_5000": strip(disc)}
        write_json(jpath, data)
        print("scatter:", data["scatter"], flush=True)
    if not args.skip_runs:
        runs = evrard_runs(args.n, args.t_end, args.seeds, args.rerun)
        energy_figure(runs, args.n, f"{args.prefix}_evrard_energy.png")
        data[f"evrard_runs_{args.n}"] = evrard_numbers(runs)
        write_json(jpath, data)
        for k, v in data[f"evrard_runs_{args.n}"].items():
            print(k, {a: (round(b, 5) if isinstance(b, float) else b) for a, b in v.items()})
    return 0


if __name__ == "__main__":
    sys.exit(cli(main))
