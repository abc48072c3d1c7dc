"""SPH density by summation with the smoothing length set by a fixed kernel mass.

For each target i, h_i (the kernel's support radius) solves

    F(h) = (4 pi / 3) h^3 rho_i(h) / m_i - N = 0,   rho_i(h) = sum_j m_j W(|r_ij|, h)

(Springel & Hernquist 2002, eq. 6-7; GADGET-2 keeps the neighbour *mass* in the kernel fixed,
DesNumNgb = N). F rises monotonically with h (h^3 W(r, h) grows with h for every kernel here)
from 4/3 pi sigma f(0) - N < 0, so the root is unique: Newton–Raphson, falling back to bisection
whenever a step leaves the bracket. The step is Newton's on ln N(h) = ln N against ln h
(N = (4 pi/3) h^3 rho / m), exact when N grows as a power of h, which a nearly uniform
neighbourhood does: from guesses within 3% it takes 2.6 sums on average against Newton's
2.9 on F(h) (benchmarks/hydro.py's particles). Converged when
|dh| < tol h (then the new h, whose error is ~dh^2/h, is taken). Then, at that h:

- grad-h term (Springel & Hernquist 2002, eq. 8; Price 2012, eq. 30):
  Omega_i = 1 + h_i / (3 rho_i) d rho_i / d h_i;
- velocity divergence and curl (for the Balsara switch and the prediction of inactive
  particles' rho and h):  rho_i div v_i = sum_j m_j (v_j - v_i) . grad_i W_ij,
  rho_i curl v_i = sum_j m_j (v_i - v_j) x grad_i W_ij  (Monaghan 1992, eq. 4.2).

One walk per group of targets gathers candidates within a search radius R of the group box
(``grow`` x the largest trial h); targets whose root lies beyond R retry with a larger R.
The group's list is then cut, once per subgroup of a few neighbouring targets, to the
candidates within the subgroup's own radius of its box (benchmarks/hydro.py's particles: a
walk group of ~50 targets shares one walk and a list of ~600 candidates, a subgroup of ~9 a
list of ~290; ~74 lie within a target's radius). Per target: squared
distances to the subgroup's list (a vectorised pass), a branch-free compaction of those
within the target's own radius, then the iteration runs over that short list with
branch-free kernel sums (f and f' vanish beyond the support), and one last pass at the
solution, over contiguous copies of the separations and velocity differences (so that it
vectorises), adds div v and curl v.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from .._jit import njit
from .._softening import FASTMATH
from ..kernels import kernel_df, kernel_f, kernel_sigma
from ..tree.neighbours import distances2, gather_within, images_exact, min_image, within_box

__all__ = ["density_kernel"]


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _sums(kind, h, rloc, mloc, n):
    """(rho, d rho / d h) at support h over the target's local candidates (distances rloc).
    Branch-free: kernel_f and kernel_df are 0 for q >= 1, so the loop vectorises."""
    s = kernel_sigma(kind)
    hinv = 1.0 / h
    rho = 0.0
    drho = 0.0
    for k in range(n):
        q = rloc[k] * hinv
        f = kernel_f(kind, q)
        rho += mloc[k] * f
        drho += mloc[k] * (3.0 * f + q * kernel_df(kind, q))
    h3 = hinv * hinv * hinv
    return s * rho * h3, -s * drho * h3 * hinv


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _step(c, n_ngb, h, rho, drho):
    """(next h, F): Newton in ln h on ln N = ln n_ngb with N = c h^3 rho, d ln N / d ln h =
    3 + h rho'/rho; next h = -1 where that slope is not positive (the caller bisects)."""
    N = c * h * h * h * rho
    g = 3.0 + h * drho / rho
    if g > 0.0 and N > 0.0:
        return h * math.exp(-math.log(N / n_ngb) / g), N - n_ngb
    return -1.0, N - n_ngb


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _solve_h(kind, n_ngb, mi, h0, hmin, hmax_search, tol, max_iter, rloc, mloc, n):
    """Root of F(h) on [hmin, hmax_search]. Returns (h, status): status 0 converged, 1 the root
    lies beyond hmax_search (retry with a larger radius), 2 not converged in max_iter,
    3 clamped at hmin."""
    c = 4.0 * math.pi / 3.0 / mi
    lo = 0.0
    hi = hmax_search
    hi_known = False
    h = min(max(h0, hmin), hmax_search)
    for it in range(max_iter):
        rho, drho = _sums(kind, h, rloc, mloc, n)
        hn, F = _step(c, n_ngb, h, rho, drho)
        if F < 0.0:
            lo = h
        else:
            hi = h
            hi_known = True
        # a step below tol is taken even onto a bracket end: with the ln h step the root is
        # often hit to round-off, and hn == h == lo would otherwise send the iteration off to
        # bisect (or double) and reconverge to a different last bit (mirror images then differ)
        small = hn > 0.0 and abs(hn - h) < tol * h
        if not (hn > lo and hn < hi) and not small:
            if hi_known:
                hn = 0.5 * (lo + hi)
            else:
                # no upper bracket yet: the root is above h; test the search limit
                if h >= hmax_search:
                    return h, 1
                hn = min(2.0 * h, hmax_search)
        if abs(hn - h) < tol * h:
            h = hn
            if h <= hmin:
                return hmin, 3
            return h, 0
        if hn <= hmin and F > 0.0:
            # root below the floor: h = hmin
            rho_m, _ = _sums(kind, hmin, rloc, mloc, n)
            if c * hmin * hmin * hmin * rho_m - n_ngb >= 0.0:
                return hmin, 3
        h = hn
    return h, 2


@njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _final_sums(kind, h, rloc, mloc, dx, dy, dz, ux, uy, uz, n):
    """Sums at the solution h: (sum m f, sum m (3 f + q f'), sum m f'/r (v_j - v_i).r_ij,
    the three components of sum m f'/r (v_i - v_j) x r_ij, count of r < h) over the local
    list: distances rloc, masses mloc, r_ij = (dx, dy, dz), v_j - v_i = (ux, uy, uz), all
    contiguous so that the loop vectorises. Branch-free (terms vanish for r >= h; r = 0, the
    target itself, gets no gradient)."""
    hinv = 1.0 / h
    r_ = 0.0
    dr_ = 0.0
    dv = 0.0
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    cnt = 0
    for q_ in range(n):
        r = rloc[q_]
        mj = mloc[q_]
        q = r * hinv
        f = kernel_f(kind, q)
        df = kernel_df(kind, q)
        cnt += r < h
        r_ += mj * f
        dr_ += mj * (3.0 * f + q * df)
        # grad_i W_ij = (sigma/h^4) f'(q) r_ij / r, r_ij = r_i - r_j
        fac = mj * df * (1.0 / r if r > 0.0 else 0.0)
        rx = dx[q_]
        ry = dy[q_]
        rz = dz[q_]
        vx = ux[q_]
        vy = uy[q_]
        vz = uz[q_]
        dv += fac * (vx * rx + vy * ry + vz * rz)
        # (v_i - v_j) x r_ij
        c0 += fac * (-vy * rz + vz * ry)
        c1 += fac * (-vz * rx + vx * rz)
        c2 += fac * (-vx * ry + vy * rx)
    return r_, dr_, dv, c0, c1, c2, cnt


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def density_kernel(kind, n_ngb, tol, max_iter, hmin, hlimit, grow, gstart, gend, gc, ghw, substart,
                   active, child, nxt, start, count, bmin, bmax, x, y, z, m, vx, vy, vz, h,
                   L0, L1, L2, scratch, iscratch, operm, rho, drho_dh, omega, divv, curl, nngb,
                   hout, stout, status):
    """Density, h, Omega, div v, |curl v| of every active tree-ordered particle.

    ``h`` holds the trial supports on entry and the solutions on exit (active only).
    ``hlimit``: largest support allowed (a periodic box limits it to < L/2); ``grow``: the
    search radius is grow x the trial h (a root beyond it retries with a larger one; 1.1 suits
    a good guess, as in a simulation step, 1.25 a rough one). Walk groups [gstart, gend)
    with boxes (gc, ghw); ``substart`` (bool, tree order) marks where the subgroups that share
    a sub-list begin (every group start among them). Per-particle
    ``status``: 0 converged, 2 not converged in max_iter, 3 clamped at hmin, 4 clamped at
    hlimit, 5 candidate buffer overflow (call again with larger scratch).
    ``scratch`` (19, threads, cap) float64 and ``iscratch`` (3, threads, cap) int64: per-thread
    candidate buffers (see :func:`treesph.hydro.sph.scratch`).
    Results (rho, drho_dh, omega, divv, curl, nngb, and copies of h and status in ``hout``,
    ``stout``) go to index ``operm[k]`` of target k, the caller's order when ``operm`` is the
    tree's perm, so that no scatter pass follows (the stores overlap the sums); an empty
    ``operm`` writes them at k (tree order: ``hout``, ``stout`` may then be ``h``, ``status``).
    """
    ng = gstart.shape[0]
    sg = kernel_sigma(kind)
    scatter = operm.shape[0] > 0
    for g in prange(ng):
        tid = numba.get_thread_id()
        s = gstart[g]
        e = gend[g]
        any_active = False
        hg = 0.0
        for k in range(s, e):
            if active[k]:
                any_active = True
                hg = max(hg, h[k])
                status[k] = 1  # pending
        if not any_active:
            continue
        # the group's candidates (positions at their image nearest the group centre, tree
        # index, and their velocities and masses copied once for all the group's targets)
        cxt = scratch[0, tid]
        cyt = scratch[1, tid]
        czt = scratch[2, tid]
        cvx = scratch[3, tid]
        cvy = scratch[4, tid]
        cvz = scratch[5, tid]
        cmt = scratch[6, tid]
        cit = iscratch[0, tid]
        # a subgroup's sub-list (positions, index into the group's list)
        sxt = scratch[7, tid]
        syt = scratch[8, tid]
        szt = scratch[9, tid]
        sjt = iscratch[1, tid]
        # one target: squared distances to the sub-list, then its local list (r, m, index
        # into the group's list, r_ij, v_j - v_i)
        d2t = scratch[10, tid]
        rlt = scratch[11, tid]
        mlt = scratch[12, tid]
        ilt = iscratch[2, tid]
        dxl = scratch[13, tid]
        dyl = scratch[14, tid]
        dzl = scratch[15, tid]
        uxl = scratch[16, tid]
        uyl = scratch[17, tid]
        uzl = scratch[18, tid]
        R = min(grow * hg, hlimit)
        while True:
            nc = gather_within(gc[g, 0], gc[g, 1], gc[g, 2], ghw[g, 0], ghw[g, 1], ghw[g, 2],
                               R, child, nxt, start, count, bmin, bmax, x, y, z, L0, L1, L2,
                               cxt, cyt, czt, cit)
            if nc < 0:
                for k in range(s, e):
                    if active[k] and status[k] == 1:
                        status[k] = 5
                        stout[operm[k] if scatter else k] = 5
                break
            retry = False
            # candidates are stored at their image nearest the group centre: that is every
            # target's nearest image when R + the group's extent stays below half the box
            exact = images_exact(R, ghw[g, 0], ghw[g, 1], ghw[g, 2], L0, L1, L2)
            for jj in range(nc):
                # unsigned: indexing skips numba's negative-index fix-up (the indices here
                # are >= 0), which kept these gathers slow
                j = np.uint64(cit[jj])
                cvx[jj] = vx[j]
                cvy[jj] = vy[j]
                cvz[jj] = vz[j]
                cmt[jj] = m[j]
            e0 = s
            while e0 < e:
                # the subgroup [s0, e0): its pending targets' box and largest search radius
                s0 = e0
                e0 = s0 + 1
                while e0 < e and not substart[e0]:
                    e0 += 1
                anyp = False
                lo0 = lo1 = lo2 = np.inf
                hi0 = hi1 = hi2 = -np.inf
                hs = 0.0
                for k in range(s0, e0):
                    if active[k] and status[k] == 1:
                        anyp = True
                        lo0 = min(lo0, x[k])
                        hi0 = max(hi0, x[k])
                        lo1 = min(lo1, y[k])
                        hi1 = max(hi1, y[k])
                        lo2 = min(lo2, z[k])
                        hi2 = max(hi2, z[k])
                        hs = max(hs, h[k])
                if not anyp:
                    continue
                Rs = min(grow * hs, R)
                ns = within_box(cxt, cyt, czt, nc, 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1),
                                0.5 * (lo2 + hi2), 0.5 * (hi0 - lo0), 0.5 * (hi1 - lo1),
                                0.5 * (hi2 - lo2), Rs * Rs, L0, L1, L2, exact, sxt, syt, szt,
                                sjt, d2t)
                for k in range(s0, e0):
                    if not (active[k] and status[k] == 1):
                        continue
                    xi = x[k]
                    yi = y[k]
                    zi = z[k]
                    # own search radius: room to grow by ``grow``, within the group's
                    Rk = min(grow * h[k], R)
                    R2 = Rk * Rk
                    distances2(xi, yi, zi, sxt, syt, szt, ns, L0, L1, L2, exact, d2t)
                    # compaction without a branch: always write, advance when inside
                    # (nl <= jj < ns <= cap, so the write stays in the buffer); only the
                    # position in the sub-list is stored, the rest is gathered for the kept
                    nl = 0
                    for jj in range(ns):
                        ilt[nl] = jj
                        nl += d2t[jj] < R2
                    for q_ in range(nl):
                        jj = np.uint64(ilt[q_])
                        rlt[q_] = d2t[jj]
                        ilt[q_] = sjt[jj]  # now the index into the group's list
                    for q_ in range(nl):
                        rlt[q_] = math.sqrt(rlt[q_])
                    for q_ in range(nl):
                        mlt[q_] = cmt[np.uint64(ilt[q_])]
                    hk, st = _solve_h(kind, n_ngb, m[k], h[k], hmin, Rk, tol, max_iter, rlt,
                                      mlt, nl)
                    if st == 1:
                        if Rk >= hlimit:
                            st = 4
                            hk = hlimit
                        else:
                            h[k] = Rk
                            retry = True
                            continue
                    h[k] = hk
                    status[k] = st
                    # separation vectors and velocity differences into contiguous arrays, so
                    # that the last sums vectorise
                    vxi = vx[k]
                    vyi = vy[k]
                    vzi = vz[k]
                    # (the test of ``exact`` outside the loops: numba left it inside)
                    if exact:
                        for q_ in range(nl):
                            jj = np.uint64(ilt[q_])
                            dxl[q_] = xi - cxt[jj]
                            dyl[q_] = yi - cyt[jj]
                            dzl[q_] = zi - czt[jj]
                    else:
                        for q_ in range(nl):
                            jj = np.uint64(ilt[q_])
                            dxl[q_] = min_image(xi - cxt[jj], L0)
                            dyl[q_] = min_image(yi - cyt[jj], L1)
                            dzl[q_] = min_image(zi - czt[jj], L2)
                    for q_ in range(nl):
                        jj = np.uint64(ilt[q_])
                        uxl[q_] = cvx[jj] - vxi
                        uyl[q_] = cvy[jj] - vyi
                        uzl[q_] = cvz[jj] - vzi
                    r_, dr_, dv, c0, c1, c2, cnt = _final_sums(kind, hk, rlt, mlt, dxl, dyl, dzl,
                                                               uxl, uyl, uzl, nl)
                    hinv = 1.0 / hk
                    h4 = hinv * hinv * hinv * hinv
                    rk = sg * r_ * hinv * hinv * hinv
                    dk = -sg * dr_ * h4
                    o = operm[k] if scatter else k
                    rho[o] = rk
                    drho_dh[o] = dk
                    omega[o] = 1.0 + hk / (3.0 * rk) * dk
                    divv[o] = sg * h4 * dv / rk
                    curl[o] = sg * h4 * math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) / rk
                    nngb[o] = cnt
                    hout[o] = hk
                    stout[o] = st
            if not retry:
                break
            hg = 0.0
            for k in range(s, e):
                if active[k] and status[k] == 1:
                    hg = max(hg, h[k])
            R = min(grow * hg, hlimit)
