"""An accretion disc that survives: Sigma(R, t), L_z(t) and the viscosity's alpha_SS.

``python analysis/disc.py RUN_DIR [--out PNG]`` reads the snapshots ``RUN_DIR/snapshot_*.hdf5``
and ``RUN_DIR/diagnostics.csv`` of a problems/disc.toml run (ICs ``disc``, locally isothermal
EOS, ``point_mass`` external potential) and measures:

- Sigma(R) in annuli (mass / area) at every snapshot, against the initial power law
  Sigma_0 (R / R_in)^-p (M_disc within [R_in, R_out]), and its largest relative deviation
  over the interior bins, R_in + e <= R <= R_out - e with e = ``--edge`` (default 0.2) times
  R_out - R_in: the edges spread by pressure and viscosity and are left out, as the
  requirement says;
- the total angular momentum L_z(t) from diagnostics.csv (every synchronised row; the
  snapshots' sum m (x v_y - y v_x) agrees), as |L_z(t) / L_z(0) - 1|;
- per annulus at every snapshot: the random motions (mass-weighted rms of v_R and v_z, in units
  of c_s at the end: SPH force noise drives them, and they spread the disc), <h> (mean over its
  particles: the mass-weighted mean over the
  column, which is what the vertically integrated viscous stress averages), the scale height
  H = c_s / Omega (c_s from the EOS, Omega of the softened point mass at the midplane), the
  measured thickness sqrt(<z^2>) / H, and the predicted Shakura-Sunyaev alpha of the
  disc-form viscosity, alpha_SS = alpha_visc <h> / (20 H)
  (treesph.hydro.module.alpha_ss; Lodato & Price 2010 with Monaghan's h = our h/2);
- the issue's requirement: Sigma within 10 % of the initial profile away from the edges, and
  L_z conserved to 1e-4, over at least 20 orbits at R_out (orbits counted as t / P(R_out),
  P = 2 pi sqrt((R^2 + eps^2)^(3/2) / (G M)), the softened midplane period); printed as PASS or
  FAIL, with the numbers written to a JSON beside the figure;
- speed: wall seconds (diagnostics.csv's last wall_s), orbits at R_out per wall-hour.

``--run`` runs problems/disc.toml first (``--set`` overrides as on the command line, e.g.
``--set ics.params.n=10000 --set hydro.alpha_visc=0.1``) and keeps its outputs in ``--workdir``.

    python analysis/disc.py output/disc10k --out docs/figures/disc_evolution.png
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _hydro_common import (  # noqa: E402
    FIGURES,
    PROBLEMS,
    cli,
    load_gas,
    run_problem,
    save_figure,
    write_json,
)

from treesph.diagnostics import read_diagnostics  # noqa: E402
from treesph.hydro.module import alpha_ss  # noqa: E402

SIGMA_TOL = 0.10  # the requirement: Sigma within 10 % of its initial profile (interior)
LZ_TOL = 1e-4  # the requirement: L_z conserved to 1e-4
ORBITS_REQUIRED = 20  # ... over at least 20 orbits at R_out
EDGE = 0.2  # interior: [R_in + EDGE (R_out - R_in), R_out - EDGE (R_out - R_in)]
VISC_FACTORS = (1.0, 1.6)  # nu of the linear calibration, and the ~1.6x the SPH ring measured
NBINS = 24  # annuli over [R_in, R_out] (plus the same width outside, to show the edges)


# ---------------------------------------------------------------------------------------------
# parameters of a run


def _p(params: dict, key: str, default=None):
    """An echoed parameter ("None" strings and missing keys give ``default``)."""
    v = params.get(key, None)
    if v is None or (isinstance(v, str) and v == "None"):
        return default
    return v.tolist() if isinstance(v, np.ndarray) else v


def _num(params: dict, key: str, default=None) -> float:
    v = _p(params, key, default)
    if v is None:
        raise ValueError(f"the snapshot's Parameters do not give {key!r}")
    if isinstance(v, str):
        raise ValueError(f"{key} = {v!r}: give the disc parameters as plain numbers in code "
                         f"units (the analysis reads them from the snapshot's Parameters)")
    return float(v)


def disc_setup(params: dict, ics_type: str = "disc") -> dict:
    """Central mass, softening, EOS and profile of a ``disc`` or ``ring`` run, with the
    consistency checks between [ics.params], [hydro] and [external] (ValueError naming the
    keys if they differ)."""
    import inspect

    from treesph.ics.disc import disc, ring

    gen = {"disc": disc, "ring": ring}[ics_type]
    if _p(params, "ics.type") != ics_type:
        raise ValueError(f"not a {ics_type!r} run: ics.type = {_p(params, 'ics.type')!r}")
    defaults = {k: v.default for k, v in inspect.signature(gen).parameters.items()
                if v.default is not inspect._empty}

    def ic(name):
        return _p(params, f"ics.params.{name}", defaults.get(name))

    if _p(params, "hydro.eos") != "locally_isothermal":
        raise ValueError(f"hydro.eos = {_p(params, 'hydro.eos')!r}: the disc analysis needs "
                         "'locally_isothermal'")
    if _p(params, "external.type") != "point_mass":
        raise ValueError(f"external.type = {_p(params, 'external.type')!r}: the disc "
                         "analysis needs 'point_mass'")
    pairs = (("cs0", "hydro.sound_speed"), ("R0", "hydro.R0"), ("q", "hydro.q"),
             ("M", "external.mass"), ("softening", "external.softening"))
    s = {}
    for icname, key in pairs:
        a = ic(icname)
        b = _num(params, key, 0.0 if key == "external.softening" else None)
        if isinstance(a, str):
            raise ValueError(f"ics.params.{icname} = {a!r}: give it as a plain number")
        if not math.isclose(float(a), b, rel_tol=1e-12, abs_tol=1e-300):
            raise ValueError(f"ics.params.{icname} = {a!r} differs from {key} = {b!r}: the "
                             f"ICs' equilibrium assumed the first; set them equal")
        s[icname] = float(a)
    G = _p(params, "units.G", 1.0)
    s["G"] = float(G)
    s["alpha_visc"] = _num(params, "hydro.alpha_visc", 0.8)
    s["switch"] = _p(params, "hydro.viscosity_switch", "balsara")
    for k in defaults:
        if k not in s and k not in ("G", "seed", "kernel", "n_ngb"):
            v = ic(k)
            s[k] = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
    s["n"] = int(s["n"])
    return s


def sound_speed(R, s):
    return s["cs0"] * (np.asarray(R) / s["R0"]) ** (-s["q"])


def omega_mid(R, s):
    """Omega of a circular orbit at the midplane of the softened point mass."""
    R = np.asarray(R, dtype=np.float64)
    return np.sqrt(s["G"] * s["M"] / (R * R + s["softening"] ** 2) ** 1.5)


def scale_height(R, s):
    return sound_speed(R, s) / omega_mid(R, s)


def period(R, s):
    return 2.0 * math.pi / float(omega_mid(R, s))


# ---------------------------------------------------------------------------------------------
# measurements


def annuli(gas, edges) -> dict:
    """Per annulus (``edges`` in R): Sigma = mass / area, the particle count, <h>, <z^2>^1/2
    and the mass-weighted R."""
    x, y, z = gas["pos"].T
    R = np.hypot(x, y)
    m = gas["mass"]
    idx = np.digitize(R, edges) - 1
    nb = edges.size - 1
    ok = (idx >= 0) & (idx < nb)
    cnt = np.bincount(idx[ok], minlength=nb).astype(float)
    mass = np.bincount(idx[ok], weights=m[ok], minlength=nb)
    area = math.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        hmean = np.bincount(idx[ok], weights=(m * gas["h"])[ok], minlength=nb) / mass
        zrms = np.sqrt(np.bincount(idx[ok], weights=(m * z * z)[ok], minlength=nb) / mass)
        zmean = np.bincount(idx[ok], weights=(m * z)[ok], minlength=nb) / mass
        Rm = np.bincount(idx[ok], weights=(m * R)[ok], minlength=nb) / mass
        vx, vy, vz = gas["vel"].T
        vR = (x * vx + y * vy) / np.where(R > 0, R, 1.0)
        vRrms = np.sqrt(np.bincount(idx[ok], weights=(m * vR * vR)[ok], minlength=nb) / mass)
        vzrms = np.sqrt(np.bincount(idx[ok], weights=(m * vz * vz)[ok], minlength=nb) / mass)
    Rc = 0.5 * (edges[1:] + edges[:-1])
    Rm = np.where(cnt > 0, Rm, Rc)
    return {"edges": edges, "R": Rc, "R_mass": Rm, "sigma": mass / area, "count": cnt,
            "h_mean": hmean, "z_rms": zrms, "z_mean": zmean, "vR_rms": vRrms, "vz_rms": vzrms}


def sigma_initial(R, s):
    """The ICs' Sigma(R) of a ``disc``: Sigma_0 (R / R_in)^-p inside [R_in, R_out] (times the
    rounded edges' tanh steps with ``edge_width`` > 0), 0 outside (treesph.ics.disc.disc_sigma
    with the run's parameters)."""
    from treesph.ics.disc import disc_sigma

    keys = ("M_disc", "R_in", "R_out", "p", "cs0", "R0", "q", "M", "softening", "G")
    return disc_sigma(R, edge_width=float(s.get("edge_width") or 0.0),
                      **{k: float(s[k]) for k in keys})


def _bin_average_initial(edges, s, k=64):
    """The initial Sigma averaged over each annulus (area-weighted), for a fair comparison."""
    out = np.empty(edges.size - 1)
    for i in range(edges.size - 1):
        r = np.linspace(edges[i], edges[i + 1], k + 1)
        r = 0.5 * (r[1:] + r[:-1])
        w = r
        out[i] = np.sum(sigma_initial(r, s) * w) / np.sum(w)
    return out


def viscous_reference(res, factor: float = 1.0, cells: int = 1600) -> dict:
    """Sigma(R, t) that the calibrated viscosity alone would give from the initial profile:
    the thin-disc diffusion equation (Lynden-Bell & Pringle 1974; treesph.exact.ring's
    Crank-Nicolson solver, zero torque at R = 0, zero flux at 3 R_out) with
    nu(R) = factor alpha_SS(R) c_s(R) H(R), alpha_SS from the first snapshot's <h> per
    annulus (clamped beyond the disc), averaged over the analysis annuli like the initial
    profile. This is the change the physics of the problem asks for: the edges spread
    viscously even in an exact solution, so a deviation from the initial profile that
    matches it is not a numerical error. ``factor`` = 1 is the linear calibration; the SPH
    ring measured ~1.6 times it (docs/disc.md)."""
    from treesph.exact.ring import evolve_viscous, sqrt_grid

    s = res["setup"]
    rows = res["_rows"]
    a0 = rows[0]["alpha_ss"]
    if a0 is None:
        raise ValueError("viscous_reference needs the disc-form viscosity (alpha_SS)")
    R = rows[0]["annuli"]["R"]
    ok = (rows[0]["annuli"]["count"] > 0) & np.isfinite(a0)
    Ra, aa = R[ok], a0[ok]

    def nu(r):
        return factor * np.interp(r, Ra, aa) * sound_speed(r, s) * scale_height(r, s)

    edges = sqrt_grid(0.0, 3.0 * s["R_out"], cells)
    times = [float(t) for t in res["snapshot_times"]]
    sol = evolve_viscous(edges, lambda r: sigma_initial(r, s), nu, times[1:])
    bins = res["edges"]
    out = [res["_sig_ref"]]
    k = 64
    for j in range(len(times) - 1):
        avg = np.empty(bins.size - 1)
        for i in range(bins.size - 1):
            r = np.linspace(bins[i], bins[i + 1], k + 1)
            r = 0.5 * (r[1:] + r[:-1])
            avg[i] = np.sum(np.interp(r, sol.R, sol.sigma[j]) * r) / np.sum(r)
        out.append(avg)
    inner = res["_inner"]
    sig0 = res["_sig_ref"]
    with np.errstate(invalid="ignore", divide="ignore"):
        phys = [float(np.nanmax(np.abs(v[inner] / sig0[inner] - 1.0))) for v in out]
        sph = [float(np.nanmax(np.abs(r["annuli"]["sigma"][inner] / v[inner] - 1.0)))
               for r, v in zip(rows, out)]
    return {"factor": factor, "sigma": out, "viscous_change_interior": phys,
            "sph_vs_viscous_interior": sph}


def snapshots_of(run_dir) -> list[str]:
    run_dir = os.fspath(run_dir)
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"run folder {run_dir!r} does not exist")
    snaps = sorted(glob.glob(os.path.join(run_dir, "snapshot_*.hdf5")))
    if len(snaps) < 2:
        raise ValueError(f"{run_dir}: needs at least two snapshots (the initial one and a later "
                         f"one), found {len(snaps)}")
    return snaps


def lz_of(gas) -> float:
    p, v, m = gas["pos"], gas["vel"], gas["mass"]
    return float(np.sum(m * (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0])))


def analyse(run_dir, edge: float = EDGE, nbins: int = NBINS) -> dict:
    """Every measurement of the module docstring for one run folder."""
    snaps = snapshots_of(run_dir)
    gases = [load_gas(f) for f in snaps]
    s = disc_setup(gases[0].params, "disc")
    if gases[0].time != 0.0:
        raise ValueError(f"{snaps[0]}: the first snapshot is at t = {gases[0].time}, not 0")
    Ri, Ro = s["R_in"], s["R_out"]
    w = (Ro - Ri) / nbins
    nout = int(math.ceil(0.25 * (Ro - Ri) / w))
    edges = Ri + w * np.arange(-min(nout, int(Ri / w) - 1), nbins + nout + 1)
    lo, hi = Ri + edge * (Ro - Ri), Ro - edge * (Ro - Ri)
    Rc = 0.5 * (edges[1:] + edges[:-1])
    inner = (edges[:-1] >= lo - 1e-12) & (edges[1:] <= hi + 1e-12)
    sig_ref = _bin_average_initial(edges, s)
    H = scale_height(Rc, s)
    P_out = period(Ro, s)
    rows = []
    for g in gases:
        a = annuli(g, edges)
        with np.errstate(invalid="ignore", divide="ignore"):
            dev = a["sigma"] / sig_ref - 1.0
        a_ss = alpha_ss(s["alpha_visc"], a["h_mean"], H) if s["switch"] == "disc" else None
        rows.append({"time": g.time, "orbits_out": g.time / P_out, "annuli": a, "dev": dev,
                     "alpha_ss": a_ss, "Lz": lz_of(g), "path": g.path})
    sig0 = rows[0]["annuli"]["sigma"]
    for r in rows:
        with np.errstate(invalid="ignore", divide="ignore"):
            r["dev0"] = r["annuli"]["sigma"] / sig0 - 1.0
        r["max_dev"] = float(np.nanmax(np.abs(r["dev"][inner])))
        r["max_dev0"] = float(np.nanmax(np.abs(r["dev0"][inner])))
    diag_path = Path(run_dir) / "diagnostics.csv"
    if not diag_path.exists():
        raise FileNotFoundError(f"{diag_path} does not exist (the L_z check needs it)")
    d = read_diagnostics(diag_path)
    lz = d["L_z"]
    lz_rel = lz / lz[0] - 1.0
    t_end = float(d["time"][-1])
    wall = float(d["wall_s"][-1])
    orbits = t_end / P_out
    final = rows[-1]
    res = {
        "run": str(run_dir), "n_particles": int(gases[0]["mass"].size),
        "setup": {k: v for k, v in s.items()},
        "P_out": P_out, "t_end": t_end, "orbits_at_R_out": orbits,
        "interior": [lo, hi], "edges": edges,
        "sigma_max_rel_dev_interior": [r["max_dev"] for r in rows],
        "sigma_max_rel_dev_vs_snapshot0": [r["max_dev0"] for r in rows],
        "snapshot_times": [r["time"] for r in rows],
        "Lz_max_rel_change": float(np.max(np.abs(lz_rel))),
        "Lz_final_rel_change": float(lz_rel[-1]),
        "Lz_snapshots_rel_change": [r["Lz"] / rows[0]["Lz"] - 1.0 for r in rows],
        "wall_s": wall, "orbits_per_wall_hour": orbits / (wall / 3600.0) if wall > 0 else None,
        "force_evals": int(d["force_evals"][-1]), "steps": int(d["step"][-1]),
        "alpha_ss_final": {"R": Rc[inner], "alpha_ss": final["alpha_ss"][inner]
                           if final["alpha_ss"] is not None else None,
                           "h_over_H": final["annuli"]["h_mean"][inner] / H[inner],
                           "z_rms_over_H": final["annuli"]["z_rms"][inner] / H[inner],
                           "vR_rms_over_cs": final["annuli"]["vR_rms"][inner]
                           / sound_speed(Rc[inner], s),
                           "vz_rms_over_cs": final["annuli"]["vz_rms"][inner]
                           / sound_speed(Rc[inner], s)},
        "alpha_ss_initial": {"alpha_ss": rows[0]["alpha_ss"][inner]
                             if rows[0]["alpha_ss"] is not None else None,
                             "h_over_H": rows[0]["annuli"]["h_mean"][inner] / H[inner],
                             "z_rms_over_H": rows[0]["annuli"]["z_rms"][inner] / H[inner]},
    }
    sig_ok = max(r["max_dev"] for r in rows) <= SIGMA_TOL
    lz_ok = res["Lz_max_rel_change"] <= LZ_TOL
    long_ok = orbits >= ORBITS_REQUIRED * (1.0 - 1e-9)
    res["requirement"] = {"sigma_within_10pc": bool(sig_ok), "Lz_within_1e-4": bool(lz_ok),
                          "at_least_20_orbits": bool(long_ok),
                          "pass": bool(sig_ok and lz_ok and long_ok)}
    res["_rows"], res["_diag"], res["_sig_ref"], res["_H"] = rows, d, sig_ref, H
    res["_inner"] = inner
    if s["switch"] == "disc" and s["alpha_visc"] > 0:
        res["_visc"] = [viscous_reference(res, f) for f in VISC_FACTORS]
        res["viscous_reference"] = [{k: v for k, v in vr.items() if k != "sigma"}
                                    for vr in res["_visc"]]
    return res


def _print(res) -> None:
    s = res["setup"]
    print(f"{res['run']}: N = {res['n_particles']}, R = {s['R_in']:g}..{s['R_out']:g}, "
          f"alpha_visc = {s['alpha_visc']:g} ({s['switch']}), t = {res['t_end']:.6g} = "
          f"{res['orbits_at_R_out']:.2f} orbits at R_out (P = {res['P_out']:.4g})")
    lo, hi = res["interior"]
    print(f"  Sigma: largest |Sigma / Sigma_initial - 1| over {lo:.3g} <= R <= {hi:.3g} "
          f"(annuli of {res['edges'][1] - res['edges'][0]:.3g}):")
    for t, d, d0 in zip(res["snapshot_times"], res["sigma_max_rel_dev_interior"],
                        res["sigma_max_rel_dev_vs_snapshot0"]):
        print(f"    t = {t:9.4g} ({t / res['P_out']:5.2f} orbits): {d:.4f} against the "
              f"profile, {d0:.4f} against snapshot 0")
    for vr in res.get("viscous_reference", []):
        print(f"  viscous spreading alone (1D, nu = {vr['factor']:g} x the calibration): "
              f"largest |Sigma_visc / Sigma_initial - 1| there "
              + ", ".join(f"{d:.4f}" for d in vr["viscous_change_interior"][1:])
              + "; SPH against it "
              + ", ".join(f"{d:.4f}" for d in vr["sph_vs_viscous_interior"][1:]))
    print(f"  L_z: max |L_z(t)/L_z(0) - 1| = {res['Lz_max_rel_change']:.3e} (final "
          f"{res['Lz_final_rel_change']:+.3e}; diagnostics rows)")
    a0, a1 = res["alpha_ss_initial"], res["alpha_ss_final"]
    if a1["alpha_ss"] is not None:
        print(f"  alpha_SS = alpha_visc <h> / (20 H) over the interior: t = 0: "
              f"{np.nanmin(a0['alpha_ss']):.4f} .. {np.nanmax(a0['alpha_ss']):.4f} "
              f"(<h>/H {np.nanmin(a0['h_over_H']):.2f} .. {np.nanmax(a0['h_over_H']):.2f}); "
              f"end: {np.nanmin(a1['alpha_ss']):.4f} .. {np.nanmax(a1['alpha_ss']):.4f} "
              f"(<h>/H {np.nanmin(a1['h_over_H']):.2f} .. {np.nanmax(a1['h_over_H']):.2f})")
    print(f"  random motions at the end (mass-weighted rms over the interior annuli): v_R "
          f"{np.nanmin(a1['vR_rms_over_cs']):.2f} .. {np.nanmax(a1['vR_rms_over_cs']):.2f} c_s, "
          f"v_z {np.nanmin(a1['vz_rms_over_cs']):.2f} .. {np.nanmax(a1['vz_rms_over_cs']):.2f} "
          f"c_s")
    print(f"  thickness sqrt(<z^2>)/H: t = 0 {np.nanmin(a0['z_rms_over_H']):.3f} .. "
          f"{np.nanmax(a0['z_rms_over_H']):.3f}; end {np.nanmin(a1['z_rms_over_H']):.3f} .. "
          f"{np.nanmax(a1['z_rms_over_H']):.3f}")
    if res["orbits_per_wall_hour"]:
        print(f"  speed: {res['wall_s']:.0f} s wall, {res['steps']} steps, "
              f"{res['force_evals']} particle updates, {res['orbits_per_wall_hour']:.3g} "
              f"orbits at R_out per wall-hour")
    q = res["requirement"]
    print(f"  requirement (Sigma within {SIGMA_TOL:.0%} away from the edges, L_z to "
          f"{LZ_TOL:g}, >= {ORBITS_REQUIRED} orbits at R_out): "
          f"{'PASS' if q['pass'] else 'FAIL'} (Sigma {'ok' if q['sigma_within_10pc'] else 'no'}"
          f", L_z {'ok' if q['Lz_within_1e-4'] else 'no'}, orbits "
          f"{'ok' if q['at_least_20_orbits'] else 'no'})")


def plot(res, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = res["_rows"]
    s = res["setup"]
    fig, axes = plt.subplots(2, 2, figsize=(11.5, 8.5))
    lo, hi = res["interior"]
    R = rows[0]["annuli"]["R"]
    Rf = np.linspace(res["edges"][0], res["edges"][-1], 600)
    ax = axes[0, 0]
    ax.plot(Rf, sigma_initial(Rf, s), "k-", lw=1, label="initial profile")
    cmap = plt.get_cmap("viridis")
    for j, r in enumerate(rows):
        ax.plot(R, r["annuli"]["sigma"], ".-", ms=3, lw=0.8, color=cmap(j / max(1, len(rows) - 1)),
                label=f"t = {r['time']:.4g} ({r['orbits_out']:.1f} orbits)")
    ax.axvspan(res["edges"][0], lo, color="0.9")
    ax.axvspan(hi, res["edges"][-1], color="0.9")
    ax.set_xlabel("R")
    ax.set_ylabel(r"$\Sigma(R)$")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title(f"surface density (N = {res['n_particles']}; grey: edges, not checked)",
                 fontsize=9)
    ax = axes[0, 1]
    for j, r in enumerate(rows[1:], 1):
        ax.plot(R, r["dev"], ".-", ms=3, lw=0.8, color=cmap(j / max(1, len(rows) - 1)),
                label=f"{r['orbits_out']:.1f} orbits: max {r['max_dev']:.3f}")
    for vr in res.get("_visc", [])[:1]:
        for j, v in enumerate(vr["sigma"][1:], 1):
            with np.errstate(invalid="ignore", divide="ignore"):
                ax.plot(R, v / res["_sig_ref"] - 1.0, ":", lw=1.0,
                        color=cmap(j / max(1, len(rows) - 1)))
        ax.plot([], [], "k:", lw=1.0, label="viscous spreading alone (1D, calibrated nu)")
    ax.axhspan(-SIGMA_TOL, SIGMA_TOL, color="C2", alpha=0.1, label="±10 %")
    ax.axvspan(res["edges"][0], lo, color="0.9")
    ax.axvspan(hi, res["edges"][-1], color="0.9")
    ax.set_ylim(-0.4, 0.4)
    ax.set_xlabel("R")
    ax.set_ylabel(r"$\Sigma / \Sigma_{\rm initial} - 1$")
    ax.legend(fontsize=7)
    ax.set_title("relative change of Sigma (annulus averages)", fontsize=9)
    ax = axes[1, 0]
    d = res["_diag"]
    rel = np.abs(d["L_z"] / d["L_z"][0] - 1.0)
    ax.semilogy(d["time"][1:] / res["P_out"], rel[1:] + 1e-17, ".-", ms=2, lw=0.7)
    ax.axhline(LZ_TOL, color="k", ls="--", lw=0.8, label="1e-4 (requirement)")
    ax.set_xlabel("orbits at R_out")
    ax.set_ylabel(r"$|L_z(t)/L_z(0) - 1|$")
    ax.legend(fontsize=8)
    ax.set_title(f"total angular momentum (diagnostics.csv): max {res['Lz_max_rel_change']:.2e}",
                 fontsize=9)
    ax = axes[1, 1]
    H = res["_H"]
    for j in (0, len(rows) - 1):
        r = rows[j]
        if r["alpha_ss"] is not None:
            ax.plot(R, r["alpha_ss"], "o-" if j == 0 else "s-", ms=3, lw=0.8,
                    color=cmap(j / max(1, len(rows) - 1)),
                    label=rf"$\alpha_{{SS}}$ = $\alpha_{{AV}}\langle h\rangle/(20H)$, "
                          f"t = {r['time']:.4g}")
    ax.set_xlabel("R")
    ax.set_ylabel(r"$\alpha_{SS}$")
    ax.axvspan(res["edges"][0], lo, color="0.9")
    ax.axvspan(hi, res["edges"][-1], color="0.9")
    # <h>/H and the thickness <z^2>^1/2 / H on a secondary axis: alpha_SS = alpha_visc
    # <h> / (20 H) is <h>/H scaled, so one curve reads on both axes
    k = s["alpha_visc"] / 20.0 if s["alpha_visc"] > 0 else 1.0
    sec = ax.secondary_yaxis("right", functions=(lambda a: a / k, lambda x: x * k))
    sec.set_ylabel(r"$\langle h\rangle/H$;  dashed: $\langle z^2\rangle^{1/2}/H$")
    for j in (0, len(rows) - 1):
        r = rows[j]
        ax.plot(R, k * r["annuli"]["z_rms"] / H, "--", lw=0.8,
                color=cmap(j / max(1, len(rows) - 1)))
    inner = res["_inner"]
    top = max(np.nanmax(r["annuli"]["h_mean"][inner] / H[inner]) for r in (rows[0], rows[-1]))
    ax.set_ylim(0.0, 1.6 * k * top)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"viscosity: alpha_visc = {s['alpha_visc']:g}, disc form", fontsize=9)
    q = res["requirement"]
    fig.suptitle(f"disc, R = {s['R_in']:g}..{s['R_out']:g}, p = {s['p']:g}, q = {s['q']:g}, "
                 f"{res['orbits_at_R_out']:.1f} orbits at R_out: requirement "
                 f"{'PASS' if q['pass'] else 'FAIL'}")
    fig.tight_layout()
    save_figure(fig, path)


def _public(res):
    return {k: v for k, v in res.items() if not k.startswith("_")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", nargs="?", help="output folder of a problems/disc.toml run")
    ap.add_argument("--out", help="figure (PNG; default docs/figures/disc_evolution.png); the "
                    "JSON goes beside it")
    ap.add_argument("--edge", type=float, default=EDGE,
                    help="fraction of R_out - R_in left out at each edge (default 0.2)")
    ap.add_argument("--run", action="store_true", help="run problems/disc.toml first")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="overrides for --run (as treesph run --set)")
    ap.add_argument("--workdir", help="--run's output folder (default output/disc_analysis)")
    args = ap.parse_args(argv)
    if not 0 <= args.edge < 0.5:
        raise ValueError(f"--edge = {args.edge!r}: expected 0 <= edge < 0.5")
    out = Path(args.out or FIGURES / "disc_evolution.png")
    run_dir = args.run_dir
    if args.run:
        run_dir = args.workdir or "output/disc_analysis"
        t0 = time.process_time()
        summary, _ = run_problem(PROBLEMS / "disc.toml", list(args.set), run_dir)
        print(f"ran problems/disc.toml: {summary.wall_s:.0f} s wall, "
              f"{time.process_time() - t0:.0f} s CPU")
    if not run_dir:
        ap.error("give a RUN_DIR or --run")
    res = analyse(run_dir, edge=args.edge)
    _print(res)
    plot(res, out)
    write_json(out.with_suffix(".json"), _public(res))
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(cli(main))
