"""Periodic gravity by a Barnes-Hut tree walk with the Ewald correction (GADGET-2's periodic mode
without PMGRID: forcetree.c's nearest-image walk plus ewald.c's tabulated correction;
Springel 2005, MNRAS 364, 1105; Hernquist, Bouchet & Suto 1991, ApJS 75, 231).

For each target i the walk sums, over the nodes and particles it interacts with (sources s of
mass m_s at the nearest-image separation d = x_i - x_s, box units x = d / L),

  a_i   = sum_s  m_s [ -f_spline(d) d  +  f_corr(x) / L^2 ],
  phi_i = sum_s  m_s [  p_spline(d)    +  psi_corr(x) / L  ]  +  EWALD_PSI0 m_i / L,

where (f_spline, p_spline) is GADGET-2's spline-softened Newtonian pair (exactly Newtonian
beyond the support) and (f_corr, psi_corr) the Ewald correction (periodic minus nearest-image
Newtonian field of a unit mass: :mod:`treesph.periodic.ewald`, trilinear in GADGET-2's table,
exactly as :func:`~treesph.periodic.ewald.ewald_direct` uses it). A source is either a
particle of an opened leaf or an accepted node's monopole at its centre of mass: the
correction is then that of the node's total mass at the centre of mass, which is what
GADGET-2's ``force_treeevaluate_ewald_correction`` adds. With every node opened (theta = 0)
the sum is ewald_direct's, pair for pair.

A node (its centre of mass at nearest-image distance r from the target) is accepted if

- l^2 < theta^2 r^2 (Barnes-Hut, l the node's side), and l <= L/4: GADGET-2 (ewald.c's
  walk) opens nodes down to ~1/4 of the box for the correction, whose variation across a
  larger node the monopole misses (measured on an 8^3 lattice at theta = 0.7 without this
  rule: 2% of a neighbour's force and 74% of the lattice potential; it binds for
  theta > 1/sqrt(3) only, since r <= sqrt(3) L / 2);
- the target is outside the node's cube grown to 1.2 l (GADGET-2's guard against a centre
  of mass near the edge of a large node);
- the target is farther than max(h_i, h_node) (spline supports) from the node's tight
  bounding box, so that the monopole is exactly Newtonian;

else opened; leaves open into their particles (the target's own pair skipped).

One walk per target, parallel over targets (prange, in tree order for locality), along the
tree's skip pointers: no stack, no lists, so the walk allocates nothing and needs no
per-thread scratch. Float64 throughout (the correction's table lookup dominates the cost).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from .._jit import njit
from .._softening import FASTMATH, SPLINE_SUPPORT_PER_EPS, inverse_support, spline_pair
from ..tree import build_octree
from .ewald import EWALD_PSI0, ewald_table, table_lookup, wrap_separation
from .short_range import (
    F_BC,
    F_BW,
    F_CENTER,
    F_COM,
    F_MASS,
    F_SIDE,
    F_SOFT,
    I_CHILD,
    I_COUNT,
    I_NEXT,
    I_START,
    pack_nodes,
)

__all__ = ["walk_tree_ewald"]

_MAX_SIDE = 0.25  #: nodes larger than this fraction of the box are always opened


@njit(parallel=True, cache=True, fastmath=FASTMATH, error_model="numpy")
def walk_tree_ewald(tself, tx, ty, tz, th, thinv, nodef, nodei, sx, sy, sz, sm, sh, shinv,
                    box, theta2, tab, en, ax, ay, az, pot, n_int):
    """Tree + Ewald-correction accelerations and potentials (G = 1) of the targets.

    Targets: coordinates in [0, box), spline supports ``th`` (and 1/th, huge for 0), and
    ``tself``, the target's index among the tree-ordered sources (its own pair is skipped;
    -1 if none). Sources: tree-ordered particle arrays, ``nodef``/``nodei`` from
    :func:`~treesph.periodic.short_range.pack_nodes`. ``tab``: the Ewald table, ``en`` its
    EN. Outputs are overwritten; the own-image term EWALD_PSI0 m_i / L is the caller's.
    ``n_int`` gets each target's interactions (accepted nodes + particles).
    """
    nt = tx.shape[0]
    nn = nodei.shape[0]
    half = 0.5 * box
    inv_box = 1.0 / box
    inv_box2 = inv_box * inv_box
    scale = 2.0 * en
    lmax = _MAX_SIDE * box
    for t in prange(nt):
        xi = tx[t]
        yi = ty[t]
        zi = tz[t]
        hi = th[t]
        hii = thinv[t]
        me = tself[t]
        sax = 0.0
        say = 0.0
        saz = 0.0
        sp = 0.0
        cnt = 0
        node = 0
        while node < nn:
            rec = nodef[node]
            if nodei[node, I_CHILD] >= 0:
                dx = wrap_separation(xi - rec[F_COM], box, half)
                dy = wrap_separation(yi - rec[F_COM + 1], box, half)
                dz = wrap_separation(zi - rec[F_COM + 2], box, half)
                r2 = dx * dx + dy * dy + dz * dz
                l = rec[F_SIDE]
                ok = l * l < theta2 * r2 and l <= lmax
                if ok:
                    hl = 0.6 * l
                    if (abs(wrap_separation(xi - rec[F_CENTER], box, half)) < hl
                            and abs(wrap_separation(yi - rec[F_CENTER + 1], box, half)) < hl
                            and abs(wrap_separation(zi - rec[F_CENTER + 2], box, half)) < hl):
                        ok = False  # GADGET-2's guard: inside the node's cube grown 1.2x
                if ok:
                    hs = max(hi, rec[F_SOFT])
                    gx = max(abs(wrap_separation(xi - rec[F_BC], box, half)) - rec[F_BW], 0.0)
                    gy = max(abs(wrap_separation(yi - rec[F_BC + 1], box, half))
                             - rec[F_BW + 1], 0.0)
                    gz = max(abs(wrap_separation(zi - rec[F_BC + 2], box, half))
                             - rec[F_BW + 2], 0.0)
                    ok = gx * gx + gy * gy + gz * gz >= hs * hs  # the monopole is Newtonian
                if ok:
                    rinv = 1.0 / math.sqrt(r2)
                    m = rec[F_MASS]
                    cx, cy, cz, cp = table_lookup(tab, scale, en, dx * inv_box, dy * inv_box,
                                                  dz * inv_box)
                    mr3 = m * rinv * rinv * rinv
                    sax += m * cx * inv_box2 - mr3 * dx
                    say += m * cy * inv_box2 - mr3 * dy
                    saz += m * cz * inv_box2 - mr3 * dz
                    sp += m * (cp * inv_box - rinv)
                    cnt += 1
                    node = nodei[node, I_NEXT]
                else:
                    node += 1
                continue
            s = nodei[node, I_START]
            c = nodei[node, I_COUNT]
            for j in range(s, s + c):
                if j == me:
                    continue
                dx = wrap_separation(xi - sx[j], box, half)
                dy = wrap_separation(yi - sy[j], box, half)
                dz = wrap_separation(zi - sz[j], box, half)
                r2 = dx * dx + dy * dy + dz * dz
                f, p = spline_pair(r2, max(hi, sh[j]), min(hii, shinv[j]))
                cx, cy, cz, cp = table_lookup(tab, scale, en, dx * inv_box, dy * inv_box,
                                              dz * inv_box)
                mj = sm[j]
                sax += mj * (cx * inv_box2 - f * dx)
                say += mj * (cy * inv_box2 - f * dy)
                saz += mj * (cz * inv_box2 - f * dz)
                sp += mj * (p + cp * inv_box)
                cnt += 1
            node = nodei[node, I_NEXT]
        ax[t] = sax
        ay[t] = say
        az[t] = saz
        pot[t] = sp
        n_int[t] = cnt


def _tree_ewald(pos, mass, eps, box, idx, *, G, theta, leaf_size, all_targets):
    """Accelerations (len(idx), 3) and potentials of particles ``idx`` (caller's order), from
    all, with inputs already checked by :func:`treesph.periodic.periodic_accelerations`.

    Returns ``(acc, pot, interactions_per_target)``.
    """
    n = pos.shape[0]
    soft = eps * SPLINE_SUPPORT_PER_EPS
    tree = build_octree(pos, mass, soft, leaf_size=leaf_size)
    inv = np.empty(n, np.int64)
    inv[tree.perm] = np.arange(n)
    if all_targets:
        tself = np.arange(n, dtype=np.int64)
        order = tree.perm
    else:
        # targets in tree order (neighbouring walks touch the same nodes)
        order = np.argsort(inv[idx], kind="stable")
        tself = np.ascontiguousarray(inv[idx][order])
    nodef, nodei = pack_nodes(tree)
    tab = ewald_table()
    ssoft = np.ascontiguousarray(tree.soft)
    sinv = inverse_support(ssoft)
    na = tself.shape[0]
    ax = np.empty(na)
    ay = np.empty(na)
    az = np.empty(na)
    ps = np.empty(na)
    nint = np.empty(na, np.int64)
    with numba.parallel_chunksize(64):  # walks differ in cost (clusters): dynamic chunks
        walk_tree_ewald(tself, tree.x[tself], tree.y[tself], tree.z[tself], ssoft[tself],
                        sinv[tself], nodef, nodei, tree.x, tree.y, tree.z, tree.mass, ssoft,
                        sinv, float(box), theta * theta, tab, tab.shape[0] - 1, ax, ay, az, ps,
                        nint)
    acc = np.empty((na, 3))
    pot = np.empty(na)
    acc[order, 0] = G * ax
    acc[order, 1] = G * ay
    acc[order, 2] = G * az
    # the target's own periodic images and background share (as ewald_direct)
    pot[order] = G * (ps + tree.mass[tself] * EWALD_PSI0 / box)
    cnt = np.empty(na, np.int64)
    cnt[order] = nint
    return acc, pot, cnt
