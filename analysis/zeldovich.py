"""The Zel'dovich pancake against its exact solution (issue 8).

    treesph run problems/zeldovich.toml
    python analysis/zeldovich.py output/zeldovich [--json docs/figures/zeldovich.json]

For every snapshot before the caustic (a < a_c) each gas particle is compared, by its ID
(its Lagrangian lattice position q), with the exact solution of treesph.exact.zeldovich:
position x(q, a), velocity (GADGET's u = v_pec / sqrt(a)), density rho / rho_mean and specific
internal energy (adiabatic). Reported: the rms and max position error in units of the mean
particle spacing, the velocity error relative to the wave's velocity amplitude, the median
density and energy errors. The figure shows density, velocity and temperature against x at
the pre-caustic times and the post-caustic shocks at the last snapshot.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _hydro_common import FIGURES, cli, save_figure, write_json  # noqa: E402

from treesph.exact.zeldovich import zeldovich_pancake  # noqa: E402
from treesph.io import read_snapshot  # noqa: E402


def _gas(path):
    snap = read_snapshot(path)
    g = snap.gas
    out = {k: np.asarray(g.raw(n), dtype=np.float64) for k, n in
           (("pos", "Coordinates"), ("vel", "Velocities"), ("rho", "Density"),
            ("u", "InternalEnergy"), ("mass", "Masses"))}
    out["ids"] = np.asarray(g.raw("ParticleIDs"), dtype=np.int64)
    return snap, out


def compare(path, *, box, n, a_caustic, T_init, a_init, hubble0, gamma):
    """Error figures of one pre-caustic snapshot; also the arrays for plotting."""
    snap, g = _gas(path)
    a = float(snap.time)
    spacing = box / n
    qx = ((g["ids"] - 1) // (n * n) + 0.5) * spacing  # gas lattice: ij order, half-cell shift
    rho_mean = g["mass"].sum() / box ** 3
    ex = zeldovich_pancake(qx, a, box=box, a_caustic=a_caustic, hubble0=hubble0,
                           T_init=T_init, a_init=a_init, gamma=gamma, rho_mean=rho_mean)
    dx = g["pos"][:, 0] - ex.x
    dx -= box * np.round(dx / box)
    vamp = hubble0 / a_caustic * box / (2 * math.pi)  # |u| amplitude in EdS (constant)
    dv = g["vel"][:, 0] - ex.vel_gadget
    drho = g["rho"] / ex.rho - 1.0
    # the SPH u of mean-density gas at a_init is the reference for the adiabat
    u_ref = np.median(g["u"] * (a / a_init) ** (3 * (gamma - 1))
                      / ex.density_ratio ** (gamma - 1)) if a > a_init else None
    out = {"a": a, "z": 1 / a - 1,
           "x_rms_spacing": float(np.sqrt(np.mean(dx ** 2)) / spacing),
           "x_max_spacing": float(np.abs(dx).max() / spacing),
           "v_rms_rel": float(np.sqrt(np.mean(dv ** 2)) / vamp),
           "v_max_rel": float(np.abs(dv).max() / vamp),
           "v_transverse_rel": float(np.sqrt(np.mean(g["vel"][:, 1:] ** 2)) / vamp),
           "rho_median_abs_rel": float(np.median(np.abs(drho))),
           "rho_max_density_ratio_sim": float(np.percentile(g["rho"] / rho_mean, 99.9)),
           "rho_max_density_ratio_exact": float(ex.density_ratio.max())}
    if u_ref is not None:
        u_ex = u_ref * (a_init / a) ** (3 * (gamma - 1)) * ex.density_ratio ** (gamma - 1)
        out["u_median_abs_rel"] = float(np.median(np.abs(g["u"] / u_ex - 1.0)))
    return out, g, ex


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", help="the run's output folder (snapshot_*.hdf5)")
    ap.add_argument("--json", default=str(FIGURES / "zeldovich.json"))
    ap.add_argument("--png", default=str(FIGURES / "zeldovich.png"))
    args = ap.parse_args(argv)
    snaps = sorted(Path(args.outdir).glob("snapshot_*.hdf5"))
    if not snaps:
        raise FileNotFoundError(f"no snapshot_*.hdf5 in {args.outdir!r}")
    first = read_snapshot(snaps[0])
    P = dict(first.parameters)

    def p(key, default):
        v = P.get(key)
        return default if v is None else v

    n = int(p("ics.params.n", 32))
    box = float(p("ics.params.box", 64000.0))
    a_c = 1.0 / (1.0 + float(p("ics.params.z_caustic", 1.0)))
    a_i = 1.0 / (1.0 + float(p("ics.params.z_init", 100.0)))
    T_i = float(p("ics.params.T_init", 100.0))
    gamma = float(p("hydro.gamma", 5.0 / 3.0))
    hubble0 = 0.1  # GADGET's h-scaled units (the problem's [units])
    kw = dict(box=box, n=n, a_caustic=a_c, T_init=T_i, a_init=a_i, hubble0=hubble0,
              gamma=gamma)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    rows = []
    last = None
    q_fine = np.linspace(0.0, box, 2001)
    # T = (gamma - 1) mu m_p u / k_B with u in (km/s)^2; mu of neutral gas, X = 0.76 (the
    # IC generator's rule below 1e4 K)
    mu = 4.0 / (1.0 + 3.0 * 0.76)
    T_of_u = (gamma - 1) * mu * 1.6726e-24 * 1e10 / 1.380649e-16
    for path in snaps:
        a = float(read_snapshot(path).time)
        if a < a_c * (1 - 1e-9):
            res, g, ex = compare(path, **kw)
            rows.append(res)
            if a <= a_i * (1 + 1e-9):
                continue
            rho_mean = g["mass"].sum() / box ** 3
            x = g["pos"][:, 0] / 1000.0
            lab = f"z = {res['z']:.2f}"
            ef = zeldovich_pancake(q_fine, a, box=box, a_caustic=a_c, hubble0=hubble0,
                                   T_init=T_i, a_init=a_i, gamma=gamma)
            xs = np.argsort(ef.x)
            line = ax[0, 0].semilogy(x[::5], (g["rho"] / rho_mean)[::5], ".", ms=2,
                                     label=lab)[0]
            c = line.get_color()
            ax[0, 0].semilogy(ef.x[xs] / 1000.0, ef.density_ratio[xs], "-", lw=0.8, color=c)
            ax[0, 1].plot(x[::5], g["vel"][::5, 0], ".", ms=2, color=c, label=lab)
            ax[0, 1].plot(ef.x[xs] / 1000.0, ef.vel_gadget[xs], "-", lw=0.8, color=c)
            ax[1, 0].semilogy(x[::5], T_of_u * g["u"][::5], ".", ms=2, color=c, label=lab)
            ax[1, 0].semilogy(ef.x[xs] / 1000.0, ef.T[xs], "-", lw=0.8, color=c)
        else:
            last = path
    ax[0, 0].set(xlabel="x [Mpc/h]", ylabel=r"$\rho / \bar\rho$",
                 title="density: SPH (dots) and exact (lines)")
    ax[0, 1].set(xlabel="x [Mpc/h]", ylabel=r"$u_x = v_{pec}/\sqrt{a}$ [km/s]",
                 title="velocity")
    ax[1, 0].set(xlabel="x [Mpc/h]", ylabel="T [K]", title="temperature (adiabatic, exact)")
    ax[0, 0].legend(fontsize=8)
    if last is None:
        ax[1, 1].axis("off")
        ax[1, 1].text(0.5, 0.5, "no snapshot after the caustic (z < 1)", ha="center",
                      transform=ax[1, 1].transAxes)
    else:
        snap, g = _gas(last)
        a = float(snap.time)
        ax[1, 1].semilogy(g["pos"][:, 0] / 1000.0, T_of_u * g["u"], ".", ms=1, color="k")
        ax[1, 1].set(xlabel="x [Mpc/h]", ylabel="T [K]",
                     title=f"after the caustic: temperature at z = {1 / a - 1:.2f}")
    fig.suptitle(f"Zel'dovich pancake, {n}^3 gas, TreePM + comoving SPH")
    fig.tight_layout()
    save_figure(fig, args.png)
    write_json(args.json, {"n": n, "box": box, "snapshots": rows,
                           "command": f"python analysis/zeldovich.py {args.outdir}"})
    for r in rows:
        print(f"z = {r['z']:7.3f}: x rms {r['x_rms_spacing']:.3g} spacing (max "
              f"{r['x_max_spacing']:.3g}), v rms {r['v_rms_rel']:.3g} of the amplitude, "
              f"|drho/rho| median {r['rho_median_abs_rel']:.3g}"
              + (f", |du/u| median {r['u_median_abs_rel']:.3g}" if "u_median_abs_rel" in r
                 else ""))
    print(f"wrote {args.png} and {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(cli(main))
