"""Hydrodynamics initial conditions: lattices, the periodic Sod tube, the Sedov blast, Noh.

Every generator returns :class:`treesph.particles.Particles` of gas (ptype 0) in code units,
equal masses, zero softening (these are pure-hydro tests), ``u`` the specific internal energy
u = P / ((gamma - 1) rho), ``rho`` the intended density and ``h`` a first guess of the kernel
support radius holding ``n_ngb`` neighbours (treesph.kernels convention),

    h = (3 n_ngb m / (4 pi rho))^(1/3),    n_ngb = DEFAULT_NGB[kernel] (58 for "cubic").

Lattices (:func:`lattice`) fill a periodic box [0, Lx) x [0, Ly) x [0, Lz) exactly with
n_x n_y n_z cubic cells of side a (the box must be a whole number of cells along each axis):

- ``"cubic"``: one site per cell at (i + 1/2) a (default offset); neighbour distance a,
  number density 1/a^3.
- ``"close_packed"`` (alias ``"fcc"``): face-centred cubic, the cubic close packing; four sites
  per cell at (i, j, k) + {(0,0,0), (1/2,1/2,0), (1/2,0,1/2), (0,1/2,1/2)}, times a (default
  offset 0); nearest-neighbour distance a/sqrt(2), number density 4/a^3, 12 neighbours.

Both default offsets make the site set symmetric under inversion through the box centre. Sites
lie in [0, L) along every axis and the lattice is periodic with the box, so no two particles
coincide across the periodic boundary (the minimum-image nearest-neighbour distance is the
lattice's everywhere; tests/test_ics_hydro.py checks it).

Periodic boxes: :class:`~treesph.particles.Particles` has no box attribute. Generators of
periodic set-ups take ``box`` (a length or three) and the run's parameter file must give the
same box to the hydro solver (``[hydro] box``); positions lie in [0, L).

Set-ups (registered with :func:`treesph.ics.make_ics`):

- ``sod_tube``: a 3D periodic tube, long in x, ``left`` state on [0, x_I), ``right`` state on
  [x_I, Lx), x_I = Lx/2 when the counts fit exactly (see :func:`sod_layout`). Being periodic,
  the box has two interfaces, left|right at x_I and right|left at x = 0 = Lx;
  :func:`treesph.exact.riemann_periodic` gives the exact solution of both. Equal masses: the
  density ratio comes from the lattice spacing.
- ``sedov_blast``: a uniform periodic cube at rho0, pressure P0, plus energy E in the
  particles within ``r_inject`` of the centre with kernel weights,
  u_i += E W(|x_i - c|, r_inject) / sum_j m_j W(|x_j - c|, r_inject), so the injected energy is E
  to round-off (Phantom's setup_sedov does the same, with support 4 hfact dx = 4.8 dx; our
  default r_inject = 2 h, i.e. 4.8 (m/rho0)^(1/3)).
- ``noh``: a sphere of radius R cut from a lattice centred on the origin (open boundary),
  density rho0, velocity -v0 r_hat (zero for a particle at the centre), pressure P0.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..kernels import DEFAULT_NGB, W, kernel_id
from ..particles import Particles
from .._checks import positive as _pos, nonnegative as _nonneg, real as _real

__all__ = ["lattice", "lattice_cells", "SodLayout", "sod_layout", "sod_tube", "sedov_blast",
           "noh_sphere", "support_radius"]

_KINDS = {"cubic": "cubic", "close_packed": "fcc", "fcc": "fcc"}
_FCC_BASIS = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])
_DEFAULT_OFFSET = {"cubic": 0.5, "fcc": 0.0}
_SITES = {"cubic": 1, "fcc": 4}
# A box side counts as a whole number of cells when it is within this relative distance of one
# (round-off of a user's decimal box lengths, e.g. 0.1 / (1/30)); anything larger is an error.
_WHOLE = 1e-9


# ----------------------------------------------------------------------------------------------
# validation helpers


def _int(name: str, n) -> int:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Real) \
            or not float(n).is_integer() or n < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {n!r}")
    return int(n)


def _gamma(name: str, g) -> float:
    g = _real(name, g)
    if g <= 1.0:
        raise ValueError(f"{name}: gamma must be > 1, got {g!r}")
    return g


def _box(name: str, box) -> np.ndarray:
    arr = np.asarray(box, dtype=np.float64) if not isinstance(box, str) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.size != 3):
        raise ValueError(f"{name}: box must be a length or three lengths, got {box!r}")
    arr = np.broadcast_to(arr, (3,)).astype(np.float64)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name}: box lengths must be finite and > 0, got {box!r}")
    return arr


def _kind(name: str, kind) -> str:
    if kind not in _KINDS:
        raise ValueError(f"{name}: unknown lattice kind {kind!r}; known: "
                         f"{', '.join(_KINDS)}")
    return _KINDS[kind]


def _ngb(name: str, kernel, n_ngb) -> float:
    kernel_id(kernel)  # validates the name
    if n_ngb is None:
        return DEFAULT_NGB[kernel]
    return _pos(f"{name}: n_ngb", n_ngb)


def _whole(name: str, length: float, a: float, axis: str) -> int:
    c = length / a
    k = int(round(c))
    if k < 1 or abs(c - k) > _WHOLE * max(1.0, c):
        raise ValueError(f"{name}: box length {length!r} along {axis} is not a whole number of "
                         f"lattice cells of side {a!r} ({c!r} cells)")
    return k


def support_radius(mass, rho, n_ngb: float = DEFAULT_NGB["cubic"]):
    """Kernel support radius holding ``n_ngb`` neighbours: h = (3 n_ngb m / (4 pi rho))^(1/3)."""
    return (3.0 * n_ngb * np.asarray(mass, dtype=np.float64)
            / (4.0 * math.pi * np.asarray(rho, dtype=np.float64))) ** (1.0 / 3.0)


# ----------------------------------------------------------------------------------------------
# lattices


def _sites(cells, kind: str, offset) -> np.ndarray:
    """Site coordinates in units of the cell side, in [0, cells) along each axis."""
    nx, ny, nz = cells
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    corner = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1).astype(np.float64)
    basis = _FCC_BASIS if kind == "fcc" else np.zeros((1, 3))
    off = np.broadcast_to(np.asarray(offset, dtype=np.float64), (3,))
    s = (corner[:, None, :] + basis[None, :, :] + off).reshape(-1, 3)
    ncell = np.array(cells, dtype=np.float64)
    s = np.where(s >= ncell, s - ncell, s)  # offset + basis < 2: at most one wrap
    return s


def _offset(name: str, kind: str, offset):
    if offset is None:
        return _DEFAULT_OFFSET[kind]
    off = np.asarray(offset, dtype=np.float64)
    if off.ndim > 1 or (off.ndim == 1 and off.size != 3) or not np.all(np.isfinite(off)) \
            or np.any(off < 0) or np.any(off >= 1):
        raise ValueError(f"{name}: offset must be a fraction in [0, 1) of a cell (one or three),"
                         f" got {offset!r}")
    return off


def lattice_cells(n, box) -> tuple[tuple[int, int, int], np.ndarray]:
    """Cells per axis and cell sides for :func:`lattice` (see there for ``n`` and ``box``)."""
    L = _box("lattice", box)
    if np.ndim(n) == 0:
        nx = _int("lattice: n", n)
        a = L[0] / nx
        cells = (nx, _whole("lattice", L[1], a, "y"), _whole("lattice", L[2], a, "z"))
    else:
        if len(n) != 3:
            raise ValueError(f"lattice: n must be an integer or three integers, got {n!r}")
        cells = tuple(_int("lattice: n", c) for c in n)
    return cells, L / np.array(cells, dtype=np.float64)


def lattice(n, box=1.0, kind: str = "cubic", offset=None) -> np.ndarray:
    """Sites of a cubic or close-packed (fcc) lattice filling the periodic box [0, L)^3.

    Parameters
    ----------
    n : cells along x (an int; the cell side a = Lx / n must divide Ly and Lz into whole
        numbers of cells), or three ints (cells per axis; cells may then be rectangular).
    box : a length L (a cube) or (Lx, Ly, Lz).
    kind : "cubic" (1 site per cell, spacing a) or "close_packed" / "fcc" (4 sites per cell,
        nearest neighbours a/sqrt(2)).
    offset : shift of every site in units of the cell (0 <= offset < 1, one value or three);
        default 1/2 (cubic, cell-centred) or 0 (fcc); both are symmetric about the box centre.

    Returns
    -------
    pos : (N, 3) float64 in [0, L), N = sites_per_cell * n_x n_y n_z, ordered by cell (x
        slowest) then basis site.
    """
    k = _kind("lattice", kind)
    cells, a = lattice_cells(n, box)
    return _sites(cells, k, _offset("lattice", k, offset)) * a


# ----------------------------------------------------------------------------------------------
# Sod


@dataclass(frozen=True)
class SodLayout:
    """Geometry of :func:`sod_tube`: cell counts, cell sides, particle mass, interface.

    Equal masses m; the left region [0, x_interface) holds N_L = s nxL nyL nzL particles and the
    right region [x_interface, Lx) N_R = s nxR nyR nzR (s sites per cell). With the counts fixed,

        m = Lx Ly Lz / (N_L / rho_L + N_R / rho_R),   x_interface = N_L m / (rho_L Ly Lz),

    so both densities are exact and the regions fill the box. When the counts fit the box
    exactly (e.g. rho_L/rho_R = 8, an even ``n``) x_interface = Lx/2 and the cells are cubes;
    otherwise x_interface and the cells' x sides differ from that by O(1/n).
    """

    box: tuple
    x_interface: float
    mass: float
    cells_left: tuple
    cells_right: tuple
    cell_left: tuple  # cell sides (x, y, z)
    cell_right: tuple
    n_left: int
    n_right: int
    kind: str


def sod_layout(n=12, box=(2.0, 0.25, 0.25), rho_L=1.0, rho_R=0.125,
               kind="close_packed") -> SodLayout:
    """The lattice layout :func:`sod_tube` uses (parameters as there)."""
    name = "sod_tube"
    n = _int(f"{name}: n", n)
    L = _box(name, box)
    rho_L = _pos(f"{name}: rho_L", rho_L)
    rho_R = _pos(f"{name}: rho_R", rho_R)
    k = _kind(name, kind)
    sites = _SITES[k]
    aL = L[1] / n
    nyL, nzL = n, _whole(name, L[2], aL, "z")
    s = (rho_L / rho_R) ** (1.0 / 3.0)  # spacing ratio for equal masses
    aR = aL * s
    nxL = max(1, int(round(0.5 * L[0] / aL)))
    nyR, nzR = max(1, int(round(nyL / s))), max(1, int(round(nzL / s)))
    nxR = max(1, int(round(0.5 * L[0] / aR)))
    NL = sites * nxL * nyL * nzL
    NR = sites * nxR * nyR * nzR
    area = L[1] * L[2]
    m = L[0] * area / (NL / rho_L + NR / rho_R)
    xI = NL * m / (rho_L * area)
    return SodLayout(
        box=tuple(float(v) for v in L), x_interface=float(xI), mass=float(m),
        cells_left=(nxL, nyL, nzL), cells_right=(nxR, nyR, nzR),
        cell_left=(float(xI / nxL), float(L[1] / nyL), float(L[2] / nzL)),
        cell_right=(float((L[0] - xI) / nxR), float(L[1] / nyR), float(L[2] / nzR)),
        n_left=NL, n_right=NR, kind=k)


def _gas(pos, vel, m, rho, u, n_ngb) -> Particles:
    n = pos.shape[0]
    return Particles(pos=pos, vel=vel, mass=np.full(n, m), ptype=np.zeros(n, dtype=np.int8),
                     softening=0.0, u=u, rho=rho, h=support_radius(m, rho, n_ngb))


def sod_tube(n=12, *, box=(2.0, 0.25, 0.25), rho_L=1.0, P_L=1.0, v_L=0.0, rho_R=0.125,
             P_R=0.1, v_R=0.0, gamma=5.0 / 3.0, kind="close_packed", kernel="cubic",
             n_ngb=None) -> Particles:
    """Periodic 3D shock tube: ``left`` state on [0, x_I), ``right`` on [x_I, Lx).

    Parameters
    ----------
    n : lattice cells across the tube (along y) in the left (denser) state; the right state
        gets about n (rho_R/rho_L)^(1/3) (n = 12 and the default densities: 12 and 6). The
        default (close-packed, n = 12, box 2 x 0.25 x 0.25) has 27648 + 3456 particles.
    box : (Lx, Ly, Lz); Lz must be a whole number of left cells Ly/n. With Sod's states and
        Lx = 2 the shocks of the two interfaces meet at t = 0.271 (gamma = 5/3) and 0.285
        (gamma = 1.4); :func:`treesph.exact.riemann_periodic` says when.
    rho_L, P_L, v_L, rho_R, P_R, v_R : the two states (v along x).
    gamma : adiabatic index; u = P / ((gamma - 1) rho).
    kind : "close_packed" (default, as Phantom) or "cubic".
    kernel, n_ngb : set the initial h (:func:`support_radius`).

    Particles are ordered left then right; x_I = :func:`sod_layout` (...).x_interface (Lx/2
    for the defaults). The exact solution is
    ``treesph.exact.riemann_periodic(x, t, Lx, (rho_L, v_L, P_L), (rho_R, v_R, P_R), gamma,
    x_interface=x_I)``.
    """
    name = "sod_tube"
    lay = sod_layout(n, box, rho_L, rho_R, kind)
    P_L = _pos(f"{name}: P_L", P_L)
    P_R = _pos(f"{name}: P_R", P_R)
    v_L = _real(f"{name}: v_L", v_L)
    v_R = _real(f"{name}: v_R", v_R)
    g = _gamma(f"{name}: gamma", gamma)
    ngb = _ngb(name, kernel, n_ngb)
    off = 0.25 if lay.kind == "fcc" else 0.5  # fcc: a quarter cell keeps sites off x_I and 0
    left = _sites(lay.cells_left, lay.kind, off) * np.array(lay.cell_left)
    right = _sites(lay.cells_right, lay.kind, off) * np.array(lay.cell_right)
    right[:, 0] += lay.x_interface
    pos = np.concatenate([left, right])
    nl, nr = left.shape[0], right.shape[0]
    vel = np.zeros((nl + nr, 3))
    vel[:nl, 0], vel[nl:, 0] = v_L, v_R
    rho = np.concatenate([np.full(nl, float(rho_L)), np.full(nr, float(rho_R))])
    P = np.concatenate([np.full(nl, P_L), np.full(nr, P_R)])
    return _gas(pos, vel, lay.mass, rho, P / ((g - 1.0) * rho), ngb)


# ----------------------------------------------------------------------------------------------
# Sedov


def sedov_blast(n=32, *, box=1.0, rho0=1.0, P0=1e-6, E=1.0, gamma=5.0 / 3.0,
                kind="close_packed", r_inject=None, kernel="cubic", n_ngb=None) -> Particles:
    """Sedov-Taylor blast: energy E injected at the centre of a uniform periodic cube.

    Parameters
    ----------
    n : lattice cells along each side (the box is a cube of side ``box``); N = n^3 (cubic) or
        4 n^3 (close-packed).
    rho0, P0 : the background; every particle has u0 = P0 / ((gamma - 1) rho0).
    E : the blast energy, added as u_i += E w_i / sum_j m_j w_j with w_i = W(|x_i - c|, r_inject)
        (``kernel``), c the box centre; sum_i m_i (u_i - u0) = E to round-off.
    r_inject : support radius of the injection kernel; default 2 h (h the particles' initial
        support radius), as Phantom's setup_sedov; must be < box/2.
    """
    name = "sedov_blast"
    n = _int(f"{name}: n", n)
    L = _pos(f"{name}: box", box)
    rho0 = _pos(f"{name}: rho0", rho0)
    P0 = _nonneg(f"{name}: P0", P0)
    E = _pos(f"{name}: E", E)
    g = _gamma(f"{name}: gamma", gamma)
    k = _kind(name, kind)
    ngb = _ngb(name, kernel, n_ngb)
    pos = lattice(n, L, k)
    npart = pos.shape[0]
    m = rho0 * L ** 3 / npart
    h0 = float(support_radius(m, rho0, ngb))
    r_inj = 2.0 * h0 if r_inject is None else _pos(f"{name}: r_inject", r_inject)
    if r_inj >= 0.5 * L:
        raise ValueError(f"{name}: r_inject = {r_inj!r} must be < box/2 = {0.5 * L!r}")
    r = np.linalg.norm(pos - 0.5 * L, axis=1)
    w = W(r, r_inj, kernel)
    if not np.any(w > 0):
        raise ValueError(f"{name}: no particle lies within r_inject = {r_inj!r} of the centre")
    u0 = P0 / ((g - 1.0) * rho0)
    u = u0 + E * w / np.sum(m * w)
    return _gas(pos, np.zeros((npart, 3)), m, np.full(npart, rho0), u, ngb)


# ----------------------------------------------------------------------------------------------
# Noh


def noh_sphere(n=32, *, R=1.0, rho0=1.0, v0=1.0, P0=1e-6, gamma=5.0 / 3.0,
               kind="close_packed", kernel="cubic", n_ngb=None) -> Particles:
    """Noh implosion: a uniform sphere of radius R about the origin falling in at speed v0.

    Parameters
    ----------
    n : lattice cells across the diameter 2R (the lattice fills [-R, R)^3 and the sphere
        r < R is kept); N ~ (pi/6) n^3 (cubic) or (2 pi/3) n^3 (close-packed).
    rho0 : lattice density (m = rho0 a^3 / sites per cell, a = 2R/n).
    v0 : inflow speed; v = -v0 r_hat (0 for a particle at r = 0).
    P0 : the (small) initial pressure standing in for the exact solution's zero.
    """
    name = "noh"
    n = _int(f"{name}: n", n)
    R = _pos(f"{name}: R", R)
    rho0 = _pos(f"{name}: rho0", rho0)
    v0 = _pos(f"{name}: v0", v0)
    P0 = _nonneg(f"{name}: P0", P0)
    g = _gamma(f"{name}: gamma", gamma)
    k = _kind(name, kind)
    ngb = _ngb(name, kernel, n_ngb)
    a = 2.0 * R / n
    # cell units relative to the centre: the set {s - n/2} is symmetric under s -> -s, and
    # (-s) a == -(s a) exactly, so the sphere is exactly centrosymmetric
    s = _sites((n, n, n), k, _DEFAULT_OFFSET[k]) - 0.5 * n
    pos = s * a
    r = np.linalg.norm(pos, axis=1)
    keep = r < R
    pos, r = pos[keep], r[keep]
    m = rho0 * a ** 3 / _SITES[k]
    vel = np.zeros_like(pos)
    nz = r > 0
    vel[nz] = -v0 * pos[nz] / r[nz, None]
    npart = pos.shape[0]
    u = np.full(npart, P0 / ((g - 1.0) * rho0))
    return _gas(pos, vel, m, np.full(npart, rho0), u, ngb)
