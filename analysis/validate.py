"""The validation report: run the problem suite, compare each problem with its reference, and
write validation.md with figures and JSON.

    python analysis/validate.py --quick [--output DIR] [--problems sod kepler ...]  # minutes
    python analysis/validate.py --full  [--output DIR]   # the published docs/validation.md
    python analysis/validate.py --smoke --output DIR     # tiny runs, seconds (CI)
    treesph validate --quick | --full | --smoke ...      # the same, from a source checkout

The suite is the registry :data:`PROBLEMS` (one :class:`Problem` per entry, in report order):

========== ============================================ =====================================
problem    reference                                    error figures
========== ============================================ =====================================
sod        exact Riemann solution (treesph.exact)       L1(rho), wave positions / h
sedov      Sedov-Taylor similarity solution             shock radius, peak density, L1(rho)
noh        Noh's exact solution (post-shock rho = 64)   post-shock density, shock radius
advection  the top-hat translated by v t (exact)        L1(rho) after the crossings, vs grid
evrard     energy conservation at GADGET-2's 1472       |E - E0| / |W0| < 1e-2
evrard_gadget  GADGET-2's run of its 50 000-particle IC energies, shock radius (--full only)
kepler     rebound IAS15, e = 0.9 binary                orbit deviation, energy error
plummer    rebound IAS15, N-body Plummer sphere         deviations, Lagrangian radii, energy
disc, ring analysis/disc.py, analysis/ring.py           whatever they report (skipped if the
                                                        script is not there, with a note)
========== ============================================ =====================================

For each problem the report gives the figure, the error figures (with the targets where one is
documented: pass/fail), the energy error, the wall and CPU time, the particle updates per
second and the commands that reproduce it. ``--full`` adds a speed-against-error study per
problem: the error against the wall time at three resolutions (particle number for the hydro
problems, the timestep accuracy eta for Evrard at 1472 particles and for the N-body problems),
the problem file's own size being one of them. Each problem's numbers go to
DIR/figures/validation_<mode>_<problem>.json, the report to DIR/validation.md (``--full``),
DIR/validation_quick.md or DIR/validation_smoke.md.

Scripts of other problems plug in by name (disc, ring): if ``analysis/<name>.py`` defines
``validate_entry(mode, workdir, figure) -> dict`` it is called (keys: ``metrics`` — a dict of
numbers —, optional ``checks`` [{"name", "value", "target", "passed"}], ``n``, ``steps``,
``wall_s``, ``cpu_s``, ``updates_per_s``, ``energy_error``, ``commands``, ``notes``,
``study`` [{"label", "n", "wall_s", "cpu_s", "errors": {name: value}}] and ``figures``);
otherwise, when the registry gives it arguments for the mode, it is run as
``python analysis/<name>.py --out FIGURE --workdir DIR ARGS`` and the JSON it writes beside
FIGURE is read: its numbers are the error figures, its booleans the checks (the file is kept
as ``validation_<mode>_<name>_script.json``). A registered problem whose script is missing,
or that has neither, is skipped with a note.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import os
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _hydro_common import PROBLEMS as PROBLEM_DIR  # noqa: E402
from _hydro_common import ROOT, load_gas, run_problem, save_figure, write_json  # noqa: E402

MODES = ("smoke", "quick", "full")
P_BIN = 2 * math.pi * math.sqrt(0.5)  # period of the e = 0.9 binary of problems/kepler.toml
A_HENON = 3 * math.pi / 16  # Plummer radius in Henon units
T_CROSS = 2 * math.sqrt(2)  # crossing time in Henon units
DATA = ROOT.parent / "shared" / "data"
EVRARD_TARGET = 1e-2  # |E - E0| / |W0| (issue 6's criterion at GADGET-2's 1472 particles)


# ============================================================================== registry

@dataclass
class Problem:
    """One entry of the suite. ``sizes[mode]`` is the size the mode runs (a dict for
    ``case``), ``study`` the three sizes of the --full speed-against-error study (the one
    equal to ``sizes["full"]`` reuses the main run), ``study_errors`` the error figures it
    plots; ``scripts`` the analysis scripts it needs (a missing one skips the problem with a
    note); ``needs`` data files (likewise)."""

    name: str
    title: str
    reference: str
    case: object
    sizes: dict
    study: list | None = None
    study_errors: tuple = ()
    study_axis: str = ""
    scripts: tuple = ()
    needs: tuple = ()
    external: bool = False
    notes: tuple = ()
    headline: tuple = ()  # the summary table's error figures (default: study_errors)
    study_targets: dict = field(default_factory=dict)  # error -> documented target (drawn)
    drop_checks: tuple = ()  # an external script's checks that do not apply to these runs


def _cmd(file, overrides, out=None):
    s = f"treesph run problems/{file}"
    if out:
        s += f" --output {out}"
    return s + "".join(f" --set '{o}'" if any(c in o for c in "[] ") else f" --set {o}"
                       for o in overrides)


def _timed(file, overrides, outdir):
    """Run problems/FILE with overrides; wall and CPU time, updates, energy error."""
    t0, c0 = time.perf_counter(), time.process_time()
    summary, snaps = run_problem(PROBLEM_DIR / file, overrides, output_dir=outdir)
    wall_total = time.perf_counter() - t0
    cpu = time.process_time() - c0  # this process, every thread
    return {"summary": summary, "snapshots": snaps, "dir": Path(outdir),
            "n": summary.n_particles, "steps": summary.steps, "updates": summary.force_evals,
            "wall_s": summary.wall_s, "wall_total_s": wall_total, "cpu_s": cpu,
            "updates_per_s": summary.updates_per_s, "energy_error": summary.energy_error,
            "max_energy_error": summary.max_energy_error, "overrides": list(overrides)}


def _stats(run):
    return {k: run[k] for k in ("n", "steps", "updates", "wall_s", "cpu_s", "updates_per_s",
                                "energy_error")}


def _check(name, value, target, passed):
    return {"name": name, "value": value, "target": target, "passed": bool(passed)}


# ----------------------------------------------------------------------------- hydro cases

def _sod_case(size, wd, fig):
    import sod

    ov = [f"ics.params.n={size['n']}"] + size.get("extra", [])
    run = _timed("sod.toml", ov, wd / f"sod_n{size['n']}")
    gas = load_gas(run["snapshots"][-1])
    res = sod.analyse(gas)
    if fig:
        sod.plot(gas, res, fig)
    m = {"L1(rho), binned": res["l1"]["rho"]["binned"],
         "L1(v), binned": res["l1"]["v"]["binned"],
         "L1(P), binned": res["l1"]["P"]["binned"],
         "L1(rho) / kernel floor": res["l1_rho_over_floor"],
         "largest wave position error / h": res["max_abs_dx_over_h"]}
    checks = [_check("largest wave position error / h", res["max_abs_dx_over_h"], "< 1",
                     res["max_abs_dx_over_h"] < 1.0)]
    out = f"output/sod_n{size['n']}"
    last = Path(run["snapshots"][-1]).name
    return {**_stats(run), "metrics": m, "checks": checks,
            "commands": [_cmd("sod.toml", ov, out),
                         f"python analysis/sod.py {out}/{last} --out sod.png"]}


def _sedov_case(size, wd, fig):
    import sedov

    ov = [f"ics.params.n={size['n']}"] + size.get("extra", [])
    run = _timed("sedov.toml", ov, wd / f"sedov_n{size['n']}")
    res = sedov._analyse_path(run["snapshots"][-1])
    if fig:
        sedov.plot([res], fig)
    e = res.get("energy", {}).get("final", run["energy_error"])
    m = {"shock radius error (fit)": res["R_fit_rel_error"],
         "shock radius error (fit) / h": res["R_fit_dx_over_h"],
         "peak density, bins of h/4 (strong shock 4)": res["rho_peak_binned"],
         "L1(rho), binned, r < 1.2 R": res["l1"]["rho"],
         "|energy error|": abs(e)}
    checks = [_check("|shock radius error|", abs(res["R_fit_rel_error"]), "< 0.02",
                     abs(res["R_fit_rel_error"]) < 0.02),
              _check("|energy error|", abs(e), "<= 2e-4 (issue 5)", abs(e) <= 2e-4)]
    out = f"output/sedov_n{size['n']}"
    last = Path(run["snapshots"][-1]).name
    return {**_stats(run), "metrics": m, "checks": checks,
            "commands": [_cmd("sedov.toml", ov, out),
                         f"python analysis/sedov.py {out}/{last} --out sedov.png"]}


def _noh_case(size, wd, fig):
    import noh

    ov = [f"ics.params.n={size['n']}"] + size.get("extra", [])
    run = _timed("noh.toml", ov, wd / f"noh_n{size['n']}")
    res = noh.analyse(load_gas(run["snapshots"][-1]))
    if fig:
        noh.plot(res, fig)
    m = {"post-shock density (exact 64)": res["rho_plateau_median"],
         "|post-shock density error|": abs(res["rho_plateau_rel_error"]),
         "|shock radius error|": abs(res["r_shock_rel_error"]),
         "L1(rho) / 64, binned": res["l1_rho_rel"],
         "core density deficit (wall heating)": res["core_density_deficit"]}
    out = f"output/noh_n{size['n']}"
    last = Path(run["snapshots"][-1]).name
    return {**_stats(run), "metrics": m, "checks": [],
            "commands": [_cmd("noh.toml", ov, out),
                         f"python analysis/noh.py {out}/{last} --out noh.png"]}


def _advection_case(size, wd, fig):
    import advection

    from treesph.ics.hydro import sod_layout

    n, cross = size["n"], size["crossings"]
    rho_hi, rho_lo = 4.0, 1.0
    lay = sod_layout(n, (1.0, 0.125, 0.125), rho_hi, rho_lo, "close_packed")
    L = lay.box[0]
    t_end = float(cross) * L
    ov = [f"ics.params.n={n}", f"timestepping.t_end={t_end!r}", f"output.times=[0.0, {t_end!r}]"]
    run = _timed("advection.toml", ov, wd / f"advection_n{n}")
    r = advection.analyse_run(run["snapshots"][-1], 1.0, lay, rho_hi, rho_lo)
    r0 = advection.analyse_run(run["snapshots"][0], 1.0, lay, rho_hi, rho_lo)
    nb = 2 * (lay.cells_left[0] + lay.cells_right[0])  # particle layers along x
    fine = np.linspace(0, L, 64 * nb, endpoint=False) + 0.5 * L / (64 * nb)

    def cells(t):  # cell averages of the exact profile at time t
        q = advection.exact_rho(fine, t, 1.0, lay.x_interface, L, rho_hi, rho_lo)
        return q.reshape(nb, 64).mean(1)

    # the grid scheme at CFL <= 0.5, its step chosen to land on t_end exactly
    steps = max(1, int(math.ceil(t_end / (0.5 * L / nb))))
    q_mu = advection.muscl_minmod(cells(0.0), t_end * nb / (steps * L), steps)
    q_ex = cells(t_end)
    l1_grid = float(np.mean(np.abs(q_mu - q_ex)) / q_ex.mean())
    # SPH binned into the grid's cells (in the frame x - v t), as analysis/advection.py does
    bm = advection.binned(np.mod(r["_x"] - t_end, L), r["_rho"], L, nb)
    l1_binned = float(np.nanmean(np.abs(bm - cells(0.0))) / q_ex.mean())
    if fig:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        f, ax = plt.subplots(figsize=(8.5, 4.2))
        xs = np.mod(r["_x"] - t_end, L)
        ax.plot(fine, advection.exact_rho(fine, 0, 0, lay.x_interface, L, rho_hi, rho_lo),
                "k-", lw=1, label="exact (translated top-hat)")
        ax.plot(xs, r["_rho"], ".", ms=1.5, color="C0", alpha=0.5,
                label=f"SPH particles (L1 {r['l1']:.3g})")
        xc = np.mod((np.arange(nb) + 0.5) * L / nb - t_end, L)  # in the frame x - v t
        o = np.argsort(xc)
        ax.plot(xc[o], q_mu[o], "-", color="C1", lw=1,
                label=f"grid MUSCL-minmod, {nb} cells (L1 {l1_grid:.3g})")
        ax.set(xlabel="x - v t (mod L)", ylabel="density",
               title=f"top-hat after {cross:g} box crossing(s), {r0['l1']:.3g} at t = 0, "
                     f"N = {run['n']}")
        ax.legend(fontsize=8, loc="center right")
        f.tight_layout()
        save_figure(f, fig)
    m = {"L1(rho) / mean after the crossings": r["l1"],
         "L1(rho) / mean at t = 0 (the SPH sum's smoothing)": r0["l1"],
         "L1(rho) / mean, binned in the grid's cells": l1_binned,
         "grid MUSCL-minmod L1, same resolution": l1_grid,
         "largest edge width (10-90 %) / h": max(r["edge_width_over_h"])}
    return {**_stats(run), "metrics": m, "checks": [
        _check("binned L1(rho) below the MUSCL grid scheme's", l1_binned, f"< {l1_grid:.3g}",
               l1_binned < l1_grid)],
        "commands": [_cmd("advection.toml", ov, f"output/advection_n{n}"),
                     f"python analysis/advection.py --n {n} --crossings {max(1, round(cross))}"
                     " --out advection.png   (moving and resting boxes)"]}


# ----------------------------------------------------------------------------- Evrard

def _evrard_case(size, wd, fig):
    from treesph.diagnostics import read_diagnostics

    n, t_end = size["n"], size["t_end"]
    ov = [f"ics.params.n={n}", f"timestepping.t_end={t_end!r}",
          f"output.times=[0.0, {t_end!r}]"]
    if n != 1472:  # GADGET-2's scaling of its gassphere softening, 0.004 (1472 / N)^(1/3)
        ov.append(f"gravity.softening={0.004 * (1472 / n) ** (1 / 3):.6g}")
    if "eta" in size:
        ov.append(f"timestepping.eta={size['eta']!r}")
    tag = f"evrard_n{n}" + (f"_eta{size['eta']:g}" if "eta" in size else "")
    run = _timed("evrard.toml", ov, wd / tag)
    d = read_diagnostics(run["dir"] / "diagnostics.csv")
    w0 = abs(d["E_potential"][0])
    de = (d["E_total"] - d["E_total"][0]) / w0
    i = int(np.argmax(d["E_thermal"]))
    m = {"|E - E0| / |W0|, end": abs(float(de[-1])),
         "max |E - E0| / |W0|": float(np.max(np.abs(de))),
         "thermal energy peak": float(d["E_thermal"][i]),
         "time of the thermal peak": float(d["time"][i]),
         "t_end": float(d["time"][-1])}
    if fig:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        f, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
        for k, c in (("E_thermal", "C3"), ("E_kinetic", "C2"), ("E_potential", "C0"),
                     ("E_total", "k")):
            a1.plot(d["time"], d[k], color=c, label=k.replace("E_", ""))
        a1.set(xlabel="t  [sqrt(R^3 / G M)]", ylabel="energy  [G M^2 / R]",
               title=f"Evrard collapse, N = {run['n']}")
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3)
        a2.semilogy(d["time"][1:], np.abs(de[1:]) + 1e-12, "k-")
        a2.axhline(EVRARD_TARGET, color="C3", ls="--", lw=0.8, label="criterion 1e-2")
        a2.set(xlabel="t", ylabel="|E(t) - E(0)| / |W(0)|", title="energy conservation")
        a2.legend(fontsize=8)
        a2.grid(alpha=0.3, which="both")
        f.tight_layout()
        save_figure(f, fig)
    checks = [_check("max |E - E0| / |W0|", m["max |E - E0| / |W0|"], f"< {EVRARD_TARGET:g}",
                     m["max |E - E0| / |W0|"] < EVRARD_TARGET)]
    stats = _stats(run)
    stats["energy_error"] = float(de[-1])  # GADGET-2's measure, relative to |W(0)|
    return {**stats, "metrics": m, "checks": checks,
            "commands": [_cmd("evrard.toml", ov, f"output/{tag}"),
                         f"treesph plot-energy output/{tag}"]}


def _evrard_gadget_case(size, wd, fig):
    import evrard

    t_end = size["t_end"]
    ov = [f"timestepping.t_end={t_end!r}", f"output.times=[0.0, {t_end!r}]"]
    run = _timed("evrard_gadget.toml", ov, wd / "evrard_gadget")
    prefix = Path(fig).with_name(Path(fig).stem + "_vs_gadget2") if fig else \
        wd / "evrard_gadget_figs"
    res = evrard.main([str(run["dir"]), "--label", "50k", "--prefix", str(prefix)])
    e = res["energies_t_le_0.75"]["max_abs_diff_over_W0"]
    ec = res["energy_conservation"]
    rs = res["profiles_t0.8"]["shock_radius"]
    m = {f"max |treesph - GADGET-2| / |W0|, {k.replace('E_', '')}, t <= 0.75": v
         for k, v in e.items()}
    m["shock radius at t = 0.8, treesph / GADGET-2 - 1"] = rs["relative_difference"]
    m["treesph |E - E0| / |W0| at t = 0.8 (direct W)"] = abs(ec["treesph_dE_over_W0_t0.8_direct"])
    m["GADGET-2 |E - E0| / |W0| at t = 0.8 (direct W)"] = abs(ec["gadget2_dE_over_W0_t0.8_direct"])
    checks = [_check("treesph's energy error no larger than GADGET-2's (t = 0.8)",
                     m["treesph |E - E0| / |W0| at t = 0.8 (direct W)"],
                     f"<= {m['GADGET-2 |E - E0| / |W0| at t = 0.8 (direct W)']:.2g}",
                     m["treesph |E - E0| / |W0| at t = 0.8 (direct W)"]
                     <= m["GADGET-2 |E - E0| / |W0| at t = 0.8 (direct W)"])]
    figs = [f"{prefix.name}_energy.png", f"{prefix.name}_profiles.png"]
    notes = [f"analysis/evrard.py's numbers: [figures/{prefix.name}.json]"
             f"(figures/{prefix.name}.json); the shock zoom: "
             f"[figures/{prefix.name}_shock.png](figures/{prefix.name}_shock.png)."]
    return {**_stats(run), "metrics": m, "checks": checks, "figures": figs, "notes": notes,
            "commands": [_cmd("evrard_gadget.toml", ov, "output/evrard_t08"),
                         "python analysis/evrard.py output/evrard_t08 --prefix evrard"]}


# ----------------------------------------------------------------------------- N-body

def _nbody_run(cfg, folder):
    """Run a config dict; the snapshots' positions and velocities in output order."""
    from treesph import read_snapshot
    from treesph.config import load_config
    from treesph.diagnostics import read_diagnostics
    from treesph.simulation import Simulation

    t0, c0 = time.perf_counter(), time.process_time()
    sim = Simulation.from_config(load_config(cfg), output_dir=folder)
    summary = sim.run()
    cpu = time.process_time() - c0
    times, pos, vel = [], [], []
    for k in range(len(sim.output_times)):
        s = read_snapshot(Path(folder) / f"snapshot_{k:03d}.hdf5")
        times.append(s.time)
        pos.append(np.asarray(s.halo.raw("Coordinates")))
        vel.append(np.asarray(s.halo.raw("Velocities")))
    run = {"n": summary.n_particles, "steps": summary.steps, "updates": summary.force_evals,
           "wall_s": summary.wall_s, "wall_total_s": time.perf_counter() - t0, "cpu_s": cpu,
           "updates_per_s": summary.updates_per_s, "energy_error": summary.energy_error}
    return np.array(times), np.array(pos), np.array(vel), \
        read_diagnostics(Path(folder) / "diagnostics.csv"), run


_REF_CACHE: dict = {}


def _kepler_case(size, wd, fig):
    from treesph.ics import make_ics
    from treesph.nbody import run_rebound

    n_orb, eta = size["orbits"], size.get("eta", 0.025)
    over = [f"timestepping.t_end={n_orb * P_BIN!r}", f"output.interval={P_BIN / 32!r}",
            f"timestepping.eta={eta!r}"]
    c0 = time.process_time()
    summary, snaps = run_problem(PROBLEM_DIR / "kepler.toml", over,
                                 output_dir=wd / f"kepler_eta{eta:g}")
    cpu = time.process_time() - c0
    from treesph import read_snapshot
    from treesph.diagnostics import read_diagnostics

    ss = [read_snapshot(p) for p in snaps]
    times = np.array([s.time for s in ss])
    pos = np.array([np.asarray(s.halo.raw("Coordinates")) for s in ss])
    diag = read_diagnostics(Path(snaps[0]).parent / "diagnostics.csv")
    key = ("kepler", n_orb)
    if key not in _REF_CACHE:
        ics = make_ics("kepler", {"m1": 1.0, "m2": 1.0, "a": 1.0, "e": 0.9})
        _REF_CACHE[key] = run_rebound(ics, times, softening=0.0, integrator="ias15")
    ref = _REF_CACHE[key]
    rel_ref = ref.pos[:, 1] - ref.pos[:, 0]
    err = np.linalg.norm((pos[:, 1] - pos[:, 0]) - rel_ref, axis=1)
    dE = np.abs(np.asarray(diag["dE_rel"], float))
    m = {"max |r - r_IAS15| / a (relative orbit)": float(err.max()),
         "max |dE / E|": float(dE.max()),
         "|dE / E| at the end": float(abs(summary.energy_error)),
         "IAS15 max |dE / E|": float(np.abs(ref.energy / -0.5 - 1).max()),
         "orbits": n_orb, "eta": eta}
    if fig:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        f, (a1, a2, a3) = plt.subplots(1, 3, figsize=(13.5, 4.0))
        a1.plot(rel_ref[:, 0], rel_ref[:, 1], "k-", lw=2.5, alpha=0.4,
                label="IAS15 (at the same times)")
        a1.plot(pos[:, 1, 0] - pos[:, 0, 0], pos[:, 1, 1] - pos[:, 0, 1], "o", ms=2.5,
                color="C0", label="treesph (snapshots)")
        a1.set(xlabel="x2 - x1", ylabel="y2 - y1", title="relative orbit, e = 0.9",
               aspect="equal")
        a1.legend(fontsize=8)
        a2.semilogy(times[1:] / P_BIN, err[1:], "C0.-")
        a2.set(xlabel="t / P", ylabel="|r - r_IAS15| / a", title="deviation from rebound IAS15")
        a2.grid(alpha=0.3, which="both")
        a3.semilogy(diag["time"][1:] / P_BIN, np.maximum(dE[1:], 1e-17), "C0-", lw=0.8,
                    label="treesph (synchronised times)")
        a3.set(xlabel="t / P", ylabel="|dE / E|", title=f"energy error, eta = {eta:g}")
        a3.grid(alpha=0.3, which="both")
        a3.legend(fontsize=8)
        f.tight_layout()
        save_figure(f, fig)
    run = {"n": summary.n_particles, "steps": summary.steps, "updates": summary.force_evals,
           "wall_s": summary.wall_s, "cpu_s": cpu, "updates_per_s": summary.updates_per_s,
           "energy_error": summary.energy_error}
    return {**run, "metrics": m, "checks": [],
            "commands": [_cmd("kepler.toml", over, "output/kepler_v"),
                         "python analysis/compare_rebound.py   (block and fixed steps, "
                         "with the Plummer sphere)"]}


def _plummer_case(size, wd, fig):
    from treesph.ics import make_ics
    from treesph.nbody import lagrangian_radii, lagrangian_sigma, run_rebound

    n, n_cross, eta = size["n"], size["crossings"], size.get("eta", 0.025)
    eps, seed = 0.05, 1
    times = [k * T_CROSS / 8 for k in range(int(round(8 * n_cross)) + 1)]
    cfg = {"run": {"seed": seed},
           "ics": {"type": "plummer", "params": {"n": n, "a": A_HENON}},
           "gravity": {"method": "direct", "kernel": "plummer", "softening": eps},
           "timestepping": {"mode": "block", "t_end": times[-1], "dt_max": T_CROSS / 32,
                            "eta": eta},
           "output": {"times": times}}
    t, pos, vel, diag, run = _nbody_run(cfg, wd / f"plummer_n{n}_eta{eta:g}")
    key = ("plummer", n, n_cross)
    if key not in _REF_CACHE:
        ics = make_ics("plummer", {"n": n, "a": A_HENON, "softening": eps}, seed=seed)
        ref = run_rebound(ics, times, softening=eps, integrator="ias15", ias15_epsilon=1e-4)
        _REF_CACHE[key] = (ics, ref)
    ics, ref = _REF_CACHE[key]
    q = (0.1, 0.5, 0.9)
    sigma_v = float(np.sqrt(np.mean(np.sum(ics.vel ** 2, axis=1)) / 3))
    dx = np.median(np.linalg.norm(pos - ref.pos, axis=2), axis=1) / A_HENON
    dv = np.median(np.linalg.norm(vel - ref.vel, axis=2), axis=1) / sigma_v
    radii = np.array([lagrangian_radii(x, ics.mass, q) for x in pos])
    rr = np.array([lagrangian_radii(x, ics.mass, q) for x in ref.pos])
    rs = np.array([lagrangian_sigma(x, ics.mass, q) for x in ref.pos])
    dev = float(np.max(np.abs(radii - rr) / (math.sqrt(2) * rs)))
    i1 = min(8, len(times) - 1)  # one crossing time (or the end)
    dE = np.abs(np.asarray(diag["dE_rel"], float))
    dE_ref = np.abs(ref.energy / ref.energy[0] - 1)
    m = {f"median |dx| / a at t = {times[i1] / T_CROSS:g} t_cross": float(dx[i1]),
         f"median |dv| / sigma at t = {times[i1] / T_CROSS:g} t_cross": float(dv[i1]),
         f"median |dx| / a at t = {times[-1] / T_CROSS:g} t_cross (chaos)": float(dx[-1]),
         "max Lagrangian radius difference / (sqrt 2 sigma)": dev,
         "max |dE / E|": float(dE.max()), "IAS15 max |dE / E|": float(dE_ref.max()),
         "eta": eta}
    if fig:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        tt = np.asarray(times) / T_CROSS
        f, (a1, a2, a3) = plt.subplots(1, 3, figsize=(13.5, 4.0))
        a1.semilogy(tt[1:], dx[1:], "C0.-", label="median |dx| / a")
        a1.semilogy(tt[1:], dv[1:], "C1.-", label="median |dv| / sigma")
        a1.set(xlabel="t / t_cross", ylabel="deviation from IAS15",
               title=f"Plummer N = {n}: per-particle deviations")
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3, which="both")
        a2.semilogy(diag["time"][1:] / T_CROSS, np.maximum(dE[1:], 1e-17), "C0-",
                    label=f"treesph (eta = {eta:g})")
        a2.semilogy(tt[1:], np.maximum(dE_ref[1:], 1e-17), "k-", label="rebound IAS15")
        a2.set(xlabel="t / t_cross", ylabel="|dE / E| (softened energy)", title="energy error")
        a2.legend(fontsize=8)
        a2.grid(alpha=0.3, which="both")
        for j in range(3):
            a3.plot(tt, rr[:, j], "k", lw=2, label="IAS15" if j == 0 else None)
            a3.plot(tt, radii[:, j], "C0", lw=1, label="treesph" if j == 0 else None)
            a3.fill_between(tt, rr[:, j] - 3 * math.sqrt(2) * rs[:, j],
                            rr[:, j] + 3 * math.sqrt(2) * rs[:, j], color="0.85")
        a3.set(xlabel="t / t_cross", ylabel="r", yscale="log",
               title="Lagrangian radii 10/50/90 %\n(grey: IAS15 +- 3 sqrt(2) sigma)")
        a3.legend(fontsize=8)
        f.tight_layout()
        save_figure(f, fig)
    checks = [_check("Lagrangian radii within 3 sqrt(2) sigma of IAS15's", dev, "< 3",
                     dev < 3.0)]
    return {**run, "metrics": m, "checks": checks,
            "commands": ["python analysis/compare_rebound.py   (N = 1000, 5 t_cross, block and "
                         "fixed steps, with the Kepler binary)"]}


# ----------------------------------------------------------------------------- external

def _json_numbers(data):
    """Error figures and checks from an analysis script's JSON: top-level numbers, numbers one
    level down (``a.b``), the largest |x| of a list of numbers (``max |a|``), and booleans
    as checks (a dict named "requirement"/"checks", or any ``*_ok``/``pass`` flag)."""
    def num(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    metrics, checks = {}, []
    # set-up and bookkeeping, not error figures
    skip = {"n_particles", "steps", "force_evals", "wall_s", "setup", "params", "parameters",
            "run", "edges", "interior", "snapshot_times", "times"}
    errorish = ("err", "dev", "change", "diff", "l1", "drift")
    for k, v in data.items():
        if k in skip or k.startswith("_"):
            continue
        if num(v):
            metrics[k] = v
        elif isinstance(v, list) and v and all(num(x) for x in v):
            if any(w in k.lower() for w in errorish):  # a time series of an error: its worst
                metrics[f"max |{k}|"] = max(abs(x) for x in v)
        elif isinstance(v, dict):
            for kk, vv in v.items():
                if isinstance(vv, bool):
                    checks.append(_check(f"{k}.{kk}", vv, "true", vv))
                elif num(vv):
                    metrics[f"{k}.{kk}"] = vv
        elif isinstance(v, bool):
            checks.append(_check(k, v, "true", v))
    return metrics, checks


def _external_case(name, args_by_mode):
    """A problem whose analysis script is someone else's: its ``validate_entry`` if it has
    one, else ``python analysis/NAME.py --out FIGURE ARGS`` (ARGS per mode, from the
    registry) and the numbers of the JSON it writes beside FIGURE."""
    def case(size, wd, fig):
        import json

        path = HERE / f"{name}.py"
        mode = size["mode"]
        spec = importlib.util.spec_from_file_location(f"_validate_{name}", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        wd.mkdir(parents=True, exist_ok=True)
        if hasattr(mod, "validate_entry"):
            t0, c0 = time.perf_counter(), time.process_time()
            res = dict(mod.validate_entry(mode, wd, fig))
            res.setdefault("wall_s", time.perf_counter() - t0)
            res.setdefault("cpu_s", time.process_time() - c0)
            res.setdefault("metrics", {})
            res.setdefault("checks", [])
            res.setdefault("commands", [f"python analysis/{name}.py"])
            return res
        extra = args_by_mode.get(mode)
        if extra is None:
            raise _Skip(f"analysis/{name}.py defines no validate_entry(mode, workdir, figure) "
                        f"and the registry gives it no command for --{mode}")
        args = ["--out", str(fig), "--workdir", str(wd / "run")] + list(extra)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, str(path)] + args, capture_output=True, text=True,
                           cwd=str(ROOT))
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or ["(no message)"])[-1]
            raise RuntimeError(f"analysis/{name}.py exited with {r.returncode}: {last}")
        js = Path(fig).with_suffix(".json")
        notes = []
        data = {}
        if js.is_file():
            data = json.loads(js.read_text())
            kept = js.with_name(js.stem + "_script.json")
            os.replace(js, kept)  # the row's own JSON takes this name
            notes.append(f"{name}.py's own numbers: [figures/{kept.name}](figures/{kept.name}).")
        else:
            notes.append(f"analysis/{name}.py wrote no {js.name}")
        metrics, checks = _json_numbers(data)
        n, steps, upd = data.get("n_particles"), data.get("steps"), data.get("force_evals")
        sim_wall = data.get("wall_s") or wall
        shown = [a if not any(c in a for c in "[] ") else f"'{a}'" for a in args
                 if a not in (str(fig), str(wd / "run"))]
        shown = [a for a in shown if a not in ("--out", "--workdir")]
        return {"n": n, "steps": steps, "updates": upd, "wall_s": sim_wall,
                "updates_per_s": upd / sim_wall if upd and sim_wall else None,
                "metrics": metrics, "checks": checks,
                "commands": [" ".join(["python", f"analysis/{name}.py"] + shown +
                                      [f"--out {name}.png"])], "notes": notes}
    return case



def _zeldovich_case(size, wd, fig):
    import zeldovich

    n, a_end = size["n"], size["a_end"]
    ov = [f"ics.params.n={n}", f"gravity.softening={64000.0 / n / 30:.6g}",
          f"timestepping.t_end={a_end}", f"output.times=[0.009900990099009901, {a_end}]",
          "output.checkpoint_interval_s=0"]
    out = wd / f"zeldovich_n{n}"
    run = _timed("zeldovich.toml", ov, out)
    res, _g, _ex = zeldovich.compare(run["snapshots"][-1], box=64000.0, n=n, a_caustic=0.5,
                                     T_init=100.0, a_init=1.0 / 101.0, hubble0=0.1,
                                     gamma=5.0 / 3.0)
    if fig:
        zeldovich.main([str(out), "--json", str(wd / f"zeldovich_n{n}.json"), "--png",
                        str(fig)])
    m = {"position error rms / spacing": res["x_rms_spacing"],
         "position error max / spacing": res["x_max_spacing"],
         "velocity error rms / amplitude": res["v_rms_rel"],
         "median |drho / rho|": res["rho_median_abs_rel"],
         "median |du / u|": res.get("u_median_abs_rel", math.nan)}
    od = f"output/zeldovich_n{n}"
    return {**_stats(run), "metrics": m, "checks": [],
            "commands": [_cmd("zeldovich.toml", ov, od),
                         f"python analysis/zeldovich.py {od}"]}


class _Skip(Exception):
    """A problem that cannot run in this mode (reported as skipped, not failed)."""


# ----------------------------------------------------------------------------- the suite

def _sizes(smoke, quick, full):
    return {"smoke": smoke, "quick": quick, "full": full}


PROBLEMS = [
    Problem("sod", "Sod shock tube (3D, gamma = 5/3)",
            "the exact Riemann solution of the periodic tube (treesph.exact.riemann_periodic)",
            _sod_case,
            _sizes({"n": 8, "extra": ["timestepping.t_end=0.03", "output.times=[0.0, 0.03]"]},
                   {"n": 8}, {"n": 12}),
            study=[{"n": 8}, {"n": 12}, {"n": 16}], study_axis="lattice cells n",
            study_errors=("L1(rho), binned", "largest wave position error / h"),
            study_targets={"largest wave position error / h": 1.0},
            scripts=("sod.py",)),
    Problem("sedov", "Sedov-Taylor blast wave",
            "the Sedov-Taylor similarity solution (treesph.exact.sedov)", _sedov_case,
            _sizes({"n": 8, "extra": ["timestepping.t_end=0.01", "timestepping.dt_max=0.01",
                                      "output.times=[0.01]"]},
                   {"n": 12, "extra": ["timestepping.t_end=0.05", "timestepping.dt_max=0.05",
                                       "output.times=[0.05]"]},
                   {"n": 24}),
            study=[{"n": 12}, {"n": 16}, {"n": 24}], study_axis="lattice cells n",
            study_errors=("shock radius error (fit)", "L1(rho), binned, r < 1.2 R"),
            study_targets={"shock radius error (fit)": 0.02},
            scripts=("sedov.py",)),
    Problem("noh", "Noh implosion (3D)", "Noh's exact solution (treesph.exact.noh)", _noh_case,
            _sizes({"n": 12, "extra": ["timestepping.t_end=0.3", "output.times=[0.3]"]},
                   {"n": 20}, {"n": 32}),
            study=[{"n": 16}, {"n": 24}, {"n": 32}], study_axis="cells across the diameter n",
            study_errors=("|post-shock density error|", "|shock radius error|"),
            scripts=("noh.py",)),
    Problem("advection", "advection of a top-hat in pressure equilibrium",
            "the initial top-hat translated by v t (exact), and a MUSCL grid scheme",
            _advection_case,
            _sizes({"n": 4, "crossings": 0.1}, {"n": 4, "crossings": 1},
                   {"n": 8, "crossings": 2}),
            study=[{"n": 4, "crossings": 2}, {"n": 6, "crossings": 2}, {"n": 8, "crossings": 2}],
            study_axis="close-packed cells across n",
            study_errors=("L1(rho) / mean after the crossings",),
            scripts=("advection.py",),
            notes=("--full carries the top-hat through 2 box crossings (problems/advection.toml "
                   "goes to 10, ~300 s per run: `python analysis/advection.py`, "
                   "docs/hydro_validation.md); the resting box (Galilean invariance) is "
                   "analysis/advection.py's.",)),
    Problem("evrard", "Evrard collapse at GADGET-2's size (1472 particles)",
            "energy conservation, |E - E0| / |W0| < 1e-2 (GADGET-2's measure; its 50k curve "
            "is not a reference at 1472 particles: see evrard_gadget)", _evrard_case,
            _sizes({"n": 400, "t_end": 0.1}, {"n": 1472, "t_end": 0.8},
                   {"n": 1472, "t_end": 3.0}),
            study=[{"n": 1472, "t_end": 3.0}, {"n": 1472, "t_end": 3.0, "eta": 0.025},
                   {"n": 1472, "t_end": 3.0, "eta": 0.0125}],
            study_axis="timestep accuracy eta (0.05 = GADGET-2's)",
            study_errors=("max |E - E0| / |W0|",),
            study_targets={"max |E - E0| / |W0|": EVRARD_TARGET}),
    Problem("evrard_gadget", "Evrard collapse from GADGET-2's 50 000-particle IC",
            "GADGET-2's energy curve (t <= 0.75) and its snapshot at t = 0.8 "
            "(../shared/data)", _evrard_gadget_case,
            _sizes(None, None, {"t_end": 0.8}), scripts=("evrard.py",),
            needs=("evrard50k_littleendian.dat", "gadget2_evrard50k_energy.csv",
                   "gadget2_evrard50k_snapshot_t0.8.dat"),
            notes=("One initial condition (GADGET-2's), so no resolution study; the "
                   "time-resolution study of the collapse is the evrard problem's. "
                   "Details: [evrard.md](evrard.md).",)),
    Problem("kepler", "eccentric binary, e = 0.9 (block timesteps)",
            "rebound's IAS15 integration of the same initial conditions", _kepler_case,
            _sizes({"orbits": 0.5}, {"orbits": 2}, {"orbits": 5}),
            study=[{"orbits": 1, "eta": 0.1}, {"orbits": 1}, {"orbits": 1, "eta": 0.00625}],
            study_axis="timestep accuracy eta, one orbit",
            study_errors=("max |r - r_IAS15| / a (relative orbit)", "max |dE / E|")),
    Problem("plummer", "Plummer sphere, direct N-body (Henon units)",
            "rebound's IAS15 integration of the same particles (epsilon 1e-4)", _plummer_case,
            _sizes({"n": 64, "crossings": 0.5}, {"n": 200, "crossings": 2},
                   {"n": 1000, "crossings": 5}),
            study=[{"n": 1000, "crossings": 5, "eta": 0.1}, {"n": 1000, "crossings": 5},
                   {"n": 1000, "crossings": 5, "eta": 0.00625}],
            study_axis="timestep accuracy eta",
            study_errors=("median |dx| / a at t = 1 t_cross", "max |dE / E|"),
            notes=("Per-particle deviations grow exponentially (the N-body system's chaos), "
                   "so they measure the integrator only over the first crossing time; "
                   "later, the Lagrangian radii are the comparison.",)),
    Problem("disc", "accretion disc about a point mass (locally isothermal)",
            "the initial surface-density profile and angular-momentum conservation "
            "(analysis/disc.py)",
            _external_case("disc", {
                "smoke": ["--run", "--set", "ics.params.n=500", "--set",
                          "timestepping.t_end=1.0", "--set", "output.times=[0.0, 1.0]"],
                "quick": ["--run", "--set", "ics.params.n=2000", "--set",
                          "hydro.alpha_visc=0.1", "--set", "timestepping.t_end=24.83647066449025",
                          "--set", "output.times=[0.0, 24.83647066449025]"],
                "full": ["--run", "--set", "ics.params.n=10000", "--set",
                         "hydro.alpha_visc=0.1", "--set", "timestepping.t_end=49.6729413289805",
                         "--set", "output.times=[0.0, 24.83647066449025, 49.6729413289805]"]}),
            _sizes({"mode": "smoke"}, {"mode": "quick"}, {"mode": "full"}),
            scripts=("disc.py",), external=True,
            headline=("max |sigma_max_rel_dev_interior|", "Lz_max_rel_change"),
            drop_checks=("requirement.at_least_20_orbits", "requirement.pass"),
            notes=("The report's disc runs are short (two orbits at R_out in --full), so "
                   "analysis/disc.py's '20 orbits' requirement and its overall verdict are "
                   "left out; its Sigma (within 10 % away from the edges) and L_z (1e-4) "
                   "checks are kept. The requirement's own run is problems/disc.toml "
                   "(docs/disc.md).",)),
    Problem("ring", "viscous spreading ring (locally isothermal, disc viscosity)",
            "the 1D viscous evolution with the predicted nu (analysis/ring.py)",
            _external_case("ring", {
                "smoke": ["--run", "--set", "ics.params.n=500", "--set",
                          "timestepping.t_end=1.0", "--set", "output.times=[0.0, 0.5, 1.0]"],
                "quick": ["--run", "--set", "ics.params.n=2000", "--set",
                          "timestepping.t_end=6.0", "--set", "output.times=[0.0, 3.0, 6.0]"],
                "full": ["--run", "--set", "ics.params.n=10000", "--set",
                         "timestepping.t_end=12.0", "--set", "output.times=[0.0, 6.0, 12.0]"]}),
            _sizes({"mode": "smoke"}, {"mode": "quick"}, {"mode": "full"}),
            scripts=("ring.py",), external=True,
            headline=("max |l1_predicted_nu|", "nu_fit_factor"),
            notes=("--full runs 10 000 particles to t = 12; problems/ring.toml's own run "
                   "(20 000 to t = 30, ~10 min) is analysis/ring.py's.",)),
    Problem("zeldovich", "Zel'dovich pancake (comoving, EdS, TreePM + SPH)",
            "the exact Zel'dovich solution before the caustic (treesph.exact.zeldovich)",
            _zeldovich_case,
            _sizes({"n": 8, "a_end": 0.05}, {"n": 16, "a_end": 0.4}, {"n": 32, "a_end": 0.4}),
            study=[{"n": 8, "a_end": 0.4}, {"n": 16, "a_end": 0.4}, {"n": 32, "a_end": 0.4}],
            study_axis="gas particles per side n",
            study_errors=("position error rms / spacing", "velocity error rms / amplitude",
                          "median |drho / rho|"),
            scripts=("zeldovich.py",),
            notes=("Runs stop at z = 1.5 (before the caustic at z = 1); the post-caustic "
                   "shocks and the 64^3 run are docs/cosmology.md's. Position errors are in "
                   "units of the spacing, which halves from one size to the next: in absolute "
                   "terms they fall (docs/cosmology.md).",)),
]

BY_NAME = {p.name: p for p in PROBLEMS}


# ============================================================================== running

def _skip_reason(p: Problem, mode: str, scripts_dir: Path, data_dir: Path):
    for s in p.scripts:
        if not (scripts_dir / s).is_file():
            return f"analysis/{s} is not there (yet): skipped"
    for f in p.needs:
        if not (data_dir / f).is_file():
            return f"the reference data {data_dir / f} is not there: skipped"
    if p.sizes.get(mode) is None:
        return f"run with --full only (too long for --{mode})"
    return None


def _speed_figure(p: Problem, points, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errs = [e for e in p.study_errors if any(e in pt["errors"] for pt in points)]
    fig, axes = plt.subplots(1, len(errs), figsize=(5.6 * len(errs), 4.3), squeeze=False)
    for ax, e in zip(axes[0], errs):
        pts = [pt for pt in points if pt["errors"].get(e) is not None]
        w = [pt["wall_s"] for pt in pts]
        c = [pt["cpu_s"] for pt in pts]
        y = [abs(pt["errors"][e]) for pt in pts]
        ax.loglog(w, y, "o-", color="C0", label="wall time")
        ax.loglog(c, y, "s--", mfc="none", color="C0", lw=0.8, label="CPU time (all threads)")
        for xw, yy, pt in zip(w, y, pts):
            ax.annotate(pt["label"], (xw, yy), fontsize=7, xytext=(4, 4),
                        textcoords="offset points")
        if e in p.study_targets:
            ax.axhline(p.study_targets[e], color="C3", ls="--", lw=0.8,
                       label=f"target {p.study_targets[e]:g}")
        from matplotlib.ticker import NullFormatter

        ax.xaxis.set_minor_formatter(NullFormatter())  # 2x10^0, 3x10^0, ... overlap
        ax.set_xlabel("time of the run [s]")
        ax.set_ylabel(e if e.startswith("|") or e.startswith("max |") else f"|{e}|")
        ax.margins(x=0.2, y=0.1)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{p.name}: speed against error ({p.study_axis})", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def _label(p: Problem, size, n):
    if "eta" in size or p.study_axis.startswith("timestep"):
        return f"eta={size.get('eta', 0.05 if p.name == 'evrard' else 0.025):g}"
    return f"n={size.get('n')}, N={n}"


def _run_problem(p: Problem, mode: str, wd: Path, figs: Path):
    fig = figs / f"validation_{mode}_{p.name}.png"
    if mode == "full" and p.study and not p.external:  # load the compiled kernels, untimed
        if p.sizes.get("smoke") is not None:
            p.case(p.sizes["smoke"], wd / "warmup", None)
    size = p.sizes[mode]
    res = p.case(size, wd, fig)
    res.setdefault("figures", [fig.name] if fig.is_file() else [])
    res["size"] = size
    if mode == "full" and p.study:
        points = []
        for s in p.study:
            r = res if s == size else p.case(s, wd, None)
            points.append({"label": _label(p, s, r.get("n")), "size": s, "n": r.get("n"),
                           "steps": r.get("steps"), "wall_s": r["wall_s"],
                           "cpu_s": r.get("cpu_s", math.nan),
                           "updates_per_s": r.get("updates_per_s"),
                           "errors": {e: r["metrics"].get(e) for e in p.study_errors}})
            print(f"  study {points[-1]['label']}: {points[-1]['wall_s']:.1f} s, "
                  + ", ".join(f"{k} {v:.3g}" for k, v in points[-1]["errors"].items()
                              if v is not None), flush=True)
        res["study"] = points
    if res.get("study"):
        sp = figs / f"validation_{mode}_{p.name}_speed.png"
        _speed_figure(p, res["study"], sp)
        res["speed_figure"] = sp.name
    return res


def validate(mode: str = "quick", output=None, problems=None, workdir=None,
             keep_others: bool = False, report_only: bool = False) -> Path:
    """Run the suite in ``mode`` ("smoke", "quick" or "full"), write the report and return
    its path. ``problems``: a subset of names (default all). With ``keep_others`` the report
    also lists the other problems' results of an earlier run of the same mode (their JSON
    files in OUTPUT/figures), so that one problem can be rerun alone. A problem that crashes
    is reported and, after the report is written, raised as a RuntimeError. ``report_only``
    runs nothing: the report and the speed figures are rebuilt from the JSON files."""
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    names = [] if report_only else list(problems or BY_NAME)
    keep_others = keep_others or report_only
    bad = [n for n in (problems or []) if n not in BY_NAME]
    if bad:
        raise ValueError(f"problems: unknown {bad}; the suite is {list(BY_NAME)}")
    if output is None:
        output = ROOT / ("docs" if mode != "smoke" else "output/validation_smoke")
    out = Path(output)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    import numba

    machine = {"cores": os.cpu_count(), "numba_threads": int(numba.config.NUMBA_NUM_THREADS),
               "load_start": list(os.getloadavg())}
    t_start = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        wd = Path(workdir) if workdir else Path(tmp)
        for name in names:
            p = BY_NAME[name]
            reason = _skip_reason(p, mode, HERE, DATA)
            if reason:
                print(f"{name}: {reason}", flush=True)
                rows.append({"problem": name, "title": p.title, "skipped": reason})
                continue
            print(f"{name}: running ({mode}) ...", flush=True)
            t0 = time.perf_counter()
            load0 = os.getloadavg()[0]
            try:
                res = _run_problem(p, mode, wd / name, figs)
            except _Skip as exc:
                print(f"{name}: {exc}: skipped", flush=True)
                rows.append({"problem": name, "title": p.title, "skipped": f"{exc}: skipped"})
                continue
            except Exception as exc:  # noqa: BLE001 - one problem's failure is reported
                traceback.print_exc()
                rows.append({"problem": name, "title": p.title,
                             "error": " ".join(f"{type(exc).__name__}: {exc}".split())})
                continue
            res.update(problem=name, title=p.title, reference=p.reference,
                       total_s=time.perf_counter() - t0, load=[load0, os.getloadavg()[0]],
                       notes=list(p.notes) + list(res.get("notes", [])))
            rows.append(res)
            write_json(figs / f"validation_{mode}_{name}.json", res)
            print(f"{name}: {time.perf_counter() - t0:.0f} s; "
                  + "; ".join(f"{k} = {_fmt(v)}" for k, v in res["metrics"].items()),
                  flush=True)
    machine["load_end"] = list(os.getloadavg())
    total = time.perf_counter() - t_start
    if keep_others:  # the earlier results of the problems not run now, in registry order
        import json

        have = {r["problem"]: r for r in rows}
        for p in PROBLEMS:
            js = figs / f"validation_{mode}_{p.name}.json"
            if p.name in have:
                continue
            if js.is_file():
                old = json.loads(js.read_text())
                if not report_only:
                    old.setdefault("notes", []).append(
                        "From an earlier run of this report (`--keep-others`).")
                if old.get("study"):  # redrawn: the figure follows the plotting code
                    _speed_figure(p, old["study"], figs / old["speed_figure"])
                have[p.name] = old
                total += float(old.get("total_s") or 0.0)
                for i, key in ((0, "load_start"), (1, "load_end")):
                    if old.get("load"):
                        machine[key][0] = max(machine[key][0], old["load"][i])
            else:
                reason = _skip_reason(p, mode, HERE, DATA) or \
                    f"not run for this report (`treesph validate --{mode} --problems {p.name}`)"
                have[p.name] = {"problem": p.name, "title": p.title, "skipped": reason}
        rows = [have[p.name] for p in PROBLEMS if p.name in have]
        summary = figs / f"validation_{mode}.json"
        if report_only and summary.is_file():  # the run's own header numbers
            prev = json.loads(summary.read_text())
            machine, total = prev.get("machine", machine), prev.get("total_s", total)
    write_json(figs / f"validation_{mode}.json",
               {"mode": mode, "total_s": total, "machine": machine, "rows": rows})
    path = out / f"validation{'' if mode == 'full' else '_' + mode}.md"
    _write_report(path, mode, rows, total, machine)
    print(f"wrote {path} ({total:.0f} s)")
    failed = [r["problem"] for r in rows if "error" in r]
    if failed:
        raise RuntimeError(f"validate: {len(failed)} problem(s) failed to run ({', '.join(failed)}"
                           f"); {path} says why")
    return path


# ============================================================================== the report

def _fmt(v):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.3g}"
    return str(v)


def _cell(text) -> str:
    """Text for a Markdown table cell: a bare | would end the cell."""
    return str(text).replace("|", "\\|")


def _main_error(r):
    p = BY_NAME[r["problem"]]
    keys = [k for k in (p.headline or p.study_errors) if k in r["metrics"]] or \
        list(r["metrics"])[:1]
    return "; ".join(f"{k} = {_fmt(r['metrics'][k])}" for k in keys)


def _checks(r):
    drop = BY_NAME[r["problem"]].drop_checks
    return [c for c in r.get("checks", []) if c["name"] not in drop]


def _write_report(path: Path, mode: str, rows, total, machine):
    flag = f"--{mode}"
    lines = [f"# Validation report ({mode})", "",
             f"Written by `treesph validate {flag}` (`python analysis/validate.py {flag}`) on "
             f"{time.strftime('%Y-%m-%d')} in {total / 60:.1f} minutes, on a machine with "
             f"{machine['cores']} cores ({machine['numba_threads']} Numba threads), shared "
             f"with other work: load average {machine['load_start'][0]:.1f} at the start, "
             f"{machine['load_end'][0]:.1f} at the end (each problem's in its JSON), so wall "
             "times are noisy; CPU times "
             "(this process, all threads) are given beside them. Each problem is run as its "
             "command says and compared with its reference; a check is a documented target "
             "(pass/fail). The energy error is (E(t_end) - E(0)) / |E(0)| (for Evrard GADGET-2's "
             "measure, relative to |W(0)|); updates are particle force evaluations. Definitions of the hydro error figures: "
             "[hydro_validation.md](hydro_validation.md); the Evrard comparison: "
             "[evrard.md](evrard.md).", ""]
    if mode == "quick":
        lines += ["Quick runs are small: the timings include loading the compiled kernels, "
                  "and the errors are those of coarse resolutions. `--full` gives the "
                  "published numbers: [validation.md](validation.md).", ""]
    lines += ["| problem | reference | N | steps | wall (s) | CPU (s) | updates / s | "
              "energy error | main error figures | checks |",
              "|---|---|---:|---:|---:|---:|---:|---:|---|---|"]
    for r in rows:
        if "skipped" in r or "error" in r:
            lines.append(f"| {r['problem']} | — | | | | | | | | "
                         f"{'skipped' if 'skipped' in r else '**failed to run**'} |")
            continue
        checks = _checks(r)
        ck = ", ".join(("pass" if c["passed"] else "**FAIL**") for c in checks) or "—"
        lines.append(
            f"| [{r['problem']}](#{r['problem']}) | {_cell(r['reference'].split(' (')[0])} | "
            f"{_fmt(r.get('n'))} | {_fmt(r.get('steps'))} | {_fmt(r.get('wall_s'))} | "
            f"{_fmt(r.get('cpu_s'))} | {_fmt(r.get('updates_per_s'))} | "
            f"{_fmt(r.get('energy_error'))} | {_cell(_main_error(r))} | {ck} |")
    lines.append("")
    for r in rows:
        lines += [f"## {r['problem']}", "", f"**{r['title']}**", ""]
        if "skipped" in r:
            lines += [f"Not run: {r['skipped']}.", ""]
            continue
        if "error" in r:
            lines += [f"Failed to run: `{r['error']}`", ""]
            continue
        lines += [f"Reference: {r['reference']}.", ""]
        lines += [f"N = {_fmt(r.get('n'))}, {_fmt(r.get('steps'))} steps, "
                  f"{_fmt(r.get('updates'))} particle updates in {_fmt(r.get('wall_s'))} s "
                  f"wall ({_fmt(r.get('cpu_s'))} s CPU): {_fmt(r.get('updates_per_s'))} "
                  "updates per second; energy error (end) "
                  f"{_fmt(r.get('energy_error'))}.", "",
                  "| error figure | value |", "|---|---:|"]
        for k, v in r["metrics"].items():
            lines.append(f"| {_cell(k)} | {_fmt(v)} |")
        lines.append("")
        if _checks(r):
            lines += ["| check | value | target | |", "|---|---:|---|---|"]
            for c in _checks(r):
                lines.append(f"| {_cell(c['name'])} | {_fmt(c['value'])} | {_cell(c['target'])} | "
                             f"{'pass' if c['passed'] else '**FAIL**'} |")
            lines.append("")
        lines += ["Reproduce:", "", "```"]
        lines += list(r.get("commands", []))
        lines += [f"treesph validate {flag} --problems {r['problem']}", "```", ""]
        for f in r.get("figures", []):
            lines += [f"![{r['problem']}](figures/{f})", ""]
        if r.get("study"):
            lines += [f"Speed against error, three resolutions ({BY_NAME[r['problem']].study_axis}"
                      "):", "", "| run | N | steps | wall (s) | CPU (s) | updates / s | "
                      + " | ".join(_cell(e) for e in BY_NAME[r["problem"]].study_errors) + " |",
                      "|---|---:|---:|---:|---:|---:|" + "---:|" * len(
                          BY_NAME[r["problem"]].study_errors)]
            for pt in r["study"]:
                lines.append(f"| {pt['label']} | {_fmt(pt['n'])} | {_fmt(pt['steps'])} | "
                             f"{_fmt(pt['wall_s'])} | {_fmt(pt['cpu_s'])} | "
                             f"{_fmt(pt['updates_per_s'])} | "
                             + " | ".join(_fmt(pt["errors"].get(e))
                                          for e in BY_NAME[r["problem"]].study_errors) + " |")
            lines += ["", f"![{r['problem']} speed against error](figures/{r['speed_figure']})",
                      ""]
        for n in r.get("notes", []):
            lines += [f"Note: {n}", ""]
    path.write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--smoke", action="store_true", help="tiny runs (CI)")
    g.add_argument("--quick", action="store_true", help="small runs (default)")
    g.add_argument("--full", action="store_true", help="the published report")
    ap.add_argument("--output", help="report folder (default docs/)")
    ap.add_argument("--problems", nargs="+", choices=list(BY_NAME), help="a subset")
    ap.add_argument("--workdir", help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--keep-others", action="store_true",
                    help="list the other problems' results of an earlier run in the report")
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: rebuild the report and speed figures from the JSON")
    a = ap.parse_args(argv)
    mode = "full" if a.full else "smoke" if a.smoke else "quick"
    try:
        validate(mode, a.output, a.problems, a.workdir, a.keep_others, a.report_only)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
