"""Short-range TreePM forces by an octree walk in a periodic box (Springel 2005, MNRAS 364, 1105,
eqs. 20-22; GADGET-2's force_treeevaluate_shortrange).

The Newtonian pair force is split at the scale r_s: the mesh (:mod:`treesph.periodic.pm`)
carries the long-range part, the tree the short-range part, the Newtonian (spline-softened)
monopole force and potential multiplied by

  force:      S_f(r) = erfc(r / (2 r_s)) + r / (sqrt(pi) r_s) exp(-r^2 / (4 r_s^2)),
  potential:  S_p(r) = erfc(r / (2 r_s)),

and cut at r_cut = RCUT r_s (interactions at r >= r_cut are dropped; S_f(r_cut) = 0.0175 at
RCUT = 4.5). S_f and S_p are degree-16 polynomials in u = r / (2 r_s) on [0, RCUT / 2]
(Chebyshev fits, good to 1e-9; GADGET-2 uses a table) so that the pair loops vectorise.
Distances are nearest-image distances in the periodic box, which needs r_cut <= L / 2.

The walk is GADGET-2's with one change: one walk per *group* of targets consecutive in tree
order (as :mod:`treesph.tree.walk_gravity`), against the group's bounding box B, filling two
flat lists that every target of the group then sums in branch-free loops. A node is

- skipped with its subtree if its tight bounding box is farther than r_cut from B
  (periodic distance between the boxes);
- accepted as a monopole (GADGET-2's TreePM walk has no quadrupoles) if l^2 < theta^2 d^2,
  d the distance from B to its centre of mass (Barnes-Hut, conservative for every target
  in B), B does not touch the node's cube grown to 1.2 l (GADGET-2's guard), and B is farther
  than max(h_B, h_node) from the node's bounding box (so the monopole is exactly Newtonian);
- opened otherwise; an opened leaf's particles go to the monopole list if the leaf is beyond
  every softening length of B, else to the softened list (treesph._softening's spline,
  h_ij = max(h_i, h_j), the target's own pair masked out).

Entries (accepted centres of mass, particles) farther than r_cut from all of B are not
listed: a leaf straddling the cutoff sphere would otherwise add ~30% of entries that every
target masks out.

Parallel over groups (prange); per-thread list buffers are passed in, the walk allocates
nothing.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
from numba import prange
from numpy.polynomial import chebyshev as _cheb
from scipy.special import erfc

from .._jit import njit
from .._softening import FASTMATH, spline_pair32
from .ewald import wrap_separation

__all__ = ["split_factors", "split_polynomials", "pack_nodes", "scratch_lists",
           "walk_short_range", "SPLIT_DEGREE"]

SPLIT_DEGREE = 16  #: polynomial degree of S_f, S_p in u: max error 9e-10 on [0, 2.25]

# single precision, and approximate reciprocal square roots (refined by LLVM's Newton step)
FASTMATH32 = FASTMATH | {"afn"}
_F32_ZERO = np.float32(0.0)
_F32_HALF = np.float32(0.5)
_F32_ONE = np.float32(1.0)
_F32_TWO = np.float32(2.0)
_F32_TINY = np.float32(1e-30)

# node record: floats ...
F_COM = 0
F_MASS = 3
F_SIDE = 4
F_CENTER = 5
F_BC = 8  # tight bounding box: centre ...
F_BW = 11  # ... and half widths
F_SOFT = 14
NODE_F = 16
# ... and integers
I_NEXT = 0
I_CHILD = 1
I_START = 2
I_COUNT = 3
NODE_I = 4


def split_factors(u):
    """Exact (S_f, S_p) at u = r / (2 r_s) (numpy; the reference for the polynomials)."""
    u = np.asarray(u, dtype=np.float64)
    sp = erfc(u)
    return sp + 2.0 / math.sqrt(math.pi) * u * np.exp(-u * u), sp


@functools.lru_cache(maxsize=8)
def split_polynomials(rcut: float, degree: int = SPLIT_DEGREE) -> np.ndarray:
    """Power-basis coefficients (2, degree + 1) of S_f, S_p in x = 2 r / r_cut - 1.

    ``rcut`` is RCUT (r_cut / r_s), so u = r / (2 r_s) runs over [0, rcut / 2]. Chebyshev
    interpolants (near-minimax) converted to the power basis: the coefficients stay below 1
    in size, so Horner's rule is stable. Read-only, cached.
    """
    if degree != SPLIT_DEGREE:
        raise ValueError(f"split_polynomials: the pair loops are written for degree "
                         f"{SPLIT_DEGREE}, got {degree}")
    umax = 0.5 * float(rcut)
    out = np.empty((2, degree + 1))
    for row in (0, 1):
        cheb = _cheb.chebinterpolate(
            lambda x, row=row: split_factors(0.5 * (x + 1.0) * umax)[row], degree)
        out[row] = _cheb.cheb2poly(cheb)
    out.setflags(write=False)
    return out


def pack_nodes(tree):
    """Per-node records for the walk: (n_nodes, 16) floats and (n_nodes, 4) integers."""
    f = np.zeros((tree.n_nodes, NODE_F))
    f[:, F_COM:F_COM + 3] = tree.com
    f[:, F_MASS] = tree.node_mass
    f[:, F_SIDE] = tree.side
    f[:, F_CENTER:F_CENTER + 3] = tree.center
    f[:, F_BC:F_BC + 3] = 0.5 * (tree.bmin + tree.bmax)
    f[:, F_BW:F_BW + 3] = 0.5 * (tree.bmax - tree.bmin)
    f[:, F_SOFT] = tree.softmax
    i = np.empty((tree.n_nodes, NODE_I), np.int64)
    i[:, I_NEXT] = tree.next
    i[:, I_CHILD] = tree.child
    i[:, I_START] = tree.start
    i[:, I_COUNT] = tree.count
    return f, i


def scratch_lists(cap: int = 4096):
    """Per-thread float32 list buffers: monopoles (x, y, z, m), near particles
    (x, y, z, m, h, 1/h) and the near particles' source indices."""
    nt = numba.config.NUMBA_NUM_THREADS
    return (np.empty((nt, 4, cap), np.float32), np.empty((nt, 6, cap), np.float32),
            np.empty((nt, cap), np.int64))


@njit(cache=True, inline="always")
def _horner(x, c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12, c13, c14, c15, c16):
    """Degree-16 polynomial by Horner's rule, written out: a loop over a coefficient array
    kept LLVM from vectorising the pair loops (22 ns instead of 3 ns per pair, measured)."""
    v = c16 * x + c15
    v = v * x + c14
    v = v * x + c13
    v = v * x + c12
    v = v * x + c11
    v = v * x + c10
    v = v * x + c9
    v = v * x + c8
    v = v * x + c7
    v = v * x + c6
    v = v * x + c5
    v = v * x + c4
    v = v * x + c3
    v = v * x + c2
    v = v * x + c1
    return v * x + c0


@njit(cache=True, inline="always")
def _wrap32(d, box, half):
    d = d - box if d >= half else d
    return d + box if d < -half else d


@njit(cache=True, fastmath=FASTMATH32, error_model="numpy")
def _flush_monopoles(buf, nl, t0, t1, tx, ty, tz, cx, cy, cz, sl, box_s, coef, ax, ay, az,
                     pot):
    """Newtonian monopoles x split factors, cut at r_cut, in float32 (8 lanes per vector).

    Sources are stored relative to the group's centre (cx, cy, cz), as their image nearest to
    it, in units of r_cut (``sl`` = 1 / r_cut; masses in units of the total mass): float32
    then costs ~1e-7 of each separation, and no unit system can over- or underflow. Each
    target takes its own nearest image (``box_s`` = L / r_cut >= 2). In these units the
    cutoff is r = 1 and the polynomials' variable is x = 2 r - 1.
    """
    half = box_s * _F32_HALF
    (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15, a16) = coef[0]
    (b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11, b12, b13, b14, b15, b16) = coef[1]
    for i in range(t0, t1):
        xi = np.float32((tx[i] - cx) * sl)
        yi = np.float32((ty[i] - cy) * sl)
        zi = np.float32((tz[i] - cz) * sl)
        sax = _F32_ZERO
        say = _F32_ZERO
        saz = _F32_ZERO
        sp = _F32_ZERO
        for k in range(nl):
            dx = _wrap32(xi - buf[0, k], box_s, half)
            dy = _wrap32(yi - buf[1, k], box_s, half)
            dz = _wrap32(zi - buf[2, k], box_s, half)
            r2 = dx * dx + dy * dy + dz * dz
            use = r2 < _F32_ONE
            r2 = r2 if use else _F32_ONE
            rinv = _F32_ONE / np.sqrt(r2)
            x = _F32_TWO * r2 * rinv - _F32_ONE
            m = buf[3, k] if use else _F32_ZERO
            s_f = _horner(x, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11,
                          a12, a13, a14, a15, a16)
            s_p = _horner(x, b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11,
                          b12, b13, b14, b15, b16)
            mr = m * rinv
            mr3 = mr * rinv * rinv * s_f
            sax -= mr3 * dx
            say -= mr3 * dy
            saz -= mr3 * dz
            sp -= mr * s_p
        ax[i] += np.float64(sax)
        ay[i] += np.float64(say)
        az[i] += np.float64(saz)
        pot[i] += np.float64(sp)


@njit(cache=True, fastmath=FASTMATH32, error_model="numpy")
def _flush_particles(buf, pidx, nl, t0, t1, tx, ty, tz, th, tself, cx, cy, cz, sl, box_s,
                     coef, ax, ay, az, pot):
    """Spline-softened pairs x split factors, float32 as :func:`_flush_monopoles`; the pair
    of a target with itself (``pidx == tself``) is masked out."""
    half = box_s * _F32_HALF
    (a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15, a16) = coef[0]
    (b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11, b12, b13, b14, b15, b16) = coef[1]
    for i in range(t0, t1):
        xi = np.float32((tx[i] - cx) * sl)
        yi = np.float32((ty[i] - cy) * sl)
        zi = np.float32((tz[i] - cz) * sl)
        hi = np.float32(th[i] * sl)
        hii = _F32_ONE / max(hi, _F32_TINY)
        me = tself[i]
        sax = _F32_ZERO
        say = _F32_ZERO
        saz = _F32_ZERO
        sp = _F32_ZERO
        for k in range(nl):
            dx = _wrap32(xi - buf[0, k], box_s, half)
            dy = _wrap32(yi - buf[1, k], box_s, half)
            dz = _wrap32(zi - buf[2, k], box_s, half)
            r2 = dx * dx + dy * dy + dz * dz
            use = (r2 < _F32_ONE) & (pidx[k] != me)
            r2 = r2 if use else _F32_ONE  # the self pair (r = 0) must not reach the kernel
            f, p = spline_pair32(r2, max(hi, buf[4, k]), min(hii, buf[5, k]))
            x = _F32_TWO * np.sqrt(r2) - _F32_ONE
            m = buf[3, k] if use else _F32_ZERO
            s_f = _horner(x, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11,
                          a12, a13, a14, a15, a16)
            s_p = _horner(x, b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11,
                          b12, b13, b14, b15, b16)
            wf = m * f * s_f
            sax -= wf * dx
            say -= wf * dy
            saz -= wf * dz
            sp += m * p * s_p
        ax[i] += np.float64(sax)
        ay[i] += np.float64(say)
        az[i] += np.float64(saz)
        pot[i] += np.float64(sp)


@njit(cache=True, inline="always")
def _box_gap(c1, w1, c2, w2, box, half):
    """Periodic gap between intervals [c1 - w1, c1 + w1] and [c2 - w2, c2 + w2] (0: overlap)."""
    return max(abs(wrap_separation(c1 - c2, box, half)) - w1 - w2, 0.0)


@njit(cache=True, inline="always")
def _push(buf, n, x, y, z, m, cx, cy, cz, box, half, sl, sm):
    """Store a source relative to the group centre, as its nearest image, scaled, float32."""
    buf[0, n] = np.float32(wrap_separation(x - cx, box, half) * sl)
    buf[1, n] = np.float32(wrap_separation(y - cy, box, half) * sl)
    buf[2, n] = np.float32(wrap_separation(z - cz, box, half) * sl)
    buf[3, n] = np.float32(m * sm)


@njit(parallel=True, cache=True, error_model="numpy")
def walk_short_range(g_start, g_end, tself, tx, ty, tz, th, nodef, nodei, sx, sy, sz, sm, sh,
                     box, r_cut, theta2, coef, mbuf, pbuf, ibuf, ax, ay, az, pot, n_int):
    """Short-range accelerations and potentials (G = 1) of targets [g_start[g], g_end[g]).

    Targets: coordinates in [0, box), softening support ``th``, and ``tself``, the target's
    own index among the tree-ordered sources (-1 if none). Sources: tree-ordered particle
    arrays (``sh``: softening supports). ``coef``: float32 polynomial coefficients
    (:func:`split_polynomials`). Outputs are overwritten; ``n_int`` gets each target's list
    lengths (nodes + particles handed to its loops, before the cutoff mask).
    """
    ng = g_start.shape[0]
    nn = nodei.shape[0]
    cap_m = mbuf.shape[2]
    cap_p = pbuf.shape[2]
    half = 0.5 * box
    rcut2 = r_cut * r_cut
    sl = 1.0 / r_cut
    box_s = np.float32(box * sl)
    m_tot = nodef[0, F_MASS]
    smass = 1.0 / m_tot
    a_unit = m_tot * sl * sl  # scaled -> code units (G = 1)
    p_unit = m_tot * sl
    for g in prange(ng):
        tid = numba.get_thread_id()
        mb = mbuf[tid]
        pb = pbuf[tid]
        pidx = ibuf[tid]
        t0 = g_start[g]
        t1 = g_end[g]
        # the group's box (targets consecutive in tree order are compact; the tree is built
        # on positions in [0, L), so a group never straddles the periodic boundary)
        gx0 = gx1 = tx[t0]
        gy0 = gy1 = ty[t0]
        gz0 = gz1 = tz[t0]
        hg = 0.0
        for i in range(t0, t1):
            gx0 = min(gx0, tx[i])
            gy0 = min(gy0, ty[i])
            gz0 = min(gz0, tz[i])
            gx1 = max(gx1, tx[i])
            gy1 = max(gy1, ty[i])
            gz1 = max(gz1, tz[i])
            hg = max(hg, th[i])
            ax[i] = 0.0
            ay[i] = 0.0
            az[i] = 0.0
            pot[i] = 0.0
        gcx = 0.5 * (gx0 + gx1)
        gcy = 0.5 * (gy0 + gy1)
        gcz = 0.5 * (gz0 + gz1)
        gwx = 0.5 * (gx1 - gx0)
        gwy = 0.5 * (gy1 - gy0)
        gwz = 0.5 * (gz1 - gz0)
        ml = 0
        pl = 0
        tot = 0
        node = 0
        while node < nn:
            rec = nodef[node]
            dx = _box_gap(gcx, gwx, rec[F_BC], rec[F_BW], box, half)
            dy = _box_gap(gcy, gwy, rec[F_BC + 1], rec[F_BW + 1], box, half)
            dz = _box_gap(gcz, gwz, rec[F_BC + 2], rec[F_BW + 2], box, half)
            gap2 = dx * dx + dy * dy + dz * dz
            if gap2 >= rcut2:
                node = nodei[node, I_NEXT]
                continue
            hs = max(hg, rec[F_SOFT])
            # strictly outside B (gap > 0): a leaf holding a target (or touching B) goes to
            # the softened list, which masks the self pair, even without softening
            beyond_soft = gap2 >= hs * hs and gap2 > 0.0
            if nodei[node, I_CHILD] >= 0:
                l = rec[F_SIDE]
                dx = _box_gap(gcx, gwx, rec[F_COM], 0.0, box, half)
                dy = _box_gap(gcy, gwy, rec[F_COM + 1], 0.0, box, half)
                dz = _box_gap(gcz, gwz, rec[F_COM + 2], 0.0, box, half)
                ok = l * l < theta2 * (dx * dx + dy * dy + dz * dz) and beyond_soft
                if ok:
                    hl = 0.6 * l
                    if (_box_gap(gcx, gwx, rec[F_CENTER], hl, box, half) == 0.0
                            and _box_gap(gcy, gwy, rec[F_CENTER + 1], hl, box, half) == 0.0
                            and _box_gap(gcz, gwz, rec[F_CENTER + 2], hl, box, half) == 0.0):
                        ok = False  # GADGET-2's guard: B touches the node's cube grown 1.2x
                if ok:
                    # a centre of mass beyond r_cut of all of B would be masked for every
                    # target: do not list it
                    if dx * dx + dy * dy + dz * dz < rcut2:
                        if ml == cap_m:
                            _flush_monopoles(mb, ml, t0, t1, tx, ty, tz, gcx, gcy, gcz, sl,
                                             box_s, coef, ax, ay, az, pot)
                            ml = 0
                        _push(mb, ml, rec[F_COM], rec[F_COM + 1], rec[F_COM + 2],
                              rec[F_MASS], gcx, gcy, gcz, box, half, sl, smass)
                        ml += 1
                        tot += 1
                    node = nodei[node, I_NEXT]
                else:
                    node += 1
                continue
            s = nodei[node, I_START]
            c = nodei[node, I_COUNT]
            for j in range(s, s + c):
                # particles beyond r_cut of all of B (the leaf straddles the cutoff) would
                # be masked for every target: skip them here, at ~1/30 of the cost
                dx = _box_gap(gcx, gwx, sx[j], 0.0, box, half)
                dy = _box_gap(gcy, gwy, sy[j], 0.0, box, half)
                dz = _box_gap(gcz, gwz, sz[j], 0.0, box, half)
                if dx * dx + dy * dy + dz * dz >= rcut2:
                    continue
                tot += 1
                if beyond_soft:
                    if ml == cap_m:
                        _flush_monopoles(mb, ml, t0, t1, tx, ty, tz, gcx, gcy, gcz, sl, box_s,
                                         coef, ax, ay, az, pot)
                        ml = 0
                    _push(mb, ml, sx[j], sy[j], sz[j], sm[j], gcx, gcy, gcz, box, half, sl,
                          smass)
                    ml += 1
                else:
                    if pl == cap_p:
                        _flush_particles(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself, gcx, gcy,
                                         gcz, sl, box_s, coef, ax, ay, az, pot)
                        pl = 0
                    _push(pb, pl, sx[j], sy[j], sz[j], sm[j], gcx, gcy, gcz, box, half, sl,
                          smass)
                    hj = np.float32(sh[j] * sl)
                    pb[4, pl] = hj
                    pb[5, pl] = _F32_ONE / max(hj, _F32_TINY)
                    pidx[pl] = j
                    pl += 1
            node = nodei[node, I_NEXT]
        _flush_monopoles(mb, ml, t0, t1, tx, ty, tz, gcx, gcy, gcz, sl, box_s, coef,
                         ax, ay, az, pot)
        _flush_particles(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself, gcx, gcy, gcz, sl,
                         box_s, coef, ax, ay, az, pot)
        for i in range(t0, t1):
            ax[i] *= a_unit
            ay[i] *= a_unit
            az[i] *= a_unit
            pot[i] *= p_unit
            n_int[i] = tot
