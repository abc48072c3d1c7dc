"""Tree gravity by group walks (Barnes & Hut 1986; Springel 2005 for the criteria).

One walk per *group* of nearby targets (consecutive in Morton order), against the group's
bounding box, fills two flat interaction lists: accepted nodes (monopole + quadrupole) and
particles of opened leaves. Each target of the group then runs two branch-free loops over the
lists. A node accepted for the box is accepted for every target inside it, so the criteria
are conservative per target.

Acceptance of a node of side l, mass M, centre of mass s, for a group box B:
- geometric: l < theta * d, d = distance from s to B;
- relative (GADGET-2, Springel 2005 eq. 18): G M l^2 / d^4 <= alpha * min_B |a_old|;
- always: B does not touch the node's cube grown to 1.2 l (GADGET-2's guard against a
  target inside or next to a node whose centre of mass is far from its centre);
- spline softening: B is farther than max(h_B, h_node) from the node's tight bounding box, so
  every accepted interaction is exactly Newtonian. (Plummer-softened nodes use the softened
  monopole with eps = max(eps_i, eps_node).)

Softened pairs (near particles) use h_ij = max(h_i, h_j) (GADGET-2), or with ``pair_mean`` the
average of the two softened interactions, f_ij = [f(r, h_i) + f(r, h_j)] / 2 (Price &
Monaghan 2007, MNRAS 374, 1347: phi_ij = [phi(r, h_i) + phi(r, h_j)] / 2), symmetric in
i and j. Node acceptance is the same for both rules: a pair beyond both supports is Newtonian
under either.

Node multipole field at d = x - s (Springel et al. 2001, eq. 9; Q traceless):
  phi = -G [M/r + (d.Q.d) / (2 r^5)],
  a   = -G [M d / r^3 - Q.d / r^5 + 5 (d.Q.d) d / (2 r^7)].
"""

import numba
import numpy as np
from numba import prange

from .._jit import njit

from .._softening import FASTMATH, KERNEL_PLUMMER, KERNEL_SPLINE, softened_pair32

CRITERION_GEOMETRIC = 0
CRITERION_RELATIVE = 1

# packed node record (pack_nodes): float fields ...
F_COM = 0
F_MASS = 3
F_SIDE = 4
F_CENTER = 5
F_BMIN = 8
F_BMAX = 11
F_SOFT = 14
F_HMAX = 15
F_QUAD = 16
NODE_F = 24  # 3 cache lines; quadrupole last, read only for accepted nodes
# ... and integer fields
I_NEXT = 0
I_CHILD = 1
I_START = 2
I_COUNT = 3
NODE_I = 4

# node-list fields: x y z m qxx qyy qzz qxy qxz qyz eps
_NF = 11
# near-particle list: x y z m h hinv (rows 0-5; row 10 is scratch)


@njit(cache=True, inline="always")
def _gap(lo, hi, a_lo, a_hi):
    """Gap between intervals [lo, hi] and [a_lo, a_hi] (0 if they overlap)."""
    return max(a_lo - hi, 0.0, lo - a_hi)


_F32_ONE = np.float32(1.0)
_F32_HALF = np.float32(0.5)
_F32_5_2 = np.float32(2.5)
_F32_ZERO = np.float32(0.0)
_F32_TINY = np.float32(1e-30)
# single precision, and approximate reciprocal square roots (refined by LLVM's Newton step)
FASTMATH32 = FASTMATH | {"afn"}


@njit(cache=True, fastmath=FASTMATH32, error_model="numpy")
def _flush_monopoles(nb, nl, t0, t1, tx, ty, tz, th, cx, cy, cz, sl, kernel, ax, ay, az, pot):
    """Far field of a list of monopoles, in float32 (8 lanes per AVX2 vector instead of 4).

    Source and target coordinates are taken relative to the group's centre (cx, cy, cz) and
    scaled by ``sl`` = 1 / box size (masses by 1 / total mass), in float64 before rounding:
    single precision then costs ~1e-7 of each separation, not of the coordinates, and no unit
    system can over- or underflow it. The tree error it adds to is ~1e-3. Each target's sums
    go to float64.
    """
    plummer = kernel == KERNEL_PLUMMER
    for i in range(t0, t1):
        xi = np.float32((tx[i] - cx) * sl)
        yi = np.float32((ty[i] - cy) * sl)
        zi = np.float32((tz[i] - cz) * sl)
        hi = np.float32(th[i] * sl)
        sax = _F32_ZERO
        say = _F32_ZERO
        saz = _F32_ZERO
        sp = _F32_ZERO
        for k in range(nl):
            dx = xi - nb[0, k]
            dy = yi - nb[1, k]
            dz = zi - nb[2, k]
            e = max(hi, nb[10, k])
            r2 = dx * dx + dy * dy + dz * dz + (e * e if plummer else _F32_ZERO)
            rinv = _F32_ONE / np.sqrt(r2)
            m = nb[3, k]
            mr3 = m * rinv * rinv * rinv
            sax -= mr3 * dx
            say -= mr3 * dy
            saz -= mr3 * dz
            sp -= m * rinv
        ax[i] += np.float64(sax)
        ay[i] += np.float64(say)
        az[i] += np.float64(saz)
        pot[i] += np.float64(sp)


@njit(cache=True, fastmath=FASTMATH32, error_model="numpy")
def _flush_quadrupoles(nb, nl, t0, t1, tx, ty, tz, th, cx, cy, cz, sl, kernel, ax, ay, az, pot):
    """As :func:`_flush_monopoles`, plus each node's traceless quadrupole (module docstring).

    A separate loop rather than a flag: a branch in the loop body kept LLVM from vectorising.
    """
    plummer = kernel == KERNEL_PLUMMER
    for i in range(t0, t1):
        xi = np.float32((tx[i] - cx) * sl)
        yi = np.float32((ty[i] - cy) * sl)
        zi = np.float32((tz[i] - cz) * sl)
        hi = np.float32(th[i] * sl)
        sax = _F32_ZERO
        say = _F32_ZERO
        saz = _F32_ZERO
        sp = _F32_ZERO
        for k in range(nl):
            dx = xi - nb[0, k]
            dy = yi - nb[1, k]
            dz = zi - nb[2, k]
            e = max(hi, nb[10, k])
            r2 = dx * dx + dy * dy + dz * dz + (e * e if plummer else _F32_ZERO)
            rinv = _F32_ONE / np.sqrt(r2)
            rinv2 = rinv * rinv
            m = nb[3, k]
            qx = nb[4, k] * dx + nb[7, k] * dy + nb[8, k] * dz
            qy = nb[7, k] * dx + nb[5, k] * dy + nb[9, k] * dz
            qz = nb[8, k] * dx + nb[9, k] * dy + nb[6, k] * dz
            dqd = dx * qx + dy * qy + dz * qz
            r3 = rinv * rinv2
            r5 = r3 * rinv2
            # (dqd / r^2) first: r^-7 of a far node can be subnormal in float32, and
            # subnormal arithmetic is ~100x slower
            c = m * r3 + _F32_5_2 * (dqd * rinv2) * r5
            sax += qx * r5 - c * dx
            say += qy * r5 - c * dy
            saz += qz * r5 - c * dz
            sp -= m * rinv + _F32_HALF * dqd * r5
        ax[i] += np.float64(sax)
        ay[i] += np.float64(say)
        az[i] += np.float64(saz)
        pot[i] += np.float64(sp)


@njit(cache=True, inline="always")
def _flush_nodes(nb, nl, t0, t1, tx, ty, tz, th, cx, cy, cz, sl, kernel, use_quad,
                 ax, ay, az, pot):
    if use_quad:
        _flush_quadrupoles(nb, nl, t0, t1, tx, ty, tz, th, cx, cy, cz, sl, kernel,
                           ax, ay, az, pot)
    else:
        _flush_monopoles(nb, nl, t0, t1, tx, ty, tz, th, cx, cy, cz, sl, kernel,
                         ax, ay, az, pot)


@njit(cache=True, fastmath=FASTMATH32, error_model="numpy")
def _flush_particles(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself, cx, cy, cz, sl, kernel,
                     ax, ay, az, pot):
    """Softened near field (particles within some softening length of the group), float32.

    Coordinates relative to the group centre and scaled by ``sl`` (1 / box size) as in the
    other lists; the pair of a target with itself (``pidx == tself``) is masked out.
    """
    for i in range(t0, t1):
        xi = np.float32((tx[i] - cx) * sl)
        yi = np.float32((ty[i] - cy) * sl)
        zi = np.float32((tz[i] - cz) * sl)
        hi = np.float32(th[i] * sl)
        hii = _F32_ONE / max(hi, _F32_TINY)
        js = np.int32(tself[i])
        sax = _F32_ZERO
        say = _F32_ZERO
        saz = _F32_ZERO
        sp = _F32_ZERO
        for k in range(pl):
            dx = xi - pb[0, k]
            dy = yi - pb[1, k]
            dz = zi - pb[2, k]
            notself = pidx[k] != js
            r2 = dx * dx + dy * dy + dz * dz
            r2 = r2 if notself else _F32_ONE
            f, p = softened_pair32(r2, max(hi, pb[4, k]), min(hii, pb[5, k]), kernel)
            w = pb[3, k] if notself else _F32_ZERO
            wf = w * f
            sax -= wf * dx
            say -= wf * dy
            saz -= wf * dz
            sp += w * p
        ax[i] += np.float64(sax)
        ay[i] += np.float64(say)
        az[i] += np.float64(saz)
        pot[i] += np.float64(sp)


@njit(cache=True, fastmath=FASTMATH32, error_model="numpy")
def _flush_particles_mean(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself, cx, cy, cz, sl, kernel,
                          ax, ay, az, pot):
    """:func:`_flush_particles` with the averaged pair rule [f(r, h_i) + f(r, h_j)] / 2.

    A separate loop (not a flag in the loop body), so the default max rule compiles exactly
    as before; two softened pairs per interaction instead of one.
    """
    for i in range(t0, t1):
        xi = np.float32((tx[i] - cx) * sl)
        yi = np.float32((ty[i] - cy) * sl)
        zi = np.float32((tz[i] - cz) * sl)
        hi = np.float32(th[i] * sl)
        hii = _F32_ONE / max(hi, _F32_TINY)
        js = np.int32(tself[i])
        sax = _F32_ZERO
        say = _F32_ZERO
        saz = _F32_ZERO
        sp = _F32_ZERO
        for k in range(pl):
            dx = xi - pb[0, k]
            dy = yi - pb[1, k]
            dz = zi - pb[2, k]
            notself = pidx[k] != js
            r2 = dx * dx + dy * dy + dz * dz
            r2 = r2 if notself else _F32_ONE
            fi, p_i = softened_pair32(r2, hi, hii, kernel)
            fj, p_j = softened_pair32(r2, pb[4, k], pb[5, k], kernel)
            w = (_F32_HALF * pb[3, k]) if notself else _F32_ZERO
            wf = w * (fi + fj)
            sax -= wf * dx
            say -= wf * dy
            saz -= wf * dz
            sp += w * (p_i + p_j)
        ax[i] += np.float64(sax)
        ay[i] += np.float64(say)
        az[i] += np.float64(saz)
        pot[i] += np.float64(sp)


@njit(cache=True, inline="always")
def _push_monopole(buf, n, x, y, z, m, soft, sl, sm):
    buf[0, n] = np.float32(x * sl)
    buf[1, n] = np.float32(y * sl)
    buf[2, n] = np.float32(z * sl)
    buf[3, n] = np.float32(m * sm)
    buf[10, n] = np.float32(soft * sl)


@njit(parallel=True, cache=True, error_model="numpy")
def walk_gravity(
    g_start, g_end,
    tx, ty, tz, th, taold, tself,
    nodef, nodei,
    sx, sy, sz, smass, sh,
    kernel, criterion, G, theta, alpha, use_quad, min_len, sm, pair_mean,
    nbuf, mbuf, pbuf, ibuf,
    ax, ay, az, pot, n_node_int, n_part_int,
):
    """Accelerations and potentials of targets [g_start[g], g_end[g]) for every group g.

    Targets are SoA arrays (``th``: softening support of each target;
    ``taold``: |a_old| for the relative criterion; ``tself``: tree index of the target itself
    among the sources, or -1). The float32 lists of a group are in units of the group's size
    (at least ``min_len``) centred on it, masses in units of 1/``sm`` (the total mass), so no
    unit system over- or underflows them; results come back in code units. Only a pair closer
    than ~1e-12 of its group's size without softening can overflow: its target's result is
    then non-finite, and the caller recomputes it in float64. Node data are packed per node (:func:`pack_nodes`), so a visit
    touches one or two cache lines instead of one in each of a dozen arrays.

    Three per-thread lists, flushed whenever full (so any tree depth works): accepted nodes
    (float32, quadrupoles), particles of opened leaves that lie entirely outside every softening
    length of the group (float32 monopoles: exactly Newtonian for the spline; for Plummer, every
    leaf not touching the group box), and the remaining near particles (float64, softened,
    self-pair masked; ``pair_mean``: averaged pairs, see the module docstring). Outputs are
    overwritten; ``n_node_int``/``n_part_int`` get each target's
    node and particle interaction counts.
    """
    ng = g_start.shape[0]
    nn = nodei.shape[0]
    cap_n = nbuf.shape[2]
    cap_p = pbuf.shape[2]
    theta2 = theta * theta
    spline = kernel == KERNEL_SPLINE
    for g in prange(ng):
        tid = numba.get_thread_id()
        nb = nbuf[tid]
        mb = mbuf[tid]
        pb = pbuf[tid]
        pidx = ibuf[tid]
        t0 = g_start[g]
        t1 = g_end[g]
        gx0 = gx1 = tx[t0]
        gy0 = gy1 = ty[t0]
        gz0 = gz1 = tz[t0]
        hg = 0.0
        amin = np.inf
        for i in range(t0, t1):
            gx0 = min(gx0, tx[i])
            gy0 = min(gy0, ty[i])
            gz0 = min(gz0, tz[i])
            gx1 = max(gx1, tx[i])
            gy1 = max(gy1, ty[i])
            gz1 = max(gz1, tz[i])
            hg = max(hg, th[i])
            amin = min(amin, taold[i])
            ax[i] = 0.0
            ay[i] = 0.0
            az[i] = 0.0
            pot[i] = 0.0
        gcx = 0.5 * (gx0 + gx1)
        gcy = 0.5 * (gy0 + gy1)
        gcz = 0.5 * (gz0 + gz1)
        sl = 1.0 / max(gx1 - gx0, gy1 - gy0, gz1 - gz0, hg, min_len)
        sq = sm * sl * sl  # quadrupole scale
        a_unit = G * sl * sl / sm  # scaled -> code units
        p_unit = G * sl / sm
        nl = 0
        ml = 0
        pl = 0
        tot_n = 0
        tot_p = 0
        node = 0
        while node < nn:
            rec = nodef[node]
            l = rec[F_SIDE]
            cmx = rec[F_COM]
            cmy = rec[F_COM + 1]
            cmz = rec[F_COM + 2]
            mnode = rec[F_MASS]
            dx = _gap(gx0, gx1, cmx, cmx)
            dy = _gap(gy0, gy1, cmy, cmy)
            dz = _gap(gz0, gz1, cmz, cmz)
            d2 = dx * dx + dy * dy + dz * dz
            if criterion == CRITERION_RELATIVE:
                ok = G * mnode * l * l <= alpha * amin * d2 * d2
            else:
                ok = l * l < theta2 * d2
            if ok:
                # GADGET-2's guard: never accept a node whose cube, grown to 1.2 l, touches B
                half = 0.6 * l
                ccx = rec[F_CENTER]
                ccy = rec[F_CENTER + 1]
                ccz = rec[F_CENTER + 2]
                if (_gap(gx0, gx1, ccx - half, ccx + half) == 0.0
                        and _gap(gy0, gy1, ccy - half, ccy + half) == 0.0
                        and _gap(gz0, gz1, ccz - half, ccz + half) == 0.0):
                    ok = False
            leaf = nodei[node, I_CHILD] < 0
            far = False
            if leaf or (ok and spline):
                # is the group box farther from the node's particles than any softening?
                hs = max(hg, rec[F_SOFT])
                dx = _gap(gx0, gx1, rec[F_BMIN], rec[F_BMAX])
                dy = _gap(gy0, gy1, rec[F_BMIN + 1], rec[F_BMAX + 1])
                dz = _gap(gz0, gz1, rec[F_BMIN + 2], rec[F_BMAX + 2])
                gap2 = dx * dx + dy * dy + dz * dz
                far = gap2 >= hs * hs if spline else gap2 > 0.0
                if spline and not far:
                    ok = False
            if ok:
                if nl == cap_n:
                    _flush_nodes(nb, nl, t0, t1, tx, ty, tz, th, gcx, gcy, gcz, sl, kernel,
                                 use_quad, ax, ay, az, pot)
                    nl = 0
                _push_monopole(nb, nl, cmx - gcx, cmy - gcy, cmz - gcz, mnode, rec[F_SOFT],
                               sl, sm)
                # Components below 1e-7 M l^2 are round-off of the moment sums (they reach
                # 1e-41 in scaled units): float32 cannot resolve them, and as subnormals they
                # made the quadrupole loop 3x slower. Zero them.
                qcut = 1e-7 * mnode * l * l
                for k in range(6):
                    qk = rec[F_QUAD + k]
                    nb[4 + k, nl] = np.float32(qk * sq) if abs(qk) > qcut else _F32_ZERO
                nl += 1
                tot_n += 1
                node = nodei[node, I_NEXT]
            elif leaf:
                s = nodei[node, I_START]
                c = nodei[node, I_COUNT]
                if far:
                    for j in range(s, s + c):
                        if ml == cap_n:
                            _flush_nodes(mb, ml, t0, t1, tx, ty, tz, th, gcx, gcy, gcz, sl,
                                         kernel, False, ax, ay, az, pot)
                            ml = 0
                        _push_monopole(mb, ml, sx[j] - gcx, sy[j] - gcy, sz[j] - gcz,
                                       smass[j], sh[j], sl, sm)
                        ml += 1
                else:
                    for j in range(s, s + c):
                        if pl == cap_p:
                            if pair_mean:
                                _flush_particles_mean(pb, pidx, pl, t0, t1, tx, ty, tz, th,
                                                      tself, gcx, gcy, gcz, sl, kernel,
                                                      ax, ay, az, pot)
                            else:
                                _flush_particles(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself,
                                                 gcx, gcy, gcz, sl, kernel, ax, ay, az, pot)
                            pl = 0
                        _push_monopole(pb, pl, sx[j] - gcx, sy[j] - gcy, sz[j] - gcz,
                                       smass[j], sh[j], sl, sm)
                        pb[4, pl] = pb[10, pl]
                        pb[5, pl] = _F32_ONE / max(pb[4, pl], _F32_TINY)
                        pidx[pl] = j
                        pl += 1
                tot_p += c
                node = nodei[node, I_NEXT]
            else:
                node += 1
        _flush_nodes(nb, nl, t0, t1, tx, ty, tz, th, gcx, gcy, gcz, sl, kernel, use_quad,
                     ax, ay, az, pot)
        _flush_nodes(mb, ml, t0, t1, tx, ty, tz, th, gcx, gcy, gcz, sl, kernel, False,
                     ax, ay, az, pot)
        if pair_mean:
            _flush_particles_mean(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself, gcx, gcy, gcz,
                                  sl, kernel, ax, ay, az, pot)
        else:
            _flush_particles(pb, pidx, pl, t0, t1, tx, ty, tz, th, tself, gcx, gcy, gcz, sl,
                             kernel, ax, ay, az, pot)
        for i in range(t0, t1):
            ax[i] *= a_unit
            ay[i] *= a_unit
            az[i] *= a_unit
            pot[i] *= p_unit
            n_node_int[i] = tot_n
            n_part_int[i] = tot_p - (1 if tself[i] >= 0 else 0)


def scratch_lists(cap_nodes: int = 4096, cap_particles: int = 4096):
    """Per-thread interaction-list buffers for :func:`walk_gravity`."""
    nt = numba.config.NUMBA_NUM_THREADS
    return (np.empty((nt, _NF, cap_nodes), np.float32), np.empty((nt, _NF, cap_nodes), np.float32),
            np.empty((nt, _NF, cap_particles), np.float32), np.empty((nt, cap_particles), np.int32))


def _aligned_zeros(shape, align=64):
    """Zeros whose rows start on cache-line boundaries (rows are whole cache lines)."""
    n = int(np.prod(shape))
    buf = np.zeros(n + align // 8, np.float64)
    off = (-buf.ctypes.data % align) // 8
    return buf[off:off + n].reshape(shape)


def pack_nodes(tree):
    """The walk's per-node records: (n_nodes, 24) floats and (n_nodes, 4) integers."""
    f = _aligned_zeros((tree.n_nodes, NODE_F))
    f[:, F_COM:F_COM + 3] = tree.com
    f[:, F_MASS] = tree.node_mass
    f[:, F_SIDE] = tree.side
    f[:, F_CENTER:F_CENTER + 3] = tree.center
    f[:, F_BMIN:F_BMIN + 3] = tree.bmin
    f[:, F_BMAX:F_BMAX + 3] = tree.bmax
    f[:, F_SOFT] = tree.softmax
    f[:, F_HMAX] = tree.hmax
    f[:, F_QUAD:F_QUAD + 6] = tree.quad
    i = np.empty((tree.n_nodes, NODE_I), np.int64)
    i[:, I_NEXT] = tree.next
    i[:, I_CHILD] = tree.child
    i[:, I_START] = tree.start
    i[:, I_COUNT] = tree.count
    return f, i
