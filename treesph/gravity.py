"""Self-gravity: tree (Barnes-Hut with quadrupoles, group walks) and direct summation.

Public API (DESIGN.md "Contracts"):

- :func:`accelerations` — tree forces of N particles on themselves, returns ``(acc, pot)``;
- :func:`direct` — the same by direct summation (the accuracy reference);
- :func:`accelerations_at` / :func:`direct_at` — the field of the particles at arbitrary points.

Softening: ``softening`` is the Plummer-equivalent eps (scalar or per particle).
``kernel="spline"`` is GADGET-2's spline with support h = 2.8 eps (exactly Newtonian for
r >= h); ``kernel="plummer"`` is phi = -G m / sqrt(r^2 + eps^2). For unequal softenings a pair
uses the larger of the two (GADGET-2's rule, ``pair_softening="max"``, the default), or with
``pair_softening="mean"`` (spline only) the average of the two softened interactions,
phi_ij = [phi(r, h_i) + phi(r, h_j)] / 2 (Price & Monaghan 2007, MNRAS 374, 1347; the form
adaptive softening needs, docs/adaptive_softening.md). ``pot`` is the specific potential at
each particle without its self-interaction. Results are always in the caller's particle order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from ._direct import run_direct
from ._softening import KERNEL_PLUMMER, KERNEL_SPLINE, SPLINE_SUPPORT_PER_EPS
from .tree import Octree, build_octree
from .tree.keys import KEY_CELLS, morton_keys
from .tree.walk_gravity import (CRITERION_GEOMETRIC, CRITERION_RELATIVE, pack_nodes,
                                scratch_lists, walk_gravity)

__all__ = ["accelerations", "accelerations_at", "direct", "direct_at", "GravityStats"]

_KERNELS = {"spline": KERNEL_SPLINE, "plummer": KERNEL_PLUMMER}
_CRITERIA = {"geometric": CRITERION_GEOMETRIC, "relative": CRITERION_RELATIVE}
_PAIR_RULES = ("max", "mean")

#: particles per walk group: 64 was fastest at equal theta for N = 1e5 and 1e6 among
#: 32/64/128/256 (a walk costs ~25 ns per node visited, an interaction ~1 ns; docs/benchmarks)
DEFAULT_GROUP_SIZE = 64
DEFAULT_LEAF_SIZE = 16


@dataclass
class GravityStats:
    """What a tree force evaluation did (``return_stats=True``)."""

    n_targets: int
    n_nodes: int
    n_groups: int
    node_interactions: float  #: mean accepted nodes per target
    particle_interactions: float  #: mean particle-particle interactions per target
    t_build: float  #: seconds building the tree
    t_walk: float  #: seconds walking it

    @property
    def interactions_per_particle(self) -> float:
        return self.node_interactions + self.particle_interactions


# --------------------------------------------------------------------------------- validation

def _check_positions(name: str, pos) -> np.ndarray:
    arr = np.asarray(pos)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected an array of shape (N, 3), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise ValueError(f"{name}: non-finite coordinates {arr[i].tolist()} at index {i}")
    return arr


def _check_per_particle(name: str, value, n: int, *, positive: bool) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},), got shape {arr.shape}")
    else:
        arr = np.ascontiguousarray(arr)
    if n == 0:
        return arr
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else (arr < 0))
    if bad.any():
        i = int(np.argmax(bad))
        need = "> 0" if positive else ">= 0"
        raise ValueError(f"{name}: must be finite and {need}; index {i} has {arr[i]!r}")
    return arr


def _check_options(G, kernel, theta=0.5, criterion="geometric", alpha=0.005):
    if kernel not in _KERNELS:
        raise ValueError(f"kernel: expected one of {sorted(_KERNELS)}, got {kernel!r}")
    if criterion not in _CRITERIA:
        raise ValueError(f"criterion: expected one of {sorted(_CRITERIA)}, got {criterion!r}")
    if not (np.isfinite(G) and G > 0):
        raise ValueError(f"G: must be finite and > 0, got {G!r}")
    if not (np.isfinite(theta) and theta >= 0):
        raise ValueError(f"theta: must be finite and >= 0, got {theta!r}")
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha: must be finite and > 0, got {alpha!r}")


def _check_pair_rule(pair_softening, kernel) -> bool:
    """True for the averaged pair rule; the mean rule is defined for the spline only."""
    if pair_softening not in _PAIR_RULES:
        raise ValueError(f"pair_softening: expected one of {list(_PAIR_RULES)}, got "
                         f"{pair_softening!r}")
    if pair_softening == "mean" and kernel != "spline":
        raise ValueError(f"pair_softening='mean' needs kernel='spline', got kernel={kernel!r}")
    return pair_softening == "mean"


def _run_direct_rule(targets, t_soft, self_idx, pos, mass, s_soft, kernel, G, mean):
    """Direct summation with the max rule, or the mean rule as the average of two max-rule
    sums in which one side's support is 0 (max(h_i, 0) = h_i), i.e.
    [f(r, h_i) + f(r, h_j)] / 2 pair by pair, in float64."""
    if not mean:
        return run_direct(targets, t_soft, self_idx, pos, mass, s_soft, kernel, G)
    a_i, p_i = run_direct(targets, t_soft, self_idx, pos, mass, np.zeros_like(s_soft),
                          kernel, G)
    a_j, p_j = run_direct(targets, np.zeros_like(t_soft), self_idx, pos, mass, s_soft,
                          kernel, G)
    return 0.5 * (a_i + a_j), 0.5 * (p_i + p_j)


def _check_active(active, n: int) -> np.ndarray:
    if active is None:
        return np.arange(n, dtype=np.int64)
    idx = np.asarray(active)
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise ValueError(f"active: a boolean mask must have shape ({n},), got {idx.shape}")
        return np.flatnonzero(idx).astype(np.int64)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"active: expected 1-D integer indices or a mask, got {idx.dtype}"
                         f" with shape {idx.shape}")
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"active: indices must be in [0, {n}), got {idx.min()}..{idx.max()}")
    return np.ascontiguousarray(idx, dtype=np.int64)


def _support(eps: np.ndarray, kernel: str) -> np.ndarray:
    """Per-particle kernel length: spline support 2.8 eps, or Plummer eps itself."""
    return eps * SPLINE_SUPPORT_PER_EPS if kernel == "spline" else eps


def _check_finite_result(acc, pot, soft):
    if np.isfinite(acc).all() and np.isfinite(pot).all():
        return
    i = int(np.argmin(np.isfinite(acc).all(axis=1) & np.isfinite(pot)))
    hint = (" Particles at the same position need softening > 0."
            if np.any(soft == 0) else "")
    raise ValueError(f"gravity: non-finite force at particle index {i}.{hint}")


# ----------------------------------------------------------------------------------- direct

def direct(pos, mass, softening, *, G: float = 1.0, kernel: str = "spline", active=None,
           pair_softening: str = "max"):
    """Accelerations and potentials by direct summation over all pairs, O(N^2).

    Returns ``(acc (N, 3), pot (N,))``; see the module docstring for the conventions. With
    ``active`` (indices), only those particles' forces are computed (arrays of len(active)).
    ``pair_softening``: "max" (GADGET-2) or "mean" (Price & Monaghan 2007; spline only).
    """
    pos = _check_positions("pos", pos)
    n = pos.shape[0]
    mass = _check_per_particle("mass", mass, n, positive=True)
    eps = _check_per_particle("softening", softening, n, positive=False)
    _check_options(G, kernel)
    mean = _check_pair_rule(pair_softening, kernel)
    idx = _check_active(active, n)
    if idx.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0)
    soft = _support(eps, kernel)
    acc, pot = _run_direct_rule(pos[idx], soft[idx], idx, pos, mass, soft, _KERNELS[kernel], G,
                                mean)
    _check_finite_result(acc, pot, soft)
    return acc, pot


def direct_at(targets, pos, mass, softening, *, target_softening=0.0, G: float = 1.0,
              kernel: str = "spline"):
    """The field of particles (pos, mass, softening) at arbitrary ``targets`` by direct sum.

    ``target_softening`` (eps, scalar or per target) enters pairs as max(eps_t, eps_j); the
    default 0 gives the field of the softened particles themselves. No pair is skipped: a
    target that coincides with a particle feels its softened (finite) potential.
    """
    targets = _check_positions("targets", targets)
    pos = _check_positions("pos", pos)
    n = pos.shape[0]
    mass = _check_per_particle("mass", mass, n, positive=True)
    eps = _check_per_particle("softening", softening, n, positive=False)
    teps = _check_per_particle("target_softening", target_softening, targets.shape[0],
                               positive=False)
    _check_options(G, kernel)
    nt = targets.shape[0]
    if nt == 0 or n == 0:
        return np.zeros((nt, 3)), np.zeros(nt)
    acc, pot = run_direct(targets, _support(teps, kernel), np.full(nt, -1, np.int64), pos,
                          mass, _support(eps, kernel), _KERNELS[kernel], G)
    _check_finite_result(acc, pot, _support(eps, kernel))
    return acc, pot


# ------------------------------------------------------------------------------------- tree

def _relative_aold(a_old, nt: int) -> np.ndarray:
    a = np.asarray(a_old, dtype=np.float64)
    if a.shape == (nt, 3):
        a = np.sqrt(np.einsum("ij,ij->i", a, a))
    elif a.shape != (nt,):
        raise ValueError(f"a_old: expected shape ({nt}, 3) or ({nt},), got {a.shape}")
    if not np.isfinite(a).all():
        i = int(np.argmin(np.isfinite(a)))
        raise ValueError(f"a_old: non-finite value at index {i}")
    return np.ascontiguousarray(a)


def _walk(tree: Octree, tx, ty, tz, tsoft, taold, tself, g_start, g_end, *, kernel, criterion,
          G, theta, alpha, quadrupole, pair_mean=False):
    nt = tx.shape[0]
    if tree.n_particles >= 2**31:
        raise ValueError("gravity: more than 2^31 particles per process is not supported")
    ax = np.empty(nt)
    ay = np.empty(nt)
    az = np.empty(nt)
    pot = np.empty(nt)
    nni = np.empty(nt, np.int64)
    npi = np.empty(nt, np.int64)
    nbuf, mbuf, pbuf, ibuf = scratch_lists()
    # small dynamic chunks: groups differ in cost by orders of magnitude (dense core vs halo)
    with numba.parallel_chunksize(4):
        walk_gravity(
            g_start, g_end, tx, ty, tz, tsoft, taold, tself, *pack_nodes(tree),
            tree.x, tree.y, tree.z, tree.mass, tree.soft,
            _KERNELS[kernel], _CRITERIA[criterion], float(G), float(theta), float(alpha),
            bool(quadrupole), tree.box_side * 2.0**-20, 1.0 / float(tree.node_mass[0]),
            bool(pair_mean), nbuf, mbuf, pbuf, ibuf, ax, ay, az, pot, nni, npi,
        )
    acc = np.stack([ax, ay, az], axis=1)
    bad = np.flatnonzero(~(np.isfinite(acc).all(axis=1) & np.isfinite(pot)))
    if bad.size:
        # float32 overflow (unsoftened pairs ~1e-12 of their group's size apart): redo these
        # targets exactly, in float64, by direct summation
        tpos = np.stack([tx[bad], ty[bad], tz[bad]], axis=1)
        spos = np.stack([tree.x, tree.y, tree.z], axis=1)
        acc[bad], pot[bad] = _run_direct_rule(tpos, tsoft[bad], tself[bad], spos, tree.mass,
                                              tree.soft, _KERNELS[kernel], G, pair_mean)
    return acc, pot, nni, npi


def _finish(acc_t, pot_t, order, soft, tree, g_start, nni, npi, t_build, t_walk, return_stats):
    """Scatter walk results (in walk order) back to the caller's order; check; add stats."""
    acc = np.empty_like(acc_t)
    pot = np.empty_like(pot_t)
    acc[order] = acc_t
    pot[order] = pot_t
    _check_finite_result(acc, pot, soft)
    if not return_stats:
        return acc, pot
    stats = GravityStats(acc.shape[0], tree.n_nodes, g_start.shape[0], float(nni.mean()),
                         float(npi.mean()), t_build, t_walk)
    return acc, pot, stats


def accelerations(pos, mass, softening, *, G: float = 1.0, theta: float = 0.5,
                  criterion: str = "geometric", alpha: float = 0.005, quadrupole: bool = True,
                  kernel: str = "spline", a_old=None, leaf_size: int = DEFAULT_LEAF_SIZE,
                  group_size: int = DEFAULT_GROUP_SIZE, active=None,
                  return_stats: bool = False, pair_softening: str = "max", tree=None):
    """Tree accelerations and potentials of N particles on themselves.

    ``criterion="geometric"``: accept a node of side l at distance d if l/d < theta.
    ``criterion="relative"``: GADGET-2's G M l^2 / d^4 <= alpha |a_old| (Springel 2005,
    eq. 18), with ``a_old`` the previous accelerations ((N, 3) or magnitudes (N,)); without
    ``a_old`` the geometric criterion is used, as GADGET-2 does on the first step.

    With ``active`` (indices or a boolean mask) only those particles' forces are computed,
    from all particles (block timesteps); the arrays returned then have len(active) rows and
    ``a_old`` is per active particle.

    ``pair_softening``: "max" (GADGET-2's max(h_i, h_j), the default) or "mean", the average
    [phi(r, h_i) + phi(r, h_j)] / 2 (Price & Monaghan 2007; spline only), symmetric in i, j and
    the pair rule of adaptive softening (docs/adaptive_softening.md). Nodes are accepted under
    the same test for both: only where the interaction is Newtonian for every particle in them.

    Returns ``(acc, pot)``, or ``(acc, pot, GravityStats)`` with ``return_stats=True``.
    """
    pos = _check_positions("pos", pos)
    n = pos.shape[0]
    mass = _check_per_particle("mass", mass, n, positive=True)
    eps = _check_per_particle("softening", softening, n, positive=False)
    _check_options(G, kernel, theta, criterion, alpha)
    mean = _check_pair_rule(pair_softening, kernel)
    idx = _check_active(active, n)
    na = idx.shape[0]
    if criterion == "relative" and a_old is None:
        criterion = "geometric"
    taold = (_relative_aold(a_old, na) if criterion == "relative" else np.zeros(na))
    if na == 0:
        empty = (np.zeros((0, 3)), np.zeros(0))
        return empty + (GravityStats(0, 0, 0, 0.0, 0.0, 0.0, 0.0),) if return_stats else empty
    t0 = time.perf_counter()
    soft = _support(eps, kernel)
    if tree is None:
        tree = build_octree(pos, mass, soft, leaf_size=leaf_size)
    else:
        _check_tree(tree, pos, mass, soft)
    if active is None:
        g_start, g_end = tree.groups(group_size)
        tidx = np.arange(n, dtype=np.int64)  # targets = all particles, in tree order
        order = tidx
    else:
        # active particles in tree order, grouped in runs along the Morton curve
        inv = np.empty(n, np.int64)
        inv[tree.perm] = np.arange(n)
        order = np.argsort(inv[idx], kind="stable")
        tidx = inv[idx][order]
        g_start = np.arange(0, na, int(group_size), dtype=np.int64)
        g_end = np.minimum(g_start + int(group_size), na)
    t1 = time.perf_counter()
    acc_t, pot_t, nni, npi = _walk(
        tree, tree.x[tidx], tree.y[tidx], tree.z[tidx], tree.soft[tidx],
        np.ascontiguousarray(tree.to_tree_order(taold) if active is None else taold[order]),
        tidx, g_start, g_end, kernel=kernel, criterion=criterion, G=G, theta=theta,
        alpha=alpha, quadrupole=quadrupole, pair_mean=mean)
    t2 = time.perf_counter()
    if active is None:
        order = tree.perm  # tree order -> the caller's particle order
    return _finish(acc_t, pot_t, order, soft, tree, g_start, nni, npi, t1 - t0, t2 - t1,
                   return_stats)


def _check_tree(tree, pos, mass, soft) -> None:
    """A given tree must be over these particles: same count, positions, masses and (to
    rounding) softening supports, in its own order."""
    n = pos.shape[0]
    if tree.perm.shape[0] != n:
        raise ValueError(f"accelerations: the given tree holds {tree.perm.shape[0]} particles, "
                         f"not {n}")
    p = tree.perm
    if not (np.array_equal(tree.x, pos[p, 0]) and np.array_equal(tree.y, pos[p, 1])
            and np.array_equal(tree.z, pos[p, 2]) and np.array_equal(tree.mass, mass[p])):
        raise ValueError("accelerations: the given tree was built over other positions or "
                         "masses")
    if not np.allclose(tree.soft, soft[p], rtol=1e-12, atol=0.0):
        raise ValueError("accelerations: the given tree's softening supports differ from "
                         "softening")


def accelerations_at(targets, pos, mass, softening, *, target_softening=0.0, G: float = 1.0,
                     theta: float = 0.5, criterion: str = "geometric", alpha: float = 0.005,
                     quadrupole: bool = True, kernel: str = "spline", a_old=None,
                     leaf_size: int = DEFAULT_LEAF_SIZE, group_size: int = DEFAULT_GROUP_SIZE,
                     return_stats: bool = False):
    """The tree field of particles (pos, mass, softening) at arbitrary ``targets``.

    Targets are grouped along the sources' Morton curve in runs of ``group_size``. Options as
    :func:`accelerations`; ``a_old`` is per target. No pair is skipped (see :func:`direct_at`).
    """
    targets = _check_positions("targets", targets)
    pos = _check_positions("pos", pos)
    n = pos.shape[0]
    nt = targets.shape[0]
    mass = _check_per_particle("mass", mass, n, positive=True)
    eps = _check_per_particle("softening", softening, n, positive=False)
    teps = _check_per_particle("target_softening", target_softening, nt, positive=False)
    _check_options(G, kernel, theta, criterion, alpha)
    if criterion == "relative" and a_old is None:
        criterion = "geometric"
    taold = _relative_aold(a_old, nt) if criterion == "relative" else np.zeros(nt)
    if nt == 0 or n == 0:
        empty = (np.zeros((nt, 3)), np.zeros(nt))
        return empty + (GravityStats(nt, 0, 0, 0.0, 0.0, 0.0, 0.0),) if return_stats else empty
    t0 = time.perf_counter()
    soft = _support(eps, kernel)
    tree = build_octree(pos, mass, soft, leaf_size=leaf_size)
    tkeys = morton_keys(targets[:, 0].copy(), targets[:, 1].copy(), targets[:, 2].copy(),
                        tree.box_lo, KEY_CELLS / tree.box_side)
    order = np.argsort(tkeys, kind="stable")
    g_start = np.arange(0, nt, int(group_size), dtype=np.int64)
    g_end = np.minimum(g_start + int(group_size), nt)
    t1 = time.perf_counter()
    tt = targets[order]
    acc_t, pot_t, nni, npi = _walk(
        tree, np.ascontiguousarray(tt[:, 0]), np.ascontiguousarray(tt[:, 1]),
        np.ascontiguousarray(tt[:, 2]), np.ascontiguousarray(_support(teps, kernel)[order]),
        np.ascontiguousarray(taold[order]), np.full(nt, -1, np.int64), g_start, g_end,
        kernel=kernel, criterion=criterion, G=G, theta=theta, alpha=alpha,
        quadrupole=quadrupole)
    t2 = time.perf_counter()
    return _finish(acc_t, pot_t, order, soft, tree, g_start, nni, npi, t1 - t0, t2 - t1,
                   return_stats)
