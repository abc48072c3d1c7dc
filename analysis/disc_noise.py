"""Where a disc's random motions come from: particle-scale velocity and force noise.

``python analysis/disc_noise.py RUN_DIR [--band 1.5 2.0] [--k 58]`` reads the snapshots of a
problems/disc.toml run and prints, for the particles with R in the band, at every snapshot:

- v_R and v_z in units of the local c_s: the mass-weighted rms of the raw values, of their mean
  over each particle's k nearest neighbours (the part that varies smoothly, such as an
  epicyclic mode of the whole annulus), and of the residual (raw minus that mean: the
  particle-scale jitter). Independent per-particle noise of rms s gives about s / sqrt(k)
  for the smoothed part; a coherent mode gives smoothed ~ raw;
- the residual of radial and vertical equilibrium per particle, a_R + v_phi^2 / R and a_z, in
  units of c_s Omega (the pressure-gradient scale c_s^2 / H; Omega of the softened midplane),
  from the snapshot's Acceleration (the total: SPH plus the external potential), split in the
  same way. An equilibrium disc resolved without noise has both ~ 0.

The ICs (treesph.ics.disc) put every particle in the continuum equilibrium, so at t = 0 the
force residual is the SPH discretisation error of the particle arrangement alone: it is what
drives the jitter the disc analysis reports (docs/disc.md, "Where the jitter comes from").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _hydro_common import cli  # noqa: E402
from disc import disc_setup, omega_mid, snapshots_of, sound_speed  # noqa: E402

from treesph import read_snapshot  # noqa: E402

K_DEFAULT = 58  # neighbours of the smoothing: the M4 kernel's default neighbour number
BAND = (1.5, 2.0)  # the disc's interior, well inside the rounded edges of problems/disc.toml


def split_noise(pos, q, weights, sel, k: int = K_DEFAULT) -> tuple[float, float, float]:
    """(raw, smoothed, residual): weighted rms over the particles ``sel`` of ``q``, of its
    mean over each particle's k nearest neighbours (among all particles, itself included),
    and of q minus that mean."""
    from scipy.spatial import cKDTree

    pos = np.asarray(pos, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    idx = np.flatnonzero(sel)
    if idx.size == 0:
        raise ValueError("split_noise: no particle selected")
    if not 1 <= k <= pos.shape[0]:
        raise ValueError(f"split_noise: k = {k!r} must be in 1..{pos.shape[0]}")
    _, nb = cKDTree(pos).query(pos[idx], k=k)
    nb = nb.reshape(idx.size, k)
    smooth = q[nb].mean(axis=1)
    w = np.asarray(weights, dtype=np.float64)[idx]

    def rms(a):
        return float(np.sqrt(np.sum(w * a * a) / np.sum(w)))

    return rms(q[idx]), rms(smooth), rms(q[idx] - smooth)


def cylindrical(pos, vel, acc=None):
    """R, v_R, v_phi and (with ``acc``) a_R of particles about the z axis."""
    x, y = pos[:, 0], pos[:, 1]
    R = np.hypot(x, y)
    Rs = np.where(R > 0, R, 1.0)
    vR = (x * vel[:, 0] + y * vel[:, 1]) / Rs
    vphi = (x * vel[:, 1] - y * vel[:, 0]) / Rs
    aR = None if acc is None else (x * acc[:, 0] + y * acc[:, 1]) / Rs
    return R, vR, vphi, aR


def noise_of(snapshot, s: dict, band=BAND, k: int = K_DEFAULT) -> dict:
    """The measurements of the module docstring for one snapshot (``s``: disc_setup's
    parameters of the run)."""
    snap = read_snapshot(snapshot)
    g = snap.gas
    pos = np.asarray(g.raw("Coordinates"), dtype=np.float64)
    vel = np.asarray(g.raw("Velocities"), dtype=np.float64)
    m = np.asarray(g.raw("Masses"), dtype=np.float64)
    if "Acceleration" not in g.fields:
        raise ValueError(f"{snapshot}: PartType0 has no 'Acceleration' dataset")
    acc = np.asarray(g.raw("Acceleration"), dtype=np.float64)
    R, vR, vphi, aR = cylindrical(pos, vel, acc)
    sel = (R >= band[0]) & (R <= band[1])
    cs = sound_speed(R, s)
    scale = cs * omega_mid(R, s)
    out = {"time": float(snap.time), "n_band": int(np.count_nonzero(sel))}
    for name, q in (("vR", vR / cs), ("vz", vel[:, 2] / cs),
                    ("aR", (aR + vphi * vphi / np.where(R > 0, R, 1.0)) / scale),
                    ("az", acc[:, 2] / scale)):
        out[name] = split_noise(pos, q, m, sel, k)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", help="output folder of a problems/disc.toml run")
    ap.add_argument("--band", type=float, nargs=2, default=BAND, metavar=("R_LO", "R_HI"))
    ap.add_argument("--k", type=int, default=K_DEFAULT, help="neighbours of the smoothing")
    a = ap.parse_args(argv)
    if not 0 < a.band[0] < a.band[1]:
        raise ValueError(f"--band {a.band}: expected 0 < R_LO < R_HI")
    snaps = snapshots_of(a.run_dir)
    s = disc_setup(dict(read_snapshot(snaps[0]).parameters), "disc")
    print(f"{a.run_dir}: particles with {a.band[0]} <= R <= {a.band[1]}; rms raw / smoothed "
          f"over {a.k} neighbours / residual")
    print("      t   v_R [c_s]            v_z [c_s]            a_R+v_phi^2/R [c_s Om]  "
          "a_z [c_s Om]")
    for f in snaps:
        r = noise_of(f, s, a.band, a.k)
        cols = "  ".join("%.3f %.3f %.3f" % r[key] for key in ("vR", "vz", "aR", "az"))
        print(f"{r['time']:8.3f}  {cols}")
    return 0


if __name__ == "__main__":
    raise SystemExit(cli(main))
