"""Adaptive gravitational softening of the gas: the zeta terms and the correction force.

Price & Monaghan (2007, MNRAS 374, 1347). Gas particle i is softened by the spline kernel of
support h_i, its SPH support (the GADGET-2 spline of :func:`treesph._softening.spline_pair` is
the potential of the M4 density of support h). Pairs use the mean rule
phi_ij = [phi(r_ij, h_i) + phi(r_ij, h_j)] / 2 (``pair_softening="mean"`` in
:mod:`treesph.gravity`), so the potential energy is

    E_pot = (G/2) sum_i sum_j m_i m_j phi_ij          (j = i included: the self-energy
                                                       (G/2) m_i^2 phi(0, h_i) varies with h_i)

with phi(r, h) = -1/r for r >= h. Because h_i = h_i(rho_i) (fixed kernel mass:
(4 pi/3) h^3 rho = N m, so dh/drho = -h / (3 rho)), the Lagrangian's derivative has a term
through h, which for particle i is

    a_i^corr = -(G/2) sum_j m_j [ zeta_i / Omega_i grad_i W_ij(h_i)
                                  + zeta_j / Omega_j grad_i W_ij(h_j) ],
    zeta_i = (dh_i / drho_i) sum_j m_j d phi(r_ij, h_i) / d h_i      (j = i included),

Omega_i = 1 + h_i / (3 rho_i) d rho_i / d h_i the SPH grad-h term and W the SPH kernel (any
of :mod:`treesph.kernels`). With it the total energy (kinetic + thermal + E_pot) is conserved
by the equations of motion; without it, it is not (docs/adaptive_softening.md). The pair
bracket is the same number seen from i and from j, so m_i a_i^corr + m_j a_j^corr = 0 pair by
pair: momentum is conserved to round-off.

d phi / d h of the spline (phi = phi~(u) / h, u = r / h, GADGET-2's phi~; Springel 2005,
eq. 4; derived here as d phi / d h = -(phi~(u) + u phi~'(u)) / h^2):

    h^2 d phi / d h = 14/5 - 16 u^2 + 48 u^4 - 192/5 u^5                 (0 <= u < 1/2)
                    = 16/5 - 32 u^2 + 64 u^3 - 48 u^4 + 64/5 u^5          (1/2 <= u < 1)
                    = 0                                                    (u >= 1)

(continuous at u = 1/2 and zero at u = 1; > 0: a wider softening is a shallower potential).

Particles of other types (fixed softening) in the mean rule contribute to zeta_i too (their
phi_ij depends on h_i): pass them as ``others``. They feel no correction themselves (the gas
density does not depend on their positions). ``zeta`` here is dimensionless of G: the
acceleration carries the G.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._jit import njit
from ..kernels import kernel_df, kernel_id, kernel_sigma
from ..tree import Octree, build_octree
from .sph import GasTree

__all__ = ["adaptive_softening_terms", "dphi_dh", "softening_correction", "softening_self_energy",
           "softening_zeta"]


@njit(cache=True, inline="always")
def _dphi_dh(r, hinv):
    """d phi(r, h) / d h of the spline softening (module docstring), phi in units of G m."""
    u = r * hinv
    u2 = u * u
    inner = 14.0 / 5.0 + u2 * (-16.0 + u2 * (48.0 - 192.0 / 5.0 * u))
    outer = 16.0 / 5.0 + u2 * (-32.0 + u * (64.0 + u * (-48.0 + 64.0 / 5.0 * u)))
    v = inner if u < 0.5 else (outer if u < 1.0 else 0.0)
    return v * hinv * hinv


@njit(cache=True)
def _dphi_dh_vec(r, h, out):
    for k in range(r.shape[0]):
        out[k] = _dphi_dh(r[k], 1.0 / h[k])


def dphi_dh(r, h):
    """d phi / d h at fixed r of the spline softening of support h (phi -> -1/r), arrays
    broadcast; see the module docstring for the formula."""
    r_arr = np.asarray(r, dtype=np.float64)
    h_arr = np.asarray(h, dtype=np.float64)
    if not np.all(np.isfinite(h_arr) & (h_arr > 0)):
        raise ValueError(f"dphi_dh: h must be finite and > 0, got {h!r}")
    if not np.all(np.isfinite(r_arr) & (r_arr >= 0)):
        raise ValueError(f"dphi_dh: r must be finite and >= 0, got {r!r}")
    rb, hb = np.broadcast_arrays(r_arr, h_arr)
    out = np.empty(rb.size)
    _dphi_dh_vec(np.ascontiguousarray(rb).ravel(), np.ascontiguousarray(hb).ravel(), out)
    return out.reshape(rb.shape) if rb.shape else float(out[0])


@njit(cache=True, inline="always")
def _axis_gap(x, lo, hi, L):
    """Distance along one axis from x to [lo, hi], nearest periodic image (L = 0: open)."""
    d = 0.5 * (lo + hi) - x
    if L > 0.0:
        d -= L * np.floor(d / L + 0.5)
    return max(abs(d) - 0.5 * (hi - lo), 0.0)


@njit(cache=True, inline="always")
def _sep(d, L):
    """Minimum-image separation along one axis (exactly d when open)."""
    if L > 0.0:
        return d - L * np.floor(d / L + 0.5)
    return d


@njit(parallel=True, cache=True)
def softening_zeta(tx, ty, tz, th, child, nxt, start, count, bmin, bmax, sx, sy, sz, sm,
                   L0, L1, L2, out):
    """out[i] = sum_j m_j d phi(r_ij, h_i) / d h_i over the sources of one tree (gather,
    r_ij < h_i; a source at r = 0, the target itself among them, adds its self-term).

    Targets (tx, ty, tz, th) in any order; sources are a tree's particle arrays (tree order)
    with its node arrays. Periodic lengths L0..L2 (0 = open), supports h < L/2.
    """
    nt = tx.shape[0]
    nn = child.shape[0]
    for i in prange(nt):
        xi = tx[i]
        yi = ty[i]
        zi = tz[i]
        hi = th[i]
        hinv = 1.0 / hi
        h2 = hi * hi
        s = 0.0
        node = 0
        while node < nn:
            g0 = _axis_gap(xi, bmin[node, 0], bmax[node, 0], L0)
            g1 = _axis_gap(yi, bmin[node, 1], bmax[node, 1], L1)
            g2 = _axis_gap(zi, bmin[node, 2], bmax[node, 2], L2)
            if g0 * g0 + g1 * g1 + g2 * g2 >= h2:
                node = nxt[node]
                continue
            if child[node] >= 0:
                node += 1
                continue
            for j in range(start[node], start[node] + count[node]):
                dx = _sep(xi - sx[j], L0)
                dy = _sep(yi - sy[j], L1)
                dz = _sep(zi - sz[j], L2)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 < h2:
                    s += sm[j] * _dphi_dh(np.sqrt(r2), hinv)
            node = nxt[node]
        out[i] = s


@njit(parallel=True, cache=True)
def softening_correction(kind, targets, child, nxt, start, count, bmin, bmax, hmax, x, y, z, m,
                         h, c, G, L0, L1, L2, ax, ay, az):
    """Correction accelerations of the tree-ordered gas particles ``targets`` (module
    docstring), with c = zeta / Omega per particle (tree order): fills ax, ay, az[k] for
    targets[k]. Pairs within max(h_i, h_j) (nodes pruned by their hmax); the bracket
    c_i dW/dr(h_i) + c_j dW/dr(h_j) is symmetric, so the pair forces are antisymmetric.
    """
    nt = targets.shape[0]
    nn = child.shape[0]
    sig = kernel_sigma(kind)
    for k in prange(nt):
        i = targets[k]
        xi = x[i]
        yi = y[i]
        zi = z[i]
        hi = h[i]
        hinv = 1.0 / hi
        fi = sig * c[i] * hinv * hinv * hinv * hinv  # c_i sigma / h_i^4
        sx = 0.0
        sy = 0.0
        sz = 0.0
        node = 0
        while node < nn:
            reach = max(hi, hmax[node])
            g0 = _axis_gap(xi, bmin[node, 0], bmax[node, 0], L0)
            g1 = _axis_gap(yi, bmin[node, 1], bmax[node, 1], L1)
            g2 = _axis_gap(zi, bmin[node, 2], bmax[node, 2], L2)
            if g0 * g0 + g1 * g1 + g2 * g2 >= reach * reach:
                node = nxt[node]
                continue
            if child[node] >= 0:
                node += 1
                continue
            for j in range(start[node], start[node] + count[node]):
                dx = _sep(xi - x[j], L0)
                dy = _sep(yi - y[j], L1)
                dz = _sep(zi - z[j], L2)
                r2 = dx * dx + dy * dy + dz * dz
                hj = h[j]
                hm = max(hi, hj)
                if j == i or r2 >= hm * hm or r2 == 0.0:
                    continue  # grad W vanishes at r = 0 for every kernel here
                r = np.sqrt(r2)
                hjinv = 1.0 / hj
                fj = sig * c[j] * hjinv * hjinv * hjinv * hjinv
                b = fi * kernel_df(kind, r * hinv) + fj * kernel_df(kind, r * hjinv)
                w = m[j] * b / r
                sx += w * dx
                sy += w * dy
                sz += w * dz
            node = nxt[node]
        ax[k] = -0.5 * G * sx
        ay[k] = -0.5 * G * sy
        az[k] = -0.5 * G * sz


def _per_particle(name, a, n, *, positive=True):
    arr = np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), (n,)))
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else False)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"adaptive softening: {name} must be finite and > 0; particle index "
                         f"{i} has {arr[i]!r}")
    return arr


def softening_self_energy(mass, h, G: float = 1.0) -> float:
    """The j = i part of E_pot: (G/2) sum_i m_i^2 phi(0, h_i) = -(G/2) sum m_i^2 (14/5) / h_i.

    Add it to (1/2) sum_i m_i pot_i (pot without self-interaction, mean pair rule) for the
    potential energy whose sum with kinetic and thermal energy the correction conserves.
    """
    m = np.asarray(mass, dtype=np.float64)
    hh = np.asarray(h, dtype=np.float64)
    return float(-0.5 * G * np.sum(m * m * (14.0 / 5.0) / hh))


def _others_tree(others, L):
    """The octree over ``others`` = (pos, mass), wrapped into the periodic box (None if
    empty)."""
    opos, omass = others
    opos = np.array(opos, dtype=np.float64)  # a copy: wrapped below
    if opos.ndim != 2 or opos.shape[1] != 3:
        raise ValueError(f"adaptive softening: others' positions must have shape (M, 3), "
                         f"got {opos.shape}")
    if not opos.shape[0]:
        return None
    if not np.all(np.isfinite(opos)):
        raise ValueError("adaptive softening: others' positions must be finite")
    omass = _per_particle("others' mass", omass, opos.shape[0])
    for a in range(3):
        if L[a] > 0:  # into [0, L) like the gas, for the minimum-image gaps
            opos[:, a] = np.mod(opos[:, a], L[a])
    return build_octree(opos, omass)


def adaptive_softening_terms(gas_tree: GasTree, mass, h, rho, omega, *, active=None,
                             G: float = 1.0, kernel: str = "cubic", others=None,
                             clamped=None):
    """zeta (N,) of every gas particle and the correction accelerations (N, 3) of the active
    ones (others 0), caller's order, for a :class:`treesph.hydro.sph.GasTree` over the gas at
    the current positions.

    h, rho, omega: every gas particle's support, density and grad-h term at this time (the
    converged values of :func:`treesph.hydro.sph.density`; inactive ones predicted). The gas
    softening supports are these h. ``kernel``: the SPH kernel of rho and Omega.
    ``others``: optional ``(pos (M, 3), mass (M,))`` of non-gas particles, or an octree over
    them (e.g. :func:`treesph.tree.subtree.subset_tree` of the run's one tree; positions
    inside the periodic box where there is one); with the mean pair rule they enter zeta
    (their interaction with gas particle i depends on h_i).
    ``clamped``: optional bool mask of particles whose h does not follow rho (density status
    3 or 4, clamped at h_min / h_max): dh/drho = 0, so their zeta is 0.
    Sets the tree's h (as :func:`treesph.hydro.sph.hydro_forces` does).
    """
    gt = gas_tree
    n = gt.tree.n_particles
    kind = kernel_id(kernel)
    mass = _per_particle("mass", mass, n)
    h = _per_particle("h", h, n)
    rho = _per_particle("rho", rho, n)
    omega = _per_particle("omega", omega, n)
    if not (np.isfinite(G) and G > 0):
        raise ValueError(f"adaptive softening: G must be finite and > 0, got {G!r}")
    if active is None:
        act = np.ones(n, np.bool_)
    else:
        a = np.asarray(active)
        if a.dtype == np.bool_:
            if a.shape != (n,):
                raise ValueError(f"adaptive softening: active mask must have shape ({n},), "
                                 f"got {a.shape}")
            act = a
        else:
            act = np.zeros(n, np.bool_)
            act[a] = True
    t = gt.tree
    L = gt.box
    to_t = gt.tree_order
    h_t = to_t(h)
    gt.set_h(h_t)
    m_t = to_t(mass)
    # zeta: gather over the gas (self included) and the other particles
    dsum = np.empty(n)
    softening_zeta(t.x, t.y, t.z, h_t, t.child, t.next, t.start, t.count, t.bmin, t.bmax,
                   t.x, t.y, t.z, m_t, L[0], L[1], L[2], dsum)
    if others is not None:
        ot = others if isinstance(others, Octree) else _others_tree(others, L)
        if ot is not None:
            extra = np.empty(n)
            softening_zeta(t.x, t.y, t.z, h_t, ot.child, ot.next, ot.start, ot.count, ot.bmin,
                           ot.bmax, ot.x, ot.y, ot.z, ot.mass, L[0], L[1], L[2], extra)
            dsum += extra
    rho_t = to_t(rho)
    zeta_t = -h_t / (3.0 * rho_t) * dsum
    if clamped is not None:
        cl = np.asarray(clamped, dtype=np.bool_)
        if cl.shape != (n,):
            raise ValueError(f"adaptive softening: clamped must be a bool mask of shape ({n},), "
                             f"got {cl.shape}")
        zeta_t[to_t(cl)] = 0.0
    c_t = zeta_t / to_t(omega)
    targets = np.flatnonzero(to_t(act)).astype(np.int64)
    ax = np.zeros(targets.shape[0])
    ay = np.zeros(targets.shape[0])
    az = np.zeros(targets.shape[0])
    if targets.shape[0]:
        softening_correction(kind, targets, t.child, t.next, t.start, t.count, t.bmin, t.bmax,
                             t.hmax, t.x, t.y, t.z, m_t, h_t, c_t, float(G), L[0], L[1], L[2],
                             ax, ay, az)
    acc_t = np.zeros((n, 3))
    acc_t[targets, 0] = ax
    acc_t[targets, 1] = ay
    acc_t[targets, 2] = az
    return gt.caller_order(zeta_t), gt.caller_order(acc_t)
