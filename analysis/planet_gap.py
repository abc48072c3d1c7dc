"""A planet opening a gap: surface-density images and Sigma(R) of a problems/planet_gap.toml run.

``python analysis/planet_gap.py RUN_DIR [--out-dir docs/figures]`` reads the snapshots
``RUN_DIR/snapshot_*.hdf5`` (gas and the two sinks: the star and the planet) and writes

- ``planet_gap_images.png``: the gas surface density (``treesph.render.projection``, log
  scale, the star at the centre of every frame, the planet marked) at six times spread over
  the run;
- ``planet_gap_sigma.png``: the azimuthally averaged Sigma(R) about the star at the same
  times, with the planet's orbit and its Hill radius marked;
- ``planet_gap.json``: per snapshot the time in planet orbits, the planet's orbital radius,
  the gap depth Sigma(a_p) / Sigma_0(a_p) (annulus a_p +- R_Hill, against the initial
  profile there), the masses the star and the planet accreted and the particle count.

The gap depth is what the showcase measures: a gap-opening planet (Crida, Morbidelli & Masset
2006 criterion below 1) empties its co-orbital region over tens of orbits.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from treesph.render import projection  # noqa: E402


def _read(path):
    with h5py.File(path, "r") as f:
        g = f["PartType0"]
        s = f["PartType5"]
        out = {"t": float(f["Header"].attrs["Time"]),
               "pos": g["Coordinates"][()], "mass": g["Masses"][()],
               "rho": g["Density"][()], "h": g["SmoothingLength"][()],
               "spos": s["Coordinates"][()], "smass": s["Masses"][()],
               "sid": s["ParticleIDs"][()], "acc_mass": s["AccretedMass"][()]}
    order = np.argsort(out["sid"])  # the star has the lower id (treesph.ics.disc)
    for k in ("spos", "smass", "sid", "acc_mass"):
        out[k] = out[k][order]
    return out


def _sigma(d, edges):
    R = np.linalg.norm(d["pos"][:, :2] - d["spos"][0, :2], axis=1)
    m, _ = np.histogram(R, bins=edges, weights=d["mass"])
    return m / (math.pi * (edges[1:] ** 2 - edges[:-1] ** 2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--out-dir", default="docs/figures")
    ap.add_argument("--width", type=float, default=5.4)
    ap.add_argument("--resolution", type=int, default=400)
    a = ap.parse_args(argv)
    snaps = sorted(glob.glob(os.path.join(a.run_dir, "snapshot_*.hdf5")))
    if len(snaps) < 2:
        print(f"error: fewer than two snapshots in {a.run_dir!r}", file=sys.stderr)
        return 2
    data = [_read(s) for s in snaps]
    d0 = data[0]
    if d0["smass"].shape[0] != 2:
        print("error: expected two sinks (star and planet): run problems/planet_gap.toml",
              file=sys.stderr)
        return 2
    M, mp = d0["smass"]
    a_p = float(np.linalg.norm(d0["spos"][1] - d0["spos"][0]))
    P = 2 * math.pi * math.sqrt(a_p ** 3 / (M + mp))
    r_hill = a_p * (mp / (3 * M)) ** (1 / 3)
    edges = np.linspace(0.2, 2.8, 66)
    mid = 0.5 * (edges[1:] + edges[:-1])
    sig0 = _sigma(d0, edges)
    pick = np.unique(np.linspace(0, len(data) - 1, 6).round().astype(int))
    os.makedirs(a.out_dir, exist_ok=True)

    fig, axes = plt.subplots(2, 3, figsize=(12, 8.2), constrained_layout=True)
    vmax = None
    for ax, k in zip(axes.flat, pick):
        d = data[k]
        c = d["spos"][0]
        img = projection(d["pos"], d["mass"], d["rho"], d["h"], center=c, width=a.width,
                         resolution=(a.resolution, a.resolution))
        if vmax is None:
            vmax = float(np.percentile(img[img > 0], 99.5))
        half = 0.5 * a.width
        im = ax.imshow(np.log10(np.maximum(img, vmax * 1e-3)), origin="lower",
                       extent=(c[0] - half, c[0] + half, c[1] - half, c[1] + half),
                       vmin=math.log10(vmax) - 2.5, vmax=math.log10(vmax), cmap="inferno")
        ax.plot(*d["spos"][1, :2], "c+", ms=10, mew=1.5)
        ax.set_title(f"t = {d['t'] / P:.1f} planet orbits")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=axes, shrink=0.8, label="log10 Sigma (code units)")
    fig.suptitle(f"planet gap: q = {mp / M:g}, {d0['pos'].shape[0]} gas particles "
                 "(problems/planet_gap.toml)")
    img_path = os.path.join(a.out_dir, "planet_gap_images.png")
    fig.savefig(img_path, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    rows = []
    cmap = plt.get_cmap("viridis")
    for j, (k, d) in enumerate(zip(range(len(data)), data)):
        sig = _sigma(d, edges)
        sep = float(np.linalg.norm(d["spos"][1] - d["spos"][0]))
        band = np.abs(mid - sep) < r_hill
        depth = float(sig[band].sum() / sig0[band].sum()) if sig0[band].sum() > 0 else math.nan
        rows.append({"t": d["t"], "orbits": d["t"] / P, "planet_radius": sep,
                     "gap_depth": depth, "star_accreted": float(d["acc_mass"][0]),
                     "planet_accreted": float(d["acc_mass"][1]), "n_gas": int(d["mass"].size)})
        if k in pick:
            ax.plot(mid, sig, color=cmap(k / max(len(data) - 1, 1)),
                    label=f"{d['t'] / P:.1f} orbits")
    ax.axvline(a_p, color="k", ls=":", lw=1)
    ax.axvspan(a_p - r_hill, a_p + r_hill, color="0.85", zorder=0)
    ax.set_xlabel("R (distance from the star)")
    ax.set_ylabel("Sigma (azimuthal mean)")
    ax.set_title("Sigma(R): the planet's orbit (dotted) and +- its Hill radius (shaded)")
    ax.legend(fontsize=8)
    sig_path = os.path.join(a.out_dir, "planet_gap_sigma.png")
    fig.savefig(sig_path, dpi=110)
    plt.close(fig)
    with open(os.path.join(a.out_dir, "planet_gap.json"), "w") as f:
        json.dump({"q": mp / M, "a_p": a_p, "r_hill": r_hill, "snapshots": rows}, f, indent=1)
    for r in rows:
        print(f"{r['orbits']:6.1f} orbits: a_p = {r['planet_radius']:.4f}, gap depth "
              f"{r['gap_depth']:.3f}, accreted star {r['star_accreted']:.3g} planet "
              f"{r['planet_accreted']:.3g}, N_gas = {r['n_gas']}")
    print(f"wrote {img_path}, {sig_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
