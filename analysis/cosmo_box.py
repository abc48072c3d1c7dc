"""The small cosmological box (issue 8): linear growth of the power spectrum and the haloes.

    treesph run problems/cosmo_box.toml
    python analysis/cosmo_box.py output/cosmo_box [--json docs/figures/cosmo_box.json]

For each snapshot: the matter power spectrum (dark matter + gas, CIC on a 64^3 mesh,
treesph.power_spectrum) against the linear spectrum of the initial conditions scaled by the
growth factor, P_lin(k) D(a)^2 (treesph.cosmology, treesph.ics.cosmo.LinearPower); the growth
of the largest-scale bins, P(k, a) / P(k, a_i), against (D(a) / D(a_i))^2. At z = 0 the
projected dark-matter and gas densities are rendered (treesph.render).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _hydro_common import FIGURES, cli, save_figure, write_json  # noqa: E402

from treesph.cosmology import Cosmology  # noqa: E402
from treesph.ics.cosmo import LinearPower  # noqa: E402
from treesph.io import read_snapshot  # noqa: E402
from treesph.power_spectrum import power_spectrum  # noqa: E402

N_LOW = 3  # bins whose growth is compared with linear theory (k <~ 0.4 h/Mpc in 50 Mpc/h)


def _matter(snap):
    pos, mass = [], []
    for name in ("gas", "halo"):
        if name in snap:
            g = snap[name]
            pos.append(np.asarray(g.raw("Coordinates"), dtype=np.float64))
            mass.append(np.asarray(g.raw("Masses"), dtype=np.float64))
    return np.concatenate(pos), np.concatenate(mass)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", help="the run's output folder")
    ap.add_argument("--json", default=str(FIGURES / "cosmo_box.json"))
    ap.add_argument("--png", default=str(FIGURES / "cosmo_box_pk.png"))
    ap.add_argument("--images", default=str(FIGURES / "cosmo_box_z0.png"))
    args = ap.parse_args(argv)
    snaps = sorted(Path(args.outdir).glob("snapshot_*.hdf5"))
    if len(snaps) < 2:
        raise FileNotFoundError(f"need at least two snapshot_*.hdf5 in {args.outdir!r}")
    s0 = read_snapshot(snaps[0])
    P = dict(s0.parameters)

    def par(key, default):
        v = P.get(key)
        return default if v is None else v

    box = float(par("ics.params.box", 50000.0))
    cosmo = Cosmology(float(par("cosmology.omega0", 0.3)),
                      float(par("cosmology.omega_lambda", 0.7)),
                      float(par("cosmology.hubble_param", 0.7)),
                      float(par("cosmology.omega_baryon", 0.045)))
    lin = LinearPower(cosmo, float(par("ics.params.sigma8", 0.8)),
                      float(par("ics.params.n_s", 0.96)))
    to_hmpc = 1000.0  # k in h/Mpc from rad per kpc/h; P in (Mpc/h)^3 from (kpc/h)^3: / 1e9

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    rows = []
    ref = None
    for path in snaps:
        snap = read_snapshot(path)
        a = float(snap.time)
        pos, mass = _matter(snap)
        ps = power_spectrum(pos, mass, box, n_mesh=64, n_bins=12)
        k = ps.k * to_hmpc
        Pk = ps.P / 1e9
        D = float(cosmo.growth_factor(a))
        if ref is None:
            ref, D0 = Pk, D
        growth = Pk[:N_LOW] / ref[:N_LOW]
        want = (D / D0) ** 2
        # the same modes at every time: the realisation's scatter cancels in the ratio, what
        # remains is non-linear growth (mode coupling) and the code's error
        sig = np.sqrt(1.0 / ps.n_modes[:N_LOW])
        rows.append({"a": a, "z": 1 / a - 1, "D": D, "growth_linear": want,
                     "growth_measured": growth.tolist(),
                     "growth_rel_error": (growth / want - 1).tolist(),
                     "k_hmpc": k[:N_LOW].tolist(),
                     "P_over_linear": (Pk / (lin(k) * D * D)).tolist(),
                     "cosmic_variance_of_P_per_bin": sig.tolist()})
        line = ax[0].loglog(k, Pk, "o-", ms=3, label=f"z = {1 / a - 1:.2f}")[0]
        kk = np.geomspace(k.min(), k.max(), 100)
        ax[0].loglog(kk, lin(kk) * D * D, "--", lw=0.8, color=line.get_color())
        ax[1].semilogx([a] * N_LOW, growth / want, "o", color=line.get_color(), ms=4)
    ax[0].axvline(ps.k_nyquist * to_hmpc / 2, color="0.6", lw=0.6)
    ax[0].set(xlabel="k [h/Mpc]", ylabel=r"P(k) [(Mpc/h)$^3$]",
              title="matter P(k): measured (points), linear x D(a)$^2$ (dashed)")
    ax[0].legend(fontsize=7)
    ax[1].axhline(1.0, color="k", lw=0.6)
    ax[1].set(xlabel="a", ylabel=r"$P(k,a) / P(k,a_i) \,/\, (D(a)/D(a_i))^2$",
              title=f"growth of the {N_LOW} largest-scale bins")
    fig.tight_layout()
    save_figure(fig, args.png)

    # haloes at the last snapshot
    from treesph.render import render_snapshot

    last = snaps[-1]
    fig2, ax2 = plt.subplots(1, 2, figsize=(12, 5.6))
    for axx, ptype, name in ((ax2[0], 1, "dark matter"), (ax2[1], 0, "gas")):
        img, ext = render_snapshot(last, ptype=ptype, resolution=400)
        data = np.asarray(img.value)
        im = axx.imshow(np.log10(np.maximum(data, data[data > 0].min())), origin="lower",
                        extent=np.asarray(ext.value) / 1000.0, cmap="magma")
        fig2.colorbar(im, ax=axx, label=f"log10 projected density [{img.unit}]")
        z_last = 1 / float(read_snapshot(last).time) - 1
        axx.set(xlabel="x [Mpc/h]", ylabel="y [Mpc/h]",
                title=f"{name}: projected density, z = {z_last:.2f}")
    fig2.tight_layout()
    save_figure(fig2, args.images)
    write_json(args.json, {"box_kpc_h": box, "rows": rows,
                           "command": f"python analysis/cosmo_box.py {args.outdir}"})
    for r in rows:
        err = ", ".join(f"{e:+.3f}" for e in r["growth_rel_error"])
        print(f"z = {r['z']:6.2f}: D = {r['D']:.4f}, P growth / D^2 growth - 1 = {err} "
              f"(P/P_lin: {', '.join(f'{x:.2f}' for x in r['P_over_linear'][:N_LOW])})")
    print(f"wrote {args.png}, {args.images} and {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(cli(main))
