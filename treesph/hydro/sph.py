"""Python side of the SPH solver: the gas tree, density with h iteration, and forces.

:func:`density` and :func:`hydro_forces` are the two public calls (both also used by tests and
analysis scripts); :class:`GasTree` is the octree over the gas particles that one force
evaluation shares between them. Equations: :mod:`treesph.hydro.density`,
:mod:`treesph.hydro.forces`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .._jit import njit
from ..kernels import DEFAULT_NGB, KERNELS, kernel_id
from ..tree import build_octree
from ..tree.neighbours import group_boxes
from ..tree.subtree import subset_tree
from .density import density_kernel
from .forces import force_kernel

__all__ = ["DensityResult", "GasTree", "check_box", "density", "hydro_forces"]

DEFAULT_GROUP = 32  # targets per walk: small groups waste fewer candidates on SPH searches
# the density's walk groups and subgroups (GasTree._density_groups): one walk per ~50 targets
# (group_size 64), its candidate list cut once per subgroup of ~9 targets (tree groups of
# size 12) to their own box. Measured at N = 2e5 and 1e6, one thread: walk groups of 48-128
# and subgroups of 8-16 all within ~5% (the noise of the loaded machine), groups of 32 with
# no subgroups 15% slower (docs/benchmarks/hydro.md)
DENSITY_GROUP = 64
DENSITY_SUBGROUP = 12
_CAP0 = 4096  # initial candidate buffer per thread (grown on overflow)
# the density's buffer rows are padded by this many entries (5 cache lines) so that they do
# not all start at the same offset modulo 4 KiB: rows 32 KiB apart compete for the same L1
# sets and alias in the store-to-load check (measured ~3% on the kernel, one thread)
_DPAD = 40


@njit(cache=True, parallel=False)
def _refresh_hmax(start, count, child, nxt, h, hmax):
    """Node hmax from particle supports h (tree order): leaves by their particles, parents
    by their children (children follow their parent in depth-first order)."""
    nn = start.shape[0]
    for i in range(nn - 1, -1, -1):
        if child[i] < 0:
            v = 0.0
            for k in range(start[i], start[i] + count[i]):
                v = max(v, h[k])
            hmax[i] = v
        else:
            v = 0.0
            c = i + 1
            while c < nxt[i]:
                v = max(v, hmax[c])
                c = nxt[c]
            hmax[i] = v


@njit(cache=True, parallel=True)
def _tree_inputs(perm, mass, vel, h, act, m_t, vx, vy, vz, h_t, act_t):
    """The density's inputs in tree order (a_t[k] = a[perm[k]], as Octree.to_tree_order), in
    one parallel pass: mass, the three velocity components apart (contiguous), h, and the
    active mask (skipped when ``act`` is empty: every particle active, ``act_t`` preset)."""
    every = act.shape[0] == 0
    for k in numba.prange(perm.shape[0]):
        p = perm[k]
        m_t[k] = mass[p]
        vx[k] = vel[p, 0]
        vy[k] = vel[p, 1]
        vz[k] = vel[p, 2]
        h_t[k] = h[p]
        if not every:
            act_t[k] = act[p]


def scratch(cap: int, rows: int = 19, irows: int = 2):
    """Per-thread candidate buffers (float64, int64) for the density (19 and 3 rows), force
    (18, 2), interpolation and limiter kernels."""
    nt = numba.get_num_threads()
    return np.empty((rows, nt, cap)), np.empty((irows, nt, cap), np.int64)


def check_box(box) -> np.ndarray:
    """(3,) periodic box lengths (0 = open) from None, a number or three numbers."""
    if box is None:
        return np.zeros(3)
    b = np.broadcast_to(np.asarray(box, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(b)) or np.any(b < 0):
        raise ValueError(f"box must be finite lengths >= 0 (0 = open), got {box!r}")
    return b


def _check_inside(pos, box):
    for a in range(3):
        if box[a] > 0:
            bad = (pos[:, a] < 0) | (pos[:, a] >= box[a])
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"particle index {i} lies outside the periodic box along axis "
                                 f"{'xyz'[a]}: position {pos[i, a]!r} not in [0, {box[a]!r})")


class GasTree:
    """The octree over gas particles with its walk groups (one per force evaluation).

    ``pos`` (N, 3) inside the periodic box where there is one; ``h`` the current supports
    (node hmax is refreshed by :meth:`set_h`). :meth:`within` makes one from a tree over
    every particle of a run (gas and collisionless), which :attr:`shared` then holds.
    """

    def __init__(self, pos, mass, h, *, box=None, leaf_size: int = 16,
                 group_size: int = DEFAULT_GROUP, soft=None):
        # ``soft``: gravitational softening supports, so that the same tree serves the gravity
        # walk (treesph.gravity.accelerations(tree=...): one tree per step for both)
        self.box = check_box(box)
        _check_inside(pos, self.box)
        self.tree = build_octree(pos, mass, soft, h, leaf_size=leaf_size)
        #: the tree the gravity walk may reuse: this one, or (:meth:`within`) the tree over
        #: every particle whose gas this one is
        self.shared = self.tree
        self._sel = None  # tree order of shared -> whether gas (within)
        self._finish(group_size)

    @classmethod
    def within(cls, tree, is_gas, h, *, box=None, group_size: int = DEFAULT_GROUP):
        """The gas tree inside ``tree``, an octree over every particle of a run (gas and
        collisionless, as :func:`treesph.tree.build_octree` built it for the gravity walk):
        its gas-holding nodes with the gas's own bounding boxes and hmax
        (:func:`treesph.tree.subtree.subset_tree`), so that the SPH walks visit gas only.

        ``is_gas`` (N,) bool in the caller's order of ``tree``; ``h`` (N_gas,) the gas
        supports, in the caller's order restricted to the gas (as every array this object
        takes and returns).
        """
        self = cls.__new__(cls)
        self.box = check_box(box)
        is_gas = np.asarray(is_gas, dtype=np.bool_)
        if is_gas.shape != (tree.n_particles,):
            raise ValueError(f"GasTree.within: is_gas must have shape ({tree.n_particles},), "
                             f"got {is_gas.shape}")
        ng = int(np.count_nonzero(is_gas))
        h = np.asarray(h, dtype=np.float64)
        if h.shape != (ng,):
            raise ValueError(f"GasTree.within: h must hold the {ng} gas supports, got shape "
                             f"{h.shape}")
        self._sel = np.ascontiguousarray(is_gas[tree.perm])
        sub = subset_tree(tree, is_gas)
        hs = sub.to_tree_order(h)
        sub.hsml[:] = hs
        _refresh_hmax(sub.start, sub.count, sub.child, sub.next, sub.hsml, sub.hmax)
        _check_inside(np.stack([sub.x, sub.y, sub.z], axis=1), self.box)
        self.tree = sub
        self.shared = tree
        self._finish(group_size)
        return self

    def _finish(self, group_size):
        t = self.tree
        self.gstart, self.gend = t.groups(group_size)
        ng = self.gstart.shape[0]
        self.gc = np.empty((ng, 3))
        self.ghw = np.empty((ng, 3))
        ghmax = np.empty(ng)
        group_boxes(self.gstart, self.gend, t.x, t.y, t.z, t.hsml, self.gc, self.ghw, ghmax)
        self.h = t.hsml.copy()  # tree order
        self._dgroups = None
        # the density's per-thread buffers, kept between calls (so one GasTree serves one
        # density call at a time)
        self._dscratch = None
        # the largest support for which every neighbour has one periodic image
        per = self.box[self.box > 0]
        self.hlimit = 0.5 * float(per.min()) * (1.0 - 1e-12) if per.size else np.inf

    def _density_groups(self):
        """(gstart, gend, centres, half-widths, subgroup starts) of the density's walk:
        groups of :data:`DENSITY_GROUP`, subgroups the tree groups of
        :data:`DENSITY_SUBGROUP` (nested in them; cut at group starts where a sibling run
        straddles two groups). Built on first use, then kept (positions do not change)."""
        if self._dgroups is None:
            t = self.tree
            gs, ge = t.groups(DENSITY_GROUP)
            gc = np.empty((gs.shape[0], 3))
            ghw = np.empty((gs.shape[0], 3))
            group_boxes(gs, ge, t.x, t.y, t.z, t.hsml, gc, ghw, np.empty(gs.shape[0]))
            sub = np.zeros(t.n_particles, np.bool_)
            sub[t.groups(DENSITY_SUBGROUP)[0]] = True
            sub[gs] = True
            self._dgroups = (gs, ge, gc, ghw, sub)
        return self._dgroups

    def set_soft(self, soft_shared):
        """New softening supports (tree order of :attr:`shared`, every particle) and the
        nodes' softmax (adaptive softening)."""
        t = self.shared
        t.soft[:] = soft_shared
        _refresh_hmax(t.start, t.count, t.child, t.next, t.soft, t.softmax)
        if self._sel is not None:
            s = self.tree
            s.soft[:] = soft_shared[self._sel]
            _refresh_hmax(s.start, s.count, s.child, s.next, s.soft, s.softmax)

    def set_h(self, h_tree):
        self.h[:] = h_tree
        t = self.tree
        _refresh_hmax(t.start, t.count, t.child, t.next, self.h, t.hmax)

    def tree_order(self, a):
        return self.tree.to_tree_order(np.asarray(a))

    def caller_order(self, a):
        return self.tree.to_caller_order(a)


@dataclass
class DensityResult:
    """Per-particle results of :func:`density` (caller's order).

    rho, h (support), omega (grad-h term Omega = 1 + h/(3 rho) drho/dh), divv, curl (|curl v|),
    n_neighbours (particles with r < h, itself included), status (0 converged, 2 not converged,
    3 clamped at h_min, 4 clamped at h_max or the periodic limit; -1 not computed).
    """

    rho: np.ndarray
    h: np.ndarray
    omega: np.ndarray
    divv: np.ndarray
    curl: np.ndarray
    drho_dh: np.ndarray
    n_neighbours: np.ndarray
    status: np.ndarray

    @property
    def n_not_converged(self) -> int:
        """Particles whose h iteration did not converge (status 2)."""
        return int(np.count_nonzero(self.status == 2))

    @property
    def n_clamped(self) -> int:
        return int(np.count_nonzero((self.status == 3) | (self.status == 4)))


def _initial_h(pos, mass, n_ngb):
    """A first guess from the mean density of the particles' bounding box."""
    ext = np.ptp(pos, axis=0)
    ext = np.where(ext > 0, ext, max(float(ext.max()), 1.0))
    vol = float(np.prod(ext))
    rho = float(mass.sum()) / vol
    return (3.0 * n_ngb * mass / (4.0 * np.pi * rho)) ** (1.0 / 3.0)


def _density_pass(gt: GasTree, kind, n_ngb, tol, max_iter, hmin, hmax, act, m_t, vx, vy, vz,
                  operm, out, hout, stout, status, grow):
    """density_kernel over the active (tree order) targets, again with 4x larger candidate
    buffers for those that overflowed them. ``gt.h`` holds the trial supports (tree order)
    and gets the solutions; ``out`` (rho, drho_dh, omega, divv, curl, nngb), ``hout`` and
    ``stout`` are written at ``operm`` (empty: tree order); ``status`` (tree order) is the
    kernel's own."""
    t = gt.tree
    L = gt.box
    hlim = min(float(hmax), gt.hlimit)
    gs, ge, gc, ghw, sub = gt._density_groups()
    # the buffers are kept on the tree (fresh ones would page-fault anew every call), one row
    # per thread: new ones when the thread count changed
    if gt._dscratch is None or gt._dscratch[0].shape[1] != numba.get_num_threads():
        gt._dscratch = scratch(_CAP0 + _DPAD, 19, 3)
    while True:
        density_kernel(kind, float(n_ngb), float(tol), int(max_iter), float(hmin), hlim,
                       float(grow), gs, ge, gc, ghw, sub, act, t.child, t.next, t.start,
                       t.count, t.bmin, t.bmax, t.x, t.y, t.z, m_t, vx, vy, vz, gt.h,
                       L[0], L[1], L[2], *gt._dscratch, operm, *out, hout, stout, status)
        over = act & (status == 5)
        if not over.any():
            break
        act = over
        gt._dscratch = scratch(4 * (gt._dscratch[0].shape[2] - _DPAD) + _DPAD, 19, 3)


def _run_density(gt: GasTree, kind, n_ngb, tol, max_iter, hmin, hmax, active_t, m_t, v_t,
                 out, grow: float = 1.25):
    """Density of the active targets, every array in tree order: ``out`` = (rho, drho_dh,
    omega, divv, curl, nngb, status) of the targets; ``gt.h`` trial supports in, solutions
    out."""
    rho, drho, omega, divv, curl, nngb, status = out
    vx, vy, vz = (np.ascontiguousarray(v_t[:, a]) for a in range(3))
    _density_pass(gt, kind, n_ngb, tol, max_iter, hmin, hmax, np.ascontiguousarray(active_t),
                  m_t, vx, vy, vz, np.empty(0, np.int64), (rho, drho, omega, divv, curl, nngb),
                  gt.h, status, status, grow)


def density(pos, mass, h=None, *, vel=None, n_ngb: float | None = None, kernel: str = "cubic",
            box=None, tol: float = 1e-6, max_iter: int = 60, h_min: float = 0.0,
            h_max: float = np.inf, active=None, group_size: int = DEFAULT_GROUP,
            gas_tree: GasTree | None = None, search_growth: float = 1.25) -> DensityResult:
    """SPH density with h from a fixed kernel mass: (4 pi/3) h^3 rho = n_ngb m.

    Parameters
    ----------
    pos, mass : (N, 3), (N,); inside [0, box) along periodic axes.
    h : (N,) first guesses of the support (default: from the mean density).
    vel : (N, 3) for div v and curl v (default zero).
    n_ngb : neighbour number (default :data:`treesph.kernels.DEFAULT_NGB` of the kernel).
    box : None (open), a length or three lengths (0 = open along that axis).
    tol : |dh| / h at convergence; max_iter : Newton–Raphson/bisection steps.
    h_min, h_max : limits of h (a periodic box also caps h below L/2).
    active : optional bool mask or indices; others get status -1 and their given h.
    search_growth : candidates are gathered within this factor times the trial h (a root
        beyond retries with a larger radius): 1.1 suits guesses within a few per cent (a
        simulation step uses 1.1), 1.25 rough ones.
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    n = pos.shape[0]
    if pos.ndim != 2 or pos.shape[1] != 3 or n == 0:
        raise ValueError(f"density: pos must have shape (N, 3) with N > 0, got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        i = int(np.argmax(~np.isfinite(pos).all(axis=1)))
        raise ValueError(f"density: pos of particle index {i} is not finite: {pos[i]}")
    mass = np.ascontiguousarray(np.broadcast_to(np.asarray(mass, dtype=np.float64), (n,)))
    if not np.all(np.isfinite(mass)) or np.any(mass <= 0):
        i = int(np.argmax(~(np.isfinite(mass) & (mass > 0))))
        raise ValueError(f"density: mass must be finite and > 0; particle index {i} has "
                         f"{mass[i]!r}")
    if kernel not in KERNELS:
        kernel_id(kernel)
    n_ngb = DEFAULT_NGB[kernel] if n_ngb is None else float(n_ngb)
    if not n_ngb > 5:
        raise ValueError(f"density: n_ngb must be > 5, got {n_ngb!r}")
    if h is None:
        h = _initial_h(pos, mass, n_ngb)
    h = np.ascontiguousarray(np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))).copy()
    if not np.all(np.isfinite(h)) or np.any(h <= 0):
        i = int(np.argmax(~(np.isfinite(h) & (h > 0))))
        raise ValueError(f"density: h must be finite and > 0; particle index {i} has {h[i]!r}")
    vel = np.zeros((n, 3)) if vel is None else np.ascontiguousarray(vel, dtype=np.float64)
    if vel.shape != (n, 3):
        raise ValueError(f"density: vel must have shape ({n}, 3), got {vel.shape}")
    if active is not None:
        a = np.asarray(active)
        if a.dtype == np.bool_:
            if a.shape != (n,):
                raise ValueError(f"density: a boolean active mask must have shape ({n},), got "
                                 f"{a.shape}")
            act = np.ascontiguousarray(a)
        else:
            act = np.zeros(n, np.bool_)
            act[a] = True
    if gas_tree is not None and gas_tree.tree.n_particles != n:
        raise ValueError(f"density: gas_tree holds {gas_tree.tree.n_particles} particles, pos "
                         f"{n}")
    if not search_growth > 1.0:
        raise ValueError(f"density: search_growth must be > 1, got {search_growth!r}")
    gt = gas_tree if gas_tree is not None else GasTree(pos, mass, h, box=box,
                                                        group_size=group_size)
    # the inputs in tree order in one pass; h goes to gt.h (the node hmax are not refreshed:
    # the gather search does not use them, and the solutions replace these h anyway)
    perm = gt.tree.perm
    m_t, vx, vy, vz = (np.empty(n) for _ in range(4))
    every = active is None
    act_t = np.ones(n, np.bool_) if every else np.empty(n, np.bool_)
    _tree_inputs(perm, mass, vel, h, np.empty(0, np.bool_) if every else act, m_t, vx, vy, vz,
                 gt.h, act_t)
    # the results, in the caller's order (the kernel writes them there); only the inactive
    # keep these initial values: 0, their given h, status -1
    new = np.empty if every else np.zeros
    out = tuple(new(n) for _ in range(5)) + (new(n, np.int64),)
    status = np.full(n, -1, np.int64)
    _density_pass(gt, KERNELS[kernel], n_ngb, tol, max_iter, h_min, h_max, act_t, m_t, vx, vy,
                  vz, perm, out, h, status, np.empty(n, np.int64), search_growth)
    rho, drho, omega, divv, curl, nngb = out
    return DensityResult(rho=rho, h=h, omega=omega, divv=divv, curl=curl, drho_dh=drho,
                         n_neighbours=nngb, status=status)


def hydro_forces(gt: GasTree, vel, mass, h, rho, omega, P, cs, *, gamma: float,
                 balsara=None, alpha=1.0, active=None, kernel: str = "cubic", u=None,
                 alpha_u: float = 0.0, return_vsig_cd: bool = False,
                 all_pairs: bool = False, hubble_w: float = 0.0, beta_visc: float = 3.0):
    """Hydro accelerations (N, 3), entropy rates (N,) and signal velocities (N,) of the
    active gas particles (others 0), for a :class:`GasTree` over these particles.

    h, rho, omega, P, cs: every particle's support, density, grad-h term, pressure and sound
    speed at this time (inactive ones predicted); balsara: switch values (default 1 = off);
    alpha: viscosity alpha, scalar or per particle; u, alpha_u: internal energies and the
    artificial conductivity's alpha (Price 2008; 0 = off); all_pairs: viscosity on receding
    pairs too (the disc form, Lodato & Price 2010); hubble_w: a Hubble flow added to every
    pair's approach speed, w_ij += hubble_w r_ij (comoving runs); beta_visc: the coefficient
    of -w_ij in the viscosity's signal velocity (Monaghan's 3). ``return_vsig_cd`` adds a
    fourth result, the Cullen & Dehnen signal speed.
    """
    n = gt.tree.n_particles
    kind = kernel_id(kernel)
    to_t = gt.tree_order
    act = np.ones(n, np.bool_) if active is None else np.asarray(active, dtype=np.bool_)
    act_t = to_t(act)
    h_t = to_t(h)
    gt.set_h(h_t)
    v_t = to_t(vel)
    bal = np.ones(n) if balsara is None else np.asarray(balsara, dtype=np.float64)
    al = np.broadcast_to(np.asarray(alpha, dtype=np.float64), (n,))
    uu = np.zeros(n) if u is None else np.asarray(u, dtype=np.float64)
    if alpha_u > 0 and u is None:
        raise ValueError("hydro_forces: the conductivity (alpha_u > 0) needs u")
    args = ([to_t(mass), v_t[:, 0].copy(), v_t[:, 1].copy(), v_t[:, 2].copy(), gt.h]
            + [to_t(a) for a in (rho, omega, P, cs, bal, al, uu)]
            + [float(alpha_u), bool(all_pairs), float(beta_visc), float(hubble_w)])
    t = gt.tree
    L = gt.box
    ax, ay, az, dA, vs, vcd = (np.zeros(n) for _ in range(6))
    status = np.zeros(n, np.int64)
    cap = _CAP0
    a_run = act_t.copy()
    while True:
        force_kernel(kind, float(gamma), gt.gstart, gt.gend, gt.gc, gt.ghw, a_run, t.child,
                     t.next, t.start, t.count, t.bmin, t.bmax, t.hmax, t.x, t.y, t.z, *args,
                     L[0], L[1], L[2], *scratch(cap, 18), ax, ay, az, dA, vs, vcd, status)
        over = a_run & (status == 5)
        if not over.any():
            break
        a_run = over
        cap *= 4
    acc = np.stack([gt.caller_order(ax), gt.caller_order(ay), gt.caller_order(az)], axis=1)
    if return_vsig_cd:
        return acc, gt.caller_order(dA), gt.caller_order(vs), gt.caller_order(vcd)
    return acc, gt.caller_order(dA), gt.caller_order(vs)
