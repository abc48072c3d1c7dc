"""The viscous spreading ring: SPH Sigma(R, t) against the 1D viscous evolution; measured nu.

``python analysis/ring.py RUN_DIR [--out PNG]`` reads the snapshots of a problems/ring.toml run
(ICs ``ring``, locally isothermal EOS, ``point_mass`` potential, disc-form viscosity) and:

- bins Sigma(R) = mass / annulus area at every snapshot (bins of ``--bin``, default 0.02 R_0);
- predicts the kinematic viscosity of the disc-form SPH viscosity from the calibration,
  nu(R, t) = alpha_SS c_s H = alpha_visc c_s(R) <h>(R, t) / 20 (Lodato & Price 2010 with
  Monaghan's h = our h / 2; treesph.hydro.module.alpha_ss), with <h> the mean
  smoothing length of the particles in each annulus at each snapshot (linear in t between
  snapshots; bins without particles take the nearest annulus' value);
- solves the 1D viscous diffusion equation (treesph.exact.ring.evolve_viscous) with that
  nu(R, t) from the ICs' own initial profile (the constant-nu solution at tau0), and compares
  it with the SPH Sigma at every later snapshot: the relative L1 error
  sum_b |Sigma_SPH - Sigma_1D| A_b / sum_b Sigma_1D A_b (A_b the annulus area);
- fits the measured viscosity as a constant factor: nu_meas(R, t) = f nu_pred(R, t), f minimising
  the summed squared Sigma differences over the snapshots after the first, and reports
  f = measured / predicted with the L1 error at the fitted f;
- for reference, fits the constant-nu Green's function (tau = tau0 + 12 nu_c t / R_0^2) and
  reports nu_c against nu_pred at R_0.

Figure: Sigma(R, t) (SPH, 1D with nu_pred, 1D with f nu_pred, the constant-nu fit) and the
predicted nu(R) and alpha_SS(R); JSON beside it.

``--solver`` instead checks the 1D solver against the constant-nu Green's function (tau0 = 0.02
to 0.05, 0.1, 0.2; 200 .. 1600 cells) and plots the profiles and the L1 error's convergence.

    python analysis/ring.py output/ring --out docs/figures/ring_spreading.png
    python analysis/ring.py --solver --out docs/figures/ring_solver.png
"""

from __future__ import annotations

import argparse
import math
import sys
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
from disc import annuli, disc_setup, scale_height, snapshots_of, sound_speed  # noqa: E402

from treesph.exact.ring import evolve_viscous, ring_sigma, sqrt_grid  # noqa: E402
from treesph.hydro.module import alpha_ss  # noqa: E402

BIN = 0.02  # annulus width in units of R_0
GRID = 800  # cells of the 1D solver (uniform in R^1/2 on [0, 3 R_0]; L1 error vs the exact
# solution ~7e-5 at this resolution, tests/test_disc.py)
R_MAX = 3.0  # outer edge of the 1D grid in R_0 (zero flux; Sigma there is ~1e-30 of the peak)


def _nu_interpolator(times, Rb, nub, grid_R):
    """nu(R, t) on the grid's cells: linear in t between the snapshots' annulus values, each
    snapshot's annuli interpolated (constant beyond the outermost valid ones) in R."""
    table = []
    for nu in nub:
        ok = np.isfinite(nu) & (nu > 0)
        table.append(np.interp(grid_R, Rb[ok], nu[ok]))
    table = np.array(table)
    times = np.asarray(times, dtype=np.float64)

    def nu_at(R, t):
        if t <= times[0]:
            return table[0]
        if t >= times[-1]:
            return table[-1]
        k = int(np.searchsorted(times, t) - 1)
        w = (t - times[k]) / (times[k + 1] - times[k])
        return (1.0 - w) * table[k] + w * table[k + 1]

    return nu_at


def _binned(sol_sigma, sol_edges, edges):
    """Annulus averages (over ``edges``) of a 1D solution given on cells ``sol_edges``:
    mass-conserving, by the cumulative mass."""
    cell_mass = sol_sigma * math.pi * (sol_edges[1:] ** 2 - sol_edges[:-1] ** 2)
    cum = np.concatenate([[0.0], np.cumsum(cell_mass)])
    # cumulative mass at the bin edges: linear in R^2 (uniform Sigma) within each cell
    x = sol_edges ** 2
    m_e = np.interp(edges ** 2, x, cum)
    return np.diff(m_e) / (math.pi * np.diff(edges ** 2))


def _l1(s_sph, s_1d, edges):
    A = math.pi * np.diff(edges ** 2)
    return float(np.sum(np.abs(s_sph - s_1d) * A) / np.sum(s_1d * A))


def analyse(run_dir, bin_width: float = BIN) -> dict:
    from scipy.optimize import minimize_scalar

    snaps = snapshots_of(run_dir)
    gases = [load_gas(f) for f in snaps]
    s = disc_setup(gases[0].params, "ring")
    if s["switch"] != "disc":
        raise ValueError(f"hydro.viscosity_switch = {s['switch']!r}: the ring test measures "
                         "the disc-form viscosity ('disc')")
    if s["profile"] != "green":
        raise ValueError(f"ics.params.profile = {s['profile']!r}: the comparison starts from "
                         "the constant-nu solution ('green')")
    R0r, tau0, mring = s["R_ring"], s["tau0"], s["M_ring"]
    times = np.array([g.time for g in gases])
    if times[0] != 0.0:
        raise ValueError(f"{snaps[0]}: the first snapshot is at t = {times[0]}, not 0")
    w = bin_width * R0r
    edges = np.arange(max(w, R0r - 0.8 * R0r), R0r + 0.8 * R0r + 0.5 * w, w)
    Rb = 0.5 * (edges[1:] + edges[:-1])
    ann = [annuli(g, edges) for g in gases]
    sig = np.array([a["sigma"] for a in ann])
    H = scale_height(Rb, s)
    cs = sound_speed(Rb, s)
    hbar = np.array([a["h_mean"] for a in ann])
    nu_pred = s["alpha_visc"] * cs[None, :] * hbar / 20.0
    a_ss = alpha_ss(s["alpha_visc"], hbar, H[None, :])
    grid = sqrt_grid(0.0, R_MAX * R0r, GRID)
    xg = np.sqrt(grid)
    Rg = (0.5 * (xg[1:] + xg[:-1])) ** 2
    nu_fn = _nu_interpolator(times, Rb, nu_pred, Rg)

    def solve(f):
        sol = evolve_viscous(grid, lambda R: ring_sigma(R, tau0, m=mring, R0=R0r),
                             lambda R, t: f * nu_fn(R, t), times, dt=times[-1] / 600)
        return np.array([_binned(sol.sigma[k], grid, edges) for k in range(times.size)])

    pred = solve(1.0)
    l1_pred = [_l1(sig[k], pred[k], edges) for k in range(times.size)]

    def cost(lf):
        m = solve(math.exp(lf))
        return float(np.sum((sig[1:] - m[1:]) ** 2))

    opt = minimize_scalar(cost, bounds=(math.log(0.05), math.log(20.0)), method="bounded",
                          options={"xatol": 1e-3})
    f = math.exp(opt.x)
    fit = solve(f)
    l1_fit = [_l1(sig[k], fit[k], edges) for k in range(times.size)]

    # the constant-nu Green's function fit (a reference: nu is not constant here)
    def green(nu_c, k):
        tau = tau0 + 12.0 * nu_c * times[k] / R0r ** 2
        # annulus averages of the analytic profile (fine sub-sampling)
        sub = np.linspace(edges[0], edges[-1], 40 * (edges.size - 1) + 1)
        Rs = 0.5 * (sub[1:] + sub[:-1])
        vals = ring_sigma(Rs, tau, m=mring, R0=R0r) * Rs
        return vals.reshape(edges.size - 1, 40).sum(axis=1) / Rs.reshape(-1, 40).sum(axis=1)

    def cost_c(lnu):
        return float(sum(np.sum((sig[k] - green(math.exp(lnu), k)) ** 2)
                         for k in range(1, times.size)))

    nu_ref = float(np.interp(R0r, Rb, nu_pred[0]))
    optc = minimize_scalar(cost_c, bounds=(math.log(nu_ref / 30), math.log(nu_ref * 30)),
                           method="bounded", options={"xatol": 1e-3})
    nu_c = math.exp(optc.x)
    l1_green = [_l1(sig[k], green(nu_c, k), edges) for k in range(times.size)]
    i0 = int(np.argmin(np.abs(Rb - R0r)))
    res = {
        "run": str(run_dir), "n_particles": int(gases[0]["mass"].size), "setup": s,
        "times": times, "tau_pred_at_R0": [tau0 + 12.0 * float(np.trapezoid(
            nu_pred[:k + 1, i0], times[:k + 1])) / R0r ** 2 for k in range(times.size)],
        "bin_width": w,
        "nu_pred_at_R0": [float(nu_pred[k, i0]) for k in range(times.size)],
        "alpha_ss_at_R0": [float(a_ss[k, i0]) for k in range(times.size)],
        "h_over_H_at_R0": [float(hbar[k, i0] / H[i0]) for k in range(times.size)],
        "l1_predicted_nu": l1_pred, "nu_fit_factor": f, "l1_fitted_nu": l1_fit,
        "nu_constant_fit": nu_c, "nu_constant_fit_over_pred_at_R0": nu_c / nu_ref,
        "l1_constant_nu_green": l1_green,
        "wall_s": None,
    }
    try:
        from treesph.diagnostics import read_diagnostics

        d = read_diagnostics(Path(run_dir) / "diagnostics.csv")
        res["wall_s"] = float(d["wall_s"][-1])
        res["Lz_max_rel_change"] = float(np.max(np.abs(d["L_z"] / d["L_z"][0] - 1.0)))
    except FileNotFoundError:
        pass
    res["_edges"], res["_sig"], res["_pred"], res["_fit"] = edges, sig, pred, fit
    res["_nu_pred"], res["_a_ss"], res["_Rb"] = nu_pred, a_ss, Rb
    res["_green"] = np.array([green(nu_c, k) for k in range(times.size)])
    return res


def _print(res) -> None:
    s = res["setup"]
    print(f"{res['run']}: N = {res['n_particles']}, ring at R_0 = {s['R_ring']:g}, tau0 = "
          f"{s['tau0']:g}, alpha_visc = {s['alpha_visc']:g}; times "
          + ", ".join(f"{t:g}" for t in res["times"]))
    for k, t in enumerate(res["times"]):
        print(f"  t = {t:7.4g}: nu_pred(R_0) = {res['nu_pred_at_R0'][k]:.3e} (alpha_SS "
              f"{res['alpha_ss_at_R0'][k]:.4f}, <h>/H {res['h_over_H_at_R0'][k]:.2f}, tau(R_0) "
              f"{res['tau_pred_at_R0'][k]:.4f}); L1 vs 1D: predicted nu "
              f"{res['l1_predicted_nu'][k]:.4f}, fitted {res['l1_fitted_nu'][k]:.4f}; "
              f"constant-nu fit {res['l1_constant_nu_green'][k]:.4f}")
    print(f"  measured / predicted nu (constant factor fit to Sigma(R, t)): "
          f"{res['nu_fit_factor']:.3f}")
    print(f"  constant-nu Green's function fit: nu = {res['nu_constant_fit']:.3e} = "
          f"{res['nu_constant_fit_over_pred_at_R0']:.3f} x nu_pred(R_0, t = 0)")
    if res.get("wall_s"):
        print(f"  run: {res['wall_s']:.0f} s wall; max |dL_z/L_z| = "
              f"{res.get('Lz_max_rel_change', float('nan')):.2e}")


def plot(res, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Rb = res["_Rb"]
    times = res["times"]
    fig, axes = plt.subplots(1, 2, figsize=(12.5, 5.2))
    ax = axes[0]
    for k, t in enumerate(times):
        c = f"C{k}"
        ax.plot(Rb, res["_sig"][k], "o", ms=2.5, color=c, label=f"SPH, t = {t:g}")
        if k:
            ax.plot(Rb, res["_pred"][k], "--", lw=1, color=c)
            ax.plot(Rb, res["_fit"][k], "-", lw=1, color=c)
            ax.plot(Rb, res["_green"][k], ":", lw=1, color=c)
    ax.plot([], [], "k--", lw=1, label=r"1D, $\nu_{\rm pred}$ = $\alpha_{AV} c_s \langle h"
            r"\rangle / 20$")
    ax.plot([], [], "k-", lw=1, label=f"1D, {res['nu_fit_factor']:.2f}" r" $\nu_{\rm pred}$ (fit)")
    ax.plot([], [], "k:", lw=1, label=r"constant $\nu$ = " f"{res['nu_constant_fit']:.2e} (fit)")
    ax.set_xlabel("R")
    ax.set_ylabel(r"$\Sigma(R)$")
    ax.legend(fontsize=7)
    s = res["setup"]
    ax.set_title(f"spreading ring, N = {res['n_particles']}, alpha_visc = {s['alpha_visc']:g}; "
                 f"L1 (last): pred {res['l1_predicted_nu'][-1]:.3f}, fit "
                 f"{res['l1_fitted_nu'][-1]:.3f}", fontsize=9)
    ax = axes[1]
    for k, t in enumerate(times):
        ax.plot(Rb, res["_nu_pred"][k], "-", lw=1, color=f"C{k}", label=f"t = {t:g}")
    ax.set_yscale("log")
    ax.set_xlabel("R")
    ax.set_ylabel(r"$\nu_{\rm pred}(R, t)$ = $\alpha_{AV} c_s \langle h\rangle / 20$")
    ax2 = ax.twinx()
    for k, t in enumerate(times):
        ax2.plot(Rb, res["_a_ss"][k], ":", lw=1, color=f"C{k}")
    ax2.set_ylabel(r"dotted: $\alpha_{SS}$ = $\alpha_{AV}\langle h\rangle/(20H)$")
    ax2.set_yscale("log")
    ax.axhline(res["nu_constant_fit"], color="k", ls=":", lw=0.8)
    ax.legend(fontsize=7, loc="upper center")
    ax.set_title(f"predicted viscosity; measured / predicted = {res['nu_fit_factor']:.2f}",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def solver_check(path) -> dict:
    """The 1D solver against the Green's function: relative L1 at tau = 0.05, 0.1, 0.2 from
    tau0 = 0.02 for 200 .. 1600 cells (grid uniform in R^1/2 on [0, 4], steps span / cells);
    figure at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from treesph.exact.ring import ring_time

    nu, tau0 = 1e-3, 0.02
    taus = np.array([0.05, 0.1, 0.2])
    t = ring_time(taus, nu)
    out = {"cells": [], "l1": [], "drained": [], "drained_exact": None}
    keep = None
    from treesph.exact.ring import ring_mass

    for n in (200, 400, 800, 1600):
        sol = evolve_viscous(sqrt_grid(0.0, 4.0, n), lambda R: ring_sigma(R, tau0), nu, t,
                             t0=float(ring_time(tau0, nu)), dt=(t[-1] - t[0]) / n)
        l1 = [float(np.sum(np.abs(sol.sigma[k] - ring_sigma(sol.R, tau)) * sol.area)
                    / np.sum(ring_sigma(sol.R, tau) * sol.area)) for k, tau in enumerate(taus)]
        out["cells"].append(n)
        out["l1"].append(l1)
        out["drained"].append(float(sol.inner_loss[-1] / sol.mass[0]))
        if n == 800:
            keep = sol
    out["drained_exact"] = 1.0 - ring_mass(0.2)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    ax = axes[0]
    Rf = np.linspace(0.0, 2.2, 800)
    ax.plot(Rf, ring_sigma(Rf, tau0), "k:", lw=1, label=f"tau0 = {tau0:g} (start)")
    for k, tau in enumerate(taus):
        ax.plot(Rf, ring_sigma(Rf, tau), "-", color=f"C{k}", lw=1.2,
                label=f"Green's function, tau = {tau:g}")
        ax.plot(keep.R[::8], keep.sigma[k][::8], "o", ms=2.5, color=f"C{k}")
    ax.plot([], [], "ko", ms=2.5, label="1D solver, 800 cells (every 8th)")
    ax.set_xlim(0, 2.2)
    ax.set_xlabel(r"$R / R_0$")
    ax.set_ylabel(r"$\Sigma\, \pi R_0^2 / m$")
    ax.legend(fontsize=8)
    ax.set_title("the spreading ring, constant nu", fontsize=9)
    ax = axes[1]
    l1 = np.array(out["l1"])
    for k, tau in enumerate(taus):
        ax.loglog(out["cells"], l1[:, k], "o-", color=f"C{k}", label=f"tau = {tau:g}")
    c = np.array(out["cells"], dtype=float)
    ax.loglog(c, l1[0, 0] * (c / c[0]) ** -2, "k--", lw=0.8, label="second order")
    ax.set_xlabel("cells (step = span / cells)")
    ax.set_ylabel("relative L1 error")
    ax.legend(fontsize=8)
    ax.set_title("1D solver against the Green's function", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return out


def _public(res):
    return {k: v for k, v in res.items() if not k.startswith("_")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", nargs="?", help="output folder of a problems/ring.toml run")
    ap.add_argument("--out", help="figure (PNG; default docs/figures/ring_spreading.png); the "
                    "JSON goes beside it")
    ap.add_argument("--bin", type=float, default=BIN, help="annulus width in R_0 (default 0.02)")
    ap.add_argument("--run", action="store_true", help="run problems/ring.toml first")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="overrides for --run (as treesph run --set)")
    ap.add_argument("--workdir", help="--run's output folder (default output/ring_analysis)")
    ap.add_argument("--solver", action="store_true",
                    help="check the 1D solver against the Green's function instead")
    args = ap.parse_args(argv)
    if args.solver:
        out = Path(args.out or FIGURES / "ring_solver.png")
        chk = solver_check(out)
        for n, l1, dr in zip(chk["cells"], chk["l1"], chk["drained"]):
            print(f"  {n:5d} cells: relative L1 at tau = 0.05, 0.1, 0.2: "
                  + ", ".join(f"{v:.3e}" for v in l1)
                  + f"; drained by tau = 0.2: {dr:.4e} (exact {chk['drained_exact']:.4e})")
        write_json(out.with_suffix(".json"), chk)
        print(f"wrote {out} and {out.with_suffix('.json')}")
        return 0
    if not 0 < args.bin < 0.5:
        raise ValueError(f"--bin = {args.bin!r}: expected 0 < bin < 0.5 (in R_0)")
    out = Path(args.out or FIGURES / "ring_spreading.png")
    run_dir = args.run_dir
    if args.run:
        run_dir = args.workdir or "output/ring_analysis"
        run_problem(PROBLEMS / "ring.toml", list(args.set), run_dir)
    if not run_dir:
        ap.error("give a RUN_DIR or --run")
    res = analyse(run_dir, args.bin)
    _print(res)
    plot(res, out)
    write_json(out.with_suffix(".json"), _public(res))
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(cli(main))
