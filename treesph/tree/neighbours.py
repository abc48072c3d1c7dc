"""SPH neighbour candidates on the octree, one walk per group of targets.

A group (a run of tree-ordered particles, see :func:`treesph.tree.build.find_groups`) is
walked once against its tight bounding box; every particle that could be a neighbour of any
target in the group is copied into a flat candidate list (position, index), and the per-target
loops then test exact distances on that list. Two searches (DESIGN.md, "The octree"):

- **gather** (density): j is a candidate when its distance to the group box is < ``radius``
  (the largest support any target may take);
- **symmetric** (forces): when that distance is < max(radius, h_j); nodes are pruned with
  max(radius, node hmax).

The density cuts a group's list once more per subgroup of a few targets
(:func:`within_box`), so that each target scans a shorter list.

Periodic boxes (``box`` > 0 per axis) use the minimum image. The gap between two intervals
along an axis grows with the distance of their centres, so wrapping the centre difference into
[-L/2, L/2] gives the nearest image of a node (or particle) to the group box exactly, for any
sizes. Each candidate is stored at its image nearest the group centre; a target elsewhere in
the group may be nearer another image, which the per-pair loops fix with one +-L
(:func:`min_image`). Exact for supports h < L/2.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit

__all__ = ["gather_candidates", "gather_within", "group_boxes", "min_image", "within_box"]


@njit(cache=True)
def group_boxes(gstart, gend, x, y, z, h, gc, ghw, ghmax):
    """Centre, half-widths and largest h of each group's particles."""
    for g in range(gstart.shape[0]):
        s = gstart[g]
        e = gend[g]
        lo0 = hi0 = x[s]
        lo1 = hi1 = y[s]
        lo2 = hi2 = z[s]
        hm = h[s]
        for k in range(s + 1, e):
            lo0 = min(lo0, x[k])
            hi0 = max(hi0, x[k])
            lo1 = min(lo1, y[k])
            hi1 = max(hi1, y[k])
            lo2 = min(lo2, z[k])
            hi2 = max(hi2, z[k])
            hm = max(hm, h[k])
        gc[g, 0] = 0.5 * (lo0 + hi0)
        gc[g, 1] = 0.5 * (lo1 + hi1)
        gc[g, 2] = 0.5 * (lo2 + hi2)
        ghw[g, 0] = 0.5 * (hi0 - lo0)
        ghw[g, 1] = 0.5 * (hi1 - lo1)
        ghw[g, 2] = 0.5 * (hi2 - lo2)
        ghmax[g] = hm


@njit(cache=True, inline="always")
def _wrap(d, L):
    if L > 0.0:
        return d - L * np.floor(d / L + 0.5)
    return d


@njit(cache=True, inline="always")
def min_image(d, L):
    """d shifted by one period into [-L/2, L/2] (L = 0: open); |d| < L on entry."""
    if L > 0.0:
        if d > 0.5 * L:
            return d - L
        if d < -0.5 * L:
            return d + L
    return d


@njit(cache=True, inline="always")
def _gap(c, hw, lo, hi, L):
    """Distance along one axis between the group box (centre c, half-width hw) and [lo, hi]."""
    d = _wrap(0.5 * (lo + hi) - c, L)
    g = abs(d) - hw - 0.5 * (hi - lo)
    return max(0.0, g)


@njit(cache=True)
def gather_candidates(c0, c1, c2, hw0, hw1, hw2, radius, symmetric, child, nxt, start, count,
                      bmin, bmax, hmax, x, y, z, h, L0, L1, L2, cx, cy, cz, cidx):
    """Fill (cx, cy, cz, cidx) with the candidates of one group; returns their number, or
    -1 when the buffers (of equal length) are too small.

    radius : search radius around the group box (gather: the targets' largest trial support);
    symmetric : also take j whose own support h_j reaches the box (forces);
    L0..L2 : periodic box lengths (0 = open along that axis).
    """
    cap = cidx.shape[0]
    n = 0
    nn = child.shape[0]
    i = 0
    r2 = radius * radius
    while i < nn:
        reach = radius
        if symmetric and hmax[i] > reach:
            reach = hmax[i]
        g0 = _gap(c0, hw0, bmin[i, 0], bmax[i, 0], L0)
        g1 = _gap(c1, hw1, bmin[i, 1], bmax[i, 1], L1)
        g2 = _gap(c2, hw2, bmin[i, 2], bmax[i, 2], L2)
        if g0 * g0 + g1 * g1 + g2 * g2 >= reach * reach:
            i = nxt[i]
            continue
        if child[i] >= 0:
            i += 1
            continue
        for k in range(start[i], start[i] + count[i]):
            # image shift (exactly 0 when open, so candidates keep bitwise positions and
            # pair terms stay antisymmetric)
            s0 = L0 * np.floor((x[k] - c0) / L0 + 0.5) if L0 > 0.0 else 0.0
            s1 = L1 * np.floor((y[k] - c1) / L1 + 0.5) if L1 > 0.0 else 0.0
            s2 = L2 * np.floor((z[k] - c2) / L2 + 0.5) if L2 > 0.0 else 0.0
            px = x[k] - s0
            py = y[k] - s1
            pz = z[k] - s2
            d0 = px - c0
            d1 = py - c1
            d2 = pz - c2
            e0 = abs(d0) - hw0
            e1 = abs(d1) - hw1
            e2 = abs(d2) - hw2
            e0 = max(0.0, e0)
            e1 = max(0.0, e1)
            e2 = max(0.0, e2)
            q = e0 * e0 + e1 * e1 + e2 * e2
            if q < r2 or (symmetric and q < h[k] * h[k]):
                if n >= cap:
                    return -1
                cx[n] = px
                cy[n] = py
                cz[n] = pz
                cidx[n] = k
                n += 1
        i = nxt[i]
    return n


@njit(cache=True, inline="always")
def _shift(d, L):
    """The multiple of L that brings d nearest 0 (0 when open): d - _shift(d, L) = _wrap(d, L)."""
    if L > 0.0:
        return L * np.floor(d / L + 0.5)
    return 0.0


@njit(cache=True, inline="always")
def _append_near(px, py, pz, k, n, c0, c1, c2, hw0, hw1, hw2, r2, cx, cy, cz, cidx):
    """Write candidate k at (px, py, pz) to slot n and return n + 1 if it lies within
    sqrt(r2) of the box (c, hw), else n: always write, advance only when inside (no
    mispredicted branch; the caller keeps n + the leaf's size within the buffers)."""
    nu = np.uint64(n)
    e0 = max(0.0, abs(px - c0) - hw0)
    e1 = max(0.0, abs(py - c1) - hw1)
    e2 = max(0.0, abs(pz - c2) - hw2)
    cx[nu] = px
    cy[nu] = py
    cz[nu] = pz
    cidx[nu] = k
    return n + (e0 * e0 + e1 * e1 + e2 * e2 < r2)


@njit(cache=True)
def gather_within(c0, c1, c2, hw0, hw1, hw2, radius, child, nxt, start, count, bmin, bmax,
                  x, y, z, L0, L1, L2, cx, cy, cz, cidx):
    """The gather search of :func:`gather_candidates` (``symmetric`` False): the same
    candidates at the same images in the same order (barring a rounding tie at exactly half a
    period from the group centre, beyond any search radius when images are exact), faster: a
    leaf whose nearest image (to the group centre) lies wholly inside the half-open period
    around the centre gives every particle that leaf's image shift (each particle's own
    floor() would give the same), so the per-particle floors go;
    candidates are appended without a branch. Returns their number, or -1 when a leaf might
    not fit in the buffers (slightly conservative: counts the whole leaf).
    """
    cap = cidx.shape[0]
    n = 0
    nn = child.shape[0]
    i = 0
    r2 = radius * radius
    while i < nn:
        lo0 = bmin[i, 0]
        hi0 = bmax[i, 0]
        lo1 = bmin[i, 1]
        hi1 = bmax[i, 1]
        lo2 = bmin[i, 2]
        hi2 = bmax[i, 2]
        m0 = 0.5 * (lo0 + hi0) - c0
        m1 = 0.5 * (lo1 + hi1) - c1
        m2 = 0.5 * (lo2 + hi2) - c2
        s0 = _shift(m0, L0)
        s1 = _shift(m1, L1)
        s2 = _shift(m2, L2)
        # gap between the group box and the node's nearest image (as _gap)
        g0 = max(0.0, abs(m0 - s0) - hw0 - 0.5 * (hi0 - lo0))
        g1 = max(0.0, abs(m1 - s1) - hw1 - 0.5 * (hi1 - lo1))
        g2 = max(0.0, abs(m2 - s2) - hw2 - 0.5 * (hi2 - lo2))
        if g0 * g0 + g1 * g1 + g2 * g2 >= r2:
            i = nxt[i]
            continue
        if child[i] >= 0:
            i += 1
            continue
        a = start[i]
        b = a + count[i]
        if n + (b - a) > cap:
            return -1
        uni = ((L0 == 0.0 or (lo0 - s0 - c0 > -0.5 * L0 and hi0 - s0 - c0 < 0.5 * L0))
               and (L1 == 0.0 or (lo1 - s1 - c1 > -0.5 * L1 and hi1 - s1 - c1 < 0.5 * L1))
               and (L2 == 0.0 or (lo2 - s2 - c2 > -0.5 * L2 and hi2 - s2 - c2 < 0.5 * L2)))
        # two loops (the test of ``uni`` stays out of them) over unsigned indices (numba's
        # fix-up of negative indices, never needed here, doubled the loops' instructions)
        if uni:
            for k in range(a, b):
                ku = np.uint64(k)
                n = _append_near(x[ku] - s0, y[ku] - s1, z[ku] - s2, k, n, c0, c1, c2, hw0,
                                 hw1, hw2, r2, cx, cy, cz, cidx)
        else:
            for k in range(a, b):
                ku = np.uint64(k)
                n = _append_near(x[ku] - _shift(x[ku] - c0, L0), y[ku] - _shift(y[ku] - c1, L1),
                                 z[ku] - _shift(z[ku] - c2, L2), k, n, c0, c1, c2, hw0, hw1,
                                 hw2, r2, cx, cy, cz, cidx)
        i = nxt[i]
    return n


@njit(cache=True, inline="always")
def within_box(cx, cy, cz, nc, b0, b1, b2, w0, w1, w2, r2, L0, L1, L2, exact, sx, sy, sz, sj,
               tmp):
    """Copy to (sx, sy, sz, sj) the candidates (cx, cy, cz)[:nc] whose distance to the box of
    centre (b0, b1, b2) and half-widths (w0, w1, w2) is below sqrt(r2), in their order, with
    their index jj; returns their number. A sub-list of a group's list for a few of its
    targets (the box of those targets, r2 their largest search radius squared): every
    candidate within that radius of one of them is kept. The box distance is measured from
    the stored image (every target's nearest when ``exact``, see :func:`images_exact`), else
    from the image nearest the box centre, which is never farther from the box than a
    target's nearest image of the candidate is from that target. Two passes: the squared
    box distances into ``tmp`` (a loop that vectorises), then a branch-free compaction
    (always write, advance when inside): buffers of nc entries suffice.
    """
    if exact:
        for jj in range(nc):
            g0 = max(0.0, abs(cx[jj] - b0) - w0)
            g1 = max(0.0, abs(cy[jj] - b1) - w1)
            g2 = max(0.0, abs(cz[jj] - b2) - w2)
            tmp[jj] = g0 * g0 + g1 * g1 + g2 * g2
    else:
        for jj in range(nc):
            g0 = max(0.0, abs(min_image(cx[jj] - b0, L0)) - w0)
            g1 = max(0.0, abs(min_image(cy[jj] - b1, L1)) - w1)
            g2 = max(0.0, abs(min_image(cz[jj] - b2, L2)) - w2)
            tmp[jj] = g0 * g0 + g1 * g1 + g2 * g2
    ns = 0
    for jj in range(nc):
        sx[ns] = cx[jj]
        sy[ns] = cy[jj]
        sz[ns] = cz[jj]
        sj[ns] = jj
        ns += tmp[jj] < r2
    return ns


@njit(cache=True, inline="always")
def group_reach(s, e, mask, h):
    """(largest h of the targets k in [s, e) with mask[k], whether there is any)."""
    hg = 0.0
    anyt = False
    for k in range(s, e):
        if mask[k]:
            anyt = True
            hg = max(hg, h[k])
    return hg, anyt


@njit(cache=True, inline="always")
def images_exact(reach, hw0, hw1, hw2, L0, L1, L2):
    """Whether the candidates' stored images (nearest the group centre) are every target's
    nearest: true when the search reach plus the group's extent stays below half the box
    along every periodic axis (always true when open)."""
    ext = reach + 2.0 * max(hw0, hw1, hw2)
    return ((L0 == 0.0 or ext < 0.5 * L0) and (L1 == 0.0 or ext < 0.5 * L1)
            and (L2 == 0.0 or ext < 0.5 * L2))


@njit(cache=True, inline="always")
def distances2(xi, yi, zi, cx, cy, cz, nc, L0, L1, L2, exact, out):
    """out[:nc] = squared distances from (xi, yi, zi) to the candidates: a branch-free loop
    that vectorises when ``exact`` (see :func:`images_exact`), else with :func:`min_image`."""
    if exact:
        for jj in range(nc):
            dx = xi - cx[jj]
            dy = yi - cy[jj]
            dz = zi - cz[jj]
            out[jj] = dx * dx + dy * dy + dz * dz
    else:
        for jj in range(nc):
            dx = min_image(xi - cx[jj], L0)
            dy = min_image(yi - cy[jj], L1)
            dz = min_image(zi - cz[jj], L2)
            out[jj] = dx * dx + dy * dy + dz * dz
