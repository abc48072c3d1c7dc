"""The octree restricted to a subset of its particles: the gas of a gas + collisionless run.

GADGET-2 (Springel 2005, sec. 3.1) walks one tree for gravity and for the SPH neighbour search;
its neighbour walks skip the particles that are not gas. Here the restriction is made once
per tree instead of once per visit, so that the SPH walks keep their branch-free loops:

- the subset's particles, taken in the tree's (Morton) order, are contiguous within every
  node, so a node's subset is the range ``[cum[start], cum[start + count])`` of the
  compacted arrays (``cum`` the running count of the subset);
- a node is kept when it holds some of the subset; a node holding at most ``leaf_size`` of it
  becomes a leaf (the subset's leaves are as full as those of a tree over the subset alone);
  a node whose subset lies wholly in one child is replaced by that child (no one-child
  chains, as in :mod:`treesph.tree.build`);
- kept nodes keep their depth-first order, so the skip pointer of a kept node is the number
  of kept nodes before its old skip pointer;
- cells (centre, side, level) are those of the full tree; the tight bounding box, mass,
  centre of mass, quadrupole, softmax and hmax are the subset's own
  (:func:`treesph.tree.build.leaf_moments`, :func:`~treesph.tree.build.internal_moments`).

The result is an :class:`~treesph.tree.octree.Octree` over the subset (``perm`` maps its
particles to the caller's subset order), usable by every walk written for one. Cost: two
O(N_nodes) passes and the subset's moments; no keys, no sort.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from .build import internal_moments, leaf_moments
from .octree import Octree

__all__ = ["subset_tree"]


@njit(cache=True)
def _keep_nodes(child, nxt, start, count, cum, leaf_size):
    """Old indices of the kept nodes (increasing) and whether each is a leaf of the subset."""
    nn = child.shape[0]
    keep = np.empty(nn, np.int64)
    leaf = np.empty(nn, np.bool_)
    nk = 0
    i = 0
    while i < nn:
        s = start[i]
        c = cum[s + count[i]] - cum[s]
        if c == 0:
            i = nxt[i]
            continue
        if child[i] < 0 or c <= leaf_size:
            keep[nk] = i
            leaf[nk] = True
            nk += 1
            i = nxt[i]
            continue
        single = False
        j = i + 1
        while j < nxt[i]:
            if cum[start[j] + count[j]] - cum[start[j]] == c:
                single = True
                break
            j = nxt[j]
        if not single:
            keep[nk] = i
            leaf[nk] = False
            nk += 1
        i += 1
    return keep[:nk].copy(), leaf[:nk].copy()


def subset_tree(tree: Octree, select) -> Octree:
    """The octree over the particles of ``tree`` where ``select`` ((N,) bool, the caller's
    order, as ``tree``'s ``perm`` numbers them) is true.

    The subset tree's caller order is the subset in the caller's order (its particle j is the
    j-th selected one), so that ``perm`` and ``to_tree_order`` work on subset arrays. The
    particle arrays are copies: the subset tree's ``soft`` and ``hsml`` (with the nodes'
    ``softmax`` and ``hmax``) may be refreshed on their own.
    """
    n = tree.n_particles
    select = np.asarray(select)
    if select.dtype != np.bool_ or select.shape != (n,):
        raise ValueError(f"subset_tree: select must be a bool mask of shape ({n},), got "
                         f"dtype {select.dtype} and shape {select.shape}")
    sel_t = select[tree.perm]
    idx = np.flatnonzero(sel_t)
    if idx.shape[0] == 0:
        raise ValueError("subset_tree: the subset is empty")
    cum = np.zeros(n + 1, np.int64)
    np.cumsum(sel_t, out=cum[1:])
    rank = np.cumsum(select) - 1  # caller's index -> index in the subset
    old, leaf = _keep_nodes(tree.child, tree.next, tree.start, tree.count, cum,
                            int(tree.leaf_size))
    nk = old.shape[0]
    s_old = tree.start[old]
    start = cum[s_old]
    count = cum[s_old + tree.count[old]] - start
    child = np.where(leaf, -1, np.arange(1, nk + 1, dtype=np.int64))
    nxt = np.searchsorted(old, tree.next[old], side="left").astype(np.int64)
    x = np.ascontiguousarray(tree.x[idx])
    y = np.ascontiguousarray(tree.y[idx])
    z = np.ascontiguousarray(tree.z[idx])
    m = np.ascontiguousarray(tree.mass[idx])
    sft = np.ascontiguousarray(tree.soft[idx])
    hs = np.ascontiguousarray(tree.hsml[idx])
    node_mass = np.empty(nk)
    com = np.empty((nk, 3))
    quad = np.empty((nk, 6))
    bmin = np.empty((nk, 3))
    bmax = np.empty((nk, 3))
    softmax = np.empty(nk)
    hmax = np.empty(nk)
    leaf_moments(start, count, child, x, y, z, m, sft, hs,
                 node_mass, com, quad, bmin, bmax, softmax, hmax)
    internal_moments(child, nxt, node_mass, com, quad, bmin, bmax, softmax, hmax)
    perm = np.ascontiguousarray(rank[tree.perm[idx]], dtype=np.int64)
    return Octree(
        perm=perm, keys=np.ascontiguousarray(tree.keys[idx]), x=x, y=y, z=z, mass=m, soft=sft,
        hsml=hs, start=start, count=count, level=np.ascontiguousarray(tree.level[old]),
        child=child, next=nxt, center=np.ascontiguousarray(tree.center[old]),
        side=np.ascontiguousarray(tree.side[old]), node_mass=node_mass, com=com, quad=quad,
        bmin=bmin, bmax=bmax, softmax=softmax, hmax=hmax, box_lo=tree.box_lo,
        box_side=tree.box_side, leaf_size=tree.leaf_size,
    )
