"""Periodic self-gravity in a cubic box, as GADGET-2 does it for cosmological boxes.

- :func:`periodic_accelerations` — accelerations and potentials of N particles in a periodic
  cube: ``method="treepm"`` (default; Springel 2005, section 3.3: PM long range + octree short
  range), ``"ewald"`` (direct summation with the Ewald correction: the reference, O(N^2)),
  ``"tree_ewald"`` (GADGET-2's periodic mode without PM: a Barnes-Hut walk over nearest
  images plus the tabulated Ewald correction of each node), ``"pm"`` (the mesh's long-range
  part only, for tests);
- :func:`ewald_direct` — the Ewald reference, with ``targets`` for a subset and ``exact``;
- :func:`ewald_field` / :func:`ewald_correction` — the periodic field of one point mass;
- :func:`wrap_positions` — positions into [0, L)^3.

Conventions (docs/periodic_gravity.md): the box is a cube of side L, particles must lie in
[0, L)^3; ``softening`` is the Plummer-equivalent eps (GADGET-2 spline, support 2.8 eps, at
short range only: the mesh force is unsoftened, which needs eps << r_s). The potential is
that of the periodic problem with the mean density removed (zero mean over the box),
including each particle's own periodic images and background, EWALD_PSI0 G m_i / L, and
excluding its own singular self-term; 0.5 sum m pot is the Ewald energy per box. Results come
back in the caller's order.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba
import numpy as np

from .._softening import SPLINE_SUPPORT_PER_EPS
from ..tree import build_octree
from ._checks import (
    check_active,
    check_box,
    check_per_particle,
    check_positions,
    check_positive,
)
from .ewald import EWALD_PSI0, ewald_correction, ewald_direct, ewald_field
from .pm import pm_accelerations
from .short_range import pack_nodes, scratch_lists, split_polynomials, walk_short_range
from .tree_ewald import _tree_ewald

__all__ = ["periodic_accelerations", "ewald_direct", "ewald_field", "ewald_correction",
           "wrap_positions", "default_pm_grid", "TreePMStats", "EWALD_PSI0", "ASMTH", "RCUT"]

ASMTH = 1.25  #: GADGET-2's ASMTH: r_s = ASMTH * L / N_mesh
RCUT = 4.5  #: GADGET-2's RCUT: the tree ignores nodes beyond RCUT * r_s
_METHODS = ("treepm", "ewald", "tree_ewald", "pm")


@dataclass
class TreePMStats:
    """What a TreePM evaluation did (``return_stats=True``)."""

    n_targets: int
    pm_grid: int
    r_s: float  #: split scale ASMTH L / N_mesh
    r_cut: float  #: RCUT r_s
    #: list entries per target: accepted nodes + particles of opened leaves, before the r_cut
    #: mask (what the pair loops run over)
    interactions_per_particle: float
    t_pm: float  #: seconds in the mesh part
    t_build: float  #: seconds building the tree
    t_walk: float  #: seconds walking it


def wrap_positions(pos, box) -> np.ndarray:
    """Positions wrapped into [0, L)^3 (a new float64 array); ``box`` is the cube's side."""
    L = check_box(box)
    arr = np.asarray(pos, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"pos: expected an array of shape (N, 3), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        i = int(np.argmin(np.isfinite(arr).all(axis=1)))
        raise ValueError(f"pos: non-finite coordinates {arr[i].tolist()} at index {i}")
    out = np.mod(arr, L)
    out[out >= L] = 0.0  # np.mod(-1e-20, L) rounds to L
    return out


def default_pm_grid(n: int) -> int:
    """GADGET's PMGRID ~ N^(1/3): the smallest power of two p with p^3 >= N, at least 16.

    (16 keeps RCUT r_s = 4.5 * 1.25 L / N_mesh below L / 2, as nearest images need.)
    """
    p = 16
    while p**3 < n:
        p *= 2
    return p


def _check_options(method, G, theta, pm_grid, asmth, rcut, leaf_size, n, L):
    if method not in _METHODS:
        raise ValueError(f"method: expected one of {list(_METHODS)}, got {method!r}")
    G = check_positive("G", G)
    asmth = check_positive("asmth", asmth)
    rcut = check_positive("rcut", rcut)
    if not (isinstance(theta, (int, float, np.floating, np.integer))
            and math.isfinite(theta) and theta >= 0):
        raise ValueError(f"theta: must be finite and >= 0, got {theta!r}")
    if not (isinstance(leaf_size, (int, np.integer)) and 1 <= leaf_size <= 1024):
        raise ValueError(f"leaf_size: must be an integer in 1..1024, got {leaf_size!r}")
    if pm_grid is None:
        pm_grid = default_pm_grid(n)
    if (isinstance(pm_grid, bool) or not isinstance(pm_grid, (int, np.integer))
            or not 8 <= pm_grid <= 4096):
        raise ValueError(f"pm_grid: must be an integer in 8..4096, got {pm_grid!r}")
    pm_grid = int(pm_grid)
    r_s = asmth * L / pm_grid
    if method not in ("pm", "tree_ewald") and rcut * r_s > 0.5 * L:
        raise ValueError(
            f"pm_grid: the short-range cutoff rcut * asmth * L / pm_grid = {rcut * r_s:.6g} "
            f"exceeds half the box ({0.5 * L:.6g}), which nearest images cannot represent; "
            f"use pm_grid >= {math.ceil(2 * rcut * asmth)} (got pm_grid = {pm_grid}, "
            f"asmth = {asmth}, rcut = {rcut})")
    return G, float(theta), pm_grid, asmth, rcut, int(leaf_size)


def periodic_accelerations(pos, mass, softening, box, *, G: float = 1.0,
                           method: str = "treepm", theta: float = 0.5, pm_grid=None,
                           asmth: float = ASMTH, rcut: float = RCUT, leaf_size: int = 16,
                           group_size: int = 32, active=None, return_stats: bool = False):
    """Accelerations and potentials of N particles in a periodic cube of side ``box``.

    ``method="treepm"``: PM mesh (``pm_grid``^3, default :func:`default_pm_grid`) for the long
    range, split at r_s = asmth L / pm_grid, plus the octree for the short range (nodes beyond
    rcut r_s skipped, Barnes-Hut opening angle ``theta``, monopoles). ``"ewald"``: direct
    summation with the tabulated Ewald correction (O(N^2), the reference). ``"tree_ewald"``:
    a Barnes-Hut walk (``theta``, monopoles, nearest images, no split or cutoff) plus the
    Ewald correction of each accepted node and particle (:mod:`.tree_ewald`; ``pm_grid``,
    ``asmth``, ``rcut``, ``group_size`` unused). ``"pm"``: the
    mesh's long-range part alone (its potential includes each particle's own smoothed
    long-range term).

    ``active`` (indices or a boolean mask): forces on those particles only, from all (block
    timesteps); the arrays returned then have len(active) rows. Returns ``(acc, pot)``, or
    ``(acc, pot, TreePMStats)`` with ``return_stats=True`` (method "treepm").
    """
    L = check_box(box)
    pos = check_positions("pos", pos, L)
    n = pos.shape[0]
    mass = check_per_particle("mass", mass, n, positive=True)
    eps = check_per_particle("softening", softening, n, positive=False)
    G, theta, pm_grid, asmth, rcut, leaf_size = _check_options(
        method, G, theta, pm_grid, asmth, rcut, leaf_size, n, L)
    if not (isinstance(group_size, (int, np.integer)) and 1 <= group_size <= 4096):
        raise ValueError(f"group_size: must be an integer in 1..4096, got {group_size!r}")
    idx = check_active(active, n)
    if return_stats and method != "treepm":
        raise ValueError(f"return_stats: only method 'treepm' has stats, got {method!r}")
    na = idx.shape[0]
    if na == 0:
        empty = (np.zeros((0, 3)), np.zeros(0))
        if return_stats:
            return empty + (TreePMStats(0, pm_grid, asmth * L / pm_grid,
                                        rcut * asmth * L / pm_grid, 0.0, 0.0, 0.0, 0.0),)
        return empty
    if method == "ewald":
        return ewald_direct(pos, mass, L, G=G, softening=eps,
                            targets=None if active is None else idx)
    if method == "tree_ewald":
        acc, pot, _ = _tree_ewald(pos, mass, eps, L, idx, G=G, theta=theta,
                                  leaf_size=leaf_size, all_targets=active is None)
        if not (np.isfinite(acc).all() and np.isfinite(pot).all()):
            i = int(np.argmin(np.isfinite(acc).all(axis=1) & np.isfinite(pot)))
            raise ValueError(f"periodic gravity: non-finite force at particle index "
                             f"{int(idx[i])}; particles at the same position need "
                             f"softening > 0")
        return acc, pot
    r_s = asmth * L / pm_grid
    soft = eps * SPLINE_SUPPORT_PER_EPS
    if method == "treepm" and soft.max() >= rcut * r_s:
        i = int(np.argmax(soft))
        raise ValueError(
            f"softening: particle index {i} has eps = {eps[i]!r}, whose spline support "
            f"2.8 eps reaches the short-range cutoff rcut * r_s = {rcut * r_s:.6g}; the "
            f"TreePM split needs eps << r_s = asmth * L / pm_grid (use a finer pm_grid)")
    t0 = time.perf_counter()
    tpos = pos if active is None else pos[idx]
    acc_l, pot_l = pm_accelerations(pos, mass, L, pm_grid, G=G, asmth=asmth,
                                    targets=None if active is None else tpos)
    t1 = time.perf_counter()
    if method == "pm":
        return acc_l, pot_l
    tree = build_octree(pos, mass, soft, leaf_size=leaf_size)
    if active is None:
        tself = np.arange(n, dtype=np.int64)  # targets = all particles, in tree order
        order = tree.perm
        g_start, g_end = tree.groups(group_size)
    else:
        # active particles in tree order, grouped by the all-particle walk groups they fall
        # in (compact by construction; runs of consecutive actives can span the box)
        inv = np.empty(n, np.int64)
        inv[tree.perm] = np.arange(n)
        order = np.argsort(inv[idx], kind="stable")
        tself = np.ascontiguousarray(inv[idx][order])
        gs_all, ge_all = tree.groups(group_size)
        g_start = np.searchsorted(tself, gs_all)
        g_end = np.searchsorted(tself, ge_all)
        keep = g_end > g_start
        g_start = np.ascontiguousarray(g_start[keep], dtype=np.int64)
        g_end = np.ascontiguousarray(g_end[keep], dtype=np.int64)
    nodef, nodei = pack_nodes(tree)
    coef = split_polynomials(rcut).astype(np.float32)
    mbuf, pbuf, ibuf = scratch_lists()
    t2 = time.perf_counter()
    ax = np.empty(na)
    ay = np.empty(na)
    az = np.empty(na)
    ps = np.empty(na)
    nint = np.empty(na, np.int64)
    tsoft = np.ascontiguousarray(tree.soft[tself])
    with numba.parallel_chunksize(4):  # groups differ in cost: small dynamic chunks
        walk_short_range(g_start, g_end, tself, tree.x[tself], tree.y[tself], tree.z[tself],
                         tsoft, nodef, nodei, tree.x, tree.y, tree.z, tree.mass, tree.soft, L,
                         rcut * r_s, theta * theta, coef, mbuf, pbuf, ibuf, ax, ay, az, ps,
                         nint)
    t3 = time.perf_counter()
    acc = acc_l.copy()
    pot = pot_l.copy()
    acc[order, 0] += G * ax
    acc[order, 1] += G * ay
    acc[order, 2] += G * az
    pot[order] += G * ps
    # Two constants turn the TreePM potential into the Ewald one (zero mean, own images kept):
    # the mesh's potential holds each particle's own long-range term,
    # G m (psi(0)/L - 1/(sqrt(pi) r_s)), of which the Ewald convention keeps G m psi(0)/L;
    # and the short-range kernel -G m erfc(r/2r_s)/r has the nonzero mean -4 pi G m r_s^2/L^3
    # over the box, which the mesh (k = 0 mode zeroed) does not cancel
    pot += G * (mass[idx] / (math.sqrt(math.pi) * r_s) + 4.0 * math.pi * r_s**2 * mass.sum()
                / L**3)
    if not (np.isfinite(acc).all() and np.isfinite(pot).all()):
        i = int(np.argmin(np.isfinite(acc).all(axis=1) & np.isfinite(pot)))
        raise ValueError(f"periodic gravity: non-finite force at particle index "
                         f"{int(idx[i])}; particles at the same position need softening > 0")
    if return_stats:
        return acc, pot, TreePMStats(na, pm_grid, r_s, rcut * r_s, float(nint.mean()),
                                     t1 - t0, t2 - t1, t3 - t2)
    return acc, pot
